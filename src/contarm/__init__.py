"""contarm: kinematics and reactive path planning of multisection continuum arms.

The names below are imported on first use (PEP 562), so that ``import contarm.cli`` is light:
the command line takes over Ctrl-C before numpy and the planner are loaded.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: public name -> the subpackage that defines it
_EXPORTS = {
    "Arm": ".kinematics",
    "Controller": ".planning",
    "SimulatedSensors": ".sensing",
    "PlanResult": ".planning",
    "plan": ".planning",
    "BUILTIN": ".scenarios",
    "Scenario": ".scenarios",
    "ScenarioError": ".scenarios",
    "example": ".scenarios",
    "load_scenario": ".scenarios",
}

__all__ = [
    "BUILTIN",
    "Arm",
    "Controller",
    "PlanResult",
    "Scenario",
    "ScenarioError",
    "SimulatedSensors",
    "__version__",
    "example",
    "load_scenario",
    "plan",
]


#: subpackages reachable as attributes after a bare ``import contarm`` (imported on first use)
_SUBPACKAGES = ("kinematics", "world", "sensing", "planning", "scenarios", "evaluation", "viz", "io", "cli")


def __getattr__(name: str):
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'contarm' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
