"""Compiled triangle-mesh geometry (numba): the twin of :class:`contarm.world.Mesh`.

Self-contained, to be plugged into the compiled world as its own obstacle kind.  :func:`pack_mesh`
turns a :class:`~contarm.world.Mesh` into :class:`PackedMesh`, a named tuple of plain arrays (the
layout of :mod:`contarm.world._mesh`: triangles and pseudo-normals in BVH order, the BVH as a
complete binary tree in heap order), and the kernels take those arrays:

* :func:`mesh_distance` ``(M, x0, x1, x2) -> (d, n0, n1, n2)``, ``M`` a :class:`PackedMesh`:
  the signed (watertight) or unsigned distance of one point and the unit direction away;
* :func:`mesh_distances` ``(M, x (m, 3), d (m,), n (m, 3))`` the same for many points;
* :func:`mesh_sector_distances` ``(M, p (nb, 3), R (nb, 3, 3), psi (S,), half, max_distance,
  out (nb, S))``: exact band readings (the nearest point of the surface in each sensor's wedge),
  folded into ``out`` with ``min``; the caller sets ``out`` to ``inf`` first and, for a
  watertight mesh, 0 where a band centre is inside.

Each kernel walks the BVH nearest box first with a stack and prunes boxes farther than the best
found (distance) or than the largest reading still to improve (sectors).  Ties go to the lowest
triangle index, as in the numpy twin.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ._jit import nrt_free, nrt_kept


class PackedMesh(NamedTuple):
    """One mesh as plain arrays, the layout of :mod:`contarm.world._mesh` (a named tuple: the
    kernels take it whole and read its fields by name)."""

    tri: np.ndarray  # (nt, 3, 3) triangles in BVH order
    fn: np.ndarray  # (nt, 3) face normals
    en: np.ndarray  # (nt, 3, 3) edge pseudo-normals AB, BC, CA (zeros when open)
    vn: np.ndarray  # (nt, 3, 3) vertex pseudo-normals A, B, C (zeros when open)
    lo: np.ndarray  # (2 nleaf - 1, 3) node boxes, heap order
    hi: np.ndarray  # (2 nleaf - 1, 3)
    obb_c: np.ndarray  # (nleaf, 3) leaf oriented boxes: centre,
    obb_ax: np.ndarray  # (nleaf, 3, 3) axes (rows),
    obb_ext: np.ndarray  # (nleaf, 3) half extents (-1: empty leaf)
    nleaf: int
    signed: bool
    stack: np.ndarray  # (STACK,) int64: the BVH searches' scratch (they allocate nothing)


def pack_mesh(mesh) -> PackedMesh:
    """The arrays of a :class:`contarm.world.Mesh` (views where already contiguous float64)."""
    f = np.ascontiguousarray
    return PackedMesh(
        *(f(getattr(mesh, k), dtype=np.float64) for k in ("tri", "fn", "en", "vn", "lo", "hi", "obb_c", "obb_ax", "obb_ext")),
        int(mesh.nleaf), bool(mesh.signed), np.zeros(STACK, dtype=np.int64),
    )  # fmt: skip


LEAF = 8  # must equal contarm.world._mesh.LEAF
#: a BVH search's stack: at most depth + 1 entries (the tree is balanced: depth ~ log2(nleaf))
STACK = 128


@nrt_free
def closest_on_triangle(tri, k, p0, p1, p2):
    """Closest point of triangle ``k`` to ``p`` and its feature (0 face, 1-3 vertex A/B/C, 4-6
    edge AB/BC/CA): Ericson, *Real-Time Collision Detection*, 5.1.5."""
    a0, a1, a2 = tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2]
    ab0, ab1, ab2 = tri[k, 1, 0] - a0, tri[k, 1, 1] - a1, tri[k, 1, 2] - a2
    ac0, ac1, ac2 = tri[k, 2, 0] - a0, tri[k, 2, 1] - a1, tri[k, 2, 2] - a2
    ap0, ap1, ap2 = p0 - a0, p1 - a1, p2 - a2
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0 and d2 <= 0:
        return a0, a1, a2, 1
    bp0, bp1, bp2 = p0 - tri[k, 1, 0], p1 - tri[k, 1, 1], p2 - tri[k, 1, 2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0 and d4 <= d3:
        return tri[k, 1, 0], tri[k, 1, 1], tri[k, 1, 2], 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        v = d1 / (d1 - d3)
        return a0 + v * ab0, a1 + v * ab1, a2 + v * ab2, 4
    cp0, cp1, cp2 = p0 - tri[k, 2, 0], p1 - tri[k, 2, 1], p2 - tri[k, 2, 2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0 and d5 <= d6:
        return tri[k, 2, 0], tri[k, 2, 1], tri[k, 2, 2], 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        w = d2 / (d2 - d6)
        return a0 + w * ac0, a1 + w * ac1, a2 + w * ac2, 6
    va = d3 * d6 - d5 * d4
    if va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v = 1.0 - w
        return a0 + v * ab0 + w * ac0, a1 + v * ab1 + w * ac1, a2 + v * ab2 + w * ac2, 5
    den = va + vb + vc
    v = vb / den
    w = vc / den
    return a0 + v * ab0 + w * ac0, a1 + v * ab1 + w * ac1, a2 + v * ab2 + w * ac2, 0


@nrt_free
def _box_d2(lo, hi, nd, x0, x1, x2):
    dd = 0.0
    for k, xk in enumerate((x0, x1, x2)):
        if xk < lo[nd, k]:
            dd += (lo[nd, k] - xk) ** 2
        elif xk > hi[nd, k]:
            dd += (xk - hi[nd, k]) ** 2
    return dd


@nrt_free
def _obb_d2(M, j, x0, x1, x2):
    """Squared distance from ``x`` to leaf ``j``'s oriented box (inf for an empty leaf)."""
    if M.obb_ext[j, 0] < 0:
        return np.inf
    e0, e1, e2 = x0 - M.obb_c[j, 0], x1 - M.obb_c[j, 1], x2 - M.obb_c[j, 2]
    dd = 0.0
    for a in range(3):
        g = abs(e0 * M.obb_ax[j, a, 0] + e1 * M.obb_ax[j, a, 1] + e2 * M.obb_ax[j, a, 2]) - M.obb_ext[j, a]
        if g > 0:
            dd += g * g
    return dd


@nrt_free
def mesh_nearest(M, x0, x1, x2):
    """Nearest surface point of ``x``: ``(q0, q1, q2, d2, triangle, feature)``."""
    tri, lo, hi, nleaf = M.tri, M.lo, M.hi, M.nleaf
    nt = tri.shape[0]
    first_leaf = nleaf - 1
    stack = M.stack
    sp = 1
    stack[0] = 0
    best, bk, br = np.inf, -1, 0
    b0 = b1 = b2 = 0.0
    while sp > 0:
        sp -= 1
        nd = stack[sp]
        if _box_d2(lo, hi, nd, x0, x1, x2) > best:
            continue
        if nd >= first_leaf:
            j = nd - first_leaf
            if _obb_d2(M, j, x0, x1, x2) > best:
                continue
            for k in range(j * LEAF, min((j + 1) * LEAF, nt)):
                q0, q1, q2, reg = closest_on_triangle(tri, k, x0, x1, x2)
                e0, e1, e2 = x0 - q0, x1 - q1, x2 - q2
                d = e0 * e0 + e1 * e1 + e2 * e2
                if d < best or (d == best and k < bk):
                    best, bk, br, b0, b1, b2 = d, k, reg, q0, q1, q2
            continue
        a, b = 2 * nd + 1, 2 * nd + 2
        da = _box_d2(lo, hi, a, x0, x1, x2)
        db = _box_d2(lo, hi, b, x0, x1, x2)
        if da <= db:  # the nearer child on top
            stack[sp], stack[sp + 1] = b, a
        else:
            stack[sp], stack[sp + 1] = a, b
        sp += 2
    return b0, b1, b2, best, bk, br


@nrt_free
def mesh_distance(M, x0, x1, x2):
    """Signed (watertight) or unsigned distance of point ``x`` and the unit direction away."""
    fn, en, vn, signed = M.fn, M.en, M.vn, M.signed
    q0, q1, q2, d2, k, reg = mesh_nearest(M, x0, x1, x2)
    e0, e1, e2 = x0 - q0, x1 - q1, x2 - q2
    d = math.sqrt(d2)
    s = 1.0
    if signed:
        if reg == 0:
            n0, n1, n2 = fn[k, 0], fn[k, 1], fn[k, 2]
        elif reg <= 3:
            n0, n1, n2 = vn[k, reg - 1, 0], vn[k, reg - 1, 1], vn[k, reg - 1, 2]
        else:
            n0, n1, n2 = en[k, reg - 4, 0], en[k, reg - 4, 1], en[k, reg - 4, 2]
        if e0 * n0 + e1 * n1 + e2 * n2 < 0:
            s = -1.0
    if d > 0:
        return s * d, s * e0 / d, s * e1 / d, s * e2 / d
    return 0.0, fn[k, 0], fn[k, 1], fn[k, 2]


@nrt_free
def mesh_distances(M, x, d_out, n_out):
    """:func:`mesh_distance` of points ``x (m, 3)`` into ``d_out (m,)`` and ``n_out (m, 3)``."""
    for p in range(x.shape[0]):
        d, n0, n1, n2 = mesh_distance(M, x[p, 0], x[p, 1], x[p, 2])
        d_out[p], n_out[p, 0], n_out[p, 1], n_out[p, 2] = d, n0, n1, n2


@nrt_free
def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@nrt_free
def _half_plane_cut(L, phi):
    """Distance from the origin to the part of triangle ``L (3, 3)`` (band frame) on the
    half-plane through the z-axis at azimuth ``phi``; ``inf`` where they do not meet."""
    nx, ny = -math.sin(phi), math.cos(phi)
    ux, uy = math.cos(phi), math.sin(phi)
    s0 = nx * L[0, 0] + ny * L[0, 1]  # signed distances of the vertices to the plane
    s1 = nx * L[1, 0] + ny * L[1, 1]
    s2 = nx * L[2, 0] + ny * L[2, 1]
    # triangle normal and the direction of the cut line
    t0 = (L[1, 1] - L[0, 1]) * (L[2, 2] - L[0, 2]) - (L[1, 2] - L[0, 2]) * (L[2, 1] - L[0, 1])
    t1 = (L[1, 2] - L[0, 2]) * (L[2, 0] - L[0, 0]) - (L[1, 0] - L[0, 0]) * (L[2, 2] - L[0, 2])
    t2 = (L[1, 0] - L[0, 0]) * (L[2, 1] - L[0, 1]) - (L[1, 1] - L[0, 1]) * (L[2, 0] - L[0, 0])
    l0, l1, l2 = ny * t2, -nx * t2, nx * t1 - ny * t0  # cross((nx, ny, 0), t)
    lo_p, hi_p = np.inf, -np.inf
    a0 = a1 = a2 = b0 = b1 = b2 = 0.0
    found = False
    for e in range(3):
        i, j = e, (e + 1) % 3
        si = s0 if e == 0 else (s1 if e == 1 else s2)
        sj = s1 if e == 0 else (s2 if e == 1 else s0)
        if si * sj < 0 or si == 0:
            w = 0.0 if si == 0 else si / (si - sj)
            p0 = L[i, 0] + w * (L[j, 0] - L[i, 0])
            p1 = L[i, 1] + w * (L[j, 1] - L[i, 1])
            p2 = L[i, 2] + w * (L[j, 2] - L[i, 2])
            pr = p0 * l0 + p1 * l1 + p2 * l2
            found = True
            if pr < lo_p:
                lo_p, a0, a1, a2 = pr, p0, p1, p2
            if pr > hi_p:
                hi_p, b0, b1, b2 = pr, p0, p1, p2
    if not found:
        return np.inf
    ua, ub = a0 * ux + a1 * uy, b0 * ux + b1 * uy
    if ua < 0 and ub < 0:
        return np.inf
    if ua < 0 or ub < 0:
        tz = ua / (ua - ub)
        z0, z1, z2 = a0 + tz * (b0 - a0), a1 + tz * (b1 - a1), a2 + tz * (b2 - a2)
        if ua < 0:
            a0, a1, a2 = z0, z1, z2
        else:
            b0, b1, b2 = z0, z1, z2
    d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
    den = d0 * d0 + d1 * d1 + d2 * d2
    w = 0.0
    if den > 0:
        w = min(max(-(a0 * d0 + a1 * d1 + a2 * d2) / den, 0.0), 1.0)
    c0, c1, c2 = a0 + w * d0, a1 + w * d1, a2 + w * d2
    return math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)


@nrt_free
def _triangle_sectors(L, psi, half, n_sub, max_distance, row):
    """Fold the wedge readings of one triangle ``L (3, 3)`` (band frame) into ``row (S,)``."""
    q0, q1, q2, _ = closest_on_triangle(L.reshape(1, 3, 3), 0, 0.0, 0.0, 0.0)
    dq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    if dq > max_distance:
        return
    S = psi.shape[0]
    az0 = math.atan2(L[0, 1], L[0, 0])
    r1 = _wrap(math.atan2(L[1, 1], L[1, 0]) - az0)
    r2 = _wrap(math.atan2(L[2, 1], L[2, 0]) - az0)
    lo_a, hi_a = min(0.0, r1, r2), max(0.0, r1, r2)
    c0 = L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0]
    c1 = L[1, 0] * L[2, 1] - L[1, 1] * L[2, 0]
    c2 = L[2, 0] * L[0, 1] - L[2, 1] * L[0, 0]
    axis_in = (c0 >= 0 and c1 >= 0 and c2 >= 0) or (c0 <= 0 and c1 <= 0 and c2 <= 0) or (hi_a - lo_a >= math.pi)
    mid = az0 + 0.5 * (lo_a + hi_a)
    hw = math.pi if axis_in else 0.5 * (hi_a - lo_a)
    qaz = math.atan2(q1, q0)
    q_on_axis = math.hypot(q0, q1) <= 1e-15
    sub = 2 * half / n_sub
    h = 0.5 * sub
    for j in range(S):
        if dq >= row[j]:
            continue  # no point of this triangle can improve the reading
        for w in range(n_sub):
            cen = psi[j] - half + (w + 0.5) * sub
            if abs(_wrap(mid - cen)) > h + hw + 1e-12:
                continue
            if q_on_axis or abs(_wrap(qaz - cen)) <= h + 1e-12:
                r = dq
            else:
                r = min(_half_plane_cut(L, cen - h), _half_plane_cut(L, cen + h))
            if r <= max_distance and r < row[j]:
                row[j] = r


@nrt_free
def _disc_may_improve(X, Y, rad, dbox, row, ux, uy, ex, ey, ch):
    """Whether a box whose bounding sphere has its centre at ``(X, Y)`` in a band's frame (``z``
    aside) and radius ``rad`` can hold a point that improves a reading of that band: some sensor
    reading more than the box's distance ``dbox`` whose wedge meets the sphere's projection, a
    disc.  A disc that does not hold the axis meets a wedge when its centre is inside it or it
    meets one of the wedge's two bounding rays.  ``ux, uy (S,)`` the sensors' centre lines,
    ``ex, ey (S, 2)`` their bounding rays, ``ch`` the cosine of the half field (no trigonometry per
    box: the test the kernel runs on every box it reaches)."""
    rho = math.sqrt(X * X + Y * Y)
    for j in range(row.shape[0]):
        if row[j] <= dbox:
            continue
        if rho <= rad or X * ux[j] + Y * uy[j] >= rho * ch - 1e-12:
            return True
        for e in range(2):
            t = X * ex[j, e] + Y * ey[j, e]
            d = abs(X * ey[j, e] - Y * ex[j, e]) if t >= 0.0 else rho
            if d <= rad:
                return True
    return False


@nrt_kept  # it allocates: explicit, whatever the caller
def mesh_sector_distances(M, p, R, psi, half, max_distance, out):
    """Exact band readings against the mesh (see the module docstring), folded into ``out``.

    Depth first, the nearer child first; a box is opened only while it is within range and some
    sensor reading more than its distance has a wedge meeting it (:func:`_disc_may_improve` on
    its bounding sphere; at the leaves, on the oriented box's)."""
    tri, lo, hi, nleaf = M.tri, M.lo, M.hi, M.nleaf
    nt = tri.shape[0]
    first_leaf = nleaf - 1
    n_sub = max(1, int(math.ceil(2 * half / math.pi - 1e-12)))
    S = psi.shape[0]
    ux, uy = np.empty(S), np.empty(S)
    ex, ey = np.empty((S, 2)), np.empty((S, 2))
    for j in range(S):
        ux[j], uy[j] = math.cos(psi[j]), math.sin(psi[j])
        for e in range(2):
            a = psi[j] + (half if e == 1 else -half)
            ex[j, e], ey[j, e] = math.cos(a), math.sin(a)
    ch = math.cos(min(half, math.pi))
    md2 = max_distance * max_distance
    stack = np.empty(128, dtype=np.int64)
    L = np.empty((3, 3))
    for b in range(p.shape[0]):
        x0, x1, x2 = p[b, 0], p[b, 1], p[b, 2]
        r00, r10, r20, r01, r11, r21 = R[b, 0, 0], R[b, 1, 0], R[b, 2, 0], R[b, 0, 1], R[b, 1, 1], R[b, 2, 1]
        row = out[b]
        sp = 1
        stack[0] = 0
        while sp > 0:
            sp -= 1
            nd = stack[sp]
            dbox = _box_d2(lo, hi, nd, x0, x1, x2)
            if dbox > md2:
                continue
            g0, g1, g2 = (
                0.5 * (lo[nd, 0] + hi[nd, 0]) - x0,
                0.5 * (lo[nd, 1] + hi[nd, 1]) - x1,
                0.5 * (lo[nd, 2] + hi[nd, 2]) - x2,
            )
            rad = 0.5 * math.sqrt(
                (hi[nd, 0] - lo[nd, 0]) ** 2 + (hi[nd, 1] - lo[nd, 1]) ** 2 + (hi[nd, 2] - lo[nd, 2]) ** 2
            )
            X = g0 * r00 + g1 * r10 + g2 * r20
            Y = g0 * r01 + g1 * r11 + g2 * r21
            if not _disc_may_improve(X, Y, rad * (1 + 1e-12) + 1e-12, math.sqrt(dbox), row, ux, uy, ex, ey, ch):
                continue
            if nd >= first_leaf:
                jl = nd - first_leaf
                # the leaf's oriented box: far tighter than its axis-aligned one, so test again
                ob = _obb_d2(M, jl, x0, x1, x2)
                if ob > md2:
                    continue
                g0, g1, g2 = M.obb_c[jl, 0] - x0, M.obb_c[jl, 1] - x1, M.obb_c[jl, 2] - x2
                rad = math.sqrt(M.obb_ext[jl, 0] ** 2 + M.obb_ext[jl, 1] ** 2 + M.obb_ext[jl, 2] ** 2)
                X = g0 * r00 + g1 * r10 + g2 * r20
                Y = g0 * r01 + g1 * r11 + g2 * r21
                if not _disc_may_improve(X, Y, rad * (1 + 1e-12) + 1e-12, math.sqrt(ob), row, ux, uy, ex, ey, ch):
                    continue
                for k in range(jl * LEAF, min((jl + 1) * LEAF, nt)):
                    for v in range(3):
                        e0, e1, e2 = tri[k, v, 0] - x0, tri[k, v, 1] - x1, tri[k, v, 2] - x2
                        for c in range(3):
                            L[v, c] = e0 * R[b, 0, c] + e1 * R[b, 1, c] + e2 * R[b, 2, c]
                    _triangle_sectors(L, psi, half, n_sub, max_distance, row)
                continue
            a, bb = 2 * nd + 1, 2 * nd + 2
            da = _box_d2(lo, hi, a, x0, x1, x2)
            db = _box_d2(lo, hi, bb, x0, x1, x2)
            if da <= db:
                stack[sp], stack[sp + 1] = bb, a
            else:
                stack[sp], stack[sp + 1] = a, bb
            sp += 2


# ------------------------------------------------------------------ segments (the clearance's bound)
@njit(cache=True, inline="always")
def _clamp01(v):
    return min(max(v, 0.0), 1.0)


@nrt_free
def _segment_segment(p0, p1, p2, d0, d1, d2, r0, r1, r2, e0, e1, e2):
    """Closest points of segments ``p + s d`` and ``r + u e`` (s, u in [0, 1]): ``(s, u)``
    (Ericson, *Real-Time Collision Detection*, 5.1.9)."""
    a = d0 * d0 + d1 * d1 + d2 * d2
    e = e0 * e0 + e1 * e1 + e2 * e2
    w0, w1, w2 = p0 - r0, p1 - r1, p2 - r2
    f = e0 * w0 + e1 * w1 + e2 * w2
    tiny = 1e-300
    if a <= tiny and e <= tiny:
        return 0.0, 0.0
    if a <= tiny:
        return 0.0, _clamp01(f / e)
    c = d0 * w0 + d1 * w1 + d2 * w2
    if e <= tiny:
        return _clamp01(-c / a), 0.0
    b = d0 * e0 + d1 * e1 + d2 * e2
    den = a * e - b * b
    s = _clamp01((b * f - c * e) / den) if den > 0.0 else 0.0
    u = (b * s + f) / e
    if u < 0.0:
        return _clamp01(-c / a), 0.0
    if u > 1.0:
        return _clamp01((b - c) / a), 1.0
    return s, u


@nrt_free
def segment_triangle(tri, k, a0, a1, a2, b0, b1, b2):
    """Distance between segment ``a -> b`` and triangle ``k``, and the point of the segment where
    it is attained: ``(d, x0, x1, x2)``.  Zero where the segment meets the triangle (Moller &
    Trumbore); otherwise the smallest of the two ends' distances to the triangle and the
    segment's distances to the three edges (the closest pair of a segment and a triangle that do
    not meet has an end of the segment or a point of an edge in it)."""
    A0, A1, A2 = tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2]
    u0, u1, u2 = tri[k, 1, 0] - A0, tri[k, 1, 1] - A1, tri[k, 1, 2] - A2
    v0, v1, v2 = tri[k, 2, 0] - A0, tri[k, 2, 1] - A1, tri[k, 2, 2] - A2
    g0, g1, g2 = b0 - a0, b1 - a1, b2 - a2
    h0, h1, h2 = g1 * v2 - g2 * v1, g2 * v0 - g0 * v2, g0 * v1 - g1 * v0
    det = u0 * h0 + u1 * h1 + u2 * h2
    if det != 0.0:
        inv = 1.0 / det
        s0, s1, s2 = a0 - A0, a1 - A1, a2 - A2
        bu = inv * (s0 * h0 + s1 * h1 + s2 * h2)
        if 0.0 <= bu <= 1.0:
            c0, c1, c2 = s1 * u2 - s2 * u1, s2 * u0 - s0 * u2, s0 * u1 - s1 * u0
            bv = inv * (g0 * c0 + g1 * c1 + g2 * c2)
            if bv >= 0.0 and bu + bv <= 1.0:
                tt = inv * (v0 * c0 + v1 * c1 + v2 * c2)
                if 0.0 <= tt <= 1.0:
                    return 0.0, a0 + tt * g0, a1 + tt * g1, a2 + tt * g2
    q0, q1, q2, _ = closest_on_triangle(tri, k, a0, a1, a2)
    best = (a0 - q0) ** 2 + (a1 - q1) ** 2 + (a2 - q2) ** 2
    x0, x1, x2 = a0, a1, a2
    q0, q1, q2, _ = closest_on_triangle(tri, k, b0, b1, b2)
    d = (b0 - q0) ** 2 + (b1 - q1) ** 2 + (b2 - q2) ** 2
    if d < best:
        best, x0, x1, x2 = d, b0, b1, b2
    for e in range(3):
        r0, r1, r2 = tri[k, e, 0], tri[k, e, 1], tri[k, e, 2]
        n = (e + 1) % 3
        e0, e1, e2 = tri[k, n, 0] - r0, tri[k, n, 1] - r1, tri[k, n, 2] - r2
        s, w = _segment_segment(a0, a1, a2, g0, g1, g2, r0, r1, r2, e0, e1, e2)
        c0, c1, c2 = a0 + s * g0, a1 + s * g1, a2 + s * g2
        d = (c0 - r0 - w * e0) ** 2 + (c1 - r1 - w * e1) ** 2 + (c2 - r2 - w * e2) ** 2
        if d < best:
            best, x0, x1, x2 = d, c0, c1, c2
    return math.sqrt(best), x0, x1, x2


@nrt_free
def mesh_segment_nearest(M, a0, a1, a2, b0, b1, b2):
    """Unsigned distance between segment ``a -> b`` and the surface: ``(d, x0, x1, x2, triangle)``
    with ``x`` the point of the segment where it is attained.  The BVH is walked nearest box (to
    the segment's midpoint) first; a box is skipped when its distance to the midpoint, less half
    the segment's length, exceeds the best found (every point of the segment is within half its
    length of the midpoint)."""
    tri, lo, hi, nleaf = M.tri, M.lo, M.hi, M.nleaf
    nt = tri.shape[0]
    first_leaf = nleaf - 1
    m0, m1, m2 = 0.5 * (a0 + b0), 0.5 * (a1 + b1), 0.5 * (a2 + b2)
    half = 0.5 * math.sqrt((b0 - a0) ** 2 + (b1 - a1) ** 2 + (b2 - a2) ** 2)
    stack = M.stack
    sp = 1
    stack[0] = 0
    best, bk = np.inf, -1
    x0, x1, x2 = a0, a1, a2
    while sp > 0:
        sp -= 1
        nd = stack[sp]
        if math.sqrt(_box_d2(lo, hi, nd, m0, m1, m2)) - half > best:
            continue
        if nd >= first_leaf:
            j = nd - first_leaf
            if math.sqrt(_obb_d2(M, j, m0, m1, m2)) - half > best:
                continue
            for k in range(j * LEAF, min((j + 1) * LEAF, nt)):
                d, y0, y1, y2 = segment_triangle(tri, k, a0, a1, a2, b0, b1, b2)
                if d < best:
                    best, bk, x0, x1, x2 = d, k, y0, y1, y2
            if best == 0.0:
                break
            continue
        a, b = 2 * nd + 1, 2 * nd + 2
        if _box_d2(lo, hi, a, m0, m1, m2) <= _box_d2(lo, hi, b, m0, m1, m2):
            stack[sp], stack[sp + 1] = b, a
        else:
            stack[sp], stack[sp + 1] = a, b
        sp += 2
    return best, x0, x1, x2, bk


@nrt_free
def mesh_segment_bound(M, a0, a1, a2, b0, b1, b2):
    """A lower bound of :func:`mesh_distance` over the segment ``a -> b``: the exact smallest
    value for an open surface; for a watertight mesh the exact value when the segment lies
    outside the solid without touching the surface, ``-inf`` otherwise (the sign is constant
    along a segment that does not meet the surface, and taken at the segment's nearest point from
    the pseudo-normal of the nearest feature, as in :func:`mesh_distance`)."""
    d, x0, x1, x2, k = mesh_segment_nearest(M, a0, a1, a2, b0, b1, b2)
    if not M.signed:
        return d
    if d <= 0.0 or k < 0:
        return -np.inf
    q0, q1, q2, reg = closest_on_triangle(M.tri, k, x0, x1, x2)
    if reg == 0:
        n0, n1, n2 = M.fn[k, 0], M.fn[k, 1], M.fn[k, 2]
    elif reg <= 3:
        n0, n1, n2 = M.vn[k, reg - 1, 0], M.vn[k, reg - 1, 1], M.vn[k, reg - 1, 2]
    else:
        n0, n1, n2 = M.en[k, reg - 4, 0], M.en[k, reg - 4, 1], M.en[k, reg - 4, 2]
    if (x0 - q0) * n0 + (x1 - q1) * n1 + (x2 - q2) * n2 < 0.0:
        return -np.inf
    return d
