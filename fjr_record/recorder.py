"""The recorder node: writes every contract topic, as serialised CDR, into a rosbag2 (MCAP) bag.

Run it with ``ros2 run fjr recorder --ros-args -p bag_path:=runs/x -p joint_names:=[...]`` or
``python -m fjr_record.recorder --ros-args ...``. Messages are taken with ``raw=True`` (no
deserialisation) and written with their header stamp as the bag's log time, so the bag is
keyed by simulated time like the offline simulator's bags.

The bag is finalised (MCAP summary and ``metadata.yaml``) on SIGINT, on SIGTERM and, when
``stop_after_stamp_ns`` is set, once every stream topic has reached that stamp. After a
signal the recorder drains before closing: until the graph's publishers of the stream
topics have left (each acknowledges what it published before it exits) and nothing is
pending, within :data:`DRAIN_MAX_S` (:data:`BACKLOG_MAX_S` while a backlog still
arrives after they left). A SIGKILL leaves an MCAP
file without summary and without ``metadata.yaml``; the messages of the chunk being filled
(up to 1 MiB, about 1.2 s of a three-joint run at 1 kHz) are lost.
"""

from __future__ import annotations

from collections.abc import Callable
import errno
import json
from pathlib import Path
import shutil
import sys
import time
from typing import TYPE_CHECKING, Any

import rclpy
from rclpy.executors import Executor
from rclpy.node import Node

from fjr_bag.bag_write import BagWriter
from fjr_msgs_py.cdr import JointStateReader
from fjr_msgs_py.contract import (
    CLOCK,
    CLOCK_TYPE,
    DIAGNOSTICS,
    DIAGNOSTICS_TYPE,
    EXECUTORS,
    JOINT_STATE_TYPE,
    JOINT_STATES,
    REFERENCE,
    TF,
    TRAJECTORY_TYPE,
    QosSpec,
    command_topic,
    contract_topics,
    controller_state_topic,
)
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.errors import ContractError, FjrError
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import (
    FOREIGN_KEY,
    ForeignPublisher,
    PublisherGuard,
    check_policy,
    expected_from_params,
    watch,
)
from fjr_msgs_py.reference import T0_NOT_STARTED_NS
from fjr_params.spec import ParamError, node_help
from fjr_record.record_filter import StreamFilter
from fjr_record.record_health import LAG_WARN_S, RecordHealth
from fjr_record.recorder_params import RECORDER_SPECS
from fjr_record.recorder_params_gen import RecorderNodeParams
from fjr_ros.ros import msg_class, qos_profile, stamp_ns_of_cdr
from fjr_ros.ros_params import ParameterStartupError, declare_specs
from fjr_ros.spin import NodeProcess, make_executor, run_process, spin

if TYPE_CHECKING:
    from fjr_msgs_py.loop_record import LoopBlock

#: Message types whose CDR starts with a Time or a Header: the stamp is read from the bytes.
STAMPED_TYPES = frozenset({JOINT_STATE_TYPE, CLOCK_TYPE, DIAGNOSTICS_TYPE, TRAJECTORY_TYPE})
#: Upper bound [s] on draining what arrived before the bag is closed (fjr run waits 15 s).
DRAIN_MAX_S = 10.0
#: Upper bound [s] on the drain while it still takes messages after the publishers left: a
#: recorder that fell behind works through its queues (fjr run waits STOP_GRACE_RECORDER_S).
BACKLOG_MAX_S = 40.0
#: Wall period [s] of the drain's spins while the graph's publishers are still there.
DRAIN_POLL_S = 0.05
#: The mode of a run whose description does not state one (no ``run_info_file``, or a
#: driver's own JSON without ``mode``: the file is free-form, docs/contract.md): lockstep,
#: the stream filter's stricter rule (a state at most a period ahead of the newest command).
UNSTATED_MODE = 'lockstep'
#: Subscription depth of every non-latched topic: 10 s of backlog at 1 kHz (memory grows only
#: when the backlog does, about 0.3 kB per queued message).
RECORD_DEPTH = 10_000


class RecorderError(FjrError):
    """The recorder cannot start: a parameter is missing or invalid."""


def diagnostics_message(
    stamp_ns: int, name: str, level: int, message: str, values: dict[str, Any]
) -> Any:
    """A rosbags ``diagnostic_msgs/DiagnosticArray`` of one status, for writing into a bag."""
    from fjr_bag.bag_write import TYPESTORE

    T = TYPESTORE.types
    kv = T['diagnostic_msgs/msg/KeyValue']
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    status = T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level,
        name=name,
        hardware_id='fjr',
        message=message,
        values=[
            kv(key=k, value=f'{v:g}' if isinstance(v, float) else str(v))
            for k, v in values.items()
        ],
    )
    return T['diagnostic_msgs/msg/DiagnosticArray'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=''
        ),
        status=[status],
    )


def _extras(info: dict[str, Any] | None) -> Any:
    """The /tf writer of the arm a run description names (None without one)."""
    if not info or 'params' not in info or not info.get('control_period_s'):
        return None
    from fjr_bag.bag_write import BagExtras
    from fjr_robot.from_ros import plant_params_of

    try:
        params = plant_params_of(info['params'])
    except Exception:  # noqa: BLE001 - a run description without the arm: no /tf
        return None
    return BagExtras(params, period_ns(float(info['control_period_s'])))


class Recorder(Node):
    """Records every topic of :func:`~fjr_msgs_py.contract.contract_topics` into one bag.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``context``).

    Attributes
    ----------
    finished : bool
        True once ``stop_after_stamp_ns`` has been reached by every stream topic.
    received : int
        Messages received so far (all topics).

    Raises
    ------
    RecorderError
        If ``bag_path`` or ``joint_names`` is empty, an integer parameter is negative,
        ``executor`` is unknown or ``run_info_file`` is not a readable JSON object.
    BagError
        If the bag directory exists already.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(
            'recorder', automatically_declare_parameters_from_overrides=True, **kwargs
        )
        try:
            p = RecorderNodeParams.from_values(declare_specs(self, RECORDER_SPECS, strict=False))
        except (ParameterStartupError, ParamError) as exc:
            raise RecorderError(str(exc)) from exc
        names, bag_path, run_info_file = p.joint_names, p.bag_path, p.run_info_file
        self.stop_after_stamp_ns: int = p.stop_after_stamp_ns
        self.state_stop_ns: int = p.controller_state_stop_stamp_ns
        self.min_publishers: int = p.min_publishers
        self.executor_kind: str = p.executor
        try:  # recorded in the run's description only: the recorder never stops the run
            self.foreign_policy = check_policy(p.foreign_publishers)
        except ValueError as exc:
            raise RecorderError(str(exc)) from exc
        if not names:
            raise RecorderError('parameter joint_names is required (e.g. [joint1,joint2])')
        if not bag_path:
            raise RecorderError('parameter bag_path is required (the bag directory to create)')
        if self.executor_kind not in EXECUTORS:
            raise RecorderError(
                f'executor must be one of {list(EXECUTORS)}, not {self.executor_kind!r}'
            )
        self.joint_names: list[str] = list(names)
        info = self._load_run_info(run_info_file) if run_info_file else None

        self._bag: BagWriter | None = BagWriter(Path(bag_path), self.joint_names)
        self.bag_path = self._bag.path
        self._counts = self._bag.counts
        self.finished = False
        self.received = 0
        #: True when the last drain ended at its time bound, not because all had arrived.
        self.drain_timed_out = False
        #: The error that stopped the writing (a full disk), else None.
        self.write_error: OSError | None = None
        #: Messages received after the writing stopped (not in the bag).
        self.unwritten = 0
        self._specs = contract_topics(self.joint_names)
        # The topics of every step: the samples and the commands (controller states are
        # decimated, reference windows and diagnostics sporadic).
        self.stream_topics = [JOINT_STATES, *(command_topic(j) for j in self.joint_names)]
        # topic -> the stamp it must deliver before the bag closes by itself
        self._waiting: dict[str, int] = {}
        if self.stop_after_stamp_ns:
            self._waiting = {t: self.stop_after_stamp_ns for t in self.stream_topics}
            if self.state_stop_ns:
                self._waiting.update(
                    {controller_state_topic(j): self.state_stop_ns for j in self.joint_names}
                )
        self._warned_stamp: set[str] = set()
        # Expected publishers of the recorded data: a message that arrives while more
        # publishers than expected are matched on its topic is not recorded as data (it may
        # be foreign: rclpy cannot tell who sent it); it is counted instead.
        roles = {JOINT_STATES: 'states', REFERENCE: 'reference'}
        for j in self.joint_names:
            roles[command_topic(j)] = f'command:{j}'
            roles[controller_state_topic(j)] = f'command:{j}'
        self.guard = PublisherGuard(self, expected_from_params(p, self.joint_names, roles))
        # /tf from the recorded samples (every tf_every-th, counted from the first), when the
        # run description says which arm this is.
        self._extras = _extras(info)
        self._sample_period = (
            period_ns(float(info['control_period_s'])) if self._extras is not None and info else 1
        )
        self._theta = JointStateReader(self.joint_names, JOINT_STATES)
        self._tf_t0: int | None = None
        self._last_tf = -1
        # The bag's time line is the run's (sample stamps). Messages off that grid -- the nodes'
        # /diagnostics (stamped by their wall clocks), the unstamped /robot_description, the
        # run description -- are logged, in lockstep, at the newest sample stamp recorded so
        # far (0 before the first), so a tool that plays the bag sees one time line; in real
        # time (sample stamps are the system clock's) when they are recorded, as are the
        # trajectory's placeholder windows (t_0 = T0_NOT_STARTED_NS, years after the run).
        # Their own header stamps stay in the data.
        self._grid_topics = {
            JOINT_STATES,
            CLOCK,
            REFERENCE,
            TF,
            *(t for j in self.joint_names for t in (command_topic(j), controller_state_topic(j))),
        }
        self._latest = 0
        mode = str((info or {}).get('mode', UNSTATED_MODE))
        self.filter = StreamFilter(
            self.joint_names,
            period_ns(float(info['control_period_s']))
            if info and info.get('control_period_s')
            else None,
            mode,
            self.stop_after_stamp_ns,
        )
        self._health: dict[str, Any] = {}
        self.health = RecordHealth(mode == 'realtime')
        self._sub_of: dict[str, Any] = {}
        #: Topics on which a foreign publisher was matched: filtered to the end.
        self._dirty: set[str] = set()
        try:
            if info is not None:
                self._bag.write_run_info(self._now_ns() if self.health.realtime else 0, info)
            live = [s for s in self._specs if s.live]
            self._subs = [
                self.create_subscription(
                    msg_class(s.msgtype),
                    s.name,
                    self._callback(s.name, s.msgtype),
                    qos_profile(self._record_qos(s.qos)),
                    raw=True,
                    event_callbacks=self._lost_events(s.name),
                )
                for s in live
            ]
            self._sub_of = {s.name: sub for s, sub in zip(live, self._subs)}
        except BaseException:
            self._bag.close()
            raise
        self._guard_timer = watch(
            self, self.guard, p.foreign_publishers_check_period_s, self._on_foreign
        )
        self._ready_timer = (
            self.create_timer(
                0.2,
                self._check_ready,
                clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME),
            )
            if self.min_publishers > 0
            else None
        )
        self.get_logger().info(
            f'recording {len(self._specs)} topics to {self.bag_path}'
            + (
                f' until stamp {self.stop_after_stamp_ns} ns'
                if self.stop_after_stamp_ns
                else ' until SIGINT/SIGTERM'
            )
        )

    @staticmethod
    def _record_qos(spec: QosSpec) -> QosSpec:
        if spec.transient_local:
            return spec
        return QosSpec(
            reliable=spec.reliable, depth=max(spec.depth, RECORD_DEPTH), transient_local=False
        )

    def _load_run_info(self, path: str) -> dict[str, Any]:
        try:
            info = json.loads(Path(path).read_text(encoding='utf-8'))
        except (OSError, ValueError) as exc:
            raise RecorderError(f'run_info_file {path}: {exc}') from exc
        if not isinstance(info, dict):
            raise RecorderError(f'run_info_file {path}: expected a JSON object')
        return info

    def _lost_events(self, topic: str) -> Any:
        """QoS events of one subscription: messages DDS lost are counted, never silent."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        def lost(status: Any) -> None:
            self.health.message_lost(topic, int(status.total_count_change))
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
            self.received += 1
            stamp = stamp_ns_of_cdr(data) if stamped else None
            if stamp is None or stamp < 0:
                if stamped and topic not in self._warned_stamp:
                    self._warned_stamp.add(topic)
                    self.get_logger().warning(
                        f'{topic}: unreadable or negative header stamp; using the node clock'
                    )
                stamp = self._now_ns()
            if topic == JOINT_STATES:
                self.health.sample(stamp, time.time_ns())
                if self.health.behind():
                    self.get_logger().warning(
                        f'behind the run by {(time.time_ns() - stamp) / 1e9:.1f} s '
                        f'({self.received} messages received, {sum(self._counts.values())} '
                        'written); nothing is dropped while the queues hold',
                        throttle_duration_sec=5.0,
                    )
            if self._bag is None:
                self.unwritten += self.write_error is not None
                return
            try:
                self._record(topic, stamp, data)
            except OSError as exc:
                self.write_failed(exc)

        return on_message

    def record_at_source(self) -> Callable[[LoopBlock], None]:
        """Take the loop's own topics from the loop itself (a manager in this process).

        Drops the subscriptions of ``/joint_states``, the commands and the controller states
        and returns the sink to hand to the loop (``ControllerManager.record_to``): it
        writes each block of steps as :func:`~fjr_bag.bag_write.write_loop_block` does
        (the offline simulator's bytes, ``/tf`` with them). Every other topic is recorded
        from DDS as before, into the same bag.
        """
        from fjr_bag.bag_write import write_loop_block
        from fjr_msgs_py.cdr import ContractEncoder
        from fjr_msgs_py.loop_record import STATE_FIELDS

        names = self.joint_names
        topics = [
            JOINT_STATES,
            *(command_topic(j) for j in names),
            *(controller_state_topic(j) for j in names),
        ]
        for t in topics:
            sub = self._sub_of.pop(t, None)
            if sub is not None:
                self._subs.remove(sub)
                self.destroy_subscription(sub)
        enc = ContractEncoder(names, STATE_FIELDS)

        def write(block: LoopBlock) -> None:
            if self._bag is None:
                self.unwritten += len(block) if self.write_error is not None else 0
                return
            try:
                write_loop_block(self._bag, enc, block, self._extras)
            except OSError as exc:
                self.write_failed(exc)
                return
            stamps = block.stamps_ns
            self._latest = max(self._latest, int(stamps[-1]))
            last = {JOINT_STATES: int(stamps[-1])}
            for i, j in enumerate(names):
                for topic, rows in (
                    (command_topic(j), block.commanded[:, i]),
                    (controller_state_topic(j), block.stated[:, i]),
                ):
                    last[topic] = int(stamps[rows].max()) if rows.any() else -1
            for topic, stamp in last.items():
                if topic in self._waiting and stamp >= self._waiting[topic]:
                    del self._waiting[topic]
                    self.finished = not self._waiting

        return write

    def _record(self, topic: str, stamp: int, data: bytes) -> None:
        """Write one received message (or hold or count it: the guard and the filter)."""
        assert self._bag is not None
        if topic not in self._grid_topics:
            stamp = self._now_ns() if self.health.realtime else self._latest
        sub = self._sub_of.get(topic)
        accepted = True
        if sub is None or topic not in self.guard.expected:
            self._bag.write_raw(topic, stamp, data)
        elif topic not in self._dirty and self.guard.clean(topic, sub):
            for st, d in self.filter.clean(topic, stamp, data):
                self._write(topic, st, d)
        else:
            # Dirty for the rest of the recording: once the expected publisher has gone (the
            # plant exited first), a lone foreign one would count as "clean".
            self._dirty.add(topic)
            for st, d in self.filter.dirty(topic, stamp, data, self._now_ns()):
                self._write(topic, st, d)
            accepted = stamp in self.filter.held.get(topic, {})
        if accepted and topic in self._waiting and stamp >= self._waiting[topic]:
            del self._waiting[topic]
            if not self._waiting:
                self.finished = True

    def write_failed(self, exc: OSError) -> None:
        """The bag cannot be written (a full disk): stop recording, say where and why.

        The file is closed as it is (:meth:`BagWriter.abandon`): it holds every message up
        to its last complete chunk, which ``fjr bag recover`` turns into a closed bag.
        """
        if self._bag is None:
            return
        bag, self._bag = self._bag, None
        bag.abandon()
        self.write_error = exc
        try:
            free = f', {shutil.disk_usage(bag.path).free} bytes free on its file system'
        except OSError:
            free = ''
        self.get_logger().error(
            f'cannot write the bag {bag.path}: {exc.strerror or exc} '
            f'({errno.errorcode.get(exc.errno or 0, exc.errno)}){free}; recording stopped '
            f'after {sum(bag.counts.values())} messages. The bag holds every message up to '
            f'its last complete chunk: fjr bag recover {bag.path}'
        )

    def _write(self, topic: str, stamp: int, data: bytes) -> None:
        """Write one data message; a recorded sample may bring its /tf message along."""
        assert self._bag is not None
        placeholder = topic == REFERENCE and stamp == T0_NOT_STARTED_NS and self.health.realtime
        self._bag.write_raw(topic, self._now_ns() if placeholder else stamp, data)
        if topic in self._grid_topics and stamp > self._latest:
            self._latest = stamp
        if topic != JOINT_STATES or self._extras is None:
            return
        if self._tf_t0 is None:
            self._tf_t0 = stamp
        k, rest = divmod(stamp - self._tf_t0, self._sample_period)
        if rest or k < 0 or k % self._extras.every or stamp <= self._last_tf:
            return  # not a /tf sample, or one written already (a lockstep retransmission)
        self._last_tf = stamp
        try:
            theta = self._theta.read(data)[1]
        except ContractError:
            return
        for t, d in self._extras.tf(k, stamp, theta):
            self._bag.write_raw(t, stamp, d)

    def _on_foreign(self, found: list[ForeignPublisher]) -> None:
        self.get_logger().error(
            'while foreign publishers are matched on a topic, only messages that fit the run '
            'are recorded as data (the rest is counted as suspect): '
            f'{PublisherGuard.describe(found)}'
        )

    def _guard_report(self) -> tuple[dict[str, Any], str] | None:
        """Foreign publishers seen, suspect and conflicting messages (None: nothing to say)."""
        rep = self.filter.report
        try:  # also those on the graph now, not yet confirmed by a second check
            foreign = list({str(f): f for f in [*self.guard.foreign, *self.guard.scan()]}.values())
        except Exception:  # noqa: BLE001 - the context may be shutting down
            foreign = list(self.guard.foreign)
        if not foreign and not rep.suspect and not rep.conflicts:
            return None
        values: dict[str, Any] = {
            f'suspect_messages.{t}': n for t, n in sorted(rep.suspect.items())
        }
        values.update({f'conflicting_messages.{t}': n for t, n in sorted(rep.conflicts.items())})
        values.update(
            {
                f'conflict_stamps_ns.{t}': ' '.join(map(str, st))
                for t, st in sorted(rep.conflict_stamps.items())
            }
        )
        values[FOREIGN_KEY] = PublisherGuard.describe(foreign)
        return values, (
            f'foreign publishers: {sum(rep.suspect.values())} suspect message(s) '
            f'not recorded, {sum(rep.conflicts.values())} conflicting'
        )

    def _write_report(self, bag: BagWriter) -> None:
        """The recorder's one status in the bag, at the close (it publishes none of its own).

        ERROR with the foreign-publisher counts when there were any; WARN when DDS lost
        messages or (real time) the recorder was more than ``LAG_WARN_S`` behind; with the
        health counters (received, written, lost, lag) in real time or when any was lost.
        Nothing in a clean lockstep run.
        """
        self._health = self.health.values(self.received, sum(bag.counts.values()))
        guard = self._guard_report()
        lost = int(self._health['lost_messages'])
        lag = float(self._health.get('lag_max_ms', 0.0))
        health = self.health.realtime or lost
        if guard is None and not health:
            return
        level = 2 if guard else 1 if lost or lag > LAG_WARN_S * 1e3 else 0
        messages = [guard[1]] if guard else []
        if health:
            messages.append(
                f'recorded {self._health["written_messages"]} messages of '
                f'{self._health["received_messages"]} received'
                + (f'; DDS lost {lost}' if lost else '')
                + (f'; at most {lag / 1e3:.3f} s behind the run' if self.health.realtime else '')
            )
        values = {**(guard[0] if guard else {}), **(self._health if health else {})}
        now = self._now_ns()
        bag.write(
            DIAGNOSTICS,
            now if self.health.realtime else self._latest,  # off the grid, as in _record
            diagnostics_message(now, 'recorder', level, '; '.join(messages), values),
        )

    def _check_ready(self) -> None:
        counts = {t: self.count_publishers(t) for t in self.stream_topics}
        if all(c >= self.min_publishers for c in counts.values()):
            self.get_logger().info(
                f'ready: every stream topic has >= {self.min_publishers} publisher(s)'
            )
            if self._ready_timer is not None:
                self._ready_timer.cancel()

    def drain(
        self,
        executor: Executor,
        max_s: float = DRAIN_MAX_S,
        idle_spins: int = 3,
        wait_for_producers: bool = True,
    ) -> int:
        """Process what has arrived and what the graph's publishers still deliver.

        With ``wait_for_producers``, the drain lasts until no expected publisher (the
        guard's, e.g. ``plant``, ``<joint>_controller``, ``trajectory``) of a stream topic is
        left in the graph -- a node process that stops acknowledges everything it published
        before it exits (:func:`fjr_ros.spin.flush_publishers`), so its endpoints leave
        only once its last messages are in this node's queues -- and then until nothing is
        pending (``idle_spins`` spins in a row without a message). Without it (one process:
        the producers are in it), only until nothing is pending.

        Parameters
        ----------
        executor : rclpy.executors.Executor
            The executor this node is added to.
        max_s : float
            Upper bound on the drain [s] (wall time), should publishers keep publishing;
            once they have left, a backlog still arriving extends it to
            :data:`BACKLOG_MAX_S`.
        idle_spins : int
            Consecutive spins without a new message that count as "nothing pending".
        wait_for_producers : bool
            Wait for the expected publishers of the stream topics to leave the graph.

        Returns
        -------
        int
            Messages received during the drain.
        """
        start = self.received
        t0 = time.monotonic()
        deadline = t0 + max_s
        idle = 0
        while idle < idle_spins and time.monotonic() < deadline:
            before = self.received
            producing = wait_for_producers and self.producers_left()
            executor.spin_once(timeout_sec=DRAIN_POLL_S if producing else 0.0)
            idle = idle + 1 if self.received == before and not producing else 0
            if not producing and idle == 0:
                # What is queued is finite (RECORD_DEPTH a topic): a backlog is worked
                # through, up to BACKLOG_MAX_S from the start, not cut at max_s.
                deadline = max(deadline, t0 + BACKLOG_MAX_S)
        self.drain_timed_out = idle < idle_spins
        return self.received - start

    def producers_left(self) -> list[str]:
        """The expected publishers (node names) still in the graph on a stream topic."""
        left = set()
        for topic in self.stream_topics:
            allowed = self.guard.expected.get(topic, [])
            for info in self.get_publishers_info_by_topic(topic):
                if any(a.rsplit('/', 1)[-1] == info.node_name for a in allowed):
                    left.add(info.node_name)
        return sorted(left)

    @property
    def stop_code(self) -> int | None:
        """The exit code that ends the run once the bag cannot be written (else None).

        A composed process (``fjr_bringup.composed``) ends its loop on it, as on a node that
        stopped for a foreign publisher.
        """
        return ExitCode.RECORD_FAILED if self.write_error is not None else None

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return dict(self._counts)

    def close(self) -> dict[str, int]:
        """Finalise the bag (idempotent) and log the messages written per topic.

        Returns
        -------
        dict of str to int
            Messages written per topic.
        """
        if self._bag is None:
            return self.counts
        bag = self._bag
        try:
            for topic, st, d in self.filter.flush():
                self._write(topic, st, d)
            self._write_report(bag)
            bag.close()
        except OSError as exc:  # a full disk while finalising: the chunks written stay
            self.write_failed(exc)
            return self.counts
        self._bag = None
        total = sum(bag.counts.values())
        per_topic = ', '.join(f'{t}={n}' for t, n in bag.counts.items())
        self.get_logger().info(
            f'closed {bag.path}: {total} messages ({per_topic}); '
            + ', '.join(
                f'{k} {v:g}' if isinstance(v, float) else f'{k} {v}'
                for k, v in self._health.items()
            )
        )
        return self.counts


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
        spin(node, lambda: until() or node.finished, executor)

    def exit_code(self) -> int | None:  # noqa: D102
        return self.nodes[0].stop_code if self.nodes else None

    def drain(self, executor: Executor | None, reason: str) -> None:
        """At the stop stamp everything has arrived; after a signal, what is in flight too."""
        node = self.nodes[0]
        if node.write_error is not None:
            return
        if reason == 'finished':
            reason = 'stop stamp reached' if node.finished else 'shutdown'
        drained = node.drain(executor, wait_for_producers=not node.finished)
        (node.get_logger().warning if node.drain_timed_out else node.get_logger().info)(
            f'stopping ({reason}); drained {drained} message(s)'
            + (
                '; the drain ran out of time: messages may still be queued (still '
                f'publishing: {", ".join(node.producers_left()) or "-"})'
                if node.drain_timed_out
                else ''
            )
        )

    def on_shutdown(self) -> None:
        """Nothing: the recorder publishes nothing."""

    def close(self) -> int | None:
        """Finalise the bag (also after a failure); 9 if it could not be written."""
        if not self.nodes:
            return None
        self.nodes[0].close()
        return self.nodes[0].stop_code


def main(args: list[str] | None = None) -> int:
    """Run the recorder until the stop stamp is reached or SIGINT/SIGTERM arrives.

    Parameters
    ----------
    args : list of str, optional
        Command-line arguments (``--ros-args ...``); default ``sys.argv``.

    Returns
    -------
    int
        0 after a clean close, 2 if the recorder could not start (bad parameter),
        :attr:`~fjr_msgs_py.errors.ExitCode.RECORD_FAILED` (9) if it could not write the bag
        (a full disk: the bag is left unfinalised, recoverable up to its last chunk).
    """
    return run_process(RecorderProcess(), args)


if __name__ == '__main__':
    sys.exit(main())
