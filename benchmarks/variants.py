"""Every law variant and sensing mode on both paper scenarios, plus the no-avoidance baseline.

Run:  python benchmarks/variants.py      (prints the Markdown table of docs/planner.md)
"""

from __future__ import annotations

import contarm


def main() -> None:
    print("| scenario | law | sensing | success | reached | collided | min clearance (mm) | steps | restarts |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ("paper-tube", "paper-dynamic"):  # (contarm.BUILTIN has more: the mesh airway)
        sc = contarm.example(name)
        variants = [
            (law, mode, True) for law in ("distance", "paper", "chiaverini", "qp") for mode in ("bands", "ideal")
        ]
        variants.append(("-", sc.sensing["mode"], False))
        for law, mode, avoid in variants:
            ctrl = {"avoidance": avoid} if not avoid else {"law": law}
            r = contarm.plan(sc.with_settings(sensing={"mode": mode}, controller=ctrl, planning={"mode": "reactive"}))
            s = r.summary()
            label = law if avoid else "no avoidance"
            print(
                f"| {name} | {label} | {mode} | {'yes' if s['success'] else 'no'} | {s['reached']}/{len(sc.targets)} | "
                f"{'yes' if s['collided'] else 'no'} | {s['min_clearance'] * 1000:.1f} | {s['steps']} | {s['restarts']} |"
            )


if __name__ == "__main__":
    main()
