"""The control loop: the one definition of a control step (ROS-free).

A step k, as ros2_control's controller manager runs it::

    sample = hardware.read(t_k, period)                      # the measurements of t_k
    v_j    = controllers[j].update(inputs_j, reference_j, dt_j)  # each joint, pure
    hardware.write(t_k, period, v)                           # v held until the next write

:meth:`ControlLoop.step` is that step; its three phases (:meth:`~ControlLoop.read`,
:meth:`~ControlLoop.update`, :meth:`~ControlLoop.write`) are public for the callers that
act between them (the manager waits for a reference window there in lockstep, the offline
simulator calls its per-step hook). The offline simulator (``fjr_sim.simulate``), the
latency emulator and the controller manager node (``fjr_manager.node``) all run this class;
the compiled loop of ``fjr_sim.fastsim`` is an optimisation of the same step, proven
identical by test. The six-process graph splits the step along the topic contract: the
controller nodes do the update, and the plant node (``fjr_plant.lockstep`` /
``fjr_plant.realtime``) is its hardware half -- it drives the same ``fjr/SimPlant`` through
``read`` / ``write`` (lockstep: ``write(t_k)`` of the complete command set, then
``read(t_{k+1})``), so a period's physics is defined once, in ``fjr_plant.hardware``.

Lockstep (``hold_unanswered=False``): every controller answers every sample, with
dt = the nominal period. Real time (``hold_unanswered=True``): a controller that has no
reference for the sample, or skips it (``update`` returns None), leaves its motor at the
voltage it holds; after ``command_timeout_ns`` without an answer the motor gets 0 V.

Faults (:attr:`ControlLoop.fault` names the cause, :attr:`ControlLoop.fault_kind` its kind,
:attr:`ControlLoop.fault_joints` the joints; the exception propagates):

- ``read_error``/``write_error``: an exception from ``read``/``write`` calls the hardware's
  ``on_error`` (0 V on every motor);
- ``deadline``: a ``read``/``write`` that took longer than ``deadline_ns`` (checked when it
  returns, then ``on_error``; from the first sample on: the first read may wait for the
  hardware's start-up); one that has not returned after the deadline is caught by a
  watchdog thread (:class:`fjr_manager.watchdog.IoWatchdog`) that calls ``on_error`` from its
  own thread, while the call still blocks;
- ``non_finite``/``bad_sample``, ``frozen`` (a joint's six measurements bit-identical for
  ``frozen_periods`` consecutive samples after the first, each while its motor was driven:
  a motor at 0 V standing still reads the same legitimately), ``past_sample`` (a stamp not
  newer than the previous sample's): 0 V written to every motor; with
  ``hold_faulty_joints`` a per-joint fault (:data:`PER_JOINT_FAULTS`: non-finite values or a
  frozen encoder of some joints, not all) instead puts 0 V on those joints from that sample
  on, latched, and the others go on (:attr:`ControlLoop.held`, nothing raised; docs/safety.md
  says why that is safe for this arm);
- ``controller_error``/``controller_non_finite``: a controller that raises or answers a
  non-finite voltage: 0 V on every motor (``on_controller_fault='stop'``), or
  (``'hold_joint'``) 0 V on its joint from this sample on, the others going on
  (:attr:`ControlLoop.held` names them, nothing raised).

The emergency stop (:attr:`ControlLoop.estop`, :meth:`ControlLoop.emergency_stop`): 0 V
written at once and in every write until reset; the controllers are not stepped meanwhile.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from fjr_hardware.interface import HardwareError, HardwareInterface, JointInputs, JointSample
from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_manager.stats import LoopStats
from fjr_manager.watchdog import IoWatchdog
from fjr_msgs_py.chatter import CHATTER_FROM_S, CHATTER_JUMP_V
from fjr_msgs_py.estop import EmergencyStop

NS_PER_S = 1_000_000_000
_SAMPLE_FIELDS = ('theta', 'theta_dot', 'theta_m', 'theta_m_dot', 'current', 'joint_torque')


class Controller(Protocol):
    """What the loop asks of one joint's controller (e.g. a ``VoltageController`` node)."""

    def reference(self, stamp_ns: int) -> tuple[float, float] | None:
        """(θd [rad], θ̇d [rad/s]) at ``stamp_ns``, or None when no window covers it yet."""

    def update(
        self, inputs: JointInputs, reference: tuple[float, float], dt: float
    ) -> float | None:
        """The voltage [V] for this sample (None: the sample is skipped, real time only)."""


class NonFiniteSampleError(HardwareError):
    """The hardware returned a non-finite or mis-shaped sample."""


class BadSampleError(HardwareError):
    """The hardware returned a frozen sample or one from the past."""


class DeadlineError(HardwareError):
    """A hardware call took longer than the loop's deadline."""


#: How a controller's fault may be handled, and how by default: the choices and the default of
#: the manager's ``on_controller_fault`` parameter (its declaration).
_ON_CONTROLLER_FAULT = ManagerNodeParams.spec(ManagerNodeParams.names().on_controller_fault)
CONTROLLER_FAULT_POLICIES: tuple[str, ...] = tuple(_ON_CONTROLLER_FAULT.choices or ())
#: Hardware fault kinds that concern single joints (``hold_faulty_joints``: held per joint).
PER_JOINT_FAULTS = ('non_finite', 'frozen')


def step_dt(last_stamp: int | None, stamp: int, period_ns: int, eps: float) -> float:
    """The dt [s] of a controller step.

    ``eps`` when the sample follows the last one used by one period (or is the first), else
    the time since the last sample used (a skipped sample).
    """
    if last_stamp is None or stamp - last_stamp == period_ns:
        return eps
    return (stamp - last_stamp) / NS_PER_S


@dataclass
class StepResult:
    """What one step did.

    Attributes
    ----------
    sample : JointSample
    voltages : ndarray, shape (n,)
        What was written [V].
    answered : list of bool
        Which controllers answered this sample (the others' motors held or were zeroed).
    """

    sample: JointSample
    voltages: np.ndarray
    answered: list[bool]


class ControlLoop:
    """Hardware and one controller per joint, stepped one period at a time.

    Parameters
    ----------
    hardware : HardwareInterface
        Initialised and active (the caller owns its lifecycle up to ``on_activate``).
    controllers : sequence of Controller
        One per joint, in ``hardware.info.joint_names`` order.
    period_ns : int
        The nominal period ε [ns].
    eps : float, optional
        The same period [s] as the controllers are configured with (default period_ns / 1e9):
        a controller's dt when its sample follows the last one by one period.
    hold_unanswered : bool
        Real-time semantics (module docstring); False: lockstep.
    command_timeout_ns : int
        Real time: 0 V on a motor whose controller has not answered for this long (0: never).
    clock_ns : callable
        The clock sample stamps are on, for the sample→command latency (real time:
        ``time.time_ns``); None: latency = the step's own execution time (lockstep).
    jump_v, chatter_from_s : float
        A voltage change above ``jump_v`` [V] between consecutive writes, ``chatter_from_s``
        [s] or more after the first sample, counts as a chatter jump.
    deadline_ns : int
        A ``read``/``write`` longer than this [ns] is a fault (0: no deadline, no watchdog).
    frozen_periods : int
        A joint whose measurements repeat bit for bit this many samples in a row, its motor
        driven (last written voltage non-zero) in each, is a fault (0: off).
    hold_faulty_joints : bool
        A per-joint hardware fault (:data:`PER_JOINT_FAULTS`) of some joints, not all: 0 V
        on those joints from this sample on, the others go on (module docstring).
    on_controller_fault : {'stop', 'hold_joint'}
        What a controller's exception or non-finite output does (module docstring); default
        that of the manager's ``on_controller_fault`` parameter.
    on_watchdog : callable
        Called (from the watchdog thread, with the fault text) when a call has not returned
        within the deadline, after ``on_error``.
    """

    def __init__(
        self,
        hardware: HardwareInterface,
        controllers: Sequence[Controller],
        *,
        period_ns: int,
        eps: float | None = None,
        hold_unanswered: bool = False,
        command_timeout_ns: int = 0,
        clock_ns: Callable[[], int] | None = None,
        jump_v: float = CHATTER_JUMP_V,
        chatter_from_s: float = CHATTER_FROM_S,
        deadline_ns: int = 0,
        frozen_periods: int = 0,
        hold_faulty_joints: bool = False,
        on_controller_fault: str = _ON_CONTROLLER_FAULT.default,
        on_watchdog: Callable[[str], None] | None = None,
    ) -> None:
        n = hardware.info.n
        if on_controller_fault not in CONTROLLER_FAULT_POLICIES:
            raise ValueError(
                f'on_controller_fault must be one of {CONTROLLER_FAULT_POLICIES}, '
                f'got {on_controller_fault!r}'
            )
        if len(controllers) != n:
            raise ValueError(
                f'need one controller per joint {list(hardware.info.joint_names)}, '
                f'got {len(controllers)}'
            )
        self.hardware = hardware
        self.controllers = list(controllers)
        self.n = n
        self.period_ns = int(period_ns)
        self.eps = self.period_ns / NS_PER_S if eps is None else float(eps)
        self.hold_unanswered = hold_unanswered
        self.command_timeout_ns = int(command_timeout_ns)
        self.clock_ns = clock_ns
        self.v = np.zeros(n)
        self.last_used: list[int | None] = [None] * n
        self.answered = [False] * n
        self.sample: JointSample | None = None
        self.fault: str | None = None
        self.fault_kind = ''
        self.fault_joints: list[str] = []
        self.deadline_ns = int(deadline_ns)
        self.frozen_periods = int(frozen_periods)
        self.on_controller_fault = on_controller_fault
        self.held: dict[str, str] = {}  # joint -> its fault (hold_joint, hold_faulty_joints)
        #: The held joints whose fault is the hardware's (the rest: their controllers').
        self.held_hardware: list[str] = []
        self.hold_faulty_joints = hold_faulty_joints
        self.estop = EmergencyStop()
        self.steps = 0  # samples read (the e-stop's step index)
        self._repeats = np.zeros(n, dtype=int)
        self._repeating = False  # whether any joint's repeat count is above 0
        self._prev: np.ndarray | None = None
        self._prev_stamp: int | None = None
        self.watchdog = (
            IoWatchdog(self.deadline_ns, self._watchdog_fired) if self.deadline_ns > 0 else None
        )
        self._on_watchdog = on_watchdog
        self.stats = LoopStats(
            list(hardware.info.joint_names),
            self.period_ns,
            jump_v=jump_v,
            chatter_from_s=chatter_from_s,
        )
        self._first_stamp: int | None = None
        self._t_read = 0

    # -- the step -------------------------------------------------------------------------
    def step(self, time_ns: int, period_ns: int | None = None) -> StepResult:
        """Read, update every controller, write (lockstep: every reference must be there).

        Raises
        ------
        LookupError
            Lockstep: a controller has no reference for the sample (nothing written).
        """
        self.read(time_ns, period_ns)
        if not self.update():
            missing = [
                self.hardware.info.joint_names[j] for j in range(self.n) if not self.answered[j]
            ]
            raise LookupError(
                f'no reference for {", ".join(missing)} at {self.sample.stamp_ns} ns'
            )
        return self.write(time_ns, period_ns)

    def _hardware_call(
        self, what: str, time_ns: int, t_start_ns: int, call: Callable[..., Any], *args: Any
    ) -> Any:
        """``call(*args)``: the hardware's ``read`` or ``write`` (``what``) of ``time_ns``.

        Watched by the watchdog while it runs and checked against the I/O deadline from
        ``t_start_ns`` (``perf_counter_ns``) after it returned; an exception is a
        ``<what>_error`` hardware fault (0 V on every motor), raised again.
        """
        # The first read may wait for the hardware's start-up (a driver's first sample,
        # bounded by the hardware's own timeout): the deadline holds from then on.
        wd = self.watchdog if self.steps else None
        try:
            if wd is not None:
                wd.arm(f'hardware {what} at {time_ns} ns')
            result = call(*args)
        except Exception as exc:
            self._hardware_fault(
                f'hardware {what} failed at {time_ns} ns: {type(exc).__name__}: {exc}',
                f'{what}_error',
            )
            raise
        finally:
            if wd is not None:
                wd.disarm()
        if self.steps:
            self._check_deadline(f'hardware {what} at {time_ns} ns', t_start_ns)
        return result

    def read(self, time_ns: int, period_ns: int | None = None) -> JointSample:
        """Phase 1: the hardware's sample of ``time_ns`` (checked: shape (n,), finite)."""
        period = self.period_ns if period_ns is None else period_ns
        self._t_read = time.perf_counter_ns()
        sample = self._hardware_call(
            'read', time_ns, self._t_read, self.hardware.read, time_ns, period
        )
        problem, kind, joints = _sample_problem(sample, self.n)
        if not problem:
            problem, kind, joints = self._sequence_problem(sample)
        if problem and kind in PER_JOINT_FAULTS and self.hold_faulty_joints:
            problem = self._hold_joints(time_ns, problem, kind, sample)
        if problem:
            names = [self.hardware.info.joint_names[j] for j in joints]
            self._zero(
                time_ns, f'{problem} at {time_ns} ns (joints: {", ".join(names)})', kind, names
            )
            raise (
                NonFiniteSampleError if kind in ('non_finite', 'bad_sample') else BadSampleError
            )(self.fault)
        self.steps += 1
        self.sample = sample
        self.answered = [False] * self.n
        if self._first_stamp is None:
            self._first_stamp = sample.stamp_ns
        return sample

    def update(self) -> bool:
        """Phase 2: each controller not yet answered whose reference is there.

        Returns True when the step may be written: every controller answered (lockstep), or
        always (real time: the others hold or time out).
        """
        sample = self.sample
        assert sample is not None, 'read() first'
        stamp = sample.stamp_ns
        if self.estop.engaged:
            return True  # written as 0 V, the controllers not stepped
        names = self.hardware.info.joint_names
        for j, c in enumerate(self.controllers):
            if (
                self.answered[j]
                or (self.last_used[j] is not None and stamp <= self.last_used[j])
                or names[j] in self.held
            ):
                continue  # answered, a sample not newer than the last one used, or held
            ref = c.reference(stamp)
            if ref is None:
                continue
            try:
                v = c.update(
                    JointInputs.of(sample, j),
                    ref,
                    step_dt(self.last_used[j], stamp, self.period_ns, self.eps),
                )
            except Exception as exc:
                if self._controller_fault(
                    j,
                    stamp,
                    f'controller of {names[j]} failed at {stamp} ns: {type(exc).__name__}: {exc}',
                    'controller_error',
                ):
                    continue
                raise
            if v is None:
                continue
            if not math.isfinite(v):
                if self._controller_fault(
                    j,
                    stamp,
                    f'non-finite voltage {v} from the controller of {names[j]} at {stamp} ns',
                    'controller_non_finite',
                ):
                    continue
                raise ArithmeticError(self.fault)
            self.v[j] = v
            self.last_used[j] = stamp
            self.answered[j] = True
        if self.held:  # a held joint never answers: the others go on
            return self.hold_unanswered or all(
                a or name in self.held for a, name in zip(self.answered, names)
            )
        return self.hold_unanswered or all(self.answered)

    def forced_zero(self) -> list[bool]:
        """Per joint: whether its motor is forced to 0 V (emergency stop, held joint)."""
        if self.estop.engaged:
            return [True] * self.n
        return [name in self.held for name in self.hardware.info.joint_names]

    def write(self, time_ns: int, period_ns: int | None = None) -> StepResult:
        """Phase 3: write the voltages in force (real time: stale motors at 0 V)."""
        sample = self.sample
        assert sample is not None, 'read() first'
        period = self.period_ns if period_ns is None else period_ns
        if self.hold_unanswered and self.command_timeout_ns:
            for j in range(self.n):
                since = self.last_used[j] if self.last_used[j] is not None else self._first_stamp
                if not self.answered[j] and sample.stamp_ns - since > self.command_timeout_ns:
                    self.v[j] = 0.0
                    self.stats.zeroed[j] += 1
        if self.estop.engaged:
            self.v[:] = 0.0
        self._hardware_call(
            'write', time_ns, time.perf_counter_ns(), self.hardware.write, time_ns, period, self.v
        )
        t_end = time.perf_counter_ns()
        latency = (
            self.clock_ns() - sample.stamp_ns
            if self.clock_ns is not None
            else t_end - self._t_read
        )
        self.stats.record(
            sample.stamp_ns, self._t_read, t_end, latency, self.v, all(self.answered)
        )
        self.sample = None
        return StepResult(sample, self.v.copy(), list(self.answered))

    # -- faults and the end ---------------------------------------------------------------
    def emergency_stop(self, reason: str = 'emergency_stop service') -> tuple[bool, str]:
        """Engage the latch and write 0 V to every motor now (the Trigger response)."""
        if not self.estop.engaged:
            self.v[:] = 0.0
            try:
                self.hardware.write(
                    self.clock_ns() if self.clock_ns else 0, self.period_ns, np.zeros(self.n)
                )
            except Exception as exc:  # noqa: BLE001 - on_error is the other path to 0 V
                self._hardware_fault(
                    f'emergency stop: the 0 V write failed: {type(exc).__name__}: {exc}',
                    'write_error',
                )
        return self.estop.trigger(self.steps, reason)

    @property
    def previous_angles(self) -> np.ndarray | None:
        """θ [rad] of the last sample the frozen-sample check kept (None: none; a copy)."""
        return None if self._prev is None else self._prev[: self.n].copy()

    def ran_outside(
        self, first_ns: int, last_ns: int, steps: int, v: np.ndarray, sample: np.ndarray
    ) -> None:
        """The loop's bookkeeping of ``steps`` steps run outside it, as each step leaves it.

        A block of the compiled loop (:class:`fjr_bringup.manager_blocks.CompiledBlocks`):
        the steps from stamp ``first_ns`` to ``last_ns`` [ns], every joint answered, ``v``
        [V] the last voltages, ``sample`` the last sample's fields (:data:`_SAMPLE_FIELDS`,
        concatenated; kept for the frozen-sample check). The statistics are the caller's
        (:meth:`~fjr_manager.stats.LoopStats.record_block`).
        """
        self.v = np.array(v, dtype=float)
        self.last_used = [last_ns] * self.n
        self.answered = [True] * self.n
        self.steps += steps
        self._prev_stamp = last_ns
        if self._first_stamp is None:
            self._first_stamp = first_ns
        if self.frozen_periods:
            self._prev = sample

    def stats_last_stamp(self) -> int:
        """The stamp [ns] of the last sample read (-1 before the first)."""
        return -1 if self._prev_stamp is None else self._prev_stamp

    def reset_emergency_stop(self) -> tuple[bool, str]:
        """Release the latch: the controllers answer the next samples again."""
        return self.estop.reset(self.steps)

    def close(self) -> None:
        """Stop the watchdog thread."""
        if self.watchdog is not None:
            self.watchdog.stop()

    def _check_deadline(self, call: str, t0: int) -> None:
        took = time.perf_counter_ns() - t0
        if self.deadline_ns and took > self.deadline_ns:
            self._hardware_fault(
                f'{call} took {took / 1e6:.3f} ms, beyond the deadline '
                f'{self.deadline_ns / 1e6:.3f} ms',
                'deadline',
            )
            raise DeadlineError(self.fault)

    def _watchdog_fired(self, call: str) -> None:
        """The watchdog's thread: a call is still blocked past the deadline: ``on_error``."""
        what = (
            f'{call} has not returned within the deadline {self.deadline_ns / 1e6:.3f} '
            'ms; on_error called from the watchdog: 0 V on every motor'
        )
        try:
            self.hardware.on_error()
        except Exception as exc:  # noqa: BLE001 - said in the report
            what += f'; on_error failed: {type(exc).__name__}: {exc}'
        if self._on_watchdog is not None:
            self._on_watchdog(what)

    def _sequence_problem(self, sample: JointSample) -> tuple[str, str, list[int]]:
        """A stamp not newer than the last, or a joint frozen for ``frozen_periods``."""
        prev_stamp, self._prev_stamp = self._prev_stamp, sample.stamp_ns
        if prev_stamp is not None and sample.stamp_ns <= prev_stamp:
            return (
                f'sample from the past: stamp {sample.stamp_ns} ns not newer than the '
                f'previous {prev_stamp} ns',
                'past_sample',
                list(range(self.n)),
            )
        if not self.frozen_periods:
            return '', '', []
        # a copy (a driver may refill the arrays it returned): θ first, then the other five
        prev = self._prev
        self._prev = m = np.concatenate([getattr(sample, f) for f in _SAMPLE_FIELDS])
        if prev is None:
            return '', '', []
        n = self.n
        if not (m[:n] == prev[:n]).any():  # the common case: every joint moved
            if self._repeating:
                self._repeats[:] = 0
                self._repeating = False
            return '', '', []
        # a repeat counts while the motor is driven: at 0 V a joint at rest reads the same
        same = (m == prev).reshape(-1, n).all(axis=0) & (self.v != 0.0)
        self._repeats = np.where(same, self._repeats + 1, 0)
        self._repeating = bool(same.any())
        frozen = np.flatnonzero(self._repeats >= self.frozen_periods).tolist()
        frozen = [j for j in frozen if self.hardware.info.joint_names[j] not in self.held]
        if frozen:
            names = ', '.join(self.hardware.info.joint_names[j] for j in frozen)
            return (
                f'frozen sample: the measurements of {names} repeated bit for bit '
                f'{self.frozen_periods} times while driven (fault_detection.frozen_periods)',
                'frozen',
                frozen,
            )
        return '', '', []

    def _hold_joints(self, time_ns: int, problem: str, kind: str, sample: JointSample) -> str:
        """``hold_faulty_joints``: hold the joints of a per-joint fault at 0 V, if not all.

        Returns the problem left for the whole loop: '' when the faulty joints are held (or
        were already), ``problem`` when every joint would be (then 0 V on every motor).
        """
        names = self.hardware.info.joint_names
        bad = (
            _non_finite_joints(sample)
            if kind == 'non_finite'
            else np.flatnonzero(self._repeats >= self.frozen_periods).tolist()
        )
        new = [j for j in bad if names[j] not in self.held]
        if not new:
            return ''
        if len(self.held) + len(new) >= self.n:
            return problem
        for j in new:
            self.held[names[j]] = (
                f'{problem} at {time_ns} ns: {names[j]} held at 0 V '
                '(on_fault = hold_joint), the other joints go on'
            )
            self.held_hardware.append(names[j])
            self.v[j] = 0.0
        self.fault_kind, self.fault_joints = kind, list(self.held_hardware)
        return ''

    def _controller_fault(self, j: int, stamp: int, what: str, kind: str) -> bool:
        """Joint j's controller failed: True when its joint is held at 0 V and the loop goes on."""
        name = self.hardware.info.joint_names[j]
        if self.on_controller_fault == 'hold_joint':
            self.held[name] = what + f'; {name} held at 0 V'
            self.v[j] = 0.0
            return True
        self._zero(stamp, what, kind, [name])
        return False

    def _hardware_fault(self, what: str, kind: str = 'hardware') -> None:
        """The hardware failed: its ``on_error`` leaves 0 V on every motor."""
        self.fault = what
        self.fault_kind, self.fault_joints = kind, list(self.hardware.info.joint_names)
        self.v[:] = 0.0
        try:
            self.hardware.on_error()
        except Exception as exc:  # noqa: BLE001 - reported, the first fault propagates
            self.fault += f'; on_error failed too: {type(exc).__name__}: {exc}'

    def _zero(self, time_ns: int, what: str, kind: str, joints: list[str]) -> None:
        """A bad value (the hardware works): write 0 V to every motor."""
        self.fault = what + '; 0 V written to every motor'
        self.fault_kind, self.fault_joints = kind, joints
        self.v[:] = 0.0
        try:
            self.hardware.write(time_ns, self.period_ns, np.zeros(self.n))
        except Exception as exc:  # noqa: BLE001
            self._hardware_fault(self.fault + f'; the 0 V write failed: {exc}', kind)

    def deactivate(self) -> None:
        """The end: the hardware's ``on_deactivate`` (0 V on every motor), then cleanup."""
        self.v[:] = 0.0
        try:
            self.hardware.on_deactivate()
        except Exception as exc:
            self._hardware_fault(
                f'hardware deactivate failed: {type(exc).__name__}: {exc}', 'write_error'
            )
            raise
        finally:
            self.close()
            self.hardware.on_cleanup()

    def release(self, deactivate: bool) -> list[str]:
        """After a fault, or before the hardware was activated: release it.

        ``on_deactivate`` (0 V once more; if ``deactivate``), then ``on_cleanup``, each
        whatever the other raised; the fault is already named, so their failures are
        returned (texts), not raised.
        """
        self.v[:] = 0.0
        self.close()
        calls = [('deactivate', self.hardware.on_deactivate)] if deactivate else []
        errors = []
        for name, call in [*calls, ('cleanup', self.hardware.on_cleanup)]:
            try:
                call()
            except Exception as exc:  # noqa: BLE001 - returned, the run is ending
                errors.append(f'hardware {name} failed too: {type(exc).__name__}: {exc}')
        return errors


def _non_finite_joints(sample: JointSample) -> list[int]:
    """The joints with a non-finite value in any of their six measurements."""
    m = np.stack([np.asarray(getattr(sample, f), dtype=float) for f in _SAMPLE_FIELDS])
    return np.flatnonzero(~np.isfinite(m).all(axis=0)).tolist()


def _sample_problem(sample: JointSample, n: int) -> tuple[str, str, list[int]]:
    """Why ``sample`` is not a good one of n joints: (text, kind, joints); ('', '', [])."""
    every = list(range(n))
    if not isinstance(sample, JointSample):
        return (
            f'bad sample: read returned {type(sample).__name__}, not a JointSample',
            'bad_sample',
            every,
        )
    arrays = (
        sample.theta,
        sample.theta_dot,
        sample.theta_m,
        sample.theta_m_dot,
        sample.current,
        sample.joint_torque,
    )
    try:
        if np.isfinite(np.concatenate(arrays)).all() and all(a.shape == (n,) for a in arrays):
            return '', '', []  # the common case in one check
    except (ValueError, TypeError, AttributeError):
        pass
    for name in _SAMPLE_FIELDS:
        a = getattr(sample, name)
        if np.shape(a) != (n,):
            return (
                f'non-finite or bad sample: {name} has shape {np.shape(a)}, expected ({n},)',
                'bad_sample',
                every,
            )
        bad = np.flatnonzero(~np.isfinite(np.asarray(a, dtype=float))).tolist()
        if bad:
            return (
                f'non-finite or bad sample: {name} = {np.asarray(a).tolist()}',
                'non_finite',
                bad,
            )
    return '', '', []
