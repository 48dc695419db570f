"""Global plans on the trap scenes: time per target, validity checks per second, success.

Run:  python benchmarks/bench_global.py [--seeds 20] [--goals 3] [--planner rrtconnect] [--trigger restarts]

Every ``traps`` scene of ``contarm bench`` (seeds 0..N-1) is planned in ``planning.mode: global``
(every target planned, then tracked) and in the default ``hybrid`` mode.  Printed as Markdown for
BENCHMARKS.md: per global plan the wall time (goal poses + OMPL + simplification), the goal-pose
part, the state validity checks per second during the OMPL part (each check is one whole-body
clearance evaluation, compiled), and per scene the success of each mode.
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import time

import numpy as np

import contarm
from contarm.evaluation import generate
from contarm.planning import _hybrid
from contarm.scenarios import Scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--goals", type=int, default=_hybrid.GOALS_WANTED, help="goal poses handed to OMPL")
    ap.add_argument("--planner", default="rrtconnect")
    ap.add_argument("--trigger", default="restarts", choices=("restarts", "stall"))
    ap.add_argument("--modes", default="global,hybrid")
    args = ap.parse_args()
    _hybrid.GOALS_WANTED = args.goals
    modes = args.modes.split(",")
    plans, rows = [], []
    t0 = time.perf_counter()
    for seed in range(args.first, args.first + args.seeds):
        d = generate("traps", seed)
        row = {"seed": seed, "kind": d.get("description", "")}
        for mode in modes:
            dd = copy.deepcopy(d)
            dd["planning"] = {**dd.get("planning", {}), "mode": mode, "planner": args.planner, "trigger": args.trigger}
            res = contarm.plan(Scenario.from_dict(dd))
            row[mode] = (res.success, res.steps, res.global_plans, res.planning_time, res.wall_time)
            for e in res.events:
                if e["kind"] == "global-plan":
                    plans.append({**e, "mode": mode, "seed": seed})
        rows.append(row)
    total = time.perf_counter() - t0
    load = os.getloadavg()
    print(f"<!-- {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {load[0]:.2f} "
          f"{load[1]:.2f}; ompl planner {args.planner}, {args.goals} goal poses, trigger {args.trigger}; "
          f"{total:.0f} s -->")  # fmt: skip
    print()
    print("| mode | scenes | success | median steps | global plans | planning time per scene (s, median) |")
    print("|---|---|---|---|---|---|")
    for mode in modes:
        ok = [r[mode][0] for r in rows]
        print(
            f"| {mode} | {len(rows)} | {sum(ok)}/{len(rows)} | {np.median([r[mode][1] for r in rows]):.0f} | "
            f"{sum(r[mode][2] for r in rows)} | {np.median([r[mode][3] for r in rows]):.2f} |"
        )
    print()
    print("| per global plan | plans | found | median (s) | p95 (s) | max (s) | goal poses median (s) | "
          "validity checks / s (median) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for mode in modes:
        ps = [p for p in plans if p["mode"] == mode]
        if not ps:
            continue
        tt = np.array([p["time"] for p in ps])
        gt = np.array([p["goal_time"] for p in ps])
        cps = np.array([p["checks"] / max(p["time"] - p["goal_time"], 1e-9) for p in ps])
        print(
            f"| {mode} | {len(ps)} | {sum(p['found'] for p in ps)} | {np.median(tt):.2f} | "
            f"{np.percentile(tt, 95):.2f} | {tt.max():.2f} | {np.median(gt):.2f} | {np.median(cps):.0f} |"
        )
    print()
    print("| seed | scene | " + " | ".join(f"{m} (success, steps, plans)" for m in modes) + " |")
    print("|---|---|" + "---|" * len(modes))
    for r in rows:
        cells = " | ".join(f"{'yes' if r[m][0] else 'no'}, {r[m][1]}, {r[m][2]}" for m in modes)
        print(f"| {r['seed']} | {r['kind']} | {cells} |")


if __name__ == "__main__":
    main()
