"""Compiled sensing, clearance and control step (numba): the twin of :mod:`contarm.sensing`,
:func:`contarm.world.clearance` and :meth:`contarm.planning.Planner.step`, written to mirror them
operation for operation so that the two paths give the same trajectories.

The kernels take records (namedtuples, read by field name; see :mod:`.records`): the arm
(:class:`.kinematics.PackedArm`), the world (:class:`.obstacles.World`), :class:`.records.Sensing`,
:class:`.records.Controller`, :class:`.records.Attractors` and the state kept between steps,
:class:`.records.State`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from . import obstacles as ob_
from ._jit import nrt_free, nrt_kept
from .kinematics import base_frames_into, kinematics, kinematics_into, point, positions, positions_into
from .laws import PROMOTE_TOL, saturate_limits  # noqa: F401 (PROMOTE_TOL: a test reads it here)
from .qp import damper_least, qp_law_into, tip_distance_behind
from .scratch import carve, sizes

TWO_PI = 2.0 * math.pi
ACC = 5e-5  # contarm.world._clearance.ACCURACY
RANGE_SLACK = 1e-9  # contarm.sensing._bands.RANGE_SLACK


@njit(cache=True)
def _positions(q, s, A):
    out = np.empty((s.shape[0], 3))
    positions(q, s, A, out)
    return out


@njit(cache=True)
def _attr_dist(q, s, A, c):
    x = _positions(q, s, A)
    d = np.empty(s.shape[0])
    for i in range(s.shape[0]):
        d[i] = math.sqrt((x[i, 0] - c[0]) ** 2 + (x[i, 1] - c[1]) ** 2 + (x[i, 2] - c[2]) ** 2)
    return d


@njit(cache=True)
def _grid_weights(npts):
    """The ``npts`` points of a bracket's grid as fractions of it (``np.linspace(0, 1, npts)``)."""
    w = np.empty(npts)
    dw = 1.0 / (npts - 1)
    for i in range(npts):
        w[i] = i * dw
    w[npts - 1] = 1.0
    return w


@njit(cache=True)
def _refine_attractor(q, A, lo, hi, c, npts=9, rounds=4):
    """contarm.world.grid_refine (9 points, 4 rounds, no branch and bound) on the distance of the
    arm to the attractor centre ``c``, in each bracket ``[lo_k, hi_k]``: ``(best_x, best_f)``."""
    k = lo.shape[0]
    a, b = lo.copy(), hi.copy()
    best_x = np.zeros(k)
    best_f = np.full(k, np.inf)
    w = _grid_weights(npts)
    x = np.empty(k * npts)
    for _ in range(rounds):
        for rr in range(k):
            for i in range(npts):
                x[rr * npts + i] = a[rr] + (b[rr] - a[rr]) * w[i]
        f = _attr_dist(q, x, A, c)
        for rr in range(k):
            j = 0
            for i in range(1, npts):
                if f[rr * npts + i] < f[rr * npts + j]:
                    j = i
            if f[rr * npts + j] < best_f[rr]:
                best_f[rr] = f[rr * npts + j]
                best_x[rr] = x[rr * npts + j]
            step = (b[rr] - a[rr]) / (npts - 1)
            a[rr] = max(a[rr], best_x[rr] - step)
            b[rr] = min(b[rr], best_x[rr] + step)
    return best_x, best_f


@njit(cache=True)
def _refine_within(q, A, W, ob, t, lo, hi, first, npts=9, rounds=4):
    """contarm.world.grid_refine (9 points, 4 rounds, no branch and bound) on the distance to
    obstacle ``ob`` of the world ``W``, in each bracket ``[lo_k, hi_k]``, each bracket's
    points searched only up to the best value it has so far (its first round: up to ``first[k]``,
    the value of the sample the bracket is centred on, which its grid holds): a point beyond it
    could not become the bracket's best, and a point set's search stops there.  The same
    ``(best_x, best_f)`` as uncapped searches would give: every value at or below a bracket's cap is exact,
    so each round's first smallest value is the same whenever it is below the best so far, and
    when it is not the best is kept either way.  (The first cap is widened by 1e-9 of itself and
    1e-12 m, for the sample recomputed at an abscissa an ulp away; a first round whose points all
    lie beyond it is evaluated again without a cap, which happens only for such rounding.)"""
    k = lo.shape[0]
    a, b = lo.copy(), hi.copy()
    best_x = np.zeros(k)
    best_f = np.full(k, np.inf)
    w = _grid_weights(npts)
    xs = np.empty(npts)
    f = np.empty(npts)
    nn = np.empty((npts, 3))
    for rr in range(k):
        for rd in range(rounds):
            for i in range(npts):
                xs[i] = a[rr] + (b[rr] - a[rr]) * w[i]
            x = _positions(q, xs, A)
            cap = best_f[rr] if rd > 0 else first[rr] * (1.0 + 1e-9) + 1e-12
            ob_.distance_within(W, ob, x, t, cap, f, nn)
            j = 0
            for i in range(1, npts):
                if f[i] < f[j]:
                    j = i
            if rd == 0 and f[j] == np.inf:  # (rounding only: see the docstring)
                ob_.distance(W, ob, x, t, f, nn)
                j = 0
                for i in range(1, npts):
                    if f[i] < f[j]:
                        j = i
            if f[j] < best_f[rr]:
                best_f[rr] = f[j]
                best_x[rr] = xs[j]
            step = (b[rr] - a[rr]) / (npts - 1)
            a[rr] = max(a[rr], best_x[rr] - step)
            b[rr] = min(b[rr], best_x[rr] + step)
    return best_x, best_f


@njit(cache=True)
def _linspace(stop, num):
    out = np.empty(num)
    step = stop / (num - 1)
    for i in range(num):
        out[i] = i * step
    out[num - 1] = stop
    return out


#: intervals per section of the clearance's first grid (the guarantee does not depend on it)
COARSE = 8


@nrt_free
def _eval_batch(A, W, t, P, La, aa, ba, s, k, X, D, N, f, fo):
    """``f[:k]`` the distance of the arm points ``X[:k]`` at ``s[:k]`` to the nearest obstacle,
    ``fo[:k]`` which obstacle (the lowest index among equally near ones)."""
    for j in range(k):
        X[j, 0], X[j, 1], X[j, 2] = point(A, P, La, aa, ba, s[j])
    for ob in range(W.kind.shape[0]):
        ob_.distance(W, ob, X[:k], t, D[:k], N[:k])
        for j in range(k):
            if ob == 0 or D[j] < f[j]:
                f[j] = D[j]
                fo[j] = ob


@nrt_free
def _prune(W, t, ia, ib, fa, fb, xa, xb, isec, c0, c, Ls, kap, thr, cb, cbo):
    """Keep, of the candidate intervals ``c0:c`` (moved down to ``0:``), those whose lower bound
    is below ``thr``: the 1-Lipschitz bound was checked when they were made; here the obstacles'
    bounds over each interval's chord less the arc's sagitta ``kappa h^2 / 8`` (closed-form model,
    ``kappa h <= pi``), one batch per obstacle.  Returns how many are kept."""
    k = c - c0
    cb[:k] = np.inf
    for ob in range(W.kind.shape[0]):
        ob_.chord_bounds(W, ob, xa[c0:c], xb[c0:c], t, cbo[:k])
        for j in range(k):
            if cbo[j] < cb[j]:
                cb[j] = cbo[j]
    n = 0
    for j in range(k):
        r = c0 + j
        i = isec[r]
        h = Ls[i] * (ib[r] - ia[r])
        if kap[i] >= 0.0 and kap[i] * h <= math.pi and cb[j] - 0.125 * kap[i] * h * h >= thr:
            continue
        ia[n], ib[n], fa[n], fb[n], isec[n] = ia[r], ib[r], fa[r], fb[r], i
        for e in range(3):
            xa[n, e], xb[n, e] = xa[r, e], xb[r, e]
        n += 1
    return n


@njit(cache=True)
def clearance(q, t, A, W, samples_per_section, hint):
    """contarm.world.clearance, guaranteed within ``ACC`` of the true minimum: returns
    ``(value, s, obstacle)``.

    Branch and bound on the arc parameter.  The distance ``f`` to the obstacles is 1-Lipschitz in
    space and a section's neutral axis has arc length ``L`` per unit of ``s`` (``L`` its current
    length, exact for the closed-form model; the largest section length for the modal series), so
    on an interval ``h`` metres of arc long it cannot dip below ``(f_a + f_b - h) / 2``.  For the
    closed-form model the section is a circular arc of curvature ``kappa = phi / L``, which stays
    within ``kappa h^2 / 8`` (its sagitta) of the chord between the interval's ends; the obstacle
    kinds bound their distance over a straight segment (:func:`.obstacles.chord_bounds`: exactly
    for a sphere, by concavity inside a tube), which gives a second bound: that is what makes an
    arm running along a wall, or up a tube's centerline, cheap to certify.

    A grid of ``COARSE`` intervals per section is evaluated, then every interval whose bound is
    below the best value found less ``ACC`` is halved (all of them at once, in order along the
    arm), until none is left: whole sections far from every obstacle drop out at the first grid.
    ``hint (1,)`` is a warm start: the previous pose's minimiser (-1: none), evaluated with four
    neighbours first so that the bounds prune from the start; it is updated.  The result does not
    depend on ``samples_per_section`` (kept for the twin's signature); the warm start can change
    it only within ``ACC``.
    """
    cap = 3 * (A.n * COARSE + 1) + 16
    while True:
        v, s, k, need = clearance_into(q, t, A, W, hint, new_clear_work(A.n, cap))
        if need == 0:
            return v, s, k
        cap = 2 * need


#: the buffers of :func:`clearance_into` for ``n`` sections and ``cap`` candidate intervals: the
#: section frames ``P (n, 4, 4)``, ``La, aa, ba, Ls, kap (n,)``, ``Tt, tmp (4, 4)``, ``dT (3, 4,
#: 4)``; the points ``X, N (cap, 3)``, ``D, f, sv (cap,)``, ``fo (cap,)`` int; the intervals
#: ``ia, ib, fa, fb (cap,)``, ``xa, xb (cap, 3)``, ``isec (cap,)`` int, ``cb, cbo (cap,)``
ClearWork = namedtuple("ClearWork", "P La aa ba Ls kap Tt dT tmp X N D f sv fo ia ib fa fb xa xb isec cb cbo")


@njit(cache=True)
def new_clear_work(n, cap):
    return ClearWork(
        np.empty((n, 4, 4)), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((4, 4)),
        np.empty((3, 4, 4)), np.empty((4, 4)), np.empty((cap, 3)), np.empty((cap, 3)), np.empty(cap), np.empty(cap),
        np.empty(cap), np.empty(cap, dtype=np.int64), np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap),
        np.empty((cap, 3)), np.empty((cap, 3)), np.empty(cap, dtype=np.int64), np.empty(cap), np.empty(cap),
    )  # fmt: skip


@nrt_free
def clearance_into(q, t, A, W, hint, CW):
    """:func:`clearance` in the buffers of ``CW`` (:data:`ClearWork`): ``(value, s, obstacle,
    need)``; ``need > 0`` when the candidate intervals outgrew the buffers (nothing is done then,
    ``hint`` untouched: call again with ``need`` or more)."""
    nob = W.kind.shape[0]
    if nob == 0:
        return np.inf, 0.0, -1, 0
    n = A.n
    P, La, aa, ba = CW.P, CW.La, CW.aa, CW.ba
    base_frames_into(q, A, P, La, aa, ba, CW.Tt, CW.dT, CW.tmp)
    exact = A.model == 0
    Ls = CW.Ls  # arc length per unit s, a bound on |dx/ds|
    kap = CW.kap  # curvature (exact model), -1: unknown
    for i in range(n):
        Ls[i] = La[i] if exact else A.seg_len_max
        kap[i] = math.sqrt(aa[i] * aa[i] + ba[i] * ba[i]) / La[i] if exact else -1.0
    m0 = n * COARSE + 1
    cap = CW.f.shape[0]
    X, N, D, f, sv, fo = CW.X, CW.N, CW.D, CW.f, CW.sv, CW.fo
    best_v, best_s, best_k = np.inf, 0.0, 0
    # warm start
    if hint[0] >= 0.0:
        for j in range(5):
            sv[j] = min(max(hint[0] + (j - 2) * 0.004, 0.0), float(n))
        _eval_batch(A, W, t, P, La, aa, ba, sv, 5, X, D, N, f, fo)
        for j in range(5):
            if f[j] < best_v:
                best_v, best_s, best_k = f[j], sv[j], fo[j]
    # the first grid
    for j in range(m0):
        sv[j] = j / COARSE
    sv[m0 - 1] = float(n)
    _eval_batch(A, W, t, P, La, aa, ba, sv, m0, X, D, N, f, fo)
    for j in range(m0):
        if f[j] < best_v:
            best_v, best_s, best_k = f[j], sv[j], fo[j]
    # live intervals [a, b]: end values fa, fb, end points xa, xb, section; the candidates of
    # each round are made behind the live ones (at most two per live one), then pruned down
    ia, ib, fa, fb, xa, xb, isec, cb, cbo = CW.ia, CW.ib, CW.fa, CW.fb, CW.xa, CW.xb, CW.isec, CW.cb, CW.cbo
    thr = best_v - ACC
    c = 0
    for j in range(m0 - 1):
        i = j // COARSE
        if 0.5 * (f[j] + f[j + 1] - Ls[i] / COARSE) < thr:
            ia[c], ib[c], fa[c], fb[c], isec[c] = sv[j], sv[j + 1], f[j], f[j + 1], i
            _row3(xa, c, X, j)
            _row3(xb, c, X, j + 1)
            c += 1
    nl = _prune(W, t, ia, ib, fa, fb, xa, xb, isec, 0, c, Ls, kap, thr, cb, cbo)
    while nl > 0:
        if 3 * nl > cap:  # the buffers are too small: the caller makes larger ones and starts again
            return 0.0, 0.0, 0, 3 * nl
        for r in range(nl):
            sv[r] = 0.5 * (ia[r] + ib[r])
        _eval_batch(A, W, t, P, La, aa, ba, sv, nl, X, D, N, f, fo)
        for r in range(nl):
            if f[r] < best_v:
                best_v, best_s, best_k = f[r], sv[r], fo[r]
        thr = best_v - ACC
        base = nl
        c = base
        for r in range(nl):
            i = isec[r]
            h = 0.5 * Ls[i] * (ib[r] - ia[r])
            if 0.5 * (fa[r] + f[r] - h) < thr:
                ia[c], ib[c], fa[c], fb[c], isec[c] = ia[r], sv[r], fa[r], f[r], i
                _row3(xa, c, xa, r)
                _row3(xb, c, X, r)
                c += 1
            if 0.5 * (f[r] + fb[r] - h) < thr:
                ia[c], ib[c], fa[c], fb[c], isec[c] = sv[r], ib[r], f[r], fb[r], i
                _row3(xa, c, X, r)
                _row3(xb, c, xb, r)
                c += 1
        nl = _prune(W, t, ia, ib, fa, fb, xa, xb, isec, base, c, Ls, kap, thr, cb, cbo)
    hint[0] = best_s
    return best_v - A.body_radius, best_s, best_k, 0


@nrt_free
def _row3(dst, i, src, j):
    """``dst[i] = src[j]`` for rows of 3 (a row assignment would copy through a temporary)."""
    dst[i, 0], dst[i, 1], dst[i, 2] = src[j, 0], src[j, 1], src[j, 2]


@njit(cache=True)
def clearance_many(Q, t, A, W, samples_per_section, hint, out):
    """:func:`clearance` of every row of ``Q (k, dof)`` into ``out (k,)`` (warm-started in turn)."""
    for r in range(Q.shape[0]):
        out[r] = clearance(Q[r], t, A, W, samples_per_section, hint)[0]


# ------------------------------------------------------------------ sensing
@njit(cache=True)
def band_readings(T, t, W, S):
    """contarm.sensing.BandSensing.readings: (nb, nsens) distances, inf where nothing is seen."""
    out = np.full((T.shape[0], S.psi.shape[0]), np.inf)
    ob_.read_bands(W, T, t, S.rng, S.psi, 0.5 * S.fov, out)
    return out


@njit(cache=True)
def band_detections(T, t, W, S, ST):
    """contarm.sensing.BandSensing.sense: the simulated readings, grouped (:func:`group_readings`)."""
    return group_readings(T, t, band_readings(T, t, W, S), S, ST)


@njit(cache=True)
def group_readings(T, t, r, S, ST):
    """:func:`group_into` with fresh buffers: ``(s (k,), d (k,), u (k, 3), vel (k, 3), band (k,))``."""
    nb, ns = T.shape[0], S.psi.shape[0]
    maxk = nb * ns
    s_o, d_o, u_o, v_o = np.empty(maxk), np.empty(maxk), np.empty((maxk, 3)), np.empty((maxk, 3))
    b_o, members, new_n = np.empty(maxk, dtype=np.int64), np.empty(ns, dtype=np.int64), np.empty(nb, dtype=np.int64)
    new_u, new_d, new_v = np.empty((nb, ns, 3)), np.empty((nb, ns)), np.empty((nb, ns))
    k = group_into(T, t, r, S, ST, s_o, d_o, u_o, v_o, b_o, members, new_n, new_u, new_d, new_v)
    return s_o[:k].copy(), d_o[:k].copy(), u_o[:k].copy(), v_o[:k].copy(), b_o[:k].copy()


@nrt_free
def group_into(T, t, r, S, ST, s_o, d_o, u_o, vel, b_o, members, new_n, new_u, new_d, new_v):
    """contarm.sensing.BandSensing.detect: readings ``r (nb, nsens)`` (m; a sensor detects when
    its reading is ``<= S.rng`` (to rounding: ``RANGE_SLACK``): ``inf``, NaN or anything beyond the range is nothing) of the bands
    at frames ``T (nb, 4, 4)`` -> objects, directions, approach speeds; updates ``ST``.

    Writes the ``k`` detections ``s_o, d_o (k,), u_o, vel (k, 3), b_o (k,)`` (band) and returns
    ``k``; ``members (ns,)``, ``new_n (nb,)``, ``new_u (nb, ns, 3)``, ``new_d, new_v (nb, ns)``
    are scratch.  No allocation."""
    band_s, psi = S.band_s, S.psi
    nb, ns = T.shape[0], psi.shape[0]
    rng = S.rng * (1.0 + RANGE_SLACK)
    k = 0
    for b in range(nb):
        ndet = 0
        for j in range(ns):
            if r[b, j] <= rng:
                ndet += 1
        if ndet == 0:
            continue
        # runs of adjacent detecting sensors (each sensor its own object when all detect)
        if ndet == ns:
            starts_all = True
        else:
            starts_all = False
        gap = 0
        if not starts_all:
            while r[b, gap] <= rng:
                gap += 1
        nm = 0
        kk = 1
        while kk <= ns:
            if starts_all:
                members[0] = kk - 1
                nm = 1
                kk += 1
            else:
                j = (gap + kk) % ns
                kk += 1
                if r[b, j] <= rng:
                    members[nm] = j
                    nm += 1
                    if kk <= ns:
                        continue
                if nm == 0:
                    continue
            # emit the object of members[:nm]
            m0 = m1 = 0.0
            dist = np.inf
            for q_ in range(nm):
                jj = members[q_]
                m0 += math.cos(psi[jj])
                m1 += math.sin(psi[jj])
                if r[b, jj] < dist:
                    dist = r[b, jj]
            m0 /= nm
            m1 /= nm
            nrm = math.sqrt(m0 * m0 + m1 * m1)
            if nrm < 1e-12:
                jn = members[0]
                for q_ in range(1, nm):
                    if r[b, members[q_]] < r[b, jn]:
                        jn = members[q_]
                m0, m1, nrm = math.cos(psi[jn]), math.sin(psi[jn]), 1.0
            m0 /= nrm
            m1 /= nrm
            for a_ in range(3):
                u_o[k, a_] = -(T[b, a_, 0] * m0 + T[b, a_, 1] * m1)
            s_o[k] = band_s[b]
            d_o[k] = dist
            b_o[k] = b
            k += 1
            nm = 0
    for i in range(k):
        for a_ in range(3):
            vel[i, a_] = 0.0
    meta, prev_p, prev_n, prev_u, prev_d, prev_v = ST.meta, ST.prev_p, ST.prev_n, ST.prev_u, ST.prev_d, ST.prev_v
    if S.estimate_velocity:
        have_prev = meta[0] > 0 and t > meta[1]
        dt = t - meta[1]
        for b in range(nb):
            new_n[b] = 0
            for j in range(ns):
                new_d[b, j] = 0.0
                new_v[b, j] = 0.0
                for a_ in range(3):
                    new_u[b, j, a_] = 0.0
        for i in range(k):
            b = b_o[i]
            speed = 0.0
            if have_prev and prev_n[b] > 0:
                jb, best = 0, -np.inf
                for c in range(prev_n[b]):
                    dot = u_o[i, 0] * prev_u[b, c, 0] + u_o[i, 1] * prev_u[b, c, 1] + u_o[i, 2] * prev_u[b, c, 2]
                    if dot > best:
                        jb, best = c, dot
                if best > 0.5:
                    mv = 0.0
                    for a_ in range(3):
                        mv += u_o[i, a_] * (T[b, a_, 3] - prev_p[b, a_])
                    raw = mv / dt - (d_o[i] - prev_d[b, jb]) / dt
                    speed = min(max(0.5 * prev_v[b, jb] + 0.5 * raw, 0.0), 1.0)
            c = new_n[b]
            for a_ in range(3):
                new_u[b, c, a_] = u_o[i, a_]
            new_d[b, c] = d_o[i]
            new_v[b, c] = speed
            new_n[b] = c + 1
            for a_ in range(3):
                vel[i, a_] = speed * u_o[i, a_]
        meta[0] = 1.0
        meta[1] = t
        for b in range(nb):
            for a_ in range(3):
                prev_p[b, a_] = T[b, a_, 3]
        for b in range(nb):
            prev_n[b] = new_n[b]
            for j in range(ns):
                prev_d[b, j] = new_d[b, j]
                prev_v[b, j] = new_v[b, j]
                for a_ in range(3):
                    prev_u[b, j, a_] = new_u[b, j, a_]
    return k


#: contarm.sensing._ideal.NEIGHBOUR_COS (a test holds them equal): a point set's neighbour within
#: 10 degrees of a row kept before it is left out
NEIGHBOUR_COS = 0.984807753012208
#: a neighbour row's source is ``NEIGHBOUR_ROW - ob`` (< 0): one point of the set ``ob``, convex,
#: so the secant pass gives it no second row (its chord never makes it more pessimistic)
NEIGHBOUR_ROW = -1


@njit(cache=True)
def ideal_detections(q, t, A, W, S):
    """contarm.sensing.IdealSensing.sense: ``(s, d, u, vel, source)``, ``source`` the obstacle of
    each detection (IdealSensing.last_source), ``NEIGHBOUR_ROW - ob`` for a neighbour of a point
    set ``ob``'s nearest point (IdealSensing.last_neighbour)."""
    n = A.n
    sps = S.samples_per_section
    rng = S.rng
    s = _linspace(float(n), n * sps + 1)
    ds = s[1] - s[0]
    ds_len = 0.5 * A.seg_len_max / sps
    x = _positions(q, s, A)
    m = s.shape[0]
    f = np.empty(m)
    nn = np.empty((m, 3))
    cap = 64
    s_o = np.empty(cap)
    d_o = np.empty(cap)
    u_o = np.empty((cap, 3))
    v_o = np.empty((cap, 3))
    o_o = np.empty(cap, dtype=np.int64)
    k = 0
    vel = np.empty(3)
    window = max(1, int(round(S.merge / (A.seg_len_max / sps))))
    keep = np.zeros(m, dtype=np.bool_)
    reach = rng + ds_len
    for ob in range(W.kind.shape[0]):
        # (a sample beyond reach is kept by no test below, whatever its distance beyond, and its
        # neighbours' tests read it only as larger than theirs: a point set's search may stop there)
        ob_.distance_within(W, ob, x, t, reach, f, nn)
        cnt = 0
        for i in range(m):
            keep[i] = False
            left = f[i - 1] if i > 0 else np.inf
            right = f[i + 1] if i < m - 1 else np.inf
            if f[i] < left and f[i] <= right and f[i] <= reach:
                ok = True
                if window > 1:
                    j0 = max(0, i - window)
                    j1 = min(m, i + window + 1)
                    jm = j0
                    for jj in range(j0 + 1, j1):
                        if f[jj] < f[jm]:
                            jm = jj
                    ok = jm == i
                if ok:
                    keep[i] = True
                    cnt += 1
        if cnt == 0:
            continue
        lo = np.empty(cnt)
        hi = np.empty(cnt)
        fk = np.empty(cnt)
        c = 0
        for i in range(m):
            if keep[i]:
                lo[c] = max(0.0, s[i] - ds)
                hi[c] = min(float(n), s[i] + ds)
                fk[c] = f[i]
                c += 1
        xb, vb = _refine_within(q, A, W, ob, t, lo, hi, fk)
        nk = 0
        for r in range(cnt):
            if vb[r] <= rng:
                nk += 1
        if nk == 0:
            continue
        xs = np.empty(nk)
        c = 0
        for r in range(cnt):
            if vb[r] <= rng:
                xs[c] = xb[r]
                c += 1
        px = _positions(q, xs, A)
        d = np.empty(nk)
        u = np.empty((nk, 3))
        ob_.distance(W, ob, px, t, d, u)
        ob_.velocity(W, ob, t, vel)
        # a point set's neighbours of each detection (IdealSensing's module docstring): the
        # nearest max_neighbours + 1 points within the margin, the first (the nearest) left out
        with_nb = W.kind[ob] == ob_.points.KIND and S.max_neighbours > 0
        kx = S.max_neighbours + 1 if with_nb else 1
        nbn = np.zeros(nk, dtype=np.int64)
        nb_d2 = np.empty((nk if with_nb else 0, kx))
        nb_i = np.empty((nk if with_nb else 0, kx), dtype=np.int64)
        total = nk
        if with_nb:
            st = W.index[ob]
            for r in range(nk):
                nreach = min(d[r] + S.neighbour_margin, rng)  # (``reach`` is the samples' reach)
                c_ = ob_.points.nearest_k(W, st, px[r, 0], px[r, 1], px[r, 2], nreach * nreach, kx, nb_d2[r], nb_i[r])
                nbn[r] = max(c_ - 1, 0)
                total += nbn[r]
        while k + total > cap:
            cap *= 2
            s_o = np.concatenate((s_o, np.empty(cap - s_o.shape[0])))
            d_o = np.concatenate((d_o, np.empty(cap - d_o.shape[0])))
            u_o = np.concatenate((u_o, np.empty((cap - u_o.shape[0], 3))))
            v_o = np.concatenate((v_o, np.empty((cap - v_o.shape[0], 3))))
            o_o = np.concatenate((o_o, np.empty(cap - o_o.shape[0], dtype=np.int64)))
        pts = W.points.pts
        for r in range(nk):
            s_o[k] = xs[r]
            d_o[k] = d[r]
            u_o[k] = u[r]
            v_o[k] = vel
            o_o[k] = ob
            k += 1
            k0 = k - 1  # the nearest point's row: the neighbours kept are compared with it
            for j in range(1, nbn[r] + 1):
                if nb_d2[r, j] <= 0.0:  # a duplicate of a point the arm touches: no direction
                    continue
                i_ = nb_i[r, j]
                dn = math.sqrt(nb_d2[r, j])
                e0 = (px[r, 0] - pts[i_, 0]) / dn
                e1 = (px[r, 1] - pts[i_, 1]) / dn
                e2 = (px[r, 2] - pts[i_, 2]) / dn
                far = True  # not within the angle of the nearest or of a neighbour kept
                for kk in range(k0, k):
                    if e0 * u_o[kk, 0] + e1 * u_o[kk, 1] + e2 * u_o[kk, 2] > NEIGHBOUR_COS:
                        far = False
                        break
                if not far:
                    continue
                s_o[k] = xs[r]
                d_o[k] = dn
                u_o[k, 0], u_o[k, 1], u_o[k, 2] = e0, e1, e2
                v_o[k] = vel
                o_o[k] = NEIGHBOUR_ROW - ob  # (the secant pass reads it: no secant row)
                k += 1
    return s_o[:k].copy(), d_o[:k].copy(), u_o[:k].copy(), v_o[:k].copy(), o_o[:k].copy()


# ------------------------------------------------------------------ gains and laws
@njit(cache=True)
def alpha_n(d, rc, r0):
    if d > r0:
        return 0.0
    if d <= rc:
        return 1.0
    x = min(max((d - rc) / (r0 - rc), 0.0), 1.0)
    return math.cos(0.5 * math.pi * x) ** 2


@njit(cache=True)
def alpha_o(d, rc, k2):
    if d > rc:
        return 0.0
    x = min(max(d, 0.0), rc) / rc
    return k2 * (1.0 - math.sin(0.5 * math.pi * x) ** 0.25)


@njit(cache=True)
def sense(q, t, A, W, S, ST):
    """The simulated sensors of the world ``W`` read at pose ``q``, time ``t`` and turned into
    detections ``(s, d, u, vel, source)`` (bands: :func:`band_detections`, ``source`` the band;
    ideal: :func:`ideal_detections`, ``source`` the obstacle)."""
    if S.mode == 0:
        bs = S.band_s
        Tb = np.empty((bs.shape[0], 4, 4))
        Jb = np.empty((0, 6, q.shape[0]))
        kinematics(q, bs, A, Tb, Jb, False)
        return band_detections(Tb, t, W, S, ST)
    return ideal_detections(q, t, A, W, S)


@njit(cache=True)
def no_detections():
    return np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)


@njit(cache=True)
def step(q, t, goal, A, W, S, C, AT, ST):
    """One control step (contarm.planning.Planner.step): :func:`sense`, :func:`control`, then
    ``q + qdot dt`` held in the box; returns (q_new, n_active, n_saturated)."""
    if C.avoidance and W.kind.shape[0] > 0:
        ds_, dd_, du_, dv_, src_ = sense(q, t, A, W, S, ST)
    else:
        ds_, dd_, du_, dv_, src_ = no_detections()
    qd, n_active, nsat, _w, _fixed, _res = control(q, t, goal, ds_, dd_, du_, dv_, src_, A, W, S, C, AT, ST)
    dof = q.shape[0]
    dt = C.dt
    qn = np.empty(dof)
    for j in range(dof):
        qn[j] = min(max(q[j] + qd[j] * dt, A.lower[j]), A.upper[j])
    return qn, n_active, nsat


@nrt_free
def step_bands_into(q, t, goal, A, W, S, C, AT, ST, fb, ib, bb, nb, ns, cap, rb, wb, xb, qn_out, tip_out):
    """:func:`step` with band sensing, in the buffers ``fb, ib, bb`` (:mod:`.scratch`, of
    ``(dof, A.n, nb, ns, cap = nb ns, attractors)``), ``rb (nb, ns)`` the readings, ``wb (cap,)``,
    ``xb (dof,)`` scratch: writes the new pose ``qn_out (dof,)`` (not ``q``'s array) and its tip
    ``tip_out (3,)``; returns ``(n_active, n_saturated)``.  No allocation (but the qp law's and
    the attractors')."""
    dof = q.shape[0]
    SW = carve(fb, ib, bb, dof, A.n, nb, ns, cap, AT.centers.shape[0])[0]
    k = 0
    if C.avoidance and W.kind.shape[0] > 0:
        kinematics_into(q, S.band_s, A, SW.Tbands, SW.J, False, SW.K)
        for b in range(nb):
            for j in range(ns):
                rb[b, j] = np.inf
        ob_.read_bands(W, SW.Tbands, t, S.rng, S.psi, 0.5 * S.fov, rb)
        k = group_into(SW.Tbands, t, rb, S, ST, SW.s_o, SW.d_o, SW.u_o, SW.gvel, SW.b_o, SW.members, SW.new_n,
                       SW.new_u, SW.new_d, SW.new_v)  # fmt: skip
    n_active, nsat, _res = control_into(q, t, goal, SW.s_o[:k], SW.d_o[:k], SW.u_o[:k], SW.gvel[:k], SW.b_o[:k], A,
                                        W, S, C, AT, ST, fb, ib, bb, nb, ns, cap, qn_out, wb[:k], xb, True)  # fmt: skip
    for j in range(dof):
        qn_out[j] = min(max(q[j] + qn_out[j] * C.dt, A.lower[j]), A.upper[j])
    SW.fm[0] = float(A.n)
    positions_into(qn_out, SW.fm, A, SW.nm, SW.K)
    for a_ in range(3):
        tip_out[a_] = SW.nm[0, a_]
    return n_active, nsat


@njit(cache=True)
def control(q, t, goal, ds_, dd_, du_, dv_, src_, A, W, S, C, AT, ST):
    """The control law alone (contarm.Controller.step): detections ``s (k,), d (k,), u (k, 3)``
    (unit, away from the obstacle), ``vel (k, 3)`` (the obstacle's velocity, zero when unknown),
    ``source (k,)`` (ideal sensing: the obstacle of each, for the secant rows)
    -> ``(qdot (dof,), n_active, n_saturated, weight (k,), saturated (dof,) bool, tip_residual)``.

    ``weight`` is each detection's alpha_n (eq. 8; a detection at the tip acts through the tip's
    velocity damper instead, and its entry is its alpha_n too); ``tip_residual`` is
    ``|J_e qdot - v_e|`` (m/s), ``v_e`` the tip velocity asked for after the tip damper.
    ``W`` is read by the secant rows only (ideal sensing, ``S.second_order``); ``S.rng`` is r_0;
    ``ST`` holds the qp law's warm start (:mod:`.qp`).  The work is :func:`control_into`'s, in
    three buffers made here (:mod:`.scratch`)."""
    dof, k = q.shape[0], ds_.shape[0]
    na = AT.centers.shape[0]
    nf, ni, nbo = sizes(dof, A.n, 0, 0, k, na)
    fb, ib, bb = np.empty(nf), np.empty(ni, dtype=np.int64), np.zeros(nbo, dtype=np.bool_)
    qd, w, fixed = np.empty(dof), np.empty(k), np.empty(dof, dtype=np.bool_)
    n_active, nsat, res = control_into(q, t, goal, ds_, dd_, du_, dv_, src_, A, W, S, C, AT, ST, fb, ib, bb, 0, 0,
                                       k, qd, w, fixed, True)  # fmt: skip
    return qd, n_active, nsat, w, fixed, res


@nrt_free
def control_into(q, t, goal, ds_, dd_, du_, dv_, src_, A, W, S, C, AT, ST, fb, ib, bb, nb, ns, cap, qd_out, w_out,
                 fixed_out, secant):  # fmt: skip
    """:func:`control` in the buffers ``fb, ib, bb`` (:func:`.scratch.sizes` of ``(dof, A.n, nb,
    ns, cap, attractors)``, ``cap >= k``): writes ``qd_out (dof,)``, ``w_out (k,)``, ``fixed_out
    (dof,)``; returns ``(n_active, n_saturated, tip_residual)``.  No allocation (but the qp law's
    and the attractors').  ``secant``: the secant pass may run (it reads ``W``; ``W`` None: no
    world, no secant pass)."""
    dof = q.shape[0]
    SW = carve(fb, ib, bb, dof, A.n, nb, ns, cap, AT.centers.shape[0])[0]
    n_active, nsat, ko, kt, nat = _first_pass(q, t, goal, ds_, dd_, du_, dv_, src_, A, S, C, AT, ST, SW)
    if W is not None:  # (numba prunes this when W is None: a standalone controller has no world)
        if secant and S.mode == 1 and S.second_order and (C.law == 2 or C.law == 3) and ko + kt > 0:
            nsat = _secant_pass(q, t, A, W, S, C, ST, SW, ko, kt, nat, nsat)
    if C.max_point_speed < np.inf:
        _limit_motion(q, A, C, SW)
    for j in range(dof):
        qd_out[j] = SW.qd[j]
        fixed_out[j] = SW.L.fixed[j]
    for i in range(ds_.shape[0]):
        w_out[i] = SW.wdet[i]
    return n_active, nsat, _residual(SW.Je, SW.qd, SW.ve_d)


#: contarm.planning._planner.MOTION_POINTS, MOTION_ITERATIONS, MOTION_AIM (a test holds them equal)
MOTION_POINTS = 2
MOTION_ITERATIONS = 8
MOTION_AIM = 0.98


@nrt_free
def _limit_motion(q, A, C, SW):
    """contarm.planning.Planner._limit_motion on ``SW.qd``, in place: the step moves no backbone
    point (section ends and midpoints) farther than ``C.max_point_speed dt``, every joint velocity
    scaled by one factor (0: the step is not taken, when none is found)."""
    n, dof, dt = A.n, q.shape[0], C.dt
    m = MOTION_POINTS * n
    s, p0, p1, q1, qd = SW.s_m[:m], SW.pm0[:m], SW.pm1[:m], SW.q1, SW.qd
    for i in range(m):
        s[i] = (i + 1) / MOTION_POINTS
    positions_into(q, s, A, p0, SW.K)
    lim = C.max_point_speed * dt
    f = 1.0
    found = False
    for _ in range(MOTION_ITERATIONS):
        for j in range(dof):
            q1[j] = min(max(q[j] + (f * qd[j]) * dt, A.lower[j]), A.upper[j])
        positions_into(q1, s, A, p1, SW.K)
        big = 0.0
        for i in range(m):
            dx, dy, dz = p1[i, 0] - p0[i, 0], p1[i, 1] - p0[i, 1], p1[i, 2] - p0[i, 2]
            big = max(big, dx * dx + dy * dy + dz * dz)
        moved = math.sqrt(big)
        if moved <= lim:
            found = True
            break
        f *= MOTION_AIM * lim / moved
    if not found:
        f = 0.0
    if f != 1.0:
        for j in range(dof):
            qd[j] = qd[j] * f


@nrt_free
def _residual(Je, qd, ve_d):
    """``|J_e qdot - v_e|``."""
    res = 0.0
    for a_ in range(3):
        acc = -ve_d[a_]
        for j in range(qd.shape[0]):
            acc += Je[a_, j] * qd[j]
        res += acc * acc
    return math.sqrt(res)


@nrt_kept
def _attractor_tasks(q, t, A, AT, att_s, att_u, att_sp):
    """The attractor tasks of pose ``q`` into ``att_s (na,)``, ``att_u (na, 3)`` (toward),
    ``att_sp (na,)``; returns how many (those not yet reached)."""
    n = A.n
    centers, arad, again, amax = AT.centers, AT.radius, AT.gain, AT.max_speed
    na = centers.shape[0]
    nat = 0
    if na == 0:
        return 0
    sa_ = _linspace(float(n), 16 * n + 1)
    ds1 = sa_[1]
    for j in range(na):
        c = centers[j]
        f = _attr_dist(q, sa_, A, c)
        i = 0
        for ii in range(1, f.shape[0]):
            if f[ii] - arad[j] < f[i] - arad[j]:
                i = ii
        lo = np.array([max(0.0, sa_[i] - ds1)])
        hi = np.array([min(float(n), sa_[i] + ds1)])
        xb, vb = _refine_attractor(q, A, lo, hi, c)
        d = vb[0] - arad[j]
        if d <= 0:
            continue
        pt = _positions(q, xb, A)[0]
        gx, gy, gz = c[0] - pt[0], c[1] - pt[1], c[2] - pt[2]
        gn = max(math.sqrt(gx * gx + gy * gy + gz * gz), 1e-12)
        att_s[nat] = xb[0]
        att_u[nat, 0], att_u[nat, 1], att_u[nat, 2] = gx / gn, gy / gn, gz / gn
        att_sp[nat] = min(again[j] * d, amax[j])
        nat += 1
    return nat


@nrt_free
def _first_pass(q, t, goal, ds_, dd_, du_, dv_, src_, A, S, C, AT, ST, SW):
    """:func:`control` up to its secant rows, in ``SW`` (:data:`.scratch.StepWork`): the tasks
    and their first solution (``SW.qd``, ``SW.L.fixed``, ``SW.ve_d``, ``SW.wdet``).  Returns
    ``(n_active, n_saturated, ko, kt, nat)``: body and tip detections, attractor tasks."""
    rc = C.rc
    eta, vmax, dt = C.tip_gain, C.max_tip_speed, C.dt
    n = A.n
    dof = q.shape[0]
    r0 = S.rng
    nat = _attractor_tasks(q, t, A, AT, SW.att_s, SW.att_u, SW.att_sp)
    # split off detections at the tip
    k = ds_.shape[0]
    body_s, body_d, body_u, body_v, body_o = SW.body_s, SW.body_d, SW.body_u, SW.body_v, SW.body_o
    tip_d, tip_u, tip_v, tip_o = SW.tip_d, SW.tip_u, SW.tip_v, SW.tip_o
    ko = kt = 0
    for i in range(k):
        if ds_[i] < n - 1e-9:
            body_s[ko], body_d[ko], body_o[ko] = ds_[i], dd_[i], src_[i]
            for a_ in range(3):
                body_u[ko, a_], body_v[ko, a_] = du_[i, a_], dv_[i, a_]
            ko += 1
        else:
            tip_d[kt], tip_o[kt] = dd_[i], src_[i]
            for a_ in range(3):
                tip_u[kt, a_], tip_v[kt, a_] = du_[i, a_], dv_[i, a_]
            kt += 1
    m = 1 + ko + nat
    s_tasks = SW.s_tasks[:m]
    s_tasks[0] = float(n)
    for i in range(ko):
        s_tasks[1 + i] = body_s[i]
    for i in range(nat):
        s_tasks[1 + ko + i] = SW.att_s[i]
    T, J = SW.T[:m], SW.J[:m]
    kinematics_into(q, s_tasks, A, T, J, True, SW.K)
    Je, Ak = SW.Je, SW.Ak[: m - 1]
    for a_ in range(3):
        for j in range(dof):
            Je[a_, j] = J[0, a_, j]
    for i in range(m - 1):
        for a_ in range(3):
            for j in range(dof):
                Ak[i, a_, j] = J[1 + i, a_, j]
    ve = SW.ve
    for a_ in range(3):
        ve[a_] = eta * (goal[a_] - T[0, a_, 3])
    sp = math.sqrt(ve[0] ** 2 + ve[1] ** 2 + ve[2] ** 2)
    if sp > vmax:
        for a_ in range(3):
            ve[a_] *= vmax / sp
    if C.tip_stop_behind > C.tip_damper_stop:  # a goal behind a surface at the tip (Planner.control)
        for i in range(kt):
            h = tip_d[i]
            for a_ in range(3):
                h += (goal[a_] - T[0, a_, 3]) * tip_u[i, a_]
            tip_d[i] = tip_distance_behind(tip_d[i], h, C.tip_damper_stop, C.tip_stop_behind, C.damper_start)
    n_active = 0
    for i in range(ko):
        if alpha_n(body_d[i], rc, r0) > 0:
            n_active += 1
    lo, hi = SW.lo, SW.hi
    for j in range(dof):
        lo[j] = max((A.lower[j] - q[j]) / dt, -C.vmax[j])
        hi[j] = min((A.upper[j] - q[j]) / dt, C.vmax[j])
    for i in range(k):
        SW.wdet[i] = alpha_n(dd_[i], rc, r0)
    rscale = SW.rscale[:ko]
    for i in range(ko):
        rscale[i] = 1.0
    nsat = _solve_from(Je, ve, Ak, body_u[:ko], body_d[:ko], body_v[:ko], tip_u[:kt], tip_d[:kt], tip_v[:kt],
                       SW.att_u[:nat], SW.att_sp[:nat], C, r0, lo, hi, ST, rscale, SW)  # fmt: skip
    return n_active, nsat, ko, kt, nat


@nrt_free
def _tip_sweep(ve, tip_u, tip_d, tip_v, C):
    """The tip's velocity damper on each of its distances ``tip_*``, in order, on ``ve (3,)`` in
    place (Planner._tip_sweep)."""
    d_i, d_s = C.damper_start, C.tip_damper_stop
    for i in range(tip_d.shape[0]):
        uu, d = tip_u[i], tip_d[i]
        if d >= d_i:
            continue
        least = damper_least(d, d_s, uu, tip_v[i], C)
        rate = uu[0] * ve[0] + uu[1] * ve[1] + uu[2] * ve[2]
        if rate < least:
            for a_ in range(3):
                ve[a_] = ve[a_] + (least - rate) * uu[a_]


#: contarm.planning._planner.SWEEP_MOVED (a test holds them equal): a second sweep of the tip's
#: dampers that moves the tip's velocity by no more than this (relative) leaves it where it was
#: (after a correction ``u . v`` equals its least rate only to rounding: a re-sweep moves it ~1e-17)
SWEEP_MOVED = 1e-12


@nrt_free
def _moved(v2, v1):
    """Whether ``v2 (3,)`` differs from ``v1 (3,)`` by more than :data:`SWEEP_MOVED` relative."""
    big = max(1.0, abs(v1[0]), abs(v1[1]), abs(v1[2]))
    return max(abs(v2[0] - v1[0]), abs(v2[1] - v1[1]), abs(v2[2] - v1[2])) > SWEEP_MOVED * big


@nrt_free
def _secant_pass(q, t, A, W, S, C, ST, SW, ko, kt, nat, nsat):
    """Ideal sensing's secant rows (Planner.control, docs/sensing.md), after :func:`_first_pass`
    (``nsat`` its saturated joints): the away-direction at the middle of each detection point's
    predicted chord, a second row where it is the more pessimistic (none for a neighbour row,
    source < 0), the two rows of a pair weighing 1/sqrt(2) each.  Body rows: the first rows, then
    the pairs' second rows; tip rows: all doubled.  Solves again into ``SW`` unless no row is
    paired and a second sweep of the tip's dampers does not move the tip's velocity
    (:func:`_moved`; the qp law: no pair is enough); returns the saturated joints."""
    n, dof, dt = A.n, q.shape[0], C.dt
    kk = ko + kt
    s_all, q1, p0, p1, fm, nm = SW.s_all[:kk], SW.q1, SW.p0[:kk], SW.p1[:kk], SW.fm, SW.nm
    paired = SW.paired
    for i in range(ko):
        s_all[i] = SW.body_s[i]
    for i in range(ko, kk):
        s_all[i] = float(n)
    for j in range(dof):
        q1[j] = min(max(q[j] + SW.qd[j] * dt, A.lower[j]), A.upper[j])
    positions_into(q, s_all, A, p0, SW.K)
    positions_into(q1, s_all, A, p1, SW.K)
    body_u, body_d, body_v = SW.body_u, SW.body_d, SW.body_v
    tip_u, tip_d, tip_v = SW.tip_u, SW.tip_d, SW.tip_v
    npair = 0  # body pairs
    tpair = False
    for i in range(kk):
        o = SW.body_o[i] if i < ko else SW.tip_o[i - ko]
        lean = 0.0
        if o >= 0:  # (a neighbour row, o < 0, is one point: no second row)
            for a_ in range(3):
                p1[i, a_] = 0.5 * (p0[i, a_] + p1[i, a_])  # the chord's middle
            ob_.distance(W, o, p1[i : i + 1], t + 0.5 * dt, fm, nm)
            for a_ in range(3):
                uu = body_u[i, a_] if i < ko else tip_u[i - ko, a_]
                lean += (nm[0, a_] - uu) * 2.0 * (p1[i, a_] - p0[i, a_])
        if i < ko:
            paired[i] = lean < 0.0
            if lean < 0.0:  # kept at ko + i for now, moved to ko + (its pair's number) below
                npair += 1
                for a_ in range(3):
                    body_u[ko + i, a_] = nm[0, a_]
        else:  # the tip's second row (kt + i - ko)
            tpair = tpair or lean < 0.0
            for a_ in range(3):
                tip_u[kt + i - ko, a_] = nm[0, a_] if lean < 0.0 else tip_u[i - ko, a_]
    if npair == 0 and not tpair:
        # the same rows, each alone, and the tip's rows swept twice: the first solution stands
        # unless the second sweep moves the tip's velocity (Planner.control; the qp law: never)
        if C.law == 3:
            return nsat
        v2 = nm[0]
        for a_ in range(3):
            v2[a_] = SW.ve_d[a_]
        _tip_sweep(v2, tip_u[:kt], tip_d[:kt], tip_v[:kt], C)
        if not _moved(v2, SW.ve_d):
            return nsat
    for i in range(kt):
        tip_d[kt + i] = tip_d[i]
        for a_ in range(3):
            tip_v[kt + i, a_] = tip_v[i, a_]
    # Ak2 = [Ak[:ko], Ak[pairs], Ak[ko:]]: the attractor rows move behind the pairs' rows
    Ak = SW.Ak
    for i in range(nat - 1, -1, -1):
        for a_ in range(3):
            for j in range(dof):
                Ak[ko + npair + i, a_, j] = Ak[ko + i, a_, j]
    rscale = SW.rscale
    h = math.sqrt(0.5)
    c = ko
    for i in range(ko):  # ascending: row c is written after row ko + i (c <= ko + i) was read
        rscale[i] = h if paired[i] else 1.0
        if paired[i]:
            rscale[c] = h
            body_d[c] = body_d[i]
            for a_ in range(3):
                body_u[c, a_] = body_u[ko + i, a_]
                body_v[c, a_] = body_v[i, a_]
                for j in range(dof):
                    Ak[c, a_, j] = Ak[i, a_, j]
            c += 1
    m = ko + npair
    return _solve_from(SW.Je, SW.ve, Ak[: m + nat], body_u[:m], body_d[:m], body_v[:m],
                       tip_u[: 2 * kt], tip_d[: 2 * kt], tip_v[: 2 * kt], SW.att_u[:nat], SW.att_sp[:nat], C, S.rng,
                       SW.lo, SW.hi, ST, rscale[:m], SW)  # fmt: skip


@nrt_free
def _solve_from(Je, ve0, Ak, body_u, body_d, body_v, tip_u, tip_d, tip_v, att_u, att_sp, C, r0, lo, hi, ST,
                row_scale, SW):  # fmt: skip
    """Detections -> tasks -> ``SW.qd``, ``SW.L.fixed`` (saturated joints), ``SW.ve_d`` (the tip
    velocity after the tip's velocity damper); returns the number of saturated joints
    (Planner._solve): that damper on the tip task, then the law (``C.law``) on the body rows
    ``Ak[:ko]`` and the attractor rows ``Ak[ko:]``; ``row_scale (ko,)`` scales the body rows'
    weights (the secant pass)."""
    law, rc, k2, vrep, use_vel = C.law, C.rc, C.k2, C.repel_speed, C.obstacle_velocity
    ko, nat = body_d.shape[0], att_sp.shape[0]
    ve = SW.ve_d
    for a_ in range(3):
        ve[a_] = ve0[a_]
    _tip_sweep(ve, tip_u, tip_d, tip_v, C)
    qd, fixed = SW.qd, SW.L.fixed
    if law == 3:  # the qp law (.qp): dampers on the body and tip distances, daqp
        nsat = qp_law_into(Je, ve, Ak, body_u, body_d, body_v, tip_u, tip_d, tip_v, att_u, att_sp, C, lo, hi, ST, qd)
        for j in range(qd.shape[0]):  # at a bound (contarm.planning.Planner._solve, the qp law)
            tl = 1e-9 * max(1.0, abs(qd[j]))
            fixed[j] = qd[j] <= lo[j] + tl or qd[j] >= hi[j] - tl
        return nsat
    nt = ko + nat
    u, pk, weight, critical = SW.u[:nt], SW.pk[:nt], SW.weight[:nt], SW.critical[:nt]
    for c in range(ko):
        d = body_d[c]
        wgt = row_scale[c] * alpha_n(d, rc, r0)
        speed = alpha_o(d, rc, k2) * vrep
        if use_vel:
            vv, uu = body_v[c], body_u[c]
            speed = speed + max(0.0, vv[0] * uu[0] + vv[1] * uu[1] + vv[2] * uu[2]) * (1.0 if wgt > 0 else 0.0)
        for a_ in range(3):
            u[c, a_] = body_u[c, a_]
            pk[c, a_] = speed * body_u[c, a_]
        weight[c] = wgt
        critical[c] = C.promote > 0 and d < rc
    for j in range(nat):
        c = ko + j
        for a_ in range(3):
            u[c, a_] = att_u[j, a_]
            pk[c, a_] = att_u[j, a_] * att_sp[j]
        weight[c] = 1.0
        critical[c] = False
    return saturate_limits(law, Je, ve, Ak, u, pk, weight, critical, C.promote == 2, C.winv, C.damping, lo, hi,
                           SW.L, qd)  # fmt: skip


@njit(cache=True)
def run_inner(
    q, t, target, detour, has_detour, hist, hs, steps_k, best, resume, A, W, S, C, AT, ST, K, R, limit, guard
):
    """The planner's per-target loop (contarm.planning.Planner.run), compiled, until Python is needed.

    State: ``hist (window,)`` ring buffer of goal distances with ``hs = [length, head]``;
    ``best = [distance, row]``; rows from ``R[0]`` (the current last row) are written into
    ``K = (q (cap, dof), t, tip (cap, 3), clear, active, sat)``; ``limit`` rows at most.
    ``resume`` skips the head of the first iteration (after Python handled a stall).
    ``guard``: a step whose new pose has a clearance below it, and below that of the old pose at
    the new time (standing still would be safer), is not taken (code 5; its row is written at
    ``R[0] + 1`` but ``R[0]``, ``q``, ``t`` and ``steps_k`` stay those before it); ``-inf`` for none.
    Returns ``(code, q, t, has_detour, steps_k)``: 1 reached, 2 stalled (no detour: Python
    decides restart or failure), 3 step limit, 4 out of rows / chunk done, 5 guard, 6 the detour
    reached (its stall buffer emptied: Python sets the next leg of the detour or none, and calls again
    without ``resume``).
    """
    tol, window, progress, max_steps = C.tolerance, hist.shape[0], C.stall_progress, C.max_steps
    Kq, Kt, Ktip, Kc, Ka, Ks = K
    # band sensing steps in buffers made once per call (step_bands_into)
    bands = S.mode == 0
    nb, ns, dof = S.band_s.shape[0] if bands else 0, S.psi.shape[0] if bands else 0, q.shape[0]
    nf, ni, nbo = sizes(dof, A.n, nb, ns, nb * ns, AT.centers.shape[0])
    fb, ib, bb = np.empty(nf), np.empty(ni, dtype=np.int64), np.zeros(nbo, dtype=np.bool_)
    rb, wb, xb = np.empty((nb, ns)), np.empty(nb * ns), np.empty(dof, dtype=np.bool_)
    CW = new_clear_work(A.n, 3 * (A.n * COARSE + 1) + 16)  # (the recorded clearance's buffers)
    q = q.copy()  # (q becomes a row of Kq below: the caller's array is not written)
    row = R[0]
    cap = Kq.shape[0]
    first = True
    while True:
        if not (first and resume):
            p0, p1, p2 = Ktip[row, 0], Ktip[row, 1], Ktip[row, 2]
            dist = math.sqrt((p0 - target[0]) ** 2 + (p1 - target[1]) ** 2 + (p2 - target[2]) ** 2)
            if dist < best[0]:
                best[0] = dist
                best[1] = row
            if dist <= tol:
                R[0] = row
                return 1, q.copy(), t, has_detour, steps_k
            if has_detour:
                gdist = math.sqrt((p0 - detour[0]) ** 2 + (p1 - detour[1]) ** 2 + (p2 - detour[2]) ** 2)
                if gdist <= tol:  # Python takes the next leg, or the target (code 6)
                    hs[0] = 0
                    hs[1] = 0
                    R[0] = row
                    return 6, q.copy(), t, False, steps_k
            else:
                gdist = dist
            # append to the ring buffer
            if hs[0] < window:
                hist[(hs[1] + hs[0]) % window] = gdist
                hs[0] += 1
            else:
                hist[hs[1]] = gdist
                hs[1] = (hs[1] + 1) % window
            stalled = hs[0] == window and hist[hs[1]] - gdist < progress
            if stalled and has_detour:
                has_detour = False
                hs[0] = 0
                hs[1] = 0
                stalled = False
            if stalled:
                R[0] = row
                return 2, q.copy(), t, has_detour, steps_k
        first = False
        if steps_k >= max_steps:
            R[0] = row
            return 3, q.copy(), t, has_detour, steps_k
        if row + 1 >= cap or row + 1 >= limit:
            R[0] = row
            return 4, q.copy(), t, has_detour, steps_k
        goal = detour if has_detour else target
        r1 = row + 1
        if bands:  # (in the buffers made above: no allocation)
            nact, nsat = step_bands_into(q, t, goal, A, W, S, C, AT, ST, fb, ib, bb, nb, ns, nb * ns, rb, wb, xb, Kq[r1],
                                         Ktip[r1])  # fmt: skip
            qn = Kq[r1]
        else:
            qn, nact, nsat = step(q, t, goal, A, W, S, C, AT, ST)
            Kq[r1] = qn
            tp = _positions(qn, np.array([float(A.n)]), A)
            Ktip[r1] = tp[0]
        tn = t + C.dt
        Kt[r1] = tn
        Kc[r1], _s, _k, need = clearance_into(qn, tn, A, W, ST.clear_s, CW)
        if need > 0:
            Kc[r1] = clearance(qn, tn, A, W, C.clearance_samples, ST.clear_s)[0]
        Ka[r1] = nact
        Ks[r1] = nsat
        if Kc[r1] < guard and clearance(q, tn, A, W, C.clearance_samples, ST.clear_s)[0] > Kc[r1]:
            R[0] = row  # (standing still would keep more clearance than the step)
            return 5, q.copy(), t, has_detour, steps_k
        q = qn
        t = tn
        steps_k += 1
        row = r1


# ------------------------------------------------------------------ entry points from Python
# (they take the :class:`.records.Bundle`: one pointer to unbox per call)
@njit(cache=True)
def py_tip(q, B, s, T1, J0):
    kinematics(q, s, B.A, T1, J0, False)


@njit(cache=True)
def py_step(q, t, goal, B):
    return step(q, t, goal, B.A, B.W, B.S, B.C, B.AT, B.ST)


@njit(cache=True)
def py_clearance(q, t, B, hint):
    return clearance(q, t, B.A, B.W, B.C.clearance_samples, hint)[0]


@njit(cache=True)
def py_clearance_many(Q, t, B, hint, out):
    clearance_many(Q, t, B.A, B.W, B.C.clearance_samples, hint, out)


@njit(cache=True)
def py_run_inner(q, t, target, detour, has_detour, hist, hs, steps_k, best, resume, B, K, R, limit, guard):
    return run_inner(q, t, target, detour, has_detour, hist, hs, steps_k, best, resume, B.A, B.W, B.S, B.C, B.AT,
                     B.ST, K, R, limit, guard)  # fmt: skip


@njit(cache=True)
def _finite(q, goal):
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return False
    for j in range(goal.shape[0]):
        if not math.isfinite(goal[j]):
            return False
    return True


@njit(cache=True)
def py_control_bands(t, B, O):
    """contarm.Controller.step with the band readings ``O.r_in (nb, nsens)`` at the pose
    ``O.q_in`` toward ``O.goal_in``: the bands' frames, :func:`group_into` (updates ``B.ST``),
    :func:`control_into`; results into ``O`` (:class:`.records.Outputs`, whose buffers are the
    step's scratch).  Returns 0, or 1 (nothing done) when ``q`` or ``goal`` is not finite."""
    q, goal = O.q_in, O.goal_in
    if not _finite(q, goal):
        return 1
    _bands_into(q, t, goal, O.r_in, B.A, B.S, B.C, B.AT, B.ST, O.fb, O.ib, O.bb, O.dims, O.qd, O.sat, O.info, O.s,
                O.d, O.u, O.weight)  # fmt: skip
    return 0


@nrt_free
def _bands_into(q, t, goal, r, A, S, C, AT, ST, fb, ib, bb, dims, qd, sat, info, s_out, d_out, u_out, w_out):
    nb, ns, cap = dims[0], dims[1], dims[2]
    SW = carve(fb, ib, bb, q.shape[0], A.n, nb, ns, cap, AT.centers.shape[0])[0]
    kinematics_into(q, S.band_s, A, SW.Tbands, SW.J, False, SW.K)
    k = 0
    if C.avoidance:
        k = group_into(SW.Tbands, t, r, S, ST, SW.s_o, SW.d_o, SW.u_o, SW.gvel, SW.b_o, SW.members, SW.new_n,
                       SW.new_u, SW.new_d, SW.new_v)  # fmt: skip
    ds_, dd_, du_, dv_, src_ = SW.s_o[:k], SW.d_o[:k], SW.u_o[:k], SW.gvel[:k], SW.b_o[:k]
    _write_outputs(q, t, goal, ds_, dd_, du_, dv_, src_, A, S, C, AT, ST, fb, ib, bb, nb, ns, cap, qd, sat, info,
                   s_out, d_out, u_out, w_out)  # fmt: skip


@nrt_free
def _write_outputs(q, t, goal, ds_, dd_, du_, dv_, src_, A, S, C, AT, ST, fb, ib, bb, nb, ns, cap, qd, sat, info,
                   s_out, d_out, u_out, w_out):  # fmt: skip
    """:func:`control_into` (no world) on the detections, its results and the detections into
    the controller's outputs."""
    k = ds_.shape[0]
    n_active, nsat, res = control_into(q, t, goal, ds_, dd_, du_, dv_, src_, A, None, S, C, AT, ST, fb, ib, bb, nb,
                                       ns, cap, qd, w_out[:k], sat, False)  # fmt: skip
    info[0] = k
    info[1] = n_active
    info[2] = nsat
    info[3] = res
    for i in range(k):
        s_out[i] = ds_[i]
        d_out[i] = dd_[i]
        for a_ in range(3):
            u_out[i, a_] = du_[i, a_]


@njit(cache=True)
def py_control_ideal(t, k, B, O):
    """contarm.Controller.step with the ``k`` detections ``O.s_in, O.d_in, O.u_in, O.v_in`` given
    (ideal mode) at the pose ``O.q_in`` toward ``O.goal_in``: :func:`control_into`; results into
    ``O``.  Returns 0, or 1 (nothing done) when ``q`` or ``goal`` is not finite."""
    q, goal = O.q_in, O.goal_in
    if not _finite(q, goal):
        return 1
    _ideal_into(q, t, goal, O.s_in[:k], O.d_in[:k], O.u_in[:k], O.v_in[:k], B.A, B.S, B.C, B.AT, B.ST, O.fb, O.ib,
                O.bb, O.dims, O.qd, O.sat, O.info, O.s, O.d, O.u, O.weight)  # fmt: skip
    return 0


@nrt_free
def _ideal_into(q, t, goal, s, d, u, v, A, S, C, AT, ST, fb, ib, bb, dims, qd, sat, info, s_out, d_out, u_out,
                w_out):  # fmt: skip
    nb, ns, cap = dims[0], dims[1], dims[2]
    k = s.shape[0] if C.avoidance else 0
    src_ = carve(fb, ib, bb, q.shape[0], A.n, nb, ns, cap, AT.centers.shape[0])[0].b_o[:k]
    for i in range(k):
        src_[i] = -1
    _write_outputs(q, t, goal, s[:k], d[:k], u[:k], v[:k], src_, A, S, C, AT, ST, fb, ib, bb, nb, ns, cap, qd, sat,
                   info, s_out, d_out, u_out, w_out)  # fmt: skip


@njit(cache=True)
def py_band_readings(q, t, B, out):
    """The simulated band readings of pose ``q`` at time ``t`` into ``out (nb, nsens)``
    (contarm.sensing.SimulatedSensors)."""
    bs = B.S.band_s
    Tb = np.empty((bs.shape[0], 4, 4))
    Jb = np.empty((0, 6, q.shape[0]))
    kinematics(q, bs, B.A, Tb, Jb, False)
    out[:, :] = band_readings(Tb, t, B.W, B.S)
