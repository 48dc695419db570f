"""contarm.Controller: measured readings in, joint velocities out; the same law as plan(); the
numpy and compiled controllers held equal; robustness to dropouts, stuck sensors, noise, late
ticks; run --log / replay."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import contarm
from contarm import _fast
from contarm.sensing import SimulatedSensors

needs_numba = pytest.mark.skipif(not _fast.available(), reason="numba not installed")


@pytest.fixture(scope="module")
def tube():
    return contarm.example("paper-tube")


def _session(sc, steps=40, backend="numpy", start=None):
    """Drive a Controller with simulated readings like plan() does; returns the q and qdot rows."""
    ctl = contarm.Controller.from_scenario(sc, backend=backend)
    src = SimulatedSensors.from_scenario(sc)
    q = sc.arm.start.copy() if start is None else start.copy()
    targets = list(np.asarray(sc.targets))
    qs, qds = [], []
    for k in range(steps):
        t = k * ctl.dt
        while len(targets) > 1 and np.linalg.norm(sc.arm.position(q, 3.0) - targets[0]) <= sc.controller["tolerance"]:
            targets.pop(0)
        target = targets[0]
        qd = ctl.step(q, src.read(q, t), target, t)
        qs.append(q.copy())
        qds.append(qd)
        q = np.clip(q + qd * ctl.dt, sc.arm.lower, sc.arm.upper)
    return np.array(qs), np.array(qds)


def test_layout_and_band_s(tube):
    ctl = contarm.Controller.from_scenario(tube, backend="numpy")
    assert ctl.readings_shape == (8, 8)  # 7 bands + the tip band, 8 sensors
    assert ctl.band_s[-1] == 3.0 and np.all(np.diff(ctl.band_s) > 0)


def test_the_controller_is_plans_step(tube):
    """Simulated readings -> Controller.step -> integration is the numpy planner's trajectory."""
    res = contarm.plan(tube, backend="numpy")
    qs, _ = _session(tube, steps=60)
    np.testing.assert_array_equal(qs, res.q[:60])


def test_from_arm_and_settings_equals_from_scenario(tube):
    a = contarm.Controller.from_scenario(tube, backend="numpy")
    b = contarm.Controller(tube.arm, tube.sensing, tube.controller, backend="numpy")
    q = tube.arm.start + 0.01
    r = np.full(a.readings_shape, np.inf)
    r[3, 2] = 0.02
    np.testing.assert_array_equal(a.step(q, r, tube.targets[0], 0.0), b.step(q, r, tube.targets[0], 0.0))


def test_sensor_direction_convention(tube):
    """Sensor j of a band looks along cos(psi_j) X + sin(psi_j) Y of the band frame: a reading
    on it makes a detection whose repelling direction is the opposite."""
    ctl = contarm.Controller.from_scenario(tube, backend="numpy")
    q = tube.arm.start.copy()
    q[0] = 0.03  # bent: the band frames are not the world frame
    for b, j in ((2, 0), (4, 3)):
        r = np.full(ctl.readings_shape, np.inf)
        r[b, j] = 0.02
        ctl.reset()
        ctl.step(q, r, tube.targets[0], 0.0)
        dg = ctl.diagnostics
        T = tube.arm.transform(q, ctl.band_s[b])
        psi = 2 * np.pi * j / ctl.readings_shape[1]
        look = T[:3, :3] @ [np.cos(psi), np.sin(psi), 0.0]
        assert dg["detections"] == 1 and dg["s"][0] == ctl.band_s[b]
        np.testing.assert_allclose(dg["direction"][0], -look, atol=1e-12)
        assert dg["active"] == 1 and 0 < dg["weight"][0] <= 1


def test_bad_shapes_are_one_clear_error(tube):
    ctl = contarm.Controller.from_scenario(tube, backend="numpy")
    q, g = tube.arm.start, tube.targets[0]
    with pytest.raises(ValueError, match=r"Expected readings of shape \(8, 8\).*got \(7, 8\)"):
        ctl.step(q, np.full((7, 8), np.inf), g, 0.0)
    with pytest.raises(ValueError, match=r"Expected q of shape \(12,\), got \(11,\)"):
        ctl.step(q[:11], np.full((8, 8), np.inf), g, 0.0)
    with pytest.raises(ValueError, match="Expected finite q"):
        ctl.step(q * np.nan, np.full((8, 8), np.inf), g, 0.0)


def test_settings_are_validated_like_a_scenario(tube):
    with pytest.raises(contarm.ScenarioError, match="controller.repel_gain"):
        contarm.Controller(tube.arm, controller={"repel_gain": "x"})


def _near_wall_pose(sc):
    """A pose along a short simulated session where several sensors read the tube wall."""
    qs, _ = _session(sc, steps=500)
    src = SimulatedSensors.from_scenario(sc)
    counts = [np.isfinite(src.read(q, 0.0)).sum() for q in qs]
    k = int(np.argmax(counts))
    assert counts[k] >= 3
    return qs[k], k


def test_robustness(tube):
    """Documented behaviour (docs/controller.md): NaN is a dropout (nothing in range), readings
    beyond the range are nothing, a stuck sensor is an obstacle that stays, noise moves qdot
    continuously, a late tick is bounded and keeps the joint limits."""
    ctl = contarm.Controller.from_scenario(tube, backend="numpy")
    src = SimulatedSensors.from_scenario(tube)
    q, k = _near_wall_pose(tube)
    g = np.asarray(tube.targets[min(k // 25, len(tube.targets) - 1)])
    t = 1.0
    r = src.read(q, t)

    def step(rr, tt=t):
        ctl.reset()
        return ctl.step(q, rr, g, tt)

    base = step(r)
    nan = np.where(np.isfinite(r), r, np.nan)
    np.testing.assert_array_equal(step(nan), base)  # NaN where nothing is: the same as inf
    far = np.where(np.isfinite(r), r, 0.3)
    np.testing.assert_array_equal(step(far), base)  # beyond the range: nothing
    # a dropout of every sensor that sees something: the law with nothing sensed
    none = step(np.full_like(r, np.nan))
    np.testing.assert_array_equal(none, step(None))
    assert np.max(np.abs(none - base)) > 1e-6  # the readings did matter
    # noise of 0.1 mm on every reading: qdot moves by little (no velocity state after reset)
    rng = np.random.default_rng(0)
    noisy = r + rng.normal(0, 1e-4, r.shape)
    assert np.max(np.abs(step(noisy) - base)) < 0.05 * max(np.max(np.abs(base)), 1e-3) + 1e-3
    # a stuck sensor: it reads 1.5 cm for ten ticks while the arm moves: a persistent
    # obstacle; qdot stays finite and within the limits, and the detection is there each tick
    ctl.reset()
    qq = q.copy()
    for i in range(10):
        rr = src.read(qq, t + i * ctl.dt)
        rr[2, 5] = 0.015
        qd = ctl.step(qq, rr, g, t + i * ctl.dt)
        assert np.all(np.isfinite(qd))
        assert np.any(np.isclose(ctl.diagnostics["distance"], 0.015))
        qn = qq + qd * ctl.dt
        assert np.all(qn >= tube.arm.lower - 1e-12) and np.all(qn <= tube.arm.upper + 1e-12)
        qq = np.clip(qn, tube.arm.lower, tube.arm.upper)
    # a late tick (3 dt): the approach-speed estimate uses the real interval; qdot stays bounded
    ctl.reset()
    ctl.step(q, r, g, t)
    late = ctl.step(q, r, g, t + 3 * ctl.dt)
    ontime = (ctl.reset(), ctl.step(q, r, g, t), ctl.step(q, r, g, t + ctl.dt))[-1]
    np.testing.assert_allclose(late, ontime, atol=1e-12)  # a still arm, still readings: no approach either way
    # a repeated or earlier time stamp: no speed estimate (the step is as after a reset)
    ctl.reset()
    ctl.step(q, r, g, t)
    np.testing.assert_allclose(ctl.step(q, r, g, t), base, atol=1e-12)


@needs_numba
def test_compiled_controller_equals_numpy_twin():
    """The compiled Controller.step (group_readings + control kernels) held to its numpy twin one
    step at a time on the random scenes of tests/test_twins.py (every law, both sensing modes,
    attractors, moving obstacles), the band state built from the same history."""
    from tests.test_twins import random_scene

    seen = set()
    for seed in range(30):
        sc, _ = random_scene(seed)
        mode, law = sc.sensing["mode"], sc.controller["law"]
        if (mode, law) in seen and seed >= 8:
            continue
        seen.add((mode, law))
        if mode == "ideal":  # a standalone controller has no secant rows (they need the obstacles)
            sc = sc.with_settings(sensing={"second_order": False})
        a = contarm.Controller.from_scenario(sc, backend="numba")
        b = contarm.Controller.from_scenario(sc, backend="numpy")
        assert (a.backend, b.backend) == ("numba", "numpy")
        src = SimulatedSensors.from_scenario(sc)
        q, g = sc.arm.start.copy(), np.asarray(sc.targets[0])
        for k in range(10):
            t = k * a.dt
            r = src.read(q, t)
            qa, qb = a.step(q, r, g, t), b.step(q, r, g, t)
            assert np.max(np.abs(qa - qb)) < 1e-9, f"seed {seed} ({mode}, {law}) step {k}"
            da, db = a.diagnostics, b.diagnostics
            assert da["detections"] == db["detections"] and da["active"] == db["active"]
            if law != "qp":  # (qp: at a bound to 1e-9, where rounding may sit)
                np.testing.assert_array_equal(da["saturated"], db["saturated"])
            assert np.isclose(da["tip_residual"], db["tip_residual"], rtol=1e-8, atol=1e-9)  # qdot's rounding x J_e
            q = np.clip(q + qa * a.dt, sc.arm.lower, sc.arm.upper)
        kernel = a._k_bands if mode == "bands" else a._k_ideal
        assert kernel.fn is not None and kernel.fn is not kernel.disp  # the entry point was called
    want = {(m, w) for m in ("bands", "ideal") for w in ("paper", "chiaverini", "distance", "qp")}
    assert want <= seen, sorted(want - seen)


@needs_numba
def test_compiled_bad_shape_and_out(tube):
    ctl = contarm.Controller.from_scenario(tube, backend="numba")
    with pytest.raises(ValueError, match=r"Expected readings of shape \(8, 8\)"):
        ctl.step(tube.arm.start, np.zeros((8, 7)), tube.targets[0], 0.0)
    with pytest.raises(ValueError, match="Expected finite q"):  # checked inside the kernel
        ctl.step(tube.arm.start * np.nan, np.zeros((8, 8)), tube.targets[0], 0.0)
    out = np.empty(tube.arm.dof)
    r = np.full((8, 8), np.inf)
    got = ctl.step(tube.arm.start, r, tube.targets[0], 0.0, out=out)
    assert got is out and np.all(np.isfinite(out))
    # after the first call the kernel's entry point takes the arguments as they are: readings,
    # q and target of other dtypes and layouts must be converted first, not misread
    r = np.full((8, 8), np.inf)
    r[2, 3], r[5, 0] = 0.02, 0.035
    q = tube.arm.start + 0.01
    ctl.reset()
    want = ctl.step(q, r, tube.targets[0], 0.1).copy()
    for rr, qq, gg in ((np.asfortranarray(r), q, tube.targets[0]), (r.astype(np.float32), list(q), list(tube.targets[0])),
                       (np.hstack([r, r])[:, :8], q[None, :][0], np.asarray(tube.targets[0])[::1])):  # fmt: skip
        ctl.reset()
        np.testing.assert_allclose(ctl.step(qq, rr, gg, 0.1), want, rtol=1e-6 if rr.dtype == np.float32 else 0)


def test_log_and_replay(tmp_path, tube, capsys):
    from contarm.cli import main

    log = tmp_path / "run.csv"
    sc = tube.to_dict()
    sc["targets"] = sc["targets"][:3]
    import yaml

    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(sc))
    assert main(["run", str(f), "--backend", "numpy", "--log", str(log), "--quiet"]) == 0
    assert main(["replay", str(log), "--backend", "numpy", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)  # the recorded commands back: no tick, no joint
    assert report["max_abs_diff"] == 0.0 and report["tick"] is None and report["joint"] is None
    # the same backend gives the recorded commands back exactly: said so (not "0 at tick 0"); another
    # setting differs somewhere, and the place is named
    assert main(["replay", str(log), "--backend", "numpy"]) == 0
    out = capsys.readouterr().out
    assert "largest |qdot - recorded| 0 (the recorded commands, to the bit)" in out and "at tick" not in out, out
    assert main(["replay", str(log), "--backend", "numpy", "--set", "controller.tip_gain=2.5"]) == 0
    assert " at tick " in capsys.readouterr().out
    from contarm.io import read_control_log

    settings, cols, data = read_control_log(log)
    assert cols[:3] == ["tick", "t", "l1_1"] and data.shape[1] == 2 + 12 + 3 + 64 + 12
    assert main(["replay", str(log), "--set", "controller.repel_gain=x"]) == 2
    with pytest.raises(SystemExit) as e:  # argparse's own: one line, exit 2
        main(["replay", str(log), "--set", "nope=1"])
    assert e.value.code == 2


def test_set_on_run_is_validated(tmp_path, capsys):
    from contarm.cli import main

    assert main(["run", "paper-tube", "--backend", "numpy", "--set", "controller.repel_gain=[1]"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.repel_gain" in err[0] and "expected" in err[0] and "got" in err[0]
    assert main(["run", "paper-tube", "--backend", "numpy", "--set", "sensing.bands=0", "--quiet"]) == 2
    assert "sensing.bands" in capsys.readouterr().err
    # a key set twice: the last value is applied, and it is the one blamed
    argv = ["run", "paper-tube", "--backend", "numpy", "--set", "sensing.bands=7", "--set", "sensing.bands=-3"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--set sensing.bands=-3" in err and "=7" not in err, err
    # an unknown key is blamed on its own --set, not on the section's last one
    argv = ["run", "paper-tube", "--set", "controller.bogus=1", "--set", "controller.repel_gain=3"]
    assert main(argv) == 2
    assert capsys.readouterr().err.startswith("contarm: error: --set controller.bogus=1: unknown key 'bogus'")
    # a check across two fields blames the one set (damper_start > damper_stop: damper_stop set)
    assert main(["run", "paper-tube", "--backend", "numpy", "--set", "controller.damper_stop=1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("contarm: error: --set controller.damper_stop=1: expected damper_start"), err
    assert main(["run", "paper-tube", "--backend", "numpy", "--set", "controller.tip_stop_behind=0.05"]) == 2
    err = capsys.readouterr().err
    assert "tip_stop_behind=0.05: expected damper_start (0.05" in err and "> tip_stop_behind (0.05" in err, err
    # in a file the same: the stop set (not damper_start, which was not) is the field named
    import yaml

    from contarm.scenarios import example_dict

    d = example_dict("paper-tube")
    d["controller"] = {**d.get("controller", {}), "tip_stop_behind": 0.05}
    f = tmp_path / "behind.yaml"
    f.write_text(yaml.safe_dump(d))
    assert main(["run", str(f), "--backend", "numpy", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"contarm: error: {f}: controller.tip_stop_behind: expected damper_start (0.05, the default"
    ), err
    d["controller"]["damper_start"] = 0.05  # both given: damper_start named, neither called a default
    f.write_text(yaml.safe_dump(d))
    assert main(["run", str(f), "--backend", "numpy", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert ": controller.damper_start: expected damper_start (0.05) > tip_stop_behind (0.05)" in err, err


def test_corrupt_logs_and_a_log_over_the_scenario_are_refused(tmp_path, tube, capsys):
    """A replayed log's rows are checked (ticks in order, finite q/t/target/qdot, t increasing,
    readings >= 0 or inf/nan): one line naming the line and the column, exit 2; and --log may not
    replace the scenario file being run."""
    import yaml

    from contarm.cli import main

    sc = tube.to_dict()
    sc["targets"] = sc["targets"][:2]
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(sc))
    before = f.read_text()
    assert main(["run", str(f), "--backend", "numpy", "--log", str(f), "--quiet"]) == 2
    assert f.read_text() == before and "scenario file itself" in capsys.readouterr().err
    log = tmp_path / "run.csv"
    assert main(["run", str(f), "--backend", "numpy", "--log", str(log), "--quiet"]) == 0
    lines = log.read_text().splitlines()
    head, rows = lines[:3], lines[3:]
    cols = head[2].split(",")

    def corrupt(name, col, value, row=5):
        cells = rows[row].split(",")
        cells[cols.index(col)] = value
        p = tmp_path / name
        p.write_text("\n".join(head + rows[:row] + [",".join(cells)] + rows[row + 1 :]) + "\n")
        return p

    cases = [
        (corrupt("q.csv", "l1_3", "nan"), "l1_3: expected a finite number"),
        (corrupt("text.csv", "l1_3", "abc"), "line 9: l1_3: expected a number, got 'abc'"),
        (corrupt("t.csv", "t", "1e400"), "t: expected a finite number"),
        (corrupt("back.csv", "t", "0"), "t: expected more than"),
        (corrupt("tick.csv", "tick", "4"), "tick: expected 5"),
        (corrupt("neg.csv", "r0_2", "-1"), "r0_2: expected a distance >= 0"),
        (corrupt("qd.csv", cols[-1], "inf"), f"{cols[-1]}: expected a finite number"),
        # a pose outside the arm's box (by more than 1 % of a joint's range): another arm's log
        (
            corrupt("box.csv", "l1_1", "5"),
            "line 9: l1_1: expected a value within the arm's limits [0, 0.06] (or 1 % of that range beyond them), got 5",
        ),
        (
            corrupt("box2.csv", "l1_1", "-0.0007"),
            "l1_1: expected a value within the arm's limits [0, 0.06] (or 1 % of that range beyond them), got -0.0007",
        ),
    ]
    blank = tmp_path / "blank.csv"  # an empty line inside the rows: named (it shifted later lines' numbers)
    blank.write_text("\n".join(head + rows[:3] + [""] + rows[3:]) + "\n\n")
    cases.append((blank, "line 7: expected a tick's row, got an empty line"))
    empty = tmp_path / "empty.csv"
    empty.write_text("\n".join(head) + "\n")
    cases.append((empty, "expected at least one tick"))
    # the head of the log: each line's fault named (the helper's findings of session 14)
    for name, text, words in [
        ("one_line.csv", head[0] + "\n", "line 2: expected '# settings: {...}' (JSON), got ''"),
        ("int_settings.csv", head[0] + "\n# settings: 1\n", "line 2: expected the settings as a JSON object, got int"),
        ("no_arm.csv", head[0] + "\n# settings: {}\n", "line 2: expected the settings' arm, sensing"),
        ("renamed.csv", "\n".join([head[0], head[1], head[2].replace("tick,", "tock,", 1)] + rows) + "\n",
         "line 3: expected column 1 'tick', got 'tock'"),
    ]:  # fmt: skip
        (tmp_path / name).write_text(text)
        cases.append((tmp_path / name, words))
    if hasattr(os, "mkfifo"):  # not read (it would block): refused as what it is
        os.mkfifo(tmp_path / "fifo.csv")
        cases.append((tmp_path / "fifo.csv", "expected a regular file, got a FIFO"))
    for p, words in cases:
        capsys.readouterr()
        assert main(["replay", str(p), "--backend", "numpy"]) == 2, p.name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and p.name in err[0] and words in err[0], (p.name, err)
    # a NaN reading is "nothing in range" (SPEC section 3): accepted; so is a pose just outside the box
    assert main(["replay", str(corrupt("edge.csv", "l1_1", "-0.0005")), "--backend", "numpy"]) == 0
    assert main(["replay", str(corrupt("nan.csv", "r0_2", "nan")), "--backend", "numpy", "--json"]) == 0
    capsys.readouterr()
    crlf = tmp_path / "crlf.csv"  # a log that went through Windows (or git's autocrlf) is the same log
    crlf.write_bytes(log.read_bytes().replace(b"\n", b"\r\n"))
    assert main(["replay", str(crlf), "--backend", "numpy"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    # a --set that changes the sensors' layout is blamed, not the log
    assert main(["replay", str(log), "--backend", "numpy", "--set", "sensing.bands=3"]) == 2
    err = capsys.readouterr().err
    assert "--set sensing.bands=3" in err and "not the sensors that recorded the readings" in err, err


def test_numbers_in_exponent_notation_are_numbers(tmp_path):
    """YAML 1.1 reads ``1e1`` as a string; scenario files and --set values read it as 10.0."""
    import yaml

    from contarm.cli import _setting

    d = contarm.example("paper-tube").to_dict()
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(d).replace("repel_gain: 2.0", "repel_gain: 1e1"))
    assert "repel_gain: 1e1" in f.read_text()
    assert contarm.load_scenario(str(f)).controller["repel_gain"] == 10.0
    assert _setting("controller.repel_gain=2E-1") == ("controller", "repel_gain", 0.2)
    assert _setting("controller.repel_gain=e5") == ("controller", "repel_gain", "e5")  # not a number
