"""Obstacles: point sets, (moving) spheres and tubes, behind one small protocol.

Array layout: query points ``x`` are ``(m, 3)``; every query returns

* ``d`` -- ``(m,)`` distance to the obstacle's surface (m), signed for solids:
  negative inside a sphere; a tube's wall is a surface, its distance unsigned
  (a backbone that crosses it touches it, so the whole-body clearance of such a
  pose is 0); every such distance is continuous and 1-Lipschitz in space;
* ``n`` -- ``(m, 3)`` unit direction in which ``d`` grows fastest, i.e. away
  from the obstacle; the closest surface point is ``x - d * n``.

Sensors do not see surfaces: they see :meth:`Obstacle.sensed_points`, the
obstacle as a point set (a tube's wall rings, the paper's model; a sphere's
sampled surface; a cloud itself).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .._checks import check_points, check_positive

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

FloatArray = NDArray[np.float64]


def kd_tree(points: FloatArray) -> cKDTree:
    """scipy's KD-tree of ``points``, imported when first needed: importing scipy.spatial takes
    0.4-0.5 s, and the compiled path builds its own trees (a run that never asks the numpy twin
    for a distance to a point set does not pay it)."""
    from scipy.spatial import cKDTree

    return cKDTree(points)


#: Most surface samples of a sphere (:meth:`Sphere.sensed_points`), whatever its radius.
MAX_SPHERE_SAMPLES = 8192
#: Most wall-ring points of a tube (its length / ring_spacing * ring_points).
MAX_RING_POINTS = 500_000  # (about 0.4 s to build)


def _unit(v: FloatArray, fallback: FloatArray | None = None) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    out = v / np.where(n > 0, n, 1.0)
    if fallback is not None:
        out = np.where(n > 0, out, fallback)
    return out


@runtime_checkable
class Obstacle(Protocol):
    """What the planner, the sensing and the clearance need of an obstacle."""

    kind: str
    moving: bool

    def distance(self, x: FloatArray, t: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """Signed distances ``(m,)`` and away-directions ``(m, 3)`` of query points ``(m, 3)``."""
        ...

    def velocity(self, t: float = 0.0) -> FloatArray:
        """Velocity ``(3,)`` of the obstacle (rigid translation), m/s."""
        ...

    def sensed_points(self, t: float = 0.0) -> FloatArray:
        """The obstacle as the sensors see it, ``(k, 3)``."""
        ...

    def sensed_tree(self, t: float = 0.0) -> cKDTree | None:
        """A spatial index of :meth:`sensed_points` when it does not change with time."""
        ...

    def to_dict(self) -> dict[str, Any]: ...


class Points:
    """A static set of obstacle points (a scan, a depth image, a segmented volume).

    Parameters
    ----------
    points : array-like, shape (k, 3)
    source : str, optional
        File the points came from (kept for :meth:`to_dict`).
    """

    kind = "points"
    moving = False

    def __init__(self, points, source: str | None = None) -> None:
        self.points = check_points(points, "points")
        if len(self.points) == 0:
            raise ValueError("Expected at least one point in points, got none")
        self.source = source
        self._kd = None

    @property
    def _tree(self) -> cKDTree:
        if self._kd is None:
            self._kd = kd_tree(self.points)
        return self._kd

    def distance(self, x, t: float = 0.0):
        x = np.asarray(x, dtype=float)
        d, i = self._tree.query(x)
        n = _unit(x - self.points[i], fallback=np.array([0.0, 0.0, 1.0]))
        return d, n

    def velocity(self, t: float = 0.0):
        return np.zeros(3)

    def sensed_points(self, t: float = 0.0):
        return self.points

    def sensed_tree(self, t: float = 0.0):
        return self._tree

    def to_dict(self) -> dict[str, Any]:
        if self.source is not None:
            return {"type": "points", "file": self.source}
        return {"type": "points", "points": self.points.tolist()}


def fibonacci_sphere(n: int) -> FloatArray:
    """``n`` nearly uniform unit vectors, shape (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    rho = np.sqrt(1.0 - z * z)
    ang = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.stack([rho * np.cos(ang), rho * np.sin(ang), z], axis=1)


class Sphere:
    """A solid sphere, static or moving along a timed piecewise-linear path.

    Parameters
    ----------
    radius : float
        Radius (m), > 0.
    center : array-like, shape (3,), optional
        Static centre.
    times, centers : array-like, shapes (k,), (k, 3), optional
        Timed path (s, m), piecewise linear, held at its ends; ``times``
        strictly increasing.  Give either ``center`` or ``times`` + ``centers``.
    sample_spacing : float
        Spacing (m) of the surface samples of :meth:`sensed_points` (a picture of the sphere: the
        sensors read it exactly), at most :data:`MAX_SPHERE_SAMPLES` of them.
    """

    kind = "sphere"

    def __init__(self, radius, center=None, times=None, centers=None, sample_spacing: float = 0.002) -> None:
        self.radius = check_positive(radius, "radius")
        if (center is None) == (times is None):
            raise ValueError("Expected either center or path (times and centers) for a sphere, got both or neither")
        if center is not None:
            self.times = np.array([0.0])
            self.centers = check_points(np.asarray(center, dtype=float).reshape(1, -1), "center")
        else:
            self.times = np.asarray(times, dtype=float).ravel()
            self.centers = check_points(centers, "path.centers")
            if len(self.times) != len(self.centers) or len(self.times) == 0:
                raise ValueError(
                    f"Expected path.times and path.centers of equal length, got {len(self.times)} and "
                    f"{len(self.centers)}"
                )
            if not np.all(np.isfinite(self.times)) or np.any(np.diff(self.times) <= 0):
                raise ValueError(f"Expected path.times finite and strictly increasing, got {self.times.tolist()}")
        self.moving = len(self.times) > 1
        # the sensors read spheres exactly (sector_distances); the samples only picture the sphere,
        # so their number is bounded whatever the radius (about sample_spacing apart up to a 5 cm radius)
        n = int(min(max(64.0, np.ceil(4 * np.pi * self.radius**2 / sample_spacing**2)), MAX_SPHERE_SAMPLES))
        self._surface = self.radius * fibonacci_sphere(n)
        self._static_tree = None  # built when first asked for

    def center(self, t: float = 0.0) -> FloatArray:
        if not self.moving:
            return self.centers[0]
        return np.array([np.interp(t, self.times, self.centers[:, k]) for k in range(3)])

    def velocity(self, t: float = 0.0) -> FloatArray:
        if not self.moving or t < self.times[0] or t >= self.times[-1]:
            return np.zeros(3)
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return (self.centers[i + 1] - self.centers[i]) / (self.times[i + 1] - self.times[i])

    def distance(self, x, t: float = 0.0):
        v = np.asarray(x, dtype=float) - self.center(t)
        r = np.linalg.norm(v, axis=-1)
        return r - self.radius, _unit(v, fallback=np.array([0.0, 0.0, 1.0]))

    def sensed_points(self, t: float = 0.0):
        return self._surface + self.center(t)

    def sector_distances(self, p, R, psi, half: float, t: float = 0.0, max_distance: float = np.inf):
        """Exact proximity-sensor readings: for band centres ``p (nb, 3)`` with frames ``R (nb, 3, 3)``
        and sensors at azimuths ``psi (S,)`` with fields ``+-half`` (any elevation), the distance
        from each band centre to the nearest point of the sphere inside each sensor's field,
        shape ``(nb, S)`` (``inf`` where none; 0 for a band inside the sphere); ``max_distance``
        is accepted for the protocol of :meth:`contarm.world.Mesh.sector_distances` (the caller
        masks readings beyond range).

        The field is a wedge about the neutral axis.  If the sphere's nearest point lies in it,
        the reading is ``|c - p| - radius``; otherwise (the wedge being convex, ``half <= pi/2``)
        the nearest point lies on one of the wedge's two bounding half-planes, whose cut through
        the ball is a disk: the nearest point of that disk's part on the half-plane.
        """
        c = np.einsum("bji,bj->bi", R, self.center(t)[None] - p)  # centre in the band frames
        D = np.linalg.norm(c, axis=1)
        az = np.arctan2(c[:, 1], c[:, 0])
        nb, S = len(p), len(psi)
        out = np.full((nb, S), np.inf)
        inside_field = np.abs((az[:, None] - psi[None] + np.pi) % (2 * np.pi) - np.pi) <= half + 1e-12
        out = np.where(inside_field, (D - self.radius)[:, None], out)
        for sgn in (-1.0, 1.0):
            phi = psi[None] + sgn * half  # (1, S)
            ce, se = np.cos(phi), np.sin(phi)
            delta = -se * c[:, 0:1] + ce * c[:, 1:2]  # distance of the centre from the plane
            cb = ce * c[:, 0:1] + se * c[:, 1:2]  # along the half-plane's in-plane direction
            ca = np.broadcast_to(c[:, 2:3], cb.shape)
            r2 = self.radius**2 - delta**2
            rp = np.sqrt(np.maximum(r2, 0.0))
            d_up = np.sqrt(ca**2 + cb**2) - rp
            w = np.sqrt(np.maximum(rp**2 - cb**2, 0.0))
            d_chord = np.minimum(np.abs(ca - w), np.abs(ca + w))
            d = np.where(cb >= 0, d_up, np.where(cb > -rp, d_chord, np.inf))
            d = np.where(r2 > 0, d, np.inf)
            out = np.where(inside_field, out, np.minimum(out, d))
        out = np.where((D <= self.radius)[:, None], 0.0, out)
        return out

    def sensed_tree(self, t: float = 0.0):
        if self.moving:
            return None
        if self._static_tree is None:
            self._static_tree = kd_tree(self._surface + self.centers[0])
        return self._static_tree

    def to_dict(self) -> dict[str, Any]:
        if not self.moving:
            return {"type": "sphere", "radius": self.radius, "center": self.centers[0].tolist()}
        return {
            "type": "sphere",
            "radius": self.radius,
            "path": {"times": self.times.tolist(), "centers": self.centers.tolist()},
        }


def _perpendicular(t: FloatArray) -> FloatArray:
    """A unit vector perpendicular to unit ``t``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = a - np.dot(a, t) * t
    return u / np.linalg.norm(u)


class Tube:
    """A tube: a centerline polyline and an inner radius, constant or one per centerline point.

    The exact wall is the surface swept by a circle of ``radius`` along the
    centerline; it is what clearance and collision use.  The sensors see the
    paper's wall model: rings of ``ring_points`` points every ``ring_spacing``
    of arc length along the centerline, from the entrance (the first vertex),
    plus one ring at the far end.  The ring frames are transported along the
    centerline without twist (the first ring has a point in the direction
    of ``ring_phase`` from a fixed perpendicular of the entrance tangent).

    Beyond its open ends the tube is free space: there the distance is to the
    rim circle.  The distance to the wall is unsigned (see the module docstring).

    A radius per centerline point varies linearly along each segment (by less than the segment's
    length, so the wall is never steeper than 45 degrees to the centerline).  The lumen is then
    the union of the balls of radius ``r(s)`` about the centerline points ``c(s)`` -- for a
    constant radius exactly the lumen above -- and the distance to its wall is ``|g(x)|``,
    ``g(x) = min_s |x - c(s)| - r(s)``, which on a segment of radius slope ``k`` has the closed
    form ``rho sqrt(1 - k^2) - r(t)`` (``t, rho`` the axial and radial coordinates of ``x``) or the
    distance to an end ball; ``g`` is 1-Lipschitz, exact outside the lumen and along each
    segment's wall, and never above the true distance inside (at bends).  An open end is cut
    where the wall's cone meets the end ball, at the rim circle there.

    Parameters
    ----------
    centerline : array-like, shape (k, 3), k >= 2
    radius : float or array-like, shape (k,)
    ring_spacing : float
    ring_points : int
    """

    kind = "tube"
    moving = False

    def __init__(self, centerline, radius, ring_spacing: float = 0.03927, ring_points: int = 8) -> None:
        c = check_points(centerline, "centerline")
        if len(c) < 2:
            raise ValueError(f"Expected centerline with at least 2 points, got {len(c)}")
        seg = np.diff(c, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        if np.any(seg_len <= 0):
            raise ValueError("Expected centerline without repeated consecutive points")
        self.centerline = c
        if np.ndim(radius) == 0:
            self.radius = check_positive(radius, "radius")
            self.radii = np.full(len(c), self.radius)
            self.varying = False
        else:
            r = np.asarray(radius, dtype=float)
            if r.shape != (len(c),):
                raise ValueError(f"Expected radius as one value or {len(c)} (one per centerline point), got {r.size}")
            for j, rj in enumerate(r):
                check_positive(rj, f"radius[{j}]")
            steep = np.flatnonzero(np.abs(np.diff(r)) >= seg_len)
            if len(steep):
                j = int(steep[0])
                raise ValueError(
                    f"Expected radius[{j + 1}] within the segment length {seg_len[j]:.6g} of radius[{j}], "
                    f"got {r[j]} and {r[j + 1]}"
                )
            self.radii = r
            self.varying = bool(np.any(r != r[0]))
            self.radius = float(r.max())  # the largest; self.radii holds them all
        self._radius_input = radius
        self.ring_spacing = check_positive(ring_spacing, "ring_spacing")
        if isinstance(ring_points, bool) or int(ring_points) != ring_points or ring_points < 1:
            raise ValueError(f"Expected ring_points as an integer >= 1, got {ring_points!r}")
        self.ring_points = int(ring_points)
        n_rings = float(np.sum(seg_len)) / self.ring_spacing + 2
        if n_rings * self.ring_points > MAX_RING_POINTS:
            raise ValueError(
                f"Expected at most {MAX_RING_POINTS} wall-ring points (length / ring_spacing * ring_points), "
                f"got about {n_rings * self.ring_points:.3g}: increase ring_spacing or reduce ring_points"
            )
        self._a = c[:-1]
        self._seg = seg
        self._seg_len2 = seg_len**2
        self._cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        self.length = float(self._cum[-1])
        self._tan = seg / seg_len[:, None]
        self._rings = self._make_rings()
        self._ring_kd = None
        self._perp = np.array([_perpendicular(tk) for tk in self._tan])
        self._a_dot_seg = np.einsum("ki,ki->k", self._a, self._seg)
        self._a_sq = np.einsum("ki,ki->k", self._a, self._a)

    # -------------------------------------------------------------- geometry
    @classmethod
    def bend(
        cls,
        radius: float = 0.06,
        bend_radius: float = 0.2,
        bend_angle: float = np.pi / 2,
        straight: float = 0.05,
        entrance=(0.0, 0.0, 0.45),
        direction=(0.0, 0.0, 1.0),
        toward=(1.0, 0.0, 0.0),
        arc_step: float = np.pi / 128,
        **kw,
    ) -> Tube:
        """A straight run of length ``straight`` from ``entrance`` along ``direction``,
        then a circular arc of ``bend_radius`` turning ``bend_angle`` toward
        ``toward``; the arc as a polyline of vertices every ``arc_step`` rad."""
        e = np.asarray(entrance, dtype=float)
        t = np.asarray(direction, dtype=float)
        t = t / np.linalg.norm(t)
        u = np.asarray(toward, dtype=float)
        u = u - np.dot(u, t) * t
        u = u / np.linalg.norm(u)
        pts = [e] if straight <= 0 else [e, e + straight * t]
        start = pts[-1]
        n = max(1, int(np.ceil(bend_angle / arc_step)))
        ang = np.linspace(0.0, bend_angle, n + 1)[1:]
        for g in ang:
            pts.append(start + bend_radius * (np.sin(g) * t + (1 - np.cos(g)) * u))
        return cls(np.array(pts), radius, **kw)

    def point_at(self, s) -> FloatArray:
        """Centerline points at arc lengths ``s`` (m), shape (m, 3)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._seg) - 1)
        return self._a[i] + (s - self._cum[i])[:, None] * self._tan[i]

    def _make_rings(self) -> FloatArray:
        s = np.arange(0.0, self.length + 1e-12, self.ring_spacing)
        if self.length - s[-1] > 1e-9:
            s = np.append(s, self.length)
        # parallel transport of a normal along the polyline
        u = _perpendicular(self._tan[0])
        normals = [u]
        for k in range(1, len(self._tan)):
            t0, t1 = self._tan[k - 1], self._tan[k]
            ax = np.cross(t0, t1)
            sn, cs = np.linalg.norm(ax), np.dot(t0, t1)
            if sn > 1e-15:
                ax = ax / sn
                ang = np.arctan2(sn, cs)
                u = u * np.cos(ang) + np.cross(ax, u) * np.sin(ang) + ax * np.dot(ax, u) * (1 - np.cos(ang))
            u = u - np.dot(u, t1) * t1
            u = u / np.linalg.norm(u)
            normals.append(u)
        self._normals = np.array(normals)
        return self._circles(s, self.ring_points).reshape(-1, 3)

    def _circles(self, s: FloatArray, around: int) -> FloatArray:
        """Wall circles at arc lengths ``s``, ``around`` points each, shape (len(s), around, 3)."""
        seg = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._seg) - 1)
        centers = self.point_at(s)
        radii = self.radius_at(s)[:, None, None]
        ang = 2 * np.pi * np.arange(around) / around
        n1 = self._normals[seg][:, None, :]  # (rings, 1, 3)
        n2 = np.cross(self._tan[seg], self._normals[seg])[:, None, :]
        return centers[:, None, :] + radii * (np.cos(ang)[None, :, None] * n1 + np.sin(ang)[None, :, None] * n2)

    def wall_surface(self, around: int = 24, step: float | None = None) -> FloatArray:
        """The exact wall sampled for pictures: circles every ``step`` of centerline (default: at
        every centerline vertex, at most 200 circles), ``around`` points each and the first
        repeated to close it, shape (n, around + 1, 3)."""
        if step is None:
            s = self._cum if len(self._cum) <= 200 else np.linspace(0.0, self.length, 200)
        else:
            s = np.append(np.arange(0.0, self.length, step), self.length)
        g = self._circles(np.asarray(s, dtype=float), around)
        return np.concatenate([g, g[:, :1]], axis=1)

    def radius_at(self, s) -> FloatArray:
        """Inner radius at centerline arc lengths ``s`` (m), linear between the points, shape (m,)."""
        return np.interp(np.asarray(s, dtype=float), self._cum, self.radii)

    @property
    def rings(self) -> FloatArray:
        """The wall-ring points the sensors see, shape (n_rings * ring_points, 3)."""
        return self._rings

    def nearest_on_centerline(self, x: FloatArray):
        """Nearest centerline points ``(m, 3)``, their arc lengths ``(m,)``, for points beyond
        an open end the signed axial overshoot ``(m,)`` (0 inside), and the segment index ``(m,)``.

        Every segment is tried (the first of equally near ones wins), in chunks of points."""
        x = np.asarray(x, dtype=float)
        m = len(x)
        best_k = np.empty(m, dtype=np.int64)
        best_raw = np.empty(m)
        chunk = max(1, 65536 // len(self._seg))
        for i0 in range(0, m, chunk):
            xc = x[i0 : i0 + chunk]
            xs = xc @ self._seg.T  # (c, nseg)
            raw = (xs - self._a_dot_seg[None]) / self._seg_len2[None]
            w = np.clip(raw, 0.0, 1.0)
            # |x - a - w seg|^2 = |x - a|^2 - 2 w (x - a).seg + w^2 |seg|^2, with (x - a).seg = raw |seg|^2
            xa2 = np.einsum("ci,ci->c", xc, xc)[:, None] - 2.0 * (xc @ self._a.T) + self._a_sq[None]
            d2 = xa2 + self._seg_len2[None] * w * (w - 2.0 * raw)
            k = np.argmin(d2, axis=1)
            best_k[i0 : i0 + chunk] = k
            best_raw[i0 : i0 + chunk] = raw[np.arange(len(xc)), k]
        w = np.clip(best_raw, 0.0, 1.0)
        best_p = self._a[best_k] + w[:, None] * self._seg[best_k]
        seg_len = np.sqrt(self._seg_len2[best_k])
        best_s = self._cum[best_k] + w * seg_len
        last = len(self._seg) - 1
        over = np.where(
            (best_k == 0) & (best_raw < 0),
            best_raw * seg_len,
            np.where((best_k == last) & (best_raw > 1), (best_raw - 1) * seg_len, 0.0),
        )
        return best_p, best_s, over, best_k

    def _envelope(self, x: FloatArray):
        """For a varying radius: ``g`` (see the class docstring), the minimising segment, its
        unclipped minimiser ``s_un``, axial ``t`` and radial ``rr`` coordinates and the radial
        unit vector, per point; every segment is tried (the first of equally small ones wins)."""
        m = len(x)
        L = np.sqrt(self._seg_len2)
        kk = np.diff(self.radii) / L
        cc = np.sqrt(1.0 - kk * kk)
        best_g = np.full(m, np.inf)
        best_k = np.zeros(m, dtype=np.int64)
        chunk = max(1, 65536 // len(self._seg))
        for i0 in range(0, m, chunk):
            xc = x[i0 : i0 + chunk]
            tt = (xc @ self._seg.T - self._a_dot_seg[None]) / L[None]
            xa2 = np.einsum("ci,ci->c", xc, xc)[:, None] - 2.0 * (xc @ self._a.T) + self._a_sq[None]
            rho = np.sqrt(np.maximum(xa2 - tt * tt, 0.0))
            s_st = np.clip(tt + kk[None] * rho / cc[None], 0.0, L[None])
            g = np.sqrt((tt - s_st) ** 2 + rho * rho) - (self.radii[:-1][None] + kk[None] * s_st)
            j = np.argmin(g, axis=1)
            best_k[i0 : i0 + chunk] = j
            best_g[i0 : i0 + chunk] = g[np.arange(len(xc)), j]
        k = best_k
        v = x - self._a[k]
        tt = np.einsum("ij,ij->i", v, self._tan[k])
        radial = v - tt[:, None] * self._tan[k]
        rr = np.sqrt(np.einsum("ij,ij->i", radial, radial))
        e_r = np.where((rr > 0)[:, None], radial / np.where(rr > 0, rr, 1.0)[:, None], self._perp[k])
        s_un = tt + kk[k] * rr / cc[k]
        # g of the chosen segment again, from x - a directly (the expanded form above loses digits)
        s_st = np.clip(s_un, 0.0, L[k])
        g = np.sqrt((tt - s_st) ** 2 + rr * rr) - (self.radii[k] + kk[k] * s_st)
        return g, k, s_un, tt, rr, e_r, kk, cc, L

    def _distance_varying(self, x: FloatArray):
        g, k, s_un, tt, rr, e_r, kk, cc, L = self._envelope(x)
        tan = self._tan[k]
        s_st = np.clip(s_un, 0.0, L[k])
        c = self._a[k] + s_st[:, None] * tan
        v = x - c
        nv = np.sqrt(np.einsum("ij,ij->i", v, v))
        grad = np.where((nv > 0)[:, None], v / np.where(nv > 0, nv, 1.0)[:, None], e_r)
        d = np.abs(g)
        n = np.where((g < 0)[:, None], -grad, grad)
        # beyond an open end: the rim circle, where the wall's cone meets the end ball
        last = len(self._seg) - 1
        start = (k == 0) & (s_un < 0)
        end = (k == last) & (s_un > L[k])
        beyond = start | end
        r_end = np.where(start, self.radii[k], self.radii[np.minimum(k + 1, last + 1)])
        t_rim = np.where(start, 0.0, L[k]) - kk[k] * r_end
        rho_rim = r_end * cc[k]
        rim_v = (tt - t_rim)[:, None] * tan + (rr - rho_rim)[:, None] * e_r
        rim = np.sqrt(np.einsum("ij,ij->i", rim_v, rim_v))
        n_rim = np.where((rim > 0)[:, None], rim_v / np.where(rim > 0, rim, 1.0)[:, None], tan)
        return np.where(beyond, rim, d), np.where(beyond[:, None], n_rim, n)

    def distance(self, x, t: float = 0.0):
        x = np.asarray(x, dtype=float)
        if self.varying:
            return self._distance_varying(x)
        c, _, over, k = self.nearest_on_centerline(x)
        v = x - c
        rho = np.sqrt(np.einsum("ij,ij->i", v, v))
        tan = self._tan[k]
        radial = v - np.einsum("ij,ij->i", v, tan)[:, None] * tan
        rr = np.sqrt(np.einsum("ij,ij->i", radial, radial))
        e_r = np.where((rr > 0)[:, None], radial / np.where(rr > 0, rr, 1.0)[:, None], self._perp[k])
        # along the tube's length: distance to the wall surface rho = radius (unsigned:
        # the wall is a surface, so a backbone that crosses it touches it somewhere)
        gap = self.radius - rho
        d_in = np.abs(gap)
        toward_axis = np.where((rho > 0)[:, None], -v / np.where(rho > 0, rho, 1.0)[:, None], -e_r)
        n_in = np.where((gap < 0)[:, None], -toward_axis, toward_axis)
        # beyond an open end: distance to the rim circle, free space
        rim_v = over[:, None] * tan + (rr - self.radius)[:, None] * e_r
        rim = np.sqrt(np.einsum("ij,ij->i", rim_v, rim_v))
        n_rim = np.where((rim > 0)[:, None], rim_v / np.where(rim > 0, rim, 1.0)[:, None], tan)
        beyond = over != 0.0
        d = np.where(beyond, rim, d_in)
        n = np.where(beyond[:, None], n_rim, n_in)
        return d, n

    def velocity(self, t: float = 0.0):
        return np.zeros(3)

    def sensed_points(self, t: float = 0.0):
        return self._rings

    def sensed_tree(self, t: float = 0.0):
        if self._ring_kd is None:
            self._ring_kd = kd_tree(self._rings)
        return self._ring_kd

    def to_dict(self) -> dict[str, Any]:
        return {
            "type": "tube",
            "centerline": self.centerline.tolist(),
            "radius": self.radii.tolist() if np.ndim(self._radius_input) else self.radius,
            "ring_spacing": self.ring_spacing,
            "ring_points": self.ring_points,
        }
