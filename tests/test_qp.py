"""The tip's velocity damper (every law), the qp law and its solver, targets close to surfaces."""

from __future__ import annotations

import numpy as np
import pytest

import contarm
from contarm.planning import _qp
from contarm.planning._planner import Planner
from contarm.scenarios import Scenario, example_dict


def _plate_dict(gap: float, law: str, mode: str, targets=None) -> dict:
    """A square plate of points (5 mm grid) ``gap`` above the target, across the tip's way."""
    d = example_dict("paper-tube")
    d["name"] = "plate"
    d.pop("description", None)
    g = np.linspace(-0.1, 0.1, 41)
    X, Y = np.meshgrid(g, g)
    z = 0.5 + gap
    d["obstacles"] = [{"type": "points", "points": np.c_[X.ravel() + 0.03, Y.ravel(), np.full(X.size, z)].tolist()}]
    d["targets"] = targets if targets is not None else [[0.03, 0.0, 0.5]]
    d["controller"] = dict(d.get("controller", {}), law=law)
    d["sensing"] = dict(d.get("sensing", {}), mode=mode)
    return d


def _independent_clearance(arm, Q, pts) -> float:
    """Backbone (1,201 points) to the plate points, brute force; not the planner's clearance."""
    s = np.linspace(0.0, arm.n_sections, 1201)
    best = np.inf
    for q in Q:
        P = arm.position(q, s)
        d2 = ((P[:, None, :] - pts[None]) ** 2).sum(axis=2)
        best = min(best, float(np.sqrt(d2.min())))
    return best


# ------------------------------------------------------------------ the QP and its solver
def test_qp_matches_a_hand_solved_case():
    # min x1^2 + x2^2 - 2 x1 - 5 x2  s.t.  x1 + x2 <= 2  (written -x1 - x2 >= -2):
    # KKT: x2 - x1 = 1.5, x1 + x2 = 2  ->  (0.25, 1.75)
    H, f = np.diag([2.0, 2.0]), np.array([-2.0, -5.0])
    x, status = _qp.solve_qp(H, f, np.array([[-1.0, -1.0]]), np.array([-2.0]), np.full(2, -10.0), np.full(2, 10.0))
    assert status == _qp.QP_OK
    np.testing.assert_allclose(x, [0.25, 1.75], atol=1e-9)
    # a bound that binds instead: x2 <= 1 -> x1 = 1 (unconstrained in x1), x2 = 1
    x, status = _qp.solve_qp(H, f, np.zeros((0, 2)), np.zeros(0), np.full(2, -10.0), np.array([10.0, 1.0]))
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-9)


def test_eliminated_slack_gives_the_kkt_solution_of_the_full_problem():
    # min 1/2 x'Wx + mu/2 |d|^2, J x + d = v, with no inequality: x = (W + mu J'J)^-1 mu J' v
    rng = np.random.default_rng(3)
    J, v, W, mu = rng.normal(size=(3, 8)), rng.normal(size=3), rng.uniform(1, 70, 8), 1e4
    H, f, G, g, lb, ub = _qp.build_qp(J, v, W, mu, np.zeros((0, 8)), np.zeros(0), np.full(8, -1e3), np.full(8, 1e3))
    x, status = _qp.solve_qp(H, f, G, g, lb, ub)
    assert status == _qp.QP_OK
    np.testing.assert_allclose(x, np.linalg.solve(np.diag(W) + mu * J.T @ J, mu * J.T @ v), atol=1e-9)
    # a damper row holds, and binds when the unconstrained motion would break it
    row = -(x / np.linalg.norm(x))
    H, f, G, g, lb, ub = _qp.build_qp(J, v, W, mu, row[None], np.array([0.0]), np.full(8, -1e3), np.full(8, 1e3))
    y, _ = _qp.solve_qp(H, f, G, g, lb, ub)
    assert row @ y >= -1e-9 and abs(row @ y) < 1e-7


def test_infeasible_qp_reports_failure_and_stops():
    H, f = np.eye(2), np.zeros(2)
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    x, status = _qp.solve_qp(H, f, G, np.array([1.0, 1.0]), np.full(2, -5.0), np.full(2, 5.0))  # x1 >= 1, x1 <= -1
    assert status == _qp.QP_FAILED
    np.testing.assert_array_equal(x, 0.0)


def test_a_failing_solver_stops_the_arm_and_is_counted(monkeypatch):
    sc = Scenario.from_dict(_plate_dict(0.03, "qp", "ideal"))
    p = Planner(sc, backend="numpy")
    monkeypatch.setattr("contarm.planning._planner.solve_qp", lambda *a: (np.zeros(sc.arm.dof), _qp.QP_FAILED))
    q1, _, _ = p.step(sc.arm.start, 0.0, np.asarray(sc.targets[0]))
    np.testing.assert_array_equal(q1, sc.arm.start)
    assert p.qp_failures == 1


def test_the_compiled_call_of_daqp_matches_daqp_solve():
    """The compiled step calls daqp's C function itself (contarm._fast.qp): the same problems,
    feasible and infeasible, give the same flags and minimisers as daqp's own Python call."""
    daqp = pytest.importorskip("daqp")
    pytest.importorskip("numba")
    from contarm._fast.qp import daqp_address, daqp_solve

    fn = daqp_address()
    rng = np.random.default_rng(3)
    flags = set()
    for trial in range(60):
        n, k = int(rng.integers(1, 13)), int(rng.integers(0, 7))
        M = rng.normal(size=(n, n))
        H = M @ M.T + 0.1 * np.eye(n)
        f = rng.normal(size=n)
        G = rng.normal(size=(k, n))
        lo = -rng.uniform(0.1, 2.0, n)
        hi = rng.uniform(0.1, 2.0, n)
        g_lo = rng.normal(size=k) * (3.0 if trial % 3 == 0 else 0.5)  # some infeasible
        bu = np.concatenate([hi, np.full(k, 1e30)])
        bl = np.concatenate([lo, g_lo])
        x = np.zeros(n)
        flag = daqp_solve(fn, H, f, np.ascontiguousarray(G), bu, bl, x)
        x_ref, _, flag_ref, _ = daqp.solve(H, f, G, bu, bl, np.zeros(n + k, dtype=np.intc))
        assert flag == flag_ref, trial
        flags.add(flag)
        if flag == 1:
            np.testing.assert_allclose(x, x_ref, atol=1e-12, rtol=0)
            assert np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9) and np.all(G @ x >= g_lo - 1e-8)
    assert 1 in flags and len(flags) > 1  # optima and failures were both met


@pytest.mark.parametrize("name", ["paper-tube", "paper-dynamic"])
def test_the_compiled_qp_law_gives_the_numpy_trajectory(name):
    pytest.importorskip("numba")
    d = example_dict(name)
    d["controller"] = dict(d.get("controller", {}), law="qp")
    sc = Scenario.from_dict(d)
    fast, twin = contarm.plan(sc, backend="numba"), contarm.plan(sc, backend="numpy")
    assert fast.settings["backend"] == "numba" and Planner(sc).compiled_step
    assert fast.q.shape == twin.q.shape
    if name == "paper-tube":
        # the tube lies in the x-z plane: the scene is its own mirror image under alpha -> -alpha,
        # and the base's alpha stays within 1e-6 of 0; which side of 0 it leaves is decided by
        # rounding at 1e-15 (on this machine the two paths take opposite sides from step 301,
        # every other joint equal): alpha agrees up to that mirror, every other joint as it is
        alpha = sc.arm.joint_names.index("alpha")
        rest = [j for j in range(sc.arm.dof) if j != alpha]
        np.testing.assert_allclose(fast.q[:, rest], twin.q[:, rest], atol=1e-9, rtol=0)
        a, b = fast.q[:, alpha], twin.q[:, alpha]
        assert np.max(np.minimum(np.abs(a - b), np.abs(a + b))) < 1e-9
    else:
        np.testing.assert_allclose(fast.q, twin.q, atol=1e-9, rtol=0)
    assert fast.success and fast.settings["qp_failures"] == twin.settings["qp_failures"] == 0


def test_damper_rates():
    np.testing.assert_allclose(_qp.damper_rates([0.05, 0.005, 0.0275], 0.0, 0.1, 0.05, 0.005), [-0.1, 0.0, -0.05])


# ------------------------------------------------------------------ the tip's damper
def _head_on_distances(d: dict, sc, backend: str, goal_z: float = 0.7) -> np.ndarray:
    """The tip's distance to the plate of ``d`` (every point, independently) over 600 steps toward
    a goal straight ahead at height ``goal_z`` (0.7: 17 cm beyond the plate)."""
    p = Planner(sc, backend=backend)
    pts = np.asarray(d["obstacles"][0]["points"])
    q = sc.arm.start.copy()
    tip = sc.arm.position(q, 3.0)
    goal = np.array([tip[0], tip[1], goal_z])
    dist = []
    for k in range(600):
        q = p.step(q, 0.02 * k, goal)[0] if backend == "numpy" else p.fast.step(q, 0.02 * k, goal)[0]
        dist.append(float(np.min(np.linalg.norm(pts - sc.arm.position(q, 3.0), axis=1))))
    return np.array(dist)


@pytest.mark.parametrize("stop", [None, 0.005])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_head_on_approach_comes_to_rest_at_the_damper_stop(backend, stop):
    """The goal lies beyond a plate, straight ahead of the tip: the tip slows and stops at the
    tip damper's stop, never below it (ideal sensing: the readings are the true distances); by
    default that stop is one step of the tip's own motion above r_s (r_s + max_tip_speed dt)."""
    d = _plate_dict(0.03, "distance", "ideal")
    # tip_stop_behind 0: the same stop for every surface (the goal lies behind this one)
    d["controller"] = {**d.get("controller", {}), "tip_damper_stop": stop, "tip_stop_behind": 0.0}
    sc = Scenario.from_dict(d)
    c = sc.controller
    rs = c["collision_distance"] + c["max_tip_speed"] * c["dt"] if stop is None else stop
    assert rs > c["collision_distance"] or stop is not None
    dist = _head_on_distances(d, sc, backend)
    assert dist.min() >= rs - 2e-4  # no overshoot below the stop (0.2 mm: the tip is not the only point)
    assert abs(dist[-1] - rs) < 1e-3  # at rest at the stop
    assert np.all(np.diff(dist[:200]) <= 1e-6)  # a monotone approach


@pytest.mark.parametrize("law", ["distance", "qp"])
@pytest.mark.parametrize("behind", [None, 0.04])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_goal_behind_a_plate_stops_the_tip_at_the_stop_behind(backend, behind, law):
    """The goal lies beyond a plate, straight ahead: approaching the plate brings the tip no nearer
    its goal, so the tip's damper brings it to rest at ``tip_stop_behind`` (default r_c), never
    below it, in a monotone approach (true distances: ideal sensing, checked independently)."""
    d = _plate_dict(0.03, law, "ideal")
    d["controller"] = {**d.get("controller", {}), "tip_stop_behind": behind}
    sc = Scenario.from_dict(d)
    d_b = sc.controller["critical_distance"] if behind is None else behind
    dist = _head_on_distances(d, sc, backend)
    assert dist.min() >= d_b - 2e-4
    assert abs(dist[-1] - d_b) < 1e-3
    assert np.all(np.diff(dist[:200]) <= 1e-6)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_goal_just_behind_a_plate_stops_the_tip_by_its_depth(backend):
    """A goal 1 cm beyond the plate (h = -0.01): the stop moves out by the goal's depth only, to
    d_s + 0.01 = 17 mm (below the default tip_stop_behind, 25 mm)."""
    d = _plate_dict(0.03, "distance", "ideal")  # the plate at z = 0.53
    sc = Scenario.from_dict(d)
    c = sc.controller
    d_s = c["collision_distance"] + c["max_tip_speed"] * c["dt"]
    rest = d_s + 0.01
    assert rest < c["critical_distance"] - 5e-3
    dist = _head_on_distances(d, sc, backend, goal_z=0.54)
    assert dist.min() >= rest - 2e-4
    assert abs(dist[-1] - rest) < 1e-3


def test_tip_distance_behind_twins_agree():
    """The distance the tip's damper acts on, numpy and compiled, on random and edge inputs: a goal
    in front (h >= 0) leaves d; behind, d maps [d_b', d_i] onto [d_s, d_i] with the rest point
    d_b' = min(d_b, d_s - h) (continuous at both ends, and in h: at h = 0 it is d), below d_b' no
    approach (min(d, d_s)); d_b <= d_s changes nothing."""
    from contarm._fast.qp import tip_distance_behind as fast
    from contarm.planning._planner import tip_distance_behind as twin

    rng = np.random.default_rng(7)
    d_s, d_b, d_i = 0.007, 0.025, 0.05
    for _ in range(2000):
        d, h = rng.uniform(0.0, 0.07), rng.uniform(-0.1, 0.1)
        s, b, i = (d_s, d_b, d_i) if rng.random() < 0.7 else tuple(rng.uniform(0.0, 0.06, 3))  # any order
        if rng.random() < 0.1:
            b = s * rng.uniform(0.0, 1.0)  # at or below the stop: no change
        assert fast(d, h, s, b, i) == twin(d, h, s, b, i)
    deep = -0.05  # d_s - h > d_b: the rest point is d_b
    for f in (twin, fast):  # the edges, on both
        assert f(0.03, 0.01, d_s, d_b, d_i) == 0.03  # in front
        assert f(0.03, 0.0, d_s, d_b, d_i) == 0.03  # on the plane
        assert f(0.06, deep, d_s, d_b, d_i) == 0.06  # beyond d_i
        assert f(d_i, deep, d_s, d_b, d_i) == d_i  # at d_i
        assert f(d_b, deep, d_s, d_b, d_i) == pytest.approx(d_s)  # rest at d_b
        assert f(d_i - 1e-12, deep, d_s, d_b, d_i) == pytest.approx(d_i)  # continuous at d_i
        assert f(0.015, deep, d_s, d_b, d_i) == d_s  # between d_s and d_b: no approach
        assert f(0.004, deep, d_s, d_b, d_i) == 0.004  # below d_s: the damper's push away
        assert f(0.03, deep, d_s, 0.005, d_i) == 0.03  # d_b <= d_s: the one stop
        assert f(0.03, deep, d_s, 0.06, d_i) == d_s  # d_b >= d_i: no approach inside d_i
        # a shallow goal: rest at d_s - h (here 12 mm), and no jump as h crosses 0
        assert f(0.012, -0.005, d_s, d_b, d_i) == pytest.approx(d_s)
        assert f(0.011, -0.005, d_s, d_b, d_i) == d_s and f(0.02, -0.005, d_s, d_b, d_i) > d_s
        assert f(0.02, -1e-9, d_s, d_b, d_i) == pytest.approx(0.02, abs=1e-8)


@pytest.mark.parametrize("law", ["distance", "paper", "qp"])
@pytest.mark.parametrize("mode", ["bands", "ideal"])
def test_target_close_below_a_plate_is_reached(law, mode):
    """Targets 1.5-3 cm from a plate (reachable: at least r_s + tolerance from it); the old tip
    treatment stopped short of them (NOTES item 10).  Clearance checked independently."""
    d = _plate_dict(0.015, law, mode, targets=[[0.03, 0.0, 0.5], [0.06, 0.02, 0.5], [0.0, -0.02, 0.5]])
    res = contarm.plan(Scenario.from_dict(d))
    assert res.summary()["success"], res.message
    assert _independent_clearance(res.arm if hasattr(res, "arm") else Scenario.from_dict(d).arm, res.q[::5],
                                  np.asarray(d["obstacles"][0]["points"])) >= 0.005  # fmt: skip


def test_near_family_scenes_keep_their_acceptance():
    from contarm.evaluation import generate
    from contarm.evaluation._families import near_accepted

    d = generate("near", 1)
    assert near_accepted(d)
    assert generate("near", 1) == d  # seeded
