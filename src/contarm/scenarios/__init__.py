"""Scenario files: schema, validation, loading, and the built-in scenarios."""

from ._builtin import BUILTIN, example, example_dict
from ._scenario import Attractor, Scenario, ScenarioError, dump_yaml, load_scenario, validate_dict
from ._schema import CONTROLLER_DEFAULTS, PLANNING_DEFAULTS, SCENARIO_SCHEMA, SENSING_DEFAULTS

__all__ = [
    "BUILTIN",
    "CONTROLLER_DEFAULTS",
    "PLANNING_DEFAULTS",
    "SCENARIO_SCHEMA",
    "SENSING_DEFAULTS",
    "Attractor",
    "Scenario",
    "ScenarioError",
    "dump_yaml",
    "example",
    "example_dict",
    "load_scenario",
    "validate_dict",
]
