"""Kinematics: closed form vs arc geometry and an independent route, modal vs exact,
analytic Jacobians vs finite differences, batch vs loop, bad input."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import contarm
from contarm.kinematics import DEFAULT_MODAL_ORDER, Arm
from contarm.kinematics._accuracy import modal_error_table

DOCS = Path(__file__).resolve().parents[1] / "docs" / "kinematics.md"


# ----------------------------------------------------------- reference model
def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _ry(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def reference_transform(arm: Arm, q, s):
    """SPEC section 2 written the plain way: theta by atan2, division by phi,
    Rz(theta) Ry(xi*phi) Rz(-theta); used only away from the straight pose."""
    n = arm.n_sections
    vals = dict(alpha=0.0, beta=0.0, z=0.0)
    for k, j in enumerate(arm.base_joints):
        vals[j] = q[3 * n + k]
    T = np.eye(4)
    T[:3, :3] = _rx(vals["alpha"]) @ _ry(vals["beta"])
    T[2, 3] = vals["z"]
    i = min(int(np.floor(s)), n - 1)
    for k in range(i + 1):
        xi = 1.0 if k < i else s - i
        l1, l2, l3 = q[3 * k : 3 * k + 3]
        r = arm.actuator_radius[k]
        L = arm.rest_length[k] + (l1 + l2 + l3) / 3
        phi = 2 / (3 * r) * np.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l2 * l3 - l1 * l3)
        theta = np.arctan2(np.sqrt(3) * (l3 - l2), l2 + l3 - 2 * l1)
        x = xi * phi
        Ts = np.eye(4)
        if x == 0.0:
            Ts[2, 3] = xi * L
        else:
            Ts[:3, :3] = _rz(theta) @ _ry(x) @ _rz(-theta)
            Ts[:3, 3] = (
                L
                * xi
                * np.array([(1 - np.cos(x)) / x * np.cos(theta), (1 - np.cos(x)) / x * np.sin(theta), np.sin(x) / x])
            )
        T = T @ Ts
        if k < i:
            T = T @ arm.offsets[k]
    return T


def random_q(arm: Arm, rng, inside=True):
    return rng.uniform(arm.lower, arm.upper)


def num_jacobian(arm: Arm, q, s, h=1e-7):
    """Central differences of position and of orientation (world-frame angular velocity)."""
    J = np.zeros((6, arm.dof))
    R0 = arm.transform(q, s)[:3, :3]
    for j in range(arm.dof):
        dq = np.zeros(arm.dof)
        dq[j] = h
        Tp, Tm = arm.transform(q + dq, s), arm.transform(q - dq, s)
        J[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ R0.T
        J[3:, j] = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
    return J


ARMS = {
    "paper": lambda model="exact": Arm.paper(model=model),
    "n1-fixed": lambda model="exact": Arm(sections=1, model=model),
    "n7-partial": lambda model="exact": Arm(
        sections=7,
        rest_length=np.linspace(0.1, 0.2, 7),
        actuator_radius=0.01,
        extension=(0.0, 0.03),
        base={"beta": (-1, 1), "z": (0, 0.3)},
        model=model,
    ),
}


# ------------------------------------------------------------------- tests
def test_paper_arm_matches_table_one():
    arm = contarm.Arm.paper()
    assert arm.dof == 12
    assert arm.joint_names[-3:] == ["alpha", "beta", "z"]
    np.testing.assert_allclose(arm.lower, [0] * 9 + [-np.pi / 3, -np.pi / 3, 0])
    np.testing.assert_allclose(arm.upper, [0.06] * 9 + [np.pi / 3, np.pi / 3, 0.6])
    assert arm.model == "exact" and contarm.Arm.paper(model="modal").model == "modal"


@pytest.mark.parametrize("name", list(ARMS))
def test_exact_matches_independent_reference(name):
    rng = np.random.default_rng(1)
    arm = ARMS[name]()
    for _ in range(20):
        q = random_q(arm, rng)
        for s in rng.uniform(0, arm.n_sections, 5).tolist() + [0.0, 1.0, float(arm.n_sections)]:
            np.testing.assert_allclose(arm.transform(q, s), reference_transform(arm, q, s), atol=1e-12)


def test_offsets_enter_between_sections():
    rng = np.random.default_rng(2)
    off = np.tile(np.eye(4), (2, 1, 1))
    off[0, :3, :3] = _rz(0.7)
    off[1, :3, :3] = _rz(-1.1)
    off[1, :3, 3] = [0.0, 0.0, 0.02]
    arm = Arm.paper(offsets=off)
    for _ in range(5):
        q = random_q(arm, rng)
        for s in [0.3, 1.0, 1.4, 2.0, 2.9, 3.0]:
            np.testing.assert_allclose(arm.transform(q, s), reference_transform(arm, q, s), atol=1e-12)
        J = arm.jacobian6(q, 2.6)
        np.testing.assert_allclose(J, num_jacobian(arm, q, 2.6), atol=2e-6)


def test_neutral_axis_length_is_L0_plus_mean_extension():
    rng = np.random.default_rng(3)
    arm = Arm.paper()
    for _ in range(10):
        q = random_q(arm, rng)
        s = np.linspace(0, 3, 30001)
        p = arm.position(q, s)
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        expected = np.sum(arm.rest_length + q[:9].reshape(3, 3).mean(axis=1))
        assert abs(length - expected) < 1e-8


def test_actuator_lengths_recovered_from_pose():
    """L_j = L - r*phi*cos(psi_j - theta) gives back L0 + l_j."""
    rng = np.random.default_rng(4)
    arm = Arm.paper()
    psi = 2 * np.pi * np.arange(3) / 3
    for _ in range(20):
        q = random_q(arm, rng)
        shapes = arm.section_shapes(q)
        for k, (L, phi, theta) in enumerate(shapes):
            Lj = L - arm.actuator_radius[k] * phi * np.cos(psi - theta)
            np.testing.assert_allclose(Lj, arm.rest_length[k] + q[3 * k : 3 * k + 3], atol=1e-13)


def test_longer_actuator_on_outside_bends_toward_minus_x():
    arm = Arm(sections=1)
    p = arm.position([0.03, 0.0, 0.0], 1.0)
    assert p[0] < -0.01 and abs(p[1]) < 1e-15


def test_tangent_and_rotations():
    rng = np.random.default_rng(5)
    arm = Arm.paper()
    s = np.linspace(0, 3, 301)
    for _ in range(10):
        q = random_q(arm, rng)
        T = arm.transform(q, s)
        R = T[:, :3, :3]
        np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-13)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)
        # tangent from finite differences of the backbone is R e_z
        # (points off the section joins, where the curvature jumps)
        h = 1e-6
        sm = np.linspace(0.005, 2.995, 300)
        dp = (arm.position(q, sm + h) - arm.position(q, sm - h)) / (2 * h)
        tang = dp / np.linalg.norm(dp, axis=1, keepdims=True)
        np.testing.assert_allclose(tang, arm.transform(q, sm)[:, :3, 2], atol=1e-7)


@pytest.mark.parametrize("model", ["exact", "modal"])
def test_straight_pose_exact_and_continuous(model):
    arm = Arm.paper(model=model)
    q = np.zeros(12)
    s = np.linspace(0, 3, 7)
    T = arm.transform(q, s)
    np.testing.assert_array_equal(T[:, :3, :3], np.broadcast_to(np.eye(3), (7, 3, 3)))
    np.testing.assert_array_equal(T[:, :3, 3], np.stack([0 * s, 0 * s, 0.15 * s], axis=1))
    J0 = arm.jacobian6(q, s)
    assert np.all(np.isfinite(J0))
    for eps in (1e-12, 1e-9):
        for direction in np.eye(9):
            qe = np.concatenate([eps * direction, [0, 0, 0]])
            Te = arm.transform(qe, s)
            assert np.all(np.isfinite(Te))
            assert np.abs(Te[:, :3, 3] - T[:, :3, 3]).max() < 1e-7 * eps / 1e-9 + 1e-15
            Je = arm.jacobian6(qe, s)
            assert np.all(np.isfinite(Je))
            assert np.abs(Je - J0).max() < 1e-3 * eps / 1e-9 + 1e-12


def test_straight_section_jacobian_matches_finite_differences():
    arm = Arm.paper()
    q = np.zeros(12)
    q[9:] = [0.2, -0.3, 0.1]
    for s in [0.0, 0.5, 1.0, 2.0, 3.0]:
        np.testing.assert_allclose(arm.jacobian6(q, s), num_jacobian(arm, q, s, h=1e-7), atol=2e-6)


@pytest.mark.parametrize("name", list(ARMS))
@pytest.mark.parametrize("model", ["exact", "modal"])
def test_jacobian_against_finite_differences(name, model):
    rng = np.random.default_rng(6)
    arm = ARMS[name](model)
    n = arm.n_sections
    cases = [random_q(arm, rng) for _ in range(4)]
    cases.append(arm.lower.copy())
    cases.append(arm.upper.copy())
    q = arm.lower.copy()
    q[0] = arm.upper[0]  # largest bend of section 1
    cases.append(q)
    for q in cases:
        for s in [0.0, 0.37, 1.0, n / 2 + 0.1, n - 1e-3, float(n)]:
            Ja = arm.jacobian6(q, s)
            Jn = num_jacobian(arm, q, s)
            np.testing.assert_allclose(Ja, Jn, atol=3e-6, rtol=1e-6)
            np.testing.assert_array_equal(Ja[:3], arm.jacobian(q, s))


@pytest.mark.parametrize("name", list(ARMS))
def test_batch_equals_loop(name):
    rng = np.random.default_rng(7)
    arm = ARMS[name]()
    q = random_q(arm, rng)
    s = np.concatenate([rng.uniform(0, arm.n_sections, 12), np.arange(arm.n_sections + 1.0)])
    T, J = arm.transform(q, s), arm.jacobian6(q, s)
    P = arm.position(q, s)
    for k, sk in enumerate(s):
        np.testing.assert_allclose(T[k], arm.transform(q, sk), atol=1e-15)
        np.testing.assert_allclose(J[k], arm.jacobian6(q, sk), atol=1e-15)
        np.testing.assert_allclose(P[k], arm.position(q, sk), atol=1e-15)
    T2, J2 = arm.kinematics(q, s)
    np.testing.assert_array_equal(T2, T)
    np.testing.assert_array_equal(J2, J)


def test_modal_within_1e9_of_exact_inside_limits():
    rng = np.random.default_rng(8)
    ex, mo = Arm.paper(), Arm.paper(model="modal")
    assert mo.modal_order == DEFAULT_MODAL_ORDER
    s = np.linspace(0, 3, 31)
    worst = 0.0
    qs = [random_q(ex, rng) for _ in range(200)]
    # the corners of the actuator box give the largest bends (3.2 rad)
    for corner in [(0.06, 0, 0), (0, 0.06, 0), (0, 0, 0.06), (0.06, 0.06, 0), (0, 0.06, 0.06)]:
        qs.append(np.concatenate([np.tile(corner, 3), [1.0, -1.0, 0.6]]))
    for q in qs:
        worst = max(worst, np.abs(ex.position(q, s) - mo.position(q, s)).max())
        assert np.abs(ex.jacobian6(q, s) - mo.jacobian6(q, s)).max() < 1e-8
    assert worst <= 1e-9


def _documented_table():
    text = DOCS.read_text()
    block = text.split("<!-- modal-error-table -->")[1]
    rows = [r for r in block.strip().splitlines() if r.startswith("|")]
    angles = [float(x) for x in re.findall(r"φ = ([0-9.]+)", rows[0])]
    orders, values = [], []
    for r in rows[2:]:
        cells = [c.strip() for c in r.strip("|").split("|")]
        orders.append(int(cells[0]))
        values.append([float(c) for c in cells[1:]])
    return orders, angles, np.array(values)


def test_documented_modal_error_table_is_reproduced():
    orders, angles, documented = _documented_table()
    assert DEFAULT_MODAL_ORDER in orders
    measured = modal_error_table(orders, angles)
    # values above rounding level agree to the two digits printed; below, both are rounding
    big = documented > 1e-14
    np.testing.assert_allclose(measured[big], documented[big], rtol=0.06)
    assert np.all(measured[~big] < 1e-14)
    # the default order meets the 1e-9 m bound at every documented angle
    assert np.all(measured[orders.index(DEFAULT_MODAL_ORDER)] <= 1e-9)


@settings(max_examples=60, deadline=None)
@given(
    u=st.lists(st.floats(0, 1), min_size=12, max_size=12),
    s=st.floats(0, 3),
    model=st.sampled_from(["exact", "modal"]),
)
def test_property_finite_and_orthonormal(u, s, model):
    arm = Arm.paper(model=model)
    q = arm.lower + np.array(u) * (arm.upper - arm.lower)
    T, J = arm.kinematics(q, [s])
    assert np.all(np.isfinite(T)) and np.all(np.isfinite(J))
    R = T[0, :3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert abs(np.linalg.det(R) - 1) < 1e-9


def test_backbone_and_clip():
    arm = Arm.paper()
    pts = arm.backbone(np.zeros(12), n=31)
    assert pts.shape == (31, 3)
    np.testing.assert_allclose(pts[-1], [0, 0, 0.45])
    q = arm.clip(np.full(12, 10.0))
    np.testing.assert_array_equal(q, arm.upper)
    assert arm.within_limits(q) and not arm.within_limits(np.full(12, 10.0))


def test_dict_round_trip():
    arm = ARMS["n7-partial"]()
    arm2 = Arm.from_dict(arm.to_dict())
    assert arm2.to_dict() == arm.to_dict()
    q = random_q(arm, np.random.default_rng(9))
    np.testing.assert_array_equal(arm2.position(q, [0.5, 6.5]), arm.position(q, [0.5, 6.5]))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda a: a.position(np.zeros(11), 1.0), r"q with shape \(12,\), got an array of shape \(11,\)"),
        (lambda a: a.position(np.full(12, np.nan), 1.0), r"finite values in q, got nan at index 0"),
        (lambda a: a.position(np.zeros(12), 3.5), r"s in \[0, 3\], got 3.5"),
        (lambda a: a.position(np.zeros(12), -0.1), r"s in \[0, 3\], got -0.1"),
        (lambda a: a.jacobian(np.zeros(12), [0.5, np.inf]), r"finite s"),
        (lambda a: a.transform(np.zeros(12), [[1.0]]), r"1-D array"),
        (lambda a: a.jacobian(np.zeros((2, 6)), 1.0), r"shape \(12,\)"),
        (lambda a: a.backbone(np.zeros(12), n=1), r"n >= 2"),
    ],
)
def test_bad_input_raises_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call(Arm.paper())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(sections=0), "sections as an integer >= 1, got 0"),
        (dict(actuator_radius=-0.01), "actuator_radius > 0"),
        (dict(extension=(0.06, 0.0)), "lower <= upper"),
        (dict(model="spline"), "model in"),
        (dict(modal_order=7), "even integer"),
        (dict(base={"gamma": (0, 1)}), "base joints among"),
        (dict(base={"z": (1, 0)}), r"base.z as \[lower, upper\]"),
        (dict(start=[0.1] * 9), "start inside the joint limits"),
        (dict(rest_length=[0.1, 0.2]), "one per section"),
    ],
)
def test_bad_arm_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Arm(**kwargs)
