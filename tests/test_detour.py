"""The recovery's detour points (contarm.planning._detour), checked with separate geometry: a
k-d tree of the obstacle's points and segments sampled 1 mm apart."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import contarm
from contarm.evaluation._families import disk_points, dome_points
from contarm.planning._detour import approach, approach_points, segment_clearance, sideways, visible_legs
from contarm.scenarios import Scenario, example_dict

MARGIN, SIGHT = 0.007, 0.012


def clear_of(points):
    tree = cKDTree(points)
    return lambda x: tree.query(np.atleast_2d(x))[0]


def least_along(a, b, points, h=0.001) -> float:
    """The least distance to ``points`` along the segment ``a -> b``, sampled ``h`` apart."""
    n = max(int(np.ceil(np.linalg.norm(np.subtract(b, a)) / h)), 1)
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    return float(cKDTree(points).query(np.asarray(a) + s * (np.asarray(b) - np.asarray(a)))[0].min())


def check_path(tip, legs, target, points):
    """Every leg keeps the margin (less the 1 cm sampling's half, the bound the search checks to),
    and the last point sees the target."""
    path = [np.asarray(tip), *legs]
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert least_along(a, b, points) >= MARGIN - 0.005
    assert least_along(path[-1], target, points) >= SIGHT - 0.005


def test_under_a_plate_one_leg_past_its_edge():
    plate = disk_points([0.0, 0.0, 0.5], 0.06, [0.0, 0.0, 1.0])
    tip, target = np.array([0.0, 0.0, 0.475]), np.array([0.0, 0.0, 0.52])
    legs = visible_legs(tip, target, clear_of(plate), 0.08, MARGIN, SIGHT)
    assert legs is not None and len(legs) == 1
    check_path(tip, legs, target, plate)
    assert np.hypot(*legs[0][:2]) > 0.06  # beyond the plate's rim


def test_inside_a_dome_two_legs_out_under_the_rim():
    dome = dome_points([0.0, 0.0, 0.45], 0.07, [0.0, 0.0, 1.0])
    tip, target = np.array([0.0, 0.0, 0.495]), np.array([0.0, 0.0, 0.54])
    clear = clear_of(dome)
    # no straight leg from under the apex sees the target
    legs = visible_legs(tip, target, clear, 0.08, MARGIN, SIGHT)
    assert legs is not None and len(legs) == 2
    check_path(tip, legs, target, dome)
    first, second = legs
    assert first[2] < 0.45  # out through the open side, under the rim
    assert np.hypot(*second[:2]) > 0.07  # then beside the shell


def test_restarts_spread_their_first_legs():
    plate = disk_points([0.0, 0.0, 0.5], 0.06, [0.0, 0.0, 1.0])
    tip, target = np.array([0.0, 0.0, 0.475]), np.array([0.0, 0.0, 0.52])
    clear = clear_of(plate)
    used = []
    for _ in range(3):
        legs = visible_legs(tip, target, clear, 0.08, MARGIN, SIGHT, used)
        u = (legs[0] - tip) / np.linalg.norm(legs[0] - tip)
        assert all(np.dot(u, w) < np.cos(np.radians(45.0)) + 1e-12 for w in used)
        used.append(u)


def test_enclosed_tip_has_no_visible_detour():
    shell = 0.45 + 0.06 * contarm.world._obstacles.fibonacci_sphere(2000)  # a closed sphere of points
    tip, target = np.array([0.45, 0.45, 0.45]), np.array([0.45, 0.45, 0.53])
    assert visible_legs(tip, target, clear_of(shell), 0.08, MARGIN, SIGHT) is None


def test_allowed_limits_the_candidates():
    plate = disk_points([0.0, 0.0, 0.5], 0.06, [0.0, 0.0, 1.0])
    tip, target = np.array([0.0, 0.0, 0.475]), np.array([0.0, 0.0, 0.52])
    legs = visible_legs(tip, target, clear_of(plate), 0.08, MARGIN, SIGHT,
                        allowed=lambda x: x[:, 0] <= 0.0)  # fmt: skip
    assert legs is not None and all(p[0] <= 0.0 for p in legs)
    assert visible_legs(tip, target, clear_of(plate), 0.08, MARGIN, SIGHT, allowed=lambda x: x[:, 0] > 9) is None


def test_sideways_is_the_rule_of_before():
    tip, target = np.array([0.0, 0.0, 0.4]), np.array([0.0, 0.1, 0.4])
    away = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    p1 = sideways(tip, target, away, 1, 0.08)
    assert p1 == pytest.approx([0.08, 0.0, 0.4])  # away from the obstacle, normal to the target
    p2 = sideways(tip, target, away, 2, 0.08)  # turned 90 degrees about the target direction, 12 cm
    assert np.linalg.norm(p2 - tip) == pytest.approx(0.12)
    assert np.dot(p2 - tip, p1 - tip) == pytest.approx(0.0, abs=1e-12)
    assert np.dot(p2 - tip, target - tip) == pytest.approx(0.0, abs=1e-12)
    # no obstacle direction (or one along the target): a fixed perpendicular
    p0 = sideways(tip, np.array([0.0, 0.0, 0.5]), None, 1, 0.08)
    assert np.dot(p0 - tip, [0.0, 0.0, 1.0]) == pytest.approx(0.0) and np.linalg.norm(p0 - tip) == pytest.approx(0.08)


def dome_scene(detour: str) -> dict:
    d = example_dict("paper-tube")
    d.pop("description", None)
    d["name"] = "dome-trap"
    d["obstacles"] = [{"type": "points", "points": np.round(dome_points([0.0, 0.0, 0.45], 0.065,
                                                                        [0.0, 0.0, 1.0]), 6).tolist()}]  # fmt: skip
    d["targets"] = [[0.0, 0.0, 0.54]]
    d["sensing"] = {"mode": "ideal"}
    d["controller"] = {**d.get("controller", {}), "clearance_samples": 16, "detour": detour}
    d["planning"] = {"mode": "reactive"}
    return d


def test_the_reactive_loop_leaves_a_dome():
    """The arm's tip starts at the centre of a dome whose target is above it: with ideal sensing the
    tip rises under the apex and stalls; the sideways detour stays under the shell (the target is
    given up), the visible detour goes out under the rim and up beside it (two points), on both
    backends alike (the compiled loop hands each reached point back to Python)."""
    pytest.importorskip("numba")
    dome = dome_points([0.0, 0.0, 0.45], 0.065, [0.0, 0.0, 1.0])
    sc = Scenario.from_dict(dome_scene("visible"))
    res = contarm.plan(sc, backend="numba")
    assert res.success, res.message
    restarts = [e for e in res.events if e["kind"] == "restart"]
    # out under the rim, up beside the shell, then the approach point above the target
    assert restarts and any(len(e["detour"]) == 3 for e in restarts)
    s = np.linspace(0.0, sc.arm.n_sections, 601)
    clearance = min(float(cKDTree(dome).query(sc.arm.position(q, s))[0].min()) for q in res.q)
    assert clearance - sc.arm.body_radius >= sc.controller["collision_distance"]
    twin = contarm.plan(sc, backend="numpy")
    assert [e["kind"] for e in twin.events] == [e["kind"] for e in res.events]
    assert twin.q.shape == res.q.shape and np.allclose(twin.q, res.q, atol=1e-9)
    old = contarm.plan(Scenario.from_dict(dome_scene("sideways")), backend="numba")
    assert not old.success and old.reached == 0


def test_the_planners_detour_keeps_off_the_arm_and_within_reach():
    """The planner's own candidates (``Planner._detour``) from the dome scene's start: every point
    r_c from the obstacle and from the arm's backbone (its distal section excepted), within reach,
    and the legs free; a second restart's first leg 45 degrees from the first's."""
    from contarm.planning._planner import Planner

    sc = Scenario.from_dict(dome_scene("visible"))
    p = Planner(sc, backend="numpy")
    q, target = sc.arm.start.copy(), np.asarray(sc.targets[0], dtype=float)
    tip = sc.arm.position(q, 3.0)
    dome = dome_points([0.0, 0.0, 0.45], 0.065, [0.0, 0.0, 1.0])
    first = p._detour(q, 0.0, target, 1)
    *legs, approach = [first, *p._legs]
    # the last point is the approach point: 2 tolerances from the target, on its open side
    tol = sc.controller["tolerance"]
    assert np.linalg.norm(approach - target) == pytest.approx(2 * tol)
    assert float(cKDTree(dome).query(approach)[0]) >= float(cKDTree(dome).query(target)[0]) + tol
    body = sc.arm.position(q, np.linspace(0.0, 2.0, 401))
    reach = float(np.sum(sc.arm.rest_length + sc.arm.extension[:, 1]))
    rc = sc.controller["critical_distance"]
    for x in legs:
        assert float(cKDTree(dome).query(x)[0]) - sc.arm.body_radius >= rc - 1e-9
        assert float(np.min(np.linalg.norm(body - x, axis=1))) >= rc - 1e-3
        assert _from_base(sc.arm, x) <= 0.95 * reach
    for a, b in zip([tip, *legs[:-1]], legs, strict=True):  # (the approach point's legs: test_approach_*)
        assert least_along(a, b, dome) - sc.arm.body_radius >= 0.002  # margin 7 mm less the 5 mm sampling bound
    second = p._detour(q, 0.0, target, 2)
    u1, u2 = (first - tip) / np.linalg.norm(first - tip), (second - tip) / np.linalg.norm(second - tip)
    assert np.dot(u1, u2) < np.cos(np.radians(45.0)) + 1e-12


def _from_base(arm, x) -> float:
    """The distance of ``x`` from the arm's base: its z joint's range (the segment of the z axis
    from the lower to the upper limit) for the paper's floating base, whose s = 0 is the origin."""
    lo, hi = arm.base_limits.get("z", (0.0, 0.0))
    z = float(np.clip(x[2], lo, hi))
    return float(np.linalg.norm(np.asarray(x) - [0.0, 0.0, z]))


def test_a_long_detour_distance_keeps_the_points_within_reach():
    """The floating base's reach (0.95 of the arm's length from its z range) bounds the candidates:
    with ``detour_distance`` 1 m (candidates 0.5-2 m from the tip) the detour is within it; with
    2 m (1-4 m) no candidate is, and the sideways point is taken."""
    from contarm.planning._planner import Planner

    for distance, visible in ((1.0, True), (2.0, False)):
        d = dome_scene("visible")
        d["controller"]["detour_distance"] = distance
        sc = Scenario.from_dict(d)
        p = Planner(sc, backend="numpy")
        q, target = sc.arm.start.copy(), np.asarray(sc.targets[0], dtype=float)
        reach = float(np.sum(sc.arm.rest_length + sc.arm.extension[:, 1]))
        first = p._detour(q, 0.0, target, 1)
        assert bool(p._used) == visible
        if visible:
            assert all(_from_base(sc.arm, x) <= 0.95 * reach + 1e-9 for x in [first, *p._legs])
        else:
            assert np.linalg.norm(first - sc.arm.position(q, 3.0)) == pytest.approx(distance)


def test_sideways_setting_gives_the_detour_of_before():
    """``detour: sideways`` is the rule of sessions 1-16: the planner's point is :func:`sideways` of
    the stalled tip with the nearest detection's away-direction."""
    from contarm.planning._planner import Planner
    from contarm.sensing import IdealSensing

    sc = Scenario.from_dict(dome_scene("sideways"))
    p = Planner(sc, backend="numpy")
    q, target = sc.arm.start.copy(), np.asarray(sc.targets[0], dtype=float)
    det = IdealSensing(0.15, max_neighbours=0).sense(sc.arm, q, 0.0, p.obstacles)
    k = int(np.argmax(det.s - 1e-3 * det.distance))
    for r in (1, 2, 3):
        want = sideways(sc.arm.position(q, 3.0), target, det.direction[k], r, sc.controller["detour_distance"])
        assert p._detour(q, 0.0, target, r) == pytest.approx(want) and p._legs == []


def test_approach_point_is_on_the_open_side():
    """Above a plate the clearest approach point lies along the plate's normal from the target;
    with that side excluded the clearest allowed one comes first; on a tube's centreline (every
    direction as near a wall) there is none; nothing allowed, none."""
    plate = disk_points([0.0, 0.0, 0.5], 0.06, [0.0, 0.0, 1.0])
    clear = clear_of(plate)
    target = np.array([0.01, 0.0, 0.52])
    a = approach_points(target, clear, 0.02)
    assert len(a) and np.allclose(np.linalg.norm(a - target, axis=1), 0.02)
    assert (a[0] - target)[2] / 0.02 > np.cos(np.radians(15.0))  # up, within the directions' spacing
    # every one gains half its distance (the plate's points: a separate k-d tree), clearest first
    d = cKDTree(plate).query(a)[0]
    assert np.all(d >= cKDTree(plate).query(target)[0] + 0.01 - 1e-12) and np.all(np.diff(d) <= 1e-12)
    side = approach_points(target, clear, 0.02, allowed=lambda x: x[:, 0] > target[0] + 0.01)
    assert len(side) and np.all(side[:, 0] > target[0] + 0.01) and np.all(side[:, 2] > target[2])
    assert len(approach_points(target, clear, 0.02, allowed=lambda x: np.zeros(len(x), dtype=bool))) == 0
    ang, z = np.meshgrid(np.linspace(0.0, 2 * np.pi, 96, endpoint=False), np.arange(0.3, 0.7, 0.002))
    tube = np.column_stack([0.03 * np.cos(ang).ravel(), 0.03 * np.sin(ang).ravel(), z.ravel()])
    assert len(approach_points(np.array([0.0, 0.0, 0.5]), clear_of(tube), 0.02)) == 0


def test_approach_falls_back_to_one_tolerance_under_a_low_ceiling():
    """A target 1 cm above a floor under a ceiling 2.5 cm above it: no point 2 cm away gains 1 cm
    (up there the ceiling is 5 mm off), one 1 cm up gains 5 mm: the approach point is that one."""
    floor = disk_points([0.0, 0.0, 0.49], 0.1, [0.0, 0.0, 1.0], h=0.002)
    ceiling = disk_points([0.0, 0.0, 0.525], 0.1, [0.0, 0.0, 1.0], h=0.002)
    both = np.vstack([floor, ceiling])
    target = np.array([0.0, 0.0, 0.5])
    assert len(approach_points(target, clear_of(both), 0.02)) == 0
    a = approach(np.array([0.05, 0.0, 0.5]), target, clear_of(both), 0.01, 0.005)
    assert a is not None and np.linalg.norm(a - target) == pytest.approx(0.01)
    assert cKDTree(both).query(a)[0] >= 0.0145  # 5 mm more than the target's 1 cm (the grid's 2 mm)
    # out of reach: none
    assert approach(np.array([0.05, 0.0, 0.5]), target, clear_of(both), 0.01, 0.005,
                    allowed=lambda x: np.zeros(len(x), dtype=bool)) is None  # fmt: skip


def test_approach_keeps_the_sight_margin_both_ways():
    """In a slot (a 3 cm plate under an 8 cm one, the target 7 mm above the small one) with a
    tolerance of 2 cm, the clearest points 4 cm from the target lie below the small plate: the way
    from there up to the target passes 2.5 mm from its points.  The approach point taken keeps the
    sight margin on both of its segments (a separate k-d tree, 1 mm sampling, less the 1 cm
    sampling's 5 mm), or there is none (as here at 6 mm)."""
    lo = disk_points([0.0, 0.0, 0.5], 0.03, [0.0, 0.0, 1.0])
    hi = disk_points([0.0, 0.0, 0.525], 0.08, [0.0, 0.0, 1.0])
    both = np.vstack([lo, hi])
    target, last = np.array([0.0, 0.0, 0.507]), np.array([-0.099, 0.0, 0.518])
    below = approach_points(target, clear_of(both), 0.04)
    assert len(below) and np.all(below[:, 2] < 0.5) and least_along(below[0], target, both) < 0.005
    # the way there from the slot is clear: a check of that segment alone would take it
    assert segment_clearance(last, below[:1], clear_of(both))[0] >= 0.006
    assert approach(last, target, clear_of(both), 0.02, 0.006) is None
    # with a margin of 4 mm the clearest is still refused (2.6 mm on its way up), the next is taken
    a = approach(last, target, clear_of(both), 0.02, 0.004)
    assert a is not None and not np.allclose(a, below[0]) and np.any(np.all(np.isclose(below, a), axis=1))


def plate_scene() -> tuple[dict, np.ndarray]:
    plate = disk_points([0.0, 0.0, 0.505], 0.06, [0.0, 0.0, 1.0])
    d = dome_scene("visible")
    d["name"] = "plate-trap"
    d["obstacles"] = [{"type": "points", "points": np.round(plate, 6).tolist()}]
    d["targets"] = [[0.0, 0.0, 0.53]]
    return d, plate


def test_the_detour_comes_to_the_target_from_its_open_side(monkeypatch):
    """Ideal sensing stalls under a plate whose target lies 2.5 cm above its centre.  The visible
    detour goes past the rim, and its approach point above the target brings the tip down onto it:
    the whole backbone keeps 0.9 of the target's clearance (a k-d tree, 601 points along the arm).
    Without the approach point the tip comes in over the rim near its reach and keeps less than
    0.7 of it (measured: 25.3 against 15.1 mm)."""
    pytest.importorskip("numba")
    import contarm.planning._detour as detour

    d, plate = plate_scene()
    sc = Scenario.from_dict(d)
    s = np.linspace(0.0, sc.arm.n_sections, 601)
    r_b = sc.arm.body_radius
    target_clear = float(cKDTree(plate).query(np.asarray(sc.targets[0]))[0]) - r_b

    def least(res):
        return min(float(cKDTree(plate).query(sc.arm.position(q, s))[0].min()) for q in res.q) - r_b

    res = contarm.plan(sc, backend="numba")
    assert res.success, res.message
    restarts = [e for e in res.events if e["kind"] == "restart"]
    assert restarts and np.linalg.norm(np.subtract(restarts[-1]["detour"][-1], sc.targets[0])) == pytest.approx(0.02)
    assert least(res) >= 0.9 * target_clear
    monkeypatch.setattr(detour, "APPROACH", ())
    old = contarm.plan(sc, backend="numba")
    assert old.success and least(old) < 0.7 * target_clear
