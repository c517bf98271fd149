"""The recorder node: writes every contract topic, as serialised CDR, into a rosbag2 (MCAP) bag.

Run it with ``ros2 run fjr recorder --ros-args -p bag_path:=runs/x -p joint_names:=[...]`` or
``python -m fjr_record.recorder --ros-args ...``. This module is the ROS side: parameters,
subscriptions (``raw=True``: no deserialisation), the header stamp of each message, QoS
events, timers and the graph. What is written, the /tf, the stop stamp, the drain and the
close are the ROS-free :class:`~fjr_record.recording.Recording`'s. The bag is finalised on
SIGINT, SIGTERM or, with ``stop_after_stamp_ns``, once every stream topic reached it; a
SIGKILL leaves an MCAP file without summary and ``metadata.yaml``, whose chunk being
filled (up to 1 MiB, about 1.2 s of a three-joint run at 1 kHz) is lost.
"""

from __future__ import annotations

from collections.abc import Callable
import sys
from typing import TYPE_CHECKING, Any

import rclpy
from rclpy.executors import Executor
from rclpy.node import Node

from fjr_bag.bag_write import loop_topics
from fjr_msgs_py.contract import (
    CLOCK_TYPE,
    DIAGNOSTICS_TYPE,
    JOINT_STATE_TYPE,
    TRAJECTORY_TYPE,
    QosSpec,
)
from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.guard import ForeignPublisher, PublisherGuard, expected_from_params, watch
from fjr_params.spec import ParamError, node_help
from fjr_record.recorder_params import RECORDER_SPECS
from fjr_record.recorder_params_gen import RecorderNodeParams
from fjr_record.recording import RecorderError, Recording, publisher_roles
from fjr_ros.ros import msg_class, qos_profile, stamp_ns_of_cdr
from fjr_ros.ros_params import ParameterStartupError, declare_specs
from fjr_ros.spin import NodeProcess, make_executor, run_process, spin

if TYPE_CHECKING:
    from fjr_msgs_py.loop_record import LoopBlock

#: Message types whose CDR starts with a Time or a Header: the stamp is read from the bytes.
STAMPED_TYPES = frozenset({JOINT_STATE_TYPE, CLOCK_TYPE, DIAGNOSTICS_TYPE, TRAJECTORY_TYPE})
#: Subscription depth of every non-latched topic: 10 s of backlog at 1 kHz (memory grows only
#: when the backlog does, about 0.3 kB per queued message).
RECORD_DEPTH = 10_000


class Recorder(Node):
    """Records every topic of :func:`~fjr_msgs_py.contract.contract_topics` into one bag.

    ``**kwargs`` go to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``context``).
    :attr:`recording` is the bag and all that is written into it (counts, health, the stop
    stamp's state). Raises :class:`~fjr_record.recording.RecorderError` on a missing or bad
    parameter (:func:`~fjr_record.recording.check_params`), ``BagError`` if the bag exists.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(
            'recorder', automatically_declare_parameters_from_overrides=True, **kwargs
        )
        try:
            p = RecorderNodeParams.from_values(declare_specs(self, RECORDER_SPECS, strict=False))
        except (ParameterStartupError, ParamError) as exc:
            raise RecorderError(str(exc)) from exc
        self.min_publishers, self.executor_kind = p.min_publishers, p.executor
        self._warned_stamp: set[str] = set()
        # A message that arrives while more publishers than expected are matched on its
        # topic is not recorded as data (it may be foreign: rclpy cannot tell who sent it).
        roles = publisher_roles(p.joint_names)
        self.guard = PublisherGuard(self, expected_from_params(p, p.joint_names, roles))
        self.recording = rec = Recording.from_params(
            p, guard=self.guard, now_ns=self._now_ns, log=self.get_logger()
        )
        try:
            for s in (s for s in rec.specs if s.live):
                rec.subscriptions[s.name] = self.create_subscription(
                    msg_class(s.msgtype),
                    s.name,
                    self._callback(s.name, s.msgtype),
                    qos_profile(self._record_qos(s.qos)),
                    raw=True,
                    event_callbacks=self._lost_events(s.name),
                )
        except BaseException:
            rec.abort()
            raise
        self._guard_timer = watch(
            self, self.guard, p.foreign_publishers_check_period_s, self._on_foreign
        )
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        ready = self.min_publishers > 0
        self._ready_timer = (
            self.create_timer(0.2, self._check_ready, clock=steady) if ready else None
        )
        stop = rec.stop_after_stamp_ns
        self.get_logger().info(
            f'recording {len(rec.specs)} topics to {rec.bag_path}'
            + (f' until stamp {stop} ns' if stop else ' until SIGINT/SIGTERM')
        )

    @staticmethod
    def _record_qos(spec: QosSpec) -> QosSpec:
        if spec.transient_local:
            return spec
        return QosSpec(
            reliable=spec.reliable, depth=max(spec.depth, RECORD_DEPTH), transient_local=False
        )

    def _lost_events(self, topic: str) -> Any:
        """QoS events of one subscription: messages DDS lost are counted, never silent."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        def lost(status: Any) -> None:
            self.recording.health.message_lost(topic, int(status.total_count_change))
            self.get_logger().error(
                f'{topic}: DDS lost {status.total_count_change} '
                'message(s) before the recorder took them',
                throttle_duration_sec=1.0,
            )

        return SubscriptionEventCallbacks(message_lost=lost)

    def _now_ns(self) -> int:
        return max(0, self.get_clock().now().nanoseconds)

    def _callback(self, topic: str, msgtype: str) -> Callable[[bytes], None]:
        stamped = msgtype in STAMPED_TYPES

        def on_message(data: bytes) -> None:
            stamp = stamp_ns_of_cdr(data) if stamped else None
            if stamp is None or stamp < 0:
                if stamped and topic not in self._warned_stamp:
                    self._warned_stamp.add(topic)
                    self.get_logger().warning(
                        f'{topic}: unreadable or negative header stamp; using the node clock'
                    )
                stamp = self._now_ns()
            self.recording.take(topic, stamp, data)

        return on_message

    def record_at_source(self) -> Callable[[LoopBlock], None]:
        """Take the loop's own topics from the loop itself (a manager in this process).

        Drops the subscriptions of ``/joint_states``, the commands and the controller states
        and returns the sink to hand to the loop (``ControllerManager.record_to``,
        :meth:`Recording.loop_sink`). Every other topic is recorded from DDS as before, into
        the same bag.
        """
        for t in loop_topics(self.recording.joint_names):
            sub = self.recording.subscriptions.pop(t, None)
            if sub is not None:
                self.destroy_subscription(sub)
        return self.recording.loop_sink()

    def _on_foreign(self, found: list[ForeignPublisher]) -> None:
        self.get_logger().error(
            'while foreign publishers are matched on a topic, only messages that fit the run '
            'are recorded as data (the rest is counted as suspect): '
            f'{PublisherGuard.describe(found)}'
        )

    def _check_ready(self) -> None:
        counts = {t: self.count_publishers(t) for t in self.recording.stream_topics}
        if all(c >= self.min_publishers for c in counts.values()):
            self.get_logger().info(
                f'ready: every stream topic has >= {self.min_publishers} publisher(s)'
            )
            if self._ready_timer is not None:
                self._ready_timer.cancel()

    def producers_left(self) -> list[str]:
        """The expected publishers (node names) still in the graph on a stream topic."""
        left = set()
        for topic in self.recording.stream_topics:
            allowed = self.guard.expected.get(topic, [])
            for info in self.get_publishers_info_by_topic(topic):
                if any(a.rsplit('/', 1)[-1] == info.node_name for a in allowed):
                    left.add(info.node_name)
        return sorted(left)

    @property
    def stop_code(self) -> int | None:
        """:attr:`Recording.stop_code`: 9 once the bag cannot be written (else None)."""
        return self.recording.stop_code


class RecorderProcess(NodeProcess):
    """The recorder's process: spin until the stop stamp, a signal or a write error; drain."""

    executable = 'recorder'
    startup_errors = (FjrError, ParameterStartupError)

    def help_text(self) -> str:  # noqa: D102
        return node_help(
            'recorder',
            __doc__.strip().splitlines()[0],
            RECORDER_SPECS,
            'SIGINT/SIGTERM close the bag.',
        )

    def build(self) -> None:  # noqa: D102
        self.nodes = [Recorder()]

    def make_executor(self) -> Executor:  # noqa: D102
        return make_executor(self.nodes[0].executor_kind)

    def spin(self, executor: Executor | None, until: Callable[[], bool]) -> None:  # noqa: D102
        node = self.nodes[0]
        spin(node, lambda: until() or node.recording.finished, executor)

    def exit_code(self) -> int | None:  # noqa: D102
        return self.nodes[0].stop_code if self.nodes else None

    def drain(self, executor: Executor | None, reason: str) -> None:  # noqa: D102
        assert executor is not None
        node = self.nodes[0]
        node.recording.drain_to_stop(reason, executor, node.producers_left)

    def on_shutdown(self) -> None:
        """Nothing: the recorder publishes nothing."""

    def close(self) -> int | None:
        """Finalise the bag (also after a failure); 9 if it could not be written."""
        if not self.nodes:
            return None
        self.nodes[0].recording.close()
        return self.nodes[0].stop_code


def main(args: list[str] | None = None) -> int:
    """Run the recorder until the stop stamp or SIGINT/SIGTERM (``args``: ``--ros-args ...``).

    Returns 0 after a clean close, 2 if the recorder could not start (a bad parameter),
    :attr:`~fjr_msgs_py.exit_codes.ExitCode.RECORD_FAILED` (9) if it could not write the bag
    (a full disk: the bag is left unfinalised, recoverable up to its last chunk).
    """
    return run_process(RecorderProcess(), args)


if __name__ == '__main__':
    sys.exit(main())
