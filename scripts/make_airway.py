"""Make the built-in ``mesh-airway`` lumen: src/contarm/scenarios/data/airway.stl (millimetres).

A doubly bent, gently tapering lumen, as a segmentation of an airway would give it: an open
triangle surface (no end caps) swept along a centerline.  The centerline starts at the paper
arm's resting tip (0, 0, 450) mm going +Z, runs straight 50 mm, bends 45 degrees toward +X (bend
radius 200 mm), then 45 degrees toward +Y (bend radius 200 mm); the inner radius tapers linearly
from 60 mm to 52 mm.  Rings every pi/128 rad of bend (every 5 mm on the straight run), 48 vertices
around, frames transported along the centerline without twist.  Deterministic: the same bytes
on every run (binary STL, fixed header).

    python scripts/make_airway.py            # writes the package data file
    python scripts/make_airway.py --check    # exits 1 if the file differs from what it would write
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "src" / "contarm" / "scenarios" / "data" / "airway.stl"
AROUND = 48


def centerline_mm() -> np.ndarray:
    from contarm.scenarios._builtin import airway_centerline

    return 1000.0 * airway_centerline()


def radius_mm(c: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    return 60.0 - 8.0 * s / s[-1]


def lumen(c: np.ndarray, r: np.ndarray):
    """Vertices ``(rings * AROUND, 3)`` and faces of the swept surface, normals facing inward
    (toward the centerline: the lumen is the free space)."""
    tan = np.gradient(c, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    n1 = np.array([1.0, 0.0, 0.0]) - tan[0, 0] * tan[0]
    n1 /= np.linalg.norm(n1)
    ang = 2 * np.pi * np.arange(AROUND) / AROUND
    rings = []
    for k in range(len(c)):
        n1 = n1 - np.dot(n1, tan[k]) * tan[k]
        n1 /= np.linalg.norm(n1)
        n2 = np.cross(tan[k], n1)
        rings.append(c[k] + r[k] * (np.cos(ang)[:, None] * n1 + np.sin(ang)[:, None] * n2))
    v = np.concatenate(rings)
    faces = []
    for k in range(len(c) - 1):
        for j in range(AROUND):
            a, b = k * AROUND + j, k * AROUND + (j + 1) % AROUND
            a2, b2 = a + AROUND, b + AROUND
            faces += [(a, a2, b), (b, a2, b2)]
    return v, np.array(faces, dtype=np.int64)


def stl_bytes(v: np.ndarray, f: np.ndarray) -> bytes:
    tri = v[f].astype(np.float32)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = nrm, tri
    header = b"contarm mesh-airway lumen, millimetres (scripts/make_airway.py)".ljust(80, b" ")
    return header + np.uint32(len(f)).tobytes() + rec.tobytes()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    c = centerline_mm()
    data = stl_bytes(*lumen(c, radius_mm(c)))
    if "--check" in argv:
        same = OUT.exists() and OUT.read_bytes() == data
        print(f"{OUT.name}: {'up to date' if same else 'differs'}")
        return 0 if same else 1
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_bytes(data)
    print(f"wrote {OUT} ({len(data)} bytes, sha256 {hashlib.sha256(data).hexdigest()[:16]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
