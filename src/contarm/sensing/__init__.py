"""Sensing: ideal closest-point sensing (eq. 6), discrete sensor bands (eq. 7), and the gains (eqs. 8-9)."""

from ._bands import BandSensing, band_arc_parameters
from ._base import Detections, SensingModel
from ._gains import alpha_n, alpha_o
from ._ideal import IdealSensing, local_minima
from ._simulated import SimulatedSensors

__all__ = [
    "BandSensing",
    "Detections",
    "IdealSensing",
    "SensingModel",
    "SimulatedSensors",
    "alpha_n",
    "alpha_o",
    "band_arc_parameters",
    "local_minima",
]
