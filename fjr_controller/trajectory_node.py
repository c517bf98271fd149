"""The trajectory node: publishes θd, θ̇d on ``/reference`` for every plant sample.

It is driven by ``/joint_states``: for a sample stamped t_k (lockstep: t_k = k ε in
simulated time) it publishes the reference at t_k with the same stamp, so each controller
pairs state and reference exactly. In real-time mode t is measured from the first sample.
"""

from __future__ import annotations

import sys
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fjr_controller.errors import ControllerParameterError
from fjr_controller.node_params import MODES, TRAJECTORY_SPECS
from fjr_controller.params import trajectory_params_from_ros
from fjr_controller.trajectory import evaluate
from fjr_msgs_py.params import node_help
from fjr_msgs_py.contract import (DIAGNOSTICS, DIAGNOSTICS_QOS, JOINT_STATES, REFERENCE,
                                  STREAM_QOS)
from fjr_msgs_py.cdr import ContractEncoder, DecodedJointState
from fjr_msgs_py.convert import lockstep_stamp_problem, MAX_FUTURE_NS, NS_PER_S, period_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.ros import diagnostic_array, qos_profile
from fjr_msgs_py.ros_params import declare_specs, ParameterStartupError
from fjr_msgs_py.spin import run_node

HOLD_POLL_S = 0.002
#: Wall period [s] of the /diagnostics report (rejected messages, references sent).
DIAGNOSTICS_PERIOD_S = 1.0


class TrajectoryNode(Node):
    """Publishes the desired joint trajectory of SPEC §3."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('trajectory', **kwargs)
        p = declare_specs(self, TRAJECTORY_SPECS)
        if p['mode'] not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        try:
            self.traj = trajectory_params_from_ros(p)
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        self.names = list(p['joint_names'])
        self.mode = p['mode']
        self.eps = p['control_period_s']
        self.period_ns = period_ns(self.eps)
        self.min_subscribers = p['min_subscribers']
        qos = qos_profile(STREAM_QOS)
        self.pub = self.create_publisher(JointState, REFERENCE, qos)
        self._enc = ContractEncoder(self.names, ())
        self.create_subscription(JointState, JOINT_STATES, self._on_state, qos, raw=True)
        self._t0: int | None = None
        self._last: int | None = None
        self._held: list[Any] = []
        self.rejected = 0
        self.sent = 0
        self._timer = None
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                              qos_profile(DIAGNOSTICS_QOS))
        # Steady clock: reports (and releases held references) while simulated time stands
        # still.
        self._steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._report,
                                             clock=self._steady)
        self.get_logger().info(f'{self.traj.shape} reference for {self.names}, {self.mode}')

    def _on_state(self, data: bytes) -> None:
        try:
            stamp = DecodedJointState(data).stamp_ns
        except ContractError as exc:
            self.rejected += 1
            self.get_logger().warning(f'ignored joint state: {exc}', throttle_duration_sec=1.0)
            return
        reason = self._bad_stamp(stamp)
        if reason:
            self.rejected += 1
            self.get_logger().warning(f'ignored joint state: {reason}', throttle_duration_sec=1.0)
            return
        if self._t0 is None:
            self._t0 = 0 if self.mode == 'lockstep' else stamp
        if self._last is not None and stamp < self._last:
            self.rejected += 1
            self.get_logger().warning(f'ignored joint state: stamp {stamp} ns before the last '
                                      f'one {self._last} ns (out of order)',
                                      throttle_duration_sec=1.0)
            return
        if self.mode == 'lockstep':
            # t_k = k * ε exactly as the offline simulator computes it (SPEC §1-2).
            k, rem = divmod(stamp - self._t0, self.period_ns)
            t = k * self.eps if rem == 0 else (stamp - self._t0) / NS_PER_S
        else:
            t = (stamp - self._t0) / NS_PER_S
        self._last = stamp
        thd, thdd = evaluate(self.traj, t)
        self._send(self._enc.reference(stamp, thd.tolist(), thdd.tolist()))

    def _bad_stamp(self, stamp: int) -> str:
        """Why a sample's stamp is unacceptable ('' when it is fine)."""
        if self.mode == 'lockstep':
            return lockstep_stamp_problem(stamp, self._last, self.period_ns)
        if stamp > self.get_clock().now().nanoseconds + MAX_FUTURE_NS:
            return f'stamp {stamp} ns is in the future'
        return ''

    def _report(self) -> None:
        self.pub_diag.publish(diagnostic_array(
            self.get_clock().now().to_msg(), self.get_name(),
            DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK, 'running', 'fjr',
            {'references_sent': self.sent, 'rejected_messages': self.rejected}))

    def _send(self, msg: Any) -> None:
        self.sent += 1
        if self._held or self.pub.get_subscription_count() < self.min_subscribers:
            self._held.append(msg)
            if self._timer is None:
                # Steady clock: in lockstep, simulated time stands still until we answer.
                self._timer = self.create_timer(HOLD_POLL_S, self._release, clock=self._steady)
            return
        self.pub.publish(msg)

    def _release(self) -> None:
        if self.pub.get_subscription_count() >= self.min_subscribers:
            for msg in self._held:
                self.pub.publish(msg)
            self._held.clear()
            self.destroy_timer(self._timer)
            self._timer = None
            self.min_subscribers = 0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``trajectory``."""
    return run_node('trajectory', TrajectoryNode, lambda: node_help(
        'trajectory', __doc__.strip().splitlines()[0], TRAJECTORY_SPECS), args)



if __name__ == '__main__':
    sys.exit(main())
