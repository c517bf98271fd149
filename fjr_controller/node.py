"""The voltage-controller node: one instance per joint (``-p joint:=joint2``).

Subscribes ``/joint_states`` (one message per sample: its joint's θ, θ̇ and its motor's θm,
θ̇m, Ia) and ``/reference`` (windows of θd, θ̇d, sampled at the sample's stamp); publishes
``/<joint>/voltage_command`` stamped with the sample it answers, and every n-th step
``/<joint>/controller_state``. Every input of a step comes from one sample. Lockstep: it
answers each sample exactly once with ε = the nominal period (a re-sent sample gets the same
answer again) and waits for the reference if it is not there yet. Real time: the newest
sample wins (KEEP_LAST 1); a sample older than ``realtime.max_sample_age_periods`` on arrival,
or one without reference, is skipped, never queued; ε = the time between the samples used.

Hosted by the controller manager (``VoltageController(hosted=True)``, ``fjr_manager``): the
node keeps its parameters, live gains, ``/reference`` subscription, controller state and
diagnostics, but takes no samples: the manager's loop calls
:meth:`VoltageController.reference` and :meth:`VoltageController.update`, then
:meth:`VoltageController.publish_output` once the step is written.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import rclpy.clock
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from fjr_controller.errors import ControllerParameterError, NonFiniteOutputError
from fjr_controller.law import LawOutput
from fjr_controller.node_params import CONTROLLER_SPECS
from fjr_controller.params import (CASCADE_PARAMETER_FIELDS, cascade_params_from_ros,
                                   controller_from_ros, controller_node_params,
                                   LAW_PARAMETER_FIELDS, law_params_from_ros, make_law)
from fjr_controller.node_params_gen import ControllerNodeParams
from fjr_msgs_py.params import ParamError
from fjr_hardware.interface import JointInputs
from fjr_msgs_py.cdr import ContractEncoder, JointStateReader
from fjr_msgs_py.contract import (command_topic, CONTROLLER_STATE_FIELDS,
                                  controller_state_topic, DIAGNOSTICS, DIAGNOSTICS_QOS,
                                  JOINT_STATES, MODES, motor_name, reader_qos, REFERENCE,
                                  REFERENCE_QOS, STREAM_QOS)
from fjr_msgs_py.convert import lockstep_stamp_problem, MAX_FUTURE_NS, NS_PER_S, period_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.guard import (check_policy, expected_from_params, ForeignPublisher,
                              PublisherGuard, report_foreign, watch)
from fjr_msgs_py.params import node_help
from fjr_msgs_py.reference import decode_window, ReferenceTrack
from fjr_msgs_py.ros import diagnostic_array, qos_profile
from fjr_msgs_py.ros_params import declare_specs, ParameterStartupError
from fjr_msgs_py.spin import realtime_priority, run_node

#: Wall period [s] of the check that holds a first output until subscribers match.
HOLD_POLL_S = 0.002
#: Inputs beyond this magnitude are rejected as absurd (SI units).
MAX_ABS_INPUT = 1e9
#: Wall period [s] of the controller's /diagnostics report.
DIAGNOSTICS_PERIOD_S = 1.0


class VoltageController(Node):
    """One joint's voltage law as a ROS 2 node (``hosted``: inside the controller manager)."""

    def __init__(self, *, hosted: bool = False, **kwargs: Any) -> None:
        # declare_specs sees what the params file sets as declared parameters
        super().__init__('voltage_controller',
                         automatically_declare_parameters_from_overrides=True, **kwargs)
        try:
            p = controller_node_params(declare_specs(self, CONTROLLER_SPECS))
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        #: The declared parameters (rebuilt, validated, on a live change).
        self.p = p
        self.joint: str = p.joint
        if p.mode not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        self.mode: str = p.mode
        try:
            self.foreign_policy = check_policy(p.foreign_publishers)
        except ValueError as exc:
            raise ParameterStartupError(str(exc)) from exc
        #: Exit code once the node stopped by itself (a foreign publisher), else None.
        self.stop_code: int | None = None
        self.eps: float = p.control_period_s
        self.period_ns = period_ns(self.eps)
        try:
            self.controller = controller_from_ros(p)
            if self.controller == 'voltage':
                self._law_fields, self._law_params = LAW_PARAMETER_FIELDS, law_params_from_ros
            else:
                self._law_fields = CASCADE_PARAMETER_FIELDS
                self._law_params = cascade_params_from_ros
            self.law = make_law(p)
            # Load (or compile) the law's kernel now, not while the first samples arrive
            # (real time: a first call inside a callback would miss the run's start).
            make_law(p).step(theta_d=0.0, theta_d_dot=0.0, theta=0.0, theta_dot=0.0, theta_m=0.0,
                             theta_m_dot=0.0, i_a=0.0, dt=self.eps)
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.state_every: int = p.controller_state_every_n
        #: Hosted by the controller manager (module docstring).
        self.hosted = hosted
        #: The law's output of the last :meth:`update` (LawOutput), None before the first.
        self.last_output: LawOutput | None = None

        self.pub_cmd = self.create_publisher(JointState, command_topic(self.joint),
                                             qos_profile(STREAM_QOS))
        self.pub_state = self.create_publisher(JointState, controller_state_topic(self.joint),
                                               qos_profile(STREAM_QOS))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                              qos_profile(DIAGNOSTICS_QOS))
        self._enc = ContractEncoder([self.joint], [f for f, _ in CONTROLLER_STATE_FIELDS])
        self._reader = JointStateReader([self.joint, motor_name(self.joint)], JOINT_STATES)
        self.track = ReferenceTrack([self.joint])
        self.rejected = 0
        #: Why no sample can be answered (a contract violation of the driver), '' if none.
        self.contract_problem = ''
        self.steps = 0
        self.saturated_steps = 0
        self._gains_pending = False
        #: Stamp [ns] of the first sample answered with the newest live gains (-1: none).
        self.gains_changed_at = -1
        self.stepper: LockstepStepper | RealtimeStepper | None = (
            None if hosted
            else LockstepStepper(self, p.min_command_subscribers) if self.mode == 'lockstep'
            else RealtimeStepper(self, p.realtime.max_sample_age_periods))
        # Steady clock: reports also while simulated time stands still.
        self.steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._report,
                                             clock=self.steady)
        # Raw CDR in and out (fjr_msgs_py.cdr): the same bytes the offline simulator writes.
        self.create_subscription(JointTrajectory, REFERENCE, self._on_reference,
                                 qos_profile(REFERENCE_QOS), raw=True)
        if not hosted:
            self.create_subscription(JointState, JOINT_STATES, self._on_sample,
                                     qos_profile(reader_qos(self.mode)), raw=True)
        consumed = {REFERENCE: 'reference'} if hosted else {JOINT_STATES: 'states',
                                                             REFERENCE: 'reference'}
        self.guard = PublisherGuard(self, expected_from_params(p, [self.joint], consumed))
        self._guard_timer = watch(self, self.guard, p.foreign_publishers_check_period_s,
                                  self.on_foreign)
        self.get_logger().info(
            f'{self.joint}: {self.mode} {self.controller} law, ε = {self.eps} s, '
            f'{"hosted by the controller manager, " if hosted else ""}{self.law.params}')
        if self.mode == 'realtime' and p.realtime.priority > 0 and not hosted:
            self.get_logger().info(realtime_priority(priority=p.realtime.priority))

    # -- parameters ------------------------------------------------------------------------
    def _candidate(self, params: list[Any]) -> ControllerNodeParams:
        """The parameters with ``params`` set (validated: ParamError)."""
        declared = {s.name for s in ControllerNodeParams.SPECS}
        return self.p.replace(**{prm.name: prm.value for prm in params
                                 if prm.name in declared})

    def _validate_parameters(self, params: list[Any]) -> SetParametersResult:
        try:
            self._law_params(self._candidate(params))
        except (ControllerParameterError, ParamError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Any]) -> None:
        self.p = self._candidate(params)
        if any(prm.name in self._law_fields for prm in params):
            self.law.params = self._law_params(self.p)
            self._gains_pending = True
            self.get_logger().info(f'{self.joint}: gains now {self.law.params}')

    # -- inputs ----------------------------------------------------------------------------
    def reject(self, why: str) -> None:
        """Count and (throttled) log an ignored input."""
        self.rejected += 1
        self.get_logger().warning(f'ignored input: {why}', throttle_duration_sec=1.0)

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
            inputs = JointInputs(stamp, float(pos[0]), float(vel[0]), float(pos[1]),
                                 float(vel[1]), float(eff[1]))
            values = (inputs.theta, inputs.theta_dot, inputs.theta_m, inputs.theta_m_dot,
                      inputs.current)
            if not all(abs(x) <= MAX_ABS_INPUT for x in values):  # False for NaN too
                raise ContractError(f'{JOINT_STATES}: position, velocity and effort of '
                                    f'{self.joint} and its motor required, each within '
                                    f'{MAX_ABS_INPUT:g}')
        except ContractError as exc:
            # Before any answer a malformed sample is the driver's layout: the run cannot start.
            (self.contract_error if self.steps == 0 else self.reject)(str(exc))
            return
        assert self.stepper is not None
        self.stepper.sample(inputs)

    def on_foreign(self, found: list[ForeignPublisher]) -> None:
        """A foreign publisher of states or reference: report; with ``stop``, stop answering.

        The node then exits with :data:`~fjr_msgs_py.guard.EXIT_FOREIGN_PUBLISHER`; in real
        time the plant's command timeout puts the motor at 0 V.
        """
        code = report_foreign(self, found, self.foreign_policy, self.joint,
                              prefix=f'{self.joint}: ', wait=self.stop_code is None)
        if self.stop_code is None:
            self.stop_code = code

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
        out = self.law.step(theta_d=reference[0], theta_d_dot=reference[1],
                            theta=inputs.theta, theta_dot=inputs.theta_dot,
                            theta_m=inputs.theta_m, theta_m_dot=inputs.theta_m_dot,
                            i_a=inputs.current, dt=dt)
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

    def publish_output(self, stamp: int, index: int) -> None:
        """Hosted: the command of the last :meth:`update` and (every n-th) the controller state."""
        out = self.last_output
        assert out is not None, 'update() first'
        self.pub_cmd.publish(self._enc.command(self.joint, stamp, out.v))
        self.publish_state(stamp, out, index)

    def publish_command(self, stamp: int, v: float) -> None:
        """Hosted: a command of ``v`` [V] for the sample ``stamp`` (the manager forced it)."""
        self.pub_cmd.publish(self._enc.command(self.joint, stamp, v))

    def publish_state(self, stamp: int, out: LawOutput, index: int) -> None:
        """``/<joint>/controller_state`` for the ``index``-th step, every n-th only."""
        data = self.state_bytes(stamp, out, index)
        if data is not None:
            self.pub_state.publish(data)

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
            self.get_logger().error(message)
            self._report()

    def _report(self) -> None:
        values = {'steps': self.steps, 'rejected_messages': self.rejected,
                  'saturated_steps': self.saturated_steps,
                  'gains_changed_at_stamp_ns': self.gains_changed_at,
                  **(self.stepper.stats() if self.stepper is not None else {})}
        level = DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK
        self.pub_diag.publish(diagnostic_array(
            self.get_clock().now().to_msg(), self.get_name(),
            DiagnosticStatus.ERROR if self.contract_problem else level,
            self.contract_problem or 'running', self.joint, values))


def first_stamp_error(problem: str) -> str:
    """The error for a lockstep run whose first sample has an unacceptable stamp."""
    return (f'lockstep: first sample rejected: {problem}; lockstep samples are stamped with '
            'simulated time, sample k at k * period_ns from 0 (is the driver running in real '
            'time, or stamping with the system clock?)')


def stale_stamp_error(stamp: int, now: int) -> str:
    """The error for real-time samples far older than any transport delay."""
    return (f'real time: sample stamped {stamp} ns is {(now - stamp) / NS_PER_S:.6g} s old on '
            'arrival: stamp samples with the system clock (ROS time, use_sim_time false) on a '
            'host sharing this clock; a steady-clock or simulated-time stamp looks this old')


class LockstepStepper:
    """Answers each sample stamp exactly once, ε nominal; waits for the reference."""

    def __init__(self, node: VoltageController, min_subscribers: int) -> None:
        self.node = node
        self.min_subscribers = min_subscribers
        self.last_stamp: int | None = None
        self.last_cmd: bytes | None = None
        self.pending: JointInputs | None = None
        self._held_states: list[bytes] = []
        self.waiting_for_reference = 0
        self._held: bytes | None = None
        self._hold_timer: Any = None

    def sample(self, inputs: JointInputs) -> None:
        """Answer a new sample, re-send the answer to a repeated one, ignore an older one."""
        node, last = self.node, self.last_stamp
        stamp = inputs.stamp
        problem = lockstep_stamp_problem(stamp, last, node.period_ns)
        if problem and last is None:
            node.contract_error(first_stamp_error(problem))
            return
        if problem:
            node.reject(problem)
            return
        if last is not None and stamp <= last:
            if stamp == last and self.last_cmd is not None:
                self._publish(self.last_cmd, None)  # the plant retransmitted: answer again
            return
        self.pending = inputs
        self._try()

    def reference_arrived(self) -> None:
        """A window came: answer the sample that was waiting for it."""
        self._try()

    def _try(self) -> None:
        inputs = self.pending
        if inputs is None:
            return
        node = self.node
        result = node.compute(inputs, node.eps)
        if result is None:
            if node.track.sample(inputs.stamp) is None:
                self.waiting_for_reference += 1
            return
        self.pending = None
        cmd, out = result
        self.last_stamp = inputs.stamp
        self.last_cmd = cmd
        self._publish(cmd, node.state_bytes(inputs.stamp, out, inputs.stamp // node.period_ns))

    def _ready(self) -> bool:
        """Whether the first outputs may go (their subscribers are matched).

        The command's: plant and recorder; the controller state's: the recorder (one fewer).
        """
        node = self.node
        return (node.pub_cmd.get_subscription_count() >= self.min_subscribers
                and node.pub_state.get_subscription_count() >= self.min_subscribers - 1)

    def _publish(self, cmd: bytes, state: bytes | None) -> None:
        node = self.node
        if self._held is None and self.min_subscribers and not self._ready():
            self._held = cmd
            self._held_states = [state] if state is not None else []
            if self._hold_timer is None:
                # Steady clock: in lockstep, simulated time stands still until we answer.
                self._hold_timer = node.create_timer(HOLD_POLL_S, self._release_held,
                                                     clock=node.steady)
            return
        if self._held is not None:
            self._held = cmd  # a newer output replaces a held one
            if state is not None and state not in self._held_states:
                self._held_states.append(state)
            return
        node.pub_cmd.publish(cmd)
        if state is not None:
            node.pub_state.publish(state)

    def _release_held(self) -> None:
        node = self.node
        if self._ready() and self._held:
            cmd, self._held = self._held, None
            node.destroy_timer(self._hold_timer)
            self._hold_timer = None
            self.min_subscribers = 0
            node.pub_cmd.publish(cmd)
            for state in self._held_states:
                node.pub_state.publish(state)
            self._held_states = []

    def stats(self) -> dict[str, Any]:
        """Counters for ``/diagnostics``."""
        return {'samples_waiting_for_reference': self.waiting_for_reference}


class RealtimeStepper:
    """Acts on the newest sample only; skips a late or reference-less one; ε from stamps."""

    def __init__(self, node: VoltageController, max_age_periods: float) -> None:
        self.node = node
        self.max_age_ns = max_age_periods * node.period_ns
        self.last_stamp: int | None = None
        self.skipped_late = 0
        self.skipped_no_reference = 0
        self.unseen = 0
        self.latencies: list[float] = []
        self.index = 0

    def reference_arrived(self) -> None:
        """Nothing waits for the reference in real time."""

    def sample(self, inputs: JointInputs) -> None:
        """Answer a sample now, or skip it."""
        node = self.node
        now = time.time_ns()  # the ROS system clock (no simulated time in real time)
        stamp, last = inputs.stamp, self.last_stamp
        if last is not None and stamp <= last:
            node.reject(f'stamp {stamp} ns not after the last sample {last} ns (out of order)')
            return
        if stamp > now + MAX_FUTURE_NS:
            node.reject(f'stamp {stamp} ns is in the future')
            return
        if self.max_age_ns and now - stamp > self.max_age_ns:
            if now - stamp > MAX_FUTURE_NS and node.steps == 0:
                node.contract_error(stale_stamp_error(stamp, now), count=False)
            self.skipped_late += 1
            return
        gap = 1 if last is None else (stamp - last)
        dt = node.eps if last is None or gap == node.period_ns else gap / NS_PER_S
        result = node.compute(inputs, dt)
        if result is None:
            self.skipped_no_reference += 1
            return
        cmd, out = result
        node.pub_cmd.publish(cmd)
        self.latencies.append((time.time_ns() - stamp) / NS_PER_S)
        if last is not None and gap % node.period_ns == 0:
            self.unseen += gap // node.period_ns - 1
        self.last_stamp = stamp
        node.publish_state(stamp, out, self.index)
        self.index += 1

    def stats(self) -> dict[str, Any]:
        """Counters and the sample→publish latency [ms] since the last report."""
        out: dict[str, Any] = {
            'skipped_samples': self.skipped_late + self.skipped_no_reference + self.unseen,
            'skipped_late': self.skipped_late,
            'skipped_no_reference': self.skipped_no_reference,
            'unseen_samples': self.unseen}
        if self.latencies:
            a = np.asarray(self.latencies) * 1e3
            out.update({'latency_p50_ms': float(np.percentile(a, 50)),
                        'latency_p99_ms': float(np.percentile(a, 99)),
                        'latency_max_ms': float(a.max())})
            self.latencies.clear()
        return out


def main(args: list[str] | None = None) -> int:
    """Entry point of ``voltage_controller``; the node name is ``<joint>_controller``."""
    return run_node('voltage_controller', VoltageController, lambda: node_help(
        'voltage_controller', __doc__.strip().splitlines()[0]
        + ' Run one per joint: -p joint:=joint2 -r __node:=joint2_controller (default node '
        'name voltage_controller; drivers and the recorder expect <joint>_controller).',
        CONTROLLER_SPECS), args, exit_code=lambda node: node.stop_code)


if __name__ == '__main__':
    sys.exit(main())
