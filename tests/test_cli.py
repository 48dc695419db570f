"""Command line, scenario files and outputs: validation, exit codes, exports, pictures, the viewer."""

from __future__ import annotations

import contextlib
import copy
import csv
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import contarm
from contarm.cli import main
from contarm.scenarios import SCENARIO_SCHEMA, ScenarioError, example_dict, load_scenario


def run_cli(*args, cwd=None):
    """Run the installed entry point in a subprocess (as a user would)."""
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600
    )
    return r.returncode, r.stdout, r.stderr


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory):
    """A short scenario (3 targets inside the paper tube) that plans in well under a second."""
    d = example_dict("paper-tube")
    d["name"] = "short-tube"
    d["targets"] = d["targets"][:3]
    path = tmp_path_factory.mktemp("scene") / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


BAD = {
    "unknown key": (lambda d: d["controller"].__setitem__("speed", 1), "controller: unknown key 'speed'"),
    "wrong type": (
        lambda d: d["sensing"].__setitem__("bands", "seven"),
        "sensing.bands: expected integer, got 'seven'",
    ),
    "negative radius": (
        lambda d: d["obstacles"][0].__setitem__("radius", -0.06),
        "obstacles[0].radius: expected > 0, got -0.06",
    ),
    "lower > upper": (lambda d: d["arm"]["base"].__setitem__("z", [0.6, 0.0]), "arm.base.z: expected lower <= upper"),
    "bands < 1": (lambda d: d["sensing"].__setitem__("bands", 0), "sensing.bands: expected >= 1, got 0"),
    "nan": (lambda d: d["targets"][1].__setitem__(1, float("nan")), "targets[1][1]: expected a finite number, got nan"),
    "inf": (lambda d: d["arm"].__setitem__("rest_length", float("inf")), "arm.rest_length: expected a finite number"),
    "start length": (lambda d: d["arm"].__setitem__("start", [0] * 11), "arm.start: expected 12 values"),
    "start outside limits": (
        lambda d: d["arm"].__setitem__("start", [0.1] + [0] * 11),
        "arm.start[0]: expected l1_1 in",
    ),
    "missing points file": (
        lambda d: d["obstacles"].append({"type": "points", "file": "nope.npy"}),
        "obstacles[1].file: points file not found",
    ),
    "unknown mode": (
        lambda d: d["sensing"].__setitem__("mode", "sonar"),
        "sensing.mode: expected 'bands' or 'ideal', got 'sonar'",
    ),
    "unknown obstacle": (lambda d: d["obstacles"].append({"type": "cube"}), "obstacles[1].type: expected"),
    "sphere without centre": (
        lambda d: d["obstacles"].append({"type": "sphere", "radius": 0.1}),
        "obstacles[1]: expected exactly one of center or path",
    ),
    "sphere with centre and path": (
        lambda d: d["obstacles"].append(
            {"type": "sphere", "radius": 0.01, "center": [0.3, 0.3, 0.3], "path": [[0.3, 0.3, 0.3, 0.0]]}
        ),
        "obstacles[1]: expected exactly one of center or path, got center and path",
    ),
    "empty points file name": (
        lambda d: d["obstacles"].append({"type": "points", "file": " "}),
        "obstacles[1].file: expected a file name, got ' '",
    ),
    "points given twice": (
        lambda d: d["obstacles"].append({"type": "points", "points": [[0.3, 0.3, 0.3]], "file": "x.npy"}),
        "obstacles[1]: expected exactly one of points or file, got points and file",
    ),
    "one-point centerline": (
        lambda d: d["obstacles"][0].__setitem__("centerline", [[0, 0, 0]]),
        "obstacles[0].centerline: expected at least 2",
    ),
    "no targets": (lambda d: d.pop("targets"), "'targets' is a required property"),
    "weights length": (
        lambda d: d["controller"].__setitem__("weights", [1, 2]),
        "controller.weights: expected 12 weights",
    ),
    "range below r_c": (
        lambda d: d["sensing"].__setitem__("range", 0.02),
        "sensing.range: expected range > controller.critical_distance",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scenarios_exit_2_name_the_field_and_write_nothing(tmp_path, small_scene, case):
    edit, expected = BAD[case]
    d = yaml.safe_load(small_scene.read_text())
    edit(d)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(d))
    out = tmp_path / "out"
    code, stdout, stderr = run_cli("run", bad, "--out", out, "--plot", tmp_path / "p.png")
    assert code == 2
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1
    assert str(bad) in stderr and expected in stderr, stderr
    assert not out.exists() and not (tmp_path / "p.png").exists()
    # the same through the Python API
    with pytest.raises(ScenarioError, match=r"bad\.yaml"):
        load_scenario(bad)


def test_unreadable_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("arm: [1, 2\n")
    code, _, err = run_cli("run", bad)
    assert code == 2 and "not valid YAML" in err and "Traceback" not in err
    code, _, err = run_cli("run", tmp_path / "absent.yaml")
    assert code == 2 and "no such file" in err


def test_hidden_characters_are_escaped_one_by_one():
    from contarm.cli import _one_line, _shown

    assert _shown("a\x1bb\rc\nd\te\u061cf\ufeffg\u2028h\u202ei\x7f\x85") == (
        "a\\x1bb\\rc\\nd\\te\\u061cf\\ufeffg\\u2028h\\u202ei\\x7f\\x85"
    )
    assert _shown("é ü 中文 a\u00a0b") == "é ü 中文 a\u00a0b"  # printable, a no-break space kept
    assert _one_line("a\n  b\x1b") == "a b\\x1b"  # a message's line breaks become one space
    assert _one_line("no\rsuch\t.yaml \x85 \u2028") == "no\\rsuch\\t.yaml \\x85 \\u2028"  # a name's are escaped


def test_terminal_codes_in_names_are_shown_escaped(tmp_path, small_scene):
    """A file name or an argument with an ESC (or a right-to-left override) cannot recolour or rewrite
    the terminal through contarm's messages: it is shown as \\x1b (\\u202e)."""
    code, out, err = run_cli("run", tmp_path / "a\x1b[2Jb\u202ec.yaml")
    assert code == 2 and "a\\x1b[2Jb\\u202ec.yaml: no such file" in err and "\x1b" not in err + out, err
    code, out, err = run_cli("run", small_scene, "--bogus", "\x1b]0;title\x07")
    assert code == 2 and "\\x1b]0;title\\x07" in err and "\x1b" not in err and "\x07" not in err, err
    d = yaml.safe_load(small_scene.read_text())
    d["name"] = "  short  tube"  # white space that one-line messages would collapse: quoted
    f = tmp_path / "spaced.yaml"
    f.write_text(yaml.safe_dump(d))
    code, out, err = run_cli("run", f, "--out", tmp_path / "o")
    assert code == 0 and out.startswith("'  short  tube': success"), (out, err)


def test_no_terminal_codes_after_a_command_on_a_terminal():
    """numba colours its errors with colorama when that is installed (here: another package's
    dependency), and colorama's exit handler wrote ESC[0m to the terminal after any command that
    loaded the kernels; contarm turns numba's highlighting off."""
    import pty

    pytest.importorskip("numba")
    pytest.importorskip("colorama")
    main_fd, sub_fd = pty.openpty()
    env = {**os.environ, "CONTARM_WARMUP": "off"}
    env.pop("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", None)
    script = (
        "import contarm; from contarm.planning import Planner; "
        "Planner(contarm.example('paper-tube'), backend='numba'); print('planned')"
    )
    r = subprocess.run([sys.executable, "-c", script], stdout=sub_fd, stderr=sub_fd, env=env, timeout=600)
    os.close(sub_fd)
    out = b""
    with contextlib.suppress(OSError):
        while chunk := os.read(main_fd, 65536):
            out += chunk
    os.close(main_fd)
    assert r.returncode == 0 and b"planned" in out and b"\x1b" not in out, out[-200:]


@pytest.mark.parametrize(
    "opt, val, msg",
    [
        ("--animate", "x.avi", "--animate: expected a .gif or .mp4"),
        ("--plot", "x.jpg", "--plot: expected a .png"),
        ("--html", "x.htm", "--html: expected a .html"),
    ],
)
def test_bad_options_exit_2(tmp_path, small_scene, opt, val, msg):
    code, _, err = run_cli("run", small_scene, opt, tmp_path / val, "--out", tmp_path / "o")
    assert code == 2 and msg in err and not (tmp_path / "o").exists()
    code, _, err = run_cli("run", small_scene, "--no-such-option")
    assert code == 2 and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["run", ""], "argument scenario: expected a path, got ''"),
        (["run", " "], "argument scenario: expected a path, got ' '"),
        (["replay", ""], "argument FILE.csv: expected a path, got ''"),
        (["bench", "--families", ""], "--families: expected names among"),
        (["bench", "--families", "near,"], "--families: expected names among"),
        (["bench", "--variants", " "], "--variants: expected names among"),
        (["bench", "--families", "near,near"], "--families: expected each family once, got 'near' more than once"),
        (["bench", "--variants", "paper,paper"], "--variants: expected each variant once, got 'paper' more than once"),
        (["bench", "--scheduler", ""], "--scheduler: expected an address like tcp://HOST:PORT, got ''"),
    ],
)
def test_an_empty_name_is_an_error_naming_the_argument(tmp_path, argv, msg):
    """An empty scenario or log path, or an empty family or variant list, is refused naming the
    argument (an empty --families had run every family)."""
    code, out, err = run_cli(*argv, cwd=tmp_path)
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1, err
    assert out == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("opt", ["--out", "--plot", "--animate", "--html", "--log"])
def test_an_empty_output_path_is_an_error_not_no_output(tmp_path, small_scene, opt):
    code, out, err = run_cli("run", small_scene, opt, "", cwd=tmp_path)
    assert code == 2 and f"argument {opt}: expected a path, got ''" in err and "Traceback" not in err
    assert out == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("redirect, why", [(">&-", "it is closed"), ("> /dev/full", "No space left on device")])
@pytest.mark.parametrize("command", ["list", "--version", "--help", "run --help"])
def test_a_stdout_that_cannot_be_written_is_named(redirect, why, command):
    """Started with stdout closed, or on a full disk: the one-line error names stdout (exit 2),
    no traceback -- argparse's own --help and --version too (it drops a failed write and exits
    0); a reader that went away (``| head``) still ends the output quietly."""
    if redirect.endswith("/dev/full") and not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    cmd = f"{shlex.quote(sys.executable)} -m contarm.cli {command} {redirect}"
    r = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [f"contarm: error: cannot write stdout: {why}"]
    for command in ("schema", "--help", "--version"):
        r = subprocess.run(["sh", "-c", f"{shlex.quote(sys.executable)} -m contarm.cli {command} | head -c 7"],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
        assert r.returncode == 0 and len(r.stdout) == 7 and r.stderr == "", (command, r)


def test_run_writes_outputs_that_agree_with_the_result(tmp_path, small_scene):
    out = tmp_path / "o"
    code, stdout, _ = run_cli("run", small_scene, "--out", out)
    assert code == 0 and "short-tube: success - 3/3 targets" in stdout
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "success",
        "reached",
        "targets",
        "collided",
        "min_clearance",
        "steps",
        "sim_time",
        "wall_time",
        "restarts",
        "message",
    ):
        assert key in summary
    # the run's own backend: a first run on an empty compile cache plans on the numpy twin
    res = contarm.plan(load_scenario(small_scene), backend=summary["backend"])
    assert summary["steps"] == res.steps and summary["reached"] == 3 and summary["success"] is True
    with open(out / "trajectory.csv") as f:
        rows = list(csv.reader(f))
    arm = contarm.Arm.paper()
    assert rows[0] == ["step", "t", "target", *arm.joint_names, "tip_x", "tip_y", "tip_z", "clearance"]
    data = np.array(rows[1:], dtype=float)
    assert len(data) == res.steps + 1 and data[0, 0] == 0
    np.testing.assert_allclose(data[:, 3:15], res.q, atol=0)
    np.testing.assert_allclose(data[:, 15:18], res.tip, atol=0)
    np.testing.assert_allclose(data[:, 18], res.clearance, atol=0)
    assert summary["min_clearance"] == pytest.approx(data[:, 18].min())
    z = np.load(out / "trajectory.npz")
    np.testing.assert_array_equal(z["q"], res.q)
    K, P, _ = z["frames"].shape
    assert K == res.steps + 1 and P == 31
    # frames are column-major flattened transforms (CRVisToolkit): translation in entries 12..14
    T = arm.transform(res.q[7], z["s"][5])
    np.testing.assert_allclose(z["frames"][7, 5].reshape(4, 4).T, T, atol=1e-15)


def test_json_and_quiet_and_failure_exit_code(tmp_path, small_scene):
    code, stdout, _ = run_cli("run", small_scene, "--json")
    assert code == 0 and json.loads(stdout)["success"] is True
    code, stdout, _ = run_cli("run", small_scene, "--quiet")
    assert code == 0 and stdout == ""
    d = yaml.safe_load(small_scene.read_text())
    d["controller"]["avoidance"] = False
    d.setdefault("planning", {})["mode"] = "reactive"  # (hybrid's guard would refuse the colliding steps)
    d["targets"] = example_dict("paper-tube")["targets"]
    p = tmp_path / "noavoid.yaml"
    p.write_text(yaml.safe_dump(d))
    code, stdout, _ = run_cli("run", p, "--quiet")
    assert code == 1 and "FAILED" in stdout and "collision" in stdout
    if os.path.exists("/dev/full"):  # its line cannot be written: still 1 (the plan failed), and said
        cmd = (
            f"{shlex.quote(sys.executable)} -m contarm.cli run {shlex.quote(str(p))} --out {tmp_path / 'o'} > /dev/full"
        )
        r = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=600)
        assert r.returncode == 1, r.stderr
        assert r.stderr.strip().splitlines()[-1] == "contarm: error: cannot write stdout: No space left on device"
        assert (tmp_path / "o" / "summary.json").is_file()


@pytest.mark.parametrize("name", ["paper-tube", "paper-dynamic"])
def test_example_file_round_trip(tmp_path, name):
    f = tmp_path / f"{name}.yaml"
    assert main(["example", name, "-o", str(f)]) == 0
    sc = load_scenario(f)
    builtin = contarm.example(name)
    assert sc.to_dict() == builtin.to_dict()
    d = sc.to_dict()
    assert contarm.Scenario.from_dict(copy.deepcopy(d)).to_dict() == d


def test_example_mesh_airway_stands_alone_and_nothing_is_overwritten(tmp_path, capsys):
    """The STL is copied beside the scenario and named relative to it (the folder can be moved);
    an existing file (an edited template) is not replaced without --force."""

    f = tmp_path / "a" / "air.yaml"
    assert main(["example", "mesh-airway", "-o", str(f)]) == 0
    text = f.read_text()
    assert "file: airway.stl" in text and str(tmp_path) not in text
    moved = shutil.move(str(tmp_path / "a"), str(tmp_path / "b"))
    sc = load_scenario(Path(moved) / "air.yaml")
    assert len(sc.obstacles) == 1 and sc.to_dict()["targets"] == example_dict("mesh-airway")["targets"]
    f = Path(moved) / "air.yaml"
    f.write_text("# edited\n" + text)
    capsys.readouterr()
    assert main(["example", "paper-tube", "-o", str(f)]) == 2
    assert "exists (use --force to replace it)" in capsys.readouterr().err
    assert f.read_text().startswith("# edited")
    # a second scenario beside the same (identical) STL is fine; a different airway.stl is kept
    assert main(["example", "mesh-airway", "-o", str(Path(moved) / "other.yaml")]) == 0
    (Path(moved) / "airway.stl").write_bytes(b"solid mine\nendsolid mine\n")
    assert main(["example", "mesh-airway", "-o", str(Path(moved) / "third.yaml")]) == 2
    assert "airway.stl exists" in capsys.readouterr().err and not (Path(moved) / "third.yaml").exists()
    assert (Path(moved) / "airway.stl").read_bytes().startswith(b"solid mine")
    for force in ([], ["--force"]):  # the scenario where its STL goes: refused (one would be lost)
        assert main(["example", "mesh-airway", "-o", str(Path(moved) / "airway.stl"), *force]) == 2
        assert "is where the scenario's airway.stl is copied" in capsys.readouterr().err
    assert main(["example", "paper-tube", "-o", str(f), "--force"]) == 0
    assert load_scenario(f).name == "paper-tube"


def test_list_schema_and_help(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "paper-tube" in out and "paper-dynamic" in out
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema == json.loads(json.dumps(SCENARIO_SCHEMA))
    import jsonschema

    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(example_dict("paper-tube"), schema)
    for cmd in ("run", "example", "list", "schema", "plot-gains"):
        code, out, _ = run_cli(cmd, "--help")
        assert code == 0 and "example:" in out


def test_points_file_relative_to_scenario(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.05, 0.05, (200, 3)) + [0.15, 0.0, 0.3]
    np.save(tmp_path / "cloud.npy", pts)
    np.savetxt(tmp_path / "cloud.csv", pts, delimiter=",")
    d = example_dict("paper-tube")
    d["obstacles"] = [{"type": "points", "file": "cloud.npy"}, {"type": "points", "file": "cloud.csv"}]
    d["targets"] = [[0.0, 0.0, 0.5]]
    (tmp_path / "sub").mkdir()
    f = tmp_path / "scene.yaml"
    f.write_text(yaml.safe_dump(d))
    sc = load_scenario(f)
    np.testing.assert_allclose(sc.obstacles[0].points, pts)
    np.testing.assert_allclose(sc.obstacles[1].points, pts)
    assert sc.to_dict()["obstacles"][0] == {"type": "points", "file": "cloud.npy"}


def test_pictures_are_valid_and_non_trivial(tmp_path, small_scene):
    from PIL import Image

    png, gif = tmp_path / "p.png", tmp_path / "a.gif"
    code, _, err = run_cli("run", small_scene, "--plot", png, "--animate", gif)
    assert code == 0, err
    im = Image.open(png)
    assert im.size[0] >= 800 and im.size[1] >= 500
    assert len(np.unique(np.asarray(im.convert("L")))) > 50  # not blank
    g = Image.open(gif)
    assert g.n_frames >= 10
    code, _, _ = run_cli("plot-gains", "-o", tmp_path / "g.png")
    assert code == 0 and Image.open(tmp_path / "g.png").size[0] > 300


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def _render(html: Path, tmp: Path):
    exe = _chromium()
    cmd = [
        exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp / 'profile'}", "--enable-unsafe-swiftshader", "--enable-logging=stderr", "--v=0",
        "--virtual-time-budget=8000", "--dump-dom", html.resolve().as_uri(),
    ]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env={**os.environ, "HOME": str(tmp)})
    console_errors = [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln and ("Uncaught" in ln or "Error" in ln)]
    return r.stdout, console_errors


@pytest.mark.skipif(_chromium() is None, reason="chromium not installed (.ci/run installs it)")
def test_html_viewer_renders_in_headless_chromium(tmp_path, small_scene):
    html = tmp_path / "v.html"
    code, _, err = run_cli("run", small_scene, "--html", html)
    assert code == 0, err
    text = html.read_text()
    import re

    assert not re.search(r"<script[^>]*\bsrc=", text)  # self-contained: plotly's script is embedded
    dom, errors = _render(html, tmp_path)
    assert 'class="main-svg"' in dom and "gl-container" in dom, "the plot did not render"
    assert "Play" in dom and "slider" in dom
    assert errors == []
    # the check itself can fail: a page with a script error is caught
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><script>throw new Error('boom')</script></body></html>")
    _, errors = _render(bad, tmp_path)
    assert errors


def test_progress_display_on_a_terminal_only(tmp_path):
    """A run longer than a second shows progress on stderr when it is a terminal, and nothing
    when it is not."""
    import pty

    master, slave = pty.openpty()
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "run", "paper-tube", "--backend", "numpy"],
        stdout=subprocess.PIPE, stderr=slave, timeout=600, text=True,
    )  # fmt: skip
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    shown = b"".join(chunks).decode(errors="replace")
    assert r.returncode == 0 and "paper-tube: success" in r.stdout
    assert "paper-tube [" in shown and "target" in shown
    code, _, err = run_cli("run", "paper-tube", "--backend", "numpy")
    assert code == 0 and err == ""


def test_cold_cache_first_run_uses_the_numpy_twin_and_says_so(tmp_path, small_scene):
    """On a cache not known to be warm, ``run`` plans on the numpy twin and prints one line; with
    CONTARM_WARMUP=off it starts no background compile (what the default does)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "CONTARM_WARMUP": "off"}
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "run", small_scene, "--json"],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("compiling the fast path") == 1 and "numpy twin" in r.stderr
    assert json.loads(r.stdout)["backend"] == "numpy"
    assert not list((tmp_path / "cache").glob("*.lock"))


@pytest.mark.parametrize("redirect", ["2>&-", "2> /dev/full"])
def test_a_stderr_that_cannot_be_written_keeps_the_exit_status(tmp_path, small_scene, redirect):
    """With stderr closed or full the messages are lost, not the exit status: bad input is still
    2 (not Python's 1), and a good run still writes its outputs and exits 0."""
    if redirect.endswith("/dev/full") and not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    py = shlex.quote(sys.executable)
    env = {**os.environ, "CONTARM_WARMUP": "off"}
    for args, code in (("run absent.yaml", 2), ("run --no-such-option", 2), ("list", 0)):
        r = subprocess.run(["sh", "-c", f"{py} -m contarm.cli {args} {redirect}"], capture_output=True, text=True,
                           timeout=120, cwd=tmp_path, env=env)  # fmt: skip
        assert r.returncode == code, (args, r.returncode)
    out = tmp_path / "o"
    cmd = f"{py} -m contarm.cli run {shlex.quote(str(small_scene))} --backend numpy --out {out} {redirect}"
    r = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0 and (out / "summary.json").is_file()


def test_an_output_never_replaces_a_file_the_scenario_is_read_from(tmp_path):
    """The scenario file, or a points file it reads, named as (or lying inside) an output: exit 2,
    the file untouched, nothing written."""
    d = example_dict("paper-tube")
    d["targets"] = d["targets"][:2]
    np.savetxt(tmp_path / "pts.csv", [[0.3, 0.3, 0.3], [0.31, 0.3, 0.3]], delimiter=",")
    (tmp_path / "o3").mkdir()
    np.savetxt(tmp_path / "o3" / "trajectory.csv", [[0.3, 0.3, 0.3]], delimiter=",")
    (tmp_path / "o2").mkdir()
    cases = {}
    for name, extra in (("pts.yaml", "pts.csv"), ("pio.yaml", "o3/trajectory.csv")):
        dd = copy.deepcopy(d)
        dd["obstacles"].append({"type": "points", "file": extra})
        (tmp_path / name).write_text(yaml.safe_dump(dd))
    (tmp_path / "o2" / "summary.json").write_text(yaml.safe_dump(d))  # (YAML is JSON's superset)
    (tmp_path / "sc.png").write_text(yaml.safe_dump(d))
    cases = [
        (["pts.yaml", "--log", "pts.csv"], "pts.csv", "--log: pts.csv would overwrite"),
        (["pio.yaml", "--out", "o3"], "o3/trajectory.csv", "--out: o3 would overwrite"),
        (["o2/summary.json", "--out", "o2"], "o2/summary.json", "--out: o2 would overwrite"),
        (["sc.png", "--plot", "sc.png"], "sc.png", "--plot: sc.png would overwrite"),
    ]
    for argv, kept, msg in cases:
        before = (tmp_path / kept).read_bytes()
        listing = sorted(p.name for p in tmp_path.rglob("*"))
        code, out, err = run_cli("run", *argv, "--backend", "numpy", cwd=tmp_path)
        assert code == 2 and msg in err and "which the scenario is read from" in err, (argv, err)
        assert (tmp_path / kept).read_bytes() == before and sorted(p.name for p in tmp_path.rglob("*")) == listing


@pytest.mark.parametrize(
    "argv",
    [
        ["example", "paper-tube", "-o", "newdir/"],
        ["run", "paper-tube", "--log", "logs/"],
        ["run", "paper-tube", "--log", "x/.."],
    ],
)
def test_a_file_output_named_as_a_folder_is_refused(tmp_path, argv):
    """``-o newdir/`` had written a file ``newdir`` (the slash dropped): a file output whose name
    ends in a separator (or is ``.``/``..``) is refused before anything is written."""
    code, out, err = run_cli(*argv, cwd=tmp_path)
    assert code == 2 and "names a folder; expected a file name" in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_an_out_folder_given_as_a_link_keeps_the_link(tmp_path, small_scene):
    """``--out link`` with ``link -> real``: the folder the link points to is replaced (it had been
    the link, turned into a real folder while ``real`` kept the old set)."""
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real", target_is_directory=True)
    for _ in range(2):  # the second run replaces the first one's set through the link
        code, _, err = run_cli("run", small_scene, "--out", "link", "--quiet", cwd=tmp_path)
        assert code == 0, err
    assert (tmp_path / "link").is_symlink() and (tmp_path / "real" / "summary.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def test_a_warm_up_lock_of_a_dead_compiler_does_not_hold(tmp_path, monkeypatch):
    """The background compile's lock names the compiler's process; a lock naming a process that
    has ended (a compiler killed) no longer stops the next run from starting one (it held for 15
    minutes, the runs meanwhile on the numpy twin); one naming a live process still does."""
    from contarm._fast import warm

    monkeypatch.setattr(warm, "marker", lambda: tmp_path / "contarm-warm-x.json")
    started = []

    class FakeProc:
        pid = 424242

        def __init__(self, *a, **k):
            started.append(a)

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    monkeypatch.setattr(warm.subprocess, "Popen", FakeProc)
    lock = tmp_path / "contarm-warm-x.lock"
    host = warm._host()
    lock.write_text(f"{host}:{gone.pid}")  # young, but its process has ended
    assert warm.start_background_warmup() and len(started) == 1
    assert lock.read_text() == f"{host}:424242"  # the compiler's pid, not the launcher's
    lock.write_text(f"{host}:{os.getpid()}")  # a live process holds it
    assert not warm.start_background_warmup() and len(started) == 1
    lock.write_text(f"{host}-elsewhere:{gone.pid}")  # another host's (a shared cache): not checkable, held
    assert not warm.start_background_warmup() and len(started) == 1


def test_an_out_folder_holding_a_folder_of_an_output_name_is_refused(tmp_path, small_scene):
    """A folder where --out's set has a file (``o/trajectory.csv/mine.txt``) is refused, not deleted
    with the folder (the check had looked at the names only)."""
    out = tmp_path / "o"
    assert run_cli("run", small_scene, "--out", out, "--quiet")[0] == 0
    (out / "trajectory.csv").unlink()
    (out / "trajectory.csv").mkdir()
    (out / "trajectory.csv" / "mine.txt").write_text("precious")
    code, _, err = run_cli("run", small_scene, "--out", out, "--quiet")
    assert code == 2 and "holds a folder 'trajectory.csv' where contarm writes a file" in err, err
    assert (out / "trajectory.csv" / "mine.txt").read_text() == "precious"


@pytest.mark.parametrize("given", [".", "sub/..", ".."])
def test_out_may_not_be_the_current_folder_or_hold_it(tmp_path, small_scene, given):
    """``--out .`` in an empty folder had replaced the current folder itself (the shell left in a
    deleted folder); ``--out ..`` is refused as well (it holds the current folder)."""
    here = tmp_path / "a" / "b"
    here.mkdir(parents=True)
    code, _, err = run_cli("run", small_scene, "--out", given, "--quiet", cwd=here)
    assert code == 2 and "is the current folder or holds it" in err, err
    assert here.is_dir() and list(here.iterdir()) == []


def test_a_builtin_scenario_name_is_not_a_file_of_the_current_folder(tmp_path):
    """``run paper-tube --log paper-tube`` in an empty folder: no file named paper-tube is read,
    so none is protected (it had been refused as "the scenario file itself")."""
    code, _, err = run_cli("run", "paper-tube", "--backend", "numpy", "--log", "paper-tube", "--quiet", cwd=tmp_path)
    assert code == 0, err
    assert (tmp_path / "paper-tube").read_text().startswith("# contarm control log")


def test_a_name_in_a_script_the_font_lacks_draws_quietly(tmp_path, small_scene):
    """A scenario named in CJK: the picture is written and a quiet run prints nothing (matplotlib
    warned once per missing glyph on stderr)."""
    d = yaml.safe_load(small_scene.read_text())
    d["name"] = "名前"
    f = tmp_path / "cjk.yaml"
    f.write_text(yaml.safe_dump(d, allow_unicode=True), encoding="utf-8")
    env = {**os.environ, "CONTARM_PICTURES": "inline", "CONTARM_WARMUP": "off"}
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "run", str(f), "--backend", "numpy", "--plot", str(tmp_path / "p.png"),
         "--quiet"], capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", r.stderr
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_a_full_disk_names_the_output(tmp_path, small_scene, monkeypatch, capsys):
    """A write that fails without naming its file (numpy's, the CSV writer's, on a full disk) is
    reported with the output's name; nothing is left behind."""
    import errno

    import contarm.io

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(contarm.io, "write_outputs", full)
    out = tmp_path / "o"
    assert main(["run", str(small_scene), "--backend", "numpy", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == f"contarm: error: cannot write {out}: No space left on device\n", err
    assert list(tmp_path.iterdir()) == []
