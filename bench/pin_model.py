"""A pinocchio Model of an fjr arm, built from the standard-DH parameters (benchmark only).

Standard DH (SPEC §1): ``A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)`` maps frame i to frame i-1;
joint i rotates about z_{i-1}; link i's body frame is frame i (its distal end), where its CoM
and principal inertia are given.

Pinocchio mapping: joint i is a revolute-Z joint whose frame coincides with DH frame i-1 at
θ_i = 0 and rotates with θ_i (so it equals ``frame_{i-1} · Rz(θ_i)``). Frame i is then fixed in
that joint frame at ``M_i = Tz(d_i) Tx(a_i) Rx(α_i)``, which is also the placement of joint
i+1 relative to joint i. Link i's inertia (CoM c_i, diagonal I_i in frame i) is expressed in
the joint frame as ``M_i.act(Inertia(m_i, c_i, diag(I_i)))``. Gravity along -z0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from fjr_robot.params import ArmParams


def dh_placement(d: float, a: float, alpha: float) -> pin.SE3:
    """``Tz(d) Tx(a) Rx(alpha)`` as an SE3 (rotation Rx(alpha), translation (a, 0, d))."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(rot, np.array([a, 0.0, d]))


def pinocchio_model(arm: ArmParams, naive_inertia: bool = False) -> pin.Model:
    """Pinocchio model of the n-joint standard-DH arm (gravity ``arm.gravity`` along -z0).

    ``naive_inertia=True`` builds a deliberately wrong model (link inertia taken as if given in
    the joint frame, i.e. in DH frame i-1): the negative control of the cross-check.
    """
    model = pin.Model()
    model.name = 'fjr_arm'
    parent = 0
    placement = pin.SE3.Identity()  # joint 1 frame = DH frame 0 (the base)
    for i in range(arm.n):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f'joint{i + 1}')
        m_i = dh_placement(float(arm.d[i]), float(arm.a[i]), float(arm.alpha[i]))
        inertia_i = pin.Inertia(
            float(arm.mass[i]),
            np.array(arm.com[i], dtype=float),
            np.diag(np.array(arm.inertia[i], dtype=float)),
        )
        model.appendBodyToJoint(
            jid, inertia_i if naive_inertia else m_i.act(inertia_i), pin.SE3.Identity()
        )
        model.addFrame(pin.Frame(f'link{i + 1}', jid, 0, m_i, pin.FrameType.BODY))
        parent = jid
        placement = m_i
    model.gravity = pin.Motion(np.array([0.0, 0.0, -float(arm.gravity)]), np.zeros(3))
    return model
