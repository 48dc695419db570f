"""Compiled obstacle geometry (numba): the twin of :mod:`contarm.world`, packed into arrays.

Packed world (a tuple, :func:`pack_world`):

``kinds (nob,)`` 0 points, 1 sphere, 2 tube; ``index (nob,)`` into the per-kind tables;
spheres: ``sph_r (ns,)``, ``sph_nk (ns,)``, ``sph_times (ns, K)``, ``sph_centers (ns, K, 3)``,
``sph_surf (total, 3)`` with ``sph_surf_off (ns+1,)`` (surface samples about the centre);
tubes: ``tb_a, tb_seg (nseg_total, 3)``, ``tb_len2, tb_cum (.., )``, ``tb_perp, tb_tan (.., 3)``,
``tb_off (nt+1,)``, ``tb_r (nt,)`` (the largest radius of a tube of varying radius), and at the end of
the tuple (``W[37..39]``) ``tb_r0, tb_k (nseg_total,)`` the radius at each segment's start and its
slope, ``tb_var (nt,)`` whether a tube's radius varies;
point sets (clouds, then tube rings): ``ps_pts (total, 3)``, ``ps_off (nset+1,)``, and a uniform
grid per set: ``g_origin (nset, 3)``, ``g_h (nset,)``, ``g_dims (nset, 3)``, ``g_cell_off (nset+1,)``
into ``g_start`` (cell starts, per set ``ncells + 1``), ``g_idx`` (point indices sorted by cell);
``cloud_set (nob,)`` the point-set index of a points obstacle (-1 otherwise); tube segment groups
(``GROUP`` consecutive segments): bounding-sphere centres ``tb_gc``, radii ``tb_gr``, first segments
``tb_gk`` (one past the last at the end) and per-tube group offsets ``tb_goff``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GROUP = 8


def _build_grid(pts: np.ndarray, h: float):
    lo = pts.min(axis=0) - 1e-9
    dims = (np.floor((pts.max(axis=0) - lo) / h) + 1).astype(np.int64)
    ijk = np.floor((pts - lo) / h).astype(np.int64)
    cid = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(cid, kind="stable")
    ncell = int(np.prod(dims))
    start = np.searchsorted(cid[order], np.arange(ncell + 1)).astype(np.int64)
    return lo, dims, start, order.astype(np.int64)


LEAF = 16


def _build_kdtree(pts: np.ndarray):
    """A static KD-tree over ``pts`` as arrays: per node ``lo, hi`` (bounding box), ``left,
    right`` children (-1 at leaves), ``start, stop`` into ``perm`` (the points of a leaf)."""
    perm = np.arange(len(pts))
    lo_l, hi_l, left, right, start, stop = [], [], [], [], [], []

    def build(a, b):
        node = len(lo_l)
        sub = pts[perm[a:b]]
        lo_l.append(sub.min(axis=0))
        hi_l.append(sub.max(axis=0))
        left.append(-1)
        right.append(-1)
        start.append(a)
        stop.append(b)
        if b - a > LEAF:
            ax = int(np.argmax(hi_l[node] - lo_l[node]))
            order = np.argsort(sub[:, ax], kind="stable")
            perm[a:b] = perm[a:b][order]
            mid = (a + b) // 2
            left[node] = build(a, mid)
            right[node] = build(mid, b)
        return node

    import sys

    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10000))
    try:
        build(0, len(pts))
    finally:
        sys.setrecursionlimit(old)
    return (np.array(lo_l), np.array(hi_l), np.array(left, dtype=np.int64), np.array(right, dtype=np.int64),
            np.array(start, dtype=np.int64), np.array(stop, dtype=np.int64), perm.astype(np.int64))  # fmt: skip


def pack_world(obstacles, sensing_range: float):
    from ..world import Points, Sphere, Tube

    kinds, index, cloud_set = [], [], []
    sph, tubes, sets = [], [], []
    for ob in obstacles:
        if isinstance(ob, Points):
            kinds.append(0)
            index.append(len(sets))
            cloud_set.append(len(sets))
            sets.append(ob.points)
        elif isinstance(ob, Sphere):
            kinds.append(1)
            index.append(len(sph))
            cloud_set.append(-1)
            sph.append(ob)
        elif isinstance(ob, Tube):
            kinds.append(2)
            index.append(len(tubes))
            cloud_set.append(-1)
            tubes.append(ob)
        else:
            raise TypeError(f"no compiled geometry for obstacle {type(ob).__name__}")
    for tb in tubes:
        sets.append(tb.rings)
    K = max([len(s.times) for s in sph] + [1])
    ns = len(sph)
    sph_r = np.array([s.radius for s in sph], dtype=np.float64)
    sph_nk = np.array([len(s.times) for s in sph], dtype=np.int64)
    sph_times = np.zeros((ns, K))
    sph_centers = np.zeros((ns, K, 3))
    for i, s in enumerate(sph):
        sph_times[i, : len(s.times)] = s.times
        sph_centers[i, : len(s.times)] = s.centers
    surf = [s._surface for s in sph]
    sph_surf = np.concatenate(surf) if surf else np.zeros((0, 3))
    sph_surf_off = np.concatenate([[0], np.cumsum([len(x) for x in surf])]).astype(np.int64)

    def cat(arrs, width=None):
        if arrs:
            return np.ascontiguousarray(np.concatenate(arrs), dtype=np.float64)
        return np.zeros((0, width)) if width else np.zeros(0)

    tb_a = cat([t._a for t in tubes], 3)
    tb_seg = cat([t._seg for t in tubes], 3)
    tb_len2 = cat([t._seg_len2 for t in tubes])
    tb_cum = cat([t._cum[:-1] for t in tubes])
    tb_tan = cat([t._tan for t in tubes], 3)
    tb_perp = cat([t._perp for t in tubes], 3)
    tb_off = np.concatenate([[0], np.cumsum([len(t._seg) for t in tubes])]).astype(np.int64)
    tb_r = np.array([t.radius for t in tubes], dtype=np.float64)
    # tubes of varying radius: radius at each segment's start, its slope, and which tubes vary
    tb_r0 = cat([t.radii[:-1] for t in tubes])
    tb_k = cat([np.diff(t.radii) / np.sqrt(t._seg_len2) for t in tubes])
    tb_var = np.array([t.varying for t in tubes], dtype=np.bool_)
    # groups of GROUP consecutive segments with bounding spheres, to prune the nearest-segment search
    gc, gr, gk = [], [], []
    for ti, tb in enumerate(tubes):
        for g0 in range(0, len(tb._seg), GROUP):
            g1 = min(g0 + GROUP, len(tb._seg))
            pts = np.concatenate([tb._a[g0:g1], tb._a[g0:g1] + tb._seg[g0:g1]])
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            gc.append(c)
            gr.append(float(np.max(np.linalg.norm(pts - c, axis=1))) * (1 + 1e-12) + 1e-12)
            gk.append(tb_off[ti] + g0)
    tb_gc = np.array(gc, dtype=np.float64).reshape(-1, 3)
    tb_gr = np.array(gr, dtype=np.float64)
    tb_gk = np.array(gk + [int(tb_off[-1])], dtype=np.int64)
    tb_goff = np.concatenate([[0], np.cumsum([-(-len(tb._seg) // GROUP) for tb in tubes])]).astype(np.int64)

    ps_pts = cat(sets, 3)
    ps_off = np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(np.int64)
    g_origin = np.zeros((len(sets), 3))
    g_h = np.zeros(len(sets))
    g_dims = np.zeros((len(sets), 3), dtype=np.int64)
    starts, idxs = [], []
    g_cell_off = [0]
    for i, pts in enumerate(sets):
        ext = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-3)
        h = float(np.clip((np.prod(ext) * 8.0 / len(pts)) ** (1.0 / 3.0), 0.002, max(sensing_range, 0.002)))
        lo, dims, start, order = _build_grid(pts, h)
        g_origin[i], g_h[i], g_dims[i] = lo, h, dims
        starts.append(start + ps_off[i])  # positions in the concatenated g_idx
        idxs.append(order + ps_off[i])
        g_cell_off.append(g_cell_off[-1] + len(start))
    kd_parts = [_build_kdtree(pts) for pts in sets]
    kd_node_off = np.concatenate([[0], np.cumsum([len(k[0]) for k in kd_parts])]).astype(np.int64)
    if kd_parts:
        kd_lo = np.concatenate([k[0] for k in kd_parts])
        kd_hi = np.concatenate([k[1] for k in kd_parts])
        kd_left = np.concatenate(
            [np.where(k[2] >= 0, k[2] + o, -1) for k, o in zip(kd_parts, kd_node_off, strict=False)]
        )
        kd_right = np.concatenate(
            [np.where(k[3] >= 0, k[3] + o, -1) for k, o in zip(kd_parts, kd_node_off, strict=False)]
        )
        kd_start = np.concatenate([k[4] + ps_off[i] for i, k in enumerate(kd_parts)])
        kd_stop = np.concatenate([k[5] + ps_off[i] for i, k in enumerate(kd_parts)])
        kd_perm = np.concatenate([k[6] + ps_off[i] for i, k in enumerate(kd_parts)])
    else:
        kd_lo = kd_hi = np.zeros((0, 3))
        kd_left = kd_right = kd_start = kd_stop = kd_perm = np.zeros(0, dtype=np.int64)
    g_start = np.concatenate(starts).astype(np.int64) if starts else np.zeros(0, dtype=np.int64)
    g_idx = np.concatenate(idxs).astype(np.int64) if idxs else np.zeros(0, dtype=np.int64)
    return (
        np.array(kinds, dtype=np.int64),
        np.array(index, dtype=np.int64),
        sph_r,
        sph_nk,
        sph_times,
        sph_centers,
        sph_surf,
        sph_surf_off,
        tb_a,
        tb_seg,
        tb_len2,
        tb_cum,
        tb_tan,
        tb_perp,
        tb_off,
        tb_r,
        ps_pts,
        ps_off,
        g_origin,
        g_h,
        g_dims,
        np.array(g_cell_off, dtype=np.int64),
        g_start,
        g_idx,
        np.array(cloud_set, dtype=np.int64),
        tb_gc,
        tb_gr,
        tb_gk,
        tb_goff,
        kd_node_off,
        kd_lo,
        kd_hi,
        kd_left,
        kd_right,
        kd_start,
        kd_stop,
        kd_perm,
        tb_r0,
        tb_k,
        tb_var,
    )


@njit(cache=True)
def sphere_center(W, i, t, out):
    times, centers, nk = W[4], W[5], W[3][i]
    if nk == 1 or t <= times[i, 0]:
        out[:] = centers[i, 0]
        return
    if t >= times[i, nk - 1]:
        out[:] = centers[i, nk - 1]
        return
    j = 0
    while times[i, j + 1] <= t:
        j += 1
    for k in range(3):
        slope = (centers[i, j + 1, k] - centers[i, j, k]) / (times[i, j + 1] - times[i, j])
        out[k] = slope * (t - times[i, j]) + centers[i, j, k]


@njit(cache=True)
def sphere_velocity(W, i, t, out):
    times, centers, nk = W[4], W[5], W[3][i]
    out[:] = 0.0
    if nk == 1 or t < times[i, 0] or t >= times[i, nk - 1]:
        return
    j = 0
    while times[i, j + 1] <= t:
        j += 1
    for k in range(3):
        out[k] = (centers[i, j + 1, k] - centers[i, j, k]) / (times[i, j + 1] - times[i, j])


@njit(cache=True)
def kd_nearest(W, st, x0, x1, x2):
    """Nearest point of point set ``st`` to ``x`` through its KD-tree: (distance, point index);
    equally near points go to the lowest index."""
    pts = W[16]
    lo, hi, left, right, start, stop, perm = W[30], W[31], W[32], W[33], W[34], W[35], W[36]
    root = W[29][st]
    stack = np.empty(128, dtype=np.int64)
    sp = 0
    stack[sp] = root
    sp += 1
    best, bi = np.inf, -1
    while sp > 0:
        sp -= 1
        nd = stack[sp]
        # squared distance from x to the node's box
        dd = 0.0
        for k, xk in enumerate((x0, x1, x2)):
            if xk < lo[nd, k]:
                dd += (lo[nd, k] - xk) ** 2
            elif xk > hi[nd, k]:
                dd += (xk - hi[nd, k]) ** 2
        if dd > best:
            continue
        if left[nd] < 0:
            for pp in range(start[nd], stop[nd]):
                qi = perm[pp]
                e0, e1, e2 = x0 - pts[qi, 0], x1 - pts[qi, 1], x2 - pts[qi, 2]
                d = e0 * e0 + e1 * e1 + e2 * e2
                if d < best or (d == best and qi < bi):
                    best, bi = d, qi
            continue
        # visit the nearer child first (push it last)
        a, b = left[nd], right[nd]
        da = 0.0
        db = 0.0
        for k, xk in enumerate((x0, x1, x2)):
            if xk < lo[a, k]:
                da += (lo[a, k] - xk) ** 2
            elif xk > hi[a, k]:
                da += (xk - hi[a, k]) ** 2
            if xk < lo[b, k]:
                db += (lo[b, k] - xk) ** 2
            elif xk > hi[b, k]:
                db += (xk - hi[b, k]) ** 2
        if da <= db:
            stack[sp] = b
            stack[sp + 1] = a
        else:
            stack[sp] = a
            stack[sp + 1] = b
        sp += 2
    return math.sqrt(best), bi


@njit(cache=True)
def obstacle_distance(W, ob, x, t, d_out, n_out):
    """Distance ``d_out (m,)`` and away-direction ``n_out (m, 3)`` of points ``x (m, 3)`` to obstacle ``ob``."""
    kind, i = W[0][ob], W[1][ob]
    m = x.shape[0]
    if kind == 1:
        c = np.empty(3)
        sphere_center(W, i, t, c)
        R = W[2][i]
        for p in range(m):
            v0, v1, v2 = x[p, 0] - c[0], x[p, 1] - c[1], x[p, 2] - c[2]
            r = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            d_out[p] = r - R
            if r > 0:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = v0 / r, v1 / r, v2 / r
            else:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = 0.0, 0.0, 1.0
        return
    if kind == 0:
        st = W[24][ob]
        pts = W[16]
        for p in range(m):
            d, q = kd_nearest(W, st, x[p, 0], x[p, 1], x[p, 2])
            d_out[p] = d
            if d > 0:
                for k in range(3):
                    n_out[p, k] = (x[p, k] - pts[q, k]) / d
            else:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = 0.0, 0.0, 1.0
        return
    # tube
    if W[39][i]:
        tube_varying_distance(W, i, x, d_out, n_out)
        return
    a, seg, len2, tan, perp, off, R = W[8], W[9], W[10], W[12], W[13], W[14], W[15][i]
    k0, k1 = off[i], off[i + 1]
    last = k1 - 1
    gc, gr, gk, goff = W[25], W[26], W[27], W[28]
    ga0, ga1 = goff[i], goff[i + 1]
    hint = k0
    for p in range(m):
        x0, x1, x2 = x[p, 0], x[p, 1], x[p, 2]
        # the previous point's nearest segment first (points usually come in order along the
        # arm), then every group of segments whose bounding sphere could hold a nearer one
        best, bk, braw = np.inf, k0, 0.0
        for g in range(-1, ga1 - ga0):
            if g < 0:
                ka, kb = hint, hint + 1
            else:
                e0, e1, e2 = x0 - gc[ga0 + g, 0], x1 - gc[ga0 + g, 1], x2 - gc[ga0 + g, 2]
                rb = gr[ga0 + g] + math.sqrt(best)
                if e0 * e0 + e1 * e1 + e2 * e2 > rb * rb:
                    continue
                ka, kb = gk[ga0 + g], gk[ga0 + g + 1]
            for k in range(ka, kb):
                r0, r1, r2 = x0 - a[k, 0], x1 - a[k, 1], x2 - a[k, 2]
                raw = (r0 * seg[k, 0] + r1 * seg[k, 1] + r2 * seg[k, 2]) / len2[k]
                w = min(max(raw, 0.0), 1.0)
                e0, e1, e2 = r0 - w * seg[k, 0], r1 - w * seg[k, 1], r2 - w * seg[k, 2]
                d2 = e0 * e0 + e1 * e1 + e2 * e2
                if d2 < best or (d2 == best and k < bk):
                    best, bk, braw = d2, k, raw
        hint = bk
        w = min(max(braw, 0.0), 1.0)
        sl = math.sqrt(len2[bk])
        over = 0.0
        if bk == k0 and braw < 0:
            over = braw * sl
        elif bk == last and braw > 1:
            over = (braw - 1.0) * sl
        v0 = x0 - (a[bk, 0] + w * seg[bk, 0])
        v1 = x1 - (a[bk, 1] + w * seg[bk, 1])
        v2 = x2 - (a[bk, 2] + w * seg[bk, 2])
        rho = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        t0, t1, t2 = tan[bk, 0], tan[bk, 1], tan[bk, 2]
        vt = v0 * t0 + v1 * t1 + v2 * t2
        q0, q1, q2 = v0 - vt * t0, v1 - vt * t1, v2 - vt * t2
        rr = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        if rr > 0:
            e0, e1, e2 = q0 / rr, q1 / rr, q2 / rr
        else:
            e0, e1, e2 = perp[bk, 0], perp[bk, 1], perp[bk, 2]
        if over != 0.0:
            g0 = over * t0 + (rr - R) * e0
            g1 = over * t1 + (rr - R) * e1
            g2 = over * t2 + (rr - R) * e2
            rim = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            d_out[p] = rim
            if rim > 0:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = g0 / rim, g1 / rim, g2 / rim
            else:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = t0, t1, t2
        else:
            gap = R - rho
            d_out[p] = abs(gap)
            if rho > 0:
                a0, a1, a2 = -v0 / rho, -v1 / rho, -v2 / rho
            else:
                a0, a1, a2 = -e0, -e1, -e2
            if gap < 0:
                a0, a1, a2 = -a0, -a1, -a2
            n_out[p, 0], n_out[p, 1], n_out[p, 2] = a0, a1, a2


@njit(cache=True)
def tube_varying_distance(W, i, x, d_out, n_out):
    """:meth:`contarm.world.Tube.distance` for a tube of varying radius (the envelope ``g`` of the
    balls about the centerline, its class docstring): every segment group whose bounding sphere,
    widened by the tube's largest radius, could hold a smaller ``g`` is tried."""
    a, seg, len2, tan, perp, off, rmax = W[8], W[9], W[10], W[12], W[13], W[14], W[15][i]
    r0s, ks = W[37], W[38]
    k0, k1 = off[i], off[i + 1]
    last = k1 - 1
    gc, gr, gk, goff = W[25], W[26], W[27], W[28]
    ga0, ga1 = goff[i], goff[i + 1]
    for p in range(x.shape[0]):
        x0, x1, x2 = x[p, 0], x[p, 1], x[p, 2]
        best, bk = np.inf, k0
        for g in range(ga1 - ga0):
            e0, e1, e2 = x0 - gc[ga0 + g, 0], x1 - gc[ga0 + g, 1], x2 - gc[ga0 + g, 2]
            if math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - gr[ga0 + g] - rmax > best:
                continue
            for k in range(gk[ga0 + g], gk[ga0 + g + 1]):
                L = math.sqrt(len2[k])
                v0, v1, v2 = x0 - a[k, 0], x1 - a[k, 1], x2 - a[k, 2]
                tt = (v0 * seg[k, 0] + v1 * seg[k, 1] + v2 * seg[k, 2]) / L
                rho = math.sqrt(max(v0 * v0 + v1 * v1 + v2 * v2 - tt * tt, 0.0))
                kk = ks[k]
                ss = min(max(tt + kk * rho / math.sqrt(1.0 - kk * kk), 0.0), L)
                gv = math.sqrt((tt - ss) ** 2 + rho * rho) - (r0s[k] + kk * ss)
                if gv < best:
                    best, bk = gv, k
        k = bk
        L = math.sqrt(len2[k])
        kk = ks[k]
        cc = math.sqrt(1.0 - kk * kk)
        t0, t1, t2 = tan[k, 0], tan[k, 1], tan[k, 2]
        v0, v1, v2 = x0 - a[k, 0], x1 - a[k, 1], x2 - a[k, 2]
        tt = v0 * t0 + v1 * t1 + v2 * t2
        q0, q1, q2 = v0 - tt * t0, v1 - tt * t1, v2 - tt * t2
        rr = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        if rr > 0:
            e0, e1, e2 = q0 / rr, q1 / rr, q2 / rr
        else:
            e0, e1, e2 = perp[k, 0], perp[k, 1], perp[k, 2]
        s_un = tt + kk * rr / cc
        start = k == k0 and s_un < 0
        end = k == last and s_un > L
        if start or end:
            r_end = r0s[k] if start else r0s[k] + kk * L
            t_rim = (0.0 if start else L) - kk * r_end
            rho_rim = r_end * cc
            g0 = (tt - t_rim) * t0 + (rr - rho_rim) * e0
            g1 = (tt - t_rim) * t1 + (rr - rho_rim) * e1
            g2 = (tt - t_rim) * t2 + (rr - rho_rim) * e2
            rim = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            d_out[p] = rim
            if rim > 0:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = g0 / rim, g1 / rim, g2 / rim
            else:
                n_out[p, 0], n_out[p, 1], n_out[p, 2] = t0, t1, t2
            continue
        ss = min(max(s_un, 0.0), L)
        w0, w1, w2 = v0 - ss * t0, v1 - ss * t1, v2 - ss * t2
        nv = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if nv > 0:
            w0, w1, w2 = w0 / nv, w1 / nv, w2 / nv
        else:
            w0, w1, w2 = e0, e1, e2
        if best < 0:
            w0, w1, w2 = -w0, -w1, -w2
        d_out[p] = abs(best)
        n_out[p, 0], n_out[p, 1], n_out[p, 2] = w0, w1, w2
