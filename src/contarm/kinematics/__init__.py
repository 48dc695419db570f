"""Kinematics of multisection continuum arms: section models and the arm on a floating base."""

from ._arm import BASE_JOINTS, DEFAULT_MODAL_ORDER, MODELS, Arm
from ._section import curve_parameters, section_transform
from ._series import exact_terms, modal_terms

__all__ = [
    "Arm",
    "BASE_JOINTS",
    "DEFAULT_MODAL_ORDER",
    "MODELS",
    "curve_parameters",
    "exact_terms",
    "modal_terms",
    "section_transform",
]
