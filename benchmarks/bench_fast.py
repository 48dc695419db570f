"""The compiled path (numba) side by side with its numpy twin, in one run.

Run:  python benchmarks/bench_fast.py [--repeat 7]

Prints Markdown tables for BENCHMARKS.md: medians of ``--repeat`` timed loops, compile time
excluded (every kernel is called once before timing).  "in-kernel" figures time a compiled loop
around the kernel (no Python call per iteration), "call" figures include the Python call.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
from numba import njit

import contarm
from contarm._fast import control as K
from contarm._fast.kinematics import kinematics as kin_kernel
from contarm.planning import Planner
from contarm.sensing import BandSensing, IdealSensing
from contarm.world import Points, clearance


def med(fn, n, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t0) / n)
    return statistics.median(ts)


@njit(cache=True)
def loop_step(q, t, goal, A, W, S, C, AT, ST, reps):
    acc = 0.0
    for _ in range(reps):
        acc += K.step(q, t, goal, A, W, S, C, AT, ST)[0][0]
    return acc


@njit(cache=True)
def loop_clear(q, t, A, W, reps):
    acc = 0.0
    for _ in range(reps):
        acc += K.clearance(q, t, A, W, 64)[0]
    return acc


@njit(cache=True)
def loop_kin(q, s, A, T, J, reps):
    for _ in range(reps):
        kin_kernel(q, s, A[0], A[1], A[2], A[3], A[4], A[5], T, J, True)
    return T[0, 0, 0]


@njit(cache=True)
def loop_bands(q, t, A, W, S, ST, reps):
    bs = S[1]
    T = np.empty((bs.shape[0], 4, 4))
    J = np.empty((0, 6, q.shape[0]))
    acc = 0.0
    for _ in range(reps):
        kin_kernel(q, bs, A[0], A[1], A[2], A[3], A[4], A[5], T, J, False)
        acc += K.band_detections(T, t, W, S, ST)[1].shape[0]
    return acc


@njit(cache=True)
def loop_ideal(q, t, A, W, S, reps):
    acc = 0.0
    for _ in range(reps):
        acc += K.ideal_detections(q, t, A, W, S)[1].shape[0]
    return acc


def in_kernel(loop, args, reps, repeat):
    loop(*args, 1)
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        loop(*args, reps)
        ts.append((time.perf_counter() - t0) / reps)
    return statistics.median(ts)


def cloud_scene(n_points: int, sections: int = 3, mode: str = "bands", seed: int = 0, shape: str = "surface"):
    """``n_points`` points on a wavy 0.6 m x 0.6 m surface 35 mm beside the resting arm (a scanned
    organ or wall: 1.9 mm spacing at 10^5 points), or (``shape="cylinder"``, a worst case) on a
    cylinder of radius 0.04 m around it, which puts a sixth of the points in every band's range."""
    rng = np.random.default_rng(seed)
    length = 0.45
    if shape == "cylinder":
        ang = rng.uniform(0, 2 * np.pi, n_points)
        z = rng.uniform(0, 0.6, n_points)
        pts = np.stack([0.04 * np.cos(ang), 0.04 * np.sin(ang), z], axis=1)
    else:
        y = rng.uniform(-0.3, 0.3, n_points)
        z = rng.uniform(0.0, 0.6, n_points)
        pts = np.stack([0.035 + 0.01 * np.sin(20 * y) * np.cos(15 * z), y, z], axis=1)
    d = contarm.scenarios.example_dict("paper-tube")
    d["arm"] = contarm.Arm(
        sections=sections,
        rest_length=length / sections,
        actuator_radius=0.0125 * 3 / sections,
        extension=(0.0, 0.06 * 3 / sections),
        base={"alpha": (-1.0, 1.0), "beta": (-1.0, 1.0), "z": (0.0, 0.6)},
    ).to_dict()
    d["sensing"]["mode"] = mode
    d["obstacles"] = []
    d["targets"] = [[0.0, 0.0, 0.5]]
    sc = contarm.Scenario.from_dict(d)
    sc.obstacles = [Points(pts)]
    return sc


def pose(arm, rng):
    q = np.zeros(arm.dof)
    q[: 3 * arm.n_sections] = rng.uniform(0, 0.3, 3 * arm.n_sections) * arm.upper[0]
    q[-1] = 0.05
    return q


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    r = ap.parse_args().repeat
    rng = np.random.default_rng(0)
    print(
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )
    print(f"Date: {time.strftime('%Y-%m-%d')}")
    print()
    rows = []

    tube = contarm.example("paper-tube")
    P = Planner(tube, "numba")
    Pn = Planner(tube, "numpy")
    fb = P.fast
    arm = tube.arm
    q = np.zeros(12)
    q[0], q[9:] = 0.01, [0.0, 0.05, 0.1]
    s8 = BandSensing(arm).s
    T8, J8 = np.empty((8, 4, 4)), np.empty((8, 6, 12))
    t_np = med(lambda: arm.kinematics(q, s8), 1000, r)
    t_call = med(lambda: kin_kernel(q, s8, *fb.A[:6], T8, J8, True), 20000, r)
    t_in = in_kernel(loop_kin, (q, s8, fb.A, T8, J8), 20000, r)
    rows.append(("position + Jacobian, 8 points (7 bands + tip)", t_np, t_call, t_in, "≤ 5 µs"))

    goal = np.asarray(tube.targets[3])
    t_np = med(lambda: Pn.step(q, 0.0, goal), 200, r)
    t_call = med(lambda: fb.step(q, 0.0, goal), 2000, r)
    t_in = in_kernel(loop_step, (q, 0.0, goal, fb.A, fb.W, fb.S, fb.C, fb.AT, fb.ST), 2000, r)
    rows.append(
        ("control step, paper-tube (bands vs wall rings, law, limits, integration)", t_np, t_call, t_in, "≤ 20 µs")
    )
    t_np = med(lambda: clearance(arm, q, tube.obstacles, 0.0), 100, r)
    t_call = med(lambda: fb.clearance(q, 0.0), 2000, r)
    t_in = in_kernel(loop_clear, (q, 0.0, fb.A, fb.W), 2000, r)
    rows.append(("whole-body clearance per pose, paper-tube", t_np, t_call, t_in, "-"))

    for mode, shape in (("bands", "surface"), ("ideal", "surface"), ("bands", "cylinder"), ("ideal", "cylinder")):
        sc = cloud_scene(100_000, mode=mode, shape=shape)
        Pc, Pcn = Planner(sc, "numba"), Planner(sc, "numpy")
        qc = pose(sc.arm, rng)
        model = BandSensing(sc.arm) if mode == "bands" else IdealSensing(0.05)
        t_np = med(lambda m=model, sc=sc, qc=qc: m.sense(sc.arm, qc, 0.0, sc.obstacles), 20, r)
        f = Pc.fast
        if mode == "bands":
            t_in = in_kernel(loop_bands, (qc, 0.0, f.A, f.W, f.S, f.ST), 500, r)
        else:
            t_in = in_kernel(loop_ideal, (qc, 0.0, f.A, f.W, f.S), 200, r)
        t_step = in_kernel(loop_step, (qc, 0.0, goal, f.A, f.W, f.S, f.C, f.AT, f.ST), 200, r)
        rows.append(
            (f"{mode} sensing, 10^5-point cloud, {shape} (sensing only / whole step)", t_np, t_in, t_step, "≤ 100 µs")
        )
        _ = Pcn

    print("| what | numpy | numba | numba | target |")
    print("|---|---|---|---|---|")
    print("| | per call | per call | in-kernel | |")
    for name, a, b, c, tgt in rows:
        print(f"| {name} | {a * 1e6:.1f} µs | {b * 1e6:.1f} µs | {c * 1e6:.1f} µs | {tgt} |")
    print()
    print("(for the 10^5-point rows the two numba columns are: sensing in-kernel, whole step in-kernel)")
    print()

    print("| whole run (contarm.plan) | numpy | numba | ratio | target |")
    print("|---|---|---|---|---|")
    for name in contarm.BUILTIN:
        sc = contarm.example(name)
        contarm.plan(sc, backend="numba")
        t_nb = med(lambda sc=sc: contarm.plan(sc, backend="numba"), 1, max(r, 5))
        t_np = med(lambda sc=sc: contarm.plan(sc, backend="numpy"), 1, 3)
        print(f"| `{name}` | {t_np * 1e3:.0f} ms | {t_nb * 1e3:.1f} ms | {t_np / t_nb:.0f}× | ≤ 50 ms |")
    print()

    print("| obstacle points | numba step, bands (in-kernel) | numba step, ideal (in-kernel) |")
    print("|---|---|---|")
    for n in (100, 1000, 10_000, 100_000):
        out = []
        for mode in ("bands", "ideal"):
            sc = cloud_scene(n, mode=mode)
            f = Planner(sc, "numba").fast
            qc = pose(sc.arm, np.random.default_rng(1))
            out.append(in_kernel(loop_step, (qc, 0.0, goal, f.A, f.W, f.S, f.C, f.AT, f.ST), 300, r))
        print(f"| {n:,} | {out[0] * 1e6:.1f} µs | {out[1] * 1e6:.1f} µs |")
    print()
    print("| sections N | dof | kinematics, 8 points (in-kernel) | step, 10^3-point cloud, bands (in-kernel) |")
    print("|---|---|---|---|")
    for n in (3, 6, 9, 12):
        sc = cloud_scene(1000, sections=n)
        f = Planner(sc, "numba").fast
        qc = pose(sc.arm, np.random.default_rng(2))
        T8, J8 = np.empty((8, 4, 4)), np.empty((8, 6, sc.arm.dof))
        s8n = BandSensing(sc.arm).s
        tk = in_kernel(loop_kin, (qc, s8n, f.A, T8, J8), 5000, r)
        ts = in_kernel(loop_step, (qc, 0.0, np.array([0.0, 0.0, 0.5]), f.A, f.W, f.S, f.C, f.AT, f.ST), 500, r)
        print(f"| {n} | {sc.arm.dof} | {tk * 1e6:.1f} µs | {ts * 1e6:.1f} µs |")


if __name__ == "__main__":
    main()
