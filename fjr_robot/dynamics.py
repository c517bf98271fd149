"""Rigid-body dynamics of a serial chain of revolute joints (general n; DH or URDF frames).

The core is a recursive Newton–Euler algorithm (Luh–Walker–Paul form) expressed in the link
frames: velocities and accelerations run outwards from the base, forces and moments run back
inwards, and joint torque i is the moment about joint axis i (the z axis of frame i-1), with
frame i = frame i-1 · Rz(q_i) · B_i (:class:`~fjr_robot.params.ArmParams`; DH: ``B_i = Tz(d)
Tx(a) Rx(α)``). Gravity (magnitude ``arm.gravity``, along the world's -z) enters as an upward
acceleration of the base.

Two layers:

* Numba kernels (``@njit(cache=True, error_model='numpy')``, no fastmath, hence
  bit-for-bit reproducible) that take a packed arm array ``P`` of shape ``(n, >= ARM_COLS)``
  (see :func:`pack_arm`) and plain arrays.  The ``*_core`` kernels work in caller-provided
  buffers and never allocate, so they can be called from the
  plant integrator (:mod:`fjr_plant.model`) without overhead.
* Typed Python wrappers taking :class:`~fjr_robot.params.ArmParams`:
  :func:`rnea`, :func:`mass_matrix`, :func:`bias_forces`, :func:`gravity_torque` and
  :func:`forward_dynamics`.

Equation of motion: ``D(q) qdd + C(q, qd) qd + g(q) = tau``; ``bias = C(q, qd) qd + g(q)``.
Units: q [rad], qd [rad/s], qdd [rad/s^2], tau [N m], D [kg m^2].
"""

from __future__ import annotations

import math
import weakref

import numpy as np
from numpy.typing import ArrayLike

from fjr_jit.jit import lazy_njit
from fjr_robot.errors import PlantDivergedError, PlantParameterError
from fjr_robot.params import ArmParams

#: Columns of the packed arm array, one row per joint i (frame i = frame i-1 · Rz(q_i) · B_i,
#: see :class:`~fjr_robot.params.ArmParams`): the rotation of B_i row-major (R00 … R22), the
#: origin of frame i from the origin of frame i-1 expressed in frame i (p*), the mass, the CoM
#: in frame i, the inertia tensor about the CoM in frame i (Ixx, Iyy, Izz, Ixy, Ixz, Iyz), and
#: the unit vector opposite to gravity in frame 0 (the same in every row).  Kernels read only
#: these leading columns, so a wider array whose first ARM_COLS columns follow this layout (the
#: plant pack of fjr_plant.model) also works.
ARM_COLS = 25
(
    _R00,
    _R01,
    _R02,
    _R10,
    _R11,
    _R12,
    _R20,
    _R21,
    _R22,
    _PX,
    _PY,
    _PZ,
    _M,
    _CX,
    _CY,
    _CZ,
    _IXX,
    _IYY,
    _IZZ,
    _IXY,
    _IXZ,
    _IYZ,
    _UX,
    _UY,
    _UZ,
) = range(ARM_COLS)

# id(arm) -> (weak reference to arm, packed array); entries vanish with their arm.
_PACK_CACHE: dict[int, tuple[weakref.ref, np.ndarray]] = {}


def pack_arm(arm: ArmParams) -> np.ndarray:
    """Pack an arm into the array layout the kernels expect (cached per ``arm`` object).

    Parameters
    ----------
    arm : ArmParams
        n-joint arm.

    Returns
    -------
    ndarray, shape (n, ARM_COLS), C-contiguous float64
        The columns listed at :data:`ARM_COLS` (lengths [m], mass [kg], inertia [kg m^2]).
        Treat as read-only.
    """
    key = id(arm)
    hit = _PACK_CACHE.get(key)
    if hit is not None and hit[0]() is arm:
        return hit[1]
    p = np.empty((arm.n, ARM_COLS))
    rot = arm.frames[:, :3, :3]
    t = arm.frames[:, :3, 3]
    p[:, _R00 : _R22 + 1] = rot.reshape(arm.n, 9)
    # p* = R^T t term by term (no BLAS, no fused multiply-add): a DH arm gets exactly
    # (a, d sin(alpha), d cos(alpha)).
    for k in range(3):
        p[:, _PX + k] = rot[:, 0, k] * t[:, 0] + rot[:, 1, k] * t[:, 1] + rot[:, 2, k] * t[:, 2]
    p[:, _M] = arm.mass
    p[:, _CX : _CZ + 1] = arm.com
    tensor = arm.inertia_tensor
    entries = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    for col, (r, c) in zip(range(_IXX, _IYZ + 1), entries):
        p[:, col] = tensor[:, r, c]
    p[:, _UX : _UZ + 1] = arm.up
    cache = _PACK_CACHE  # bound now, for a callback at interpreter exit
    _PACK_CACHE[key] = (weakref.ref(arm, lambda _r: cache.pop(key, None)), p)
    return p


# --------------------------------------------------------------------------------------------
# Numba kernels
# --------------------------------------------------------------------------------------------
# Each sum below has all nine rotation entries and all six inertia entries in a fixed order;
# for a DH arm (B_i rotation Rx(alpha), diagonal inertia: exact zeros and ones) the kernels
# give bit for bit what the DH-specialised recursion of fjr <= 0.x gave (test_dynamics).


@lazy_njit(cache=True, error_model='numpy', inline='always')
def _into_frame(
    P: np.ndarray, i: int, c: float, s: float, x: float, y: float, z: float
) -> tuple[float, float, float]:
    # R_i^T Rz(q_i)^T v: a vector given in frame i-1, expressed in frame i.
    t0 = c * x + s * y
    t1 = c * y - s * x
    return (
        P[i, _R00] * t0 + P[i, _R10] * t1 + P[i, _R20] * z,
        P[i, _R01] * t0 + P[i, _R11] * t1 + P[i, _R21] * z,
        P[i, _R02] * t0 + P[i, _R12] * t1 + P[i, _R22] * z,
    )


@lazy_njit(cache=True, error_model='numpy', inline='always')
def _out_of_frame(
    P: np.ndarray, i: int, c: float, s: float, x: float, y: float, z: float
) -> tuple[float, float, float]:
    # Rz(q_i) R_i v: a vector given in frame i, expressed in frame i-1.
    t0 = P[i, _R00] * x + P[i, _R01] * y + P[i, _R02] * z
    t1 = P[i, _R10] * x + P[i, _R11] * y + P[i, _R12] * z
    t2 = P[i, _R20] * x + P[i, _R21] * y + P[i, _R22] * z
    return c * t0 - s * t1, s * t0 + c * t1, t2


@lazy_njit(cache=True, error_model='numpy', inline='always')
def _inertia_times(
    P: np.ndarray, i: int, x: float, y: float, z: float
) -> tuple[float, float, float]:
    # I_i v: the inertia tensor of link i about its CoM (frame i) times v.
    return (
        P[i, _IXX] * x + P[i, _IXY] * y + P[i, _IXZ] * z,
        P[i, _IXY] * x + P[i, _IYY] * y + P[i, _IYZ] * z,
        P[i, _IXZ] * x + P[i, _IYZ] * y + P[i, _IZZ] * z,
    )


@lazy_njit(cache=True, error_model='numpy', inline='always')
def _point_accel(
    ax: float,
    ay: float,
    az: float,
    dwx: float,
    dwy: float,
    dwz: float,
    wx: float,
    wy: float,
    wz: float,
    rx: float,
    ry: float,
    rz: float,
) -> tuple[float, float, float]:
    # a + dw x r + w x (w x r): the acceleration of the point r of a body whose origin
    # accelerates by a, turning at w with dw (all in one frame), summed in this order.
    ex = wy * rz - wz * ry
    ey = wz * rx - wx * rz
    ez = wx * ry - wy * rx
    return (
        ax + (dwy * rz - dwz * ry) + (wy * ez - wz * ey),
        ay + (dwz * rx - dwx * rz) + (wz * ex - wx * ez),
        az + (dwx * ry - dwy * rx) + (wx * ey - wy * ex),
    )


@lazy_njit(cache=True, error_model='numpy', inline='always')
def rnea_core(
    P: np.ndarray,
    gz: float,
    sq: np.ndarray,
    cq: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    ws: np.ndarray,
    tau: np.ndarray,
) -> None:
    """Recursive Newton–Euler inverse dynamics, in place (no allocation).

    Parameters
    ----------
    P : ndarray, shape (n, >= ARM_COLS)
        Packed arm (:func:`pack_arm`).
    gz : float
        Gravity magnitude [m/s^2], acting against the arm's "up" vector; 0 disables gravity.
    sq, cq : ndarray, shape (n,)
        sin and cos of the joint angles.
    qd, qdd : ndarray, shape (n,)
        Joint velocities [rad/s] and accelerations [rad/s^2].
    ws : ndarray, shape (n, >= 6)
        Scratch space (overwritten).
    tau : ndarray, shape (n,)
        Output joint torques [N m].
    """
    n = P.shape[0]
    # Frame i-1 quantities: angular velocity w, angular acceleration dw, origin accel (ax..az).
    wx = 0.0
    wy = 0.0
    wz = 0.0
    dwx = 0.0
    dwy = 0.0
    dwz = 0.0
    # the base accelerates upwards: equivalent to gravity
    ax = gz * P[0, _UX]
    ay = gz * P[0, _UY]
    az = gz * P[0, _UZ]
    for i in range(n):
        c = cq[i]
        s = sq[i]
        qdi = qd[i]
        # in frame i-1: add the joint rate about z_{i-1} (dw uses the old w), then into frame i
        vx = dwx + wy * qdi
        vy = dwy - wx * qdi
        vz = dwz + qdd[i]
        wx, wy, wz = _into_frame(P, i, c, s, wx, wy, wz + qdi)
        dwx, dwy, dwz = _into_frame(P, i, c, s, vx, vy, vz)
        bx, by, bz = _into_frame(P, i, c, s, ax, ay, az)
        # origin acceleration a_i = R^T a_{i-1} + dw x p* + w x (w x p*), p* = origin i-1 ->
        # origin i in frame i; then the CoM's, a_i + dw x r_c + w x (w x r_c)
        ax, ay, az = _point_accel(
            bx, by, bz, dwx, dwy, dwz, wx, wy, wz, P[i, _PX], P[i, _PY], P[i, _PZ]
        )
        cx, cy, cz = _point_accel(
            ax, ay, az, dwx, dwy, dwz, wx, wy, wz, P[i, _CX], P[i, _CY], P[i, _CZ]
        )
        m = P[i, _M]
        ws[i, 0] = m * cx
        ws[i, 1] = m * cy
        ws[i, 2] = m * cz
        # Euler: I dw + w x (I w), about the CoM
        jx, jy, jz = _inertia_times(P, i, dwx, dwy, dwz)
        hx, hy, hz = _inertia_times(P, i, wx, wy, wz)
        ws[i, 3] = jx + (wy * hz - wz * hy)
        ws[i, 4] = jy + (wz * hx - wx * hz)
        ws[i, 5] = jz + (wx * hy - wy * hx)
    _backward(P, sq, cq, ws, tau, 0)


@lazy_njit(cache=True, error_model='numpy', inline='always')
def _backward(
    P: np.ndarray, sq: np.ndarray, cq: np.ndarray, ws: np.ndarray, tau: np.ndarray, stop: int
) -> None:
    # ws[i, 0:3] = m a_c (frame i), ws[i, 3:6] = I dw + w x I w (frame i).
    # Computes tau[i] for i = n-1 down to stop (tau[:stop] is left untouched).
    n = P.shape[0]
    fx = 0.0
    fy = 0.0
    fz = 0.0
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for i in range(n - 1, stop - 1, -1):
        if i < n - 1:
            # force/moment of link i+1 into frame i: R_{i+1} = Rz(q_{i+1}) B_{i+1}
            j = i + 1
            fx, fy, fz = _out_of_frame(P, j, cq[j], sq[j], fx, fy, fz)
            nx, ny, nz = _out_of_frame(P, j, cq[j], sq[j], nx, ny, nz)
        px = P[i, _PX]
        py = P[i, _PY]
        pz = P[i, _PZ]
        sx = px + P[i, _CX]
        sy = py + P[i, _CY]
        sz = pz + P[i, _CZ]
        Fx = ws[i, 0]
        Fy = ws[i, 1]
        Fz = ws[i, 2]
        # moment about origin i-1: R n_{i+1} + p* x R f_{i+1} + (p* + r_c) x F + N
        mx = nx + (py * fz - pz * fy) + (sy * Fz - sz * Fy) + ws[i, 3]
        my = ny + (pz * fx - px * fz) + (sz * Fx - sx * Fz) + ws[i, 4]
        mz = nz + (px * fy - py * fx) + (sx * Fy - sy * Fx) + ws[i, 5]
        fx = fx + Fx
        fy = fy + Fy
        fz = fz + Fz
        nx = mx
        ny = my
        nz = mz
        # joint axis z_{i-1} in frame i is R_i^T e_z, the last row of B_i's rotation
        tau[i] = P[i, _R20] * nx + P[i, _R21] * ny + P[i, _R22] * nz


@lazy_njit(cache=True, error_model='numpy', inline='always')
def mass_matrix_core(
    P: np.ndarray, sq: np.ndarray, cq: np.ndarray, ws: np.ndarray, D: np.ndarray
) -> None:
    """Joint-space inertia matrix by n acceleration-only Newton–Euler passes, in place.

    Column j is the torque for ``qdd = e_j`` at ``qd = 0`` without gravity.  Only its rows
    i >= j are computed (links before j are at rest, and the backward pass stops at link j);
    the upper triangle is the mirror image, so D is exactly symmetric.

    Parameters
    ----------
    P : ndarray, shape (n, >= ARM_COLS)
        Packed arm.
    sq, cq : ndarray, shape (n,)
        sin and cos of the joint angles.
    ws : ndarray, shape (n, >= 6)
        Scratch space.
    D : ndarray, shape (n, n)
        Output inertia matrix [kg m^2].
    """
    n = P.shape[0]
    for j in range(n):
        dwx = 0.0
        dwy = 0.0
        dwz = 0.0
        ax = 0.0
        ay = 0.0
        az = 0.0
        for i in range(j, n):
            c = cq[i]
            s = sq[i]
            vz = dwz + 1.0 if i == j else dwz
            dwx, dwy, dwz = _into_frame(P, i, c, s, dwx, dwy, vz)
            bx, by, bz = _into_frame(P, i, c, s, ax, ay, az)
            px = P[i, _PX]
            py = P[i, _PY]
            pz = P[i, _PZ]
            ax = bx + (dwy * pz - dwz * py)
            ay = by + (dwz * px - dwx * pz)
            az = bz + (dwx * py - dwy * px)
            rx = P[i, _CX]
            ry = P[i, _CY]
            rz = P[i, _CZ]
            m = P[i, _M]
            ws[i, 0] = m * (ax + (dwy * rz - dwz * ry))
            ws[i, 1] = m * (ay + (dwz * rx - dwx * rz))
            ws[i, 2] = m * (az + (dwx * ry - dwy * rx))
            ws[i, 3], ws[i, 4], ws[i, 5] = _inertia_times(P, i, dwx, dwy, dwz)
        _backward(P, sq, cq, ws, D[:, j], j)  # rows j..n-1: the lower triangle
    for j in range(n):
        for i in range(j + 1, n):
            D[j, i] = D[i, j]


@lazy_njit(cache=True, error_model='numpy', inline='always')
def cholesky_solve_core(D: np.ndarray, b: np.ndarray) -> bool:
    """Solve ``D x = b`` for symmetric positive definite D, in place.

    Only the lower triangle of D is read; it is overwritten by the Cholesky factor, and b by
    the solution.  Returns False (leaving b undefined) if D is not positive definite.
    """
    n = D.shape[0]
    for j in range(n):
        s = D[j, j]
        for k in range(j):
            s -= D[j, k] * D[j, k]
        if not s > 0.0:
            return False
        ljj = math.sqrt(s)
        D[j, j] = ljj
        for i in range(j + 1, n):
            s = D[i, j]
            for k in range(j):
                s -= D[i, k] * D[j, k]
            D[i, j] = s / ljj
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= D[i, k] * b[k]
        b[i] = s / D[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= D[k, i] * b[k]
        b[i] = s / D[i, i]
    return True


@lazy_njit(cache=True, error_model='numpy', inline='always')
def forward_dynamics_core(
    P: np.ndarray,
    gz: float,
    sq: np.ndarray,
    cq: np.ndarray,
    qd: np.ndarray,
    tau: np.ndarray,
    ws: np.ndarray,
    D: np.ndarray,
    zeros: np.ndarray,
    qdd: np.ndarray,
) -> bool:
    """Joint accelerations ``qdd = D^-1 (tau - C qd - g)``, in place (no allocation).

    Parameters
    ----------
    P, gz, sq, cq, qd : as :func:`rnea_core`.
    tau : ndarray, shape (n,)
        Applied joint torques [N m].
    ws : ndarray, shape (n, >= 6)
        Scratch space.
    D : ndarray, shape (n, n)
        Scratch space (receives the Cholesky factor of the inertia matrix).
    zeros : ndarray, shape (n,)
        Must hold zeros (used as qdd = 0 for the bias pass).
    qdd : ndarray, shape (n,)
        Output accelerations [rad/s^2].

    Returns
    -------
    bool
        False if the inertia matrix was not positive definite (qdd is then NaN).
    """
    n = P.shape[0]
    rnea_core(P, gz, sq, cq, qd, zeros, ws, qdd)
    for i in range(n):
        qdd[i] = tau[i] - qdd[i]
    mass_matrix_core(P, sq, cq, ws, D)
    if not cholesky_solve_core(D, qdd):
        qdd[:] = np.nan
        return False
    return True


@lazy_njit(cache=True, error_model='numpy')
def rnea_kernel(
    P: np.ndarray, gz: float, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> np.ndarray:
    """Allocating RNEA: joint torques [N m], shape (n,), for state (q, qd, qdd)."""
    tau = np.empty(P.shape[0])
    rnea_core(P, gz, np.sin(q), np.cos(q), qd, qdd, np.empty((P.shape[0], 6)), tau)
    return tau


@lazy_njit(cache=True, error_model='numpy')
def mass_matrix_kernel(P: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Allocating inertia matrix D(q) [kg m^2], shape (n, n)."""
    D = np.empty((P.shape[0], P.shape[0]))
    mass_matrix_core(P, np.sin(q), np.cos(q), np.empty((P.shape[0], 6)), D)
    return D


@lazy_njit(cache=True, error_model='numpy')
def forward_dynamics_kernel(
    P: np.ndarray, gz: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """Allocating forward dynamics: qdd [rad/s^2], shape (n,) (NaN if D is not PD)."""
    n = P.shape[0]
    qdd = np.empty(n)
    forward_dynamics_core(
        P, gz, np.sin(q), np.cos(q), qd, tau, np.empty((n, 6)), np.empty((n, n)), np.zeros(n), qdd
    )
    return qdd


# --------------------------------------------------------------------------------------------
# Typed wrappers
# --------------------------------------------------------------------------------------------


def _vec(arm: ArmParams, name: str, x: ArrayLike) -> np.ndarray:
    v = np.array(x, dtype=np.float64).reshape(-1)
    if v.shape != (arm.n,):
        raise PlantParameterError(f'{name}: expected shape ({arm.n},), got {v.shape}')
    return v


def rnea(
    arm: ArmParams, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, with_gravity: bool = True
) -> np.ndarray:
    """Inverse dynamics ``tau = D(q) qdd + C(q, qd) qd [+ g(q)]``.

    Parameters
    ----------
    arm : ArmParams
        n-joint arm.
    q, qd, qdd : array_like, shape (n,)
        Joint angles [rad], velocities [rad/s], accelerations [rad/s^2].
    with_gravity : bool
        Include the gravity torque g(q).

    Returns
    -------
    ndarray, shape (n,)
        Joint torques [N m].
    """
    gz = float(arm.gravity) if with_gravity else 0.0
    return rnea_kernel(
        pack_arm(arm), gz, _vec(arm, 'q', q), _vec(arm, 'qd', qd), _vec(arm, 'qdd', qdd)
    )


def mass_matrix(arm: ArmParams, q: ArrayLike) -> np.ndarray:
    """Joint-space inertia matrix D(q).

    Parameters
    ----------
    arm : ArmParams
        n-joint arm.
    q : array_like, shape (n,)
        Joint angles [rad].

    Returns
    -------
    ndarray, shape (n, n)
        Symmetric positive definite inertia matrix [kg m^2].
    """
    return mass_matrix_kernel(pack_arm(arm), _vec(arm, 'q', q))


def bias_forces(arm: ArmParams, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
    """Coriolis, centrifugal and gravity torques ``C(q, qd) qd + g(q)``.

    Parameters
    ----------
    arm : ArmParams
        n-joint arm.
    q, qd : array_like, shape (n,)
        Joint angles [rad] and velocities [rad/s].

    Returns
    -------
    ndarray, shape (n,)
        Bias torques [N m].
    """
    return rnea(arm, q, qd, np.zeros(arm.n), with_gravity=True)


def gravity_torque(arm: ArmParams, q: ArrayLike) -> np.ndarray:
    """Gravity torque g(q) = dV/dq, V the potential energy of the links.

    Parameters
    ----------
    arm : ArmParams
        n-joint arm (gravity ``arm.gravity`` against the world's z, see ``arm.base``).
    q : array_like, shape (n,)
        Joint angles [rad].

    Returns
    -------
    ndarray, shape (n,)
        Torque the joints must supply to hold the arm still [N m].
    """
    z = np.zeros(arm.n)
    return rnea(arm, q, z, z, with_gravity=True)


def forward_dynamics(arm: ArmParams, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> np.ndarray:
    """Joint accelerations from ``D(q) qdd = tau - C(q, qd) qd - g(q)``.

    Parameters
    ----------
    arm, q, qd
        As :func:`bias_forces`.
    tau : array_like, shape (n,)
        Applied joint torques [N m].

    Returns
    -------
    ndarray, shape (n,)
        Joint accelerations [rad/s^2].

    Raises
    ------
    PlantDivergedError
        If D(q) is not positive definite (only possible for non-finite input).
    """
    qdd = forward_dynamics_kernel(
        pack_arm(arm),
        float(arm.gravity),
        _vec(arm, 'q', q),
        _vec(arm, 'qd', qd),
        _vec(arm, 'tau', tau),
    )
    if not np.all(np.isfinite(qdd)):
        raise PlantDivergedError(
            'forward dynamics: inertia matrix not positive definite or non-finite state'
        )
    return qdd
