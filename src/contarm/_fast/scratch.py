"""The scratch of one control step, carved from three flat buffers (float64, int64, bool).

A control step (:func:`.control.control_into`) needs some 70 small arrays: the kinematics'
section frames, the grouped detections, the tasks' Jacobians, the laws' products.  Allocated one
by one they cost ~120 allocations per step (measured with ``NUMBA_NRT_STATS``), most of the
step's time after its arithmetic; carved as views of three buffers made once (the
:class:`contarm.Controller` keeps them between calls) they cost nothing.

:func:`carve` must be called from ``nrt_free`` kernels only: its views carry no reference of
their own (a kernel with reference counting would release them as if they did).  The buffers'
sizes are :func:`sizes` of the same dimensions (a test holds the two layouts equal).

Dimensions: ``dof`` joints, ``n`` sections, ``nb`` bands and ``ns`` sensors per band (the
grouping of raw readings; 0 when the detections come grouped), ``cap`` detections at most,
``na`` attractors.  Tasks: ``rows = 2 cap + na`` (body rows doubled by ideal sensing's secant
pass), the laws' buffers ``K = max(rows, 3)``.
"""

from __future__ import annotations

from collections import namedtuple

from numba import njit

from ._jit import nrt_free
from .kinematics import KinWork
from .laws import Work

#: the step's buffers (see :func:`sizes` for their shapes); ``K`` the kinematics'
#: (:data:`.kinematics.KinWork`), ``L`` the laws' (:data:`.laws.Work`)
StepWork = namedtuple(
    "StepWork",
    "K Tbands s_o d_o u_o gvel b_o members new_n new_u new_d new_v att_s att_u att_sp body_s body_d body_u body_v "
    "body_o tip_d tip_u tip_v tip_o s_tasks T J Je Ak ve ve_d lo hi wdet qd u pk weight critical s_all q1 p0 p1 fm "
    "nm s_m pm0 pm1 rscale paired L",
)


@njit(cache=True)
def sizes(dof, n, nb, ns, cap, na):
    """``(floats, ints, bools)``: the lengths of the three buffers :func:`carve` divides."""
    rows = 2 * cap + na
    K = max(rows, 3)
    tr = 1 + cap + na
    kin = 16 + 3 * n + 16 * n + 48 * n + 16 * n + 16 + 16 + 12 * dof + 16 * 4 + 48
    f = kin + 16 * nb
    f += cap + cap + 3 * cap + 3 * cap + 3 * nb * ns + nb * ns + nb * ns  # grouping
    f += na + 3 * na + na  # attractors
    f += cap + 2 * cap + 6 * cap + 6 * cap + 2 * cap + 6 * cap + 6 * cap  # body, tip (doubled)
    f += tr + 16 * tr + 6 * dof * tr + 3 * dof + rows * 3 * dof  # tasks
    f += 3 + 3 + dof + dof + cap + dof  # ve, ve_d, lo, hi, wdet, qd
    f += 3 * rows + 3 * rows + rows  # u, pk, weight
    f += cap + dof + 3 * cap + 3 * cap + 1 + 3  # secant pass
    f += rows  # the body rows' weight factors (secant pass)
    f += 2 * n + 6 * n + 6 * n  # the step's motion (control._limit_motion: MOTION_POINTS = 2 per section)
    f += 3 * K * dof + K * K + 2 * K + 3 * dof + 9 + dof * dof + dof * K + 7 * dof + 3 + 3 * K  # laws
    i = cap + ns + nb + cap + cap
    b = rows + dof + K + cap
    return f, i, b


@nrt_free
def _v1(buf, o, a):
    return buf[o : o + a], o + a


@nrt_free
def _v2(buf, o, a, b):
    return buf[o : o + a * b].reshape((a, b)), o + a * b


@nrt_free
def _v3(buf, o, a, b, c):
    return buf[o : o + a * b * c].reshape((a, b, c)), o + a * b * c


@nrt_free
def _v4(buf, o, a, b, c, d):
    return buf[o : o + a * b * c * d].reshape((a, b, c, d)), o + a * b * c * d


@nrt_free
def carve(fb, ib, bb, dof, n, nb, ns, cap, na):
    """The :data:`StepWork` views of ``fb, ib, bb`` (lengths :func:`sizes`) and the three end
    offsets (for the test of the layout).  Only from ``nrt_free`` kernels (module docstring)."""
    rows = 2 * cap + na
    K = max(rows, 3)
    tr = 1 + cap + na
    o = 0
    Tb, o = _v2(fb, o, 4, 4)
    La, o = _v1(fb, o, n)
    aa, o = _v1(fb, o, n)
    ba, o = _v1(fb, o, n)
    Ttip, o = _v3(fb, o, n, 4, 4)
    dTtip, o = _v4(fb, o, n, 3, 4, 4)
    P, o = _v3(fb, o, n, 4, 4)
    tmp, o = _v2(fb, o, 4, 4)
    tmp2, o = _v2(fb, o, 4, 4)
    G, o = _v3(fb, o, dof, 3, 4)
    Ti, o = _v2(fb, o, 4, 4)
    Pi, o = _v2(fb, o, 4, 4)
    Qk, o = _v2(fb, o, 4, 4)
    Tl, o = _v2(fb, o, 4, 4)
    dTl, o = _v3(fb, o, 3, 4, 4)
    kin = KinWork(Tb, La, aa, ba, Ttip, dTtip, P, tmp, tmp2, G, Ti, Pi, Qk, Tl, dTl)
    Tbands, o = _v3(fb, o, nb, 4, 4)
    s_o, o = _v1(fb, o, cap)
    d_o, o = _v1(fb, o, cap)
    u_o, o = _v2(fb, o, cap, 3)
    gvel, o = _v2(fb, o, cap, 3)
    new_u, o = _v3(fb, o, nb, ns, 3)
    new_d, o = _v2(fb, o, nb, ns)
    new_v, o = _v2(fb, o, nb, ns)
    att_s, o = _v1(fb, o, na)
    att_u, o = _v2(fb, o, na, 3)
    att_sp, o = _v1(fb, o, na)
    body_s, o = _v1(fb, o, cap)
    body_d, o = _v1(fb, o, 2 * cap)
    body_u, o = _v2(fb, o, 2 * cap, 3)
    body_v, o = _v2(fb, o, 2 * cap, 3)
    tip_d, o = _v1(fb, o, 2 * cap)
    tip_u, o = _v2(fb, o, 2 * cap, 3)
    tip_v, o = _v2(fb, o, 2 * cap, 3)
    s_tasks, o = _v1(fb, o, tr)
    T, o = _v3(fb, o, tr, 4, 4)
    J, o = _v3(fb, o, tr, 6, dof)
    Je, o = _v2(fb, o, 3, dof)
    Ak, o = _v3(fb, o, rows, 3, dof)
    ve, o = _v1(fb, o, 3)
    ve_d, o = _v1(fb, o, 3)
    lo, o = _v1(fb, o, dof)
    hi, o = _v1(fb, o, dof)
    wdet, o = _v1(fb, o, cap)
    qd, o = _v1(fb, o, dof)
    u, o = _v2(fb, o, rows, 3)
    pk, o = _v2(fb, o, rows, 3)
    weight, o = _v1(fb, o, rows)
    s_all, o = _v1(fb, o, cap)
    q1, o = _v1(fb, o, dof)
    p0, o = _v2(fb, o, cap, 3)
    p1, o = _v2(fb, o, cap, 3)
    fm, o = _v1(fb, o, 1)
    nm, o = _v2(fb, o, 1, 3)
    rscale, o = _v1(fb, o, rows)
    s_m, o = _v1(fb, o, 2 * n)
    pm0, o = _v2(fb, o, 2 * n, 3)
    pm1, o = _v2(fb, o, 2 * n, 3)
    X, o = _v2(fb, o, K, dof)
    D, o = _v2(fb, o, K, dof)
    MN, o = _v2(fb, o, K, dof)
    M, o = _v2(fb, o, K, K)
    b, o = _v1(fb, o, K)
    e, o = _v1(fb, o, K)
    Xe, o = _v2(fb, o, 3, dof)
    Me, o = _v2(fb, o, 3, 3)
    N, o = _v2(fb, o, dof, dof)
    NX, o = _v2(fb, o, dof, K)
    lqd, o = _v1(fb, o, dof)
    y, o = _v1(fb, o, dof)
    z, o = _v1(fb, o, dof)
    acc, o = _v1(fb, o, dof)
    qfix, o = _v1(fb, o, dof)
    w, o = _v1(fb, o, dof)
    over, o = _v1(fb, o, dof)
    ve2, o = _v1(fb, o, 3)
    pk2, o = _v2(fb, o, K, 3)
    oi = 0
    b_o, oi = _v1(ib, oi, cap)
    members, oi = _v1(ib, oi, ns)
    new_n, oi = _v1(ib, oi, nb)
    body_o, oi = _v1(ib, oi, cap)
    tip_o, oi = _v1(ib, oi, cap)
    ob = 0
    critical, ob = _v1(bb, ob, rows)
    fixed, ob = _v1(bb, ob, dof)
    late, ob = _v1(bb, ob, K)
    paired, ob = _v1(bb, ob, cap)
    law = Work(X, D, MN, M, b, e, Xe, Me, N, NX, lqd, y, z, acc, qfix, w, over, fixed, ve2, pk2, late)
    sw = StepWork(
        kin, Tbands, s_o, d_o, u_o, gvel, b_o, members, new_n, new_u, new_d, new_v, att_s, att_u, att_sp, body_s,
        body_d, body_u, body_v, body_o, tip_d, tip_u, tip_v, tip_o, s_tasks, T, J, Je, Ak, ve, ve_d, lo, hi, wdet, qd,
        u, pk, weight, critical, s_all, q1, p0, p1, fm, nm, s_m, pm0, pm1, rscale, paired, law,
    )  # fmt: skip
    return sw, o, oi, ob


@nrt_free
def carved_ends(fb, ib, bb, dof, n, nb, ns, cap, na):
    """The end offsets of :func:`carve` (what a test compares with :func:`sizes`)."""
    _sw, o, oi, ob = carve(fb, ib, bb, dof, n, nb, ns, cap, na)
    return o, oi, ob
