"""Triangle meshes (static): packer, exact signed/unsigned distance, exact band readings and an
exact bound over a segment, through the kernels of :mod:`contarm._fast.mesh`.

Record :class:`Meshes`: every mesh of the world concatenated, each array in the layout of
:mod:`contarm.world._mesh` (triangles and pseudo-normals in BVH order, the BVH in heap order);
mesh ``i`` owns triangles ``t_off[i]:t_off[i+1]`` of ``tri (nt, 3, 3), fn (nt, 3), en, vn
(nt, 3, 3)``, nodes ``n_off[i]:n_off[i+1]`` of ``lo, hi (nn, 3)`` and leaves
``l_off[i]:l_off[i+1]`` of ``obb_c (nl, 3), obb_ax (nl, 3, 3), obb_ext (nl, 3)``; ``nleaf (n,)``,
``signed (n,)`` (watertight: negative inside); ``stack`` the BVH searches' scratch.  :func:`view` gives mesh ``i`` as the
:class:`~contarm._fast.mesh.PackedMesh` the kernels take (views, no copies).  Groups of
``gsize[i]`` (:data:`GROUP`, fewer for a tree of fewer leaves) consecutive leaves, the leaves under
one node: mesh ``i`` owns groups ``g_off[i]:g_off[i+1]`` of ``grp_c, grp_ax, grp_ext`` (their
oriented boxes, as the leaves').  The band readings' state (:func:`new_lists`): per band
(``LIST_BANDS`` rows) the candidate list ``cand_mesh, cand_leaf (group), cand_d (its squared box
distance when made) (LIST_BANDS, LIST_CAP)``, ``cand_n`` (count; -1 walked, -2 overflowed),
``cand_ref (3,)`` where it was made, ``cand_reach`` how far it covers; ``cand_win, cand_winm
(LIST_BANDS, WIN)`` the leaf (and its mesh) that gave each sensor's last reading; scratch
``cand_prev (WIN,)``, ``cand_seen (total leaves,)`` with its counter ``cand_gen (1,)``; per mesh
and band the last inside test ``side_ref, side_d``; ``cand_skin (1,)`` the skin.

A mesh does not move (a scenario's ``transform`` is applied when it is loaded): its velocity is 0.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ...world._mesh import leaf_obbs
from .._jit import nrt_free, nrt_kept
from ..mesh import (
    LEAF,
    STACK,
    PackedMesh,
    _box_d2,
    _leaf_fold,
    _leaf_may_improve,
    _obb_d2,
    _push_children,
    _walk_band,
    _wedge_table,
    mesh_distance,
    mesh_distances,
    mesh_segment_bound,
)  # fmt: skip
from ..wedges import sector_rays as _sector_rays

KIND = 3
NAME = "mesh"

Meshes = namedtuple(
    "Meshes",
    "tri fn en vn lo hi obb_c obb_ax obb_ext t_off n_off l_off nleaf signed stack "
    "grp_c grp_ax grp_ext g_off gsize "
    "cand_skin cand_ref cand_reach cand_n cand_mesh cand_leaf cand_d cand_win cand_winm cand_prev cand_seen cand_gen "
    "side_ref side_d",
)

#: Band readings keep, per band, the leaf groups of every mesh near its centre (a Verlet list):
#: the groups whose oriented box is within ``range + SKIN`` of the centre when the list was made,
#: and ``reach``, the smallest distance of every box the list left out.  While the band's centre
#: stays within ``reach - range`` of where the list was made, no triangle outside it can be within
#: range (distances are 1-Lipschitz), so the readings need only the list: exact, the same
#: readings as the walk of the whole tree.  (m)
SKIN = 0.005

#: leaves a list entry stands for (a group of the tree's leaves under one node, with its own
#: oriented box): fewer entries to test, each group's leaves tested only when it passes
GROUP = 4
Boxes = namedtuple("Boxes", "obb_c obb_ax obb_ext")

#: bands that keep a list (the schema allows 64 and the tip); later bands walk the trees
LIST_BANDS = 65
#: the groups a list holds; a band with more walks the trees
LIST_CAP = 2048
#: sensors per band whose last reading's leaf is remembered (the schema allows 64)
WIN = 64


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

    gs = [min(GROUP, m.nleaf) for m in obstacles]
    boxes = [leaf_obbs(m.tri, m.nleaf // g, per=LEAF * g) for m, g in zip(obstacles, gs, strict=True)]
    grp = [np.ascontiguousarray(np.concatenate([b[k] for b in boxes]) if boxes else np.zeros((0, *sh)))
           for k, sh in enumerate(((3,), (3, 3), (3,)))]  # fmt: skip
    return Meshes(
        **arrays, t_off=offsets("tri"), n_off=offsets("lo"), l_off=offsets("obb_c"),
        grp_c=grp[0], grp_ax=grp[1], grp_ext=grp[2],
        g_off=np.concatenate([[0], np.cumsum([m.nleaf // g for m, g in zip(obstacles, gs, strict=True)])]).astype(i64),
        gsize=np.array(gs, dtype=i64),
        nleaf=np.array([m.nleaf for m in obstacles], dtype=i64),
        signed=np.array([m.signed for m in obstacles], dtype=np.bool_), stack=np.zeros(STACK, dtype=i64),
        **new_lists(len(obstacles), sum(m.nleaf for m in obstacles)),
    )  # fmt: skip


def new_lists(n_meshes: int, n_leaves: int = 0) -> dict:
    """The band readings' candidate lists (:data:`SKIN`), all stale; and, per mesh and band, the
    last inside/outside test of a watertight mesh (``side_ref``, ``side_d``: the centre and its
    signed distance; 0, stale).  Empty when the world has no mesh."""
    nb, cap = (LIST_BANDS, LIST_CAP) if n_meshes else (0, 0)
    return dict(
        cand_skin=np.full(1, SKIN), cand_ref=np.zeros((nb, 3)), cand_reach=np.full(nb, -np.inf),
        cand_n=np.zeros(nb, dtype=np.int64), cand_mesh=np.zeros((nb, cap), dtype=np.int64),
        cand_leaf=np.zeros((nb, cap), dtype=np.int64), cand_d=np.zeros((nb, cap)), cand_win=np.full((nb, WIN), -1, dtype=np.int64),
        cand_prev=np.zeros(WIN), cand_seen=np.zeros(n_leaves, dtype=np.int64), cand_winm=np.zeros((nb, WIN), dtype=np.int64), cand_gen=np.zeros(1, dtype=np.int64),
        side_ref=np.zeros((n_meshes, nb, 3)), side_d=np.zeros((n_meshes, nb)),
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


@nrt_free
def _collect(W, i, x0, x1, x2, reach_max, b, n):
    """Append to band ``b``'s list the leaf groups of mesh ``i`` whose oriented box is within
    ``reach_max`` of ``x``; return the new count (-1 when the list is full: ``cand_mesh``,
    ``cand_leaf`` and ``cand_d`` have the same capacity, :func:`new_lists`) and the smallest
    squared distance of the boxes left out."""
    M = W.mesh
    Mi = view(W, i)
    G = Boxes(M.grp_c, M.grp_ax, M.grp_ext)
    lo, hi, g0 = Mi.lo, Mi.hi, M.g_off[i]
    first_group = Mi.nleaf // M.gsize[i] - 1
    stack = M.stack
    rm2 = reach_max * reach_max
    out2 = np.inf
    sp = 1
    stack[0] = 0
    while sp > 0:
        sp -= 1
        nd = stack[sp]
        dbox = _box_d2(lo, hi, nd, x0, x1, x2)
        if dbox > rm2:
            out2 = min(out2, dbox)
            continue
        if nd >= first_group:
            ob = _obb_d2(G, g0 + nd - first_group, x0, x1, x2)
            if ob > rm2:
                out2 = min(out2, ob)
                continue
            if n >= M.cand_leaf.shape[1]:
                return -1, out2
            M.cand_mesh[b, n], M.cand_leaf[b, n], M.cand_d[b, n] = i, g0 + nd - first_group, ob
            n += 1
            continue
        sp = _push_children(lo, hi, nd, x0, x1, x2, stack, sp)
    return n, out2


@nrt_free
def _refresh_list(W, b, x0, x1, x2, rng):
    """Whether band ``b`` reads from its list now: 1 when the list it has still covers the range
    at ``x``, 2 when one was made now, 0 when the band walks the trees instead.

    A list pays when the band moves little between calls.  So one is made only when the band is
    within the skin of where it was last seen without a usable list (``cand_n``: -1): after a
    jump (a pose far from the last, calls at scattered poses) the band walks the trees once and
    remembers where.  A list that would hold more than the capacity is not kept (``cand_n`` -2:
    the band walks until it has moved four skins away, then tries again)."""
    M = W.mesh
    if not rng < np.inf:
        return 0  # an unbounded range: every leaf is a candidate
    e0, e1, e2 = x0 - M.cand_ref[b, 0], x1 - M.cand_ref[b, 1], x2 - M.cand_ref[b, 2]
    d = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if d + rng + 1e-9 < M.cand_reach[b]:
        return 1
    skin = M.cand_skin[0]
    state = M.cand_n[b]
    if (state == -2 and d <= 4 * skin) or (
        state != -2 and not (state == -1 and d <= skin) and d > M.cand_reach[b] - rng + skin
    ):
        if state != -2:
            M.cand_ref[b, 0], M.cand_ref[b, 1], M.cand_ref[b, 2] = x0, x1, x2
            M.cand_n[b] = -1
        M.cand_reach[b] = -np.inf
        return 0
    n, out2 = 0, np.inf
    for i in range(M.nleaf.shape[0]):
        n, o2 = _collect(W, i, x0, x1, x2, rng + skin, b, n)
        out2 = min(out2, o2)
        if n < 0:
            break
    M.cand_ref[b, 0], M.cand_ref[b, 1], M.cand_ref[b, 2] = x0, x1, x2
    if n < 0:
        M.cand_n[b] = -2
        M.cand_reach[b] = -np.inf
        return 0
    M.cand_n[b] = n
    M.cand_reach[b] = math.sqrt(out2)
    return 2


@nrt_free
def _fold_tracked(W, b, i, gl, x0, x1, x2, T, psi, half, n_sub, rng, row, L, cut):
    """Fold the triangles of leaf ``gl`` (global index; mesh ``i``) into band ``b``'s ``row``;
    remember it as the source of every reading it lowered (the next step folds those first)."""
    M = W.mesh
    S = row.shape[0]
    track = S <= M.cand_win.shape[1]
    if track:
        for j in range(S):
            M.cand_prev[j] = row[j]
    t0, jl = M.t_off[i], gl - M.l_off[i]
    k1 = min(t0 + (jl + 1) * LEAF, M.t_off[i + 1])
    _leaf_fold(M.tri, t0 + jl * LEAF, k1, x0, x1, x2, T, b, psi, half, n_sub, rng, row, L, cut)
    if track:
        for j in range(S):
            if row[j] < M.cand_prev[j]:
                M.cand_win[b, j], M.cand_winm[b, j] = gl, i


@nrt_free
def _read_list(W, b, fresh, x0, x1, x2, T, psi, half, n_sub, rng, row, rays, ch, L, cut):
    """Band ``b``'s readings from its list.  First the leaves that gave the last readings
    (``cand_win``; none for a ``fresh`` list): the readings start near their final values, so the
    box tests prune most of the rest; then every group within range whose box can still lower a
    reading, and in it every such leaf not folded yet, in the list's order (the tree's, nearer
    child first).  A group farther from where the list was made than the range plus how far the
    band has moved since is skipped without a box test."""
    M = W.mesh
    G = Boxes(M.grp_c, M.grp_ax, M.grp_ext)
    n = M.cand_n[b]
    md2 = rng * rng
    M.cand_gen[0] += 1
    gen = M.cand_gen[0]
    seen = M.cand_seen
    nw = min(row.shape[0], M.cand_win.shape[1])
    if fresh:
        M.cand_win[b, :] = -1
    for j in range(nw):
        gl = M.cand_win[b, j]
        if gl < 0 or seen[gl] == gen:
            continue
        seen[gl] = gen
        ob = _obb_d2(M, gl, x0, x1, x2)
        if ob <= md2 and _leaf_may_improve(M, gl, x0, x1, x2, T, b, ob, row, rays, ch, cut, n_sub):
            _fold_tracked(W, b, M.cand_winm[b, j], gl, x0, x1, x2, T, psi, half, n_sub, rng, row, L, cut)
    e0, e1, e2 = x0 - M.cand_ref[b, 0], x1 - M.cand_ref[b, 1], x2 - M.cand_ref[b, 2]
    lim = rng + math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + 1e-9
    lim *= lim
    for e in range(n):
        if M.cand_d[b, e] > lim:
            continue  # beyond range from here, by its distance from where the list was made
        gg = M.cand_leaf[b, e]
        ob = _obb_d2(G, gg, x0, x1, x2)
        if ob > md2 or not _leaf_may_improve(G, gg, x0, x1, x2, T, b, ob, row, rays, ch, cut, n_sub):
            continue
        i = M.cand_mesh[b, e]
        gs = M.gsize[i]
        first = M.l_off[i] + (gg - M.g_off[i]) * gs
        for gl in range(first, first + gs):
            if seen[gl] == gen:
                continue
            ob = _obb_d2(M, gl, x0, x1, x2)
            if ob > md2 or not _leaf_may_improve(M, gl, x0, x1, x2, T, b, ob, row, rays, ch, cut, n_sub):
                continue
            _fold_tracked(W, b, i, gl, x0, x1, x2, T, psi, half, n_sub, rng, row, L, cut)


@nrt_free
def _inside(W, i, b, x0, x1, x2):
    """Whether ``x`` (band ``b``'s centre) is inside watertight mesh ``i``: the last test's
    answer while ``x`` stays nearer to where it was made than that point's distance to the
    surface, a new query otherwise."""
    M = W.mesh
    if b < M.side_d.shape[1]:
        e0, e1, e2 = x0 - M.side_ref[i, b, 0], x1 - M.side_ref[i, b, 1], x2 - M.side_ref[i, b, 2]
        if math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + 1e-9 < abs(M.side_d[i, b]):
            return M.side_d[i, b] < 0.0
    d = mesh_distance(view(W, i), x0, x1, x2)[0]
    if b < M.side_d.shape[1]:
        M.side_ref[i, b, 0], M.side_ref[i, b, 1], M.side_ref[i, b, 2] = x0, x1, x2
        M.side_d[i, b] = d
    return d < 0.0


@nrt_kept
def read_bands(W, T, t, rng, psi, half, out):
    """Lower the band readings ``out (nb, nsens)`` by the exact readings of every mesh
    (:meth:`contarm.world.Mesh.sector_distances` with ``max_distance = rng``): the nearest point of
    the surface in each sensor's wedge; a whole band reads 0 when its centre is inside a watertight
    mesh.  Each band reads from its candidate list (:data:`SKIN`), or walks every mesh's tree
    when it has none; both fold into ``out`` with ``min`` and prune against it, which leaves the
    minimum unchanged.  The lists live in the world record: one record is not for two threads."""
    M = W.mesh
    nm = M.nleaf.shape[0]
    if nm == 0:
        return
    n_sub = max(1, int(math.ceil(2 * half / math.pi - 1e-12)))
    rays = np.empty((6, psi.shape[0]))
    _sector_rays(psi, half, rays)
    ch = math.cos(min(half, math.pi))
    L = np.empty((1, 3, 3))
    cut = np.empty((psi.shape[0] * n_sub, 4))
    _wedge_table(psi, half, n_sub, cut)
    for b in range(T.shape[0]):
        x0, x1, x2 = T[b, 0, 3], T[b, 1, 3], T[b, 2, 3]
        row = out[b]
        usable = _refresh_list(W, b, x0, x1, x2, rng) if b < M.cand_reach.shape[0] else 0
        if usable:
            _read_list(W, b, usable == 2, x0, x1, x2, T, psi, half, n_sub, rng, row, rays, ch, L, cut)
        else:
            for i in range(nm):
                _walk_band(view(W, i), x0, x1, x2, T, b, psi, half, n_sub, rng, row, rays, ch, M.stack, L, cut)
        for i in range(nm):
            if M.signed[i] and _inside(W, i, b, x0, x1, x2):
                row[:] = 0.0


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
