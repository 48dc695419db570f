"""The task-priority laws of the compiled step (the twin of :mod:`contarm.planning._laws`),
written without allocation: every product, pseudo-inverse and null-space projector goes into the
buffers of one :class:`Work` record, made once per control step (:func:`new_work`) and passed to
``nrt_free`` kernels (no reference counting, no allocation, no BLAS call).

Why: the step's laws are solved up to ``dof`` times per step (the saturation of joint limits
re-solves the tasks after fixing each saturated joint); written with ``@`` and fresh arrays they
made some 25 allocations and 9 BLAS calls per solve, which was most of the control step's time
for matrices of 3 to 12 rows (measured in BENCHMARKS.md).  The operations are those of the numpy
twin in the same order, so the two paths give the same trajectories (to rounding).

Shapes: ``dof`` joints; ``Je (3, dof)`` the tip's position Jacobian; task ``i`` has the position
Jacobian ``Ak[i] (3, dof)``, the unit direction ``u[i]``, the desired velocity ``pk[i]`` and the
weight ``weight[i]`` (inactive when ``<= 0``).  A pseudo-inverse ``P = W^-1 A^T (A W^-1 A^T +
lam^2 I)^-1 (dof, r)`` is kept as ``X = P^T (r, dof)``.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from ._jit import nrt_free

#: contarm.planning._laws.PROMOTE_TOL (a test holds them equal)
PROMOTE_TOL = 1e-9

#: the buffers of one control step's laws, for ``dof`` joints and ``K = max(tasks, 3)`` rows:
#: ``X, D, MN (K, dof)``, ``M (K, K)``, ``b, e (K,)``; the tip's ``Xe (3, dof)``, ``Me (3, 3)``;
#: ``N (dof, dof)``, ``NX (dof, K)``; ``qd, y, z, acc, qfix, w, over (dof,)``, ``fixed (dof,)`` bool;
#: ``ve2 (3,)``, ``pk2 (K, 3)``, ``late (K,)`` bool
Work = namedtuple("Work", "X D MN M b e Xe Me N NX qd y z acc qfix w over fixed ve2 pk2 late")


@njit(cache=True)
def new_work(dof, tasks):
    K = max(tasks, 3)
    return Work(
        np.empty((K, dof)), np.empty((K, dof)), np.empty((K, dof)), np.empty((K, K)), np.empty(K), np.empty(K),
        np.empty((3, dof)), np.empty((3, 3)), np.empty((dof, dof)), np.empty((dof, K)),
        np.empty(dof), np.empty(dof), np.empty(dof), np.empty(dof), np.empty(dof), np.empty(dof), np.empty(dof),
        np.zeros(dof, dtype=np.bool_), np.empty(3), np.empty((K, 3)), np.zeros(K, dtype=np.bool_),
    )  # fmt: skip


# ------------------------------------------------------------------ small dense kernels
@nrt_free
def mat_mul(A, B, out):
    """``out = A @ B`` (``A (r, k)``, ``B (k, c)``, ``out (r, c)``; each entry summed in the
    order of ``k``, the loop over ``c`` innermost so that it vectorises)."""
    r, k, c = A.shape[0], A.shape[1], B.shape[1]
    for i in range(r):
        for j in range(c):
            out[i, j] = 0.0
        for m in range(k):
            a = A[i, m]
            for j in range(c):
                out[i, j] += a * B[m, j]


@nrt_free
def tmat_mul(X, B, out):
    """``out = X^T @ B`` (``X (k, r)``, ``B (k, c)``, ``out (r, c)``)."""
    k, r, c = X.shape[0], X.shape[1], B.shape[1]
    for i in range(r):
        for j in range(c):
            out[i, j] = 0.0
    for m in range(k):
        for i in range(r):
            a = X[m, i]
            for j in range(c):
                out[i, j] += a * B[m, j]


@nrt_free
def mat_vec(A, x, out):
    """``out = A @ x``."""
    for i in range(A.shape[0]):
        acc = 0.0
        for m in range(A.shape[1]):
            acc += A[i, m] * x[m]
        out[i] = acc


@nrt_free
def tmat_vec(X, x, out):
    """``out = X^T @ x``."""
    for i in range(X.shape[1]):
        out[i] = 0.0
    for m in range(X.shape[0]):
        a = x[m]
        for i in range(X.shape[1]):
            out[i] += X[m, i] * a


@nrt_free
def pinv_into(Am, winv, lam, X, M):
    """``X = P^T (r, dof)`` of the weighted damped pseudo-inverse of ``Am (r, dof)``
    (contarm.planning.pinv_w: ``(A W^-1 A^T + lam^2 I)^-1 A W^-1``, by Gaussian elimination with
    partial pivoting); ``M (r, r)`` is scratch."""
    r, dof = Am.shape
    for i in range(r):
        for j in range(dof):
            X[i, j] = Am[i, j] * winv[j]
    for i in range(r):
        for k in range(r):
            acc = 0.0
            for j in range(dof):
                acc += X[i, j] * Am[k, j]
            M[i, k] = acc
        M[i, i] += lam * lam
    for c in range(r):
        p = c
        big = abs(M[c, c])
        for i in range(c + 1, r):
            if abs(M[i, c]) > big:
                p, big = i, abs(M[i, c])
        if p != c:
            for j in range(r):
                M[c, j], M[p, j] = M[p, j], M[c, j]
            for j in range(dof):
                X[c, j], X[p, j] = X[p, j], X[c, j]
        piv = M[c, c]
        for i in range(c + 1, r):
            f = M[i, c] / piv
            if f != 0.0:
                for j in range(c + 1, r):
                    M[i, j] -= f * M[c, j]
                for j in range(dof):
                    X[i, j] -= f * X[c, j]
    for c in range(r - 1, -1, -1):
        for j in range(dof):
            acc = X[c, j]
            for i in range(c + 1, r):
                acc -= M[c, i] * X[i, j]
            X[c, j] = acc / M[c, c]


@nrt_free
def put_row(D, b, r, Ak, u, pk, weight, i):
    """Row ``r`` of the distance law's system from task ``i``: ``D[r] = w_i u_i^T A_i``,
    ``b[r] = w_i u_i . p_i`` (contarm.planning._laws.weighted_rows)."""
    for j in range(D.shape[1]):
        D[r, j] = weight[i] * (u[i, 0] * Ak[i, 0, j] + u[i, 1] * Ak[i, 1, j] + u[i, 2] * Ak[i, 2, j])
    b[r] = weight[i] * (u[i, 0] * pk[i, 0] + u[i, 1] * pk[i, 1] + u[i, 2] * pk[i, 2])


# ------------------------------------------------------------------ the laws
@nrt_free
def _level(Mr, b, winv, lam, W):
    """One level of contarm.planning.solve_levels on ``(W.qd, W.N)``, in place: the rows
    ``Mr (r, dof) qdot = b (r,)``.  ``N P`` is formed once (``NX = N X^T``, ``dof x r``): then
    ``qd += NX (b - Mr qd)`` and ``N -= NX (Mr N)``, the twin's ``N (P v)`` and ``N (P MN)``
    associated the other way (2 dof^2 r operations instead of dof^3)."""
    r = Mr.shape[0]
    dof = W.qd.shape[0]
    MN, X, e, NX, N = W.MN[:r], W.X[:r], W.e[:r], W.NX, W.N
    mat_mul(Mr, N, MN)
    pinv_into(MN, winv, lam, X, W.M[:r, :r])
    mat_vec(Mr, W.qd, e)
    for i in range(r):
        e[i] = b[i] - e[i]
    for i in range(dof):
        for c in range(r):
            acc = 0.0
            for m in range(dof):
                acc += N[i, m] * X[c, m]
            NX[i, c] = acc
    for i in range(dof):
        acc = 0.0
        for c in range(r):
            acc += NX[i, c] * e[c]
        W.qd[i] += acc
        for c in range(r):
            a = NX[i, c]
            for j in range(dof):
                N[i, j] -= a * MN[c, j]


@nrt_free
def _identity(N):
    for i in range(N.shape[0]):
        for j in range(N.shape[1]):
            N[i, j] = 1.0 if i == j else 0.0


@nrt_free
def solve_first(Je, ve, Ak, u, pk, weight, first, winv, lam, W, out):
    """The distance law with the rows ``first`` above the tip task (contarm.planning.solve_tasks
    with ``first``): three levels, into ``out``."""
    k = weight.shape[0]
    ntop, nrest = 0, 0
    for i in range(k):
        if weight[i] > 0:
            if first[i]:
                ntop += 1
            else:
                nrest += 1
    D, b = W.D, W.b
    it, ir = 0, ntop
    for i in range(k):
        if weight[i] <= 0:
            continue
        if first[i]:
            put_row(D, b, it, Ak, u, pk, weight, i)
            it += 1
        else:
            put_row(D, b, ir, Ak, u, pk, weight, i)
            ir += 1
    for j in range(W.qd.shape[0]):
        W.qd[j] = 0.0
    _identity(W.N)
    _level(D[:ntop], b[:ntop], winv, lam, W)
    _level(Je, ve, winv, lam, W)  # (a level does not write D nor b)
    if nrest > 0:
        _level(D[ntop : ntop + nrest], b[ntop : ntop + nrest], winv, lam, W)
    for j in range(out.shape[0]):
        out[j] = W.qd[j]


@nrt_free
def solve_tasks(law, Je, ve, Ak, u, pk, weight, winv, lam, W, out):
    """One law (contarm.planning.solve_tasks; ``law`` 0 paper, 1 chiaverini, 2 distance) into ``out``."""
    dof = Je.shape[1]
    Xe = W.Xe
    pinv_into(Je, winv, lam, Xe, W.Me)
    qd = W.qd
    tmat_vec(Xe, ve, qd)
    na = 0
    for i in range(weight.shape[0]):
        if weight[i] > 0:
            na += 1
    if na == 0:
        for j in range(dof):
            out[j] = qd[j]
        return
    N = W.N
    tmat_mul(Xe, Je, N)
    for i in range(dof):
        for j in range(dof):
            N[i, j] = (1.0 if i == j else 0.0) - N[i, j]
    y, z, acc = W.y, W.z, W.acc
    if law == 2:
        D, b, e = W.D[:na], W.b[:na], W.e[:na]
        r = 0
        for i in range(weight.shape[0]):
            if weight[i] > 0:
                put_row(D, b, r, Ak, u, pk, weight, i)
                r += 1
        DN, X = W.MN[:na], W.X[:na]
        mat_mul(D, N, DN)
        pinv_into(DN, winv, lam, X, W.M[:na, :na])
        mat_vec(D, qd, e)
        for i in range(na):
            e[i] = b[i] - e[i]
        tmat_vec(X, e, y)
        mat_vec(N, y, z)
        for j in range(dof):
            out[j] = qd[j] + z[j]
        return
    AN, X, e = W.MN[:3], W.X[:3], W.e[:3]
    if law == 0:
        for j in range(dof):
            acc[j] = qd[j]
        for i in range(weight.shape[0]):
            if weight[i] <= 0:
                continue
            Ai = Ak[i]
            mat_mul(Ai, N, AN)
            pinv_into(AN, winv, lam, X, W.M[:3, :3])
            mat_vec(Ai, qd, e)
            for a_ in range(3):
                e[a_] = pk[i, a_] - e[a_]
            tmat_vec(X, e, y)
            for j in range(dof):
                acc[j] += weight[i] * y[j]
        for j in range(dof):
            out[j] = acc[j]
        return
    for j in range(dof):
        acc[j] = 0.0
    for i in range(weight.shape[0]):
        if weight[i] <= 0:
            continue
        pinv_into(Ak[i], winv, lam, X, W.M[:3, :3])
        tmat_vec(X, pk[i], y)
        for j in range(dof):
            acc[j] += weight[i] * y[j]
    mat_vec(N, acc, z)
    for j in range(dof):
        out[j] = qd[j] + z[j]


@nrt_free
def solve_promoting(law, Je, ve, Ak, u, pk, weight, critical, project, winv, lam, W, out):
    """contarm.planning.solve_promoting into ``out``: the law, then (distance law) again with the
    critical rows the first solution leaves approaching faster than they ask above the tip task
    (or, with ``project``, the least W-norm change of the first solution that meets them)."""
    solve_tasks(law, Je, ve, Ak, u, pk, weight, winv, lam, W, out)
    if law != 2:
        return
    k = weight.shape[0]
    late = W.late
    nl = 0
    for i in range(k):
        late[i] = False
        if not critical[i] or weight[i] <= 0:
            continue
        rate, want = 0.0, 0.0
        for a_ in range(3):
            acc = 0.0
            for j in range(out.shape[0]):
                acc += Ak[i, a_, j] * out[j]
            rate += u[i, a_] * acc
            want += u[i, a_] * pk[i, a_]
        if rate < want - PROMOTE_TOL:
            late[i] = True
            nl += 1
    if nl == 0:
        return
    if project:
        D, b, e, X = W.D[:nl], W.b[:nl], W.e[:nl], W.X[:nl]
        r = 0
        for i in range(k):
            if late[i]:
                put_row(D, b, r, Ak, u, pk, weight, i)
                r += 1
        pinv_into(D, winv, lam, X, W.M[:nl, :nl])
        mat_vec(D, out, e)
        for i in range(nl):
            e[i] = b[i] - e[i]
        tmat_vec(X, e, W.y)
        for j in range(out.shape[0]):
            out[j] += W.y[j]
        return
    solve_first(Je, ve, Ak, u, pk, weight, late[:k], winv, lam, W, out)


@nrt_free
def saturate_limits(law, Je, ve, Ak, u, pk, weight, critical, project, winv, lam, lo, hi, W, qd):
    """contarm.planning.saturate_limits around :func:`solve_promoting`: ``qd (dof,)`` written,
    ``W.fixed`` the saturated joints; returns their number."""
    dof = winv.shape[0]
    k = Ak.shape[0]
    fixed, qfix, w, over, ve2, pk2 = W.fixed, W.qfix, W.w, W.over, W.ve2, W.pk2[:k]
    for j in range(dof):
        fixed[j] = False
        qfix[j] = 0.0
        w[j] = winv[j]
        qd[j] = 0.0
    for _ in range(dof):
        for a_ in range(3):
            acc = 0.0
            for j in range(dof):
                acc += Je[a_, j] * qfix[j]
            ve2[a_] = ve[a_] - acc
        for i in range(k):
            for a_ in range(3):
                acc = 0.0
                for j in range(dof):
                    acc += Ak[i, a_, j] * qfix[j]
                pk2[i, a_] = pk[i, a_] - acc
        solve_promoting(law, Je, ve2, Ak, u, pk2, weight, critical, project, w, lam, W, qd)
        omax = 0.0
        for j in range(dof):
            qd[j] += qfix[j]
            over[j] = 0.0
            if not fixed[j]:
                over[j] = max(qd[j] - hi[j], 0.0) + max(lo[j] - qd[j], 0.0)
                if over[j] > omax:
                    omax = over[j]
        if omax <= 1e-15:
            break
        jmax = 0
        while over[jmax] < omax - 1e-12 * max(1.0, omax):
            jmax += 1
        fixed[jmax] = True
        qfix[jmax] = min(max(qd[jmax], lo[jmax]), hi[jmax])
        w[jmax] = 0.0
    nsat = 0
    for j in range(dof):
        qd[j] = min(max(qd[j], lo[j]), hi[j])
        if fixed[j]:
            nsat += 1
    return nsat


# ------------------------------------------------------------------ called with fresh buffers
# (tests, and callers outside the step)
@njit(cache=True)
def solve_tasks_new(law, Je, ve, Ak, u, pk, weight, winv, lam):
    out = np.empty(Je.shape[1])
    solve_tasks(law, Je, ve, Ak, u, pk, weight, winv, lam, new_work(Je.shape[1], weight.shape[0]), out)
    return out


@njit(cache=True)
def solve_promoting_new(law, Je, ve, Ak, u, pk, weight, critical, project, winv, lam):
    out = np.empty(Je.shape[1])
    W = new_work(Je.shape[1], weight.shape[0])
    solve_promoting(law, Je, ve, Ak, u, pk, weight, critical, project, winv, lam, W, out)
    return out
