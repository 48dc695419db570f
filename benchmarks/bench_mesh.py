"""Triangle-mesh obstacles (issue 12): load time and memory, distance, band readings, clearance.

Run:  python benchmarks/bench_mesh.py [--repeat 5] [--big 1000000]

Prints Markdown for BENCHMARKS.md.  Meshes are made here: the mesh-airway lumen of
scripts/make_airway.py swept with more vertices around and more rings along (10^5 triangles), and
a 10^6-triangle lumen written as a binary STL to a temporary folder and loaded the way a scenario
file loads it.  Poses are those of the mesh-airway plan.  Timings are medians of ``--repeat``
runs, compile time excluded (each kernel runs once first).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from numba import njit

import contarm
from contarm._fast.control import band_readings, step_bands_into
from contarm._fast.scratch import sizes
from contarm.sensing import BandSensing
from contarm.world import Mesh, clearance
from contarm.world._files import read_mesh

ROOT = Path(__file__).resolve().parents[1]


def med(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def airway_lumen(n_faces: int):
    """The mesh-airway lumen (metres) with about ``n_faces`` triangles."""
    spec = importlib.util.spec_from_file_location("make_airway", ROOT / "scripts" / "make_airway.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    c = mod.centerline_mm()
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    around = int(np.sqrt(n_faces / 2 * 2 * np.pi * 56 / s[-1]))
    rings = n_faces // (2 * around) + 1
    si = np.linspace(0, s[-1], rings)
    ci = np.stack([np.interp(si, s, c[:, k]) for k in range(3)], axis=1)
    mod.AROUND = around
    v, f = mod.lumen(ci, mod.radius_mm(ci))
    return v * 1e-3, f, mod


def mmm(fn, repeat, per=1):
    """min / median / max (us) of ``repeat`` timed calls of ``fn`` (after one untimed), per ``per``."""
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) / per * 1e6)
    return f"{min(ts):.0f} / {statistics.median(ts):.0f} / {max(ts):.0f}"


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_readings(Ts, W, S):
    """The band readings of every frame set ``Ts[k]`` in order, in one compiled loop."""
    acc = 0.0
    for k in range(Ts.shape[0]):
        acc += band_readings(Ts[k], 0.0, W, S)[0, 0]
    return acc


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_steps(Q, goal, A, W, S, C, AT, ST):
    """The control step of every pose ``Q[k]`` in order, as plan()'s compiled loop (run_inner)
    runs it: step_bands_into in buffers made once, no Python between steps."""
    nb, ns, dof = S.band_s.shape[0], S.psi.shape[0], Q.shape[1]
    nf, ni, nbo = sizes(dof, A.n, nb, ns, nb * ns, AT.centers.shape[0])
    fb, ib, bb = np.empty(nf), np.empty(ni, dtype=np.int64), np.zeros(nbo, dtype=np.bool_)
    rb, wb, xb = np.empty((nb, ns)), np.empty(nb * ns), np.empty(dof, dtype=np.bool_)
    qn, tip = np.empty(dof), np.empty(3)
    acc = 0.0
    for k in range(Q.shape[0]):
        step_bands_into(Q[k], 0.0, goal, A, W, S, C, AT, ST, fb, ib, bb, nb, ns, nb * ns, rb, wb, xb, qn, tip)
        acc += qn[0]
    return acc


def compiled_loop(sc, mesh, poses, repeat):
    """The mesh in the compiled per-step loop (contarm._fast): band readings, whole-body
    clearance and the whole step, per pose; then the mesh-airway plan with this mesh."""
    import copy

    from contarm._fast.control import clearance as fast_clearance
    from contarm._fast.control import step
    from contarm.planning import Planner

    s2 = copy.copy(sc)
    s2.obstacles = [mesh]
    P = Planner(s2, backend="numba")
    fb, arm = P.fast, s2.arm
    frames = [arm.transform(q, fb.S.band_s) for q in poses]
    goal = np.asarray(s2.targets[0], dtype=float)
    hint = np.full(1, -1.0)
    rep = max(7, repeat)
    print(f"\n#### In the compiled loop ({mesh.n_triangles} triangles; min / median / max over {rep} runs, "
          f"in-kernel calls, per pose over {len(poses)} poses)\n")  # fmt: skip
    print("| per step | us |")
    print("|---|---:|")
    print(f"| band readings ({len(fb.S.band_s)} bands x {len(fb.S.psi)} sensors), at poses far apart | "
          f"{mmm(lambda: [band_readings(T, 0.0, fb.W, fb.S) for T in frames], rep, len(poses))} |")  # fmt: skip
    print(f"| whole-body clearance (compiled branch and bound, mesh segment bounds) | "
          f"{mmm(lambda: [fast_clearance(q, 0.0, fb.A, fb.W, 64, hint) for q in poses], rep, len(poses))} |")  # fmt: skip
    print(f"| control step (sense + law; the clearance is not part of it), at poses far apart | "
          f"{mmm(lambda: [step(q, 0.0, goal, fb.A, fb.W, fb.S, fb.C, fb.AT, fb.ST) for q in poses], rep, len(poses))} |")  # fmt: skip
    walls = []
    for _ in range(rep):
        t0 = time.perf_counter()
        res = contarm.plan(s2, backend="numba")
        walls.append((time.perf_counter() - t0) / res.steps * 1e6)
    print(f"| mesh-airway plan with this mesh, per step ({res.steps} steps, {res.reached}/{len(s2.targets)} "
          f"targets, recorded clearance included) | {min(walls):.0f} / {statistics.median(walls):.0f} / "
          f"{max(walls):.0f} |")  # fmt: skip
    # along that plan, step after step: what the compiled loop pays (the band readings' candidate
    # lists carried from one step to the next; each run starts from the end of the previous one)
    traj = [arm.transform(q, fb.S.band_s) for q in res.q]
    print(f"| band readings, step after step along that plan ({len(traj)} steps) | "
          f"{mmm(lambda: [band_readings(T, 0.0, fb.W, fb.S) for T in traj], rep, len(traj))} |")  # fmt: skip
    print(f"| control step, step after step along that plan (`step()` called from Python) | "
          f"{mmm(lambda: [step(q, 0.0, goal, fb.A, fb.W, fb.S, fb.C, fb.AT, fb.ST) for q in res.q], rep, len(res.q))} |")  # fmt: skip
    Ts = np.ascontiguousarray(np.stack(traj))
    Q = np.ascontiguousarray(res.q)
    print(f"| band readings, step after step along that plan, in one compiled loop | "
          f"{mmm(lambda: loop_readings(Ts, fb.W, fb.S), rep, len(Ts))} |")  # fmt: skip
    print(f"| **control step as plan()'s compiled loop runs it** (sense + law + integration, no clearance), "
          f"step after step along that plan | "
          f"{mmm(lambda: loop_steps(Q, goal, fb.A, fb.W, fb.S, fb.C, fb.AT, fb.ST), rep, len(Q))} |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--big", type=int, default=1_000_000)
    a = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}; load average {os.getloadavg()}")  # fmt: skip

    # ---- the mesh-airway plan: poses to measure at
    sc = contarm.example("mesh-airway")
    t0 = time.perf_counter()
    res = contarm.plan(sc)
    t_plan = time.perf_counter() - t0
    print(f"\nmesh-airway plan ({sc.obstacles[0].n_triangles} triangles, {res.summary()['backend']} planner, "
          f"compiled mesh queries): {res.reached}/{len(sc.targets)} targets, {res.steps} steps, "
          f"{t_plan:.2f} s, {t_plan / res.steps * 1e3:.1f} ms per step, min clearance {res.min_clearance * 1e3:.2f} mm")  # fmt: skip
    arm = sc.arm
    poses = res.q[np.linspace(0, len(res.q) - 1, 12).astype(int)]

    # ---- 10^5 triangles: band readings per step, distance per point, clearance
    v, f, mod = airway_lumen(100_000)
    big_c = Mesh(v, f, compiled=True)
    big_n = Mesh(v, f, compiled=False)
    print(f"\n### A {len(f)}-triangle lumen (the airway, finer)\n")
    bs = BandSensing(arm, 7, 8, 0.05)
    frames = [arm.transform(q, bs.s) for q in poses]
    half = 0.5 * bs.fov

    def bands(mesh):
        for T in frames:
            mesh.sector_distances(T[:, :3, 3], T[:, :3, :3], bs.psi, half, max_distance=0.05)

    t_bc = med(lambda: bands(big_c), a.repeat) / len(frames)
    t_bn = med(lambda: bands(big_n), max(1, a.repeat // 2)) / len(frames)
    s = np.linspace(0, arm.n_sections, 193)
    pts = np.concatenate([arm.position(q, s) for q in poses])
    t_dc = med(lambda: big_c.distance(pts), a.repeat) / len(pts)
    t_dn = med(lambda: big_n.distance(pts), max(1, a.repeat // 2)) / len(pts)
    t_cl = med(lambda: [clearance(arm, q, [big_c]) for q in poses], a.repeat) / len(poses)
    print("| per step / per point | compiled kernel | numpy twin |")
    print("|---|---:|---:|")
    print(f"| band readings, 8 bands x 8 sensors (exact wedges) | {t_bc * 1e6:.0f} us | {t_bn * 1e3:.1f} ms |")
    print(f"| distance of one point | {t_dc * 1e6:.2f} us | {t_dn * 1e6:.1f} us |")
    print(f"| whole-body clearance (numpy branch and bound on compiled distances) | {t_cl * 1e3:.2f} ms | |")
    compiled_loop(sc, big_c, poses, a.repeat)

    # clearance against a reference: 200 001 points along the arm
    ref_s = np.linspace(0, arm.n_sections, 200_001)
    errs = []
    for q in poses:
        c = clearance(arm, q, [big_c]).value
        ref = float(big_c.distance(arm.position(q, ref_s))[0].min()) - arm.body_radius
        errs.append(c - ref)
    errs = np.array(errs)
    print(f"\nclearance minus the 200 001-point reference over {len(poses)} poses: "
          f"{errs.min() * 1e9:+.1f} .. {errs.max() * 1e9:+.1f} nm (guarantee: at most 50 um above the true minimum)")  # fmt: skip

    # ---- 10^6 triangles: load time and memory through the scenario loader
    v, f, mod = airway_lumen(a.big)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.stl"
        path.write_bytes(mod.stl_bytes(v * 1e3, f))
        size = path.stat().st_size
        t0 = time.perf_counter()
        vv, ff = read_mesh(path)
        t_read = time.perf_counter() - t0
        m = Mesh(vv * 1e-3, ff)
        t_load = time.perf_counter() - t0
        loads = []
        for _ in range(max(7, a.repeat)):  # min / median / max
            t0 = time.perf_counter()
            vv, ff = read_mesh(path)
            Mesh(vv * 1e-3, ff)
            loads.append(time.perf_counter() - t0)
        print(f"load a {len(ff)}-triangle STL, {len(loads)} runs: {min(loads):.2f} / "
              f"{statistics.median(loads):.2f} / {max(loads):.2f} s; load average {os.getloadavg()}")  # fmt: skip
        del m
        tracemalloc.start()  # a second load for the memory: tracemalloc slows numpy's allocations
        m = Mesh(read_mesh(path)[0] * 1e-3, ff)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        keep = sum(x.nbytes for x in (m.vertices, m.faces, m.tri, m.fn, m.en, m.vn, m.lo, m.hi, m.face_id))
        t0 = time.perf_counter()
        m.distance(pts[:1])
        t_first = time.perf_counter() - t0
        t_d = med(lambda: m.distance(pts), a.repeat) / len(pts)
        t_b = med(lambda: bands(m), a.repeat) / len(frames)
        # the mesh-airway plan with this mesh in place of the packaged one (the same lumen, finer)
        sc.obstacles = [m]
        t0 = time.perf_counter()
        big_res = contarm.plan(sc)
        t_big = time.perf_counter() - t0
    print(f"\n### A {len(ff)}-triangle STL ({size / 2**20:.0f} MiB)\n")
    print(
        f"- load (trimesh read {t_read:.2f} s + checks, pseudo-normals and BVH): **{t_load:.2f} s**; "
        f"peak memory while loading {peak / 2**20:.0f} MiB, kept {keep / 2**20:.0f} MiB"
    )
    print(
        f"- first query (packing for the kernels): {t_first:.2f} s; then {t_d * 1e6:.2f} us per point, "
        f"band readings {t_b * 1e6:.0f} us per step"
    )
    print(
        f"- mesh-airway planned with it: {big_res.reached}/{len(sc.targets)} targets, {big_res.steps} steps, "
        f"{t_big:.1f} s ({t_big / big_res.steps * 1e3:.0f} ms per step), min clearance {big_res.min_clearance * 1e3:.2f} mm"
    )


if __name__ == "__main__":
    main()
