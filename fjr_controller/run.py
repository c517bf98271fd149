"""The voltage-controller node's run, ROS-free: samples and windows in, commands out.

:class:`ControllerRun` is the ROS-free half of :class:`fjr_controller.node.VoltageController`:
it parses the samples and reference windows (CDR bytes), steps the joint's law on one sample
(:meth:`ControllerRun.update`, what the controller manager calls too), counts, checks live
gains and builds the ``/diagnostics`` values. Which sample is answered when is a stepper's
(:mod:`fjr_controller.stepping`). The node sets the attributes and implements the few I/O
primitives (publish, log, parameter values, match counts, timers) with rclpy; a test
implements them with lists.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Protocol

from fjr_controller.errors import ControllerParameterError, NonFiniteOutputError
from fjr_controller.law import LawOutput
from fjr_controller.params import (
    CASCADE_PARAMETER_FIELDS,
    LAW_PARAMETER_FIELDS,
    cascade_params_from_ros,
    controller_from_ros,
    law_params_from_ros,
    make_law,
)
from fjr_hardware.interface import JointInputs
from fjr_hardware.received import ReceivedVoltage, step_law
from fjr_msgs_py.cdr import ContractEncoder, JointStateReader
from fjr_msgs_py.contract import (
    ERROR,
    JOINT_STATES,
    OK,
    REFERENCE,
    WARN,
    applied_from_entries,
    applied_name,
    motor_name,
)
from fjr_msgs_py.controller_params_gen import ControllerNodeParams
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import ReferenceTrack, decode_window
from fjr_params.spec import ParamError

#: Inputs beyond this magnitude are rejected as absurd (SI units).
MAX_ABS_INPUT = 1e9


class Stepper(Protocol):
    """When the node answers which sample (:mod:`fjr_controller.stepping`)."""

    def sample(self, inputs: JointInputs) -> None:
        """A well-formed sample arrived."""

    def reference_arrived(self) -> None:
        """A reference window arrived."""

    def stats(self) -> dict[str, Any]:
        """Counters for ``/diagnostics``."""


class ControllerRun:
    """The voltage-controller node without ROS (module docstring); the node sets the attributes.

    Attributes
    ----------
    joint, mode, controller : str
        The joint, ``lockstep``/``realtime`` and the law's name (``voltage``, ...).
    eps, period_ns : float, int
        The control period [s] and [ns].
    law : object
        The joint's law (``step(**inputs)``, replaceable ``params``: live gains).
    state_every : int
        ``/<joint>/controller_state`` every this many steps (0: never).
    stepper : Stepper or None
        None when hosted by the controller manager (no samples of its own).
    track : ReferenceTrack
        The reference windows received.
    last_output : LawOutput or None
        The law's output of the last :meth:`update`.
    rejected, steps, saturated_steps : int
        Inputs ignored; steps taken; steps whose voltage was clipped.
    contract_problem : str
        Why no sample can be answered (a contract violation of the driver), '' if none.
    gains_changed_at : int
        Stamp [ns] of the first sample answered with the newest live gains (-1: none).
    stop_code : int or None
        Exit code once the node stopped by itself (a foreign publisher), else None.
    received : ReceivedVoltage
        The mean voltage the motor received per step, when the hardware reports it.
    """

    joint: str
    mode: str
    controller: str
    eps: float
    period_ns: int
    law: Any
    state_every: int
    stepper: Stepper | None
    track: ReferenceTrack
    last_output: LawOutput | None
    rejected: int
    steps: int
    saturated_steps: int
    contract_problem: str
    gains_changed_at: int
    stop_code: int | None
    received: ReceivedVoltage
    _gains_pending: bool
    p: ControllerNodeParams
    _law_fields: Mapping[str, str]
    _law_params: Callable[[ControllerNodeParams], Any]
    _enc: ContractEncoder
    _reader: JointStateReader

    def setup_run(self, p: ControllerNodeParams) -> None:
        """The law of ``p`` (its kernel loaded now) and the run's counters (zero).

        Raises
        ------
        ControllerParameterError
            ``p`` holds no valid law.
        """
        #: The declared parameters (rebuilt, validated, on a live change).
        self.p, self.joint = p, p.joint
        self.eps = p.control_period_s
        self.period_ns = period_ns(self.eps)
        self.controller = controller_from_ros(p)
        if self.controller == 'voltage':
            self._law_fields, self._law_params = LAW_PARAMETER_FIELDS, law_params_from_ros
        else:
            self._law_fields = CASCADE_PARAMETER_FIELDS
            self._law_params = cascade_params_from_ros
        self.law = make_law(p)
        if p.mode == 'realtime':
            # Real time: the law's kernel loaded (or compiled) now, not while the first
            # samples arrive (a first call inside a callback would miss the run's start).
            # Lockstep loads it on the first step, which waits for it; a manager that runs
            # its steps in the compiled loop never does (no Numba in its process).
            self.law.load()
        self.state_every = p.controller_state_every_n
        self.last_output = None
        self.track = ReferenceTrack([self.joint])
        self.rejected = self.steps = self.saturated_steps = 0
        self.contract_problem = ''
        self._gains_pending = False
        self.gains_changed_at = -1
        self.stepper = None
        self.received = ReceivedVoltage()

    @staticmethod
    def sample_reader(joint: str) -> JointStateReader:
        """The reader of ``/joint_states`` for ``joint``.

        Its two entries and, when the driver sends it, its ``<joint>_applied`` record
        (docs/contract.md § 2).
        """
        return JointStateReader(
            [joint, motor_name(joint)], JOINT_STATES, optional=[applied_name(joint)]
        )

    # -- the I/O primitives (the node implements them) -------------------------------------
    def send_command(self, data: bytes) -> None:
        """Publish a ``/<joint>/voltage_command`` (CDR bytes)."""
        raise NotImplementedError

    def send_state(self, data: bytes) -> None:
        """Publish a ``/<joint>/controller_state`` (CDR bytes)."""
        raise NotImplementedError

    def publish_status(self, level: int, message: str, values: dict[str, Any]) -> None:
        """Publish one status on ``/diagnostics``."""
        raise NotImplementedError

    def log(self, level: int, message: str) -> None:
        """Log ``message`` (OK: info, else error)."""
        raise NotImplementedError

    def reject(self, why: str) -> None:
        """Count and (throttled) log an ignored input."""
        raise NotImplementedError

    def output_subscribers(self) -> tuple[int, int]:
        """Subscribers of the command topic and of the controller-state topic."""
        raise NotImplementedError

    def start_timer(self, period_s: float, callback: Callable[[], None]) -> Any:
        """Call ``callback`` every ``period_s`` [s] of the steady clock; the timer."""
        raise NotImplementedError

    def stop_timer(self, timer: Any) -> None:
        """Destroy a timer of :meth:`start_timer`."""
        raise NotImplementedError

    # -- parameters ------------------------------------------------------------------------
    def _candidate(self, changes: Mapping[str, Any]) -> ControllerNodeParams:
        """The parameters with ``changes`` set (undeclared names left alone; ParamError)."""
        declared = {s.name for s in ControllerNodeParams.SPECS}
        return self.p.replace(**{n: v for n, v in changes.items() if n in declared})

    def gains_problem(self, changes: Mapping[str, Any]) -> str | None:
        """Why these parameter changes make no valid law (None if they do)."""
        try:
            self._law_params(self._candidate(changes))
        except (ControllerParameterError, ParamError) as exc:
            return str(exc)
        return None

    def apply_gains(self, changes: Mapping[str, Any]) -> None:
        """Parameters ``changes`` were set: the struct rebuilt; new gains if any is the law's."""
        self.p = self._candidate(changes)
        if any(name in self._law_fields for name in changes):
            self.law.params = self._law_params(self.p)
            self._gains_pending = True
            self.log(OK, f'{self.joint}: gains now {self.law.params}')

    # -- inputs ----------------------------------------------------------------------------
    def _on_reference(self, data: bytes) -> None:
        try:
            self.track.add(decode_window(data))
        except ContractError as exc:
            self.reject(f'{REFERENCE}: {exc}')
            return
        if self.stepper is not None:
            self.stepper.reference_arrived()

    def _on_sample(self, data: bytes) -> None:
        if self.stop_code is not None:
            return
        try:
            stamp, pos, vel, eff = self._reader.read(data)
            applied = None
            if self._reader.has_optional:  # the driver's <joint>_applied entry
                (vs,), (volts,), (since,) = applied_from_entries(stamp, pos[2:], vel[2:], eff[2:])
                applied = (vs, volts, since)
            inputs = JointInputs(
                stamp,
                float(pos[0]),
                float(vel[0]),
                float(pos[1]),
                float(vel[1]),
                float(eff[1]),
                applied,
            )
            values = (
                inputs.theta,
                inputs.theta_dot,
                inputs.theta_m,
                inputs.theta_m_dot,
                inputs.current,
            )
            if not all(abs(x) <= MAX_ABS_INPUT for x in values):  # False for NaN too
                raise ContractError(
                    f'{JOINT_STATES}: position, velocity and effort of '
                    f'{self.joint} and its motor required, each within '
                    f'{MAX_ABS_INPUT:g}'
                )
        except ContractError as exc:
            # Before any answer a malformed sample is the driver's layout: the run cannot start.
            (self.contract_error if self.steps == 0 else self.reject)(str(exc))
            return
        assert self.stepper is not None
        self.stepper.sample(inputs)

    # -- one step ----------------------------------------------------------------------------
    def reference(self, stamp_ns: int) -> tuple[float, float] | None:
        """(θd [rad], θ̇d [rad/s]) at ``stamp_ns`` from the windows received, else None."""
        ref = self.track.sample(stamp_ns)
        if ref is None:
            return None
        return float(ref[0][0]), float(ref[1][0])

    def update(self, inputs: JointInputs, reference: tuple[float, float], dt: float) -> float:
        """The pure core of a step: the law on one sample, the voltage [V].

        What the controller manager calls (and :meth:`compute` for the node's own steppers):
        no message goes out; :attr:`last_output` keeps the law's output.

        Raises
        ------
        NonFiniteOutputError
            When the result would be non-finite (the law keeps its state).
        """
        out = step_law(self.law, self.received, inputs, reference, dt)
        self.last_output = out
        self.steps += 1
        self.contract_problem = ''
        self.saturated_steps += int(out.saturated)
        if self._gains_pending:  # say at once (and so in the bag) from which sample on
            self._gains_pending = False
            self.gains_changed_at = inputs.stamp
            self._report()
        return out.v

    def compute(self, inputs: JointInputs, dt: float) -> tuple[bytes, LawOutput] | None:
        """Run the law on one sample: the command bytes and the law's output.

        None when no reference covers the sample or the result would be non-finite (the
        law then keeps its state).
        """
        ref = self.reference(inputs.stamp)
        if ref is None:
            return None
        try:
            self.update(inputs, ref, dt)
        except NonFiniteOutputError as exc:
            self.reject(f'{self.joint}: sample {inputs.stamp} ns: {exc}')
            return None
        out = self.last_output
        assert out is not None
        return self._enc.command(self.joint, inputs.stamp, out.v), out

    def publish_state(self, stamp: int, out: LawOutput, index: int) -> None:
        """``/<joint>/controller_state`` for the ``index``-th step, every n-th only."""
        data = self.state_bytes(stamp, out, index)
        if data is not None:
            self.send_state(data)

    def state_bytes(self, stamp: int, out: LawOutput, index: int) -> bytes | None:
        """The controller state of the ``index``-th step, when it is an n-th one."""
        if self.state_every and index % self.state_every == 0:
            return self._enc.controller_state(self.joint, stamp, out)
        return None

    def contract_error(self, message: str, count: bool = True) -> None:
        """A sample publisher breaks the contract so that the run cannot start: say why.

        Counted as a rejected input (unless ``count`` is False); logged as an ERROR once and
        reported as the ERROR of every ``/diagnostics`` status (at once, then each report)
        until a sample is answered.
        """
        self.rejected += count
        if not self.contract_problem:
            self.contract_problem = message
            self.log(ERROR, message)
            self._report()

    def _report(self) -> None:
        values = {
            'steps': self.steps,
            'rejected_messages': self.rejected,
            'saturated_steps': self.saturated_steps,
            'gains_changed_at_stamp_ns': self.gains_changed_at,
            **(self.stepper.stats() if self.stepper is not None else {}),
        }
        level = WARN if self.rejected else OK
        self.publish_status(
            ERROR if self.contract_problem else level, self.contract_problem or 'running', values
        )
