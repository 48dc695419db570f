"""The control law alone, for a real arm: joint values and measured sensor readings in, joint
velocities out (SPEC section 3).

:func:`contarm.plan` is a loop of (simulated sensors -> :meth:`Controller.step` -> integration);
on a real arm the readings come from the arm's own sensors and the integration is the arm's.

Readings (band sensing): an array ``(bands [+ tip band], sensors_per_band)`` of distances in
metres, one row per band in the order of :attr:`Controller.band_s` (the tip band last), one
column per sensor; sensor ``j`` looks along ``cos(psi_j) X + sin(psi_j) Y`` of the band's frame
``arm.transform(q, s)``, ``psi_j = 2 pi j / sensors_per_band``.  A sensor detects when its reading
is at most ``sensing.range``; ``inf``, NaN (a dropout) or a value beyond the range is "nothing in
range".  The band poses come from ``q``.  Ideal sensing takes the detections themselves:
``(s (k,), distance (k,), direction (k, 3)[, velocity (k, 3)])`` (the direction unit, away from
the obstacle).  What happens on dropouts, stuck sensors, noise and late ticks is in
docs/controller.md.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..sensing import Detections, alpha_n, alpha_o, band_arc_parameters

#: detections an ideal-mode compiled step holds before its buffers are grown
IDEAL_CAPACITY = 64


class _EntryPoint:
    """A compiled kernel called through its compiled entry point once it has run: numba's
    dispatcher types every argument on every call (~2-3 us here, most of it the two structrefs)
    before it finds the same compiled function; the entry point unboxes the arguments directly.
    Only for arguments whose types never change (the controller passes a float, an int and its
    own records); any other call goes through the dispatcher."""

    __slots__ = ("disp", "fn")

    def __init__(self, disp) -> None:
        self.disp, self.fn = disp, None

    def __call__(self, *args):
        if self.fn is not None:
            return self.fn(*args)
        out = self.disp(*args)
        from numba import typeof

        try:
            self.fn = self.disp.overloads[tuple(typeof(a) for a in args)].entry_point
        except (KeyError, ValueError, TypeError):  # (not found: stay with the dispatcher)
            self.fn = self.disp
        return out


class Controller:
    """The reactive control law of :func:`contarm.plan` for one arm and its settings.

    Parameters
    ----------
    arm : Arm
    sensing, controller, planning : dict, optional
        The ``sensing:``, ``controller:`` and ``planning:`` blocks of a scenario file (SPEC
        section 4), validated the same way; missing keys take their defaults.  The step uses no
        planning setting (global planning is :func:`contarm.plan`'s), they are validated and kept.
    attractors : list of dict, optional
        The ``attractors:`` block.
    backend : {"auto", "numba", "numpy"}
        The compiled kernels of :func:`contarm.plan` (numba, the default when it imports; its
        first call compiles them, or loads them from the disk cache), or the numpy twin.

    Attributes
    ----------
    band_s : ndarray, shape (bands [+ 1],)
        Arc parameters of the bands, the tip band last (band sensing; empty for ideal).
    readings_shape : tuple
        ``(len(band_s), sensors_per_band)``.
    dt : float
        The nominal control period (s) over which the joint limits are held.
    """

    def __init__(self, arm, sensing=None, controller=None, planning=None, attractors=None, backend="auto"):
        from ..scenarios import Scenario

        d: dict[str, Any] = {
            "name": "controller",
            "arm": arm.to_dict(),
            "sensing": dict(sensing or {}),
            "controller": dict(controller or {}),
            "targets": [arm.position(arm.start, float(arm.n_sections)).tolist()],
        }
        if planning:
            d["planning"] = dict(planning)
        if attractors:
            d["attractors"] = list(attractors)
        sc = replace(Scenario.from_dict(d), arm=arm)
        self._setup(sc, backend)

    @classmethod
    def from_scenario(cls, sc, backend: str = "auto") -> Controller:
        """The controller of a scenario: its arm, sensing, controller and planning settings and
        attractors (its obstacles and targets are not the controller's)."""
        self = cls.__new__(cls)
        self._setup(sc, backend)
        return self

    @classmethod
    def _of_planner(cls, planner) -> Controller:
        """The numpy controller inside a :class:`Planner`: its sensing state and law are the planner's."""
        self = cls.__new__(cls)
        self._setup(planner.sc, "numpy", law=planner)
        return self

    # ------------------------------------------------------------------ set-up
    def _setup(self, sc, backend: str, law=None) -> None:
        from ..scenarios import PLANNING_DEFAULTS, Scenario
        from ._planner import Planner, default_weights, joint_speed_limits

        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"Expected backend in ('auto', 'numba', 'numpy'), got {backend!r}")
        self.arm = arm = sc.arm
        self.sensing, self.controller = dict(sc.sensing), dict(sc.controller)
        self.planning = dict(getattr(sc, "planning", None) or PLANNING_DEFAULTS)
        s, c = self.sensing, self.controller
        self.mode = s["mode"]
        self.dof, self.dt = arm.dof, float(c["dt"])
        self.range = float(s["range"])
        self._n = float(arm.n_sections)
        if self.mode == "bands":
            self.band_s = band_arc_parameters(arm, s["bands"], s["tip_band"])
            self.readings_shape = (len(self.band_s), int(s["sensors_per_band"]))
        else:
            self.band_s = np.zeros(0)
            self.readings_shape = None
        if law is None:
            # the law alone: no obstacles (the readings are the world), no secant rows (they need
            # the obstacles' geometry), no global planning
            core = Scenario(
                arm=arm, targets=np.zeros((0, 3)), obstacles=[], attractors=list(sc.attractors),
                sensing={**s, "second_order": False}, controller=c, planning={**PLANNING_DEFAULTS, "mode": "reactive"},
                name=sc.name,
            )  # fmt: skip
            law = Planner(core, backend="numpy")
        self._law = law
        self._bands = law.sensing if self.mode == "bands" else None
        self._fast = None
        from .. import _fast

        if backend == "numba" and not _fast.available():
            raise ValueError("Expected numba for backend 'numba' (pip install 'contarm[fast]'), but it does not import")
        if backend != "numpy" and _fast.available():
            from .._fast import FastBackend

            core = replace(sc, obstacles=[], sensing={**s, "second_order": False})  # (see above)
            w = default_weights(arm) if c["weights"] is None else np.asarray(c["weights"], dtype=float)
            self._fast = FastBackend(core, 1.0 / w, joint_speed_limits(arm, c["max_joint_speed"]))
            cap = self.readings_shape[0] * self.readings_shape[1] if self.mode == "bands" else IDEAL_CAPACITY
            self._outputs(cap)
            from .._fast.control import py_control_bands, py_control_ideal

            self._k_bands, self._k_ideal = _EntryPoint(py_control_bands), _EntryPoint(py_control_ideal)
        self.backend = "numba" if self._fast is not None else "numpy"
        self._last: dict[str, Any] | None = {}  # None: the compiled step's results are in the buffers

    def _outputs(self, cap: int) -> None:
        from .._fast.records import make_outputs

        nb, ns = self.readings_shape if self.mode == "bands" else (0, 0)
        na = len(self._fast.AT.centers)
        self._O, arrays = make_outputs(self.dof, self.arm.n_sections, nb, ns, cap, na)
        self._qd, self._sat, self._info, self._s, self._d, self._u, self._w = arrays[:7]
        self._q_in, self._goal_in, self._r_in, self._s_in, self._d_in, self._u_in, self._v_in = arrays[7:]
        self._cap = cap

    def reset(self) -> None:
        """Forget the state kept between steps (the band sensors' previous readings, from which
        approach speeds are estimated): call it before a new session."""
        if self._fast is not None:
            self._fast.reset()
        if self._bands is not None:
            self._bands.reset()

    # ------------------------------------------------------------------ the step
    def step(self, q, readings, target, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """Joint velocities for pose ``q`` given the sensors' ``readings`` at time ``t`` (s).

        Parameters
        ----------
        q : array-like, shape (dof,)
            Joint values (SPEC section 2 order).
        readings : array-like, shape :attr:`readings_shape`, or detections, or None
            Band sensing: the distances (m) each sensor measures, ``inf``/NaN where nothing is in
            range (see the module docstring).  Ideal sensing: ``(s, distance, direction[,
            velocity])`` or a :class:`contarm.sensing.Detections`.  ``None``: nothing sensed.
        target : array-like, shape (3,)
            Where the tip should go (m).
        t : float
            The time of the readings (s); approach speeds are estimated from successive calls.
        out : ndarray, shape (dof,), optional
            Written in place and returned (no allocation at all on the compiled path).

        Returns
        -------
        qdot : ndarray, shape (dof,)
            Joint velocities (per second); ``q + qdot * dt`` stays within the joint limits.
            :attr:`diagnostics` describes the step.
        """
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.shape != (self.dof,):
            raise ValueError(f"Expected q of shape ({self.dof},), got {q.shape}")
        goal = np.ascontiguousarray(target, dtype=np.float64)
        if goal.shape != (3,):
            raise ValueError(f"Expected target of shape (3,), got {goal.shape}")
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"Expected a finite t, got {t}")
        fast = self._fast is not None
        if self.mode == "bands" and fast:  # the hot path: the finiteness of q and target checked in the kernel
            # (the inputs are copied into the kernel's own buffers: the call passes no array)
            if readings is None:
                self._r_in[...] = np.inf
            else:
                self._r_in[...] = self._readings(readings)
            self._q_in[...] = q
            self._goal_in[...] = goal
            if self._k_bands(t, self._fast.B, self._O):
                self._not_finite(q, goal)
            self._last = None
            if out is not None:
                out[:] = self._qd
                return out
            return self._qd.copy()
        if not (math.isfinite(q.sum()) and math.isfinite(goal.sum())):
            self._not_finite(q, goal)
        if self.mode == "bands":
            r = self._readings(readings)
            det = Detections.empty()
            if r is not None and self.controller["avoidance"]:
                T = self.arm.transform(q, self.band_s)
                det = self._bands.detect(r, T, t)
        else:
            det = self._detections(readings)
            if fast:
                k = len(det)
                if k > self._cap:
                    self._outputs(2 * k)
                self._q_in[...] = q
                self._goal_in[...] = goal
                self._s_in[:k], self._d_in[:k] = det.s, det.distance
                self._u_in[:k], self._v_in[:k] = det.direction, det.velocity
                self._k_ideal(t, k, self._fast.B, self._O)
                self._last = None
                if out is not None:
                    out[:] = self._qd
                    return out
                return self._qd.copy()
        qd, nsat = self._law.control(q, t, goal, det)
        last = self._law.last
        self._last = {"qd": qd, "det": det, "nsat": nsat, "saturated": last["saturated"].copy(),
                      "residual": float(np.linalg.norm(last["J_e"] @ qd - last["v_e"]))}  # fmt: skip
        if out is not None:
            out[:] = qd
            return out
        return qd

    @staticmethod
    def _not_finite(q, goal):
        raise ValueError(f"Expected finite q and target, got q={q.tolist()}, target={goal.tolist()}")

    def _readings(self, readings):
        if readings is None:
            return None
        r = np.ascontiguousarray(readings, dtype=np.float64)
        if r.shape != self.readings_shape:
            nb, ns = self.readings_shape
            tip = " incl. the tip band" if self.sensing["tip_band"] else ""
            raise ValueError(f"Expected readings of shape ({nb}, {ns}) ({nb} bands{tip} x {ns} sensors), got {r.shape}")
        return r

    def _detections(self, readings) -> Detections:
        if readings is None:
            return Detections.empty()
        if isinstance(readings, Detections):
            parts = (readings.s, readings.distance, readings.direction, readings.velocity)
        else:
            parts = tuple(readings)
            if len(parts) not in (3, 4):
                raise ValueError(f"Expected detections (s, distance, direction[, velocity]), got {len(parts)} arrays")
        s = np.ascontiguousarray(parts[0], dtype=np.float64).reshape(-1)
        k = len(s)
        d = np.ascontiguousarray(parts[1], dtype=np.float64)
        u = np.ascontiguousarray(parts[2], dtype=np.float64)
        v = np.zeros((k, 3)) if len(parts) == 3 else np.ascontiguousarray(parts[3], dtype=np.float64)
        if d.shape != (k,) or u.shape != (k, 3) or v.shape != (k, 3):
            raise ValueError(
                f"Expected detections s ({k},), distance ({k},), direction ({k}, 3), velocity ({k}, 3), got "
                f"{s.shape}, {d.shape}, {u.shape}, {v.shape}"
            )
        if k and (not np.all(np.isfinite(d)) or not np.all(np.isfinite(u)) or s.min() < 0 or s.max() > self._n):
            raise ValueError(f"Expected finite detections with s in [0, {self.arm.n_sections}], got s={s.tolist()}, "
                             f"distance={d.tolist()}")  # fmt: skip
        return Detections(s, d, u, v, np.full(k, -1, dtype=np.int64))

    # ------------------------------------------------------------------ diagnostics
    @property
    def diagnostics(self) -> dict[str, Any]:
        """The last step: ``detections`` (k), ``s (k,)``, ``distance (k,)``, ``direction (k, 3)``,
        ``weight (k,)`` (alpha_n, eq. 8: the task's weight; 0 for an inactive detection),
        ``repel_speed (k,)`` (alpha_o repel_speed, eq. 9, m/s), ``at_tip (k,)`` bool (acting
        through the tip's velocity damper), ``active`` (body tasks with a weight > 0),
        ``saturated (dof,)`` bool (joints held at a limit), ``n_saturated`` and ``tip_residual``
        (``|J_e qdot - v_e|``, m/s: how far the tip task is from being met; > 0 when limits or
        the damping take from it)."""
        c = self.controller
        rc, rng = c["critical_distance"], self.range
        if self._last:
            det = self._last["det"]
            s, d, u = det.s, det.distance, det.direction
            sat, residual = self._last["saturated"], self._last["residual"]
        elif self._last is None:
            k = int(self._info[0])
            s, d, u = self._s[:k].copy(), self._d[:k].copy(), self._u[:k].copy()
            sat, residual = self._sat.copy(), float(self._info[3])
        else:
            return {}
        w = alpha_n(d, rc, rng)
        at_tip = s >= self._n - 1e-9
        return {
            "detections": len(s),
            "s": s,
            "distance": d,
            "direction": u,
            "weight": w,
            "repel_speed": alpha_o(d, rc, c["repel_gain"]) * c["repel_speed"],
            "at_tip": at_tip,
            "active": int(np.sum((w > 0) & ~at_tip)),
            "saturated": sat,
            "n_saturated": int(np.sum(sat)),
            "tip_residual": residual,
        }
