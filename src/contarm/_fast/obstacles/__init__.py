"""Compiled obstacle geometry (numba), one module per obstacle kind: the twin of
:mod:`contarm.world`.

The packed world is a :class:`World` record (a namedtuple, which numba compiles as a tuple read
by field name: no index arithmetic, one type for every scenario): ``kind (nob,)`` the kind code of
each obstacle in scenario order, ``index (nob,)`` its position among the obstacles of its kind,
and one field per kind holding that kind's record (``points``, ``sphere``, ``tube``, ``mesh``).

Every kind module (:mod:`.points`, :mod:`.sphere`, :mod:`.tube`, :mod:`.mesh`) defines

* ``KIND`` (its code), ``NAME`` (its field in :class:`World`), its record (a namedtuple of arrays,
  the layout written down in the module docstring) and ``pack(obstacles, sensing_range)``, which
  packs the world's obstacles of that kind, in order, into the record;
* the kernels below, each taking the world ``W`` and ``i``, the obstacle's position among those
  of its kind, and reading its own record as ``W.<NAME>`` inside (``U = W.tube``);
* ``distance(rec, i, x, t, d_out, n_out)``: distances ``(m,)`` and away-directions ``(m, 3)`` of
  points ``x (m, 3)`` to obstacle ``i`` of the kind, 1-Lipschitz in space (the clearance's
  guarantee rests on it);
* ``read_bands(rec, T, t, rng, psi, half, out)``: lowers the band readings ``out (nb, nsens)``
  by what the sensors of the bands with frames ``T (nb, 4, 4)`` see of every obstacle of the kind;
* ``velocity(rec, i, t, out)``: the obstacle's velocity ``(3,)``;
* (point sets only, :func:`distance_within`) ``distance_within(rec, i, x, t, cap, d_out, n_out)``:
  :func:`distance` where a point farther than ``cap`` may get any distance above it;
* ``chord_bounds(rec, i, XA, XB, t, out)``: ``out[j]`` a lower bound of the distance over the
  straight segment from ``XA[j]`` to ``XB[j]`` (``(k, 3)`` each), or ``-inf`` when the kind has
  none (always a safe answer): the clearance prunes with it (a short arc of the arm lies within
  its sagitta of its chord).

The kernels take the whole world and work on batches of points (one call per batch). They are
compiled without reference counting (``nrt_free``, :mod:`.._jit`): a function that takes a record
of arrays counts a reference to each of its arrays on the way in and out (~2 µs a call for the
world's 80-odd).  A kind kernel may therefore not allocate: scratch space lives in its record (the
KD-tree's and the BVH's search stacks), and one that must allocate is ``nrt_kept`` (a mesh's band
readings).  (The world stays a namedtuple: a structref would be one reference to count, but
reading its fields needs reference counting.)

Adding a kind (as :mod:`.mesh` was added), with no index shifts anywhere:

1. write ``_fast/obstacles/<kind>.py`` with the names above (the next ``KIND``, its ``NAME``),
   its kernels taking the record (or the plain arrays it holds);
2. register it here: import it, add it to ``KINDS`` with the Python obstacle class it packs, and
   add one ``elif`` for it in :func:`distance`, :func:`velocity` and :func:`chord_bounds`, and one
   call in :func:`read_bands`.

Nothing else changes: the sensing, clearance and control kernels only call the three dispatchers.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .._jit import nrt_free
from . import mesh, points, sphere, tube

#: (module, the contarm.world class it packs), in the order of the :class:`World` fields
KINDS = ((points, "Points"), (sphere, "Sphere"), (tube, "Tube"), (mesh, "Mesh"))

World = namedtuple("World", ["kind", "index"] + [m.NAME for m, _ in KINDS])


def pack_world(obstacles, sensing_range: float) -> World:
    """Pack a scenario's obstacles into a :class:`World` record."""
    from ... import world as W

    classes = [getattr(W, cls) for _, cls in KINDS]
    kind, index = [], []
    groups = [[] for _ in KINDS]
    for ob in obstacles:
        for k, cls in enumerate(classes):
            if isinstance(ob, cls):
                kind.append(KINDS[k][0].KIND)
                index.append(len(groups[k]))
                groups[k].append(ob)
                break
        else:
            raise TypeError(f"no compiled geometry for obstacle {type(ob).__name__}")
    recs = {m.NAME: m.pack(g, sensing_range) for (m, _), g in zip(KINDS, groups, strict=True)}
    return World(kind=np.array(kind, dtype=np.int64), index=np.array(index, dtype=np.int64), **recs)


@nrt_free
def distance(W, ob, x, t, d_out, n_out):
    """Distance ``d_out (m,)`` and away-direction ``n_out (m, 3)`` of points ``x (m, 3)`` to
    obstacle ``ob`` (scenario order)."""
    k, i = W.kind[ob], W.index[ob]
    if k == points.KIND:
        points.distance(W, i, x, t, d_out, n_out)
    elif k == sphere.KIND:
        sphere.distance(W, i, x, t, d_out, n_out)
    elif k == tube.KIND:
        tube.distance(W, i, x, t, d_out, n_out)
    elif k == mesh.KIND:
        mesh.distance(W, i, x, t, d_out, n_out)


@nrt_free
def distance_within(W, ob, x, t, cap, d_out, n_out):
    """:func:`distance` where only the distances up to ``cap`` matter: a point farther than ``cap``
    may get any distance above it (``inf`` from a point set, whose search then stops at the cap;
    the other kinds answer exactly) and any direction."""
    k, i = W.kind[ob], W.index[ob]
    if k == points.KIND:
        points.distance_within(W, i, x, t, cap, d_out, n_out)
    else:
        distance(W, ob, x, t, d_out, n_out)


@nrt_free
def velocity(W, ob, t, out):
    """Velocity ``(3,)`` of obstacle ``ob`` at time ``t``."""
    k, i = W.kind[ob], W.index[ob]
    if k == sphere.KIND:
        sphere.velocity(W, i, t, out)
    elif k == points.KIND:
        points.velocity(W, i, t, out)
    elif k == mesh.KIND:
        mesh.velocity(W, i, t, out)
    else:
        tube.velocity(W, i, t, out)


@nrt_free
def read_bands(W, T, t, rng, psi, half, out):
    """Band readings of every obstacle: lowers ``out (nb, nsens)`` (start it at ``inf``)."""
    points.read_bands(W, T, t, rng, psi, half, out)
    sphere.read_bands(W, T, t, rng, psi, half, out)
    tube.read_bands(W, T, t, rng, psi, half, out)
    mesh.read_bands(W, T, t, rng, psi, half, out)


@nrt_free
def chord_bounds(W, ob, XA, XB, t, out):
    """``out[j]``: a lower bound of obstacle ``ob``'s distance over the straight segment from
    ``XA[j]`` to ``XB[j]`` (-inf: none)."""
    k, i = W.kind[ob], W.index[ob]
    if k == tube.KIND:
        tube.chord_bounds(W, i, XA, XB, t, out)
    elif k == sphere.KIND:
        sphere.chord_bounds(W, i, XA, XB, t, out)
    elif k == points.KIND:
        points.chord_bounds(W, i, XA, XB, t, out)
    elif k == mesh.KIND:
        mesh.chord_bounds(W, i, XA, XB, t, out)
    else:
        out[:] = -np.inf
