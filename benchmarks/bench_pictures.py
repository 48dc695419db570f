"""What the pictures add to a run (issue 13: ``--plot`` <= 1 s, a GIF <= 5 s for the paper tube).

Run:  python benchmarks/bench_pictures.py [--repeat 7] [--scenario paper-tube]

Times the command line end to end, as a user meets it: ``contarm run SCENARIO --quiet`` alone, with
``--plot x.png``, with ``--animate x.gif`` and with ``--animate x.mp4`` (when imageio-ffmpeg is
installed), the variants alternated in each round so that this VM's minute-to-minute speed changes
fall on all of them alike.  Reports min / median / max of each and of what each picture adds over
the plain run of the same round.  The compile cache must be warm (run the scenario once before).
``--inline`` adds each picture drawn in the run's own process (``CONTARM_PICTURES=inline``) instead
of the worker forked before the plan (``contarm.viz._background``), alternated with the rest.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time


def _once(args: list[str], env: dict | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "contarm.cli", *args], check=True, stdout=subprocess.DEVNULL,
        env=None if env is None else {**os.environ, **env},
    )  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--scenario", default="paper-tube")
    ap.add_argument("--inline", action="store_true",
                    help="also each picture drawn in the run's own process (CONTARM_PICTURES=inline), alternated")  # fmt: skip
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        variants = {
            "plain": [],
            "--plot x.png": ["--plot", f"{tmp}/x.png"],
            "--animate x.gif": ["--animate", f"{tmp}/x.gif"],
        }
        if importlib.util.find_spec("imageio_ffmpeg") is not None:
            variants["--animate x.mp4"] = ["--animate", f"{tmp}/x.mp4"]
        env = {k: None for k in variants}
        if a.inline:
            for k in [k for k in variants if k != "plain"]:
                variants[f"{k} (inline)"] = variants[k]
                env[f"{k} (inline)"] = {"CONTARM_PICTURES": "inline"}
        base = ["run", a.scenario, "--quiet"]
        _once(base)  # a warm cache and warm files
        times: dict[str, list[float]] = {k: [] for k in variants}
        for r in range(a.repeat):
            for k, extra in variants.items():
                times[k].append(_once(base + extra, env[k]))
            print(f"round {r + 1}/{a.repeat}", file=sys.stderr)
        sizes = {k: os.path.getsize(v[1]) for k, v in variants.items() if v}

    def f(xs):
        return f"{min(xs):.2f} / {statistics.median(xs):.2f} / {max(xs):.2f}"

    print(f"`contarm run {a.scenario} --quiet`, {a.repeat} rounds, {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}\n")  # fmt: skip
    print("| variant | whole run (s) min / median / max | added over the plain run (s) | file |")
    print("|---|---|---|---|")
    for k, xs in times.items():
        added = "—" if k == "plain" else f([x - p for x, p in zip(xs, times["plain"], strict=True)])
        size = f"{sizes[k] / 1024:.0f} KiB" if k in sizes else "—"
        print(f"| {k} | {f(xs)} | {added} | {size} |")


if __name__ == "__main__":
    main()
