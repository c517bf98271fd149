"""End to end: the controller manager with ``fjr/TopicBridge`` drives examples/hardware_driver.py.

Three processes started by hand, as a user with a robot would: the trajectory node, the
controller manager (``hardware.plugin: fjr/TopicBridge``, its controllers hosted) and the
example driver, which waits for the bridge's subscription (and, in real time, the trajectory
node's) before its sample 0. Nothing is timed: each process ends by itself, bounded.
"""

from __future__ import annotations

import json
from pathlib import Path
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


@pytest.mark.graph
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_manager_with_topic_bridge_drives_the_example_driver(tmp_path, ros_domain_id, mode):
    # Real time: the manager's run is shorter than the driver's, so it ends before the
    # driver falls silent (which would be a fault: a silent driver).
    # (the driver's clock starts when it sees the bridge, before the manager has loaded its
    # controllers and stepped: a loaded machine may take seconds there)
    manager_s, driver_s = (0.3, 0.3) if mode == 'lockstep' else (0.3, 20.0)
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
        driver = subprocess.run(
            [
                sys.executable,
                str(DRIVER),
                '--mode',
                mode,
                '--duration',
                str(driver_s),
                '--wait-for',
                wait_for,
            ],
            capture_output=True,
            text=True,
            timeout=WAIT_S,
        )
        manager_code = procs['manager'].wait(WAIT_S)
    finally:
        for p in procs.values():
            stop_process(p)
        logs = {n: p.stdout.read() if p.stdout else '' for n, p in procs.items()}
    assert driver.returncode == 0, driver.stdout + driver.stderr + logs['manager']
    assert manager_code == 0, logs['manager']
    summary = json.loads(driver.stdout.strip().splitlines()[-1])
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
