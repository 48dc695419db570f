"""Scenarios: an arm, its sensing, its controller settings, obstacles, attractors, targets.

A scenario round-trips through plain dicts (:meth:`Scenario.to_dict`,
:meth:`Scenario.from_dict`), which is what a YAML file holds.  Loading
validates against :data:`SCENARIO_SCHEMA` and then the values the schema cannot
check (limits in order, lengths matching the arm, files present), and raises
:class:`ScenarioError` naming the file, the field path and what was expected.
"""

from __future__ import annotations

import copy
import itertools
import math
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .._input import MAX_SCENARIO_BYTES, InputError, core_resolvers, load_yaml, read_input_file, read_points_file
from ..kinematics import Arm
from ..world import Points, Sphere, Tube
from ..world._obstacles import MAX_RING_POINTS, MAX_SPHERE_SAMPLES
from ._schema import CONTROLLER_DEFAULTS, PLANNING_DEFAULTS, SCENARIO_SCHEMA, SENSING_DEFAULTS, tip_damper_stop
from ._semantic import check_semantics


class ScenarioError(ValueError):
    """A scenario that cannot be used: ``source`` (file), ``path`` (field) and the reason."""

    def __init__(self, message: str, path: str = "", source: str | None = None):
        self.source, self.path, self.reason = source, path, message
        where = f"{source}: " if source else ""
        field_ = f"{path}: " if path else ""
        super().__init__(f"{where}{field_}{message}")


@dataclass(frozen=True)
class Attractor:
    """A region that pulls the nearest part of the arm: a ball of ``radius`` around ``center``
    (a point when ``radius`` is 0), pulled at ``gain`` (1/s) times the distance, at most ``max_speed``."""

    center: np.ndarray
    radius: float = 0.0
    gain: float = 1.0
    max_speed: float = 0.05

    def to_dict(self) -> dict[str, Any]:
        return {"center": self.center.tolist(), "radius": self.radius, "gain": self.gain, "max_speed": self.max_speed}


def _path_str(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


MAX_NESTING = 64


def _short(value) -> str:
    """``repr`` cut to a readable length (a message quotes what came, not all of it), with YAML's
    spellings of null and booleans (``null``, ``true``: what the file says, not Python's ``None``)."""
    return _YamlRepr().repr(value)


def _choices(values) -> str:
    """Choices as the file spells them: ``'bands' or 'ideal'``, ``one of 'a', 'b' or 'c'``."""
    words = [_short(w) for w in values]
    return " or ".join(words) if len(words) <= 2 else f"one of {', '.join(words[:-1])} or {words[-1]}"


class _YamlRepr(reprlib.Repr):
    def __init__(self):
        super().__init__()
        self.maxstring, self.maxother, self.maxlist, self.maxdict, self.maxlevel = 60, 60, 6, 6, 3

    def repr_NoneType(self, x, level):  # noqa: N802 (reprlib's name for the type's method)
        return "null"

    def repr_bool(self, x, level):
        return "true" if x else "false"


#: Most points that all the obstacles of a scenario may hold together (the sensors' point sets).
MAX_OBSTACLE_POINTS = 1_500_000


def _declared_points(ob: dict) -> int:
    """The points an obstacle will hold, from its declaration alone (0 for a file: counted when read)."""
    if ob["type"] == "points":
        return len(ob.get("points", ()))
    if ob["type"] == "sphere":
        return min(int(4 * math.pi * ob["radius"] ** 2 / 0.002**2) + 1, MAX_SPHERE_SAMPLES)
    if ob["type"] == "tube":
        c = np.asarray(ob["centerline"], dtype=float)
        length = float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))
        return int(length / ob.get("ring_spacing", 0.03927) + 2) * int(ob.get("ring_points", 8))
    return 0


def _check_finite(obj, path=()):
    """Numbers finite and ints of a sane size, keys text, text without lone surrogates, nesting
    bounded (a dict from Python may be anything: deep, recursive, of any key type)."""
    if len(path) > MAX_NESTING:
        raise ScenarioError(f"nested deeper than {MAX_NESTING} levels", _path_str(path[:8]) + "...")
    if isinstance(obj, bool) or obj is None:
        return
    if isinstance(obj, str):
        try:
            obj.encode("utf-8")
        except UnicodeEncodeError:
            raise ScenarioError("expected text, got a lone surrogate character", _path_str(path)) from None
        return
    if isinstance(obj, int):
        if abs(obj) > 2**53:
            raise ScenarioError(f"expected a number of sane size, got an integer of {len(str(abs(obj)))} digits",
                                _path_str(path))  # fmt: skip
        return
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ScenarioError(f"expected a finite number, got {obj}", _path_str(path))
        return
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, str):
                raise ScenarioError(f"expected text keys, got {k!r}", _path_str(path))
            _check_finite(k, (*path, "<key>"))
            _check_finite(v, (*path, k))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_finite(v, (*path, i))
    elif isinstance(obj, (np.floating, np.integer)):
        _check_finite(obj.item(), path)
    else:
        raise ScenarioError(f"expected numbers, text, lists or mappings, got {type(obj).__name__}", _path_str(path))


def _vec3_rows(validator, bounds, instance, schema):
    """The ``items: VEC3`` of a long list of points, checked in one plain loop (the same messages
    as the schema's keywords, a hundred times faster than descending into every number)."""
    if not validator.is_type(instance, "array"):
        return
    from jsonschema.exceptions import ValidationError

    lo, hi = bounds
    for i, p in enumerate(instance):
        if not isinstance(p, list):
            yield ValidationError(f"expected array, got {_short(p)}", path=[i])
            continue
        if len(p) != 3:
            yield ValidationError(f"expected 3 items (x, y, z), got {len(p)}", path=[i])
            continue
        for j, x in enumerate(p):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                yield ValidationError(f"expected number, got {_short(x)}", path=[i, j])
            elif x > hi:
                yield ValidationError(f"expected <= {hi}, got {_short(x)}", path=[i, j])
            elif x < lo:
                yield ValidationError(f"expected >= {lo}, got {_short(x)}", path=[i, j])


def _fast_points(node, vec3):
    """A copy of a schema with every ``items: VEC3`` replaced by the ``x-vec3-rows`` keyword."""
    if isinstance(node, dict):
        out = {k: _fast_points(v, vec3) for k, v in node.items()}
        if node.get("items") == vec3:
            del out["items"]
            out["x-vec3-rows"] = [vec3["items"]["minimum"], vec3["items"]["maximum"]]
        return out
    if isinstance(node, list):
        return [_fast_points(v, vec3) for v in node]
    return node


_VALIDATOR = None


def _validator():
    """A validator of :data:`SCENARIO_SCHEMA` (lists of points checked by :func:`_vec3_rows`)."""
    global _VALIDATOR
    if _VALIDATOR is None:
        import jsonschema

        from ._schema import VEC3

        cls = jsonschema.validators.extend(jsonschema.Draft202012Validator, {"x-vec3-rows": _vec3_rows})
        _VALIDATOR = cls(_fast_points(SCENARIO_SCHEMA, VEC3))
    return _VALIDATOR


def validate_dict(d: Any) -> None:
    """Check a scenario dict against the schema; raise :class:`ScenarioError` on the first problem."""

    if not isinstance(d, dict):
        kind = {list: "a list", str: "text", int: "a number", float: "a number"}.get(type(d), type(d).__name__)
        raise ScenarioError(f"expected a mapping (key: value lines) at the top level, got {kind}")
    _check_finite(d)
    validator = _validator()
    # the first errors found (a wrong shape repeated over a long list is reported once, quickly;
    # unknown and missing keys are checked before the values below them), the shallowest first
    first = itertools.islice(validator.iter_errors(d), 64)
    errors = sorted(first, key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if not errors:
        return
    err = errors[0]
    # descend into oneOf / allOf to the most specific message
    while err.context:
        if err.validator == "oneOf" and all(set(s) == {"required"} for s in err.validator_value):
            keys = " or ".join(s["required"][0] for s in err.validator_value)
            raise ScenarioError(f"expected exactly one of {keys}", _path_str(err.absolute_path))
        ctx = err.context
        if err.validator == "oneOf":
            # the alternatives of the value's own type (a number out of range, not "expected null")
            fitting = [e for e in ctx if e.validator != "type" or len(e.absolute_path) > len(err.absolute_path)]
            if not fitting:
                kinds = [str(b.get("type", "")) for b in err.validator_value]
                if all(kinds):
                    names = {"null": "null", "number": "a number", "array": "a list", "integer": "an integer",
                             "object": "a mapping", "string": "text", "boolean": "true or false"}  # fmt: skip
                    want = " or ".join(dict.fromkeys(names.get(k, k) for k in kinds))
                    raise ScenarioError(f"expected {want}, got {_short(err.instance)}", _path_str(err.absolute_path))
            ctx = fitting or ctx
        err = sorted(ctx, key=lambda e: -len(e.absolute_path))[0]
    path = _path_str(err.absolute_path)
    inst = err.instance
    if err.validator == "oneOf" and all(isinstance(s, dict) and set(s) == {"required"} for s in err.validator_value):
        keys = [s["required"][0] for s in err.validator_value]  # (no context: more than one is given)
        given = [k for k in keys if isinstance(inst, dict) and k in inst]
        raise ScenarioError(f"expected exactly one of {' or '.join(keys)}, got {' and '.join(given) or 'none'}", path)
    if err.validator == "additionalProperties":
        extra = sorted(set(inst) - set(err.schema.get("properties", {})))
        raise ScenarioError(f"unknown key {extra[0]!r} (expected {_choices(sorted(err.schema['properties']))})", path)
    if err.validator == "required":
        raise ScenarioError(err.message, path)
    if err.validator in ("type", "enum", "const"):
        want = err.schema.get("type") or err.schema.get("enum") or err.schema.get("const")
        if err.validator == "enum":
            want = _choices(want)
        hint = ""
        if want == "string" and (inst is None or isinstance(inst, (bool, int, float))):
            hint = " (YAML reads it as a number, true/false or null: text that looks like one goes in quotes, '010')"
        raise ScenarioError(f"expected {want}, got {_short(inst)}{hint}", path)
    v = err.validator_value
    if err.validator == "minimum":
        raise ScenarioError(f"expected >= {v}, got {_short(inst)}", path)
    if err.validator == "exclusiveMinimum":
        raise ScenarioError(f"expected > {v}, got {_short(inst)}", path)
    if err.validator in ("maximum", "exclusiveMaximum"):
        raise ScenarioError(f"expected {'<=' if err.validator == 'maximum' else '<'} {v}, got {_short(inst)}", path)
    if err.validator == "minItems":
        raise ScenarioError(f"expected at least {v} items, got {len(inst)}", path)
    if err.validator == "maxItems":
        raise ScenarioError(f"expected at most {v} items, got {len(inst)}", path)
    if err.validator == "maxLength":
        raise ScenarioError(f"expected at most {v} characters, got {len(inst)}", path)
    if err.validator == "minLength" or (err.validator == "pattern" and err.validator_value == "\\S"):
        raise ScenarioError(f"expected a file name, got {_short(inst)}", path)
    if err.validator == "pattern":
        raise ScenarioError(f"expected text without control characters, got {_short(inst)}", path)
    if err.validator == "multipleOf":
        raise ScenarioError(f"expected a multiple of {v}, got {_short(inst)}", path)
    raise ScenarioError(" ".join(err.message.split())[:300], path)


@dataclass
class Scenario:
    """A planning problem.  ``sensing`` and ``controller`` hold every setting, defaults filled in."""

    arm: Arm
    targets: np.ndarray
    obstacles: list = field(default_factory=list)
    attractors: list[Attractor] = field(default_factory=list)
    sensing: dict[str, Any] = field(default_factory=lambda: dict(SENSING_DEFAULTS))
    controller: dict[str, Any] = field(default_factory=lambda: dict(CONTROLLER_DEFAULTS))
    planning: dict[str, Any] = field(default_factory=lambda: dict(PLANNING_DEFAULTS))
    name: str = "scenario"
    description: str = ""
    source: str | None = None

    # ------------------------------------------------------------------ dicts
    @classmethod
    def from_dict(cls, d: dict[str, Any], base_dir: str | Path | None = None, source: str | None = None) -> Scenario:
        """Build (and validate) a scenario from a plain dict; relative files resolve against ``base_dir``."""
        try:
            return cls._from_dict(d, Path(base_dir) if base_dir else Path.cwd(), source)
        except ScenarioError as e:
            if e.source is None and source is not None:
                raise ScenarioError(e.reason, e.path, source) from None
            raise

    @classmethod
    def _from_dict(cls, d, base_dir: Path, source):
        validate_dict(d)
        d = copy.deepcopy(d)
        arm_d = dict(d["arm"])
        for name in ("base",):
            if name in arm_d:
                arm_d[name] = {k: tuple(v) for k, v in arm_d[name].items()}
        for k, (lo, hi) in (arm_d.get("base") or {}).items():
            if lo > hi:
                raise ScenarioError(f"expected lower <= upper, got [{lo}, {hi}]", f"arm.base.{k}")
        ext = np.asarray(arm_d.get("extension", (0.0, 0.06)), dtype=float)
        if np.any(ext.reshape(-1, 2)[:, 0] > ext.reshape(-1, 2)[:, 1]):
            raise ScenarioError(f"expected lower <= upper, got {ext.tolist()}", "arm.extension")
        n = arm_d.get("sections", 3)
        dof = 3 * n + len(arm_d.get("base") or {})
        if "start" in arm_d and len(arm_d["start"]) != dof:
            raise ScenarioError(f"expected {dof} values (the arm's dof), got {len(arm_d['start'])}", "arm.start")
        for key in ("rest_length", "actuator_radius"):
            v = arm_d.get(key)
            if isinstance(v, list) and len(v) != n:
                raise ScenarioError(f"expected one value or {n} (one per section), got {len(v)}", f"arm.{key}")
        if isinstance(ext.tolist(), list) and ext.ndim == 2 and len(ext) != n:
            raise ScenarioError(f"expected [lower, upper] or {n} of them, got {len(ext)}", "arm.extension")
        start = arm_d.pop("start", None)
        try:
            arm = Arm(**arm_d)
        except ValueError as e:
            raise ScenarioError(str(e), "arm") from None
        if start is not None:
            s = np.asarray(start, dtype=float)
            bad = np.flatnonzero((s < arm.lower - 1e-12) | (s > arm.upper + 1e-12))
            if len(bad):
                j = int(bad[0])
                raise ScenarioError(
                    f"expected {arm.joint_names[j]} in [{arm.lower[j]}, {arm.upper[j]}], got {s[j]}", f"arm.start[{j}]"
                )
            arm.start = arm.clip(s)

        sensing = dict(SENSING_DEFAULTS)
        sensing.update(d.get("sensing") or {})
        controller = dict(CONTROLLER_DEFAULTS)
        controller.update(d.get("controller") or {})
        if sensing["range"] <= controller["critical_distance"]:
            raise ScenarioError(
                f"expected range > controller.critical_distance ({controller['critical_distance']}), "
                f"got {sensing['range']}",
                "sensing.range",
            )
        d_i = sensing["range"] if controller["damper_start"] is None else controller["damper_start"]
        for key, default, what in (
            ("damper_stop", controller["critical_distance"], "critical_distance"),
            (
                "tip_damper_stop",
                tip_damper_stop({**controller, "tip_damper_stop": None}),
                "collision_distance + max_tip_speed * dt",
            ),
            ("tip_stop_behind", controller["critical_distance"], "critical_distance"),
        ):
            d_s = default if controller[key] is None else controller[key]
            if d_i <= d_s:
                # the field given is blamed: the stop when only it was set, else damper_start
                start_given = controller["damper_start"] is not None
                field = "damper_start" if start_given or controller[key] is None else key
                start = f"{d_i}" if start_given else f"{d_i}, the default: the sensing range"
                stop = f"{d_s}, the default: {what}" if controller[key] is None else f"{d_s}"
                raise ScenarioError(f"expected damper_start ({start}) > {key} ({stop})", f"controller.{field}")
        mjs = controller["max_joint_speed"]
        if isinstance(mjs, list) and len(mjs) != arm.dof:
            raise ScenarioError(f"expected {arm.dof} max_joint_speed values (the arm's dof) or one number, got {len(mjs)}",
                                "controller.max_joint_speed")  # fmt: skip
        if controller["weights"] is not None and len(controller["weights"]) != arm.dof:
            raise ScenarioError(
                f"expected {arm.dof} weights (the arm's dof), got {len(controller['weights'])}", "controller.weights"
            )

        planning = _planning(d.get("planning") or {}, controller)

        obstacles = []
        budget = MAX_OBSTACLE_POINTS
        declared = [_declared_points(ob) for ob in d.get("obstacles") or []]
        total = 0
        for i, n_i in enumerate(declared):  # before anything is built (a tube too large: its own message)
            total += n_i
            if total > budget and n_i <= MAX_RING_POINTS:
                raise ScenarioError(
                    f"the obstacles hold more than {MAX_OBSTACLE_POINTS} points in all (cloud points, tube wall "
                    "rings and sphere samples)",
                    f"obstacles[{i}]",
                )
        for i, ob in enumerate(d.get("obstacles") or []):
            path = f"obstacles[{i}]"
            too_many = ScenarioError(
                f"the obstacles hold more than {MAX_OBSTACLE_POINTS} points in all (cloud points, tube wall "
                "rings and sphere samples)",
                path,
            )
            try:
                obstacles.append(_make_obstacle(ob, base_dir, path, budget))
            except ScenarioError:
                raise
            except ValueError as e:
                raise ScenarioError(str(e), path) from None
            budget -= len(obstacles[-1].sensed_points(0.0))
            if budget < 0:
                raise too_many
        attractors = []
        for a in d.get("attractors") or []:
            if isinstance(a, list):
                attractors.append(Attractor(np.asarray(a, dtype=float)))
            else:
                attractors.append(
                    Attractor(
                        np.asarray(a["center"], dtype=float),
                        float(a.get("radius", 0.0)),
                        float(a.get("gain", 1.0)),
                        float(a.get("max_speed", 0.05)),
                    )
                )
        sc = cls(
            arm=arm,
            targets=np.asarray(d["targets"], dtype=float),
            obstacles=obstacles,
            attractors=attractors,
            sensing=sensing,
            controller=controller,
            planning=planning,
            name=d.get("name", "scenario"),
            description=d.get("description", ""),
            source=source,
        )
        check_semantics(sc)
        return sc

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name}
        if self.description:
            d["description"] = self.description
        d["arm"] = self.arm.to_dict()
        d["sensing"] = dict(self.sensing)
        d["controller"] = dict(self.controller)
        d["planning"] = dict(self.planning)
        d["obstacles"] = [ob.to_dict() for ob in self.obstacles]
        d["attractors"] = [a.to_dict() for a in self.attractors]
        d["targets"] = np.asarray(self.targets).tolist()
        return d

    def with_settings(
        self, sensing: dict | None = None, controller: dict | None = None, planning: dict | None = None
    ) -> Scenario:
        """A copy with some sensing, controller or planning settings changed (validated).  A
        planning margin that is the default of the old ``collision_distance`` (r_s + 3 mm) is worked
        out again from a new one, unless ``planning`` sets it."""
        d = self.to_dict()
        rs = self.controller["collision_distance"]
        if "margin" not in (planning or {}) and self.planning.get("margin") == round(rs + MARGIN_OVER_RS, 12):
            d["planning"]["margin"] = None
        d["sensing"].update(sensing or {})
        d["controller"].update(controller or {})
        d["planning"].update(planning or {})
        return Scenario.from_dict(d, source=self.source)


#: the default planning margin over the collision distance (m)
MARGIN_OVER_RS = 0.003


def _planning(given: dict, controller: dict) -> dict[str, Any]:
    """The ``planning:`` block with its defaults; the checks the schema cannot make."""
    planning = dict(PLANNING_DEFAULTS)
    planning.update(given)
    rs = controller["collision_distance"]
    if planning["margin"] is None:
        planning["margin"] = round(rs + MARGIN_OVER_RS, 12)
    elif planning["margin"] < rs:
        raise ScenarioError(
            f"expected >= controller.collision_distance ({rs}), got {planning['margin']}", "planning.margin"
        )
    if planning["planner"] == "prm":
        raise ScenarioError(
            "prm is not usable from Python: OMPL's PRM checks states in a second thread, and the ompl 2.x "
            "wheels keep Python's lock during solve, so the two threads can deadlock (seen with ompl 2.0.1); "
            "expected rrtconnect, rrtstar, bitstar or aorrtc",
            "planning.planner",
        )
    if planning["planner"] != PLANNING_DEFAULTS["planner"]:
        from ..planning._global import available_planners, ompl_available

        if ompl_available() and planning["planner"] not in available_planners():
            raise ScenarioError(
                f"expected one of {list(available_planners())} (this OMPL build), got {planning['planner']!r}",
                "planning.planner",
            )
    return planning


def _make_obstacle(ob: dict, base_dir: Path, path: str, budget: int | None = None):
    kind = ob["type"]
    if kind == "points":
        if "file" in ob:
            f = Path(ob["file"])
            full = f if f.is_absolute() else base_dir / f
            try:
                found = full.exists()
            except (OSError, ValueError) as e:  # a name too long, a NUL in it
                raise ScenarioError(f"cannot use the path {str(full)!r}: {getattr(e, 'strerror', None) or e}",
                                    f"{path}.file") from None  # fmt: skip
            if not found:
                raise ScenarioError(f"points file not found: {full}", f"{path}.file")
            try:
                pts = read_points_file(full)
            except InputError as e:
                raise ScenarioError(f"{full}: {e}", f"{path}.file") from None
            if budget is not None and len(pts) > budget:
                raise ScenarioError(
                    f"{full}: {len(pts)} points; the obstacles may hold {MAX_OBSTACLE_POINTS} in all", f"{path}.file"
                )
            return Points(pts, source=ob["file"])
        return Points(ob["points"])
    if kind == "mesh":
        return _make_mesh(ob, base_dir, path)
    if kind == "sphere":
        if "path" in ob:
            return Sphere(ob["radius"], times=ob["path"]["times"], centers=ob["path"]["centers"])
        return Sphere(ob["radius"], center=ob["center"])
    return Tube(
        ob["centerline"],
        ob["radius"],
        ring_spacing=ob.get("ring_spacing", 0.03927),
        ring_points=ob.get("ring_points", 8),
    )


#: a mesh larger than this (m) after scaling is most likely in millimetres
UNITS_WARNING_EXTENT = 5.0


def _make_mesh(ob: dict, base_dir: Path, path: str):
    """A :class:`~contarm.world.Mesh` from a ``type: mesh`` entry: the file read through trimesh,
    scaled, then transformed; a one-line :class:`ScenarioError` for anything unusable and a
    warning when the extent suggests the file is in millimetres with ``scale`` 1."""
    import warnings

    from .._input import MAX_MESH_BYTES, read_input_file
    from ..world import Mesh
    from ..world._files import MESH_SUFFIXES, mesh_from_bytes

    f = Path(ob["file"])
    full = f if f.is_absolute() else base_dir / f
    if full.suffix.lower() not in MESH_SUFFIXES:
        raise ScenarioError(f"expected a {', '.join(MESH_SUFFIXES)} file, got {full.name}", f"{path}.file")
    if not full.exists():
        raise ScenarioError(f"mesh file not found: {full}", f"{path}.file")
    try:
        v, faces = mesh_from_bytes(read_input_file(full, MAX_MESH_BYTES), full.suffix, full.name)
    except InputError as e:
        raise ScenarioError(f"{full}: {e}", f"{path}.file") from None
    except ValueError as e:
        raise ScenarioError(str(e), f"{path}.file") from None
    scale = float(ob.get("scale", 1.0))
    v = v * scale
    if "transform" in ob:
        T = np.asarray(ob["transform"], dtype=float)
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise ScenarioError(f"expected a last row [0, 0, 0, 1], got {T[3].tolist()}", f"{path}.transform")
        v = v @ T[:3, :3].T + T[:3, 3]
    source = {k: ob[k] for k in ("file", "scale", "transform") if k in ob}
    try:
        mesh = Mesh(v, faces, source=source)
    except ValueError as e:
        raise ScenarioError(f"{full.name}: {e}", f"{path}.file") from None
    ext = float(np.max(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)))
    if ext > UNITS_WARNING_EXTENT and scale == 1.0:
        warnings.warn(
            f"{path}: mesh {full.name} is {ext:.4g} m across with scale 1; if the file is in millimetres, "
            "set scale: 0.001",
            UserWarning,
            stacklevel=2,
        )
    return mesh


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario YAML file (SPEC section 4); a built-in name is also accepted."""
    from ._builtin import BUILTIN, example

    p = Path(path)
    try:
        found = p.exists()
    except (OSError, ValueError) as e:
        raise ScenarioError(f"cannot use the path: {getattr(e, 'strerror', None) or e}", source=str(path)) from None
    if not found and str(path) in BUILTIN:
        return example(str(path))
    if not found:
        raise ScenarioError(f"no such file (and not a built-in scenario: {', '.join(BUILTIN)})", source=str(path))
    try:
        d = load_yaml(read_input_file(p, MAX_SCENARIO_BYTES))
    except InputError as e:
        msg = str(e)
        if msg[:1].isdigit():  # "line:column: reason"
            raise ScenarioError(f"{path}:{msg}") from None
        raise ScenarioError(msg, source=str(path)) from None
    if d is None:
        raise ScenarioError(
            "empty file: expected a scenario (a mapping with at least arm and targets)", source=str(path)
        )
    return Scenario.from_dict(d, base_dir=p.parent, source=str(path))


def dump_yaml(d: dict[str, Any]) -> str:
    """A scenario dict as YAML, with short lists (points) kept on one line."""

    class _Dumper(yaml.SafeDumper):
        pass

    core_resolvers(_Dumper, replace=False)  # a name "1e5" or "off" written quoted: it reads back as text

    def _list(dumper, data):
        flow = all(not isinstance(x, (list, dict)) for x in data)
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)

    _Dumper.add_representer(list, _list)
    return yaml.dump(d, Dumper=_Dumper, sort_keys=False, width=120)
