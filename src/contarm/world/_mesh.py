"""Triangle-mesh obstacles: exact point-to-triangle distance through a bounding-volume hierarchy.

A mesh is its triangles (SPEC section 7).  The distance is the exact Euclidean distance to the
nearest triangle; when the mesh is watertight, with a consistent winding, it is signed (negative
inside the solid), the sign taken from the angle-weighted pseudo-normal of the nearest feature
(face, edge or vertex; Baerentzen & Aanaes 2005), which is exact for a closed manifold.  An open
surface (a lumen wall, a scanned patch) gives the unsigned distance.  Either is 1-Lipschitz.

Array layout (written once, shared with the compiled twin :mod:`contarm._fast.mesh`):

* triangles in BVH order: ``tri (nt, 3, 3)`` (vertex ``A, B, C`` of each), ``face_id (nt,)`` the
  index of each in the input faces;
* pseudo-normals (unit): ``fn (nt, 3)`` faces, ``en (nt, 3, 3)`` edges ``AB, BC, CA``,
  ``vn (nt, 3, 3)`` vertices ``A, B, C`` (zeros for an open surface);
* the BVH, a complete binary tree in heap order (children of node ``i`` are ``2i+1, 2i+2``):
  ``lo, hi (nn, 3)`` node boxes (empty padding leaves have ``lo = +inf``), leaves are the last
  ``nleaf`` nodes, leaf ``j`` holding triangles ``[j*LEAF, min((j+1)*LEAF, nt))``.  Each node is
  split at the median of its triangles' centroids along its longest extent (:func:`build_bvh`);
  each leaf also has an oriented box (:func:`leaf_obbs`): ``obb_c (nleaf, 3)`` centre,
  ``obb_ax (nleaf, 3, 3)`` axes (rows; the last along the leaf's mean normal) and
  ``obb_ext (nleaf, 3)`` half extents (``-1`` for an empty leaf), far tighter than the axis-aligned
  box for the nearly flat patch a leaf holds, and tested after it.

Building is vectorised (one partition of all triangles per level, then the box merges).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: triangles per BVH leaf
LEAF = 8


def build_bvh(tri: FloatArray):
    """A BVH over triangles ``tri (nt, 3, 3)``: ``(order, lo, hi, nleaf)`` (module docstring);
    ``order (nt,)`` is the permutation that puts the input triangles in BVH order.

    Median splits, all nodes of a level at once: each node's triangles are partitioned at the
    median of their centroids along the node's longest extent (``numpy.argpartition``), so every
    node is a compact run of the order.  The triangle count is padded to ``nleaf * LEAF`` with
    dummies that sort last in every node, so they only ever fill the tail."""
    nt = len(tri)
    nleaf = 1 << max(0, math.ceil(math.log2(max(1, -(-nt // LEAF)))))
    N = nleaf * LEAF
    # centroids in the current order, one row per axis (contiguous reductions); dummies +inf
    # (float32: the split only needs a good order, not exact values).  The dummies sort last in
    # every node, so the nodes holding any are the last ones of every level (node ``j`` of size
    # ``m`` holds ``min(m, nt - j m)`` real triangles): only those need the dummies masked when
    # their largest centroid is found.
    lo_c = np.full((3, N), np.inf, dtype=np.float32)
    lo_c[:, :nt] = tri.mean(axis=1).T
    order = np.arange(N)
    m = N
    while m > LEAF:
        nseg = N // m
        seg = lo_c.reshape(3, nseg, m)
        top = seg.max(axis=2)
        j0 = nt // m  # the first node holding dummies
        if j0 < nseg:
            tail = seg[:, j0:]
            top[:, j0:] = np.where(np.isfinite(tail), tail, np.float32(-np.inf)).max(axis=2)
        ext = top - seg.min(axis=2)  # (3, nseg)
        ax = np.argmax(np.where(np.isfinite(ext), ext, -1.0), axis=0)
        keys = seg[ax, np.arange(nseg)]  # (nseg, m)
        part = (np.argpartition(keys, m // 2, axis=1) + (np.arange(nseg) * m)[:, None]).ravel()
        order, lo_c = order[part], lo_c.take(part, axis=1)  # C order
        m //= 2
    order = order[:nt]
    t = tri[order]
    lo = np.full((nleaf, 3), np.inf)
    hi = np.full((nleaf, 3), -np.inf)
    used = -(-nt // LEAF)
    pad = np.repeat(t[(used - 1) * LEAF][None], used * LEAF - nt, axis=0)  # copies: same extents
    blocks = np.concatenate([t, pad]).reshape(used, LEAF * 3, 3)
    lo[:used] = blocks.min(axis=1)
    hi[:used] = blocks.max(axis=1)
    los, his = [lo], [hi]
    while len(los[-1]) > 1:
        a, b = los[-1], his[-1]
        los.append(np.minimum(a[0::2], a[1::2]))
        his.append(np.maximum(b[0::2], b[1::2]))
    # heap order: the root level first
    return order, np.concatenate(los[::-1]), np.concatenate(his[::-1]), nleaf


def leaf_obbs(tri: FloatArray, nleaf: int, per: int = LEAF):
    """Oriented boxes of the leaves of triangles ``tri (nt, 3, 3)`` in BVH order (module docstring);
    ``per`` triangles a leaf (default :data:`LEAF`; the compiled band readings box groups of
    leaves the same way)."""
    nt = len(tri)
    used = -(-nt // per)
    # the last leaf padded with copies of its first triangle (no effect on its extents)
    pts = np.concatenate([tri, np.repeat(tri[(used - 1) * per][None], used * per - nt, axis=0)])
    pts = pts.reshape(used, per * 3, 3)
    cen = pts.mean(axis=1)
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nsum = np.concatenate([cr, np.zeros((used * per - nt, 3))]).reshape(used, per, 3).sum(axis=1)
    # the normal: the area-weighted mean, or any axis when the faces cancel out (a folded leaf)
    bad = np.linalg.norm(nsum, axis=1) < 1e-300
    nsum[bad] = [0.0, 0.0, 1.0]
    n = nsum / np.linalg.norm(nsum, axis=1, keepdims=True)
    a = np.where((np.abs(n[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = a - np.einsum("ij,ij->i", a, n)[:, None] * n
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(n, u)
    ax = np.stack([u, w, n], axis=1)  # (used, 3, 3), rows
    rel = [np.ascontiguousarray(pts[:, :, i]) - cen[:, i : i + 1] for i in range(3)]  # (used, 3 per)
    mid = np.empty((used, 3))
    ext = np.empty((used, 3))
    for j in range(3):
        loc = rel[0] * ax[:, j, 0:1] + rel[1] * ax[:, j, 1:2] + rel[2] * ax[:, j, 2:3]
        lmax, lmin = loc.max(axis=1), loc.min(axis=1)
        mid[:, j] = 0.5 * (lmax + lmin)
        ext[:, j] = 0.5 * (lmax - lmin) * (1 + 1e-12) + 1e-15
    c = cen + mid[:, 0:1] * ax[:, 0] + mid[:, 1:2] * ax[:, 1] + mid[:, 2:3] * ax[:, 2]
    obb_c = np.zeros((nleaf, 3))
    obb_ax = np.tile(np.eye(3), (nleaf, 1, 1))
    obb_ext = np.full((nleaf, 3), -1.0)
    obb_c[:used], obb_ax[:used], obb_ext[:used] = c, ax, ext
    return obb_c, obb_ax, obb_ext


def closest_on_triangles(p: FloatArray, a: FloatArray, b: FloatArray, c: FloatArray):
    """Closest points ``(k, 3)`` of triangles ``a, b, c (k, 3)`` to points ``p (k, 3)``, and the
    feature holding each: 0 face, 1-3 vertex A/B/C, 4-6 edge AB/BC/CA (Ericson, *Real-Time
    Collision Detection*, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        conds = [
            (d1 <= 0) & (d2 <= 0),
            (d3 >= 0) & (d4 <= d3),
            (vc <= 0) & (d1 >= 0) & (d3 <= 0),
            (d6 >= 0) & (d5 <= d6),
            (vb <= 0) & (d2 >= 0) & (d6 <= 0),
            (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
        ]
        region = np.select(conds, [1, 2, 4, 3, 6, 5], default=0)
        denom = va + vb + vc
        v = np.select(
            [region == 1, region == 2, region == 4, region == 3, region == 6, region == 5],
            [0.0, 1.0, d1 / (d1 - d3), 0.0, 0.0, 1.0 - (d4 - d3) / ((d4 - d3) + (d5 - d6))],
            default=vb / denom,
        )
        w = np.select(
            [region == 1, region == 2, region == 4, region == 3, region == 6, region == 5],
            [0.0, 0.0, 0.0, 1.0, d2 / (d2 - d6), (d4 - d3) / ((d4 - d3) + (d5 - d6))],
            default=vc / denom,
        )
    q = a + v[:, None] * ab + w[:, None] * ac
    return q, region


def _unit_rows(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def mesh_topology(faces: NDArray[np.int64]):
    """Edge structure of ``faces (nf, 3)``: per face its three unique-edge ids ``(nf, 3)`` (edges
    ``v0v1, v1v2, v2v0``), faces per unique edge ``(ne,)``, and whether the winding is consistent
    (every edge shared by two faces is traversed in opposite directions)."""
    nv = int(faces.max()) + 1
    u, v = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    _, inv, counts = np.unique(np.minimum(u, v) * nv + np.maximum(u, v), return_inverse=True, return_counts=True)
    directed = np.sort(u * nv + v)
    consistent = bool(np.all(directed[1:] != directed[:-1]))
    return inv.reshape(-1, 3), counts, consistent


class Mesh:
    """A static triangle-mesh obstacle.

    Parameters
    ----------
    vertices : array-like, shape (nv, 3)
        Vertex positions (m), after any scale and transform.
    faces : array-like of int, shape (nf, 3)
        Vertex indices of each triangle.
    source : dict, optional
        What :meth:`to_dict` writes (``file``, ``scale``, ``transform``); the vertices inline
        otherwise.
    compiled : bool, optional
        Answer :meth:`distance` and :meth:`sector_distances` with the compiled kernels of
        :mod:`contarm._fast.mesh` (the same arrays, the same results to rounding); default: when
        numba imports.  ``False`` keeps to the vectorised numpy twin (:meth:`distance_numpy`,
        :meth:`sector_distances_numpy`), which the tests hold the kernels equal to.

    The mesh is checked: at least one face, finite vertices, indices in range, no degenerate
    (zero-area) face, no edge shared by more than two faces (non-manifold).  It is signed
    (:attr:`signed`) when every edge is shared by exactly two faces with opposite directions; a
    negative enclosed volume (inward normals) is turned outward.
    """

    kind = "mesh"
    moving = False

    def __init__(self, vertices, faces, source: dict[str, Any] | None = None, compiled: bool | None = None) -> None:
        v = np.asarray(vertices, dtype=float)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(f"Expected a mesh with faces, got {len(v)} vertices and {len(f)} faces (empty mesh)")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
            raise ValueError(f"Expected finite vertices, got {v[bad].tolist()} at vertex {bad}")
        f = f.astype(np.int64)
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"Expected face indices in [0, {len(v) - 1}], got {int(f.min())}..{int(f.max())}")
        tri = v[f]
        cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area2 = np.linalg.norm(cr, axis=1)
        ext = float(np.max(v.max(axis=0) - v.min(axis=0)))
        degen = np.flatnonzero(area2 <= 1e-12 * max(ext, 1e-300) ** 2)
        if len(degen):
            raise ValueError(f"Expected no degenerate (zero-area) faces, got {len(degen)}, e.g. face {int(degen[0])}")
        edge_ids, counts, consistent = mesh_topology(f)
        if np.any(counts > 2):
            e = int(np.flatnonzero(counts > 2)[0])
            face = int(np.flatnonzero((edge_ids == e).any(axis=1))[0])
            raise ValueError(
                f"Expected a manifold mesh, got {int(np.sum(counts > 2))} edges shared by more than two faces, "
                f"e.g. an edge of face {face}"
            )
        self.signed = bool(np.all(counts == 2) and consistent)
        if self.signed:
            vol = float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))) / 6.0
            if vol < 0:
                f = f[:, ::-1].copy()
                tri = v[f]
                cr = -cr
                edge_ids = edge_ids[:, [1, 0, 2]]  # edges of the reversed face: v2v1 (old BC), v1v0 (AB), v0v2 (CA)
            self.volume = abs(vol)
        else:
            self.volume = 0.0
        self.vertices, self.faces, self.source = v, f, source
        fn = cr / np.linalg.norm(cr, axis=1, keepdims=True)
        order, self.lo, self.hi, self.nleaf = build_bvh(tri)
        self.face_id = order.astype(np.int64)
        self.tri = np.ascontiguousarray(tri[order])
        self.obb_c, self.obb_ax, self.obb_ext = leaf_obbs(self.tri, self.nleaf)
        self.fn = np.ascontiguousarray(fn[order])
        if self.signed:
            # edge pseudo-normals: sum of the two faces' normals; vertex: angle-weighted sum
            esum = np.zeros((len(counts), 3))
            for k in range(3):
                np.add.at(esum, edge_ids[:, k], fn)
            en = _unit_rows(esum[edge_ids])  # (nf, 3, 3): v0v1, v1v2, v2v0 = AB, BC, CA
            ang = np.empty((len(f), 3))
            for k in range(3):
                e1 = tri[:, (k + 1) % 3] - tri[:, k]
                e2 = tri[:, (k + 2) % 3] - tri[:, k]
                cosv = np.einsum("ij,ij->i", e1, e2) / (np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1))
                ang[:, k] = np.arccos(np.clip(cosv, -1.0, 1.0))
            vsum = np.zeros((len(v), 3))
            for k in range(3):
                np.add.at(vsum, f[:, k], ang[:, k : k + 1] * fn)
            vn = _unit_rows(vsum[f])
            self.en = np.ascontiguousarray(en[order])
            self.vn = np.ascontiguousarray(vn[order])
        else:
            self.en = np.zeros((len(f), 3, 3))
            self.vn = np.zeros((len(f), 3, 3))
        self._centroid_tree = None
        if compiled is None:
            from .. import _fast

            compiled = _fast.available()
        self.compiled = bool(compiled)
        self._packed = None

    # ------------------------------------------------------------------ queries
    @property
    def n_triangles(self) -> int:
        return len(self.tri)

    def _centroids(self):
        if self._centroid_tree is None:
            from scipy.spatial import cKDTree

            self._centroid_tree = cKDTree(self.tri.mean(axis=1))
        return self._centroid_tree

    def _leaf_pairs(self, x: FloatArray, radius: FloatArray):
        """``(point, leaf)`` pairs whose leaf box is within ``radius (m,)`` of point ``x (m, 3)``,
        by a level-by-level descent of the BVH (all points at once)."""
        m = len(x)
        pt = np.arange(m)
        node = np.zeros(m, dtype=np.int64)
        first_leaf = self.nleaf - 1
        while True:
            lo, hi = self.lo[node], self.hi[node]
            gap = np.maximum(np.maximum(lo - x[pt], x[pt] - hi), 0.0)
            keep = np.einsum("ij,ij->i", gap, gap) <= radius[pt] ** 2
            pt, node = pt[keep], node[keep]
            if len(node) == 0:
                return pt, node
            if node[0] >= first_leaf:  # the leaves' oriented boxes
                lf = node - first_leaf
                loc = np.einsum("pj,pij->pi", x[pt] - self.obb_c[lf], self.obb_ax[lf])
                gap = np.maximum(np.abs(loc) - self.obb_ext[lf], 0.0)
                keep = (np.einsum("ij,ij->i", gap, gap) <= radius[pt] ** 2) & (self.obb_ext[lf, 0] >= 0)
                return pt[keep], lf[keep]
            pt = np.repeat(pt, 2)
            node = (2 * np.repeat(node, 2) + 1) + np.tile([0, 1], len(node))

    def _pair_triangles(self, pt, leaf):
        """Expand ``(point, leaf)`` pairs to ``(point, triangle)`` pairs."""
        k = leaf[:, None] * LEAF + np.arange(LEAF)[None]
        pt = np.broadcast_to(pt[:, None], k.shape)
        ok = k < len(self.tri)
        return pt[ok], k[ok]

    def nearest(self, x):
        """Nearest surface points ``(m, 3)``, unsigned distances ``(m,)``, triangle indices in BVH
        order ``(m,)`` and features ``(m,)`` (see :func:`closest_on_triangles`)."""
        x = np.asarray(x, dtype=float)
        m = len(x)
        # an upper bound: the nearest triangle centroid is a point of the surface
        ub, _ = self._centroids().query(x)
        ub = ub * (1 + 1e-12) + 1e-15
        best_d2 = np.full(m, np.inf)
        best_k = np.zeros(m, dtype=np.int64)
        best_q = np.zeros((m, 3))
        best_r = np.zeros(m, dtype=np.int64)
        chunk = 4096
        for i0 in range(0, m, chunk):
            xs = x[i0 : i0 + chunk]
            pt, leaf = self._leaf_pairs(xs, ub[i0 : i0 + chunk])
            pt, k = self._pair_triangles(pt, leaf)
            t = self.tri[k]
            q, reg = closest_on_triangles(xs[pt], t[:, 0], t[:, 1], t[:, 2])
            e = xs[pt] - q
            d2 = np.einsum("ij,ij->i", e, e)
            # the smallest per point; among equal ones the lowest triangle index
            o = np.lexsort((k, d2, pt))
            first = np.ones(len(o), dtype=bool)
            first[1:] = pt[o][1:] != pt[o][:-1]
            sel = o[first]
            idx = i0 + pt[sel]
            best_d2[idx], best_k[idx], best_q[idx], best_r[idx] = d2[sel], k[sel], q[sel], reg[sel]
        return best_q, np.sqrt(best_d2), best_k, best_r

    def pseudo_normal(self, k, region):
        """The pseudo-normal ``(m, 3)`` of feature ``region`` of triangles ``k`` (BVH order)."""
        out = self.fn[k].copy()
        for r, (arr, j) in {1: (self.vn, 0), 2: (self.vn, 1), 3: (self.vn, 2),
                            4: (self.en, 0), 5: (self.en, 1), 6: (self.en, 2)}.items():  # fmt: skip
            sel = region == r
            out[sel] = arr[k[sel], j]
        return out

    @property
    def packed(self):
        """The mesh as the compiled kernels take it (:class:`contarm._fast.mesh.PackedMesh`)."""
        if self._packed is None:
            from .._fast.mesh import pack_mesh

            self._packed = pack_mesh(self)
        return self._packed

    def distance(self, x, t: float = 0.0):
        if not self.compiled:
            return self.distance_numpy(x, t)
        from .._fast.mesh import mesh_distances

        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
        d, n = np.empty(len(x)), np.empty((len(x), 3))
        mesh_distances(self.packed, x, d, n)
        return d, n

    def distance_numpy(self, x, t: float = 0.0):
        """:meth:`distance` by the vectorised numpy twin."""
        x = np.asarray(x, dtype=float)
        q, d, k, reg = self.nearest(x)
        e = x - q
        sgn = np.ones(len(x))
        if self.signed:
            pn = self.pseudo_normal(k, reg)
            sgn = np.where(np.einsum("ij,ij->i", e, pn) < 0, -1.0, 1.0)
        n = np.where((d > 0)[:, None], sgn[:, None] * e / np.where(d > 0, d, 1.0)[:, None], self.fn[k])
        return sgn * d, n

    def velocity(self, t: float = 0.0):
        return np.zeros(3)

    def sensed_points(self, t: float = 0.0):
        return self.vertices

    def sensed_tree(self, t: float = 0.0):
        return None

    def sector_distances(self, p, R, psi, half: float, t: float = 0.0, max_distance: float = np.inf):
        """Exact band readings (see :meth:`sector_distances_numpy`), compiled when :attr:`compiled`."""
        if not self.compiled:
            return self.sector_distances_numpy(p, R, psi, half, t, max_distance)
        from .._fast.mesh import mesh_sector_distances

        pk = self.packed
        p = np.ascontiguousarray(p, dtype=float)
        out = np.full((len(p), len(psi)), np.inf)
        mesh_sector_distances(
            pk, p, np.ascontiguousarray(R, dtype=float),
            np.ascontiguousarray(psi, dtype=float), float(half), float(max_distance), out,
        )  # fmt: skip
        if self.signed:
            out[self.distance(p)[0] < 0] = 0.0
        return out

    def sector_distances_numpy(self, p, R, psi, half: float, t: float = 0.0, max_distance: float = np.inf):
        """Exact proximity-sensor readings against the triangles: for band centres ``p (nb, 3)``
        with frames ``R (nb, 3, 3)`` and sensors at azimuths ``psi (S,)`` with fields ``+-half``
        (any elevation), the distance from each band centre to the nearest point of the surface
        inside each sensor's wedge, shape ``(nb, S)``; ``inf`` where none is within
        ``max_distance``; 0 for a band centre inside a watertight mesh.

        A wedge of width at most pi is convex, so the nearest point of a triangle's part inside it
        is the triangle's own nearest point when that lies in the wedge, and otherwise lies on one
        of the wedge's two bounding half-planes, which cut the triangle in a segment.  Wider fields
        are split into such wedges.
        """
        p = np.asarray(p, dtype=float)
        nb, S = len(p), len(psi)
        out = np.full((nb, S), np.inf)
        radius = np.full(nb, float(max_distance) if np.isfinite(max_distance) else 1e300)
        pt, leaf = self._leaf_pairs(p, radius)
        b, k = self._pair_triangles(pt, leaf)
        if len(b):
            loc = np.einsum("kvi,kij->kvj", self.tri[k] - p[b][:, None, :], R[b])  # vertices in band frames
            sector_readings(loc, b, psi, half, max_distance, out)
        if self.signed:
            inside = self.distance_numpy(p)[0] < 0
            out[inside] = 0.0
        return out

    def to_dict(self) -> dict[str, Any]:
        if self.source is not None:
            return {"type": "mesh", **self.source}
        return {"type": "mesh", "vertices": self.vertices.tolist(), "faces": self.faces.tolist()}


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _segment_origin_distance(a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from the origin to segments ``a -> b (k, 3)``."""
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    w = np.clip(-np.einsum("ij,ij->i", a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    return np.linalg.norm(a + w[:, None] * ab, axis=1)


def _half_plane_cut(loc: FloatArray, phi: FloatArray) -> FloatArray:
    """Distance from the origin to the part of triangles ``loc (k, 3, 3)`` (band frame) on the
    half-plane through the z-axis at azimuth ``phi (k,)``; ``inf`` where they do not meet it."""
    nrm = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1)
    dirn = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
    s = np.einsum("kvi,ki->kv", loc, nrm)  # signed distances of the vertices to the plane
    pts = np.full((len(loc), 3, 3), np.nan)
    for e, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
        si, sj = s[:, i], s[:, j]
        cross = (si * sj < 0) | (si == 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(si == 0, 0.0, si / (si - sj))
            pe = loc[:, i] + w[:, None] * (loc[:, j] - loc[:, i])  # used only where the edge crosses
        pts[cross, e] = pe[cross]
    # the cut is the segment spanned by these (collinear) points: its extremes along the line
    line = np.cross(nrm, np.nan_to_num(np.cross(loc[:, 1] - loc[:, 0], loc[:, 2] - loc[:, 0])))
    proj = np.einsum("kei,ki->ke", pts, line)
    ok = np.isfinite(proj)
    has = ok.any(axis=1)
    lo_i = np.argmin(np.where(ok, proj, np.inf), axis=1)
    hi_i = np.argmax(np.where(ok, proj, -np.inf), axis=1)
    rows = np.arange(len(loc))
    a, b = np.nan_to_num(pts[rows, lo_i]), np.nan_to_num(pts[rows, hi_i])
    # keep the part on the half-plane's side of the z-axis: dirn . x >= 0
    ua, ub = np.einsum("ki,ki->k", a, dirn), np.einsum("ki,ki->k", b, dirn)
    with np.errstate(divide="ignore", invalid="ignore"):
        tz = np.where(ua != ub, ua / (ua - ub), 0.0)
    z = a + tz[:, None] * (b - a)
    a2 = np.where(((ua < 0) & (ub >= 0))[:, None], z, a)
    b2 = np.where(((ub < 0) & (ua >= 0))[:, None], z, b)
    d = _segment_origin_distance(a2, b2)
    return np.where(has & ((ua >= 0) | (ub >= 0)), d, np.inf)


def sector_readings(loc, band, psi, half, max_distance, out) -> None:
    """Fold the exact wedge readings of triangles ``loc (k, 3, 3)`` (vertices relative to band
    ``band[i]``'s centre, in its frame) into ``out (nb, S)`` (see :meth:`Mesh.sector_distances`)."""
    psi = np.asarray(psi, dtype=float)
    S = len(psi)
    n_sub = max(1, math.ceil(2 * half / np.pi - 1e-12))
    sub = 2 * half / n_sub
    zero = np.zeros_like(loc[:, 0])
    q, _ = closest_on_triangles(zero, loc[:, 0], loc[:, 1], loc[:, 2])
    dq = np.linalg.norm(q, axis=1)
    near = dq <= max_distance
    loc, band, q, dq = loc[near], band[near], q[near], dq[near]
    if len(loc) == 0:
        return
    # azimuth span of each triangle about the z-axis (all azimuths when its projection holds the axis)
    az = np.arctan2(loc[:, :, 1], loc[:, :, 0])
    rel = _wrap(az - az[:, :1])
    lo_a, hi_a = rel.min(axis=1), rel.max(axis=1)
    x, y = loc[:, :, 0], loc[:, :, 1]
    c0 = x[:, 0] * y[:, 1] - y[:, 0] * x[:, 1]
    c1 = x[:, 1] * y[:, 2] - y[:, 1] * x[:, 2]
    c2 = x[:, 2] * y[:, 0] - y[:, 2] * x[:, 0]
    axis_in = ((c0 >= 0) & (c1 >= 0) & (c2 >= 0)) | ((c0 <= 0) & (c1 <= 0) & (c2 <= 0)) | (hi_a - lo_a >= np.pi)
    mid = az[:, 0] + 0.5 * (lo_a + hi_a)
    hw = np.where(axis_in, np.pi, 0.5 * (hi_a - lo_a))
    qaz = np.arctan2(q[:, 1], q[:, 0])
    q_on_axis = np.hypot(q[:, 0], q[:, 1]) <= 1e-15
    for j in range(S):
        for w in range(n_sub):
            cen = psi[j] - half + (w + 0.5) * sub
            h = 0.5 * sub
            off = np.abs(_wrap(mid - cen))
            meets = off <= h + hw + 1e-12
            if not meets.any():
                continue
            idx = np.flatnonzero(meets)
            inside = q_on_axis[idx] | (np.abs(_wrap(qaz[idx] - cen)) <= h + 1e-12)
            r = np.where(inside, dq[idx], np.inf)
            rest = idx[~inside]
            if len(rest):
                r1 = _half_plane_cut(loc[rest], np.full(len(rest), cen - h))
                r2 = _half_plane_cut(loc[rest], np.full(len(rest), cen + h))
                r[~inside] = np.minimum(r1, r2)
            r = np.where(r <= max_distance, r, np.inf)
            np.minimum.at(out[:, j], band[idx], r)
