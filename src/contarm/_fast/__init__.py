"""The compiled hot path (numba): kinematics, geometry, sensing, clearance and the control step.

Optional: installed with the ``fast`` extra.  :func:`available` says whether numba imports; the
planner then uses :class:`FastBackend` by default.  Every kernel has a plain-numpy twin in the
readable modules (``contarm.kinematics``, ``contarm.world``, ``contarm.sensing``,
``contarm.planning``) and the tests hold the two equal.
"""

from __future__ import annotations

import numpy as np


def available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


class FastBackend:
    """The compiled twin of the planner's per-step work for one scenario."""

    name = "numba"

    def __init__(self, scenario, winv: np.ndarray) -> None:
        from .kinematics import pack_arm
        from .world import pack_world

        arm, s, c = scenario.arm, scenario.sensing, scenario.controller
        pa = pack_arm(arm)
        self.pa = pa
        self.A = pa.kernel_args
        self.W = pack_world(scenario.obstacles, float(s["range"]))
        if s["mode"] == "bands":
            from ..sensing import band_arc_parameters

            band_s = band_arc_parameters(arm, s["bands"], s["tip_band"])
        else:
            band_s = np.zeros(1)
        nsens = int(s["sensors_per_band"])
        psi = 2 * np.pi * np.arange(nsens) / nsens
        fov = 2 * np.pi / nsens if s["fov"] is None else float(s["fov"])
        self.S = (
            0 if s["mode"] == "bands" else 1,
            np.ascontiguousarray(band_s, dtype=np.float64),
            psi,
            fov,
            float(s["range"]),
            bool(s["estimate_velocity"]),
            int(s["samples_per_section"]),
            float(s["merge"]),
        )
        law = {"paper": 0, "chiaverini": 1, "distance": 2, "qp": 2}[c["law"]]  # qp: the step runs in Python
        self.C = (
            law,
            float(c["critical_distance"]),
            float(c["repel_gain"]),
            float(c["repel_speed"]),
            bool(c["obstacle_velocity"]),
            float(c["tip_gain"]),
            float(c["max_tip_speed"]),
            float(c["dt"]),
            np.ascontiguousarray(winv, dtype=np.float64),
            float(c["damping"]),
            int(c["clearance_samples"]),
            bool(c["avoidance"]),
            float(c["tolerance"]),
            float(c["stall_progress"]),
            int(c["max_steps_per_target"]),
            float(c["damper_gain"]),
            float(s["range"]) if c["damper_start"] is None else float(c["damper_start"]),
            float(c["collision_distance"]) if c["tip_damper_stop"] is None else float(c["tip_damper_stop"]),
        )
        att = scenario.attractors
        self.AT = (
            np.array([a.center for a in att], dtype=np.float64).reshape(-1, 3),
            np.array([a.radius for a in att], dtype=np.float64),
            np.array([a.gain for a in att], dtype=np.float64),
            np.array([a.max_speed for a in att], dtype=np.float64),
        )
        self._nb, self._ns = len(band_s), nsens
        self.reset()
        self._tip_s = np.array([float(arm.n_sections)])
        self._T1 = np.empty((1, 4, 4))
        self._J0 = np.empty((0, 6, arm.dof))

    def reset(self) -> None:
        nb, ns = self._nb, self._ns
        self.ST = (
            np.zeros(2),
            np.zeros((nb, 3)),
            np.zeros(nb, dtype=np.int64),
            np.zeros((nb, ns, 3)),
            np.zeros((nb, ns)),
            np.zeros((nb, ns)),
        )

    def tip(self, q) -> np.ndarray:
        from .kinematics import kinematics

        A = self.A
        kinematics(q, self._tip_s, A[0], A[1], A[2], A[3], A[4], A[5], self._T1, self._J0, False)
        return self._T1[0, :3, 3].copy()

    def step(self, q, t, goal):
        from .control import step

        return step(
            q, float(t), np.ascontiguousarray(goal, dtype=np.float64), self.A, self.W, self.S, self.C, self.AT, self.ST
        )

    def clearance(self, q, t) -> float:
        from .control import clearance

        return float(clearance(q, float(t), self.A, self.W, self.C[10])[0])

    def run_inner(self, q, t, target, detour, hist, hs, steps_k, best, resume, K, R, limit):
        from .control import run_inner

        has = detour is not None
        d = np.zeros(3) if detour is None else np.ascontiguousarray(detour, dtype=np.float64)
        code, q, t, has, steps_k = run_inner(
            q, float(t), np.ascontiguousarray(target, dtype=np.float64), d, has, hist, hs, int(steps_k), best,
            bool(resume), self.A, self.W, self.S, self.C, self.AT, self.ST, K, R, int(limit),
        )  # fmt: skip
        return int(code), q, float(t), (d if has else None), int(steps_k)
