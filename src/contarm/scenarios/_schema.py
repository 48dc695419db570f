"""The JSON Schema of scenario files (SPEC section 4, with this project's extensions)
and the defaults of every optional setting."""

from __future__ import annotations

import math
from typing import Any

NUM = {"type": "number"}
POS = {"type": "number", "exclusiveMinimum": 0}
NONNEG = {"type": "number", "minimum": 0}
VEC3 = {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3}
RANGE = {"type": "array", "items": NUM, "minItems": 2, "maxItems": 2}
POINTS = {"type": "array", "items": VEC3, "minItems": 1}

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
    "second_order": True,  # ideal: raise each row's rate by the distance a step loses beyond first order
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
    "max_steps_per_target": 500,
    "stall_window": 50,  # steps
    "stall_progress": 0.002,  # m of progress expected over the window
    "recovery": True,
    "max_restarts": 3,
    "detour_distance": 0.08,  # m: first restart's detour, grows with each restart
    "clearance_samples": 64,  # per section
    "damper_gain": 0.1,  # xi, m/s: the approach speed a velocity damper allows at damper_start
    "damper_start": None,  # d_i, m: where a damper starts acting (default: the sensing range r_0)
    "damper_stop": None,  # d_s, m: where a body damper (qp law) allows no approach (default: r_c)
    "tip_damper_stop": None,  # d_s at the tip (every law), m (default: collision_distance)
    "qp_tip_weight": 1.0e4,  # mu: weight of the tip-task slack in the qp law (1/damping^2)
    "qp_attractor_weight": 100.0,  # mu_a: weight of the attractor terms in the qp law
}

ARM_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "sections": {"type": "integer", "minimum": 1},
        "rest_length": {"oneOf": [POS, {"type": "array", "items": POS, "minItems": 1}]},
        "actuator_radius": {"oneOf": [POS, {"type": "array", "items": POS, "minItems": 1}]},
        "extension": {"oneOf": [RANGE, {"type": "array", "items": RANGE, "minItems": 1}]},
        "body_radius": NONNEG,
        "model": {"enum": ["exact", "modal"]},
        "modal_order": {"type": "integer", "minimum": 0, "multipleOf": 2},
        "base": {
            "type": "object",
            "additionalProperties": False,
            "properties": {"alpha": RANGE, "beta": RANGE, "z": RANGE},
        },
        "offsets": {"type": "array"},
        "start": {"type": "array", "items": NUM},
    },
}

SENSING_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "mode": {"enum": ["bands", "ideal"]},
        "bands": {"type": "integer", "minimum": 1},
        "sensors_per_band": {"type": "integer", "minimum": 1},
        "range": POS,
        "fov": {"oneOf": [{"type": "null"}, {"type": "number", "exclusiveMinimum": 0, "maximum": 2 * math.pi}]},
        "tip_band": {"type": "boolean"},
        "estimate_velocity": {"type": "boolean"},
        "samples_per_section": {"type": "integer", "minimum": 2},
        "merge": NONNEG,
        "second_order": {"type": "boolean"},
    },
}

CONTROLLER_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "critical_distance": POS,
        "collision_distance": NONNEG,
        "repel_gain": NONNEG,
        "tolerance": POS,
        "avoidance": {"type": "boolean"},
        "law": {"enum": ["paper", "chiaverini", "distance", "qp"]},
        "tip_gain": POS,
        "max_tip_speed": POS,
        "repel_speed": NONNEG,
        "obstacle_velocity": {"type": "boolean"},
        "dt": POS,
        "weights": {"oneOf": [{"type": "null"}, {"type": "array", "items": POS}]},
        "damping": NONNEG,
        "max_steps_per_target": {"type": "integer", "minimum": 1},
        "stall_window": {"type": "integer", "minimum": 2},
        "stall_progress": NONNEG,
        "recovery": {"type": "boolean"},
        "max_restarts": {"type": "integer", "minimum": 0},
        "detour_distance": POS,
        "clearance_samples": {"type": "integer", "minimum": 4},
        "damper_gain": POS,
        "damper_start": {"oneOf": [{"type": "null"}, POS]},
        "damper_stop": {"oneOf": [{"type": "null"}, NONNEG]},
        "tip_damper_stop": {"oneOf": [{"type": "null"}, NONNEG]},
        "qp_tip_weight": POS,
        "qp_attractor_weight": NONNEG,
    },
}

OBSTACLE_SCHEMA = {
    "type": "object",
    "required": ["type"],
    "properties": {"type": {"enum": ["points", "sphere", "tube"]}},
    "allOf": [
        {
            "if": {"properties": {"type": {"const": "points"}}},
            "then": {
                "additionalProperties": False,
                "properties": {"type": {}, "points": POINTS, "file": {"type": "string"}},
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
                    "radius": POS,
                    "center": VEC3,
                    "path": {
                        "type": "object",
                        "additionalProperties": False,
                        "required": ["times", "centers"],
                        "properties": {"times": {"type": "array", "items": NUM, "minItems": 1}, "centers": POINTS},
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
                    "centerline": {"type": "array", "items": VEC3, "minItems": 2},
                    "radius": POS,
                    "ring_spacing": POS,
                    "ring_points": {"type": "integer", "minimum": 1},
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
            "properties": {"center": VEC3, "radius": NONNEG, "gain": POS, "max_speed": POS},
        },
    ]
}

SCENARIO_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "contarm scenario",
    "type": "object",
    "additionalProperties": False,
    "required": ["arm", "targets"],
    "properties": {
        "name": {"type": "string"},
        "description": {"type": "string"},
        "arm": ARM_SCHEMA,
        "sensing": SENSING_SCHEMA,
        "controller": CONTROLLER_SCHEMA,
        "obstacles": {"type": "array", "items": OBSTACLE_SCHEMA},
        "attractors": {"type": "array", "items": ATTRACTOR_SCHEMA},
        "targets": {"type": "array", "items": VEC3, "minItems": 1},
    },
}
