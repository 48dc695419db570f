"""The qp law's step beside the distance law's, compiled (issue 11): per step, as the planner runs it.

For each law, on paper-tube (bands, 7 + 1 bands x 8 sensors): the poses of that law's own run are
stepped again one at a time through ``FastBackend.step`` (sensing + tasks + solve; for qp the QP
built in numba and solved by daqp's C function called from compiled code), each a call from
Python, and the recorded whole-body clearance of each pose is timed apart; then whole runs of
``contarm.plan`` per step (the compiled loop: step + clearance + the tip, no Python per step).
Min / median / max over ``--runs`` repetitions of the medians.

Run: ``python benchmarks/bench_qp_step.py [--runs 7]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--scenario", default="paper-tube")
    a = ap.parse_args()
    import contarm
    from contarm.planning._planner import Planner

    print(f"load average {os.getloadavg()[0]:.2f}; {a.runs} runs; scenario {a.scenario}")
    print(
        "law       | step per call (us) min / median / max | clearance per pose (us) median | plan() per step (us) min / median / max"
    )
    for law in ("distance", "qp"):
        d = contarm.example(a.scenario).to_dict()
        d["controller"]["law"] = law
        sc = contarm.Scenario.from_dict(d)
        res = contarm.plan(sc)  # warm
        fb = Planner(sc).fast
        goals = np.asarray(sc.targets)[res.target]
        step_med, clear_med, whole = [], [], []
        for _ in range(a.runs):
            fb.reset()
            ts, tc = [], []
            for i in range(len(res.t) - 1):
                t0 = time.perf_counter()
                fb.step(res.q[i], res.t[i], goals[i])
                t1 = time.perf_counter()
                fb.clearance(res.q[i], res.t[i])
                ts.append(t1 - t0)
                tc.append(time.perf_counter() - t1)
            step_med.append(np.median(ts))
            clear_med.append(np.median(tc))
            r = contarm.plan(sc)
            whole.append(r.wall_time / (len(r.t) - 1))
        f = lambda v: " / ".join(f"{x * 1e6:.1f}" for x in (min(v), np.median(v), max(v)))  # noqa: E731
        print(f"{law:9s} | {f(step_med):37s} | {np.median(clear_med) * 1e6:30.1f} | {f(whole)}")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
