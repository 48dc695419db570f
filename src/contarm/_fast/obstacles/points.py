"""Point sets (clouds; also a tube's wall rings): packer, nearest-point distance, band readings.

Record :class:`PointSets` (all sets of one world concatenated; set ``i`` is rows
``off[i]:off[i+1]`` of ``pts``):

* ``pts (total, 3)``, ``off (nset+1,)``;
* a static KD-tree per set, for the nearest point (distance, clearance, ideal sensing) and the
  band sensors (a walk that drops what cannot lower a reading, :func:`read_sets`):
  ``kd_root (nset,)``, per node ``kd_lo, kd_hi (nnode, 3)`` bounding box, ``kd_left, kd_right``
  children (-1 at leaves), ``kd_start, kd_stop`` into ``kd_perm`` (point indices into ``pts``) and
  ``kd_pts (total, 3)`` (``pts[kd_perm]``: a leaf's points side by side in memory; read through
  ``kd_perm`` they came from all over ``pts``, a cache miss each);
  ``kd_stack (KD_STACK,)`` the search's scratch stack (the search runs without reference counting,
  :mod:`.._jit`, so it may not allocate one; a world is used by one thread at a time) and
  ``kd_stack_d (KD_STACK,)`` the squared box distances of its nodes (:func:`nearest2`);
* ``kd_rays (6, MAX_SENSORS)`` the sensors' centre lines and bounding rays in a band's plane
  (:func:`..wedges.sector_rays`) for the band walk's wedge tests without trigonometry, made for the
  sensor angles and half field kept in ``kd_rays_for (MAX_SENSORS + 2,)`` (``[half, count,
  psi...]``; NaN: none yet) and remade when a call's differ.
"""

from __future__ import annotations

import math
import sys
from collections import namedtuple

import numpy as np
from numba import njit

from .._jit import nrt_free
from ..wedges import MAX_SENSORS, disc_meets_wedges, sector_rays

KIND = 0
NAME = "points"
LEAF = 16
#: the KD-tree search stack: a median-split tree holds at most depth + 1 entries (depth ~ log2(n / LEAF))
KD_STACK = 128
TWO_PI = 2.0 * math.pi
#: the band walk's points whose field membership by the rays is this close (relative to their
#: distance from the axis) to the bound are decided by ``atan2`` instead (:func:`see_rays`)
AMBIGUOUS = 1e-9

PointSets = namedtuple(
    "PointSets",
    "pts off kd_root kd_lo kd_hi kd_left kd_right kd_start kd_stop kd_perm kd_pts kd_stack kd_stack_d kd_rays kd_rays_for",
)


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

    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10000))
    try:
        build(0, len(pts))
    finally:
        sys.setrecursionlimit(old)
    return (np.array(lo_l), np.array(hi_l), np.array(left, dtype=np.int64), np.array(right, dtype=np.int64),
            np.array(start, dtype=np.int64), np.array(stop, dtype=np.int64), perm.astype(np.int64))  # fmt: skip


def pack_sets(sets, sensing_range: float) -> PointSets:
    """Pack a list of ``(k_i, 3)`` point arrays into one :class:`PointSets` record."""
    f64, i64 = np.float64, np.int64
    ns = len(sets)
    off = np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(i64)
    pts = np.ascontiguousarray(np.concatenate(sets), dtype=f64) if ns else np.zeros((0, 3))
    kd = [_build_kdtree(p) for p in sets]
    root = np.concatenate([[0], np.cumsum([len(k[0]) for k in kd])]).astype(i64)
    if ns:
        kd_lo = np.concatenate([k[0] for k in kd])
        kd_hi = np.concatenate([k[1] for k in kd])
        kd_left = np.concatenate([np.where(k[2] >= 0, k[2] + o, -1) for k, o in zip(kd, root, strict=False)])
        kd_right = np.concatenate([np.where(k[3] >= 0, k[3] + o, -1) for k, o in zip(kd, root, strict=False)])
        kd_start = np.concatenate([k[4] + off[i] for i, k in enumerate(kd)])
        kd_stop = np.concatenate([k[5] + off[i] for i, k in enumerate(kd)])
        kd_perm = np.concatenate([k[6] + off[i] for i, k in enumerate(kd)])
    else:
        kd_lo = kd_hi = np.zeros((0, 3))
        kd_left = kd_right = kd_start = kd_stop = kd_perm = np.zeros(0, dtype=i64)
    return PointSets(
        pts=pts, off=off, kd_root=root[:-1].copy() if ns else np.zeros(0, dtype=i64),
        kd_lo=np.ascontiguousarray(kd_lo, dtype=f64), kd_hi=np.ascontiguousarray(kd_hi, dtype=f64),
        kd_left=kd_left.astype(i64), kd_right=kd_right.astype(i64), kd_start=kd_start.astype(i64),
        kd_stop=kd_stop.astype(i64), kd_perm=kd_perm.astype(i64),
        kd_pts=np.ascontiguousarray(pts[kd_perm]), kd_stack=np.zeros(KD_STACK, dtype=i64),
        kd_rays=np.zeros((6, MAX_SENSORS)), kd_rays_for=np.full(MAX_SENSORS + 2, np.nan),
        kd_stack_d=np.zeros(KD_STACK),
    )  # fmt: skip


def pack(obstacles, sensing_range: float) -> PointSets:
    """The ``points`` obstacles of a world, in order: obstacle ``i`` of this kind is set ``i``."""
    return pack_sets([ob.points for ob in obstacles], sensing_range)


@njit(cache=True, inline="always")
def _box_d2(lo, hi, nd, x0, x1, x2):
    dd = 0.0
    if x0 < lo[nd, 0]:
        dd += (lo[nd, 0] - x0) ** 2
    elif x0 > hi[nd, 0]:
        dd += (x0 - hi[nd, 0]) ** 2
    if x1 < lo[nd, 1]:
        dd += (lo[nd, 1] - x1) ** 2
    elif x1 > hi[nd, 1]:
        dd += (x1 - hi[nd, 1]) ** 2
    if x2 < lo[nd, 2]:
        dd += (lo[nd, 2] - x2) ** 2
    elif x2 > hi[nd, 2]:
        dd += (x2 - hi[nd, 2]) ** 2
    return dd


@njit(cache=True, _nrt=False, inline="always")  # (nrt_free, inlined: it runs once per node visited)
def _push_within(lo, hi, left, right, nd, x0, x1, x2, bound, stack, stack_d, sp):
    """The KD walk's step at inner node ``nd``: its children whose boxes lie within the squared
    distance ``bound`` pushed on ``stack`` (with their box distances), the nearer last (popped
    first); returns the new stack size."""
    a, b = left[nd], right[nd]
    da, db = _box_d2(lo, hi, a, x0, x1, x2), _box_d2(lo, hi, b, x0, x1, x2)
    if da > db:
        a, b, da, db = b, a, db, da
    if db <= bound:
        stack[sp], stack_d[sp] = b, db
        sp += 1
    if da <= bound:
        stack[sp], stack_d[sp] = a, da
        sp += 1
    return sp


@nrt_free
def nearest2(W, st, x0, x1, x2, cap2=np.inf):
    """Nearest point of cloud ``st`` to ``x`` through its KD-tree: (squared distance, point index
    into ``W.points.pts``); equally near points go to the lowest index.  With ``cap2``, only points
    at a squared distance ``<= cap2`` are looked for: ``(inf, -1)`` when there is none (then the
    walk drops every node beyond the cap at once)."""
    P = W.points
    pts, lo, hi, left, right = P.kd_pts, P.kd_lo, P.kd_hi, P.kd_left, P.kd_right
    stack, stack_d = P.kd_stack, P.kd_stack_d
    r = P.kd_root[st]
    best, bi = cap2, -1
    d0 = _box_d2(lo, hi, r, x0, x1, x2)
    if d0 > best:
        return np.inf, -1
    sp = 1
    stack[0] = r
    stack_d[0] = d0
    while sp > 0:
        sp -= 1
        if stack_d[sp] > best:  # the node's box distance, kept when it was pushed
            continue
        nd = stack[sp]
        if left[nd] < 0:
            for pp in range(P.kd_start[nd], P.kd_stop[nd]):
                qi = P.kd_perm[pp]
                e0, e1, e2 = x0 - pts[pp, 0], x1 - pts[pp, 1], x2 - pts[pp, 2]
                d = e0 * e0 + e1 * e1 + e2 * e2
                if d < best or (d == best and (bi < 0 or qi < bi)):  # (bi < 0: a point on the cap)
                    best, bi = d, qi
            continue
        sp = _push_within(lo, hi, left, right, nd, x0, x1, x2, best, stack, stack_d, sp)
    if bi < 0:
        return np.inf, -1
    return best, bi


@nrt_free
def nearest_k(W, st, x0, x1, x2, cap2, kmax, d2_out, i_out):
    """The ``kmax`` points of cloud ``st`` nearest to ``x`` within the squared distance ``cap2``,
    nearest first (equal distances: the lower index first), through its KD-tree: their squared
    distances and indices into ``W.points.pts`` in ``d2_out[:n], i_out[:n]`` (``kmax`` long at
    least); returns ``n``."""
    P = W.points
    pts, lo, hi, left, right = P.kd_pts, P.kd_lo, P.kd_hi, P.kd_left, P.kd_right
    stack, stack_d = P.kd_stack, P.kd_stack_d
    r = P.kd_root[st]
    n = 0
    worst = cap2  # the kmax-th distance once n == kmax: nothing farther can enter
    d0 = _box_d2(lo, hi, r, x0, x1, x2)
    if d0 > worst or kmax <= 0:
        return 0
    sp = 1
    stack[0] = r
    stack_d[0] = d0
    while sp > 0:
        sp -= 1
        if stack_d[sp] > worst:
            continue
        nd = stack[sp]
        if left[nd] < 0:
            for pp in range(P.kd_start[nd], P.kd_stop[nd]):
                qi = P.kd_perm[pp]
                e0, e1, e2 = x0 - pts[pp, 0], x1 - pts[pp, 1], x2 - pts[pp, 2]
                d = e0 * e0 + e1 * e1 + e2 * e2
                if d > worst:
                    continue
                # insert (d, qi) in order; the last is dropped when the list is full
                j = n if n < kmax else kmax - 1
                if n == kmax and (d > d2_out[j] or (d == d2_out[j] and qi > i_out[j])):
                    continue
                while j > 0 and (d2_out[j - 1] > d or (d2_out[j - 1] == d and i_out[j - 1] > qi)):
                    d2_out[j] = d2_out[j - 1]
                    i_out[j] = i_out[j - 1]
                    j -= 1
                d2_out[j] = d
                i_out[j] = qi
                if n < kmax:
                    n += 1
                if n == kmax:
                    worst = d2_out[kmax - 1]
            continue
        sp = _push_within(lo, hi, left, right, nd, x0, x1, x2, worst, stack, stack_d, sp)
    return n


@nrt_free
def nearest(W, st, x0, x1, x2):
    """:func:`nearest2` with the distance: (distance, point index)."""
    d2, bi = nearest2(W, st, x0, x1, x2)
    return math.sqrt(d2), bi


@njit(cache=True, _nrt=False, inline="always")  # (nrt_free, inlined: it runs once per node visited)
def _push_children(lo, hi, a, b, stack, sp, x0, x1, x2):
    """Push KD nodes ``a, b`` so that the nearer to ``x`` is popped first; returns the new top."""
    if _box_d2(lo, hi, a, x0, x1, x2) <= _box_d2(lo, hi, b, x0, x1, x2):
        stack[sp] = b
        stack[sp + 1] = a
    else:
        stack[sp] = a
        stack[sp + 1] = b
    return sp + 2


@nrt_free
def distance(W, i, x, t, d_out, n_out):
    """Distances ``d_out (m,)`` and away-directions ``n_out (m, 3)`` of ``x (m, 3)`` to set ``i``."""
    P = W.points
    pts = P.pts
    for p in range(x.shape[0]):
        d, q = nearest(W, i, x[p, 0], x[p, 1], x[p, 2])
        d_out[p] = d
        if d > 0:
            for k in range(3):
                n_out[p, k] = (x[p, k] - pts[q, k]) / d
        else:
            n_out[p, 0], n_out[p, 1], n_out[p, 2] = 0.0, 0.0, 1.0


@nrt_free
def distance_within(W, i, x, t, cap, d_out, n_out):
    """:func:`distance` up to ``cap``: a point with no point of the set within ``cap`` gets ``inf``
    (and the direction ``(0, 0, 1)``); the others their exact distance and direction."""
    P = W.points
    pts = P.pts
    c = cap * (1.0 + 1e-12)  # (every point within cap is looked for, whatever sqrt's rounding)
    cap2 = c * c
    for p in range(x.shape[0]):
        d2, q = nearest2(W, i, x[p, 0], x[p, 1], x[p, 2], cap2)
        d = math.sqrt(d2)
        d_out[p] = d
        if 0 < d < np.inf:
            for k in range(3):
                n_out[p, k] = (x[p, k] - pts[q, k]) / d
        else:
            n_out[p, 0], n_out[p, 1], n_out[p, 2] = 0.0, 0.0, 1.0


@nrt_free
def see(out, b, T, p0, p1, p2, x0, x1, x2, r2, psi, half):
    """Point ``x`` as band ``b`` (frame ``T[b]``, centre ``p``) sees it: lowers ``out[b, j]`` of
    every sensor ``j`` whose field holds it, when within the range (``r2`` its square)."""
    v0, v1, v2 = x0 - p0, x1 - p1, x2 - p2
    dd = v0 * v0 + v1 * v1 + v2 * v2
    if dd > r2:
        return
    dist = math.sqrt(dd)
    lx = v0 * T[b, 0, 0] + v1 * T[b, 1, 0] + v2 * T[b, 2, 0]
    ly = v0 * T[b, 0, 1] + v1 * T[b, 1, 1] + v2 * T[b, 2, 1]
    az = math.atan2(ly, lx)
    ns = psi.shape[0]
    if abs(half * ns - math.pi) < 1e-12:
        # the sectors tile the circle: only the nearest centre line and its neighbours can hold az
        j0 = int(round(az * ns / TWO_PI))
        for dj in range(-1, 2):
            j = (j0 + dj) % ns
            delta = abs((az - psi[j] + math.pi) % TWO_PI - math.pi)
            if delta <= half + 1e-12 and dist < out[b, j]:
                out[b, j] = dist
        return
    for j in range(ns):
        delta = abs((az - psi[j] + math.pi) % TWO_PI - math.pi)
        if delta <= half + 1e-12 and dist < out[b, j]:
            out[b, j] = dist


@nrt_free
def see_rays(out, b, T, p0, p1, p2, x0, x1, x2, r2, psi, half, rays, cth):
    """:func:`see` with the sensors' centre lines ``rays`` (:func:`..wedges.sector_rays`) and
    ``cth`` the cosine of ``half + 1e-12`` (``-2``: a field of a whole turn): a point is in a
    sensor's field when its direction's projection on the centre line is at least ``cth`` of its
    length (no trigonometry).  Where that decides nothing for certain -- the projection within
    ``AMBIGUOUS`` of its length from the bound, where the cosine's rounding could decide otherwise
    than :func:`see`'s angle (very narrow fields, fields of nearly a whole turn, points on a
    field's edge) -- and for a point on the band's axis (whose azimuth is ``atan2``'s), the point
    goes to :func:`see`: the two give the same readings."""
    v0, v1, v2 = x0 - p0, x1 - p1, x2 - p2
    dd = v0 * v0 + v1 * v1 + v2 * v2
    if dd > r2:
        return
    lx = v0 * T[b, 0, 0] + v1 * T[b, 1, 0] + v2 * T[b, 2, 0]
    ly = v0 * T[b, 0, 1] + v1 * T[b, 1, 1] + v2 * T[b, 2, 1]
    rho2 = lx * lx + ly * ly
    if not rho2 > 0.0:
        see(out, b, T, p0, p1, p2, x0, x1, x2, r2, psi, half)
        return
    dist = math.sqrt(dd)
    rho = math.sqrt(rho2)
    rc = rho * cth
    tol = AMBIGUOUS * rho
    for j in range(psi.shape[0]):
        if dist < out[b, j]:
            g = lx * rays[0, j] + ly * rays[1, j] - rc
            if abs(g) <= tol and cth > -2.0:
                # (the sensors decided before j are decided alike by see, which lowers by min)
                see(out, b, T, p0, p1, p2, x0, x1, x2, r2, psi, half)
                return
            if g >= 0.0:
                out[b, j] = dist


@nrt_free
def _rays_for(P, psi, half):
    """Whether ``P.kd_rays`` holds the rays of ``psi, half`` (made now when it did not); False
    when there are more sensors than it holds."""
    ns = psi.shape[0]
    if ns > MAX_SENSORS:
        return False
    key = P.kd_rays_for
    same = key[0] == half and key[1] == ns
    if same:
        for j in range(ns):
            if key[2 + j] != psi[j]:
                same = False
                break
    if not same:
        sector_rays(psi, half, P.kd_rays)
        key[0], key[1] = half, ns
        for j in range(ns):
            key[2 + j] = psi[j]
    return True


@nrt_free
def read_bands(W, T, t, rng, psi, half, out):
    """The band readings of the point clouds (:func:`read_sets`)."""
    read_sets(W.points, T, t, rng, psi, half, out)


@nrt_free
def read_sets(P, T, t, rng, psi, half, out):
    """Lower the band readings ``out (nb, nsens)`` by every point of every set that can lower
    them: a walk of each set's KD-tree per band, nearer child first, that drops a node when its
    box is beyond the range or when no sensor whose field its bounding sphere meets reads more
    than the box's distance (:func:`_box_meets_wedges` by the sensors' rays; :func:`_may_lower` with
    ``atan2`` when there are more sensors than the rays' table holds): exact, every point it skips
    would have left the readings as they are."""
    pts, lo, hi, left, right = P.kd_pts, P.kd_lo, P.kd_hi, P.kd_left, P.kd_right
    start, stop, root, off, stack, rays = P.kd_start, P.kd_stop, P.kd_root, P.off, P.kd_stack, P.kd_rays
    fast = _rays_for(P, psi, half)  # the wedge tests by the rays (no trigonometry per node or point)
    r2 = rng * rng
    ch = math.cos(min(half, math.pi))
    cth = math.cos(half + 1e-12) if half + 1e-12 < math.pi else -2.0
    for b in range(T.shape[0]):
        p0, p1, p2 = T[b, 0, 3], T[b, 1, 3], T[b, 2, 3]
        for st in range(off.shape[0] - 1):
            if off[st + 1] == off[st]:
                continue
            sp = 1
            stack[0] = root[st]
            while sp > 0:
                sp -= 1
                nd = stack[sp]
                lb2 = _box_d2(lo, hi, nd, p0, p1, p2)
                if lb2 > r2:
                    continue
                if fast:
                    if not _box_meets_wedges(out, b, T, p0, p1, p2, lo, hi, nd, math.sqrt(lb2), rays, ch):
                        continue
                elif not _may_lower(out, b, T, p0, p1, p2, lo, hi, nd, math.sqrt(lb2), psi, half):
                    continue
                if left[nd] < 0:
                    for pp in range(start[nd], stop[nd]):
                        if fast:
                            see_rays(out, b, T, p0, p1, p2, pts[pp, 0], pts[pp, 1], pts[pp, 2], r2, psi, half, rays,
                                     cth)  # fmt: skip
                        else:
                            see(out, b, T, p0, p1, p2, pts[pp, 0], pts[pp, 1], pts[pp, 2], r2, psi, half)
                    continue
                sp = _push_children(lo, hi, left[nd], right[nd], stack, sp, p0, p1, p2)


@njit(cache=True, _nrt=False, inline="always")  # (nrt_free, inlined: it runs once per node visited)
def _node_disc(T, b, p0, p1, p2, lo, hi, nd):
    """KD node ``nd``'s bounding sphere (about its box) seen along band ``b``'s axis: its centre
    ``(lx, ly)`` in the band's x-y plane, about the band centre ``p``, and its radius."""
    c0 = 0.5 * (lo[nd, 0] + hi[nd, 0]) - p0
    c1 = 0.5 * (lo[nd, 1] + hi[nd, 1]) - p1
    c2 = 0.5 * (lo[nd, 2] + hi[nd, 2]) - p2
    e0, e1, e2 = hi[nd, 0] - lo[nd, 0], hi[nd, 1] - lo[nd, 1], hi[nd, 2] - lo[nd, 2]
    lx = c0 * T[b, 0, 0] + c1 * T[b, 1, 0] + c2 * T[b, 2, 0]
    ly = c0 * T[b, 0, 1] + c1 * T[b, 1, 1] + c2 * T[b, 2, 1]
    return lx, ly, 0.5 * math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@nrt_free
def _box_meets_wedges(out, b, T, p0, p1, p2, lo, hi, nd, lb, rays, ch):
    """:func:`_may_lower` by the wedges' rays (:func:`..wedges.disc_meets_wedges` on the box's
    bounding sphere, its radius widened by a relative 1e-12: a prune never drops a point the exact
    test would keep)."""
    lx, ly, rad = _node_disc(T, b, p0, p1, p2, lo, hi, nd)
    return disc_meets_wedges(lx, ly, rad * (1.0 + 1e-12) + 1e-12, lb, out[b], rays, ch)


@nrt_free
def _may_lower(out, b, T, p0, p1, p2, lo, hi, nd, lb, psi, half):
    """Whether a point of KD node ``nd`` (box ``lo[nd], hi[nd]``, at distance ``>= lb`` from the
    band centre ``p``) can lower a reading of band ``b``: some sensor reads more than ``lb`` and
    its field (azimuths within ``half`` of ``psi[j]`` in the band's x-y plane) meets the box's
    bounding sphere, whose projection on that plane is a disc of the same radius."""
    lx, ly, rad = _node_disc(T, b, p0, p1, p2, lo, hi, nd)
    rho = math.sqrt(lx * lx + ly * ly)
    ns = psi.shape[0]
    if rho <= rad * (1.0 + 1e-9) + 1e-12:  # the disc holds the axis: every azimuth
        for j in range(ns):
            if out[b, j] > lb:
                return True
        return False
    w = math.asin(min(rad / rho, 1.0)) + half + 1e-9
    az = math.atan2(ly, lx)
    for j in range(ns):
        if out[b, j] > lb and abs((az - psi[j] + math.pi) % TWO_PI - math.pi) <= w:
            return True
    return False


@nrt_free
def velocity(W, i, t, out):
    out[:] = 0.0


@nrt_free
def chord_bounds(W, i, XA, XB, t, out):
    """No cheap bound over a segment for a point set: -inf."""
    out[:] = -np.inf
