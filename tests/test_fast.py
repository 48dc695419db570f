"""The compiled path (numba) against its numpy twin: kinematics, geometry, sensing, clearance,
and whole trajectories."""

from __future__ import annotations

import numpy as np
import pytest

import contarm
from contarm import _fast
from contarm.world import Points, Sphere, Tube, clearance
from contarm.world._clearance import ACCURACY

pytestmark = pytest.mark.skipif(not _fast.available(), reason="numba not installed")


def _arms():
    off = np.tile(np.eye(4), (2, 1, 1))
    off[0, :3, 3] = [0.0, 0.0, 0.02]
    c, s = np.cos(0.5), np.sin(0.5)
    off[1, :3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    return [
        contarm.Arm.paper(),
        contarm.Arm.paper(model="modal"),
        contarm.Arm.paper(offsets=off),
        contarm.Arm(sections=1),
        contarm.Arm(sections=7, base={"z": (0, 1)}),
        contarm.Arm(sections=12, rest_length=0.05, actuator_radius=0.01, extension=(0, 0.02), base={"beta": (-1, 1)}),
    ]


@pytest.mark.parametrize("k", range(6))
def test_kinematics_equal(k):
    from contarm._fast.kinematics import evaluate, pack_arm, positions

    arm = _arms()[k]
    pa = pack_arm(arm)
    rng = np.random.default_rng(k)
    for q in [rng.uniform(arm.lower, arm.upper) for _ in range(20)] + [arm.lower, arm.upper, np.zeros(arm.dof)]:
        s = np.concatenate([rng.uniform(0, arm.n_sections, 10), np.arange(arm.n_sections + 1.0)])
        T, J = arm.kinematics(q, s)
        T2, J2 = evaluate(pa, q, s)
        np.testing.assert_allclose(T2, T, atol=1e-12, rtol=0)
        np.testing.assert_allclose(J2, J, atol=1e-12, rtol=0)
        P = np.empty((len(s), 3))
        positions(q, s, pa.L0, pa.r, pa.offsets, pa.base_idx, pa.model, pa.coef, P)
        np.testing.assert_allclose(P, T[:, :3, 3], atol=1e-12, rtol=0)


def _world():
    rng = np.random.default_rng(0)
    return [
        Tube.bend(),
        Sphere(0.03, times=[0.0, 2.0, 4.0], centers=[[0.1, -0.2, 0.3], [0.05, 0.0, 0.35], [0.0, 0.2, 0.4]]),
        Sphere(0.02, center=[-0.05, 0.02, 0.25]),
        Points(rng.uniform(-0.3, 0.3, (100_000, 3)) + [0, 0, 0.3]),
    ]


def test_obstacle_distances_equal():
    from contarm._fast.world import obstacle_distance, pack_world

    obs = _world()
    W = pack_world(obs, 0.05)
    rng = np.random.default_rng(1)
    x = rng.normal([0.05, 0.0, 0.45], 0.2, (3000, 3))
    for t in (0.0, 1.3, 5.0):
        for k, ob in enumerate(obs):
            d, n = ob.distance(x, t)
            d2, n2 = np.empty(len(x)), np.empty((len(x), 3))
            obstacle_distance(W, k, x, t, d2, n2)
            np.testing.assert_allclose(d2, d, atol=1e-12, rtol=0)
            np.testing.assert_allclose(n2, n, atol=1e-9, rtol=0)


def _backend(obstacles, mode="bands"):
    d = contarm.scenarios.example_dict("paper-tube")
    d["sensing"]["mode"] = mode
    sc = contarm.Scenario.from_dict(d)
    sc.obstacles = obstacles
    from contarm.planning import Planner

    return sc, Planner(sc, "numba")


def test_clearance_band_and_ideal_sensing_equal():
    from contarm._fast.control import band_readings, ideal_detections
    from contarm._fast.control import clearance as fast_clearance
    from contarm.sensing import BandSensing, IdealSensing

    obs = _world()
    sc, P = _backend(obs)
    fb, arm = P.fast, sc.arm
    bands = BandSensing(arm)
    ideal = IdealSensing(0.05)
    rng = np.random.default_rng(2)
    seen = 0
    for i in range(25):
        q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.3, 0.3, 0.5]
        t = 0.3 * i
        c_np = clearance(arm, q, obs, t).value
        c_nb = fast_clearance(q, t, fb.A, fb.W, 64)[0]
        assert abs(c_nb - c_np) <= ACCURACY
        T = arm.transform(q, bands.s)
        r_np = bands.readings(arm, q, t, obs)
        r_nb = band_readings(T, t, fb.W, fb.S)
        np.testing.assert_allclose(r_nb, r_np, atol=1e-12, rtol=0)
        seen += np.isfinite(r_np).sum()
        d_np = ideal.sense(arm, q, t, obs)
        s_nb, d_nb, u_nb, v_nb, _ = ideal_detections(q, t, fb.A, fb.W, fb.S[:6] + (32, 0.02))
        np.testing.assert_allclose(s_nb, d_np.s, atol=1e-12)
        np.testing.assert_allclose(d_nb, d_np.distance, atol=1e-12)
        np.testing.assert_allclose(u_nb, d_np.direction, atol=1e-9)
        np.testing.assert_allclose(v_nb, d_np.velocity, atol=1e-12)
    assert seen > 50  # the poses did see things


def test_sphere_sector_readings_exact():
    """Exact sphere readings against dense sampling of the surface (never above it, within 1 mm),
    and the closed form when the sphere sits on a sensor's centre line."""
    from contarm.world import fibonacci_sphere

    rng = np.random.default_rng(3)
    psi = 2 * np.pi * np.arange(8) / 8
    half = np.pi / 8
    U = fibonacci_sphere(200_000)
    for _ in range(60):
        c = rng.normal(0, 0.04, 3)
        if np.linalg.norm(c) <= 0.031:
            continue
        sp = Sphere(0.03, center=c)
        A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        A[:, 0] *= np.sign(np.linalg.det(A))
        ex = sp.sector_distances(np.zeros((1, 3)), A[None], psi, half)[0]
        pts = c + 0.03 * U
        dist = np.linalg.norm(pts, axis=1)
        loc = pts @ A
        az = np.arctan2(loc[:, 1], loc[:, 0])
        for j in range(8):
            m = np.abs((az - psi[j] + np.pi) % (2 * np.pi) - np.pi) <= half
            bf = dist[m].min() if m.any() else np.inf
            if np.isinf(bf):
                assert np.isinf(ex[j]) or ex[j] > 0
                continue
            assert ex[j] <= bf + 1e-12 and bf - ex[j] < 1e-3
    sp = Sphere(0.02, center=[0.0, 0.05, 0.0])
    r = sp.sector_distances(np.zeros((1, 3)), np.eye(3)[None], psi, half)[0]
    assert r[2] == pytest.approx(0.03)  # sensor 2 looks along +Y


@pytest.mark.parametrize("name", ["paper-tube", "paper-dynamic"])
@pytest.mark.parametrize("mode", ["bands", "ideal"])
def test_paper_trajectories_equal(name, mode):
    sc = contarm.example(name).with_settings(sensing={"mode": mode})
    a = contarm.plan(sc, backend="numba")
    b = contarm.plan(sc, backend="numpy")
    assert a.summary()["backend"] == "numba" and b.summary()["backend"] == "numpy"
    assert a.steps == b.steps and a.success == b.success and a.restarts == b.restarts
    np.testing.assert_allclose(a.q, b.q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.tip, b.tip, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.clearance, b.clearance, atol=ACCURACY, rtol=0)
    np.testing.assert_array_equal(a.target, b.target)
    assert [e["kind"] for e in a.events] == [e["kind"] for e in b.events]


def test_recovery_and_failure_paths_equal():
    from tests.test_planner import _trap_dict

    sc = contarm.Scenario.from_dict(_trap_dict())
    a, b = contarm.plan(sc, backend="numba"), contarm.plan(sc, backend="numpy")
    assert a.restarts == b.restarts >= 1 and a.success and b.success
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)
    d = contarm.scenarios.example_dict("paper-tube")
    d["obstacles"], d["targets"] = [], [[1.0, 0.0, 0.3]]
    d["planning"] = {"mode": "reactive"}  # the reactive loop's failure path
    sc = contarm.Scenario.from_dict(d)
    a, b = contarm.plan(sc, backend="numba"), contarm.plan(sc, backend="numpy")
    # a run pressed against its limits for hundreds of steps: the two paths part by rounding
    # (2e-12 at step 318), then a stall is detected a few steps apart; the outcome agrees
    np.testing.assert_allclose(a.q[:300], b.q[:300], atol=1e-9)
    assert not a.success and not b.success and a.restarts == b.restarts
    assert a.message.startswith("target 0 not reached") and b.message.startswith("target 0 not reached")
    assert abs(a.closest_distance - b.closest_distance) < 0.01


def test_backend_option_checked():
    with pytest.raises(ValueError, match="backend in"):
        contarm.plan(contarm.example("paper-tube"), backend="gpu")
