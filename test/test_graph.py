"""Real multi-process node graphs (rclpy), bounded by timeouts, no sleeps as synchronisation."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

DURATION = 0.3


@pytest.fixture(scope='module')
def offline(tmp_path_factory):
    out = tmp_path_factory.mktemp('offline')
    simulate(load_scenario('sim1'), out, duration=DURATION)
    return read_run(out / 'bag')


@pytest.fixture(scope='module')
def lockstep(tmp_path_factory, ros_domain_id):
    out = tmp_path_factory.mktemp('graph') / 'run'
    res = run_graph(
        load_scenario('sim1'), out, duration=DURATION, domain_id=ros_domain_id, echo_plant=False
    )
    return res, read_run(res.bag)


def test_lockstep_graph_exits_cleanly(lockstep):
    res, run = lockstep
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    assert set(res.returncodes) == {
        'recorder',
        'joint1_controller',
        'joint2_controller',
        'joint3_controller',
        'trajectory',
        'plant',
    }
    n = round(DURATION / 0.001) + 1
    assert run.t.size == n
    np.testing.assert_array_equal(np.round(run.t * 1e9), np.arange(n) * 1_000_000)
    assert run.voltage.shape == (n, 3)


def test_the_recorded_bag_has_one_time_line(lockstep):
    """Every message is logged on the run's sample time line (the nodes' wall-clock stamped
    /diagnostics and the unstamped /robot_description too): the bag spans the run only."""
    from mcap.reader import make_reader
    import yaml

    res, _ = lockstep
    meta = yaml.safe_load((res.bag / 'metadata.yaml').read_text())
    span = meta['rosbag2_bagfile_information']['duration']['nanoseconds']
    assert span == round(DURATION * 1e9)
    with next(res.bag.glob('*.mcap')).open('rb') as f:
        times = {ch.topic: m.log_time for _, ch, m in make_reader(f).iter_messages()}
    assert {'/diagnostics', '/robot_description'} <= set(times)
    assert max(times.values()) <= round(DURATION * 1e9)


def test_lockstep_graph_equals_offline_simulator(lockstep, offline):
    _, run = lockstep
    assert run.theta.shape == offline.theta.shape
    assert np.max(np.abs(run.theta - offline.theta)) <= 1e-9
    # In fact the same code path gives the same bits.
    np.testing.assert_array_equal(run.theta, offline.theta)
    np.testing.assert_array_equal(run.voltage, offline.voltage)
    np.testing.assert_array_equal(
        run.controller_state['vd_hat'], offline.controller_state['vd_hat']
    )


def test_composed_graph_is_bit_identical(lockstep, tmp_path, ros_domain_id):
    _, separate = lockstep
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=DURATION,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    run = read_run(res.bag)
    np.testing.assert_array_equal(run.theta, separate.theta)
    np.testing.assert_array_equal(run.current, separate.current)
    np.testing.assert_array_equal(run.voltage, separate.voltage)
    np.testing.assert_array_equal(
        run.controller_state['vd_hat'], separate.controller_state['vd_hat']
    )


@pytest.mark.parametrize('composed', [False, True], ids=['six_processes', 'manager'])
def test_live_gain_change_through_set_parameters(tmp_path, ros_domain_id, composed):
    """kp of joint2 is changed on the running controller; the recorded run follows.

    Six processes, or the controller manager (the controller hosted in its process).

    Bounds that hold however the processes are scheduled: the tuner sends the request after
    it saw sample s0, and the plant publishes s0 only after every controller answered
    s0 - 1, so every command before s0 used kp = 500. The controller reports (on
    /diagnostics, so in the bag) the first sample k1 it answered with the new gains; the
    recorded run must be bit-identical to the offline simulator replaying the change at k1.
    The run is long and is stopped (SIGINT) once 100 samples after k1 were seen: no phase
    depends on how fast the machine is.
    """
    import dataclasses
    import os
    import signal

    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState

    from fjr_sim.simulate import simulate_to_bag

    out = tmp_path / 'run'
    # The tuner subscribes to /joint_states, and the plant waits for one subscriber more
    # than the graph has, so step 0 waits until the tuner is discovered (no race).
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    wait = (
        ['--composed', '--manager-set', 'lockstep.min_subscribers=2']
        if composed
        else ['--set', 'plant:lockstep.min_subscribers=5']
    )
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fjr_bringup.cli',
            'run',
            'sim1',
            '--duration',
            '600',
            '--out',
            str(out),
            '--domain-id',
            str(ros_domain_id),
            '--quiet',
            *wait,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node('gain_tuner')
    seen = {'stamp': -1, 'k1': -1}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == 'joint2_controller':
                for kv in st.values:
                    if kv.key == 'gains_changed_at_stamp_ns' and int(kv.value) >= 0:
                        seen['k1'] = int(kv.value) // 1_000_000

    def spin_until(cond, what: str) -> None:
        deadline = time.monotonic() + 120
        while not cond():
            assert time.monotonic() < deadline and proc.poll() is None, what
            rclpy.spin_once(node, timeout_sec=0.1)

    try:
        node.create_subscription(
            JointState,
            '/joint_states',
            lambda m: seen.__setitem__(
                'stamp', m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            ),
            100,
        )
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
        spin_until(lambda: seen['stamp'] >= 100_000_000, 'graph did not reach t = 0.1 s')
        client = AsyncParameterClient(node, 'joint2_controller')
        assert client.wait_for_services(timeout_sec=30)
        s0 = seen['stamp'] // 1_000_000  # step index of the last sample seen
        future = client.set_parameters([Parameter('kp', value=2000.0)])
        rclpy.spin_until_future_complete(node, future, timeout_sec=30)
        assert future.result() is not None and future.result().results[0].successful
        bad = client.set_parameters([Parameter('kp', value=-1.0)])
        rclpy.spin_until_future_complete(node, bad, timeout_sec=30)
        rejected = bad.result().results[0]
        assert not rejected.successful and 'kp' in rejected.reason
        spin_until(lambda: seen['k1'] >= 0, 'the controller never reported the change')
        spin_until(
            lambda: seen['stamp'] // 1_000_000 > seen['k1'] + 100,
            'the graph did not go on after the change',
        )
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=120)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 2 and 'interrupted' in text, text
    k1 = seen['k1']
    assert k1 >= s0, (k1, s0)  # nothing changed before the request was sent
    run = read_run(out / 'bag')
    assert run.t.size > k1 + 100
    duration = (run.t.size - 1) * 0.001
    scenario = load_scenario('sim1')

    def change_at_k1(k: int, laws: list) -> None:
        if k == k1:
            laws[1].params = dataclasses.replace(laws[1].params, kp=2000.0)

    simulate_to_bag(scenario, tmp_path / 'base', duration)
    simulate_to_bag(scenario, tmp_path / 'replay', duration, before_step=change_at_k1)
    ref, rep = read_run(tmp_path / 'base'), read_run(tmp_path / 'replay')
    # The run was cut by SIGINT: the recorder may hold only some joints' commands of the
    # last sample (lockstep: all commands of sample k precede sample k + 1), so that row,
    # zero-order held for the others, is left out.
    n = run.voltage.shape[0] - 1
    changed = np.flatnonzero(run.voltage[:n, 1] != ref.voltage[:n, 1])
    assert changed.size and changed[0] >= k1, 'the gain change had no (or an early) effect'
    np.testing.assert_array_equal(run.voltage[:n], rep.voltage[:n])
    np.testing.assert_array_equal(run.theta, rep.theta[: run.theta.shape[0]])


@pytest.mark.graph  # a controller node process (on the session's domain)
@pytest.mark.parametrize(
    'name, value',
    [('kp', -5.0), ('u_max_v', 0.0), ('beta', 0.0), ('kb_hat_v_s_per_rad', -0.1), ('kd', 'fast')],
)
def test_bad_gain_at_startup_exits_nonzero_naming_it(tmp_path, name, value):
    from fjr_sim.scenario import load_scenario, write_params_file

    params = load_scenario('sim1', [f'joint1_controller:{name}={value}']).node_params_for_graph()
    pfile = write_params_file(params, tmp_path / 'bad.yaml')
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'fjr_controller.node',
            '--ros-args',
            '--params-file',
            str(pfile),
            '-r',
            '__node:=joint1_controller',
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert name in proc.stderr


def test_realtime_graph_reports_timing(tmp_path, ros_domain_id):
    from fjr_rt.thresholds import THRESHOLDS_OFF

    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=1.0,
        realtime=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params=THRESHOLDS_OFF,  # the plant's: a loaded machine must not fail it
    )
    run = read_run(res.bag)
    stats = [
        d['values']
        for d in run.diagnostics
        if d['name'] == 'plant' and 'served_periods' in d['values']
    ]
    assert stats, 'no timing statistics recorded on /diagnostics'
    # however loaded the machine (a late tick publishes one sample for the periods it
    # missed): the bag holds a sample of every step but the missed ones
    final = [d['values'] for d in run.diagnostics if d['name'] == 'plant'][-1]
    steps, missed = int(final['step']), int(final['missed_steps'])
    assert steps == 1000 and run.t.size >= 2, (steps, run.t.size)
    assert abs((run.t.size - 1) + missed - steps) <= 2, (run.t.size, missed, steps)
    assert all(float(s['missed_steps']) >= 0 for s in stats)
    # The command latency is there once a command came (a loaded machine may keep the
    # controllers from answering in so short a run: then there is nothing to time).
    if int(stats[-1]['served_periods']) > 0:
        assert any('latency_p99_ms' in s for s in stats), stats[-1]
    assert np.all(np.isfinite(run.theta))


@pytest.mark.parametrize(
    'module, param',
    [
        ('fjr_plant.node', 'lockstep.command_timeout_s'),
        ('fjr_controller.node', 'kb_hat_v_s_per_rad'),
        ('fjr_controller.trajectory_node', 'omega_rad_per_s'),
        ('fjr_record.recorder', 'bag_path'),
    ],
)
def test_every_node_has_help(module, param):
    proc = subprocess.run(
        [sys.executable, '-m', module, '--help'], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith('usage:') and param in proc.stdout


@pytest.mark.graph  # node processes (on the session's domain)
@pytest.mark.parametrize(
    'module, node, drop, match',
    [
        ('fjr_plant.node', 'plant', 'motor.inductance_h', "'motor.inductance_h' is required"),
        (
            'fjr_controller.trajectory_node',
            'trajectory',
            'joint_names',
            "'joint_names' is required",
        ),
        ('fjr_record.recorder', 'recorder', 'bag_path', "'bag_path' is required"),
    ],
)
def test_missing_parameter_at_startup_exits_2_naming_it(tmp_path, module, node, drop, match):
    from fjr_sim.scenario import load_scenario, write_params_file

    params = load_scenario('sim1').node_params_for_graph()
    params['recorder'] = {
        'joint_names': ['joint1', 'joint2', 'joint3'],
        'bag_path': str(tmp_path / 'bag'),
    }
    del params[node][drop]
    if drop in params.get('/**', {}):
        del params['/**'][drop]
    pfile = write_params_file(params, tmp_path / 'missing.yaml')
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            module,
            '--ros-args',
            '--params-file',
            str(pfile),
            '-r',
            f'__node:={node}',
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert match in proc.stderr, proc.stderr


def test_docs_parameter_tables_are_generated_from_the_specs():
    from pathlib import Path

    from fjr_manager.node_params import MANAGER_SPECS
    from fjr_msgs_py.controller_params import CONTROLLER_SPECS
    from fjr_msgs_py.trajectory_params import TRAJECTORY_SPECS
    from fjr_params.spec import spec_table
    from fjr_record.recorder_params import RECORDER_SPECS
    from fjr_robot.node_params import PLANT_SPECS

    docs = Path(__file__).resolve().parents[1] / 'docs'
    readme = (docs / 'nodes.md').read_text()
    for specs in (PLANT_SPECS, CONTROLLER_SPECS, TRAJECTORY_SPECS, RECORDER_SPECS):
        assert spec_table(specs) in readme
    assert spec_table(MANAGER_SPECS) in (docs / 'manager.md').read_text()
