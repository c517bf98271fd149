"""The arm as a URDF robot description, both ways: fjr → URDF and URDF → fjr.

**fjr → URDF** (:func:`to_urdf`). fjr's chain is ``T_i = T_{i-1} Rz(q_i) B_i`` (standard DH is
``B_i = Tz(d_i) Tx(a_i) Rx(α_i)``, see :class:`~fjr_robot.params.ArmParams`). URDF link
``link<i>`` is the frame right after joint i's rotation (``T_{i-1} Rz(q_i)``); ``B_i`` is the
origin of the next joint (and of the fixed ``tool0`` joint after the last link); joint 1's
origin is the arm's base pose. Link i's inertial (CoM and inertia given in frame i) is
therefore placed at ``B_i · com_i`` with the rotation of ``B_i``. Each revolute joint turns
about its z axis, so a URDF joint angle equals fjr's θ_i.

The motors, gears and joint springs go into a ``<ros2_control>`` block: one joint each with a
``voltage`` command interface and position / velocity state interfaces, the motor parameters
as ``<param>`` (:data:`MOTOR_PARAMS`), and a ``transmission_interface/SimpleTransmission`` with
``mechanical_reduction`` = 1 / r (θ = r θm), as ros2_control-aware tools read them. Gravity
is the world's, not the robot's: it stays the plant's ``gravity_mps2`` parameter.

**URDF → fjr** (:func:`parse_urdf`, :func:`arm_from_urdf`, :func:`motor_params_from_urdf`).
Any serial chain of ``revolute`` / ``continuous`` joints, with any joint origins (``xyz``,
``rpy``) and axes, and any number of ``fixed`` joints: links joined by fixed joints form one
rigid body (masses, CoMs and inertia tensors combined). With ``Q_k`` the rotation taking z onto
joint k's axis and ``G_k`` the pose of joint k's frame (origin, then ``Q_k``) in the body it
hangs from, fjr's frames are ``base = G_1``, ``B_k = Q_kᵀ G_{k+1}`` and ``B_n = Q_nᵀ``; a URDF
joint angle is again fjr's θ_k. Branching chains, prismatic, floating, planar and mimic joints
are refused (fjr's model is a serial chain of revolute, elastic joints).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import functools
import math
from pathlib import Path
from typing import Any, Iterable, Sequence
from xml.etree import ElementTree as ET

import numpy as np
from numpy.typing import ArrayLike

from fjr_robot.errors import UrdfError
from fjr_robot.kinematics import link_transforms, rz
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_robot.params import ArmParams, PlantParams, motor_fields

#: Joint limits written into the URDF (the model itself has none) [rad].
JOINT_LIMIT_RAD = math.pi

#: ``<ros2_control>`` joint ``<param>`` name -> (flat plant parameter, MotorParams field).
#: The ``<param>`` name is the plant parameter's last part (``motor.gear_ratio``: ``gear_ratio``).
MOTOR_PARAMS: dict[str, tuple[str, str]] = {
    str(flat).rpartition('.')[2]: (str(flat), field)
    for field, flat in motor_fields(
        PlantNodeParams.names().motor, PlantNodeParams.names().joint
    ).items()
}

_MOVABLE = ('revolute', 'continuous')
_EZ = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------------
# small transform helpers
# --------------------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return repr(float(v) + 0.0)  # + 0.0: no "-0.0" in the file


def _xyz(v: Iterable[float]) -> str:
    return ' '.join(_fmt(x) for x in v)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's ``rpy``: ``Rz(yaw) Ry(pitch) Rx(roll)``, shape (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """The URDF ``rpy`` of a rotation matrix (inverse of :func:`rpy_matrix`)."""
    return (
        math.atan2(R[2, 1], R[2, 2]),
        math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2])),
        math.atan2(R[1, 0], R[0, 0]),
    )


def _transform(R: np.ndarray, p: ArrayLike) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _inverse(T: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    return _transform(R.T, -R.T @ T[:3, 3])


def axis_alignment(axis: np.ndarray) -> np.ndarray:
    """The rotation ``Q`` (3 × 3) with ``Q e_z = axis`` (unit), identity for +z exactly."""
    a = np.asarray(axis, dtype=float)
    if np.array_equal(a, _EZ):
        return np.eye(3)
    if a[0] == 0.0 and a[1] == 0.0 and a[2] < 0:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(_EZ, a)
    s2, c = float(v @ v), float(a[2])
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K * ((1.0 - c) / s2)


def axis_rotation(axis: np.ndarray, q: float) -> np.ndarray:
    """Rotation by ``q`` [rad] about the unit ``axis``, as a 4 × 4 transform."""
    if np.array_equal(axis, _EZ):
        return rz(q)
    Q = _transform(axis_alignment(axis), np.zeros(3))
    return Q @ rz(q) @ Q.T


# --------------------------------------------------------------------------------------------
# URDF → fjr
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class UrdfInertial:
    """A link's ``<inertial>``: mass [kg], CoM pose in the link frame, tensor [kg m^2]."""

    mass: float
    origin: np.ndarray  # (4, 4)
    tensor: np.ndarray  # (3, 3), in the axes of ``origin``


@dataclass(frozen=True)
class UrdfJoint:
    """A URDF ``<joint>``: origin in the parent link frame, unit axis (movable joints)."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,)


@dataclass(frozen=True)
class UrdfRobot:
    """What fjr reads from a URDF: links' inertials, joints, the ``<ros2_control>`` values.

    Attributes
    ----------
    name : str
    root : str
        The root link (the world-fixed base).
    inertials : dict of str to UrdfInertial or None
        Every link, in document order.
    joints : tuple of UrdfJoint
        Every joint, in document order.
    hardware : dict of str to dict of str to float
        Joint name -> ``<ros2_control>`` ``<param>`` values, plus ``mechanical_reduction``
        from its ``SimpleTransmission``.
    text : str
        The URDF text itself.
    chain : tuple of UrdfJoint
        The movable joints, base to tip.
    bodies : tuple of dict of str to ndarray
        The rigid bodies, the base's first, then the one each joint of ``chain`` moves: its
        links (the joint's child and what is fixed to it) with their poses (4 × 4) in the
        frame of the body's first link.
    """

    name: str
    root: str
    inertials: dict[str, UrdfInertial | None]
    joints: tuple[UrdfJoint, ...]
    hardware: dict[str, dict[str, float]]
    text: str
    chain: tuple[UrdfJoint, ...]
    bodies: tuple[dict[str, np.ndarray], ...]


def _floats(el: ET.Element | None, attr: str, default: str, n: int, where: str) -> np.ndarray:
    raw = default if el is None else el.get(attr, default)
    try:
        v = np.array([float(x) for x in raw.split()])
    except ValueError as exc:
        raise UrdfError(f'{where}: {attr}={raw!r} is not {n} numbers') from exc
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise UrdfError(f'{where}: {attr}={raw!r} is not {n} finite numbers')
    return v


def _origin(el: ET.Element | None, where: str) -> np.ndarray:
    o = None if el is None else el.find('origin')
    xyz = _floats(o, 'xyz', '0 0 0', 3, where)
    rpy = _floats(o, 'rpy', '0 0 0', 3, where)
    return _transform(rpy_matrix(*rpy), xyz)


def _inertial(link: ET.Element, where: str) -> UrdfInertial | None:
    el = link.find('inertial')
    if el is None:
        return None
    mass = _floats(el.find('mass'), 'value', '0', 1, f'{where} <mass>')[0]
    i = el.find('inertia')
    v = {
        k: (_floats(i, k, '0', 1, f'{where} <inertia>')[0])
        for k in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')
    }
    tensor = np.array(
        [
            [v['ixx'], v['ixy'], v['ixz']],
            [v['ixy'], v['iyy'], v['iyz']],
            [v['ixz'], v['iyz'], v['izz']],
        ]
    )
    if mass < 0:
        raise UrdfError(f'{where}: negative mass {mass}')
    return UrdfInertial(float(mass), _origin(el, where), tensor)


def _hardware(root: ET.Element) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for rc in root.findall('ros2_control'):
        for j in rc.findall('joint'):
            vals = out.setdefault(j.get('name', ''), {})
            for p in j.findall('param'):
                try:
                    vals[p.get('name', '')] = float((p.text or '').strip())
                except ValueError as exc:
                    raise UrdfError(
                        f'ros2_control joint {j.get("name")!r}: param '
                        f'{p.get("name")!r} = {p.text!r} is not a number'
                    ) from exc
        for tr in rc.findall('transmission'):
            for j in tr.findall('joint'):
                red = j.find('mechanical_reduction')
                if red is not None:
                    out.setdefault(j.get('name', ''), {})['mechanical_reduction'] = float(
                        (red.text or '').strip()
                    )
    return out


@functools.lru_cache(maxsize=16)
def parse_urdf(text: str) -> UrdfRobot:
    """Read a URDF (XML text).

    Raises
    ------
    UrdfError
        If the text is not a URDF fjr can model, naming the element.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f'robot description is not valid XML: {exc}') from exc
    if root.tag != 'robot':
        raise UrdfError(f'robot description: root element is <{root.tag}>, not <robot>')
    inertials = {}
    for link in root.findall('link'):
        name = link.get('name')
        if not name or name in inertials:
            raise UrdfError(f'link names must be unique and non-empty, got {name!r}')
        inertials[name] = _inertial(link, f'link {name!r}')
    joints = []
    for el in root.findall('joint'):
        name, jtype = el.get('name', ''), el.get('type', '')
        where = f'joint {name!r}'
        parent, child = el.find('parent'), el.find('child')
        if parent is None or child is None:
            raise UrdfError(f'{where}: needs <parent link=…> and <child link=…>')
        p, c = parent.get('link', ''), child.get('link', '')
        for link_name in (p, c):
            if link_name not in inertials:
                raise UrdfError(f'{where}: unknown link {link_name!r}')
        if jtype not in (*_MOVABLE, 'fixed'):
            raise UrdfError(
                f'{where}: type {jtype!r} is not supported: fjr models serial '
                'chains of revolute joints (revolute, continuous, fixed)'
            )
        if el.find('mimic') is not None:
            raise UrdfError(f'{where}: mimic joints are not supported')
        axis = _floats(el.find('axis'), 'xyz', '1 0 0', 3, where)
        norm = float(np.linalg.norm(axis))
        if jtype in _MOVABLE and not norm > 0:
            raise UrdfError(f'{where}: axis must be non-zero')
        joints.append(
            UrdfJoint(name, jtype, p, c, _origin(el, where), axis / norm if norm > 0 else axis)
        )
    children = {j.child for j in joints}
    if len(children) != len(joints):
        raise UrdfError('a link is the child of more than one joint: not a tree')
    roots = [name for name in inertials if name not in children]
    if len(roots) != 1:
        raise UrdfError(f'expected one root link, found {roots}')
    chain, bodies = _chain(tuple(joints), roots[0])
    return UrdfRobot(
        root.get('name', ''),
        roots[0],
        inertials,
        tuple(joints),
        _hardware(root),
        text,
        chain,
        bodies,
    )


def _rigid_body(joints: tuple[UrdfJoint, ...], link: str) -> dict[str, np.ndarray]:
    """The links fixed to ``link`` (itself included) with their poses in its frame."""
    poses = {link: np.eye(4)}
    todo = [link]
    while todo:
        cur = todo.pop()
        for j in joints:
            if j.parent == cur and j.type == 'fixed':
                poses[j.child] = poses[cur] @ j.origin
                todo.append(j.child)
    return poses


def _chain(
    joints: tuple[UrdfJoint, ...], root: str
) -> tuple[tuple[UrdfJoint, ...], tuple[dict[str, np.ndarray], ...]]:
    """The movable joints base to tip, and the rigid bodies (body 0 is the base's)."""
    bodies = [_rigid_body(joints, root)]
    chain: list[UrdfJoint] = []
    while True:
        nxt = [j for j in joints if j.type in _MOVABLE and j.parent in bodies[-1]]
        if not nxt:
            break
        if len(nxt) > 1:
            raise UrdfError(
                f'joints {[j.name for j in nxt]} branch from one body: fjr models a serial chain'
            )
        chain.append(nxt[0])
        bodies.append(_rigid_body(joints, nxt[0].child))
    movable = [j.name for j in joints if j.type in _MOVABLE]
    if len(movable) != len(chain):
        stray = sorted(set(movable) - {j.name for j in chain})
        raise UrdfError(f'joints {stray} are not on the serial chain from {root!r}')
    if not chain:
        raise UrdfError('the robot has no revolute joint')
    return tuple(chain), tuple(bodies)


def _combined(
    robot: UrdfRobot, body: dict[str, np.ndarray]
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, CoM (3,) and inertia tensor about it (3, 3) of a rigid body, in its frame."""
    parts = [
        (body[name] @ inr.origin, inr)
        for name, inr in robot.inertials.items()
        if name in body and inr is not None and inr.mass > 0
    ]
    mass = sum(inr.mass for _, inr in parts)
    if not mass > 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = sum(inr.mass * T[:3, 3] for T, inr in parts) / mass
    tensor = np.zeros((3, 3))
    for T, inr in parts:
        R, d = T[:3, :3], T[:3, 3] - com
        tensor += R @ inr.tensor @ R.T + inr.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return float(mass), com, tensor


def arm_from_urdf(
    robot: UrdfRobot, gravity: float = PlantNodeParams.gravity_mps2
) -> tuple[tuple[str, ...], ArmParams]:
    """The fjr arm of a URDF chain (see the module docstring for the frames).

    Parameters
    ----------
    robot : UrdfRobot
    gravity : float
        Gravity magnitude [m/s^2] along -z of the URDF's root link.

    Returns
    -------
    joint_names : tuple of str
        The movable joints, base to tip.
    arm : ArmParams
        Frames ``B_k``, ``base``, and each moving body's mass, CoM and inertia tensor in
        fjr frame k.

    Raises
    ------
    UrdfError
        If a moving body has no mass.
    """
    chain, bodies = robot.chain, robot.bodies
    n = len(chain)
    Q = [_transform(axis_alignment(j.axis), np.zeros(3)) for j in chain]
    # G[k]: pose of joint k's frame (origin, then Q_k) in the body it hangs from
    G = [bodies[k][j.parent] @ j.origin @ Q[k] for k, j in enumerate(chain)]
    frames = np.empty((n, 4, 4))
    mass, com, tensor = np.empty(n), np.empty((n, 3)), np.empty((n, 3, 3))
    for k, j in enumerate(chain):
        frames[k] = Q[k].T @ G[k + 1] if k + 1 < n else Q[k].T
        m, c, inertia = _combined(robot, bodies[k + 1])
        if not m > 0:
            raise UrdfError(
                f'the body moved by joint {j.name!r} (link {j.child!r} and the '
                'links fixed to it) has no mass: fjr needs every moving body massive'
            )
        L = _inverse(frames[k]) @ Q[k].T  # pose of the body's link frame in fjr frame k
        R = L[:3, :3]
        mass[k], com[k] = m, (L @ np.append(c, 1.0))[:3]
        full = R @ inertia @ R.T
        tensor[k] = (full + full.T) / 2
    arm = ArmParams(mass=mass, com=com, inertia=tensor, gravity=gravity, frames=frames, base=G[0])
    return tuple(j.name for j in chain), arm


def motor_params_from_urdf(robot: UrdfRobot) -> dict[str, list[float]]:
    """The flat ``motor.*`` / ``joint.*`` plant parameters from the ``<ros2_control>`` block.

    Each movable joint needs every :data:`MOTOR_PARAMS` name, except ``gear_ratio`` when its
    transmission gives ``mechanical_reduction`` (r = 1 / reduction); given both, they must agree.

    Raises
    ------
    UrdfError
        Naming the joint and the missing or inconsistent values.
    """
    out: dict[str, list[float]] = {flat: [] for flat, _ in MOTOR_PARAMS.values()}
    for j in robot.chain:
        hw = dict(robot.hardware.get(j.name, {}))
        red = hw.pop('mechanical_reduction', None)
        if red is not None:
            if not red > 0:
                raise UrdfError(f'joint {j.name!r}: mechanical_reduction must be > 0, got {red}')
            r = 1.0 / red
            if 'gear_ratio' in hw and not math.isclose(hw['gear_ratio'], r, rel_tol=1e-12):
                raise UrdfError(
                    f'joint {j.name!r}: gear_ratio {hw["gear_ratio"]} and '
                    f'mechanical_reduction {red} disagree (r = 1 / reduction)'
                )
            hw.setdefault('gear_ratio', r)
        missing = [name for name in MOTOR_PARAMS if name not in hw]
        if missing:
            raise UrdfError(
                f'joint {j.name!r}: the <ros2_control> block lacks '
                f'{", ".join(missing)} (a <param> each)'
            )
        for name, (flat, _) in MOTOR_PARAMS.items():
            out[flat].append(hw[name])
    return out


def read_urdf(path: Path) -> UrdfRobot:
    """:func:`parse_urdf` of a file (errors name the file)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise UrdfError(f'{path}: cannot read: {exc.strerror}') from exc
    try:
        return parse_urdf(text)
    except UrdfError as exc:
        raise UrdfError(f'{path}: {exc}') from exc


# --------------------------------------------------------------------------------------------
# fjr → URDF, and the URDF's frames
# --------------------------------------------------------------------------------------------


def _origin_el(parent: ET.Element, T: np.ndarray) -> None:
    ET.SubElement(parent, 'origin', xyz=_xyz(T[:3, 3]), rpy=_xyz(matrix_rpy(T[:3, :3])))


def sim_plant_hardware_params(params: PlantParams) -> dict[str, str]:
    """The ``fjr/SimPlant`` ``<hardware><param>`` entries of a generated URDF.

    The model's settings that are neither the arm nor the motors (gravity, integrator,
    disturbance, sensor model, divergence bounds), so that the URDF alone gives the SimPlant.
    """
    d, sp, b = params.disturbance, params.sensor, params.bounds
    n = PlantNodeParams.names()
    values: dict[str, Any] = {
        str(k): v
        for k, v in (
            (n.gravity_mps2, params.arm.gravity),
            (n.integrator.max_substep_s, params.max_substep),
            (n.disturbance.amplitude_v, d.amplitude),
            (n.disturbance.period_s, d.period),
            (n.disturbance.on_time_s, d.on_time),
            (n.sensor.encoder_counts_per_rev, sp.counts_per_rev),
            (n.sensor.noise_rad, sp.noise_rad),
            (n.sensor.velocity, sp.velocity),
            (n.sensor.seed, sp.seed),
        )
    }
    values.update({getattr(n.limits, f.name): getattr(b, f.name) for f in fields(b)})
    return {k: v if isinstance(v, str) else repr(v) for k, v in values.items()}


def to_urdf(params: PlantParams, name: str = 'fjr_arm') -> str:
    """The URDF (XML text) of the plant: the one it was read from, else generated.

    The generated URDF follows fjr's frames (module docstring) and names the links
    ``base_link``, ``link1`` … ``link<n>``, ``tool0``; ``name`` is the robot's name.
    """
    if params.description:
        return params.description
    arm, m = params.arm, params.motor
    robot = ET.Element('robot', name=name)
    ET.SubElement(robot, 'link', name='base_link')
    parent, origin = 'base_link', arm.base
    tensor = arm.inertia_tensor
    for i, joint in enumerate(params.joint_names):
        link = f'link{i + 1}'
        j = ET.SubElement(robot, 'joint', name=joint, type='revolute')
        ET.SubElement(j, 'parent', link=parent)
        ET.SubElement(j, 'child', link=link)
        _origin_el(j, origin)
        ET.SubElement(j, 'axis', xyz='0 0 1')
        ET.SubElement(
            j,
            'limit',
            lower=_fmt(-JOINT_LIMIT_RAD),
            upper=_fmt(JOINT_LIMIT_RAD),
            effort=_fmt(1e3),
            velocity=_fmt(1e2),
        )
        F = arm.frames[i]
        el = ET.SubElement(robot, 'link', name=link)
        inertial = ET.SubElement(el, 'inertial')
        _origin_el(inertial, _transform(F[:3, :3], (F @ np.append(arm.com[i], 1.0))[:3]))
        ET.SubElement(inertial, 'mass', value=_fmt(arm.mass[i]))
        It = tensor[i]
        ET.SubElement(
            inertial,
            'inertia',
            ixx=_fmt(It[0, 0]),
            ixy=_fmt(It[0, 1]),
            ixz=_fmt(It[0, 2]),
            iyy=_fmt(It[1, 1]),
            iyz=_fmt(It[1, 2]),
            izz=_fmt(It[2, 2]),
        )
        parent, origin = link, F
    tool = ET.SubElement(robot, 'joint', name='tool0_joint', type='fixed')
    ET.SubElement(tool, 'parent', link=parent)
    ET.SubElement(tool, 'child', link='tool0')
    _origin_el(tool, origin)
    ET.SubElement(robot, 'link', name='tool0')
    rc = ET.SubElement(robot, 'ros2_control', name='fjr', type='system')
    hw = ET.SubElement(rc, 'hardware')
    ET.SubElement(hw, 'plugin').text = 'fjr/SimPlant'
    for key, value in sim_plant_hardware_params(params).items():
        ET.SubElement(hw, 'param', name=key).text = value
    for i, joint in enumerate(params.joint_names):
        je = ET.SubElement(rc, 'joint', name=joint)
        ET.SubElement(je, 'command_interface', name='voltage')
        for s in ('position', 'velocity', 'motor_position', 'motor_velocity', 'current'):
            ET.SubElement(je, 'state_interface', name=s)
        for key, (_, field) in MOTOR_PARAMS.items():
            ET.SubElement(je, 'param', name=key).text = _fmt(getattr(m, field)[i])
        tr = ET.SubElement(rc, 'transmission', name=f'{joint}_transmission')
        ET.SubElement(tr, 'plugin').text = 'transmission_interface/SimpleTransmission'
        ET.SubElement(tr, 'actuator', name=f'{joint}_motor', role='actuator1')
        tj = ET.SubElement(tr, 'joint', name=joint, role='joint1')
        ET.SubElement(tj, 'mechanical_reduction').text = _fmt(1.0 / m.r[i])
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'


@dataclass(frozen=True)
class TfEdge:
    """One URDF joint as ``/tf`` sees it: ``T = origin · Rot(axis, θ[joint])``."""

    parent: str
    child: str
    origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,)
    joint: int | None  # index into θ; None for a fixed joint


@functools.lru_cache(maxsize=16)
def _edges(description: str, joint_names: tuple[str, ...]) -> tuple[TfEdge, ...]:
    robot = parse_urdf(description)
    index = {name: i for i, name in enumerate(joint_names)}
    return tuple(
        TfEdge(j.parent, j.child, j.origin, j.axis, index.get(j.name)) for j in robot.joints
    )


def tf_edges(params: PlantParams) -> tuple[TfEdge, ...]:
    """Every joint of the plant's URDF (:func:`to_urdf`), in its order."""
    if params.description:
        return _edges(params.description, params.joint_names)
    arm = params.arm
    out, parent, origin = [], 'base_link', arm.base
    for i in range(params.n):
        out.append(TfEdge(parent, f'link{i + 1}', origin, _EZ, i))
        parent, origin = f'link{i + 1}', arm.frames[i]
    out.append(TfEdge(parent, 'tool0', origin, _EZ, None))
    return tuple(out)


def joint_transforms(params: PlantParams, q: Sequence[float]) -> list[tuple[str, str, np.ndarray]]:
    """``(parent, child, 4 × 4 transform)`` of every URDF joint at angles ``q`` [rad]."""
    return [
        (
            e.parent,
            e.child,
            e.origin if e.joint is None else e.origin @ axis_rotation(e.axis, float(q[e.joint])),
        )
        for e in tf_edges(params)
    ]


def link_frames(params: PlantParams, q: np.ndarray) -> list[np.ndarray]:
    """World poses (4 × 4) of the frames right after each joint's rotation, then the tip.

    ``T_{i-1} Rz(q_i)`` for i = 1 … n, then ``T_n`` (for fjr's own URDF: ``link1`` …
    ``link<n>`` and ``tool0``), from :func:`fjr_robot.kinematics.link_transforms`.
    """
    T = link_transforms(params.arm, q)
    starts = [params.arm.base, *T[:-1]]
    return [start @ rz(float(qi)) for start, qi in zip(starts, q)] + [T[-1]]


def write_urdf(params: PlantParams, path: Path, name: str = 'fjr_arm') -> Path:
    """Write :func:`to_urdf` to ``path``."""
    Path(path).write_text(to_urdf(params, name))
    return Path(path)
