"""Goal poses for a global plan: joint vectors whose tip reaches a target with whole-body clearance.

:func:`goal_poses` solves a small inverse-kinematics problem, ``scipy.optimize.least_squares`` on

    r(q) = [ (tip(q) - target) / tolerance ,  max(0, m' - clearance(q)) / m' ]

(``m' = margin + GOAL_SLACK``: goal poses keep a little more than the margin, so that they are
valid states of the planner with room to spare) inside the joint box, from several seeds: the
current pose first, then the arm's start pose, then uniform draws in the box from
``numpy.random.default_rng(seed)``.  The tip rows' Jacobian is the arm's analytic one; the clearance row is differenced only where
it acts (clearance below ``m'``).  A solution is kept when its tip is within
``GOAL_TIP_FRACTION * tolerance`` of the target and its clearance is at least the margin.
Deterministic for a given seed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

GOAL_SLACK = 0.004  # m of clearance sought beyond the margin
GOAL_TIP_FRACTION = 0.5  # a goal pose's tip lies within this fraction of the tolerance
PENALTY = 4.0  # weight of the clearance row against the tip rows (in tolerances)
DIFF_STEP = 1e-4  # m / rad: forward-difference step of the clearance row
MAX_NFEV = 60  # residual evaluations per seed
GOAL_DISTINCT = 0.05  # rad / m (max-norm in q): goal poses closer than this count as one


def goal_poses(
    lower: np.ndarray,
    upper: np.ndarray,
    tip: Callable[[np.ndarray], np.ndarray],
    tip_jacobian: Callable[[np.ndarray], np.ndarray],
    clearance: Callable[[np.ndarray], float],
    target: np.ndarray,
    seeds: list[np.ndarray],
    margin: float,
    tolerance: float,
    rng: np.random.Generator,
    want: int = 3,
    max_seeds: int = 12,
) -> tuple[list[np.ndarray], int]:
    """Up to ``want`` distinct goal poses for ``target``; returns ``(poses, seeds_tried)``.

    Parameters
    ----------
    lower, upper : (dof,)
        The joint box.
    tip : callable ``q -> (3,)``;  tip_jacobian : callable ``q -> (3, dof)``
    clearance : callable ``q -> float`` (m, at the planning time).
    seeds : list of (dof,)
        Tried first, in order; then uniform draws from ``rng`` up to ``max_seeds`` in all.
    """
    from scipy.optimize import least_squares

    target = np.asarray(target, dtype=float)
    m_goal = margin + GOAL_SLACK
    span = np.where(upper > lower, upper - lower, 0.0)
    free = span > 0

    def full(x):
        q = lower.copy()
        q[free] = x
        return q

    memo: dict[bytes, float] = {}

    def clear(q):
        k = q.tobytes()
        if k not in memo:
            memo[k] = float(clearance(q))
        return memo[k]

    def residual(x):
        q = full(x)
        e = (tip(q) - target) / tolerance
        return np.concatenate([e, [max(0.0, m_goal - clear(q)) / m_goal * PENALTY]])

    def jac(x):
        # the tip rows analytic; the penalty row by forward differences, only where it acts
        q = full(x)
        J = np.zeros((4, len(x)))
        J[:3] = tip_jacobian(q)[:, free] / tolerance
        c0 = clear(q)
        if c0 < m_goal:
            for j in range(len(x)):
                h = DIFF_STEP * (1.0 if x[j] + DIFF_STEP <= hi[j] else -1.0)
                qj = q.copy()
                qj[np.flatnonzero(free)[j]] += h
                J[3, j] = -(clear(qj) - c0) / h / m_goal * PENALTY
        return J

    lo, hi = lower[free], upper[free]
    found: list[np.ndarray] = []
    tried = 0
    seeds = list(seeds)
    while tried < max_seeds and len(found) < want:
        q0 = seeds[tried] if tried < len(seeds) else lower + rng.uniform(size=len(lower)) * span
        tried += 1
        x0 = np.clip(np.asarray(q0, dtype=float), lower, upper)[free]
        # least_squares wants x0 strictly inside the bounds
        x0 = np.clip(x0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
        sol = least_squares(residual, x0, jac=jac, bounds=(lo, hi), method="trf", max_nfev=MAX_NFEV)
        q = full(sol.x)
        if np.linalg.norm(tip(q) - target) > GOAL_TIP_FRACTION * tolerance or clear(q) < margin:
            continue
        if any(np.max(np.abs(q - g)) < GOAL_DISTINCT for g in found):
            continue
        found.append(q)
    return found, tried
