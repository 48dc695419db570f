"""Checks of a built scenario that the schema cannot express.

* the controller's distances in order: ``collision_distance < critical_distance`` (r_s < r_c;
  r_c < range, r_0, is checked with the sensing settings);
* a target inside a static obstacle, or within ``collision_distance`` of its surface, is an
  error (it cannot be reached without a collision);
* a target beyond the arm's reach is a warning (:func:`reach_warnings`): it is surely not reached,
  but a scenario may hold one on purpose (a baseline that must fail).
"""

from __future__ import annotations

import numpy as np


def _error(message: str, path: str):
    from ._scenario import ScenarioError

    return ScenarioError(message, path)


def check_semantics(sc) -> None:
    """Raise :class:`ScenarioError` for a scenario that cannot be planned as written."""
    c = sc.controller
    rs, rc = float(c["collision_distance"]), float(c["critical_distance"])
    if not rs < rc:
        raise _error(
            f"expected collision_distance (r_s) < critical_distance (r_c, {rc}), got {rs}",
            "controller.collision_distance",
        )
    targets = np.asarray(sc.targets, dtype=float)
    for i, ob in enumerate(sc.obstacles):
        if getattr(ob, "moving", False):
            continue
        d = np.asarray(ob.distance(targets, 0.0)[0], dtype=float)
        bad = np.flatnonzero(d < rs)
        if len(bad):
            k = int(bad[0])
            where = "inside" if d[k] < 0 else f"within collision_distance ({rs} m) of"
            raise _error(
                f"target {k + 1} {targets[k].tolist()} lies {where} obstacles[{i}] ({ob.kind}, "
                f"distance {d[k]:.4g} m): it cannot be reached without a collision",
                f"targets[{k}]",
            )


def arm_reach(arm) -> float:
    """An upper bound (m) on the distance from the arm's base point to any point of the arm:
    the longest neutral-axis lengths plus the offsets' translations."""
    length = float(np.sum(arm.rest_length + np.maximum(arm.extension[:, 1], arm.extension[:, 0])))
    if len(arm.offsets):
        length += float(np.sum(np.linalg.norm(arm.offsets[:, :3, 3], axis=1)))
    return length


def reach_warnings(sc) -> list[str]:
    """One message per target that no pose of the arm can reach (farther from every base
    position than :func:`arm_reach`)."""
    arm = sc.arm
    zlo, zhi = arm.base_limits.get("z", (0.0, 0.0))
    reach = arm_reach(arm)
    out = []
    for k, p in enumerate(np.asarray(sc.targets, dtype=float)):
        z = min(max(p[2], zlo), zhi)
        d = float(np.linalg.norm(p - [0.0, 0.0, z]))
        if d > reach + 1e-9:
            out.append(
                f"targets[{k}]: target {k + 1} {p.tolist()} is beyond the arm's reach "
                f"({d:.3f} m from the nearest base position, the arm is at most {reach:.3f} m long)"
            )
    return out
