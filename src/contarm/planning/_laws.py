"""Task-priority control laws on plain arrays (no I/O, no state).

Notation: ``dof`` joints, ``J_e (3, dof)`` the tip Jacobian, ``v_e (3,)`` the
commanded tip velocity, ``winv (dof,)`` the diagonal of ``W^-1`` (zero for a
joint saturated at a limit), ``lam`` the damping.

How ``W`` enters.  Every pseudo-inverse is the weighted, damped one

    A_W+ = W^-1 A^T (A W^-1 A^T + lam^2 I)^-1,

the minimiser of ``|A x - b|^2 + lam^2 |x|_W^2`` with ``|x|_W^2 = x^T W x``:
a joint of large weight (the base joints, 70, 70, 10) is moved less.  The
matching null-space projector of the tip task is ``N = I - J_eW+ J_e``.

Secondary tasks (the obstacles, and the attractors) come as ``k`` rows
``(s_k, u_k, speed_k, weight_k)``: the arm point at ``s_k`` should move along
the unit ``u_k`` at ``speed_k`` (m/s), with priority weight ``weight_k`` in [0, 1]
(eq. 8's ``alpha_n``).  ``A_k (3, dof)`` is the position Jacobian at ``s_k``.

* ``paper`` -- eq. 7 as written: the sum over tasks of
  ``alpha_n [A_k N]+ (alpha_o pdot_k - A_k J_eW+ v_e)`` with the three-row
  ``A_k`` and ``pdot_k = speed_k u_k``;
* ``chiaverini`` -- singularity-robust task priority:
  ``J_eW+ v_e + N sum_k alpha_n A_kW+ pdot_k``;
* ``distance`` -- one row ``u_k^T A_k`` per task (the rate of the distance), all
  rows stacked and solved together in the null space of the tip task, each row
  weighted by its ``alpha_n``:
  ``N [D N]+ (b - D J_eW+ v_e)`` with ``D = diag(alpha_n) [u_k^T A_k]`` and
  ``b = diag(alpha_n) speed``.

  **Critical rows above the tip.**  With the rows in the tip task's null space an obstacle row
  gets nothing once the tip task uses every free joint (a pose at its joint limits, most of the
  actuators of an extension-only arm held at zero length: the tip task alone then fixes the
  three free joints), and the body walks into the obstacle while the tip tracks.  So after the
  solve above, every row of an obstacle closer than r_c (``critical``) whose point still
  approaches faster than its row asks (``u_k^T A_k qdot < speed_k``) is *promoted*: solved first,
  the tip task in its null space, the other rows in the null space of both (the recursive
  task-priority formula, :func:`solve_levels`).  A row that holds on its own stays where it was,
  so nothing changes where the tip task leaves the obstacles room.  ``distance`` law only
  (``paper`` is eq. 7 as written).
"""

from __future__ import annotations

import numpy as np

LAWS = ("paper", "chiaverini", "distance")

#: how much slower than its row asks (m/s) a critical row's point may approach before it is
#: promoted above the tip task (:func:`solve_promoting`)
PROMOTE_TOL = 1e-9


def pinv_w(A: np.ndarray, winv: np.ndarray, lam: float) -> np.ndarray:
    """Weighted damped pseudo-inverse ``W^-1 A^T (A W^-1 A^T + lam^2 I)^-1``, shape (dof, rows)."""
    AW = A * winv[None, :]
    M = AW @ A.T
    M[np.diag_indices_from(M)] += lam * lam
    return np.linalg.solve(M, AW).T


def solve_levels(levels, winv: np.ndarray, lam: float, dof: int) -> np.ndarray:
    """The recursive task-priority solution of ``levels``, a list of ``(M (m, dof), b (m,))``,
    highest first: ``qdot_i = qdot_{i-1} + N_{i-1} [M_i N_{i-1}]_W+ (b_i - M_i qdot_{i-1})``,
    ``N_i = N_{i-1} - N_{i-1} [M_i N_{i-1}]_W+ M_i N_{i-1}`` from ``qdot_0 = 0``, ``N_0 = I``."""
    qd = np.zeros(dof)
    N = np.eye(dof)
    for M, b in levels:
        MN = M @ N
        P = pinv_w(MN, winv, lam)
        qd = qd + N @ (P @ (b - M @ qd))
        N = N - N @ (P @ MN)
    return qd


def weighted_rows(A: np.ndarray, u: np.ndarray, pk: np.ndarray, weight: np.ndarray):
    """The ``distance`` law's rows: ``D (k, dof) = w_k u_k^T A_k`` and ``b (k,) = w_k u_k . p_k``."""
    return weight[:, None] * np.einsum("ki,kij->kj", u, A), weight * np.einsum("ki,ki->k", u, pk)


def solve_tasks(
    law: str,
    J_e: np.ndarray,
    v_e: np.ndarray,
    A: np.ndarray,
    u: np.ndarray,
    pk: np.ndarray,
    weight: np.ndarray,
    winv: np.ndarray,
    lam: float,
    first: np.ndarray | None = None,
) -> np.ndarray:
    """Joint velocities ``(dof,)`` of one law (see the module docstring).

    Parameters
    ----------
    A : ndarray, shape (k, 3, dof)
        Position Jacobians of the task points.
    u : ndarray, shape (k, 3)
        Unit task directions.
    pk : ndarray, shape (k, 3)
        Desired velocities of the task points (``speed_k u_k``, less the
        contribution of joints already fixed at a limit).
    weight : ndarray, shape (k,)
    first : ndarray of bool, shape (k,), optional
        ``distance`` law: rows solved before the tip task (see the module docstring).
    """
    dof = J_e.shape[1]
    if law == "distance" and first is not None and (first & (weight > 0)).any():
        D, b = weighted_rows(A, u, pk, weight)
        top, rest = first & (weight > 0), ~first & (weight > 0)
        levels = [(D[top], b[top]), (J_e, v_e)] + ([(D[rest], b[rest])] if rest.any() else [])
        return solve_levels(levels, winv, lam, dof)
    Je_pinv = pinv_w(J_e, winv, lam)
    qd = Je_pinv @ v_e
    active = weight > 0
    if not active.any():
        return qd
    A, u, pk, weight = A[active], u[active], pk[active], weight[active]
    N = np.eye(dof) - Je_pinv @ J_e
    if law == "distance":
        D, b = weighted_rows(A, u, pk, weight)
        DN = D @ N
        return qd + N @ (pinv_w(DN, winv, lam) @ (b - D @ qd))
    if law == "paper":
        out = qd.copy()
        for k in range(len(weight)):
            AN = A[k] @ N
            out += weight[k] * (pinv_w(AN, winv, lam) @ (pk[k] - A[k] @ qd))
        return out
    if law == "chiaverini":
        acc = np.zeros(dof)
        for k in range(len(weight)):
            acc += weight[k] * (pinv_w(A[k], winv, lam) @ pk[k])
        return qd + N @ acc
    raise ValueError(f"Expected law in {LAWS}, got {law!r}")


def solve_promoting(
    law: str,
    J_e: np.ndarray,
    v_e: np.ndarray,
    A: np.ndarray,
    u: np.ndarray,
    pk: np.ndarray,
    weight: np.ndarray,
    critical: np.ndarray,
    winv: np.ndarray,
    lam: float,
    project: bool = False,
) -> np.ndarray:
    """:func:`solve_tasks`, then (``distance`` law) again with the ``critical (k,)`` rows that
    the first solution leaves approaching faster than they ask promoted above the tip task; with
    ``project``, instead, the least (W-norm) change of the first solution that meets those rows."""
    qd = solve_tasks(law, J_e, v_e, A, u, pk, weight, winv, lam)
    if law != "distance" or not critical.any():
        return qd
    rate = np.einsum("ki,kij,j->k", u, A, qd)
    want = np.einsum("ki,ki->k", u, pk)
    late = critical & (weight > 0) & (rate < want - PROMOTE_TOL)
    if not late.any():
        return qd
    if project:
        D = weight[late, None] * np.einsum("ki,kij->kj", u[late], A[late])
        return qd + pinv_w(D, winv, lam) @ (weight[late] * want[late] - D @ qd)
    return solve_tasks(law, J_e, v_e, A, u, pk, weight, winv, lam, first=late)


def saturate_limits(
    solve,
    J_e: np.ndarray,
    v_e: np.ndarray,
    A: np.ndarray,
    winv: np.ndarray,
    qd_lo: np.ndarray,
    qd_hi: np.ndarray,
    fixed_out: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Hold the joint limits in the manner of SNS (saturation in the null space).

    ``solve(v_e, winv, shift)`` must return joint velocities for a commanded
    tip velocity ``v_e``, the active-joint weights ``winv`` and the velocities
    ``shift (k, 3)`` that the saturated joints already give the secondary task
    points (to be taken off their desired velocities).  The joint that most exceeds its velocity bounds ``[qd_lo, qd_hi]``
    (those that keep ``q`` inside its box over the step) is fixed at its bound,
    removed from the solution (its ``W^-1`` entry set to 0), its contribution
    taken off every task, and the tasks are solved again with the other joints;
    until nothing exceeds its bounds.  Returns the velocities and the number of
    saturated joints (and, when ``fixed_out (dof,)`` bool is given, which: written there).  A final clip (plain clipping, the last resort) only acts
    on rounding.
    """
    dof = len(winv)
    fixed = np.zeros(dof, dtype=bool)
    qd_fix = np.zeros(dof)
    w = winv.copy()
    for _ in range(dof):
        shift_e = J_e @ qd_fix
        shift_k = A @ qd_fix if len(A) else np.zeros((0, 3))
        qd = solve(v_e - shift_e, w, shift_k) + qd_fix
        over = np.maximum(qd - qd_hi, 0.0) + np.maximum(qd_lo - qd, 0.0)
        over[fixed] = 0.0
        top = float(over.max())
        if top <= 1e-15:
            break
        # the most exceeding joint; near-ties (rounding) go to the lowest index, so that
        # mirror-symmetric poses resolve the same way whatever the arithmetic
        j = int(np.flatnonzero(over >= top - 1e-12 * max(1.0, top))[0])
        fixed[j] = True
        qd_fix[j] = np.clip(qd[j], qd_lo[j], qd_hi[j])
        w[j] = 0.0
    if fixed_out is not None:
        fixed_out[:] = fixed
    return np.clip(qd, qd_lo, qd_hi), int(fixed.sum())
