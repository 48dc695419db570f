"""Accuracy of the modal (truncated-series) section model against the exact one."""

from __future__ import annotations

import numpy as np

from ._arm import Arm


def _bent_actuators(phi: float, theta: float, radius: float) -> np.ndarray:
    """Actuator variables that bend a section by ``phi`` in the plane ``theta``,
    the shortest actuator at zero extension."""
    psi = 2.0 * np.pi * np.arange(3) / 3.0
    l = -radius * phi * np.cos(psi - theta)
    return l - l.min()


def modal_error_table(orders, angles, n_planes: int = 12, n_points: int = 61) -> np.ndarray:
    """Largest backbone position error (m) of the modal model against the exact one.

    For each truncation order and bending angle ``phi``, every section of the
    paper's arm is bent by ``phi`` in ``n_planes`` bending planes (the shortest
    actuator at rest), the base at ``(alpha, beta, z) = (0.3, -0.2, 0.1)``, and
    the error is the maximum over ``n_points`` points along the whole arm.

    Returns
    -------
    ndarray, shape (len(orders), len(angles))
    """
    exact = Arm.paper()
    s = np.linspace(0.0, exact.n_sections, n_points)
    table = np.zeros((len(orders), len(angles)))
    for i, order in enumerate(orders):
        modal = Arm.paper(model="modal", modal_order=int(order))
        for j, phi in enumerate(angles):
            err = 0.0
            for theta in np.linspace(0.0, 2.0 * np.pi, n_planes, endpoint=False):
                l = _bent_actuators(phi, theta, float(exact.actuator_radius[0]))
                q = np.concatenate([np.tile(l, 3), [0.3, -0.2, 0.1]])
                err = max(err, float(np.abs(exact.position(q, s) - modal.position(q, s)).max()))
            table[i, j] = err
    return table
