"""The JSON Schema of scenario files (SPEC section 4, with this project's extensions)
and the defaults of every optional setting."""

from __future__ import annotations

import math
from typing import Any

#: Bounds on every count, size and magnitude of a scenario (also shown by ``contarm schema``).
#: They keep the cost of a scenario bounded by its declared sizes; the values are far beyond
#: any arm or scene this project is meant for.
LIMITS: dict[str, Any] = {
    "coordinate": 1000.0,  # m: |x|, |y|, |z| of any point, centre, target, base z
    "length": 10.0,  # m: rest lengths, extensions, distances of the controller and sensing
    "radius": 100.0,  # m: spheres, tubes, attractors
    "sections": 20,
    "modal_order": 40,
    "bands": 64,
    "sensors_per_band": 64,
    "samples": 1024,  # samples_per_section, clearance_samples
    "obstacles": 1000,
    "attractors": 100,
    "targets": 10000,
    "points": 100000,  # inline points of one obstacle (larger sets: a points file)
    "polyline": 10000,  # tube centerline vertices, sphere path waypoints
    "ring_points": 256,
    "neighbours": 64,  # sensing.max_neighbours
    "steps": 1000000,  # max_steps_per_target
    "stall_window": 10000,
    "restarts": 100,
    "gain": 1000.0,  # 1/s, and the damping
    "speed": 100.0,  # m/s
    "weight": 1e6,
    "time": 1e6,  # s: sphere path times
    "text": 200,  # characters of a name
}
L = LIMITS


def _num(lo=None, hi=None, exclusive_lo: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "number"}
    if lo is not None:
        out["exclusiveMinimum" if exclusive_lo else "minimum"] = lo
    if hi is not None:
        out["maximum"] = hi
    return out


def _int(lo: int, hi: int) -> dict[str, Any]:
    return {"type": "integer", "minimum": lo, "maximum": hi}


def _list(items, lo: int = 0, hi: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "array", "items": items}
    if lo:
        out["minItems"] = lo
    if hi is not None:
        out["maxItems"] = hi
    return out


COORD = _num(-L["coordinate"], L["coordinate"])
NUM = COORD
POS = _num(0, L["length"], exclusive_lo=True)  # a positive distance (m)
NONNEG = _num(0, L["length"])
RADIUS = _num(0, L["radius"], exclusive_lo=True)
REST = _num(1e-3, L["length"])  # m: a section's rest length
ACT_R = _num(1e-4, 1.0)  # m: actuator radius (the curvature is a length difference over it)
GAIN = _num(0, L["gain"], exclusive_lo=True)
SPEED = _num(0, L["speed"], exclusive_lo=True)
VEC3 = {"type": "array", "items": COORD, "minItems": 3, "maxItems": 3}
RANGE = {"type": "array", "items": COORD, "minItems": 2, "maxItems": 2}
LEN_RANGE = {"type": "array", "items": _num(-L["length"], L["length"]), "minItems": 2, "maxItems": 2}
ANGLE_RANGE = {"type": "array", "items": _num(-2 * math.pi, 2 * math.pi), "minItems": 2, "maxItems": 2}
POINTS = _list(VEC3, 1, L["points"])
ROW4 = {"type": "array", "items": COORD, "minItems": 4, "maxItems": 4}
MATRIX4 = {"type": "array", "items": ROW4, "minItems": 4, "maxItems": 4}

SENSING_DEFAULTS: dict[str, Any] = {
    "mode": "bands",
    "bands": 7,
    "sensors_per_band": 8,
    "range": 0.05,
    "fov": None,  # default 2*pi / sensors_per_band
    "tip_band": True,
    "estimate_velocity": True,  # bands: approach speed from successive readings
    "samples_per_section": 32,
    "merge": 0.02,  # ideal: local minima closer than this (m of arc) to a smaller one are dropped
    "neighbour_margin": 0.002,  # ideal, point sets: other points within this of a detection's nearest (m)
    "max_neighbours": 8,  # ideal, point sets: at most this many of them per detection
    "second_order": True,  # ideal sensing (distance, qp laws): a secant row beside each row (docs/sensing.md)
}

CONTROLLER_DEFAULTS: dict[str, Any] = {
    "critical_distance": 0.025,  # r_c
    "collision_distance": 0.005,  # r_s
    "repel_gain": 2.0,  # k_2
    "tolerance": 0.01,  # d_T
    "avoidance": True,
    "law": "distance",  # paper | chiaverini | distance | qp
    "tip_gain": 2.0,  # eta, 1/s
    "max_tip_speed": 0.1,  # m/s
    "repel_speed": 0.1,  # m/s: the repelling velocity is alpha_o * repel_speed
    "obstacle_velocity": True,  # feed the obstacle's approach speed forward (when sensed)
    "dt": 0.02,  # s
    "weights": None,  # default: 1 for actuators, alpha 70, beta 70, z 10
    "damping": 0.01,
    "max_steps_per_target": 1000,  # room for max_restarts restarts (a stall, a detour and back: ~250 steps each)
    "stall_window": 50,  # steps
    "stall_progress": 0.002,  # m of progress expected over the window
    "recovery": True,
    "max_restarts": 3,
    "detour_distance": 0.08,  # m: the detours' scale (sideways: the first restart's, growing with each)
    "detour": "visible",  # where a restart's detour goes: visible (a point that sees the target) | sideways
    "clearance_samples": 64,  # per section
    "damper_gain": 0.1,  # xi, m/s: the approach speed a velocity damper allows at damper_start
    "damper_start": None,  # d_i, m: where a damper starts acting (default: the sensing range r_0)
    "damper_stop": None,  # d_s, m: where a body damper (qp law) allows no approach (default: r_c)
    "tip_damper_stop": None,  # d_s at the tip (every law), m (default: collision_distance + max_tip_speed * dt)
    "tip_stop_behind": None,  # m: the tip's stop from a surface its goal (target or detour point) lies behind (default: critical_distance)
    "qp_tip_weight": 1.0e4,  # mu: weight of the tip-task slack in the qp law (1/damping^2)
    "qp_attractor_weight": 100.0,  # mu_a: weight of the attractor terms in the qp law
    "max_joint_speed": None,  # m/s or rad/s: one bound for every joint, or one per joint (default: none)
    "max_point_speed": 0.5,  # m/s: no backbone point moves faster in a step (the step is shortened); null: none
    "critical_rows": "promote",  # distance law: rows closer than r_c the tip task starves go above it | tip-first
}

PLANNING_DEFAULTS: dict[str, Any] = {
    "mode": "hybrid",  # hybrid (reactive, a global plan when a target stalls) | reactive | global
    "planner": "rrtconnect",  # an OMPL geometric planner (contarm.planning._global.PLANNERS)
    "time_limit": 5.0,  # s per global plan
    "seed": 0,  # same scenario + seed -> same trajectory
    "margin": None,  # m: whole-body clearance of every state of a global path (>= collision_distance);
    # default collision_distance + 3 mm (0.008 for the paper's r_s)
    "simplify": True,  # shorten a path found (deterministic)
    "max_checks": 15000,  # state validity checks per global plan (0: no budget, the time limit alone)
    "trigger": "restarts",  # hybrid: plan after the restarts are used up | at the first stall
    "guard": True,  # hybrid/global: a reactive step that would bring the body within collision_distance
    # of an obstacle is not taken; a global plan starts from the pose before it
}

ARM_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "sections": _int(1, L["sections"]),
        "rest_length": {"oneOf": [REST, _list(REST, 1, L["sections"])]},
        "actuator_radius": {"oneOf": [ACT_R, _list(ACT_R, 1, L["sections"])]},
        "extension": {"oneOf": [LEN_RANGE, _list(LEN_RANGE, 1, L["sections"])]},
        "body_radius": NONNEG,
        "model": {"enum": ["exact", "modal"]},
        "modal_order": {**_int(0, L["modal_order"]), "multipleOf": 2},
        "base": {
            "type": "object",
            "additionalProperties": False,
            "properties": {"alpha": ANGLE_RANGE, "beta": ANGLE_RANGE, "z": RANGE},
        },
        "offsets": _list(MATRIX4, 0, L["sections"] - 1),
        "start": _list(COORD, 0, 3 * L["sections"] + 3),
    },
}

SENSING_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "mode": {"enum": ["bands", "ideal"]},
        "bands": _int(1, L["bands"]),
        "sensors_per_band": _int(1, L["sensors_per_band"]),
        "range": POS,
        "fov": {"oneOf": [{"type": "null"}, {"type": "number", "exclusiveMinimum": 0, "maximum": 2 * math.pi}]},
        "tip_band": {"type": "boolean"},
        "estimate_velocity": {"type": "boolean"},
        "samples_per_section": _int(2, L["samples"]),
        "merge": NONNEG,
        "neighbour_margin": NONNEG,
        "max_neighbours": _int(0, L["neighbours"]),
        "second_order": {"type": "boolean"},
    },
}

CONTROLLER_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "critical_distance": POS,
        "collision_distance": NONNEG,
        "repel_gain": _num(0, L["gain"]),
        "tolerance": POS,
        "avoidance": {"type": "boolean"},
        "law": {"enum": ["paper", "chiaverini", "distance", "qp"]},
        "tip_gain": GAIN,
        "max_tip_speed": SPEED,
        "repel_speed": _num(0, L["speed"]),
        "obstacle_velocity": {"type": "boolean"},
        "dt": _num(0, 1.0, exclusive_lo=True),
        "weights": {
            "oneOf": [
                {"type": "null"},
                _list(_num(0, L["weight"], exclusive_lo=True), 0, 3 * L["sections"] + 3),
            ]
        },
        "damping": _num(0, L["gain"]),
        "max_steps_per_target": _int(1, L["steps"]),
        "stall_window": _int(2, L["stall_window"]),
        "stall_progress": NONNEG,
        "recovery": {"type": "boolean"},
        "max_restarts": _int(0, L["restarts"]),
        "detour_distance": POS,
        "clearance_samples": _int(4, L["samples"]),
        "damper_gain": SPEED,
        "damper_start": {"oneOf": [{"type": "null"}, POS]},
        "damper_stop": {"oneOf": [{"type": "null"}, NONNEG]},
        "tip_damper_stop": {"oneOf": [{"type": "null"}, NONNEG]},
        "tip_stop_behind": {"oneOf": [{"type": "null"}, NONNEG]},
        "qp_tip_weight": _num(0, L["weight"], exclusive_lo=True),
        "qp_attractor_weight": _num(0, L["weight"]),
        "max_joint_speed": {
            "oneOf": [{"type": "null"}, SPEED, _list(SPEED, 1, 3 * L["sections"] + 3)],
        },
        "max_point_speed": {"oneOf": [{"type": "null"}, SPEED]},
        "critical_rows": {"enum": ["promote", "project", "tip-first"]},
        "detour": {"enum": ["visible", "sideways"]},
    },
}

PLANNING_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "mode": {"enum": ["hybrid", "reactive", "global"]},
        "planner": {"enum": ["rrtconnect", "rrtstar", "bitstar", "prm", "aorrtc"]},
        "time_limit": {"type": "number", "exclusiveMinimum": 0, "maximum": 3600},
        "seed": {"type": "integer", "minimum": 0, "maximum": 2**31 - 1},
        "margin": {"oneOf": [{"type": "null"}, NONNEG]},
        "simplify": {"type": "boolean"},
        "max_checks": {"type": "integer", "minimum": 0, "maximum": 100_000_000},
        "trigger": {"enum": ["restarts", "stall"]},
        "guard": {"type": "boolean"},
    },
}

OBSTACLE_SCHEMA = {
    "type": "object",
    "required": ["type"],
    "properties": {"type": {"enum": ["points", "sphere", "tube", "mesh"]}},
    "allOf": [
        {
            "if": {"properties": {"type": {"const": "points"}}},
            "then": {
                "additionalProperties": False,
                "properties": {
                    "type": {},
                    "points": POINTS,
                    "file": {"type": "string", "minLength": 1, "pattern": "\\S", "maxLength": 4096},
                },
                "oneOf": [{"required": ["points"]}, {"required": ["file"]}],
            },
        },
        {
            "if": {"properties": {"type": {"const": "sphere"}}},
            "then": {
                "additionalProperties": False,
                "required": ["radius"],
                "properties": {
                    "type": {},
                    "radius": RADIUS,
                    "center": VEC3,
                    "path": {
                        "type": "object",
                        "additionalProperties": False,
                        "required": ["times", "centers"],
                        "properties": {
                            "times": _list(_num(-L["time"], L["time"]), 1, L["polyline"]),
                            "centers": _list(VEC3, 1, L["polyline"]),
                        },
                    },
                },
                "oneOf": [{"required": ["center"]}, {"required": ["path"]}],
            },
        },
        {
            "if": {"properties": {"type": {"const": "tube"}}},
            "then": {
                "additionalProperties": False,
                "required": ["centerline", "radius"],
                "properties": {
                    "type": {},
                    "centerline": _list(VEC3, 2, L["polyline"]),
                    "radius": {"oneOf": [RADIUS, _list(RADIUS, 2, L["polyline"])]},
                    "ring_spacing": _num(1e-4, L["radius"]),
                    "ring_points": _int(1, L["ring_points"]),
                },
            },
        },
        {
            "if": {"properties": {"type": {"const": "mesh"}}},
            "then": {
                "additionalProperties": False,
                "required": ["file"],
                "properties": {
                    "type": {},
                    "file": {"type": "string", "minLength": 1, "pattern": "\\S", "maxLength": 4096},
                    "scale": _num(0, 1e3, exclusive_lo=True),
                    "transform": MATRIX4,
                },
            },
        },
    ],
}

ATTRACTOR_SCHEMA = {
    "oneOf": [
        VEC3,
        {
            "type": "object",
            "additionalProperties": False,
            "required": ["center"],
            "properties": {"center": VEC3, "radius": _num(0, L["radius"]), "gain": GAIN, "max_speed": SPEED},
        },
    ]
}

SCENARIO_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "contarm scenario",
    "description": (
        "A contarm scenario (SI units). Every count, size and magnitude is bounded (maximum, maxItems). "
        "Files are capped too: a scenario file at 1 MiB, a points file at 32 MiB and 1,000,000 points; "
        "YAML nesting at 32 levels, 100 aliases and 250,000 values with aliases expanded; duplicate keys "
        "are errors. A tube has at most 500,000 wall-ring points, all obstacles together 1,500,000 points."
    ),
    "type": "object",
    "additionalProperties": False,
    "required": ["arm", "targets"],
    "properties": {
        "name": {"type": "string", "maxLength": L["text"], "pattern": "^[^\\x00-\\x1f\\x7f]*$"},
        "description": {"type": "string", "maxLength": 10000},
        "arm": ARM_SCHEMA,
        "sensing": SENSING_SCHEMA,
        "controller": CONTROLLER_SCHEMA,
        "planning": PLANNING_SCHEMA,
        "obstacles": _list(OBSTACLE_SCHEMA, 0, L["obstacles"]),
        "attractors": _list(ATTRACTOR_SCHEMA, 0, L["attractors"]),
        "targets": _list(VEC3, 1, L["targets"]),
    },
}


def tip_damper_stop(c: dict) -> float:
    """``controller.tip_damper_stop``, by default ``collision_distance + max_tip_speed dt``: where
    the tip's velocity damper brings the tip to rest, one step of the tip's own motion above r_s
    (a surface point that is not yet the nearest may approach the tip by that much in a step)."""
    if c["tip_damper_stop"] is not None:
        return float(c["tip_damper_stop"])
    return float(c["collision_distance"]) + float(c["max_tip_speed"]) * float(c["dt"])


def tip_stop_behind(c: dict) -> float:
    """``controller.tip_stop_behind``, by default ``critical_distance``: where the tip's velocity
    damper brings the tip to rest from a surface its goal lies behind (the goal on the far side
    of the plane through the sensed surface point, normal to the sensed direction); never below
    :func:`tip_damper_stop` (a value at or below it: the same stop for every surface)."""
    d_b = float(c["critical_distance"]) if c.get("tip_stop_behind") is None else float(c["tip_stop_behind"])
    return max(d_b, tip_damper_stop(c))
