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
        positions(q, s, pa, P)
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
    from contarm._fast.obstacles import distance as obstacle_distance
    from contarm._fast.obstacles import pack_world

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
        c_nb = fast_clearance(q, t, fb.A, fb.W, 64, np.full(1, -1.0))[0]
        assert abs(c_nb - c_np) <= ACCURACY
        T = arm.transform(q, bands.s)
        r_np = bands.readings(arm, q, t, obs)
        r_nb = band_readings(T, t, fb.W, fb.S)
        np.testing.assert_allclose(r_nb, r_np, atol=1e-12, rtol=0)
        seen += np.isfinite(r_np).sum()
        d_np = ideal.sense(arm, q, t, obs)
        s_nb, d_nb, u_nb, v_nb, _ = ideal_detections(
            q, t, fb.A, fb.W, fb.S._replace(samples_per_section=32, merge=0.02)
        )
        np.testing.assert_allclose(s_nb, d_np.s, atol=1e-12)
        np.testing.assert_allclose(d_nb, d_np.distance, atol=1e-12)
        np.testing.assert_allclose(u_nb, d_np.direction, atol=1e-9)
        np.testing.assert_allclose(v_nb, d_np.velocity, atol=1e-12)
    assert seen > 50  # the poses did see things


def test_ideal_neighbours_of_a_grid_cell_equal_the_numpy_twin():
    """A point set's neighbours (IdealSensing's module docstring), compiled: over a grid cell
    beyond the bent tip, with a sphere after the cloud (the cloud's search must not narrow the
    next obstacle's), every setting of the margin and count gives the numpy detections."""
    from contarm._fast.control import NEIGHBOUR_ROW, ideal_detections
    from contarm.sensing import IdealSensing
    from tests.test_world_sensing import _cell_above_the_tip

    arm = contarm.Arm.paper()
    q = np.r_[0.0, 0.03, 0.0, 0.02, 0.0, 0.04, 0.0, 0.0, 0.05, 0.2, -0.1, 0.1]
    p, cell = _cell_above_the_tip(arm, q)
    rng = np.random.default_rng(4)
    far = p + rng.uniform(0.1, 0.3, (500, 3))  # points out of range: the tree has more than one leaf
    obs = [Points(np.vstack([far, cell])), Sphere(0.01, center=arm.position(q, 1.5) + [0.03, 0.0, 0.0])]
    sc, P = _backend(obs, "ideal")
    fb = P.fast
    # (margin, count, rows at the tip): the four of the cell within 2 mm, the fifth within 2 cm
    for margin, k, at_tip in ((0.002, 8, 4), (0.002, 2, 3), (0.0, 8, 1), (0.02, 8, 5), (0.002, 0, 1)):
        s_nb, d_nb, u_nb, _, o_nb = ideal_detections(
            q, 0.0, fb.A, fb.W, fb.S._replace(neighbour_margin=margin, max_neighbours=k)
        )
        ideal = IdealSensing(0.05, fb.S.samples_per_section, fb.S.merge, margin, k)
        det = ideal.sense(arm, q, 0.0, obs)
        np.testing.assert_allclose(s_nb, det.s, atol=1e-12)
        np.testing.assert_allclose(d_nb, det.distance, atol=1e-12)
        np.testing.assert_allclose(u_nb, det.direction, atol=1e-9)
        # a neighbour row's source is NEIGHBOUR_ROW - the obstacle (the secant pass reads it)
        np.testing.assert_array_equal(
            o_nb, np.where(ideal.last_neighbour, NEIGHBOUR_ROW - ideal.last_source, ideal.last_source)
        )
        assert (o_nb == 1).sum() == 1  # the sphere is seen
        assert ((o_nb < 0) == ideal.last_neighbour).all()
        assert (ideal.last_neighbour[(o_nb == 1)] == 0).all()  # the sphere has no neighbours
        assert (((o_nb == 0) | (o_nb == NEIGHBOUR_ROW)) & (s_nb == 3.0)).sum() == at_tip
        assert ((o_nb == 0) & (s_nb == 3.0)).sum() == 1  # one nearest row at the tip, the rest neighbours


def test_ideal_neighbours_of_equally_near_points_equal_the_numpy_twin():
    """Four equally near points (the tip over a square cell's middle), shuffled: the compiled
    detections are the numpy ones (the first row the lowest-index point's, on both sides)."""
    from contarm._fast.control import ideal_detections
    from contarm.sensing import IdealSensing

    arm = contarm.Arm.paper()
    q = np.zeros(arm.dof)
    p = arm.position(q, 3.0)
    a, h = 0.004, 0.006
    cell = p + np.array([[a, a, h], [-a, a, h], [-a, -a, h], [a, -a, h], [a, a, h]])  # one twice
    rng = np.random.default_rng(8)
    grid = p + np.column_stack([rng.uniform(-0.1, 0.1, (400, 2)), np.full(400, 0.03)])
    for _ in range(4):
        obs = [Points(rng.permutation(np.vstack([cell, grid])))]
        sc, P = _backend(obs, "ideal")
        fb = P.fast
        s_nb, d_nb, u_nb, _, _ = ideal_detections(q, 0.0, fb.A, fb.W, fb.S)
        det = IdealSensing(0.05, fb.S.samples_per_section, fb.S.merge).sense(arm, q, 0.0, obs)
        assert (det.s == 3.0).sum() == 4  # the duplicate is one direction: left out
        np.testing.assert_allclose(s_nb, det.s, atol=1e-12)
        np.testing.assert_allclose(d_nb, det.distance, atol=1e-12)
        np.testing.assert_allclose(u_nb, det.direction, atol=1e-12)


@pytest.mark.parametrize(
    "sensors,fov",
    [(8, None), (6, 0.6), (5, 1.8 * np.pi), (3, 2 * np.pi), (12, 0.2), (64, None), (70, None), (4, 1e-7),
     (1, 2 * np.pi - 1e-5), (2, 6.28318)],
    ids=["tiled", "narrow", "wide", "whole-turn", "gaps", "as-many-as-the-ray-table", "more-than-the-ray-table",
         "hair-thin", "one-nearly-whole-turn", "two-nearly-whole-turns"],
)  # fmt: skip
def test_cloud_band_readings_equal_the_numpy_twin(sensors, fov):
    """The compiled walk of the point sets' KD-trees (wedge tests by the sensors' rays, no
    trigonometry; 70 sensors take the trigonometric path) reads what the numpy twin reads
    (``atan2``): dense clouds about random poses, points on the band axes and on the sectors'
    boundaries of the straight pose, fields from 0.2 rad to a whole turn."""
    from contarm._fast.obstacles import pack_world, read_bands
    from contarm.sensing import BandSensing
    from contarm.world._obstacles import Points

    arm = contarm.example("paper-tube").arm
    bs = BandSensing(arm, 7, sensors, 0.05, fov=fov)
    half = 0.5 * bs.fov
    rng = np.random.default_rng(sensors)
    q0 = np.zeros(arm.dof)
    T0 = arm.transform(q0, bs.s)
    # on the straight pose's axes, and at the azimuths of the sectors' boundaries
    eps = np.array([0.0, 0.9e-12, -0.9e-12, 1.1e-12, -1.1e-12, 3e-12, 1e-9])  # at and about the 1e-12 rad slack
    ang = np.concatenate([bs.psi + half + e for e in eps] + [bs.psi - half - e for e in eps])
    ring = np.stack([0.02 * np.cos(ang), 0.02 * np.sin(ang), np.zeros_like(ang)], axis=1)
    axis = [T0[b, :3, 3] + np.array([0.0, 0.0, dz]) for b in range(len(bs.s)) for dz in (0.0, 0.01, -0.03)]
    edges = [T0[b, :3, 3] + ring for b in range(len(bs.s))]
    cloud = np.concatenate([np.asarray(axis), *edges, rng.uniform(-0.12, 0.12, (20_000, 3)) + [0, 0, 0.3]])
    if fov is not None and fov < 1e-3:  # a hair-thin field sees little of a random cloud: a dense line too
        line = np.linspace(-0.04, 0.04, 4001)
        cloud = np.concatenate([cloud, *[T0[b, :3, 3] + np.outer(line, T0[b, :3, 0]) + [0, 0.0, 1e-3] for b in (2, 5)]])
    obs = [Points(cloud)]
    W = pack_world(obs, 0.05)
    seen = 0
    for i in range(12):
        q = q0 if i == 0 else rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.3, 0.3, 0.5]
        T = np.ascontiguousarray(arm.transform(q, bs.s))
        r_np = bs.readings(arm, q, 0.0, obs, frames=T)
        r_nb = np.full_like(r_np, np.inf)
        read_bands(W, T, 0.0, 0.05, np.ascontiguousarray(bs.psi), half, r_nb)
        np.testing.assert_array_equal(r_nb, r_np)
        seen += np.isfinite(r_np).sum()
    assert seen > 2 * len(bs.s)  # the poses saw things


def test_cloud_band_readings_with_sensor_layouts_alternating_on_one_world():
    """The rays the point sets' record keeps are remade when a call's sensors differ from the last
    call's (count, angles, field), and kept when they are the same."""
    from contarm._fast.obstacles import pack_world, read_bands
    from contarm.sensing import BandSensing
    from contarm.world._obstacles import Points

    arm = contarm.example("paper-tube").arm
    rng = np.random.default_rng(7)
    obs = [Points(rng.uniform(-0.1, 0.1, (20_000, 3)) + [0, 0, 0.3])]
    W = pack_world(obs, 0.05)
    layouts = [BandSensing(arm, 7, 8, 0.05), BandSensing(arm, 7, 8, 0.05, fov=0.3), BandSensing(arm, 7, 5, 0.05),
               BandSensing(arm, 7, 64, 0.05), BandSensing(arm, 7, 65, 0.05)]  # fmt: skip
    for i in range(25):
        bs = layouts[int(rng.integers(len(layouts)))] if i % 3 else layouts[i % len(layouts)]
        q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.3, 0.3, 0.5]
        T = np.ascontiguousarray(arm.transform(q, bs.s))
        r_np = bs.readings(arm, q, 0.0, obs, frames=T)
        r_nb = np.full_like(r_np, np.inf)
        read_bands(W, T, 0.0, 0.05, np.ascontiguousarray(bs.psi), 0.5 * bs.fov, r_nb)
        np.testing.assert_array_equal(r_nb, r_np)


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
    # the budget this test was written with (the default since session 15 is 1000: beyond 500
    # steps pressed against the limits the twins' paths part by rounding and their closest poses
    # differ by centimetres; the rounding's growth is what is held below)
    d["controller"] = {**d.get("controller", {}), "max_steps_per_target": 500}
    sc = contarm.Scenario.from_dict(d)
    a, b = contarm.plan(sc, backend="numba"), contarm.plan(sc, backend="numpy")
    # with the step's motion bound (the default): it binds on 180 of the first 300 steps of this run
    # pressed against its limits, and its measured factor lets the rounding grow faster (1e-14 at
    # step 233 as without it, 1e-9 at step 281 instead of 335), until the two paths may detect
    # different stalls (a restart on one side only): the paths agree before that, both fail
    np.testing.assert_allclose(a.q[:250], b.q[:250], atol=1e-9)
    assert not a.success and not b.success
    assert a.message.startswith("target 1 not reached") and b.message.startswith("target 1 not reached")
    # without the bound the whole outcome agrees
    d["controller"] = {**d.get("controller", {}), "max_point_speed": None}
    sc = contarm.Scenario.from_dict(d)
    a, b = contarm.plan(sc, backend="numba"), contarm.plan(sc, backend="numpy")
    # a run pressed against its limits for hundreds of steps: the two paths part by rounding
    # (1e-14 at step 318, 4e-10 at 350 with numpy 2.4 / numba 0.68), then a stall may be detected
    # steps apart or on one side only (a second restart at step 482 of 500 on one side): the
    # events agree up to where the paths part, and the outcome agrees
    n = min(len(a.q), len(b.q))
    gap = np.abs(a.q[:n] - b.q[:n]).max(axis=1)
    first = np.flatnonzero(gap > 1e-9)
    assert len(first) == 0 or first[0] >= 300, first[0]
    apart = np.flatnonzero(gap > 1e-6)  # parted beyond rounding: decisions may differ from here
    part = int(apart[0]) if len(apart) else n
    before = [(e["kind"], e.get("step")) for e in a.events if e.get("step", n) < part]
    assert before and before == [(e["kind"], e.get("step")) for e in b.events if e.get("step", n) < part]
    assert not a.success and not b.success
    assert a.message.startswith("target 1 not reached") and b.message.startswith("target 1 not reached")
    assert abs(a.closest_distance - b.closest_distance) < 0.01


def test_backend_option_checked():
    with pytest.raises(ValueError, match="backend in"):
        contarm.plan(contarm.example("paper-tube"), backend="gpu")


def _dense_clearance(arm, q, obstacles, t, per_section=20_000):
    """A brute-force reference: the smallest distance over a dense grid of the arc parameter, and
    a lower bound of the true minimum (the grid value less half the largest arc between samples)."""
    n = arm.n_sections
    s = np.linspace(0.0, n, n * per_section + 1)
    from contarm.world._clearance import distance_along

    f = distance_along(arm, q, obstacles, t, s).min(axis=0) - arm.body_radius
    h = float(np.max(arm.rest_length + arm.extension[:, 1])) / per_section
    return float(f.min()), float(f.min()) - 0.5 * h


def _clearance_scenes():
    rng = np.random.default_rng(7)
    wavy = rng.uniform(-0.1, 0.1, (4000, 2))
    cloud = np.column_stack([0.03 + 0.005 * np.sin(40 * wavy[:, 0]), wavy[:, 0], 0.2 + 2 * wavy[:, 1]])
    return {
        "tube": [Tube.bend()],
        "narrow tube": [Tube.bend(radius=0.03, entrance=(0.0, 0.0, 0.2))],
        "sphere": [Sphere(0.05, center=[0.07, 0.0, 0.3])],
        "moving sphere": [Sphere(0.03, times=[0.0, 2.0], centers=[[0.1, -0.2, 0.3], [0.0, 0.2, 0.4]])],
        "cloud and sphere": [Points(cloud), Sphere(0.02, center=[-0.05, 0.02, 0.25])],
    }


@pytest.mark.parametrize("scene", list(_clearance_scenes()))
def test_clearance_guarantee_against_dense_reference(scene):
    """The compiled clearance is never below the true minimum and at most ACCURACY above it, with
    and without a warm start, after a jump, and in a batch."""
    from contarm._fast.control import clearance as fast_clearance

    obs = _clearance_scenes()[scene]
    sc, P = _backend(obs)
    fb, arm = P.fast, sc.arm
    rng = np.random.default_rng(11)
    hint = np.full(1, -1.0)
    poses = []
    q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.2, 0.2, 0.4]
    for i in range(12):
        if i % 4 == 3:  # a jump: the warm start comes from a far pose
            q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.2, 0.2, 0.4]
        else:  # a small move, as between control steps
            q = np.clip(q + rng.normal(0, 0.002, arm.dof), arm.lower, arm.upper)
        poses.append(q)
    for i, q in enumerate(poses):
        t = 0.1 * i
        ref, lower = _dense_clearance(arm, q, obs, t)
        for h in (hint, np.full(1, -1.0), np.full(1, float(i % 3))):
            c, s_min, ob = fast_clearance(q, t, fb.A, fb.W, 64, h)
            assert lower - 1e-12 <= c <= ref + ACCURACY, (scene, i, c, ref)
            assert 0 <= s_min <= arm.n_sections and 0 <= ob < len(obs)
            assert abs(fb.clearance(q, t) - ref) <= ACCURACY
    Q = np.array(poses)
    many = fb.clearance_many(Q, 0.0)
    one = [_dense_clearance(arm, q, obs, 0.0) for q in Q]
    for c, (ref, lower) in zip(many, one, strict=True):
        assert lower - 1e-12 <= c <= ref + ACCURACY


def test_clearance_many_is_a_loop_of_single_calls():
    sc, P = _backend(_world())
    fb, arm = P.fast, sc.arm
    rng = np.random.default_rng(5)
    Q = rng.uniform(arm.lower, arm.upper, (20, arm.dof)) * np.r_[np.ones(9), 0.3, 0.3, 0.5]
    fb._hint[0] = -1.0
    loop = [fb.clearance(q, 0.7) for q in Q]
    fb._hint[0] = -1.0
    np.testing.assert_array_equal(fb.clearance_many(Q, 0.7), loop)


def test_world_records_have_one_field_per_kind():
    from contarm._fast import obstacles

    W = obstacles.pack_world(_world(), 0.05)
    assert W._fields == ("kind", "index", "points", "sphere", "tube", "mesh")
    assert [m.NAME for m, _ in obstacles.KINDS] == list(W._fields[2:])
    assert len({m.KIND for m, _ in obstacles.KINDS}) == len(obstacles.KINDS)
    np.testing.assert_array_equal(W.kind, [obstacles.tube.KIND, obstacles.sphere.KIND, obstacles.sphere.KIND, 0])
    np.testing.assert_array_equal(W.index, [0, 0, 1, 0])
    with pytest.raises(TypeError, match="no compiled geometry"):
        obstacles.pack_world([object()], 0.05)


def test_compile_notice_printed_once_on_compilation_only():
    import io

    from numba import njit
    from numba.core import event

    from contarm._fast import warm

    buf = io.StringIO()
    listener = warm.notice_compiles(buf)

    def f(x):
        return x + 1

    f.__module__ = "contarm._notice_probe"
    g = njit(f)
    try:
        g(1)
        g(2.0)
    finally:
        event.unregister("numba:compile", listener)
    assert buf.getvalue() == warm.NOTICE + "\n"


def test_chunked_compiled_loop_gives_the_same_trajectory():
    """The compiled loop returns to Python after every step with ``timing`` (and every 250 with a
    progress display, and when its rows run out): a chunk's last row must not enter the stall
    buffer twice (it did: restarts came earlier with timing, so bench rows differed from runs)."""
    from tests.test_planner import _trap_dict

    d = _trap_dict()
    d["planning"] = {"mode": "reactive"}
    d["sensing"]["second_order"] = False  # the compiled step (the secant pass runs in numpy)
    sc = contarm.Scenario.from_dict(d)
    a = contarm.plan(sc, backend="numba")
    b = contarm.plan(sc, backend="numba", timing=True)
    c = contarm.plan(sc, backend="numba", progress=lambda *_: None)
    assert a.restarts >= 1
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.q, c.q)
    assert [e["step"] for e in a.events] == [e["step"] for e in b.events]


def _task_rows(rng, arm, q, k):
    """Random task rows at pose ``q``: the tip's position Jacobian ``J_e``, ``k`` task points'
    ``A (k, 3, dof)``, unit directions ``u`` and desired velocities ``pk`` along them."""
    J6 = arm.jacobian6(q, np.concatenate([[3.0], rng.uniform(0, 3, k)]))
    J_e, A = np.ascontiguousarray(J6[0, :3]), np.ascontiguousarray(J6[1:, :3])
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return J_e, A, u, rng.uniform(0, 0.05, (k, 1)) * u


def test_critical_row_promotion_equal():
    """The compiled solve_promoting (and its three-level solve) against contarm.planning's, on
    random rows where promotion happens and where it does not."""
    from contarm._fast import laws as fl
    from contarm.planning._laws import PROMOTE_TOL, solve_promoting

    assert fl.PROMOTE_TOL == PROMOTE_TOL
    rng = np.random.default_rng(11)
    arm = contarm.Arm.paper()
    promoted = 0
    for _ in range(40):
        q = rng.uniform(arm.lower, arm.upper)
        k = int(rng.integers(1, 5))
        J_e, A, u, pk = _task_rows(rng, arm, q, k)
        weight = rng.choice([0.0, 0.4, 1.0], k)
        crit = rng.random(k) < 0.7
        winv = np.where(rng.random(12) < 0.5, 0.0, 1.0 / rng.uniform(1, 70, 12))
        v_e = rng.normal(scale=0.05, size=3)
        want = solve_promoting("distance", J_e, v_e, A, u, pk, weight, crit, winv, 0.01)
        got = fl.solve_promoting_new(2, J_e, v_e, A, u, pk, weight, crit, False, winv, 0.01)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
        want_p = solve_promoting("distance", J_e, v_e, A, u, pk, weight, crit, winv, 0.01, project=True)
        got_p = fl.solve_promoting_new(2, J_e, v_e, A, u, pk, weight, crit, True, winv, 0.01)
        np.testing.assert_allclose(got_p, want_p, rtol=1e-10, atol=1e-13)
        plain = fl.solve_tasks_new(2, J_e, v_e, A, u, pk, weight, winv, 0.01)
        promoted += not np.allclose(got, plain, rtol=0, atol=1e-15)
    assert 5 <= promoted <= 35, promoted  # both branches were exercised


def test_step_scratch_layout_fills_its_buffers_exactly():
    """The control step's scratch (contarm._fast.scratch): the views carve() cuts end where
    sizes() says the buffers end, for any dimensions (a view past the end would be cut short)."""
    from contarm._fast.scratch import carved_ends, sizes

    rng = np.random.default_rng(3)
    for _ in range(25):
        dims = (int(rng.integers(3, 40)), int(rng.integers(1, 8)), int(rng.integers(0, 12)), int(rng.integers(0, 12)),
                int(rng.integers(0, 200)), int(rng.integers(0, 5)))  # fmt: skip
        nf, ni, nb = sizes(*dims)
        big = (np.zeros(nf + 100), np.zeros(ni + 100, dtype=np.int64), np.zeros(nb + 100, dtype=np.bool_))
        assert carved_ends(*big, *dims) == (nf, ni, nb), dims


def test_compiled_laws_and_saturation_equal_the_numpy_twin():
    """The allocation-free compiled laws (contarm._fast.laws: paper, chiaverini, distance with
    promotion and projection) and their joint-limit saturation against contarm.planning's, on
    random poses, rows and bounds tight enough that several joints saturate."""
    from contarm._fast import laws as fl
    from contarm.planning._laws import saturate_limits, solve_promoting, solve_tasks

    rng = np.random.default_rng(5)
    arm = contarm.Arm.paper()
    names = {0: "paper", 1: "chiaverini", 2: "distance"}
    saturated = []
    for trial in range(60):
        q = rng.uniform(arm.lower, arm.upper)
        k = int(rng.integers(0, 6))
        J_e, A, u, pk = _task_rows(rng, arm, q, k)
        weight = rng.choice([0.0, 0.3, 1.0], k)
        crit = rng.random(k) < 0.6
        winv = 1.0 / rng.uniform(1, 70, arm.dof)
        v_e = rng.normal(scale=0.05, size=3)
        lam = float(rng.choice([1e-3, 0.01, 0.1]))
        law = trial % 3
        want = solve_tasks(names[law], J_e, v_e, A, u, pk, weight, winv, lam)
        np.testing.assert_allclose(fl.solve_tasks_new(law, J_e, v_e, A, u, pk, weight, winv, lam), want,
                                   rtol=1e-10, atol=1e-13)  # fmt: skip
        scale = rng.uniform(0.2, 3.0) * np.abs(want).max()
        lo, hi = -scale * rng.uniform(0.1, 1, arm.dof), scale * rng.uniform(0.1, 1, arm.dof)
        project = bool(trial % 2)
        fixed = np.zeros(arm.dof, dtype=bool)

        def solve(v, w, shift, law=law, project=project, rows=(J_e, A, u, pk, weight, crit, lam)):
            J_e, A, u, pk, weight, crit, lam = rows
            if law == 2:
                return solve_promoting("distance", J_e, v, A, u, pk - shift, weight, crit, w, lam, project)
            return solve_tasks(names[law], J_e, v, A, u, pk - shift, weight, w, lam)

        want_qd, want_n = saturate_limits(solve, J_e, v_e, A, winv, lo, hi, fixed)
        W = fl.new_work(arm.dof, k)
        qd = np.empty(arm.dof)
        n = fl.saturate_limits(law, J_e, v_e, A, u, pk, weight, crit, project, winv, lam, lo, hi, W, qd)
        assert n == want_n
        np.testing.assert_array_equal(W.fixed, fixed)
        np.testing.assert_allclose(qd, want_qd, rtol=1e-9, atol=1e-12)
        saturated.append(n)
    assert max(saturated) >= 4 and min(saturated) == 0, saturated  # both regimes exercised


_NRT_BALANCE = r"""
import copy, gc
import numpy as np
from numba.core.runtime import rtsys
import contarm
from contarm.planning._planner import Planner
from contarm.world import Tube
from tests.test_twins import mesh_scene, random_scene

scenes = [random_scene(s)[0] for s in range(12)] + [mesh_scene(s)[0] for s in range(3)]
varying = copy.copy(contarm.example("paper-tube"))  # a tube whose radius varies along it
c = varying.obstacles[0].centerline
varying.obstacles = [Tube(c, np.linspace(0.065, 0.055, len(c)))]
scenes.append(varying)
kinds = set()
step_allocs, step_calls, lean_modes = [0], [0], set()
def run(sc):
    fast = Planner(sc, backend="numba").fast
    q, t, goal = sc.arm.start.copy(), 0.0, np.asarray(sc.targets[0], float)
    for _ in range(15):  # the step, the clearance (one and many)
        q = fast.step(q, t, goal)[0]
        fast.clearance(q, t)
        t += sc.controller["dt"]
    fast.clearance_many(np.array([q, sc.arm.start]), t)
    short = copy.copy(sc)  # the compiled per-target loop (plan's run_inner), a few steps a target
    short.controller = {**sc.controller, "max_steps_per_target": 10, "recovery": False}
    short.planning = {**sc.planning, "mode": "reactive"}
    Planner(short, backend="numba").run()
    ctl = contarm.Controller.from_scenario(sc)  # a real arm's step, from readings or detections
    src = contarm.SimulatedSensors.from_scenario(sc)
    lean = sc.controller["law"] != "qp" and not sc.attractors  # (the qp law and attractors allocate)
    qd_out = np.empty(sc.arm.dof)
    for k in range(3):
        r = src.read(q, t + k * 0.02)
        a0 = rtsys.get_allocation_stats().alloc
        ctl.step(q, r, goal, t + k * 0.02, out=qd_out)
        if lean:
            step_allocs[0] += rtsys.get_allocation_stats().alloc - a0
            step_calls[0] += 1
            lean_modes.add(sc.sensing["mode"])
    for m in (o for o in sc.obstacles if type(o).__name__ == "Mesh"):  # the kernels called from Python
        m.distance(np.array([q[:3], goal]))
for sc in scenes:  # compile (and load) first: what the compiler keeps is not a leak
    run(sc)
    kinds |= {type(o).__name__ for o in sc.obstacles} | {sc.sensing["mode"]}
gc.collect()
step_allocs[0] = step_calls[0] = 0
s0 = rtsys.get_allocation_stats()
for sc in scenes:
    run(sc)
gc.collect()
s1 = rtsys.get_allocation_stats()
print(step_calls[0], step_allocs[0], len(lean_modes))
print(sorted(kinds), s1.alloc - s0.alloc, s1.free - s0.free, s1.mi_alloc - s0.mi_alloc, s1.mi_free - s0.mi_free)
"""


def test_compiled_kernels_free_what_they_allocate(tmp_path):
    """The kernels compiled without reference counting (``contarm._fast._jit.nrt_free``) do not
    leak: over steps, clearances, the compiled per-target loop, ``Controller.step`` fed simulated
    readings and the mesh kernels called from Python, on scenes with every obstacle kind (a
    varying tube too) and both sensing modes, numba's runtime frees exactly as many blocks as it
    allocates (its counters, NUMBA_NRT_STATS=1); and a warm ``Controller.step`` (laws other than
    qp, no attractors) allocates nothing at all."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("trimesh")  # the mesh scenes
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "NUMBA_NRT_STATS": "1", "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", _NRT_BALANCE], cwd=root, env=env, capture_output=True,
                         text=True, timeout=900)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    calls, step_allocs, modes = map(int, out.stdout.strip().splitlines()[-2].split())
    assert calls >= 6 and modes == 2 and step_allocs == 0, (calls, modes, step_allocs)  # a warm step allocates nothing
    kinds, alloc, free, mi_alloc, mi_free = out.stdout.strip().splitlines()[-1].rsplit(" ", 4)
    assert all(k in kinds for k in ("Points", "Sphere", "Tube", "Mesh", "bands", "ideal")), kinds
    assert int(alloc) > 1000 and int(alloc) == int(free) and int(mi_alloc) == int(mi_free), out.stdout


def _tubes_for_bounds():
    s = np.linspace(0.0, 1.0, 40)
    snake = np.column_stack([0.06 * np.sin(2 * np.pi * s), 0.03 * np.sin(4 * np.pi * s), 0.1 + 0.4 * s])
    return {
        "bend": Tube.bend(),
        "narrow tight bend": Tube.bend(radius=0.03, bend_radius=0.08, bend_angle=2.0, arc_step=np.pi / 32),
        "snake": Tube(snake, 0.04),
    }


def _chords_inside(tube, rng, n, longest):
    """Chords of random direction and length up to ``longest`` about points near the centerline."""
    c = tube.centerline
    k = rng.integers(0, len(c) - 1, n)
    w = rng.uniform(0, 1, n)[:, None]
    mid = c[k] + w * (c[k + 1] - c[k]) + rng.normal(0, 0.35 * tube.radius, (n, 3))
    d = rng.normal(size=(n, 3))
    d *= rng.uniform(0.0, longest, n)[:, None] / np.linalg.norm(d, axis=1, keepdims=True)
    return mid - 0.5 * d, mid + 0.5 * d


@pytest.mark.parametrize("name", list(_tubes_for_bounds()))
def test_tube_chord_bound_against_dense_sampling(name):
    """The tube's bound over a straight segment (compiled chord_bounds, cut into pieces along the
    centerline) is never above the smallest wall distance along the segment (2001 samples by the
    numpy twin), and along a bend it is tight: short chords
    deep inside are bounded within 0.05 mm (the clearance's slack) of their true minimum."""
    from contarm._fast.obstacles import pack_world
    from contarm._fast.obstacles import tube as tube_kind

    tube = _tubes_for_bounds()[name]
    W = pack_world([tube], 0.05)
    rng = np.random.default_rng(3)
    a, b = _chords_inside(tube, rng, 300, 0.03)
    b[::7] = a[::7]  # (chords of zero length: a point)
    cb = np.empty(len(a))
    tube_kind.chord_bounds(W, 0, a, b, 0.0, cb)
    w = np.linspace(0.0, 1.0, 2001)
    bounded, tight, short = 0, 0, 0
    for j in range(len(a)):
        x = a[j] + w[:, None] * (b[j] - a[j])
        f = tube.distance(x)[0]
        assert cb[j] <= f.min() + 1e-12, (name, j, cb[j], f.min())
        if cb[j] > -np.inf:
            bounded += 1
            if np.linalg.norm(b[j] - a[j]) <= 0.005 and f.min() > 0.3 * tube.radius:
                short += 1
                tight += f.min() - cb[j] <= 5e-5
    assert bounded > 200, bounded  # (chords through the wall or beyond an end have none)
    assert short > 10 and tight == short, (short, tight)


@pytest.mark.parametrize("name", list(_tubes_for_bounds()))
def test_tube_nearest_segment_is_the_brute_force_one(name):
    """The nearest-segment search (the hint and its neighbours, then the groups whose capsule could
    hold a nearer one) finds the brute-force nearest segment, the first of equally near ones, from
    any hint: points inside, on the centerline, outside, far away and on a vertex."""
    from contarm._fast.obstacles import pack_world
    from contarm._fast.obstacles import tube as tube_kind

    tube = _tubes_for_bounds()[name]
    W = pack_world([tube], 0.05)
    U = W.tube
    rng = np.random.default_rng(4)
    c = tube.centerline
    pts = np.concatenate([
        c[rng.integers(0, len(c), 50)] + rng.normal(0, tube.radius, (50, 3)),
        c[rng.integers(0, len(c), 20)],
        c[rng.integers(0, len(c), 20)] + rng.normal(0, 1.0, (20, 3)),
    ])  # fmt: skip
    nseg = len(U.a)
    for x in pts:
        r = x - U.a
        raw = (r * U.seg).sum(axis=1) / U.len2
        w = np.clip(raw, 0.0, 1.0)
        e = r - w[:, None] * U.seg
        d2 = (e * e).sum(axis=1)
        k_ref = int(np.argmin(d2))  # (the first of equally near ones)
        for hint in (0, nseg - 1, int(rng.integers(0, nseg))):
            best, k, braw = tube_kind.nearest_segment(W, 0, x[0], x[1], x[2], hint)
            assert k == k_ref and best == d2[k_ref] and braw == raw[k_ref], (name, x, hint)


def test_cloud_distance_within_reach():
    """A point set's distances up to a reach (ideal sensing's first pass): exact within the reach,
    inf beyond it, also for a reach equal to a distance."""
    from contarm._fast.obstacles import distance_within, pack_world

    rng = np.random.default_rng(6)
    cloud = Points(rng.uniform(-0.1, 0.1, (5000, 3)))
    ball = Sphere(0.02, center=[0.3, 0.0, 0.0])
    W = pack_world([ball, cloud], 0.05)
    x = np.concatenate([rng.uniform(-0.3, 0.3, (400, 3)), cloud.points[:5]])  # (five on cloud points)
    d_ref, n_ref = cloud.distance(x)
    assert np.all(d_ref[-5:] == 0.0)
    for reach in (0.0, 0.01, 0.05, float(np.sort(d_ref)[200]), 1.0):
        d, n = np.empty(len(x)), np.empty((len(x), 3))
        distance_within(W, 1, x, 0.0, reach, d, n)
        inside = d_ref <= reach
        assert inside.sum() >= 5
        np.testing.assert_array_equal(d[inside], d_ref[inside])
        np.testing.assert_allclose(n[inside], n_ref[inside], atol=1e-15)
        assert np.all(np.isinf(d[~inside]) | (d[~inside] > reach))
        # a sphere (not a point set) answers exactly whatever the reach
        ds, ns = np.empty(len(x)), np.empty((len(x), 3))
        distance_within(W, 0, x, 0.0, reach, ds, ns)
        np.testing.assert_allclose(ds, ball.distance(x)[0], rtol=0, atol=1e-12)
    # the search with a cap: a point exactly on the cap is found, none beyond it
    from contarm._fast.obstacles.points import nearest2

    p = cloud.points
    for j in range(20):
        y = x[j]
        e = ((p - y) ** 2).sum(axis=1)
        k = int(np.argmin(e))
        assert nearest2(W, 0, y[0], y[1], y[2]) == (e[k], k)
        assert nearest2(W, 0, y[0], y[1], y[2], e[k]) == (e[k], k)
        assert nearest2(W, 0, y[0], y[1], y[2], np.nextafter(e[k], 0.0)) == (np.inf, -1)
