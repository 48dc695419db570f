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
        if path.suffix.lower() == ".stl":  # trimesh's STL reader alone: no Trimesh object to cache
            from trimesh.exchange.stl import load_stl

            with open(path, "rb") as fh:
                kw = load_stl(fh)
            v, f = kw["vertices"], kw["faces"]
        else:
            m = trimesh.load(path, force="mesh", process=False)
            v, f = m.vertices, m.faces
    except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
        raise ValueError(
            f"cannot read mesh {path.name}: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
        ) from None
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if len(f) and np.all(np.isfinite(v)):
        v, f = merge_coincident(v, f)
    return v, f


def merge_coincident(v: np.ndarray, f: np.ndarray):
    """Merge bit-identical vertices (an STL stores each triangle's corners apart): a hash of the
    coordinates' bits groups them, and the groups are checked, so that a hash collision falls
    back to an exact row sort."""
    bits = np.ascontiguousarray(v + 0.0).view(np.uint64)  # + 0.0: -0.0 and 0.0 alike

    def mix(z):  # splitmix64's finaliser
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))

    with np.errstate(over="ignore"):
        h = mix(mix(mix(bits[:, 0]) ^ bits[:, 1]) ^ bits[:, 2])
    _, first, inv = np.unique(h, return_index=True, return_inverse=True)
    inv = inv.ravel()
    if not np.array_equal(bits[first][inv], bits):
        _, first, inv = np.unique(bits, axis=0, return_index=True, return_inverse=True)
        inv = inv.ravel()
    return v[first], inv[f]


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
