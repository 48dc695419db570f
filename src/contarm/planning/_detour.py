"""Where a stalled tip goes before it tracks its target again: the recovery's detour points.

``sideways`` (the rule of sessions 1-16): one point ``detour_distance * (1 + (r - 1) / 2)`` from the
tip, perpendicular to the target direction, away from the obstacle sensed nearest the tip, turned by
``r * 90`` degrees about the target direction at restart ``r``.

``visible`` (the default): the tip's surroundings are known at a stall (the obstacles' exact
distances), so the detour is chosen on them.  Candidate points lie around the tip on
``DIRECTIONS`` directions at ``LENGTHS * detour_distance``.  A candidate is *free* when the straight
segment from the tip to it keeps ``margin`` from every obstacle, and *sees the target* when the
straight segment from it to the target keeps ``sight_margin``.  The detour is the shortest path of
one free leg to a point that sees the target, or, when there is none, of two straight legs
(a free leg, then a free leg between candidates, to a point that sees the target: out of a cup
under its rim first, then up beside it).  Restart ``r`` takes the shortest whose first leg leaves
the tip at least ``SPREAD`` away from the first legs of the target's earlier restarts; when no
candidate sees the target the ``sideways`` point is used.  The planner ends a visible detour at
:func:`approach`, a point on the target's open side (``APPROACH`` tolerances from it) whose
segments from the detour's last point and to the target keep ``sight_margin``.  The maths only: no I/O.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..world._obstacles import fibonacci_sphere

DIRECTIONS = 128  # candidate directions around the tip (a Fibonacci sphere)
LENGTHS = (0.5, 1.0, 1.5, 2.0)  # candidate distances, in detour_distance
SAMPLE = 0.01  # m between the checked points of a segment: a segment kept margin m at them keeps m - 5 mm
PAIRS = 32768  # two-leg detours checked at most (the cheapest first)
BLOCK = 1024  # two-leg detours checked at once
SPREAD = np.radians(45.0)  # a restart's first leg at least this far from the earlier ones
APPROACH = (2.0, 1.0)  # the approach point's distance from the target, in tolerances (the first that works)


_DIRS = fibonacci_sphere(DIRECTIONS)


def segment_clearance(a: np.ndarray, b: np.ndarray, clear: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """The least of ``clear`` over points ``SAMPLE`` apart along each segment ``a[i] -> b[i]``
    (both ends included); ``a`` is ``(3,)`` or ``(m, 3)``, ``b`` ``(m, 3)``."""
    a = np.broadcast_to(np.asarray(a, dtype=float), np.shape(b))
    b = np.asarray(b, dtype=float)
    if len(b) == 0:
        return np.zeros(0)
    n = max(int(np.ceil(np.max(np.linalg.norm(b - a, axis=1)) / SAMPLE)), 1)
    s = np.linspace(0.0, 1.0, n + 1)
    pts = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]
    return clear(pts.reshape(-1, 3)).reshape(len(b), n + 1).min(axis=1)


def approach_points(
    target, clear: Callable[[np.ndarray], np.ndarray], distance: float, allowed: Callable | None = None
) -> np.ndarray:
    """The target's open side: of the points ``distance`` from ``target`` (``DIRECTIONS`` of them,
    those ``allowed`` when given), those that keep at least ``distance / 2`` more clearance than
    the target, the clearest first ``(m, 3)``; none for a target with no open side (as on a
    tube's centreline)."""
    target = np.asarray(target, dtype=float)
    pts = target + distance * _DIRS
    c = clear(pts)
    if allowed is not None:
        c = np.where(allowed(pts), c, -np.inf)
    order = np.argsort(-c, kind="stable")
    return pts[order[c[order] >= float(clear(target[None])[0]) + 0.5 * distance]]


def approach(
    last,
    target,
    clear: Callable[[np.ndarray], np.ndarray],
    tolerance: float,
    sight_margin: float,
    allowed: Callable | None = None,
) -> np.ndarray | None:
    """The approach point a visible detour ends at, after its last point ``last``: the clearest of
    :func:`approach_points` at ``APPROACH[0] * tolerance`` (else at the next distance) whose
    segments from ``last`` and to the target both keep ``sight_margin``; None when there is none."""
    target = np.asarray(target, dtype=float)
    for f in APPROACH:
        a = approach_points(target, clear, f * tolerance, allowed)
        if len(a) == 0:
            continue
        ok = segment_clearance(last, a, clear) >= sight_margin
        if ok.any():
            k = np.flatnonzero(ok)
            ok[k] = segment_clearance(target, a[k], clear) >= sight_margin
        if ok.any():
            return a[int(np.argmax(ok))]
    return None


def sideways(tip, target, away, restart: int, distance: float) -> np.ndarray:
    """The ``sideways`` detour point; ``away``: the away-direction of the obstacle sensed nearest the
    tip, or None."""
    g = target - tip
    g = g / max(np.linalg.norm(g), 1e-12)
    side = None if away is None else away - np.dot(away, g) * g
    if side is None or np.linalg.norm(side) < 1e-6:
        side = np.cross(g, [0.0, 0.0, 1.0])
        if np.linalg.norm(side) < 1e-6:
            side = np.cross(g, [1.0, 0.0, 0.0])
    side = side / np.linalg.norm(side)
    ang = 0.5 * np.pi * (restart - 1)
    side = np.cos(ang) * side + np.sin(ang) * np.cross(g, side)
    return tip + distance * (1 + 0.5 * (restart - 1)) * side


def visible_legs(
    tip,
    target,
    clear: Callable[[np.ndarray], np.ndarray],
    distance: float,
    margin: float,
    sight_margin: float,
    used: list[np.ndarray] | tuple = (),
    allowed: Callable[[np.ndarray], np.ndarray] | None = None,
    point_margin: float | None = None,
) -> list[np.ndarray] | None:
    """The ``visible`` detour: its points in order (one or two), or None when no candidate sees the
    target.  ``clear(points (m, 3)) -> (m,)``: the clearance of points; ``used``: the unit first-leg
    directions of the target's earlier restarts; ``allowed(points) -> bool (m,)``: the points a
    detour may use (all, when None: the planner excludes those out of the arm's reach and those
    near its own body); ``point_margin``: the clearance a candidate point keeps
    (default ``margin``)."""
    tip = np.asarray(tip, dtype=float)
    target = np.asarray(target, dtype=float)
    lengths = distance * np.asarray(LENGTHS)
    dirs = np.repeat(_DIRS, len(lengths), axis=0)
    cand = tip + dirs * np.tile(lengths, DIRECTIONS)[:, None]
    ok = clear(cand) >= (margin if point_margin is None else point_margin)
    if allowed is not None:
        ok &= allowed(cand)
    idx = np.flatnonzero(ok)
    cand, dirs = cand[idx], dirs[idx]
    if len(cand) == 0:
        return None
    free = segment_clearance(tip, cand, clear) >= margin
    sees = segment_clearance(cand, np.broadcast_to(target, cand.shape).copy(), clear) >= sight_margin
    spread = np.ones(len(cand), dtype=bool)
    for u in used:
        spread &= dirs @ u < np.cos(SPREAD)
    leg1 = np.linalg.norm(cand - tip, axis=1)
    to_goal = np.linalg.norm(cand - target, axis=1)
    # the spread first; without it when it left nothing (not twice when it excluded nothing)
    for first_ok in (free & spread, free) if not spread.all() else (free,):
        one = np.flatnonzero(first_ok & sees)
        if len(one):
            k = one[np.argmin(leg1[one] + to_goal[one])]
            return [cand[k]]
        a_idx, b_idx = np.flatnonzero(first_ok), np.flatnonzero(sees & ~free)
        if len(a_idx) == 0 or len(b_idx) == 0:
            continue
        A = np.repeat(a_idx, len(b_idx))
        B = np.tile(b_idx, len(a_idx))
        cost = leg1[A] + np.linalg.norm(cand[A] - cand[B], axis=1) + to_goal[B]
        order = np.argsort(cost)
        # check the pairs' middle legs cheapest first, a block at a time
        for lo in range(0, min(len(order), PAIRS), BLOCK):
            blk = order[lo : lo + BLOCK]
            mid = segment_clearance(cand[A[blk]], cand[B[blk]], clear) >= margin
            if np.any(mid):
                j = blk[np.flatnonzero(mid)[0]]
                return [cand[A[j]], cand[B[j]]]
    return None
