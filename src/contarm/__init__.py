"""contarm: kinematics and reactive path planning of multisection continuum arms."""

from .kinematics import Arm
from .planning import PlanResult, plan
from .scenarios import BUILTIN, Scenario, ScenarioError, example, load_scenario

__version__ = "0.1.0"

__all__ = [
    "BUILTIN",
    "Arm",
    "PlanResult",
    "Scenario",
    "ScenarioError",
    "__version__",
    "example",
    "load_scenario",
    "plan",
]
