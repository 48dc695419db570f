"""Multisection continuum arm on a floating base (paper eqs. 1-3, SPEC section 2).

Array layout:

* ``q`` -- ``(dof,)``: ``[l1_1, l1_2, l1_3, ..., lN_3, <base joints present>]``
  with the base joints in the order ``alpha, beta, z``;
* ``s`` -- arc parameters in ``[0, N]``, scalar or ``(m,)``; section ``i``
  (1-based) holds ``s in [i-1, i]`` with ``xi = s - (i-1)``;
* transforms ``(m, 4, 4)``, positions ``(m, 3)``, position Jacobians
  ``(m, 3, dof)``, full Jacobians ``(m, 6, dof)`` with rows ``[v; w]``
  (``w`` the angular velocity in the world frame).  A scalar ``s`` drops
  the leading axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._checks import check_arc, check_vector
from ._section import curve_parameter_gradients, curve_parameters, section_transform, terms_for

BASE_JOINTS = ("alpha", "beta", "z")
MODELS = ("exact", "modal")
#: Default truncation order of the modal model: the highest power of the
#: bending angle kept.  Chosen from the error table in docs/kinematics.md: it
#: keeps the position error of the paper's arm below 1e-9 m up to the largest
#: bend its limits allow (3.2 rad per section).
DEFAULT_MODAL_ORDER = 20

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class _Eval:
    T: FloatArray  # (m, 4, 4)
    J: FloatArray | None  # (m, 6, dof)


#: how far an offset may be from a rigid transform (|R R^T - I| and the last row, per entry): a
#: rotation written with 6 decimals (0.866025) is 7e-7 from orthonormal
RIGID_TOLERANCE = 1e-5


def _rigid_inverse(T: FloatArray) -> FloatArray:
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _vee_antisym(M: FloatArray) -> FloatArray:
    """The vector of the antisymmetric part of ``(..., 3, 3)`` matrices."""
    return 0.5 * np.stack(
        (M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]), axis=-1
    )


def _rot_x(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _drot_x(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[0.0, 0, 0], [0, -s, -c], [0, c, -s]])


def _drot_y(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[-s, 0, c], [0, 0.0, 0], [-c, 0, -s]])


def _as_per_section(value, n: int, name: str, width: int | None = None) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    shape = (n,) if width is None else (n, width)
    if width is None and arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif width is not None and arr.shape == (width,):
        arr = np.tile(arr, (n, 1))
    if arr.shape != shape:
        raise ValueError(f"Expected {name} as one value or one per section {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Expected finite values in {name}, got {arr.tolist()}")
    return arr


class Arm:
    """A multisection continuum arm of three-actuator sections on a floating base.

    Parameters
    ----------
    sections : int
        Number of sections ``N >= 1``.
    rest_length : float or array-like, shape (N,)
        ``L0`` per section (m).
    actuator_radius : float or array-like, shape (N,)
        ``r``: distance of the actuators from the neutral axis (m).
    extension : array-like, shape (2,) or (N, 2)
        ``[lower, upper]`` range of every actuator variable of a section (m).
    base : dict, optional
        Floating-base joints present, any subset of ``alpha, beta, z`` mapped
        to their ``[lower, upper]`` limits (rad, rad, m).  Absent joints are
        held at 0.  ``T_b = Trans(0, 0, z) Rx(alpha) Ry(beta)``.
    offsets : array-like, shape (N-1, 4, 4), optional
        Rigid joint offsets (eq. 2's ``T_k``): ``offsets[k]`` sits between the
        tip of section ``k+1`` and the base of section ``k+2``.  Default
        identity.  The point at an integer ``s = k`` is the base of section
        ``k+1``, after the offset.
    model : {"exact", "modal"}
        Section model: the closed form, or Godage's truncated mode-shape series.
    modal_order : int
        Highest power of the bending angle kept by the modal model (even).
    body_radius : float
        Radius of the arm's body (m), subtracted from distances for clearance.
    start : array-like, shape (dof,), optional
        Initial joint vector; default zeros clipped into the limits.

    Notes
    -----
    The paper does not give the actuator radius; ``r = 0.0125 m`` is this
    project's default (:meth:`paper`).
    """

    def __init__(
        self,
        sections: int = 3,
        rest_length=0.15,
        actuator_radius=0.0125,
        extension=(0.0, 0.06),
        base: dict[str, Any] | None = None,
        offsets=None,
        model: str = "exact",
        modal_order: int = DEFAULT_MODAL_ORDER,
        body_radius: float = 0.0,
        start=None,
    ) -> None:
        if isinstance(sections, bool) or not isinstance(sections, (int, np.integer)) or sections < 1:
            raise ValueError(f"Expected sections as an integer >= 1, got {sections!r}")
        n = int(sections)
        self.n_sections = n
        self.rest_length = _as_per_section(rest_length, n, "rest_length")
        self.actuator_radius = _as_per_section(actuator_radius, n, "actuator_radius")
        self.extension = _as_per_section(extension, n, "extension", width=2)
        if np.any(self.rest_length <= 0):
            raise ValueError(f"Expected rest_length > 0, got {self.rest_length.tolist()}")
        if np.any(self.actuator_radius <= 0):
            raise ValueError(f"Expected actuator_radius > 0, got {self.actuator_radius.tolist()}")
        if np.any(self.extension[:, 0] > self.extension[:, 1]):
            raise ValueError(f"Expected extension lower <= upper, got {self.extension.tolist()}")
        if np.any(self.rest_length + self.extension[:, 0] <= 0):
            raise ValueError("Expected rest_length + extension lower > 0 (actuators of positive length)")
        if model not in MODELS:
            raise ValueError(f"Expected model in {MODELS}, got {model!r}")
        if (
            isinstance(modal_order, bool)
            or not isinstance(modal_order, (int, np.integer))
            or modal_order < 0
            or modal_order % 2
        ):
            raise ValueError(f"Expected modal_order as an even integer >= 0, got {modal_order!r}")
        self.model = model
        self.modal_order = int(modal_order)
        self.body_radius = float(body_radius)
        if not np.isfinite(self.body_radius) or self.body_radius < 0:
            raise ValueError(f"Expected body_radius >= 0, got {body_radius!r}")

        base = dict(base or {})
        unknown = set(base) - set(BASE_JOINTS)
        if unknown:
            raise ValueError(f"Expected base joints among {BASE_JOINTS}, got {sorted(unknown)}")
        self.base_joints = tuple(j for j in BASE_JOINTS if j in base)
        self.base_limits = {}
        for j in self.base_joints:
            lim = np.asarray(base[j], dtype=float)
            if lim.shape != (2,) or not np.all(np.isfinite(lim)) or lim[0] > lim[1]:
                raise ValueError(f"Expected base.{j} as [lower, upper] with lower <= upper, got {base[j]!r}")
            self.base_limits[j] = (float(lim[0]), float(lim[1]))

        if offsets is None:
            self.offsets = np.tile(np.eye(4), (max(n - 1, 0), 1, 1))
            self._has_offsets = False
        else:
            try:
                off = np.asarray(offsets, dtype=float)
            except (TypeError, ValueError) as e:
                got = "lists of uneven lengths" if "inhomogeneous" in str(e) else "values that are not numbers"
                raise ValueError(f"offsets: expected {n - 1} 4 x 4 transforms of numbers, got {got}") from None
            if off.size == 0 and n == 1:
                off = off.reshape(0, 4, 4)  # (a one-section arm has none: [] is its only value)
            if off.shape != (n - 1, 4, 4):
                raise ValueError(
                    f"offsets: expected {n - 1} 4 x 4 transforms (one per joint between sections), got shape {off.shape}"
                )
            bad = np.argwhere(~np.isfinite(off))
            if len(bad):
                i, r, c = (int(x) for x in bad[0])
                raise ValueError(f"offsets[{i}][{r}][{c}]: expected a finite number, got {off[i, r, c]}")
            for i, T in enumerate(off):  # a rigid motion: R orthonormal with det +1, last row 0 0 0 1
                R = T[:3, :3]
                err = float(np.max(np.abs(R @ R.T - np.eye(3))))
                if err > RIGID_TOLERANCE:
                    got = f"a rotation part with max |R R^T - I| = {err:.3g}"
                elif np.linalg.det(R) < 0:
                    got = "a reflection (det R = -1)"
                elif np.max(np.abs(T[3] - [0, 0, 0, 1])) > RIGID_TOLERANCE:
                    got = f"last row [{', '.join(f'{x:g}' for x in T[3])}]"
                else:
                    continue
                raise ValueError(
                    f"offsets[{i}]: expected a rigid homogeneous transform (R orthonormal with det +1 and last row "
                    f"[0, 0, 0, 1], each to {RIGID_TOLERANCE:g}), got {got}"
                )
            self.offsets = off
            self._has_offsets = True

        self._terms = terms_for(model, self.modal_order)
        self._grad = curve_parameter_gradients(self.actuator_radius)  # (N, 3, 3)
        self.start = (
            self.clip(np.zeros(self.dof)) if start is None else self.clip(check_vector(start, self.dof, "start"))
        )
        if start is not None and not np.array_equal(self.start, np.asarray(start, dtype=float)):
            raise ValueError("Expected start inside the joint limits, got a value outside them")

    # ------------------------------------------------------------------ basics
    @classmethod
    def paper(cls, model: str = "exact", **overrides) -> Arm:
        """The arm of the paper's Table I (N = 3, L0 = 0.15 m, l in [0, 0.06] m,
        base alpha, beta in [-pi/3, pi/3] rad, z in [0, 0.6] m) with r = 0.0125 m."""
        kw: dict[str, Any] = dict(
            sections=3,
            rest_length=0.15,
            actuator_radius=0.0125,
            extension=(0.0, 0.06),
            base={"alpha": (-np.pi / 3, np.pi / 3), "beta": (-np.pi / 3, np.pi / 3), "z": (0.0, 0.6)},
            model=model,
        )
        kw.update(overrides)
        return cls(**kw)

    @property
    def dof(self) -> int:
        return 3 * self.n_sections + len(self.base_joints)

    @property
    def joint_names(self) -> list[str]:
        names = [f"l{i + 1}_{j + 1}" for i in range(self.n_sections) for j in range(3)]
        return names + list(self.base_joints)

    @property
    def lower(self) -> FloatArray:
        lo = np.repeat(self.extension[:, 0], 3)
        return np.concatenate([lo, [self.base_limits[j][0] for j in self.base_joints]])

    @property
    def upper(self) -> FloatArray:
        hi = np.repeat(self.extension[:, 1], 3)
        return np.concatenate([hi, [self.base_limits[j][1] for j in self.base_joints]])

    def clip(self, q) -> FloatArray:
        """``q`` clipped into the joint limits."""
        q = check_vector(q, self.dof, "q")
        return np.clip(q, self.lower, self.upper)

    def within_limits(self, q, tol: float = 0.0) -> bool:
        q = check_vector(q, self.dof, "q")
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def rest_arc(self) -> FloatArray:
        """Cumulative neutral-axis length at the section joins of the resting arm, shape (N+1,)."""
        return np.concatenate([[0.0], np.cumsum(self.rest_length)])

    def section_shapes(self, q) -> FloatArray:
        """Per section ``(L, phi, theta)``: length (m), subtended angle and bending-plane angle (rad).
        ``theta`` is 0 for a straight section (it is undefined there)."""
        q = check_vector(q, self.dof, "q")
        L, a, b = curve_parameters(q[: 3 * self.n_sections].reshape(-1, 3), self.rest_length, self.actuator_radius)
        phi = np.hypot(a, b)
        theta = np.where(phi > 0, np.arctan2(b, a), 0.0)
        return np.stack([L, phi, theta], axis=1)

    # --------------------------------------------------------------- dict form
    def to_dict(self) -> dict[str, Any]:
        """The ``arm:`` block of a scenario file (SPEC section 4)."""

        def compact(arr):
            arr = np.asarray(arr)
            return arr[0].tolist() if np.all(arr == arr[0]) else arr.tolist()

        d: dict[str, Any] = {
            "sections": self.n_sections,
            "rest_length": compact(self.rest_length),
            "actuator_radius": compact(self.actuator_radius),
            "extension": compact(self.extension),
            "body_radius": self.body_radius,
            "model": self.model,
            "base": {j: list(self.base_limits[j]) for j in self.base_joints},
            "start": self.start.tolist(),
        }
        if self.model == "modal" and self.modal_order != DEFAULT_MODAL_ORDER:
            d["modal_order"] = self.modal_order
        if self._has_offsets:
            d["offsets"] = self.offsets.tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Arm:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        return cls(**d)

    def __repr__(self) -> str:
        return f"Arm(sections={self.n_sections}, model={self.model!r}, dof={self.dof}, base={list(self.base_joints)})"

    # ------------------------------------------------------------- kinematics
    def transform(self, q, s) -> FloatArray:
        """Homogeneous transform of the neutral-axis frame at arc parameter ``s``.

        Parameters
        ----------
        q : array-like, shape (dof,)
        s : float or array-like, shape (m,)

        Returns
        -------
        T : ndarray, shape (4, 4) or (m, 4, 4)
        """
        q, s, scalar = self._check(q, s)
        T = self._evaluate(q, s, jacobian=False).T
        return T[0] if scalar else T

    frame = transform

    def position(self, q, s) -> FloatArray:
        """Neutral-axis point at ``s``: shape (3,) or (m, 3) (m)."""
        q, s, scalar = self._check(q, s)
        p = self._evaluate(q, s, jacobian=False).T[:, :3, 3]
        return p[0] if scalar else p

    def jacobian(self, q, s) -> FloatArray:
        """Position Jacobian ``d p(s) / d q``: shape (3, dof) or (m, 3, dof)."""
        q, s, scalar = self._check(q, s)
        J = self._evaluate(q, s, jacobian=True).J[:, :3]
        return J[0] if scalar else J

    def jacobian6(self, q, s) -> FloatArray:
        """Full Jacobian with rows ``[v; w]`` (``w`` in the world frame): (6, dof) or (m, 6, dof)."""
        q, s, scalar = self._check(q, s)
        J = self._evaluate(q, s, jacobian=True).J
        return J[0] if scalar else J

    def kinematics(self, q, s) -> tuple[FloatArray, FloatArray]:
        """Transforms ``(m, 4, 4)`` and full Jacobians ``(m, 6, dof)`` in one evaluation."""
        q, s, _ = self._check(q, s)
        ev = self._evaluate(q, s, jacobian=True)
        return ev.T, ev.J

    def backbone(self, q, n: int = 201) -> FloatArray:
        """``n`` points evenly spaced in ``s`` over the whole neutral axis, shape (n, 3)."""
        if n < 2:
            raise ValueError(f"Expected n >= 2 backbone points, got {n}")
        return self.position(q, np.linspace(0.0, self.n_sections, n))

    def positions_unchecked(self, q: FloatArray, s: FloatArray) -> FloatArray:
        """:meth:`position` for a valid float ``q (dof,)`` and ``s (m,)`` in range, without checks (core use)."""
        return self._evaluate(q, s, jacobian=False).T[:, :3, 3]

    def _check(self, q, s):
        q = check_vector(q, self.dof, "q")
        s, scalar = check_arc(s, self.n_sections)
        return q, s, scalar

    # core: trusts its inputs
    def _base(self, q: FloatArray) -> tuple[FloatArray, list[FloatArray]]:
        vals = dict.fromkeys(BASE_JOINTS, 0.0)
        nb = 3 * self.n_sections
        for k, j in enumerate(self.base_joints):
            vals[j] = q[nb + k]
        al, be, z = vals["alpha"], vals["beta"], vals["z"]
        Tb = np.eye(4)
        Rx, Ry = _rot_x(al), _rot_y(be)
        Tb[:3, :3] = Rx @ Ry
        Tb[2, 3] = z
        derivs = []
        for j in self.base_joints:
            d = np.zeros((4, 4))
            if j == "alpha":
                d[:3, :3] = _drot_x(al) @ Ry
            elif j == "beta":
                d[:3, :3] = Rx @ _drot_y(be)
            else:
                d[2, 3] = 1.0
            derivs.append(d)
        return Tb, derivs

    def _evaluate(self, q: FloatArray, s: FloatArray, jacobian: bool) -> _Eval:
        n = self.n_sections
        l = q[: 3 * n].reshape(n, 3)
        L, a, b = curve_parameters(l, self.rest_length, self.actuator_radius)
        Tb, dTb = self._base(q)

        # section tips and prefix transforms P[k] = base frame of section k+1
        if jacobian:
            Ttip, dTtip = section_transform(L, a, b, np.ones(n), self._terms, self._grad)
        else:
            Ttip = section_transform(L, a, b, np.ones(n), self._terms)
        P = np.empty((n, 4, 4))
        P[0] = Tb
        for k in range(1, n):
            P[k] = P[k - 1] @ Ttip[k - 1] @ self.offsets[k - 1]

        idx = np.minimum(np.floor(s).astype(int), n - 1)
        xi = s - idx
        if jacobian:
            Tl, dTl = section_transform(L[idx], a[idx], b[idx], xi, self._terms, self._grad[idx])
        else:
            Tl = section_transform(L[idx], a[idx], b[idx], xi, self._terms)
        Pp = P[idx]
        T = Pp @ Tl
        if not jacobian:
            return _Eval(T, None)

        m = s.shape[0]
        nsec = 3 * n
        J = np.zeros((m, 6, self.dof))
        p = T[:, :3, 3]
        R = T[:, :3, :3]

        # spatial derivative matrices G (so that dT_point = G @ T_point) of every
        # joint proximal to a point: base joints, and sections tip-to-base
        inv = _rigid_inverse if self.model == "exact" else np.linalg.inv
        G = np.zeros((self.dof, 4, 4))
        if self.base_joints:
            Tb_inv = inv(Tb)
            for k, d in enumerate(dTb):
                G[nsec + k] = d @ Tb_inv
        if n > 1:
            Ttip_inv = inv(Ttip[:-1])
            P_inv = inv(P[:-1])
            for k in range(n - 1):
                G[3 * k : 3 * k + 3] = P[k] @ dTtip[k] @ Ttip_inv[k] @ P_inv[k]
        Gv = np.einsum("crk,mk->mrc", G[:, :3, :3], p) + G[:, :3, 3].T[None]
        Gw = _vee_antisym(G[:, :3, :3]).T  # (3, dof)
        # mask: section k's joints act on points of sections > k, base joints on all
        sec_of_col = np.concatenate([np.repeat(np.arange(n), 3), np.full(len(self.base_joints), -1)])
        prox = sec_of_col[None, :] < idx[:, None]  # (m, dof)
        J[:, :3] = Gv * prox[:, None, :]
        J[:, 3:] = Gw[None] * prox[:, None, :]

        # the point's own section
        Rp = Pp[:, :3, :3]
        dp_own = np.einsum("mrk,mjk->mrj", Rp, dTl[:, :, :3, 3])  # (m, 3, 3)
        dR_own = np.einsum("mrk,mjkc->mjrc", Rp, dTl[:, :, :3, :3])  # (m, 3, 3, 3)
        w_own = _vee_antisym(dR_own @ np.swapaxes(R, 1, 2)[:, None])  # (m, 3 joints, 3)
        cols = 3 * idx[:, None] + np.arange(3)[None]  # (m, 3)
        rows = np.arange(m)[:, None]
        J[rows, :3, cols] = np.swapaxes(dp_own, 1, 2)
        J[rows, 3:, cols] = w_own
        return _Eval(T, J)
