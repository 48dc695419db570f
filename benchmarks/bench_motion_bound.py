"""What the step's motion bound (``controller.max_point_speed``) costs: ``Controller.step`` of the
paper tube (bands, compiled) with the bound (the default) and without it, called alternately in
one process, so the ratio holds even on a loaded machine.

    python benchmarks/bench_motion_bound.py [--rounds 9] [--calls 2000]

Readings: those of the paper-tube run along its own trajectory (as benchmarks/bench_controller.py).
Prints per round the median µs per call of each and their difference; then min / median / max.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import contarm


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    sc = contarm.example("paper-tube")
    res = contarm.plan(sc, backend="numpy")
    src = contarm.SimulatedSensors.from_scenario(sc)
    R = np.array([src.read(q, t) for q, t in zip(res.q, res.t, strict=True)])
    G = np.asarray(sc.targets)[res.target]
    ctls = {
        "bound": contarm.Controller.from_scenario(sc, backend="numba"),
        "none": contarm.Controller.from_scenario(
            sc.with_settings(controller={"max_point_speed": None}), backend="numba"
        ),
    }
    out = np.empty(sc.arm.dof)
    n = len(res.q)
    for c in ctls.values():
        c.step(res.q[0], R[0], G[0], 0.0, out=out)  # compile / load
    rows = {k: [] for k in ctls}
    for r in range(args.rounds):
        for name, ctl in ctls.items():
            ctl.reset()
            dts = np.empty(args.calls)
            for i in range(args.calls):
                k = i % n
                t0 = time.perf_counter()
                ctl.step(res.q[k], R[k], G[k], float(res.t[k]), out=out)
                dts[i] = time.perf_counter() - t0
            rows[name].append(1e6 * float(np.median(dts)))
        print(f"round {r}: bound {rows['bound'][-1]:.2f} µs, none {rows['none'][-1]:.2f} µs, "
              f"difference {rows['bound'][-1] - rows['none'][-1]:+.2f} µs (load {os.getloadavg()[0]:.1f})")  # fmt: skip
    diff = np.array(rows["bound"]) - np.array(rows["none"])
    for name, x in (("bound", rows["bound"]), ("none", rows["none"]), ("difference", diff)):
        print(f"{name}: {np.min(x):.2f} / {np.median(x):.2f} / {np.max(x):.2f} µs (min / median / max of the rounds)")


if __name__ == "__main__":
    main()
