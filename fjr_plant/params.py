"""Frozen, validated parameter sets of the electro-mechanical plant (SPEC §1).

All arrays have shape ``(n,)`` (one entry per joint) unless stated otherwise; SI units.
The values live in ``config/robot.yaml``; :func:`plant_params_from_ros` builds these objects
from the flat, dotted ROS parameter names used there (and by the plant node).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping, TYPE_CHECKING

import numpy as np

from fjr_plant.errors import PlantParameterError

if TYPE_CHECKING:  # pragma: no cover
    from fjr_plant.sensor import SensorParams


def _vec(name: str, value: Any, n: int | None = None, *, positive: bool = False,
         nonnegative: bool = False) -> np.ndarray:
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
    """Rigid-link arm: standard DH geometry and link inertials.

    Attributes
    ----------
    d, a, alpha : ndarray, shape (n,)
        DH link offset [m], link length [m], link twist [rad];
        ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.
    mass : ndarray, shape (n,)
        Link masses [kg].
    com : ndarray, shape (n, 3)
        Centre of mass of link i in frame i (distal frame) [m].
    inertia : ndarray, shape (n, 3)
        Principal moments (Ixx, Iyy, Izz) about the CoM, along the axes of frame i [kg m^2].
    gravity : float
        Magnitude of gravity [m/s^2], acting along -z0.
    """

    d: np.ndarray
    a: np.ndarray
    alpha: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: float = 9.81

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.d.shape[0])

    def __post_init__(self) -> None:
        n = int(np.size(self.d))
        if n < 1:
            raise PlantParameterError('dh.d_m: at least one joint is needed')
        object.__setattr__(self, 'd', _vec('dh.d_m', self.d, n))
        object.__setattr__(self, 'a', _vec('dh.a_m', self.a, n))
        object.__setattr__(self, 'alpha', _vec('dh.alpha_rad', self.alpha, n))
        object.__setattr__(self, 'mass', _vec('link.mass_kg', self.mass, n, positive=True))
        com = np.array(self.com, dtype=float)
        if com.shape != (n, 3) or not np.all(np.isfinite(com)):
            raise PlantParameterError(f'link.com: expected finite shape ({n}, 3), got {com.shape}')
        com.setflags(write=False)
        object.__setattr__(self, 'com', com)
        inertia = np.array(self.inertia, dtype=float)
        if inertia.shape != (n, 3) or not np.all(np.isfinite(inertia)) or np.any(inertia < 0):
            raise PlantParameterError(
                f'link.inertia: expected finite, non-negative shape ({n}, 3), got {inertia!r}')
        # A rigid body's principal moments obey the triangle inequality.
        for i, (ixx, iyy, izz) in enumerate(inertia):
            if ixx + iyy < izz - 1e-12 or iyy + izz < ixx - 1e-12 or ixx + izz < iyy - 1e-12:
                raise PlantParameterError(
                    f'link.inertia of link {i + 1}: ({ixx}, {iyy}, {izz}) violates the '
                    'triangle inequality of a rigid body')
        inertia.setflags(write=False)
        object.__setattr__(self, 'inertia', inertia)
        if not (math.isfinite(self.gravity) and self.gravity >= 0):
            raise PlantParameterError(f'gravity_mps2: must be finite and >= 0, got {self.gravity}')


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
        names = {
            'R': ('motor.resistance_ohm', True), 'L': ('motor.inductance_h', True),
            'kb': ('motor.back_emf_v_s_per_rad', True),
            'km': ('motor.torque_constant_nm_per_a', True),
            'J': ('motor.rotor_inertia_kgm2', True),
            'B': ('motor.rotor_damping_nm_s_per_rad', False),
            'r': ('motor.gear_ratio', True), 'k': ('joint.stiffness_nm_per_rad', True),
        }
        for attr, (pname, strictly) in names.items():
            object.__setattr__(self, attr, _vec(pname, getattr(self, attr), n,
                                                positive=strictly, nonnegative=not strictly))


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

    amplitude: float = 1.0
    period: float = 10.0
    on_time: float = 5.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude):
            raise PlantParameterError('disturbance.amplitude_v: must be finite')
        if not (math.isfinite(self.period) and self.period > 0):
            raise PlantParameterError(f'disturbance.period_s: must be > 0, got {self.period}')
        if not (0.0 <= self.on_time <= self.period):
            raise PlantParameterError(
                f'disturbance.on_time_s: must lie in [0, period], got {self.on_time}')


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
        What the sensors report (:mod:`fjr_plant.sensor`; ideal by default).
    """

    joint_names: tuple[str, ...]
    arm: ArmParams
    motor: MotorParams
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    max_substep: float = 1e-4
    sensor: 'SensorParams' = field(default_factory=lambda: _sensor_default())

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.arm.n

    def __post_init__(self) -> None:
        names = tuple(str(s) for s in self.joint_names)
        object.__setattr__(self, 'joint_names', names)
        if len(names) != self.arm.n or self.motor.n != self.arm.n:
            raise PlantParameterError(
                f'joint_names ({len(names)}), DH ({self.arm.n}) and motor ({self.motor.n}) '
                'parameters must describe the same number of joints')
        if len(set(names)) != len(names) or not all(names):
            raise PlantParameterError(f'joint_names: must be unique and non-empty, got {names}')
        clash = sorted(set(names) & {f'{j}_motor' for j in names})
        if clash:
            raise PlantParameterError(f'joint_names: {clash} would collide with the motor entries '
                                      '<joint>_motor of /joint_states')
        if not (math.isfinite(self.max_substep) and self.max_substep > 0):
            raise PlantParameterError(
                f'integrator.max_substep_s: must be > 0, got {self.max_substep}')


#: Flat ROS parameter names of the physical model (as in config/robot.yaml).
ROBOT_PARAMETER_NAMES: tuple[str, ...] = (
    'joint_names', 'gravity_mps2', 'dh.d_m', 'dh.a_m', 'dh.alpha_rad', 'link.mass_kg',
    'link.com_x_m', 'link.com_y_m', 'link.com_z_m', 'link.ixx_kgm2', 'link.iyy_kgm2',
    'link.izz_kgm2', 'motor.resistance_ohm', 'motor.inductance_h', 'motor.back_emf_v_s_per_rad',
    'motor.torque_constant_nm_per_a', 'motor.rotor_inertia_kgm2',
    'motor.rotor_damping_nm_s_per_rad', 'motor.gear_ratio', 'joint.stiffness_nm_per_rad',
    'integrator.max_substep_s',
)

def _sensor_default() -> 'SensorParams':
    from fjr_plant.sensor import SensorParams
    return SensorParams()


#: Sensor parameter names with their defaults (ideal sensors).
SENSOR_DEFAULTS: dict[str, Any] = {
    'sensor.encoder_counts_per_rev': 0,
    'sensor.noise_rad': 0.0,
    'sensor.velocity': 'measured',
    'sensor.seed': 0,
}

#: Disturbance parameter names with their defaults (SPEC §1).
DISTURBANCE_DEFAULTS: dict[str, float] = {
    'disturbance.amplitude_v': 1.0,
    'disturbance.period_s': 10.0,
    'disturbance.on_time_s': 5.0,
}


def plant_params_from_ros(p: Mapping[str, Any]) -> PlantParams:
    """Build :class:`PlantParams` from flat ROS parameter values.

    Parameters
    ----------
    p : mapping
        Parameter name -> value, with every name of :data:`ROBOT_PARAMETER_NAMES`;
        the disturbance names of :data:`DISTURBANCE_DEFAULTS` are optional.

    Raises
    ------
    PlantParameterError
        Naming the first missing or invalid parameter.
    """
    missing = [k for k in ROBOT_PARAMETER_NAMES if k not in p]
    if missing:
        raise PlantParameterError(f'missing robot parameter(s): {", ".join(missing)}')
    n = len(p['joint_names'])

    def v(name: str) -> np.ndarray:
        return _vec(name, p[name], n)

    try:
        arm = ArmParams(
            d=v('dh.d_m'), a=v('dh.a_m'), alpha=v('dh.alpha_rad'), mass=v('link.mass_kg'),
            com=np.stack([v('link.com_x_m'), v('link.com_y_m'), v('link.com_z_m')], axis=1),
            inertia=np.stack([v('link.ixx_kgm2'), v('link.iyy_kgm2'), v('link.izz_kgm2')],
                             axis=1),
            gravity=float(p['gravity_mps2']),
        )
        motor = MotorParams(
            R=v('motor.resistance_ohm'), L=v('motor.inductance_h'),
            kb=v('motor.back_emf_v_s_per_rad'), km=v('motor.torque_constant_nm_per_a'),
            J=v('motor.rotor_inertia_kgm2'), B=v('motor.rotor_damping_nm_s_per_rad'),
            r=v('motor.gear_ratio'), k=v('joint.stiffness_nm_per_rad'),
        )
        dist = {k: float(p.get(k, dflt)) for k, dflt in DISTURBANCE_DEFAULTS.items()}
        disturbance = DisturbanceParams(amplitude=dist['disturbance.amplitude_v'],
                                        period=dist['disturbance.period_s'],
                                        on_time=dist['disturbance.on_time_s'])
        from fjr_plant.sensor import SensorParams
        sn = {k: p.get(k, dflt) for k, dflt in SENSOR_DEFAULTS.items()}
        sensor = SensorParams(counts_per_rev=sn['sensor.encoder_counts_per_rev'],
                              noise_rad=float(sn['sensor.noise_rad']),
                              velocity=str(sn['sensor.velocity']), seed=sn['sensor.seed'])
        return PlantParams(joint_names=tuple(p['joint_names']), arm=arm, motor=motor,
                           disturbance=disturbance,
                           max_substep=float(p['integrator.max_substep_s']), sensor=sensor)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, PlantParameterError):
            raise
        raise PlantParameterError(str(exc)) from exc
