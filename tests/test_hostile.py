"""Hostile input: every case ends with exit 2 and one line naming the file (or option) and the
field, no traceback, nothing written, within 2 s; all of them together in one process stay
far below 1 GB.  Cases run in-process through :func:`contarm.cli.main` (fast); one subprocess
measures peak memory over all of them."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import contarm
from contarm._input import MAX_DATA_BYTES, MAX_SCENARIO_BYTES, InputError, load_yaml
from contarm.cli import main
from contarm.scenarios import ScenarioError, example_dict, load_scenario


def _scene(**edits) -> dict:
    d = example_dict("paper-tube")
    d["targets"] = d["targets"][:3]
    for path, value in edits.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        node[int(last) if last.isdigit() else last] = value
    return d


def _y(d) -> str:
    return yaml.safe_dump(d, sort_keys=False)


BASE = _y(_scene())
RIGID = np.eye(4).tolist()

# name -> (file content: str, bytes, or a callable(dir) -> content, expected part of the message)
CASES: dict[str, tuple] = {
    # YAML structure
    "duplicate key": (BASE + "name: again\n", "duplicate key 'name'"),
    "duplicate nested key": (BASE.replace("  bands: 7\n", "  bands: 7\n  bands: 8\n"), "duplicate key 'bands'"),
    "recursive alias": ("arm: &a\n  x: *a\ntargets: []\n", "recursive alias"),
    "alias bomb": (
        "a: &a [1,1,1,1,1,1,1,1,1,1]\n"
        + "".join(f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)),
        "with aliases expanded",
    ),
    "many aliases": ("a: &a 1\nb: [" + ", ".join(["*a"] * 150) + "]\n", "more than 100 aliases"),
    # PyYAML >= 6.0.4 stops a flow of more than 1000 levels itself, before our limit of 32 is met
    "deep list": ("[" * 20000, "nest"),
    "deep mapping": ("".join(" " * i + f"k{i}:\n" for i in range(60)), "nested deeper than 32"),
    "integer key": ("1: 2\n", "expected a text key"),
    "null key": ("? null\n: 1\n", "expected a text key"),
    "list key": ("? [1, 2]\n: 1\n", "expected a text key"),
    "bool key": ("true: 1\n", "expected a text key"),
    "huge integer": (BASE.replace("sections: 3", "sections: " + "9" * 5000), "a number of 5000 characters"),
    "big integer": (BASE.replace("sections: 3", "sections: 99999999999999999999999999"), "arm.sections"),
    "empty file": ("", "empty file"),
    "only a comment": ("# nothing\n", "empty file"),
    "top-level list": ("- 1\n- 2\n", "expected a mapping"),
    "top-level text": ("hello\n", "expected a mapping"),
    "two documents": (BASE + "---\n" + BASE, "not valid YAML"),
    "syntax error": ("arm: [1, 2\n", ":2:1: not valid YAML"),
    "tab indentation": ("arm:\n\t- 1\n", ":2:1: not valid YAML"),
    "NUL byte": ("name: a\x00b\n", ":1:8: not valid YAML: a control character"),
    "invalid UTF-8": (b"name: \xff\xfe\n", "not UTF-8"),
    "long scalar": ("name: " + "x" * 20000 + "\n", "longer than 10000"),
    "lone surrogate in name": (
        BASE.replace("name: paper-tube", 'name: "\\ud800"'),
        "invalid Unicode character escape"
        if yaml.__with_libyaml__
        else "name: expected text",  # LibYAML refuses the escape
    ),
    "python tag": ("name: !!python/object:os.system ls\n", "not valid YAML"),
    "binary value": (
        BASE.replace("name: paper-tube", "name: !!binary aGVsbG8="),
        "name: expected numbers, text, lists or mappings, got bytes",
    ),
    "a date": (  # (a plain 2020-01-01 is text: YAML 1.2's core schema)
        BASE.replace("rest_length: 0.15", "rest_length: !!timestamp 2020-01-01"),
        "arm.rest_length: expected numbers, text, lists or mappings, got date",
    ),
    "a number for a name": (
        BASE.replace("name: paper-tube", "name: 010"),
        "name: expected string, got 10 (YAML reads it as a number, true/false or null: text that looks like one",
    ),
    "a plain date": (
        BASE.replace("rest_length: 0.15", "rest_length: 2020-01-01"),
        "arm.rest_length: expected a number or a list, got '2020-01-01'",
    ),
    "sexagesimal": (  # YAML 1.1 read 1:30 as 90
        BASE.replace("  tolerance: 0.01\n", "  tolerance: 1:30\n"),
        "controller.tolerance: expected number, got '1:30'",
    ),
    "a set": (BASE.replace("model: exact", "model: !!set {a, b}"), "arm.model"),
    # numbers and sizes
    "nan radius": (_y(_scene(obstacles__0__radius=float("nan"))), "obstacles[0].radius: expected a finite number"),
    "radius 1e300": (_y(_scene(obstacles__0__radius=1e300)), "obstacles[0].radius: expected <= 100"),
    "rest_length 1e300": (_y(_scene(arm__rest_length=1e300)), "arm.rest_length"),
    "coordinate 1e300": (_y(_scene(targets__0__0=1e300)), "targets[0][0]: expected <= 1000"),
    "actuator radius 1e-300": (_y(_scene(arm__actuator_radius=1e-300)), "arm.actuator_radius"),
    "modal order 170": (_y(_scene(arm__model="modal", arm__modal_order=170)), "arm.modal_order: expected <= 40"),
    "odd modal order": (_y(_scene(arm__model="modal", arm__modal_order=7)), "arm.modal_order"),
    "a billion sections": (_y(_scene(arm__sections=10**9)), "arm.sections: expected <= 20"),
    "bands x sensors": (_y(_scene(sensing__bands=100000)), "sensing.bands: expected <= 64"),
    "sensors": (_y(_scene(sensing__sensors_per_band=10**6)), "sensing.sensors_per_band"),
    "ideal samples": (_y(_scene(sensing__samples_per_section=10**7)), "sensing.samples_per_section"),
    "neighbours": (_y(_scene(sensing__max_neighbours=10**6)), "sensing.max_neighbours: expected <= 64"),
    "neighbour margin": (_y(_scene(sensing__neighbour_margin=-0.001)), "sensing.neighbour_margin"),
    "clearance samples": (_y(_scene(controller__clearance_samples=10**8)), "controller.clearance_samples"),
    "stall window": (_y(_scene(controller__stall_window=10**9)), "controller.stall_window"),
    "steps": (_y(_scene(controller__max_steps_per_target=10**12)), "controller.max_steps_per_target"),
    "restarts": (_y(_scene(controller__max_restarts=10**6)), "controller.max_restarts"),
    "ring points": (_y(_scene(obstacles__0__ring_points=10**6)), "obstacles[0].ring_points"),
    "ring spacing": (_y(_scene(obstacles__0__ring_spacing=1e-9)), "obstacles[0].ring_spacing"),
    "ring total": (
        _y(_scene(obstacles__0__centerline=[[0, 0, 0.5], [0, 0, 500]], obstacles__0__ring_spacing=1e-4)),
        "wall-ring points",
    ),
    "dt": (_y(_scene(controller__dt=100.0)), "controller.dt"),
    "zero weight": (_y(_scene(controller__weights=[0.0] * 12)), "controller.weights[0]"),
    "malformed offsets": (_y(_scene(arm__offsets=[1, 2])), "arm.offsets[0]"),
    "offsets of the wrong count": (
        _y(_scene(arm__offsets=[RIGID])),
        "arm: offsets: expected 2 4 x 4 transforms (one per joint between sections), got shape (1, 4, 4)",
    ),
    "offsets not rigid": (
        _y(_scene(arm__offsets=[[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], RIGID])),
        "rigid",
    ),  # fmt: skip
    "path times": (
        _y(
            _scene(
                obstacles=[
                    {"type": "sphere", "radius": 0.01, "path": {"times": [1, 0], "centers": [[1, 0, 0], [1, 1, 0]]}}
                ]
            )
        ),
        "strictly increasing",
    ),  # fmt: skip
    "path lengths": (
        _y(
            _scene(
                obstacles=[
                    {"type": "sphere", "radius": 0.01, "path": {"times": [0, 1, 2], "centers": [[1, 0, 0], [1, 1, 0]]}}
                ]
            )
        ),
        "equal length",
    ),  # fmt: skip
    "start outside": (_y(_scene(arm__start=[1.0] * 12)), "arm.start"),
    "repeated centerline point": (_y(_scene(obstacles__0__centerline=[[0, 0, 0.5], [0, 0, 0.5]])), "repeated"),
    "escape sequence in name": (
        BASE.replace("name: paper-tube", 'name: "\\e[2J"'),
        "name: expected text without control",
    ),
    "long name": (_y(_scene(name="n" * 5000)), "name: expected at most 200 characters, got 5000"),
    "one file many times": (
        _y(
            _scene(
                obstacles=[
                    {
                        "type": "tube",
                        "centerline": [[0, 0, 0.5], [0, 0, 40]],
                        "radius": 0.1,
                        "ring_spacing": 0.01,
                        "ring_points": 120,
                    }
                ]
                * 4,
                targets=[[0.0, 0.0, 0.3]],
            )
        ),
        "more than 1500000 points in all",
    ),  # fmt: skip
    "points file name too long": (
        _y(_scene(obstacles=[{"type": "points", "file": "x" * 4000 + ".npy"}])),
        "obstacles[0].file: cannot use the path",
    ),  # fmt: skip
    # semantics
    "r_s above r_c": (_y(_scene(controller__collision_distance=0.03)), "controller.collision_distance: expected"),
    "r_s equal to r_c": (_y(_scene(controller__collision_distance=0.025)), "collision_distance (r_s) <"),
    "range below r_c": (_y(_scene(sensing__range=0.01)), "sensing.range"),
    "target inside a sphere": (
        _y(_scene(obstacles=[{"type": "sphere", "radius": 0.02, "center": [0.0, 0.0, 0.5]}], targets=[[0, 0, 0.51]])),
        "targets[0]: target 1 [0.0, 0.0, 0.51] lies inside obstacles[0]",
    ),
    "target near a tube wall": (_y(_scene(targets=[[0.058, 0.0, 0.47]])), "targets[0]: target 1"),
    "target on a point": (
        _y(_scene(obstacles=[{"type": "points", "points": [[0.1, 0.0, 0.3]]}], targets=[[0.1, 0.001, 0.3]])),
        "within collision_distance",
    ),
}


def _file_cases(d: Path) -> dict[str, tuple]:
    """Cases that need files beside the scenario."""
    out = {}
    # a points file of each bad kind
    np.save(d / "complex.npy", np.zeros((4, 3), dtype=complex))
    np.save(d / "objects.npy", np.array([[1, 2, 3]], dtype=object), allow_pickle=True)
    np.save(d / "flat.npy", np.zeros(6))
    np.save(d / "nan.npy", np.full((2, 3), np.nan))
    np.save(d / "far.npy", np.full((2, 3), 1e9))
    np.save(d / "good.npy", np.ones((5, 3)))
    raw = (d / "good.npy").read_bytes()
    (d / "lie.npy").write_bytes(raw.replace(b"(5, 3)", b"(9999999999, 3)".ljust(6)))
    (d / "cut.npy").write_bytes(raw[:-8])
    (d / "text.csv").write_text("x,y,z\n1,2,3\n")
    (d / "cols.csv").write_text("1,2\n3,4\n")
    (d / "empty.csv").write_text("")
    (d / "cloud.ply").write_text("ply\n")  # a header cut short
    (d / "cloud.las").write_text("LASF")
    (d / "folder.npy").mkdir()
    with open(d / "big.npy", "wb") as f:
        f.truncate(MAX_DATA_BYTES + 1)
    with open(d / "big.yaml", "wb") as f:
        f.truncate(MAX_SCENARIO_BYTES + 1)
    os.mkfifo(d / "fifo.yaml")
    os.mkfifo(d / "fifo.npy")
    os.symlink("/dev/zero", d / "zero.npy")

    def pts(name):
        return _y(_scene(obstacles=[{"type": "points", "file": name}], targets=[[0.0, 0.0, 0.5]]))

    for name, msg in {
        "complex.npy": "real numbers",
        "objects.npy": "Python objects",
        "flat.npy": "shape (m, 3)",
        "nan.npy": "finite",
        "far.npy": "within +-1000",
        "lie.npy": "the .npy header announces",
        "cut.npy": "the .npy header announces",
        "text.csv": "x,y,z numbers",
        "cols.csv": "shape (m, 3)",
        "empty.csv": "at least one point",
        "cloud.ply": "cannot read the .ply scan",
        "cloud.las": "expected a .csv or .npy or .pcd or .ply or .xyz file",
        "folder.npy": "a directory",
        "big.npy": "file too large",
        "fifo.npy": "a FIFO",
        "zero.npy": "a character device",
    }.items():
        out[f"points file {name}"] = (pts(name), msg)
    out["points file with a NUL in its name"] = (pts("a\x00b.npy"), "obstacles[0].file")
    return out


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


def _tree(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


def _check_rejected(code, out, err, expected, t):
    assert code == 2, (code, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith("contarm: error: "), err
    assert expected in err, err
    assert t < 2.0, f"{t:.2f} s"


@pytest.mark.parametrize("case", list(CASES))
def test_hostile_scenario_rejected(tmp_path, capsys, case):
    content, expected = CASES[case]
    f = tmp_path / "bad.yaml"
    (f.write_bytes if isinstance(content, bytes) else f.write_text)(content)
    before = _tree(tmp_path)
    t0 = time.perf_counter()
    code, out, err = _cli(["run", f, "--out", tmp_path / "o", "--plot", tmp_path / "p.png"], capsys)
    _check_rejected(code, out, err, expected, time.perf_counter() - t0)
    assert "bad.yaml" in err
    assert _tree(tmp_path) == before  # nothing written
    with pytest.raises(ScenarioError):
        load_scenario(f)


def test_hostile_files_rejected(tmp_path, capsys):
    cases = _file_cases(tmp_path)
    cases["scenario /dev/zero"] = (None, "/dev/zero: expected a regular file, got a character device")
    cases["scenario is a folder"] = (None, "expected a regular file, got a directory")
    cases["scenario is a FIFO"] = (None, "a FIFO")
    cases["scenario too large"] = (None, "file too large")
    targets = {"scenario /dev/zero": "/dev/zero", "scenario is a folder": tmp_path / "folder.npy",
               "scenario is a FIFO": tmp_path / "fifo.yaml", "scenario too large": tmp_path / "big.yaml"}  # fmt: skip
    for name, (content, expected) in cases.items():
        f = targets.get(name)
        if f is None:
            f = tmp_path / "bad.yaml"
            f.write_text(content)
        before = _tree(tmp_path)
        t0 = time.perf_counter()
        code, out, err = _cli(["run", f, "--out", tmp_path / "o"], capsys)
        try:
            _check_rejected(code, out, err, expected, time.perf_counter() - t0)
        except AssertionError as e:
            raise AssertionError(f"{name}: {e}") from None
        assert _tree(tmp_path) == before, name


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["run", "paper-tube", "--out", "{f}/x"], "--out: {f} is a file, not a folder"),
        (["run", "paper-tube", "--out", "{f}"], "--out: {f} is a file; expected a folder"),
        (["run", "paper-tube", "--plot", "{f}/x.png"], "--plot: {f} is a file, not a folder"),
        (["run", "paper-tube", "--plot", "{d}/sub"], "expected a .png"),
        (["run", "paper-tube", "--plot", "{d}/dir.png"], "--plot: {d}/dir.png is a folder"),
        (["run", "paper-tube", "--html", "/proc/contarm.html"], "--html: cannot write in /proc"),
        (["run", "paper-tube", "--animate", "/proc/1/x/y.gif"], "--animate:"),
        (["run", "paper-tube", "--out", "{d}/foreign"], "holds 'mine.txt', not an output of contarm"),
        (["run", "paper-tube", "--out", "{d}/o", "--plot", "{d}/o/p.png"], "inside --out"),
        (["example", "paper-tube", "-o", "{d}"], "--output: {d} is a folder"),
        (["example", "paper-tube", "-o", "{f}/x.yaml"], "--output: {f} is a file, not a folder"),
        (["example", "nope"], "unknown built-in scenario"),
        (["example", "paper-tube", "-o", "{d}/" + "x" * 300 + ".yaml"], "--output: cannot use"),
        (["run", "x" * 5000], "cannot use the path"),
        (["bench", "--out", "{f}/b"], "--out: {f} is a file, not a folder"),
        (["bench", "--seeds", "1000000000"], "--seeds: expected 1 to 10000"),
        (["bench", "--workers", "0"], "--workers"),
        (["bench", "--families", "cubes"], "--families"),
        (["plot-gains", "--gain", "nan"], "argument --gain: expected a finite number"),
        (["plot-gains", "--range", "inf"], "argument --range: expected a finite number"),
        (["plot-gains", "--gain", "-1"], "--gain: expected 0 to 1e6"),
        (["plot-gains", "-o", "{d}/dir.png"], "--output: {d}/dir.png is a folder"),
        (["run", "paper-tube", "--backend", "cuda"], "argument --backend"),
        (["run"], "the following arguments are required"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_options_and_output_paths(tmp_path, capsys, argv, expected):
    f = tmp_path / "afile"
    f.write_text("x")
    (tmp_path / "dir.png").mkdir()
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "mine.txt").write_text("keep")
    sub = {"{f}": str(f), "{d}": str(tmp_path)}

    def fill(s):
        for k, v in sub.items():
            s = s.replace(k, v)
        return s

    before = _tree(tmp_path)
    t0 = time.perf_counter()
    code, out, err = _cli([fill(a) for a in argv], capsys)
    _check_rejected(code, out, err, fill(expected), time.perf_counter() - t0)
    assert _tree(tmp_path) == before


def test_a_large_sphere_costs_little(tmp_path):
    """A 3 m sphere (2.6 GB and 30 s before the samples were bounded) loads and plans at once."""
    d = _scene(obstacles=[{"type": "sphere", "radius": 3.0, "center": [4.0, 0.0, 0.3]}])
    f = tmp_path / "big-sphere.yaml"
    f.write_text(_y(d))
    t0 = time.perf_counter()
    sc = load_scenario(f)
    assert len(sc.obstacles[0].sensed_points()) <= 8192
    import contarm

    res = contarm.plan(sc, backend="numpy")
    assert res.success and time.perf_counter() - t0 < 10


def test_reach_warning(tmp_path, capsys):
    d = _scene(targets=[[0.0, 0.0, 0.5], [0.0, 0.0, 3.0]], controller={"max_steps_per_target": 20})
    d["obstacles"] = []
    f = tmp_path / "far.yaml"
    f.write_text(_y(d))
    code, out, err = _cli(["run", f], capsys)
    assert code == 1 and "FAILED" in out
    assert "contarm: warning:" in err and "target 2 [0.0, 0.0, 3.0] is beyond the arm's reach" in err


def test_yaml_loader_units():
    assert load_yaml("a: 1\nb: [1, 2]\n") == {"a": 1, "b": [1, 2]}
    assert load_yaml("base: &b {x: 1}\nc:\n  <<: *b\n  y: 2\n") == {"base": {"x": 1}, "c": {"x": 1, "y": 2}}
    assert load_yaml("") is None
    with pytest.raises(InputError, match=r"^3:1: duplicate key 'a' \(first at 1:1\)$"):
        load_yaml("a: 1\nb: 2\na: 3\n")


@pytest.mark.parametrize(
    "text, value",
    [
        ("off", "off"), ("no", "no"), ("y", "y"), ("on", "on"),  # YAML 1.1's booleans: text here
        ("true", True), ("False", False), ("TRUE", True), ("~", None), ("null", None), ("", None),
        ("1:30", "1:30"), ("=", "="), ("2026-12-22", "2026-12-22"), ("0b101", "0b101"), ("1_000", "1_000"),
        ("010", 10), ("+7", 7), ("0o17", 15), ("0x1f", 31),  # 1.1: 010 was 8, 1:30 was 90
        ("1e-3", 1e-3), (".5", 0.5), ("5.", 5.0), ("1.5e3", 1500.0), ("-.inf", -math.inf), ("1e400", math.inf),
    ],
)  # fmt: skip
def test_plain_scalars_follow_yaml_1_2_core_schema(text, value):
    assert load_yaml(f"a: {text}")["a"] == value
    assert type(load_yaml(f"a: {text}")["a"]) is type(value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: !!float 1:30", "1:4: expected a number (1.5, 1e-3, .inf), got '1:30'"),  # 1.1's constructors: 90
        ("a: !!bool off", "1:4: expected true or false, got 'off'"),
        ("a: !!int 1_000", "1:4: expected an integer (decimal, 0o17 or 0x1f), got '1_000'"),
        ("%YAML 1.1\n---\na: 010\n", "1:1: a %YAML 1.1 document: contarm reads YAML 1.2"),
        ("  # a comment\n%YAML 1.1\n---\na: off\n", "2:1: a %YAML 1.1 document: contarm reads YAML 1.2"),
        ("x: &b {c: 1}\na: {<<: *b, <<: {c: 2}}\n", "2:13: duplicate key '<<' (first at 2:5)"),
    ],
)
def test_explicit_tags_directives_and_merges_keep_to_the_core_schema(text, message):
    with pytest.raises(InputError) as e:
        load_yaml(text)
    assert str(e.value).startswith(message), str(e.value)
    assert load_yaml("a: !!float 5\nb: !!int 010\nc: !!bool True\nd: !!str 010\n") == {
        "a": 5.0,
        "b": 10,
        "c": True,
        "d": "010",
    }
    assert load_yaml("%YAML 1.2\n---\na: 010\n") == {"a": 10}


def test_a_scenario_named_off_loads_and_written_names_read_back(tmp_path, capsys):
    """``name: off`` was "expected string, got False" (YAML 1.1); a name that the core schema
    would read as a number is written quoted by ``contarm example``-style dumps."""
    from contarm.scenarios._scenario import dump_yaml

    d = _scene()
    d["name"] = "off"
    f = tmp_path / "off.yaml"
    f.write_text(_y(d).replace("name: 'off'", "name: off"))
    assert "name: off\n" in f.read_text()
    assert contarm.load_scenario(str(f)).name == "off"
    code, _, err = _cli(["run", f, "--set", "sensing.tip_band=no"], capsys)
    assert code == 2 and "--set sensing.tip_band='no': expected boolean, got 'no'" in err, err
    for name in ("1e5", "0o7", "off", "1:30", "010"):
        assert load_yaml(dump_yaml({"name": name}))["name"] == name


def test_values_are_echoed_as_yaml_spells_them(tmp_path, capsys):
    """A message quotes a value as the file or ``--set`` wrote it: ``null``, ``true``, not
    Python's ``None``, ``True`` (also inside a list)."""
    f = tmp_path / "s.yaml"
    f.write_text(_y(_scene()))
    code, _, err = _cli(["run", f, "--set", "controller.tolerance=null"], capsys)
    assert code == 2 and "--set controller.tolerance=null: expected number, got null" in err, err
    code, _, err = _cli(["run", f, "--set", "sensing.mode=true"], capsys)
    assert code == 2 and "--set sensing.mode=true: expected 'bands' or 'ideal', got true" in err, err
    assert "None" not in err and "True" not in err
    code, _, err = _cli(["run", f, "--set", "sensing.nosuch=1"], capsys)  # a section's keys, as choices
    assert code == 2 and "unknown key 'nosuch' (expected one of 'bands', 'estimate_velocity', " in err, err
    assert "'sensors_per_band' or 'tip_band')" in err and "[" not in err, err
    # a bad item of a list given by --set: which item
    code, _, err = _cli(["run", f, "--set", "controller.weights=[1,1,1,1,1,1,1,1,1,1,1,true]"], capsys)
    assert code == 2 and ": controller.weights[11]: expected number, got true" in err, err
    d = _scene()
    d["targets"] = [[0.0, None, 0.5]]
    f.write_text(_y(d))
    code, _, err = _cli(["run", f], capsys)
    assert code == 2 and "targets[0][1]: expected number, got null" in err, err


def test_a_new_collision_distance_moves_the_default_planning_margin(tmp_path, capsys):
    """``--set controller.collision_distance`` (``with_settings``) worked out the planning margin's
    default again only when the file gave none: the old default (r_s + 3 mm) was carried over, so
    0.01 was refused against a margin of 0.008 the user never set, and 0.03 blamed that margin, not
    critical_distance.  A margin the user set is kept."""
    sc = contarm.example("paper-tube")
    assert sc.planning["margin"] == pytest.approx(0.008)
    assert sc.with_settings(controller={"collision_distance": 0.01}).planning["margin"] == pytest.approx(0.013)
    kept = sc.with_settings(planning={"margin": 0.02}).with_settings(controller={"collision_distance": 0.01})
    assert kept.planning["margin"] == pytest.approx(0.02)
    with pytest.raises(contarm.scenarios.ScenarioError, match="planning.margin"):
        sc.with_settings(planning={"margin": 0.009}).with_settings(controller={"collision_distance": 0.01})
    code, _, err = _cli(["run", "paper-tube", "--out", tmp_path / "o", "--set", "controller.collision_distance=0.03"],
                        capsys)  # fmt: skip
    assert code == 2 and "collision_distance (r_s) < critical_distance (r_c, 0.025), got 0.03" in err, err
    assert not (tmp_path / "o").exists()


def test_offsets_that_are_not_rigid_are_named_with_their_index():
    from contarm.kinematics import Arm

    good = np.eye(4)
    bad = {
        "a rotation part with max |R R^T - I| = 3": np.diag([1.0, 2.0, 1.0, 1.0]),
        "a reflection (det R = -1)": np.diag([1.0, -1.0, 1.0, 1.0]),
        "last row [0, 0, 0.5, 1]": np.vstack([np.eye(4)[:3], [0, 0, 0.5, 1]]),
    }
    for got, T in bad.items():
        with pytest.raises(ValueError) as e:
            Arm(3, offsets=[good, T])
        assert str(e.value).startswith("offsets[1]: expected a rigid homogeneous transform") and got in str(e.value)
    Arm(3, offsets=[good, good])  # and a rigid one loads, to the tolerance (a rotation with 6 decimals)
    c, s_ = 0.866025, 0.5
    Arm(3, offsets=[good, [[1, 0, 0, 0], [0, c, -s_, 0], [0, s_, c, 0], [0, 0, 0, 1]]])
    Arm(1, offsets=[])  # a one-section arm has no offsets: [] is its one value
    for off, words in [
        ([good], "offsets: expected 2 4 x 4 transforms (one per joint between sections), got shape (1, 4, 4)"),
        ([good, [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]]], "lists of uneven lengths"),
        ([good, np.full((4, 4), np.nan)], "offsets[1][0][0]: expected a finite number, got nan"),
    ]:  # fmt: skip
        with pytest.raises(ValueError) as e:
            Arm(3, offsets=off)
        assert words in str(e.value), str(e.value)


def test_python_dicts_are_checked_too():
    """The same boundary for dicts built in Python: recursion, odd keys and odd values."""
    from contarm import Scenario

    d = _scene()
    d["arm"]["loop"] = d["arm"]
    with pytest.raises(ScenarioError, match="nested deeper"):
        Scenario.from_dict(d)
    d = _scene()
    d["sensing"][3] = 1
    with pytest.raises(ScenarioError, match="expected text keys"):
        Scenario.from_dict(d)
    d = _scene(arm__sections=10**400)
    with pytest.raises(ScenarioError, match="sane size"):
        Scenario.from_dict(d)
    d = _scene(name=object())
    with pytest.raises(ScenarioError, match="got object"):
        Scenario.from_dict(d)


_MEMORY_SCRIPT = r"""
import json, resource, sys, time
from contarm.cli import main
times = {}
for f in sys.argv[1:]:
    t0 = time.perf_counter()
    try:
        code = main(["run", f])
    except SystemExit as e:
        code = e.code
    times[f] = (code, time.perf_counter() - t0)
# VmHWM is this process's own peak: ru_maxrss keeps the parent's peak across a (v)fork + exec on Linux
hwm = [int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:")]
rss = hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"maxrss_kb": rss, "times": times}))
"""


def test_peak_memory_over_every_rejected_file(tmp_path):
    files = []
    for i, (content, _) in enumerate(CASES.values()):
        f = tmp_path / f"c{i}.yaml"
        (f.write_bytes if isinstance(content, bytes) else f.write_text)(content)
        files.append(str(f))
    for i, (content, _) in enumerate(_file_cases(tmp_path).values()):
        f = tmp_path / f"f{i}.yaml"
        f.write_text(content)
        files.append(str(f))
    files += ["/dev/zero", str(tmp_path / "big.yaml")]
    r = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, *files], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert "Traceback" not in r.stderr
    assert res["maxrss_kb"] < 1 << 20, res["maxrss_kb"]  # < 1 GiB
    slow = {f: v for f, v in res["times"].items() if v[0] != 2 or v[1] > 2.0}
    assert not slow, slow


# ------------------------------------------------------------------ property tests
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_HOSTILE_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.lists(st.floats(-1e6, 1e6), max_size=5),
    st.lists(st.lists(st.floats(-2, 2), min_size=3, max_size=3), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


def _paths(d, prefix=()):
    """Every (path) to a value in a nested dict/list."""
    out = []
    items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list) else []
    for k, v in items:
        out.append((*prefix, k))
        out += _paths(v, (*prefix, k))
    return out


_BASE_DICT = _scene()
_BASE_DICT["attractors"] = [{"center": [-0.08, 0.0, 0.3], "radius": 0.01}]
_BASE_DICT["obstacles"].append(
    {"type": "sphere", "radius": 0.02, "path": {"times": [0, 1], "centers": [[1, 0, 0], [1, 1, 0]]}}
)
_ALL_PATHS = _paths(_BASE_DICT)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits=st.lists(st.tuples(st.sampled_from(_ALL_PATHS), _HOSTILE_VALUES), min_size=1, max_size=3))
def test_property_any_edit_is_a_scenario_or_a_scenario_error(edits):
    """Any value anywhere in a scenario: it loads, or it raises ScenarioError (nothing else)."""
    import copy

    from contarm import Scenario

    d = copy.deepcopy(_BASE_DICT)
    for path, value in edits:
        node = d
        try:
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        Scenario.from_dict(d)
    except ScenarioError:
        pass


@settings(max_examples=300, deadline=None)
@given(text=st.text(max_size=200))
def test_property_yaml_loader_raises_only_input_error(text):
    try:
        load_yaml(text)
    except InputError as e:
        assert "\n" not in str(e)


def test_fast_point_rows_agree_with_the_published_schema():
    """The fast check of long point lists rejects exactly what the published schema rejects."""
    import jsonschema

    from contarm.scenarios import SCENARIO_SCHEMA, validate_dict

    rng = np.random.default_rng(0)
    bad_values = [True, "1", None, 1e4, -1e4, [1.0], 1000.0, -1000.0, 0]
    for k in range(40):
        d = _scene()
        pts = rng.uniform(-1, 1, (30, 3)).tolist()
        i, j = int(rng.integers(30)), int(rng.integers(3))
        pts[i][j] = bad_values[k % len(bad_values)]
        if k % 7 == 0:
            pts[i] = pts[i][:2]
        d["obstacles"] = [{"type": "points", "points": pts}]
        ok_published = jsonschema.Draft202012Validator(SCENARIO_SCHEMA).is_valid(d)
        try:
            validate_dict(d)
            ok_fast = True
        except ScenarioError as e:
            ok_fast = False
            assert f"obstacles[0].points[{i}]" in str(e)
        assert ok_fast == ok_published, (k, pts[i])


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("damper_start", -1, "controller.damper_start: expected > 0, got -1"),
        ("damper_start", "x", "controller.damper_start: expected null or a number, got 'x'"),
        ("max_joint_speed", "fast", "controller.max_joint_speed: expected null or a number or a list, got 'fast'"),
        ("max_joint_speed", [0.1, -2], "controller.max_joint_speed[1]: expected > 0, got -2"),
        ("critical_rows", "sideways", "controller.critical_rows: expected one of 'promote', 'project' or 'tip-first'"),
        ("detour", "up", "controller.detour: expected 'visible' or 'sideways', got 'up'"),
        ("max_point_speed", 0, "controller.max_point_speed: expected > 0, got 0"),
        ("max_point_speed", "x", "controller.max_point_speed: expected null or a number, got 'x'"),
    ],
)
def test_a_nullable_or_alternative_field_names_the_alternative_that_fits(tmp_path, capsys, key, value, message):
    """A value of the right type but out of range is told its range (not "expected null")."""
    d = _scene()
    d["controller"] = {**d.get("controller", {}), key: value}
    f = tmp_path / "s.yaml"
    f.write_text(_y(d))
    assert main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and not (tmp_path / "o").exists()


def test_a_tiny_time_step_ends_cleanly_instead_of_filling_the_memory(tmp_path, capsys):
    """``controller.dt`` is any positive number; a global plan tracked at 1e-12 s steps would need
    some 10^10 states (it filled memory at ~100 MB/s): now the plan fails, exit 1, saying why."""
    from contarm.planning._hybrid import densify

    arm = contarm.Arm.paper()
    path = np.stack([arm.start, np.clip(arm.start + 0.01, arm.lower, arm.upper)])
    assert densify(arm, path, 1e-12, max_states=1000) is None
    assert len(densify(arm, path, 1e-3, max_states=1000)) <= 1000
    d = example_dict("paper-tube")
    d["targets"] = d["targets"][:2]
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(d))
    code, out, err = _cli(["run", f, "--backend", "numpy", "--set", "controller.dt=1e-12", "--out", tmp_path / "o"],
                          capsys)  # fmt: skip
    assert (
        code == 1
        and "takes more than 20000 tracking steps (the least of 20 x controller.max_steps_per_target and 200000) of dt = 1e-12 s"
        in out
    )
    assert (tmp_path / "o" / "summary.json").is_file()


def test_a_tracked_global_path_may_be_longer_than_the_reactive_step_budget():
    """A global path's tracking steps are not the reactive loop's ``max_steps_per_target`` (the
    bound above is 20 times that): a plan of 334 states is tracked with a budget of 20 steps
    (session 13's bound of 1 x the budget failed a trap scene of the bench)."""
    from contarm.planning import plan

    d = example_dict("paper-tube")
    arm = contarm.Scenario.from_dict(d).arm
    q = arm.lower + 0.8 * (arm.upper - arm.lower)
    d["targets"] = [arm.position(q, float(arm.n_sections)).tolist()]
    d["obstacles"] = [{"type": "sphere", "center": [5.0, 5.0, 5.0], "radius": 0.1}]
    d["planning"] = {"mode": "global"}
    d["controller"]["max_steps_per_target"] = 20
    r = plan(contarm.Scenario.from_dict(d), backend="numpy")
    states = [e["states"] for e in r.events if e["kind"] == "global-plan"]
    assert r.success, r.message
    assert len(states) == 1 and states[0] > 20 and len(r.t) >= states[0]


def test_an_output_name_too_long_for_its_temporary_is_refused_before_planning(tmp_path, capsys):
    """A legal name of 245 bytes is written through a temporary 10-14 bytes longer, past the usual
    255: refused up front (exit 2, naming the option), not after the plan with the temporary's name."""
    long = "a" * 245
    for opt, name in (("--plot", long + ".png"), ("--out", long)):
        code, out, err = _cli(["run", "paper-tube", "--backend", "numpy", opt, tmp_path / name], capsys)
        assert code == 2 and f"{opt}: the name of" in err and "is too long" in err and out == ""
        assert list(tmp_path.iterdir()) == []
