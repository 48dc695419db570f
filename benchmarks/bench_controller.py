"""Controller.step as called from Python, the paper's arm with 7 + 1 bands x 8 sensors.

    python benchmarks/bench_controller.py [--runs 7] [--calls 3000] [--backend numba]

Readings: those of the paper-tube run along its own trajectory (simulated, recorded first), so
that every call groups real detections.  Each run times ``--calls`` calls one by one
(perf_counter around each) and reports median and p99; the figures printed are min/median/max of
those over the runs, with ``os.getloadavg()`` beside them (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

import contarm


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--backend", default="numba", choices=("numba", "numpy"))
    args = ap.parse_args()
    sc = contarm.example("paper-tube")
    res = contarm.plan(sc, backend="numpy")
    src = contarm.SimulatedSensors.from_scenario(sc)
    Q, T = res.q, res.t
    R = np.array([src.read(q, t) for q, t in zip(Q, T, strict=True)])
    G = np.asarray(sc.targets)[res.target]
    ctl = contarm.Controller.from_scenario(sc, backend=args.backend)
    out = np.empty(sc.arm.dof)
    ctl.step(Q[0], R[0], G[0], 0.0, out=out)  # compile / load
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"backend {ctl.backend}; {int(np.isfinite(R).sum(axis=(1, 2)).mean())} readings in range per tick on average"
    )
    for label, kw in (("out=", {"out": out}), ("returns a copy", {})):
        meds, p99s = [], []
        for _ in range(args.runs):
            ctl.reset()
            dts = np.empty(args.calls)
            for i in range(args.calls):
                k = i % len(Q)
                t0 = time.perf_counter()
                ctl.step(Q[k], R[k], G[k], T[k] + (i // len(Q)) * T[-1], **kw)
                dts[i] = time.perf_counter() - t0
            meds.append(np.median(dts) * 1e6)
            p99s.append(np.percentile(dts, 99) * 1e6)
        load = os.getloadavg()
        print(
            f"  {label:15s} median us min/median/max {min(meds):.1f}/{np.median(meds):.1f}/{max(meds):.1f}; "
            f"p99 us {min(p99s):.1f}/{np.median(p99s):.1f}/{max(p99s):.1f}  (load {load[0]:.2f} {load[1]:.2f})"
        )
    # the heaviest tick of the run: the most readings in range (more tasks, more saturated joints)
    k = int(np.argmax(np.isfinite(R).sum(axis=(1, 2))))
    meds = []
    for _ in range(args.runs):
        dts = np.empty(args.calls)
        for i in range(args.calls):
            t0 = time.perf_counter()
            ctl.step(Q[k], R[k], G[k], T[k], out=out)
            dts[i] = time.perf_counter() - t0
        meds.append(np.median(dts) * 1e6)
    dg = ctl.diagnostics
    load = os.getloadavg()
    print(
        f"  heaviest tick {k} ({int(np.isfinite(R[k]).sum())} readings, {dg['detections']} detections, "
        f"{dg['n_saturated']} saturated joints): median us min/median/max {min(meds):.1f}/{np.median(meds):.1f}/"
        f"{max(meds):.1f}  (load {load[0]:.2f} {load[1]:.2f})"
    )


if __name__ == "__main__":
    main()
