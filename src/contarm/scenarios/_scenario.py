"""Scenarios: an arm, its sensing, its controller settings, obstacles, attractors, targets.

A scenario round-trips through plain dicts (:meth:`Scenario.to_dict`,
:meth:`Scenario.from_dict`), which is what a YAML file holds.  Loading
validates against :data:`SCENARIO_SCHEMA` and then the values the schema cannot
check (limits in order, lengths matching the arm, files present), and raises
:class:`ScenarioError` naming the file, the field path and what was expected.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..kinematics import Arm
from ..world import Points, Sphere, Tube
from ._schema import CONTROLLER_DEFAULTS, PLANNING_DEFAULTS, SCENARIO_SCHEMA, SENSING_DEFAULTS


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


def _check_finite(obj, path=()):
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return
    if isinstance(obj, (int, float)):
        if not math.isfinite(obj):
            raise ScenarioError(f"expected a finite number, got {obj}", _path_str(path))
        return
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_finite(v, (*path, k))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_finite(v, (*path, i))


def validate_dict(d: Any) -> None:
    """Check a scenario dict against the schema; raise :class:`ScenarioError` on the first problem."""
    import jsonschema

    if not isinstance(d, dict):
        raise ScenarioError(f"expected a mapping at the top level, got {type(d).__name__}")
    _check_finite(d)
    validator = jsonschema.Draft202012Validator(SCENARIO_SCHEMA)
    errors = sorted(validator.iter_errors(d), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if not errors:
        return
    err = errors[0]
    # descend into oneOf / allOf to the most specific message
    while err.context:
        if err.validator == "oneOf" and all(set(s) == {"required"} for s in err.validator_value):
            keys = " or ".join(s["required"][0] for s in err.validator_value)
            raise ScenarioError(f"expected exactly one of {keys}", _path_str(err.absolute_path))
        err = sorted(err.context, key=lambda e: -len(e.absolute_path))[0]
    path = _path_str(err.absolute_path)
    inst = err.instance
    if err.validator == "additionalProperties":
        extra = sorted(set(inst) - set(err.schema.get("properties", {})))
        raise ScenarioError(f"unknown key {extra[0]!r} (expected one of {sorted(err.schema['properties'])})", path)
    if err.validator == "required":
        raise ScenarioError(err.message, path)
    if err.validator in ("type", "enum", "const"):
        want = err.schema.get("type") or err.schema.get("enum") or err.schema.get("const")
        raise ScenarioError(f"expected {want}, got {inst!r}", path)
    v = err.validator_value
    if err.validator == "minimum":
        raise ScenarioError(f"expected >= {v}, got {inst!r}", path)
    if err.validator == "exclusiveMinimum":
        raise ScenarioError(f"expected > {v}, got {inst!r}", path)
    if err.validator in ("maximum", "exclusiveMaximum"):
        raise ScenarioError(f"expected {'<=' if err.validator == 'maximum' else '<'} {v}, got {inst!r}", path)
    if err.validator == "minItems":
        raise ScenarioError(f"expected at least {v} items, got {len(inst)}", path)
    if err.validator == "maxItems":
        raise ScenarioError(f"expected at most {v} items, got {len(inst)}", path)
    if err.validator == "multipleOf":
        raise ScenarioError(f"expected a multiple of {v}, got {inst!r}", path)
    raise ScenarioError(f"{err.message}", path)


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
        if controller["weights"] is not None and len(controller["weights"]) != arm.dof:
            raise ScenarioError(
                f"expected {arm.dof} weights (the arm's dof), got {len(controller['weights'])}", "controller.weights"
            )

        planning = _planning(d.get("planning") or {}, controller)

        obstacles = []
        for i, ob in enumerate(d.get("obstacles") or []):
            path = f"obstacles[{i}]"
            try:
                obstacles.append(_make_obstacle(ob, base_dir, path))
            except ScenarioError:
                raise
            except ValueError as e:
                raise ScenarioError(str(e), path) from None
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
        return cls(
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
        """A copy with some sensing, controller or planning settings changed (validated)."""
        d = self.to_dict()
        d["sensing"].update(sensing or {})
        d["controller"].update(controller or {})
        d["planning"].update(planning or {})
        return Scenario.from_dict(d, source=self.source)


def _planning(given: dict, controller: dict) -> dict[str, Any]:
    """The ``planning:`` block with its defaults; the checks the schema cannot make."""
    planning = dict(PLANNING_DEFAULTS)
    planning.update(given)
    rs = controller["collision_distance"]
    if planning["margin"] < rs:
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


def _make_obstacle(ob: dict, base_dir: Path, path: str):
    kind = ob["type"]
    if kind == "points":
        if "file" in ob:
            f = Path(ob["file"])
            full = f if f.is_absolute() else base_dir / f
            if not full.exists():
                raise ScenarioError(f"points file not found: {full}", f"{path}.file")
            try:
                if full.suffix == ".npy":
                    pts = np.load(full)
                elif full.suffix == ".csv":
                    pts = np.loadtxt(full, delimiter=",", ndmin=2)
                else:
                    raise ScenarioError(f"expected a .npy or .csv file, got {full.name}", f"{path}.file")
            except ScenarioError:
                raise
            except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
                raise ScenarioError(f"cannot read points file {full}: {e}", f"{path}.file") from None
            return Points(pts, source=ob["file"])
        return Points(ob["points"])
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


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario YAML file (SPEC section 4); a built-in name is also accepted."""
    from ._builtin import BUILTIN, example

    p = Path(path)
    if not p.exists() and str(path) in BUILTIN:
        return example(str(path))
    if not p.exists():
        raise ScenarioError(f"no such file (and not a built-in scenario: {', '.join(BUILTIN)})", source=str(path))
    try:
        d = yaml.safe_load(p.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"cannot read: {e}", source=str(path)) from None
    except yaml.YAMLError as e:
        raise ScenarioError(f"not valid YAML: {str(e).splitlines()[0]}", source=str(path)) from None
    return Scenario.from_dict(d, base_dir=p.parent, source=str(path))


def dump_yaml(d: dict[str, Any]) -> str:
    """A scenario dict as YAML, with short lists (points) kept on one line."""

    class _Dumper(yaml.SafeDumper):
        pass

    def _list(dumper, data):
        flow = all(not isinstance(x, (list, dict)) for x in data)
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)

    _Dumper.add_representer(list, _list)
    return yaml.dump(d, Dumper=_Dumper, sort_keys=False, width=120)
