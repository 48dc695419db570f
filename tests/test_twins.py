"""The compiled step held equal to its numpy twin, one step at a time, on random scenes that use
every feature: point clouds, static and moving spheres, tubes, triangle meshes (open and
watertight), attractors, band and ideal sensing (with and without ideal sensing's secant rows and
a point set's neighbours), every law, base subsets, section offsets, both section models,
N = 1-5.  The numpy twin's meshes run the numpy kernels (``compiled=False``).

Along a trajectory made by the compiled step (the goal switching to the next target when one is
reached), the numpy step is taken from the same state -- the same ``q`` and ``t``, and band
state built from the same history of poses -- and the next states must agree within 1e-9.
Whole trajectories are not compared: a stall or restart decision sitting within rounding of its
threshold may legitimately send two equal steppers different ways (NOTES item 12).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from contarm import _fast
from contarm.kinematics import Arm
from contarm.planning._planner import Planner
from contarm.scenarios import Scenario, ScenarioError
from contarm.world._clearance import ACCURACY

pytestmark = pytest.mark.skipif(not _fast.available(), reason="numba not installed")

SEEDS = range(30)
STEPS = 30
LAWS = ("paper", "chiaverini", "distance", "qp")
KINDS = ("points", "sphere", "moving", "tube")


def _unit(rng, n=3):
    v = rng.normal(size=n)
    return v / np.linalg.norm(v)


def random_scene(seed: int) -> tuple[Scenario, set[str]]:
    """A random scenario dict near the arm's body (so that its obstacles are sensed) and the set
    of features it uses."""
    rng = np.random.default_rng(seed)
    for _ in range(50):
        n = int(rng.integers(1, 6))
        joints = [j for j in ("alpha", "beta", "z") if rng.random() < 0.5]
        lim = {"alpha": [-0.6, 0.6], "beta": [-0.6, 0.6], "z": [0.0, 0.3]}
        arm_d = {
            "sections": n,
            "rest_length": float(rng.uniform(0.08, 0.15)),
            "actuator_radius": float(rng.uniform(0.01, 0.015)),
            "extension": [0.0, float(rng.uniform(0.03, 0.06))],
            "model": "modal" if rng.random() < 0.3 else "exact",
            "base": {j: lim[j] for j in joints},
        }
        if n > 1 and rng.random() < 0.3:
            off = np.tile(np.eye(4), (n - 1, 1, 1))
            off[:, 2, 3] = rng.uniform(0.0, 0.02, n - 1)
            arm_d["offsets"] = off.tolist()
        arm = Arm(**{k: (v if k != "base" else {j: tuple(x) for j, x in v.items()}) for k, v in arm_d.items()})
        start = arm.lower + (arm.upper - arm.lower) * rng.uniform(0.2, 0.8, arm.dof)
        arm_d["start"] = start.tolist()
        qs = [np.clip(start + rng.normal(0, 0.15, arm.dof) * (arm.upper - arm.lower), arm.lower, arm.upper)
              for _ in range(3)]  # fmt: skip
        targets = [arm.position(q, float(n)).tolist() for q in qs]
        feats = {f"N={n}", arm_d["model"], *joints}
        obstacles = []
        for kind in rng.choice(KINDS, size=int(rng.integers(1, 4)), replace=True):
            s = float(rng.uniform(0.3 * n, n))
            p = arm.position(start, s)
            u = _unit(rng)
            gap = float(rng.uniform(0.012, 0.045))
            if kind == "points":
                c = p + gap * u
                e1 = np.cross(u, _unit(rng))
                e1 /= np.linalg.norm(e1)
                e2 = np.cross(u, e1)
                a, b = rng.uniform(-0.03, 0.03, (2, 300))
                obstacles.append({"type": "points", "points": (c + a[:, None] * e1 + b[:, None] * e2).tolist()})
            elif kind in ("sphere", "moving"):
                r = float(rng.uniform(0.01, 0.03))
                c = p + (gap + r) * u
                if kind == "sphere":
                    obstacles.append({"type": "sphere", "radius": r, "center": c.tolist()})
                else:
                    v = _unit(rng) * rng.uniform(0.05, 0.2)
                    obstacles.append({"type": "sphere", "radius": r,
                                      "path": {"times": [0.0, 0.3, 0.6], "centers": [(c - 0.3 * v).tolist(),
                                               c.tolist(), (c + 0.3 * v).tolist()]}})  # fmt: skip
            else:
                line = arm.position(start, np.linspace(max(0.0, n - 1.5), float(n), 4))
                shift = np.cross(line[-1] - line[0], _unit(rng))
                shift *= rng.uniform(0.0, 0.02) / max(np.linalg.norm(shift), 1e-12)
                obstacles.append({"type": "tube", "centerline": (line + shift).tolist(),
                                  "radius": float(rng.uniform(0.045, 0.07)), "ring_points": int(rng.integers(6, 12))})  # fmt: skip
            feats.add(kind)
        attractors = []
        for _ in range(int(rng.integers(0, 3))):
            attractors.append({"center": (arm.position(start, float(rng.uniform(0, n))) + 0.05 * _unit(rng)).tolist(),
                               "radius": float(rng.uniform(0, 0.02)), "gain": float(rng.uniform(0.5, 3))})  # fmt: skip
        if attractors:
            feats.add("attractors")
        mode = "ideal" if rng.random() < 0.4 else "bands"
        law = str(rng.choice(LAWS))
        sensing = {"mode": mode, "bands": int(rng.integers(2, 9)), "sensors_per_band": int(rng.integers(4, 12)),
                   "tip_band": bool(rng.random() < 0.7), "estimate_velocity": bool(rng.random() < 0.7),
                   "samples_per_section": int(rng.integers(8, 40)),
                   "second_order": bool(rng.random() < 0.7)}  # fmt: skip
        controller = {"law": law, "obstacle_velocity": bool(rng.random() < 0.6), "clearance_samples": 32}
        feats |= {mode, law}
        if mode == "ideal" and sensing["second_order"] and law in ("distance", "qp"):
            feats.add("secant rows")
        if mode == "ideal":  # a point set's neighbours (by the seed: the draws stay those before)
            sensing["max_neighbours"] = (8, 0, 3)[(seed // 3) % 3]
            sensing["neighbour_margin"] = (0.002, 0.002, 0.006)[(seed // 3) % 3]
            if sensing["max_neighbours"] and "points" in feats:
                feats.add("point neighbours")
        if rng.random() < 0.4:
            controller["max_joint_speed"] = float(rng.uniform(0.01, 0.5))
            feats.add("max_joint_speed")
        if law == "distance" and rng.random() < 0.3:
            controller["critical_rows"] = "tip-first"
            feats.add("tip-first")
        # the step's motion bound (by the seed: the draws above stay those of the seeds before it)
        if seed % 3 == 1:
            controller["max_point_speed"] = 0.05  # 1 mm per step: binds whenever the arm moves
            feats.add("max_point_speed binding")
        elif seed % 3 == 2:
            controller["max_point_speed"] = None
            feats.add("no max_point_speed")
        d = {"name": f"twin-{seed}", "arm": arm_d, "sensing": sensing, "controller": controller,
             "obstacles": obstacles, "attractors": attractors, "targets": targets}  # fmt: skip
        try:
            return Scenario.from_dict(d), feats
        except ScenarioError:  # a target too near an obstacle: draw again
            continue
    raise AssertionError(f"no scene for seed {seed}")


def mesh_scene(seed: int) -> tuple[Scenario, Scenario, set[str]]:
    """:func:`random_scene` with triangle meshes near the arm's body: an open lumen (a cylinder
    without caps about the chord from the arm's base to its tip), a watertight icosphere beside the
    body, or both, in place of the scene's obstacles or beside them; band sensing for odd seeds,
    ideal for even ones.  Returns the scenario, its twin whose meshes run the numpy kernels, and
    the features used."""
    trimesh = pytest.importorskip("trimesh")
    from contarm.world import Mesh

    sc, feats = random_scene(seed)
    sc = copy.copy(sc)
    sc.sensing = {**sc.sensing, "mode": "bands" if seed % 2 else "ideal"}
    feats = (feats - {"bands", "ideal"}) | {sc.sensing["mode"]}
    rng = np.random.default_rng(1000 + seed)
    arm, n, start = sc.arm, sc.arm.n_sections, sc.arm.start
    made = []
    for kind in (("open", "watertight"), ("open",), ("watertight",))[seed % 3]:
        if kind == "open":
            a, b = arm.position(start, 0.0), arm.position(start, float(n))
            u = (b - a) / np.linalg.norm(b - a)
            m = trimesh.creation.cylinder(radius=float(rng.uniform(0.04, 0.07)), segment=[a - 0.05 * u, b + 0.05 * u],
                                          sections=int(rng.integers(16, 40)))  # fmt: skip
            m.update_faces(np.abs(m.face_normals @ u) < 0.5)
            m.remove_unreferenced_vertices()
        else:
            r = float(rng.uniform(0.01, 0.03))
            c = arm.position(start, float(rng.uniform(0.3 * n, n))) + (float(rng.uniform(0.012, 0.04)) + r) * _unit(rng)
            m = trimesh.creation.icosphere(subdivisions=int(rng.integers(1, 3)), radius=r)
            m.apply_translation(c)
        made.append((np.array(m.vertices), np.array(m.faces)))
        feats.add(f"mesh {kind}")
    keep = list(sc.obstacles) if seed % 4 < 2 else []
    sc.obstacles = keep + [Mesh(v, f) for v, f in made]
    twin = copy.copy(sc)
    twin.obstacles = keep + [Mesh(v, f, compiled=False) for v, f in made]
    return sc, twin, feats


def _pair(sc, twin_sc=None):
    """The compiled backend and the numpy planner of one scene (of ``twin_sc`` for the numpy
    planner, when given), each with fresh band state.  (If the compiled backend's step state ever
    needs setting by hand, it is done here only.)"""
    fast = Planner(sc, backend="numba").fast
    fast.reset()
    twin = Planner(sc if twin_sc is None else twin_sc, backend="numpy")
    return fast, twin


@pytest.mark.parametrize("seed", SEEDS)
def test_one_step_at_a_time_equal(seed):
    sc, _ = random_scene(seed)
    _steps_equal(sc, None, seed)


MESH_SEEDS = range(8)


@pytest.mark.parametrize("seed", MESH_SEEDS)
def test_one_step_at_a_time_equal_with_meshes(seed):
    sc, twin, _ = mesh_scene(seed)
    _steps_equal(sc, twin, seed)


def test_the_mesh_scenes_cover_open_and_watertight_bands_and_ideal():
    seen = set()
    for seed in MESH_SEEDS:
        sc, twin, feats = mesh_scene(seed)
        assert all(m.compiled is False for m in twin.obstacles if hasattr(m, "signed"))
        meshes = [m for m in sc.obstacles if hasattr(m, "signed")]
        seen |= feats | {"signed" if m.signed else "open" for m in meshes}
        x = sc.arm.position(sc.arm.start, np.linspace(0, sc.arm.n_sections, 200))
        near = min(float(np.abs(m.distance(x)[0]).min()) for m in meshes)
        assert near <= sc.sensing["range"], f"seed {seed}: the meshes are out of the sensors' range"
    assert {"mesh open", "mesh watertight", "signed", "open", "bands", "ideal"} <= seen, seen
    assert len(seen & set(LAWS)) >= 3, seen


def _steps_equal(sc, twin_sc, seed):
    fast, twin = _pair(sc, twin_sc)
    q, t = sc.arm.start.copy(), 0.0
    dt, tol = sc.controller["dt"], sc.controller["tolerance"]
    targets = list(np.asarray(sc.targets))
    worst = 0.0
    for i in range(STEPS):
        np.testing.assert_allclose(fast.tip(q), twin._tip(q), atol=1e-12, rtol=0)
        # the recorded clearance is not step state; both are within ACCURACY of the true minimum
        assert abs(fast.clearance(q, t) - twin._clearance(q, t)) <= ACCURACY, f"clearance at step {i}"
        while len(targets) > 1 and np.linalg.norm(fast.tip(q) - targets[0]) <= tol:
            targets.pop(0)
        q_fast, n_fast, sat_fast = fast.step(q, t, targets[0])
        q_np, n_np, sat_np = twin._advance(q, t, targets[0])
        err = float(np.max(np.abs(q_fast - q_np)))
        worst = max(worst, err)
        assert err < 1e-9, f"step {i}: the twins part by {err:.3g} (seed {seed})"
        assert (n_fast, sat_fast) == (n_np, sat_np), f"step {i}: active/saturated {n_fast, sat_fast} vs {n_np, sat_np}"
        vp = sc.controller["max_point_speed"]
        if vp is not None:  # no backbone point (section ends and midpoints) moved farther than the bound
            s = np.arange(1, 2 * sc.arm.n_sections + 1) / 2
            moved = np.linalg.norm(sc.arm.position(q_fast, s) - sc.arm.position(q, s), axis=1).max()
            assert moved <= vp * dt * (1 + 1e-9), f"step {i}: a point moved {moved:.3g} m (bound {vp * dt:.3g})"
        q, t = q_fast, t + dt  # along the compiled trajectory
    assert worst < 1e-9


def test_the_random_scenes_cover_every_feature():
    seen = set()
    for seed in SEEDS:
        seen |= random_scene(seed)[1]
    want = {*KINDS, "attractors", "bands", "ideal", *LAWS, "alpha", "beta", "z", "exact", "modal", "secant rows"}
    want |= {"point neighbours"}
    want |= {"max_joint_speed", "tip-first", "max_point_speed binding", "no max_point_speed"}
    want |= {f"N={n}" for n in range(1, 6)}
    assert want <= seen, sorted(want - seen)


def test_the_comparison_can_fail():
    """A twin with a slightly different gain parts from the compiled step: the test above is not vacuous."""
    sc, _ = random_scene(0)
    fast, _ = _pair(sc)
    other = Planner(sc.with_settings(controller={"tip_gain": sc.controller["tip_gain"] * 1.001}), backend="numpy")
    q = sc.arm.start.copy()
    goal = fast.tip(q) + [0.01, 0.0, 0.0]  # near: the tip speed is not at its cap
    assert np.max(np.abs(fast.step(q, 0.0, goal)[0] - other._advance(q, 0.0, goal)[0])) > 1e-9


def test_the_motion_bound_shortens_a_step_along_its_direction():
    """``max_point_speed``: a step that would move a backbone point farther than the bound is the
    same step shortened (every joint velocity scaled by one factor in (0, 1)); the motion then
    sits inside the bound, not far below it (each rescaling aims at MOTION_AIM of it), on both twins."""
    checked = 0
    for seed in range(1, 60, 3):  # the seeds whose scenes bind the bound (random_scene)
        sc, _ = random_scene(seed)
        vp, dt = sc.controller["max_point_speed"], sc.controller["dt"]
        free = copy.deepcopy(sc)
        free.controller["max_point_speed"] = None
        q, goal = sc.arm.start.copy(), np.asarray(sc.targets[0])
        s = np.arange(1, 2 * sc.arm.n_sections + 1) / 2
        q_free = Planner(free, backend="numpy").step(q, 0.0, goal)[0]
        moved_free = np.linalg.norm(sc.arm.position(q_free, s) - sc.arm.position(q, s), axis=1).max()
        if moved_free <= vp * dt or np.any(q_free <= sc.arm.lower) or np.any(q_free >= sc.arm.upper):
            continue  # the bound does not bind here, or the box clipped the free step
        fast, twin = _pair(sc)
        q_np = twin.step(q, 0.0, goal)[0]
        q_fast = fast.step(q, 0.0, goal)[0]
        np.testing.assert_allclose(q_fast, q_np, atol=1e-12, rtol=0)
        f = (q_np - q) / (q_free - q)
        moving = np.abs(q_free - q) > 1e-12
        assert 0.0 < f[moving].min() and f[moving].max() < 1.0, seed
        np.testing.assert_allclose(f[moving], f[moving][0], rtol=1e-6)  # one factor (q + dqd: q - q cancels digits)
        moved = np.linalg.norm(sc.arm.position(q_np, s) - sc.arm.position(q, s), axis=1).max()
        assert 0.5 * vp * dt < moved <= vp * dt, (seed, moved, vp * dt)  # shortened, not stopped
        checked += 1
    assert checked >= 3, checked


def test_the_motion_constants_are_the_twins():
    from contarm._fast import control as fc
    from contarm.planning import _planner as pp

    assert (fc.MOTION_POINTS, fc.MOTION_ITERATIONS, fc.MOTION_AIM) == (
        pp.MOTION_POINTS, pp.MOTION_ITERATIONS, pp.MOTION_AIM)  # fmt: skip


def test_the_neighbour_angle_is_the_twins():
    from contarm._fast import control as fc
    from contarm.sensing import _ideal

    assert fc.NEIGHBOUR_COS == _ideal.NEIGHBOUR_COS
