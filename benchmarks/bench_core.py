"""Micro-benchmarks of the numpy core: kinematics, sensing, clearance, control step, whole runs.

Run:  python benchmarks/bench_core.py [--repeat 7]

Every figure is the median of ``--repeat`` runs, each timing a loop of calls
(the per-call time is the loop time divided by its length).  Prints a Markdown
table for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

import contarm
from contarm.sensing import BandSensing, IdealSensing
from contarm.world import Points, clearance


def per_call(fn, n: int, repeat: int) -> float:
    fn()  # warm up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    r = args.repeat
    rng = np.random.default_rng(0)
    arm = contarm.Arm.paper()
    modal = contarm.Arm.paper(model="modal")
    q = rng.uniform(arm.lower, arm.upper)
    s8 = BandSensing(arm).s  # 7 bands + tip
    rows = []

    def add(name, seconds, unit="µs"):
        rows.append((name, seconds * 1e6 if unit == "µs" else seconds * 1e3, unit))

    add("position + Jacobian, 8 points (exact)", per_call(lambda: arm.kinematics(q, s8), 2000, r))
    add("position + Jacobian, 8 points (modal)", per_call(lambda: modal.kinematics(q, s8), 2000, r))
    add("position only, 8 points (exact)", per_call(lambda: arm.position(q, s8), 2000, r))
    s_dense = np.linspace(0, 3, 1000)
    t_bb = per_call(lambda: arm.position(q, s_dense), 200, r)
    rows.append(("backbone points per second (1000-point calls)", 1000 / t_bb / 1e6, "M/s"))

    tube_sc = contarm.example("paper-tube")
    tube = tube_sc.obstacles
    q_in = np.zeros(12)
    q_in[9:] = [0.0, 0.05, 0.1]
    bands = BandSensing(arm)
    ideal = IdealSensing()
    add(
        "band sensing, paper tube (7+1 bands × 8 vs wall rings)",
        per_call(lambda: bands.sense(arm, q_in, 0.0, tube), 500, r),
    )
    add("ideal sensing, paper tube (exact wall)", per_call(lambda: ideal.sense(arm, q_in, 0.0, tube), 200, r))
    cloud = [Points(rng.uniform(-0.3, 0.3, (100_000, 3)) + [0, 0, 0.3])]
    add("band sensing, 10^5-point cloud", per_call(lambda: bands.sense(arm, q_in, 0.0, cloud), 100, r))
    add("ideal sensing, 10^5-point cloud", per_call(lambda: ideal.sense(arm, q_in, 0.0, cloud), 50, r))
    add("clearance per pose, paper tube", per_call(lambda: clearance(arm, q_in, tube), 100, r))
    add("clearance per pose, 10^5-point cloud", per_call(lambda: clearance(arm, q_in, cloud), 50, r))

    planner = contarm.planning.Planner(tube_sc, "numpy")
    goal = np.asarray(tube_sc.targets[3])
    add(
        "control step, paper tube (bands, distance law; no clearance)",
        per_call(lambda: planner.step(q_in, 0.0, goal), 300, r),
    )
    for name in contarm.BUILTIN:
        sc = contarm.example(name)
        add(
            f"whole run `{name}` (contarm.plan, numpy backend)",
            per_call(lambda sc=sc: contarm.plan(sc, backend="numpy"), 1, max(3, r // 2)),
            "ms",
        )

    print(f"Machine: {platform.processor() or platform.machine()}, {platform.python_version()}, numpy {np.__version__}")
    print()
    print("| what | median | unit |")
    print("|---|---|---|")
    for name, v, unit in rows:
        print(f"| {name} | {v:.3g} | {unit} |")


if __name__ == "__main__":
    main()
