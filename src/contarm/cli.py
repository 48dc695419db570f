"""The ``contarm`` command line (SPEC section 5).

Exit status: 0 success; 1 the plan failed (a target not reached, or a
collision); 2 bad input (unreadable or invalid file, bad option, an output path
that cannot be written), one line naming the file and the field, and nothing
written; 3 an internal error (a defect), one line ``internal error: ...``, the
traceback only with ``--debug``; 130 interrupted (Ctrl-C), one line, the
outputs as they were before the run.  Every output path is checked before any
planning, and every output is staged and put in place together
(:class:`contarm.io.OutputSet`).  A closed pipe on stdout ends the output quietly.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import re
import sys
import unicodedata
from pathlib import Path

EXAMPLES = {
    "run": "example:\n  contarm run paper-tube --out out/tube --plot out/tube.png\n  contarm run my-scene.yaml --json",
    "example": "example:\n  contarm example paper-tube -o tube.yaml",
    "list": "example:\n  contarm list",
    "schema": "example:\n  contarm schema > contarm-scenario.schema.json",
    "plot-gains": "example:\n  contarm plot-gains -o gains.png --critical 0.025 --range 0.05",
    "bench": "example:\n  contarm bench --suite smoke --out out/bench\n  contarm bench --suite full --workers 2 --out out/full\n"
    "  contarm bench --scheduler tcp://127.0.0.1:8786 --out out/dask\n\n"
    "DIR gets results.csv, summary.json, summary.md, success_rate.png and clearance.png\n"
    "(the columns and fields are explained in docs/outputs.md).",
}
EXAMPLES["run"] += (
    "\n\n--out DIR gets summary.json, trajectory.csv and trajectory.npz (docs/outputs.md);\n"
    "the folder is replaced as a whole. Exit status: 0 success, 1 the plan failed,\n"
    "2 bad input, 3 internal error, 130 interrupted."
)
EXAMPLES["replay"] = (
    "example:\n  contarm run paper-tube --log run.csv\n  contarm replay run.csv\n"
    "  contarm replay run.csv --set controller.critical_distance=0.03\n\n"
    "Re-runs contarm.Controller on the recorded readings and reports the largest difference from the\n"
    "recorded qdot (0 when nothing is changed; the log format is in docs/controller.md)."
)
SET_HELP = (
    "change a setting, e.g. controller.repel_gain=3 (sensing.*, controller.* or planning.*; the value is "
    "read as YAML and validated like a scenario file); repeatable"
)
MAX_SEEDS = 10000


def _setting(text: str):
    """``SECTION.KEY=VALUE`` -> ``(section, key, value)`` (the value parsed as YAML)."""
    key, eq, value = text.partition("=")
    section, dot, name = key.strip().partition(".")
    if not eq or not dot or not name or section not in ("sensing", "controller", "planning") or "." in name:
        raise argparse.ArgumentTypeError(
            f"expected SECTION.KEY=VALUE with SECTION sensing, controller or planning, got {text!r}"
        )
    import yaml

    from ._input import InputError, yaml_value

    try:
        v = yaml_value(value) if value.strip() else None
    except yaml.YAMLError:
        raise argparse.ArgumentTypeError(f"{key}: expected a YAML value, got {value!r}") from None
    except InputError as e:  # the limits of scenario files (depth, aliases, duplicate keys...)
        if "not valid YAML" in str(e):  # (its line:column would be of a one-line value)
            raise argparse.ArgumentTypeError(f"{key}: expected a YAML value, got {value!r}") from None
        raise argparse.ArgumentTypeError(f"{key}: {e}") from None
    return section, name, v


def _apply_sets(sets, blocks: dict) -> dict:
    """The ``sensing``/``controller``/``planning`` blocks with the ``--set`` changes."""
    out = {k: dict(v or {}) for k, v in blocks.items()}
    for section, name, v in sets:
        out.setdefault(section, {})[name] = v
    return out


def _set_error(sets, e) -> str:
    """A validation error of settings changed by ``--set``, naming the option and the key."""
    path = getattr(e, "path", "")
    reason = str(getattr(e, "reason", e))

    from .scenarios._scenario import _short

    def blame(section, name, v):  # (the value as YAML spells it: null, true; not Python's None, True)
        return f"--set {section}.{name}={_short(v)}: {reason}"

    # the last --set of a key is the one applied: the key itself, or a value below it
    for section, name, v in reversed(sets):
        key = f"{section}.{name}"
        if path == key:
            return blame(section, name, v)
        if path.startswith((f"{key}.", f"{key}[")):  # a value below it: which one
            return f"--set {key}={_short(v)}: {path}: {reason}"
    unknown = re.match(r"unknown key '([^']*)'", reason)  # (its path is the section's)
    for section, name, v in reversed(sets):
        if unknown and path == section and name == unknown.group(1):
            return blame(section, name, v)
    for section, name, v in reversed(sets):  # a check across fields (d_i > d_s) names both
        if re.search(rf"\b{re.escape(name)}\b", reason.split(" (expected ")[0]):
            return blame(section, name, v)
    for section, name, v in reversed(sets):
        if path == section:
            return blame(section, name, v)
    return f"--set: {e}"


MAX_WORKERS = 256


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # bad option: exit 2 with one line
        sys.stderr.write(f"contarm: error: {_one_line(message)}\n")
        raise SystemExit(2)

    def _print_message(self, message, file=None):
        # --help and --version on stdout: argparse drops a failed write and exits 0; through
        # _print a stdout that cannot be written is an OSError (the one-line error, exit 2)
        if message and (file is None or file is sys.stdout):  # (None: argparse's sys.stdout, closed)
            _print(message, end="")
        else:
            super()._print_message(message, file)


def _path(text: str) -> str:
    """A file or folder argument: not empty (an empty one would silently be no output at all)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a path, got {text!r}")
    return text


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def _build() -> argparse.ArgumentParser:
    from . import __version__

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of an internal error"
    )
    p = _Parser(
        prog="contarm",
        description="Kinematics and reactive path planning of multisection continuum arms.",
        epilog="Exit status: 0 success, 1 the plan failed, 2 bad input, 3 internal error, 130 interrupted.\n"
        "Each command's --help shows an example.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"contarm {__version__}")
    p.add_argument("--debug", action="store_true", help="show the traceback of an internal error")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    fmt = argparse.RawDescriptionHelpFormatter
    r = sub.add_parser("run", help="plan a scenario", epilog=EXAMPLES["run"], formatter_class=fmt, parents=[common])
    r.add_argument("scenario", type=_path, help="a scenario YAML file or a built-in name (see `contarm list`)")
    r.add_argument(
        "--out",
        metavar="DIR",
        type=_path,
        help="write summary.json, trajectory.csv and trajectory.npz into DIR (replaced as a whole)",
    )
    r.add_argument("--plot", metavar="FILE.png", type=_path, help="write a picture of the plan")
    r.add_argument("--animate", metavar="FILE.gif|.mp4", type=_path, help="write an animation of the plan")
    r.add_argument("--html", metavar="FILE.html", type=_path, help="write a self-contained interactive 3-D viewer")
    r.add_argument(
        "--backend", choices=("auto", "numba", "numpy"), default="auto", help="compiled path or its numpy twin"
    )
    r.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    r.add_argument("--quiet", action="store_true", help="print nothing on success")
    r.add_argument("--verbose", action="store_true", help="let the global planner's (OMPL's) log lines through")
    r.add_argument(
        "--log",
        metavar="FILE.csv",
        type=_path,
        help="record every control tick (t, q, target, the band readings, qdot) for `contarm replay` "
        "(band sensing; the run then steps contarm.Controller from Python)",
    )
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=_setting, help=SET_HELP)
    rp = sub.add_parser(
        "replay",
        help="re-run the controller on a recorded log",
        epilog=EXAMPLES["replay"],
        formatter_class=fmt,
        parents=[common],
    )
    rp.add_argument("log", metavar="FILE.csv", type=_path, help="a log written by `contarm run --log`")
    rp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=_setting, help=SET_HELP)
    rp.add_argument(
        "--backend", choices=("auto", "numba", "numpy"), default="auto", help="compiled path or its numpy twin"
    )
    rp.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    e = sub.add_parser(
        "example", help="write a built-in scenario as YAML", epilog=EXAMPLES["example"], formatter_class=fmt,
        parents=[common],
    )  # fmt: skip
    e.add_argument("name")
    e.add_argument(
        "-o", "--output", metavar="FILE", type=_path,
        help="file to write (default: stdout); a scenario's data files (mesh-airway's STL) are copied beside it",
    )  # fmt: skip
    e.add_argument("--force", action="store_true", help="replace files that exist (default: refuse)")
    sub.add_parser(
        "list", help="list the built-in scenarios", epilog=EXAMPLES["list"], formatter_class=fmt, parents=[common]
    )
    sub.add_parser(
        "schema", help="print the scenario JSON Schema (with every limit)", epilog=EXAMPLES["schema"],
        formatter_class=fmt, parents=[common],
    )  # fmt: skip
    g = sub.add_parser(
        "plot-gains",
        help="plot the gains of eqs. 8-9 (paper Fig. 6)",
        epilog=EXAMPLES["plot-gains"],
        formatter_class=fmt,
        parents=[common],
    )
    g.add_argument("-o", "--output", metavar="FILE.png", type=_path, default="gains.png")
    g.add_argument("--critical", type=_finite, default=0.025, help="r_c (m)")
    g.add_argument("--range", type=_finite, default=0.05, help="r_0 (m)")
    g.add_argument("--collision", type=_finite, default=0.005, help="r_s (m)")
    g.add_argument("--gain", type=_finite, default=2.0, help="k_2 (>= 0)")
    b = sub.add_parser(
        "bench", help="evaluation sweep over randomised scene families", epilog=EXAMPLES["bench"], formatter_class=fmt,
        parents=[common],
    )  # fmt: skip
    b.add_argument("--suite", choices=("smoke", "full"), default="smoke")
    b.add_argument("--out", metavar="DIR", type=_path, default="out/bench")
    b.add_argument(
        "--workers", type=int, default=None, help=f"local worker processes, 1-{MAX_WORKERS} (default: the cores)"
    )
    b.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster (tcp://HOST:PORT)")
    b.add_argument("--seeds", type=int, default=None, help=f"scenes per family, 1-{MAX_SEEDS} (default: the suite's)")
    b.add_argument("--families", default=None, help="comma-separated subset of the families")
    b.add_argument("--variants", default=None, help="comma-separated subset of the suite's planner variants")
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
        sys.stderr.write(
            f"\r{_shown(self.name)} [{'#' * done}{'.' * (width - done)}] target {target + 1}/{n}, step {step}"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\r" + " " * 79 + "\r")
            sys.stderr.flush()


#: Unicode categories a terminal acts on or does not show (controls, ESC and CR among them;
#: formatting: zero-width and bidirectional marks; line and paragraph separators), shown escaped
#: in every line contarm writes about a name or a path: a file name with an ESC could otherwise
#: recolour or rewrite the user's terminal, a CR overwrite the line, a right-to-left mark reorder it
_HIDDEN = frozenset({"Cc", "Cf", "Zl", "Zp", "Cs", "Co", "Cn"})


def _escaped(ch: str) -> str:
    o = ord(ch)
    if ch in "\t\n\r":
        return {"\t": "\\t", "\n": "\\n", "\r": "\\r"}[ch]
    return f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}"


def _shown(text, keep: str = "") -> str:
    """``text`` with every character of the :data:`_HIDDEN` categories but those in ``keep``
    escaped (``\\x1b``, ``\\r``, ``\\u202e``)."""
    text = str(text)
    if text.isprintable():  # (the common case: nothing to escape)
        return text
    return "".join(
        _escaped(c) if c != " " and c not in keep and unicodedata.category(c) in _HIDDEN else c for c in text
    )


def _one_line(msg: str) -> str:
    """A message on one line: terminal codes escaped (a CR or a TAB in a name too), then the line
    breaks of a multi-line reason and runs of spaces one space."""
    return " ".join(_shown(msg, keep="\n").split())


def _name(name: str) -> str:
    """A scenario's name on its result line: quoted when white space at its ends or inside it
    would otherwise be lost (``'  tube'``), terminal codes escaped."""
    return _shown(name if name == " ".join(name.split()) else repr(name))


def _bad(msg: str) -> int:
    msg = _one_line(msg)
    if len(msg) > 600:  # a very long path or value: keep both ends (the file, and the reason)
        msg = msg[:200] + " ... " + msg[-400:]
    sys.stderr.write(f"contarm: error: {msg}\n")
    return 2


def _silence_stdout() -> None:
    """After a closed pipe (or a failed write): send the rest of stdout (and the interpreter's
    final flush) nowhere."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives until exit


def _print(text: str = "", end: str = "\n") -> None:
    """Write to stdout; a reader that has gone away (``| head``) ends the output quietly; a
    stdout that cannot be written (closed, ``>&-``; a full disk, ``> /dev/full``) is an
    ``OSError`` naming it (the command's one-line error, exit 2)."""
    if sys.stdout is None:  # started with stdout closed
        raise OSError(errno.EBADF, "it is closed", "stdout")
    try:
        sys.stdout.write(text + end)
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
    except OSError as e:
        _silence_stdout()  # (what is left in its buffer would fail again at exit)
        raise OSError(e.errno, e.strerror or str(e), "stdout") from None


def _say_interrupted(terminated: bool) -> None:
    """``contarm: interrupted`` on a line of its own: on a terminal a progress display (the plan's
    bar, an animation's frame count, possibly written by the picture worker) may be mid-line."""
    try:
        clear = "\r" + " " * 79 + "\r" if sys.stderr.isatty() else ""
    except (AttributeError, ValueError, OSError):
        clear = ""
    sys.stderr.write(f"{clear}contarm: interrupted{' (terminated)' if terminated else ''}\n")


class _FrameProgress:
    """``writing FILE: frame i/n`` on stderr while an animation is written (terminals only)."""

    def __init__(self, path) -> None:
        self.path = path

    def __call__(self, i: int, n: int) -> None:
        sys.stderr.write(f"\rwriting {_shown(self.path)}: frame {i}/{n}")
        if i >= n:
            sys.stderr.write("\r" + " " * 79 + "\r")
        sys.stderr.flush()


def _overlap(a: Path, b: Path) -> bool:
    """Whether two output paths are one, or one lies inside the other, once symlinks are resolved
    (``link/x.png`` with ``link -> o`` lies inside ``--out o``)."""
    ra, rb = Path(os.path.realpath(a)), Path(os.path.realpath(b))
    return ra == rb or ra in rb.parents or rb in ra.parents


def _scenario_file(sc) -> Path | None:
    """The file a scenario was read from; None for a built-in (its ``source`` is its name)."""
    if not sc.source or not os.path.lexists(sc.source):
        return None
    return Path(sc.source)


def _input_files(sc) -> list[Path]:
    """The files a scenario was read from: its own, and its points and mesh files."""
    source = _scenario_file(sc)
    base = source.parent if source else Path.cwd()
    out = [source] if source else []
    for ob in sc.obstacles:
        src = getattr(ob, "source", None)
        f = src.get("file") if isinstance(src, dict) else src
        if isinstance(f, str) and f:
            out.append(Path(f) if Path(f).is_absolute() else base / f)
    return out


def _output_over_input(sc, out, files, args) -> str:
    """The error when an output (``--out``, a picture, ``--log``) would replace, or lie in a folder
    replaced with, a file the scenario was read from; empty when none does."""
    outputs = [("--out", args.out, out)] if out is not None else []
    outputs += [(f"--{opt}", getattr(args, opt), p) for opt, p in files.items()]
    if args.log:
        outputs.append(("--log", args.log, Path(os.path.abspath(args.log))))
    for f in _input_files(sc):
        for opt, given, p in outputs:
            if _overlap(Path(p), f):
                return f"{opt}: {given} would overwrite {f}, which the scenario is read from"
    return ""


def _check_run_outputs(args):
    """Every output path of ``run``, validated before anything is planned."""
    from .io import OUTPUT_NAMES, OutputPathError, check_output_dir, check_output_file

    if args.plot and Path(args.plot).suffix.lower() != ".png":
        raise OutputPathError(f"--plot: expected a .png file, got {args.plot!r}")
    if args.animate and Path(args.animate).suffix.lower() not in (".gif", ".mp4"):
        raise OutputPathError(f"--animate: expected a .gif or .mp4 file, got {args.animate!r}")
    if args.html and Path(args.html).suffix.lower() != ".html":
        raise OutputPathError(f"--html: expected a .html file, got {args.html!r}")
    if args.animate and Path(args.animate).suffix.lower() == ".mp4":
        from .viz._plot import mp4_available

        if not mp4_available():
            raise OutputPathError("--animate: writing .mp4 needs ffmpeg (pip install imageio-ffmpeg), or use .gif")
    out = check_output_dir(args.out, "--out", OUTPUT_NAMES) if args.out else None
    files = {}
    for opt in ("plot", "animate", "html"):
        value = getattr(args, opt)
        if not value:
            continue
        p = check_output_file(value, f"--{opt}")
        if out is not None and _overlap(p, out):
            raise OutputPathError(f"--{opt}: {value} lies inside --out {args.out}, which is replaced as a whole")
        if any(_overlap(p, other) for other in files.values()):
            raise OutputPathError(f"--{opt}: {value} is also given to another option (or lies inside it)")
        files[opt] = p
    return out, files


def _run(args) -> int:
    from . import planning  # noqa: F401 - before the picture worker's fork: it unpickles a PlanResult
    from .scenarios import load_scenario
    from .scenarios._semantic import reach_warnings

    out, files = _check_run_outputs(args)
    if args.backend == "numba":
        from . import _fast

        if not _fast.available():
            return _bad("--backend numba: numba does not import (pip install 'contarm[fast]'), or use --backend numpy")
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = load_scenario(args.scenario)
        if args.set:
            from .scenarios import ScenarioError

            b = _apply_sets(args.set, {"sensing": {}, "controller": {}, "planning": {}})
            try:
                sc = sc.with_settings(b["sensing"], b["controller"], b["planning"])
            except ScenarioError as e:
                return _bad(_set_error(args.set, e))
    log_file = None
    if args.log:
        from .io import check_output_file

        if sc.sensing["mode"] != "bands":
            return _bad(f"--log: expected a scenario with band sensing (sensing.mode: bands), got {sc.sensing['mode']}")
        log_file = check_output_file(args.log, "--log")
        if any(_overlap(log_file, other) for other in files.values()) or (out is not None and _overlap(log_file, out)):
            return _bad(f"--log: {args.log} is also another output (or lies inside --out)")
        source = _scenario_file(sc)
        if source and _overlap(log_file, source):
            return _bad(f"--log: {args.log} is the scenario file itself")
    clash = _output_over_input(sc, out, files, args)
    if clash:
        return _bad(clash)
    if not args.quiet:
        for w in [str(c.message) for c in caught if not issubclass(c.category, RuntimeWarning)] + reach_warnings(sc):
            sys.stderr.write(f"contarm: warning: {_one_line(f'{sc.source or sc.name}: {w}')}\n")
    backend = args.backend
    if backend != "numpy":
        from . import _fast

        if _fast.available():
            from ._fast import warm

            warm.notice_compiles()
            how = os.environ.get("CONTARM_WARMUP", "background")
            if backend == "auto" and how != "inline" and not warm.is_warm():
                # an empty compile cache: plan this run on the numpy twin while a background
                # process fills the cache (contarm._fast.warm); later runs are compiled
                started = how != "off" and warm.start_background_warmup()
                where = "started in the background" if started else "not started (CONTARM_WARMUP=off)"
                if how != "off" and not started:
                    where = "already running in the background"
                if not args.quiet:
                    sys.stderr.write(
                        f"{warm.NOTICE}: {where}; this run uses the numpy twin (the same plan), later runs the "
                        "compiled path\n"
                    )
                backend = "numpy"
    tty = sys.stderr.isatty() and not args.quiet and not args.json
    # the pictures are drawn by a process forked now, which imports matplotlib while this one plans
    from .viz._background import picture_worker

    worker = picture_worker(sc, [k for k in ("plot", "animate", "html") if k in files])
    try:
        return _plan_and_write(args, sc, backend, files, out, log_file, tty, worker)
    finally:
        if worker is not None:
            worker.close()


def _plan_and_write(args, sc, backend, files, out, log_file, tty, worker) -> int:
    """The rest of ``run``: plan, write the outputs and pictures (by ``worker`` when there is one),
    print the summary."""
    import warnings

    from .io import OutputSet, write_outputs
    from .planning import OmplMissing, plan

    bar = _Progress(sc.name) if tty else None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            log = None
            if log_file is not None:
                from .io import ControlLog
                from .planning import Controller

                shape = Controller.from_scenario(sc, "numpy").readings_shape
                log = ControlLog(_controller_settings(sc), sc.arm.joint_names, shape)
            res = plan(sc, progress=bar, backend=backend, log_ompl=args.verbose,
                       record=None if log is None else log.add)  # fmt: skip
    except OmplMissing as e:
        return _bad(f"{sc.source or sc.name}: planning.mode: global: {e}")
    finally:
        if bar is not None:
            bar.close()
    for w in caught:  # the planner's own notices (no OMPL: hybrid runs reactive), even when quiet
        if not issubclass(w.category, RuntimeWarning):
            sys.stderr.write(f"contarm: warning: {_one_line(str(w.message))}\n")
    if res.settings.get("backend") == "numba" and backend != "numpy":
        from ._fast import warm

        if not warm.is_warm():
            warm.mark_warm()
    with OutputSet() as staged:
        if out is not None:
            with _naming(args.out):
                write_outputs(res, staged.folder(out), sc.arm)
        jobs = []
        if "plot" in files:
            jobs.append(("plot", staged.file(files["plot"]), {}))
        if "animate" in files:
            progress = _FrameProgress(args.animate) if tty else None
            jobs.append(("animate", staged.file(files["animate"]), {"progress": progress}))
        if "html" in files:
            jobs.append(("html", staged.file(files["html"]), {}))
        if worker is not None:
            worker.draw(res, jobs)
        else:
            from .viz._background import draw_jobs

            draw_jobs(res, sc, jobs)
        if log is not None:
            with _naming(args.log):
                log.write(staged.file(log_file))
    summary = res.summary()
    try:
        _report_run(args, sc, res, summary)
    except OSError as e:  # stdout: the outputs are in place; a failed plan keeps its status 1
        if res.success:
            raise
        _bad(f"cannot write stdout: {e.strerror or e}")
    return 0 if res.success else 1


@contextlib.contextmanager
def _naming(given):
    """An ``OSError`` of a write that does not say which file (a full disk, from numpy or the
    CSV writer) is given the output's name."""
    try:
        yield
    except OSError as e:
        if e.filename or isinstance(e, BrokenPipeError):
            raise
        raise OSError(e.errno, e.strerror or str(e), str(given)) from None


def _report_run(args, sc, res, summary) -> None:
    """The run's line (or its JSON summary) on stdout."""
    from .io import dumps_json

    if args.json:
        _print(dumps_json(summary), end="")
    elif not args.quiet or not res.success:
        mc = summary["min_clearance"]
        mc_s = "n/a (no obstacles)" if mc is None else f"{mc * 1000:.1f} mm"
        _print(
            f"{_name(sc.name)}: {'success' if res.success else 'FAILED'} - {res.reached}/{len(sc.targets)} "
            f"targets, min clearance {mc_s}, {res.restarts} restart{'' if res.restarts == 1 else 's'}, "
            + (
                f"{res.global_plans} global plan{'' if res.global_plans == 1 else 's'} ({res.planning_time:.2f} s), "
                if summary["planning"] != "reactive"
                else ""
            )
            + f"{res.steps} steps, "
            f"{summary['sim_time']:.2f} s simulated in {res.wall_time:.2f} s"
        )
        if not res.success:
            _print(f"  {_one_line(res.message)}")


def _controller_settings(sc) -> dict:
    """What a control log keeps of a scenario: what :class:`contarm.Controller` is made from."""
    return {
        "scenario": sc.name,
        "arm": sc.arm.to_dict(),
        "sensing": dict(sc.sensing),
        "controller": dict(sc.controller),
        "planning": dict(sc.planning),
        "attractors": [a.to_dict() for a in sc.attractors],
    }


#: replay refuses a logged pose outside the arm's joint box by more than this share of a joint's
#: range (a log of another arm, a corrupted column); the controller steers a pose just outside back in
LOG_BOX_SLACK = 0.01


def _bad_log_rows(data, cols, r0: int, r1: int, lower, upper) -> str:
    """What is wrong with a control log's rows (joints in columns ``2:2+dof`` with the box
    ``lower, upper``, ``readings`` in columns ``r0:r1``), or ""."""
    import numpy as np

    if len(data) == 0:
        return "expected at least one tick, got none"
    line = lambda i: f"line {i + 4}"  # noqa: E731 (two comment lines and the header first)
    ticks = data[:, 0]
    wrong = np.flatnonzero(ticks != np.arange(len(data)))
    if len(wrong):
        i = int(wrong[0])
        return f"{line(i)}: tick: expected {i} (ticks numbered from 0 in order), got {ticks[i]:g}"
    finite = np.ones(data.shape[1], dtype=bool)
    finite[r0:r1] = False  # readings: inf or NaN is "nothing in range"
    rows, cs = np.nonzero(~np.isfinite(data[:, finite]))
    if len(rows):
        c = int(np.flatnonzero(finite)[cs[0]])
        return f"{line(int(rows[0]))}: {cols[c]}: expected a finite number, got {data[rows[0], c]}"
    back = np.flatnonzero(np.diff(data[:, 1]) <= 0)
    if len(back):
        i = int(back[0]) + 1
        return f"{line(i)}: t: expected more than {data[i - 1, 1]:g} (increasing), got {data[i, 1]:g}"
    slack = LOG_BOX_SLACK * (upper - lower) + 1e-9  # (and rounding, for a joint without range)
    q = data[:, 2 : 2 + len(lower)]
    rows, cs = np.nonzero((q < lower - slack) | (q > upper + slack))
    if len(rows):
        j = int(cs[0])
        return (
            f"{line(int(rows[0]))}: {cols[2 + j]}: expected a value within the arm's limits [{lower[j]:.10g}, "
            f"{upper[j]:.10g}] (or {100 * LOG_BOX_SLACK:g} % of that range beyond them), got {q[rows[0], j]:.10g}"
        )
    rows, cs = np.nonzero(data[:, r0:r1] < 0)
    if len(rows):
        c = r0 + int(cs[0])
        return f"{line(int(rows[0]))}: {cols[c]}: expected a distance >= 0 (or inf/nan), got {data[rows[0], c]:g}"
    return ""


def _replay(args) -> int:
    import numpy as np

    from ._input import InputError
    from .io import control_log_columns, dumps_json, read_control_log
    from .kinematics import Arm
    from .planning import Controller
    from .scenarios import ScenarioError

    settings, cols, data = read_control_log(args.log)
    try:
        arm = Arm.from_dict(settings["arm"])
        blocks = {k: settings[k] for k in ("sensing", "controller", "planning")}
        attractors = settings.get("attractors") or None
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(
            f"{args.log}: line 2: expected the settings of arm, sensing, controller, planning, got: {e}"
        ) from None
    changed = _apply_sets(args.set, blocks)
    backend = args.backend
    if backend == "auto":
        from . import _fast

        if _fast.available():
            from ._fast import warm

            if not warm.is_warm():  # as `run` does: no minutes of compiling for a replay
                backend = "numpy"
    try:
        ctl = Controller(arm, changed["sensing"], changed["controller"], changed["planning"], attractors, backend)
    except ScenarioError as e:
        if args.set:
            return _bad(_set_error(args.set, e))
        raise InputError(f"{args.log}: line 2: {e}") from None
    if ctl.mode != "bands":
        return _bad(f"{args.log}: expected band sensing (sensing.mode: bands), got {ctl.mode}")
    expect = control_log_columns(arm.joint_names, ctl.readings_shape)
    if cols != expect:
        shaped = [f"{sec}.{name}={v!r}" for sec, name, v in args.set if sec == "sensing"]
        as_recorded = False  # the log has the recorded sensing's columns: the change is the --set's
        if shaped and len(cols) != len(expect):
            try:
                rec = Controller(arm, blocks["sensing"], blocks["controller"], blocks["planning"], attractors, "numpy")
                as_recorded = cols == control_log_columns(arm.joint_names, rec.readings_shape)
            except (ScenarioError, ValueError):
                pass
        if as_recorded:
            return _bad(
                f"--set {shaped[-1]}: the log's readings have {len(cols)} columns in all, the changed "
                f"sensing expects {len(expect)} ({ctl.readings_shape[0]} bands x {ctl.readings_shape[1]} sensors); "
                "replay can change the control settings, not the sensors that recorded the readings"
            )
        if len(cols) == len(expect):
            i = next(i for i, (a, b) in enumerate(zip(cols, expect, strict=True)) if a != b)
            return _bad(f"{args.log}: line 3: expected column {i + 1} {expect[i]!r}, got {cols[i][:60]!r}")
        return _bad(
            f"{args.log}: line 3: expected {len(expect)} columns for {ctl.readings_shape[0]} bands x "
            f"{ctl.readings_shape[1]} sensors ({','.join(expect[:4])},...), got {len(cols)}"
        )
    dof, nb, ns = arm.dof, *ctl.readings_shape
    bad = _bad_log_rows(data, cols, 5 + dof, 5 + dof + nb * ns, arm.lower, arm.upper)
    if bad:
        return _bad(f"{args.log}: {bad}")
    t, q = data[:, 1], data[:, 2 : 2 + dof]
    target = data[:, 2 + dof : 5 + dof]
    readings = data[:, 5 + dof : 5 + dof + nb * ns].reshape(-1, nb, ns)
    recorded = data[:, 5 + dof + nb * ns :]
    worst, at_tick, at_joint = 0.0, 0, 0
    qd = np.empty(dof)
    for i in range(len(data)):
        ctl.step(q[i], readings[i], target[i], t[i], out=qd)
        diff = np.abs(qd - recorded[i])
        j = int(np.argmax(diff))
        if diff[j] > worst:
            worst, at_tick, at_joint = float(diff[j]), i, j
    report = {
        "log": str(args.log),
        "ticks": len(data),
        "max_abs_diff": worst,
        "tick": at_tick if worst > 0 else None,  # (no difference: no tick, no joint)
        "joint": arm.joint_names[at_joint] if worst > 0 else None,
        "backend": ctl.backend,
        "set": [f"{a}.{b}={v!r}" for a, b, v in args.set],
    }
    if args.json:
        _print(dumps_json(report), end="")
    else:
        sets = _shown(f" with {', '.join(report['set'])}") if args.set else ""
        where = f"at tick {at_tick} ({report['joint']})" if worst > 0 else "(the recorded commands, to the bit)"
        _print(
            f"{_shown(args.log)}: {len(data)} tick{'' if len(data) == 1 else 's'} replayed{sets} ({ctl.backend}); largest |qdot - recorded| "
            f"{worst:.3g} {where}"
        )
    return 0


def _twice(names) -> str:
    """The first (in order) of ``names`` given more than once, or ""."""
    return next((n for i, n in enumerate(names) if n in names[:i]), "")


def _bench(args) -> int:
    from .evaluation import FAMILIES, run_tasks, tasks_for, write_results
    from .io import OutputSet, check_output_dir

    fams = FAMILIES if args.families is None else tuple(f.strip() for f in args.families.split(","))
    bad = [f for f in fams if f not in FAMILIES]
    if bad:
        got = f"{bad[0]!r}" + (f" in {args.families!r}" if args.families and bad[0] != args.families else "")
        return _bad(f"--families: expected names among {', '.join(FAMILIES)}, got {got}")
    if _twice(fams):
        return _bad(f"--families: expected each family once, got {_twice(fams)!r} more than once")
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        return _bad(f"--workers: expected 1 to {MAX_WORKERS}, got {args.workers}")
    if args.seeds is not None and not 1 <= args.seeds <= MAX_SEEDS:
        return _bad(f"--seeds: expected 1 to {MAX_SEEDS}, got {args.seeds}")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        return _bad(f"--scheduler: expected an address like tcp://HOST:PORT, got {args.scheduler!r}")
    from .planning import ompl_available

    if "traps" in fams and not ompl_available():  # trap scenes are accepted by the global planner
        if args.families is not None:
            return _bad("--families: traps needs OMPL (pip install 'contarm[plan]')")
        fams = tuple(f for f in fams if f != "traps")
        sys.stderr.write("contarm: warning: OMPL is not installed (pip install 'contarm[plan]'): no traps family\n")
    names = ("results.csv", "summary.json", "summary.md", "success_rate.png", "clearance.png")
    out = check_output_dir(args.out, "--out", names)
    from .evaluation import VARIANTS

    variants = None
    if args.variants is not None:
        variants = tuple(v.strip() for v in args.variants.split(","))
        bad = [v for v in variants if v not in VARIANTS]
        if bad:
            return _bad(f"--variants: expected names among {', '.join(VARIANTS)}, got {_one_line(bad[0])!r}")
        if _twice(variants):
            return _bad(f"--variants: expected each variant once, got {_twice(variants)!r} more than once")
    tasks = tasks_for(args.suite, fams, args.seeds, variants)
    try:
        rows = run_tasks(tasks, args.workers, args.scheduler)
    except OSError as e:
        if not args.scheduler:
            raise
        return _bad(f"--scheduler: cannot reach {args.scheduler}: {e}")
    with OutputSet() as staged:
        summary = write_results(rows, staged.folder(out))
    from .evaluation import markdown

    _print(markdown(summary), end="")
    _print(f"{len(rows)} runs; results in {_shown(args.out)}/")
    return 0


def _dispatch(args, parser) -> int:
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == "list":
        from .scenarios import BUILTIN, example_dict

        for name in BUILTIN:
            _print(f"{name}\t{example_dict(name).get('description', '')}")
        return 0
    if args.command == "schema":
        from .io import dumps_json
        from .scenarios import SCENARIO_SCHEMA

        _print(dumps_json(SCENARIO_SCHEMA), end="")
        return 0
    if args.command == "bench":
        return _bench(args)
    if args.command == "replay":
        return _replay(args)
    if args.command == "plot-gains":
        from .io import check_output_file

        if Path(args.output).suffix.lower() != ".png":
            return _bad(f"--output: expected a .png file, got {args.output!r}")
        if not (0 <= args.collision < args.critical < args.range):
            return _bad(
                f"expected 0 <= --collision < --critical < --range, got {args.collision}, {args.critical}, {args.range}"
            )
        if not 0 <= args.gain <= 1e6:
            return _bad(f"--gain: expected 0 to 1e6, got {args.gain}")
        if args.range > 100:
            return _bad(f"--range: expected at most 100 m, got {args.range}")
        check_output_file(args.output, "--output")
        from .viz import plot_gains

        plot_gains(args.output, args.critical, args.range, args.collision, args.gain)
        return 0
    if args.command == "example":
        from .io import OutputSet, check_output_file
        from .scenarios import BUILTIN, dump_yaml, example_dict

        if args.name not in BUILTIN:
            return _bad(f"unknown built-in scenario {args.name!r} (expected one of {', '.join(BUILTIN)})")
        d = example_dict(args.name)
        if not args.output:  # on stdout: a data file is named where it is installed
            _print(dump_yaml(d), end="")
            return 0
        path = check_output_file(args.output, "--output")
        copies = []  # (installed data file, its copy beside the scenario): the scenario stands alone
        for ob in d.get("obstacles", []):
            if isinstance(ob.get("file"), str):
                src = Path(ob["file"])
                given = os.path.join(os.path.dirname(args.output), src.name)
                dst = check_output_file(given, "--output's data file")
                if os.path.normcase(os.path.abspath(dst)) == os.path.normcase(os.path.abspath(path)):
                    return _bad(
                        f"--output: {args.output} is where the scenario's {src.name} is copied (name it otherwise)"
                    )
                copies.append((src, dst, given))
                ob["file"] = src.name  # relative: resolved against the scenario's folder
        if not args.force:
            same = [c for c in copies if os.path.isfile(c[1]) and _same_bytes(c[0], c[1])]  # already there
            copies = [c for c in copies if c not in same]
            there = [g for p, g in [(path, args.output)] + [c[1:] for c in copies] if os.path.lexists(p)]
            if there:
                return _bad(f"--output: {there[0]} exists (use --force to replace it)")
        with OutputSet() as staged:
            with open(staged.file(path), "w") as f:
                f.write(dump_yaml(d))
            for src, dst, _ in copies:
                staged.file(dst).write_bytes(src.read_bytes())
        return 0
    return _run(args)


def _same_bytes(a, b) -> bool:
    """Whether files ``a`` and ``b`` hold the same bytes (``b`` a regular file, not a link)."""
    import filecmp

    try:
        return not os.path.islink(b) and filecmp.cmp(a, b, shallow=False)
    except OSError:
        return False


def _interrupt_in_chain(e: BaseException) -> bool:
    """Whether a Ctrl-C lies behind ``e`` (a compiled call interrupted by SIGINT returns with the
    ``KeyboardInterrupt`` set, which Python reports as a ``SystemError`` caused by it)."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


class _Terminated(BaseException):
    """SIGTERM (or SIGHUP), raised in the main thread so that staged outputs are removed on the way out."""


class _NeverRaised(Exception):
    """Stands for the input-error classes until they are imported (inside main's try)."""


class _Stderr:
    """``sys.stderr`` for the command's duration: a stderr that cannot be written (closed, ``2>&-``;
    a full disk, ``2>/dev/full``) loses the messages, never the exit status (an ``OSError`` from a
    warning or an error line would otherwise end the command with Python's own status 1)."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        if self._stream is not None:
            try:
                self._stream.write(text)
                self._stream.flush()
            except (OSError, ValueError):
                self._drop()
        return len(text)

    def flush(self) -> None:
        if self._stream is not None:
            try:
                self._stream.flush()
            except (OSError, ValueError):
                self._drop()

    def _drop(self) -> None:
        try:  # (what is left in its buffer would fail again at exit)
            fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(fd, self._stream.fileno())
            os.close(fd)
        except (OSError, ValueError, AttributeError):
            pass
        self._stream = None

    def isatty(self) -> bool:
        try:
            return self._stream is not None and self._stream.isatty()
        except (OSError, ValueError, AttributeError):
            return False

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv=None) -> int:
    """Run the command line; returns the exit status (argparse's own exits, ``--help``,
    ``--version`` and bad options, raise ``SystemExit`` as usual)."""
    saved = sys.stderr
    sys.stderr = _Stderr(saved)
    try:
        return _main(argv)
    finally:
        sys.stderr = saved


def _main(argv=None) -> int:
    parser = _build()
    try:
        args = parser.parse_args(argv)
    except OSError as e:  # --help or --version to a stdout that cannot take it (_Parser)
        return _bad(f"cannot write stdout: {e.strerror or e}")
    debug = bool(getattr(args, "debug", False))
    import signal
    import threading
    import time

    # bound before the handlers go in, so that a signal during the imports below (numpy, scipy:
    # most of a second) is already an interruption; the real classes replace these in the try
    ScenarioError = InputError = OutputPathError = _NeverRaised
    old_term = old_int = None
    interrupted, terminated = [False], [False]
    done = threading.Event()  # main is ending: no KeyboardInterrupt is raised any more
    lock = threading.Lock()
    poke = threading.Event()
    watching = []

    def _finish():
        with lock:  # after this, the watchdog raises nothing more
            done.set()
        poke.set()

    def _watch():
        # raise the KeyboardInterrupt again in the main thread until main has reached its handler:
        # a caller may swallow one (numba's compiler does, when it lands in a callback from LLVM,
        # and then goes on for minutes on a cold cache, then the run itself)
        import _thread

        while not done.is_set():
            if poke.wait(2.0):  # known to be swallowed: soon (not from inside the hook itself)
                poke.clear()
                time.sleep(0.05)
            with lock:
                if done.is_set():
                    return
                _thread.interrupt_main()

    def _note_interrupt():
        interrupted[0] = True
        if not watching:
            watching.append(threading.Thread(target=_watch, name="contarm-interrupt", daemon=True))
            watching[0].start()

    def _on_sigint(signum, frame):
        if done.is_set():  # main is on its way out (an interrupt raised again just before)
            return
        _note_interrupt()
        raise KeyboardInterrupt

    def _on_term(signum, frame):
        if done.is_set():  # main is on its way out: its one line is written or being written
            return
        interrupted[0] = terminated[0] = True
        raise _Terminated

    old_hook = sys.unraisablehook

    def _unraisable(u):
        # Ctrl-C inside a callback from C is printed as "Exception ignored ..." and the caller
        # goes on: remember it, and have it raised again
        if isinstance(u.exc_value, KeyboardInterrupt):
            _note_interrupt()
            poke.set()
            return
        old_hook(u)

    old_hup = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _on_term)
        # a closed terminal or ssh session (SIGHUP) ends the run as SIGTERM does, its temporaries
        # removed; unless SIGHUP is ignored (nohup), which it then stays
        if hasattr(signal, "SIGHUP") and signal.getsignal(signal.SIGHUP) is signal.SIG_DFL:
            old_hup = signal.signal(signal.SIGHUP, _on_term)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            old_int = signal.signal(signal.SIGINT, _on_sigint)
        sys.unraisablehook = _unraisable
    import warnings

    try:
        from ._input import InputError
        from .io import OutputPathError
        from .scenarios import ScenarioError

        with warnings.catch_warnings():
            if not debug:  # numerical warnings (an overflow in an extreme scene) would break the one-line contract
                warnings.simplefilter("ignore", RuntimeWarning)
            return _dispatch(args, parser)
    except KeyboardInterrupt:
        _finish()
        _say_interrupted(False)
        return 130
    except _Terminated:  # SPEC's codes: a termination is an interruption too
        _finish()
        _say_interrupted(True)
        return 130
    except BrokenPipeError:
        _finish()
        _silence_stdout()
        return 0
    except (ScenarioError, InputError, OutputPathError) as e:
        _finish()
        return _bad(str(e))
    except OSError as e:  # writing an output failed (disk full, permissions changed meanwhile)
        _finish()
        if debug:
            import traceback

            traceback.print_exc()
        where = f" {e.filename}" if e.filename else ""
        return _bad(f"cannot write{where}: {e.strerror or e}")
    except Exception as e:  # noqa: BLE001 - a defect: one line, the traceback on request
        _finish()
        if interrupted[0] or _interrupt_in_chain(e):  # (raised inside compiled code: a SystemError)
            _say_interrupted(terminated[0])
            return 130
        if debug:
            import traceback

            traceback.print_exc()
        hint = "" if debug else " (run with --debug for the traceback)"
        sys.stderr.write(f"contarm: internal error: {type(e).__name__}: {_one_line(e)[:300]}{hint}\n")
        return 3
    finally:
        _finish()
        if watching:  # it raises nothing more; one raised just before was taken by _on_sigint
            watching[0].join(timeout=5.0)
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
            sys.unraisablehook = old_hook
        if old_hup is not None:
            signal.signal(signal.SIGHUP, old_hup)
        if old_int is not None:
            signal.signal(signal.SIGINT, old_int)


def console(argv=None) -> int:
    """The ``contarm`` command: :func:`main`, then SIGINT and SIGTERM ignored for what is left of
    the process.  Once main has returned its outputs are complete and its one line written, but
    the interpreter's shutdown (numba's and OMPL's teardown) takes a few tenths of a second, and
    Python puts the default action back for a signal it handled: a Ctrl-C or a SIGTERM landing
    then would kill the process (exit -2 / -15) instead of letting it exit with main's status.  An
    ignored signal stays ignored through the shutdown.  So that a shutdown that hangs can still
    end, an alarm ends the process :data:`SHUTDOWN_GRACE` seconds later (SIGALRM's default
    action)."""
    code = main(argv)
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM) + ((signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ()):
            signal.signal(sig, signal.SIG_IGN)
        if hasattr(signal, "alarm"):
            signal.signal(signal.SIGALRM, signal.SIG_DFL)
            signal.alarm(SHUTDOWN_GRACE)
    return code


#: seconds the interpreter's shutdown may take after the command returned (it takes ~0.5 s)
SHUTDOWN_GRACE = 10


if __name__ == "__main__":
    raise SystemExit(console())
