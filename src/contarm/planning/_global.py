"""Global joint-space planning with OMPL (the ``plan`` extra), for targets the reactive law cannot reach.

This is the only module that imports ``ompl``, and only inside functions: without the extra,
:func:`ompl_available` is false and :class:`JointSpacePlanner` raises :class:`OmplMissing`.

The problem
-----------
States are joint vectors inside the box, in the scaled coordinates ``y = c * q`` (``c`` from
:func:`displacement_bound`), so that the planner's Euclidean distances and ranges are in metres of
backbone motion.  A state is valid when its whole-body clearance (SPEC section 7; the planner's own
function, compiled or numpy) is at least ``margin``.  A motion (the straight segment between two
states) is checked by certified steps (:meth:`JointSpacePlanner.check_motion`): if the clearance at
a checked pose is ``c_a`` and the next checked pose is valid (``>= margin``), then every pose in
between keeps clearance ``>= collision_distance`` provided the two are at most
``h = c_a + margin - 2 * collision_distance`` apart in the bound metric ``B`` of
:class:`MotionBound` (no backbone point moves more than ``B(dq)``, so at a pose between the two the
clearance is at least ``(c_a + c_b - h) / 2``).  Far from obstacles the steps are
long, near them short; no resolution is guessed.  The clearance's own accuracy (0.05 mm,
``contarm.world._clearance.ACCURACY``) is subtracted from every value first.

Moving obstacles are planned against as they are at the planning time (frozen); the path is
re-checked while it is tracked and replanned when it has become invalid.

Determinism: OMPL's seed generator is reset (``ompl.util.RNG.setSeed``) before each plan is set
up, planning is single-threaded, and every planner stops at its first exact solution, or after a
budget of state validity checks (``planning.max_checks``), or at the wall-clock ``time_limit``:
the same seed gives the same path whatever the machine's speed, unless the time limit cuts a
search short before its budget is spent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: planner name -> OMPL class name (in ompl.geometric).  ``prm`` is refused when a scenario is
#: loaded: OMPL's PRM checks states in a second thread, which deadlocks with Python callbacks in the
#: ompl 2.x wheels (solve does not release Python's lock).
PLANNERS = {
    "rrtconnect": "RRTConnect",
    "rrtstar": "RRTstar",
    "bitstar": "BITstar",
    "prm": "PRM",
    "aorrtc": "AORRTC",
}
ACCURACY = 5e-5  # contarm.world._clearance.ACCURACY: the clearance's guaranteed accuracy (m)
CACHE_SIZE = 200_000  # clearance values remembered per plan
MIN_STEP = 1e-4  # m of the bound metric: the shortest certified step (only when margin == r_s)


class OmplMissing(ImportError):
    """The ``plan`` extra (OMPL's Python bindings) is not installed."""

    def __init__(self) -> None:
        super().__init__("global planning needs OMPL: pip install 'contarm[plan]' (the ompl wheels, >= 2.0)")


def _ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise OmplMissing() from e
    return ob, og, ou


def ompl_available() -> bool:
    """Whether OMPL's Python bindings import."""
    try:
        _ompl()
    except ImportError:
        return False
    return True


def available_planners() -> tuple[str, ...]:
    """The names of :data:`PLANNERS` this OMPL build has (``aorrtc`` is recent)."""
    _, og, _ = _ompl()
    return tuple(k for k, v in PLANNERS.items() if hasattr(og, v))


def set_ompl_log(verbose: bool) -> None:
    """OMPL's own log lines: info and above with ``verbose``, none otherwise."""
    _, _, ou = _ompl()
    ou.setLogLevel(ou.LOG_INFO if verbose else ou.LOG_NONE)


def displacement_bound(arm) -> np.ndarray:
    """Per-joint bounds ``c (dof,)`` with ``|p(q + dq, s) - p(q, s)| <= sum_j c_j |dq_j|`` for every
    backbone point ``s in [0, N]`` and every ``q, q + dq`` in the box (exact section model).

    Derivation.  A section's point at ``xi`` is ``L * int_0^xi R(u w) e_z du``, ``w = (-b, a, 0)``
    the bending vector (``|w| = phi``), so ``|dp/dL| <= xi`` and ``|dp/dw| <= L xi^2 / 2``
    (the derivative of the rotation exponential has norm <= 1); the section's tip frame turns at
    most ``|dw|``.  Per actuator variable ``|dL/dl| = 1/3`` and ``|dw/dl| = 2 / (3 r)``.  So an
    actuator of section ``i`` moves any point by at most
    ``c = 1/3 + L_i / (3 r_i) + 2 / (3 r_i) * D_i`` per metre, ``L_i = L0_i + l_max`` and ``D_i``
    the longest reach beyond the section's tip (the later sections' maximal lengths plus the
    offsets' translations: a chord is no longer than its arc).  The base rotations ``alpha`` and
    ``beta`` turn the arm about axes through the base point: ``c = D_0`` (the whole reach); ``z``
    translates: ``c = 1``.  The modal model approximates the same sections (its error is in
    docs/kinematics.md); the tests hold both models to this bound on random poses.
    """
    n = arm.n_sections
    Lmax = arm.rest_length + arm.extension[:, 1]
    off = np.array([np.linalg.norm(T[:3, 3]) for T in arm.offsets]) if n > 1 else np.zeros(0)
    beyond = np.zeros(n)  # reach beyond section i's tip
    for i in range(n - 2, -1, -1):
        beyond[i] = beyond[i + 1] + off[i] + Lmax[i + 1]
    r = arm.actuator_radius
    c_sec = 1.0 / 3.0 + Lmax / (3.0 * r) + 2.0 / (3.0 * r) * beyond
    reach = float(np.sum(Lmax) + np.sum(off))
    c_base = [{"alpha": reach, "beta": reach, "z": 1.0}[j] for j in arm.base_joints]
    return np.concatenate([np.repeat(c_sec, 3), c_base])


class MotionBound:
    """A bound on backbone motion: ``|p(q + dq, s) - p(q, s)| <= B(dq)`` for every backbone point
    ``s in [0, N]`` and every straight segment ``q -> q + dq`` in the box (exact section model),

        B(dq) = sum_i ( |dL_i| + |dw_i| (L_i / 2 + D_i) ) + D_0 sqrt(dalpha^2 + dbeta^2) + |dz|,

    ``dL_i = (dl_i1 + dl_i2 + dl_i3) / 3`` and ``dw_i = (da_i, db_i)`` the changes of section ``i``'s
    length and bending vector (SPEC section 2: both linear in the actuator variables),
    ``L_i = L0_i + l_max`` its longest length, ``D_i`` the longest reach beyond its tip (the
    later sections' longest lengths plus the offsets' translations) and ``D_0`` the whole reach.

    Derivation.  A section's point at ``xi`` is ``L * int_0^xi R(u w) e_z du`` (``R(w)`` the
    rotation by ``|w| = phi`` about ``(-b, a, 0) / phi``), so along the segment
    ``|dp/dtau| <= xi |dL/dtau| + L xi^2 / 2 |dw/dtau|`` (the derivative of the rotation
    exponential has norm <= 1), and the section's tip frame turns at most at ``|dw/dtau|``,
    which moves a point ``D_i`` beyond its tip by at most ``D_i |dw/dtau|`` (a chord is no longer
    than its arc).  The base rotations ``Rx(alpha) Ry(beta)`` turn the arm about two orthogonal
    axes through the base point at ``sqrt(dalpha^2 + dbeta^2)``; ``z`` translates.  Summing over
    sections (the triangle inequality) and integrating over the segment (``dL``, ``dw`` are constant
    along it) gives ``B``.  The modal model approximates the same sections (docs/kinematics.md); the
    tests hold both models to ``B`` on random segments.  :func:`displacement_bound` is the per-joint
    form (``B(dq) <= sum_j c_j |dq_j|``).
    """

    def __init__(self, arm) -> None:
        n = arm.n_sections
        self.n = n
        Lmax = arm.rest_length + arm.extension[:, 1]
        off = np.array([np.linalg.norm(T[:3, 3]) for T in arm.offsets]) if n > 1 else np.zeros(0)
        beyond = np.zeros(n)
        for i in range(n - 2, -1, -1):
            beyond[i] = beyond[i + 1] + off[i] + Lmax[i + 1]
        self.lever = Lmax / 2.0 + beyond  # (N,)
        self.r = arm.actuator_radius.copy()
        self.reach = float(np.sum(Lmax) + np.sum(off))
        names = list(arm.base_joints)
        nb = 3 * n
        self.i_alpha = nb + names.index("alpha") if "alpha" in names else None
        self.i_beta = nb + names.index("beta") if "beta" in names else None
        self.i_z = nb + names.index("z") if "z" in names else None

    def __call__(self, dq: np.ndarray) -> np.ndarray:
        """``B(dq)`` for ``dq (..., dof)``; returns shape ``(...)``."""
        dq = np.asarray(dq, dtype=float)
        dl = dq[..., : 3 * self.n].reshape(*dq.shape[:-1], self.n, 3)
        dL = np.abs(dl.sum(axis=-1)) / 3.0
        da = (dl[..., 1] + dl[..., 2] - 2.0 * dl[..., 0]) / (3.0 * self.r)
        db = (dl[..., 2] - dl[..., 1]) / (np.sqrt(3.0) * self.r)
        out = np.sum(dL + np.hypot(da, db) * self.lever, axis=-1)
        rot2 = np.zeros(dq.shape[:-1])
        for i in (self.i_alpha, self.i_beta):
            if i is not None:
                rot2 = rot2 + dq[..., i] ** 2
        out = out + self.reach * np.sqrt(rot2)
        if self.i_z is not None:
            out = out + np.abs(dq[..., self.i_z])
        return out


@dataclass
class GlobalPath:
    """The outcome of one global plan.

    Attributes
    ----------
    q : (m, dof) or None
        The path's vertices (start pose first, a goal pose last), None when no path was found.
    time : float
        Wall time of the plan (s), the motion checks included.
    length : float
        Path length in the bound metric (m: no backbone point travels farther).
    checks : int
        State validity checks (clearance evaluations) made.
    budget_spent : bool
        The search stopped at its budget of checks (not at the time limit) without a path.
    """

    q: np.ndarray | None
    time: float
    length: float
    checks: int
    budget_spent: bool = False


class JointSpacePlanner:
    """OMPL in the joint space of one arm with a given clearance function.

    Parameters
    ----------
    arm : Arm
    clearance : callable ``(q, t) -> float``
        Whole-body clearance (m); the planner's ``Planner._clearance``.
    margin : float
        Clearance every valid state keeps (m).
    collision_distance : float
        r_s: the clearance every pose between two checked states keeps (m).
    planner : str
        A key of :data:`PLANNERS`.
    simplify : bool
        Shorten the path found (``PathSimplifier.simplifyMax``, deterministic).
    """

    def __init__(
        self,
        arm,
        clearance: Callable[[np.ndarray, float], float],
        margin: float,
        collision_distance: float,
        planner: str = "rrtconnect",
        simplify: bool = True,
    ) -> None:
        ob, og, _ = _ompl()
        if planner not in PLANNERS or not hasattr(og, PLANNERS[planner]):
            raise ValueError(f"Expected a planner among {available_planners()}, got {planner!r}")
        self.arm = arm
        self.clearance = clearance
        self.margin = float(margin)
        self.rs = float(collision_distance)
        self.planner = planner
        self.simplify = bool(simplify)
        self.c = displacement_bound(arm)
        self.bound = MotionBound(arm)
        self.lower, self.upper = arm.lower.copy(), arm.upper.copy()
        self.checks = 0
        self.t = 0.0
        self._cache: dict[bytes, float] = {}

    # ------------------------------------------------------------ validity
    def clear(self, q: np.ndarray) -> float:
        """Clearance of ``q`` at the planning time, less the clearance's accuracy (remembered for
        the states of the current plan: OMPL asks about a tree's states again in motion checks)."""
        key = q.tobytes()
        v = self._cache.get(key)
        if v is None:
            self.checks += 1
            v = float(self.clearance(q, self.t)) - ACCURACY
            if len(self._cache) < CACHE_SIZE:
                self._cache[key] = v
        return v

    def _at(self, t: float) -> None:
        self.t = float(t)
        self._cache.clear()

    def check_motion(self, qa: np.ndarray, qb: np.ndarray, ca: float | None = None) -> bool:
        """Whether the straight segment ``qa -> qb`` is valid: ``qb`` (and every pose checked on
        the way) keeps ``margin``, every pose between keeps ``collision_distance`` (certified
        steps, see the module docstring).  ``ca``: the clearance of ``qa`` if known."""
        d = qb - qa
        length = float(self.bound(d))
        ca = self.clear(qa) if ca is None else ca
        u = 0.0
        while True:
            h = max(ca + self.margin - 2.0 * self.rs, MIN_STEP)
            if u + h >= length:
                return self.clear(qb) >= self.margin
            u += h
            ca = self.clear(qa + d * (u / length))
            if ca < self.margin:
                return False

    def path_valid(self, path: np.ndarray, t: float) -> bool:
        """Whether every segment of ``path (m, dof)`` is valid at time ``t`` (moving obstacles there)."""
        self._at(t)
        ca = self.clear(path[0])
        if ca < self.rs:
            return False
        for a, b in zip(path[:-1], path[1:], strict=True):
            if not self.check_motion(a, b, ca):
                return False
            ca = self.clear(b)
        return True

    def length(self, path: np.ndarray) -> float:
        """Length of a path in the bound metric (m)."""
        return float(np.sum(self.bound(np.diff(path, axis=0)))) if len(path) > 1 else 0.0

    # ------------------------------------------------------------ planning
    def plan(
        self, q0: np.ndarray, goals: list[np.ndarray], t: float, time_limit: float, seed: int, max_checks: int = 0
    ) -> GlobalPath:
        """A path from ``q0`` to one of ``goals`` (valid states) against the world at time ``t``,
        within ``time_limit`` seconds and (if > 0) ``max_checks`` state validity checks.

        ``q0`` may be closer than the margin to an obstacle (a stalled arm): the first motion is
        then certified from its actual clearance, which must be at least r_s.
        """
        ob, og, ou = _ompl()
        t0 = time.perf_counter()
        self._at(t)
        checks0 = self.checks
        dof = self.arm.dof
        c = self.c
        lo, hi = c * self.lower, c * self.upper
        space = ob.RealVectorStateSpace(dof)
        bounds = ob.RealVectorBounds(dof)
        for i in range(dof):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]) if hi[i] > lo[i] else float(lo[i]) + 1e-9)
        space.setBounds(bounds)
        ou.RNG.setSeed(int(seed) % 2_000_000_000 + 1)
        ss = og.SimpleSetup(space)
        si = ss.getSpaceInformation()
        c0 = self.clear(q0)
        start_y = c * q0
        if c0 < self.rs:
            return GlobalPath(None, time.perf_counter() - t0, 0.0, self.checks - checks0)

        def to_q(st) -> np.ndarray:
            return np.array([st[i] for i in range(dof)]) / c

        def is_start(q) -> bool:  # (y / c) * c may differ from y by rounding
            return bool(np.max(np.abs(c * q - start_y)) <= 1e-12)

        def valid(st) -> bool:
            q = to_q(st)
            if is_start(q):
                return True
            return self.clear(q) >= self.margin

        owner = self

        class _Motion(ob.MotionValidator):
            def checkMotion(self, s1, s2):  # noqa: N802 - OMPL's name
                qa, qb = to_q(s1), to_q(s2)
                if is_start(qa):
                    return owner.check_motion(qa, qb, c0)
                if is_start(qb):
                    return owner.check_motion(qb, qa, c0)
                return owner.check_motion(qa, qb)

        ss.setStateValidityChecker(valid)
        mv = _Motion(si)
        si.setMotionValidator(mv)
        start = space.allocState()
        for i in range(dof):
            start[i] = float(start_y[i])
        goal = ob.GoalStates(si)
        goal_states = []
        for g in goals:
            st = space.allocState()
            for i in range(dof):
                st[i] = float(c[i] * g[i])
            goal.addState(st)
            goal_states.append(st)
        ss.setStartState(start)
        ss.setGoal(goal)
        planner = getattr(og, PLANNERS[self.planner])(si)
        ss.setPlanner(planner)
        ss.setup()
        ptc = ob.plannerOrTerminationCondition(
            ob.timedPlannerTerminationCondition(float(time_limit)),
            ob.exactSolnPlannerTerminationCondition(ss.getProblemDefinition()),
        )
        if max_checks > 0:  # a budget of checks: where the search stops does not depend on the machine
            budget = ob.PlannerTerminationCondition(lambda: self.checks - checks0 >= max_checks)
            ptc = ob.plannerOrTerminationCondition(ptc, budget)
        ss.solve(ptc)
        path = None
        if ss.haveExactSolutionPath():
            p = ss.getSolutionPath()
            if self.simplify and p.getStateCount() > 2:
                og.PathSimplifier(si).simplifyMax(p)
            path = np.array([to_q(p.getState(k)) for k in range(p.getStateCount())])
            path[0] = q0
        ss.clear()
        del mv, ss, planner, goal, goal_states
        n = self.checks - checks0
        return GlobalPath(
            path, time.perf_counter() - t0, self.length(path) if path is not None else 0.0, n,
            path is None and 0 < max_checks <= n,
        )  # fmt: skip
