"""The trajectory node: publishes θd, θ̇d ahead of time as windows on ``/reference``.

Each window is a ``trajectory_msgs/JointTrajectory`` whose header stamp is the trajectory's
start t_0 and whose points lie on the control grid (point k at ``time_from_start`` k ε,
θd(k ε) of SPEC §3), so a controller samples the reference at any sample's stamp and the
trajectory node is off the control loop's critical path. Window j holds the points
j W … (j + 1) W (W = ``window_s`` / ε; real time: ``realtime.window_s`` / ε, small
messages, see docs/safety.md); windows 0 and 1 go out at the start, window j + 1
as soon as the run enters window j. Lockstep: t_0 = 0 and the run's progress comes from
``/clock``. Real time: t_0 is the stamp of the first ``/joint_states`` sample, then the
ROS clock tells the progress; before it, windows 0 and 1 stamped
:data:`~fjr_msgs_py.reference.T0_NOT_STARTED_NS` hold the first point, so the controllers
answer the first sample with θd(0), θ̇d(0).
"""

from __future__ import annotations

import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy.clock
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from fjr_controller.errors import ControllerParameterError
from fjr_controller.params import trajectory_params_from_ros
from fjr_controller.trajectory import clock_stall_message, window_points, window_steps
from fjr_msgs_py.cdr import JointStateReader
from fjr_msgs_py.contract import (
    CLOCK,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    FIRST_SAMPLE_QOS,
    JOINT_STATES,
    REALTIME_READER_QOS,
    REFERENCE,
    REFERENCE_QOS,
    state_names,
)
from fjr_msgs_py.controller_params_gen import TrajectoryNodeParams
from fjr_msgs_py.convert import MAX_FUTURE_NS, period_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.guard import ForeignPublisher, PublisherGuard, expected_from_params, watch
from fjr_msgs_py.reference import T0_NOT_STARTED_NS, encode_window, grid_window
from fjr_msgs_py.trajectory_params import TRAJECTORY_HELP, TRAJECTORY_SPECS
from fjr_params.spec import ParamError, node_help
from fjr_ros.ros import diagnostic_array, qos_profile, report_foreign, stamp_ns_of_cdr
from fjr_ros.ros_params import ParameterStartupError, declare_specs, startup_mode, startup_policy
from fjr_ros.spin import run_node

#: Wall period [s] of the /diagnostics report (windows sent, rejected messages).
DIAGNOSTICS_PERIOD_S = 1.0
#: Real time: progress checks per window.
CHECKS_PER_WINDOW = 4
#: Lockstep: a /clock further ahead than this many windows of the next one is rejected.
MAX_WINDOWS_AHEAD = 100
#: Size of a rosgraph_msgs/Clock in CDR (encapsulation + int32 sec + uint32 nanosec).
CLOCK_CDR_BYTES = 12


class TrajectoryNode(Node):
    """Publishes the desired joint trajectory of SPEC §3 as windows."""

    def __init__(self, **kwargs: Any) -> None:
        # declare_specs sees what the params file sets as declared parameters
        super().__init__(
            'trajectory', automatically_declare_parameters_from_overrides=True, **kwargs
        )
        try:
            p = TrajectoryNodeParams.from_values(declare_specs(self, TRAJECTORY_SPECS))
        except ParamError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        mode = startup_mode(p.mode)
        try:
            self.traj = trajectory_params_from_ros(p)
        except ControllerParameterError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        self.names = list(p.joint_names)
        self.mode = mode
        self.foreign_policy = startup_policy(p.foreign_publishers)
        #: Exit code once the node stopped by itself (a foreign publisher), else None.
        self.stop_code: int | None = None
        self.eps = p.control_period_s
        self.period_ns = period_ns(self.eps)
        self.W = window_steps(
            p.realtime.window_s if self.mode == 'realtime' else p.window_s, self.eps
        )
        self.pub = self.create_publisher(JointTrajectory, REFERENCE, qos_profile(REFERENCE_QOS))
        self._reader = JointStateReader(state_names(self.names), JOINT_STATES)
        self.pub_diag = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS, qos_profile(DIAGNOSTICS_QOS)
        )
        self.t0: int | None = None
        self.next_window = 0
        self.rejected = 0
        self._clock_missing = 0  # reports in a row that saw samples but no /clock publisher
        self._timer: Any = None
        self._sub: Any = None
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._report, clock=steady)
        if self.mode == 'lockstep':
            self._begin(0)
            self._sub = self.create_subscription(
                Clock, CLOCK, self._on_clock, qos_profile(REALTIME_READER_QOS), raw=True
            )
        else:
            # Before the first sample: windows 0 and 1 held at the first point (t_0 not
            # started), published before the subscription a driver waits for, so that the
            # controllers answer the first sample too.
            self._begin(T0_NOT_STARTED_NS)
            self._sub = self.create_subscription(
                JointState, JOINT_STATES, self._on_first, qos_profile(FIRST_SAMPLE_QOS), raw=True
            )
        self.guard = PublisherGuard(
            self,
            expected_from_params(
                p, self.names, {CLOCK if self.mode == 'lockstep' else JOINT_STATES: 'states'}
            ),
        )
        self._guard_timer = watch(
            self, self.guard, p.foreign_publishers_check_period_s, self.on_foreign
        )
        self.get_logger().info(
            f'{self.traj.shape} reference for {self.names}, {self.mode}, '
            f'windows of {self.W} periods'
        )

    def on_foreign(self, found: list[ForeignPublisher]) -> None:
        """A foreign publisher of the clock or the samples: report; with ``stop``, exit."""
        code = report_foreign(self, found, self.foreign_policy, 'fjr', wait=self.stop_code is None)
        if self.stop_code is None:
            self.stop_code = code

    def _begin(self, t0: int) -> None:
        self.t0 = t0
        self.next_window = 0
        self._publish_window()
        self._publish_window()

    def _publish_window(self) -> None:
        j = self.next_window
        pos, vel = window_points(self.traj, j * self.W, self.W + 1, self.eps)
        assert self.t0 is not None
        self.pub.publish(
            encode_window(grid_window(self.t0, self.names, j * self.W, self.period_ns, pos, vel))
        )
        self.next_window += 1

    def _progress(self, k: int) -> None:
        # The run is in window k // W; keep the one after it published.
        while self.next_window <= k // self.W + 1:
            self._publish_window()

    def _bad(self, what: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f'ignored {what}', throttle_duration_sec=1.0)

    def _on_clock(self, data: bytes) -> None:
        stamp = stamp_ns_of_cdr(data)
        if stamp is None or stamp < 0 or len(data) != CLOCK_CDR_BYTES:
            self._bad('/clock message: not a Clock, or a negative stamp')
            return
        k = stamp // self.period_ns
        if k // self.W > self.next_window + MAX_WINDOWS_AHEAD:
            self._bad(f'/clock stamp {stamp} ns: more than {MAX_WINDOWS_AHEAD} windows ahead')
            return
        if self.stop_code is None:
            self._progress(k)

    def _on_first(self, data: bytes) -> None:
        try:
            stamp = self._reader.read(data)[0]
        except ContractError as exc:
            self._bad(f'{JOINT_STATES} sample: {exc}')
            return
        now = self.get_clock().now().nanoseconds
        if stamp <= 0 or stamp > now + MAX_FUTURE_NS:
            self._bad(
                f'{JOINT_STATES} sample: stamp {stamp} ns not in (0, now + {MAX_FUTURE_NS} ns]'
            )
            return
        if self.t0 != T0_NOT_STARTED_NS:
            return
        self.destroy_subscription(self._sub)
        self._sub = None
        self._begin(stamp)
        self._timer = self.create_timer(self.W * self.eps / CHECKS_PER_WINDOW, self._on_timer)

    def _on_timer(self) -> None:
        assert self.t0 is not None
        now = self.get_clock().now().nanoseconds
        self._progress(max(0, now - self.t0) // self.period_ns)

    def _report(self) -> None:
        level = DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK
        message = self._clock_problem() or 'running'
        self.pub_diag.publish(
            diagnostic_array(
                self.get_clock().now().to_msg(),
                self.get_name(),
                DiagnosticStatus.ERROR if message != 'running' else level,
                message,
                'fjr',
                {
                    'windows_sent': self.next_window,
                    'rejected_messages': self.rejected,
                    't0_ns': -1 if self.t0 in (None, T0_NOT_STARTED_NS) else self.t0,
                },
            )
        )

    def _clock_problem(self) -> str:
        """Lockstep: why the run will stall for want of ``/clock`` ('' if it will not).

        A ``/joint_states`` publisher without a ``/clock`` publisher in two reports in a row
        (not a discovery race): the windows stop after 0 and 1, so the controllers wait for
        the reference of step 2 W + 1 forever. Said in the log once, on every report after.
        """
        if self.mode != 'lockstep':
            return ''
        missing = self.count_publishers(JOINT_STATES) > 0 and self.count_publishers(CLOCK) == 0
        self._clock_missing = self._clock_missing + 1 if missing else 0
        if self._clock_missing < 2:
            return ''
        message = clock_stall_message(self.W)
        if self._clock_missing == 2:
            self.get_logger().error(message)
        return message


def main(args: list[str] | None = None) -> int:
    """Entry point of ``trajectory``."""
    return run_node(
        'trajectory',
        TrajectoryNode,
        lambda: node_help(
            'trajectory', __doc__.strip().splitlines()[0], TRAJECTORY_SPECS, TRAJECTORY_HELP
        ),
        args,
        exit_code=lambda node: node.stop_code,
    )


if __name__ == '__main__':
    sys.exit(main())
