"""Compiled kinematics (numba): the twin of :mod:`contarm.kinematics` held equal to it by the tests.

The arm is packed once into plain arrays (:class:`PackedArm`):

* ``L0, r`` -- ``(N,)``; ``offsets`` -- ``(max(N-1, 1), 4, 4)``;
* ``base_idx`` -- ``(3,)`` int: the index in ``q`` of alpha, beta, z, or -1 when absent;
* ``model`` -- 0 exact, 1 modal; ``coef`` -- ``(4, K)``: the modal series of S, F, dS, dF in
  powers of u (zero-padded), or the 10-term series used below ``x = 0.5`` by the exact model.

Kernels write into caller-provided arrays: transforms ``(m, 4, 4)`` and Jacobians ``(m, 6, dof)``.
Micro-benchmark (benchmarks/bench_fast.py, this machine): positions and Jacobians at the 8 band
points of the paper's arm in about 2 microseconds.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..kinematics._series import _DF_C, _DS_C, _F_C, _S_C, modal_coefficients
from ._jit import nrt_free

SQRT3 = math.sqrt(3.0)
SWITCH = 0.5


PackedArm = namedtuple("PackedArm", "n dof L0 r offsets base_idx model coef lower upper body_radius seg_len_max")
PackedArm.__doc__ = """The arm as the kernels take it (a record: numba reads its fields by name).

``n`` sections, ``dof`` joints; ``L0, r (n,)``; ``offsets (max(n-1, 1), 4, 4)``; ``base_idx (3,)``;
``model`` 0 exact, 1 modal; ``coef (4, K)``; ``lower, upper (dof,)`` joint limits; ``body_radius``
(m); ``seg_len_max`` the largest section length (m): rest length + upper extension."""


def pack_arm(arm) -> PackedArm:
    n = arm.n_sections
    base_idx = np.full(3, -1, dtype=np.int64)
    for k, j in enumerate(arm.base_joints):
        base_idx[("alpha", "beta", "z").index(j)] = 3 * n + k
    if arm.model == "exact":
        cs = [_S_C, _F_C, _DS_C, _DF_C]
    else:
        cs = list(modal_coefficients(arm.modal_order))
    K = max(len(c) for c in cs)
    coef = np.zeros((4, K))
    for i, c in enumerate(cs):
        coef[i, : len(c)] = c
    offsets = arm.offsets if n > 1 else np.tile(np.eye(4), (1, 1, 1))
    return PackedArm(
        n=int(n),
        dof=int(arm.dof),
        L0=np.ascontiguousarray(arm.rest_length, dtype=np.float64),
        r=np.ascontiguousarray(arm.actuator_radius, dtype=np.float64),
        offsets=np.ascontiguousarray(offsets, dtype=np.float64),
        base_idx=base_idx,
        model=0 if arm.model == "exact" else 1,
        coef=coef,
        lower=np.ascontiguousarray(arm.lower),
        upper=np.ascontiguousarray(arm.upper),
        body_radius=float(arm.body_radius),
        seg_len_max=float(np.max(arm.rest_length + arm.extension[:, 1])),
    )


@nrt_free
def _horner(c, n, u):
    out = c[n - 1]
    for k in range(n - 2, -1, -1):
        out = out * u + c[k]
    return out


@nrt_free
def _nterms(c):
    n = c.shape[0]
    while n > 1 and c[n - 1] == 0.0:
        n -= 1
    return n


@nrt_free
def terms(u, model, coef):
    """S, F, dS/du, dF/du (see contarm.kinematics._series)."""
    if model == 1 or math.sqrt(u) < SWITCH:
        return (
            _horner(coef[0], _nterms(coef[0]), u),
            _horner(coef[1], _nterms(coef[1]), u),
            _horner(coef[2], _nterms(coef[2]), u),
            _horner(coef[3], _nterms(coef[3]), u),
        )
    x = math.sqrt(u)
    sn, cs = math.sin(x), math.cos(x)
    us = x * x
    return sn / x, (1.0 - cs) / us, (x * cs - sn) / (2.0 * us * x), (0.5 * x * sn - (1.0 - cs)) / (us * us)


@njit(cache=True, inline="always")
def terms_sf(u, model, coef):
    """S and F alone (what a point needs), as :func:`terms` computes them."""
    if model == 1 or math.sqrt(u) < SWITCH:
        return _horner(coef[0], _nterms(coef[0]), u), _horner(coef[1], _nterms(coef[1]), u)
    x = math.sqrt(u)
    return math.sin(x) / x, (1.0 - math.cos(x)) / (x * x)


@nrt_free
def curve_parameters(q, L0, r, La, aa, ba):
    """``(L, a, b)`` of every section into ``La, aa, ba (N,)`` (contarm.kinematics.curve_parameters)."""
    for k in range(L0.shape[0]):
        l1, l2, l3 = q[3 * k], q[3 * k + 1], q[3 * k + 2]
        La[k] = L0[k] + (l1 + l2 + l3) / 3.0
        aa[k] = (l2 + l3 - 2.0 * l1) / (3.0 * r[k])
        ba[k] = (l3 - l2) / (SQRT3 * r[k])


@nrt_free
def mm4(A, B, out):
    """out = A @ B for 4x4 (out must not alias A or B)."""
    for i in range(4):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j] + A[i, 3] * B[3, j]


@nrt_free
def section(L, a, b, xi, r, model, coef, T, dT, want):
    """Section transform at ``xi`` into ``T (4, 4)`` and, if ``want``, ``dT/dl_j`` into ``dT (3, 4, 4)``."""
    xi2 = xi * xi
    u = xi2 * (a * a + b * b)
    S, F, dS, dF = terms(u, model, coef)
    xa, xb = xi * a, xi * b
    # R = I + S W + F W^2 with W = skew(xi*(-b, a, 0))
    T[0, 0] = 1.0 - F * xa * xa
    T[0, 1] = -F * xa * xb
    T[0, 2] = S * xa
    T[1, 0] = -F * xa * xb
    T[1, 1] = 1.0 - F * xb * xb
    T[1, 2] = S * xb
    T[2, 0] = -S * xa
    T[2, 1] = -S * xb
    T[2, 2] = 1.0 - F * (xa * xa + xb * xb)
    Lxi = L * xi
    T[0, 3] = Lxi * F * xa
    T[1, 3] = Lxi * F * xb
    T[2, 3] = Lxi * S
    T[3, 0] = 0.0
    T[3, 1] = 0.0
    T[3, 2] = 0.0
    T[3, 3] = 1.0
    if not want:
        return
    ua = 2.0 * xi2 * a
    ub = 2.0 * xi2 * b
    # d/dL (position only), d/da, d/db as (rotation 3x3, position 3)
    pL0, pL1, pL2 = xi * F * xa, xi * F * xb, xi * S
    pa0 = Lxi * xi * (F + a * dF * ua)
    pa1 = Lxi * xi * b * dF * ua
    pa2 = Lxi * dS * ua
    pb0 = Lxi * xi * a * dF * ub
    pb1 = Lxi * xi * (F + b * dF * ub)
    pb2 = Lxi * dS * ub
    # dR/da = dS ua W + S Wa + dF ua W2 + F (Wa W + W Wa), Wa = xi (E02 - E20)
    sa, fa = dS * ua, dF * ua
    Ra00 = fa * (-xa * xa) + F * (-2.0 * xi * xa)
    Ra01 = fa * (-xa * xb) + F * (-xi * xb)
    Ra02 = sa * xa + S * xi
    Ra10 = fa * (-xa * xb) + F * (-xi * xb)
    Ra11 = fa * (-xb * xb)
    Ra12 = sa * xb
    Ra20 = sa * (-xa) - S * xi
    Ra21 = sa * (-xb)
    Ra22 = fa * (-(xa * xa + xb * xb)) + F * (-2.0 * xi * xa)
    # dR/db, Wb = xi (E12 - E21)
    sb, fb = dS * ub, dF * ub
    Rb00 = fb * (-xa * xa)
    Rb01 = fb * (-xa * xb) + F * (-xi * xa)
    Rb02 = sb * xa
    Rb10 = fb * (-xa * xb) + F * (-xi * xa)
    Rb11 = fb * (-xb * xb) + F * (-2.0 * xi * xb)
    Rb12 = sb * xb + S * xi
    Rb20 = sb * (-xa)
    Rb21 = sb * (-xb) - S * xi
    Rb22 = fb * (-(xa * xa + xb * xb)) + F * (-2.0 * xi * xb)
    gL = 1.0 / 3.0
    for j in range(3):
        if j == 0:
            ga, gb = -2.0 / (3.0 * r), 0.0
        elif j == 1:
            ga, gb = 1.0 / (3.0 * r), -1.0 / (SQRT3 * r)
        else:
            ga, gb = 1.0 / (3.0 * r), 1.0 / (SQRT3 * r)
        dT[j, 0, 0] = ga * Ra00 + gb * Rb00
        dT[j, 0, 1] = ga * Ra01 + gb * Rb01
        dT[j, 0, 2] = ga * Ra02 + gb * Rb02
        dT[j, 1, 0] = ga * Ra10 + gb * Rb10
        dT[j, 1, 1] = ga * Ra11 + gb * Rb11
        dT[j, 1, 2] = ga * Ra12 + gb * Rb12
        dT[j, 2, 0] = ga * Ra20 + gb * Rb20
        dT[j, 2, 1] = ga * Ra21 + gb * Rb21
        dT[j, 2, 2] = ga * Ra22 + gb * Rb22
        dT[j, 0, 3] = gL * pL0 + ga * pa0 + gb * pb0
        dT[j, 1, 3] = gL * pL1 + ga * pa1 + gb * pb1
        dT[j, 2, 3] = gL * pL2 + ga * pa2 + gb * pb2
        dT[j, 3, 0] = 0.0
        dT[j, 3, 1] = 0.0
        dT[j, 3, 2] = 0.0
        dT[j, 3, 3] = 0.0


@nrt_free
def _base_twist(Gc, w0, w1, w2, z):
    """The spatial derivative of a base rotation about axis ``w`` through ``(0, 0, z)``:
    ``[skew(w), -w x (0, 0, z)]`` into ``Gc (3, 4)``."""
    Gc[0, 1], Gc[0, 2] = -w2, w1
    Gc[1, 0], Gc[1, 2] = w2, -w0
    Gc[2, 0], Gc[2, 1] = -w1, w0
    Gc[0, 3] = -(w1 * z)
    Gc[1, 3] = w0 * z


@nrt_free
def _inv4(T, rigid, out):
    if rigid:
        for i in range(3):
            for j in range(3):
                out[i, j] = T[j, i]
        for i in range(3):
            out[i, 3] = -(out[i, 0] * T[0, 3] + out[i, 1] * T[1, 3] + out[i, 2] * T[2, 3])
        out[3, 0] = 0.0
        out[3, 1] = 0.0
        out[3, 2] = 0.0
        out[3, 3] = 1.0
    else:
        # a general affine inverse: the 3x3 block by its adjugate (the modal rotations are not
        # exactly orthogonal)
        m00, m01, m02 = T[0, 0], T[0, 1], T[0, 2]
        m10, m11, m12 = T[1, 0], T[1, 1], T[1, 2]
        m20, m21, m22 = T[2, 0], T[2, 1], T[2, 2]
        c00 = m11 * m22 - m12 * m21
        c01 = m02 * m21 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        c10 = m12 * m20 - m10 * m22
        c11 = m00 * m22 - m02 * m20
        c12 = m02 * m10 - m00 * m12
        c20 = m10 * m21 - m11 * m20
        c21 = m01 * m20 - m00 * m21
        c22 = m00 * m11 - m01 * m10
        inv = 1.0 / (m00 * c00 + m01 * c10 + m02 * c20)
        out[0, 0], out[0, 1], out[0, 2] = c00 * inv, c01 * inv, c02 * inv
        out[1, 0], out[1, 1], out[1, 2] = c10 * inv, c11 * inv, c12 * inv
        out[2, 0], out[2, 1], out[2, 2] = c20 * inv, c21 * inv, c22 * inv
        for i in range(3):
            out[i, 3] = -(out[i, 0] * T[0, 3] + out[i, 1] * T[1, 3] + out[i, 2] * T[2, 3])
        out[3, 0] = 0.0
        out[3, 1] = 0.0
        out[3, 2] = 0.0
        out[3, 3] = 1.0


#: the scratch of :func:`kinematics_into` for ``n`` sections and ``dof`` joints: ``Tb, tmp,
#: tmp2, Ti, Pi, Qk, Tl (4, 4)``, ``La, aa, ba (n,)``, ``Ttip, P (n, 4, 4)``, ``dTtip (n, 3, 4,
#: 4)``, ``G (dof, 3, 4)``, ``dTl (3, 4, 4)``
KinWork = namedtuple("KinWork", "Tb La aa ba Ttip dTtip P tmp tmp2 G Ti Pi Qk Tl dTl")


@njit(cache=True)
def new_kin_work(n, dof):
    return KinWork(
        np.empty((4, 4)), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 4, 4)), np.empty((n, 3, 4, 4)),
        np.empty((n, 4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((dof, 3, 4)), np.empty((4, 4)),
        np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((3, 4, 4)),
    )  # fmt: skip


@njit(cache=True)
def kinematics(q, s, arm, T_out, J_out, want):
    """Transforms ``T_out (m, 4, 4)`` and, if ``want``, Jacobians ``J_out (m, 6, dof)`` at arc
    parameters ``s (m,)`` of the arm record ``arm`` (:class:`PackedArm`)."""
    kinematics_into(q, s, arm, T_out, J_out, want, new_kin_work(arm.L0.shape[0], q.shape[0]))


@nrt_free
def kinematics_into(q, s, arm, T_out, J_out, want, K):
    """:func:`kinematics` in the buffers of ``K`` (:data:`KinWork`): no allocation."""
    L0, r, offsets, base_idx, model, coef = arm.L0, arm.r, arm.offsets, arm.base_idx, arm.model, arm.coef
    n = L0.shape[0]
    dof = q.shape[0]
    al = q[base_idx[0]] if base_idx[0] >= 0 else 0.0
    be = q[base_idx[1]] if base_idx[1] >= 0 else 0.0
    z = q[base_idx[2]] if base_idx[2] >= 0 else 0.0
    ca, sa, cb, sb = math.cos(al), math.sin(al), math.cos(be), math.sin(be)
    # Tb = Trans(0,0,z) Rx(al) Ry(be)
    Tb = K.Tb
    for i in range(4):
        for j in range(4):
            Tb[i, j] = 0.0
    Tb[0, 0] = cb
    Tb[0, 2] = sb
    Tb[1, 0] = sa * sb
    Tb[1, 1] = ca
    Tb[1, 2] = -sa * cb
    Tb[2, 0] = -ca * sb
    Tb[2, 1] = sa
    Tb[2, 2] = ca * cb
    Tb[2, 3] = z
    Tb[3, 3] = 1.0
    La, aa, ba = K.La, K.aa, K.ba
    curve_parameters(q, L0, r, La, aa, ba)
    Ttip, dTtip = K.Ttip, K.dTtip
    for k in range(n):
        section(La[k], aa[k], ba[k], 1.0, r[k], model, coef, Ttip[k], dTtip[k], want)
    P = K.P
    for i in range(4):
        for j in range(4):
            P[0, i, j] = Tb[i, j]
    tmp, tmp2 = K.tmp, K.tmp2
    for k in range(1, n):
        mm4(P[k - 1], Ttip[k - 1], tmp)
        mm4(tmp, offsets[k - 1], P[k])
    rigid = model == 0
    G = K.G
    if want:
        for c in range(dof):
            for a_ in range(3):
                for b_ in range(4):
                    G[c, a_, b_] = 0.0
        # base joints: G = dTb Tb^-1 (a twist): alpha about x through (0,0,z); beta about Rx e_y; z along e_z
        if base_idx[0] >= 0:
            _base_twist(G[base_idx[0]], 1.0, 0.0, 0.0, z)
        if base_idx[1] >= 0:
            _base_twist(G[base_idx[1]], 0.0, ca, sa, z)
        if base_idx[2] >= 0:
            G[base_idx[2], 2, 3] = 1.0
        Ti, Pi, Qk = K.Ti, K.Pi, K.Qk
        for k in range(n - 1):
            _inv4(Ttip[k], rigid, Ti)
            _inv4(P[k], rigid, Pi)
            mm4(Ti, Pi, Qk)
            for j in range(3):
                mm4(P[k], dTtip[k, j], tmp)
                mm4(tmp, Qk, tmp2)
                for a_ in range(3):
                    for b_ in range(4):
                        G[3 * k + j, a_, b_] = tmp2[a_, b_]
    Tl, dTl = K.Tl, K.dTl
    for m in range(s.shape[0]):
        i = int(math.floor(s[m]))
        if i > n - 1:
            i = n - 1
        xi = s[m] - i
        section(La[i], aa[i], ba[i], xi, r[i], model, coef, Tl, dTl, want)
        mm4(P[i], Tl, T_out[m])
        if not want:
            continue
        Tm = T_out[m]
        px, py, pz = Tm[0, 3], Tm[1, 3], Tm[2, 3]
        for c in range(dof):
            sec = c // 3 if c < 3 * n else -1
            if sec < i:
                J_out[m, 0, c] = G[c, 0, 0] * px + G[c, 0, 1] * py + G[c, 0, 2] * pz + G[c, 0, 3]
                J_out[m, 1, c] = G[c, 1, 0] * px + G[c, 1, 1] * py + G[c, 1, 2] * pz + G[c, 1, 3]
                J_out[m, 2, c] = G[c, 2, 0] * px + G[c, 2, 1] * py + G[c, 2, 2] * pz + G[c, 2, 3]
                J_out[m, 3, c] = 0.5 * (G[c, 2, 1] - G[c, 1, 2])
                J_out[m, 4, c] = 0.5 * (G[c, 0, 2] - G[c, 2, 0])
                J_out[m, 5, c] = 0.5 * (G[c, 1, 0] - G[c, 0, 1])
            elif sec > i:
                for rr in range(6):
                    J_out[m, rr, c] = 0.0
        Pm = P[i]
        for j in range(3):
            c = 3 * i + j
            for rr in range(3):
                J_out[m, rr, c] = Pm[rr, 0] * dTl[j, 0, 3] + Pm[rr, 1] * dTl[j, 1, 3] + Pm[rr, 2] * dTl[j, 2, 3]
            # w = vee(P_R dR_l R^T)
            for a_ in range(3):
                for b_ in range(3):
                    tmp[a_, b_] = Pm[a_, 0] * dTl[j, 0, b_] + Pm[a_, 1] * dTl[j, 1, b_] + Pm[a_, 2] * dTl[j, 2, b_]
            for a_ in range(3):
                for b_ in range(3):
                    tmp2[a_, b_] = tmp[a_, 0] * Tm[b_, 0] + tmp[a_, 1] * Tm[b_, 1] + tmp[a_, 2] * Tm[b_, 2]
            J_out[m, 3, c] = 0.5 * (tmp2[2, 1] - tmp2[1, 2])
            J_out[m, 4, c] = 0.5 * (tmp2[0, 2] - tmp2[2, 0])
            J_out[m, 5, c] = 0.5 * (tmp2[1, 0] - tmp2[0, 1])


def evaluate(pa: PackedArm, q, s, want_jacobian: bool = True):
    """Convenience wrapper: ``(T (m, 4, 4), J (m, 6, dof))`` (J zeros when not wanted)."""
    s = np.ascontiguousarray(s, dtype=np.float64)
    T = np.empty((len(s), 4, 4))
    J = np.empty((len(s), 6, pa.dof)) if want_jacobian else np.empty((0, 6, pa.dof))
    kinematics(np.ascontiguousarray(q, dtype=np.float64), s, pa, T, J, want_jacobian)
    return T, J


@njit(cache=True)
def base_frames(q, arm, P, La, aa, ba):
    """The frames of the section bases ``P (N, 4, 4)`` and the curve parameters ``La, aa, ba
    (N,)`` of pose ``q``: what :func:`point` needs (computed once per pose)."""
    base_frames_into(q, arm, P, La, aa, ba, np.empty((4, 4)), np.empty((3, 4, 4)), np.empty((4, 4)))


@nrt_free
def base_frames_into(q, arm, P, La, aa, ba, Tt, dT, tmp):
    """:func:`base_frames` with the scratch ``Tt, tmp (4, 4)``, ``dT (3, 4, 4)``: no allocation."""
    n = arm.L0.shape[0]
    al = q[arm.base_idx[0]] if arm.base_idx[0] >= 0 else 0.0
    be = q[arm.base_idx[1]] if arm.base_idx[1] >= 0 else 0.0
    z = q[arm.base_idx[2]] if arm.base_idx[2] >= 0 else 0.0
    ca, sa, cb, sb = math.cos(al), math.sin(al), math.cos(be), math.sin(be)
    for i in range(4):
        for j in range(4):
            P[0, i, j] = 0.0
    P[0, 0, 0] = cb
    P[0, 0, 2] = sb
    P[0, 1, 0] = sa * sb
    P[0, 1, 1] = ca
    P[0, 1, 2] = -sa * cb
    P[0, 2, 0] = -ca * sb
    P[0, 2, 1] = sa
    P[0, 2, 2] = ca * cb
    P[0, 2, 3] = z
    P[0, 3, 3] = 1.0
    curve_parameters(q, arm.L0, arm.r, La, aa, ba)
    for k in range(1, n):
        section(La[k - 1], aa[k - 1], ba[k - 1], 1.0, arm.r[k - 1], arm.model, arm.coef, Tt, dT, False)
        mm4(P[k - 1], Tt, tmp)
        mm4(tmp, arm.offsets[k - 1], P[k])


@njit(cache=True, inline="always")
def point(arm, P, La, aa, ba, s):
    """The neutral-axis point at arc parameter ``s``, from :func:`base_frames`: ``(x, y, z)``."""
    n = La.shape[0]
    i = int(math.floor(s))
    if i > n - 1:
        i = n - 1
    xi = s - i
    a, b, L = aa[i], ba[i], La[i]
    u = xi * xi * (a * a + b * b)
    S, F = terms_sf(u, arm.model, arm.coef)
    Lxi = L * xi
    x0 = Lxi * F * xi * a
    x1 = Lxi * F * xi * b
    x2 = Lxi * S
    return (
        P[i, 0, 0] * x0 + P[i, 0, 1] * x1 + P[i, 0, 2] * x2 + P[i, 0, 3],
        P[i, 1, 0] * x0 + P[i, 1, 1] * x1 + P[i, 1, 2] * x2 + P[i, 1, 3],
        P[i, 2, 0] * x0 + P[i, 2, 1] * x1 + P[i, 2, 2] * x2 + P[i, 2, 3],
    )


@nrt_free
def point_tangent(arm, P, La, aa, ba, i, xi):
    """Point and derivative ``dx/ds`` on section ``i`` (0-based) at ``xi``, from
    :func:`base_frames`: ``(x, y, z, dx, dy, dz)``; ``|dx/ds|`` is the section's length."""
    a, b, L = aa[i], ba[i], La[i]
    xa, xb = xi * a, xi * b
    u = xi * xi * (a * a + b * b)
    S, F = terms_sf(u, arm.model, arm.coef)
    Lxi = L * xi
    x0, x1, x2 = Lxi * F * xa, Lxi * F * xb, Lxi * S
    t0, t1, t2 = L * S * xa, L * S * xb, L * (1.0 - F * (xa * xa + xb * xb))
    return (
        P[i, 0, 0] * x0 + P[i, 0, 1] * x1 + P[i, 0, 2] * x2 + P[i, 0, 3],
        P[i, 1, 0] * x0 + P[i, 1, 1] * x1 + P[i, 1, 2] * x2 + P[i, 1, 3],
        P[i, 2, 0] * x0 + P[i, 2, 1] * x1 + P[i, 2, 2] * x2 + P[i, 2, 3],
        P[i, 0, 0] * t0 + P[i, 0, 1] * t1 + P[i, 0, 2] * t2,
        P[i, 1, 0] * t0 + P[i, 1, 1] * t1 + P[i, 1, 2] * t2,
        P[i, 2, 0] * t0 + P[i, 2, 1] * t1 + P[i, 2, 2] * t2,
    )


@nrt_free
def positions_into(q, s, arm, out, K):
    """:func:`positions` in the buffers of ``K`` (:data:`KinWork`: ``P, La, aa, ba``, and ``Tl,
    dTl, tmp`` for the chain): no allocation."""
    P, La, aa, ba = K.P, K.La, K.aa, K.ba
    base_frames_into(q, arm, P, La, aa, ba, K.Tl, K.dTl, K.tmp)
    for m in range(s.shape[0]):
        out[m, 0], out[m, 1], out[m, 2] = point(arm, P, La, aa, ba, s[m])


@njit(cache=True)
def positions(q, s, arm, out):
    """Neutral-axis points only, ``out (m, 3)``: the section base frames once, then at each point
    only the position ``P_i (L xi [F xi a, F xi b, S], 1)``."""
    n = arm.L0.shape[0]
    P = np.empty((n, 4, 4))
    La, aa, ba = np.empty(n), np.empty(n), np.empty(n)
    base_frames(q, arm, P, La, aa, ba)
    for m in range(s.shape[0]):
        out[m, 0], out[m, 1], out[m, 2] = point(arm, P, La, aa, ba, s[m])
