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
from .wedges import disc_meets_wedges as _disc_may_improve
from .wedges import sector_rays as _sector_rays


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


@njit(cache=True, inline="always")
def _push_children(lo, hi, nd, x0, x1, x2, stack, sp):
    """Push node ``nd``'s two children on the search stack at ``sp``, the one whose box is nearer
    to ``x`` on top (popped first); the new stack size."""
    a, b = 2 * nd + 1, 2 * nd + 2
    if _box_d2(lo, hi, a, x0, x1, x2) <= _box_d2(lo, hi, b, x0, x1, x2):
        stack[sp], stack[sp + 1] = b, a
    else:
        stack[sp], stack[sp + 1] = a, b
    return sp + 2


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
        sp = _push_children(lo, hi, nd, x0, x1, x2, stack, sp)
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
def _half_plane_cut(L, c, s):
    """Distance from the origin to the part of triangle ``L (3, 3)`` (band frame) on the
    half-plane through the z-axis at azimuth ``phi``, ``c, s = cos(phi), sin(phi)``; ``inf`` where
    they do not meet."""
    nx, ny = -s, c
    ux, uy = c, s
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
def _wedge_table(psi, half, n_sub, cut):
    """``cut (S * n_sub, 4)``: for sub-wedge ``w`` of sensor ``j`` (row ``j * n_sub + w``) the
    cosine and sine of its two bounding azimuths (no trigonometry per
    triangle in :func:`_triangle_sectors`)."""
    sub = 2 * half / n_sub
    h = 0.5 * sub
    for j in range(psi.shape[0]):
        for w in range(n_sub):
            cen = psi[j] - half + (w + 0.5) * sub
            r = j * n_sub + w
            cut[r, 0], cut[r, 1] = math.cos(cen - h), math.sin(cen - h)
            cut[r, 2], cut[r, 3] = math.cos(cen + h), math.sin(cen + h)


@nrt_free
def _in_arc(xx, xy, vx, vy, yx, yy, tol):
    """Whether direction ``v`` lies on the arc from ``x`` counter-clockwise to ``y`` (at most a
    half turn): ``v`` is not clockwise of ``x`` nor counter-clockwise of ``y``, within ``tol``."""
    return xx * vy - xy * vx >= -tol and vx * yy - vy * yx >= -tol


@nrt_free
def _triangle_sectors(L3, psi, half, n_sub, max_distance, row, cut):
    """Fold the wedge readings of one triangle ``L3 (1, 3, 3)`` (band frame) into ``row (S,)``
    (``cut``: :func:`_wedge_table`).

    Seen along the band's axis the triangle covers an arc of directions: every direction when it
    holds the axis, else the arc from its most clockwise vertex ``a`` to its most counter-clockwise
    ``b`` (less than a half turn).  A sub-wedge (at most a half turn) it does not meet reads
    nothing of it; one it meets reads the triangle's nearest point when that point is inside the
    wedge, else the nearer of the triangle's cuts by the wedge's two bounding half-planes
    (:func:`_half_plane_cut`).  Directions are compared by cross products, with a tolerance of
    1e-12 of their length (no trigonometry)."""
    q0, q1, q2, _ = closest_on_triangle(L3, 0, 0.0, 0.0, 0.0)  # (a reshape here costs ~40 ns)
    dq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    if dq > max_distance:
        return
    S = psi.shape[0]
    for j in range(S):
        if dq < row[j]:
            break
    else:
        return  # no sensor reads more than the triangle's distance: none can improve
    L = L3[0]
    c0 = L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0]
    c1 = L[1, 0] * L[2, 1] - L[1, 1] * L[2, 0]
    c2 = L[2, 0] * L[0, 1] - L[2, 1] * L[0, 0]
    axis_in = (c0 >= 0 and c1 >= 0 and c2 >= 0) or (c0 <= 0 and c1 <= 0 and c2 <= 0)
    ia = 0 if (c0 >= 0 and c2 <= 0) else (1 if (c0 <= 0 and c1 >= 0) else 2)
    ib = 0 if (c0 <= 0 and c2 >= 0) else (1 if (c0 >= 0 and c1 <= 0) else 2)
    ax, ay, bx, by = L[ia, 0], L[ia, 1], L[ib, 0], L[ib, 1]
    ta = 1e-12 * (abs(ax) + abs(ay))
    tb = 1e-12 * (abs(bx) + abs(by))
    tq = 1e-12 * (abs(q0) + abs(q1))
    q_on_axis = math.hypot(q0, q1) <= 1e-15
    for j in range(S):
        if dq >= row[j]:
            continue  # no point of this triangle can improve the reading
        for w in range(n_sub):
            k = j * n_sub + w
            e0x, e0y, e1x, e1y = cut[k, 0], cut[k, 1], cut[k, 2], cut[k, 3]
            if not axis_in and not (
                _in_arc(e0x, e0y, ax, ay, e1x, e1y, ta) or _in_arc(ax, ay, e0x, e0y, bx, by, max(ta, tb))
            ):
                continue  # the triangle's arc and the wedge's do not overlap
            if q_on_axis or _in_arc(e0x, e0y, q0, q1, e1x, e1y, tq):
                r = dq
            else:
                r = min(_half_plane_cut(L, e0x, e0y), _half_plane_cut(L, e1x, e1y))
            if r <= max_distance and r < row[j]:
                row[j] = r


@nrt_free
def _leaf_may_improve(M, jl, x0, x1, x2, R, b, ob, row, rays, ch, cut, n_sub):
    """Whether leaf ``jl`` (``ob``: its oriented box's squared distance) may hold a point that
    lowers a reading of band ``b``: first :func:`_disc_may_improve` on the box's bounding sphere,
    then, exactly for the box, the arc of directions its eight corners span seen along the band's
    axis against the sub-wedges (``cut``, :func:`_wedge_table`) of the sensors reading more than
    ``sqrt(ob)``.  The box holds the leaf's triangles, so a wedge its arc misses sees none."""
    g0, g1, g2 = M.obb_c[jl, 0] - x0, M.obb_c[jl, 1] - x1, M.obb_c[jl, 2] - x2
    rad = math.sqrt(M.obb_ext[jl, 0] ** 2 + M.obb_ext[jl, 1] ** 2 + M.obb_ext[jl, 2] ** 2)
    X = g0 * R[b, 0, 0] + g1 * R[b, 1, 0] + g2 * R[b, 2, 0]
    Y = g0 * R[b, 0, 1] + g1 * R[b, 1, 1] + g2 * R[b, 2, 1]
    dbox = math.sqrt(ob)
    if not _disc_may_improve(X, Y, rad * (1 + 1e-12) + 1e-12, dbox, row, rays, ch):
        return False
    # the box's corners in the band's plane: (X, Y) + sum over its axes of +-(dx, dy)
    dx0 = dy0 = dx1 = dy1 = dx2 = dy2 = 0.0
    for a in range(3):
        ext = M.obb_ext[jl, a] * (1 + 1e-12) + 1e-12
        u = ext * (M.obb_ax[jl, a, 0] * R[b, 0, 0] + M.obb_ax[jl, a, 1] * R[b, 1, 0] + M.obb_ax[jl, a, 2] * R[b, 2, 0])
        v = ext * (M.obb_ax[jl, a, 0] * R[b, 0, 1] + M.obb_ax[jl, a, 1] * R[b, 1, 1] + M.obb_ax[jl, a, 2] * R[b, 2, 1])
        if a == 0:
            dx0, dy0 = u, v
        elif a == 1:
            dx1, dy1 = u, v
        else:
            dx2, dy2 = u, v
    # the most clockwise corner a and the most counter-clockwise b; none when the corners'
    # hull holds the axis (then every wedge may see the box)
    ax = ay = bx = by = 0.0
    for c in range(8):
        px = X + (dx0 if c & 1 else -dx0) + (dx1 if c & 2 else -dx1) + (dx2 if c & 4 else -dx2)
        py = Y + (dy0 if c & 1 else -dy0) + (dy1 if c & 2 else -dy1) + (dy2 if c & 4 else -dy2)
        if c == 0:
            ax, ay, bx, by = px, py, px, py
        else:
            if ax * py - ay * px < 0:
                ax, ay = px, py
            if bx * py - by * px > 0:
                bx, by = px, py
    for c in range(8):
        px = X + (dx0 if c & 1 else -dx0) + (dx1 if c & 2 else -dx1) + (dx2 if c & 4 else -dx2)
        py = Y + (dy0 if c & 1 else -dy0) + (dy1 if c & 2 else -dy1) + (dy2 if c & 4 else -dy2)
        if ax * py - ay * px < 0 or bx * py - by * px > 0:
            return True  # no corner is clockwise of all others: the hull surrounds the axis
    if ax * by - ay * bx < 0:
        return True  # the arc from a to b turns more than half a circle
    ta = 1e-9 * (abs(ax) + abs(ay) + abs(bx) + abs(by))
    for j in range(row.shape[0]):
        if row[j] <= dbox:
            continue
        for w in range(n_sub):
            k = j * n_sub + w
            e0x, e0y, e1x, e1y = cut[k, 0], cut[k, 1], cut[k, 2], cut[k, 3]
            if _in_arc(e0x, e0y, ax, ay, e1x, e1y, ta) or _in_arc(ax, ay, e0x, e0y, bx, by, ta):
                return True
    return False


@nrt_free
def _leaf_fold(tri, k0, k1, x0, x1, x2, R, b, psi, half, n_sub, max_distance, row, L, cut):
    """Fold triangles ``k0:k1`` of ``tri`` (moved into band ``b``'s frame, through ``L (1, 3,
    3)``) into the band's readings ``row``."""
    for k in range(k0, k1):
        for v in range(3):
            e0, e1, e2 = tri[k, v, 0] - x0, tri[k, v, 1] - x1, tri[k, v, 2] - x2
            for c in range(3):
                L[0, v, c] = e0 * R[b, 0, c] + e1 * R[b, 1, c] + e2 * R[b, 2, c]
        _triangle_sectors(L, psi, half, n_sub, max_distance, row, cut)


@nrt_free
def _walk_band(M, x0, x1, x2, R, b, psi, half, n_sub, max_distance, row, rays, ch, stack, L, cut):
    """Band ``b``'s exact readings against mesh ``M`` through its BVH, folded into ``row``.

    Depth first, the nearer child first; a box is opened only while it is within range and some
    sensor reading more than its distance has a wedge meeting it (:func:`_disc_may_improve` on
    its bounding sphere; at the leaves, on the oriented box's)."""
    tri, lo, hi, nleaf = M.tri, M.lo, M.hi, M.nleaf
    nt = tri.shape[0]
    first_leaf = nleaf - 1
    md2 = max_distance * max_distance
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
        X = g0 * R[b, 0, 0] + g1 * R[b, 1, 0] + g2 * R[b, 2, 0]
        Y = g0 * R[b, 0, 1] + g1 * R[b, 1, 1] + g2 * R[b, 2, 1]
        if not _disc_may_improve(X, Y, rad * (1 + 1e-12) + 1e-12, math.sqrt(dbox), row, rays, ch):
            continue
        if nd >= first_leaf:
            jl = nd - first_leaf
            # the leaf's oriented box: far tighter than its axis-aligned one, so test again
            ob = _obb_d2(M, jl, x0, x1, x2)
            if ob > md2 or not _leaf_may_improve(M, jl, x0, x1, x2, R, b, ob, row, rays, ch, cut, n_sub):
                continue
            _leaf_fold(
                tri, jl * LEAF, min((jl + 1) * LEAF, nt), x0, x1, x2, R, b, psi, half, n_sub, max_distance, row, L, cut
            )
            continue
        sp = _push_children(lo, hi, nd, x0, x1, x2, stack, sp)


@nrt_kept  # it allocates: explicit, whatever the caller
def mesh_sector_distances(M, p, R, psi, half, max_distance, out):
    """Exact band readings against the mesh (see the module docstring), folded into ``out``:
    :func:`_walk_band` for every band."""
    n_sub = max(1, int(math.ceil(2 * half / math.pi - 1e-12)))
    rays = np.empty((6, psi.shape[0]))
    _sector_rays(psi, half, rays)
    ch = math.cos(min(half, math.pi))
    stack = np.empty(STACK, dtype=np.int64)
    L = np.empty((1, 3, 3))
    cut = np.empty((psi.shape[0] * n_sub, 4))
    _wedge_table(psi, half, n_sub, cut)
    for b in range(p.shape[0]):
        _walk_band(M, p[b, 0], p[b, 1], p[b, 2], R, b, psi, half, n_sub, max_distance, out[b], rays, ch, stack, L, cut)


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
        sp = _push_children(lo, hi, nd, m0, m1, m2, stack, sp)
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
