"""The global part of the hybrid loop: plan to a target with OMPL, then track the path.

:func:`global_segment` is what :class:`~contarm.planning.Planner` calls when a target has stalled
(mode ``hybrid``) or before each target (mode ``global``).  From the current pose and time it

1. checks the target itself: inside, or within r_s (plus the body radius) of, an obstacle, it can
   never be reached ("target k lies inside or within r_s of an obstacle");
2. finds goal poses (:func:`._goalpose.goal_poses`; none: "no collision-free pose reaches
   target k");
3. plans a joint-space path to any of them (:class:`._global.JointSpacePlanner`; none within
   the time limit: "no path to target k found within T s", or within the budget of checks:
   "no path to target k found within N state checks (T s)");
4. tracks the path: the path's vertices are subdivided so that no backbone point moves more than
   ``max_tip_speed * dt`` between two successive states (estimated on 8 sub-steps of each
   segment), and each control step moves the arm to the next state, a joint-space tracking task,
   ``qdot = (q_ref - q) / dt``.  Avoidance stays active against *moving* obstacles (the static
   ones were planned around with the margin, so their repulsion would only push the arm off a
   valid path): ideal sensing (eq. 6) gives closest points within r_0, each a distance row
   ``u_k^T J_k`` as in the ``distance`` law, solved with priority over the tracking task
   (damped, weighted).  When moving obstacles are present, the next ``RECHECK_AHEAD`` states of
   the path are re-checked every ``RECHECK`` steps against the world at the time the arm will be
   at each (:func:`ahead_clear`); when one has lost the margin, the planner replans from the
   current pose against the world at that moment.  After ``MAX_REPLANS`` replans the segment
   hands the target back to the reactive law (event ``global-handback``): the world keeps
   moving across the paths, and the reactive law avoids moving obstacles by itself.

At the path's end the arm is at a goal pose, with its tip within half the tolerance of the
target, and the reactive loop takes over again.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..sensing import IdealSensing, alpha_n, alpha_o
from ._goalpose import goal_poses

RECHECK = 10  # steps between re-checks of the rest of the path (moving obstacles only)
RECHECK_AHEAD = 100  # states of the dense path re-checked ahead of the arm
MAX_REPLANS = 3  # per global segment
REWIND_STEPS_PER_POSE = 3  # a retrace (event rewind) takes at most this many steps per retraced pose
GOALS_WANTED = 3  # goal poses handed to OMPL (GoalStates): see docs/planner.md
SUBSTEPS = 8  # sub-steps per path segment when estimating its backbone travel


@dataclass
class Segment:
    """Rows of a global segment (the arm's motion while it followed a planned path), its
    outcome and its events."""

    q: list = field(default_factory=list)
    t: list = field(default_factory=list)
    tip: list = field(default_factory=list)
    clear: list = field(default_factory=list)
    active: list = field(default_factory=list)
    ok: bool = False
    message: str = ""
    events: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.q)

    def add(self, planner, q: np.ndarray, t: float, active: int, clear: float | None = None) -> None:
        """One row: the pose, its time, tip and recorded clearance (``clear`` when known), the
        active avoidance rows."""
        self.q.append(q)
        self.t.append(t)
        self.tip.append(planner._tip(q))
        self.clear.append(planner._clearance(q, t) if clear is None else clear)
        self.active.append(active)


def target_blocked(planner, target: np.ndarray, t: float) -> bool:
    """Whether ``target`` lies inside, or within r_s + body radius of, an obstacle at time ``t``."""
    x = np.asarray(target, dtype=float)[None]
    lim = planner.c["collision_distance"] + planner.arm.body_radius
    return any(float(ob.distance(x, t)[0][0]) < lim for ob in planner.obstacles)


def ahead_clear(planner, dense: np.ndarray, i: int, t: float, margin: float) -> bool:
    """Whether the next ``RECHECK_AHEAD`` states of a tracked path (every ``RECHECK``-th, and the
    last) keep ``margin`` against the world at the time the arm will be there (one state per step)."""
    dt = planner.c["dt"]
    idx = list(range(i, min(i + RECHECK_AHEAD, len(dense)), RECHECK)) + [min(i + RECHECK_AHEAD, len(dense)) - 1]
    return all(planner._clearance(dense[j], t + (j - i + 1) * dt) >= margin for j in idx if j >= i)


#: a global path is tracked in steps of ``max_tip_speed * dt`` (they do not count against the
#: target's ``max_steps_per_target``, the reactive loop's budget); a path that needs more than
#: this many times that budget fails the target (a tiny dt or tip speed would otherwise fill the
#: memory with states: 10^10 of them at dt = 1e-12 s)
TRACK_FACTOR = 20
#: and never more than this many (a budget of 10^6 steps would otherwise allow 2 10^7 states, GBs)
MAX_TRACK_STATES = 200_000


def densify(arm, path: np.ndarray, step: float, max_states: int | None = None) -> np.ndarray | None:
    """The states of ``path (m, dof)`` subdivided so that no backbone point moves more than about
    ``step`` (m) between two successive states; the vertices are kept.  None when that takes more
    than ``max_states`` states (a tiny ``dt`` or tip speed: each state is at least one step)."""
    n = arm.n_sections
    s = np.linspace(0.0, n, 4 * n + 1)
    counts = []
    for a, b in zip(path[:-1], path[1:], strict=True):
        u = np.linspace(0.0, 1.0, SUBSTEPS + 1)
        P = np.array([arm.positions_unchecked(a + (b - a) * x, s) for x in u])
        travel = float(np.sum(np.max(np.linalg.norm(np.diff(P, axis=0), axis=2), axis=1)))
        counts.append(max(1, math.ceil(travel / step)))
    if max_states is not None and 1 + sum(counts) > max_states:
        return None
    out = [path[0]]
    for a, b, m in zip(path[:-1], path[1:], counts, strict=True):
        for j in range(1, m + 1):
            out.append(a + (b - a) * (j / m))
    return np.array(out)


class _Tracker:
    """The joint-space tracking step with avoidance of moving obstacles."""

    def __init__(self, planner) -> None:
        self.p = planner
        self.moving = [ob for ob in planner.obstacles if getattr(ob, "moving", False)]
        self.sensing = IdealSensing(planner.r0)

    def step(self, q: np.ndarray, t: float, q_ref: np.ndarray) -> tuple[np.ndarray, int]:
        p, c = self.p, self.p.c
        dt = c["dt"]
        v = (q_ref - q) / dt
        k = 0
        if self.moving and c["avoidance"]:
            det = self.sensing.sense(p.arm, q, t, self.moving)
            w = alpha_n(det.distance, c["critical_distance"], p.r0) if len(det) else np.zeros(0)
            live = w > 0
            k = int(np.sum(live))
            if k:
                s_k, d_k, u_k, vel = det.s[live], det.distance[live], det.direction[live], det.velocity[live]
                w = w[live]
                J = p.arm.jacobian(q, s_k).reshape(k, 3, -1)
                D = w[:, None] * np.einsum("ki,kij->kj", u_k, J)
                speed = alpha_o(d_k, c["critical_distance"], c["repel_gain"]) * c["repel_speed"]
                if c["obstacle_velocity"]:
                    speed = speed + np.maximum(0.0, np.einsum("ij,ij->i", vel, u_k))
                b = w * speed
                Wi = p.winv
                A = (D * Wi) @ D.T + c["damping"] ** 2 * np.eye(k)
                v = v + Wi * (D.T @ np.linalg.solve(A, b - D @ v))
        q_new = np.clip(q + v * dt, p.lower, p.upper)
        return q_new, k


def global_segment(planner, k: int, target: np.ndarray, q: np.ndarray, t: float, back=None) -> Segment:
    """Plan to target ``k`` from ``(q, t)`` and track the path (see the module docstring).

    ``back (m, dof)``: poses of the arm's own recent trajectory, newest first, retraced before
    planning from the last of them: a plan for a target under way starts from the clearest pose of
    its trajectory (:meth:`Planner._rewind`).  They are tracked as a path's states are (avoidance
    of moving obstacles active; the next pose once this one is reached or nearly), at most
    ``REWIND_STEPS_PER_POSE`` steps per pose, each step checked as the guard checks a reactive
    one (a step that would come within r_s ends the retrace there: a moving obstacle may be
    where the arm was); without moving obstacles each step is exactly the next pose."""
    p = planner
    c, pl = p.c, p.planning
    seg = Segment()
    label = f"target {k + 1}"
    if target_blocked(p, target, t):
        seg.message = f"{label} lies inside or within r_s of an obstacle"
        return seg
    jp = p.joint_space_planner()
    tracker = _Tracker(p)
    dt = c["dt"]
    q, t = np.asarray(q, dtype=float).copy(), float(t)
    if back is not None and len(back):
        back = np.asarray(back, dtype=float)
        i, n_back = 0, 0
        while i < len(back) and n_back < REWIND_STEPS_PER_POSE * len(back):
            q_ref = back[i]
            q_new, n_active = tracker.step(q, t, q_ref)
            c_new = p._clearance(q_new, t + dt)
            if p._guarded(q, t, c_new):  # (a moving obstacle where the arm was): plan from here
                break
            t = t + dt
            n_back += 1
            prev = back[i - 1] if i > 0 else q
            if n_active == 0 or np.max(np.abs(q_new - q_ref)) < 1e-12:
                i += 1
            elif jp.bound(q_ref - q_new) < 0.5 * jp.bound(q_ref - prev):
                i += 1
            q = q_new
            seg.add(p, q, t, n_active, c_new)
        seg.events.append({"step": -1, "t": t, "kind": "rewind", "target": k, "steps": n_back})
    replans = 0
    while True:
        attempt = p.global_attempts
        p.global_attempts += 1
        t0 = time.perf_counter()
        rng = np.random.default_rng([int(pl["seed"]), k, attempt])
        goals, _ = goal_poses(
            p.lower, p.upper, p._tip, lambda x: p.arm.jacobian(x, float(p.arm.n_sections)),
            lambda x, t=t: p._clearance(x, t), target, [q, p.arm.start],
            float(pl["margin"]), float(c["tolerance"]), rng, want=GOALS_WANTED,
        )  # fmt: skip
        t_goal = time.perf_counter() - t0
        if not goals:
            p.planning_time += t_goal
            seg.message = f"no collision-free pose reaches {label}"
            return seg
        gp = jp.plan(q, goals, t, float(pl["time_limit"]), int(rng.integers(1 << 30)), int(pl["max_checks"]))
        p.global_plans += 1
        p.planning_time += t_goal + gp.time
        ev = {
            "step": -1, "t": t, "kind": "global-plan", "target": k, "found": gp.q is not None,
            "time": t_goal + gp.time, "goal_time": t_goal, "length": gp.length, "goals": len(goals),
            "checks": gp.checks,
        }  # fmt: skip
        seg.events.append(ev)
        if gp.q is None:
            if gp.budget_spent:
                seg.message = f"no path to {label} found within {gp.checks} state checks ({gp.time:.1f} s)"
            else:
                seg.message = f"no path to {label} found within {float(pl['time_limit']):g} s"
            return seg
        cap = min(TRACK_FACTOR * int(c["max_steps_per_target"]), MAX_TRACK_STATES)
        dense = densify(p.arm, gp.q, c["max_tip_speed"] * dt, cap + 1)
        if dense is None:  # each state is a step at least: a tiny dt or tip speed
            seg.message = (
                f"the path to {label} takes more than {cap} tracking steps (the least of {TRACK_FACTOR} x "
                f"controller.max_steps_per_target and {MAX_TRACK_STATES}) of dt = {dt:g} s at max_tip_speed = "
                f"{c['max_tip_speed']:g} m/s"
            )
            return seg
        ev["states"] = len(dense)
        i = 1
        n_steps = 0
        invalid = False
        while i < len(dense):
            q_ref = dense[i]
            q_new, n_active = tracker.step(q, t, q_ref)
            t = t + dt
            n_steps += 1
            q = q_new
            seg.add(p, q, t, n_active)
            if n_active == 0 or np.max(np.abs(q - q_ref)) < 1e-12:
                i += 1
            elif jp.bound(dense[i] - q) < 0.5 * jp.bound(dense[i] - dense[i - 1]):
                i += 1
            if tracker.moving and n_steps % RECHECK == 0 and not ahead_clear(p, dense, i, t, float(pl["margin"])):
                invalid = True
                break
        if not invalid:
            seg.ok = True
            return seg
        if replans >= MAX_REPLANS:  # the world keeps moving across the paths: the reactive law goes on
            seg.ok = True
            seg.events.append({"step": -1, "t": t, "kind": "global-handback", "target": k, "replans": replans})
            return seg
        replans += 1
