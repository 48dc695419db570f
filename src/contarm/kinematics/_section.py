"""One three-actuator constant-curvature section: its transform and derivatives.

Array layout (batch first, written once here):

* ``L, a, b, xi`` -- shape ``(m,)``: neutral-axis length (m), the two
  bending components ``a = phi*cos(theta)``, ``b = phi*sin(theta)`` (rad) and
  the arc coordinate in ``[0, 1]``;
* transforms ``T`` -- ``(m, 4, 4)``;
* derivatives with respect to the section's three actuator variables
  ``dT`` -- ``(m, 3, 4, 4)`` (``dT[:, j]`` is ``dT/dl_j``).

The section is evaluated entirely through ``(L, a, b)``, which are linear in
the actuator variables, and the smooth functions of ``u = (xi*phi)**2`` in
:mod:`._series`; so it is exact and smooth at the straight pose.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ._series import exact_terms, modal_terms

SQRT3 = np.sqrt(3.0)
# psi_j = 2*pi*(j-1)/3: actuator angles around the neutral axis.
PSI = 2.0 * np.pi * np.arange(3) / 3.0

TermsFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def terms_for(model: str, order: int) -> TermsFn:
    """The scalar-series evaluator of a section model (``"exact"`` or ``"modal"``)."""
    if model == "exact":
        return exact_terms
    return lambda u: modal_terms(u, order)


def curve_parameters(l: np.ndarray, rest_length: np.ndarray, radius: np.ndarray):
    """``(L, a, b)`` of sections from actuator variables.

    Parameters
    ----------
    l : ndarray, shape (..., 3)
        Actuator variables ``l_j`` (m).
    rest_length, radius : ndarray, broadcastable to ``l[..., 0]``
        ``L0`` and the actuator radius ``r`` (m).

    Returns
    -------
    L, a, b : ndarray, shape ``l.shape[:-1]``
    """
    l1, l2, l3 = l[..., 0], l[..., 1], l[..., 2]
    L = rest_length + (l1 + l2 + l3) / 3.0
    a = (l2 + l3 - 2.0 * l1) / (3.0 * radius)
    b = (l3 - l2) / (SQRT3 * radius)
    return L, a, b


def curve_parameter_gradients(radius: np.ndarray) -> np.ndarray:
    """``d(L, a, b)/d(l1, l2, l3)``, shape ``radius.shape + (3, 3)`` (rows L, a, b)."""
    radius = np.asarray(radius, dtype=float)
    g = np.empty(radius.shape + (3, 3))
    g[..., 0, :] = 1.0 / 3.0
    g[..., 1, 0] = -2.0 / (3.0 * radius)
    g[..., 1, 1] = 1.0 / (3.0 * radius)
    g[..., 1, 2] = 1.0 / (3.0 * radius)
    g[..., 2, 0] = 0.0
    g[..., 2, 1] = -1.0 / (SQRT3 * radius)
    g[..., 2, 2] = 1.0 / (SQRT3 * radius)
    return g


def section_transform(L, a, b, xi, terms: TermsFn, grad: np.ndarray | None = None):
    """Section transform at ``xi`` and, if ``grad`` is given, its actuator derivatives.

    Parameters
    ----------
    L, a, b, xi : ndarray, shape (m,)
    terms : callable
        ``u -> (S, F, dS/du, dF/du)``, from :func:`terms_for`.
    grad : ndarray, shape (m, 3, 3), optional
        ``d(L, a, b)/d(l1, l2, l3)`` per point.

    Returns
    -------
    T : ndarray, shape (m, 4, 4)
    dT : ndarray, shape (m, 3, 4, 4), only when ``grad`` is given
    """
    m = L.shape[0]
    xi2 = xi * xi
    u = xi2 * (a * a + b * b)
    S, F, dS, dF = terms(u)

    T = np.zeros((m, 4, 4))
    # W = skew(xi * (-b, a, 0)), W2 = W @ W
    xa, xb = xi * a, xi * b
    W = np.zeros((m, 3, 3))
    W[:, 0, 2] = xa
    W[:, 1, 2] = xb
    W[:, 2, 0] = -xa
    W[:, 2, 1] = -xb
    W2 = np.zeros((m, 3, 3))
    W2[:, 0, 0] = -xa * xa
    W2[:, 0, 1] = -xa * xb
    W2[:, 1, 0] = -xa * xb
    W2[:, 1, 1] = -xb * xb
    W2[:, 2, 2] = -(xa * xa + xb * xb)
    T[:, :3, :3] = np.eye(3) + S[:, None, None] * W + F[:, None, None] * W2
    Lxi = L * xi
    T[:, 0, 3] = Lxi * F * xa
    T[:, 1, 3] = Lxi * F * xb
    T[:, 2, 3] = Lxi * S
    T[:, 3, 3] = 1.0
    if grad is None:
        return T

    # derivatives with respect to (L, a, b)
    d = np.zeros((m, 3, 4, 4))
    # d/dL: position only
    d[:, 0, 0, 3] = xi * F * xa
    d[:, 0, 1, 3] = xi * F * xb
    d[:, 0, 2, 3] = xi * S
    ua = 2.0 * xi2 * a
    ub = 2.0 * xi2 * b
    # d/da and d/db of the position
    d[:, 1, 0, 3] = Lxi * xi * (F + a * dF * ua)
    d[:, 1, 1, 3] = Lxi * xi * b * dF * ua
    d[:, 1, 2, 3] = Lxi * dS * ua
    d[:, 2, 0, 3] = Lxi * xi * a * dF * ub
    d[:, 2, 1, 3] = Lxi * xi * (F + b * dF * ub)
    d[:, 2, 2, 3] = Lxi * dS * ub
    # d/da and d/db of the rotation  R = I + S W + F W^2
    Wa = np.zeros((m, 3, 3))
    Wa[:, 0, 2] = xi
    Wa[:, 2, 0] = -xi
    Wb = np.zeros((m, 3, 3))
    Wb[:, 1, 2] = xi
    Wb[:, 2, 1] = -xi
    for k, (Wk, uk) in enumerate(((Wa, ua), (Wb, ub)), start=1):
        d[:, k, :3, :3] = (
            (dS * uk)[:, None, None] * W
            + S[:, None, None] * Wk
            + (dF * uk)[:, None, None] * W2
            + F[:, None, None] * (Wk @ W + W @ Wk)
        )
    # chain rule to the actuator variables
    dT = np.einsum("mpj,mprc->mjrc", grad, d)
    return T, dT
