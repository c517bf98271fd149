"""The recording core: what the recorder writes into its bag, and when it closes (ROS-free).

A :class:`Recording` takes the recorder's messages as ``(topic, stamp_ns, CDR bytes)``
records and owns everything that is not ROS: the bag (:class:`~fjr_bag.bag_write.BagWriter`),
the foreign-publisher filter (:class:`~fjr_record.record_filter.StreamFilter`), ``/tf`` from
the recorded samples, the stop stamp, the health counters, a write failure (a full disk), the
run's one ``recorder`` status at the close, and the drain's decision when all has arrived.
The node (:mod:`fjr_record.recorder`) declares the parameters, subscribes, converts each
message to its stamp and bytes, and hands them on; the graph is reached only through the
:class:`~fjr_msgs_py.guard.PublisherGuard` it passes in and the callables of :meth:`drain`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import errno
import json
import logging
from pathlib import Path
import shutil
import time
from typing import TYPE_CHECKING, Any, Protocol

from fjr_bag.bag_write import BagWriter
from fjr_msgs_py.cdr import JointStateReader
from fjr_msgs_py.contract import (
    CLOCK,
    DIAGNOSTICS,
    EXECUTORS,
    JOINT_STATES,
    REFERENCE,
    TF,
    TopicSpec,
    command_topic,
    contract_topics,
    controller_state_topic,
)
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.errors import ContractError, FjrError
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import FOREIGN_KEY, ForeignPublisher, PublisherGuard, check_policy
from fjr_msgs_py.reference import T0_NOT_STARTED_NS
from fjr_record.record_filter import StreamFilter
from fjr_record.record_health import LAG_WARN_S, RecordHealth
from fjr_record.recorder_params_gen import RecorderNodeParams

if TYPE_CHECKING:
    from fjr_bag.bag_write import BagExtras
    from fjr_msgs_py.loop_record import LoopBlock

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
#: Wall time [s] between two "behind the run" warnings.
BEHIND_WARN_EVERY_S = 5.0


class RecorderError(FjrError):
    """The recorder cannot start: a parameter is missing or invalid."""


class RecordLog(Protocol):
    """Where a recording says what it did: an rclpy node's logger, or :mod:`logging`'s."""

    def info(self, message: str) -> Any:
        """What it did (a drain, the bag closed with its counts)."""

    def warning(self, message: str) -> Any:
        """What may have cost data (behind the run, a drain out of time)."""

    def error(self, message: str) -> Any:
        """What did cost data (the bag cannot be written)."""


class Spinner(Protocol):
    """What :meth:`Recording.drain` spins: an rclpy executor the recorder node is on."""

    def spin_once(self, timeout_sec: float) -> Any:
        """Run what is pending (the recorder's callbacks), waiting at most ``timeout_sec`` [s]."""


def diagnostics_message(
    stamp_ns: int, name: str, level: int, message: str, values: dict[str, Any]
) -> Any:
    """A rosbags ``diagnostic_msgs/DiagnosticArray`` of one status, for writing into a bag.

    Parameters
    ----------
    stamp_ns : int
        Header stamp [ns].
    name : str
        The status's name (``recorder``).
    level : int
        0 OK, 1 WARN, 2 ERROR.
    message : str
    values : dict of str to Any
        The status's key/values (floats written with ``%g``).
    """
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


def load_run_info(path: str | Path) -> dict[str, Any]:
    """The run description of ``run_info_file``: a JSON object.

    Raises
    ------
    RecorderError
        If the file cannot be read or does not hold a JSON object.
    """
    try:
        info = json.loads(Path(path).read_text(encoding='utf-8'))
    except (OSError, ValueError) as exc:
        raise RecorderError(f'run_info_file {path}: {exc}') from exc
    if not isinstance(info, dict):
        raise RecorderError(f'run_info_file {path}: expected a JSON object')
    return info


def bag_extras(info: dict[str, Any] | None) -> BagExtras | None:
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


def publisher_roles(joint_names: Sequence[str]) -> dict[str, str]:
    """Topic -> the role of its expected publisher (``expected_from_params``' ``topics``).

    The recorded data: the samples (``states``), the reference and each joint's commands and
    controller states (``command:<joint>``, its controller's).
    """
    roles = {JOINT_STATES: 'states', REFERENCE: 'reference'}
    for j in joint_names:
        roles[command_topic(j)] = f'command:{j}'
        roles[controller_state_topic(j)] = f'command:{j}'
    return roles


def _require(joint_names: Sequence[str], bag_path: str | Path) -> None:
    if not joint_names:
        raise RecorderError('parameter joint_names is required (e.g. [joint1,joint2])')
    if not bag_path:
        raise RecorderError('parameter bag_path is required (the bag directory to create)')


def check_params(p: RecorderNodeParams) -> None:
    """Check the recorder's parameters beyond their specs (type, range).

    Raises
    ------
    RecorderError
        If ``foreign_publishers`` is not a policy, ``joint_names`` or ``bag_path`` is empty,
        or ``executor`` is not one of :data:`~fjr_msgs_py.contract.EXECUTORS`.
    """
    try:  # recorded in the run's description only: the recorder never stops the run
        check_policy(p.foreign_publishers)
    except ValueError as exc:
        raise RecorderError(str(exc)) from exc
    _require(p.joint_names, p.bag_path)
    if p.executor not in EXECUTORS:
        raise RecorderError(f'executor must be one of {list(EXECUTORS)}, not {p.executor!r}')


class Recording:
    """One recording: the bag, what goes into it as data, its counts, its close.

    Parameters
    ----------
    joint_names : sequence of str
        The run's joints (non-empty): their ``/<joint>/...`` topics are recorded.
    bag_path : str or Path
        The bag directory to create (must not exist).
    info : dict, optional
        The run description (``run_info_file``'s JSON object), recorded on ``/fjr/run_info``;
        its ``mode``, ``control_period_s`` and ``params`` give the filter's grid and /tf.
    stop_after_stamp_ns : int
        Stamp [ns] every stream topic must reach before :attr:`finished` (0, the parameter's
        default: never).
    state_stop_ns : int
        With ``stop_after_stamp_ns``, the stamp [ns] every controller state must reach too
        (``controller_state_stop_stamp_ns``; 0: not waited for).
    guard : PublisherGuard, optional
        The expected publishers of the recorded data. A guarded topic's messages are
        checked against the filter once a foreign publisher was matched on it
        (:attr:`subscriptions` gives the handle ``guard.clean`` counts them on); the other
        topics are written as they arrive. None: no foreign publisher can be matched, the
        data topics (:func:`publisher_roles`) are the graph's own.
    now_ns : callable, optional
        The node clock [ns], non-negative (default: the system clock).
    log : RecordLog, optional
        Default: the ``fjr_record`` :mod:`logging` logger.

    Attributes
    ----------
    finished : bool
        True once every stream topic (and controller state) has reached its stop stamp.
    received : int
        Messages taken so far (all topics).
    unwritten : int
        Messages taken after the writing stopped (not in the bag).
    write_error : OSError or None
        The error that stopped the writing (a full disk), else None.
    drain_timed_out : bool
        True when the last :meth:`drain` ended at its time bound, not because all had arrived.
    subscriptions : dict of str to Any
        Topic -> its subscription (the node's; :meth:`PublisherGuard.clean` reads it). A topic
        without one is recorded as it arrives.

    Raises
    ------
    RecorderError
        If ``joint_names`` or ``bag_path`` is empty.
    BagError
        If the bag directory exists already.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        bag_path: str | Path,
        *,
        info: dict[str, Any] | None = None,
        stop_after_stamp_ns: int = RecorderNodeParams.stop_after_stamp_ns,
        state_stop_ns: int = RecorderNodeParams.controller_state_stop_stamp_ns,
        guard: PublisherGuard | None = None,
        now_ns: Callable[[], int] = time.time_ns,
        log: RecordLog | None = None,
    ) -> None:
        _require(joint_names, bag_path)
        self.joint_names: list[str] = list(joint_names)
        self.stop_after_stamp_ns = stop_after_stamp_ns
        self.guard = guard
        self._now_ns = now_ns
        self.log: RecordLog = log if log is not None else logging.getLogger('fjr_record')
        self._bag: BagWriter | None = BagWriter(Path(bag_path), self.joint_names)
        self.bag_path = self._bag.path
        self._counts = self._bag.counts
        self.finished = False
        self.received = 0
        self.drain_timed_out = False
        self.write_error: OSError | None = None
        self.unwritten = 0
        self.subscriptions: dict[str, Any] = {}
        #: The contract's topics of these joints (the bag's), each with its type and QoS.
        self.specs: list[TopicSpec] = contract_topics(self.joint_names)
        # The topics of every step: the samples and the commands (controller states are
        # decimated, reference windows and diagnostics sporadic).
        self.stream_topics = [JOINT_STATES, *(command_topic(j) for j in self.joint_names)]
        # topic -> the stamp it must deliver before the bag closes by itself
        self._waiting: dict[str, int] = {}
        if stop_after_stamp_ns:
            self._waiting = {t: stop_after_stamp_ns for t in self.stream_topics}
            if state_stop_ns:
                self._waiting.update(
                    {controller_state_topic(j): state_stop_ns for j in self.joint_names}
                )
        # /tf from the recorded samples (every tf_every-th, counted from the first), when the
        # run description says which arm this is.
        self._extras = bag_extras(info)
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
        #: The recorded data: the topics of expected publishers (publisher_roles).
        self._data_topics = set(publisher_roles(self.joint_names))
        mode = str((info or {}).get('mode', UNSTATED_MODE))
        self.filter = StreamFilter(
            self.joint_names,
            period_ns(float(info['control_period_s']))
            if info and info.get('control_period_s')
            else None,
            mode,
            stop_after_stamp_ns,
        )
        self._health: dict[str, Any] = {}
        self.health = RecordHealth(mode == 'realtime')
        self._behind_warned_s = -float('inf')
        #: Topics on which a foreign publisher was matched: filtered to the end.
        self._dirty: set[str] = set()
        if info is not None:
            try:
                self._bag.write_run_info(self._now_ns() if self.health.realtime else 0, info)
            except BaseException:
                self._bag.close()
                raise

    @classmethod
    def from_params(
        cls,
        p: RecorderNodeParams,
        *,
        guard: PublisherGuard | None = None,
        now_ns: Callable[[], int] = time.time_ns,
        log: RecordLog | None = None,
    ) -> Recording:
        """The recording the recorder node's typed parameters describe.

        Checks them (:func:`check_params`), reads ``run_info_file`` (:func:`load_run_info`)
        and creates the bag; ``guard``, ``now_ns`` and ``log`` as for the class.
        """
        check_params(p)
        return cls(
            p.joint_names,
            p.bag_path,
            info=load_run_info(p.run_info_file) if p.run_info_file else None,
            stop_after_stamp_ns=p.stop_after_stamp_ns,
            state_stop_ns=p.controller_state_stop_stamp_ns,
            guard=guard,
            now_ns=now_ns,
            log=log,
        )

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return dict(self._counts)

    @property
    def stop_code(self) -> int | None:
        """The exit code that ends the run once the bag cannot be written (else None).

        A composed process (``fjr_bringup.composed``) ends its loop on it, as on a node that
        stopped for a foreign publisher.
        """
        return ExitCode.RECORD_FAILED if self.write_error is not None else None

    def take(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Take one message received on ``topic``: write it, or hold or count it.

        Parameters
        ----------
        topic : str
            One of :attr:`specs`' topics.
        stamp_ns : int
            Its header stamp [ns] (non-negative; the node clock's when it has none).
        data : bytes
            Its CDR serialisation, written as it is.
        """
        self.received += 1
        if topic == JOINT_STATES:
            self.health.sample(stamp_ns, time.time_ns())
            if self.health.behind() and time.monotonic() >= (
                self._behind_warned_s + BEHIND_WARN_EVERY_S
            ):
                self._behind_warned_s = time.monotonic()
                self.log.warning(
                    f'behind the run by {(time.time_ns() - stamp_ns) / 1e9:.1f} s '
                    f'({self.received} messages received, {sum(self._counts.values())} '
                    'written); nothing is dropped while the queues hold'
                )
        if self._bag is None:
            self.unwritten += self.write_error is not None
            return
        try:
            self._record(topic, stamp_ns, data)
        except OSError as exc:
            self.write_failed(exc)

    def loop_sink(self) -> Callable[[LoopBlock], None]:
        """The sink of a loop in this process (``ControllerManager.record_to``).

        It writes each block of steps as :func:`~fjr_bag.bag_write.write_loop_block` does
        (the offline simulator's bytes, ``/tf`` with them) and counts the stop stamps of the
        loop's topics; the caller no longer subscribes to them.
        """
        from fjr_bag.bag_write import write_loop_block
        from fjr_msgs_py.cdr import ContractEncoder
        from fjr_msgs_py.loop_record import STATE_FIELDS

        names = self.joint_names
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
        if self.guard is None:  # nothing foreign can be matched: the data is the graph's
            guarded, clean = topic in self._data_topics, True
        else:
            sub = self.subscriptions.get(topic)
            guarded = sub is not None and topic in self.guard.expected
            clean = guarded and topic not in self._dirty and self.guard.clean(topic, sub)
        accepted = True
        if not guarded:
            self._bag.write_raw(topic, stamp, data)
        elif clean:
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
        self.log.error(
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

    def _foreign(self) -> list[ForeignPublisher]:
        """The foreign publishers confirmed, and those on the graph now (not yet confirmed)."""
        if self.guard is None:
            return []
        try:
            return list({str(f): f for f in [*self.guard.foreign, *self.guard.scan()]}.values())
        except Exception:  # noqa: BLE001 - the context may be shutting down
            return list(self.guard.foreign)

    def guard_report(self) -> tuple[dict[str, Any], str] | None:
        """Foreign publishers seen, suspect and conflicting messages (None: nothing to say)."""
        rep = self.filter.report
        foreign = self._foreign()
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
        guard = self.guard_report()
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

    def drain(
        self,
        executor: Spinner,
        producers_left: Callable[[], Sequence[str]] | None = None,
        max_s: float = DRAIN_MAX_S,
        idle_spins: int = 3,
    ) -> int:
        """Take what has arrived and what the graph's publishers still deliver.

        With ``producers_left``, the drain lasts until it names no expected publisher (the
        guard's, e.g. ``plant``, ``<joint>_controller``, ``trajectory``) of a stream topic
        -- a node process that stops acknowledges everything it published before it exits
        (:func:`fjr_ros.spin.flush_publishers`), so its endpoints leave only once its last
        messages are in the recorder's queues -- and then until nothing is pending
        (``idle_spins`` spins in a row without a message). Without it (one process: the
        producers are in it), only until nothing is pending. Sets :attr:`drain_timed_out`.

        Parameters
        ----------
        executor : Spinner
            The executor the recorder node is on: what it takes comes back through
            :meth:`take`.
        producers_left : callable () -> sequence of str, optional
            The expected publishers still in the graph (None: do not wait for them).
        max_s : float
            Upper bound on the drain [s] (wall time), should publishers keep publishing;
            once they have left, a backlog still arriving extends it to
            :data:`BACKLOG_MAX_S`.
        idle_spins : int
            Consecutive spins without a new message that count as "nothing pending".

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
            producing = producers_left is not None and bool(producers_left())
            executor.spin_once(timeout_sec=DRAIN_POLL_S if producing else 0.0)
            idle = idle + 1 if self.received == before and not producing else 0
            if not producing and idle == 0:
                # What is queued is finite (RECORD_DEPTH a topic): a backlog is worked
                # through, up to BACKLOG_MAX_S from the start, not cut at max_s.
                deadline = max(deadline, t0 + BACKLOG_MAX_S)
        self.drain_timed_out = idle < idle_spins
        return self.received - start

    def drain_to_stop(
        self, reason: str, executor: Spinner, producers_left: Callable[[], Sequence[str]]
    ) -> None:
        """The drain of a recorder that stops (``reason``: a signal's name, or ``finished``).

        At the stop stamp everything has arrived: only what is pending is taken; after a
        signal, also what the graph's publishers still deliver (:meth:`drain`). Nothing
        after a write error. Logs what it drained, as a warning when it ran out of time.
        """
        if self.write_error is not None:
            return
        if reason == 'finished':
            reason = 'stop stamp reached' if self.finished else 'shutdown'
        drained = self.drain(executor, None if self.finished else producers_left)
        (self.log.warning if self.drain_timed_out else self.log.info)(
            f'stopping ({reason}); drained {drained} message(s)'
            + (
                '; the drain ran out of time: messages may still be queued (still '
                f'publishing: {", ".join(producers_left()) or "-"})'
                if self.drain_timed_out
                else ''
            )
        )

    def abort(self) -> None:
        """Finalise the bag as it is, without a report (the recorder could not start)."""
        if self._bag is not None:
            self._bag.close()
            self._bag = None

    def close(self) -> dict[str, int]:
        """Finalise the bag (idempotent) and log the messages written per topic.

        What the filter still holds is written first, then the recorder's status
        (:meth:`_write_report`). A write error while finalising leaves the bag as after
        :meth:`write_failed`.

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
        self.log.info(
            f'closed {bag.path}: {total} messages ({per_topic}); '
            + ', '.join(
                f'{k} {v:g}' if isinstance(v, float) else f'{k} {v}'
                for k, v in self._health.items()
            )
        )
        return self.counts
