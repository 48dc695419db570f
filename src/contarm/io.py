"""Writing a plan's outputs (SPEC section 6): summary.json and trajectory.csv.

Every file is written to a temporary name beside it and renamed into place,
so a failure never leaves a half-written file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_summary(result, path) -> None:
    """``summary.json``: the dict of :meth:`PlanResult.summary`."""
    _atomic_write(Path(path), lambda f: json.dump(result.summary(), f, indent=2))


def trajectory_header(result) -> list[str]:
    return ["step", "t", "target", *result.joint_names, "tip_x", "tip_y", "tip_z", "clearance"]


def write_trajectory(result, path) -> None:
    """``trajectory.csv``: one row per control step, the start pose first."""

    def write(f):
        f.write(",".join(trajectory_header(result)) + "\n")
        for i in range(len(result.t)):
            vals = [str(i), repr(float(result.t[i])), str(int(result.target[i]))]
            vals += [repr(float(x)) for x in result.q[i]]
            vals += [repr(float(x)) for x in result.tip[i]]
            c = result.clearance[i]
            vals.append(repr(float(c)) if np.isfinite(c) else "inf")
            f.write(",".join(vals) + "\n")

    _atomic_write(Path(path), write)


def write_outputs(result, out_dir) -> list[Path]:
    """Write ``summary.json`` and ``trajectory.csv`` into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    paths = [out / "summary.json", out / "trajectory.csv"]
    write_summary(result, paths[0])
    write_trajectory(result, paths[1])
    return paths
