"""Spheres, static or moving on a timed piecewise-linear path: packer, signed distance, centre
and velocity, exact band readings.

Record :class:`Spheres` (sphere ``i`` of the world's spheres): ``radius (n,)``, ``nk (n,)`` the
number of path knots, ``times (n, K)``, ``centers (n, K, 3)`` (zero-padded to the longest path).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from .._jit import nrt_free

KIND = 1
NAME = "sphere"
TWO_PI = 2.0 * math.pi

Spheres = namedtuple("Spheres", "radius nk times centers")


def pack(obstacles, sensing_range: float) -> Spheres:
    K = max([len(s.times) for s in obstacles] + [1])
    n = len(obstacles)
    times, centers = np.zeros((n, K)), np.zeros((n, K, 3))
    for i, s in enumerate(obstacles):
        times[i, : len(s.times)] = s.times
        centers[i, : len(s.times)] = s.centers
    return Spheres(
        radius=np.array([s.radius for s in obstacles], dtype=np.float64),
        nk=np.array([len(s.times) for s in obstacles], dtype=np.int64),
        times=times,
        centers=centers,
    )


@nrt_free
def center3(W, i, t):
    """Centre ``(x, y, z)`` of sphere ``i`` at time ``t`` (linear between its keyframes)."""
    S = W.sphere
    times, centers, nk = S.times, S.centers, S.nk[i]
    if nk == 1 or t <= times[i, 0]:
        return centers[i, 0, 0], centers[i, 0, 1], centers[i, 0, 2]
    if t >= times[i, nk - 1]:
        return centers[i, nk - 1, 0], centers[i, nk - 1, 1], centers[i, nk - 1, 2]
    j = 0
    while times[i, j + 1] <= t:
        j += 1
    dt, u = times[i, j + 1] - times[i, j], t - times[i, j]
    return (
        (centers[i, j + 1, 0] - centers[i, j, 0]) / dt * u + centers[i, j, 0],
        (centers[i, j + 1, 1] - centers[i, j, 1]) / dt * u + centers[i, j, 1],
        (centers[i, j + 1, 2] - centers[i, j, 2]) / dt * u + centers[i, j, 2],
    )


@nrt_free
def center(W, i, t, out):
    out[0], out[1], out[2] = center3(W, i, t)


@nrt_free
def velocity(W, i, t, out):
    S = W.sphere
    times, centers, nk = S.times, S.centers, S.nk[i]
    out[:] = 0.0
    if nk == 1 or t < times[i, 0] or t >= times[i, nk - 1]:
        return
    j = 0
    while times[i, j + 1] <= t:
        j += 1
    for k in range(3):
        out[k] = (centers[i, j + 1, k] - centers[i, j, k]) / (times[i, j + 1] - times[i, j])


@nrt_free
def distance(W, i, x, t, d_out, n_out):
    """Signed distances ``d_out (m,)`` (negative inside) and away-directions ``n_out (m, 3)``."""
    S = W.sphere
    c0, c1, c2 = center3(W, i, t)
    R = S.radius[i]
    for p in range(x.shape[0]):
        v0, v1, v2 = x[p, 0] - c0, x[p, 1] - c1, x[p, 2] - c2
        r = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        d_out[p] = r - R
        if r > 0:
            n_out[p, 0], n_out[p, 1], n_out[p, 2] = v0 / r, v1 / r, v2 / r
        else:
            n_out[p, 0], n_out[p, 1], n_out[p, 2] = 0.0, 0.0, 1.0


@nrt_free
def read_bands(W, T, t, rng, psi, half, out):
    """Lower the band readings ``out (nb, nsens)`` by the exact readings of every sphere
    (contarm.world.Sphere.sector_distances)."""
    S = W.sphere
    ns = psi.shape[0]
    for i in range(S.radius.shape[0]):
        R = S.radius[i]
        c0, c1, c2 = center3(W, i, t)
        for b in range(T.shape[0]):
            p0, p1, p2 = T[b, 0, 3], T[b, 1, 3], T[b, 2, 3]
            g0, g1, g2 = c0 - p0, c1 - p1, c2 - p2
            cx = T[b, 0, 0] * g0 + T[b, 1, 0] * g1 + T[b, 2, 0] * g2
            cy = T[b, 0, 1] * g0 + T[b, 1, 1] * g1 + T[b, 2, 1] * g2
            cz = T[b, 0, 2] * g0 + T[b, 1, 2] * g1 + T[b, 2, 2] * g2
            D = math.sqrt(cx * cx + cy * cy + cz * cz)
            if D - R > rng:
                continue
            az = math.atan2(cy, cx)
            for j in range(ns):
                if D <= R:
                    d = 0.0
                elif abs((az - psi[j] + math.pi) % TWO_PI - math.pi) <= half + 1e-12:
                    d = D - R
                else:
                    d = np.inf
                    for sg in range(2):
                        phi = psi[j] + (half if sg == 1 else -half)
                        ce, se = math.cos(phi), math.sin(phi)
                        delta = -se * cx + ce * cy
                        cb = ce * cx + se * cy
                        rd2 = R * R - delta * delta
                        if rd2 <= 0:
                            continue
                        rp = math.sqrt(rd2)
                        if cb >= 0:
                            dd = math.sqrt(cz * cz + cb * cb) - rp
                        elif cb > -rp:
                            w = math.sqrt(max(rp * rp - cb * cb, 0.0))
                            dd = min(abs(cz - w), abs(cz + w))
                        else:
                            continue
                        if dd < d:
                            d = dd
                if d <= rng and d < out[b, j]:
                    out[b, j] = d


@nrt_free
def chord_bounds(W, i, XA, XB, t, out):
    """``out[j]``: the smallest distance over the straight segment from ``XA[j]`` to ``XB[j]``:
    the distance from the centre to the segment less the radius (exact)."""
    S = W.sphere
    c0, c1, c2 = center3(W, i, t)
    R = S.radius[i]
    for j in range(XA.shape[0]):
        a0, a1, a2 = XA[j, 0], XA[j, 1], XA[j, 2]
        d0, d1, d2 = XB[j, 0] - a0, XB[j, 1] - a1, XB[j, 2] - a2
        e0, e1, e2 = c0 - a0, c1 - a1, c2 - a2
        dd = d0 * d0 + d1 * d1 + d2 * d2
        w = 0.0 if dd == 0.0 else min(max((e0 * d0 + e1 * d1 + e2 * d2) / dd, 0.0), 1.0)
        f0, f1, f2 = e0 - w * d0, e1 - w * d1, e2 - w * d2
        out[j] = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) - R
