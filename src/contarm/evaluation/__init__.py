"""Evaluation: randomised scene families, planner variants, metrics and sweeps (SPEC section 8).

Metrics per run (``results.csv``): the SPEC columns plus ``time_below_rc`` (s of simulated time
with clearance below r_c), ``rms_tip_error`` / ``max_tip_error`` (tip to the target being
tracked, every step), ``tip_path_length``, ``peak_joint_speed`` (largest |dq/dt| of any joint, in
its own unit, m/s or rad/s), ``step_time_median`` / ``step_time_p99`` (compute time of a control
step as called from Python, including its clearance evaluation), ``sim_time``, ``wall_time``,
``global_plans``, ``planning_time``, ``message`` and ``scene`` (the scene's description: for the
traps and near families its kind, e.g. ``trap: dome``, ``near: wall``).
"""

from ._bench import (
    COLUMNS,
    SUITES,
    VARIANTS,
    markdown,
    metrics,
    read_results,
    run_task,
    run_tasks,
    scenario_for,
    summarise,
    tasks_for,
    wilson,
    write_results,
)
from ._families import FAMILIES, feasible, generate

__all__ = [
    "COLUMNS",
    "FAMILIES",
    "SUITES",
    "VARIANTS",
    "feasible",
    "generate",
    "markdown",
    "metrics",
    "read_results",
    "run_task",
    "run_tasks",
    "scenario_for",
    "summarise",
    "tasks_for",
    "wilson",
    "write_results",
]
