"""Output paths: staged writes (never through a planted symlink, nothing left behind on a failure
or an interrupt, the --out set replaced as a whole), strict JSON, exit codes 3 and 130, a closed
pipe, --version and a bare ``contarm``."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import contarm
from contarm.cli import main
from contarm.io import OutputSet, deferred_interrupt, dumps_json
from contarm.scenarios import example_dict


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    d = example_dict("paper-tube")
    d["name"] = "short"
    d["targets"] = d["targets"][:2]
    p = tmp_path_factory.mktemp("scene") / "short.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _cli(argv, capsys):
    """``main(argv)`` in this process: ``(code, stdout, stderr)``, stderr without the line a cold
    compile cache adds (``contarm._fast.warm.NOTICE``: the tests hold for either cache)."""
    from contarm._fast.warm import NOTICE

    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    cap = capsys.readouterr()
    err = "".join(line for line in cap.err.splitlines(keepends=True) if not line.startswith(NOTICE))
    return code, cap.out, err


def _old_set(out: Path) -> dict[str, str]:
    out.mkdir()
    files = {"summary.json": '{"old": true}\n', "trajectory.csv": "old\n"}
    for k, v in files.items():
        (out / k).write_text(v)
    return files


def _listing(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


def test_planted_symlinks_are_not_followed(tmp_path, short, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").symlink_to(victim)
    plot = tmp_path / "p.png"
    plot.symlink_to(victim)  # the output itself a symlink
    (tmp_path / ".p.png.tmp.png").symlink_to(victim)  # the old fixed temporary name
    (tmp_path / ".v.html.tmp").symlink_to(victim)
    code, _, err = _cli(["run", short, "--out", out, "--plot", plot, "--html", tmp_path / "v.html"], capsys)
    assert code == 0, err
    assert victim.read_text() == "precious"
    assert not plot.is_symlink() and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (out / "summary.json").is_symlink() and json.loads((out / "summary.json").read_text())["success"]
    # nothing but the outputs (and the planted links) beside them
    assert sorted(os.listdir(tmp_path)) == sorted(
        [".p.png.tmp.png", ".v.html.tmp", "o", "p.png", "v.html", "victim.txt"]
    )


def test_a_failed_output_leaves_the_old_set_and_no_leftovers(tmp_path, short, capsys, monkeypatch):
    out = tmp_path / "o"
    old = _old_set(out)
    import contarm.viz as viz

    def broken(*a, **k):
        raise OSError(28, "No space left on device", str(tmp_path / "p.png"))

    monkeypatch.setattr(viz, "plot_result", broken)
    before = _listing(tmp_path)
    code, _, err = _cli(["run", short, "--out", out, "--plot", tmp_path / "p.png", "--html", tmp_path / "new/v.html"],
                        capsys)  # fmt: skip
    assert code == 2 and "No space left on device" in err and len(err.strip().splitlines()) == 1
    assert _listing(tmp_path) == before  # no temporaries, no half set, no new folder
    assert {k: (out / k).read_text() for k in old} == old


def test_an_interrupt_while_writing_leaves_the_old_set(tmp_path, short, capsys, monkeypatch):
    out = tmp_path / "o"
    old = _old_set(out)
    import contarm.viz as viz

    def interrupted(res, sc, path, **k):
        Path(path).write_bytes(b"half a gif")
        raise KeyboardInterrupt

    monkeypatch.setattr(viz, "animate_result", interrupted)
    before = _listing(tmp_path)
    code, _, err = _cli(["run", short, "--out", out, "--animate", tmp_path / "a.gif"], capsys)
    assert code == 130 and err == "contarm: interrupted\n"
    assert _listing(tmp_path) == before
    assert {k: (out / k).read_text() for k in old} == old


def test_an_interrupt_during_the_frame_count_ends_on_a_line_of_its_own(tmp_path, short, monkeypatch):
    """On a terminal an animation's ``writing FILE: frame i/n`` is cleared before ``contarm:
    interrupted`` (it is not left in front of it)."""
    import io

    import contarm.viz as viz

    class _Terminal(io.StringIO):
        def isatty(self):
            return True

    def interrupted(res, sc, path, progress=None, **k):
        assert progress is not None  # a terminal: the frame count is shown
        progress(1, 5)
        progress(2, 5)
        raise KeyboardInterrupt

    monkeypatch.setattr(viz, "animate_result", interrupted)
    monkeypatch.setenv("CONTARM_PICTURES", "inline")  # drawn here (a picture worker writes to the real stderr)
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    code = main(["run", str(short), "--backend", "numpy", "--animate", str(tmp_path / "a.gif")])
    text = err.getvalue()
    assert code == 130 and "frame 2/5" in text
    assert text.endswith("frame 2/5\r" + " " * 79 + "\rcontarm: interrupted\n"), repr(text[-120:])
    assert not (tmp_path / "a.gif").exists()


def test_out_is_replaced_as_a_whole(tmp_path, short, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "trajectory.npz").write_text("stale")
    code, _, _ = _cli(["run", short, "--out", out], capsys)
    assert code == 0
    assert sorted(os.listdir(out)) == ["summary.json", "trajectory.csv", "trajectory.npz"]
    assert sorted(os.listdir(tmp_path)) == ["o"]  # the old set is gone, no temporaries
    import numpy as np

    assert "frames" in np.load(out / "trajectory.npz")


def test_output_set_rolls_back_and_removes_made_folders(tmp_path):
    with pytest.raises(RuntimeError), OutputSet() as s:
        (s.file(tmp_path / "a/b/c.txt")).write_text("x")
        (s.folder(tmp_path / "d") / "e").write_text("y")
        raise RuntimeError
    assert os.listdir(tmp_path) == []
    with OutputSet() as s:
        s.file(tmp_path / "a/b/c.txt").write_text("x")
    assert (tmp_path / "a/b/c.txt").read_text() == "x" and _listing(tmp_path) == ["a", "a/b", "a/b/c.txt"]


@pytest.mark.parametrize("failing", ["second file", "folder", "third file"])
def test_a_commit_that_fails_midway_puts_every_old_version_back(tmp_path, monkeypatch, failing):
    """All or none: when a rename fails midway (another user's file in a sticky folder, an
    immutable one), the outputs already in place are taken back and the old versions restored;
    the error names the output, not its temporary; no temporary is left."""
    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x.txt").write_text("old x")
    before = {p: (tmp_path / p).read_text() for p in ("a.txt", "run/x.txt")}
    target = {"second file": "b.txt", "folder": "run", "third file": "c.txt"}[failing]
    real_rename, real_replace = os.rename, os.replace

    def refuse(fn):
        def wrapped(src, dst, *a, **k):
            if Path(dst).name == target and Path(src).name.startswith(f".{target}.") and ".old." not in Path(src).name:
                raise PermissionError(1, "Operation not permitted", str(src))
            return fn(src, dst, *a, **k)

        return wrapped

    monkeypatch.setattr(os, "rename", refuse(real_rename))
    monkeypatch.setattr(os, "replace", refuse(real_replace))
    monkeypatch.setattr("contarm.io._exchange", lambda a, b: False)  # the renames' path (the exchange: below)
    with pytest.raises(PermissionError) as e, OutputSet() as s:
        s.file(tmp_path / "a.txt").write_text("new a")
        s.file(tmp_path / "b.txt").write_text("new b")
        (s.folder(tmp_path / "run") / "x.txt").write_text("new x")
        s.file(tmp_path / "c.txt").write_text("new c")
    assert e.value.filename == str(tmp_path / target)
    assert {p: (tmp_path / p).read_text() for p in ("a.txt", "run/x.txt")} == before
    assert _listing(tmp_path) == ["a.txt", "run", "run/x.txt"]  # no b, no c, no temporary


def test_a_file_output_never_takes_a_folder_with_it(tmp_path):
    """A folder where a file output goes (appeared during the run, or a writer called without
    check_output_file) is refused at the commit, untouched; so is a file where a folder goes."""
    from contarm.io import write_summary

    class R:
        def summary(self):
            return {"ok": 1}

    (tmp_path / "summary.json" / "data").mkdir(parents=True)
    (tmp_path / "summary.json" / "data" / "x").write_text("precious")
    with pytest.raises(IsADirectoryError):
        write_summary(R(), tmp_path / "summary.json")
    (tmp_path / "run").write_text("a file")
    with pytest.raises(NotADirectoryError), OutputSet() as s:
        (s.folder(tmp_path / "run") / "x.txt").write_text("x")
    assert (tmp_path / "summary.json" / "data" / "x").read_text() == "precious"
    assert (tmp_path / "run").read_text() == "a file"
    assert _listing(tmp_path) == ["run", "summary.json", "summary.json/data", "summary.json/data/x"]


def _refuse_replacing(monkeypatch, name: str) -> None:
    """``os.replace`` onto a file called ``name`` fails as for another user's file in a sticky folder."""
    real = os.replace

    def refuse(src, dst, *a, **k):
        if Path(dst).name == name:
            raise PermissionError(1, "Operation not permitted", str(src))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", refuse)


def test_a_failed_replace_leaves_no_kept_link(tmp_path, monkeypatch):
    """The old version is kept under a hard link while the set is put in place; when the replace
    itself fails (a file another user owns in a sticky folder) the link goes, the file stays."""
    (tmp_path / "a.txt").write_text("old")
    _refuse_replacing(monkeypatch, "a.txt")
    with pytest.raises(PermissionError) as e, OutputSet() as s:
        s.file(tmp_path / "a.txt").write_text("new")
    assert e.value.filename == str(tmp_path / "a.txt")
    assert _listing(tmp_path) == ["a.txt"] and (tmp_path / "a.txt").read_text() == "old"


def test_a_commit_that_fails_after_a_folder_exchange_exchanges_it_back(tmp_path, monkeypatch):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x.txt").write_text("old x")
    _refuse_replacing(monkeypatch, "z.txt")
    with pytest.raises(PermissionError), OutputSet() as s:
        (s.folder(tmp_path / "run") / "x.txt").write_text("new x")
        s.file(tmp_path / "z.txt").write_text("z")
    assert (tmp_path / "run" / "x.txt").read_text() == "old x" and _listing(tmp_path) == ["run", "run/x.txt"]
    with OutputSet() as s:  # and with nothing failing, the new set
        (s.folder(tmp_path / "run") / "x.txt").write_text("new x")
    assert (tmp_path / "run" / "x.txt").read_text() == "new x" and _listing(tmp_path) == ["run", "run/x.txt"]


def test_ctrl_c_is_held_during_the_renames():
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            reached = True  # the block ran to its end
    assert reached


def test_strict_json():
    text = dumps_json({"a": float("inf"), "b": [float("nan"), 1.5], "c": -float("inf")})
    assert text.endswith("\n") and json.loads(text) == {"a": None, "b": [None, 1.5], "c": None}


def test_summary_is_strict_json_with_a_final_newline(tmp_path, capsys):
    d = example_dict("paper-tube")
    d["obstacles"] = []  # min_clearance is infinite
    d["targets"] = d["targets"][:1]
    f = tmp_path / "free.yaml"
    f.write_text(yaml.safe_dump(d))
    code, out, _ = _cli(["run", f, "--out", tmp_path / "o", "--json"], capsys)
    assert code == 0

    def strict(s):
        raise ValueError(f"not JSON: {s}")

    for text in (out, (tmp_path / "o" / "summary.json").read_text()):
        assert text.endswith("}\n")
        s = json.loads(text, parse_constant=strict)
        assert s["min_clearance"] is None


def test_internal_error_exit_3_one_line_and_debug(tmp_path, short, capsys, monkeypatch):
    import contarm.planning as planning

    def defect(*a, **k):
        raise ZeroDivisionError("a defect\nover two lines")

    monkeypatch.setattr(planning, "plan", defect)
    code, _, err = _cli(["run", short, "--out", tmp_path / "o"], capsys)
    assert code == 3 and len(err.strip().splitlines()) == 1
    assert err.startswith("contarm: internal error: ZeroDivisionError: a defect over two lines")
    assert "--debug" in err and not (tmp_path / "o").exists()
    code, _, err = _cli(["run", short, "--debug"], capsys)
    assert code == 3 and "Traceback" in err


def test_version_bare_command_and_run_help(capsys):
    code, out, _ = _cli(["--version"], capsys)
    assert code == 0 and out.strip() == f"contarm {contarm.__version__}"
    code, out, _ = _cli([], capsys)
    assert code == 0 and "usage: contarm" in out and "run" in out
    code, out, _ = _cli(["run", "--help"], capsys)
    assert code == 0 and "trajectory.npz" in out and "130 interrupted" in out


# ------------------------------------------------------------------ subprocesses
def _child(*args, **kw):
    # a child with Ctrl-C's default action, however the tests were started (a shell's background
    # job inherits SIGINT ignored, and Python then leaves it ignored)
    def _default_sigint():
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)  # (not ignored as under nohup)

    return subprocess.Popen([sys.executable, "-m", "contarm.cli", *map(str, args)], preexec_fn=_default_sigint, **kw)


def _wait_until_running(p, settle: float = 1.5, timeout: float = 180.0) -> None:
    """Until the child has entered contarm's main (its SIGTERM handler is installed: imports on a
    busy machine with a fresh venv can take longer than any fixed sleep), then ``settle`` s more."""
    t0 = time.monotonic()
    status = Path(f"/proc/{p.pid}/status")
    while status.exists() and time.monotonic() - t0 < timeout and p.poll() is None:
        caught = [ln.split()[1] for ln in status.read_text().splitlines() if ln.startswith("SigCgt:")]
        if caught and int(caught[0], 16) >> (signal.SIGTERM - 1) & 1:
            break
        time.sleep(0.05)
    else:
        if not status.exists():  # not Linux: a fixed wait
            time.sleep(4.0)
    time.sleep(settle)


@pytest.mark.parametrize(
    "backend, sig, line",
    [
        ("numpy", signal.SIGINT, "contarm: interrupted\n"),
        ("numba", signal.SIGINT, "contarm: interrupted\n"),
        ("numba-shared-cache", signal.SIGINT, "contarm: interrupted\n"),
        ("numpy", signal.SIGTERM, "contarm: interrupted (terminated)\n"),
        ("numpy", signal.SIGHUP, "contarm: interrupted (terminated)\n"),
    ],
)
def test_sigint_exit_130_one_line_old_set_intact(tmp_path, backend, sig, line):
    """Ctrl-C in the middle of a run: exit 130, one line, the old --out set as it was, nothing left;
    SIGTERM and SIGHUP (a closed terminal) the same, said as a termination."""
    d = example_dict("paper-tube")
    d["obstacles"] = []
    d["targets"] = [[0.0, 0.0, 1.0]]
    d["controller"] = {"max_steps_per_target": 1000000, "stall_window": 10000, "max_restarts": 100}
    d["arm"]["base"] = {}  # the target is out of reach (a warning): the run goes on until stopped
    d["arm"].pop("start", None)
    f = tmp_path / "long.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    old = _old_set(out)
    before = _listing(tmp_path)
    # a compile cache of the child's own (empty), so that the run does not depend on what a
    # background warm-up (a README run just before the tests) is writing meanwhile: the numba
    # child is interrupted while it compiles, after its one notice line
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path.parent / f"{tmp_path.name}-cache")}
    if backend == "numba-shared-cache":  # the suite's own cache: warm, or being filled meanwhile
        env, backend = dict(os.environ), "numba"
    p = _child("run", f, "--out", out, "--backend", backend, "--quiet", stdout=subprocess.PIPE,
               stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    _wait_until_running(p)
    assert p.poll() is None, p.communicate()
    p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    from contarm._fast.warm import NOTICE

    if stderr.startswith(NOTICE):  # an empty cache: interrupted while it compiles (or before)
        stderr = stderr.split("\n", 1)[1]
    assert stderr == line and stdout == ""
    assert _listing(tmp_path) == before
    assert {k: (out / k).read_text() for k in old} == old


@pytest.mark.parametrize("how", ["unraisable", "swallowed"])
def test_swallowed_interrupt_is_raised_again(monkeypatch, capsys, how):
    """A Ctrl-C that some caller swallows (numba's compiler, when it lands in a callback from LLVM:
    "Exception ignored", and the compile goes on for minutes) still ends the run, exit 130."""
    import types

    import contarm.cli as cli

    # Python's own Ctrl-C handler, which main() replaces (a shell's background job starts with
    # SIGINT ignored, and Python then leaves it so)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    seen = {}

    def _dispatch(args, parser):
        if how == "unraisable":
            ki = KeyboardInterrupt()
            sys.unraisablehook(types.SimpleNamespace(exc_type=KeyboardInterrupt, exc_value=ki,
                                                     exc_traceback=None, err_msg=None, object=None))  # fmt: skip
        else:
            try:
                signal.raise_signal(signal.SIGINT)
            except BaseException:  # noqa: BLE001 - the swallowing caller
                pass
        seen["t0"] = time.monotonic()
        while time.monotonic() - seen["t0"] < 20:  # the run goes on in Python code
            sum(range(1000))
        return 0

    monkeypatch.setattr(cli, "_dispatch", _dispatch)
    try:
        code = main(["schema"])
        waited = time.monotonic() - seen["t0"]
        after = signal.getsignal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, before)
    err = capsys.readouterr().err
    assert code == 130 and err == "contarm: interrupted\n"
    assert waited < (1.0 if how == "unraisable" else 5.0), waited
    assert after is signal.default_int_handler


def test_interrupt_watchdog_ends_with_main(monkeypatch, capsys):
    """A run that ends right after a swallowed Ctrl-C: the watchdog raises nothing after main has
    returned (no KeyboardInterrupt in the caller), its thread is gone and the handlers restored."""
    import threading
    import types

    import contarm.cli as cli

    def _dispatch(args, parser):
        sys.unraisablehook(types.SimpleNamespace(exc_type=KeyboardInterrupt, exc_value=KeyboardInterrupt(),
                                                 exc_traceback=None, err_msg=None, object=None))  # fmt: skip
        return 0  # the run ends before the watchdog's first re-raise (50 ms)

    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        monkeypatch.setattr(cli, "_dispatch", _dispatch)
        assert main(["schema"]) == 0
        time.sleep(0.3)  # a late re-raise would land here
        after = signal.getsignal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, before)
    assert after is signal.default_int_handler
    assert not any(t.name == "contarm-interrupt" for t in threading.enumerate())


def test_termination_inside_compiled_code_is_an_interruption(monkeypatch, capsys):
    """SIGTERM whose exception numba turns into a SystemError ("returned a result with an
    exception set") is still a termination: exit 130, its one line (was exit 3, internal error)."""
    import contarm.cli as cli

    def _dispatch(args, parser):
        try:
            signal.raise_signal(signal.SIGTERM)
        except BaseException as e:  # noqa: BLE001 - as the compiled call reports it
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") from e
        return 0

    monkeypatch.setattr(cli, "_dispatch", _dispatch)
    before = signal.getsignal(signal.SIGTERM)
    assert main(["schema"]) == 130
    assert capsys.readouterr().err == "contarm: interrupted (terminated)\n"
    assert signal.getsignal(signal.SIGTERM) is before


def test_closed_pipe_ends_quietly():
    r, w = os.pipe()
    os.close(r)  # the reader has gone before a byte is written (`contarm schema | head -0`)
    p = _child("schema", stdout=w, stderr=subprocess.PIPE)
    os.close(w)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0 and err == b""


def test_animation_reports_its_frames(tmp_path, short):
    from contarm.scenarios import load_scenario
    from contarm.viz import animate_result

    sc = load_scenario(short)
    res = contarm.plan(sc)
    seen = []
    animate_result(res, sc, tmp_path / "a.gif", frames=4, progress=lambda i, n: seen.append((i, n)))
    assert seen and seen[-1] == (len(seen), len(seen)) and (tmp_path / "a.gif").stat().st_size > 0
    assert os.listdir(tmp_path) == ["a.gif"]


def _frames(path):
    """The RGB frames of a GIF (Pillow) or an MP4 (imageio-ffmpeg)."""
    if path.suffix == ".gif":
        from PIL import Image, ImageSequence

        with Image.open(path) as im:
            return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    return [np.frombuffer(b, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for b in reader]


def _near(rgb, colour, tol=40):
    return np.abs(rgb.astype(int) - colour).sum(axis=2) < tol


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_animation_frames_show_the_arm_moving_over_a_kept_scene(tmp_path, suffix):
    from contarm.scenarios import load_scenario
    from contarm.viz import animate_result
    from contarm.viz._plot import mp4_available

    if suffix == ".mp4" and not mp4_available():
        pytest.skip("imageio-ffmpeg is not installed")
    sc = load_scenario("paper-tube")  # the arm bends through the whole tube
    res = contarm.plan(sc)
    animate_result(res, sc, tmp_path / f"a{suffix}", frames=6, fps=5)
    frames = _frames(tmp_path / f"a{suffix}")
    assert len(frames) == 6 and frames[0].shape == (480, 480, 3)
    arm = [_near(f, (148, 103, 189)) for f in frames]  # tab:purple
    assert all(a.sum() > 100 for a in arm)  # the arm is drawn in every frame
    assert (arm[0] & ~arm[-1]).sum() > arm[0].sum() / 4  # it moves, and each frame shows one arm (no trail)
    rings = [_near(f, (31, 119, 180), 60).sum() for f in frames]  # tab:blue: the wall rings, static
    assert min(rings) > 200 and max(rings) < 1.3 * min(rings)  # the scene is in every frame, as it was
    # what changes between frames lies around the arm, the tip path and the time: the scene is kept
    diff = np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum(axis=2) > 60
    assert diff.mean() < 0.05


def test_animation_moves_the_moving_spheres(tmp_path):
    from contarm.scenarios import load_scenario
    from contarm.viz import animate_result

    sc = load_scenario("paper-dynamic")
    res = contarm.plan(sc)
    animate_result(res, sc, tmp_path / "d.gif", frames=5, fps=5)
    frames = _frames(tmp_path / "d.gif")
    red = [(f[..., 0].astype(int) - f[..., 1] > 50) & (f[..., 0].astype(int) - f[..., 2] > 50) for f in frames]
    counts = [r.sum() for r in red]
    assert min(counts) > 300  # every frame shows the spheres
    assert max(counts) < 1.5 * min(counts)  # and only the spheres of its own time (no trail left behind)
    assert (red[0] & ~red[-1]).sum() > min(counts) / 4  # they move


def test_mp4_of_an_odd_frame_size(tmp_path):
    from contarm.scenarios import load_scenario
    from contarm.viz import animate_result
    from contarm.viz._plot import mp4_available

    if not mp4_available():
        pytest.skip("imageio-ffmpeg is not installed")
    sc = load_scenario("paper-tube")
    animate_result(contarm.plan(sc), sc, tmp_path / "o.mp4", frames=3, dpi=80.5)  # 483 x 483 drawn
    assert [f.shape for f in _frames(tmp_path / "o.mp4")] == [(482, 482, 3)] * 3


def test_numba_backend_missing_is_bad_input(capsys, monkeypatch):
    from contarm import _fast

    monkeypatch.setattr(_fast, "available", lambda: False)
    code, _, err = _cli(["run", "paper-tube", "--backend", "numba"], capsys)
    assert code == 2 and err.startswith("contarm: error: --backend numba:") and len(err.splitlines()) == 1


@pytest.mark.parametrize("exchange", [True, False])
def test_folder_swap_with_and_without_renameat2(tmp_path, monkeypatch, exchange):
    import contarm.io as cio

    if not exchange:
        monkeypatch.setattr(cio, "_exchange", lambda a, b: False)
    out = tmp_path / "o"
    _old_set(out)
    with OutputSet() as s:
        (s.folder(out) / "summary.json").write_text("new\n")
    assert os.listdir(tmp_path) == ["o"] and os.listdir(out) == ["summary.json"]
    assert (out / "summary.json").read_text() == "new\n"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_after_the_command_returned_keeps_its_status(tmp_path, sig):
    """Once the command has returned (outputs complete, its line written) the interpreter still
    tears numba and OMPL down for a few tenths of a second; a signal landing then must not kill
    the process with the default action (exit -2 / -15): the exit status stays the command's.
    The signal is sent by the child to itself right after ``console`` returns (where it would land
    by chance), and Python's own Ctrl-C handler is in place first, as in a terminal."""
    code = (
        "import os, signal, sys\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from contarm.cli import console\n"
        "rc = console(['list'])\n"
        f"os.kill(os.getpid(), {int(sig)})\n"
        "sys.exit(rc)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr


def test_a_hanging_shutdown_still_ends():
    """With the signals ignored after the command, a shutdown that hangs (a thread that never
    ends) is ended by the alarm ``console`` sets (SIGALRM's default action), not left forever."""
    code = (
        "import threading, time\n"
        "import contarm.cli as cli\n"
        "cli.SHUTDOWN_GRACE = 1\n"
        "rc = cli.console(['list'])\n"
        "threading.Thread(target=time.sleep, args=(600,)).start()\n"  # not a daemon: joined at exit
        "raise SystemExit(rc)\n"
    )
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGALRM, (r.returncode, r.stderr)
    assert time.monotonic() - t0 < 60


# ------------------------------------------------------------------ the picture worker
needs_fork = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the picture worker forks on Linux only")


@needs_fork
def test_the_picture_worker_draws_what_the_run_itself_would(tmp_path, short, capsys, monkeypatch):
    from contarm.viz import _background

    made = []
    real = _background.PictureWorker

    def counted(*a, **k):
        w = real(*a, **k)
        made.append((w, w.pid))
        return w

    monkeypatch.setattr(_background, "PictureWorker", counted)
    code, _, err = _cli(["run", short, "--plot", tmp_path / "w.png", "--html", tmp_path / "w.html"], capsys)
    assert code == 0, err
    assert len(made) == 1
    w, pid = made[0]
    assert w.status == 0 and w.pid == 0  # it answered, exited cleanly and was reaped
    with pytest.raises(ChildProcessError):  # no zombie left
        os.waitpid(pid, os.WNOHANG)
    monkeypatch.setenv("CONTARM_PICTURES", "inline")
    code, _, err = _cli(["run", short, "--plot", tmp_path / "i.png", "--html", tmp_path / "i.html"], capsys)
    assert code == 0, err
    assert len(made) == 1  # drawn in this process
    assert (tmp_path / "w.png").read_bytes() == (tmp_path / "i.png").read_bytes()
    assert (tmp_path / "w.html").stat().st_size == (tmp_path / "i.html").stat().st_size
    assert sorted(os.listdir(tmp_path)) == ["i.html", "i.png", "w.html", "w.png"]  # no temporaries


@needs_fork
def test_a_picture_worker_that_dies_or_is_not_needed(tmp_path):
    from contarm.scenarios import load_scenario
    from contarm.viz._background import PictureError, PictureWorker, picture_worker

    sc = load_scenario("paper-tube")
    assert picture_worker(sc, []) is None and picture_worker(sc, ["json"]) is None
    w = PictureWorker(sc, ("plot",))
    os.kill(w.pid, signal.SIGKILL)
    with pytest.raises(PictureError, match="ended without an answer"):
        w.draw(None, [("plot", str(tmp_path / "x.png"), {})])
    assert w.pid == 0 and w.status == -signal.SIGKILL
    w = PictureWorker(sc, ("plot",))
    pid = w.pid
    w.close()  # the run ended before its plan (an error, Ctrl-C): the worker is ended at once
    assert w.status is not None
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)
    with pytest.raises(RuntimeError, match="already"):
        w.draw(None, [])
    assert os.listdir(tmp_path) == []


@needs_fork
def test_an_exception_that_cannot_travel_is_reported_by_its_text(tmp_path, short, capsys, monkeypatch):
    import contarm.viz as viz

    class Odd(Exception):
        def __init__(self, a, b):  # not rebuilt by pickle from its args
            super().__init__(f"{a}{b}")

        def __reduce__(self):
            raise TypeError("no")

    def broken(*a, **k):
        raise Odd("bad ", "picture")

    monkeypatch.setattr(viz, "plot_result", broken)
    code, _, err = _cli(["run", short, "--plot", tmp_path / "p.png"], capsys)
    assert code == 3 and "PictureError: Odd: bad picture" in err and len(err.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


@needs_fork
def test_ctrl_c_while_the_worker_draws_ends_it_and_leaves_nothing(tmp_path, short, capsys, monkeypatch):
    import threading

    import contarm.viz as viz

    def slow(res, sc, path, **k):  # in the worker: half a file, then a long drawing
        Path(path).write_bytes(b"half a png")
        time.sleep(30)

    monkeypatch.setattr(viz, "plot_result", slow)
    out = tmp_path / "o"
    old = _old_set(out)
    before = _listing(tmp_path)
    seen = []

    def interrupt_when_drawing():  # Ctrl-C once the worker has written into the staged file
        t_end = time.perf_counter() + 60
        while time.perf_counter() < t_end and not seen:
            for f in tmp_path.glob(".p.png.*"):
                try:
                    if f.read_bytes() == b"half a png":
                        seen.append(f.name)
                except OSError:
                    pass
            time.sleep(0.02)
        os.kill(os.getpid(), signal.SIGINT)

    watcher = threading.Thread(target=interrupt_when_drawing, daemon=True)
    before_handler = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    try:
        t0 = time.perf_counter()
        watcher.start()
        code, _, err = _cli(["run", short, "--out", out, "--plot", tmp_path / "p.png"], capsys)
        watcher.join(5)
    finally:
        signal.signal(signal.SIGINT, before_handler)
    assert seen  # the interrupt came while the worker was drawing
    assert code == 130 and err == "contarm: interrupted\n"
    assert time.perf_counter() - t0 < 10  # the worker was ended, not waited for
    assert _listing(tmp_path) == before  # no temporaries, not the worker's half file either
    assert {k: (out / k).read_text() for k in old} == old


def test_outputs_that_meet_through_a_symlink_or_a_folder_are_refused(tmp_path, short, capsys):
    old = _old_set(tmp_path / "o")  # a previous run's outputs
    (tmp_path / "link").symlink_to(tmp_path / "o")
    scene = tmp_path / "real" / "s.yaml"
    scene.parent.mkdir()
    scene.write_bytes(Path(short).read_bytes())
    (tmp_path / "lnk").symlink_to(tmp_path / "real")
    before = _listing(tmp_path)
    cases = [
        (["run", short, "--out", tmp_path / "o", "--plot", tmp_path / "link/x.png"], "inside --out"),
        (["run", short, "--plot", tmp_path / "d.html/x.png", "--html", tmp_path / "d.html"], "another option"),
        (["run", short, "--out", tmp_path / "k.png/o", "--plot", tmp_path / "k.png"], "inside --out"),
        (["run", short, "--plot", tmp_path / "o/x.png", "--log", tmp_path / "link/x.png"], "another output"),
        (["run", scene, "--log", tmp_path / "lnk/s.yaml"], "the scenario file itself"),
    ]
    for argv, words in cases:
        code, _, err = _cli(argv, capsys)
        assert code == 2 and words in err and len(err.strip().splitlines()) == 1, (argv, err)
        assert _listing(tmp_path) == before, argv  # nothing written, nothing replaced
    assert {k: (tmp_path / "o" / k).read_text() for k in old} == old


@needs_fork
def test_a_closed_stdout_does_not_stop_the_picture_worker(tmp_path, short):
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "run", str(short), "--quiet", "--plot", str(tmp_path / "q.png")],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=300,
        preexec_fn=lambda: os.close(1),
    )  # fmt: skip
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (tmp_path / "q.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replaced_outputs_keep_their_permissions_and_links(tmp_path):
    """An output written over an existing one keeps its permission bits (a 640 picture, a 750
    folder and its 600 file); a new one takes the umask's, and so does one written over a symlink
    (replaced, not followed: test_planted_symlinks_are_not_followed)."""
    from contarm.io import OutputSet, _umask

    f, d = tmp_path / "p.png", tmp_path / "o"
    f.write_text("old")
    d.mkdir()
    (d / "summary.json").write_text("old")
    os.chmod(f, 0o640)
    os.chmod(d, 0o750)
    os.chmod(d / "summary.json", 0o600)
    target = tmp_path / "real.png"
    target.write_text("old")
    (tmp_path / "link.png").symlink_to(target)
    with OutputSet() as out:
        out.file(f).write_text("new")
        folder = out.folder(d)
        (folder / "summary.json").write_text("new")
        (folder / "trajectory.csv").write_text("new")
        out.file(tmp_path / "fresh.png").write_text("new")
        out.file(tmp_path / "link.png").write_text("new")
    mode = lambda p: stat.S_IMODE(os.lstat(p).st_mode)  # noqa: E731
    assert f.read_text() == "new" and mode(f) == 0o640
    assert mode(d) == 0o750 and mode(d / "summary.json") == 0o600
    assert mode(d / "trajectory.csv") == 0o666 & ~_umask() and mode(tmp_path / "fresh.png") == 0o666 & ~_umask()
    assert not (tmp_path / "link.png").is_symlink() and target.read_text() == "old"
    assert mode(tmp_path / "link.png") == 0o666 & ~_umask()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh.png", "link.png", "o", "p.png", "real.png"]
