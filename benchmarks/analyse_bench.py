"""Findings from a `contarm bench` results.csv: failures by cause, and success against each
family's scene parameters (regenerated from the seeds).

Run:  python benchmarks/analyse_bench.py out/full/results.csv
"""

from __future__ import annotations

import csv
import sys
from collections import Counter, defaultdict

import numpy as np

from contarm.evaluation import generate


def scene_parameter(family: str, seed: int) -> float:
    d = generate(family, seed)
    obs = d["obstacles"]
    if family == "tube":
        return obs[0]["radius"]
    if family == "spheres":
        return len(obs)
    if family == "moving":
        sp = []
        for o in obs:
            t, c = np.array(o["path"]["times"]), np.array(o["path"]["centers"])
            sp.append(np.linalg.norm(c[-1] - c[0]) / (t[-1] - t[0]))
        return max(sp)
    return len(obs[0]["points"])


NAMES = {
    "tube": "inner radius (m)",
    "spheres": "number of spheres",
    "moving": "fastest sphere (m/s)",
    "cloud": "points",
}


def main(path: str) -> None:
    rows = list(csv.DictReader(open(path)))
    by = defaultdict(list)
    for r in rows:
        by[(r["family"], r["variant"])].append(r)
    print("## Failures by cause\n")
    print("| family | variant | runs | success | collided | stalled / not reached (no collision) |")
    print("|---|---|---|---|---|---|")
    for (fam, var), rs in by.items():
        n = len(rs)
        coll = sum(r["collided"] == "True" for r in rs)
        stall = sum(r["collided"] == "False" and r["success"] == "False" for r in rs)
        succ = sum(r["success"] == "True" for r in rs)
        print(f"| {fam} | {var} | {n} | {succ} | {coll} | {stall} |")
    print()
    params = {}
    for fam in dict.fromkeys(r["family"] for r in rows):
        seeds = sorted({int(r["seed"]) for r in rows if r["family"] == fam})
        params[fam] = {s: scene_parameter(fam, s) for s in seeds}
    print("## Success of the default variant (distance) against scene parameters\n")
    for fam, ps in params.items():
        vals = np.array(list(ps.values()))
        edges = np.quantile(vals, [0, 1 / 3, 2 / 3, 1])
        print(f"{fam}: {NAMES[fam]}")
        print("| bin | runs | distance success | paper success | no-avoidance success |")
        print("|---|---|---|---|---|")
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = {s for s, v in ps.items() if lo <= v <= hi}
            out = []
            for var in ("distance", "paper", "no-avoidance"):
                rs = [r for r in by[(fam, var)] if int(r["seed"]) in sel]
                out.append(f"{np.mean([r['success'] == 'True' for r in rs]):.0%}" if rs else "-")
            print(f"| {lo:.3g}–{hi:.3g} | {len(sel)} | " + " | ".join(out) + " |")
        print()
    msgs = Counter(
        r["message"].split(":")[0].split(",")[0][:40]
        for r in rows
        if r["variant"] == "distance" and r["success"] == "False"
    )
    print("## Messages of failed default runs\n")
    for m, k in msgs.most_common(8):
        print(f"- {k} × {m}")


if __name__ == "__main__":
    main(sys.argv[1])
