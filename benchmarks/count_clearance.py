"""What the compiled whole-body clearance does per pose along the paper-tube plan: a Python port of
``contarm._fast.control.clearance_into`` (the closed-form model) that calls the same compiled
pieces (``_eval_batch``, ``_prune``) and counts the exact distances (warm start, first grid,
refinement), the chord bounds and the rounds, per pose.  The optional argument is the first grid's
intervals per section (the compiled code's ``COARSE`` by default), to see what another grid would do.

    python benchmarks/count_clearance.py [COARSE]
"""

import math
import sys

import numpy as np

import contarm
from contarm._fast import control as K
from contarm._fast.kinematics import base_frames_into
from contarm.planning import Planner

COARSE = int(sys.argv[1]) if len(sys.argv) > 1 else K.COARSE
tube = contarm.example("paper-tube")
fb = Planner(tube, "numba").fast
A, W = fb.A, fb.W
res = contarm.plan(tube)
Q, TT = np.ascontiguousarray(res.q), np.ascontiguousarray(res.t)
n = A.n
CW = K.new_clear_work(n, 3 * (n * COARSE + 1) + 64)
tot = dict(warm=0, grid=0, refine=0, chords=0, rounds=0)
hint = [-1.0]
vals = []
for qi in range(len(Q)):
    q, t = Q[qi], TT[qi]
    P, La, aa, ba = CW.P, CW.La, CW.aa, CW.ba
    base_frames_into(q, A, P, La, aa, ba, CW.Tt, CW.dT, CW.tmp)
    Ls, kap = CW.Ls, CW.kap
    for i in range(n):
        Ls[i] = La[i]
        kap[i] = math.sqrt(aa[i] ** 2 + ba[i] ** 2) / La[i]
    m0 = n * COARSE + 1
    X, N, D, f, sv, fo = CW.X, CW.N, CW.D, CW.f, CW.sv, CW.fo
    best_v = np.inf
    if hint[0] >= 0:
        for j in range(5):
            sv[j] = min(max(hint[0] + (j - 2) * 0.004, 0.0), float(n))
        K._eval_batch(A, W, t, P, La, aa, ba, sv, 5, X, D, N, f, fo)
        tot["warm"] += 5
        for j in range(5):
            if f[j] < best_v:
                best_v, best_s = f[j], sv[j]
    for j in range(m0):
        sv[j] = j / COARSE
    sv[m0 - 1] = float(n)
    K._eval_batch(A, W, t, P, La, aa, ba, sv, m0, X, D, N, f, fo)
    tot["grid"] += m0
    for j in range(m0):
        if f[j] < best_v:
            best_v, best_s = f[j], sv[j]
    ia, ib, fa, fb_, xa, xb, isec, cb, cbo = CW.ia, CW.ib, CW.fa, CW.fb, CW.xa, CW.xb, CW.isec, CW.cb, CW.cbo
    thr = best_v - K.ACC
    c = 0
    for j in range(m0 - 1):
        i = j // COARSE
        if 0.5 * (f[j] + f[j + 1] - Ls[i] / COARSE) < thr:
            ia[c], ib[c], fa[c], fb_[c], isec[c] = sv[j], sv[j + 1], f[j], f[j + 1], i
            xa[c] = X[j]
            xb[c] = X[j + 1]
            c += 1
    tot["chords"] += c
    nl = K._prune(W, t, ia, ib, fa, fb_, xa, xb, isec, 0, c, Ls, kap, thr, cb, cbo)
    while nl > 0:
        tot["rounds"] += 1
        for r in range(nl):
            sv[r] = 0.5 * (ia[r] + ib[r])
        K._eval_batch(A, W, t, P, La, aa, ba, sv, nl, X, D, N, f, fo)
        tot["refine"] += nl
        for r in range(nl):
            if f[r] < best_v:
                best_v, best_s = f[r], sv[r]
        thr = best_v - K.ACC
        base = nl
        c = base
        for r in range(nl):
            i = isec[r]
            h = 0.5 * Ls[i] * (ib[r] - ia[r])
            if 0.5 * (fa[r] + f[r] - h) < thr:
                ia[c], ib[c], fa[c], fb_[c], isec[c] = ia[r], sv[r], fa[r], f[r], i
                xa[c] = xa[r]
                xb[c] = X[r]
                c += 1
            if 0.5 * (f[r] + fb_[r] - h) < thr:
                ia[c], ib[c], fa[c], fb_[c], isec[c] = sv[r], ib[r], f[r], fb_[r], i
                xa[c] = X[r]
                xb[c] = xb[r]
                c += 1
        tot["chords"] += c - base
        nl = K._prune(W, t, ia, ib, fa, fb_, xa, xb, isec, base, c, Ls, kap, thr, cb, cbo)
    hint[0] = best_s
    vals.append(best_v)
print("COARSE", COARSE, {k: round(v / len(Q), 1) for k, v in tot.items()})
