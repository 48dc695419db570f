"""The reactive planner: track the targets in order with the tip, avoid obstacles
with the body, hold the joint limits, recover from stalls (paper sections III-V).

One control step at time ``t`` and pose ``q``:

1. tip task ``v_e = eta (p_goal - p_e)``, its norm limited to ``max_tip_speed``;
   an obstacle sensed at the tip itself (the tip band, or an ideal closest point
   at ``s = N``) cannot be avoided in the tip task's null space, so it acts on
   ``v_e``: the component of ``v_e`` toward it is removed, weighted by
   ``alpha_n``, and its repelling velocity is added (the tip slides around the
   obstacle, or stalls in front of it, which recovery handles);
2. sensing (bands or ideal) gives detections ``(s_k, d_k, u_k)``; each becomes a
   secondary task of weight ``alpha_n(d_k)`` (eq. 8) and desired velocity
   ``alpha_o(d_k) repel_speed u_k`` (eq. 9), plus, when the obstacle's velocity is
   sensed and ``obstacle_velocity`` is on, its approach speed along ``u_k``;
   attractors add tasks that pull the arm point nearest to them;
3. the law (:mod:`._laws`) gives joint velocities; joints that would leave
   their box over the step are saturated and the tasks re-solved with the
   others (:func:`._laws.saturate_limits`); with ideal sensing (the
   ``distance`` and ``qp`` laws) the step is solved once more with a secant
   row beside each detection's row, along the obstacle's away-direction at the
   middle of the detection point's predicted chord (docs/sensing.md);
4. ``q <- q + qdot dt`` (never outside the box), ``t <- t + dt``; moving
   obstacles move with ``t``; the whole-body clearance of the new pose is recorded.

A target is reached when the tip is within ``tolerance``.  Recovery: when the
distance to the current goal has not shrunk by ``stall_progress`` over the last
``stall_window`` steps, the attempt has stalled; the next attempt starts from a
new pose derived from the stalled one: the tip is first driven to a detour
point ``detour_distance * (1 + r/2)`` away from the stalled tip, perpendicular
to the target direction, on the side away from the obstacle sensed nearest
the tip (restart ``r`` turns that side by ``r * 90`` degrees about the target
direction), and from the pose reached there the target is tracked again.  After
``max_restarts`` restarts, or ``max_steps_per_target`` steps, the target is
given up: the run ends at the pose closest to it and reports that distance.

Hybrid planning (``planning.mode``, :mod:`._hybrid`): in mode ``hybrid`` (the default), when a
target is given up (restarts used up, or the step limit), or at its first stall with
``trigger: stall``, a global joint-space plan (OMPL) is made from the current pose and tracked; the
reactive loop then resumes at the plan's goal pose.  In mode ``global`` every target is planned
first.  With ``guard: true`` (the default) a reactive step that would bring the body within
``collision_distance`` of an obstacle (the recorded clearance of the new pose below r_s, and below
that of the old pose at the new time: standing still would be safer) is not taken (event
``guard``): a global plan is made; when no plan is found (or the target's plans are spent) the
refused step counts as a stall (a restart, or the target is given up).  Every global plan made for
a target already under way (a guard's, a given-up target's) starts from the clearest pose of that
target's trajectory so far: the arm first retraces its own trajectory back to it (event
``rewind``, :meth:`Planner._rewind`).
At most ``MAX_GLOBAL_PER_TARGET`` global segments per target.  Scenes
where nothing is given up and nothing comes within r_s run exactly as in mode ``reactive``.
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..scenarios._schema import tip_damper_stop, tip_stop_behind
from ..sensing import BandSensing, Detections, IdealSensing, SimulatedSensors, alpha_n, alpha_o
from ..world import clearance
from ..world._clearance import grid_refine
from ._detour import approach, segment_clearance, sideways, visible_legs
from ._laws import saturate_limits, solve_promoting
from ._qp import QP_OK, build_qp, solve_qp

BASE_WEIGHTS = {"alpha": 70.0, "beta": 70.0, "z": 10.0}
MAX_GLOBAL_PER_TARGET = 2
#: a second sweep of the tip's dampers that moves the tip's velocity by no more than this (relative)
#: leaves it where it was (after a correction ``u . v`` equals its least rate only to rounding, and
#: a re-sweep moves it ~1e-17); ``contarm._fast.control.SWEEP_MOVED`` is its twin
SWEEP_MOVED = 1e-12
REWIND_MAX = 1000  # rows a plan under way may retrace (the clearest among the target's last ones)
MOTION_POINTS = 2  # per section: the backbone points whose motion max_point_speed bounds
MOTION_ITERATIONS = 8  # evaluations of a step's motion at most (Planner._limit_motion)
MOTION_AIM = 0.98  # each rescaling aims this far below the bound (no decision on a rounding's edge)


def tip_distance_behind(d, h, d_s, d_b, d_i):
    """The distance the tip's damper acts on (``contarm._fast.qp.tip_distance_behind`` is its twin).

    ``d`` sensed at the tip along the away-direction ``u``, ``h = (goal - p_e) . u + d`` the goal's
    height over the plane through the sensed point normal to ``u``.  A goal in front (``h >= 0``):
    ``d`` (the damper comes to rest at ``d_s``).  A goal behind (``h < 0``: approaching that surface
    brings the tip no nearer its goal): the damper brings the tip to rest at
    ``d_b' = min(d_b, d_s - h)`` instead (the stop moves out with the goal's depth, continuously
    from ``d_s`` at ``h = 0``), allowing ``-xi (d - d_b')/(d_i - d_b')``: ``d`` mapped linearly
    from ``[d_b', d_i]`` onto ``[d_s, d_i]``; below ``d_b'`` no approach, ``min(d, d_s)`` (below
    ``d_s`` the damper's own push away).  ``d_b <= d_s``: ``d`` always; ``d_b' >= d_i``: no
    approach inside ``d_i``."""
    if h >= 0.0 or d_b <= d_s or d >= d_i:
        return d
    d_b = min(d_b, d_s - h)
    if d_b < d_i and d >= d_b:
        return d_s + (d - d_b) * (d_i - d_s) / (d_i - d_b)
    return min(d, d_s)


def joint_speed_limits(arm, setting) -> np.ndarray:
    """``controller.max_joint_speed`` as one bound per joint (inf: none): ``None`` gives no bound
    beyond the joint box, one number bounds every joint (m/s or rad/s), a list one each."""
    if setting is None:
        return np.full(arm.dof, np.inf)
    return np.broadcast_to(np.asarray(setting, dtype=float), (arm.dof,)).copy()


def default_weights(arm) -> np.ndarray:
    """The paper's W: 1 for every actuator variable, 70, 70, 10 for alpha, beta, z."""
    return np.concatenate([np.ones(3 * arm.n_sections), [BASE_WEIGHTS[j] for j in arm.base_joints]])


@dataclass
class PlanResult:
    """The outcome of :func:`plan`.  One row per control step, the start pose first.

    Attributes
    ----------
    t : (K,)  q : (K, dof)  tip : (K, 3)  target : (K,) int  clearance : (K,)
    active : (K,) int
        Number of sensed obstacle tasks acting at each step.
    saturated : (K,) int
        Number of joints held at a limit at each step.
    tracked : (K,) bool
        Steps made while following a global path (hybrid / global planning).
    events : list of dict
        ``{"step", "t", "kind": "reached" | "restart" | "guard" | "rewind" | "global-plan" |
        "global-handback" | "failed", "target", ...}`` (``restart``: the ``distance`` to the target
        and the ``detour``'s points, one to three: a visible detour's one or two and its approach point;
        ``global-plan``: ``found``, ``time``,
        ``length`` (m, bound metric), ``goals``, ``checks``; ``guard``: the refused step's
        ``clearance``; ``rewind``: the ``steps`` retraced before a plan for a target under way).
    global_plans, planning_time
        Global plans made, and their wall time (s, goal poses and motion checks included).
    """

    scenario: str
    joint_names: list[str]
    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    target: np.ndarray
    clearance: np.ndarray
    active: np.ndarray
    saturated: np.ndarray
    events: list[dict[str, Any]]
    targets: np.ndarray
    reached: int
    restarts: int
    collided: bool
    closest_distance: float
    wall_time: float
    message: str
    step_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    settings: dict[str, Any] = field(default_factory=dict)
    global_plans: int = 0
    planning_time: float = 0.0
    tracked: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def success(self) -> bool:
        return self.reached == len(self.targets) and not self.collided

    @property
    def steps(self) -> int:
        return len(self.t) - 1

    @property
    def min_clearance(self) -> float:
        return float(np.min(self.clearance)) if len(self.clearance) else float("inf")

    def summary(self) -> dict[str, Any]:
        """The dict written as ``summary.json`` (SPEC section 6)."""
        mc = self.min_clearance
        return {
            "scenario": self.scenario,
            "success": bool(self.success),
            "reached": int(self.reached),
            "targets": int(len(self.targets)),
            "collided": bool(self.collided),
            "min_clearance": mc if np.isfinite(mc) else None,
            "steps": int(self.steps),
            "sim_time": float(self.t[-1]),
            "wall_time": float(self.wall_time),
            "restarts": int(self.restarts),
            "message": self.message,
            "closest_distance": float(self.closest_distance),
            "global_plans": int(self.global_plans),
            "planning_time": float(self.planning_time),
            **self.settings,
        }


def _failure_message(k: int, why: str, closest: float, row: int) -> str:
    """The message of a run that gives up target ``k`` (0-based; messages number targets from 1).
    The trajectory is cut at ``row``, the pose closest to the target."""
    why = "not reached: stalled" if why == "stalled" else why
    return f"target {k + 1} {why}, closest {closest:.4f} m; the trajectory ends at that pose (step {row})"


class Planner:
    """Runs one scenario; holds the per-run state that the steps share."""

    def __init__(self, scenario, backend: str = "auto", log_ompl: bool = False) -> None:
        self.sc = scenario
        self.arm = arm = scenario.arm
        c, s = scenario.controller, scenario.sensing
        self.c = c
        w = default_weights(arm) if c["weights"] is None else np.asarray(c["weights"], dtype=float)
        self.winv = 1.0 / w
        self.vmax = joint_speed_limits(arm, c["max_joint_speed"])
        if s["mode"] == "bands":
            self.sensing = BandSensing(
                arm,
                s["bands"],
                s["sensors_per_band"],
                s["range"],
                fov=s["fov"],
                tip=s["tip_band"],
                estimate_velocity=s["estimate_velocity"],
            )
        else:
            self.sensing = IdealSensing(
                s["range"], s["samples_per_section"], s["merge"], s["neighbour_margin"], s["max_neighbours"]
            )
        self.r0 = float(s["range"])
        # the velocity dampers (the tip under every law; every detection under the qp law)
        self.xi = float(c["damper_gain"])
        self.d_i = self.r0 if c["damper_start"] is None else float(c["damper_start"])
        rc = float(c["critical_distance"])
        self.d_s_body = rc if c["damper_stop"] is None else float(c["damper_stop"])
        self.d_s_tip = tip_damper_stop(c)
        self.d_b_tip = tip_stop_behind(c)
        self.qp_failures = 0
        self._qp_failed = False
        # ideal sensing's secant rows (docs/sensing.md) for the laws whose rows are distance rates
        self.second_order = (
            bool(s.get("second_order", False))
            and hasattr(self.sensing, "predicted_distance")
            and c["law"] in ("distance", "qp")
        )
        if hasattr(self.sensing, "reset"):
            self.sensing.reset()
        self.obstacles = list(scenario.obstacles)
        self.source = SimulatedSensors(arm, self.sensing, self.obstacles)
        self.last: dict[str, Any] = {}
        self.attractors = list(scenario.attractors)
        self.lower, self.upper = arm.lower, arm.upper
        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"Expected backend in ('auto', 'numba', 'numpy'), got {backend!r}")
        from .. import _fast

        if backend == "numba" and not _fast.available():
            raise ValueError("Expected numba for backend 'numba' (pip install 'contarm[fast]'), but it does not import")
        self.fast = None
        if backend != "numpy" and _fast.available():
            self.fast = _fast.FastBackend(scenario, self.winv, self.vmax)  # every obstacle kind is packed
        self.backend = "numba" if self.fast is not None else "numpy"
        self.compiled_step = self.fast is not None
        from ._controller import Controller

        self.controller = Controller._of_planner(self)
        self._record = None
        self._init_planning(log_ompl)

    # ------------------------------------------------------- global planning
    def _init_planning(self, log_ompl: bool) -> None:
        from ..scenarios import PLANNING_DEFAULTS

        self.planning = dict(PLANNING_DEFAULTS)
        self.planning.update(getattr(self.sc, "planning", None) or {})
        self.mode = self.planning["mode"]
        self.global_plans = self.global_attempts = 0
        self.planning_time = 0.0
        self._globals_k = 0
        self._used: list[np.ndarray] = []  # this target's detours: their first legs' directions
        self._legs: list[np.ndarray] = []  # the current detour's points still ahead
        self._tracked: list[int] = []
        self._jsp = None
        if self.mode == "reactive":
            return
        from ._global import OmplMissing, ompl_available, set_ompl_log

        if not ompl_available():
            if self.mode == "global":
                raise OmplMissing()
            warnings.warn(
                "OMPL is not installed (pip install 'contarm[plan]'): planning mode 'hybrid' runs the reactive "
                "loop alone",
                UserWarning,
                stacklevel=3,
            )
            self.mode = "reactive"
            return
        set_ompl_log(log_ompl)

    def joint_space_planner(self):
        """The OMPL adapter for this scenario (:class:`._global.JointSpacePlanner`), made once."""
        if self._jsp is None:
            from ._global import JointSpacePlanner

            p = self.planning
            self._jsp = JointSpacePlanner(
                self.arm, self._clearance, p["margin"], self.c["collision_distance"], p["planner"], p["simplify"]
            )
        return self._jsp

    def _global_first(self) -> bool:
        """Hybrid with ``trigger: stall``: a stalled target is planned before any restart."""
        return self.mode == "hybrid" and self.planning["trigger"] == "stall" and self._globals_k < MAX_GLOBAL_PER_TARGET

    def _global_due(self, failed: bool) -> bool:
        if self.mode == "reactive" or self._globals_k >= MAX_GLOBAL_PER_TARGET:
            return False
        return failed or (self.mode == "global" and self._globals_k == 0)

    def _guard_level(self) -> float:
        """The clearance below which a reactive step is not taken (``planning.guard``), or -inf."""
        if self.mode == "reactive" or not self.planning["guard"] or not self.c["avoidance"]:
            return -np.inf  # (without avoidance the arm is meant to go straight: no guard either)
        return float(self.c["collision_distance"])

    def _guarded(self, q, t, c_new) -> bool:
        """Whether the guard refuses a step to a pose of clearance ``c_new`` at ``t + dt`` from
        ``(q, t)``: below r_s, and below the old pose's clearance at the new time."""
        return c_new < self._guard_level() and self._clearance(q, t + self.c["dt"]) > c_new

    def _rewind(self, Q, C, first: int, last: int):
        """The poses to retrace before a global plan from row ``last`` (a guard's, a given-up
        target's): rows ``last - 1`` down to the clearest row ``j`` of this target's trajectory
        (``max(first, last - REWIND_MAX) <= j <= last`` by recorded clearance ``C``, the latest of
        equals); None when row ``last`` is that row.  (With moving obstacles the recorded
        clearances are those of their own times; the retrace avoids the moving obstacles as it
        goes, :func:`._hybrid.global_segment`.)  A plan from where the reactive law stalled or was refused starts
        in the pinch the law could not leave (under a dome, in a cup, millimetres from a plate);
        its first motions, certified from a clearance near r_s, can only be short, and RRT-Connect
        spends its check budget there (docs/planner.md, the guard)."""
        j = max(range(max(first, last - REWIND_MAX), last + 1), key=lambda i: (C[i], i))
        if j == last:
            return None
        return np.array([Q[i] for i in range(last - 1, j - 1, -1)])

    def _global_segment(self, k, target, q, t, row0, back=None):
        """A global segment from row ``row0``; its events carry their step numbers."""
        from ._hybrid import global_segment

        self._globals_k += 1
        seg = global_segment(self, k, target, q, t, back)
        for ev in seg.events:
            ev["step"] = row0 + int(round((ev["t"] - t) / self.c["dt"]))
        self._tracked.extend(range(row0 + 1, row0 + 1 + len(seg)))
        return seg

    # the per-step work, on either path
    def _tip(self, q):
        if self.fast is not None:
            return self.fast.tip(q)
        return self.arm.position(q, float(self.arm.n_sections))

    def _advance(self, q, t, goal):
        """``(q_new, n_active, n_saturated)`` of one step."""
        if self._record is not None:
            # the loop as a real arm runs it: simulated readings -> Controller.step -> integration
            readings = self.source.read(q, t) if (self.c["avoidance"] and self.obstacles) else None
            if readings is None:
                readings = np.full(self._log_ctl.readings_shape, np.inf)
            qd = self._log_ctl.step(q, readings, goal, t)
            self._record(t, q, readings, goal, qd)
            dg = self._log_ctl.diagnostics
            q_new = np.clip(q + qd * self.c["dt"], self.lower, self.upper)
            return q_new, dg["active"], dg["n_saturated"]
        if self.compiled_step:
            return self.fast.step(q, t, goal)
        q_new, det, nsat = self.step(q, t, goal)
        return q_new, int(np.sum(alpha_n(det.distance, self.c["critical_distance"], self.r0) > 0)), nsat

    def _clearance(self, q, t) -> float:
        if self.fast is not None:
            return self.fast.clearance(q, t)
        return clearance(self.arm, q, self.obstacles, t, self.c["clearance_samples"]).value

    # ------------------------------------------------------------------ step
    def _damper_rate(self, d, v_obs, u, d_s) -> float:
        """The least allowed rate of a sensed distance ``d`` (m/s): ``-xi (d - d_s)/(d_i - d_s)``,
        plus the obstacle's approach speed along ``u`` when that is fed forward."""
        least = -self.xi * (float(d) - d_s) / (self.d_i - d_s)
        if self.c["obstacle_velocity"]:
            least += max(0.0, float(np.dot(v_obs, u)))
        return least

    def _attractor_tasks(self, q):
        n = self.arm.n_sections
        s = np.linspace(0.0, n, 16 * n + 1)
        p = self.arm.positions_unchecked(q, s)
        out = []
        for a in self.attractors:
            f = np.linalg.norm(p - a.center, axis=1) - a.radius
            i = int(np.argmin(f))
            lo, hi = np.array([max(0.0, s[i] - s[1])]), np.array([min(float(n), s[i] + s[1])])
            x, v = grid_refine(
                lambda x, a=a: np.linalg.norm(self.arm.positions_unchecked(q, x) - a.center, axis=1), lo, hi
            )
            d = float(v[0]) - a.radius
            if d <= 0:
                continue
            pt = self.arm.positions_unchecked(q, x)[0]
            toward = (a.center - pt) / max(np.linalg.norm(a.center - pt), 1e-12)
            speed = min(a.gain * d, a.max_speed)
            out.append((float(x[0]), -toward, speed))
        return out

    def step(self, q: np.ndarray, t: float, goal: np.ndarray):
        """One control step, the loop of :func:`plan`: the simulated sensors (:attr:`source`, a
        :class:`contarm.sensing.SimulatedSensors`) read at ``(q, t)``, :meth:`Controller.step` on
        those readings (:attr:`controller`, the numpy twin; it calls :meth:`control`), then
        ``q + qdot dt`` held in the box.  Returns ``(q_new, detections, n_saturated)``, the
        detections those of the body (the tip's act through the tip damper)."""
        readings = self.source.read(q, t) if (self.c["avoidance"] and self.obstacles) else None
        qd = self.controller.step(q, readings, goal, t)
        last = self.controller._last
        det = last["det"]
        body = det.s < self.arm.n_sections - 1e-9
        if not body.all():
            det = Detections(*(getattr(det, f)[body] for f in ("s", "distance", "direction", "velocity", "band")))
        q_new = np.clip(q + qd * self.c["dt"], self.lower, self.upper)
        return q_new, det, last["nsat"]

    def control(self, q: np.ndarray, t: float, goal: np.ndarray, det: Detections):
        """The control law on detections ``det`` (every law; ideal sensing's secant rows when
        on): ``(qdot, n_saturated)``.  Leaves the step's tip Jacobian, damped tip velocity and
        saturated joints in ``self.last`` (:class:`contarm.Controller` diagnostics)."""
        arm, c = self.arm, self.c
        n = arm.n_sections
        att = self._attractor_tasks(q) if self.attractors else []
        at_tip = det.s >= n - 1e-9
        tip_det = det
        if at_tip.any():
            tip_det = Detections(*(getattr(det, f)[at_tip] for f in ("s", "distance", "direction", "velocity", "band")))
            det = Detections(*(getattr(det, f)[~at_tip] for f in ("s", "distance", "direction", "velocity", "band")))
        s_tasks = np.concatenate([[float(n)], det.s, [a[0] for a in att]])
        T, J6 = arm.kinematics(q, s_tasks)
        p_e, J_e = T[0, :3, 3], J6[0, :3]
        A = J6[1:, :3]
        if at_tip.any() and self.d_b_tip > self.d_s_tip:  # a goal behind a surface at the tip
            rel = goal - p_e
            dd = [
                tip_distance_behind(float(d), float(rel @ u) + float(d), self.d_s_tip, self.d_b_tip, self.d_i)
                for d, u in zip(tip_det.distance, tip_det.direction, strict=True)
            ]
            tip_det = Detections(tip_det.s, np.array(dd), tip_det.direction, tip_det.velocity, tip_det.band)

        v_e0 = c["tip_gain"] * (goal - p_e)
        sp = np.linalg.norm(v_e0)
        if sp > c["max_tip_speed"]:
            v_e0 *= c["max_tip_speed"] / sp
        k_obs = len(det)
        A_det, A_att = A[:k_obs], A[k_obs:]
        law, lam = c["law"], c["damping"]
        dt = c["dt"]
        qd_lo, qd_hi = (self.lower - q) / dt, (self.upper - q) / dt
        qd_lo, qd_hi = np.maximum(qd_lo, -self.vmax), np.minimum(qd_hi, self.vmax)
        has_tip = bool(at_tip.any())
        qd, nsat = self._solve(law, lam, J_e, v_e0, det, A_det, tip_det if has_tip else None, att, A_att, qd_lo, qd_hi)
        if self.second_order and len(det) + (len(tip_det) if has_tip else 0):
            # secant rows (see docs/sensing.md): each row holds its distance to first order, along
            # the gradient at the current point; over a step the gradient of a surface that curves
            # toward the arm (a tube's wall seen from inside, the next point of a cloud) turns, and
            # a sideways step loses distance the row does not see.  Predict the step, take the
            # gradient at the middle of each detection point's chord, and solve again with a second
            # row per detection along it (same distance, same desired rate).
            # a neighbour row (one point of a set: convex) is left as it is, one row, and so is a
            # row whose secant is not the more pessimistic; a pair's rows weigh 1/sqrt(2) each
            src = self.sensing.last_source
            nbr = self.sensing.last_neighbour
            s_all = np.concatenate([det.s, tip_det.s if has_tip else np.zeros(0)])
            src_all = np.concatenate([src[~at_tip], src[at_tip]])
            own = ~np.concatenate([nbr[~at_tip], nbr[at_tip]])
            p0 = arm.positions_unchecked(q, s_all)
            q1 = np.clip(q + qd * dt, self.lower, self.upper)
            pm = 0.5 * (p0 + arm.positions_unchecked(q1, s_all))
            u_all = np.concatenate([det.direction, tip_det.direction if has_tip else np.zeros((0, 3))])
            um = u_all.copy()
            if own.any():
                um[own] = self.sensing.predicted_distance(
                    arm, None, t + 0.5 * dt, self.obstacles, None, src_all[own], pm[own]
                )[1]
            # only where the secant is the more pessimistic of the two over the predicted chord (a
            # surface curving toward the arm); elsewhere (convex, e.g. a sphere) the row stays the
            # one row it was
            chord = 2.0 * (pm - p0)
            pair = own & (np.einsum("ij,ij->i", um - u_all, chord) < 0.0)
            um = np.where(pair[:, None], um, u_all)
            pb = pair[:k_obs]
            # no pair: the same rows, each alone, and the tip's rows doubled, swept in order twice:
            # the solution is the first one unless the second sweep moves the tip's velocity (the
            # qp law holds the tip's dampers as constraints, the sweep only moves its objective's
            # target: not solved again)
            same = not pair.any() and (not has_tip or law == "qp" or not self._sweep_moves(tip_det))
            if not same:
                det_x = Detections.concat(
                    [det, Detections(det.s[pb], det.distance[pb], um[:k_obs][pb], det.velocity[pb], det.band[pb])]
                )
                tip_x = None
                if has_tip:
                    tip_x = Detections.concat(
                        [tip_det, Detections(tip_det.s, tip_det.distance, um[k_obs:], tip_det.velocity, tip_det.band)]
                    )
                scale = np.concatenate([np.where(pb, np.sqrt(0.5), 1.0), np.full(int(pb.sum()), np.sqrt(0.5))])
                qd, nsat = self._solve(
                    law, lam, J_e, v_e0, det_x, np.concatenate([A_det, A_det[pb]]), tip_x, att, A_att, qd_lo, qd_hi,
                    row_scale=scale,
                )  # fmt: skip
        qd = self._limit_motion(q, qd)
        if law == "qp" and self._qp_failed:
            self.qp_failures += 1
        self.last["J_e"] = J_e
        return qd, nsat

    def _limit_motion(self, q, qd):
        """``controller.max_point_speed``: the step ``q + qdot dt`` may move no backbone point (the
        section ends and midpoints, :data:`MOTION_POINTS` per section) farther than
        ``max_point_speed dt`` from where it is; a step that would is shortened, every joint
        velocity scaled by the same factor (the direction kept), the factor found within
        :data:`MOTION_ITERATIONS` evaluations of the measured (not linearised) motion, each
        rescaling aiming at :data:`MOTION_AIM` of the bound (the motion grows less than linearly
        with the factor, so a rescaling aimed at the bound itself would approach it from above and
        end on a rounding's edge; only the first test, of the step as the law gave it, can sit on
        one).  A damped inverse near a singular level can ask tens of rad/s for one step; to first
        order it moves nothing, but the step it takes moves the tip by centimetres."""
        vp = self.c["max_point_speed"]
        if vp is None:
            return qd
        arm, dt = self.arm, self.c["dt"]
        n = arm.n_sections
        s = np.arange(1, MOTION_POINTS * n + 1) / MOTION_POINTS
        p0 = arm.positions_unchecked(q, s)
        lim = float(vp) * dt
        f = 1.0
        for _ in range(MOTION_ITERATIONS):
            q1 = np.clip(q + (f * qd) * dt, self.lower, self.upper)
            moved = float(np.sqrt(np.max(np.sum((arm.positions_unchecked(q1, s) - p0) ** 2, axis=1))))
            if moved <= lim:
                break
            f *= MOTION_AIM * lim / moved
        else:  # (not reached on the bench's scenes) no factor found: the step is not taken
            f = 0.0
        return qd * f if f != 1.0 else qd

    def _sweep_moves(self, tip_det) -> bool:
        """Whether a second sweep of the tip's dampers moves the swept tip velocity of the last
        solve by more than :data:`SWEEP_MOVED` (relative)."""
        v1 = self.last["v_e"]
        v2 = self._tip_sweep(v1, tip_det)
        return float(np.max(np.abs(v2 - v1))) > SWEEP_MOVED * max(1.0, float(np.max(np.abs(v1))))

    def _tip_sweep(self, v_e, tip_det):
        """Obstacles at the tip act on the tip task itself, through a velocity damper on each
        distance, in order: the tip may approach at most at xi (d - d_s)/(d_i - d_s) (less the
        obstacle's own approach speed), so it comes to rest at d_s instead of stopping short."""
        v_e = v_e.copy()
        for d, uu, vv in zip(tip_det.distance, tip_det.direction, tip_det.velocity, strict=True):
            rate = float(np.dot(uu, v_e))
            least = self._damper_rate(d, vv, uu, self.d_s_tip)
            if d < self.d_i and rate < least:
                v_e = v_e + (least - rate) * uu
        return v_e

    def _solve(self, law, lam, J_e, v_e, det, A_det, tip_det, att, A_att, qd_lo, qd_hi, row_scale=1.0):
        """Detections -> tasks -> ``(qdot, n_saturated)`` for one step (every law)."""
        c = self.c
        if tip_det is not None:
            v_e = self._tip_sweep(v_e, tip_det)
        A = np.concatenate([A_det, A_att]) if len(A_att) else A_det
        self.last["v_e"] = v_e
        if law == "qp":
            qd, nsat = self._qp_step(J_e, v_e, A, det, tip_det, att, qd_lo, qd_hi)
            tol = 1e-9 * np.maximum(1.0, np.abs(qd))
            self.last["saturated"] = (qd <= qd_lo + tol) | (qd >= qd_hi - tol)
            return qd, nsat
        k_obs = len(det)
        u = np.zeros((len(A), 3))
        pk = np.zeros_like(u)
        weight = np.zeros(len(A))
        if k_obs:
            u[:k_obs] = det.direction
            weight[:k_obs] = row_scale * alpha_n(det.distance, c["critical_distance"], self.r0)
            speed = alpha_o(det.distance, c["critical_distance"], c["repel_gain"]) * c["repel_speed"]
            if c["obstacle_velocity"]:
                speed = speed + np.maximum(0.0, np.einsum("ij,ij->i", det.velocity, det.direction)) * (
                    weight[:k_obs] > 0
                )
            pk[:k_obs] = speed[:, None] * det.direction
        for j, (_, away, speed) in enumerate(att):
            u[k_obs + j] = -away
            pk[k_obs + j] = -away * speed
            weight[k_obs + j] = 1.0
        critical = np.zeros(len(A), dtype=bool)
        if law == "distance" and c["critical_rows"] != "tip-first":
            critical[:k_obs] = det.distance < c["critical_distance"]

        project = c["critical_rows"] == "project"

        def solve(v, winv, shift):
            return solve_promoting(law, J_e, v, A, u, pk - shift, weight, critical, winv, lam, project)

        fixed = np.zeros(len(self.winv), dtype=bool)
        out = saturate_limits(solve, J_e, v_e, A, self.winv, qd_lo, qd_hi, fixed)
        self.last["saturated"] = fixed
        return out

    def _qp_step(self, J_e, v_e, A, det, tip_det, att, qd_lo, qd_hi):
        """The qp law (:mod:`._qp`): ``(qdot, n_at_bounds)``; a failed QP stops the arm."""
        c = self.c
        rows, least = [], []
        k_obs = len(det)
        for k in range(k_obs):
            if det.distance[k] < self.d_i:
                rows.append(det.direction[k] @ A[k])
                least.append(self._damper_rate(det.distance[k], det.velocity[k], det.direction[k], self.d_s_body))
        if tip_det is not None:
            for d, uu, vv in zip(tip_det.distance, tip_det.direction, tip_det.velocity, strict=True):
                if d < self.d_i:
                    rows.append(uu @ J_e)
                    least.append(self._damper_rate(d, vv, uu, self.d_s_tip))
        dof = len(qd_lo)
        att_rows = np.array([-away @ A[k_obs + j] for j, (_, away, _) in enumerate(att)]).reshape(-1, dof)
        att_speed = np.array([speed for (_, _, speed) in att])
        H, f, G, g_lo, lb, ub = build_qp(
            J_e, v_e, 1.0 / self.winv, c["qp_tip_weight"], np.array(rows).reshape(-1, dof), np.array(least),
            qd_lo, qd_hi, att_rows, att_speed, c["qp_attractor_weight"],
        )  # fmt: skip
        qd, status = solve_qp(H, f, G, g_lo, lb, ub)
        self._qp_failed = status != QP_OK
        tol = 1e-9 * np.maximum(1.0, np.abs(qd))
        nsat = int(np.sum((qd <= lb + tol) | (qd >= ub - tol)))
        return np.clip(qd, lb, ub), nsat

    # ------------------------------------------------------------------- run
    def _detour(self, q, t, target, restart: int):
        """The first point of restart ``restart``'s detour (:mod:`._detour`); its further points wait in
        ``self._legs``, taken as each is reached (:meth:`_next_leg`)."""
        arm = self.arm
        p_e = arm.position(q, float(arm.n_sections))
        legs = None
        if self.c["detour"] == "visible" and self.obstacles:
            legs = self._visible_detour(q, p_e, t, target)
        if legs is None:
            away = None
            if self.obstacles:
                det = IdealSensing(max(self.r0, 0.15), max_neighbours=0).sense(arm, q, t, self.obstacles)
                if len(det):
                    k = int(np.argmax(det.s - 1e-3 * det.distance))  # the detection nearest the tip
                    away = det.direction[k]
            legs = [sideways(p_e, target, away, restart, self.c["detour_distance"])]
        else:
            first = legs[0] - p_e
            self._used.append(first / max(np.linalg.norm(first), 1e-12))
        self._legs = [np.asarray(p, dtype=float) for p in legs[1:]]
        return np.asarray(legs[0], dtype=float)

    def _detour_points(self, first) -> list[list[float]]:
        """The current detour's points (the first and those waiting), for the restart's event."""
        return [np.asarray(p, dtype=float).tolist() for p in (first, *self._legs)]

    def _next_leg(self):
        """The detour's next point once one is reached, or None (the target again)."""
        return self._legs.pop(0) if self._legs else None

    def _point_clearance(self, t: float):
        obstacles, r = self.obstacles, self.arm.body_radius

        def clear(x):
            out = np.full(len(x), np.inf)
            for o in obstacles:
                out = np.minimum(out, o.distance(x, t)[0])
            return out - r

        return clear

    def _visible_detour(self, q, p_e, t, target):
        c, arm = self.c, self.arm
        clear = self._point_clearance(t)
        c_tip = float(clear(p_e[None])[0])
        r_s, r_c = float(c["collision_distance"]), float(c["critical_distance"])
        margin = max(r_s, min(self.d_s_tip, 0.9 * c_tip))
        sight = max(r_s, min(r_c, 0.9 * float(clear(np.asarray(target, dtype=float)[None])[0])))
        if segment_clearance(p_e, np.asarray(target, dtype=float)[None], clear)[0] >= margin:
            return None  # the tip sees its target: the stall is the body's, the sideways detour's case
        # not near the arm's own body (but its distal section, which the tip takes along), and
        # within reach
        body = arm.position(q, np.linspace(0.0, arm.n_sections - 1.0, 16 * (arm.n_sections - 1) + 1))
        longest = float(np.sum(arm.rest_length + arm.extension[:, 1]))
        # the base's point: fixed, or (a floating base) anywhere on its z joint's range; its
        # rotations turn the arm about it, so the reach is within ``longest`` of that segment
        ends = []
        for z in arm.base_limits.get("z", (None,)):
            qz = q.copy()
            if z is not None:
                qz[3 * arm.n_sections + arm.base_joints.index("z")] = z
            ends.append(arm.position(qz, 0.0))
        b0, e = ends[0], ends[-1] - ends[0]

        def reach(x):
            f = np.clip((x - b0) @ e / max(float(e @ e), 1e-300), 0.0, 1.0)
            return np.linalg.norm(x - (b0 + f[:, None] * e), axis=1) <= 0.95 * longest

        def allowed(x):
            return (cKDTree(body).query(x)[0] >= r_c) & reach(x)

        legs = visible_legs(p_e, target, clear, c["detour_distance"], margin, sight, self._used, allowed,
                            point_margin=max(margin, r_c))  # fmt: skip
        if legs is not None:  # the last leg ends on the target's open side (_detour.approach)
            a = approach(legs[-1], target, clear, float(c["tolerance"]), sight, allowed=reach)
            if a is not None:
                legs = [*legs, a]
        return legs

    def run(self, progress=None, timing: bool = False, record=None) -> PlanResult:
        """Plan; ``progress(step, target, n_targets)`` is called after every step (numpy) or every
        chunk of steps (numba) when given.  ``record(t, q, readings, target, qdot)``, when given,
        is called at every reactive step (band sensing only): the run then takes the Python loop
        (simulated readings -> :class:`Controller` on this backend -> integration), the same
        trajectory to rounding."""
        self._record = record
        if record is not None:
            if not isinstance(self.sensing, BandSensing):
                raise ValueError("Expected band sensing (sensing.mode: bands) to record readings, got ideal")
            from ._controller import Controller

            self._log_ctl = self.controller if not self.compiled_step else Controller.from_scenario(self.sc, "numba")
        if self.compiled_step and record is None:
            return self._run_fast(progress, timing)
        arm, c, sc = self.arm, self.c, self.sc
        step_times: list[float] = []
        t0 = time.perf_counter()
        dt, tol = c["dt"], c["tolerance"]
        q = arm.start.copy()
        t = 0.0
        rows_q, rows_t, rows_target, rows_clear, rows_active, rows_sat = [q], [t], [0], [], [0], [0]
        rows_tip = [self._tip(q)]
        rows_clear.append(self._clearance(q, t))
        events: list[dict[str, Any]] = []
        reached = 0
        restarts_total = 0
        closest = 0.0
        message = ""
        targets = np.asarray(sc.targets, dtype=float)
        failed = False

        def take_segment(k, target, q, t, best, back=None):
            """A global segment from the last row; its rows appended; ``(segment, best)``."""
            seg = self._global_segment(k, target, q, t, len(rows_q) - 1, back)
            events.extend(seg.events)
            for i in range(len(seg)):
                rows_q.append(seg.q[i])
                rows_t.append(seg.t[i])
                rows_target.append(k)
                rows_tip.append(seg.tip[i])
                rows_clear.append(seg.clear[i])
                rows_active.append(seg.active[i])
                rows_sat.append(0)
                d_i = float(np.linalg.norm(seg.tip[i] - target))
                if d_i < best[0]:
                    best = (d_i, len(rows_q) - 1)
            return seg, best

        for k, target in enumerate(targets):
            first_row = len(rows_q) - 1
            steps_k = 0
            restarts_k = 0
            self._globals_k = 0
            self._used, self._legs = [], []
            detour = None
            hist: deque[float] = deque(maxlen=c["stall_window"])
            best = (np.inf, len(rows_q) - 1)
            refused = False
            plan_message = ""  # why this target's last global plan failed (a guard's, say)
            while True:
                if refused:  # the last step was refused by the guard: a stall, from the same row
                    refused, stalled = False, True
                    dist = float(np.linalg.norm(rows_tip[-1] - target))
                    goal = target if detour is None else detour
                else:
                    p_e = rows_tip[-1]
                    dist = float(np.linalg.norm(p_e - target))
                    if dist < best[0]:
                        best = (dist, len(rows_q) - 1)
                    if dist <= tol:
                        reached += 1
                        events.append({"step": len(rows_q) - 1, "t": t, "kind": "reached", "target": k})
                        break
                    goal = target if detour is None else detour
                    gdist = float(np.linalg.norm(p_e - goal))
                    while detour is not None and gdist <= tol:  # (as the compiled loop: every point reached)
                        detour = self._next_leg()
                        goal = target if detour is None else detour
                        hist.clear()
                        gdist = float(np.linalg.norm(p_e - goal))
                    hist.append(gdist)
                    stalled = len(hist) == hist.maxlen and hist[0] - gdist < c["stall_progress"]
                if stalled and detour is not None:  # the detour itself is blocked: resume the target
                    detour, goal = None, target
                    hist.clear()
                    stalled = False
                if stalled:
                    if c["recovery"] and restarts_k < c["max_restarts"] and not self._global_first():
                        restarts_k += 1
                        restarts_total += 1
                        detour = self._detour(q, t, target, restarts_k)
                        goal = detour
                        hist.clear()
                        events.append(
                            {
                                "step": len(rows_q) - 1,
                                "t": t,
                                "kind": "restart",
                                "target": k,
                                "distance": dist,
                                "detour": self._detour_points(detour),
                            }
                        )
                    else:
                        failed = True
                        message = _failure_message(k, "stalled", best[0], best[1])
                if not failed and steps_k >= c["max_steps_per_target"]:
                    failed = True
                    message = _failure_message(k, f"not reached in {steps_k} steps", best[0], best[1])
                if self._global_due(failed):
                    back = self._rewind(rows_q, rows_clear, first_row, len(rows_q) - 1)
                    seg, best = take_segment(k, target, q, t, best, back)
                    if len(seg):
                        q, t = seg.q[-1], seg.t[-1]
                    if seg.ok:
                        failed, message, detour, steps_k = False, "", None, 0
                        hist.clear()
                        continue
                    failed = True
                    message = f"{seg.message}, closest {best[0]:.4f} m"
                elif failed and plan_message:  # the plans were spent on guarded steps: say why they failed
                    message = f"{plan_message}, closest {best[0]:.4f} m"
                if failed:
                    # end at the pose closest to the target
                    keep = best[1] + 1
                    for rows in (rows_q, rows_t, rows_target, rows_clear, rows_active, rows_sat, rows_tip):
                        del rows[keep:]
                    q, t = rows_q[-1], rows_t[-1]
                    closest = best[0]
                    events.append({"step": keep - 1, "t": t, "kind": "failed", "target": k, "distance": best[0]})
                    break
                ts0 = time.perf_counter() if timing else 0.0
                q_new, n_active, nsat = self._advance(q, t, goal)
                c_new = self._clearance(q_new, t + dt)
                if self._guarded(q, t, c_new):
                    # the step would come within r_s: plan from the pose before it
                    events.append({"step": len(rows_q) - 1, "t": t, "kind": "guard", "target": k, "clearance": c_new})
                    moved = ok = False
                    if self._globals_k < MAX_GLOBAL_PER_TARGET:
                        back = self._rewind(rows_q, rows_clear, first_row, len(rows_q) - 1)
                        seg, best = take_segment(k, target, q, t, best, back)
                        moved, ok = len(seg) > 0, seg.ok
                        plan_message = "" if ok else seg.message
                        if moved:
                            q, t = seg.q[-1], seg.t[-1]
                        if ok:
                            detour, steps_k = None, 0
                            hist.clear()
                    # no plan and no motion: the step is refused, and the attempt counts as stalled
                    refused = not (ok or moved)
                    continue
                q = q_new
                t = t + dt
                steps_k += 1
                rows_q.append(q)
                rows_t.append(t)
                rows_target.append(k)
                rows_tip.append(self._tip(q))
                rows_clear.append(c_new)
                if timing:
                    step_times.append(time.perf_counter() - ts0)
                rows_active.append(n_active)
                rows_sat.append(nsat)
                if progress is not None:
                    progress(len(rows_q) - 1, k, len(targets))
            if failed:
                break
        return self._result(
            np.array(rows_q), np.array(rows_t), np.array(rows_tip), np.array(rows_target, dtype=int),
            np.array(rows_clear), np.array(rows_active, dtype=int), np.array(rows_sat, dtype=int),
            events, reached, restarts_total, failed, closest, message, t0, np.array(step_times),
        )  # fmt: skip

    def _result(
        self, Q, T, tips, target, clear_arr, active, sat, events, reached, restarts, failed, closest, message, t0,
        step_times=None,
    ):  # fmt: skip
        c, sc = self.c, self.sc
        targets = np.asarray(sc.targets, dtype=float)
        collided = bool(np.any(clear_arr < c["collision_distance"]))
        if not failed:
            closest = float(np.linalg.norm(tips[-1] - targets[-1]))
            message = f"all {len(targets)} targets reached" if len(targets) != 1 else "the target reached"
        if collided:
            i = int(np.argmin(clear_arr))
            message += f"; collision: clearance {clear_arr[i]:.4f} m at step {i}"
        tracked = np.zeros(len(T), dtype=bool)
        rows = np.array([i for i in self._tracked if i < len(T)], dtype=int)
        tracked[rows] = True
        return PlanResult(
            scenario=sc.name,
            joint_names=self.arm.joint_names,
            t=T,
            q=Q,
            tip=tips,
            target=target,
            clearance=clear_arr,
            active=active,
            saturated=sat,
            events=events,
            targets=targets,
            reached=reached,
            restarts=restarts,
            collided=collided,
            closest_distance=closest,
            wall_time=time.perf_counter() - t0,
            message=message,
            step_times=np.zeros(0) if step_times is None else step_times,
            settings={
                "law": c["law"],
                "sensing": sc.sensing["mode"],
                "avoidance": bool(c["avoidance"]),
                "backend": self.backend,
                **({"qp_failures": self._qp_failures()} if c["law"] == "qp" else {}),
                "planning": self.mode,
            },
            global_plans=self.global_plans,
            planning_time=self.planning_time,
            tracked=tracked,
        )

    def _qp_failures(self) -> int:
        """Failed QPs of the run (counted by the compiled step, or by :meth:`step`)."""
        n = int(self.qp_failures)
        if self.compiled_step:
            n += int(self.fast.ST.counters[0])
        return n

    @staticmethod
    def _cut_at_best(K, R, best, events, k):
        """A given-up target in the compiled loop: the run ends at the row closest to it
        (``best = [distance, row]``); returns ``(q, t, closest)`` there."""
        keep = int(best[1])
        R[0] = keep
        q, t = K[0][keep].copy(), float(K[1][keep])
        closest = float(best[0])
        events.append({"step": keep, "t": t, "kind": "failed", "target": k, "distance": closest})
        return q, t, closest

    def _run_fast(self, progress=None, timing: bool = False) -> PlanResult:
        """:meth:`run` with the per-target loop compiled (:func:`contarm._fast.control.run_inner`);
        the same logic, Python only at events (targets reached, stalls, restarts)."""
        arm, c, sc = self.arm, self.c, self.sc
        fb = self.fast
        t0 = time.perf_counter()
        dof = arm.dof
        cap = 1024
        K = (
            np.empty((cap, dof)),
            np.empty(cap),
            np.empty((cap, 3)),
            np.empty(cap),
            np.empty(cap, dtype=np.int64),
            np.empty(cap, dtype=np.int64),
        )
        target_rows = np.zeros(cap, dtype=np.int64)
        q = arm.start.copy()
        t = 0.0
        K[0][0], K[1][0], K[2][0], K[3][0], K[4][0], K[5][0] = q, t, fb.tip(q), fb.clearance(q, t), 0, 0
        R = np.zeros(1, dtype=np.int64)
        events: list[dict[str, Any]] = []
        reached = restarts_total = 0
        closest, message, failed = 0.0, "", False
        targets = np.asarray(sc.targets, dtype=float)
        # back in Python every few thousand steps at least, so that Ctrl-C is seen within ~0.1 s
        chunk = 1 if timing else (250 if progress is not None else 4096)
        step_times: list[float] = []
        for k, target in enumerate(targets):
            first_row = int(R[0])
            steps_k = restarts_k = 0
            self._globals_k = 0
            self._used, self._legs = [], []
            detour = None
            hist = np.zeros(c["stall_window"])
            hs = np.zeros(2, dtype=np.int64)
            best = np.array([np.inf, float(R[0])])
            resume = False
            plan_message = ""  # why this target's last global plan failed (a guard's, say)
            d0 = float(np.linalg.norm(K[2][R[0]] - target))
            if self._global_due(False) and d0 > c["tolerance"]:
                best[0] = d0
                seg, K, target_rows, q, t = self._fast_global(k, target, q, t, K, target_rows, R, best, events)
                if not seg.ok:  # mode global: no plan, so no target
                    failed, message = True, f"{seg.message}, closest {best[0]:.4f} m"
                    q, t, closest = self._cut_at_best(K, R, best, events, k)
                    break
            while True:
                row0 = int(R[0])
                ts0 = time.perf_counter()
                code, q, t, detour, steps_k = fb.run_inner(
                    q, t, target, detour, hist, hs, steps_k, best, resume, K, R, row0 + 1 + chunk,
                    self._guard_level(),
                )  # fmt: skip
                if timing and R[0] > row0:
                    step_times.append(time.perf_counter() - ts0)
                target_rows[row0 + 1 : R[0] + 1] = k
                resume = False
                if progress is not None and R[0] > row0:
                    progress(int(R[0]), k, len(targets))
                if code == 6:  # the detour's point reached: its next point, or the target
                    detour = self._next_leg()
                    continue
                if code == 4:
                    if R[0] + 1 >= len(K[0]):  # grow the rows
                        K = tuple(np.concatenate([a, np.empty_like(a)]) for a in K)
                        target_rows = np.concatenate([target_rows, np.zeros_like(target_rows)])
                    resume = True  # the row's head (stall buffer, reached) ran already: not twice
                    continue
                row = int(R[0])
                if code == 5:  # the step would come within r_s: plan from the pose before it
                    events.append(
                        {"step": row, "t": t, "kind": "guard", "target": k, "clearance": float(K[3][row + 1])}
                    )
                    seg = None
                    if self._globals_k < MAX_GLOBAL_PER_TARGET:
                        back = self._rewind(K[0], K[3], first_row, row)
                        seg, K, target_rows, q, t = self._fast_global(
                            k, target, q, t, K, target_rows, R, best, events, back
                        )
                    if seg is not None:
                        plan_message = "" if seg.ok else seg.message
                    if seg is not None and (seg.ok or len(seg)):
                        if seg.ok:
                            steps_k, detour = 0, None
                            hs[:] = 0
                        resume = False
                        continue
                    # no plan and no motion: the step is refused, and the attempt counts as stalled
                    if detour is not None:  # a blocked detour: resume the target
                        detour = None
                        hs[:] = 0
                        resume = True
                        continue
                    code = 2
                if code == 1:
                    reached += 1
                    events.append({"step": row, "t": t, "kind": "reached", "target": k})
                    break
                dist = float(np.linalg.norm(K[2][row] - target))
                if code == 2 and c["recovery"] and restarts_k < c["max_restarts"] and not self._global_first():
                    restarts_k += 1
                    restarts_total += 1
                    detour = self._detour(q, t, target, restarts_k)
                    hs[:] = 0
                    events.append({"step": row, "t": t, "kind": "restart", "target": k, "distance": dist,
                                   "detour": self._detour_points(detour)})  # fmt: skip
                    resume = True
                    continue
                global_message = ""
                if self._global_due(True):
                    back = self._rewind(K[0], K[3], first_row, row)
                    seg, K, target_rows, q, t = self._fast_global(
                        k, target, q, t, K, target_rows, R, best, events, back
                    )
                    if seg.ok:
                        steps_k, detour, resume = 0, None, False
                        hs[:] = 0
                        continue
                    global_message = f"{seg.message}, closest {best[0]:.4f} m"
                elif plan_message:  # the plans were spent on guarded steps: say why they failed
                    global_message = f"{plan_message}, closest {best[0]:.4f} m"
                failed = True
                if code == 2:
                    message = _failure_message(k, "stalled", best[0], int(best[1]))
                else:
                    message = _failure_message(k, f"not reached in {steps_k} steps", best[0], int(best[1]))
                message = global_message or message
                q, t, closest = self._cut_at_best(K, R, best, events, k)
                break
            if failed:
                break
        n = int(R[0]) + 1
        return self._result(
            K[0][:n].copy(), K[1][:n].copy(), K[2][:n].copy(), target_rows[:n].copy(), K[3][:n].copy(),
            K[4][:n].astype(int), K[5][:n].astype(int), events, reached, restarts_total, failed, closest, message, t0,
            np.array(step_times),
        )  # fmt: skip

    def _fast_global(self, k, target, q, t, K, target_rows, R, best, events, back=None):
        """:meth:`_global_segment` writing its rows into the compiled loop's arrays (grown as needed)."""
        row0 = int(R[0])
        seg = self._global_segment(k, target, q, t, row0, back)
        events.extend(seg.events)
        n = len(seg)
        while row0 + n + 2 >= len(K[0]):
            K = tuple(np.concatenate([a, np.empty_like(a)]) for a in K)
            target_rows = np.concatenate([target_rows, np.zeros_like(target_rows)])
        if n:
            sl = slice(row0 + 1, row0 + 1 + n)
            K[0][sl], K[1][sl], K[2][sl], K[3][sl] = seg.q, seg.t, seg.tip, seg.clear
            K[4][sl], K[5][sl] = seg.active, 0
            target_rows[sl] = k
            d = np.linalg.norm(np.asarray(seg.tip) - target, axis=1)
            j = int(np.argmin(d))
            if d[j] < best[0]:
                best[0], best[1] = d[j], row0 + 1 + j
            R[0] = row0 + n
            q, t = K[0][R[0]].copy(), float(K[1][R[0]])
        return seg, K, target_rows, q, t


def plan(
    scenario, progress=None, backend: str = "auto", timing: bool = False, log_ompl: bool = False, record=None
) -> PlanResult:
    """Plan a scenario (SPEC section 3).  Never prints.

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        Called as ``progress(step, target_index, n_targets)`` after every control step.
    backend : {"auto", "numba", "numpy"}
        The compiled path (numba, the default when it imports) or its readable numpy twin; the
        two give the same trajectories (to rounding).
    timing : bool
        Time every control step (``PlanResult.step_times``; the compiled loop then returns to
        Python after each step, so each time includes one call from Python).
    log_ompl : bool
        Let OMPL's own log lines through (global planning; silenced by default).
    record : callable, optional
        ``record(t, q, readings, target, qdot)`` at every reactive step (band sensing): what
        ``contarm run --log`` writes (:meth:`Planner.run`).
    """
    return Planner(scenario, backend, log_ompl).run(progress, timing, record)
