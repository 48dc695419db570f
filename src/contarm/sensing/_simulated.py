"""A simulated sensor source: the readings a real arm's sensors would give, made from obstacles.

:class:`SimulatedSensors` is what :func:`contarm.plan` feeds :class:`contarm.Controller` with
(the planner's loop is: read the simulated sensors, step the controller, integrate).  A real arm
replaces it by its own readings of the same layout (SPEC section 3).
"""

from __future__ import annotations

import numpy as np

from ._bands import BandSensing
from ._base import Detections
from ._ideal import IdealSensing


class SimulatedSensors:
    """Sensor readings simulated from a scene's obstacles.

    Parameters
    ----------
    arm : Arm
    sensing : BandSensing or IdealSensing
        The sensing model (its bands, sensors, range and field of view).
    obstacles : sequence of obstacles (:mod:`contarm.world`)

    ``read(q, t)`` gives, for band sensing, the readings ``(bands [+ tip band], sensors_per_band)``
    in metres, ``inf`` where nothing is in range (sensor ``j`` of a band looks along
    ``cos(psi_j) X + sin(psi_j) Y`` of the band's frame, ``psi_j = 2 pi j / S``); for ideal sensing
    the closest points as :class:`Detections` ``(s, distance, direction, velocity)``.
    """

    def __init__(self, arm, sensing, obstacles) -> None:
        if not isinstance(sensing, (BandSensing, IdealSensing)):
            raise ValueError(f"Expected a BandSensing or IdealSensing model, got {type(sensing).__name__}")
        self.arm, self.model, self.obstacles = arm, sensing, list(obstacles)
        self.mode = "bands" if isinstance(sensing, BandSensing) else "ideal"

    @classmethod
    def from_scenario(cls, sc) -> SimulatedSensors:
        """The simulated sensors of a scenario (its ``sensing:`` block and obstacles)."""
        s = sc.sensing
        if s["mode"] == "bands":
            model = BandSensing(sc.arm, s["bands"], s["sensors_per_band"], s["range"], fov=s["fov"],
                                tip=s["tip_band"], estimate_velocity=False)  # fmt: skip
        else:
            model = IdealSensing(
                s["range"], s["samples_per_section"], s["merge"], s["neighbour_margin"], s["max_neighbours"]
            )
        return cls(sc.arm, model, sc.obstacles)

    @property
    def band_s(self) -> np.ndarray:
        """Arc parameters of the bands, the tip band last (band sensing)."""
        return self.model.s if self.mode == "bands" else np.zeros(0)

    def read(self, q: np.ndarray, t: float, frames=None):
        """The readings at pose ``q`` and time ``t`` (see the class docstring); ``frames`` the
        bands' frames ``arm.transform(q, band_s)`` when already at hand."""
        if self.mode == "bands":
            return self.model.readings(self.arm, q, t, self.obstacles, frames=frames)
        return self.model.sense(self.arm, q, t, self.obstacles) if self.obstacles else Detections.empty()
