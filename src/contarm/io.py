"""Writing a plan's outputs (SPEC section 6): summary.json and trajectory.csv.

Every file is written to a temporary name beside it and renamed into place,
so a failure never leaves a half-written file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _atomic(path: Path, write_to, suffix: str = ".tmp") -> None:
    """Call ``write_to(tmp_path)``, then rename the temporary file into place (removed on failure)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write_to(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _atomic_write(path: Path, write) -> None:
    """A text file written by ``write(f)``, atomically."""

    def to(tmp):
        with open(tmp, "w", newline="") as f:
            write(f)

    _atomic(path, to)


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


def backbone_frames(result, arm, points_per_section: int = 10) -> np.ndarray:
    """Backbone frames per step in the CRVisToolkit convention: for each step, one row per
    backbone point (``points_per_section`` per section plus the base), each row a 4x4
    homogeneous transform flattened column-major (MATLAB's ``reshape(T, 1, 16)``).

    Returns
    -------
    ndarray, shape (K, N * points_per_section + 1, 16)
    """
    s = np.linspace(0.0, arm.n_sections, arm.n_sections * points_per_section + 1)
    out = np.empty((len(result.q), len(s), 16))
    for i, q in enumerate(result.q):
        T = arm.transform(q, s)
        out[i] = np.swapaxes(T, 1, 2).reshape(len(s), 16)
    return out


def write_npz(result, arm, path) -> None:
    """``trajectory.npz``: ``t, q, tip, target, clearance, active, saturated, joint_names``,
    ``s`` (the backbone arc parameters) and ``frames`` (:func:`backbone_frames`)."""
    frames = backbone_frames(result, arm)
    s = np.linspace(0.0, arm.n_sections, frames.shape[1])
    arrays = dict(
        t=result.t, q=result.q, tip=result.tip, target=result.target, clearance=result.clearance,
        active=result.active, saturated=result.saturated, joint_names=np.array(result.joint_names), s=s,
        frames=frames,
    )  # fmt: skip
    _atomic(Path(path), lambda tmp: np.savez_compressed(tmp, **arrays), suffix=".npz")


def write_outputs(result, out_dir, arm=None) -> list[Path]:
    """Write ``summary.json``, ``trajectory.csv`` and (given the arm) ``trajectory.npz`` into ``out_dir``."""
    out = Path(out_dir)
    paths = [out / "summary.json", out / "trajectory.csv"]
    write_summary(result, paths[0])
    write_trajectory(result, paths[1])
    if arm is not None:
        paths.append(out / "trajectory.npz")
        write_npz(result, arm, paths[2])
    return paths
