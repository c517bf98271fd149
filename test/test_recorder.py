"""Multi-process tests of the recorder node (``fjr_bringup.recorder``) with real rclpy.

The recorder runs as a subprocess; this process publishes every stream topic of the contract
at about 1 kHz and then reads the bag with rosbags (:mod:`fjr_bringup.bag`) and with the
independent ``mcap`` / ``mcap_ros2`` readers. Every wait is a condition polled against a
deadline; DDS traffic stays on loopback in a test-only domain.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from conftest import RecorderProcess, StreamGraph, wait_for
from fjr_bringup.bag import ROSBAGS_CLASSES, TYPESTORE, read_run
from fjr_msgs_py.contract import (
    CLOCK,
    DIAGNOSTICS,
    MOTOR_CURRENTS,
    REFERENCE,
    RUN_INFO,
    contract_topics,
)
from fjr_msgs_py.convert import (
    controller_state_names,
    make_clock,
    make_joint_state,
)
from fjr_msgs_py.ros import RCLPY_CLASSES, msg_class

with warnings.catch_warnings():  # the module warns that it is deprecated, but it is the API
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

# mcap_ros2's decoder imports lark, which imports deprecated stdlib modules.
pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')

JOINTS = ['joint1', 'joint2', 'joint3']
STEP_NS = 1_000_000
#: Wall-clock bounds [s].
START_TIMEOUT = 20.0
EXIT_TIMEOUT = 20.0
STREAM_SPECS = [s for s in contract_topics(JOINTS) if s.name not in (DIAGNOSTICS, RUN_INFO)]
STREAM_TOPICS = [s.name for s in STREAM_SPECS]


@pytest.fixture(scope='module')
def graph(stream_graph: StreamGraph) -> StreamGraph:
    """The session's stream publishers (conftest)."""
    return stream_graph


def no_subscribers(graph: StreamGraph) -> bool:
    """True once no recorder (e.g. of a previous test) is in the graph any more."""
    return all(graph.node.count_subscribers(t) == 0 for t in STREAM_TOPICS)


@pytest.fixture
def start_recorder(graph: StreamGraph, tmp_path: Path) -> Iterator[Callable[..., RecorderProcess]]:
    """Factory starting ``python -m fjr_bringup.recorder``; kills leftovers at teardown.

    The recorder always gets ``min_publishers:=1`` so that :func:`wait_until_subscribed`
    can see, in its log, that it has discovered this process's publishers.
    """
    started: list[RecorderProcess] = []

    def start(bag: Path, *params: str) -> RecorderProcess:
        # Endpoints of the previous test's recorder would satisfy wait_until_subscribed.
        wait_for(lambda: no_subscribers(graph), START_TIMEOUT, 'an empty graph')
        log = tmp_path / f'recorder{len(started)}.log'
        args = [sys.executable, '-m', 'fjr_bringup.recorder', '--ros-args',
                '-p', f'bag_path:={bag}', '-p', f'joint_names:=[{",".join(JOINTS)}]',
                '-p', 'min_publishers:=1']
        for p in params:
            args += ['-p', p]
        with log.open('wb') as out:
            proc = subprocess.Popen(args, env=graph.env, stdout=out, stderr=subprocess.STDOUT)
        started.append(RecorderProcess(proc, log))
        return started[-1]

    try:
        yield start
    finally:
        for rec in started:
            if rec.proc.poll() is None:
                rec.proc.kill()
                rec.proc.wait(timeout=10)


def wait_until_subscribed(graph: StreamGraph, rec: RecorderProcess) -> None:
    """Block until the recorder and this process have matched on every stream topic.

    Both sides: this process sees the recorder's subscriptions (and its publishers have
    matched them), and the recorder has logged that it sees a publisher on every topic.
    """
    wait_for(lambda: all(graph.node.count_subscribers(t) >= 1
                         and graph.pubs[t].get_subscription_count() >= 1
                         for t in STREAM_TOPICS), START_TIMEOUT, 'the subscriptions', rec)
    wait_for(lambda: 'ready: every stream topic' in rec.output(), START_TIMEOUT,
             "the recorder's readiness log", rec)


def step_messages(k: int) -> list[tuple[str, Any]]:
    """The messages of control step k, stamped k ms, with the contract's field layout.

    Fields the contract leaves empty stay empty (e.g. /motor_currents has effort only), so
    the raw CDR of empty float64[] sequences goes through the recorder too. Values encode k:
    position k + 0.5, velocity -k, effort -k - 0.25.
    """
    ns = k * STEP_NS
    out: list[tuple[str, Any]] = []
    for topic in STREAM_TOPICS:
        if topic == CLOCK:
            out.append((topic, make_clock(RCLPY_CLASSES, ns)))
            continue
        joint = topic.split('/')[1]
        fields = {'position', 'velocity', 'effort'}
        names: list[str] = JOINTS
        if topic == MOTOR_CURRENTS or topic.endswith('/voltage_command'):
            fields = {'effort'}
            names = [joint] if topic.endswith('/voltage_command') else JOINTS
        elif topic == REFERENCE:
            fields = {'position', 'velocity'}
        elif topic.endswith('/controller_state'):
            fields, names = {'position'}, controller_state_names(joint)
        n = len(names)
        out.append((topic, make_joint_state(
            RCLPY_CLASSES, ns, names,
            position=[k + 0.5] * n if 'position' in fields else [],
            velocity=[-float(k)] * n if 'velocity' in fields else [],
            effort=[-k - 0.25] * n if 'effort' in fields else [])))
    return out


def publish_steps(graph: StreamGraph, steps: int, on_step: Callable[[int], bool] | None = None,
                  rate_hz: float = 1000.0) -> int:
    """Publish ``steps`` steps of every stream topic paced at ``rate_hz``.

    ``on_step(k)`` is called after step k; returning False stops publishing. Returns the
    number of steps published. The pacing sleep sets the rate; it synchronises nothing.
    """
    t0 = time.perf_counter()
    for k in range(steps):
        for topic, msg in step_messages(k):
            graph.pubs[topic].publish(msg)
        if on_step is not None and not on_step(k):
            return k + 1
        lag = t0 + (k + 1) / rate_hz - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
    return steps


def bag_stamps(bag: Path) -> dict[str, list[tuple[int, int]]]:
    """Per topic, ``(log time, header stamp)`` of every message, in bag order (rosbags)."""
    out: dict[str, list[tuple[int, int]]] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.clock if conn.topic == CLOCK else getattr(msg, 'header', None)
            stamp = getattr(stamp, 'stamp', stamp)
            ns = -1 if stamp is None else stamp.sec * 1_000_000_000 + stamp.nanosec
            out.setdefault(conn.topic, []).append((log_ns, ns))
    return out


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_records_every_message_and_stops_at_stamp(graph: StreamGraph, start_recorder: Callable[
        ..., RecorderProcess], tmp_path: Path, executor: str) -> None:
    """2000 steps at 1 kHz: every message exactly once, right stamps, bag closes itself."""
    steps = 2000
    bag = tmp_path / f'bag_{executor}'
    info = {'joint_names': JOINTS, 'scenario': 'recorder-test', 'steps': steps}
    info_file = tmp_path / 'run_info.json'
    info_file.write_text(json.dumps(info))
    rec = start_recorder(bag, f'stop_after_stamp_ns:={(steps - 1) * STEP_NS}',
                         f'run_info_file:={info_file}', f'executor:={executor}')
    wait_until_subscribed(graph, rec)
    assert publish_steps(graph, steps) == steps
    assert rec.proc.wait(timeout=EXIT_TIMEOUT) == 0, rec.output()
    log = rec.output()
    assert f'{len(STREAM_TOPICS) * steps + 1} messages' in log, log

    # rosbags: every message exactly once, bag log time == header stamp.
    assert (bag / 'metadata.yaml').is_file()
    stamps = bag_stamps(bag)
    expected = [k * STEP_NS for k in range(steps)]
    for topic in STREAM_TOPICS:
        got = stamps.get(topic, [])
        assert [s for _, s in got] == expected, f'{topic}: {len(got)} of {steps} messages'
        assert all(log_ns == s for log_ns, s in got), topic
    assert len(stamps[RUN_INFO]) == 1
    assert DIAGNOSTICS not in stamps

    # fjr_bringup.bag.read_run: the run description and the arrays come back.
    run = read_run(bag)
    assert run.info == info
    assert run.t.shape == (steps,)
    assert run.theta[-1].tolist() == [steps - 1 + 0.5] * 3
    assert run.voltage.shape == (steps, 3)
    assert run.voltage[:, 0].tolist() == [-k - 0.25 for k in range(steps)]
    assert run.controller_state['u_unclipped'][:, 2].tolist() == [k + 0.5 for k in range(steps)]
    assert run.current[-1].tolist() == [-(steps - 1) - 0.25] * 3
    assert run.theta_d_dot[-1].tolist() == [-(steps - 1.0)] * 3

    # The independent mcap readers: a summary, and every message decodes.
    mcap_file = bag / f'{bag.name}.mcap'
    with mcap_file.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(STREAM_TOPICS) * steps + 1
    counts: dict[str, int] = {}
    for m in read_ros2_messages(mcap_file):
        counts[m.channel.topic] = counts.get(m.channel.topic, 0) + 1
        if m.channel.topic == CLOCK:
            stamp = m.ros_msg.clock
        elif m.channel.topic == RUN_INFO:
            assert json.loads(m.ros_msg.data) == info
            continue
        else:
            stamp = m.ros_msg.header.stamp
        assert stamp.sec * 1_000_000_000 + stamp.nanosec == m.log_time_ns
    assert counts == {**{t: steps for t in STREAM_TOPICS}, RUN_INFO: 1}


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_signal_mid_stream_closes_a_complete_prefix(graph: StreamGraph, start_recorder: Callable[
        ..., RecorderProcess], tmp_path: Path, signum: signal.Signals) -> None:
    """A signal while messages flow: exit 0, a valid bag holding a contiguous prefix."""
    bag = tmp_path / f'bag_{signum.name}'
    rec = start_recorder(bag)
    wait_until_subscribed(graph, rec)
    signal_at = 500

    def on_step(k: int) -> bool:
        if k == signal_at:
            rec.proc.send_signal(signum)
        return k < signal_at or rec.proc.poll() is None  # keep publishing until it exits

    published = publish_steps(graph, 5000, on_step)
    assert rec.proc.wait(timeout=EXIT_TIMEOUT) == 0, rec.output()
    assert 'closed' in rec.output()
    assert (bag / 'metadata.yaml').is_file()
    stamps = bag_stamps(bag)
    for topic in STREAM_TOPICS:
        got = [s for _, s in stamps.get(topic, [])]
        assert got == [k * STEP_NS for k in range(len(got))], f'{topic}: not a prefix'
        assert 0 < len(got) <= published, f'{topic}: {len(got)} of {published} messages'

    with (bag / f'{bag.name}.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in stamps.values())


def test_stamp_ns_of_cdr_reads_both_byte_orders() -> None:
    """The header stamp comes straight from the CDR bytes, little and big endian."""
    from rclpy.serialization import serialize_message

    from fjr_msgs_py.ros import stamp_ns_of_cdr

    stamp = 12_345_678_901
    msg = make_joint_state(RCLPY_CLASSES, stamp, JOINTS, [1.0] * 3)
    little = serialize_message(msg)
    big = TYPESTORE.serialize_cdr(make_joint_state(ROSBAGS_CLASSES, stamp, JOINTS, [1.0] * 3),
                                  'sensor_msgs/msg/JointState', little_endian=False)
    assert little[:2] == b'\x00\x01' and big[:2] == b'\x00\x00'
    assert stamp_ns_of_cdr(little) == stamp == stamp_ns_of_cdr(memoryview(big))
    assert stamp_ns_of_cdr(serialize_message(make_clock(RCLPY_CLASSES, 7))) == 7
    assert stamp_ns_of_cdr(little[:11]) is None
    assert stamp_ns_of_cdr(b'\x00\x03' + little[2:]) is None  # parameter-list CDR: not decoded
    with pytest.raises(ValueError):
        msg_class('sensor_msgs/JointState')
