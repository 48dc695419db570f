"""The world around the arm: obstacles and whole-body clearance."""

from ._clearance import Clearance, clearance, distance_along
from ._mesh import Mesh
from ._obstacles import Obstacle, Points, Sphere, Tube, fibonacci_sphere

__all__ = [
    "Clearance",
    "Mesh",
    "Obstacle",
    "Points",
    "Sphere",
    "Tube",
    "clearance",
    "distance_along",
    "fibonacci_sphere",
]
