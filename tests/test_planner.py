"""Planner: laws, limit saturation, the paper scenarios, recovery, attractors, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import contarm
from contarm.planning import pinv_w, saturate_limits, solve_tasks
from contarm.scenarios import example_dict


@pytest.fixture(scope="module")
def runs():
    """Default runs of both built-ins, shared by the tests below."""
    return {name: (contarm.example(name), contarm.plan(contarm.example(name))) for name in contarm.BUILTIN}


# ------------------------------------------------------------------ laws
def test_weighted_pinv_matches_scaled_pseudo_inverse():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 12))
    w = rng.uniform(1, 70, 12)
    Ws = np.diag(1 / np.sqrt(w))
    np.testing.assert_allclose(pinv_w(A, 1 / w, 0.0), Ws @ np.linalg.pinv(A @ Ws), atol=1e-12)


@pytest.mark.parametrize("law", ["paper", "chiaverini", "distance"])
def test_secondary_tasks_do_not_disturb_the_tip(law):
    rng = np.random.default_rng(1)
    arm = contarm.Arm.paper()
    q = rng.uniform(arm.lower, arm.upper)
    J6 = arm.jacobian6(q, np.array([3.0, 1.2, 2.1]))
    J_e, A = J6[0, :3], J6[1:, :3]
    v_e = np.array([0.02, -0.01, 0.03])
    u = rng.normal(size=(2, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    winv = 1 / contarm.planning.default_weights(arm)
    qd0 = solve_tasks(law, J_e, v_e, A[:0], u[:0], u[:0], np.zeros(0), winv, 0.0)
    qd = solve_tasks(law, J_e, v_e, A, u, 0.05 * u, np.array([1.0, 0.7]), winv, 0.0)
    np.testing.assert_allclose(J_e @ qd0, v_e, atol=1e-12)
    np.testing.assert_allclose(J_e @ qd, v_e, atol=1e-10)
    assert np.linalg.norm(qd - qd0) > 1e-4  # the obstacles did change the motion


def test_distance_law_meets_feasible_rows():
    rng = np.random.default_rng(2)
    arm = contarm.Arm.paper()
    q = rng.uniform(arm.lower, arm.upper)
    J6 = arm.jacobian6(q, np.array([3.0, 1.0, 2.0]))
    J_e, A = J6[0, :3], J6[1:, :3]
    u = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    pk = np.array([[0.03, 0, 0], [0, -0.02, 0]])
    qd = solve_tasks("distance", J_e, np.zeros(3), A, u, pk, np.ones(2), np.ones(12), 0.0)
    np.testing.assert_allclose([u[0] @ A[0] @ qd, u[1] @ A[1] @ qd], [0.03, -0.02], atol=1e-10)


def test_saturation_holds_bounds_and_keeps_tip_task():
    arm = contarm.Arm.paper()
    q = 0.5 * (arm.lower + arm.upper)
    q[6:9] = arm.upper[6:9]  # the top section at full extension, z at its floor (NOTES 1)
    q[11] = arm.lower[11]
    J_e = arm.jacobian(q, 3.0)
    v_e = np.array([0.03, 0.01, 0.05])
    winv = np.ones(12)
    dt = 0.02
    lo, hi = (arm.lower - q) / dt, (arm.upper - q) / dt

    def solve(v, w, shift):
        return solve_tasks("distance", J_e, v, np.zeros((0, 3, 12)), np.zeros((0, 3)), shift, np.zeros(0), w, 1e-6)

    qd, nsat = saturate_limits(solve, J_e, v_e, np.zeros((0, 3, 12)), winv, lo, hi)
    assert nsat > 0
    assert np.all(qd <= hi + 1e-15) and np.all(qd >= lo - 1e-15)
    np.testing.assert_allclose(J_e @ qd, v_e, atol=1e-5)  # the remaining joints still carry the tip
    # plain clipping of the unconstrained solution would not
    qd_free = solve(v_e, winv, np.zeros((0, 3)))
    assert np.linalg.norm(J_e @ np.clip(qd_free, lo, hi) - v_e) > 1e-3


# ------------------------------------------------------- paper scenarios
def _independent_tube_wall_distance(points, entrance=0.45, straight=0.05, bend=0.2, radius=0.06):
    """Distance to the wall of the paper tube from its analytic centerline (a segment and a
    quarter circle), not from the scenario's polyline; points beyond the ends use the rim."""
    x, y, z = points.T
    out = np.empty(len(points))
    z1 = entrance + straight
    # candidate 1: straight part, axis x = y = 0, z in [entrance, z1]
    zc = np.clip(z, entrance, z1)
    rho1 = np.hypot(np.hypot(x, y), z - zc)
    # candidate 2: the arc, centre (bend, 0, z1), in the xz-plane, angle from the start in [0, pi/2]
    ang = np.arctan2(z - z1, bend - x)
    angc = np.clip(ang, 0, np.pi / 2)
    cx, cz = bend - bend * np.cos(angc), z1 + bend * np.sin(angc)
    rho2 = np.sqrt((x - cx) ** 2 + y**2 + (z - cz) ** 2)
    rho = np.minimum(rho1, rho2)
    out = np.abs(radius - rho)
    before = z < entrance
    # below the entrance: distance to the rim circle
    out[before] = np.hypot(entrance - z[before], np.hypot(x[before], y[before]) - radius)
    return out


@pytest.mark.parametrize("name", ["paper-tube", "paper-dynamic"])
def test_builtin_scenarios_succeed(runs, name):
    sc, res = runs[name]
    assert res.success, res.message
    assert res.reached == 20 and not res.collided
    arm = sc.arm
    assert np.all(res.q >= arm.lower - 1e-12) and np.all(res.q <= arm.upper + 1e-12)
    # reported tips are the tips of the reported poses
    np.testing.assert_allclose(res.tip[::25], np.array([arm.position(q, 3.0) for q in res.q[::25]]), atol=1e-14)
    # each target reached, in order
    reached = [e["target"] for e in res.events if e["kind"] == "reached"]
    assert reached == list(range(20))


def test_tube_clearance_true_against_independent_wall(runs):
    sc, res = runs["paper-tube"]
    s = np.linspace(0, 3, 1501)
    mins = np.array([_independent_tube_wall_distance(sc.arm.position(q, s)).min() for q in res.q[::4]])
    assert mins.min() > sc.controller["collision_distance"]
    np.testing.assert_allclose(res.clearance[::4], mins, atol=5e-4)


def test_dynamic_clearance_true_against_independent_spheres(runs):
    sc, res = runs["paper-dynamic"]
    s = np.linspace(0, 3, 1501)
    for i in range(0, len(res.t), 7):
        p = sc.arm.position(res.q[i], s)
        d = min(
            np.linalg.norm(
                p - np.array([np.interp(res.t[i], ob.times, ob.centers[:, k]) for k in range(3)]), axis=1
            ).min()
            - ob.radius
            for ob in sc.obstacles
        )
        assert abs(d - res.clearance[i]) < 5e-4
    assert res.min_clearance > sc.controller["collision_distance"]


def _tube_minus_y(radius=0.055):
    """A tube like the paper's, narrower (5.5 cm) and bending toward -Y (issue 11, item 5)."""
    from contarm.world import Tube

    tube = Tube.bend(
        radius=radius, bend_radius=0.2, bend_angle=np.pi / 2, straight=0.05, entrance=(0, 0, 0.45), toward=(0, -1, 0)
    )
    d = example_dict("paper-tube")
    d["name"] = "tube-minus-y"
    d["obstacles"][0]["centerline"] = np.round(tube.centerline, 12).tolist()
    d["obstacles"][0]["radius"] = radius
    d["targets"] = np.round(tube.point_at(np.arange(1, 21) / 20 * tube.length), 12).tolist()
    return d


def _independent_minus_y_wall_distance(points, entrance=0.45, straight=0.05, bend=0.2, radius=0.055):
    """|radius - rho|, rho the distance to the analytic centerline (a segment along +Z, then a
    quarter circle of ``bend`` in the yz-plane toward -Y), not to the scenario's polyline."""
    x, y, z = points.T
    z1 = entrance + straight
    rho1 = np.hypot(np.hypot(x, y), z - np.clip(z, entrance, z1))
    g = np.clip(np.arctan2(z - z1, y + bend), 0.0, np.pi / 2)
    rho2 = np.sqrt(x**2 + (y - (bend * np.cos(g) - bend)) ** 2 + (z - (z1 + bend * np.sin(g))) ** 2)
    out = np.abs(radius - np.minimum(rho1, rho2))
    before = z < entrance
    out[before] = np.hypot(entrance - z[before], np.hypot(x[before], y[before]) - radius)
    return out


@pytest.mark.parametrize("law", ["distance", "qp"])
def test_ideal_sensing_keeps_at_least_the_clearance_of_bands(law):
    """More information must not do worse: in a 5.5 cm tube bending toward -Y the exact closest
    points (with their secant rows) keep at least the clearance the 7 x 8 bands keep (before the
    secant rows: distance 9.8 vs 29.6 mm, qp 16.9 vs 19.8 mm), judged by an independent wall."""
    d = _tube_minus_y()
    s = np.linspace(0, 3, 1501)
    clear = {}
    for mode in ("bands", "ideal"):
        sc = contarm.Scenario.from_dict(d).with_settings(sensing={"mode": mode}, controller={"law": law})
        res = contarm.plan(sc)
        assert res.success, (mode, res.message)
        clear[mode] = min(_independent_minus_y_wall_distance(sc.arm.position(q, s)).min() for q in res.q)
        assert abs(clear[mode] - res.min_clearance) < 5e-4
    assert clear["ideal"] >= clear["bands"], clear


@pytest.mark.parametrize("name", ["paper-tube", "paper-dynamic"])
def test_without_avoidance_the_scenarios_collide(name):
    # the reactive loop alone: in the default hybrid mode the guard refuses the colliding steps
    sc = contarm.example(name).with_settings(controller={"avoidance": False}, planning={"mode": "reactive"})
    res = contarm.plan(sc)
    assert res.collided and not res.success


def _documented_variants():
    text = (Path(__file__).resolve().parents[1] / "docs" / "planner.md").read_text()
    lines = text.split("<!-- variants-table -->")[1].strip().splitlines()
    end = next((i for i, r in enumerate(lines) if not r.startswith("|")), len(lines))
    rows = lines[2:end]  # the table right after the marker
    out = {}
    for r in rows:
        c = [x.strip() for x in r.strip("|").split("|")]
        out[(c[0], c[1], c[2])] = dict(
            success=c[3] == "yes", reached=int(c[4].split("/")[0]), collided=c[5] == "yes",
            min_clearance=float(c[6]) / 1000, steps=int(c[7]), restarts=int(c[8]),
        )  # fmt: skip
    return out


@pytest.mark.parametrize("name", ["paper-tube", "paper-dynamic"])
@pytest.mark.parametrize("law", ["paper", "chiaverini", "distance", "qp"])
@pytest.mark.parametrize("mode", ["bands", "ideal"])
def test_every_variant_runs_as_documented(name, law, mode):
    sc = contarm.example(name).with_settings(sensing={"mode": mode}, controller={"law": law}, planning=REACTIVE)
    res = contarm.plan(sc)
    s = res.summary()
    assert s["steps"] == len(res.t) - 1 > 0
    assert s["success"] == (s["reached"] == 20 and not s["collided"])
    assert np.all(np.isfinite(res.q))
    doc = _documented_variants()[(name, law, mode)]
    for key in ("success", "reached", "collided", "restarts"):
        assert s[key] == doc[key], key
    assert abs(s["steps"] - doc["steps"]) <= 0.02 * doc["steps"]
    assert abs(s["min_clearance"] - doc["min_clearance"]) < 1e-3


REACTIVE = {"mode": "reactive"}  # the reactive loop alone (the default hybrid mode may plan globally)


def _trap_dict():
    d = example_dict("paper-tube")
    d["name"] = "trap"
    d["obstacles"] = [{"type": "sphere", "radius": 0.03, "center": [0.1, 0.0, 0.5]}]
    d["targets"] = [[0.2, 0.0, 0.5]]
    d["arm"]["start"] = [0.0] * 9 + [0, 0, 0.05]
    d["sensing"]["mode"] = "ideal"
    return d


def test_recovery_restart_succeeds_where_the_first_attempt_stalls():
    sc = contarm.Scenario.from_dict(_trap_dict())
    res = contarm.plan(sc)
    assert res.success
    kinds = [e["kind"] for e in res.events]
    assert kinds[0] == "restart" and kinds[-1] == "reached"
    no_rec = contarm.plan(sc.with_settings(controller={"recovery": False}, planning=REACTIVE))
    assert not no_rec.success and no_rec.reached == 0 and "stalled" in no_rec.message


def test_unreachable_target_fails_clearly_with_closest_distance():
    d = example_dict("paper-tube")
    d["obstacles"] = []
    d["targets"] = [[1.0, 0.0, 0.3]]
    d["planning"] = REACTIVE
    res = contarm.plan(contarm.Scenario.from_dict(d))
    assert not res.success and res.reached == 0
    tip_dist = np.linalg.norm(res.tip - [1.0, 0.0, 0.3], axis=1)
    assert res.closest_distance == pytest.approx(tip_dist.min())
    assert tip_dist[-1] == pytest.approx(tip_dist.min())  # ended at the closest pose
    assert "target 1 not reached" in res.message and f"{res.closest_distance:.4f}" in res.message
    assert res.summary()["closest_distance"] == pytest.approx(res.closest_distance)


def test_attractor_pulls_the_arm_closer():
    d = example_dict("paper-tube")
    d["obstacles"] = []
    d["targets"] = [[0.1, 0.0, 0.55], [0.15, 0.05, 0.5]]
    centre = np.array([-0.08, 0.0, 0.3])
    base = contarm.Scenario.from_dict(d)
    d["attractors"] = [{"center": centre.tolist(), "radius": 0.01, "gain": 2.0}]
    pulled = contarm.Scenario.from_dict(d)
    s = np.linspace(0, 3, 301)

    def mean_gap(res, arm):
        return np.mean([np.linalg.norm(arm.position(q, s) - centre, axis=1).min() for q in res.q])

    r0, r1 = contarm.plan(base), contarm.plan(pulled)
    assert r0.success and r1.success
    g0, g1 = mean_gap(r0, base.arm), mean_gap(r1, pulled.arm)
    assert g1 < g0 - 0.01, (g0, g1)


def test_deterministic():
    sc = contarm.example("paper-dynamic")
    a, b = contarm.plan(sc), contarm.plan(contarm.example("paper-dynamic"))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.clearance, b.clearance)


# ------------------------------------------------------------------ critical rows above the tip
def _lexicographic(J_e, v_e, D, b):
    """Independent exact (undamped, unweighted) two-level solution: ``D x = b`` first, then the
    tip in its null space (orthonormal null-space basis from an SVD), the minimum-norm one."""
    x0 = np.linalg.pinv(D) @ b
    _, sv, Vt = np.linalg.svd(D)
    Z = Vt[int(np.sum(sv > 1e-12)) :].T
    y = np.linalg.pinv(J_e @ Z) @ (v_e - J_e @ x0)
    return x0 + Z @ y


def test_solve_levels_matches_an_independent_lexicographic_solution():
    from contarm.planning._laws import solve_levels

    rng = np.random.default_rng(7)
    for _ in range(20):
        dof = int(rng.integers(4, 8))
        J_e, D = rng.normal(size=(3, dof)), rng.normal(size=(int(rng.integers(1, dof - 3 + 1)), dof))
        v_e, b = rng.normal(size=3), rng.normal(size=len(D))
        got = solve_levels([(D, b), (J_e, v_e)], np.ones(dof), 1e-9, dof)
        np.testing.assert_allclose(got, _lexicographic(J_e, v_e, D, b), atol=1e-6)
        np.testing.assert_allclose(D @ got, b, atol=1e-7)  # the top level is met exactly


def test_a_critical_row_is_promoted_only_when_the_tip_task_leaves_it_no_room():
    from contarm.planning._laws import solve_promoting

    arm = contarm.Arm.paper()
    q = np.zeros(12)  # straight: every actuator at its zero-length limit
    J6 = arm.jacobian6(q, np.array([3.0, 2.3]))
    J_e, A = J6[0, :3], J6[1:, :3]
    # three free joints (the rest held, as the saturation leaves them): the tip task takes them all
    winv = np.zeros(12)
    winv[[0, 9, 10]] = 1.0
    v_e = np.array([0.05, 0.0, 0.02])
    u = np.array([[-1.0, 0.0, 0.0]])  # the obstacle is on +x: away is -x
    pk = 0.03 * u
    crit = np.array([True])
    plain = solve_tasks("distance", J_e, v_e, A, u, pk, np.ones(1), winv, 1e-3)
    assert u[0] @ A[0] @ plain < 0.0  # under the tip task alone the point approaches
    qd = solve_promoting("distance", J_e, v_e, A, u, pk, np.ones(1), crit, winv, 1e-3)
    assert u[0] @ A[0] @ qd == pytest.approx(0.03, abs=1e-4)  # promoted: its rate is met
    assert np.linalg.norm(J_e @ qd - v_e) > 1e-3  # at the tip's expense
    assert np.all(qd[winv == 0] == 0.0)  # held joints stay held
    # not critical, or already receding fast enough: the plain solution, bit for bit
    np.testing.assert_array_equal(solve_promoting("distance", J_e, v_e, A, u, pk, np.ones(1), ~crit, winv, 1e-3), plain)
    np.testing.assert_array_equal(solve_promoting("distance", J_e, v_e, A, -u, -pk * 0, np.ones(1), crit, winv, 1e-3),
                                  solve_tasks("distance", J_e, v_e, A, -u, -pk * 0, np.ones(1), winv, 1e-3))  # fmt: skip
    # other laws are never promoted
    for law in ("paper", "chiaverini"):
        np.testing.assert_array_equal(solve_promoting(law, J_e, v_e, A, u, pk, np.ones(1), crit, winv, 1e-3),
                                      solve_tasks(law, J_e, v_e, A, u, pk, np.ones(1), winv, 1e-3))  # fmt: skip


def _sphere_scene(**controller):
    from contarm.evaluation._families import generate

    d = generate("spheres", 75)  # a bench scene where the starved row let the body hit a sphere
    d["sensing"] = {**d.get("sensing", {}), "mode": "ideal"}
    d["controller"] = {**d.get("controller", {}), "law": "distance", **controller}
    d["planning"] = {"mode": "reactive"}
    return contarm.Scenario.from_dict(d)


def _sphere_clearance(arm, Q, spheres, per_section=400):
    """Independent: the dense backbone (arm.position) against the spheres' centres and radii."""
    s = np.linspace(0.0, arm.n_sections, arm.n_sections * per_section + 1)
    spacing = float(np.max(arm.rest_length + arm.extension[:, 1])) / per_section
    c = np.array([o["center"] for o in spheres])
    r = np.array([o["radius"] for o in spheres])
    worst = np.inf
    for q in Q:
        p = arm.position(q, s)
        worst = min(worst, float((np.linalg.norm(p[:, None] - c[None], axis=2) - r[None]).min()))
    return worst - arm.body_radius - 0.5 * spacing


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_promoted_rows_keep_the_body_off_a_sphere_the_tip_task_starves(backend):
    from contarm import _fast

    if backend == "numba" and not _fast.available():
        pytest.skip("numba not installed")
    before = contarm.plan(_sphere_scene(critical_rows="tip-first"), backend=backend)
    assert before.collided  # the premise: with the rows below the tip the body hits a sphere
    sc = _sphere_scene()
    res = contarm.plan(sc, backend=backend)
    assert res.success, res.message
    from contarm.evaluation._families import generate

    spheres = [o for o in generate("spheres", 75)["obstacles"] if o["type"] == "sphere"]
    assert len(spheres) == len(sc.obstacles)
    assert _sphere_clearance(sc.arm, res.q, spheres) >= sc.controller["collision_distance"]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_max_joint_speed_bounds_every_step(backend):
    from contarm import _fast

    if backend == "numba" and not _fast.available():
        pytest.skip("numba not installed")
    d = example_dict("paper-tube")
    d["targets"] = d["targets"][:6]
    free = contarm.plan(contarm.Scenario.from_dict(d), backend=backend)
    dt = d.get("controller", {}).get("dt", 0.02)
    peak = np.abs(np.diff(free.q, axis=0)).max(axis=0) / dt
    vmax = np.maximum(0.5 * peak, 1e-3)  # below the free run's peaks: the bound acts
    assert np.any(peak > vmax)
    d["controller"] = {**d.get("controller", {}), "max_joint_speed": vmax.tolist()}
    res = contarm.plan(contarm.Scenario.from_dict(d), backend=backend)
    speed = np.abs(np.diff(res.q, axis=0)) / dt
    assert np.all(speed <= vmax * (1 + 1e-9)), speed.max(axis=0)
    assert res.reached >= 1


def _bench_scene(family, seed, variant, **controller):
    import copy

    from contarm.evaluation._bench import VARIANTS
    from contarm.evaluation._families import generate

    d = copy.deepcopy(generate(family, seed))
    sens, ctrl, planning = VARIANTS[variant]
    d["sensing"] = {**d.get("sensing", {}), **sens}
    d["controller"] = {**d.get("controller", {}), **ctrl, **controller}
    d["planning"] = {**d.get("planning", {}), **planning}
    return d


def test_the_motion_bound_removes_a_jump_into_a_sphere():
    """Sphere scene 123 with ideal sensing (the reactive loop): with no bound on the step's motion a
    damped inverse asks 5.7 rad/s of the base for a step, the tip jumps > 5 cm in 20 ms and the
    body lands within r_s of a sphere; with the default bound (0.5 m/s, 1 cm per step) no section
    end or midpoint moves farther than 1 cm in a step and the run succeeds, checked against the
    spheres with a dense backbone."""
    from contarm import _fast

    if not _fast.available():
        pytest.skip("numba not installed")
    d = _bench_scene("spheres", 123, "ideal", max_point_speed=None)
    free = contarm.plan(contarm.Scenario.from_dict(d))
    assert free.collided and np.linalg.norm(np.diff(free.tip, axis=0), axis=1).max() > 0.05  # the premise
    d["controller"].pop("max_point_speed")
    sc = contarm.Scenario.from_dict(d)
    assert sc.controller["max_point_speed"] == 0.5
    res = contarm.plan(sc)
    s = np.arange(1, 2 * sc.arm.n_sections + 1) / 2
    P = np.stack([sc.arm.position(q, s) for q in res.q])
    assert np.linalg.norm(np.diff(P, axis=0), axis=2).max() <= 0.5 * sc.controller["dt"] * (1 + 1e-9)
    assert res.success, res.message
    spheres = [o for o in d["obstacles"] if o["type"] == "sphere"]
    assert len(spheres) == len(sc.obstacles)
    assert _sphere_clearance(sc.arm, res.q, spheres) >= sc.controller["collision_distance"]


def test_max_joint_speed_checked():
    d = example_dict("paper-tube")
    d["controller"] = {**d.get("controller", {}), "max_joint_speed": [0.1, 0.1]}
    with pytest.raises(contarm.scenarios.ScenarioError, match="controller.max_joint_speed.*12 max_joint_speed values"):
        contarm.Scenario.from_dict(d)
    d["controller"]["max_joint_speed"] = -1.0
    with pytest.raises(contarm.scenarios.ScenarioError, match="max_joint_speed"):
        contarm.Scenario.from_dict(d)


def _grid_plate_scene(max_neighbours: int, offset):
    """The paper arm's tip 5 cm below a 7 mm grid of points (a plate, radius 5 cm), the grid
    shifted so that the tip's axis meets it ``offset`` (m, along the grid's two axes) from a grid
    point, its target 3 cm beyond: a head-on approach that must stop at the plate."""
    from contarm.evaluation._families import _frame, disk_points

    d = example_dict("paper-tube")
    arm = contarm.Scenario.from_dict(d).arm
    p, T = arm.position(arm.start, 3.0), arm.transform(arm.start, 3.0)
    ax = T[:3, 2]
    _, e1, e2 = _frame(ax)
    h, r = 0.007, 0.05
    g0 = -r + h * np.ceil(r / h)  # the grid coordinate nearest 0 (disk_points' grid starts at -r)
    centre = p + 0.05 * ax - (g0 + offset[0]) * e1 - (g0 + offset[1]) * e2
    pts = disk_points(centre, r, ax, h=h)
    d["obstacles"] = [{"type": "points", "points": pts.tolist()}]
    d["targets"] = [(p + 0.08 * ax).tolist()]
    d["sensing"] = {**d["sensing"], "mode": "ideal", "max_neighbours": max_neighbours}
    d["planning"] = REACTIVE
    # the one stop for every surface (tip_stop_behind 0): the tip rests 7 mm off the grid, where
    # the neighbours matter (the default stop from a surface the goal lies behind is 25 mm)
    d["controller"] = {
        **d.get("controller", {}),
        "max_steps_per_target": 400,
        "recovery": False,
        "tip_stop_behind": 0.0,
    }
    return contarm.Scenario.from_dict(d), pts


@pytest.mark.parametrize(
    "offset",
    [(0.0, 0.0), (0.0035, 0.0), (0.0035, 0.0035), (0.001, 0.0025), (0.0025, 0.0015)],
    ids=["point", "edge", "cell", "off-centre", "off-centre-2"],
)
def test_ideal_sensing_holds_the_tip_off_a_grid_of_points(offset):
    """Ideal sensing's neighbours (docs/sensing.md): the tip held in front of a grid, its axis on a
    grid point, an edge's middle, a cell's middle or off the cell's symmetry lines, stays at least
    r_s from every point (an independent KD-tree over the whole backbone); without them, off the
    symmetry lines it sinks below r_s (measured 4.65 and 4.04 mm; on them it does not)."""
    from scipy.spatial import cKDTree

    s = np.linspace(0.0, 3.0, 601)

    def closest(res, pts, arm):
        tree = cKDTree(pts)
        return min(tree.query(arm.positions_unchecked(q, s))[0].min() for q in res.q)

    sc, pts = _grid_plate_scene(8, offset)
    # the grid is where it is meant to be: the nearest point to the axis is ``offset`` away
    p, ax = sc.arm.position(sc.arm.start, 3.0), sc.arm.transform(sc.arm.start, 3.0)[:3, 2]
    on_plate = p + 0.05 * ax
    assert np.min(np.linalg.norm(pts - on_plate, axis=1)) == pytest.approx(np.hypot(*offset), abs=1e-9)
    res = contarm.plan(sc, backend="numpy")
    assert not res.success and "stalled" in res.message  # the plate blocks the way
    r_s = sc.controller["collision_distance"]
    assert closest(res, pts, sc.arm) >= r_s
    if offset in ((0.001, 0.0025), (0.0025, 0.0015)):
        sc0, _ = _grid_plate_scene(0, offset)
        assert closest(contarm.plan(sc0, backend="numpy"), pts, sc0.arm) < r_s
