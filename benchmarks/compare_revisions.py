"""The hot kernels of two revisions side by side: run this script once per revision, alternating,
with ``PYTHONPATH=<worktree of the other revision>/src`` for the other one (each tree keeps its own
numba cache).  It uses only kernels both revisions have (``bench_fast``'s scenes and loops, the
clearance as ``plan()``'s compiled loop runs it) and prints, min / median / max of the timed loops:

* the whole-body clearance per pose along the paper-tube plan (``clearance_into``, buffers made
  once, warm-started from the previous pose: as ``run_inner`` records it);
* the paper-tube control step;
* ideal sensing and the whole control step (ideal), and band sensing, against the 10^5-point
  surface and cylinder of ``bench_fast.cloud_scene`` at three poses.

    python benchmarks/compare_revisions.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from numba import njit

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_fast as bf  # noqa: E402

import contarm  # noqa: E402
from contarm._fast import control as K  # noqa: E402
from contarm.planning import Planner  # noqa: E402


@njit(cache=False)  # (cached, a loop would keep the kernels it inlined after they change)
def loop_clear_into(Q, T, B, hint, reps):
    """The clearance of every pose of a trajectory in order, in buffers made once (as run_inner)."""
    CW = K.new_clear_work(B.A.n, 3 * (B.A.n * 16 + 1) + 16)
    acc = 0.0
    for _ in range(reps):
        hint[0] = -1.0
        for k in range(Q.shape[0]):
            v, _s, _k, need = K.clearance_into(Q[k], T[k], B.A, B.W, hint, CW)
            if need > 0:  # (the buffers were too small: nothing was done, the time would be wrong)
                raise ValueError("clearance buffers too small")
            acc += v
    return acc


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    r = ap.parse_args().repeat
    print(f"{contarm.__file__}  {time.strftime('%H:%M:%S')}  load {os.getloadavg()[0]:.1f}", flush=True)
    tube = contarm.example("paper-tube")
    fb = Planner(tube, "numba").fast
    res = contarm.plan(tube)
    Q, TT = np.ascontiguousarray(res.q), np.ascontiguousarray(res.t)
    hint = np.full(1, -1.0)
    t = bf.in_kernel(loop_clear_into, (Q, TT, fb.B, hint), 5, r)
    print("paper-tube clearance per pose (as run_inner):", bf.us(tuple(x / len(Q) for x in t)), flush=True)
    q = np.zeros(12)
    q[0], q[9:] = 0.01, [0.0, 0.05, 0.1]
    goal = np.asarray(tube.targets[3])
    print("paper-tube control step:", bf.us(bf.in_kernel(bf.loop_step, (q, 0.0, goal, fb.B), 2000, r)), flush=True)
    goal = np.array([0.0, 0.0, 0.5])
    for shape in ("surface", "cylinder"):
        fi = Planner(bf.cloud_scene(100_000, mode="ideal", shape=shape), "numba").fast
        fbd = Planner(bf.cloud_scene(100_000, mode="bands", shape=shape), "numba").fast
        for seed in range(3):
            qc = bf.pose(bf.cloud_scene(10, shape=shape).arm, np.random.default_rng(seed))
            a = bf.in_kernel(bf.loop_ideal, (qc, 0.0, fi.B), 100, r)
            b = bf.in_kernel(bf.loop_step, (qc, 0.0, goal, fi.B), 100, r)
            c = bf.in_kernel(bf.loop_bands, (qc, 0.0, fbd.B), 200, r)
            print(f"10^5 {shape}, pose {seed}: ideal sensing {bf.us(a)} | ideal step {bf.us(b)} | band sensing {bf.us(c)}",
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
