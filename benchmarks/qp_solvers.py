"""Which dense QP solver for the NEO-style ``qp`` law (issue 11): solve time and failures.

The QPs are the ones the law would pose along real runs: the poses of the obstacle-free and
avoiding trajectories of the paper tube and of seeded scenes of the ``spheres`` and ``cloud``
families, with the detections of ideal sensing at each pose.  Per pose, in ``x = qdot``
(the slack ``delta = v_e - J_e qdot`` eliminated):

    minimise   1/2 x^T (W + mu J_e^T J_e) x - mu v_e^T J_e x
    subject to -(u_k^T J_k) x <= xi (d_k - d_s) / (d_i - d_s)      (one damper per detection)
               (lower - q)/dt <= x <= (upper - q)/dt                 (the joint box over a step)

Each solver is called through ``qpsolvers`` and, for daqp, also directly.  Prints min / median /
p99 per call (µs), failures, and the largest difference from the reference (``quadprog``).

Run: ``python benchmarks/qp_solvers.py [--poses 300]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def collect(n_poses: int):
    import contarm
    from contarm.evaluation import generate
    from contarm.planning._planner import default_weights
    from contarm.scenarios import Scenario
    from contarm.sensing import IdealSensing

    scenes = [contarm.example("paper-tube")]
    for fam in ("spheres", "cloud"):
        for seed in range(2):
            scenes.append(Scenario.from_dict(generate(fam, seed)))
    out = []
    for sc in scenes:
        res = contarm.plan(sc)
        arm, c = sc.arm, sc.controller
        W = default_weights(arm)
        sense = IdealSensing(sc.sensing["range"])
        idx = np.linspace(0, len(res.q) - 1, max(2, n_poses // len(scenes))).astype(int)
        for i in idx:
            q, t = res.q[i], res.t[i]
            det = sense.sense(arm, q, t, sc.obstacles)
            goal = sc.targets[min(int(res.target[i]), len(sc.targets) - 1)]
            s = np.concatenate([[float(arm.n_sections)], det.s])
            T, J6 = arm.kinematics(q, s)
            Je, pe = J6[0, :3], T[0, :3, 3]
            ve = c["tip_gain"] * (goal - pe)
            sp = np.linalg.norm(ve)
            if sp > c["max_tip_speed"]:
                ve *= c["max_tip_speed"] / sp
            D = np.einsum("ki,kij->kj", det.direction, J6[1:, :3]) if len(det) else np.zeros((0, arm.dof))
            out.append((W, Je, ve, D, det.distance.copy(), q, arm.lower, arm.upper, c["dt"]))
    return out


def pose_qp(item, mu=100.0, xi=1.0, d_i=0.05, d_s=0.005):
    W, Je, ve, D, d, q, lo, hi, dt = item
    H = np.diag(W) + mu * Je.T @ Je
    f = -mu * Je.T @ ve
    G = -D
    h = xi * (d - d_s) / (d_i - d_s)
    return H, f, G, h, (lo - q) / dt, (hi - q) / dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    import qpsolvers

    qps = [pose_qp(it) for it in collect(args.poses)]
    rows = np.array([len(h) for _, _, _, h, _, _ in qps])
    print(f"{len(qps)} QPs, {qps[0][0].shape[0]} variables, damper rows min/median/max "
          f"{rows.min()}/{int(np.median(rows))}/{rows.max()}")  # fmt: skip
    ref = [qpsolvers.solve_qp(H, f, G, h, lb=lb, ub=ub, solver="quadprog") for H, f, G, h, lb, ub in qps]

    def direct_daqp(H, f, G, h, lb, ub):
        import daqp

        A = np.ascontiguousarray(G) if len(h) else np.zeros((0, len(f)))
        bu = np.concatenate([ub, h])
        bl = np.concatenate([lb, np.full(len(h), -1e30)])
        x, _, flag, _ = daqp.solve(H, f, A, bu, bl, np.zeros(len(bu), dtype=np.intc))
        return x if flag == 1 else None

    solvers = {name: (lambda H, f, G, h, lb, ub, name=name: qpsolvers.solve_qp(H, f, G, h, lb=lb, ub=ub, solver=name))
               for name in qpsolvers.available_solvers}  # fmt: skip
    solvers["daqp (direct)"] = direct_daqp
    print(f"{'solver':16s} {'min µs':>8s} {'median':>8s} {'p99':>8s} {'fail':>5s} {'max |dx|':>10s}")
    for name, fn in solvers.items():
        times, fails, err = [], 0, 0.0
        for k, qp in enumerate(qps):
            best = np.inf
            x = None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                x = fn(*qp)
                best = min(best, time.perf_counter() - t0)
            times.append(best)
            if x is None or not np.all(np.isfinite(x)):
                fails += 1
            elif ref[k] is not None:
                err = max(err, float(np.max(np.abs(x - ref[k]))))
        t = np.array(times) * 1e6
        print(f"{name:16s} {t.min():8.1f} {np.median(t):8.1f} {np.percentile(t, 99):8.1f} {fails:5d} {err:10.2e}")


if __name__ == "__main__":
    main()
