"""The arm as a URDF robot description (what every ROS tool learns a robot from).

Standard DH ``A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)`` maps onto URDF joints as follows: URDF
link ``link<i>`` is the frame right after joint i's rotation (``Rz(θ_i)`` applied to frame
i−1); the constant part ``F_i = Tz(d_i) Tx(a_i) Rx(α_i)`` is the origin of the next joint
(and of the fixed ``tool0`` joint after the last link). Link i's inertial (CoM and principal
inertia given in DH frame i) is therefore placed at ``F_i · com_i`` with the rotation of
``F_i`` (``rpy = (α_i, 0, 0)``). Each revolute joint turns about its z axis, as DH does, so a
URDF joint angle equals the DH θ_i.

The motors, gears and joint springs go into a ``<ros2_control>`` block: one joint each with a
``voltage`` command interface and position / velocity state interfaces, the motor parameters
as ``<param>``, and a ``transmission_interface/SimpleTransmission`` with
``mechanical_reduction`` = 1 / r (θ = r θm), as ros2_control-aware tools read them.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from fjr_plant.params import PlantParams

#: Joint limits written into the URDF (the model itself has none) [rad].
JOINT_LIMIT_RAD = math.pi


def _fmt(v: float) -> str:
    return repr(float(v))


def _xyz(v: np.ndarray) -> str:
    return ' '.join(_fmt(x) for x in v)


def fixed_part(d: float, a: float, alpha: float) -> np.ndarray:
    """``Tz(d) Tx(a) Rx(α)`` as a 4 × 4 homogeneous transform."""
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0, a], [0.0, c, -s, 0.0], [0.0, s, c, d],
                     [0.0, 0.0, 0.0, 1.0]])


def to_urdf(params: PlantParams, name: str = 'fjr_arm') -> str:
    """The URDF (XML text) of the arm, its motors and joints."""
    arm, m = params.arm, params.motor
    robot = ET.Element('robot', name=name)
    ET.SubElement(robot, 'link', name='base_link')
    parent, origin = 'base_link', np.eye(4)
    for i, joint in enumerate(params.joint_names):
        link = f'link{i + 1}'
        j = ET.SubElement(robot, 'joint', name=joint, type='revolute')
        ET.SubElement(j, 'parent', link=parent)
        ET.SubElement(j, 'child', link=link)
        ET.SubElement(j, 'origin', xyz=_xyz(origin[:3, 3]),
                      rpy=f'{_fmt(_roll(origin))} 0.0 0.0')
        ET.SubElement(j, 'axis', xyz='0 0 1')
        ET.SubElement(j, 'limit', lower=_fmt(-JOINT_LIMIT_RAD), upper=_fmt(JOINT_LIMIT_RAD),
                      effort=_fmt(1e3), velocity=_fmt(1e2))
        F = fixed_part(arm.d[i], arm.a[i], arm.alpha[i])
        el = ET.SubElement(robot, 'link', name=link)
        inertial = ET.SubElement(el, 'inertial')
        com = F @ np.append(arm.com[i], 1.0)
        ET.SubElement(inertial, 'origin', xyz=_xyz(com[:3]), rpy=f'{_fmt(arm.alpha[i])} 0.0 0.0')
        ET.SubElement(inertial, 'mass', value=_fmt(arm.mass[i]))
        ixx, iyy, izz = arm.inertia[i]
        ET.SubElement(inertial, 'inertia', ixx=_fmt(ixx), ixy='0.0', ixz='0.0', iyy=_fmt(iyy),
                      iyz='0.0', izz=_fmt(izz))
        parent, origin = link, F
    tool = ET.SubElement(robot, 'joint', name='tool0_joint', type='fixed')
    ET.SubElement(tool, 'parent', link=parent)
    ET.SubElement(tool, 'child', link='tool0')
    ET.SubElement(tool, 'origin', xyz=_xyz(origin[:3, 3]), rpy=f'{_fmt(_roll(origin))} 0.0 0.0')
    ET.SubElement(robot, 'link', name='tool0')
    rc = ET.SubElement(robot, 'ros2_control', name='fjr', type='system')
    hw = ET.SubElement(rc, 'hardware')
    ET.SubElement(hw, 'plugin').text = 'fjr/VoltageDrivenFlexibleJoints'
    ET.SubElement(hw, 'param', name='gravity_mps2').text = _fmt(arm.gravity)
    for i, joint in enumerate(params.joint_names):
        je = ET.SubElement(rc, 'joint', name=joint)
        ET.SubElement(je, 'command_interface', name='voltage')
        for s in ('position', 'velocity', 'motor_position', 'motor_velocity', 'current'):
            ET.SubElement(je, 'state_interface', name=s)
        for key, value in (('resistance_ohm', m.R[i]), ('inductance_h', m.L[i]),
                           ('back_emf_v_s_per_rad', m.kb[i]),
                           ('torque_constant_nm_per_a', m.km[i]),
                           ('rotor_inertia_kgm2', m.J[i]),
                           ('rotor_damping_nm_s_per_rad', m.B[i]),
                           ('gear_ratio', m.r[i]), ('stiffness_nm_per_rad', m.k[i])):
            ET.SubElement(je, 'param', name=key).text = _fmt(value)
        tr = ET.SubElement(rc, 'transmission', name=f'{joint}_transmission')
        ET.SubElement(tr, 'plugin').text = 'transmission_interface/SimpleTransmission'
        ET.SubElement(tr, 'actuator', name=f'{joint}_motor', role='actuator1')
        tj = ET.SubElement(tr, 'joint', name=joint, role='joint1')
        ET.SubElement(tj, 'mechanical_reduction').text = _fmt(1.0 / m.r[i])
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'


def _roll(T: np.ndarray) -> float:
    """The roll angle of a transform whose rotation is a pure Rx (as DH's F_i is)."""
    return math.atan2(T[2, 1], T[1, 1])


def link_frames(params: PlantParams, q: np.ndarray) -> list[np.ndarray]:
    """World poses (4 × 4) of ``link1`` … ``link<n>`` and ``tool0`` at joint angles ``q``.

    The URDF's own chain (rotation, then the next joint's origin), for ``/tf``.
    """
    arm = params.arm
    out = []
    T = np.eye(4)
    for i in range(params.n):
        c, s = math.cos(q[i]), math.sin(q[i])
        Rz = np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                       [0.0, 0.0, 0.0, 1.0]])
        T = T @ Rz
        out.append(T.copy())
        T = T @ fixed_part(arm.d[i], arm.a[i], arm.alpha[i])
    out.append(T)
    return out


def write_urdf(params: PlantParams, path: Path, name: str = 'fjr_arm') -> Path:
    """Write :func:`to_urdf` to ``path``."""
    Path(path).write_text(to_urdf(params, name))
    return Path(path)
