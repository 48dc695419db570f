"""Triangle meshes, scans from files, tubes of varying radius, mesh-airway (issue 12)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from contarm.kinematics import Arm
from contarm.scenarios import Scenario, ScenarioError
from contarm.world import Mesh, Tube, clearance

trimesh = pytest.importorskip("trimesh")
ROOT = Path(__file__).resolve().parents[1]


def _sphere_mesh(subdivisions=2, radius=0.03, center=(0.0, 0.0, 0.4)):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    m.apply_translation(center)
    return m


def _open_mesh():
    """A cylinder without its caps: an open surface."""
    m = trimesh.creation.cylinder(radius=0.02, height=0.1, sections=24)
    m.update_faces(np.abs(m.face_normals[:, 2]) < 0.5)
    m.remove_unreferenced_vertices()
    m.apply_translation((0.01, 0.0, 0.4))
    return m


def _queries(m, rng, n=600):
    """Random points about the mesh, and points just off its vertices and edges."""
    lo, hi = m.bounds
    pad = 0.3 * (hi - lo)
    x = rng.uniform(lo - pad, hi + pad, (n, 3))
    v = m.vertices[rng.integers(0, len(m.vertices), n // 3)] + rng.normal(0, 1e-4, (n // 3, 3))
    e = m.vertices[m.edges_unique[rng.integers(0, len(m.edges_unique), n // 3)]]
    w = rng.uniform(0, 1, (n // 3, 1))
    on_edges = w * e[:, 0] + (1 - w) * e[:, 1] + rng.normal(0, 1e-4, (n // 3, 3))
    return np.concatenate([x, v, on_edges])


def _brute_force(m, x):
    """Exact distance by trying every triangle with trimesh's point-triangle routine."""
    best = np.full(len(x), np.inf)
    for tri in m.triangles:
        cp = trimesh.triangles.closest_point(np.repeat(tri[None], len(x), 0), x)
        best = np.minimum(best, np.linalg.norm(cp - x, axis=1))
    return best


@pytest.mark.parametrize("make", [_sphere_mesh, _open_mesh])
def test_mesh_distance_against_trimesh(make):
    m = make()
    rng = np.random.default_rng(0)
    x = _queries(m, rng)
    M = Mesh(m.vertices, m.faces, compiled=False)
    d, n = M.distance(x)
    exact = _brute_force(m, x)
    np.testing.assert_allclose(np.abs(d), exact, rtol=0, atol=1e-15)
    # trimesh's own closest-point query: never nearer than ours, equal almost everywhere (its
    # candidate search sometimes misses the nearest triangle: on 3.5 % of these points for the
    # coarse ball, all within 0.1 mm of it; brute force above agrees with ours to 1e-15)
    _, dist, _ = trimesh.proximity.closest_point(m, x)
    assert np.all(np.abs(d) <= dist + 1e-15)
    assert np.mean(np.abs(np.abs(d) - dist) < 1e-12) > 0.95
    # the closest point is x - d n, and n is a unit vector
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    cp = x - d[:, None] * n
    np.testing.assert_allclose(np.linalg.norm(cp - x, axis=1), np.abs(d), atol=1e-15)
    if M.signed:
        clear = exact > 1e-6
        inside = m.contains(x[clear])
        assert np.array_equal(d[clear] < 0, inside)
    else:
        assert np.all(d >= 0)


def test_mesh_signed_and_open_detection_and_inward_normals_fixed():
    m = _sphere_mesh(1)
    assert Mesh(m.vertices, m.faces).signed
    flipped = Mesh(m.vertices, m.faces[:, ::-1])  # inward normals: turned outward
    assert flipped.signed
    x = np.array([[0.0, 0.0, 0.4], [0.0, 0.0, 0.5]])
    np.testing.assert_allclose(flipped.distance(x)[0], Mesh(m.vertices, m.faces).distance(x)[0], atol=1e-15)
    assert flipped.distance(x)[0][0] < 0 < flipped.distance(x)[0][1]
    assert not Mesh(_open_mesh().vertices, _open_mesh().faces).signed


@pytest.mark.parametrize("make", [_sphere_mesh, _open_mesh])
def test_mesh_compiled_kernels_equal_numpy_twin(make):
    pytest.importorskip("numba")
    m = make()
    rng = np.random.default_rng(1)
    x = _queries(m, rng, 300)
    a = Mesh(m.vertices, m.faces, compiled=False)
    b = Mesh(m.vertices, m.faces, compiled=True)
    da, na = a.distance(x)
    db, nb = b.distance(x)
    np.testing.assert_allclose(db, da, rtol=0, atol=1e-15)
    np.testing.assert_allclose(nb, na, rtol=0, atol=1e-12)
    p, R = _bands(rng, m, 12)
    psi = 2 * np.pi * np.arange(8) / 8
    for half in (np.pi / 8, 0.45 * np.pi, 0.9 * np.pi):
        ra = a.sector_distances(p, R, psi, half, max_distance=0.05)
        rb = b.sector_distances(p, R, psi, half, max_distance=0.05)
        assert np.array_equal(np.isfinite(ra), np.isfinite(rb))
        np.testing.assert_allclose(rb[np.isfinite(rb)], ra[np.isfinite(ra)], rtol=0, atol=1e-15)


def _bands(rng, m, nb):
    from scipy.spatial.transform import Rotation

    c = m.bounds.mean(axis=0)
    p = c + rng.normal(0, 0.03, (nb, 3))
    R = Rotation.random(nb, random_state=int(rng.integers(1 << 30))).as_matrix()
    return p, R


def _clip_reading(tri, phi1, phi2):
    """Independent route: clip the triangle (band frame) to the wedge [phi1, phi2] (Sutherland-
    Hodgman against its two half-spaces), then the distance from the origin to that polygon."""
    poly = [np.asarray(v, dtype=float) for v in tri]
    for nrm in (np.array([-np.sin(phi1), np.cos(phi1), 0.0]), np.array([np.sin(phi2), -np.cos(phi2), 0.0])):
        out = []
        for i in range(len(poly)):
            a, b = poly[i], poly[(i + 1) % len(poly)]
            sa, sb = nrm @ a, nrm @ b
            if sa >= 0:
                out.append(a)
            if sa * sb < 0:
                out.append(a + sa / (sa - sb) * (b - a))
        poly = out
        if not poly:
            return np.inf
    pts = np.array(poly)
    # keep the part on the wedge's side of the axis (the two half-spaces also admit the mirror wedge)
    mid = 0.5 * (phi1 + phi2)
    u = np.array([np.cos(mid), np.sin(mid), 0.0])
    if np.all(pts @ u < -1e-15):
        return np.inf
    # nearest point of a convex planar polygon to the origin
    best = min(np.linalg.norm(p) for p in pts)
    for i in range(len(pts)):
        a, b = pts[i], pts[(i + 1) % len(pts)]
        w = np.clip(-(a @ (b - a)) / max((b - a) @ (b - a), 1e-300), 0, 1)
        best = min(best, np.linalg.norm(a + w * (b - a)))
    nrm = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    nrm /= np.linalg.norm(nrm)
    foot = (tri[0] @ nrm) * nrm
    if len(pts) >= 3:
        s = [np.cross(pts[(i + 1) % len(pts)] - pts[i], foot - pts[i]) @ nrm for i in range(len(pts))]
        if all(v >= -1e-18 for v in s) or all(v <= 1e-18 for v in s):
            best = min(best, abs(tri[0] @ nrm))
    return best


def test_mesh_sector_readings_exact_against_clipping():
    m = _sphere_mesh(1)
    M = Mesh(m.vertices, m.faces, compiled=False)
    rng = np.random.default_rng(2)
    p, R = _bands(rng, m, 10)
    p = p + 0.04 * (p - m.bounds.mean(axis=0))  # mostly outside the ball
    psi = 2 * np.pi * np.arange(8) / 8
    half = np.pi / 8
    got = M.sector_distances(p, R, psi, half, max_distance=1.0)
    inside = M.distance(p)[0] < 0
    checked = 0
    for b in range(len(p)):
        if inside[b]:
            assert np.all(got[b] == 0)
            continue
        loc = (m.triangles - p[b]) @ R[b]
        for j in range(8):
            ref = min(_clip_reading(t, psi[j] - half, psi[j] + half) for t in loc)
            if np.isfinite(ref):
                assert got[b, j] == pytest.approx(ref, abs=1e-12)
                checked += 1
            else:
                assert not np.isfinite(got[b, j])
    assert checked > 20


def test_mesh_band_sensing_through_bands():
    from contarm.sensing import BandSensing

    arm = Arm.paper()
    m = _sphere_mesh(3, 0.03, (0.045, 0.0, 0.3))
    M = Mesh(m.vertices, m.faces)
    bs = BandSensing(arm, 7, 8, 0.05)
    r = bs.readings(arm, arm.start, 0.0, [M])
    assert np.isfinite(r).any()
    # the sphere it approximates (inscribed faces: at most 0.2 mm nearer to the centre)
    from contarm.world import Sphere

    rs = bs.readings(arm, arm.start, 0.0, [Sphere(0.03, center=[0.045, 0.0, 0.3])])
    assert np.array_equal(np.isfinite(r), np.isfinite(rs))
    fin = np.isfinite(r)
    assert np.all(np.abs(r[fin] - rs[fin]) < 2e-4)


def test_mesh_clearance_guarantee():
    arm = Arm.paper()
    rng = np.random.default_rng(3)
    m = _sphere_mesh(3, 0.03, (0.06, 0.0, 0.3))
    M = Mesh(m.vertices, m.faces)
    s = np.linspace(0, arm.n_sections, 20001)
    for _ in range(3):
        q = rng.uniform(arm.lower, arm.upper)
        q[-3:] = 0.0
        c = clearance(arm, q, [M])
        brute = float(M.distance(arm.position(q, s))[0].min())
        assert brute - 5e-5 <= c.value <= brute + 1e-12


# ----------------------------------------------------------------- scenario files


def _scene(obstacle):
    return {"arm": Arm.paper().to_dict(), "obstacles": [obstacle], "targets": [[0.0, 0.0, 0.45]]}


def _write_mesh(path, vertices, faces):
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


def test_mesh_scenario_scale_transform_round_trip(tmp_path):
    m = _sphere_mesh(1, 30.0, (0.0, 0.0, 0.0))  # millimetres
    _write_mesh(tmp_path / "ball.stl", m.vertices, m.faces)
    T = [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.4], [0, 0, 0, 1]]
    sc = Scenario.from_dict(_scene({"type": "mesh", "file": "ball.stl", "scale": 0.001, "transform": T}), tmp_path)
    M = sc.obstacles[0]
    assert isinstance(M, Mesh) and M.signed
    np.testing.assert_allclose(M.vertices.mean(axis=0), [0.1, 0.0, 0.4], atol=1e-6)
    d = M.distance(np.array([[0.1, 0.0, 0.4]]))[0]
    assert -0.0301 < d[0] < -0.027  # the faces of this coarse ball are 28 mm from its centre
    again = Scenario.from_dict(sc.to_dict(), tmp_path)
    np.testing.assert_array_equal(again.obstacles[0].vertices, M.vertices)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: None, "mesh file not found"),
        (
            lambda p: p.write_text("solid empty\nendsolid empty\n"),
            "expected a mesh with faces in m.obj, got no vertices and no faces",
        ),
        (
            lambda p: p.write_text("v 0 0 0\nv 1 0 0\n"),
            "expected a mesh with faces in m.obj, got 2 vertices and no faces",
        ),
        (lambda p: _write_mesh(p, [[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]]), "finite vertices"),
        (lambda p: _write_mesh(p, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 1, 3]]), "degenerate"),
        (
            lambda p: _write_mesh(
                p, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], [[0, 1, 2], [1, 0, 3], [0, 1, 4]]
            ),
            "manifold",
        ),
    ],
)
def test_mesh_loading_checks(tmp_path, make, message):
    path = tmp_path / "m.obj"
    make(path)
    with pytest.raises(ScenarioError, match=message) as e:
        Scenario.from_dict(_scene({"type": "mesh", "file": "m.obj"}), tmp_path, source="s.yaml")
    assert "\n" not in str(e.value) and "obstacles[0].file" in str(e.value)


@pytest.mark.parametrize(
    "raw, suffix, message",
    [
        (b"v\t0 0 0\nv\t1 0 0\nv 0 1 0\n", ".obj", "expected a mesh with faces in m, got 3 vertices and no faces"),
        (b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", ".off", "expected a mesh with faces in m, got 3 vertices and no faces"),
        (b"", ".off", "cannot read mesh m: the file is empty"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", ".obj", "cannot read mesh m: a face refers to vertex 4, the file has 3 vertices"),
        (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
         b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
         ".ply", "face 1 of m: expected vertex numbers 0 to 2, got 0, 1, 3"),  # PLY counts from 0
    ],
)  # fmt: skip
def test_mesh_files_without_usable_faces_say_what_they_hold(raw, suffix, message):
    from contarm.world._files import mesh_from_bytes

    with pytest.raises(ValueError) as e:
        mesh_from_bytes(raw, suffix, "m")
    assert str(e.value) == message


def test_mesh_units_warning_and_bad_suffix(tmp_path):
    m = _sphere_mesh(1, 30.0, (0.0, 0.0, 400.0))
    _write_mesh(tmp_path / "mm.stl", m.vertices, m.faces)
    with pytest.warns(UserWarning, match="scale: 0.001"):
        Scenario.from_dict(_scene({"type": "mesh", "file": "mm.stl"}), tmp_path)
    with pytest.raises(ScenarioError, match="expected a .stl"):
        Scenario.from_dict(_scene({"type": "mesh", "file": "mm.txt"}), tmp_path)


def test_mesh_missing_extra_message(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_trimesh(name, *a, **k):
        if name == "trimesh" or name.startswith("trimesh."):
            raise ImportError(name)
        return real(name, *a, **k)

    (tmp_path / "x.stl").write_text("solid x\nendsolid x\n")
    monkeypatch.setattr(builtins, "__import__", no_trimesh)
    with pytest.raises(ScenarioError, match=r"needs trimesh: pip install 'contarm\[mesh\]'"):
        Scenario.from_dict(_scene({"type": "mesh", "file": "x.stl"}), tmp_path)


def test_cli_bad_mesh_exits_2(tmp_path):
    import yaml

    (tmp_path / "s.yaml").write_text(yaml.safe_dump(_scene({"type": "mesh", "file": "nowhere.stl"})))
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "run", str(tmp_path / "s.yaml")], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "mesh file not found" in r.stderr
    pytest.importorskip("numba")
    r = subprocess.run(  # mesh scenes run on the compiled path
        [sys.executable, "-m", "contarm.cli", "run", "mesh-airway", "--backend", "numba", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["backend"] == "numba"


def test_scans_from_ply_pcd_xyz(tmp_path):
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.1, 0.1, (50, 3)) + [0, 0, 0.5]
    trimesh.PointCloud(pts).export(tmp_path / "scan.ply")
    np.savetxt(tmp_path / "scan.xyz", pts, fmt="%.17g")
    files = ["scan.ply", "scan.xyz"]
    try:
        from pypcd4 import PointCloud

        PointCloud.from_xyz_points(pts.astype(np.float32)).save(tmp_path / "scan.pcd")
        files.append("scan.pcd")
    except ImportError:
        pass
    for f in files:
        sc = Scenario.from_dict(_scene({"type": "points", "file": f}), tmp_path)
        got = sc.obstacles[0].points
        tol = 1e-6 if f.endswith(".pcd") else 1e-12  # .pcd stores float32 here
        np.testing.assert_allclose(got, pts, atol=tol, err_msg=f)
    assert "pcd" in " ".join(files), "pypcd4 missing: install contarm[mesh]"


# ----------------------------------------------------------------- tubes of varying radius


def _varying_tube():
    c = Tube.bend(radius=0.06).centerline
    return Tube(c, np.linspace(0.04, 0.07, len(c)))


def test_varying_tube_against_union_of_balls():
    T = _varying_tube()
    rng = np.random.default_rng(5)
    c = T.centerline
    x = c[rng.integers(0, len(c), 1500)] + rng.normal(0, 0.05, (1500, 3))
    d, n = T.distance(x)
    s = np.linspace(0, T.length, 20001)
    P, R = T.point_at(s), T.radius_at(s)
    g = np.min(np.linalg.norm(x[:, None] - P[None], axis=2) - R[None], axis=1)
    g_, k, s_un, *_ = T._envelope(x)
    L = np.sqrt(T._seg_len2)[k]
    beyond = ((k == 0) & (s_un < 0)) | ((k == len(c) - 2) & (s_un > L))
    np.testing.assert_allclose(d[~beyond], np.abs(g[~beyond]), atol=2e-7)  # the sampling's resolution
    # 1-Lipschitz, and n is its gradient
    y = x + rng.normal(0, 1e-3, x.shape)
    assert np.all(np.abs(T.distance(y)[0] - d) <= np.linalg.norm(y - x, axis=1) * (1 + 1e-9))
    h = 1e-7
    fd = np.stack([(T.distance(x + h * e)[0] - T.distance(x - h * e)[0]) / (2 * h) for e in np.eye(3)], 1)
    assert np.percentile(np.linalg.norm(fd - n, axis=1), 99) < 1e-6
    # the rings follow the radius
    ring_c = T.rings.reshape(-1, T.ring_points, 3)
    rad = np.linalg.norm(ring_c - ring_c.mean(axis=1, keepdims=True), axis=2)
    np.testing.assert_allclose(rad[0], 0.04, atol=1e-12)
    np.testing.assert_allclose(rad[-1], 0.07, atol=1e-9)


def test_varying_tube_reduces_to_constant():
    c = Tube.bend(radius=0.06).centerline
    rng = np.random.default_rng(6)
    x = c[rng.integers(0, len(c), 500)] + rng.normal(0, 0.05, (500, 3))
    const = Tube(c, 0.06).distance(x)
    almost = Tube(c, np.r_[0.06 + 1e-12, np.full(len(c) - 1, 0.06)])
    assert almost.varying
    np.testing.assert_allclose(almost.distance(x)[0], const[0], atol=1e-11)


def test_varying_tube_compiled_equal():
    pytest.importorskip("numba")
    from contarm._fast.obstacles import distance as obstacle_distance
    from contarm._fast.obstacles import pack_world

    T = _varying_tube()
    W = pack_world([T, Tube.bend(radius=0.06)], 0.05)
    rng = np.random.default_rng(7)
    x = T.centerline[rng.integers(0, len(T.centerline), 800)] + rng.normal(0, 0.05, (800, 3))
    for i, ob in enumerate((T, Tube.bend(radius=0.06))):
        d, n = np.empty(len(x)), np.empty((len(x), 3))
        obstacle_distance(W, i, x, 0.0, d, n)
        dn, nn = ob.distance(x)
        np.testing.assert_allclose(d, dn, rtol=0, atol=1e-15)
        np.testing.assert_allclose(n, nn, rtol=0, atol=1e-12)


def test_varying_tube_in_scenarios():
    c = [[0, 0, 0.45], [0, 0, 0.55], [0, 0, 0.65]]
    sc = Scenario.from_dict(_scene({"type": "tube", "centerline": c, "radius": [0.06, 0.05, 0.04]}))
    assert sc.obstacles[0].varying
    assert sc.to_dict()["obstacles"][0]["radius"] == [0.06, 0.05, 0.04]
    with pytest.raises(ScenarioError, match="one per centerline point"):
        Scenario.from_dict(_scene({"type": "tube", "centerline": c, "radius": [0.06, 0.05]}))
    with pytest.raises(ScenarioError, match="within the segment length"):
        Scenario.from_dict(_scene({"type": "tube", "centerline": c, "radius": [0.06, 0.2, 0.04]}))
    with pytest.raises(ScenarioError, match="obstacles"):
        Scenario.from_dict(_scene({"type": "tube", "centerline": c, "radius": [0.06, -0.05, 0.04]}))


# ----------------------------------------------------------------- the built-in scene, planner, pictures


def test_airway_data_made_by_the_script():
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_airway.py"), "--check"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_mesh_airway_listed_and_plans():
    from contarm import BUILTIN, example
    from contarm.planning import plan
    from contarm.scenarios import example_dict

    assert "mesh-airway" in BUILTIN  # what `contarm list` prints, with this description
    assert "triangle mesh" in example_dict("mesh-airway")["description"]
    sc = example("mesh-airway")
    M = sc.obstacles[0]
    assert isinstance(M, Mesh) and not M.signed and M.to_dict()["scale"] == 0.001
    # the first 5 of 16 targets here (the whole run: 16/16 in 449 steps, BENCHMARKS.md)
    sc.targets = sc.targets[:5]
    res = plan(sc)
    assert res.success, res.message
    s = res.summary()
    from contarm import _fast

    assert s["backend"] == ("numba" if _fast.available() else "numpy") and "backend_note" not in s
    json.dumps(s)


def test_planner_numba_backend_packs_meshes():
    pytest.importorskip("numba")
    from contarm._fast.obstacles import mesh as mesh_kind
    from contarm.planning import Planner

    m = _sphere_mesh(1, 0.02, (0.1, 0.0, 0.3))
    sc = Scenario.from_dict(_scene({"type": "points", "points": [[1, 1, 1]]}))
    sc.obstacles = [Mesh(m.vertices, m.faces), *sc.obstacles, Mesh(*_open_mesh_arrays())]
    P = Planner(sc, backend="numba")
    assert P.backend == "numba" and P.compiled_step
    np.testing.assert_array_equal(P.fast.W.kind, [mesh_kind.KIND, 0, mesh_kind.KIND])
    np.testing.assert_array_equal(P.fast.W.index, [0, 0, 1])
    np.testing.assert_array_equal(P.fast.W.mesh.signed, [True, False])


def _open_mesh_arrays():
    m = _open_mesh()
    return np.array(m.vertices), np.array(m.faces)


def _segments_near(m, rng, n):
    """Segments 0-4 cm long about a mesh, some crossing its surface, some along it."""
    lo, hi = m.bounds
    a = rng.uniform(lo - 0.02, hi + 0.02, (n, 3))
    b = a + rng.normal(0, 0.015, (n, 3)) * rng.choice([0.1, 1.0], (n, 1))
    # along the surface: from just off a vertex, tangentially
    k = rng.integers(0, len(m.vertices), n // 2)
    nrm = m.vertex_normals[k]
    t = np.cross(nrm, rng.normal(size=(n // 2, 3)))
    a[: n // 2] = m.vertices[k] + nrm * rng.uniform(0.0005, 0.01, (n // 2, 1))
    b[: n // 2] = a[: n // 2] + 0.02 * t / np.linalg.norm(t, axis=1, keepdims=True)
    return a, b


@pytest.mark.parametrize("make", [_sphere_mesh, _open_mesh])
def test_mesh_segment_bound_against_dense_sampling(make):
    """The clearance's bound over a straight segment (compiled chord_bounds) is never above the
    smallest distance along the segment (dense samples, each checked by brute force on a few), and
    equals it for an open surface and for a segment outside a watertight mesh."""
    pytest.importorskip("numba")
    from contarm._fast.mesh import mesh_segment_bound
    from contarm._fast.obstacles import mesh as mesh_kind
    from contarm._fast.obstacles import pack_world

    m = make()
    M = Mesh(m.vertices, m.faces)
    W = pack_world([M], 0.05)
    rng = np.random.default_rng(5)
    a, b = _segments_near(m, rng, 200)
    out = np.array([mesh_segment_bound(M.packed, *a[j], *b[j]) for j in range(len(a))])
    # the kind's chord bounds: that bound up to CHORD_MAX long, none (-inf) beyond
    cb = np.empty(len(a))
    mesh_kind.chord_bounds(W, 0, a, b, 0.0, cb)
    short = np.linalg.norm(b - a, axis=1) <= mesh_kind.CHORD_MAX
    assert 0 < short.sum() < len(a)
    np.testing.assert_array_equal(cb[short], out[short])
    assert np.all(cb[~short] == -np.inf)
    w = np.linspace(0.0, 1.0, 2001)
    exact = 0
    for j in range(len(a)):
        x = a[j] + w[:, None] * (b[j] - a[j])
        f = M.distance(x)[0]
        h = np.linalg.norm(b[j] - a[j]) / (len(w) - 1)
        assert out[j] <= f.min() + 1e-12, (j, out[j], f.min())
        if M.signed and f.min() <= 0:
            assert out[j] == -np.inf
            continue
        # the samples are within half a sample step of the segment's minimiser (1-Lipschitz)
        assert out[j] >= f.min() - 0.5 * h - 1e-12, (j, out[j], f.min())
        exact += 1
    assert exact > 100
    if j < 5:  # the distance samples themselves, against brute force
        np.testing.assert_allclose(np.abs(f[::200]), _brute_force(m, x[::200]), atol=1e-12)


def _lumen_scene(signed: bool):
    """The paper's arm in an open lumen (a cylinder about its rest axis) or beside a watertight sphere."""
    arm = Arm.paper()
    if signed:
        m = _sphere_mesh(3, 0.03, (0.062, 0.0, 0.3))
    else:
        m = trimesh.creation.cylinder(radius=0.06, segment=[[0.0, 0.0, -0.05], [0.0, 0.0, 0.6]], sections=64)
        m.update_faces(np.abs(m.face_normals[:, 2]) < 0.5)
        m.remove_unreferenced_vertices()
    return arm, np.array(m.vertices), np.array(m.faces)


@pytest.mark.parametrize("signed", [False, True])
def test_mesh_compiled_clearance_guarantee_against_dense_reference(signed):
    pytest.importorskip("numba")
    from contarm._fast.control import clearance as fast_clearance
    from contarm.planning import Planner

    arm, v, f = _lumen_scene(signed)
    M = Mesh(v, f)
    sc = Scenario.from_dict(_scene({"type": "points", "points": [[1, 1, 1]]}))
    sc.obstacles = [M]
    fb = Planner(sc, backend="numba").fast
    rng = np.random.default_rng(12)
    s = np.linspace(0, arm.n_sections, 60001)
    h = float(np.max(arm.rest_length + arm.extension[:, 1])) / 20000
    for i in range(10):
        q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.15, 0.15, 0.0]
        ref = float(M.distance(arm.position(q, s))[0].min())
        for hint in (np.full(1, -1.0), np.full(1, 1.5)):
            c = fast_clearance(q, 0.0, fb.A, fb.W, 64, hint)[0]
            assert ref - 0.5 * h - 1e-12 <= c <= ref + 5e-5, (i, c, ref)


def _twin_plans(sc, mode):
    """Plans of one mesh scene by the compiled path and by the numpy planner whose meshes run the
    numpy kernels."""
    import copy

    from contarm.planning import plan

    a_sc = copy.copy(sc)
    a_sc.sensing = {**sc.sensing, "mode": mode}
    b_sc = copy.copy(a_sc)
    b_sc.obstacles = [Mesh(o.vertices, o.faces, compiled=False) if isinstance(o, Mesh) else o for o in sc.obstacles]
    return plan(a_sc, backend="numba"), plan(b_sc, backend="numpy")


@pytest.mark.parametrize("mode", ["bands", "ideal"])
@pytest.mark.parametrize("signed", [False, True])
def test_mesh_trajectories_equal(signed, mode):
    """Whole plans in an open lumen and beside a watertight sphere, compiled and numpy, to 1e-9."""
    pytest.importorskip("numba")
    arm, v, f = _lumen_scene(signed)
    targets = [[0.02, 0.0, 0.5], [-0.03, 0.02, 0.45]] if signed else [[0.0, 0.03, 0.46], [0.02, -0.01, 0.44]]
    sc = Scenario.from_dict({**_scene({"type": "points", "points": [[1, 1, 1]]}), "targets": targets})
    sc.obstacles = [Mesh(v, f)]
    a, b = _twin_plans(sc, mode)
    assert a.summary()["backend"] == "numba" and b.summary()["backend"] == "numpy"
    assert a.steps == b.steps > 20 and a.success == b.success and a.restarts == b.restarts
    np.testing.assert_allclose(a.q, b.q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.clearance, b.clearance, atol=5e-5, rtol=0)
    np.testing.assert_array_equal(a.target, b.target)
    assert np.nanmin(a.clearance) < 0.05  # the mesh was within the sensors' range


def test_pictures_draw_meshes_and_tubes(tmp_path):
    pytest.importorskip("matplotlib")
    pytest.importorskip("plotly")
    from contarm.planning import plan
    from contarm.viz import animate_result, plot_result, write_html
    from contarm.viz._surfaces import decimate

    m = _sphere_mesh(2, 0.03, (0.1, 0.0, 0.3))
    sc = Scenario.from_dict(
        {
            **_scene({"type": "tube", "centerline": [[0, 0, 0.45], [0, 0, 0.6]], "radius": [0.06, 0.05]}),
            "targets": [[0.0, 0.0, 0.47]],
        }
    )
    sc.obstacles.append(Mesh(m.vertices, m.faces))
    res = plan(sc)
    plot_result(res, sc, tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 10000
    animate_result(res, sc, tmp_path / "a.gif", frames=2, fps=2)
    assert (tmp_path / "a.gif").stat().st_size > 1000
    write_html(res, sc, tmp_path / "v.html", frames=3)
    text = (tmp_path / "v.html").read_text()
    assert "mesh surface" in text and "tube wall (exact)" in text and '"type":"mesh3d"' in text
    big = trimesh.creation.icosphere(subdivisions=6)
    v, f = decimate(big.vertices, big.faces, 5000)
    assert 500 < len(f) <= 5000 and f.max() < len(v)


def test_varying_tube_compiled_sensing_and_clearance_equal():
    pytest.importorskip("numba")
    import contarm
    from contarm._fast.control import band_readings, ideal_detections
    from contarm._fast.control import clearance as fast_clearance
    from contarm.planning import Planner
    from contarm.sensing import BandSensing, IdealSensing
    from contarm.world._clearance import ACCURACY

    d = contarm.scenarios.example_dict("paper-tube")
    c = np.asarray(d["obstacles"][0]["centerline"])
    d["obstacles"][0]["radius"] = np.linspace(0.045, 0.07, len(c)).tolist()
    sc = Scenario.from_dict(d)
    obs = sc.obstacles
    fb, arm = Planner(sc, "numba").fast, sc.arm
    bands, ideal = BandSensing(arm), IdealSensing(0.05)
    rng = np.random.default_rng(8)
    seen = 0
    for _ in range(20):
        q = rng.uniform(arm.lower, arm.upper) * np.r_[np.ones(9), 0.3, 0.3, 0.5]
        assert (
            abs(fast_clearance(q, 0.0, fb.A, fb.W, 64, np.full(1, -1.0))[0] - clearance(arm, q, obs).value) <= ACCURACY
        )
        r_np = bands.readings(arm, q, 0.0, obs)
        np.testing.assert_allclose(band_readings(arm.transform(q, bands.s), 0.0, fb.W, fb.S), r_np, atol=1e-12)
        seen += np.isfinite(r_np).sum()
        det = ideal.sense(arm, q, 0.0, obs)
        s_nb, d_nb, u_nb, _, _ = ideal_detections(q, 0.0, fb.A, fb.W, fb.S._replace(samples_per_section=32, merge=0.02))
        np.testing.assert_allclose(s_nb, det.s, atol=1e-12)
        np.testing.assert_allclose(d_nb, det.distance, atol=1e-12)
        np.testing.assert_allclose(u_nb, det.direction, atol=1e-9)
    assert seen > 5  # the poses did see the rings


def _band_walk_frames(rng, centre, n, step, jumps):
    """Band frames (8 bands) moving along a random walk of ``step`` metres, turning a little per
    step, with ``jumps`` steps where every band jumps somewhere else near ``centre``."""
    from scipy.spatial.transform import Rotation

    p = centre + rng.normal(0, 0.02, (8, 3))
    R = Rotation.random(8, random_state=int(rng.integers(1 << 30)))
    jump_at = set(rng.choice(np.arange(1, n), jumps, replace=False).tolist())
    frames = []
    for k in range(n):
        if k in jump_at:
            p = centre + rng.normal(0, 0.02, (8, 3))
            R = Rotation.random(8, random_state=int(rng.integers(1 << 30)))
        else:
            p = p + rng.normal(0, step, (8, 3))
            R = Rotation.from_rotvec(rng.normal(0, 0.05, (8, 3))) * R
        T = np.tile(np.eye(4), (8, 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R.as_matrix(), p
        frames.append(T)
    return frames


@pytest.mark.parametrize("cap", [None, 30])
def test_mesh_band_reading_lists_equal_the_tree_walk(cap):
    """The compiled band readings keep, per band, the mesh leaf groups near its centre (a Verlet
    list with a skin) and read from it while the centre stays within the skin; they must give
    exactly the readings of a walk of every mesh's whole tree, whatever the motion: small steps and
    turns, jumps that outrun the lists, three meshes (a watertight one, read 0 from inside; an open
    one; a one-leaf tetrahedron), fields up to 0.9 pi (two sub-wedges), and a list capacity small
    enough to overflow (``cap``: then the bands fall back to the walk).  After a jump a band walks
    the trees once, and makes a list only when the next call is near.  Every tenth pose also
    against the numpy twin (which shares no code with either)."""
    pytest.importorskip("numba")
    from contarm._fast.mesh import mesh_sector_distances
    from contarm._fast.obstacles import mesh as mesh_kind
    from contarm._fast.obstacles import pack_world, read_bands

    ball, tube = _sphere_mesh(3, 0.03, (0.0, 0.0, 0.4)), _open_mesh()
    tet = 0.015 * np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) + [0.0, 0.025, 0.41]  # one leaf
    meshes = [Mesh(ball.vertices, ball.faces), Mesh(tube.vertices, tube.faces),
              Mesh(tet, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))]  # fmt: skip
    assert meshes[2].signed
    assert meshes[2].nleaf < mesh_kind.GROUP
    W = pack_world(meshes, 0.05)
    if cap is not None:
        nb = W.mesh.cand_leaf.shape[0]
        W = W._replace(mesh=W.mesh._replace(
            cand_mesh=np.zeros((nb, cap), dtype=np.int64), cand_leaf=np.zeros((nb, cap), dtype=np.int64),
            cand_d=np.zeros((nb, cap))))  # fmt: skip
    psi = 2 * np.pi * np.arange(8) / 8
    rng = np.random.default_rng(11)
    twin = [Mesh(m.vertices, m.faces, compiled=False) for m in meshes]
    listed = fresh = overflowed = walked = 0
    kinds = np.zeros(3, dtype=bool)  # seen: a reading, a band inside (0), a sensor seeing nothing
    for half in (np.pi / 8, 0.45 * np.pi, 0.9 * np.pi):
        for k, T in enumerate(_band_walk_frames(rng, np.array([0.0, 0.0, 0.4]), 100, 0.001, 5)):
            got = np.full((8, 8), np.inf)
            read_bands(W, T, 0.0, 0.05, psi, half, got)
            ref = np.full((8, 8), np.inf)
            p, R = np.ascontiguousarray(T[:, :3, 3]), np.ascontiguousarray(T[:, :3, :3])
            for m in meshes:
                mesh_sector_distances(m.packed, p, R, psi, half, 0.05, ref)
            for m in meshes:
                if m.signed:
                    ref[m.distance(p)[0] < 0] = 0.0
            np.testing.assert_array_equal(got, ref)
            kinds |= [bool(np.any(np.isfinite(ref) & (ref > 0))), bool(np.any(ref == 0)), bool(np.any(np.isinf(ref)))]
            if k % 10 == 0:
                tw = np.min([m.sector_distances(p, R, psi, half, max_distance=0.05) for m in twin], axis=0)
                assert np.array_equal(np.isfinite(tw), np.isfinite(got))
                np.testing.assert_allclose(got[np.isfinite(got)], tw[np.isfinite(tw)], rtol=0, atol=1e-15)
            listed += int(np.sum(W.mesh.cand_reach[:8] > 0))
            fresh += int(np.sum(np.all(W.mesh.cand_ref[:8] == p, axis=1)))
            overflowed += int(np.sum(W.mesh.cand_n[:8] == -2))  # a list would not fit: the walk
            walked += int(np.sum(W.mesh.cand_n[:8] == -1))  # after a jump: the walk, a list next time
    assert kinds.all()
    assert walked >= 8  # the first call, and after the jumps
    if cap is None:  # the lists were used, and made again now and then
        assert listed > 1500 and 0 < fresh < listed and overflowed == 0
    else:  # some bands near the surfaces outgrew the lists and walked the trees
        assert overflowed > 100 and listed > 100 and mesh_kind.LIST_CAP > cap, (overflowed, listed)


def test_mesh_band_readings_beyond_the_lists_sizes():
    """More bands than keep a list (they walk the trees) and more sensors than remember their
    last leaf (none is remembered): the same readings as the walk, over a short walk of poses."""
    pytest.importorskip("numba")
    from contarm._fast.mesh import mesh_sector_distances
    from contarm._fast.obstacles import mesh as mesh_kind
    from contarm._fast.obstacles import pack_world, read_bands

    ball = _sphere_mesh(2, 0.03, (0.0, 0.0, 0.4))
    M = Mesh(ball.vertices, ball.faces)
    W = pack_world([M], 0.05)
    nb, S = mesh_kind.LIST_BANDS + 5, mesh_kind.WIN + 2
    psi = 2 * np.pi * np.arange(S) / S
    half = np.pi / S
    rng = np.random.default_rng(3)
    p = np.array([0.0, 0.0, 0.4]) + rng.normal(0, 0.03, (nb, 3))
    for _ in range(6):
        p = p + rng.normal(0, 0.001, (nb, 3))
        T = np.tile(np.eye(4), (nb, 1, 1))
        T[:, :3, 3] = p
        got = np.full((nb, S), np.inf)
        read_bands(W, T, 0.0, 0.05, psi, half, got)
        ref = np.full((nb, S), np.inf)
        mesh_sector_distances(
            M.packed, np.ascontiguousarray(p), np.ascontiguousarray(T[:, :3, :3]), psi, half, 0.05, ref
        )
        ref[M.distance(p)[0] < 0] = 0.0
        np.testing.assert_array_equal(got, ref)
    assert np.isfinite(got).any()


def test_truncated_pcd_refused(tmp_path):
    """A .pcd whose data holds fewer points than its header's POINTS is refused, naming both."""
    pypcd4 = pytest.importorskip("pypcd4")
    pts = np.random.default_rng(6).uniform(-0.1, 0.1, (10, 3)).astype(np.float32)
    pypcd4.PointCloud.from_xyz_points(pts).save(tmp_path / "full.pcd")
    raw = (tmp_path / "full.pcd").read_bytes()
    (tmp_path / "cut.pcd").write_bytes(raw[:-12])  # one float32 point short
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict(_scene({"type": "points", "file": "cut.pcd"}), tmp_path)
    msg = str(e.value)
    assert "cut.pcd" in msg and "expected 10 points" in msg and "got 9" in msg, msg
    # cut inside a point, or more data than POINTS, or WIDTH x HEIGHT not POINTS: each named
    (tmp_path / "mid.pcd").write_bytes(raw[:-17])
    (tmp_path / "extra.pcd").write_bytes(raw + bytes(12))
    (tmp_path / "wh.pcd").write_bytes(raw.replace(b"WIDTH 10", b"WIDTH 5", 1))
    for f, words in [
        ("mid.pcd", "got 8 and 7 bytes (103 bytes of data, 12 per point): the file is truncated"),
        ("extra.pcd", "got 11 (132 bytes of data, 12 per point): more data than its POINTS"),
        ("wh.pcd", "got 5 x 1 against 10"),
    ]:
        with pytest.raises(ScenarioError) as e:
            Scenario.from_dict(_scene({"type": "points", "file": f}), tmp_path)
        assert f in str(e.value) and words in str(e.value), str(e.value)
    assert len(Scenario.from_dict(_scene({"type": "points", "file": "full.pcd"}), tmp_path).obstacles[0].points) == 10


def test_truncated_or_foreign_stl_refused_naming_the_counts():
    """A binary STL shorter than its header's triangle count says so (trimesh's reader had said
    only ``'vertices'``); an ASCII STL cut short, or a few bytes of text, are refused too."""
    from contarm.world._files import mesh_from_bytes

    tri = trimesh.creation.icosphere(1)
    raw = trimesh.exchange.stl.export_stl(tri)
    asc = trimesh.exchange.stl.export_stl_ascii(tri).encode()
    v, f = mesh_from_bytes(raw, ".stl", "ok.stl")
    assert len(f) == 80 and len(mesh_from_bytes(asc, ".stl", "ascii.stl")[1]) == 80
    assert len(mesh_from_bytes(b"\xef\xbb\xbf" + asc, ".stl", "bom.stl")[1]) == 80  # a BOM before "solid"
    for data, words in [
        (raw[:-30], "expected 80 triangles in x.stl (its header's count: 4084 bytes), got 4054 bytes (79 triangles"),
        (raw[:40], "expected an STL file in x.stl (84 bytes of header at least), got 40 bytes"),
        (asc[: len(asc) // 2], "cannot read mesh x.stl: no vertices found: not a valid STL file"),
    ]:
        with pytest.raises(ValueError, match=re.escape(words)):
            mesh_from_bytes(data, ".stl", "x.stl")
