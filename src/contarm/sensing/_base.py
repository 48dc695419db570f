"""What a sensing model reports, and the interface sensing models plug into."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Detections:
    """Obstacles sensed around the arm at one instant (k detections).

    Attributes
    ----------
    s : ndarray, shape (k,)
        Arc parameter of the arm point that sensed each obstacle.
    distance : ndarray, shape (k,)
        Distance from that point to the obstacle (m).
    direction : ndarray, shape (k, 3)
        Unit repelling direction, away from the obstacle.
    velocity : ndarray, shape (k, 3)
        The obstacle's velocity where known (ideal sensing), zero otherwise.
    band : ndarray of int, shape (k,)
        Sensor band index (-1 for ideal sensing).
    """

    s: FloatArray
    distance: FloatArray
    direction: FloatArray
    velocity: FloatArray
    band: NDArray[np.int64]

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64))

    @classmethod
    def concat(cls, parts: Sequence[Detections]) -> Detections:
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.s for p in parts]),
            np.concatenate([p.distance for p in parts]),
            np.concatenate([p.direction for p in parts]),
            np.concatenate([p.velocity for p in parts]),
            np.concatenate([p.band for p in parts]),
        )

    def __len__(self) -> int:
        return len(self.s)


class SensingModel(Protocol):
    """A sensing model: what the arm senses of the obstacles in pose ``q`` at time ``t``."""

    range: float

    def sense(self, arm, q: FloatArray, t: float, obstacles: Sequence) -> Detections: ...
