"""Hybrid planning: the OMPL global planner where the reactive law is trapped (issue 10)."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

import contarm
from contarm.evaluation._families import disk_points, dome_points
from contarm.planning._global import MotionBound, displacement_bound, ompl_available
from contarm.scenarios import Scenario, ScenarioError, example_dict

needs_ompl = pytest.mark.skipif(not ompl_available(), reason="the plan extra (ompl) is not installed")

# A wall (a disk of points 7 mm apart, radius 8 cm) 5 cm beside the resting arm's tip, and a
# target 2.5 cm behind it: the tip halts in front of the wall, restarts, and gives up.
WALL = disk_points([0.05, 0.0, 0.42], 0.08, [1.0, 0.0, 0.0])
WALL_TARGET = [0.085, 0.0, 0.40]  # 3.5 cm behind the wall


def wall_scene(mode: str = "hybrid", **planning) -> dict:
    d = example_dict("paper-tube")
    d.pop("description", None)
    d["name"] = "wall-trap"
    d["obstacles"] = [{"type": "points", "points": np.round(WALL, 6).tolist()}]
    d["targets"] = [WALL_TARGET]
    d["controller"] = {**d.get("controller", {}), "clearance_samples": 16}
    d["planning"] = {"mode": mode, "time_limit": 5.0, "seed": 0, **planning}
    return d


def independent_clearance(arm, Q: np.ndarray, points: np.ndarray, per_section: int = 400) -> float:
    """The smallest distance from the backbone, sampled densely with ``arm.position``, to the
    points, less the sampling's error bound (half the longest sample spacing)."""
    s = np.linspace(0.0, arm.n_sections, arm.n_sections * per_section + 1)
    tree = cKDTree(points)
    spacing = float(np.max(arm.rest_length + arm.extension[:, 1])) / per_section
    d = min(float(tree.query(arm.position(q, s))[0].min()) for q in Q)
    return d - arm.body_radius - 0.5 * spacing


@pytest.mark.parametrize("model", ["exact", "modal"])
def test_motion_bound_holds_on_random_segments(model):
    arm = contarm.Arm.paper(model=model)
    B, c = MotionBound(arm), displacement_bound(arm)
    rng = np.random.default_rng(7)
    s = np.linspace(0.0, 3.0, 121)
    span = arm.upper - arm.lower
    worst = 0.0
    for _ in range(400):
        q = arm.lower + rng.uniform(size=arm.dof) * span
        dq = rng.normal(size=arm.dof) * rng.uniform(0.0, 0.2) * span
        dq[rng.uniform(size=arm.dof) < rng.uniform()] = 0.0  # some joints still
        dq = np.clip(q + dq, arm.lower, arm.upper) - q
        if not dq.any():
            continue
        # every point along the segment, against its start
        for u in (0.25, 0.5, 1.0):
            disp = np.linalg.norm(arm.position(q + u * dq, s) - arm.position(q, s), axis=1).max()
            assert disp <= B(u * dq) * (1 + 1e-9) + 1e-12
            worst = max(worst, disp / B(u * dq))
        assert B(dq) <= float(np.sum(c * np.abs(dq))) * (1 + 1e-12)
    assert worst > 0.3  # the bound is not vacuous


def test_motion_bound_is_tight_for_the_base_translation():
    arm = contarm.Arm.paper()
    dq = np.zeros(arm.dof)
    dq[-1] = 0.01
    assert MotionBound(arm)(dq) == pytest.approx(0.01)


def _sideways(d: dict) -> dict:
    """``d`` with the sideways detour (``detour: sideways``, as before session 17)."""
    d["controller"] = {**d["controller"], "detour": "sideways"}
    return d


def _one_stop(d: dict) -> dict:
    """``d`` with the tip's one stop for every surface (``tip_stop_behind: 0``, as before session
    16) and the sideways detour (as before session 17): the scenes below were built as traps of
    that reactive law (the visible detour gets the reactive law out of several of them)."""
    d["controller"] = {**d["controller"], "tip_stop_behind": 0.0}
    return _sideways(d)


@needs_ompl
def test_the_farther_stop_gets_the_reactive_law_round_the_wall():
    """With the default stop from a surface the goal lies behind (r_c), the reactive law alone goes
    round this wall without coming near it; with the one stop for every surface it collides (both
    with the sideways detour, the rule this test was made with)."""
    sc = Scenario.from_dict(_sideways(wall_scene("reactive")))
    res = contarm.plan(sc)
    assert res.success, res.message
    assert independent_clearance(sc.arm, res.q, WALL) >= 0.5 * sc.controller["critical_distance"]
    one = Scenario.from_dict(_one_stop(wall_scene("reactive")))
    assert independent_clearance(one.arm, contarm.plan(one).q, WALL) < one.controller["collision_distance"]


@needs_ompl
def test_the_visible_detour_gets_the_reactive_law_round_the_wall():
    """The defaults (the farther stop, the visible detour): round the wall with no plan, after a
    restart, the whole trajectory clear of r_s by an independent distance."""
    sc = Scenario.from_dict(wall_scene("reactive"))
    res = contarm.plan(sc)
    assert res.success and res.restarts >= 1 and res.global_plans == 0, res.message
    assert independent_clearance(sc.arm, res.q, WALL) >= sc.controller["collision_distance"]
    assert np.linalg.norm(res.tip[-1] - WALL_TARGET) <= sc.controller["tolerance"]


@needs_ompl
def test_a_trap_the_reactive_law_fails_and_hybrid_solves():
    reactive = contarm.plan(Scenario.from_dict(_one_stop(wall_scene("reactive"))))
    # the reactive law alone fails: it pushes the body through the wall's points (the promoted
    # critical rows, docs/evaluation.md) or, with the rows below the tip task, stalls before it
    assert not reactive.success and reactive.global_plans == 0
    assert reactive.collided or reactive.reached == 0
    sc = Scenario.from_dict(_one_stop(wall_scene("hybrid")))
    res = contarm.plan(sc)
    assert res.success, res.message
    assert res.global_plans >= 1 and res.planning_time > 0 and res.tracked.any()
    # the hybrid run is the reactive run until the guard refuses a step or the target is given
    # up (where the reactive run's trajectory is cut back to its closest pose)
    n = int(np.argmax(res.tracked))
    guard = [e["step"] for e in res.events if e["kind"] == "guard"]
    m = min([n, *guard, len(reactive.q) - 1]) + 1
    assert m > 10 and np.array_equal(res.q[:m], reactive.q[:m])
    if not guard:
        assert len(reactive.q) <= n
    ev = [e for e in res.events if e["kind"] == "global-plan"]
    assert ev and ev[0]["found"] and ev[0]["length"] > 0 and ev[0]["time"] > 0
    summary = res.summary()
    assert summary["global_plans"] == res.global_plans and summary["planning_time"] > 0
    # the whole trajectory, by an independent computation: dense backbone against the wall's points
    assert independent_clearance(sc.arm, res.q, WALL) >= sc.controller["collision_distance"]
    assert np.linalg.norm(res.tip[-1] - WALL_TARGET) <= sc.controller["tolerance"]
    assert np.all(res.q >= sc.arm.lower - 1e-12) and np.all(res.q <= sc.arm.upper + 1e-12)
    # the viewer marks where the global path was followed
    pytest.importorskip("plotly")
    from contarm.viz._html import html_figure

    assert "global path followed" in {tr.name for tr in html_figure(res, sc, frames=5).data}


# A plate 6 cm over the resting tip, as wide as that, the target 2 cm above its middle: the
# reactive law, after a restart, slides the body into the plate's rim on its way round.
PLATE = disk_points([0.0, 0.0, 0.51], 0.06, [0.0, 0.0, 1.0])
PLATE_TARGET = [0.0, 0.0, 0.53]


@needs_ompl
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_the_guard_refuses_a_step_into_the_plate_and_plans_from_a_clear_pose(backend):
    d = wall_scene("hybrid")
    d["obstacles"] = [{"type": "points", "points": np.round(PLATE, 6).tolist()}]
    d["targets"] = [PLATE_TARGET]
    rs = d["controller"].get("collision_distance", contarm.scenarios.CONTROLLER_DEFAULTS["collision_distance"])
    # the tip's stop at r_s (the default before session 10): with the default stop, one step above
    # r_s, the reactive law keeps this plate's margin by itself and no step is refused
    d["controller"] = {**d["controller"], "tip_damper_stop": rs}
    _one_stop(d)
    unguarded = copy.deepcopy(d)
    unguarded["planning"]["guard"] = False
    if backend == "numba":  # the premise: without the guard the body comes within r_s
        bare = contarm.plan(Scenario.from_dict(unguarded), backend=backend)
        assert bare.collided and bare.min_clearance < rs
    sc = Scenario.from_dict(d)
    res = contarm.plan(sc, backend=backend)
    assert res.success and not res.collided, res.message
    kinds = [e["kind"] for e in res.events]
    assert "guard" in kinds and kinds.index("guard") < kinds.index("global-plan")
    guard = next(e for e in res.events if e["kind"] == "guard")
    assert guard["clearance"] < rs  # the refused step's pose, which is not in the trajectory
    assert res.clearance[guard["step"]] >= rs and res.q.shape[0] > guard["step"] + 1
    assert independent_clearance(sc.arm, res.q, PLATE) >= rs
    assert np.linalg.norm(res.tip[-1] - PLATE_TARGET) <= sc.controller["tolerance"]


def test_with_the_default_tip_stop_the_plate_is_passed_reactively():
    """The scene above with the default tip stop (r_s + max_tip_speed dt): the tip at rest keeps
    its step of margin, the reactive law goes round the plate with no refused step and no plan."""
    d = wall_scene("hybrid")
    d["obstacles"] = [{"type": "points", "points": np.round(PLATE, 6).tolist()}]
    d["targets"] = [PLATE_TARGET]
    sc = Scenario.from_dict(d)
    rs = sc.controller["collision_distance"]
    res = contarm.plan(sc)
    assert res.success and not res.collided, res.message
    kinds = [e["kind"] for e in res.events]
    assert "guard" not in kinds and "global-plan" not in kinds, kinds
    assert independent_clearance(sc.arm, res.q, PLATE) >= rs


def test_a_plan_under_way_rewinds_to_the_clearest_pose_of_its_target():
    from contarm.planning._planner import Planner

    p = Planner(Scenario.from_dict(wall_scene("hybrid")), backend="numpy")
    m = p.planning["margin"]
    Q = np.arange(10.0)[:, None] * np.ones((1, p.arm.dof))
    C = np.array([m, m, m + 1e-3, m - 1e-3, m - 2e-3, m - 3e-3, m - 4e-3, m - 4e-3, m - 4e-3, m - 4.5e-3])
    back = p._rewind(Q, C, 0, 9)  # rows 8, 7, ..., 2 retraced: row 2 is the clearest
    np.testing.assert_array_equal(back[:, 0], [8, 7, 6, 5, 4, 3, 2])
    assert p._rewind(Q, C, 3, 9)[-1, 0] == 3  # not before the target's first row: the clearest there
    assert p._rewind(Q, C, 0, 2) is None  # the current row is the clearest
    assert p._rewind(Q, C, 9, 9) is None  # a target's first row: nothing behind
    assert p._rewind(Q, np.full(10, m - 4.5e-3), 0, 9) is None  # nothing clearer behind: the latest of equals
    C2 = C.copy()
    C2[[1, 5]] = m + 2e-3  # two equally clear rows: the later one
    np.testing.assert_array_equal(p._rewind(Q, C2, 0, 9)[:, 0], [8, 7, 6, 5])
    long = m - 1e-3 - 1e-6 * np.arange(400)  # clearer and clearer behind: all the way back
    assert len(p._rewind(np.zeros((400, p.arm.dof)), long, 0, 399)) == 399


@needs_ompl
def test_global_mode_is_deterministic_across_processes():
    d = wall_scene("global")
    a = contarm.plan(Scenario.from_dict(d))
    b = contarm.plan(Scenario.from_dict(d))  # OMPL's seed generator already used in this process
    assert a.success and np.array_equal(a.q, b.q)
    code = (
        "import json, sys, numpy as np, contarm; from contarm.scenarios import Scenario; "
        "r = contarm.plan(Scenario.from_dict(json.loads(sys.stdin.read()))); "
        "np.save(sys.stdout.buffer, r.q)"
    )
    out = subprocess.run([sys.executable, "-c", code], input=json.dumps(d).encode(), capture_output=True, timeout=300)
    assert out.returncode == 0, out.stderr.decode()
    import io

    assert np.array_equal(np.load(io.BytesIO(out.stdout)), a.q)


# the trajectories of current main (reactive only), to 1e-9: steps and a checksum of q
PAPER = {"paper-tube": 508, "paper-dynamic": 742}  # 739 before the step motion bound (session 10)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_trajectories_are_unchanged_by_hybrid_planning(name):
    sc = contarm.example(name)
    assert sc.planning["mode"] == "hybrid"  # the default
    hybrid = contarm.plan(sc)
    reactive = contarm.plan(sc.with_settings(planning={"mode": "reactive"}))
    assert hybrid.success and hybrid.global_plans == 0 and not hybrid.tracked.any()
    assert np.array_equal(hybrid.q, reactive.q)
    assert hybrid.steps == PAPER[name]


def test_missing_extra_hybrid_falls_back_and_global_is_an_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ompl", None)  # `import ompl` now raises ImportError
    assert not ompl_available()
    sc = contarm.example("paper-dynamic")
    with pytest.warns(UserWarning, match="contarm\\[plan\\]"):
        res = contarm.plan(sc)
    assert res.success and res.summary()["planning"] == "reactive"
    with pytest.raises(contarm.planning.OmplMissing, match="pip install"):
        contarm.plan(sc.with_settings(planning={"mode": "global"}))
    from contarm.cli import main

    assert main(["run", "paper-dynamic", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning" in err and "contarm[plan]" in err


def test_missing_extra_global_mode_exits_2(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ompl", None)
    d = example_dict("paper-dynamic")
    d["planning"] = {"mode": "global"}
    f = tmp_path / "g.yaml"
    f.write_text(contarm.scenarios.dump_yaml(d))
    from contarm.cli import main

    assert main(["run", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "planning.mode" in err and "pip install" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@needs_ompl
def test_target_inside_an_obstacle():
    d = wall_scene("hybrid")
    d["targets"] = [[0.21, 0.0, 0.3]]
    # a static obstacle on the target: refused when the scenario is loaded
    static = dict(d, obstacles=d["obstacles"] + [{"type": "sphere", "radius": 0.03, "center": [0.2, 0.0, 0.3]}])
    with pytest.raises(contarm.ScenarioError, match="lies inside"):
        Scenario.from_dict(static)
    # a moving one (not checked at load) sitting on it when the target is planned: the planner says so
    d["obstacles"].append({"type": "sphere", "radius": 0.03,
                           "path": {"times": [0.0, 1000.0], "centers": [[0.2, 0.0, 0.3], [0.2, 0.0, 0.3001]]}})  # fmt: skip
    res = contarm.plan(Scenario.from_dict(d))
    assert not res.success and res.message.startswith("target 1 lies inside or within r_s of an obstacle")


@needs_ompl
def test_no_collision_free_pose_reaches_a_caged_target():
    # the target 3 cm inside a closed shell of points: the tip could be there, the body cannot
    d = wall_scene("global")
    cage = dome_points([0.15, 0.0, 0.35], 0.03, [0, 0, 1.0], h=0.005)
    cage = np.vstack([cage, 2 * np.array([0.15, 0.0, 0.35]) - cage])  # both halves
    d["obstacles"] = [{"type": "points", "points": np.round(cage, 6).tolist()}]
    d["targets"] = [[0.15, 0.0, 0.35]]
    res = contarm.plan(Scenario.from_dict(d))
    assert not res.success and res.message.startswith("no collision-free pose reaches target 1")


@needs_ompl
def test_no_path_found_within_the_time_limit(tmp_path):
    # 1 µs: no machine finds the detour around the wall in it (1 ms was enough once the compiled
    # clearance got faster: RRT-Connect found the path within it)
    d = wall_scene("global", time_limit=1e-6)
    f = tmp_path / "t.yaml"
    f.write_text(contarm.scenarios.dump_yaml(d))
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "run", str(f), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    assert "no path to target 1 found within 1e-06 s" in r.stdout
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["global_plans"] == 1 and summary["success"] is False
    assert "leaked" not in r.stderr and "Info:" not in r.stderr and "Error:" not in r.stderr


@pytest.mark.parametrize(
    "planning, field, words",
    [
        ({"mode": "sometimes"}, "planning.mode", "expected"),
        ({"planner": "astar"}, "planning.planner", "expected"),
        ({"time_limit": 0}, "planning.time_limit", "expected > 0"),
        ({"seed": -1}, "planning.seed", "expected >= 0"),
        ({"seed": 1.5}, "planning.seed", "expected"),
        ({"margin": 0.001}, "planning.margin", "collision_distance"),
        ({"simplify": "yes"}, "planning.simplify", "expected"),
        ({"guard": 1}, "planning.guard", "expected"),
        ({"horizon": 3}, "planning", "unknown key 'horizon'"),
    ],
)
def test_planning_block_schema_errors(planning, field, words):
    d = example_dict("paper-tube")
    d["planning"] = planning
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict(d)
    assert e.value.path == field and words in str(e.value)


def test_planning_block_round_trips_and_is_in_the_schema():
    d = example_dict("paper-tube")
    d["planning"] = {"mode": "global", "planner": "rrtstar", "time_limit": 2.0, "seed": 3, "margin": 0.01}
    sc = Scenario.from_dict(d)
    assert Scenario.from_dict(sc.to_dict()).planning == sc.planning
    assert sc.planning["simplify"] is True and sc.planning["planner"] == "rrtstar"
    props = contarm.scenarios.SCENARIO_SCHEMA["properties"]["planning"]["properties"]
    assert {"mode", "planner", "time_limit", "seed", "margin", "simplify"} <= set(props)


def test_prm_is_refused_with_the_reason():
    d = example_dict("paper-tube")
    d["planning"] = {"planner": "prm"}
    with pytest.raises(ScenarioError, match="deadlock") as e:
        Scenario.from_dict(d)
    assert e.value.path == "planning.planner"


@needs_ompl
@pytest.mark.parametrize("planner", ["rrtstar", "bitstar", "aorrtc"])
def test_every_planner_solves_the_wall_trap(planner):
    from contarm.planning._global import available_planners

    if planner not in available_planners():
        pytest.skip(f"{planner} is not in this OMPL build")
    d = copy.deepcopy(wall_scene("global", planner=planner))
    res = contarm.plan(Scenario.from_dict(d))
    assert res.success, res.message


@needs_ompl
def test_global_paths_are_tracked_around_moving_spheres_and_replanned():
    sc = contarm.example("paper-dynamic").with_settings(planning={"mode": "global"})
    res = contarm.plan(sc)
    assert res.success, res.message
    plans = [e["target"] for e in res.events if e["kind"] == "global-plan"]
    assert len(plans) > len(set(plans)) >= len(sc.targets) - 1  # every target planned, some replanned
    assert res.tracked.mean() > 0.5
    # independent clearance: dense backbone against the spheres' analytic surfaces
    s = np.linspace(0.0, 3.0, 1201)
    worst = np.inf
    for q, t in zip(res.q, res.t, strict=True):
        p = sc.arm.position(q, s)
        for ob in sc.obstacles:
            worst = min(worst, float(np.min(np.linalg.norm(p - ob.center(t), axis=1))) - ob.radius)
    assert worst - 0.5 * 0.21 / 400 >= sc.controller["collision_distance"]


@needs_ompl
def test_no_path_found_within_the_budget_of_checks():
    res = contarm.plan(Scenario.from_dict(wall_scene("global", max_checks=2)))
    assert not res.success
    assert res.message.startswith("no path to target 1 found within") and "state checks" in res.message


@needs_ompl
def test_certified_motion_checks_never_pass_a_segment_through_the_wall():
    from contarm.planning import Planner
    from contarm.planning._goalpose import goal_poses

    sc = Scenario.from_dict(wall_scene("global"))
    P = Planner(sc)
    jp = P.joint_space_planner()
    goals, _ = goal_poses(
        P.lower, P.upper, P._tip, lambda x: sc.arm.jacobian(x, 3.0), lambda x: P._clearance(x, 0.0),
        np.array(WALL_TARGET), [sc.arm.start], 0.008, 0.01, np.random.default_rng(0),
    )  # fmt: skip
    assert goals
    q0 = sc.arm.start

    def dense(path, n=60):
        return np.vstack(
            [a + (b - a) * u for a, b in zip(path[:-1], path[1:], strict=True) for u in np.linspace(0, 1, n)]
        )

    straight = np.array([q0, goals[0]])
    # the straight motion crosses the wall (an independent dense check says so), and is refused
    assert independent_clearance(sc.arm, dense(straight), WALL) < sc.controller["collision_distance"]
    assert not jp.path_valid(straight, 0.0)
    gp = jp.plan(q0, goals, 0.0, 5.0, seed=1)
    assert gp.q is not None and jp.path_valid(gp.q, 0.0)
    assert independent_clearance(sc.arm, dense(gp.q), WALL) >= sc.controller["collision_distance"]


@needs_ompl
def test_a_dome_over_the_tip_is_left_from_the_clearest_pose_with_ideal_sensing():
    """Trap seed 55 (a dome over the resting tip, the target above its top), ideal sensing: the
    reactive law stalls under the dome, millimetres from it; the give-up plan starts where this
    target's trajectory was clearest (here its first pose), reached by retracing it."""
    from contarm.evaluation._bench import scenario_for
    from contarm.evaluation._families import generate

    d = generate("traps", 55)
    assert d["description"] == "trap: dome"
    sc = scenario_for("traps", 55, "hybrid-ideal", _one_stop(d))  # (the default stop rests 25 mm off)
    res = contarm.plan(sc)
    assert res.success and not res.collided, res.message
    kinds = [e["kind"] for e in res.events]
    assert "rewind" in kinds and kinds.index("rewind") < kinds.index("global-plan")
    rewind = next(e for e in res.events if e["kind"] == "rewind")
    n = rewind["steps"]
    first_tracked = int(np.argmax(res.tracked))
    start = first_tracked + n - 1  # the last retraced row: where the plan starts
    # a static scene: the retrace is exactly the recorded rows, back to the clearest of them
    assert res.clearance[start] == res.clearance[:first_tracked].max()
    np.testing.assert_array_equal(res.q[start], res.q[int(np.argmax(res.clearance[:first_tracked]))])
    # it stalled in the pinch: a quarter of the clearance it had, or less (here ~9 mm against
    # the 6 cm of its first pose; a plan from there spent its 15,000 checks without a path)
    assert res.clearance[first_tracked - 1] < 0.25 * res.clearance[:first_tracked].max()
    pts = np.asarray(d["obstacles"][0]["points"])
    assert independent_clearance(sc.arm, res.q, pts) >= sc.controller["collision_distance"]
    assert np.linalg.norm(res.tip[-1] - np.asarray(d["targets"][0])) <= sc.controller["tolerance"]


@needs_ompl
def test_both_loops_plan_a_given_up_target_from_its_clearest_pose():
    """The plate with no guard and no restarts: the reactive law stalls under it and the target
    is given up at once; both loops retrace the target's trajectory to its clearest row (its
    first) and plan from there, with the same events and trajectory."""
    d = wall_scene("hybrid", guard=False)
    d["obstacles"] = [{"type": "points", "points": np.round(PLATE, 6).tolist()}]
    d["targets"] = [PLATE_TARGET]
    d["controller"] = {**d["controller"], "max_restarts": 0}
    sc = Scenario.from_dict(d)
    runs = {b: contarm.plan(sc, backend=b) for b in ("numba", "numpy")}
    a, b = runs["numba"], runs["numpy"]
    for r in (a, b):
        assert r.success and not r.collided, r.message
        kinds = [e["kind"] for e in r.events]
        assert kinds == ["rewind", "global-plan", "reached"], kinds
        rewind = r.events[0]
        stall = rewind["step"] - rewind["steps"]  # the stall row: the rewind's rows follow it
        assert rewind["steps"] == stall  # back to row 0, the clearest of the target's rows
        assert np.argmax(r.clearance[: stall + 1]) == 0
        # the retrace ends where the trajectory began (tracked, to its own tolerance)
        assert np.linalg.norm(r.tip[rewind["step"]] - r.tip[0]) < 2e-3
    assert [(e["kind"], e["step"]) for e in a.events] == [(e["kind"], e["step"]) for e in b.events]
    # the two clearances agree within ACCURACY, not bit for bit, so a state that close to the
    # margin may be valid on one side only and OMPL's count of checks may differ by a few (766
    # against 768 on this machine, at the previous commit too); the plan itself is the same path
    ca, cb = a.events[1]["checks"], b.events[1]["checks"]
    assert abs(ca - cb) <= 0.01 * max(ca, cb), (ca, cb)
    assert a.q.shape == b.q.shape and np.max(np.abs(a.q - b.q)) < 1e-9
    assert independent_clearance(sc.arm, a.q, PLATE) >= sc.controller["collision_distance"]


@needs_ompl
def test_a_retrace_ends_before_a_moving_obstacle_where_the_arm_was():
    """Moving-spheres scene 189: the guard refuses a step of target 10 and the plan would start
    from that target's clearest pose, but a sphere has moved in where the arm was; the retrace
    is checked step by step and ends before it comes within r_s (it collided 22 mm deep when
    it was not)."""
    from contarm.evaluation._bench import scenario_for
    from contarm.evaluation._families import generate

    d = generate("moving", 189)
    sc = scenario_for("moving", 189, "hybrid", d)
    res = contarm.plan(sc)
    assert res.success and not res.collided, res.message
    guard = next(e for e in res.events if e["kind"] == "guard")
    rewind = next(e for e in res.events if e["kind"] == "rewind")
    first = max(e["step"] for e in res.events if e["kind"] == "reached" and e["target"] == guard["target"] - 1)
    behind = guard["step"] - first  # the target's rows before the guard: all clearer than its last
    assert int(np.argmax(res.clearance[first : guard["step"] + 1])) < behind  # a retrace was due
    assert 0 < rewind["steps"] < behind  # and it ended early
    # the whole trajectory against the spheres where they were at each row's time, dense backbone
    rs, s = sc.controller["collision_distance"], np.linspace(0.0, sc.arm.n_sections, 1201)
    spacing = float(np.max(sc.arm.rest_length + sc.arm.extension[:, 1])) / 400
    worst = min(
        float(np.min(ob.distance(sc.arm.position(q, s), float(t))[0]))
        for q, t in zip(res.q, res.t, strict=True)
        for ob in sc.obstacles
    )
    assert worst - sc.arm.body_radius - 0.5 * spacing >= rs


def test_paper_dynamic_is_the_same_scene_when_the_compile_cache_is_cold(monkeypatch):
    """Its sphere paths come from an obstacle-free run; on a cold cache that run takes the numpy
    twin (loading the scene must not compile the kernels in the process), and the scene is the
    same, value for value."""
    import contarm.planning
    from contarm._fast import warm
    from contarm.scenarios import _builtin

    warm_scene = _builtin.paper_dynamic_dict()
    used = []
    real_plan = contarm.planning.plan

    def recording(sc, backend="auto", **k):
        used.append(backend)
        return real_plan(sc, backend=backend, **k)

    monkeypatch.setattr(contarm.planning, "plan", recording)
    monkeypatch.setattr(warm, "is_warm", lambda: False)
    _builtin._paper_dynamic_cached.cache_clear()
    try:
        cold_scene = _builtin.paper_dynamic_dict()
    finally:
        _builtin._paper_dynamic_cached.cache_clear()
    assert used == ["numpy"]
    for a, b in zip(warm_scene["obstacles"], cold_scene["obstacles"], strict=True):
        assert a["path"]["times"] == b["path"]["times"] and a["path"]["centers"] == b["path"]["centers"]
        assert a["radius"] == b["radius"]
    assert warm_scene["description"] == cold_scene["description"]
