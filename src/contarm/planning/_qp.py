"""The ``qp`` law: one small dense QP per step with velocity dampers (after NEO, Haviland & Corke
2021), on plain arrays; the solver sits behind :func:`solve_qp` (daqp, imported lazily).

Per step, over the joint velocities ``qdot (dof,)`` and a slack ``delta (3,)`` on the tip task::

    minimise    1/2 qdot^T W qdot + 1/2 mu |delta|^2 + 1/2 mu_a sum_j (a_j^T qdot - c_j)^2
    subject to  J_e qdot + delta = v_e                                   (tip task, softened)
                u_k^T J_k qdot >= -xi (d_k - d_s) / (d_i - d_s) + w_k    (one damper per detection
                                                                          with d_k < d_i)
                (lower - q)/dt <= qdot <= (upper - q)/dt                  (the joint box over a step)

``u_k`` is the unit direction from the obstacle to the arm point ``s_k``, ``J_k`` that point's
position Jacobian, so ``u_k^T J_k qdot`` is the rate of the distance ``d_k``; ``w_k`` the
obstacle's approach speed along ``u_k`` when it is sensed (0 otherwise).  The damper lets a point
approach at up to ``xi`` m/s at ``d_i`` and at nothing at ``d_s``; below ``d_s`` it must recede.
The attractor terms ``a_j^T qdot ~ c_j`` pull the arm point nearest an attractor at its speed,
with the weight ``mu_a`` (a secondary objective: they never override a damper).

The slack is eliminated (``delta = v_e - J_e qdot``), which leaves a QP in ``qdot`` alone with
the Hessian ``W + mu J_e^T J_e + mu_a sum a_j a_j^T`` (positive definite: ``W`` is) and only
inequality rows and bounds.  It is feasible whenever ``qdot = 0`` is, i.e. whenever no sensed
distance is below ``d_s``; when the solver reports anything but an optimum (infeasible, iteration
limit, an error) the step is ``qdot = 0``: the arm stops and moves toward nothing, and the caller
counts the failure.

Solver: daqp (a dual active-set solver for small dense QPs), called directly: measured by
``benchmarks/qp_solvers.py`` on the QPs of real runs (12 variables, 0-5 damper rows) against
quadprog, proxqp, piqp, osqp and clarabel through qpsolvers; daqp called directly was the
fastest with no failures (see BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np

QP_OK, QP_FAILED = 0, 1


def damper_rates(d, approach, xi: float, d_i: float, d_s: float) -> np.ndarray:
    """The smallest allowed rate of each distance: ``-xi (d - d_s)/(d_i - d_s) + approach``."""
    return -xi * (np.asarray(d, dtype=float) - d_s) / (d_i - d_s) + np.asarray(approach, dtype=float)


def build_qp(J_e, v_e, W, mu, D, rate_min, qd_lo, qd_hi, att_rows=None, att_speed=None, mu_a=0.0):
    """The eliminated QP ``(H, f, G, g_lo, qd_lo, qd_hi)``: minimise ``1/2 x^T H x + f^T x`` subject
    to ``G x >= g_lo`` and the bounds.

    Parameters
    ----------
    J_e : (3, dof)   v_e : (3,)   W : (dof,) the diagonal of W   mu : float
    D : (k, dof) the distance-rate rows ``u_k^T J_k``   rate_min : (k,)
    att_rows : (m, dof), att_speed : (m,), mu_a : float -- the attractor terms.
    """
    H = np.diag(np.asarray(W, dtype=float)) + mu * (J_e.T @ J_e)
    f = -mu * (J_e.T @ v_e)
    if att_rows is not None and len(att_rows):
        H = H + mu_a * (att_rows.T @ att_rows)
        f = f - mu_a * (att_rows.T @ att_speed)
    return H, f, np.asarray(D, dtype=float).reshape(-1, len(W)), np.asarray(rate_min, dtype=float), qd_lo, qd_hi


def solve_qp(H, f, G, g_lo, lb, ub) -> tuple[np.ndarray, int]:
    """``(x, status)``: the minimiser of ``1/2 x^T H x + f^T x`` s.t. ``G x >= g_lo``, ``lb <= x <= ub``
    (daqp); on any failure ``(zeros, QP_FAILED)``."""
    from .._extras import require

    daqp = require("daqp", "qp", "the qp law")
    n = len(f)
    k = len(g_lo)
    # daqp: blower <= [x; A x] <= bupper, the simple bounds first
    bu = np.concatenate([ub, np.full(k, 1e30)])
    bl = np.concatenate([lb, g_lo])
    A = np.ascontiguousarray(G, dtype=np.float64) if k else np.zeros((0, n))
    sense = np.zeros(n + k, dtype=np.intc)
    try:
        x, _, flag, _ = daqp.solve(
            np.ascontiguousarray(H, dtype=np.float64), np.ascontiguousarray(f, dtype=np.float64), A, bu, bl, sense
        )
    except Exception:  # noqa: BLE001 - any solver failure degrades to a stop
        return np.zeros(n), QP_FAILED
    x = np.asarray(x, dtype=float)
    if flag != 1 or x.shape != (n,) or not np.all(np.isfinite(x)):
        return np.zeros(n), QP_FAILED
    return x, QP_OK
