"""contarm: kinematics and reactive path planning of multisection continuum arms."""

from .kinematics import Arm

__version__ = "0.1.0"

__all__ = ["Arm", "__version__"]
