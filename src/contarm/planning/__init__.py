"""Reactive task-priority planning: control laws, joint-limit handling, the planner."""

from ._controller import Controller
from ._global import OmplMissing, displacement_bound, ompl_available
from ._laws import LAWS, pinv_w, saturate_limits, solve_tasks
from ._planner import Planner, PlanResult, default_weights, plan

__all__ = [
    "LAWS",
    "Controller",
    "OmplMissing",
    "PlanResult",
    "Planner",
    "default_weights",
    "displacement_bound",
    "ompl_available",
    "pinv_w",
    "plan",
    "saturate_limits",
    "solve_tasks",
]
