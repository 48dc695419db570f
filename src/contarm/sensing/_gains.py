"""The gains of eqs. 8 and 9 (paper Fig. 6)."""

from __future__ import annotations

import numpy as np


def alpha_n(d, critical: float, sensor_range: float):
    """Eq. 8: weight of an obstacle's task, 1 within ``critical`` (r_c), fading as
    cos^2 to 0 at ``sensor_range`` (r_0), 0 beyond.

    Parameters
    ----------
    d : float or ndarray
        Distance to the obstacle (m).
    critical, sensor_range : float
        ``r_c < r_0`` (m).
    """
    d = np.asarray(d, dtype=float)
    x = np.clip((d - critical) / (sensor_range - critical), 0.0, 1.0)
    out = np.cos(0.5 * np.pi * x) ** 2
    return np.where(d > sensor_range, 0.0, np.where(d <= critical, 1.0, out))


def alpha_o(d, critical: float, gain: float):
    """Eq. 9: magnitude of the repelling velocity, ``k2 * (1 - sin^(1/4)(pi d / (2 r_c)))``
    for ``d <= r_c``, 0 beyond.

    The paper gives eq. 9 for ``r_s <= d <= r_c`` and leaves ``d < r_s`` open.
    Here the same formula is continued below ``r_s``: it is continuous there and
    rises to its largest value ``k2`` at contact (``d <= 0`` gives ``k2``), so a
    body already closer than ``r_s`` is pushed away hardest, never less.
    """
    d = np.asarray(d, dtype=float)
    x = np.clip(d, 0.0, critical) / critical
    val = gain * (1.0 - np.sin(0.5 * np.pi * x) ** 0.25)
    return np.where(d > critical, 0.0, val)
