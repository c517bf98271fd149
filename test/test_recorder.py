"""Multi-process tests of the recorder node (``fjr_bringup.recorder``) with real rclpy.

The recorder runs as a subprocess; this process publishes every stream topic of the contract
at about 1 kHz and then reads the bag with rosbags (:mod:`fjr_bringup.bag`) and with the
independent ``mcap`` / ``mcap_ros2`` readers. Every wait is a condition polled against a
deadline; DDS traffic stays on loopback in a test-only domain.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import rclpy
from mcap.reader import make_reader
from rclpy.context import Context
from rclpy.node import Node
from rclpy.publisher import Publisher
from rosbags.highlevel import AnyReader

from fjr_bringup.bag import TYPESTORE, read_run
from fjr_msgs_py.contract import (
    CLOCK,
    DIAGNOSTICS,
    RUN_INFO,
    contract_topics,
)
from fjr_msgs_py.convert import (
    controller_state_names,
    make_clock,
    make_joint_state,
)
from fjr_msgs_py.ros import RCLPY_CLASSES, msg_class, qos_profile

with warnings.catch_warnings():  # the module warns that it is deprecated, but it is the API
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

# mcap_ros2's decoder imports lark, which imports deprecated stdlib modules.
pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')

DOMAIN_ID = '62'
JOINTS = ['joint1', 'joint2', 'joint3']
STEP_NS = 1_000_000
#: Wall-clock bounds [s].
START_TIMEOUT = 20.0
EXIT_TIMEOUT = 20.0
STREAM_SPECS = [s for s in contract_topics(JOINTS) if s.name not in (DIAGNOSTICS, RUN_INFO)]
STREAM_TOPICS = [s.name for s in STREAM_SPECS]


@dataclass
class Graph:
    """The test process's ROS side: a node with one publisher per stream topic."""

    env: dict[str, str]
    context: Context
    node: Node
    pubs: dict[str, Publisher]


@pytest.fixture(scope='module')
def graph() -> Iterator[Graph]:
    """A publisher node in a private context, domain 62, loopback only."""
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', DOMAIN_ID)
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        context = Context()
        rclpy.init(context=context, domain_id=int(DOMAIN_ID))
        node = rclpy.create_node('recorder_test_publisher', context=context)
        try:
            pubs = {}
            for spec in STREAM_SPECS:
                qos = qos_profile(spec.qos)
                qos.depth = 1000
                pubs[spec.name] = node.create_publisher(msg_class(spec.msgtype), spec.name, qos)
            yield Graph(env=env, context=context, node=node, pubs=pubs)
        finally:
            node.destroy_node()
            context.try_shutdown()


@dataclass
class RecorderProcess:
    """A recorder subprocess with its log file."""

    proc: subprocess.Popen[bytes]
    log: Path

    def output(self) -> str:
        """Everything the recorder wrote to stdout and stderr so far."""
        return self.log.read_text(errors='replace')


@pytest.fixture
def start_recorder(graph: Graph, tmp_path: Path) -> Iterator[Callable[..., RecorderProcess]]:
    """Factory starting ``python -m fjr_bringup.recorder``; kills leftovers at teardown."""
    started: list[RecorderProcess] = []

    def start(bag: Path, *params: str) -> RecorderProcess:
        log = tmp_path / f'recorder{len(started)}.log'
        args = [sys.executable, '-m', 'fjr_bringup.recorder', '--ros-args',
                '-p', f'bag_path:={bag}', '-p', f'joint_names:=[{",".join(JOINTS)}]']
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


def wait_until_subscribed(graph: Graph, rec: RecorderProcess) -> None:
    """Block until the recorder has subscribed to, and matched, every stream topic."""
    deadline = time.monotonic() + START_TIMEOUT

    def ready() -> bool:
        return all(graph.node.count_subscribers(t) >= 1
                   and graph.pubs[t].get_subscription_count() >= 1 for t in STREAM_TOPICS)

    while not ready():
        if time.monotonic() > deadline:
            pytest.fail(f'recorder did not subscribe within {START_TIMEOUT} s:\n{rec.output()}')
        try:  # the poll interval doubles as a check that the recorder is still alive
            code = rec.proc.wait(timeout=0.02)
        except subprocess.TimeoutExpired:
            continue
        pytest.fail(f'recorder exited with {code} before subscribing:\n{rec.output()}')


def step_messages(k: int) -> list[tuple[str, Any]]:
    """The messages of control step k, stamped k ms; values encode (k, topic index)."""
    ns = k * STEP_NS
    out: list[tuple[str, Any]] = []
    for i, topic in enumerate(STREAM_TOPICS):
        if topic == CLOCK:
            out.append((topic, make_clock(RCLPY_CLASSES, ns)))
        else:
            joint = topic.split('/')[1]
            names = ([joint] if topic.endswith('/voltage_command') else
                     controller_state_names(joint) if topic.endswith('/controller_state')
                     else JOINTS)
            n = len(names)
            out.append((topic, make_joint_state(RCLPY_CLASSES, ns, names, [k + 0.5] * n,
                                                [float(i)] * n, [-k - 0.25] * n)))
    return out


def publish_steps(graph: Graph, steps: int, on_step: Callable[[int], bool] | None = None,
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


def test_records_every_message_and_stops_at_stamp(graph: Graph, start_recorder: Callable[
        ..., RecorderProcess], tmp_path: Path) -> None:
    """2000 steps at 1 kHz: every message exactly once, right stamps, bag closes itself."""
    steps = 2000
    bag = tmp_path / 'bag_full'
    info = {'joint_names': JOINTS, 'scenario': 'recorder-test', 'steps': steps}
    info_file = tmp_path / 'run_info.json'
    info_file.write_text(json.dumps(info))
    rec = start_recorder(bag, f'stop_after_stamp_ns:={(steps - 1) * STEP_NS}',
                         f'run_info_file:={info_file}', 'min_publishers:=1')
    wait_until_subscribed(graph, rec)
    t0 = time.perf_counter()
    assert publish_steps(graph, steps) == steps
    publish_s = time.perf_counter() - t0
    assert rec.proc.wait(timeout=EXIT_TIMEOUT) == 0, rec.output()
    log = rec.output()
    assert 'ready: every stream topic' in log, log
    assert f'{len(STREAM_TOPICS) * steps + 1} messages' in log, log
    assert publish_s < 4.0, f'publishing 2000 steps took {publish_s:.1f} s; not ~1 kHz'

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
def test_signal_mid_stream_closes_a_complete_prefix(graph: Graph, start_recorder: Callable[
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
        assert len(got) > signal_at // 2, f'{topic}: only {len(got)} messages'
        assert len(got) <= published
        assert got == [k * STEP_NS for k in range(len(got))], f'{topic}: not a prefix'
    with (bag / f'{bag.name}.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in stamps.values())
