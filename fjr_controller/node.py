"""The voltage-controller node: one instance per joint (``-p joint:=joint2``).

Subscribes ``/joint_states``, ``/motor_states``, ``/motor_currents`` and ``/reference``;
publishes ``/<joint>/voltage_command`` and ``/<joint>/controller_state``. In lockstep mode it
answers each plant sample exactly once, with the sample's stamp and ε = the nominal period;
in real-time mode it acts on every joint state it receives, with ε taken from the stamps.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy.clock
from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import JointState

from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import VoltageLaw
from fjr_controller.node_params import CONTROLLER_SPECS, MODES
from fjr_controller.params import law_params_from_ros
from fjr_msgs_py.params import node_help
from fjr_msgs_py.contract import (command_topic, CONTROLLER_STATE_FIELDS,
                                  controller_state_topic, DIAGNOSTICS,
                                  DIAGNOSTICS_QOS, JOINT_STATES, MOTOR_CURRENTS, MOTOR_STATES,
                                  REFERENCE, STREAM_QOS)
from fjr_msgs_py.cdr import ContractEncoder, DecodedJointState
from fjr_msgs_py.convert import (lockstep_stamp_problem, MAX_FUTURE_NS, NS_PER_S, period_ns,
                                 read_joint_state)
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.ros import diagnostic_array, qos_profile
from fjr_msgs_py.ros_params import declare_specs, ParameterStartupError
from fjr_msgs_py.spin import run_node

LAW_NAMES = ('kp', 'kd', 'ki', 'beta', 'kb_hat_v_s_per_rad', 'r_hat_ohm', 'u_max_v')
#: How many unanswered stamps are kept while waiting for the other inputs.
MAX_PENDING = 1000
#: Wall period [s] of the check that holds a first output until subscribers match.
HOLD_POLL_S = 0.002
#: Inputs beyond this magnitude are rejected as absurd (SI units).
MAX_ABS_INPUT = 1e9
#: Wall period [s] of the controller's /diagnostics report.
DIAGNOSTICS_PERIOD_S = 1.0


class VoltageController(Node):
    """One joint's voltage law as a ROS 2 node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('voltage_controller', **kwargs)
        p = declare_specs(self, CONTROLLER_SPECS)
        self.joint: str = p['joint']
        if p['mode'] not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        self.mode: str = p['mode']
        self.eps: float = p['control_period_s']
        self.period_ns = period_ns(self.eps)
        try:
            self.law = VoltageLaw(law_params_from_ros({n: p[n] for n in LAW_NAMES}))
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.min_subscribers: int = p['min_command_subscribers']

        qos = qos_profile(STREAM_QOS)
        self.pub_cmd = self.create_publisher(JointState, command_topic(self.joint), qos)
        self.pub_state = self.create_publisher(JointState, controller_state_topic(self.joint),
                                               qos)
        # stamp_ns -> partial inputs {'js': (θ, θ̇), 'ms': (θm, θ̇m), 'cur': Ia, 'ref': (...)}
        self._pending: dict[int, dict[str, Any]] = {}
        self._last_stamp: int | None = None
        self._last_out: tuple[Any, Any] | None = None
        self._held: tuple[Any, Any] | None = None
        self._latest: dict[str, Any] = {}
        self.rejected = 0
        self.steps = 0
        self.saturated_steps = 0
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                              qos_profile(DIAGNOSTICS_QOS))
        # Wall-clock (steady) timer: reports also while simulated time stands still.
        self._steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._report,
                                             clock=self._steady)
        self._enc = ContractEncoder([self.joint], [f for f, _ in CONTROLLER_STATE_FIELDS])
        # Raw CDR in and out (fjr_msgs_py.cdr): the same bytes the offline simulator writes.
        for topic, key in ((JOINT_STATES, 'js'), (MOTOR_STATES, 'ms'),
                           (MOTOR_CURRENTS, 'cur'), (REFERENCE, 'ref')):
            self.create_subscription(JointState, topic,
                                     lambda data, k=key, t=topic: self._on_input(k, t, data),
                                     qos, raw=True)
        self._hold_timer = None
        self.get_logger().info(
            f'{self.joint}: {self.mode} voltage law, ε = {self.eps} s, {self.law.params}')

    # -- parameters ---------------------------------------------------------------------
    def _candidate(self, params: list[Any]) -> dict[str, Any]:
        values = {n: self.get_parameter(n).value for n in LAW_NAMES}
        for prm in params:
            if prm.name in values:
                values[prm.name] = prm.value
        return values

    def _validate_parameters(self, params: list[Any]) -> SetParametersResult:
        try:
            law_params_from_ros(self._candidate(params))
        except ControllerParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Any]) -> None:
        if any(prm.name in LAW_NAMES for prm in params):
            self.law.params = law_params_from_ros(self._candidate([]))
            self.get_logger().info(f'{self.joint}: gains now {self.law.params}')

    # -- inputs -------------------------------------------------------------------------
    def _parse(self, key: str, topic: str, msg: DecodedJointState) -> Any:
        values = self._fields(key, topic, msg)
        for arr in values:
            if abs(float(arr[0])) > MAX_ABS_INPUT:
                raise ContractError(f'{topic}: |value| {abs(float(arr[0])):.3g} beyond '
                                    f'{MAX_ABS_INPUT:g}')
        return values

    def _fields(self, key: str, topic: str, msg: DecodedJointState) -> Any:
        fields = ('effort',) if key == 'cur' else ('position', 'velocity')
        return read_joint_state(msg, [self.joint], fields, topic)

    def _on_input(self, key: str, topic: str, data: bytes) -> None:
        try:
            msg = DecodedJointState(data)
            values = self._parse(key, topic, msg)
        except ContractError as exc:
            self.rejected += 1
            self.get_logger().warning(f'ignored message: {exc}', throttle_duration_sec=1.0)
            return
        stamp = msg.stamp_ns
        reason = self._bad_stamp(key, stamp)
        if reason:
            self.rejected += 1
            self.get_logger().warning(f'ignored {topic} message: {reason}',
                                      throttle_duration_sec=1.0)
            return
        if self.mode == 'realtime':
            self._latest[key] = (stamp, values)
            if key == 'js' and all(k in self._latest for k in ('ms', 'cur', 'ref')):
                self._step_realtime(stamp)
            return
        if self._last_stamp is not None and stamp <= self._last_stamp:
            if stamp == self._last_stamp and key == 'js' and self._last_out is not None:
                self._publish(*self._last_out)  # the plant retransmitted: answer again
            return
        slot = self._pending.setdefault(stamp, {})
        slot[key] = values
        if len(slot) == 4:
            del self._pending[stamp]
            self._step_lockstep(stamp, slot)
        elif len(self._pending) > MAX_PENDING:
            self._pending.pop(min(self._pending))

    def _bad_stamp(self, key: str, stamp: int) -> str:
        """Why a stamp is unacceptable ('' when it is fine)."""
        last = self._last_stamp
        if self.mode == 'realtime':
            if key == 'js' and last is not None and stamp <= last:
                return f'stamp {stamp} ns not after the last sample {last} ns (out of order)'
            if stamp > self.get_clock().now().nanoseconds + MAX_FUTURE_NS:
                return f'stamp {stamp} ns is in the future'
            return ''
        problem = lockstep_stamp_problem(stamp, last, self.period_ns)
        if not problem and last is not None and stamp < last:
            problem = f'stamp {stamp} ns is older than the last answered step {last} ns'
        return problem

    def _report(self) -> None:
        self.pub_diag.publish(diagnostic_array(
            self.get_clock().now().to_msg(), self.get_name(),
            DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK, 'running',
            self.joint, {'steps': self.steps, 'rejected_messages': self.rejected,
                         'saturated_steps': self.saturated_steps}))

    def _compute(self, stamp: int, slot: dict[str, Any], dt: float) -> tuple[Any, Any] | None:
        th, thd = slot['js'][0][0], slot['js'][1][0]
        thm, thmd = slot['ms'][0][0], slot['ms'][1][0]
        ia = slot['cur'][0][0]
        ref, refd = slot['ref'][0][0], slot['ref'][1][0]
        law = self.law
        saved = (law.v_prev, law.integral, law.theta_md_prev)
        out = law.step(float(ref), float(refd), float(th), float(thd), float(thm),
                       float(thmd), float(ia), dt)
        if not all(math.isfinite(x) for x in (out.v, out.u_unclipped, out.vd_hat, out.theta_md,
                                              out.theta_md_dot, out.integral)):
            law.v_prev, law.integral, law.theta_md_prev = saved  # keep the last safe state
            self.rejected += 1
            self.get_logger().error(f'{self.joint}: inputs at stamp {stamp} ns give a '
                                    'non-finite voltage; step ignored', throttle_duration_sec=1.0)
            return None
        self.steps += 1
        self.saturated_steps += int(out.saturated)
        cmd = self._enc.command(self.joint, stamp, out.v)
        state = self._enc.controller_state(self.joint, stamp, out)
        return cmd, state

    def _step_lockstep(self, stamp: int, slot: dict[str, Any]) -> None:
        out = self._compute(stamp, slot, self.eps)
        if out is None:
            return
        self._last_stamp = stamp
        self._last_out = out
        self._publish(*out)

    def _step_realtime(self, stamp: int) -> None:
        prev = self._last_stamp
        if prev is not None and stamp <= prev:
            return
        dt = self.eps if prev is None else (stamp - prev) / NS_PER_S
        slot = {k: v[1] for k, v in self._latest.items()}
        out = self._compute(stamp, slot, dt)
        if out is not None:
            self._last_stamp = stamp
            self._publish(*out)

    def _publish(self, cmd: Any, state: Any) -> None:
        if self._held is None and self.pub_cmd.get_subscription_count() < self.min_subscribers:
            self._held = (cmd, state)
            if self._hold_timer is None:
                # Steady clock: in lockstep, simulated time stands still until we answer.
                self._hold_timer = self.create_timer(HOLD_POLL_S, self._release_held,
                                                     clock=self._steady)
            return
        if self._held is not None:
            self._held = (cmd, state)  # newer output replaces a held one
            return
        self.pub_cmd.publish(cmd)
        self.pub_state.publish(state)

    def _release_held(self) -> None:
        if self.pub_cmd.get_subscription_count() >= self.min_subscribers and self._held:
            cmd, state = self._held
            self._held = None
            self.destroy_timer(self._hold_timer)
            self._hold_timer = None
            self.min_subscribers = 0
            self.pub_cmd.publish(cmd)
            self.pub_state.publish(state)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``voltage_controller``; the node name is ``<joint>_controller``."""
    return run_node('voltage_controller', VoltageController, lambda: node_help(
        'voltage_controller', __doc__.strip().splitlines()[0]
        + ' Run one per joint: -p joint:=joint2 -r __node:=joint2_controller.',
        CONTROLLER_SPECS), args)



if __name__ == '__main__':
    sys.exit(main())
