"""The recovery's visible detour (sessions 17-18): the time to choose one, per kind of obstacle.

Run:  python benchmarks/bench_detour.py [--repeat 7]

Prints Markdown for BENCHMARKS.md: min / median / max of ``--repeat`` calls of the planner's
``_detour`` (a first restart, from the start pose, toward a scene's first or last target), after one call first.
The scenes are bench scenes (``contarm.evaluation._families.generate``) and the mesh-airway
example; ``detour`` says what the search returned (1 or 2 points: the visible detour, ``+ approach``
when it ends at an approach point; ``sideways``: the tip sees its target, or no candidate does).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from contarm.evaluation._bench import scenario_for
from contarm.evaluation._families import generate
from contarm.planning._detour import APPROACH
from contarm.planning._planner import Planner
from contarm.scenarios import example

CASES = [  # (family, seed, note, target: its first or its last)
    ("traps", 6, "trap: dome, 676 points", 0),
    ("traps", 21, "trap: cup", 0),
    ("traps", 3, "trap: wall", 0),
    ("traps", 0, "trap: tube, last target", -1),
    ("cloud", 0, "10^4 points, last target", -1),
    ("near", 1, "near: wall, last target", -1),
]


def timed(planner, target, repeat):
    q = planner.arm.start.copy()
    planner._used, planner._legs = [], []
    p = planner._detour(q, 0.0, target, 1)
    pts = [p, *planner._legs]
    near = np.linalg.norm(pts[-1] - target) <= max(APPROACH) * planner.c["tolerance"] + 1e-9  # the approach point
    legs = "sideways" if not planner._used else f"{len(pts) - near}{' + approach' if near else ''}"
    ts = []
    for _ in range(repeat):
        planner._used, planner._legs = [], []
        t0 = time.perf_counter()
        planner._detour(q, 0.0, target, 1)
        ts.append(time.perf_counter() - t0)
    return ts, legs, p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}\n")  # fmt: skip
    print("| scene | obstacles | detour | time per detour, ms (min / median / max) |")
    print("|---|---|---|---|")
    rows = [(f, s, note, k, scenario_for(f, s, "ideal", generate(f, s))) for f, s, note, k in CASES]
    rows.append(("example", 0, "mesh-airway, last target", -1, example("mesh-airway")))
    for family, seed, note, k, sc in rows:
        planner = Planner(sc, backend="numpy")
        ts, legs, _ = timed(planner, np.asarray(sc.targets[k], dtype=float), a.repeat)
        kinds = ", ".join(sorted({o.kind for o in planner.obstacles}))
        name = note if family == "example" else f"{family} {seed} ({note})"
        print(f"| {name} | {kinds} | {legs} | {1e3 * min(ts):.1f} / {1e3 * statistics.median(ts):.1f} / "
              f"{1e3 * max(ts):.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
