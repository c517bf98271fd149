"""The hardware interface: what the controller manager asks of a robot, simulated or real.

ROS-free and plant-free (the controller side may import it). The shape is ros2_control's
``hardware_interface::SystemInterface`` reduced to what a voltage-driven arm needs: a
lifecycle (init, configure, activate, deactivate, cleanup, error) and one ``read`` / one
``write`` per control period, called by the manager's loop in this order::

    sample_k = hw.read(t_k, period)          # measurements taken at t_k
    v_k      = [c.update(JointInputs.of(sample_k, j), reference_j, dt_j) ...]  # pure
    hw.write(t, period, v_k)                 # v_k applied from now until the next write

(``fjr_manager.loop.ControlLoop`` is that loop; docs/manager.md the guide for driver
writers.)

A class implementing it is chosen by the ``<ros2_control><hardware><plugin>`` element of the
robot description or by the manager's ``hardware.plugin`` parameter, either by a registered
name (``fjr/SimPlant``, ``fjr/Mock``, ``fjr/TopicBridge``) or as ``module:Class``.

Rules every implementation keeps (the manager relies on them; a driver author must too):

- ``read`` returns the measurements of one instant, stamped with that instant
  (:attr:`JointSample.stamp_ns`, on the manager's clock: simulated time in lockstep, see
  below in real time), every array of shape (n,) and finite (else the manager writes 0 V to
  every motor and stops). It never returns a sample older than the previous one.
- ``write`` takes one finite voltage per joint [V], in :attr:`HardwareInfo.joint_names`
  order, to hold until the next ``write``. The manager clips nothing: the controllers do.
- Any exception from ``read``/``write`` is a hardware fault (raise :class:`HardwareError`
  with a message a user can act on): the manager calls :meth:`HardwareInterface.on_error`,
  which must leave 0 V on every motor it can reach, and stops. ``on_init`` raises
  ``ValueError`` naming a bad parameter; ``on_configure`` ``HardwareError`` or
  ``ValueError`` (the manager then exits 2, naming the plugin).
- :meth:`HardwareInterface.on_deactivate` must leave 0 V on every motor.
- In lockstep the manager's time is simulated: ``read(t_k, ε)`` with t_k = k·period_ns, and
  a simulated hardware advances its model by ``period`` with the voltages last written
  before it returns the sample. In real time the manager's clock is the ROS system clock at
  its start, then the steady clock (no jumps); ``read``'s ``time_ns`` is the instant the
  period began, t_0 + k·period (the call comes at or just after it; after missed periods k
  jumps), ``write``'s ``time_ns`` the clock at the call, and ``period_ns`` the nominal period.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

import numpy as np

from fjr_msgs_py.contract import applied_from_entries

#: The loop's two modes: simulated time (each step when every party is done) or wall clock.
Mode = Literal['lockstep', 'realtime']


class HardwareError(RuntimeError):
    """A fault of the hardware (a failed read or write, a lost driver); names what failed."""


@dataclass(frozen=True)
class HardwareInfo:
    """What the manager tells a hardware class at ``on_init``.

    Attributes
    ----------
    name : str
        The ``<ros2_control name=...>`` of the robot description ('hardware' without one).
    plugin : str
        The plugin string the class was found by.
    joint_names : tuple of str
        The joints this hardware drives, in the order of every array it reads and writes.
    parameters : mapping of str to object
        The ``<hardware><param name=...>`` entries of the robot description, as strings
        (as ros2_control hands them to C++ hardware), updated by the manager's
        ``hardware.params.<name>`` ROS parameters, which keep their ROS type (bool, int,
        float, str or a list of them). A class should accept both forms of a value:
        :func:`param_value` reads both.
    control_period_s : float
        The loop's nominal period ε [s]: required, keyword-only (the manager's
        ``control_period_s`` parameter; its default is that declaration's).
    mode : {'lockstep', 'realtime'}
        How the manager paces the loop.
    robot_description : str
        The URDF text, '' if none was given.
    """

    name: str
    plugin: str
    joint_names: tuple[str, ...]
    parameters: Mapping[str, Any] = field(default_factory=dict)
    control_period_s: float = field(kw_only=True)
    mode: Mode = 'lockstep'
    robot_description: str = ''

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)


@dataclass(frozen=True)
class AppliedVoltage:
    """What a hardware knows of the voltage its motors actually received, at a sample.

    Optional (:attr:`JointSample.applied`): a hardware that knows when each command took
    effect fills it; a law with ``hw.received_voltage`` then uses the voltage each
    motor received (:class:`fjr_hardware.received.ReceivedVoltage`)
    instead of assuming its last command acted over the whole interval. Arrays of shape (n,).

    Attributes
    ----------
    volt_seconds : ndarray
        ∫ v dt [V s] of the voltage each motor received, from the hardware's start.
    volts : ndarray
        The voltage [V] in force at the sample's instant.
    since_ns : ndarray of int64
        When it took effect [ns], on the sample stamps' clock.
    """

    volt_seconds: np.ndarray
    volts: np.ndarray
    since_ns: np.ndarray

    @classmethod
    def from_entries(
        cls, stamp_ns: int, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray
    ) -> AppliedVoltage:
        """The record of ``/joint_states``' ``<joint>_applied`` entries (docs/contract.md § 2).

        Raises
        ------
        ContractError
            A negative age (:func:`fjr_msgs_py.contract.applied_from_entries`).
        """
        vs, volts, since = applied_from_entries(stamp_ns, position, velocity, effort)
        return cls(np.array(vs), np.array(volts), np.array(since, dtype=np.int64))

    def joint(self, i: int) -> tuple[float, float, int]:
        """Joint ``i``'s (∫ v dt [V s], volts [V], since [ns]): ``JointInputs.applied``."""
        return float(self.volt_seconds[i]), float(self.volts[i]), int(self.since_ns[i])


@dataclass(frozen=True)
class JointSample:
    """The measurements of one instant, every array of shape (n,) in joint order.

    Attributes
    ----------
    stamp_ns : int
        The instant the measurements were taken [ns] on the manager's clock.
    theta, theta_dot : ndarray
        Joint (link-side) angle [rad] and velocity [rad/s].
    theta_m, theta_m_dot : ndarray
        Rotor angle [rad] and velocity [rad/s] (motor side of the gear).
    current : ndarray
        Armature current Ia [A].
    joint_torque : ndarray
        Transmitted joint torque [N m]; zeros where the hardware has no torque sensor.
    applied : AppliedVoltage or None
        The voltage the motors actually received (optional; None: not known).
    """

    stamp_ns: int
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_m: np.ndarray
    theta_m_dot: np.ndarray
    current: np.ndarray
    joint_torque: np.ndarray
    applied: AppliedVoltage | None = None

    def is_finite(self) -> bool:
        """True when every measurement is finite."""
        return bool(
            all(
                np.all(np.isfinite(a))
                for a in (
                    self.theta,
                    self.theta_dot,
                    self.theta_m,
                    self.theta_m_dot,
                    self.current,
                    self.joint_torque,
                )
            )
        )


@dataclass(frozen=True, slots=True)
class JointInputs:
    """One joint's measurements of one sample: what a controller's ``update`` takes.

    Attributes
    ----------
    stamp : int
        The sample's instant t_k [ns].
    theta, theta_dot, theta_m, theta_m_dot, current : float
        θ [rad], θ̇ [rad/s], θm [rad], θ̇m [rad/s], Ia [A].
    applied : (float, float, int) or None
        This joint's :class:`AppliedVoltage`: (∫ v dt [V s], volts in force [V], since [ns]);
        None when the hardware does not know it.
    """

    stamp: int
    theta: float
    theta_dot: float
    theta_m: float
    theta_m_dot: float
    current: float
    applied: tuple[float, float, int] | None = None

    @classmethod
    def of(cls, sample: JointSample, i: int) -> JointInputs:
        """Joint ``i`` of ``sample`` (Python floats, as the controller nodes read messages)."""
        a = sample.applied
        return cls(
            sample.stamp_ns,
            float(sample.theta[i]),
            float(sample.theta_dot[i]),
            float(sample.theta_m[i]),
            float(sample.theta_m_dot[i]),
            float(sample.current[i]),
            None if a is None else a.joint(i),
        )


def param_value(value: Any) -> Any:
    """A :attr:`HardwareInfo.parameters` value as a Python value.

    A string is parsed as YAML (``'0.5'`` -> 0.5, ``'[1, 2]'`` -> a list, ``'1e-05'`` ->
    1e-05, ``'measured'`` -> itself); a string YAML cannot parse (an XML document) stays the
    string it is; any other value is returned as it is.
    """
    if not isinstance(value, str):
        return value
    import yaml

    try:
        out = yaml.safe_load(value)
    except yaml.YAMLError:
        return value
    if isinstance(out, str):  # YAML 1.1 reads '1e-05' as a string
        try:
            return float(out)
        except ValueError:
            return value  # a string stays the string it was (not YAML-folded)
    return out


class HardwareInterface(ABC):
    """A robot's hardware as the controller manager drives it (see the module docstring).

    The lifecycle methods have safe defaults; ``read`` and ``write`` must be implemented.
    Lifecycle order: ``on_init`` → ``on_configure`` → ``on_activate`` → (read/write)* →
    ``on_deactivate`` → ``on_cleanup``; ``on_error`` at any fault.
    """

    info: HardwareInfo
    #: True for a hardware whose own driver publishes ``/joint_states`` (and ``/clock`` in
    #: lockstep) on the graph, as the topic contract's driver does (``fjr/TopicBridge``):
    #: the manager then does not publish them a second time.
    publishes_states: bool = False

    def on_init(self, info: HardwareInfo) -> None:
        """Take the configuration; check the parameters (raise ``ValueError`` with a reason)."""
        self.info = info

    def on_configure(self) -> None:
        """Open the connection to the hardware (ports, sockets, processes); no motion yet."""
        return None

    def on_activate(self) -> None:
        """Make the motors ready to take voltages (the first ``read`` follows)."""
        return None

    def on_deactivate(self) -> None:
        """Stop driving the motors: leave 0 V on every one (the default writes zeros)."""
        self.write(0, 0, np.zeros(self.info.n))

    def on_cleanup(self) -> None:
        """Release what ``on_configure`` opened."""
        return None

    def on_error(self) -> None:
        """After a fault: try to leave 0 V on every motor (the default writes zeros)."""
        self.write(0, 0, np.zeros(self.info.n))

    @abstractmethod
    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """The measurements of this instant (see the module docstring's rules)."""

    @abstractmethod
    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """Apply ``voltages`` [V], shape (n,), until the next ``write``."""
