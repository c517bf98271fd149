"""Real-time behaviour that holds on any machine: one sample per step, skip not queue, exits.

No test here asserts a latency or a rate (those are in ``bench/``): what is asserted is what
the controller computes from, that a late controller never works through a backlog, and that
real-time runs end by themselves.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from conftest import stop_process
import numpy as np
import pytest

from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_controller.law import VoltageLaw
from fjr_controller.trajectory import window_points
from fjr_msgs_py.cdr import encode_joint_state
from fjr_msgs_py.contract import controller_node_name, state_names
from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.reference import encode_window, grid_window
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_sim.scenario import load_scenario, write_params_file

JOINTS = ['joint1', 'joint2', 'joint3']
PERIOD_NS = 1_000_000
WAIT_S = 120.0


def _controller(ctx, mode: str, **extra):
    from rclpy.parameter import Parameter

    from fjr_controller.node import VoltageController

    p = load_scenario('sim1').controller_params('joint2')
    p = {k: v for k, v in p.items() if k not in ('joint',)}
    # Publishers of other tests' nodes are foreign to it: reported, and it goes on.
    p.update(joint='joint2', mode=mode, foreign_publishers='warn', **extra)
    overrides = [
        Parameter(
            k,
            value=float(v)
            if isinstance(v, int)
            and k not in ('min_command_subscribers', 'controller_state_every_n')
            else v,
        )
        for k, v in p.items()
    ]
    node = VoltageController(context=ctx, parameter_overrides=overrides)
    sent: list[bytes] = []
    node.pub_cmd.publish = sent.append  # capture what the node would publish
    node.pub_state.publish = lambda data: None
    return node, sent


def _sample(stamp: int, rng: np.random.Generator) -> tuple[bytes, np.ndarray]:
    pos, vel, eff = (rng.normal(size=6) for _ in range(3))
    return encode_joint_state(stamp, state_names(JOINTS), pos, vel, eff), np.stack([pos, vel, eff])


def test_realtime_controller_computes_from_one_sample_only(rclpy_context):
    """Each command equals the law stepped on exactly that sample and the reference at it."""
    from fjr_msgs_py.cdr import decode_joint_state

    node, sent = _controller(rclpy_context, 'realtime', **{'realtime.max_sample_age_periods': 0.0})
    try:
        traj = load_scenario('sim1').trajectory_params()
        t0 = time.time_ns() - 50 * PERIOD_NS
        pos, vel = window_points(traj, 0, 501, 0.001)
        node._on_reference(encode_window(grid_window(t0, JOINTS, 0, PERIOD_NS, pos, vel)))
        law = VoltageLaw(load_scenario('sim1').law_params('joint2'))
        rng = np.random.default_rng(7)
        ks = [0, 1, 2, 4, 5, 9, 10, 30]  # gaps: samples the controller never saw
        expected = []
        last = None
        for k in ks:
            data, vals = _sample(t0 + k * PERIOD_NS, rng)
            node._on_sample(data)
            dt = 0.001 if last is None or k - last == 1 else (k - last) * PERIOD_NS / 1e9
            out = law.step(
                theta_d=pos[k, 1],
                theta_d_dot=vel[k, 1],
                theta=vals[0, 1],
                theta_dot=vals[1, 1],
                theta_m=vals[0, 4],
                theta_m_dot=vals[1, 4],
                i_a=vals[2, 4],
                dt=dt,
            )
            expected.append((t0 + k * PERIOD_NS, out.v))
            last = k
        got = [(decode_joint_state(b)[0], float(decode_joint_state(b)[4][0])) for b in sent]
        assert got == expected
        assert node.stepper.unseen == (ks[-1] - ks[0] + 1) - len(ks)
    finally:
        node.destroy_node()


def test_realtime_controller_skips_a_stale_sample_instead_of_answering_late(
    rclpy_context, monkeypatch
):
    from types import SimpleNamespace

    from fjr_controller import stepping

    # the stepper's clock stands still: a slow machine must not age the fresh sample
    now = time.time_ns()
    monkeypatch.setattr(
        stepping, 'time', SimpleNamespace(time_ns=lambda: now, monotonic=time.monotonic)
    )
    node, sent = _controller(rclpy_context, 'realtime')  # max age: 2 periods (default)
    try:
        traj = load_scenario('sim1').trajectory_params()
        t0 = now - 10_000 * PERIOD_NS
        pos, vel = window_points(traj, 0, 20_001, 0.001)
        node._on_reference(encode_window(grid_window(t0, JOINTS, 0, PERIOD_NS, pos, vel)))
        rng = np.random.default_rng(1)
        for k in range(100):  # 10 s old: a backlog that must not be worked through
            node._on_sample(_sample(t0 + k * PERIOD_NS, rng)[0])
        assert sent == [] and node.stepper.skipped_late == 100
        node._on_sample(_sample(now, rng)[0])  # fresh (t0 + 10 000 periods): answered at once
        assert len(sent) == 1
    finally:
        node.destroy_node()


def test_stopped_controller_does_not_work_through_a_backlog(tmp_path, ros_domain_id):
    """SIGSTOP a real-time controller process, publish 1000 samples, SIGCONT: it answers at
    most the newest few (KEEP_LAST 1 and the age rule), never the 1000 (a queue would)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from fjr_msgs_py.contract import REFERENCE_QOS, STREAM_QOS
    from fjr_ros.ros import qos_profile

    params = load_scenario('sim1').node_params_for_graph()
    params[controller_node_name('joint2')].update(
        joint='joint2',
        mode='realtime',
        min_command_subscribers=0,
        # other tests' publishers may still be on the session's domain: reported, tolerated
        foreign_publishers='warn',
    )
    pfile = write_params_file(params, tmp_path / 'params.yaml')
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('backlog_publisher', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    answers: list[int] = []
    node.create_subscription(
        JointState,
        '/joint2/voltage_command',
        lambda m: answers.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
        1000,
    )
    pub = node.create_publisher(JointState, '/joint_states', qos_profile(STREAM_QOS))
    ref = node.create_publisher(JointTrajectory, '/reference', qos_profile(REFERENCE_QOS))
    traj = load_scenario('sim1').trajectory_params()
    t0 = time.time_ns()
    pos, vel = window_points(traj, 0, 30_001, 0.001)
    ref.publish(encode_window(grid_window(t0, JOINTS, 0, PERIOD_NS, pos, vel)))
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fjr_controller.node',
            '--ros-args',
            '--params-file',
            str(pfile),
            '-r',
            '__node:=joint2_controller',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rng = np.random.default_rng(3)

    def publish_now() -> int:
        k = (time.time_ns() - t0) // PERIOD_NS
        pub.publish(_sample(t0 + k * PERIOD_NS, rng)[0])
        return t0 + k * PERIOD_NS

    try:
        deadline = time.monotonic() + WAIT_S
        while not answers:  # the controller is up and answering fresh samples
            assert time.monotonic() < deadline and proc.poll() is None, 'no answer'
            publish_now()
            ex.spin_once(timeout_sec=0.01)
        os.kill(proc.pid, signal.SIGSTOP)
        first = publish_now()
        for _ in range(999):
            last = publish_now()
        os.kill(proc.pid, signal.SIGCONT)
        deadline = time.monotonic() + WAIT_S
        while not any(a > last for a in answers):  # it answers fresh samples again
            assert time.monotonic() < deadline and proc.poll() is None, 'no answer after CONT'
            publish_now()
            ex.spin_once(timeout_sec=0.01)
        # open: a stamp equal to first (or last) may be an answer from before the stop (after
        # the continue) to a sample published in the same millisecond
        during = [a for a in answers if first < a < last]
        assert len(during) <= 3, len(during)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
        stop_process(proc)
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()


def test_composed_realtime_run_exits_by_itself(tmp_path, ros_domain_id):
    """The controller manager in real time: it ends by itself, its statistics in the bag."""
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=1.0,
        realtime=True,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params=NO_THRESHOLDS,
    )
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    run = read_run(res.bag)
    final = [
        d
        for d in run.diagnostics
        if d['name'] == 'controller_manager' and d['message'].startswith('run complete')
    ]
    assert final, 'no final controller_manager report in the bag'
    v = final[-1]['values']
    # samples 0 … 1000 at least, missed ones included (a loaded machine may wake up for the
    # last period after t = 1 s: the run then spans a few periods more)
    assert int(v['periods']) >= 1001
    assert int(v['steps']) + int(v['missed_periods']) == int(v['periods'])
    assert int(v['served_periods']) <= int(v['steps'])
    for key in (
        'periodicity.mean_ms',
        'execution_time.max_ms',
        'latency.p99_ms',
        'served_fraction',
        'overruns',
        'chatter.jumps_per_s',
    ):
        assert key in v, key
    assert v['fault'] == '-'
    assert all(np.isfinite(run.theta).ravel())
    # The recorder's own account: how far behind it was, what DDS lost (never silent).
    rec = [d['values'] for d in run.diagnostics if d['name'] == 'recorder']
    assert rec, 'no recorder report in the bag'
    lost = int(rec[-1]['lost_messages'])
    assert lost == sum(int(n) for k, n in rec[-1].items() if k.startswith('lost_messages.'))
    assert float(rec[-1]['lag_max_ms']) >= 0.0
    assert int(rec[-1]['received_messages']) >= run.counts['/joint_states']


def test_without_composed_only_thresholds_are_manager_parameters(tmp_path):
    from fjr_bringup.graph import plan_graph

    with pytest.raises(FjrError, match='hardware.plugin: controller-manager parameters'):
        plan_graph(
            load_scenario('sim1'),
            tmp_path,
            0.1,
            realtime=True,
            manager_params={'hardware.plugin': 'fjr/Mock', 'thresholds.chatter_jump_v': 3.0},
        )


@pytest.mark.parametrize('composed, owner', [(True, 'controller_manager'), (False, 'plant')])
def test_a_realtime_run_beyond_an_error_threshold_ends_non_zero(
    tmp_path, ros_domain_id, composed, owner
):
    """The loop's owner (the manager, or the six processes' plant node, with the same
    thresholds) judges it: with a p99 latency error threshold of 1 ns, either a command came
    (its latency is above it) or none did (0 % served, below the served-fraction error
    threshold): exit 8 on any machine, said so."""
    with pytest.raises(FjrError) as err:
        run_graph(
            load_scenario('sim1'),
            tmp_path / 'run',
            duration=0.3 if composed else 0.5,
            realtime=True,
            composed=composed,
            domain_id=ros_domain_id,
            echo_plant=False,
            manager_params={'thresholds.latency_p99_ms.error': 1e-6},
        )
    assert f'{owner} exited with code 8' in str(err.value), str(err.value)
    log = (tmp_path / 'run' / 'logs' / f'{owner}.log').read_text()
    assert 'statistics beyond the error thresholds: ' in log, log[-2000:]


def test_realtime_manager_answers_its_first_sample(tmp_path, ros_domain_id):
    """Real time: the trajectory's first point is there before the first sample (windows
    stamped T0_NOT_STARTED_NS), so every controller answers the manager's first sample; the
    bag's reference is the started trajectory's (t_0 = the first sample). Every message of
    the bag is logged at a time of the run (the placeholder windows, the run description,
    the robot description and the diagnostics when they were recorded), so the bag's span in
    metadata.yaml lies within the run's wall time."""
    import yaml

    from fjr_bag.bag_read import raw_messages
    from fjr_msgs_py.reference import T0_NOT_STARTED_NS

    before = time.time_ns()
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=0.3,
        realtime=True,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        # the wait for the trajectory's first window ends when it arrives; a loaded machine
        # may start the trajectory process later than the default 10 s
        manager_params={**NO_THRESHOLDS, 'realtime.reference_wait_s': 600.0},
    )
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    run = read_run(res.bag)
    assert run.controller_state['t'][0] == run.t[0]  # the 1st answered sample is the 1st
    assert run.t_ref[0] == run.t[0] and np.all(np.isfinite(run.theta_d))
    t0s = {d['values'].get('t0_ns') for d in run.diagnostics if d['name'] == 'trajectory'}
    assert str(T0_NOT_STARTED_NS) not in t0s, t0s  # reported as -1 before the start
    after = time.time_ns()
    logged = {t: [lt for lt, _ in m] for t, m in raw_messages(res.bag).items()}
    for topic in ('/fjr/run_info', '/robot_description', '/reference', '/diagnostics'):
        assert before <= min(logged[topic]) and max(logged[topic]) <= after, topic
    meta = yaml.safe_load((res.bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    start = meta['starting_time']['nanoseconds_since_epoch']
    assert before <= start <= start + meta['duration']['nanoseconds'] <= after, meta


def test_pacing_trace_and_progress_lines_of_a_realtime_run(tmp_path, ros_domain_id, monkeypatch):
    """``FJR_RT_TRACE=file.npz``: the real-time manager writes every column of the trace, one
    row per step, and ``summarise`` reads it; its progress lines are what bench.soak parses
    (``_PROGRESS``), so a change of either breaks this test."""
    from bench.soak import _progress
    from fjr_rt.trace import COLUMNS, TRACE_ENV, summarise

    trace = tmp_path / 'trace.npz'
    monkeypatch.setenv(TRACE_ENV, str(trace))
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=0.5,
        realtime=True,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params={**NO_THRESHOLDS, 'progress_period_s': 0.1},
    )
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    data = np.load(trace)
    assert sorted(data.files) == sorted(COLUMNS)
    rows = {len(data[c]) for c in COLUMNS}
    assert len(rows) == 1, rows
    [n] = rows
    final = [
        d['values']
        for d in read_run(res.bag).diagnostics
        if d['name'] == 'controller_manager' and d['message'].startswith('run complete')
    ]
    assert n == int(final[-1]['steps']) >= 1  # one row per step
    k = data['k']
    assert np.all(np.diff(k) >= 1)  # a row a period, in order
    assert set(np.unique(data['served']).tolist()) <= {0, 1}
    summary = summarise(data, PERIOD_NS)
    assert summary['steps'] == n and summary['period_ns'] == PERIOD_NS
    assert summary['missed_periods'] == int(k[-1] - k[0]) - (n - 1)
    # The progress lines, as bench.soak reads them from the manager's output.
    log = (tmp_path / 'run' / 'logs' / 'controller_manager.log').read_text()
    lines = _progress(log)
    assert lines, log[-2000:]
    for line in lines:
        assert line['served_periods'] + line['missed_periods'] <= line['periods']
        assert line['latency_p99_ms'] >= 0.0 and line['wall_s'] >= 0.0
