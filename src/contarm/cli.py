"""The ``contarm`` command line (SPEC section 5).

Exit status: 0 success; 1 the plan failed (a target not reached, or a
collision); 2 bad input (unreadable or invalid file, bad option), with a
one-line message and no traceback.  Bad input is found before anything is
written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXAMPLES = {
    "run": "example:\n  contarm run paper-tube --out out/tube --plot out/tube.png\n  contarm run my-scene.yaml --json",
    "example": "example:\n  contarm example paper-tube -o tube.yaml",
    "list": "example:\n  contarm list",
    "schema": "example:\n  contarm schema > contarm-scenario.schema.json",
    "plot-gains": "example:\n  contarm plot-gains -o gains.png --critical 0.025 --range 0.05",
    "bench": "example:\n  contarm bench --suite smoke --out out/bench\n  contarm bench --suite full --workers 2 --out out/full\n"
    "  contarm bench --scheduler tcp://127.0.0.1:8786 --out out/dask",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # bad option: exit 2 with one line
        sys.stderr.write(f"contarm: error: {message}\n")
        raise SystemExit(2)


def _build() -> argparse.ArgumentParser:
    p = _Parser(prog="contarm", description="Kinematics and reactive path planning of multisection continuum arms.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    fmt = argparse.RawDescriptionHelpFormatter
    r = sub.add_parser("run", help="plan a scenario", epilog=EXAMPLES["run"], formatter_class=fmt)
    r.add_argument("scenario", help="a scenario YAML file or a built-in name (see `contarm list`)")
    r.add_argument("--out", metavar="DIR", help="write summary.json and trajectory.csv into DIR")
    r.add_argument("--plot", metavar="FILE.png", help="write a picture of the plan")
    r.add_argument("--animate", metavar="FILE.gif|.mp4", help="write an animation of the plan")
    r.add_argument("--html", metavar="FILE.html", help="write a self-contained interactive 3-D viewer")
    r.add_argument(
        "--backend", choices=("auto", "numba", "numpy"), default="auto", help="compiled path or its numpy twin"
    )
    r.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    r.add_argument("--quiet", action="store_true", help="print nothing on success")
    r.add_argument("--verbose", action="store_true", help="let the global planner's (OMPL's) log lines through")
    e = sub.add_parser(
        "example", help="write a built-in scenario as YAML", epilog=EXAMPLES["example"], formatter_class=fmt
    )
    e.add_argument("name")
    e.add_argument("-o", "--output", metavar="FILE", help="file to write (default: stdout)")
    sub.add_parser("list", help="list the built-in scenarios", epilog=EXAMPLES["list"], formatter_class=fmt)
    sub.add_parser("schema", help="print the scenario JSON Schema", epilog=EXAMPLES["schema"], formatter_class=fmt)
    g = sub.add_parser(
        "plot-gains",
        help="plot the gains of eqs. 8-9 (paper Fig. 6)",
        epilog=EXAMPLES["plot-gains"],
        formatter_class=fmt,
    )
    g.add_argument("-o", "--output", metavar="FILE.png", default="gains.png")
    g.add_argument("--critical", type=float, default=0.025, help="r_c (m)")
    g.add_argument("--range", type=float, default=0.05, help="r_0 (m)")
    g.add_argument("--collision", type=float, default=0.005, help="r_s (m)")
    g.add_argument("--gain", type=float, default=2.0, help="k_2")
    b = sub.add_parser(
        "bench", help="evaluation sweep over randomised scene families", epilog=EXAMPLES["bench"], formatter_class=fmt
    )
    b.add_argument("--suite", choices=("smoke", "full"), default="smoke")
    b.add_argument("--out", metavar="DIR", default="out/bench")
    b.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores)")
    b.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster (tcp://HOST:PORT)")
    b.add_argument("--seeds", type=int, default=None, help="scenes per family (default: the suite's)")
    b.add_argument("--families", default=None, help="comma-separated subset of the families")
    return p


class _Progress:
    """A one-line progress display on stderr (only when stderr is a terminal)."""

    def __init__(self, name: str):
        import time

        self.name, self.t0, self.last, self._time = name, time.perf_counter(), 0.0, time.perf_counter
        self.shown = False

    def __call__(self, step: int, target: int, n: int) -> None:
        now = self._time()
        if now - self.t0 < 1.0 or now - self.last < 0.1:
            return
        self.last, self.shown = now, True
        width = 30
        done = int(width * target / max(n, 1))
        sys.stderr.write(f"\r{self.name} [{'#' * done}{'.' * (width - done)}] target {target + 1}/{n}, step {step}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\r" + " " * 79 + "\r")
            sys.stderr.flush()


def _bad(msg: str) -> int:
    sys.stderr.write(f"contarm: error: {msg}\n")
    return 2


def _run(args) -> int:
    from .io import write_outputs
    from .planning import plan
    from .scenarios import ScenarioError, load_scenario

    if args.plot and Path(args.plot).suffix.lower() != ".png":
        return _bad(f"--plot: expected a .png file, got {args.plot!r}")
    if args.animate and Path(args.animate).suffix.lower() not in (".gif", ".mp4"):
        return _bad(f"--animate: expected a .gif or .mp4 file, got {args.animate!r}")
    if args.html and Path(args.html).suffix.lower() != ".html":
        return _bad(f"--html: expected a .html file, got {args.html!r}")
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        return _bad(f"--out: expected a directory, got the file {args.out!r}")
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as e:
        return _bad(str(e))
    import warnings

    from .planning import OmplMissing

    bar = _Progress(sc.name) if (sys.stderr.isatty() and not args.quiet and not args.json) else None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            res = plan(sc, progress=bar, backend=args.backend, log_ompl=args.verbose)
    except OmplMissing as e:
        return _bad(f"{args.scenario}: planning.mode: global: {e}")
    finally:
        if bar is not None:
            bar.close()
    for w in caught:
        sys.stderr.write(f"contarm: warning: {w.message}\n")
    if args.out:
        write_outputs(res, args.out, sc.arm)
    if args.plot:
        from .viz import plot_result

        plot_result(res, sc, args.plot)
    if args.animate:
        from .viz import animate_result

        animate_result(res, sc, args.animate)
    if args.html:
        from .viz import write_html

        write_html(res, sc, args.html)
    summary = res.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet or not res.success:
        mc = summary["min_clearance"]
        mc_s = "n/a (no obstacles)" if mc is None else f"{mc * 1000:.1f} mm"
        print(
            f"{sc.name}: {'success' if res.success else 'FAILED'} - {res.reached}/{len(sc.targets)} targets, "
            f"min clearance {mc_s}, {res.restarts} restarts, "
            + (
                f"{res.global_plans} global plans ({res.planning_time:.2f} s), "
                if summary["planning"] != "reactive"
                else ""
            )
            + f"{res.steps} steps, "
            f"{summary['sim_time']:.2f} s simulated in {res.wall_time:.2f} s"
        )
        if not res.success:
            print(f"  {res.message}")
    return 0 if res.success else 1


def main(argv=None) -> int:
    args = _build().parse_args(argv)
    if args.command == "list":
        from .scenarios import BUILTIN, example_dict

        for name in BUILTIN:
            print(f"{name}\t{example_dict(name).get('description', '')}")
        return 0
    if args.command == "schema":
        from .scenarios import SCENARIO_SCHEMA

        print(json.dumps(SCENARIO_SCHEMA, indent=2))
        return 0
    if args.command == "bench":
        from .evaluation import FAMILIES, run_tasks, tasks_for, write_results

        fams = FAMILIES if not args.families else tuple(f.strip() for f in args.families.split(","))
        bad = [f for f in fams if f not in FAMILIES]
        if bad:
            return _bad(f"--families: expected names among {', '.join(FAMILIES)}, got {bad[0]!r}")
        if args.workers is not None and args.workers < 1:
            return _bad(f"--workers: expected >= 1, got {args.workers}")
        if args.seeds is not None and args.seeds < 1:
            return _bad(f"--seeds: expected >= 1, got {args.seeds}")
        if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            return _bad(f"--scheduler: expected an address like tcp://HOST:PORT, got {args.scheduler!r}")
        from .planning import ompl_available

        if "traps" in fams and not ompl_available():  # trap scenes are accepted by the global planner
            if args.families:
                return _bad("--families: traps needs OMPL (pip install 'contarm[plan]')")
            fams = tuple(f for f in fams if f != "traps")
            sys.stderr.write("contarm: warning: OMPL is not installed (pip install 'contarm[plan]'): no traps family\n")
        tasks = tasks_for(args.suite, fams, args.seeds)
        try:
            rows = run_tasks(tasks, args.workers, args.scheduler)
        except OSError as e:
            return _bad(f"--scheduler: cannot reach {args.scheduler}: {e}")
        summary = write_results(rows, args.out)
        from .evaluation import markdown

        print(markdown(summary), end="")
        print(f"{len(rows)} runs; results in {args.out}/")
        return 0
    if args.command == "plot-gains":
        if Path(args.output).suffix.lower() != ".png":
            return _bad(f"--output: expected a .png file, got {args.output!r}")
        if not (0 <= args.collision < args.critical < args.range):
            return _bad(
                f"expected 0 <= --collision < --critical < --range, got {args.collision}, {args.critical}, {args.range}"
            )
        from .viz import plot_gains

        plot_gains(args.output, args.critical, args.range, args.collision, args.gain)
        return 0
    if args.command == "example":
        from .scenarios import BUILTIN, dump_yaml, example_dict

        if args.name not in BUILTIN:
            return _bad(f"unknown built-in scenario {args.name!r} (expected one of {', '.join(BUILTIN)})")
        text = dump_yaml(example_dict(args.name))
        if args.output:
            from .io import _atomic_write

            _atomic_write(Path(args.output), lambda f: f.write(text))
        else:
            sys.stdout.write(text)
        return 0
    return _run(args)


if __name__ == "__main__":
    raise SystemExit(main())
