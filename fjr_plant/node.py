"""The plant node: integrates the electro-mechanical model and publishes its measurements.

Publishes one ``/joint_states`` message per sample (joints, then ``<joint>_motor``
entries; ``/clock`` too in lockstep) and ``/diagnostics``; subscribes one
``/<joint>/voltage_command`` per joint. A hardware driver that replaces it speaks the same
topics. This node is an adapter: what it does with the messages is ROS-free
(:class:`fjr_plant.run.PlantRun`), and so is its loop -- :mod:`fjr_plant.lockstep` (default:
sample t_k, every joint's command stamped t_k, one period) or :mod:`fjr_plant.realtime` (a
steady timer at the control rate; a command takes effect on arrival, part-way through) --,
which drives the model as the hardware interface ``fjr/SimPlant`` (read / write).

Services ``~/emergency_stop`` and ``~/reset`` (``std_srvs/srv/Trigger``): 0 V on every
motor from the next period on, latched until reset (:mod:`fjr_msgs_py.estop`).
"""

from __future__ import annotations

import sys
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
import rclpy.clock
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fjr_hardware.interface import JointSample
from fjr_msgs_py.cdr import ContractEncoder, JointStateReader, encode_clock
from fjr_msgs_py.contract import (
    CLOCK,
    CLOCK_QOS,
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    JOINT_STATES,
    LATCHED_QOS,
    OK,
    ROBOT_DESCRIPTION,
    STREAM_QOS,
    command_topic,
    reader_qos,
)
from fjr_msgs_py.convert import make_time, period_ns
from fjr_msgs_py.estop import EmergencyStop
from fjr_msgs_py.guard import PublisherGuard, expected_from_params, watch
from fjr_params.spec import node_help
from fjr_plant.hardware import SimPlant
from fjr_plant.lockstep import LockstepLoop
from fjr_plant.realtime import RealtimeLoop
from fjr_plant.run import PlantRun, RunFinished, Timer
from fjr_robot.errors import PlantError
from fjr_robot.from_ros import plant_node_params, plant_params_from_ros
from fjr_robot.node_params import PLANT_SPECS
from fjr_ros.ros import RCLPY_CLASSES, diagnostic_array, qos_profile
from fjr_ros.ros_params import ParameterStartupError, declare_specs, startup_mode, startup_policy
from fjr_ros.spin import realtime_priority, run_node

#: Wall period [s] of the watchdog (start-up wait, lockstep retransmission and timeout).
WATCHDOG_PERIOD_S = 0.01


class PlantNode(PlantRun, Node):
    """The simulated robot as a ROS 2 node (lockstep or real time)."""

    def __init__(self, **kwargs: Any) -> None:
        # declare_specs sees what the params file sets as declared parameters
        super().__init__('plant', automatically_declare_parameters_from_overrides=True, **kwargs)
        try:
            p = plant_node_params(declare_specs(self, PLANT_SPECS))
        except PlantError as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.mode = startup_mode(p.mode)
        try:
            self.params = plant_params_from_ros(p)
            self.hw = SimPlant.from_params(self.params, p.control_period_s, self.mode)
        except (PlantError, ValueError) as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.foreign_policy = startup_policy(p.foreign_publishers)
        self.names = list(self.params.joint_names)
        self.eps: float = p.control_period_s
        self.period_ns = period_ns(self.eps)
        self.n_steps = round(p.duration_s / self.eps) if p.duration_s > 0 else 0
        self.p = p

        self.pub_state = self.create_publisher(JointState, JOINT_STATES, qos_profile(STREAM_QOS))
        self.pub_clock = self.create_publisher(Clock, CLOCK, qos_profile(CLOCK_QOS))
        self.pub_diag = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS, qos_profile(DIAGNOSTICS_QOS)
        )
        # The arm's URDF, latched, as robot_state_publisher offers it.
        self.pub_description = self.create_publisher(
            String, ROBOT_DESCRIPTION, qos_profile(LATCHED_QOS)
        )
        self.pub_description.publish(String(data=self.hw.robot_description))
        # Messages travel as CDR bytes (raw): built and parsed by fjr_msgs_py.cdr, the very
        # encoder the offline simulator writes its bags with.
        self._enc = ContractEncoder(self.names, [f for f, _ in CONTROLLER_STATE_FIELDS])
        self._readers = {
            j: JointStateReader([j], command_topic(j), exact=True) for j in self.names
        }
        cmd_qos = qos_profile(reader_qos(self.mode))
        self._cmd_subs = [
            self.create_subscription(
                JointState,
                command_topic(j),
                lambda data, i=i: self._on_command(i, data),
                cmd_qos,
                raw=True,
            )
            for i, j in enumerate(self.names)
        ]
        self.rejected = 0
        self.finished: RunFinished | None = None
        self.started = False
        self.wall0 = time.monotonic()
        self._last_progress = self.wall0
        self.loop: LockstepLoop | RealtimeLoop = (
            LockstepLoop(self) if self.mode == 'lockstep' else RealtimeLoop(self)
        )
        # Emergency stop (fjr_msgs_py.estop): 0 V on every motor, latched until ~/reset.
        self.estop = EmergencyStop()
        self.create_service(Trigger, '~/emergency_stop', self._on_trigger(self.emergency_stop))
        self.create_service(Trigger, '~/reset', self._on_trigger(self.reset))
        self._steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(
            WATCHDOG_PERIOD_S, self._on_watchdog, clock=self._steady
        )
        self.guard = PublisherGuard(
            self,
            expected_from_params(
                p, self.names, {command_topic(j): f'command:{j}' for j in self.names}
            ),
        )
        self._guard_timer = watch(
            self, self.guard, p.foreign_publishers_check_period_s, self.on_foreign
        )
        if self.mode == 'realtime' and p.realtime.priority > 0:
            self.get_logger().info(realtime_priority(priority=p.realtime.priority))
        self.get_logger().info(
            f'{self.mode} plant, {len(self.names)} joints, ε = {self.eps} s, '
            f'{self.hw.core.kernel.substeps(self.eps)} RK4 substeps, '
            + (f'{self.n_steps} steps' if self.n_steps else 'no end')
        )

    @staticmethod
    def _on_trigger(call: Callable[[], tuple[bool, str]]) -> Callable[[Any, Any], Any]:
        """A ``std_srvs/srv/Trigger`` callback answering with ``call()``."""

        def serve(request: Any, response: Any) -> Any:
            response.success, response.message = call()
            return response

        return serve

    # -- the I/O primitives of fjr_plant.run.PlantRun ---------------------------------------
    def publish_sample(self, sample: JointSample) -> None:
        """Publish ``sample`` on ``/joint_states`` (and what the motors received, if known)."""
        self.pub_state.publish(self._enc.state(sample.stamp_ns, sample, sample.applied))

    def publish_clock(self, stamp: int) -> None:
        """``/clock`` at ``stamp`` [ns]."""
        self.pub_clock.publish(encode_clock(stamp))

    def publish_status(self, stamp: int, level: int, message: str, values: dict[str, Any]) -> None:
        """One plant status on ``/diagnostics``."""
        self.pub_diag.publish(
            diagnostic_array(
                make_time(RCLPY_CLASSES, stamp), 'plant', level, message, 'fjr_sim', values
            )
        )

    def flush(self, timeout_s: float) -> None:
        """Wait until the samples, /clock and /diagnostics are acknowledged (bounded)."""
        deadline = time.monotonic() + timeout_s
        for pub in (self.pub_state, self.pub_clock, self.pub_diag):
            pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))

    def log(self, level: int, message: str) -> None:
        """Info (OK) or error in the log (one call site per severity, as rclpy requires)."""
        if level == OK:
            self.get_logger().info(message)
        else:
            self.get_logger().error(message)

    def warn(self, message: str) -> None:
        """A warning in the log, at most once a second."""
        self.get_logger().warning(message, throttle_duration_sec=1.0)

    def reject(self, why: str) -> None:
        """Count and (throttled) log an ignored message."""
        self.rejected += 1
        self.get_logger().warning(f'ignored command: {why}', throttle_duration_sec=1.0)

    def ros_now_ns(self) -> int:
        """The ROS clock now [ns]."""
        return self.get_clock().now().nanoseconds

    def start_timer(self, period_s: float, callback: Callable[[], None]) -> Timer:
        """A steady-clock timer."""
        return self.create_timer(period_s, callback, clock=self._steady)

    def matches(self) -> tuple[int, list[str]]:
        """Subscribers of /joint_states; the joints whose command topic has no publisher."""
        return (
            self.pub_state.get_subscription_count(),
            [j for j in self.names if self.count_publishers(command_topic(j)) < 1],
        )


def main(args: list[str] | None = None) -> int:
    """Entry point of ``plant``; exits 0 at the end of ``duration_s``, non-zero on faults."""
    return run_node(
        'plant',
        PlantNode,
        lambda: node_help(
            'plant',
            __doc__.strip().splitlines()[0] + ' Node name: plant (the '
            "other nodes' expected_publishers.states). Exit codes: 0 done, "
            '2 bad parameter, 3 divergence, 4 command timeout, 5 graph not '
            'ready.',
            PLANT_SPECS,
        ),
        args,
        exit_code=lambda node: node.finished.code if node.finished is not None else None,
    )


if __name__ == '__main__':
    sys.exit(main())
