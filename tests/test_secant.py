"""Ideal sensing's secant rows (docs/sensing.md, ``Planner.control``): a second row only where the
direction at the middle of a detection point's predicted chord is the more pessimistic, none for a
point set's neighbour rows, a row left alone weighing what its identical pair weighed, and no
second solve when nothing changed; the compiled step (``_fast.control._secant_pass``) the same."""

from __future__ import annotations

import numpy as np
import pytest

import contarm
from contarm.planning import Planner
from contarm.scenarios import example_dict
from contarm.sensing import Detections
from contarm.world import Points, Sphere, Tube

REACTIVE = {"mode": "reactive"}


def _scene(obstacles, targets, law="distance", attractors=(), **sensing):
    d = example_dict("paper-tube")
    d["sensing"] = {**d["sensing"], "mode": "ideal", "second_order": True, **sensing}
    d["controller"] = {**d.get("controller", {}), "law": law}
    d["planning"] = REACTIVE
    d["targets"] = [list(map(float, t)) for t in targets]
    d["attractors"] = [{"center": list(map(float, c)), "radius": 0.01, "gain": 1.5} for c in attractors]
    sc = contarm.Scenario.from_dict(d)
    sc.obstacles = obstacles
    return sc


def _tube():
    tube = Tube.bend(radius=0.05, bend_radius=0.2, bend_angle=np.pi / 3, straight=0.05, entrance=(0, 0, 0.45))
    return [tube], tube.point_at(np.arange(1, 5) / 4 * tube.length)


def _spheres(arm):
    q = arm.start
    return [Sphere(0.012, center=arm.position(q, 3.0) + [0.0, 0.0, 0.045]),
            Sphere(0.015, center=arm.position(q, 2.0) + [0.035, 0.0, 0.0])], [arm.position(q, 3.0) + [0.0, 0.0, 0.1]]  # fmt: skip


def _mixed(arm):
    """Inside a tube (rows that pair) with a sphere beside the body (rows that do not) and two
    attractors: steps whose body rows are partly paired, the attractor rows behind them."""
    obs, targets = _tube()
    q = arm.start
    obs = [*obs, Sphere(0.01, center=arm.position(q, 1.6) + [0.03, 0.0, 0.0])]
    return obs, targets, [arm.position(q, 1.0) + [0.0, 0.04, 0.0], arm.position(q, 2.2) + [-0.04, 0.0, 0.0]]


def _grid(arm):
    from contarm.evaluation._families import disk_points

    p = arm.position(arm.start, 3.0)
    return [Points(disk_points(p + [0.0013, 0.0021, 0.04], 0.05, [0.0, 0.0, 1.0], h=0.007))], [p + [0, 0, 0.07]]


class _Spy:
    """Records each ``Planner._solve`` (body rows, their weight factors, tip rows, tip velocity) and each
    ``predicted_distance`` (how many points) of one step."""

    def __init__(self, P, monkeypatch):
        self.solves, self.predicted = [], []
        solve, predicted = P._solve, P.sensing.predicted_distance

        def _solve(law, lam, J_e, v_e, det, A_det, tip_det, *a, row_scale=1.0, **k):
            self.solves.append((len(det), np.broadcast_to(row_scale, len(det)).copy(), tip_det, v_e.copy()))
            return solve(law, lam, J_e, v_e, det, A_det, tip_det, *a, row_scale=row_scale, **k)

        def _predicted(arm, q, t, obstacles, s, source, points=None):
            self.predicted.append(len(source))
            return predicted(arm, q, t, obstacles, s, source, points)

        monkeypatch.setattr(P, "_solve", _solve)
        monkeypatch.setattr(P.sensing, "predicted_distance", _predicted)

    def clear(self):
        self.solves.clear()
        self.predicted.clear()


@pytest.mark.parametrize("law", ["distance", "qp"])
def test_a_row_left_alone_weighs_what_its_identical_pair_did(law):
    """The compaction's premise: a pair of equal rows each weighing 1/sqrt(2) is the one row at
    weight 1 (the distance law's rows are a damped least-squares level, its promoted rows too; the
    qp law's dampers are constraints), here with rows inside the critical distance."""
    arm = contarm.Arm.paper()
    sc = _scene(*_spheres(arm), law=law)
    P = Planner(sc, "numpy")
    rng = np.random.default_rng(3)
    n = 0
    for _ in range(12):
        q = np.clip(arm.start + rng.normal(0, 0.002, arm.dof), arm.lower, arm.upper)
        det = P.sensing.sense(arm, q, 0.0, P.obstacles)
        body = det.s < 3.0 - 1e-9
        det = Detections(*(getattr(det, f)[body] for f in ("s", "distance", "direction", "velocity", "band")))
        if len(det) == 0:
            continue
        det = Detections(det.s, np.minimum(det.distance, 0.006), det.direction, det.velocity, det.band)
        T, J6 = arm.kinematics(q, np.r_[3.0, det.s])
        J_e, A = J6[0, :3], J6[1:, :3]
        v_e = 0.3 * (sc.targets[0] - T[0, :3, 3])
        lo, hi = np.maximum(-P.vmax, (P.lower - q) / 0.01), np.minimum(P.vmax, (P.upper - q) / 0.01)
        one = P._solve(law, 0.01, J_e, v_e, det, A, None, [], np.zeros((0, 3, arm.dof)), lo, hi)[0]
        two = P._solve(law, 0.01, J_e, v_e, Detections.concat([det, det]), np.concatenate([A, A]), None, [],
                       np.zeros((0, 3, arm.dof)), lo, hi, row_scale=np.sqrt(0.5))[0]  # fmt: skip
        np.testing.assert_allclose(one, two, rtol=1e-7, atol=1e-9)
        n += 1
    assert n >= 10


def test_pairs_only_where_the_chord_is_more_pessimistic(monkeypatch):
    """Inside a tube (its wall curves toward the arm) some steps pair their rows; over spheres
    (convex) no row is ever paired and the step is solved once (a second sweep of the tip's
    dampers moves nothing); over a grid of points the neighbour rows are never predicted (one
    point: convex), and a second solve comes only from a second sweep that moves the tip."""
    arm = contarm.Arm.paper()
    seen = {}
    for name, (obs, targets) in {"tube": _tube(), "spheres": _spheres(arm), "grid": _grid(arm)}.items():
        sc = _scene(obs, targets)
        P = Planner(sc, "numpy")
        spy = _Spy(P, monkeypatch)
        q, t = arm.start.copy(), 0.0
        pairs = solves_once = predicted_all = 0
        neighbour_rows = 0
        for _ in range(120):
            spy.clear()
            q, _det, _ = P.step(q, t, np.asarray(targets[0], dtype=float))
            t += 0.01
            nb = P.sensing.last_neighbour
            neighbour_rows += int(nb.sum())
            if spy.predicted:
                assert spy.predicted == [int((~nb).sum())]  # the neighbour rows are not predicted
                predicted_all += 1
            if len(spy.solves) == 2:
                (k1, _, tip, v_e0), (k2, scale, tip2, _) = spy.solves
                npair = k2 - k1
                pairs += npair > 0
                assert 0 <= npair <= k1
                # a pair's two rows weigh 1/sqrt(2); a row alone 1
                assert np.isclose(scale, np.sqrt(0.5)).sum() == 2 * npair
                assert np.isclose(scale, 1.0).sum() == k1 - npair
                if npair == 0:  # a second solve without a body pair: a tip pair, or its sweep moved
                    assert tip is not None and len(tip2) == 2 * len(tip)
                    tip_paired = not np.array_equal(tip2.direction[len(tip) :], tip.direction)
                    v1 = P._tip_sweep(v_e0, tip)
                    assert tip_paired or not np.array_equal(P._tip_sweep(v1, tip), v1)
            elif len(spy.solves) == 1:
                solves_once += 1
        seen[name] = (pairs, solves_once, predicted_all, neighbour_rows)
    assert seen["tube"][0] > 0, seen
    # (a second sweep that moves the tip's velocity only by rounding does not count: SWEEP_MOVED)
    assert seen["spheres"][0] == 0 and seen["spheres"][1] == 120 and seen["spheres"][2] > 0, seen
    assert seen["grid"][3] > 0 and seen["grid"][2] > 0, seen


def test_the_sweep_tolerance_is_the_twins():
    from contarm._fast import control as fc
    from contarm.planning import _planner as pp

    assert fc.SWEEP_MOVED == pp.SWEEP_MOVED


def test_partly_paired_rows_with_attractors(monkeypatch):
    """Steps whose body rows are partly paired (the compaction moves the pairs' second rows and the
    attractor rows behind the first rows) occur in the mixed scene."""
    arm = contarm.Arm.paper()
    obs, targets, att = _mixed(arm)
    sc = _scene(obs, targets, attractors=att)
    P = Planner(sc, "numpy")
    assert len(P.attractors) == 2
    spy = _Spy(P, monkeypatch)
    q, t, mixed = arm.start.copy(), 0.0, 0
    for _ in range(80):
        spy.clear()
        q = P.step(q, t, np.asarray(targets[0], dtype=float))[0]
        t += 0.01
        if len(spy.solves) == 2:
            k1, k2 = spy.solves[0][0], spy.solves[1][0]
            mixed += 0 < k2 - k1 < k1
    assert mixed > 0


@pytest.mark.parametrize("law", ["distance", "qp"])
@pytest.mark.parametrize("scene", ["tube", "spheres", "grid", "mixed"])
def test_compiled_secant_pass_equals_the_numpy_twin(law, scene):
    """The compiled step, secant pass included, gives the numpy twin's pose step after step."""
    from contarm._fast import control as K

    arm = contarm.Arm.paper()
    att = ()
    if scene == "mixed":
        obs, targets, att = _mixed(arm)
    else:
        obs, targets = {"tube": _tube, "spheres": lambda: _spheres(arm), "grid": lambda: _grid(arm)}[scene]()
    sc = _scene(obs, targets, law=law, attractors=att)
    Pn, Pc = Planner(sc, "numpy"), Planner(sc, "numba")
    f = Pc.fast
    goal = np.asarray(targets[0], dtype=float)
    q, t = arm.start.copy(), 0.0
    for i in range(80):
        q_np = Pn.step(q, t, goal)[0]
        q_nb = K.step(q, t, goal, f.A, f.W, f.S, f.C, f.AT, f.ST)[0]
        np.testing.assert_allclose(q_nb, q_np, rtol=0, atol=1e-9, err_msg=f"step {i}")
        q, t = q_np, t + 0.01
