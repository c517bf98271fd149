"""End to end: the controller manager with ``fjr/TopicBridge`` drives examples/hardware_driver.py.

Three processes started by hand, as a user with a robot would: the trajectory node, the
controller manager (``hardware.plugin: fjr/TopicBridge``, its controllers hosted) and the
example driver, which waits for the bridge's subscription (and, in real time, the trajectory
node's) before its sample 0. Nothing is timed: each process ends by itself, bounded (in real
time the driver is stopped once the manager is done).
"""

from __future__ import annotations

import json
from pathlib import Path
import signal
import subprocess
import sys

from conftest import stop_process
import numpy as np
import pytest

from bench.topic_bridge_bench import manager_params

DRIVER = Path(__file__).resolve().parents[1] / 'examples' / 'hardware_driver.py'
JOINTS = ['joint1', 'joint2', 'joint3']
WAIT_S = 150.0


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _stopped(procs: dict[str, subprocess.Popen]) -> dict[str, str]:
    """Stop the processes still running; their logs by name."""
    for p in procs.values():
        stop_process(p)
    return {n: p.stdout.read() if p.stdout else '' for n, p in procs.items()}


def _drive(
    argv: list[str], mode: str, manager: subprocess.Popen
) -> tuple[subprocess.CompletedProcess, int]:
    """The example driver against ``manager``: (the driver's result, the manager's exit code).

    Lockstep: the driver runs its duration and ends by itself. Real time: it runs until the
    manager's run is over (its ``--duration`` is a bound it never reaches), then SIGINT ends
    it with its summary: a driver that ran a fixed time fell silent before a manager that a
    loaded machine started slowly was done (a silent driver: exit 7).
    """
    cmd = [sys.executable, str(DRIVER), *argv]
    if mode == 'lockstep':
        driver = subprocess.run(cmd, capture_output=True, text=True, timeout=WAIT_S)
        return driver, manager.wait(WAIT_S)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        code = manager.wait(WAIT_S)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err), code


def _summary(driver: subprocess.CompletedProcess, manager_code: int, logs: dict) -> dict:
    """The example driver's JSON summary, once it and the manager ended with 0."""
    assert driver.returncode == 0, driver.stdout + driver.stderr + logs['manager']
    assert manager_code == 0, logs['manager']
    return json.loads(driver.stdout.strip().splitlines()[-1])


@pytest.mark.graph
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_manager_with_topic_bridge_drives_the_example_driver(tmp_path, ros_domain_id, mode):
    # Real time: the driver runs until the manager's run is over (_drive).
    manager_s, driver_s = (0.3, 0.3) if mode == 'lockstep' else (0.3, 600.0)
    pfile = manager_params(
        tmp_path,
        mode,
        manager_s,
        **{
            # a loaded machine may starve the driver for a while; and no SCHED_FIFO busy loop on
            # a CPU the driver and the other jobs need
            'hardware.params.realtime.sample_timeout_s': 5.0,
            'realtime.priority': 0,
            'realtime.pin_cpu': False,
        },
    )
    procs = {
        'trajectory': _start(
            ['-m', 'fjr_controller.trajectory_node', '--ros-args', '--params-file', str(pfile)]
        ),
        'manager': _start(['-m', 'fjr_manager.node', '--ros-args', '--params-file', str(pfile)]),
    }
    try:
        wait_for = 'topic_bridge' + (',trajectory' if mode == 'realtime' else '')
        driver, manager_code = _drive(
            ['--mode', mode, '--duration', str(driver_s), '--wait-for', wait_for],
            mode,
            procs['manager'],
        )
    finally:
        logs = _stopped(procs)
    summary = _summary(driver, manager_code, logs)
    assert summary['unknown_stamps'] == 0, summary  # every command answers a sample stamp
    assert summary['reference_t0_ns'] == summary['t0_ns'], summary  # t_0 = sample 0
    if mode == 'lockstep':
        steps = round(manager_s / 0.001) + 1
        assert summary['stamps_answered_by_all'] == steps, summary
        assert summary['received'] == {j: steps for j in JOINTS}, summary
    else:
        assert all(0 < n <= summary['published'] for n in summary['received'].values()), summary


@pytest.mark.parametrize('realtime', [False, True])
def test_the_plant_as_driver_runs_until_the_manager_is_done(tmp_path, realtime):
    """Real time: the plant node as the TopicBridge's driver has no end of its own (the
    manager's run starts at the first sample it reads, seconds after the driver's sample 0
    on a loaded machine: a driver with a duration fell silent first, exit 7); the graph
    waits for the manager only, then stops it. Lockstep: both run the duration."""
    import yaml

    from fjr_bringup.graph import plan_graph
    from fjr_sim.scenario import load_scenario

    plan = plan_graph(
        load_scenario('sim1'),
        tmp_path,
        0.3,
        realtime,
        composed=True,
        manager_params={'hardware.plugin': 'fjr/TopicBridge'},
    )
    params = yaml.safe_load((tmp_path / 'params.yaml').read_text())
    plant = params['plant']['ros__parameters']['duration_s']
    manager = params['controller_manager']['ros__parameters']['duration_s']
    assert 'plant' in [n.name for n in plan.nodes] and manager == 0.3
    if realtime:
        assert plant == 0.0 and plan.expect_self_exit == ('controller_manager',)
    else:
        assert plant == 0.3 and 'plant' in plan.expect_self_exit


@pytest.mark.graph
@pytest.mark.parametrize('realtime', [False, True])
def test_fjr_run_composed_with_the_topic_bridge_drives_the_plant_node(
    tmp_path, ros_domain_id, realtime
):
    """``fjr run sim1 --composed --hardware fjr/TopicBridge``: the plant node is the driver.

    Lockstep: bit for bit ``fjr simulate``. Real time: the run ends by itself, every command
    answers a sample the driver published, and the manager's periods were answered.
    """
    from bench.manager_bench import NO_THRESHOLDS
    from fjr_bag.bag_read import read_run
    from fjr_bringup.graph import run_graph
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    sc = load_scenario('sim1')
    duration = 0.3
    manager = {
        'hardware.plugin': 'fjr/TopicBridge',
        **NO_THRESHOLDS,
        # no SCHED_FIFO busy loop on the CPUs the other jobs of a test run need
        'realtime.priority': 0,
        'realtime.pin_cpu': False,
        # the driver (the plant node, normal scheduling) may pause > 0.1 s on a loaded
        # machine; a dead one still fails the run, later
        'hardware.params.realtime.sample_timeout_s': 5.0,
    }
    res = run_graph(
        sc,
        tmp_path / 'run',
        duration,
        realtime=realtime,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params=manager,
    )
    assert res.returncodes['controller_manager'] == 0 and res.returncodes['plant'] == 0
    run = read_run(res.bag)
    reports = [d for d in run.diagnostics if d['name'] == 'controller_manager']
    final = reports[-1]
    assert final['message'].startswith('run complete'), final
    assert final['values']['hardware'] == 'fjr/TopicBridge'
    if not realtime:
        offline = read_run(simulate(sc, tmp_path / 'offline', duration).bag)
        for field in ('t', 'theta', 'theta_m', 'current', 'voltage', 't_cmd'):
            np.testing.assert_array_equal(getattr(run, field), getattr(offline, field))
        return
    assert int(final['values']['served_periods']) > 0, final
    assert run.t_cmd.size > 0 and np.isin(run.t_cmd, run.t).all()  # each answers a sample


#: The bridge's combined command topic (hardware parameter ``joint_commands_topic``).
COMBINED = '/joint_commands'


def test_fjr_run_refuses_a_combined_command_topic_for_the_plant_node(tmp_path):
    """fjr's plant node, the driver of ``fjr run --composed --hardware fjr/TopicBridge``,
    reads per-joint commands only: refused at planning, naming the alternative."""
    from fjr_bringup.graph import plan_graph
    from fjr_msgs_py.errors import FjrError
    from fjr_sim.scenario import load_scenario

    manager = {
        'hardware.plugin': 'fjr/TopicBridge',
        'hardware.params.joint_commands_topic': COMBINED,
    }
    with pytest.raises(FjrError, match='per-joint .*examples/hardware_driver.py'):
        plan_graph(load_scenario('sim1'), tmp_path, 0.3, False, True, manager)
    assert not (tmp_path / 'params.yaml').exists()


def _recorded_graph(tmp_path: Path, mode: str, commands: str) -> tuple[dict, object]:
    """Trajectory, manager (TopicBridge), recorder and the example driver, started by hand.

    ``commands``: the bridge's ``joint_commands_topic`` and the driver's option ('' = per
    joint). Returns the driver's summary and the bag read. Lockstep: every process ends by
    itself; real time: the manager and the driver do, the recorder is stopped after them.
    """
    import yaml

    from fjr_bag.bag_read import read_run
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import run_info

    manager_s, driver_s = (0.3, 0.3) if mode == 'lockstep' else (0.3, 600.0)  # _drive
    tmp_path.mkdir(parents=True, exist_ok=True)
    info = tmp_path / 'run_info.json'
    info.write_text(json.dumps(run_info(load_scenario('sim1'), mode, manager_s)))
    pfile = manager_params(
        tmp_path,
        mode,
        manager_s,
        **{
            'hardware.params.joint_commands_topic': commands,
            'hardware.params.realtime.sample_timeout_s': 5.0,
            # the recorder takes the per-joint commands the hosted controllers publish
            'lockstep.min_command_subscribers': 1,
            'realtime.priority': 0,
            'realtime.pin_cpu': False,
        },
    )
    params = yaml.safe_load(pfile.read_text())
    params['recorder'] = {
        'ros__parameters': {
            'bag_path': str(tmp_path / 'bag'),
            'joint_names': JOINTS,
            'run_info_file': str(info),
            'stop_after_stamp_ns': round(manager_s * 1e9) if mode == 'lockstep' else 0,
            'expected_publishers.states': 'plant',
            # combined: only the hosted controllers publish per-joint commands
            'expected_publishers.commands': (
                '{joint}_controller' if commands else 'topic_bridge,{joint}_controller'
            ),
        }
    }
    pfile.write_text(yaml.safe_dump(params))
    args = ['--ros-args', '--params-file', str(pfile)]
    procs = {
        'recorder': _start(['-m', 'fjr_record.recorder', *args]),
        'trajectory': _start(['-m', 'fjr_controller.trajectory_node', *args]),
        'manager': _start(['-m', 'fjr_manager.node', *args]),
    }
    try:
        wait_for = 'topic_bridge,recorder' + (',trajectory' if mode == 'realtime' else '')
        driver, manager_code = _drive(
            ['--mode', mode, '--duration', str(driver_s), '--wait-for', wait_for]
            + (['--joint-commands-topic', commands] if commands else []),
            mode,
            procs['manager'],
        )
        if mode == 'lockstep':
            procs['recorder'].wait(WAIT_S)
    finally:
        logs = _stopped(procs)
    summary = _summary(driver, manager_code, logs)
    assert procs['recorder'].returncode == 0, logs['recorder']
    return summary, read_run(tmp_path / 'bag')


@pytest.mark.graph
def test_combined_commands_record_the_same_per_joint_commands_as_per_joint_mode(
    tmp_path, ros_domain_id
):
    """Lockstep: with ``joint_commands_topic`` the driver gets one message per answer, and
    the bag's per-joint commands (the hosted controllers') are those of per-joint mode, bit
    for bit, as are the samples."""
    runs = {
        c: _recorded_graph(tmp_path / (c.strip('/') or 'per_joint'), 'lockstep', c)
        for c in ('', COMBINED)
    }
    steps = round(0.3 / 0.001) + 1
    for commands, (summary, run) in runs.items():
        assert summary['commands'] == (commands or 'per joint')
        assert summary['received'] == {j: steps for j in JOINTS}, summary
        assert run.t_cmd.size == steps
    (_, a), (_, b) = runs.values()
    for field in ('t', 'theta', 'theta_m', 'current', 'voltage', 't_cmd'):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


@pytest.mark.graph
def test_combined_commands_in_real_time_answer_and_are_recorded_per_joint(tmp_path, ros_domain_id):
    summary, run = _recorded_graph(tmp_path, 'realtime', COMBINED)
    assert summary['commands'] == COMBINED and summary['unknown_stamps'] == 0, summary
    assert all(0 < n <= summary['published'] for n in summary['received'].values()), summary
    # the bag has per-joint commands, each answering a recorded sample
    assert run.t_cmd.size > 0 and np.isin(run.t_cmd, run.t).all()
    assert np.all(np.isfinite(run.voltage))
