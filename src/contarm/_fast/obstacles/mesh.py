"""Triangle meshes (static): packer, exact signed/unsigned distance, exact band readings and an
exact bound over a segment, through the kernels of :mod:`contarm._fast.mesh`.

Record :class:`Meshes`: every mesh of the world concatenated, each array in the layout of
:mod:`contarm.world._mesh` (triangles and pseudo-normals in BVH order, the BVH in heap order);
mesh ``i`` owns triangles ``t_off[i]:t_off[i+1]`` of ``tri (nt, 3, 3), fn (nt, 3), en, vn
(nt, 3, 3)``, nodes ``n_off[i]:n_off[i+1]`` of ``lo, hi (nn, 3)`` and leaves
``l_off[i]:l_off[i+1]`` of ``obb_c (nl, 3), obb_ax (nl, 3, 3), obb_ext (nl, 3)``; ``nleaf (n,)``,
``signed (n,)`` (watertight: negative inside); ``stack`` the BVH searches' scratch.  :func:`view` gives mesh ``i`` as the
:class:`~contarm._fast.mesh.PackedMesh` the kernels take (views, no copies).

A mesh does not move (a scenario's ``transform`` is applied when it is loaded): its velocity is 0.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from .._jit import nrt_free, nrt_kept
from ..mesh import STACK, PackedMesh, mesh_distance, mesh_distances, mesh_sector_distances, mesh_segment_bound

KIND = 3
NAME = "mesh"

Meshes = namedtuple("Meshes", "tri fn en vn lo hi obb_c obb_ax obb_ext t_off n_off l_off nleaf signed stack")


def pack(obstacles, sensing_range: float) -> Meshes:
    """The ``mesh`` obstacles of a world, in order (one mesh: its own arrays, no copies)."""
    f64, i64 = np.float64, np.int64
    shapes = {"tri": (3, 3), "fn": (3,), "en": (3, 3), "vn": (3, 3), "lo": (3,), "hi": (3,),
              "obb_c": (3,), "obb_ax": (3, 3), "obb_ext": (3,)}  # fmt: skip
    arrays = {}
    for name, shape in shapes.items():
        parts = [getattr(m, name) for m in obstacles]
        a = parts[0] if len(parts) == 1 else (np.concatenate(parts) if parts else np.zeros((0, *shape)))
        arrays[name] = np.ascontiguousarray(a, dtype=f64)

    def offsets(name):
        return np.concatenate([[0], np.cumsum([len(getattr(m, name)) for m in obstacles])]).astype(i64)

    return Meshes(
        **arrays, t_off=offsets("tri"), n_off=offsets("lo"), l_off=offsets("obb_c"),
        nleaf=np.array([m.nleaf for m in obstacles], dtype=i64),
        signed=np.array([m.signed for m in obstacles], dtype=np.bool_), stack=np.zeros(STACK, dtype=i64),
    )  # fmt: skip


@njit(cache=True, inline="always")
def view(W, i):
    """Mesh ``i`` of the world as a :class:`~contarm._fast.mesh.PackedMesh` (views; inlined, so
    that the kernels taking it stay free of reference counting, :mod:`.._jit`)."""
    M = W.mesh
    t0, t1 = M.t_off[i], M.t_off[i + 1]
    n0, n1 = M.n_off[i], M.n_off[i + 1]
    l0, l1 = M.l_off[i], M.l_off[i + 1]
    return PackedMesh(M.tri[t0:t1], M.fn[t0:t1], M.en[t0:t1], M.vn[t0:t1], M.lo[n0:n1], M.hi[n0:n1],
                      M.obb_c[l0:l1], M.obb_ax[l0:l1], M.obb_ext[l0:l1], M.nleaf[i], M.signed[i], M.stack)  # fmt: skip


@nrt_free
def distance(W, i, x, t, d_out, n_out):
    """Signed (watertight) or unsigned distances ``d_out (m,)`` and away-directions ``n_out (m, 3)``
    of ``x (m, 3)`` to mesh ``i``: :meth:`contarm.world.Mesh.distance`."""
    mesh_distances(view(W, i), x, d_out, n_out)


@nrt_kept
def read_bands(W, T, t, rng, psi, half, out):
    """Lower the band readings ``out (nb, nsens)`` by the exact readings of every mesh
    (:meth:`contarm.world.Mesh.sector_distances` with ``max_distance = rng``): the nearest point of
    the surface in each sensor's wedge; a whole band reads 0 when its centre is inside a watertight
    mesh.  The kernel folds into ``out`` with ``min`` and prunes against it, which leaves the
    minimum unchanged."""
    nm = W.mesh.nleaf.shape[0]
    if nm == 0:
        return
    nb = T.shape[0]
    p = np.empty((nb, 3))
    R = np.empty((nb, 3, 3))
    for b in range(nb):
        for r in range(3):
            p[b, r] = T[b, r, 3]
            for c in range(3):
                R[b, r, c] = T[b, r, c]
    for i in range(nm):
        M = view(W, i)
        mesh_sector_distances(M, p, R, psi, half, rng, out)
        if M.signed:
            for b in range(nb):
                if mesh_distance(M, p[b, 0], p[b, 1], p[b, 2])[0] < 0.0:
                    out[b, :] = 0.0


@nrt_free
def velocity(W, i, t, out):
    out[:] = 0.0


#: segments longer than this (m) get no bound (-inf): see :func:`chord_bounds`
CHORD_MAX = 0.003


@nrt_free
def chord_bounds(W, i, XA, XB, t, out):
    """``out[j]``: a lower bound of mesh ``i``'s distance over the straight segment from ``XA[j]``
    to ``XB[j]``: for segments up to :data:`CHORD_MAX` long, the exact smallest distance between
    the segment and the triangles for an open surface, or for a watertight mesh when the segment
    is outside it and does not touch it (``-inf`` otherwise):
    :func:`contarm._fast.mesh.mesh_segment_bound`; ``-inf`` (no bound, always safe) for longer ones.

    Why the cut: a segment's exact distance costs about ``1 + length / leaf size`` point queries
    (in a lumen about the arm every leaf of the wall's ring along the segment is nearly as near),
    so on long segments it costs more than the halvings it saves.  Measured on the mesh-airway
    poses (BENCHMARKS.md): whole-body clearance 2.2 ms per pose with the cut, 2.2 ms exact
    everywhere, 6.0 ms with no bound (7 104 triangles); 10 ms, 16 ms, 7 ms (10^5 triangles)."""
    M = view(W, i)
    c2 = CHORD_MAX * CHORD_MAX
    for j in range(XA.shape[0]):
        l2 = (XB[j, 0] - XA[j, 0]) ** 2 + (XB[j, 1] - XA[j, 1]) ** 2 + (XB[j, 2] - XA[j, 2]) ** 2
        if l2 > c2:
            out[j] = -np.inf
        else:
            out[j] = mesh_segment_bound(M, XA[j, 0], XA[j, 1], XA[j, 2], XB[j, 0], XB[j, 1], XB[j, 2])
