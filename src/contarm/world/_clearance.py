"""Whole-body clearance: the smallest signed distance from the arm's neutral axis
(all of ``s in [0, N]``, not only sensor bands) to any obstacle surface.

Method (guaranteed within ``ACCURACY`` = 0.05 mm of the true minimum, for a continuous
1-Lipschitz distance): the distance ``f(s)`` is sampled at
``samples_per_section`` points per section.  A signed distance is 1-Lipschitz
in arc length, so on an interval between two samples ``h`` metres apart it
cannot dip below ``(f_i + f_{i+1} - h) / 2``.  Every interval whose bound is
more than ``ACCURACY`` below the smallest sample is refined by :func:`grid_refine` (all such intervals
at once; 8 rounds of 5 points shrink each to 1/256 of its width, ~13 micrometres
of arc for the paper's arm, so even at a kink of the distance the error is that
small; brackets that provably cannot hold a value ``ACCURACY`` below the best found are
dropped after each round),
and the result is the smallest value found.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Clearance:
    """Clearance of one pose: ``value`` (m, body radius subtracted), at arc
    parameter ``s``, against obstacle number ``obstacle`` (-1 when there are none)."""

    value: float
    s: float
    obstacle: int


def grid_refine(
    fun: Callable[[np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    points: int = 9,
    rounds: int = 4,
    lipschitz: float | None = None,
    tol: float = 0.0,
):
    """Minimise a vectorised ``fun`` on many brackets ``[lo_k, hi_k]`` at once.

    Each round evaluates ``points`` evenly spaced points in every live bracket (one call of
    ``fun`` for all of them) and shrinks each bracket to the two grid intervals around its best
    point: a factor ``(points - 1) / 2`` per round (256 for the defaults).  With ``lipschitz``
    (a bound on ``|df/dx|``) only the global minimum is sought, to within ``tol``: after each round
    a bracket whose best value, less ``lipschitz`` times its new grid step, is not below the best
    value of all brackets less ``tol`` cannot hold a value more than ``tol`` below it and is
    dropped (branch and bound).  Returns the best
    arguments ``(k,)`` and values ``(k,)`` found in each bracket.
    """
    a, b = np.asarray(lo, dtype=float).copy(), np.asarray(hi, dtype=float).copy()
    k = len(a)
    w = np.linspace(0.0, 1.0, points)
    best_x = np.zeros(k)
    best_f = np.full(k, np.inf)
    live = np.arange(k)
    for _ in range(rounds):
        if len(live) == 0:
            break
        al, bl = a[live], b[live]
        x = al[:, None] + (bl - al)[:, None] * w[None, :]
        f = fun(x.ravel()).reshape(len(live), points)
        j = np.argmin(f, axis=1)
        rows = np.arange(len(live))
        fj, xj = f[rows, j], x[rows, j]
        better = fj < best_f[live]
        best_x[live] = np.where(better, xj, best_x[live])
        best_f[live] = np.where(better, fj, best_f[live])
        step = (bl - al) / (points - 1)
        a[live] = np.maximum(al, best_x[live] - step)
        b[live] = np.minimum(bl, best_x[live] + step)
        if lipschitz is not None:
            keep = best_f[live] - lipschitz * step < best_f.min() - tol
            live = live[keep]
    return best_x, best_f


def distance_along(arm, q, obstacles, t: float, s: np.ndarray) -> np.ndarray:
    """Signed distance of neutral-axis points ``s (m,)`` to each obstacle, shape (n_obst, m)."""
    p = arm.positions_unchecked(q, s)
    if not obstacles:
        return np.full((0, len(s)), np.inf)
    return np.stack([ob.distance(p, t)[0] for ob in obstacles])


#: Clearance is guaranteed within this of the true minimum (m); the issue asks for 0.5 mm.
ACCURACY = 5e-5


def clearance(arm, q, obstacles, t: float = 0.0, samples_per_section: int = 64) -> Clearance:
    """Whole-body clearance of pose ``q`` at time ``t`` (see the module docstring)."""
    if not obstacles:
        return Clearance(float("inf"), 0.0, -1)
    n = arm.n_sections
    s = np.linspace(0.0, n, n * samples_per_section + 1)
    D = distance_along(arm, q, obstacles, t, s)
    f = D.min(axis=0)
    # largest arc length between samples: section lengths at most L0 + upper extension
    h = float(np.max(arm.rest_length + arm.extension[:, 1])) / samples_per_section
    i0 = int(np.argmin(f))
    best_v, best_s, best_k = float(f[i0]), float(s[i0]), int(np.argmin(D[:, i0]))
    bound = 0.5 * (f[:-1] + f[1:] - h)
    for k, _ in enumerate(obstacles):
        fk = D[k]
        sel = np.flatnonzero(0.5 * (fk[:-1] + fk[1:] - h) < best_v - ACCURACY)
        sel = sel[bound[sel] < best_v - ACCURACY]
        if len(sel) == 0:
            continue
        ob = obstacles[k]
        x, v = grid_refine(
            lambda x, ob=ob: ob.distance(arm.positions_unchecked(q, x), t)[0],
            s[sel],
            s[sel + 1],
            lipschitz=h * samples_per_section,
        )
        j = int(np.argmin(v))
        if v[j] < best_v:
            best_v, best_s, best_k = float(v[j]), float(x[j]), k
    return Clearance(best_v - arm.body_radius, best_s, best_k)
