"""Multi-process tests of the recorder node (``fjr_record.recorder``) with real rclpy.

The recorder runs as a subprocess; this process publishes every stream topic of the contract
at about 1 kHz and then reads the bag with rosbags (:mod:`fjr_bag.bag_read`) and with the
independent ``mcap`` / ``mcap_ros2`` readers. Every wait is a condition polled against a
deadline; DDS traffic stays on loopback in a test-only domain.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
import json
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any
import warnings

from conftest import STREAM_PUBLISHER_EXPECTED, RecorderProcess, StreamGraph, wait_for
from mcap.reader import make_reader
from message_reference import controller_state_names, make_clock, make_joint_state
import numpy as np
import pytest
from rclpy.duration import Duration
from rosbags.highlevel import AnyReader

from fjr_bag.bag_read import read_run
from fjr_bag.bag_write import ROSBAGS_CLASSES, TYPESTORE
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTICS,
    JOINT_STATES,
    REFERENCE,
    RUN_INFO,
    command_topic,
    contract_topics,
    controller_state_topic,
    state_names,
)
from fjr_msgs_py.reference import encode_window, grid_window
from fjr_ros.ros import RCLPY_CLASSES, msg_class

with warnings.catch_warnings():  # the module warns that it is deprecated, but it is the API
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

# mcap_ros2's decoder imports lark, which imports deprecated stdlib modules.
pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')

JOINTS = ['joint1', 'joint2', 'joint3']
N = len(JOINTS)
STEP_NS = 1_000_000
#: Controller states go out for every CS_EVERY-th step (the controllers' default).
CS_EVERY = 10
#: Steps per reference window; window j holds the points j W ... (j + 1) W.
WINDOW = 500
#: Motor constants [N m/A] recorded in the run description.
KM = [0.5, 0.25, 2.0]
#: Wall-clock bounds [s] (each ends at its event; only a loaded machine comes near them).
START_TIMEOUT = 120.0
EXIT_TIMEOUT = 120.0
ACK_TIMEOUT = 120.0
STREAM_SPECS = [
    s
    for s in contract_topics(JOINTS)
    if s.live and s.name not in (DIAGNOSTICS, RUN_INFO, '/robot_description')
]
STREAM_TOPICS = [s.name for s in STREAM_SPECS]
CMD_TOPICS = [command_topic(j) for j in JOINTS]
CS_TOPICS = [controller_state_topic(j) for j in JOINTS]
#: The topics of every step, the ones ``stop_after_stamp_ns`` waits for.
PER_STEP_TOPICS = [JOINT_STATES, *CMD_TOPICS]


@pytest.fixture(scope='module')
def graph(stream_graph: StreamGraph) -> StreamGraph:
    """The session's stream publishers (conftest)."""
    return stream_graph


def no_subscribers(graph: StreamGraph) -> bool:
    """True once no recorder (e.g. of a previous test) is in the graph any more."""
    return all(graph.node.count_subscribers(t) == 0 for t in STREAM_TOPICS)


@pytest.fixture
def start_recorder(graph: StreamGraph, tmp_path: Path) -> Iterator[Callable[..., RecorderProcess]]:
    """Factory starting ``python -m fjr_record.recorder``; kills leftovers at teardown.

    The recorder always gets ``min_publishers:=1`` so that :func:`wait_until_subscribed`
    can see, in its log, that it has discovered this process's publishers. The latched
    ``/reference`` publisher is renewed first, so that the recorder gets no window of an
    earlier test.
    """
    started: list[RecorderProcess] = []

    def start(bag: Path, *params: str) -> RecorderProcess:
        # Endpoints of the previous test's recorder would satisfy wait_until_subscribed.
        wait_for(lambda: no_subscribers(graph), START_TIMEOUT, 'an empty graph')
        graph.renew_latched()
        log = tmp_path / f'recorder{len(started)}.log'
        args = [
            sys.executable,
            '-m',
            'fjr_record.recorder',
            '--ros-args',
            '-p',
            f'bag_path:={bag}',
            '-p',
            f'joint_names:=[{",".join(JOINTS)}]',
            '-p',
            'min_publishers:=1',
            *STREAM_PUBLISHER_EXPECTED,
        ]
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
    wait_for(
        lambda: all(
            graph.node.count_subscribers(t) >= 1 and graph.pubs[t].get_subscription_count() >= 1
            for t in STREAM_TOPICS
        ),
        START_TIMEOUT,
        'the subscriptions',
        rec,
    )
    wait_for(
        lambda: 'ready: every stream topic' in rec.output(),
        START_TIMEOUT,
        "the recorder's readiness log",
        rec,
    )


def wait_all_acked(graph: StreamGraph) -> None:
    """Block until the recorder's readers have acknowledged everything published so far."""
    for topic, pub in graph.pubs.items():
        assert pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT)), topic


# -- what this process publishes; values encode the step (exact binary fractions) -----------


def state_values(k: int) -> tuple[list[float], list[float], list[float]]:
    """``/joint_states`` of step k: position, velocity, effort of the 2n entries
    (the joints, then their motors: θ, θ̇, torque; θm, θ̇m, Ia)."""
    return (
        [k + 0.5 + e for e in range(2 * N)],
        [-k - e / 8 for e in range(2 * N)],
        [-k - 0.25 - e for e in range(2 * N)],
    )


def command_value(k: int, i: int) -> float:
    """Voltage command of joint i answering step k."""
    return -k - 0.25 - 10 * i


def controller_state_values(k: int, i: int) -> list[float]:
    """``/<joint i>/controller_state`` of step k, one value per field."""
    return [k + 0.5 + 100 * i + f for f in range(len(CONTROLLER_STATE_FIELDS))]


def reference_point(k: int) -> tuple[list[float], list[float]]:
    """θd and θ̇d of every joint at grid point k."""
    return [k / 4 + i for i in range(N)], [-k / 8 - i for i in range(N)]


def reference_window(j: int) -> bytes:
    """Window j (points j W ... (j + 1) W, t_0 = 0) as the trajectory node encodes it."""
    ks = range(j * WINDOW, (j + 1) * WINDOW + 1)
    pos = np.array([reference_point(k)[0] for k in ks])
    vel = np.array([reference_point(k)[1] for k in ks])
    return encode_window(grid_window(0, JOINTS, j * WINDOW, STEP_NS, pos, vel))


def windows_at(k: int) -> list[int]:
    """Windows published at step k: 0 and 1 at the start, j + 1 when the run enters j."""
    return [0, 1] if k == 0 else [k // WINDOW + 1] if k % WINDOW == 0 else []


def step_messages(k: int, topics: Iterable[str] | None = None) -> list[tuple[str, Any]]:
    """The messages of control step k as the graph publishes them, stamped k ms.

    ``/reference`` windows are published as raw CDR (as the trajectory node does; their
    header stamp is t_0 = 0), the JointStates as rclpy messages. Controller states go out
    every :data:`CS_EVERY`-th step, with position only (velocity and effort stay empty, so
    the raw CDR of empty float64[] sequences goes through the recorder too); commands have
    effort only. ``topics`` limits the step to those topics.
    """
    ns = k * STEP_NS
    out: list[tuple[str, Any]] = [(REFERENCE, reference_window(j)) for j in windows_at(k)]
    out.append(
        (JOINT_STATES, make_joint_state(RCLPY_CLASSES, ns, state_names(JOINTS), *state_values(k)))
    )
    for i, joint in enumerate(JOINTS):
        out.append(
            (
                CMD_TOPICS[i],
                make_joint_state(RCLPY_CLASSES, ns, [joint], effort=[command_value(k, i)]),
            )
        )
        if k % CS_EVERY == 0:
            out.append(
                (
                    CS_TOPICS[i],
                    make_joint_state(
                        RCLPY_CLASSES,
                        ns,
                        controller_state_names(joint),
                        position=controller_state_values(k, i),
                    ),
                )
            )
    return [(t, m) for t, m in out if topics is None or t in topics]


def expected_stamps(steps: int) -> dict[str, list[int]]:
    """Per stream topic, the header stamps of ``steps`` steps, in publishing order."""
    out: dict[str, list[int]] = {t: [] for t in STREAM_TOPICS}
    for k in range(steps):
        for topic, _ in step_messages(k):
            out[topic].append(0 if topic == REFERENCE else k * STEP_NS)
    return out


def publish_steps(
    graph: StreamGraph,
    steps: int,
    on_step: Callable[[int], bool] | None = None,
    rate_hz: float = 1000.0,
    first: int = 0,
) -> int:
    """Publish steps ``first`` ... ``steps - 1`` of every stream topic paced at ``rate_hz``.

    ``on_step(k)`` is called after step k; returning False stops publishing. Returns the
    number of steps published. The pacing sleep sets the rate; it synchronises nothing.
    """
    t0 = time.perf_counter()
    for k in range(first, steps):
        for topic, msg in step_messages(k):
            graph.pubs[topic].publish(msg)
        if on_step is not None and not on_step(k):
            return k + 1 - first
        lag = t0 + (k + 1 - first) / rate_hz - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
    return steps - first


def bag_stamps(bag: Path) -> dict[str, list[tuple[int, int]]]:
    """Per topic, ``(log time, header stamp)`` of every message, in bag order (rosbags);
    the header stamp is -1 for a message without header."""
    out: dict[str, list[tuple[int, int]]] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = getattr(msg, 'header', None)
            ns = -1 if stamp is None else stamp.stamp.sec * 1_000_000_000 + stamp.stamp.nanosec
            out.setdefault(conn.topic, []).append((log_ns, ns))
    return out


def check_run(bag: Path, steps: int, info: dict[str, Any]) -> None:
    """``read_run`` of a bag holding ``steps`` complete steps gives back what was published."""
    run = read_run(bag)
    assert run.info == info and run.joint_names == JOINTS
    ks = np.arange(steps)
    assert np.array_equal(run.t, ks * STEP_NS / 1e9)
    pos, vel, eff = (np.array([state_values(k)[f] for k in ks]) for f in range(3))
    for name, want in (
        ('theta', pos[:, :N]),
        ('theta_m', pos[:, N:]),
        ('theta_dot', vel[:, :N]),
        ('theta_m_dot', vel[:, N:]),
        ('joint_torque', eff[:, :N]),
        ('current', eff[:, N:]),
    ):
        assert np.array_equal(getattr(run, name), want), name
    assert np.array_equal(run.motor_torque, np.array(KM) * eff[:, N:])
    # Every sample answered by every joint: the voltage in force is that step's command.
    assert np.array_equal(run.t_cmd, run.t)
    assert run.voltage.tolist() == [[command_value(k, i) for i in range(N)] for k in ks]
    # The windows sampled at each sample's stamp (on the grid: the points themselves).
    assert np.array_equal(run.t_ref, run.t)
    assert run.theta_d.tolist() == [reference_point(k)[0] for k in ks]
    assert run.theta_d_dot.tolist() == [reference_point(k)[1] for k in ks]
    cs = run.controller_state
    cs_ks = ks[ks % CS_EVERY == 0]
    assert np.array_equal(cs['t'], cs_ks * STEP_NS / 1e9)
    for f, (field, _) in enumerate(CONTROLLER_STATE_FIELDS):
        assert cs[field].tolist() == [
            [controller_state_values(k, i)[f] for i in range(N)] for k in cs_ks
        ], field


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_records_every_message_and_stops_at_stamp(
    graph: StreamGraph,
    start_recorder: Callable[..., RecorderProcess],
    tmp_path: Path,
    executor: str,
) -> None:
    """2000 steps at 1 kHz: every message exactly once, right stamps, bag closes itself.

    The recorder stops on the samples and commands alone: the last controller state is
    stamped 1990 ms and every reference window t_0 = 0, both before the stop stamp.
    """
    steps = 2000
    bag = tmp_path / f'bag_{executor}'
    info = {'joint_names': JOINTS, 'scenario': 'recorder-test', 'steps': steps, 'km_nm_per_a': KM}
    info_file = tmp_path / 'run_info.json'
    info_file.write_text(json.dumps(info))
    rec = start_recorder(
        bag,
        f'stop_after_stamp_ns:={(steps - 1) * STEP_NS}',
        f'run_info_file:={info_file}',
        f'executor:={executor}',
    )
    wait_until_subscribed(graph, rec)
    assert publish_steps(graph, steps - 1) == steps - 1
    # The recorder does not wait for the decimated and sporadic topics: once its readers
    # hold all of them, the last step (which ends the recording) goes out.
    wait_all_acked(graph)
    assert rec.proc.poll() is None, rec.output()
    assert publish_steps(graph, steps, first=steps - 1) == 1
    assert rec.proc.wait(timeout=EXIT_TIMEOUT) == 0, rec.output()
    log = rec.output()
    expected = expected_stamps(steps)
    total = sum(len(v) for v in expected.values()) + 1  # + run_info
    assert len(expected[REFERENCE]) == 2 + (steps - 1) // WINDOW
    assert len(expected[CS_TOPICS[0]]) == steps // CS_EVERY
    assert f'{total} messages' in log, log

    # rosbags: every message exactly once, bag log time == header stamp; run_info at 0.
    assert (bag / 'metadata.yaml').is_file()
    stamps = bag_stamps(bag)
    for topic in STREAM_TOPICS:
        got = stamps.get(topic, [])
        assert [s for _, s in got] == expected[topic], f'{topic}: {len(got)} messages'
        assert all(log_ns == s for log_ns, s in got), topic
    assert stamps[RUN_INFO] == [(0, -1)]
    assert DIAGNOSTICS not in stamps

    # fjr_bag.bag_read.read_run: the run description and the arrays come back.
    check_run(bag, steps, info)

    # The independent mcap readers: a summary, and every message decodes.
    mcap_file = bag / f'{bag.name}.mcap'
    with mcap_file.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == total
    counts: dict[str, int] = {}
    for m in read_ros2_messages(mcap_file):
        topic = m.channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        if topic == RUN_INFO:
            assert json.loads(m.ros_msg.data) == info and m.log_time_ns == 0
            continue
        stamp = m.ros_msg.header.stamp
        assert stamp.sec * 1_000_000_000 + stamp.nanosec == m.log_time_ns
        if topic == REFERENCE:
            j = counts[topic] - 1
            points = m.ros_msg.points
            assert list(m.ros_msg.joint_names) == JOINTS and len(points) == WINDOW + 1
            for i in (0, WINDOW):
                k = j * WINDOW + i
                tfs = points[i].time_from_start
                assert tfs.sec * 1_000_000_000 + tfs.nanosec == k * STEP_NS
                assert list(points[i].positions) == reference_point(k)[0]
                assert list(points[i].velocities) == reference_point(k)[1]
        elif topic == JOINT_STATES:
            assert list(m.ros_msg.name) == state_names(JOINTS)
    assert counts == {**{t: len(v) for t, v in expected.items()}, RUN_INFO: 1}


def test_stop_stamp_waits_for_every_command(
    graph: StreamGraph, start_recorder: Callable[..., RecorderProcess], tmp_path: Path
) -> None:
    """The stop stamp needs the sample and every joint's command: one command short, the
    recorder keeps recording; the missing command ends it."""
    steps = 300
    bag = tmp_path / 'bag'
    rec = start_recorder(bag, f'stop_after_stamp_ns:={(steps - 1) * STEP_NS}')
    wait_until_subscribed(graph, rec)
    publish_steps(graph, steps - 1)
    last = steps - 1
    for topic, msg in step_messages(last, [JOINT_STATES, *CMD_TOPICS[:-1]]):
        graph.pubs[topic].publish(msg)
    wait_all_acked(graph)
    assert rec.proc.poll() is None, rec.output()
    [(topic, msg)] = step_messages(last, [CMD_TOPICS[-1]])
    graph.pubs[topic].publish(msg)
    assert rec.proc.wait(timeout=EXIT_TIMEOUT) == 0, rec.output()
    assert 'stop stamp reached' in rec.output()
    stamps = bag_stamps(bag)
    for topic, want in expected_stamps(steps).items():
        assert [s for _, s in stamps.get(topic, [])] == want, topic
    assert RUN_INFO not in stamps  # no run_info_file: nothing on /fjr/run_info


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_signal_mid_stream_closes_a_complete_prefix(
    graph: StreamGraph,
    start_recorder: Callable[..., RecorderProcess],
    tmp_path: Path,
    signum: signal.Signals,
) -> None:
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
    expected = expected_stamps(published)
    for topic in STREAM_TOPICS:
        got = [s for _, s in stamps.get(topic, [])]
        assert got == expected[topic][: len(got)], f'{topic}: not a prefix'
        assert 0 < len(got), f'{topic}: nothing recorded'
    for topic in PER_STEP_TOPICS:
        assert len(stamps[topic]) <= published

    with (bag / f'{bag.name}.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in stamps.values())


def test_stamp_ns_of_cdr_reads_both_byte_orders() -> None:
    """The header stamp comes straight from the CDR bytes, little and big endian."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fjr_ros.ros import stamp_ns_of_cdr

    stamp = 12_345_678_901
    msg = make_joint_state(RCLPY_CLASSES, stamp, JOINTS, [1.0] * 3)
    little = serialize_message(msg)
    big = TYPESTORE.serialize_cdr(
        make_joint_state(ROSBAGS_CLASSES, stamp, JOINTS, [1.0] * 3),
        'sensor_msgs/msg/JointState',
        little_endian=False,
    )
    assert little[:2] == b'\x00\x01' and big[:2] == b'\x00\x00'
    assert stamp_ns_of_cdr(little) == stamp == stamp_ns_of_cdr(memoryview(big))
    assert stamp_ns_of_cdr(serialize_message(make_clock(RCLPY_CLASSES, 7))) == 7
    assert stamp_ns_of_cdr(little[:11]) is None
    assert stamp_ns_of_cdr(b'\x00\x03' + little[2:]) is None  # parameter-list CDR: not decoded
    # A reference window's stamp is its t_0, from fjr's encoder and from rclpy's.
    window = grid_window(stamp, JOINTS, 3, STEP_NS, np.ones((2, 3)), np.zeros((2, 3)))
    assert stamp_ns_of_cdr(encode_window(window)) == stamp
    traj = JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(positions=[1.0] * 3)])
    traj.header.stamp.sec, traj.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    assert stamp_ns_of_cdr(serialize_message(traj)) == stamp
    with pytest.raises(ValueError):
        msg_class('sensor_msgs/JointState')
    assert msg_class('trajectory_msgs/msg/JointTrajectory') is JointTrajectory
