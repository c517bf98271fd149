"""The voltage-controller node: one instance per joint (``-p joint:=joint2``).

Subscribes ``/joint_states`` (one message per sample: its joint's θ, θ̇ and its motor's θm,
θ̇m, Ia) and ``/reference`` (windows of θd, θ̇d, sampled at the sample's stamp); publishes
``/<joint>/voltage_command`` stamped with the sample it answers, and every n-th step
``/<joint>/controller_state``. Every input of a step comes from one sample. Lockstep: it
answers each sample exactly once with ε = the nominal period (a re-sent sample gets the same
answer again) and waits for the reference if it is not there yet. Real time: the newest
sample wins (KEEP_LAST 1); a sample older than ``realtime.max_sample_age_periods`` on arrival,
or one without reference, is skipped, never queued; ε = the time between the samples used.

This node is an adapter: what it does with the messages is ROS-free
(:class:`fjr_controller.run.ControllerRun`, the steppers of :mod:`fjr_controller.stepping`).
The controller manager hosts it without samples of its own
(:class:`fjr_manager.hosting.HostedController`).
"""

from __future__ import annotations

import sys
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
import rclpy.clock
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from fjr_controller.errors import ControllerParameterError
from fjr_controller.params import controller_node_params
from fjr_controller.run import ControllerRun
from fjr_controller.stepping import LockstepStepper, RealtimeStepper
from fjr_msgs_py.cdr import ContractEncoder
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    JOINT_STATES,
    OK,
    REFERENCE,
    REFERENCE_QOS,
    STREAM_QOS,
    command_topic,
    controller_state_topic,
    reader_qos,
)
from fjr_msgs_py.controller_params import CONTROLLER_SPECS
from fjr_msgs_py.controller_params_gen import ControllerNodeParams
from fjr_msgs_py.guard import ForeignPublisher, PublisherGuard, expected_from_params, watch
from fjr_params.spec import node_help
from fjr_ros.ros import diagnostic_array, qos_profile, report_foreign
from fjr_ros.ros_params import ParameterStartupError, declare_specs, startup_mode, startup_policy
from fjr_ros.spin import realtime_priority, run_node

#: Wall period [s] of the controller's /diagnostics report.
DIAGNOSTICS_PERIOD_S = 1.0


class VoltageController(ControllerRun, Node):
    """One joint's voltage law as a ROS 2 node."""

    def __init__(self, **kwargs: Any) -> None:
        # declare_specs sees what the params file sets as declared parameters
        super().__init__(
            'voltage_controller', automatically_declare_parameters_from_overrides=True, **kwargs
        )
        try:
            p = controller_node_params(declare_specs(self, CONTROLLER_SPECS))
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        self.mode = startup_mode(p.mode)
        self.foreign_policy = startup_policy(p.foreign_publishers)
        self.stop_code = None
        try:
            self.setup_run(p)
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.pub_cmd = self.create_publisher(
            JointState, command_topic(self.joint), qos_profile(STREAM_QOS)
        )
        self.pub_state = self.create_publisher(
            JointState, controller_state_topic(self.joint), qos_profile(STREAM_QOS)
        )
        self.pub_diag = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS, qos_profile(DIAGNOSTICS_QOS)
        )
        self._enc = ContractEncoder([self.joint], [f for f, _ in CONTROLLER_STATE_FIELDS])
        self._reader = self.sample_reader(self.joint)
        # Steady clock: reports also while simulated time stands still.
        self.steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._report, clock=self.steady)
        # Raw CDR in and out (fjr_msgs_py.cdr): the same bytes the offline simulator writes.
        self.create_subscription(
            JointTrajectory, REFERENCE, self._on_reference, qos_profile(REFERENCE_QOS), raw=True
        )
        consumed = self._take_samples(p)
        self.guard = PublisherGuard(self, expected_from_params(p, [self.joint], consumed))
        self._guard_timer = watch(
            self, self.guard, p.foreign_publishers_check_period_s, self.on_foreign
        )
        self.get_logger().info(
            f'{self.joint}: {self.mode} {self.controller} law, ε = {self.eps} s, '
            f'{"hosted by the controller manager, " if self.stepper is None else ""}'
            f'{self.law.params}'
        )
        if self.mode == 'realtime' and p.realtime.priority > 0 and self.stepper is not None:
            self.get_logger().info(realtime_priority(priority=p.realtime.priority))

    def _take_samples(self, p: ControllerNodeParams) -> dict[str, str]:
        """The stepper and the ``/joint_states`` subscription; the consumed topics' roles."""
        self.stepper = (
            LockstepStepper(self, p.min_command_subscribers)
            if self.mode == 'lockstep'
            else RealtimeStepper(self, p.realtime.max_sample_age_periods)
        )
        self.create_subscription(
            JointState, JOINT_STATES, self._on_sample, qos_profile(reader_qos(self.mode)), raw=True
        )
        return {JOINT_STATES: 'states', REFERENCE: 'reference'}

    def _validate_parameters(self, params: list[Any]) -> SetParametersResult:
        reason = self.gains_problem({prm.name: prm.value for prm in params})
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Any]) -> None:
        self.apply_gains({prm.name: prm.value for prm in params})

    def on_foreign(self, found: list[ForeignPublisher]) -> None:
        """A foreign publisher of states or reference: report; with ``stop``, stop answering.

        The node then exits with ``ExitCode.FOREIGN_PUBLISHER``; in real
        time the plant's command timeout puts the motor at 0 V.
        """
        code = report_foreign(
            self,
            found,
            self.foreign_policy,
            self.joint,
            prefix=f'{self.joint}: ',
            wait=self.stop_code is None,
        )
        if self.stop_code is None:
            self.stop_code = code

    # -- the I/O primitives of fjr_controller.run.ControllerRun ----------------------------
    def send_command(self, data: bytes) -> None:
        """Publish a command."""
        self.pub_cmd.publish(data)

    def send_state(self, data: bytes) -> None:
        """Publish a controller state."""
        self.pub_state.publish(data)

    def publish_status(self, level: int, message: str, values: dict[str, Any]) -> None:
        """One status on ``/diagnostics``, stamped with the ROS clock."""
        self.pub_diag.publish(
            diagnostic_array(
                self.get_clock().now().to_msg(),
                self.get_name(),
                level,
                message,
                self.joint,
                values,
            )
        )

    def log(self, level: int, message: str) -> None:
        """Info (OK) or error in the log (one call site per severity, as rclpy requires)."""
        if level == OK:
            self.get_logger().info(message)
        else:
            self.get_logger().error(message)

    def reject(self, why: str) -> None:
        """Count and (throttled) log an ignored input."""
        self.rejected += 1
        self.get_logger().warning(f'ignored input: {why}', throttle_duration_sec=1.0)

    def output_subscribers(self) -> tuple[int, int]:
        """Subscribers of the command and of the controller state."""
        return self.pub_cmd.get_subscription_count(), self.pub_state.get_subscription_count()

    def start_timer(self, period_s: float, callback: Callable[[], None]) -> Any:
        """A steady-clock timer (in lockstep, simulated time stands still until we answer)."""
        return self.create_timer(period_s, callback, clock=self.steady)

    def stop_timer(self, timer: Any) -> None:
        """Destroy a timer."""
        self.destroy_timer(timer)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``voltage_controller``; the node name is ``<joint>_controller``."""
    return run_node(
        'voltage_controller',
        VoltageController,
        lambda: node_help(
            'voltage_controller',
            __doc__.strip().splitlines()[0]
            + ' Run one per joint: -p joint:=joint2 -r __node:=joint2_controller (default node '
            'name voltage_controller; drivers and the recorder expect <joint>_controller).',
            CONTROLLER_SPECS,
        ),
        args,
        exit_code=lambda node: node.stop_code,
    )


if __name__ == '__main__':
    sys.exit(main())
