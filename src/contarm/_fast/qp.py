"""The ``qp`` law in the compiled step: the QP of :mod:`contarm.planning._qp` built in numba and
solved by daqp's own C entry point, called from compiled code (no Python in the step).

daqp (the ``qp`` extra) is a C library; its Python module is a Cython extension that exports the
C function ``daqp_quadprog(DAQPResult *, DAQPProblem *, DAQPSettings *)``.  :func:`daqp_address`
finds that function with :mod:`ctypes`; its address travels in the controller record
(``Controller.qp_fn``) and :func:`_call3` (a numba intrinsic: an integer cast to a function
pointer and called) calls it, so the kernels stay cacheable (no address is baked into them).

The two structs are filled as arrays of 64-bit words, only with the fields that sit at the same
offsets in every daqp release from 0.5.0 to 0.9.1 and in the current source (read in their
``include/types.h`` and ``include/api.h``): ``DAQPProblem`` ``int n, m, ms`` then the pointers
``H, f, A, bupper, blower, sense``, every later field (hierarchy, problem type) zero;
``DAQPResult`` the pointers ``x, lam``, then ``fval, soft_slack`` and ``int exitflag`` at byte 32.
The buffers are 128 bytes, more than either struct, and ``settings = NULL`` makes daqp use its
defaults.  Random problems, feasible and not, solved here and through ``daqp.solve`` give the same
flags and minimisers (tests/test_qp.py).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ._jit import nrt_kept


def daqp_address() -> int:
    """The address of daqp's ``daqp_quadprog`` (the ``qp`` extra, imported here)."""
    import ctypes

    from .._extras import require

    daqp = require("daqp", "qp", "the qp law")
    lib = ctypes.CDLL(daqp.__file__)
    return int(ctypes.cast(lib.daqp_quadprog, ctypes.c_void_p).value)


@intrinsic
def _call3(typingctx, fn, a, b, c):
    """``((void (*)(void *, void *, void *)) fn)(a, b, c)`` for integer addresses."""
    sig = types.void(types.int64, types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p])
        fptr = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fptr, [builder.inttoptr(a_, i8p) for a_ in args[1:]])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def daqp_solve(fn, H, f, A, bupper, blower, x):
    """daqp on ``blower <= [x; A x] <= bupper`` (the ``n`` simple bounds first); writes ``x`` and
    returns daqp's exit flag (1 an optimum)."""
    n = f.shape[0]
    m = bupper.shape[0]
    sense = np.zeros(m, dtype=np.int32)
    lam = np.zeros(m)
    P = np.zeros(16, dtype=np.int64)
    R = np.zeros(16, dtype=np.int64)
    P[0] = n | (m << 32)
    P[1] = n
    P[2] = H.ctypes.data
    P[3] = f.ctypes.data
    P[4] = A.ctypes.data
    P[5] = bupper.ctypes.data
    P[6] = blower.ctypes.data
    P[7] = sense.ctypes.data
    R[0] = x.ctypes.data
    R[1] = lam.ctypes.data
    R[4] = -1000  # exitflag, overwritten by daqp
    _call3(fn, R.ctypes.data, P.ctypes.data, 0)
    flag = R[4] & 0xFFFFFFFF
    if flag >= 2**31:
        flag -= 2**32
    return flag


@njit(cache=True)
def damper_least(d, d_s, uu, vv, C):
    """The least allowed rate of a sensed distance ``d`` (Planner._damper_rate): ``-xi (d - d_s) /
    (d_i - d_s)``, plus the obstacle's approach speed along ``uu`` when that is fed forward."""
    least = -C.damper_gain * (d - d_s) / (C.damper_start - d_s)
    if C.obstacle_velocity:
        least += max(0.0, vv[0] * uu[0] + vv[1] * uu[1] + vv[2] * uu[2])
    return least


@njit(cache=True)
def tip_distance_behind(d, h, d_s, d_b, d_i):
    """The distance the tip's damper acts on (``contarm.planning._planner.tip_distance_behind``):
    ``d``, or for a goal behind the sensed surface (``h < 0``) ``d`` mapped from ``[d_b', d_i]``
    onto ``[d_s, d_i]`` (rest at ``d_b' = min(d_b, d_s - h)``), ``min(d, d_s)`` below ``d_b'``."""
    if h >= 0.0 or d_b <= d_s or d >= d_i:
        return d
    d_b = min(d_b, d_s - h)
    if d_b < d_i and d >= d_b:
        return d_s + (d - d_b) * (d_i - d_s) / (d_i - d_b)
    return min(d, d_s)


@njit(cache=True)
def qp_law(Je, ve, Ak, body_u, body_d, body_v, tip_u, tip_d, tip_v, att_u, att_sp, C, lo, hi, ST):
    """``(qdot, n_at_bounds)`` of the qp law (``contarm.planning.Planner._qp_step``).

    ``Ak (ko + nat, 3, dof)`` position Jacobians of the body detections then the attractor points;
    ``body_* (ko, ...)`` those detections' directions, distances, velocities; ``tip_*`` the tip's;
    ``att_u (nat, 3)`` toward each attractor, ``att_sp`` its speed; ``lo, hi`` the velocity box.
    A failed QP is ``qdot = 0``, counted in ``ST.counters[0]``.
    """
    dof = lo.shape[0]
    ko, kt, nat = body_d.shape[0], tip_d.shape[0], att_sp.shape[0]
    d_i = C.damper_start
    mu, mu_a = C.qp_tip_weight, C.qp_attractor_weight
    G = np.zeros((ko + kt, dof))
    g_lo = np.zeros(ko + kt)
    k = 0
    for i in range(ko + kt):
        if i < ko:
            d, d_s = body_d[i], C.damper_stop
            uu, vv = body_u[i], body_v[i]
        else:
            d, d_s = tip_d[i - ko], C.tip_damper_stop
            uu, vv = tip_u[i - ko], tip_v[i - ko]
        if d >= d_i:
            continue
        for j in range(dof):
            if i < ko:
                G[k, j] = uu[0] * Ak[i, 0, j] + uu[1] * Ak[i, 1, j] + uu[2] * Ak[i, 2, j]
            else:
                G[k, j] = uu[0] * Je[0, j] + uu[1] * Je[1, j] + uu[2] * Je[2, j]
        g_lo[k] = damper_least(d, d_s, uu, vv, C)
        k += 1
    # the Hessian W + mu Je^T Je + mu_a sum a a^T and f = -mu Je^T ve - mu_a sum a c
    H = np.zeros((dof, dof))
    f = np.zeros(dof)
    for a in range(dof):
        H[a, a] = 1.0 / C.winv[a]
        f[a] = -mu * (Je[0, a] * ve[0] + Je[1, a] * ve[1] + Je[2, a] * ve[2])
        for b in range(dof):
            H[a, b] += mu * (Je[0, a] * Je[0, b] + Je[1, a] * Je[1, b] + Je[2, a] * Je[2, b])
    for j in range(nat):
        r = np.empty(dof)
        for a in range(dof):
            r[a] = att_u[j, 0] * Ak[ko + j, 0, a] + att_u[j, 1] * Ak[ko + j, 1, a] + att_u[j, 2] * Ak[ko + j, 2, a]
        for a in range(dof):
            f[a] -= mu_a * r[a] * att_sp[j]
            for b in range(dof):
                H[a, b] += mu_a * r[a] * r[b]
    bu = np.empty(dof + k)
    bl = np.empty(dof + k)
    for j in range(dof):
        bu[j] = hi[j]
        bl[j] = lo[j]
    for i in range(k):
        bu[dof + i] = 1e30
        bl[dof + i] = g_lo[i]
    A = np.ascontiguousarray(G[:k])
    x = np.zeros(dof)
    flag = daqp_solve(C.qp_fn, H, f, A, bu, bl, x)
    ok = flag == 1  # (as planning._qp.solve_qp)
    for j in range(dof):
        if not math.isfinite(x[j]):
            ok = False
    if not ok:
        x[:] = 0.0
        ST.counters[0] += 1
    nsat = 0
    for j in range(dof):
        tol = 1e-9 * max(1.0, abs(x[j]))
        if x[j] <= lo[j] + tol or x[j] >= hi[j] - tol:
            nsat += 1
        x[j] = min(max(x[j], lo[j]), hi[j])
    return x, nsat


@nrt_kept
def qp_law_into(Je, ve, Ak, body_u, body_d, body_v, tip_u, tip_d, tip_v, att_u, att_sp, C, lo, hi, ST, out):
    """:func:`qp_law` into ``out (dof,)``, returning the joints at bounds (callable from the
    ``nrt_free`` step: the QP's own arrays are allocated and freed here)."""
    x, nsat = qp_law(Je, ve, Ak, body_u, body_d, body_v, tip_u, tip_d, tip_v, att_u, att_sp, C, lo, hi, ST)
    for j in range(out.shape[0]):
        out[j] = x[j]
    return nsat
