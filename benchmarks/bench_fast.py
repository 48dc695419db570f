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


def stats(fn, n, repeat):
    """(min, median, max) seconds per call of ``fn`` over ``repeat`` timed loops of ``n`` calls."""
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t0) / n)
    return min(ts), statistics.median(ts), max(ts)


def med(fn, n, repeat):
    return stats(fn, n, repeat)[1]


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_step(q, t, goal, B, reps):
    acc = 0.0
    for _ in range(reps):
        acc += K.step(q, t, goal, B.A, B.W, B.S, B.C, B.AT, B.ST)[0][0]
    return acc


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_clear_traj(Q, T, B, hint, reps):
    """The clearance of every pose of a trajectory in order (warm-started as plan() runs it)."""
    acc = 0.0
    for _ in range(reps):
        hint[0] = -1.0
        for k in range(Q.shape[0]):
            acc += K.clearance(Q[k], T[k], B.A, B.W, 64, hint)[0]
    return acc


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_kin(q, s, B, T, J, reps):
    for _ in range(reps):
        kin_kernel(q, s, B.A, T, J, True)
    return T[0, 0, 0]


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_bands(q, t, B, reps):
    bs = B.S.band_s
    T = np.empty((bs.shape[0], 4, 4))
    J = np.empty((0, 6, q.shape[0]))
    acc = 0.0
    for _ in range(reps):
        kin_kernel(q, bs, B.A, T, J, False)
        acc += K.band_detections(T, t, B.W, B.S, B.ST)[1].shape[0]
    return acc


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_ideal(q, t, B, reps):
    acc = 0.0
    for _ in range(reps):
        acc += K.ideal_detections(q, t, B.A, B.W, B.S)[1].shape[0]
    return acc


def in_kernel(loop, args, reps, repeat):
    loop(*args, 1)
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        loop(*args, reps)
        ts.append((time.perf_counter() - t0) / reps)
    return min(ts), statistics.median(ts), max(ts)


def us(x):
    return " / ".join(f"{v * 1e6:.1f}" for v in x) + " µs"


def ms(x):
    return " / ".join(f"{v * 1e3:.1f}" for v in x) + " ms"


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


def whole_runs(r) -> list[str]:
    """The whole-run table, measured first in the process (before the 10^5-point clouds are built;
    on this shared VM the same plan's time per step varies by up to 1.7x from minute to minute,
    whatever ran before it in the process, so compare figures within one run)."""
    lines = []
    lines.append("| whole run (contarm.plan) | numpy | numba | per step, numba | numpy step / numba step |")
    lines.append("|---|---|---|---|---|")
    for name in contarm.BUILTIN:
        sc = contarm.example(name)
        res = contarm.plan(sc, backend="numba")
        t_nb = stats(lambda sc=sc: contarm.plan(sc, backend="numba"), 1, max(r, 7))
        t_np = stats(lambda sc=sc: contarm.plan(sc, backend="numpy"), 1, 3)
        per = tuple(x / res.steps for x in t_nb)
        pn = Planner(sc, "numpy")
        qs = res.q[:: max(1, res.steps // 40)]
        goal = np.asarray(sc.targets[0])
        t_ctl = stats(lambda pn=pn, qs=qs, goal=goal: [pn.step(qq, 0.0, goal) for qq in qs], 1, r)
        t_ctl = tuple(x / len(qs) for x in t_ctl)
        lines.append(
            f"| `{name}` ({res.steps} steps) | {ms(t_np)} | {ms(t_nb)} | {us(per)} | "
            f"{t_ctl[1] / per[1]:.0f}× (numpy control step {us(t_ctl)}) |"
        )
    lines.append("")

    return lines


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    r = ap.parse_args().repeat
    rng = np.random.default_rng(0)
    print(
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )
    print(f"Date: {time.strftime('%Y-%m-%d %H:%M')}, load average {os.getloadavg()[0]:.1f}")
    print("Every cell: min / median / max over the timed loops.")
    print()
    rows = []
    runs = whole_runs(r)

    tube = contarm.example("paper-tube")
    P = Planner(tube, "numba")
    Pn = Planner(tube, "numpy")
    fb = P.fast
    arm = tube.arm
    q = np.zeros(12)
    q[0], q[9:] = 0.01, [0.0, 0.05, 0.1]
    s8 = BandSensing(arm).s
    T8, J8 = np.empty((8, 4, 4)), np.empty((8, 6, 12))
    t_np = stats(lambda: arm.kinematics(q, s8), 1000, r)
    t_in = in_kernel(loop_kin, (q, s8, fb.B, T8, J8), 20000, r)
    rows.append(("position + Jacobian, 8 points (7 bands + tip)", t_np, None, t_in))

    res = contarm.plan(tube)
    Q, TT = np.ascontiguousarray(res.q), np.ascontiguousarray(res.t)
    goal = np.asarray(tube.targets[3])
    t_np = stats(lambda: Pn.step(q, 0.0, goal), 200, r)
    t_call = stats(lambda: fb.step(q, 0.0, goal), 2000, r)
    t_in = in_kernel(loop_step, (q, 0.0, goal, fb.B), 2000, r)
    rows.append(("control step, paper-tube (bands vs wall rings, law, limits, integration)", t_np, t_call, t_in))
    sub = Q[::8]
    t_np = stats(lambda: [clearance(arm, qq, tube.obstacles, 0.0) for qq in sub[:8]], 1, r)
    t_np = tuple(x / 8 for x in t_np)
    hint = np.full(1, -1.0)
    t_call = stats(lambda: fb.clearance(q, 0.0), 2000, r)
    t_in = in_kernel(loop_clear_traj, (Q, TT, fb.B, hint), 5, r)
    t_in = tuple(x / len(Q) for x in t_in)
    rows.append(("whole-body clearance per pose, paper-tube (along its trajectory, warm start)", t_np, t_call, t_in))

    for mode, shape in (("bands", "surface"), ("ideal", "surface"), ("bands", "cylinder"), ("ideal", "cylinder")):
        sc = cloud_scene(100_000, mode=mode, shape=shape)
        Pc = Planner(sc, "numba")
        qc = pose(sc.arm, rng)
        model = BandSensing(sc.arm) if mode == "bands" else IdealSensing(0.05)
        t_np = stats(lambda m=model, sc=sc, qc=qc: m.sense(sc.arm, qc, 0.0, sc.obstacles), 5, r)
        f = Pc.fast
        if mode == "bands":
            t_in = in_kernel(loop_bands, (qc, 0.0, f.B), 500, r)
        else:
            t_in = in_kernel(loop_ideal, (qc, 0.0, f.B), 200, r)
        t_step = in_kernel(loop_step, (qc, 0.0, goal, f.B), 200, r)
        rows.append((f"{mode} sensing, 10^5-point cloud, {shape} (sensing only / whole step)", t_np, t_in, t_step))

    print("| what | numpy, per call | numba, per call | numba, in-kernel |")
    print("|---|---|---|---|")
    for name, a, b, c in rows:
        print(f"| {name} | {us(a)} | {'-' if b is None else us(b)} | {us(c)} |")
    print()
    print("(for the 10^5-point rows the two numba columns are: sensing in-kernel, whole step in-kernel)")
    print()
    print("\n".join(runs))

    print("| obstacle points | numba step, bands (in-kernel) | numba step, ideal (in-kernel) |")
    print("|---|---|---|")
    for n in (100, 1000, 10_000, 100_000):
        out = []
        for mode in ("bands", "ideal"):
            sc = cloud_scene(n, mode=mode)
            f = Planner(sc, "numba").fast
            qc = pose(sc.arm, np.random.default_rng(1))
            out.append(in_kernel(loop_step, (qc, 0.0, goal, f.B), 300, r))
        print(f"| {n:,} | {us(out[0])} | {us(out[1])} |")
    print()


if __name__ == "__main__":
    main()
