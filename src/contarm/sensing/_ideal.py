"""Ideal sensing (paper eq. 6): the continuous closest points of the arm to each obstacle.

For each obstacle, the signed distance ``f(s)`` from the neutral axis to its
surface is sampled at ``samples_per_section`` points per section; every local
minimum of the samples below the range ``r_0`` is refined over its two
neighbouring intervals (:func:`contarm.world.grid_refine`, to 1/256 of an
interval).
Local minima closer than ``merge`` (0.02 m of arc, by default) to a smaller
sample are dropped: a point cloud's distance is bumpy at the scale of its point
spacing, and one detection per bump would only repeat the same obstacle.
Each refined minimum is one detection: its ``s_k``, ``d_k``, the unit direction
away from the obstacle at the closest point, and the obstacle's velocity.  An
obstacle touching the arm at several places (a tube's wall) thus gives several
closest points, one per local minimum.

Neighbours (point sets).  A point set's distance is that of its nearest point only.  Over a grid
or a scan the arm point that a velocity damper holds at a distance from its nearest point can
sink between the points around it: held off one, it moves toward the next, which becomes the
nearest one step later, nearer (a tip 7.6 mm from a 7 mm grid sank to 4.8 mm in 40 steps, the
nearest point changing nearly every step).  So every other point of the set within
``neighbour_margin`` of a detection's distance (2 mm, one step of the tip at its top speed;
chosen by measurement, docs/sensing.md) is a detection too, at the same ``s_k``, with its own
distance and direction: up to ``max_neighbours`` of them per detection, nearest first (equal
distances: lower point index first), none beyond the range, and of those only the ones whose
direction differs by more than 10 degrees (``NEIGHBOUR_ANGLE``) from the nearest point's and from
every neighbour kept before it.  Each then holds its own distance, as a band's sensors hold
theirs, one per sector.  (A pocket between points ``h`` apart, ``d`` away, is about ``h^2 / 4d``
deep and its points are about ``h / d`` apart in direction: the points of a dense scan, a few
degrees apart, leave no pocket to sink into, and as rows they would only repeat one another.)

:attr:`IdealSensing.last_source` holds the obstacle index of each detection of the last call, and
:meth:`IdealSensing.predicted_distance` evaluates those obstacles at other points: the planner uses
them for the secant rows (docs/sensing.md), the away-direction at the middle of each detection
point's predicted chord over the step.  :attr:`IdealSensing.last_neighbour` says which detections
are neighbours: a neighbour is one point's distance, which a chord never makes more pessimistic
than its own direction does (a point is convex), so it gets no secant row.
"""

from __future__ import annotations

import numpy as np

from ..world._clearance import grid_refine
from ..world._obstacles import Points
from ._base import Detections

#: a neighbour whose direction is within this angle of the nearest point's, or of a neighbour kept
#: before it, is left out (module docstring); ``contarm._fast.control.NEIGHBOUR_COS`` is its twin
NEIGHBOUR_ANGLE = np.radians(10.0)
NEIGHBOUR_COS = float(np.cos(NEIGHBOUR_ANGLE))


def local_minima(f: np.ndarray, window: int = 1) -> np.ndarray:
    """Indices of the local minima of samples ``f`` (end points included; plateaus
    reported once, at their first sample) that are also the smallest sample within
    ``window`` samples on either side (the first of equal ones)."""
    n = len(f)
    if n == 1:
        return np.array([0])
    left = np.concatenate([[np.inf], f[:-1]])
    right = np.concatenate([f[1:], [np.inf]])
    idx = np.flatnonzero((f < left) & (f <= right))
    if window <= 1 or len(idx) == 0:
        return idx
    keep = [i for i in idx if int(np.argmin(f[max(0, i - window) : i + window + 1])) + max(0, i - window) == i]
    return np.array(keep, dtype=np.int64)


class IdealSensing:
    """Closest points of the continuous arm to every obstacle within ``range``."""

    def __init__(
        self,
        range: float = 0.05,
        samples_per_section: int = 32,
        merge: float = 0.02,
        neighbour_margin: float = 0.002,
        max_neighbours: int = 8,
    ):
        if not range > 0:
            raise ValueError(f"Expected range > 0, got {range}")
        if not neighbour_margin >= 0:
            raise ValueError(f"Expected neighbour_margin >= 0, got {neighbour_margin}")
        if not max_neighbours >= 0:
            raise ValueError(f"Expected max_neighbours >= 0, got {max_neighbours}")
        self.range = float(range)
        self.samples_per_section = int(samples_per_section)
        self.merge = float(merge)
        self.neighbour_margin = float(neighbour_margin)
        self.max_neighbours = int(max_neighbours)
        self.last_source = np.zeros(0, dtype=np.int64)
        self.last_neighbour = np.zeros(0, dtype=bool)

    def predicted_distance(self, arm, q, t: float, obstacles, s, source, points=None):
        """``(d (k,), n (k, 3))``: distances and away-directions of the arm points ``s`` in pose
        ``q`` (or of ``points (k, 3)`` when given) at time ``t`` to the obstacles ``source``
        (indices into ``obstacles``, as :attr:`last_source` gives them)."""
        p = arm.positions_unchecked(q, np.asarray(s, dtype=float)) if points is None else np.asarray(points)
        d, n = np.empty(len(p)), np.empty((len(p), 3))
        for io in np.unique(source):
            m = source == io
            d[m], n[m] = obstacles[int(io)].distance(p[m], t)
        return d, n

    def _with_neighbours(self, ob, x, px, d, u):
        """The detections ``(x, d, u)`` of point set ``ob`` (arm points ``px``), each followed by
        its neighbours (see the module docstring); and which rows are neighbours."""
        xs, ds, us, nb = [], [], [], []
        pts = ob.points
        for k in range(len(x)):
            xs.append(x[k : k + 1])
            ds.append(d[k : k + 1])
            us.append(u[k : k + 1])
            nb.append(np.zeros(1, dtype=bool))
            reach = min(d[k] + self.neighbour_margin, self.range)
            idx = np.asarray(ob.sensed_tree().query_ball_point(px[k], reach * (1.0 + 1e-9)), dtype=np.int64)
            if len(idx) < 2:
                continue
            e = px[k] - pts[idx]
            d2 = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2]
            order = np.lexsort((idx, d2))  # nearest first; equal distances: the lower index first
            i0 = order[0]
            if d2[i0] > 0.0:  # the nearest row's direction is that of the lowest-index nearest point
                us[-1] = e[i0 : i0 + 1] / np.sqrt(d2[i0])  # (the tree may return any of equals)
            order = order[1:]
            order = order[(d2[order] <= reach * reach) & (d2[order] > 0.0)][: self.max_neighbours]
            if len(order) == 0:
                continue
            dn = np.sqrt(d2[order])
            un = e[order] / dn[:, None]
            kept = [us[-1][0]]
            take = np.zeros(len(order), dtype=bool)
            for j in range(len(order)):  # not within NEIGHBOUR_ANGLE of the nearest or a kept one
                if all(un[j, 0] * w[0] + un[j, 1] * w[1] + un[j, 2] * w[2] <= NEIGHBOUR_COS for w in kept):
                    take[j] = True
                    kept.append(un[j])
            if not take.any():
                continue
            xs.append(np.full(int(take.sum()), x[k]))
            ds.append(dn[take])
            us.append(un[take])
            nb.append(np.ones(int(take.sum()), dtype=bool))
        return np.concatenate(xs), np.concatenate(ds), np.concatenate(us), np.concatenate(nb)

    def sense(self, arm, q, t: float, obstacles, frames=None) -> Detections:
        n = arm.n_sections
        s = np.linspace(0.0, n, n * self.samples_per_section + 1)
        ds = s[1] - s[0]
        # a local minimum between samples lies at most half a sample spacing below them
        seg = float(np.max(arm.rest_length + arm.extension[:, 1])) / self.samples_per_section
        ds_len = 0.5 * seg
        window = max(1, int(round(self.merge / seg)))
        p = arm.positions_unchecked(q, s)
        out_s, out_d, out_u, out_v, out_o, out_n = [], [], [], [], [], []
        for io, ob in enumerate(obstacles):
            f = ob.distance(p, t)[0]
            idx = local_minima(f, window)
            idx = idx[f[idx] <= self.range + ds_len]
            if len(idx) == 0:
                continue
            lo, hi = np.maximum(0.0, s[idx] - ds), np.minimum(float(n), s[idx] + ds)
            x, v = grid_refine(lambda x, ob=ob: ob.distance(arm.positions_unchecked(q, x), t)[0], lo, hi)
            keep = v <= self.range
            if not keep.any():
                continue
            x = x[keep]
            px = arm.positions_unchecked(q, x)
            d, u = ob.distance(px, t)
            nb = np.zeros(len(x), dtype=bool)
            if isinstance(ob, Points) and self.max_neighbours > 0:
                x, d, u, nb = self._with_neighbours(ob, x, px, d, u)
            out_s.append(x)
            out_d.append(d)
            out_u.append(u)
            out_v.append(np.tile(ob.velocity(t), (len(x), 1)))
            out_o.append(np.full(len(x), io, dtype=np.int64))
            out_n.append(nb)
        if not out_s:
            self.last_source = np.zeros(0, dtype=np.int64)
            self.last_neighbour = np.zeros(0, dtype=bool)
            return Detections.empty()
        s_all = np.concatenate(out_s)
        self.last_source = np.concatenate(out_o)
        self.last_neighbour = np.concatenate(out_n)
        return Detections(
            s_all,
            np.concatenate(out_d),
            np.concatenate(out_u),
            np.concatenate(out_v),
            np.full(len(s_all), -1, dtype=np.int64),
        )
