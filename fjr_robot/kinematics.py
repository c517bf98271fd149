"""Forward kinematics of the arm (SPEC §1): ``T_i = T_{i-1} Rz(q_i) B_i``, ``T_0 = base``.

Standard DH is ``B_i = Tz(d_i) Tx(a_i) Rx(alpha_i)`` with the base at the world origin
(z0 vertical); frame i sits at the distal end of link i.  These functions are plain NumPy,
written literally from the transform product (for DH from the DH product itself), and serve
both the energy bookkeeping and as an independent reference for the Newton–Euler kernels of
:mod:`fjr_robot.dynamics`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from fjr_robot.errors import PlantParameterError
from fjr_robot.params import ArmParams


def _joint_vector(arm: ArmParams, q: ArrayLike) -> np.ndarray:
    qv = np.asarray(q, dtype=float).reshape(-1)
    if qv.shape != (arm.n,):
        raise PlantParameterError(f'q: expected {arm.n} joint angles, got shape {qv.shape}')
    return qv


def rz(q: float) -> np.ndarray:
    """``Rz(q)``, a rotation by ``q`` [rad] about z, as a 4 × 4 homogeneous transform."""
    c, s = math.cos(q), math.sin(q)
    return np.array(
        [[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """One standard-DH link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``.

    Parameters
    ----------
    theta : float
        Joint angle [rad].
    d, a : float
        Link offset and link length [m].
    alpha : float
        Link twist [rad].

    Returns
    -------
    ndarray, shape (4, 4)
        Homogeneous transform of frame i relative to frame i-1.
    """
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    rz = np.array(
        [[ct, -st, 0.0, 0.0], [st, ct, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )
    tz = np.eye(4)
    tz[2, 3] = d
    tx = np.eye(4)
    tx[0, 3] = a
    rx = np.array(
        [[1.0, 0.0, 0.0, 0.0], [0.0, ca, -sa, 0.0], [0.0, sa, ca, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )
    return rz @ tz @ tx @ rx


def link_transforms(arm: ArmParams, q: ArrayLike) -> np.ndarray:
    """Poses of all link frames in the base frame.

    Parameters
    ----------
    arm : ArmParams
        Geometry (n joints).
    q : array_like, shape (n,)
        Joint angles [rad].

    Returns
    -------
    ndarray, shape (n, 4, 4)
        ``T[i] = T_{i+1}``, the pose of frame i+1 in the world (for DH ``A_1 ... A_{i+1}``;
        rotation part dimensionless, translation [m]).
    """
    qv = _joint_vector(arm, q)
    out = np.empty((arm.n, 4, 4))
    dh = arm.dh
    t = np.eye(4) if dh is not None else arm.base
    for i in range(arm.n):
        if dh is not None:
            d, a, alpha = dh
            t = t @ dh_transform(qv[i], d[i], a[i], alpha[i])
        else:
            t = t @ rz(float(qv[i])) @ arm.frames[i]
        out[i] = t
    return out


def com_positions(arm: ArmParams, q: ArrayLike) -> np.ndarray:
    """Centres of mass of all links in the base frame.

    Parameters
    ----------
    arm : ArmParams
        DH geometry and link CoMs (``arm.com[i]`` in frame i) [m].
    q : array_like, shape (n,)
        Joint angles [rad].

    Returns
    -------
    ndarray, shape (n, 3)
        CoM of link i in the world [m] (frame 0 for DH).
    """
    t = link_transforms(arm, q)
    return np.einsum('ijk,ik->ij', t[:, :3, :3], arm.com) + t[:, :3, 3]
