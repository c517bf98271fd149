"""Tests of fjr_robot.kinematics and fjr_robot.dynamics (rigid-body part of SPEC §1)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

from fjr_robot import dynamics as dyn
from fjr_robot.errors import PlantParameterError
from fjr_robot.from_ros import plant_params_from_ros
from fjr_robot.kinematics import com_positions, link_transforms
from fjr_robot.params import ArmParams, PlantParams

ROBOT_YAML = Path(__file__).resolve().parents[1] / 'config' / 'robot.yaml'
G = 9.81


def flatten_params(d: dict, prefix: str = '') -> dict:
    """Flatten nested ROS-parameter dicts to dotted names ({'dh': {'d_m': x}} -> 'dh.d_m')."""
    out: dict = {}
    for key, val in d.items():
        name = f'{prefix}{key}'
        if isinstance(val, dict):
            out.update(flatten_params(val, name + '.'))
        else:
            out[name] = val
    return out


def spec_params() -> PlantParams:
    with open(ROBOT_YAML) as f:
        raw = yaml.safe_load(f)['plant']['ros__parameters']
    return plant_params_from_ros(flatten_params(raw))


def random_arm(rng: np.random.Generator, n: int) -> ArmParams:
    """A generic arm with no convenient zeros (non-zero d, a, alpha, CoM offsets)."""
    mass = rng.uniform(0.5, 5.0, n)
    box = rng.uniform(0.05, 0.5, (n, 3))  # solid box: principal moments are physical
    inertia = np.stack(
        [
            mass / 12 * (box[:, 1] ** 2 + box[:, 2] ** 2),
            mass / 12 * (box[:, 0] ** 2 + box[:, 2] ** 2),
            mass / 12 * (box[:, 0] ** 2 + box[:, 1] ** 2),
        ],
        axis=1,
    )
    return ArmParams(
        d=rng.uniform(-0.3, 0.3, n),
        a=rng.uniform(-0.5, 0.5, n),
        alpha=rng.uniform(-math.pi, math.pi, n),
        mass=mass,
        com=rng.uniform(-0.3, 0.3, (n, 3)),
        inertia=inertia,
        gravity=G,
    )


SPEC_ARM = spec_params().arm
ARMS = {'spec3': SPEC_ARM, 'random5': random_arm(np.random.default_rng(7), 5)}


# --------------------------------------------------------------------------------------------
# Independent Lagrangian reference, built only from the DH kinematics by finite differences
# --------------------------------------------------------------------------------------------


def _d5(f, x: np.ndarray, k: int, h: float = 1e-3) -> np.ndarray:
    """Five-point central difference of f along coordinate k (error O(h^4))."""
    e = np.zeros_like(x)
    e[k] = h
    return (-f(x + 2 * e) + 8 * f(x + e) - 8 * f(x - e) + f(x - 2 * e)) / (12 * h)


def lagrange_mass_matrix(arm: ArmParams, q: np.ndarray) -> np.ndarray:
    """D = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i R_i^T Jw_i, Jacobians by finite differences."""
    n = arm.n
    jv = np.stack([_d5(lambda x: com_positions(arm, x), q, k) for k in range(n)], axis=-1)
    rdot = np.stack(
        [_d5(lambda x: link_transforms(arm, x)[:, :3, :3], q, k) for k in range(n)], axis=-1
    )  # (n_link, 3, 3, n_joint)
    rot = link_transforms(arm, q)[:, :3, :3]
    d = np.zeros((n, n))
    for i in range(n):
        # [w]x = Rdot R^T; take the vee of its skew part
        jw = np.empty((3, n))
        for k in range(n):
            s = rdot[i, :, :, k] @ rot[i].T
            jw[:, k] = 0.5 * np.array([s[2, 1] - s[1, 2], s[0, 2] - s[2, 0], s[1, 0] - s[0, 1]])
        inertia0 = rot[i] @ np.diag(arm.inertia[i]) @ rot[i].T
        d += arm.mass[i] * jv[i].T @ jv[i] + jw.T @ inertia0 @ jw
    return d


def lagrange_gravity(arm: ArmParams, q: np.ndarray) -> np.ndarray:
    def potential(x: np.ndarray) -> np.ndarray:
        return np.array(arm.gravity * np.sum(arm.mass * com_positions(arm, x)[:, 2]))

    return np.array([_d5(potential, q, k) for k in range(arm.n)])


def lagrange_coriolis(arm: ArmParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, qd) qd from the Christoffel symbols of the Lagrangian D."""
    n = arm.n
    dd = np.stack([_d5(lambda x: lagrange_mass_matrix(arm, x), q, k) for k in range(n)])
    # c_k = sum_ij (dD_kj/dq_i - 1/2 dD_ij/dq_k) qd_i qd_j
    d_dot = np.einsum('ikj,i->kj', dd, qd)
    return d_dot @ qd - 0.5 * np.einsum('kij,i,j->k', dd, qd, qd)


# --------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------


def test_kinematics_home_pose_by_hand() -> None:
    # q = 0: frame 1 at height d1 = 0.4 with x1 = x0, y1 = z0, z1 = -y0 (alpha1 = pi/2);
    # frames 2 and 3 lie a2 = 0.5 and a2 + a3 = 1.0 along x0 at the same height.
    t = link_transforms(SPEC_ARM, np.zeros(3))
    assert_allclose(t[:, :3, 3], [[0, 0, 0.4], [0.5, 0, 0.4], [1.0, 0, 0.4]], atol=1e-15)
    assert_allclose(t[0, :3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    # CoM of link 1 at (0, -0.2, 0) in frame 1 = 0.2 below frame 1; links 2, 3 mid-link.
    assert_allclose(
        com_positions(SPEC_ARM, np.zeros(3)),
        [[0, 0, 0.2], [0.25, 0, 0.4], [0.75, 0, 0.4]],
        atol=1e-15,
    )


def test_kinematics_elbow_pose_by_hand() -> None:
    # joint 2 rotates about z1 = (sin q1, -cos q1, 0): positive q2 lifts the arm.
    q1, q2, q3 = 0.3, 0.4, -0.9
    c = com_positions(SPEC_ARM, [q1, q2, q3])
    horiz = np.array([math.cos(q1), math.sin(q1)])
    r3 = 0.5 * math.cos(q2) + 0.25 * math.cos(q2 + q3)
    z3 = 0.4 + 0.5 * math.sin(q2) + 0.25 * math.sin(q2 + q3)
    assert_allclose(c[2], [*(r3 * horiz), z3], atol=1e-14)
    assert_allclose(c[1], [*(0.25 * math.cos(q2) * horiz), 0.4 + 0.25 * math.sin(q2)], atol=1e-14)


# --------------------------------------------------------------------------------------------
# Mass matrix
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize('name', list(ARMS))
def test_mass_matrix_symmetric_positive_definite(name: str) -> None:
    arm = ARMS[name]
    rng = np.random.default_rng(1)
    for _ in range(50):
        d = dyn.mass_matrix(arm, rng.uniform(-math.pi, math.pi, arm.n))
        assert d.shape == (arm.n, arm.n)
        assert np.array_equal(d, d.T)
        assert np.linalg.eigvalsh(d).min() > 1e-6


@pytest.mark.parametrize('name', list(ARMS))
def test_rnea_is_linear_in_qdd_with_mass_matrix(name: str) -> None:
    arm = ARMS[name]
    rng = np.random.default_rng(2)
    for _ in range(10):
        q, qd, qdd = (rng.uniform(-2, 2, arm.n) for _ in range(3))
        lhs = dyn.rnea(arm, q, qd, qdd)
        rhs = dyn.mass_matrix(arm, q) @ qdd + dyn.bias_forces(arm, q, qd)
        assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Passivity: D_dot - 2C skew-symmetric, with C taken from the RNEA velocity terms
# --------------------------------------------------------------------------------------------


def _rnea_coriolis_matrix(arm: ArmParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, qd) with C_kj = sum_i Gamma_ijk qd_i, from the RNEA alone (no gravity, qdd = 0).

    c(q, u) = RNEA(q, u, 0) is the quadratic form u^T Gamma_k u; its polarisation
    b(u, w) = (c(u + w) - c(u) - c(w)) / 2 gives column j of C as b(qd, e_j).
    """
    z = np.zeros(arm.n)

    def c(u: np.ndarray) -> np.ndarray:
        return dyn.rnea(arm, q, u, z, with_gravity=False)

    cq = c(qd)
    cols = []
    for j in range(arm.n):
        e = np.zeros(arm.n)
        e[j] = 1.0
        cols.append(0.5 * (c(qd + e) - cq - c(e)))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize('name', list(ARMS))
def test_d_dot_minus_2c_is_skew_symmetric(name: str) -> None:
    arm = ARMS[name]
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-math.pi, math.pi, arm.n)
        qd = rng.uniform(-3, 3, arm.n)
        # D_dot along the motion, by a 5-point difference of D(q + t qd) (RNEA-based D)
        h = 1e-3
        d_dot = (
            -dyn.mass_matrix(arm, q + 2 * h * qd)
            + 8 * dyn.mass_matrix(arm, q + h * qd)
            - 8 * dyn.mass_matrix(arm, q - h * qd)
            + dyn.mass_matrix(arm, q - 2 * h * qd)
        ) / (12 * h)
        c = _rnea_coriolis_matrix(arm, q, qd)
        # C qd reproduces the RNEA velocity torques (no linear-in-qd terms)
        assert_allclose(
            c @ qd,
            dyn.rnea(arm, q, qd, np.zeros(arm.n), with_gravity=False),
            rtol=1e-10,
            atol=1e-10,
        )
        n_mat = d_dot - 2 * c
        scale = np.abs(d_dot).max() + np.abs(c).max()
        assert_allclose(n_mat + n_mat.T, 0.0, atol=1e-8 * scale)
        # and the energy identity qd^T (D_dot - 2C) qd = 0
        assert abs(qd @ n_mat @ qd) < 1e-8 * scale * (qd @ qd)


# --------------------------------------------------------------------------------------------
# Gravity by hand (SPEC arm)
# --------------------------------------------------------------------------------------------


def _hand_gravity(q: np.ndarray) -> np.ndarray:
    # Joint 1 is vertical, so gravity does no work on it: g1 = 0.  Links 2 and 3 move in the
    # vertical plane through z0; with positive q2 lifting the arm (z1 = (s1, -c1, 0)), the CoM
    # heights are z_c2 = d1 + (a2/2) sin q2 and z_c3 = d1 + a2 sin q2 + (a3/2) sin(q2 + q3)
    # (link-1 CoM stays at 0.2 m).  V = g (m2 z_c2 + m3 z_c3) + const, so
    #   g2 = dV/dq2 = g [ (m2 a2/2 + m3 a2) cos q2 + m3 (a3/2) cos(q2 + q3) ]
    #      = 9.81 [ (5*0.25 + 3*0.5) cos q2 + 3*0.25 cos(q2 + q3) ]
    #   g3 = dV/dq3 = g m3 (a3/2) cos(q2 + q3) = 9.81 * 0.75 cos(q2 + q3).
    # At q = 0: g2 = 9.81 * 3.5 = 34.335 N m, g3 = 9.81 * 0.75 = 7.3575 N m.
    c2, c23 = math.cos(q[1]), math.cos(q[1] + q[2])
    return np.array([0.0, G * (2.75 * c2 + 0.75 * c23), G * 0.75 * c23])


@pytest.mark.parametrize(
    'q, expected',
    [
        ((0.0, 0.0, 0.0), (0.0, 34.335, 7.3575)),
        ((1.1, math.pi / 2, 0.0), (0.0, 0.0, 0.0)),  # arm pointing straight up
        (
            (0.7, math.pi / 4, -math.pi / 2),
            (0.0, G * 3.5 * math.sqrt(0.5), G * 0.75 * math.sqrt(0.5)),
        ),
        ((-2.0, math.pi, 0.0), (0.0, -34.335, -7.3575)),  # folded back: mirror of q = 0
    ],
)
def test_gravity_torque_by_hand(q: tuple, expected: tuple) -> None:
    assert_allclose(dyn.gravity_torque(SPEC_ARM, q), expected, atol=1e-12)


def test_gravity_torque_hand_formula_random_poses() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 3)
        assert_allclose(dyn.gravity_torque(SPEC_ARM, q), _hand_gravity(q), atol=1e-12)


def test_zero_gravity_arm_has_no_gravity_torque() -> None:
    arm = ArmParams(
        d=SPEC_ARM.d,
        a=SPEC_ARM.a,
        alpha=SPEC_ARM.alpha,
        mass=SPEC_ARM.mass,
        com=SPEC_ARM.com,
        inertia=SPEC_ARM.inertia,
        gravity=0.0,
    )
    assert_allclose(dyn.gravity_torque(arm, [0.3, 0.2, -0.4]), 0.0, atol=1e-15)


# --------------------------------------------------------------------------------------------
# Independent Lagrangian cross-check (kinematics + finite differences vs Newton-Euler)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize('name', list(ARMS))
def test_newton_euler_matches_lagrangian_reference(name: str) -> None:
    arm = ARMS[name]
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = rng.uniform(-math.pi, math.pi, arm.n)
        qd = rng.uniform(-3, 3, arm.n)
        tau = rng.uniform(-20, 20, arm.n)
        d_ref = lagrange_mass_matrix(arm, q)
        g_ref = lagrange_gravity(arm, q)
        c_ref = lagrange_coriolis(arm, q, qd)
        d = dyn.mass_matrix(arm, q)
        # observed agreement: D ~1e-13, g ~1e-12, bias ~1e-10 (relative); margins ~100x
        assert_allclose(d, d_ref, rtol=1e-10, atol=1e-11 * np.abs(d_ref).max())
        assert_allclose(
            dyn.gravity_torque(arm, q), g_ref, rtol=1e-10, atol=1e-11 * np.abs(g_ref).max()
        )
        bias_ref = c_ref + g_ref
        assert_allclose(
            dyn.bias_forces(arm, q, qd), bias_ref, rtol=1e-7, atol=1e-8 * np.abs(bias_ref).max()
        )
        qdd_ref = np.linalg.solve(d_ref, tau - bias_ref)
        assert_allclose(
            dyn.forward_dynamics(arm, q, qd, tau),
            qdd_ref,
            rtol=1e-7,
            atol=1e-8 * np.abs(qdd_ref).max(),
        )


@pytest.mark.parametrize('name', list(ARMS))
def test_forward_dynamics_inverts_rnea(name: str) -> None:
    arm = ARMS[name]
    rng = np.random.default_rng(6)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, arm.n), rng.uniform(-3, 3, arm.n)
        tau = rng.uniform(-50, 50, arm.n)
        qdd = dyn.forward_dynamics(arm, q, qd, tau)
        assert_allclose(dyn.rnea(arm, q, qd, qdd), tau, rtol=1e-10, atol=1e-10)


def test_kernels_are_deterministic_and_cached() -> None:
    q, qd, tau = np.array([0.1, 0.2, 0.3]), np.array([1.0, -2.0, 0.5]), np.array([1.0, 2, 3])
    a = dyn.forward_dynamics(SPEC_ARM, q, qd, tau)
    b = dyn.forward_dynamics(SPEC_ARM, q.copy(), qd.copy(), tau.copy())
    assert a.tobytes() == b.tobytes()
    assert dyn.pack_arm(SPEC_ARM) is dyn.pack_arm(SPEC_ARM)


def test_wrong_shapes_are_rejected() -> None:
    with pytest.raises(PlantParameterError):
        dyn.mass_matrix(SPEC_ARM, [0.0, 0.0])
    with pytest.raises(PlantParameterError):
        dyn.rnea(SPEC_ARM, np.zeros(3), np.zeros(4), np.zeros(3))
    with pytest.raises(PlantParameterError):
        link_transforms(SPEC_ARM, np.zeros(2))
