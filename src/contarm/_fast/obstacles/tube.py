"""Tubes (a centerline polyline and an inner radius): packer, distance to the swept wall, band
readings of the wall rings.

Record :class:`Tubes` (tube ``i`` owns segments ``off[i]:off[i+1]``):

* ``a, seg (nseg, 3)`` segment starts and vectors, ``len2 (nseg,)`` squared lengths, ``tan, perp
  (nseg, 3)`` unit tangents and a fixed unit perpendicular, ``off (n+1,)``, ``radius (n,)`` (the
  largest radius of a tube of varying radius);
* tubes of varying radius: ``r0, slope (nseg,)`` the radius at each segment's start and its rate
  of change along the segment, ``varying (n,)`` whether a tube's radius varies;
* groups of ``GROUP`` consecutive segments, to prune the nearest-segment searches: bounding
  spheres, centres ``gc (ng, 3)`` and radii ``gr (ng,)`` (tubes of varying radius), and bounding
  capsules (:func:`nearest_segment`: along a bend a capsule holds its group within the group's
  sagitta, a sphere only within half its length) from ``ga (ng, 3)`` along ``gv (ng, 3)``
  (squared length ``gl2 (ng,)``) with radius ``gcr (ng,)``; first segments ``gk (ng+1,)`` (one
  past the last at the end), per-tube group offsets ``goff (n+1,)``;
* ``rings``: the wall-ring points the sensors see, a :class:`.points.PointSets` (set ``i`` is
  tube ``i``'s rings).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .._jit import nrt_free
from . import points

KIND = 2
NAME = "tube"
GROUP = 8

Tubes = namedtuple("Tubes", "a seg len2 tan perp off radius r0 slope varying gc gr ga gv gl2 gcr gk goff rings")


def _capsule(verts: np.ndarray):
    """The capsule about a polyline of vertices ``verts (k, 3)``: the segment from the first vertex
    to the last (start, vector, squared length) and a radius that holds every vertex (then the
    whole polyline: the distance to a segment is convex), widened for rounding."""
    a0, v = verts[0], verts[-1] - verts[0]
    l2 = float(v @ v)
    w = np.clip((verts - a0) @ v / l2, 0.0, 1.0) if l2 > 0 else np.zeros(len(verts))
    r = float(np.max(np.linalg.norm(verts - a0 - w[:, None] * v, axis=1)))
    return a0, v, l2, r * (1 + 1e-12) + 1e-12


def pack(obstacles, sensing_range: float) -> Tubes:
    def cat(arrs, width):
        if arrs:
            return np.ascontiguousarray(np.concatenate(arrs), dtype=np.float64)
        return np.zeros((0, width)) if width else np.zeros(0)

    off = np.concatenate([[0], np.cumsum([len(t._seg) for t in obstacles])]).astype(np.int64)
    gc, gr, gk, caps = [], [], [], []
    for ti, tb in enumerate(obstacles):
        for g0 in range(0, len(tb._seg), GROUP):
            g1 = min(g0 + GROUP, len(tb._seg))
            pts = np.concatenate([tb._a[g0:g1], tb._a[g0:g1] + tb._seg[g0:g1]])
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            gc.append(c)
            gr.append(float(np.max(np.linalg.norm(pts - c, axis=1))) * (1 + 1e-12) + 1e-12)
            caps.append(_capsule(np.concatenate([tb._a[g0:g1], tb._a[g1 - 1 : g1] + tb._seg[g1 - 1 : g1]])))
            gk.append(off[ti] + g0)
    return Tubes(
        a=cat([t._a for t in obstacles], 3),
        seg=cat([t._seg for t in obstacles], 3),
        len2=cat([t._seg_len2 for t in obstacles], 0),
        tan=cat([t._tan for t in obstacles], 3),
        perp=cat([t._perp for t in obstacles], 3),
        off=off,
        radius=np.array([t.radius for t in obstacles], dtype=np.float64),
        r0=cat([t.radii[:-1] for t in obstacles], 0),
        slope=cat([np.diff(t.radii) / np.sqrt(t._seg_len2) for t in obstacles], 0),
        varying=np.array([t.varying for t in obstacles], dtype=np.bool_),
        gc=np.array(gc, dtype=np.float64).reshape(-1, 3),
        gr=np.array(gr, dtype=np.float64),
        ga=np.array([c[0] for c in caps], dtype=np.float64).reshape(-1, 3),
        gv=np.array([c[1] for c in caps], dtype=np.float64).reshape(-1, 3),
        gl2=np.array([c[2] for c in caps], dtype=np.float64),
        gcr=np.array([c[3] for c in caps], dtype=np.float64),
        gk=np.array(gk + [int(off[-1])], dtype=np.int64),
        goff=np.concatenate([[0], np.cumsum([-(-len(t._seg) // GROUP) for t in obstacles])]).astype(np.int64),
        rings=points.pack_sets([t.rings for t in obstacles], sensing_range),
    )


@nrt_free
def nearest_segment(W, i, x0, x1, x2, hint):
    """The segment of tube ``i`` nearest to ``x``: ``(squared distance, segment, raw projection
    parameter)``; the first of equally near ones.  Segment ``hint`` and its neighbours are tried
    first (points usually come in order along the arm), then every group of segments whose bounding capsule could hold a
    nearer one."""
    U = W.tube
    a, seg, len2, ga, gv, gl2, gcr, gk = U.a, U.seg, U.len2, U.ga, U.gv, U.gl2, U.gcr, U.gk
    k0 = U.off[i]
    ga0, ga1 = U.goff[i], U.goff[i + 1]
    best, bk, braw = np.inf, k0, 0.0
    sb = np.inf  # sqrt(best)
    for g in range(-1, ga1 - ga0):
        if g < 0:  # the hint and its neighbours first: a near best prunes every group but one
            ka, kb = max(hint - 1, k0), min(hint + 2, U.off[i + 1])
        else:
            gg = ga0 + g
            r0, r1, r2 = x0 - ga[gg, 0], x1 - ga[gg, 1], x2 - ga[gg, 2]
            w = (r0 * gv[gg, 0] + r1 * gv[gg, 1] + r2 * gv[gg, 2]) / gl2[gg] if gl2[gg] > 0 else 0.0
            w = min(max(w, 0.0), 1.0)
            e0, e1, e2 = r0 - w * gv[gg, 0], r1 - w * gv[gg, 1], r2 - w * gv[gg, 2]
            rb = gcr[gg] + sb
            if e0 * e0 + e1 * e1 + e2 * e2 > rb * rb:
                continue
            ka, kb = gk[gg], gk[gg + 1]
        for k in range(ka, kb):
            r0, r1, r2 = x0 - a[k, 0], x1 - a[k, 1], x2 - a[k, 2]
            raw = (r0 * seg[k, 0] + r1 * seg[k, 1] + r2 * seg[k, 2]) / len2[k]
            w = min(max(raw, 0.0), 1.0)
            e0, e1, e2 = r0 - w * seg[k, 0], r1 - w * seg[k, 1], r2 - w * seg[k, 2]
            d2 = e0 * e0 + e1 * e1 + e2 * e2
            if d2 < best or (d2 == best and k < bk):
                best, bk, braw = d2, k, raw
        sb = math.sqrt(best)
    return best, bk, braw


@nrt_free
def distance(W, i, x, t, d_out, n_out):
    """Unsigned distances ``d_out (m,)`` of ``x (m, 3)`` to the wall of tube ``i`` (to the rim
    circle beyond an open end) and away-directions ``n_out (m, 3)``."""
    U = W.tube
    if U.varying[i]:
        varying_distance(W, i, x, d_out, n_out)
        return
    a, seg, len2, tan, perp, R = U.a, U.seg, U.len2, U.tan, U.perp, U.radius[i]
    k0, k1 = U.off[i], U.off[i + 1]
    last = k1 - 1
    hint = k0
    for p in range(x.shape[0]):
        x0, x1, x2 = x[p, 0], x[p, 1], x[p, 2]
        best, bk, braw = nearest_segment(W, i, x0, x1, x2, hint)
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


@nrt_free
def read_bands(W, T, t, rng, psi, half, out):
    """The sensors see the wall rings (the paper's model), not the swept wall."""
    points.read_sets(W.tube.rings, T, t, rng, psi, half, out)


@nrt_free
def velocity(W, i, t, out):
    out[:] = 0.0


@njit(cache=True, inline="always")
def _seg_dist(W, k, x0, x1, x2):
    U = W.tube
    a, seg = U.a, U.seg
    r0, r1, r2 = x0 - a[k, 0], x1 - a[k, 1], x2 - a[k, 2]
    w = min(max((r0 * seg[k, 0] + r1 * seg[k, 1] + r2 * seg[k, 2]) / U.len2[k], 0.0), 1.0)
    e0, e1, e2 = r0 - w * seg[k, 0], r1 - w * seg[k, 1], r2 - w * seg[k, 2]
    return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@njit(cache=True, _nrt=False, inline="always")  # (nrt_free, inlined: twice per chord)
def _descend(W, i, x0, x1, x2, k):
    """From segment ``k`` of tube ``i``, the neighbour nearer to ``x`` as long as there is one: the
    segment nearest to ``x`` along the centerline from ``k`` (a local minimum; the chord bound is
    valid with any segment, and tight with the nearest)."""
    k0, k1 = W.tube.off[i], W.tube.off[i + 1]
    d = _seg_dist(W, k, x0, x1, x2)
    while k + 1 < k1:
        e = _seg_dist(W, k + 1, x0, x1, x2)
        if e >= d:
            break
        k, d = k + 1, e
    while k - 1 >= k0:
        e = _seg_dist(W, k - 1, x0, x1, x2)
        if e >= d:
            break
        k, d = k - 1, e
    return k


@nrt_free
def chord_bounds(W, i, XA, XB, t, out):
    """``out[j]``: a lower bound of the distance to the wall of tube ``i`` over the straight
    segment from ``XA[j]`` to ``XB[j]``, or -inf.

    Inside the tube and in front of both end planes the distance is ``R - min_k dist_k``
    (``dist_k`` the distance to centerline segment ``k``).  Cut the chord into pieces and give each
    piece one centerline segment ``k``: on that piece the distance is at least ``R - dist_k``, and
    ``dist_k`` is convex, so along the piece ``R - dist_k`` is concave and smallest at an end.  The
    pieces: the centerline segments from the one nearest to the chord's start to the one nearest to
    its end (each found by :func:`_descend` from the previous chord's end segment: a local minimum
    along the centerline, which on a hairpin can stop on the wrong leg — a looser bound, never an
    invalid one), each on the stretch of the chord between the projections of its two vertices (any cut
    and any choice is a valid bound; this one follows the centerline, so that it stays tight along
    a bend).  The bound is the smallest of the pieces' end values when positive (then the whole
    segment is inside) and both ends are in front of both end planes (linear along it)."""
    U = W.tube
    if U.varying[i]:  # no bound for a varying radius (always safe)
        for j in range(XA.shape[0]):
            out[j] = -np.inf
        return
    k0, last = U.off[i], U.off[i + 1] - 1
    a, seg, tan, R = U.a, U.seg, U.tan, U.radius[i]
    hint = k0
    for j in range(XA.shape[0]):
        out[j] = -np.inf
        ok = True
        for e in range(2):
            if e == 0:
                x0, x1, x2 = XA[j, 0], XA[j, 1], XA[j, 2]
            else:
                x0, x1, x2 = XB[j, 0], XB[j, 1], XB[j, 2]
            e_in = (x0 - a[k0, 0]) * tan[k0, 0] + (x1 - a[k0, 1]) * tan[k0, 1] + (x2 - a[k0, 2]) * tan[k0, 2]
            e_out = (
                (a[last, 0] + seg[last, 0] - x0) * tan[last, 0]
                + (a[last, 1] + seg[last, 1] - x1) * tan[last, 1]
                + (a[last, 2] + seg[last, 2] - x2) * tan[last, 2]
            )
            if e_in <= 0.0 or e_out <= 0.0:
                ok = False
        if not ok:
            continue
        A0, A1, A2 = XA[j, 0], XA[j, 1], XA[j, 2]
        d0, d1, d2 = XB[j, 0] - A0, XB[j, 1] - A1, XB[j, 2] - A2
        dd = d0 * d0 + d1 * d1 + d2 * d2
        ka = _descend(W, i, A0, A1, A2, hint)
        kb = _descend(W, i, XB[j, 0], XB[j, 1], XB[j, 2], ka)
        hint = kb
        step = 1 if kb >= ka else -1
        worst = 0.0
        u0 = 0.0
        k = ka
        while True:
            if k == kb or dd == 0.0:
                u1 = 1.0
            else:  # the vertex between segment k and the next toward kb, projected on the chord
                v = k + 1 if step > 0 else k
                u1 = ((a[v, 0] - A0) * d0 + (a[v, 1] - A1) * d1 + (a[v, 2] - A2) * d2) / dd
                u1 = min(max(u1, u0), 1.0)
            da = _seg_dist(W, k, A0 + u0 * d0, A1 + u0 * d1, A2 + u0 * d2)
            if u1 >= 1.0:
                db = _seg_dist(W, k, XB[j, 0], XB[j, 1], XB[j, 2])
            else:
                db = _seg_dist(W, k, A0 + u1 * d0, A1 + u1 * d1, A2 + u1 * d2)
            worst = max(worst, da, db)
            if k == kb or u1 >= 1.0:
                break
            u0 = u1
            k += step
        lb = R - worst
        if lb > 0.0:
            out[j] = lb


@nrt_free
def varying_distance(W, i, x, d_out, n_out):
    """:meth:`contarm.world.Tube.distance` for a tube of varying radius (the envelope ``g`` of the
    balls about the centerline, its class docstring): every segment group whose bounding sphere,
    widened by the tube's largest radius, could hold a smaller ``g`` is tried."""
    U = W.tube
    a, seg, len2, tan, perp, off, rmax = U.a, U.seg, U.len2, U.tan, U.perp, U.off, U.radius[i]
    r0s, ks = U.r0, U.slope
    k0, k1 = off[i], off[i + 1]
    last = k1 - 1
    gc, gr, gk, goff = U.gc, U.gr, U.gk, U.goff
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
