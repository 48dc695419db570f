"""Validation at the public boundary.  Messages name the argument, what was
expected and what was received; the core behind these checks trusts its inputs."""

from __future__ import annotations

import numpy as np


def _describe(x) -> str:
    arr = np.asarray(x)
    if arr.ndim == 0:
        return repr(arr.item()) if arr.dtype.kind in "fiub" else repr(x)
    return f"an array of shape {arr.shape}"


def check_vector(x, n: int, name: str) -> np.ndarray:
    """A finite float vector of length ``n``."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Expected {name} as {n} numbers, got {x!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"Expected {name} with shape ({n},), got {_describe(x)}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"Expected finite values in {name}, got {arr[bad]} at index {bad}")
    return arr


def check_points(x, name: str) -> np.ndarray:
    """Finite points of shape ``(m, 3)`` (a single point ``(3,)`` is accepted as ``m = 1``)."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Expected {name} as (m, 3) numbers, got {x!r}") from None
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"Expected {name} with shape (m, 3), got {_describe(x)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Expected finite values in {name}, got NaN or inf")
    return arr


def check_arc(s, n_sections: int) -> tuple[np.ndarray, bool]:
    """Arc parameters in ``[0, N]``; returns the flat array and whether the input was a scalar."""
    try:
        arr = np.asarray(s, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Expected s as a number or 1-D array in [0, {n_sections}], got {s!r}") from None
    scalar = arr.ndim == 0
    if arr.ndim > 1:
        raise ValueError(f"Expected s as a number or 1-D array, got an array of shape {arr.shape}")
    flat = np.atleast_1d(arr)
    if not np.all(np.isfinite(flat)):
        raise ValueError("Expected finite s, got NaN or inf")
    out = (flat < 0.0) | (flat > n_sections)
    if out.any():
        bad = flat[out][0]
        raise ValueError(f"Expected s in [0, {n_sections}], got {bad}")
    return flat, scalar


def check_positive(x, name: str, allow_zero: bool = False) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"Expected {name} as a number, got {x!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        want = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"Expected {name} {want}, got {v}")
    return v
