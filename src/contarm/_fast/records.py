"""The records the compiled kernels take besides the arm and the world (namedtuples: numba
compiles them as tuples and reads their fields by name; one type per record for every scenario,
so one compiled specialisation serves all of them).

* :class:`Sensing` -- ``mode`` 0 bands, 1 ideal; ``band_s (nb,)`` arc parameters of the bands;
  ``psi (nsens,)`` sensor azimuths; ``fov`` field of view (rad); ``rng`` range r_0 (m);
  ``estimate_velocity``; ``samples_per_section``, ``merge``, ``second_order`` (ideal sensing;
  the secant rows of the distance and qp laws), ``neighbour_margin`` and ``max_neighbours``
  (ideal sensing's neighbours in point sets);
* :class:`Controller` -- ``law`` 0 paper, 1 chiaverini, 2 distance, 3 qp; ``rc, k2, repel_speed,
  obstacle_velocity, tip_gain, max_tip_speed, dt``; ``winv (dof,)`` the diagonal of W^-1;
  ``damping, clearance_samples, avoidance, tolerance, stall_progress, max_steps``; the tip's
  velocity damper ``damper_gain`` (xi, m/s), ``damper_start`` (d_i), ``tip_damper_stop`` (d_s),
  ``tip_stop_behind`` (d_b: the stop from a surface the goal lies behind, qp.tip_distance_behind);
  ``max_point_speed`` (m/s, inf: none; the step's motion, control._limit_motion);
* :class:`Attractors` -- ``centers (na, 3), radius, gain, max_speed (na,)``;
* :class:`State` -- what a run carries from step to step: the band sensors' previous detections
  (``meta (2,) [valid, t], prev_p (nb, 3), prev_n (nb,), prev_u (nb, nsens, 3), prev_d, prev_v
  (nb, nsens)``) and the clearance's warm start ``clear_s (1,)`` (the previous minimiser's arc
  parameter, -1 when none); ``counters (1,)`` the failed QPs.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..scenarios._schema import SENSING_DEFAULTS, tip_damper_stop, tip_stop_behind

Sensing = namedtuple(
    "Sensing",
    "mode band_s psi fov rng estimate_velocity samples_per_section merge second_order neighbour_margin max_neighbours",
)
Controller = namedtuple(
    "Controller",
    "law rc k2 repel_speed obstacle_velocity tip_gain max_tip_speed dt winv damping clearance_samples avoidance "
    "tolerance stall_progress max_steps damper_gain damper_start tip_damper_stop tip_stop_behind damper_stop qp_tip_weight "
    "qp_attractor_weight qp_fn vmax promote max_point_speed",
)
Attractors = namedtuple("Attractors", "centers radius gain max_speed")
State = namedtuple("State", "meta prev_p prev_n prev_u prev_d prev_v clear_s counters")

LAWS = {"paper": 0, "chiaverini": 1, "distance": 2, "qp": 3}


def pack_sensing(s: dict, band_s: np.ndarray) -> Sensing:
    nsens = int(s["sensors_per_band"])
    return Sensing(
        mode=0 if s["mode"] == "bands" else 1,
        band_s=np.ascontiguousarray(band_s, dtype=np.float64),
        psi=2 * np.pi * np.arange(nsens) / nsens,
        fov=2 * np.pi / nsens if s["fov"] is None else float(s["fov"]),
        rng=float(s["range"]),
        estimate_velocity=bool(s["estimate_velocity"]),
        samples_per_section=int(s["samples_per_section"]),
        merge=float(s["merge"]),
        second_order=bool(s.get("second_order", False)),
        neighbour_margin=float(s.get("neighbour_margin", SENSING_DEFAULTS["neighbour_margin"])),
        max_neighbours=int(s.get("max_neighbours", SENSING_DEFAULTS["max_neighbours"])),
    )


def pack_controller(c: dict, winv: np.ndarray, rng: float, vmax: np.ndarray) -> Controller:
    """The controller record; ``rng`` the sensing range r_0 (the dampers' default start)."""
    return Controller(
        law=LAWS[c["law"]],
        rc=float(c["critical_distance"]),
        k2=float(c["repel_gain"]),
        repel_speed=float(c["repel_speed"]),
        obstacle_velocity=bool(c["obstacle_velocity"]),
        tip_gain=float(c["tip_gain"]),
        max_tip_speed=float(c["max_tip_speed"]),
        dt=float(c["dt"]),
        winv=np.ascontiguousarray(winv, dtype=np.float64),
        damping=float(c["damping"]),
        clearance_samples=int(c["clearance_samples"]),
        avoidance=bool(c["avoidance"]),
        tolerance=float(c["tolerance"]),
        stall_progress=float(c["stall_progress"]),
        max_steps=int(c["max_steps_per_target"]),
        damper_gain=float(c["damper_gain"]),
        damper_start=float(rng) if c["damper_start"] is None else float(c["damper_start"]),
        tip_damper_stop=tip_damper_stop(c),
        tip_stop_behind=tip_stop_behind(c),
        damper_stop=float(c["critical_distance"]) if c["damper_stop"] is None else float(c["damper_stop"]),
        qp_tip_weight=float(c["qp_tip_weight"]),
        qp_attractor_weight=float(c["qp_attractor_weight"]),
        qp_fn=_qp_address() if c["law"] == "qp" else 0,
        vmax=np.ascontiguousarray(vmax, dtype=np.float64),
        promote=0
        if c["law"] != "distance"
        else {"tip-first": 0, "promote": 1, "project": 2}[c.get("critical_rows", "promote")],
        max_point_speed=np.inf if c["max_point_speed"] is None else float(c["max_point_speed"]),
    )


def _qp_address() -> int:
    from .qp import daqp_address

    return daqp_address()


def pack_attractors(att) -> Attractors:
    return Attractors(
        centers=np.array([a.center for a in att], dtype=np.float64).reshape(-1, 3),
        radius=np.array([a.radius for a in att], dtype=np.float64),
        gain=np.array([a.gain for a in att], dtype=np.float64),
        max_speed=np.array([a.max_speed for a in att], dtype=np.float64),
    )


def new_state(nb: int, nsens: int) -> State:
    return State(
        meta=np.zeros(2),
        prev_p=np.zeros((nb, 3)),
        prev_n=np.zeros(nb, dtype=np.int64),
        prev_u=np.zeros((nb, nsens, 3)),
        prev_d=np.zeros((nb, nsens)),
        prev_v=np.zeros((nb, nsens)),
        clear_s=np.full(1, -1.0),
        counters=np.zeros(1, dtype=np.int64),
    )


# ---------------------------------------------------------------- the bundle passed from Python
# A numba structref holding every record of a run: Python calls the entry kernels with it, so
# that numba unboxes one pointer instead of typing some sixty arrays in nested tuples on every
# call (measured: ~2 us per call instead of 25-150 us for the namedtuples, 7 us for plain tuples).
from numba import njit, types  # noqa: E402
from numba.experimental import structref  # noqa: E402


@structref.register
class BundleType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Bundle(structref.StructRefProxy):
    """``A`` arm, ``W`` world, ``S`` sensing, ``C`` controller, ``AT`` attractors, ``ST`` state."""


structref.define_proxy(Bundle, BundleType, ["A", "W", "S", "C", "AT", "ST"])


@njit(cache=True)
def make_bundle(A, W, S, C, AT, ST):
    return Bundle(A, W, S, C, AT, ST)


# ---------------------------------------------------------------- the controller's output buffers
@structref.register
class OutputsType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Outputs(structref.StructRefProxy):
    """What :class:`contarm.Controller` reads back after a compiled step, preallocated once:
    ``qd (dof,)`` joint velocities; ``sat (dof,)`` bool, the joints held at a limit; ``info (4,)``
    ``[detections, active tasks, saturated joints, tip residual (m/s)]``; per detection (the first
    ``info[0]`` rows of capacity ``cap``) ``s (cap,)``, ``d (cap,)``, ``u (cap, 3)``, ``weight (cap,)``;
    the step's scratch: the buffers ``fb, ib, bb`` (:mod:`.scratch`) of the dimensions
    ``dims = [nb, ns, cap]`` (with the controller's joints, sections and attractors); and the
    step's inputs, which Python copies in (so that the call passes no array: numba would make a
    record on its heap for each): ``q_in (dof,)``, ``goal_in (3,)``, band readings ``r_in (nb,
    ns)``, ideal detections ``s_in, d_in (cap,)``, ``u_in, v_in (cap, 3)``."""


_OUT_FIELDS = ["qd", "sat", "info", "s", "d", "u", "weight", "fb", "ib", "bb", "dims", "q_in", "goal_in", "r_in", "s_in",
               "d_in", "u_in", "v_in"]  # fmt: skip
structref.define_proxy(Outputs, OutputsType, _OUT_FIELDS)


@njit(cache=True)
def _make_outputs(qd, sat, info, s, d, u, weight, fb, ib, bb, dims, q_in, goal_in, r_in, s_in, d_in, u_in, v_in):
    return Outputs(qd, sat, info, s, d, u, weight, fb, ib, bb, dims, q_in, goal_in, r_in, s_in, d_in, u_in, v_in)


def make_outputs(dof: int, n: int, nb: int, ns: int, cap: int, na: int):
    """An :class:`Outputs` for ``dof`` joints and up to ``cap`` detections (``n`` sections, ``nb``
    bands of ``ns`` sensors to group, 0 for none, ``na`` attractors), and its result arrays (the
    structref holds references to them: Python reads the results from the arrays directly, and
    writes the inputs ``q_in, goal_in, r_in, s_in, d_in, u_in, v_in`` there)."""
    from .scratch import sizes

    arrays = (np.zeros(dof), np.zeros(dof, dtype=np.bool_), np.zeros(4), np.zeros(cap), np.zeros(cap),
              np.zeros((cap, 3)), np.zeros(cap))  # fmt: skip
    nf, ni, nbo = sizes(dof, n, nb, ns, cap, na)
    scratch = (np.zeros(nf), np.zeros(ni, dtype=np.int64), np.zeros(nbo, dtype=np.bool_),
               np.array([nb, ns, cap], dtype=np.int64))  # fmt: skip
    kd = 0 if nb else cap  # (ideal detections)
    inputs = (np.zeros(dof), np.zeros(3), np.full((nb, ns), np.inf), np.zeros(kd), np.zeros(kd), np.zeros((kd, 3)),
              np.zeros((kd, 3)))  # fmt: skip
    return _make_outputs(*arrays, *scratch, *inputs), arrays + inputs
