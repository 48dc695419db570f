"""Reading obstacles from files: triangle meshes and scanned point clouds.

A small adapter in front of well-kept readers, each imported lazily: trimesh (the ``mesh`` extra)
for ``.stl``, ``.obj``, ``.ply``, ``.off`` meshes and ``.ply`` / ``.xyz`` point clouds, pypcd4 for
``.pcd`` clouds, numpy for ``.npy`` / ``.csv``.  Errors are :class:`ValueError` with a one-line
message; a missing extra says which one to install.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
POINT_SUFFIXES = (".npy", ".csv", ".ply", ".pcd", ".xyz")


def _trimesh():
    try:
        import trimesh
    except ImportError:
        raise ValueError("reading meshes and .ply/.xyz scans needs trimesh: pip install 'contarm[mesh]'") from None
    return trimesh


def read_mesh(path: str | Path):
    """Vertices ``(nv, 3)`` and faces ``(nf, 3)`` of a mesh file, as stored (no scale).

    Duplicate vertices are merged (an STL stores each triangle's corners apart); faces are
    otherwise kept as they are, so that the checks of :class:`contarm.world.Mesh` see them."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"expected a mesh file ({', '.join(MESH_SUFFIXES)}), got {path.name}")
    trimesh = _trimesh()
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
        raise ValueError(f"cannot read mesh {path.name}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    if len(m.faces) and np.all(np.isfinite(m.vertices)):
        m.merge_vertices()  # coincident corners (trimesh's tolerance, 1e-8), every face kept
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)


def read_points(path: str | Path) -> np.ndarray:
    """Points ``(k, 3)`` of a cloud file (.npy, .csv x,y,z rows, .ply, .pcd, .xyz)."""
    path = Path(path)
    suf = path.suffix.lower()
    if suf not in POINT_SUFFIXES:
        raise ValueError(f"expected a points file ({', '.join(POINT_SUFFIXES)}), got {path.name}")
    if suf == ".npy":
        return np.load(path)  # allow_pickle is False by default
    if suf == ".csv":
        return np.loadtxt(path, delimiter=",", ndmin=2)
    if suf == ".pcd":
        try:
            from pypcd4 import PointCloud
        except ImportError:
            raise ValueError("reading .pcd scans needs pypcd4: pip install 'contarm[mesh]'") from None
        pc = PointCloud.from_path(path)
        missing = [c for c in ("x", "y", "z") if c not in pc.fields]
        if missing:
            raise ValueError(f"expected x, y, z fields in {path.name}, got {list(pc.fields)}")
        return np.asarray(pc.numpy(("x", "y", "z")), dtype=float)
    trimesh = _trimesh()
    if suf == ".xyz":
        from trimesh.exchange.xyz import load_xyz

        with open(path, "rb") as fh:
            kw = load_xyz(fh)
        return np.asarray(kw["vertices"], dtype=float).reshape(-1, 3)
    obj = trimesh.load(path, process=False)
    return np.asarray(obj.vertices, dtype=float).reshape(-1, 3)
