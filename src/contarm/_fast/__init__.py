"""The compiled hot path (numba): kinematics, geometry, sensing, clearance and the control step.

Optional: installed with the ``fast`` extra.  :func:`available` says whether numba imports; the
planner then uses :class:`FastBackend` by default.  Every kernel has a plain-numpy twin in the
readable modules (``contarm.kinematics``, ``contarm.world``, ``contarm.sensing``,
``contarm.planning``) and the tests hold the two equal.

Layout: :mod:`.kinematics` (the arm record and its kernels), :mod:`.obstacles` (the world record,
one module per obstacle kind), :mod:`.records` (sensing, controller, attractors, run state),
:mod:`.laws` (the task-priority laws and the joint-limit saturation, allocation-free),
:mod:`.scratch` (the control step's buffers, carved from three flat arrays), :mod:`.qp` (the qp
law through daqp), :mod:`.control` (sensing, clearance, the step and the per-target loop),
:mod:`.warm` (the compile cache: is it warm, warming it in the background).

A trap when editing the kernels: numba's disk cache keys each function on its own file only, so
after editing a kernel in one module (say ``obstacles/tube.py``) the cached callers in another
(``control.py``) still hold the old code inlined.  Clear the cache (the ``*.nbi``/``*.nbc`` files
under ``_fast/__pycache__`` and ``_fast/obstacles/__pycache__``, or a new ``NUMBA_CACHE_DIR``)
before testing or measuring an edit.
"""

from __future__ import annotations

import os

import numpy as np

# numba colours its error messages with colorama when that is installed (another package's
# dependency), and colorama's exit handler then writes ESC[0m to the terminal after every contarm
# command that loaded the kernels (`contarm list` too): numba's own switch turns it off
os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")


def available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


class FastBackend:
    """The compiled twin of the planner's per-step work for one scenario.

    Attributes (the records the kernels take): ``A`` the arm (:class:`.kinematics.PackedArm`),
    ``W`` the world (:class:`.obstacles.World`), ``S`` :class:`.records.Sensing`, ``C``
    :class:`.records.Controller`, ``AT`` :class:`.records.Attractors`, ``ST`` :class:`.records.State`;
    ``B`` all of them in one :class:`.records.Bundle` (a numba structref), which is what the methods
    pass to the compiled entry points (one pointer to unbox per call).
    """

    name = "numba"

    def __init__(self, scenario, winv: np.ndarray, vmax: np.ndarray | None = None) -> None:
        from .kinematics import pack_arm
        from .obstacles import pack_world
        from .records import pack_attractors, pack_controller, pack_sensing

        arm, s, c = scenario.arm, scenario.sensing, scenario.controller
        self.pa = self.A = pack_arm(arm)
        self.W = pack_world(scenario.obstacles, float(s["range"]))
        if s["mode"] == "bands":
            from ..sensing import band_arc_parameters

            band_s = band_arc_parameters(arm, s["bands"], s["tip_band"])
        else:
            band_s = np.zeros(1)
        self.S = pack_sensing(s, band_s)
        vmax = np.full(arm.dof, np.inf) if vmax is None else vmax
        self.C = pack_controller(c, winv, float(s["range"]), vmax)
        self.AT = pack_attractors(scenario.attractors)
        self._nb, self._ns = len(band_s), int(s["sensors_per_band"])
        from .records import make_bundle, new_state

        self.ST = new_state(self._nb, self._ns)
        self.B = make_bundle(self.A, self.W, self.S, self.C, self.AT, self.ST)
        self._tip_s = np.array([float(arm.n_sections)])
        self._T1 = np.empty((1, 4, 4))
        self._J0 = np.empty((0, 6, arm.dof))
        self._hint = np.full(1, -1.0)  # the warm start of clearance() calls from Python

    def reset(self) -> None:
        """Forget the state carried between steps (band readings, clearance warm start)."""
        for a in self.ST:
            a[...] = 0
        self.ST.clear_s[0] = -1.0

    def tip(self, q) -> np.ndarray:
        from .control import py_tip

        py_tip(np.ascontiguousarray(q, dtype=np.float64), self.B, self._tip_s, self._T1, self._J0)
        return self._T1[0, :3, 3].copy()

    def step(self, q, t, goal):
        """One control step: ``(q_new, n_active, n_saturated)``."""
        from .control import py_step

        return py_step(np.ascontiguousarray(q, dtype=np.float64), float(t),
                       np.ascontiguousarray(goal, dtype=np.float64), self.B)  # fmt: skip

    def clearance(self, q, t) -> float:
        """Whole-body clearance of pose ``q`` at time ``t`` (m), within 0.05 mm of the true value."""
        from .control import py_clearance

        return py_clearance(np.ascontiguousarray(q, dtype=np.float64), float(t), self.B, self._hint)

    def clearance_many(self, Q, t) -> np.ndarray:
        """:meth:`clearance` of every row of ``Q (k, dof)`` at time ``t``: ``(k,)``."""
        from .control import py_clearance_many

        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64)
        out = np.empty(len(Q))
        py_clearance_many(Q, float(t), self.B, self._hint, out)
        return out

    def run_inner(self, q, t, target, detour, hist, hs, steps_k, best, resume, K, R, limit, guard=-np.inf):
        from .control import py_run_inner

        has = detour is not None
        d = np.zeros(3) if detour is None else np.ascontiguousarray(detour, dtype=np.float64)
        code, q, t, has, steps_k = py_run_inner(
            q, float(t), np.ascontiguousarray(target, dtype=np.float64), d, has, hist, hs, int(steps_k), best,
            bool(resume), self.B, K, R, int(limit), float(guard),
        )  # fmt: skip
        return int(code), q, float(t), (d if has else None), int(steps_k)
