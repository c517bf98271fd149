"""The control loop: the one definition of a control step (ROS-free).

A step k, as ros2_control's controller manager runs it::

    sample = hardware.read(t_k, period)                      # the measurements of t_k
    v_j    = controllers[j].update(inputs_j, reference_j, dt_j)  # each joint, pure
    hardware.write(t_k, period, v)                           # v held until the next write

:meth:`ControlLoop.step` is that step; its three phases (:meth:`~ControlLoop.read`,
:meth:`~ControlLoop.update`, :meth:`~ControlLoop.write`) are public for the callers that
act between them (the manager waits for a reference window there in lockstep, the offline
simulator calls its per-step hook). The offline simulator (``fjr_bringup.simulate``), the
latency emulator and the controller manager node (``fjr_manager.node``) all run this class;
the compiled loop of ``fjr_bringup.fastsim`` is an optimisation of the same step, proven
identical by test.

Lockstep (``hold_unanswered=False``): every controller answers every sample, with
dt = the nominal period. Real time (``hold_unanswered=True``): a controller that has no
reference for the sample, or skips it (``update`` returns None), leaves its motor at the
voltage it holds; after ``command_timeout_ns`` without an answer the motor gets 0 V.

Faults: an exception from ``read``/``write`` calls the hardware's ``on_error`` (0 V on every
motor); a non-finite or mis-shaped sample and a controller's exception write 0 V to every
motor. Either way :attr:`ControlLoop.fault` names the cause and the exception propagates.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Callable, Protocol, Sequence

import numpy as np

from fjr_hardware.interface import HardwareError, HardwareInterface, JointInputs, JointSample
from fjr_manager.stats import LoopStats

NS_PER_S = 1_000_000_000
_SAMPLE_FIELDS = ('theta', 'theta_dot', 'theta_m', 'theta_m_dot', 'current', 'joint_torque')


class Controller(Protocol):
    """What the loop asks of one joint's controller (e.g. a ``VoltageController`` node)."""

    def reference(self, stamp_ns: int) -> tuple[float, float] | None:
        """(θd [rad], θ̇d [rad/s]) at ``stamp_ns``, or None when no window covers it yet."""

    def update(self, inputs: JointInputs, reference: tuple[float, float],
               dt: float) -> float | None:
        """The voltage [V] for this sample (None: the sample is skipped, real time only)."""


class NonFiniteSampleError(HardwareError):
    """The hardware returned a non-finite or mis-shaped sample."""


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
    """

    def __init__(self, hardware: HardwareInterface, controllers: Sequence[Controller], *,
                 period_ns: int, eps: float | None = None, hold_unanswered: bool = False,
                 command_timeout_ns: int = 0,
                 clock_ns: Callable[[], int] | None = None, jump_v: float = 2.0,
                 chatter_from_s: float = 1.0) -> None:
        n = hardware.info.n
        if len(controllers) != n:
            raise ValueError(f'need one controller per joint {list(hardware.info.joint_names)}, '
                             f'got {len(controllers)}')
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
        self.stats = LoopStats(list(hardware.info.joint_names), self.period_ns, jump_v=jump_v,
                               chatter_from_s=chatter_from_s)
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
            missing = [self.hardware.info.joint_names[j] for j in range(self.n)
                       if not self.answered[j]]
            raise LookupError(f'no reference for {", ".join(missing)} at '
                              f'{self.sample.stamp_ns} ns')
        return self.write(time_ns, period_ns)

    def read(self, time_ns: int, period_ns: int | None = None) -> JointSample:
        """Phase 1: the hardware's sample of ``time_ns`` (checked: shape (n,), finite)."""
        period = self.period_ns if period_ns is None else period_ns
        self._t_read = time.perf_counter_ns()
        try:
            sample = self.hardware.read(time_ns, period)
        except Exception as exc:
            self._hardware_fault(f'hardware read failed at {time_ns} ns: '
                                 f'{type(exc).__name__}: {exc}')
            raise
        problem = _sample_problem(sample, self.n)
        if problem:
            self._zero(time_ns, f'non-finite or bad sample at {time_ns} ns: {problem}')
            raise NonFiniteSampleError(self.fault)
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
        for j, c in enumerate(self.controllers):
            if self.answered[j] or (self.last_used[j] is not None
                                    and stamp <= self.last_used[j]):
                continue  # answered, or a sample not newer than the last one used
            ref = c.reference(stamp)
            if ref is None:
                continue
            try:
                v = c.update(JointInputs.of(sample, j), ref,
                             step_dt(self.last_used[j], stamp, self.period_ns, self.eps))
            except Exception as exc:
                name = self.hardware.info.joint_names[j]
                self._zero(stamp, f'controller of {name} failed at {stamp} ns: '
                           f'{type(exc).__name__}: {exc}')
                raise
            if v is None:
                continue
            if not math.isfinite(v):
                name = self.hardware.info.joint_names[j]
                self._zero(stamp, f'non-finite voltage {v} from the controller of {name} '
                           f'at {stamp} ns')
                raise ArithmeticError(self.fault)
            self.v[j] = v
            self.last_used[j] = stamp
            self.answered[j] = True
        return self.hold_unanswered or all(self.answered)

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
        try:
            self.hardware.write(time_ns, period, self.v)
        except Exception as exc:
            self._hardware_fault(f'hardware write failed at {time_ns} ns: '
                                 f'{type(exc).__name__}: {exc}')
            raise
        t_end = time.perf_counter_ns()
        latency = (self.clock_ns() - sample.stamp_ns if self.clock_ns is not None
                   else t_end - self._t_read)
        self.stats.record(sample.stamp_ns, self._t_read, t_end, latency, self.v,
                          all(self.answered))
        self.sample = None
        return StepResult(sample, self.v.copy(), list(self.answered))

    # -- faults and the end ---------------------------------------------------------------
    def _hardware_fault(self, what: str) -> None:
        """The hardware failed: its ``on_error`` leaves 0 V on every motor."""
        self.fault = what
        self.v[:] = 0.0
        try:
            self.hardware.on_error()
        except Exception as exc:  # noqa: BLE001 - reported, the first fault propagates
            self.fault += f'; on_error failed too: {type(exc).__name__}: {exc}'

    def _zero(self, time_ns: int, what: str) -> None:
        """A bad value (the hardware works): write 0 V to every motor."""
        self.fault = what + '; 0 V written to every motor'
        self.v[:] = 0.0
        try:
            self.hardware.write(time_ns, self.period_ns, np.zeros(self.n))
        except Exception as exc:  # noqa: BLE001
            self._hardware_fault(self.fault + f'; the 0 V write failed: {exc}')

    def deactivate(self) -> None:
        """The end: the hardware's ``on_deactivate`` (0 V on every motor), then cleanup."""
        self.v[:] = 0.0
        try:
            self.hardware.on_deactivate()
        except Exception as exc:
            self._hardware_fault(f'hardware deactivate failed: {type(exc).__name__}: {exc}')
            raise
        finally:
            self.hardware.on_cleanup()


def _sample_problem(sample: JointSample, n: int) -> str:
    """Why ``sample`` is not a good one of n joints ('' when it is)."""
    if not isinstance(sample, JointSample):
        return f'read returned {type(sample).__name__}, not a JointSample'
    arrays = (sample.theta, sample.theta_dot, sample.theta_m, sample.theta_m_dot,
              sample.current, sample.joint_torque)
    try:
        if np.isfinite(np.concatenate(arrays)).all() and all(a.shape == (n,) for a in arrays):
            return ''  # the common case in one check
    except (ValueError, TypeError, AttributeError):
        pass
    for name in _SAMPLE_FIELDS:
        a = getattr(sample, name)
        if np.shape(a) != (n,):
            return f'{name} has shape {np.shape(a)}, expected ({n},)'
        if not np.all(np.isfinite(a)):
            return f'{name} = {np.asarray(a).tolist()}'
    return ''
