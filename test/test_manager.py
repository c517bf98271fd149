"""The controller manager node and ``fjr run --composed`` with each kind of hardware."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from fjr_bag.bag_read import raw_messages, read_run
from fjr_bag.bag_write import loop_topics
from fjr_bringup.graph import manager_params_of, run_graph
from fjr_msgs_py.contract import REFERENCE, ROBOT_DESCRIPTION
from fjr_msgs_py.errors import FjrError
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

DURATION = 0.2


def _manager_reports(bag):
    return [
        (d['level'], d['message'], d['values'])
        for d in read_run(bag).diagnostics
        if d['name'] == 'controller_manager'
    ]


@pytest.mark.parametrize('compiled', [True, False], ids=['compiled_blocks', 'step_by_step'])
def test_lockstep_manager_with_simplant_is_fjr_simulate_bit_for_bit(
    tmp_path, ros_domain_id, compiled, monkeypatch
):
    """Both paths of the manager's lockstep steps give simulate's bag (manager_blocks)."""
    from fjr_sim import aot

    if compiled and aot.find() is None:
        pytest.skip('the ahead-of-time loop is not built (python -m fjr_bringup.warm)')
    if not compiled:
        monkeypatch.setenv(aot.ENV, '0')  # the manager's process gets no compiled loop
    sc = load_scenario('sim1')
    res = run_graph(
        sc,
        tmp_path / 'run',
        duration=DURATION,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    assert res.returncodes == {'controller_manager': 0}
    graph = read_run(res.bag)
    offline_bag = simulate(sc, tmp_path / 'offline', DURATION).bag
    offline = read_run(offline_bag)
    for field in ('theta', 'theta_m', 'current', 'voltage'):
        np.testing.assert_array_equal(getattr(graph, field), getattr(offline, field))
    # Recorded at the source: every message of the loop's topics (and the reference, the
    # arm's description) is the offline simulator's, byte for byte, at the same log time.
    ours, theirs = raw_messages(res.bag), raw_messages(offline_bag)
    same = [*loop_topics(sc.joint_names), REFERENCE, ROBOT_DESCRIPTION]
    assert set(same) <= set(theirs) and all(len(theirs[t]) for t in same)
    for topic in same:
        assert ours[topic] == theirs[topic], topic
    level, message, values = _manager_reports(res.bag)[-1]
    assert level == 0 and message.startswith('run complete') and '0 V on every motor' in message
    assert values['hardware'] == 'fjr/SimPlant' and int(values['steps']) == 201
    # the compiled path ran every step (no live tool listens, nothing failed)
    assert int(values['compiled_steps']) == (201 if compiled else 0)


def test_a_divergence_inside_a_compiled_block_ends_the_run_as_step_by_step(
    tmp_path, ros_domain_id, monkeypatch
):
    """Joint 1 crosses a 0.05 rad bound at step 549, inside a block: the block is undone and
    its steps are run one by one, which stop at the very step with the very error."""
    from fjr_sim import aot

    if aot.find() is None:
        pytest.skip('the ahead-of-time loop is not built (python -m fjr_bringup.warm)')
    sc = load_scenario('sim1', ['plant:limits.theta_rad=0.05'])
    bags, finals = {}, {}
    for path in ('compiled', 'step_by_step'):
        if path == 'step_by_step':
            monkeypatch.setenv(aot.ENV, '0')
        with pytest.raises(FjrError, match='controller_manager exited with code 3'):
            run_graph(
                sc,
                tmp_path / path,
                duration=1.0,
                composed=True,
                domain_id=ros_domain_id,
                echo_plant=False,
            )
        bags[path] = raw_messages(tmp_path / path / 'bag')
        level, message, values = _manager_reports(tmp_path / path / 'bag')[-1]
        finals[path] = (level, message, values['steps'])
    assert 'theta_rad of joint1' in finals['compiled'][1]
    assert finals['compiled'] == finals['step_by_step']
    for topic in loop_topics(sc.joint_names):
        assert bags['compiled'][topic] == bags['step_by_step'][topic], topic
    assert len(bags['compiled']['/joint_states']) == 549


def test_mock_hardware_round_trips_the_commands(tmp_path, ros_domain_id):
    """fjr/Mock: the current of sample k+1 is the voltage written at step k (1 A per V)."""
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=DURATION,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params=manager_params_of('fjr/Mock', []),
    )
    run = read_run(res.bag)
    assert run.t.size == 201 and np.any(run.voltage != 0)
    np.testing.assert_array_equal(run.current[1:], run.voltage[:-1])
    np.testing.assert_array_equal(run.theta_dot[1:], run.voltage[:-1])
    assert _manager_reports(res.bag)[-1][2]['hardware'] == 'fjr/Mock'


@pytest.mark.parametrize(
    'fault,said',
    [('read_error_at', 'hardware read failed'), ('nan_at', 'non-finite or bad sample')],
)
def test_a_hardware_fault_stops_the_run_at_0_v_and_says_so(tmp_path, ros_domain_id, fault, said):
    params = manager_params_of('fjr/Mock', [f'hardware.params.fault.{fault}=50'])
    with pytest.raises(FjrError, match='controller_manager exited with code 7'):
        run_graph(
            load_scenario('sim1'),
            tmp_path / 'run',
            duration=DURATION,
            composed=True,
            domain_id=ros_domain_id,
            echo_plant=False,
            manager_params=params,
        )
    errors = [m for level, m, _ in _manager_reports(tmp_path / 'run' / 'bag') if level == 2]
    assert any(said in m and '0 V' in m for m in errors), errors


def _manager(args, ros_domain_id, timeout=120):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    return subprocess.run(
        [sys.executable, '-m', 'fjr_manager.node', '--ros-args', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def test_a_lockstep_manager_without_a_trajectory_node_says_so(ros_domain_id, tmp_path):
    """No silent stall: no reference within the timeout is an error naming the cause.

    ``ros2 run fjr controller_manager`` with the scenario's params file (the hosted
    controllers' gains) and its own parameters qualified by its node name.
    """
    from fjr_sim.scenario import write_params_file

    pfile = write_params_file(load_scenario('sim1').node_params_for_graph(), tmp_path / 'p.yaml')
    cm = 'controller_manager:'
    proc = _manager(
        [
            '--params-file',
            str(pfile),
            '-p',
            f'{cm}hardware.plugin:=fjr/Mock',
            '-p',
            f'{cm}joint_names:=[joint1, joint2, joint3]',
            '-p',
            f'{cm}duration_s:=0.01',
            '-p',
            f'{cm}lockstep.reference_timeout_s:=0.2',
        ],
        ros_domain_id,
    )
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert 'no reference for joint1, joint2, joint3 at step 0' in proc.stderr
    assert 'is the trajectory node running?' in proc.stderr


@pytest.mark.parametrize(
    'plugin,said',
    [
        ('fjr/Nope', "unknown hardware plugin 'fjr/Nope'"),
        ('os:path', 'is not a subclass of fjr_hardware.interface.HardwareInterface'),
        ('no_such.module:Hw', "cannot import module 'no_such.module'"),
    ],
)
def test_the_manager_refuses_a_bad_plugin_clearly(ros_domain_id, plugin, said):
    proc = _manager(['-p', f'hardware.plugin:={plugin}', '-p', 'joint_names:=[a]'], ros_domain_id)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert said in proc.stderr, proc.stderr


def test_the_manager_refuses_an_unknown_parameter(ros_domain_id):
    proc = _manager(
        [
            '-p',
            'hardware.plugin:=fjr/Mock',
            '-p',
            'joint_names:=[a]',
            '-p',
            'no_such_parameter:=1',
        ],
        ros_domain_id,
    )
    assert proc.returncode == 2 and 'no_such_parameter' in proc.stderr, proc.stderr


def test_manager_set_refuses_an_unknown_name():
    with pytest.raises(FjrError, match="no parameter 'nope'"):
        manager_params_of(None, ['nope=1'])
    assert manager_params_of('fjr/Mock', ['hardware.params.amps_per_volt=2']) == {
        'hardware.plugin': 'fjr/Mock',
        'hardware.params.amps_per_volt': 2,
    }


def test_hardware_options_need_the_manager(tmp_path):
    from fjr_bringup.graph import run_and_report

    with pytest.raises(FjrError, match='need --composed'):
        run_and_report(
            'sim1', out=tmp_path / 'run', manager_params={'hardware.plugin': 'fjr/Mock'}
        )


def test_fjr_run_no_report_writes_the_bag_only(tmp_path, ros_domain_id, capsys):
    """``fjr run --no-report``: the bag, closed, and no metrics; the line says how to report."""
    from fjr_bringup.cli import main

    out = tmp_path / 'run'
    code = main(
        ['run', 'sim1', '--composed', '--duration', '0.2', '--no-report', '--quiet']
        + ['--out', str(out), '--domain-id', str(ros_domain_id)]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert not (out / 'metrics.json').exists()
    assert f'(not read back: fjr report {out / "bag"})' in printed
    assert '## Metrics' not in printed
    assert read_run(out / 'bag').t[-1] == pytest.approx(0.2)


def test_fjr_run_no_report_refuses_a_report_dir(tmp_path, capsys):
    from fjr_bringup.cli import main
    from fjr_msgs_py.exit_codes import ExitCode

    out = tmp_path / 'run'
    code = main(
        ['run', 'sim1', '--no-report', '--report-dir', str(tmp_path / 'r'), '--out', str(out)]
    )
    assert code == ExitCode.USAGE
    assert '--no-report and --report-dir exclude each other' in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / 'r').exists()  # refused before anything ran
