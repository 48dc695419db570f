"""Obstacle surfaces for pictures: a mesh decimated for display, a tube's wall as triangles.

Display only: the planner, the sensing and the clearance always use the full geometry.
"""

from __future__ import annotations

import numpy as np

#: meshes with more faces than this are decimated for display
DISPLAY_FACES = 20000


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int = DISPLAY_FACES):
    """Vertex clustering: snap vertices to a grid coarse enough for about ``max_faces`` faces,
    merge each cell's vertices at their mean and drop the faces that collapse.  Returns
    ``(vertices, faces)``; a mesh already small enough comes back as it is."""
    if len(faces) <= max_faces:
        return vertices, faces
    ext = vertices.max(axis=0) - vertices.min(axis=0)
    tri = vertices[faces]
    area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    h = max(np.sqrt(2.0 * area / max_faces), 1e-12)
    for _ in range(12):
        cell = np.floor((vertices - vertices.min(axis=0)) / h).astype(np.int64)
        _, inv = np.unique(cell, axis=0, return_inverse=True)
        inv = inv.ravel()
        f = inv[faces]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        if keep.sum() <= max_faces or h > float(ext.max()):
            break
        h *= 1.3
    nv = inv.max() + 1
    v = np.zeros((nv, 3))
    np.add.at(v, inv, vertices)
    v /= np.bincount(inv, minlength=nv)[:, None]
    f = np.unique(np.sort(f[keep], axis=1), axis=0) if keep.any() else np.zeros((0, 3), dtype=np.int64)
    return v, f


def grid_triangles(grid: np.ndarray):
    """Vertices ``(n*m, 3)`` and faces of a surface sampled on a grid ``(n, m, 3)``."""
    n, m = grid.shape[:2]
    idx = np.arange(n * m).reshape(n, m)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    return grid.reshape(-1, 3), faces


def obstacle_surface(ob, max_faces: int = DISPLAY_FACES):
    """``(vertices, faces)`` to draw for a mesh or a tube, or ``None`` for other obstacles."""
    from ..world import Mesh, Tube

    if isinstance(ob, Mesh):
        return decimate(ob.vertices, ob.faces, max_faces)
    if isinstance(ob, Tube):
        return grid_triangles(ob.wall_surface())
    return None
