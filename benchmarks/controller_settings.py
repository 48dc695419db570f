"""Controller settings compared on the bench's scenes (docs/evaluation.md, "Critical rows and
joint speed limits"): the distance law with bands and with ideal sensing, the reactive loop, under
each setting of ``critical_rows``, ``max_joint_speed`` and ``tip_damper_stop`` below.

    python benchmarks/controller_settings.py OUT.jsonl SEEDS FAMILIES SETTINGS
    python benchmarks/controller_settings.py --table OUT.jsonl [MORE.jsonl ...]

e.g. ``python benchmarks/controller_settings.py out/settings.jsonl 100 spheres,cloud,traps B,H``
(two worker processes; one JSON row per run).  ``--table`` prints success / collisions / median
min clearance (mm) per family; the rows of setting ``A`` (``tip-first``, the law before) are
run like the others when asked for.
"""

from __future__ import annotations

import collections
import copy
import json
import sys
import time
from multiprocessing import Pool

import numpy as np

SPEEDS = [0.05] * 9 + [1.0, 1.0, 0.2]  # actuators m/s, alpha and beta rad/s, z m/s (the paper arm)
SETTINGS = {
    "A": ("tip-first (before)", {"critical_rows": "tip-first"}),
    "B": ("promote", {"critical_rows": "promote"}),
    "H": ("project", {"critical_rows": "project"}),
    "C": ("promote, speeds 0.05/1/0.2", {"critical_rows": "promote", "max_joint_speed": SPEEDS}),
    "D": ("tip-first, speeds 0.05/1/0.2", {"critical_rows": "tip-first", "max_joint_speed": SPEEDS}),
    "E": ("promote, speeds 0.1/2/0.4", {"critical_rows": "promote", "max_joint_speed": [2 * v for v in SPEEDS]}),
    "F": ("promote, tip stop 7.5 mm", {"critical_rows": "promote", "tip_damper_stop": 0.0075}),
    "G": ("promote, tip stop 10 mm", {"critical_rows": "promote", "tip_damper_stop": 0.01}),
}
VARIANTS = ("distance", "ideal")  # the bench's variants: bands and ideal sensing, distance law
FAMILIES = ("spheres", "cloud", "moving", "near", "traps", "tube")


def work(args):
    family, seed, settings = args
    from contarm.evaluation._bench import VARIANTS as BENCH
    from contarm.evaluation._bench import metrics
    from contarm.evaluation._families import generate
    from contarm.planning import plan
    from contarm.scenarios import Scenario

    base = generate(family, seed)
    out = []
    for key in settings:
        for v in VARIANTS:
            sens, ctrl, planning = BENCH[v]
            d = copy.deepcopy(base)
            d["sensing"] = {**d.get("sensing", {}), **sens}
            d["controller"] = {**d.get("controller", {}), **ctrl, **SETTINGS[key][1]}
            d["planning"] = {**d.get("planning", {}), **planning}
            sc = Scenario.from_dict(d)
            m = metrics(plan(sc), sc)
            keep = ("success", "collided", "min_clearance", "peak_joint_speed", "steps", "message")
            out.append({"family": family, "seed": seed, "cfg": key, "variant": v, **{k: m[k] for k in keep}})
    return out


def table(rows) -> str:
    g = collections.defaultdict(list)
    for r in rows:
        g[(r["family"], r["cfg"], r["variant"])].append(r)
    lines = ["| setting | sensing | " + " | ".join(FAMILIES) + " |", "|---|---|" + "---|" * len(FAMILIES)]
    for key, (name, _) in SETTINGS.items():
        for v in VARIANTS:
            cells = []
            for f in FAMILIES:
                x = g.get((f, key, v))
                if not x:
                    cells.append("–")
                    continue
                succ = 100 * np.mean([r["success"] for r in x])
                coll = 100 * np.mean([r["collided"] for r in x])
                clr = 1000 * np.nanmedian([r["min_clearance"] for r in x])
                cells.append(f"{succ:.0f} / {coll:.0f} / {clr:.1f}")
            if any(c != "–" for c in cells):
                lines.append(f"| {name} | {'bands' if v == 'distance' else 'ideal'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv) -> None:
    if argv and argv[0] == "--table":
        import gzip

        rows = []
        for f in argv[1:]:
            with gzip.open(f, "rt") if f.endswith(".gz") else open(f) as fh:
                rows += [json.loads(line) for line in fh]
        print(table(rows))
        return
    out, n, families, settings = argv[0], int(argv[1]), argv[2].split(","), argv[3].split(",")
    tasks = [(f, s, settings) for f in families for s in range(n)]
    t0 = time.time()
    with Pool(2) as pool, open(out, "w") as fh:
        for i, res in enumerate(pool.imap_unordered(work, tasks), 1):
            for r in res:
                fh.write(json.dumps(r) + "\n")
            fh.flush()
            print(f"\r{i}/{len(tasks)} scenes, {time.time() - t0:.0f} s", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:])
