"""The built-in scenarios: the paper's two experiments (section IV).

Parameters the paper leaves open, and the choices made here:

paper-tube
    The tube (inner radius 0.06 m, bend radius 0.2 m, turning 90 degrees) has
    its entrance on the arm's axis at z = 0.45 m, the tip of the resting arm,
    so the arm starts straight at the entrance as in Fig. 7; a straight run of
    0.05 m, then the bend toward +X.  The centerline is a polyline with a
    vertex every pi/128 rad of the bend (0.015 mm from the true arc).  Wall
    rings every 0.2 * pi/16 = 0.03927 m of centerline (pi/16 rad of the bend),
    8 points each.  20 targets equally spaced along the centerline, the last
    at the tube's end.  Arm of Table I, straight, base at (0, 0, 0).
paper-dynamic
    Targets ``[-0.2 + 0.02u, 0, 0.3 + 0.015u]``, u = 1..20; the arm starts
    straight (tip at (0, 0, 0.45), 0.19 m from the first target).  Three
    spheres of radius 0.03 m.  Their paths are computed as in the paper: the
    same targets are tracked with no obstacles, and each sphere is sent through
    a point of the arm's body on that obstacle-free trajectory (at s = 1.5, 2.0,
    2.5, at 30 %, 55 % and 80 % of its duration), crossing it at 0.1 m/s
    perpendicular to the body, alternately from +Y and -Y.  Each path is
    written into the scenario as explicit timed waypoints.
mesh-airway
    A lumen given as a triangle mesh, as a segmented airway would be: ``data/airway.stl``
    (millimetres, loaded with ``scale: 0.001``; made by ``scripts/make_airway.py``), an open
    surface swept along a doubly bent centerline (:func:`airway_centerline`: from the resting
    tip 50 mm straight up, 45 degrees toward +X, then 45 degrees toward +Y, bend radii 0.2 m),
    tapering from 60 to 52 mm.  16 targets along the centerline, the last 95 % of the way in.
    The sensors read the mesh wall exactly (no ring model).
Both
    eta = 2 1/s, tip speed <= 0.1 m/s, dt = 0.02 s (50 Hz): the tip covers a
    target spacing of ~2 cm in a few tenths of a second, and one step moves it
    at most 2 mm, well below r_s = 5 mm.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..kinematics import Arm
from ..world import Tube
from ._scenario import Scenario

BUILTIN = ("paper-tube", "paper-dynamic", "mesh-airway")


def _paper_arm_dict() -> dict:
    return Arm.paper().to_dict()


def _paper_settings() -> dict:
    """Sensing and controller settings of Table I (the rest are the documented defaults)."""
    return {
        "sensing": {"mode": "bands", "bands": 7, "sensors_per_band": 8, "range": 0.05},
        "controller": {
            "critical_distance": 0.025,
            "collision_distance": 0.005,
            "repel_gain": 2.0,
            "tolerance": 0.01,
            "avoidance": True,
        },
    }


def paper_tube_dict() -> dict:
    tube = Tube.bend(radius=0.06, bend_radius=0.2, bend_angle=np.pi / 2, straight=0.05, entrance=(0.0, 0.0, 0.45))
    targets = tube.point_at(np.arange(1, 21) / 20 * tube.length)
    return {
        "name": "paper-tube",
        "description": "Paper Fig. 7: the arm snakes through a curved tube (radius 0.06 m, bend radius 0.2 m, 90 deg).",
        "arm": _paper_arm_dict(),
        **_paper_settings(),
        "obstacles": [
            {
                "type": "tube",
                "centerline": np.round(tube.centerline, 12).tolist(),
                "radius": 0.06,
                "ring_spacing": 0.2 * np.pi / 16,
                "ring_points": 8,
            }
        ],
        "attractors": [],
        "targets": np.round(targets, 12).tolist(),
    }


def airway_centerline() -> np.ndarray:
    """Centerline of the ``mesh-airway`` lumen (m), shape (k, 3) (module docstring)."""
    pts = [np.array([0.0, 0.0, 0.45 + z]) for z in np.arange(0.0, 0.05 + 1e-12, 0.005)]
    t = np.array([0.0, 0.0, 1.0])
    for toward in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        u = toward - np.dot(toward, t) * t
        u /= np.linalg.norm(u)
        start = pts[-1]
        for g in np.linspace(0.0, np.pi / 4, 33)[1:]:
            pts.append(start + 0.2 * (np.sin(g) * t + (1 - np.cos(g)) * u))
        t = np.cos(np.pi / 4) * t + np.sin(np.pi / 4) * u
    return np.array(pts)


def airway_file() -> str:
    """Path of the packaged ``airway.stl``."""
    from importlib.resources import files

    return str(files("contarm.scenarios") / "data" / "airway.stl")


def mesh_airway_dict() -> dict:
    c = airway_centerline()
    tube = Tube(c, 0.05)  # only for arc-length positions along the centerline
    targets = tube.point_at(np.linspace(1 / 16, 0.95, 16) * tube.length)
    return {
        "name": "mesh-airway",
        "description": "A doubly bent, tapering lumen from a triangle mesh (STL in millimetres, scale 0.001).",
        "arm": _paper_arm_dict(),
        **_paper_settings(),
        "obstacles": [{"type": "mesh", "file": airway_file(), "scale": 0.001}],
        "attractors": [],
        "targets": np.round(targets, 12).tolist(),
    }


def _scene_backend() -> str:
    """The backend of a run that defines a built-in scene: the numpy twin while the compile cache
    is cold (loading the scene — ``contarm list``, ``example``, ``run paper-dynamic`` — must not
    compile the kernels in the process for minutes; the same paths, tested), else the default."""
    from .. import _fast

    if _fast.available():
        from .._fast import warm

        if not warm.is_warm():
            return "numpy"
    return "auto"


@lru_cache(maxsize=1)
def _paper_dynamic_cached() -> dict:
    from ..planning import plan

    u = np.arange(1, 21)
    targets = np.stack([-0.2 + 0.02 * u, 0 * u, 0.3 + 0.015 * u], axis=1)
    base = {
        "name": "paper-dynamic",
        "description": "Paper Fig. 8: the tip tracks a line of targets while spheres cross the arm's body.",
        "arm": _paper_arm_dict(),
        **_paper_settings(),
        "obstacles": [],
        "attractors": [],
        "targets": np.round(targets, 12).tolist(),
    }
    # the sphere paths come from this run: its settings are pinned (the step's motion bound, added
    # after the paths were first computed, binds in it and would move them by a step)
    pinned = {**base, "controller": {**base.get("controller", {}), "max_point_speed": None}}
    free = plan(Scenario.from_dict(pinned), backend=_scene_backend())
    arm = Arm.paper()
    duration = free.t[-1]
    speed, radius = 0.1, 0.03
    obstacles = []
    for j, (s_cross, frac) in enumerate(((1.5, 0.30), (2.0, 0.55), (2.5, 0.80))):
        i = int(round(frac * (len(free.t) - 1)))
        tc = float(free.t[i])
        T = arm.transform(free.q[i], s_cross)
        p, tangent = T[:3, 3], T[:3, 2]
        # perpendicular to the body, as close to +/-Y as possible
        side = np.array([0.0, 1.0 if j % 2 == 0 else -1.0, 0.0])
        side = side - np.dot(side, tangent) * tangent
        side /= np.linalg.norm(side)
        half = 0.25 / speed  # start and end 0.25 m from the crossing point
        times = [max(0.0, tc - half), tc, tc + half]
        centers = [p - side * speed * (tc - times[0]), p, p + side * speed * half]
        obstacles.append(
            {
                "type": "sphere",
                "radius": radius,
                "path": {"times": [round(x, 9) for x in times], "centers": np.round(centers, 9).tolist()},
            }
        )
    base["obstacles"] = obstacles
    base["description"] += f" Sphere paths computed from the obstacle-free run ({duration:.2f} s)."
    return base


def paper_dynamic_dict() -> dict:
    import copy

    return copy.deepcopy(_paper_dynamic_cached())


def example_dict(name: str) -> dict:
    """The plain-dict form of a built-in scenario."""
    if name == "paper-tube":
        return paper_tube_dict()
    if name == "paper-dynamic":
        return paper_dynamic_dict()
    if name == "mesh-airway":
        return mesh_airway_dict()
    raise ValueError(f"Expected a built-in scenario name in {BUILTIN}, got {name!r}")


def example(name: str) -> Scenario:
    """A built-in scenario (SPEC section 3: ``contarm.example("paper-tube")``)."""
    return Scenario.from_dict(example_dict(name), source=name)
