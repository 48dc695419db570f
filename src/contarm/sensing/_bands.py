"""Discrete proximity-sensor bands (paper section III-B, Figs. 3-4, eq. 7).

Placement.  ``Q`` bands sit at the midpoints of ``Q`` equal pieces of the
*resting* arm's neutral axis: at rest arc length ``(k - 1/2) L_rest / Q``,
``k = 1..Q`` (for the paper's arm, 32 mm from the base, then every 64 mm, the
last 32 mm below the tip).  With ``tip=True`` (default) a further band sits at
the tip, ``s = N``.  The band positions are fixed in ``s``: they move with the
arm as it extends.

Sensors.  Each band carries ``S`` sensors at angles ``psi_j = 2 pi j / S``
(j = 0..S-1) from the local +X axis of the band's frame, in the plane normal to
the neutral axis.  A sensor sees the obstacle points whose azimuth about the
neutral axis (in the band frame) lies within ``fov / 2`` of its centre line
(default ``fov = 2 pi / S``: the sectors tile the circle), at any elevation,
within ``range`` (r_0) of the band's centre; it reports only the distance to
the nearest of them.  Spheres are read exactly (the nearest point of the ball
in the sensor's wedge, :meth:`contarm.world.Sphere.sector_distances`), and so
are meshes (the nearest point of the triangles in the wedge,
:meth:`contarm.world.Mesh.sector_distances`); point sets and tube wall rings
through their points.

Grouping into objects.  Sensors that detect something form runs of adjacent
sensors around the band (cyclically).  Each run is one object: its repelling
direction is opposite the (normalised) mean of the run's centre lines, so it is
normal to the neutral axis (object A: one sensor; object B: several), and its
distance is the smallest reading in the run.  When every sensor of a band
detects, the ring has no gap to split it by and each sensor is its own object.

Approach speed.  The sensors give no velocity, but successive readings do:
with ``estimate_velocity=True`` (default) an object is matched to the object of
the same band at the previous call whose direction is closest (within 60
degrees), and the obstacle's speed toward the arm along the repelling
direction ``u`` is estimated as ``u . (p_b - p_b_prev)/dt - (d - d_prev)/dt``
(the band's own motion taken off the change of the reading), smoothed over
calls (factor 0.5), clipped to ``[0, 1]`` m/s, and reported as the velocity
``speed * u``.  The model then holds state between calls: :meth:`reset` it
before a new run (the planner does).
"""

from __future__ import annotations

import numpy as np

from ._base import Detections

#: a reading counts as a detection up to ``range * (1 + RANGE_SLACK)``: simulated readings are the
#: square roots of squared distances tested against ``range**2``, and may pass ``range`` by rounding
RANGE_SLACK = 1e-9


def band_arc_parameters(arm, bands: int, tip: bool = True) -> np.ndarray:
    """Arc parameters ``s`` of the bands (see the module docstring), shape (Q [+1],)."""
    c = arm.rest_arc()
    a = (np.arange(bands) + 0.5) / bands * c[-1]
    i = np.clip(np.searchsorted(c, a, side="right") - 1, 0, arm.n_sections - 1)
    s = i + (a - c[i]) / arm.rest_length[i]
    if tip:
        s = np.append(s, float(arm.n_sections))
    return s


class BandSensing:
    """Sensor bands along the arm.

    Parameters
    ----------
    arm : Arm
    bands : int
        Number of bands ``Q`` (>= 1), not counting the tip band.
    sensors_per_band : int
        ``S`` (>= 1).
    range : float
        ``r_0`` (m).
    fov : float, optional
        Angular width of each sensor's field (rad); default ``2 pi / S``.
    tip : bool
        Add a band at the tip.
    """

    def __init__(
        self,
        arm,
        bands: int = 7,
        sensors_per_band: int = 8,
        range: float = 0.05,
        fov=None,
        tip=True,
        estimate_velocity: bool = True,
    ):
        if bands < 1 or sensors_per_band < 1:
            raise ValueError(f"Expected bands >= 1 and sensors_per_band >= 1, got {bands} and {sensors_per_band}")
        if not range > 0:
            raise ValueError(f"Expected range > 0, got {range}")
        self.range = float(range)
        self.bands = int(bands)
        self.sensors = int(sensors_per_band)
        self.fov = 2 * np.pi / self.sensors if fov is None else float(fov)
        if not 0 < self.fov <= 2 * np.pi:
            raise ValueError(f"Expected fov in (0, 2*pi], got {fov}")
        self.tip = bool(tip)
        self.s = band_arc_parameters(arm, self.bands, self.tip)
        self.psi = 2 * np.pi * np.arange(self.sensors) / self.sensors
        self._centre_lines = np.stack([np.cos(self.psi), np.sin(self.psi), np.zeros(self.sensors)], axis=1)
        self.estimate_velocity = bool(estimate_velocity)
        self.reset()

    def reset(self) -> None:
        """Forget the previous readings (the approach-speed estimate starts afresh)."""
        self._prev = None  # (t, band positions, {band: [(u, d, speed)]})

    def readings(self, arm, q, t: float, obstacles, frames=None) -> np.ndarray:
        """Sensor readings, shape (bands, S): distance to the nearest sensed point in
        each sensor's field within range, ``inf`` where nothing is seen."""
        T = arm.transform(q, self.s) if frames is None else frames
        p, R = T[:, :3, 3], T[:, :3, :3]
        nb = len(self.s)
        out = np.full((nb, self.sensors), np.inf)
        half = 0.5 * self.fov
        for ob in obstacles:
            if hasattr(ob, "sector_distances"):  # exact readings (spheres, meshes)
                r = ob.sector_distances(p, R, self.psi, half, t, max_distance=self.range)
                out = np.minimum(out, np.where(r <= self.range, r, np.inf))
                continue
            tree = ob.sensed_tree(t)
            pts = ob.sensed_points(t)
            if tree is not None:
                groups = tree.query_ball_point(p, self.range)
            else:
                d2 = ((p[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
                groups = [np.flatnonzero(row <= self.range**2) for row in d2]
            for b, idx in enumerate(groups):
                if len(idx) == 0:
                    continue
                v = pts[np.asarray(idx)] - p[b]
                dist = np.linalg.norm(v, axis=1)
                loc = v @ R[b]  # components in the band frame
                az = np.arctan2(loc[:, 1], loc[:, 0])
                delta = np.abs((az[:, None] - self.psi[None, :] + np.pi) % (2 * np.pi) - np.pi)
                seen = np.where(delta <= half + 1e-12, dist[:, None], np.inf).min(axis=0)
                out[b] = np.minimum(out[b], seen)
        return out

    def group(self, readings_row: np.ndarray) -> list[tuple[np.ndarray, float]]:
        """Objects seen by one band: a list of (sensor indices, distance).  A sensor detects when
        its reading is at most the range: ``inf``, NaN (a dropout) or a value beyond it is nothing."""
        with np.errstate(invalid="ignore"):
            det = readings_row <= self.range * (1.0 + RANGE_SLACK)
        S = self.sensors
        if not det.any():
            return []
        if det.all():
            return [(np.array([j]), float(readings_row[j])) for j in range(S)]
        start = int(np.flatnonzero(~det)[0])  # rotate so that a gap comes first
        objects, run = [], []
        for k in range(1, S + 1):
            j = (start + k) % S
            if det[j]:
                run.append(j)
            elif run:
                objects.append(run)
                run = []
        if run:
            objects.append(run)
        return [(np.array(r), float(readings_row[r].min())) for r in objects]

    def sense(self, arm, q, t: float, obstacles, frames=None) -> Detections:
        """Simulated readings (:meth:`readings`) turned into detections (:meth:`detect`)."""
        T = arm.transform(q, self.s) if frames is None else frames
        return self.detect(self.readings(arm, q, t, obstacles, frames=T), T, t)

    def detect(self, r: np.ndarray, T: np.ndarray, t: float) -> Detections:
        """Readings ``r (bands, S)`` (m) of the bands at frames ``T (bands, 4, 4)`` at time ``t``
        -> detections (grouped into objects, with approach speeds; updates the state kept for
        them).  Measured readings come in here too (:class:`contarm.Controller`)."""
        s_out, d_out, u_out, b_out = [], [], [], []
        for b in range(len(self.s)):
            for idx, dist in self.group(r[b]):
                mean = self._centre_lines[idx].mean(axis=0)
                nrm = np.linalg.norm(mean)
                if nrm < 1e-12:  # opposite sensors only: fall back to the nearest one
                    mean = self._centre_lines[idx[np.argmin(r[b, idx])]]
                    nrm = 1.0
                u = -(T[b, :3, :3] @ (mean / nrm))
                s_out.append(self.s[b])
                d_out.append(dist)
                u_out.append(u)
                b_out.append(b)
        vel = self._approach(t, T[:, :3, 3], b_out, u_out, d_out)
        if not s_out:
            return Detections.empty()
        return Detections(np.array(s_out), np.array(d_out), np.array(u_out), vel, np.array(b_out, dtype=np.int64))

    def _approach(self, t, p, bands, dirs, dists) -> np.ndarray:
        """Approach-speed estimates from successive readings (see the module docstring)."""
        k = len(bands)
        vel = np.zeros((k, 3))
        if not self.estimate_velocity:
            return vel
        prev = self._prev
        now: dict[int, list] = {}
        for i in range(k):
            b, u, d = bands[i], dirs[i], dists[i]
            speed = 0.0
            if prev is not None and t > prev[0]:
                dt = t - prev[0]
                cands = prev[2].get(b, [])
                if cands:
                    j = int(np.argmax([np.dot(u, c[0]) for c in cands]))
                    u0, d0, s0 = cands[j]
                    if np.dot(u, u0) > 0.5:
                        raw = float(np.dot(u, p[b] - prev[1][b]) / dt - (d - d0) / dt)
                        speed = float(np.clip(0.5 * s0 + 0.5 * raw, 0.0, 1.0))
            now.setdefault(b, []).append((u, d, speed))
            vel[i] = speed * u
        self._prev = (t, p.copy(), now)
        return vel
