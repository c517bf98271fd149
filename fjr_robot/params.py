"""Frozen, validated parameter sets of the electro-mechanical plant (SPEC §1).

All arrays have shape ``(n,)`` (one entry per joint) unless stated otherwise; SI units.
The values live in ``config/robot.yaml``; :func:`fjr_robot.from_ros.plant_params_from_ros`
builds these objects from the flat, dotted ROS parameter names used there (and by the plant
node).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from fjr_robot.errors import PlantParameterError
from fjr_robot.node_params_gen import (
    PlantNodeParams,
    PlantNodeParamsDisturbance,
    PlantNodeParamsIntegrator,
    PlantNodeParamsJoint,
    PlantNodeParamsLimits,
    PlantNodeParamsMotor,
)

if TYPE_CHECKING:  # pragma: no cover
    from fjr_robot.sensor import SensorParams

#: Every plant parameter's ROS name, by attribute (for the error messages).
_N = PlantNodeParams.names()


def _vec(
    name: str,
    value: Any,
    n: int | None = None,
    *,
    positive: bool = False,
    nonnegative: bool = False,
) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PlantParameterError(f'{name}: expected a list of numbers, got {value!r}') from exc
    if n is not None and arr.shape != (n,):
        raise PlantParameterError(f'{name}: expected {n} values (one per joint), got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise PlantParameterError(f'{name}: every value must be finite, got {arr.tolist()}')
    if positive and not np.all(arr > 0):
        raise PlantParameterError(f'{name}: every value must be > 0, got {arr.tolist()}')
    if nonnegative and not np.all(arr >= 0):
        raise PlantParameterError(f'{name}: every value must be >= 0, got {arr.tolist()}')
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ArmParams:
    """Rigid-link serial arm of revolute joints: joint frames and link inertials.

    Frame i (attached to link i) follows frame i-1 by the joint rotation about z_{i-1}, then a
    constant transform: ``T_i = T_{i-1} Rz(q_i) B_i``. Standard DH is the special case
    ``B_i = Tz(d_i) Tx(a_i) Rx(alpha_i)``; a URDF chain (:func:`fjr_robot.urdf.arm_from_urdf`)
    gives general ``B_i``.

    Give either the DH arrays ``d, a, alpha`` or ``frames`` (with ``base``).

    Attributes
    ----------
    mass : ndarray, shape (n,)
        Link masses [kg].
    com : ndarray, shape (n, 3)
        Centre of mass of link i in frame i [m].
    inertia : ndarray, shape (n, 3) or (n, 3, 3)
        Inertia about the CoM in the axes of frame i [kg m^2]: principal moments
        (Ixx, Iyy, Izz) along those axes, or the full symmetric tensor.
    gravity : float
        Magnitude of gravity [m/s^2], acting along -z of the world (``base`` frame's parent).
    d, a, alpha : ndarray, shape (n,), or None
        DH link offset [m], link length [m], link twist [rad] (None for a URDF arm).
    frames : ndarray, shape (n, 4, 4), or None
        The constant transforms ``B_i`` (derived from DH when not given).
    base : ndarray, shape (4, 4), or None
        Pose of frame 0 in the world (identity when not given: z0 vertical).
    """

    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: float = PlantNodeParams.gravity_mps2
    d: np.ndarray | None = None
    a: np.ndarray | None = None
    alpha: np.ndarray | None = None
    # None: derived in __post_init__, which always sets an ndarray (the type readers see)
    frames: np.ndarray = None  # type: ignore[assignment]
    base: np.ndarray = None  # type: ignore[assignment]

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.mass.shape[0])

    @property
    def is_dh(self) -> bool:
        """Whether the arm was given by standard DH parameters."""
        return self.d is not None

    @property
    def dh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The DH arrays ``(d, a, alpha)``, each shape (n,), or None for an arm given by frames."""
        if self.d is None or self.a is None or self.alpha is None:
            return None
        return self.d, self.a, self.alpha

    @property
    def inertia_tensor(self) -> np.ndarray:
        """Inertia tensors about the CoMs in frame i, shape (n, 3, 3) [kg m^2]."""
        if self.inertia.ndim == 3:
            return self.inertia
        out = np.zeros((self.n, 3, 3))
        for k in range(3):
            out[:, k, k] = self.inertia[:, k]
        return out

    @property
    def up(self) -> np.ndarray:
        """Unit vector opposite to gravity, in frame 0, shape (3,)."""
        return self.base[2, :3].copy()

    def __post_init__(self) -> None:
        n = int(np.size(self.mass))
        if n < 1:
            raise PlantParameterError(f'{_N.link.mass_kg}: at least one joint is needed')
        dh = (self.d, self.a, self.alpha)
        if all(x is not None for x in dh) == (self.frames is not None) or (
            any(x is None for x in dh) and any(x is not None for x in dh)
        ):
            raise PlantParameterError('arm: give either all of d, a, alpha (DH) or frames')
        object.__setattr__(self, 'mass', _vec(str(_N.link.mass_kg), self.mass, n, positive=True))
        if self.frames is None:
            object.__setattr__(self, 'd', _vec(str(_N.dh.d_m), self.d, n))
            object.__setattr__(self, 'a', _vec(str(_N.dh.a_m), self.a, n))
            object.__setattr__(self, 'alpha', _vec(str(_N.dh.alpha_rad), self.alpha, n))
            c, s = np.cos(self.alpha), np.sin(self.alpha)
            frames = np.zeros((n, 4, 4))
            frames[:, 0, 0] = 1.0
            frames[:, 1, 1], frames[:, 1, 2] = c, -s
            frames[:, 2, 1], frames[:, 2, 2] = s, c
            frames[:, 0, 3], frames[:, 2, 3] = self.a, self.d
            frames[:, 3, 3] = 1.0
        else:
            frames = _transforms('arm.frames', self.frames, (n, 4, 4))
        frames.setflags(write=False)
        object.__setattr__(self, 'frames', frames)
        base = _transforms('arm.base', np.eye(4) if self.base is None else self.base, (4, 4))
        base.setflags(write=False)
        object.__setattr__(self, 'base', base)
        com = np.array(self.com, dtype=float)
        if com.shape != (n, 3) or not np.all(np.isfinite(com)):
            raise PlantParameterError(f'link.com: expected finite shape ({n}, 3), got {com.shape}')
        com.setflags(write=False)
        object.__setattr__(self, 'com', com)
        inertia = np.array(self.inertia, dtype=float)
        if inertia.shape not in ((n, 3), (n, 3, 3)) or not np.all(np.isfinite(inertia)):
            raise PlantParameterError(
                f'link.inertia: expected finite shape ({n}, 3) or ({n}, 3, 3), got {inertia!r}'
            )
        if inertia.ndim == 3 and not np.array_equal(inertia, inertia.transpose(0, 2, 1)):
            raise PlantParameterError('link.inertia: the inertia tensors must be symmetric')
        # A rigid body's principal moments are >= 0 and obey the triangle inequality.
        moments = inertia if inertia.ndim == 2 else np.linalg.eigvalsh(inertia)
        for i, (ixx, iyy, izz) in enumerate(moments):
            tol = 1e-12 * max(1.0, ixx + iyy + izz)
            if (
                min(ixx, iyy, izz) < -tol
                or ixx + iyy < izz - tol
                or iyy + izz < ixx - tol
                or ixx + izz < iyy - tol
            ):
                raise PlantParameterError(
                    f'link.inertia of link {i + 1}: principal moments ({ixx}, {iyy}, {izz}) '
                    'are not those of a rigid body (>= 0, triangle inequality)'
                )
        inertia.setflags(write=False)
        object.__setattr__(self, 'inertia', inertia)
        if not (math.isfinite(self.gravity) and self.gravity >= 0):
            raise PlantParameterError(
                f'{_N.gravity_mps2}: must be finite and >= 0, got {self.gravity}'
            )


def _transforms(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Validated rigid homogeneous transform(s) of the given shape."""
    T = np.array(value, dtype=float)
    if T.shape != shape or not np.all(np.isfinite(T)):
        raise PlantParameterError(f'{name}: expected finite shape {shape}, got {T.shape}')
    R = T[..., :3, :3]
    ok = (
        np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
        and np.allclose(np.linalg.det(R), 1.0, atol=1e-9)
        and np.allclose(T[..., 3, :], [0, 0, 0, 1])
    )
    if not ok:
        raise PlantParameterError(
            f'{name}: not a rigid transform (rotation must be orthonormal, '
            'det +1; last row 0 0 0 1)'
        )
    return T


@dataclass(frozen=True)
class MotorParams:
    """Geared PM DC motors, transmissions and joint springs (diagonal matrices as vectors).

    Attributes
    ----------
    R : armature resistance [ohm]; L : armature inductance [H];
    kb : back-emf constant [V s/rad]; km : torque constant [N m/A];
    J : rotor inertia [kg m^2]; B : rotor viscous damping [N m s/rad];
    r : gear reduction (theta ~= r theta_m) [-]; k : joint stiffness [N m/rad].
    All ndarray, shape (n,).
    """

    R: np.ndarray
    L: np.ndarray
    kb: np.ndarray
    km: np.ndarray
    J: np.ndarray
    B: np.ndarray
    r: np.ndarray
    k: np.ndarray

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.R.shape[0])

    def __post_init__(self) -> None:
        n = int(np.size(self.R))
        for attr, pname in motor_fields(_N.motor, _N.joint).items():
            strictly = attr != 'B'  # the damping may be 0
            object.__setattr__(
                self,
                attr,
                _vec(
                    str(pname), getattr(self, attr), n, positive=strictly, nonnegative=not strictly
                ),
            )


def motor_fields(motor: PlantNodeParamsMotor, joint: PlantNodeParamsJoint) -> dict[str, Any]:
    """``{MotorParams field: value}`` of the ``motor.*`` and ``joint.*`` parameters.

    The one map between the two: from the node's struct it gives MotorParams' arguments; from
    :meth:`PlantNodeParams.names` each field's parameter name.
    """
    return {
        'R': motor.resistance_ohm,
        'L': motor.inductance_h,
        'kb': motor.back_emf_v_s_per_rad,
        'km': motor.torque_constant_nm_per_a,
        'J': motor.rotor_inertia_kgm2,
        'B': motor.rotor_damping_nm_s_per_rad,
        'r': motor.gear_ratio,
        'k': joint.stiffness_nm_per_rad,
    }


@dataclass(frozen=True)
class DisturbanceParams:
    """Voltage disturbance phi(t) on every motor (SPEC §1): a pulse train.

    phi(t) = amplitude while (t mod period) < on_time, else 0.

    Attributes
    ----------
    amplitude : float  [V]
    period : float  [s], > 0
    on_time : float  [s], in [0, period]
    """

    amplitude: float = PlantNodeParamsDisturbance.amplitude_v
    period: float = PlantNodeParamsDisturbance.period_s
    on_time: float = PlantNodeParamsDisturbance.on_time_s

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude):
            raise PlantParameterError(f'{_N.disturbance.amplitude_v}: must be finite')
        if not (math.isfinite(self.period) and self.period > 0):
            raise PlantParameterError(f'{_N.disturbance.period_s}: must be > 0, got {self.period}')
        if not (0.0 <= self.on_time <= self.period):
            raise PlantParameterError(
                f'{_N.disturbance.on_time_s}: must lie in [0, period], got {self.on_time}'
            )


@dataclass(frozen=True)
class DivergenceBounds:
    """Bounds beyond which the integrated state is declared diverged (``limits.*``).

    Attributes
    ----------
    theta_rad, theta_dot_rad_per_s, theta_m_rad, theta_m_dot_rad_per_s, current_a : float
        Bounds on |θ| [rad], |θ̇| [rad/s], |θm| [rad], |θ̇m| [rad/s], |Ia| [A], in the order of
        the state vector.
    """

    theta_rad: float = PlantNodeParamsLimits.theta_rad
    theta_dot_rad_per_s: float = PlantNodeParamsLimits.theta_dot_rad_per_s
    theta_m_rad: float = PlantNodeParamsLimits.theta_m_rad
    theta_m_dot_rad_per_s: float = PlantNodeParamsLimits.theta_m_dot_rad_per_s
    current_a: float = PlantNodeParamsLimits.current_a

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not v >= 0:  # as the limits.* specs' range: [0, ...]
                raise PlantParameterError(f'{getattr(_N.limits, f.name)}: must be >= 0, got {v}')


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant integrator needs.

    Attributes
    ----------
    joint_names : tuple of str, length n
    arm : ArmParams
    motor : MotorParams
    disturbance : DisturbanceParams
    max_substep : float
        RK4 substep bound [s]; n_sub = smallest integer with eps / n_sub <= max_substep.
    sensor : SensorParams
        What the sensors report (:mod:`fjr_robot.sensor`; ideal by default).
    description : str
        The URDF the arm was read from ('' for an arm given by DH parameters).
    bounds : DivergenceBounds
        Where the integrated state counts as diverged.
    """

    joint_names: tuple[str, ...]
    arm: ArmParams
    motor: MotorParams
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    max_substep: float = PlantNodeParamsIntegrator.max_substep_s
    sensor: 'SensorParams' = field(default_factory=lambda: _sensor_default())
    description: str = ''
    bounds: DivergenceBounds = field(default_factory=DivergenceBounds)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.arm.n

    def __post_init__(self) -> None:
        names = tuple(str(s) for s in self.joint_names)
        object.__setattr__(self, 'joint_names', names)
        if len(names) != self.arm.n or self.motor.n != self.arm.n:
            raise PlantParameterError(
                f'{_N.joint_names} ({len(names)}), DH ({self.arm.n}) and motor ({self.motor.n}) '
                'parameters must describe the same number of joints'
            )
        if len(set(names)) != len(names) or not all(names):
            raise PlantParameterError(
                f'{_N.joint_names}: must be unique and non-empty, got {names}'
            )
        clash = sorted(set(names) & {f'{j}{x}' for j in names for x in ('_motor', '_applied')})
        if clash:
            raise PlantParameterError(
                f'{_N.joint_names}: {clash} would collide with the motor '
                'entries <joint>_motor (or the applied-voltage entries <joint>_applied) of '
                '/joint_states'
            )
        if not (math.isfinite(self.max_substep) and self.max_substep > 0):
            raise PlantParameterError(
                f'{_N.integrator.max_substep_s}: must be > 0, got {self.max_substep}'
            )


#: Flat ROS parameter names of the arm's geometry and inertials in DH form (config/robot.yaml);
#: a plant given ``robot_description`` (a URDF) takes these from the URDF instead.
GEOMETRY_PARAMETER_NAMES: tuple[str, ...] = PlantNodeParams.group_names(
    _N.dh
) + PlantNodeParams.group_names(_N.link)


def _sensor_default() -> 'SensorParams':
    from fjr_robot.sensor import SensorParams

    return SensorParams()
