"""The recording core (fjr_record.recording) without ROS: bags in tmp_path, a fake graph.

The recorder node hands each message to :class:`~fjr_record.recording.Recording` as
``(topic, stamp_ns, CDR)``; these tests do the same, with the publishers of the graph, the
executor of the drain and the clocks as plain objects.
"""

from __future__ import annotations

from collections.abc import Iterable
import errno
import itertools
import json
import logging
import subprocess
import sys
import time
from types import SimpleNamespace

from mcap.reader import make_reader
import numpy as np
import pytest

from fjr_bag.bag_read import raw_messages
from fjr_bag.bag_write import TYPESTORE, BagWriter, loop_topics
from fjr_bag.errors import BagError
from fjr_msgs_py.cdr import ContractEncoder
from fjr_msgs_py.contract import (
    DIAGNOSTICS,
    JOINT_STATES,
    ROBOT_DESCRIPTION,
    TF,
    command_topic,
    controller_state_topic,
)
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import FOREIGN_KEY, PublisherGuard, expected_from_params
from fjr_msgs_py.loop_record import STATE_FIELDS
from fjr_record import recording
from fjr_record.recorder_params_gen import RecorderNodeParams
from fjr_record.recording import (
    BACKLOG_MAX_S,
    DRAIN_POLL_S,
    RecorderError,
    Recording,
    check_params,
    publisher_roles,
)
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import run_info, simulate

NAMES = ('joint1', 'joint2')
PERIOD_NS = 1_000_000
ENC = ContractEncoder(NAMES, STATE_FIELDS)
#: The node clock of these tests [ns] (a real-time run's: years after the sample stamps).
NOW_NS = 1_700_000_000_000_000_000


def sample(k: int, theta: float = 0.0) -> tuple[str, int, bytes]:
    """``/joint_states`` of step ``k`` (stamp k periods) with every joint at ``theta``."""
    n = len(NAMES)
    x = np.zeros((1, 5 * n))
    x[0, :n] = theta
    stamp = k * PERIOD_NS
    return JOINT_STATES, stamp, ENC.states(np.array([stamp]), x, np.zeros((1, n)))[0].tobytes()


def command(joint: str, k: int, v: float = 1.0) -> tuple[str, int, bytes]:
    stamp = k * PERIOD_NS
    return command_topic(joint), stamp, ENC.command(joint, stamp, v)


def step(k: int) -> list[tuple[str, int, bytes]]:
    return [sample(k), *(command(j, k) for j in NAMES)]


class Graph:
    """The node side of :class:`PublisherGuard`: who publishes each topic (node names)."""

    def __init__(self) -> None:
        self.publishers: dict[str, list[str]] = {}

    def get_publishers_info_by_topic(self, topic: str) -> list[SimpleNamespace]:
        return [
            SimpleNamespace(node_name=n, node_namespace='/')
            for n in self.publishers.get(topic, [])
        ]

    def subscription(self, topic: str) -> SimpleNamespace:
        return SimpleNamespace(get_publisher_count=lambda: len(self.publishers.get(topic, [])))


def params(tmp_path, **values) -> RecorderNodeParams:
    return RecorderNodeParams.from_values(
        {'joint_names': list(NAMES), 'bag_path': str(tmp_path / 'bag'), **values}
    )


def guarded(tmp_path, graph: Graph, **kw) -> Recording:
    """A recording whose live topics are subscribed on ``graph`` (as the node does)."""
    p = params(tmp_path)
    guard = PublisherGuard(graph, expected_from_params(p, NAMES, publisher_roles(NAMES)))
    rec = Recording(NAMES, tmp_path / 'bag', guard=guard, **kw)
    rec.subscriptions = {s.name: graph.subscription(s.name) for s in rec.specs if s.live}
    return rec


def diagnostics(bag) -> list:
    return [
        TYPESTORE.deserialize_cdr(d, 'diagnostic_msgs/msg/DiagnosticArray').status[0]
        for _, d in raw_messages(bag).get(DIAGNOSTICS, [])
    ]


def file_order(out) -> list[tuple[str, int, bytes]]:
    """``(topic, log time [ns], CDR)`` of every message of the bag under ``out``, as written."""
    with next(out.rglob('*.mcap')).open('rb') as f:
        return [
            (ch.topic, m.log_time, bytes(m.data))
            for _, ch, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def test_the_core_imports_no_rclpy():
    code = (
        'import sys, fjr_record.recording; '
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))"
    )
    out = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    assert out.strip() == '[]'


def test_the_offline_simulators_messages_make_its_bag(tmp_path):
    """Fed the messages of an offline bag (its live topics, in its order), the recording
    writes the loop's topics byte for byte at the same log times, and /tf from the samples
    as the simulator does."""
    sc = load_scenario('sim1')
    offline = raw_messages(simulate(sc, tmp_path / 'offline', 0.05).bag)
    assert len(offline[TF]) > 1
    info = run_info(sc, 'lockstep', 0.05)
    rec = Recording(sc.joint_names, tmp_path / 'bag', info=info)
    live = {s.name for s in rec.specs if s.live}
    feed = [m for m in file_order(tmp_path / 'offline') if m[0] in live]
    for topic, stamp, data in feed:
        rec.take(topic, stamp, data)
    counts = rec.close()
    ours = raw_messages(tmp_path / 'bag')
    for topic in loop_topics(sc.joint_names):
        assert ours[topic] == offline[topic], topic
    assert counts[JOINT_STATES] == len(offline[JOINT_STATES]) == 51
    assert rec.received == len(feed) and rec.unwritten == 0
    assert not ours.get(DIAGNOSTICS)  # a clean lockstep run: no recorder status


def test_off_grid_topics_are_logged_at_the_newest_sample_in_lockstep_and_now_in_real_time(
    tmp_path,
):
    for mode, expected in (('lockstep', 3 * PERIOD_NS), ('realtime', NOW_NS)):
        info = {'mode': mode, 'control_period_s': PERIOD_NS / 1e9}
        rec = Recording(NAMES, tmp_path / mode, info=info, now_ns=lambda: NOW_NS)
        for m in step(3):
            rec.take(*m)
        rec.take(ROBOT_DESCRIPTION, 12345, b'\x00\x01\x00\x00\x00\x00\x00\x00')
        rec.close()
        assert raw_messages(tmp_path / mode)[ROBOT_DESCRIPTION][0][0] == expected, mode


def test_the_stop_stamp_needs_every_stream_topic_and_the_controller_states(tmp_path):
    rec = Recording(NAMES, tmp_path / 'bag', stop_after_stamp_ns=5 * PERIOD_NS, state_stop_ns=1)
    for k in range(6):
        rec.take(*sample(k))
        rec.take(*command('joint1', k))
    assert not rec.finished  # joint2's commands and the controller states are missing
    rec.take(*command('joint2', 5))
    assert not rec.finished
    for j in NAMES:
        rec.take(
            controller_state_topic(j),
            1,
            ENC.controller_state(j, 1, SimpleNamespace(**dict.fromkeys(STATE_FIELDS, 0.0))),
        )
    assert rec.finished
    rec.close()


def test_a_write_failure_stops_the_recording_and_counts_what_came_after(
    tmp_path, caplog, monkeypatch
):
    rec = Recording(NAMES, tmp_path / 'bag')
    for k in range(5):
        for m in step(k):
            rec.take(*m)
    written = sum(rec.counts.values())

    def full(*_: object) -> None:
        raise OSError(errno.ENOSPC, 'No space left on device')

    monkeypatch.setattr(BagWriter, 'write_step', full)  # the disk is full from now on
    with caplog.at_level(logging.ERROR, logger='fjr_record'):
        rec.take(*sample(5))  # the message whose write failed
        for k in range(6, 9):
            for m in step(k):
                rec.take(*m)
    assert isinstance(rec.write_error, OSError) and rec.stop_code == ExitCode.RECORD_FAILED
    assert rec.unwritten == 3 * 3 and rec.received == 5 * 3 + 1 + 3 * 3
    assert sum(rec.counts.values()) == written
    [error] = [r.getMessage() for r in caplog.records]
    assert 'ENOSPC' in error and f'fjr bag recover {tmp_path / "bag"}' in error
    assert rec.close() == rec.counts  # idempotent, and nothing more is written
    assert not (tmp_path / 'bag' / 'metadata.yaml').exists()  # left for fjr bag recover
    assert (tmp_path / 'bag' / 'bag.mcap').exists()


class _Block:
    """A loop's block of ``n`` steps, as far as a sink that stopped writing looks at it."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n


def test_a_loop_sinks_blocks_after_a_write_failure_are_counted(tmp_path):
    rec = Recording(NAMES, tmp_path / 'bag')
    rec.write_failed(OSError(errno.EIO, 'I/O error'))
    sink = rec.loop_sink()
    sink(_Block(7))
    assert rec.unwritten == 7 and rec.stop_code == ExitCode.RECORD_FAILED


def test_a_foreign_publisher_makes_the_topic_dirty_and_the_close_reports_it(tmp_path):
    """While a foreign publisher is matched on /joint_states, its messages go through the
    filter: a spoof with a real sample's stamp withdraws both, a plausible sample is held
    and written at the close; the bag's one recorder status says so (ERROR)."""
    graph = Graph()
    graph.publishers = {JOINT_STATES: ['plant']}
    rec = guarded(tmp_path, graph, info={'mode': 'lockstep', 'control_period_s': 1e-3})
    for k in range(3):
        for m in step(k):
            rec.take(*m)
    graph.publishers[JOINT_STATES].append('evil')
    rec.take(*sample(3, theta=0.5))  # the foreign one's, or the plant's: held
    rec.take(*sample(3, theta=0.0))  # same stamp, other bytes: a conflict, neither recorded
    rec.take(*sample(4, theta=0.0))  # plausible: held until the close
    rec.take(*sample(4, theta=0.0))  # a repetition: dropped
    rec.take(*sample(5))
    topic, stamp, data = sample(7)
    rec.take(topic, stamp + 1, data)  # off the sample grid: suspect
    for k in range(3, 6):  # the commands answering the samples confirm them at the close
        for j in NAMES:
            rec.take(*command(j, k))
    rep = rec.filter.report
    assert rep.conflicts == {JOINT_STATES: 1} and rep.conflict_stamps == {
        JOINT_STATES: [3 * PERIOD_NS]
    }
    rec.close()
    stamps = [t for t, _ in raw_messages(tmp_path / 'bag')[JOINT_STATES]]
    assert stamps == [0, PERIOD_NS, 2 * PERIOD_NS, 4 * PERIOD_NS, 5 * PERIOD_NS]
    [status] = diagnostics(tmp_path / 'bag')
    assert status.level == 2 and status.name == 'recorder'
    values = {kv.key: kv.value for kv in status.values}
    assert values[f'conflicting_messages.{JOINT_STATES}'] == '1'
    assert values[f'suspect_messages.{JOINT_STATES}'] == '1'
    assert values[FOREIGN_KEY] == f'{JOINT_STATES} <- /evil (expected plant)'  # still there


def test_a_dirty_topic_stays_dirty_when_the_foreign_publisher_is_alone(tmp_path):
    graph = Graph()
    graph.publishers = {JOINT_STATES: ['plant']}
    rec = guarded(tmp_path, graph, info={'mode': 'lockstep', 'control_period_s': 1e-3})
    rec.take(*sample(0))  # clean: written
    graph.publishers[JOINT_STATES].append('evil')
    rec.take(*sample(1))  # dirty: held
    graph.publishers[JOINT_STATES] = ['evil']  # the plant left: the count the guard vetted
    assert rec.guard is not None and rec.guard.clean(JOINT_STATES, rec.subscriptions[JOINT_STATES])
    rec.take(*sample(2, theta=0.5))  # ... but the topic is dirty to the end: held too
    assert sorted(rec.filter.held[JOINT_STATES]) == [PERIOD_NS, 2 * PERIOD_NS]
    rec.close()
    assert [t for t, _ in raw_messages(tmp_path / 'bag')[JOINT_STATES]] == [0]
    assert rec.filter.report.suspect == {JOINT_STATES: 2}  # no command ever confirmed them


def test_lost_messages_are_a_warning_with_the_counters(tmp_path):
    rec = Recording(NAMES, tmp_path / 'bag')
    for m in step(0):
        rec.take(*m)
    rec.health.message_lost(JOINT_STATES, 4)
    rec.close()
    [status] = diagnostics(tmp_path / 'bag')
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == 1 and 'DDS lost 4' in status.message
    assert values['lost_messages'] == '4' and values['received_messages'] == '3'
    assert values['written_messages'] == '3'


def test_the_recorder_falls_behind_and_warns(tmp_path, caplog, monkeypatch):
    info = {'mode': 'realtime', 'control_period_s': 1e-3}
    rec = Recording(NAMES, tmp_path / 'bag', info=info, now_ns=lambda: NOW_NS)
    wall = SimpleNamespace(time_ns=lambda: 5 * 10**9, monotonic=time.monotonic)  # 5 s late
    monkeypatch.setattr(recording, 'time', wall)
    with caplog.at_level(logging.WARNING, logger='fjr_record'):
        rec.take(*sample(0))
        rec.take(*sample(1))  # within the warning's throttle: not repeated
    assert [r.getMessage()[:22] for r in caplog.records] == ['behind the run by 5.0 ']
    rec.close()


class Executor:
    """``spin_once`` with a fake clock [s]: delivers the next arrivals at each spin.

    A spin takes its timeout (at least 1 ms), or ``spin_s`` [s] when given.
    """

    def __init__(self, rec: Recording, arrivals: Iterable[list], spin_s: float = 0.0) -> None:
        self.rec, self.arrivals, self.spin_s = rec, iter(arrivals), spin_s
        self.now, self.timeouts = 0.0, []

    def spin_once(self, timeout_sec: float) -> None:
        self.timeouts.append(timeout_sec)
        self.now += self.spin_s or max(timeout_sec, 0.001)
        for m in next(self.arrivals, []):
            self.rec.take(*m)


@pytest.fixture
def clock(monkeypatch):
    """The drain's wall clock is the executor's (set ``clock.executor``)."""
    state = SimpleNamespace(executor=None)
    monkeypatch.setattr(
        recording, 'time', SimpleNamespace(monotonic=lambda: state.executor.now, time_ns=int)
    )
    return state


def test_the_drain_takes_what_arrives_then_idles(tmp_path, clock):
    rec = Recording(NAMES, tmp_path / 'bag')
    clock.executor = ex = Executor(rec, [step(0), [], step(1)])
    assert rec.drain(ex) == 6 and not rec.drain_timed_out
    assert ex.timeouts == [0.0] * 6  # three spins after the last message
    rec.close()
    assert rec.counts[JOINT_STATES] == 2


def test_the_drain_waits_for_the_producers_to_leave(tmp_path, clock):
    rec = Recording(NAMES, tmp_path / 'bag')
    clock.executor = ex = Executor(rec, [step(0)])
    left = iter([['plant'], ['plant'], ['plant']])
    assert rec.drain(ex, lambda: next(left, [])) == 3 and not rec.drain_timed_out
    assert ex.timeouts == [DRAIN_POLL_S] * 3 + [0.0] * 3
    rec.close()


def test_a_drain_that_runs_out_of_time_says_who_still_publishes(tmp_path, clock, caplog):
    rec = Recording(NAMES, tmp_path / 'bag')
    clock.executor = ex = Executor(rec, [])
    with caplog.at_level(logging.INFO, logger='fjr_record'):
        rec.drain_to_stop('SIGINT', ex, lambda: ['plant'])
    assert rec.drain_timed_out and ex.now == pytest.approx(10.0, abs=DRAIN_POLL_S)
    [warning] = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert warning.getMessage().startswith('stopping (SIGINT); drained 0 message(s)')
    assert 'still publishing: plant' in warning.getMessage()
    rec.close()


def test_a_backlog_after_the_producers_left_is_worked_through_up_to_its_bound(tmp_path, clock):
    rec = Recording(NAMES, tmp_path / 'bag')
    backlog = ([sample(k)] for k in itertools.count())  # a message a spin, a spin a second
    clock.executor = ex = Executor(rec, backlog, spin_s=1.0)
    assert rec.drain(ex, max_s=5.0) == BACKLOG_MAX_S and rec.drain_timed_out
    rec.close()


def test_no_drain_after_a_write_failure(tmp_path, clock):
    rec = Recording(NAMES, tmp_path / 'bag')
    rec.write_failed(OSError(errno.ENOSPC, 'full'))
    clock.executor = ex = Executor(rec, [step(0)])
    rec.drain_to_stop('finished', ex, lambda: ['plant'])
    assert ex.timeouts == [] and rec.stop_code == ExitCode.RECORD_FAILED


def test_at_the_stop_stamp_the_drain_does_not_wait_for_producers(tmp_path, clock, caplog):
    rec = Recording(NAMES, tmp_path / 'bag', stop_after_stamp_ns=PERIOD_NS)
    for k in range(2):
        for m in step(k):
            rec.take(*m)
    assert rec.finished
    clock.executor = ex = Executor(rec, [])
    with caplog.at_level(logging.INFO, logger='fjr_record'):
        rec.drain_to_stop('finished', ex, lambda: ['plant'])
    assert ex.timeouts == [0.0] * 3
    assert caplog.records[-1].getMessage() == 'stopping (stop stamp reached); drained 0 message(s)'
    rec.close()


def test_close_is_idempotent_and_logs_the_counts(tmp_path, caplog):
    rec = Recording(NAMES, tmp_path / 'bag')
    for m in step(0):
        rec.take(*m)
    with caplog.at_level(logging.INFO, logger='fjr_record'):
        first = rec.close()
        assert rec.close() == first
    assert [r.getMessage().split(':')[0] for r in caplog.records] == [f'closed {tmp_path / "bag"}']
    assert (tmp_path / 'bag' / 'metadata.yaml').exists() and first[JOINT_STATES] == 1


@pytest.mark.parametrize(
    'values, match',
    [
        ({'joint_names': []}, 'joint_names is required'),
        ({'bag_path': ''}, 'bag_path is required'),
        ({'executor': 'multi'}, "executor must be one of .* not 'multi'"),
        ({'foreign_publishers': 'ignore'}, 'foreign_publishers: must be one of stop, warn'),
    ],
)
def test_bad_parameters_are_named(tmp_path, values, match):
    with pytest.raises(RecorderError, match=match):
        check_params(params(tmp_path, **values))
    with pytest.raises(RecorderError, match=match):
        Recording.from_params(params(tmp_path, **values))
    assert not (tmp_path / 'bag').exists()


@pytest.mark.parametrize('text', ['[1, 2]', '{not json'])
def test_a_run_info_file_that_is_no_json_object_is_named(tmp_path, text):
    (tmp_path / 'info.json').write_text(text)
    with pytest.raises(RecorderError, match='run_info_file .*info.json'):
        Recording.from_params(params(tmp_path, run_info_file=str(tmp_path / 'info.json')))


def test_the_run_info_file_is_recorded_and_an_existing_bag_refused(tmp_path):
    (tmp_path / 'info.json').write_text(json.dumps({'mode': 'lockstep', 'x': 1}))
    rec = Recording.from_params(params(tmp_path, run_info_file=str(tmp_path / 'info.json')))
    rec.close()
    [(stamp, _)] = raw_messages(tmp_path / 'bag')['/fjr/run_info']
    assert stamp == 0
    with pytest.raises(BagError, match='exists already'):
        Recording(NAMES, tmp_path / 'bag')
