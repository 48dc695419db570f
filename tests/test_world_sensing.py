"""Obstacles, clearance, ideal sensing, sensor bands and gains."""

from __future__ import annotations

import numpy as np
import pytest

from contarm.kinematics import Arm
from contarm.sensing import BandSensing, IdealSensing, alpha_n, alpha_o, band_arc_parameters
from contarm.world import Points, Sphere, Tube, clearance


def test_point_distance_closed_form():
    ob = Points([[0.1, 0.0, 0.5], [0.0, 0.2, 0.0]])
    d, n = ob.distance(np.array([[0.1, 0.0, 0.6], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(d, [0.1, 0.2])
    np.testing.assert_allclose(n, [[0, 0, 1], [0, -1, 0]], atol=1e-15)


def test_sphere_distance_inside_and_outside():
    ob = Sphere(0.03, center=[0.0, 0.1, 0.4])
    d, n = ob.distance(np.array([[0.0, 0.1, 0.5], [0.0, 0.11, 0.4]]))
    np.testing.assert_allclose(d, [0.07, -0.02])
    np.testing.assert_allclose(n, [[0, 0, 1], [0, 1, 0]], atol=1e-15)


def test_moving_sphere_position_and_velocity():
    ob = Sphere(0.02, times=[0.0, 2.0, 4.0], centers=[[0, 0, 0], [0.2, 0, 0], [0.2, 0.4, 0]])
    np.testing.assert_allclose(ob.center(-1.0), [0, 0, 0])
    np.testing.assert_allclose(ob.center(1.0), [0.1, 0, 0])
    np.testing.assert_allclose(ob.center(3.0), [0.2, 0.2, 0])
    np.testing.assert_allclose(ob.center(9.0), [0.2, 0.4, 0])
    np.testing.assert_allclose(ob.velocity(1.0), [0.1, 0, 0])
    np.testing.assert_allclose(ob.velocity(3.0), [0, 0.2, 0])
    np.testing.assert_allclose(ob.velocity(5.0), [0, 0, 0])
    np.testing.assert_allclose(ob.velocity(-1.0), [0, 0, 0])
    d, _ = ob.distance(np.array([[0.1, 0.0, 0.05]]), t=1.0)
    np.testing.assert_allclose(d, [0.03])
    # the sensed surface moves with the sphere
    np.testing.assert_allclose(ob.sensed_points(3.0).mean(axis=0), [0.2, 0.2, 0], atol=1e-3)


def test_straight_tube_distance():
    tube = Tube([[0, 0, 0], [0, 0, 1.0]], radius=0.05)
    x = np.array([[0.01, 0.0, 0.5], [0.0, 0.06, 0.2], [0.0, 0.0, -0.1], [0.05, 0.0, 1.2]])
    d, n = tube.distance(x)
    np.testing.assert_allclose(d, [0.04, 0.01, np.hypot(0.1, 0.05), 0.2], atol=1e-12)
    np.testing.assert_allclose(n[0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(n[1], [0, 1, 0], atol=1e-12)  # outside the wall: away from it


def test_bent_tube_distance_against_torus():
    bend, R = 0.2, 0.06
    tube = Tube.bend(
        radius=R, bend_radius=bend, bend_angle=np.pi / 2, straight=0.0, entrance=(0, 0, 0), arc_step=np.pi / 512
    )
    rng = np.random.default_rng(0)
    # points inside the torus section: centre of the bend at (bend, 0, 0), in the xz-plane
    g = rng.uniform(0.05, np.pi / 2 - 0.05, 200)
    rho = rng.uniform(0, 0.9 * R, 200)
    ang = rng.uniform(0, 2 * np.pi, 200)
    c = np.stack([bend - bend * np.cos(g), 0 * g, bend * np.sin(g)], axis=1)
    e1 = np.stack([-np.cos(g), 0 * g, np.sin(g)], axis=1)  # outward from the bend centre
    e2 = np.array([0.0, 1.0, 0.0])
    x = c + rho[:, None] * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    # torus: distance to the core circle
    core = np.hypot(np.hypot(x[:, 0] - bend, x[:, 2]) - bend, x[:, 1])
    d, _ = tube.distance(x)
    np.testing.assert_allclose(d, R - core, atol=2e-6)  # polyline sagitta at pi/512: 0.4 micrometre


def test_tube_rings_follow_paper_model():
    tube = Tube.bend()
    rings = tube.rings.reshape(-1, 8, 3)
    assert rings.shape[0] == int(np.floor(tube.length / tube.ring_spacing)) + 2
    # every ring point lies on the wall (distance 0 from the exact wall, up to the polyline)
    d, _ = tube.distance(tube.rings)
    assert np.abs(d).max() < 1e-4
    # points of a ring are 2*pi*R/8 apart around
    gap = np.linalg.norm(rings[3, 1] - rings[3, 0])
    np.testing.assert_allclose(gap, 2 * 0.06 * np.sin(np.pi / 8), rtol=1e-9)


def test_clearance_against_brute_force():
    rng = np.random.default_rng(1)
    arm = Arm.paper(body_radius=0.004)
    obstacles = [Tube.bend(), Sphere(0.03, center=[0.05, 0.05, 0.55]), Points(rng.normal([0, 0, 0.3], 0.1, (500, 3)))]
    s_dense = np.linspace(0, 3, 60001)
    for _ in range(8):
        q = rng.uniform(arm.lower, arm.upper)
        c = clearance(arm, q, obstacles)
        p = arm.position(q, s_dense)
        brute = min(ob.distance(p)[0].min() for ob in obstacles) - arm.body_radius
        # the dense samples are 1e-5 m apart: the true minimum is within that below them
        assert brute - 1.1e-5 <= c.value <= brute + 5e-5
        assert abs(c.value - (obstacles[c.obstacle].distance(arm.position(q, c.s)[None])[0][0] - 0.004)) < 1e-12


def test_ideal_sensing_closest_point_against_brute_force():
    rng = np.random.default_rng(2)
    arm = Arm.paper()
    sensing = IdealSensing(range=0.05)
    s_dense = np.linspace(0, 3, 30001)
    hits = 0
    for _ in range(30):
        q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.2, 0.2, 1]
        p_mid = arm.position(q, rng.uniform(0.5, 3))
        centre = p_mid + rng.normal(0, 1, 3) / np.sqrt(3) * 0.045
        sp = Sphere(0.01, center=centre)
        det = sensing.sense(arm, q, 0.0, [sp])
        d_dense = sp.distance(arm.position(q, s_dense))[0]
        if d_dense.min() > 0.05:
            assert len(det) == 0
            continue
        hits += 1
        k = int(np.argmin(det.distance))
        assert abs(det.distance[k] - d_dense.min()) < 1e-7
        p = arm.position(q, det.s[k])
        np.testing.assert_allclose(det.direction[k], (p - centre) / np.linalg.norm(p - centre), atol=1e-12)
    assert hits > 10


def test_band_placement():
    arm = Arm.paper()
    s = band_arc_parameters(arm, 7)
    rest = 0.15 * s
    np.testing.assert_allclose(np.diff(rest[:-1]), 0.45 / 7)
    np.testing.assert_allclose(rest[0], 0.45 / 14)
    assert s[-1] == 3.0


def _arm_and_band_frame(q=None):
    arm = Arm.paper()
    q = np.zeros(12) if q is None else q
    bands = BandSensing(arm, bands=7, sensors_per_band=8, range=0.05)
    T = arm.transform(q, bands.s[3])
    return arm, q, bands, T


def test_band_object_in_one_sector():
    arm, q, bands, T = _arm_and_band_frame()
    p, R = T[:3, 3], T[:3, :3]
    # a point at azimuth 100 degrees (inside sensor 2's sector, centred at 90)
    az = np.deg2rad(100)
    x = p + R @ np.array([0.03 * np.cos(az), 0.03 * np.sin(az), 0.0])
    det = bands.sense(arm, q, 0.0, [Points([x])])
    assert len(det) == 1 and det.band[0] == 3
    np.testing.assert_allclose(det.distance[0], 0.03)
    np.testing.assert_allclose(det.direction[0], -(R @ [0, 1, 0]), atol=1e-12)  # opposite the centre line


def test_band_object_straddling_two_sectors_and_normal_to_axis():
    rng = np.random.default_rng(3)
    arm = Arm.paper()
    q = rng.uniform(arm.lower, arm.upper)
    bands = BandSensing(arm)
    T = arm.transform(q, bands.s[2])
    p, R = T[:3, 3], T[:3, :3]
    # two points at 40 and 50 degrees: sensors 1 (45 deg) ... one at 20 (sensor 0) and 70 (sensor 2)?
    pts = [p + R @ np.array([0.02 * np.cos(np.deg2rad(a)), 0.02 * np.sin(np.deg2rad(a)), 0.005]) for a in (10, 35, 60)]
    det = bands.sense(arm, q, 0.0, [Points(pts)])
    sel = det.band == 2
    assert sel.sum() == 1
    u = det.direction[sel][0]
    mean = np.mean([[np.cos(a), np.sin(a), 0] for a in np.deg2rad([0, 45])], axis=0)
    np.testing.assert_allclose(u, -(R @ (mean / np.linalg.norm(mean))), atol=1e-12)
    assert abs(np.dot(u, R[:, 2])) < 1e-12  # normal to the neutral axis
    np.testing.assert_allclose(det.distance[sel][0], np.sqrt(0.02**2 + 0.005**2))


def test_band_out_of_range_sees_nothing():
    arm, q, bands, T = _arm_and_band_frame()
    x = T[:3, 3] + np.array([0.051, 0, 0])
    assert len(bands.sense(arm, q, 0.0, [Points([x])])) == 0


def test_band_surrounded_makes_one_object_per_sensor():
    arm, q, bands, T = _arm_and_band_frame()
    p, R = T[:3, 3], T[:3, :3]
    pts = [p + R @ np.array([0.02 * np.cos(a), 0.02 * np.sin(a), 0]) for a in np.deg2rad(np.arange(0, 360, 45))]
    det = bands.sense(arm, q, 0.0, [Points(pts)])
    assert (det.band == 3).sum() == 8


def test_gains_values_and_continuity():
    rc, r0, k2 = 0.025, 0.05, 2.0
    assert alpha_n(0.0, rc, r0) == 1 and alpha_n(rc, rc, r0) == 1 and alpha_n(r0 + 1e-9, rc, r0) == 0
    np.testing.assert_allclose(alpha_n(0.0375, rc, r0), 0.5)
    for x in (rc, r0):
        assert abs(alpha_n(x - 1e-9, rc, r0) - alpha_n(x + 1e-9, rc, r0)) < 1e-6
    assert abs(alpha_o(rc - 1e-9, rc, k2) - alpha_o(rc + 1e-9, rc, k2)) < 1e-2
    assert alpha_o(rc + 1e-9, rc, k2) == 0
    np.testing.assert_allclose(alpha_o(0.0, rc, k2), k2)
    np.testing.assert_allclose(alpha_o(0.0125, rc, k2), k2 * (1 - np.sin(np.pi / 4) ** 0.25))
    d = np.linspace(0, rc, 100)
    assert np.all(np.diff(alpha_o(d, rc, k2)) <= 0)  # grows as the obstacle comes closer
    assert np.all(np.diff(alpha_n(np.linspace(0, 0.06, 100), rc, r0)) <= 0)


def test_large_cloud_query_against_brute_force():
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.3, 0.3, (100_000, 3)) + [0, 0, 0.3]
    cloud = Points(pts)
    arm = Arm.paper()
    q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.2, 0.2, 0.3]
    x = arm.position(q, np.linspace(0, 3, 25))
    d, _ = cloud.distance(x)
    brute = np.sqrt(((x[:, None] - pts[None]) ** 2).sum(-1)).min(axis=1)
    np.testing.assert_allclose(d, brute, atol=1e-15)
    bands = BandSensing(arm, range=0.05)
    r = bands.readings(arm, q, 0.0, [cloud])
    T = arm.transform(q, bands.s)
    for b in range(len(bands.s)):
        v = pts - T[b, :3, 3]
        dist = np.linalg.norm(v, axis=1)
        loc = v @ T[b, :3, :3]
        az = np.arctan2(loc[:, 1], loc[:, 0])
        for j in range(8):
            delta = np.abs((az - bands.psi[j] + np.pi) % (2 * np.pi) - np.pi)
            m = (delta <= np.pi / 8) & (dist <= 0.05)
            expect = dist[m].min() if m.any() else np.inf
            assert r[b, j] == expect


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Sphere(-0.01, center=[0, 0, 0]), "radius > 0, got -0.01"),
        (lambda: Sphere(0.01, center=[0, np.nan, 0]), "finite values in center"),
        (lambda: Sphere(0.01), "either center or path"),
        (lambda: Sphere(0.01, times=[0, 0], centers=[[0, 0, 0], [1, 0, 0]]), "strictly increasing"),
        (lambda: Tube([[0, 0, 0]], 0.05), "at least 2 points, got 1"),
        (lambda: Tube([[0, 0, 0], [0, 0, 1]], 0.0), "radius > 0"),
        (lambda: Tube([[0, 0, 0], [0, 0, 1]], 0.05, ring_points=0), "ring_points as an integer >= 1"),
        (lambda: Points([[0, 0]]), r"points with shape \(m, 3\)"),
        (lambda: Points([[0, 0, np.inf]]), "finite values in points"),
    ],
)
def test_bad_obstacle_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _cell_above_the_tip(arm, q, h=0.006, a=0.0035):
    """Four points of a grid cell just beyond the tip (slightly uneven: no ties), one farther."""
    p = arm.position(q, float(arm.n_sections))
    z = arm.transform(q, float(arm.n_sections))[:3, 2]
    e1 = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(z, e1)
    offs = [(a, a, 0.0), (-a, a, 0.0003), (-a, -a, 0.0006), (a, -a, 0.0009), (3 * a, a, 0.0)]
    return p, np.array([p + (h + dz) * z + x * e1 + y * e2 for x, y, dz in offs])


@pytest.mark.parametrize("bent", [False, True])
def test_ideal_sensing_gives_a_point_sets_neighbours(bent):
    """Over a grid cell the tip's detection is followed by the cell's other points within the
    margin, nearest first, each with its own distance and direction (independent distances)."""
    arm = Arm.paper()
    q = np.zeros(arm.dof) if not bent else np.r_[0.0, 0.03, 0.0, 0.02, 0.0, 0.04, 0.0, 0.0, 0.05, 0.2, -0.1, 0.1]
    p, pts = _cell_above_the_tip(arm, q)
    dist = np.linalg.norm(pts - p, axis=1)
    assert np.all(np.diff(dist[:4]) > 0) and dist[4] > dist[0] + 0.002  # the fifth is beyond the margin
    det = IdealSensing(0.05).sense(arm, q, 0.0, [Points(pts)])
    at_tip = det.s == 3.0
    assert at_tip.sum() == 4
    np.testing.assert_allclose(det.distance[at_tip], dist[:4], atol=1e-12)
    np.testing.assert_allclose(det.direction[at_tip], (p - pts[:4]) / dist[:4, None], atol=1e-12)
    # at most max_neighbours; none with 0 (then the one row of the nearest point, as before)
    det2 = IdealSensing(0.05, max_neighbours=2).sense(arm, q, 0.0, [Points(pts)])
    np.testing.assert_allclose(det2.distance[det2.s == 3.0], dist[:3], atol=1e-12)
    det0 = IdealSensing(0.05, max_neighbours=0).sense(arm, q, 0.0, [Points(pts)])
    assert (det0.s == 3.0).sum() == 1 and det0.distance[det0.s == 3.0][0] == pytest.approx(dist[0], abs=1e-12)
    # a wider margin takes in the fifth; the range bounds them all
    det6 = IdealSensing(0.05, neighbour_margin=0.02).sense(arm, q, 0.0, [Points(pts)])
    assert (det6.s == 3.0).sum() == 5
    det_r = IdealSensing(dist[1] + 1e-6, neighbour_margin=0.02).sense(arm, q, 0.0, [Points(pts)])
    np.testing.assert_allclose(det_r.distance[det_r.s == 3.0], dist[:2], atol=1e-12)
    # spheres and tubes have no neighbours: one row per local minimum, as before
    sp = [Sphere(0.002, center=pts[0])]
    assert len(IdealSensing(0.05).sense(arm, q, 0.0, sp)) == len(
        IdealSensing(0.05, max_neighbours=0).sense(arm, q, 0.0, sp)
    )


@pytest.mark.parametrize(
    "kw,match", [({"neighbour_margin": -0.001}, "neighbour_margin"), ({"max_neighbours": -1}, "max_neighbours")]
)
def test_ideal_sensing_bad_neighbour_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        IdealSensing(0.05, **kw)


def test_ideal_sensing_leaves_out_neighbours_in_the_same_direction():
    """A neighbour within 10 degrees of the nearest point's direction, or of one kept before it,
    repeats a row and is left out (a dense scan: no pocket to sink into); one farther apart is kept."""
    from contarm.sensing._ideal import NEIGHBOUR_ANGLE

    arm = Arm.paper()
    q = np.zeros(arm.dof)
    p = arm.position(q, 3.0)
    d = 0.01

    def at(angle, extra=0.0):  # a point at distance d + extra beyond the tip, ``angle`` off the axis
        return p + (d + extra) * np.array([np.sin(angle), 0.0, np.cos(angle)])

    small, big = 0.5 * NEIGHBOUR_ANGLE, 2.0 * NEIGHBOUR_ANGLE
    pts = np.array([at(0.0), at(small, 0.0002), at(big, 0.0004), at(big + small, 0.0006), at(-big, 0.0008)])
    det = IdealSensing(0.05).sense(arm, q, 0.0, [Points(pts)])
    tip = det.s == 3.0
    np.testing.assert_allclose(det.distance[tip], d + np.array([0.0, 0.0004, 0.0008]), atol=1e-12)


def test_ideal_sensing_neighbours_of_equally_near_points():
    """Four points exactly equally near (the tip over a square cell's middle), in any order: four
    rows, the first that of the lowest-index point (as the compiled KD search gives it), whichever
    of them the tree returns as the nearest."""
    arm = Arm.paper()
    q = np.zeros(arm.dof)
    p = arm.position(q, 3.0)
    a, h = 0.004, 0.006
    cell = p + np.array([[a, a, h], [-a, a, h], [-a, -a, h], [a, -a, h]])
    rng = np.random.default_rng(7)
    grid = p + np.column_stack([rng.uniform(-0.1, 0.1, (400, 2)), np.full(400, 0.03)])  # beyond the margin
    for _ in range(12):
        pts = rng.permutation(np.vstack([cell, grid]))
        det = IdealSensing(0.05).sense(arm, q, 0.0, [Points(pts)])
        tip = np.flatnonzero(det.s == 3.0)
        assert len(tip) == 4
        np.testing.assert_allclose(det.distance[tip], np.sqrt(2 * a * a + h * h), atol=1e-12)
        first = min(i for i in range(len(pts)) if any(np.all(pts[i] == c) for c in cell))
        np.testing.assert_allclose(det.direction[tip[0]], (p - pts[first]) / np.linalg.norm(p - pts[first]), atol=1e-12)
