"""examples/udp_motor_board.py: a user hardware class over a UDP socket, through the manager."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from conftest import stop_process
import numpy as np
import pytest

from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = 'examples.udp_motor_board:UdpMotorBoard'


@pytest.fixture
def board(request):
    """The emulator process (mode from the test's parameter) and its port."""
    mode, model = getattr(request, 'param', ('lockstep', 'full'))
    proc = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / 'examples' / 'udp_motor_board.py'),
            '--port',
            '0',
            '--mode',
            mode,
            '--model',
            model,
        ],
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    line = proc.stdout.readline()  # blocks until the board is bound (or exited)
    assert line.startswith('listening on 127.0.0.1:'), line
    yield int(line.rsplit(':', 1)[1])
    stop_process(proc)


def test_the_udp_board_through_the_manager_in_lockstep_is_fjr_simulate(
    board, tmp_path, ros_domain_id
):
    sc = load_scenario('sim1')
    res = run_graph(
        sc,
        tmp_path / 'run',
        duration=0.2,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params={'hardware.plugin': PLUGIN, 'hardware.params.port': board},
    )
    graph, offline = read_run(res.bag), read_run(simulate(sc, tmp_path / 'off', 0.2).bag)
    for field in ('theta', 'theta_m', 'current', 'voltage'):
        np.testing.assert_array_equal(getattr(graph, field), getattr(offline, field))


@pytest.mark.parametrize('board', [('realtime', 'full')], indirect=True)
def test_the_udp_board_through_the_manager_in_real_time(board, tmp_path, ros_domain_id):
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=0.5,
        realtime=True,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params={
            'hardware.plugin': PLUGIN,
            'hardware.params.port': board,
            'hardware.params.deadline_s': 10.0,  # a loaded machine may stall the board > 1 s
            **NO_THRESHOLDS,
        },
    )
    assert res.returncodes['controller_manager'] == 0
    run = read_run(res.bag)
    [final] = [
        d
        for d in run.diagnostics
        if d['name'] == 'controller_manager' and d['message'].startswith('run complete')
    ]
    assert final['values']['hardware'] == PLUGIN and final['values']['fault'] == '-'
    assert int(final['values']['served_periods']) > 0
    assert np.all(np.isfinite(run.theta)) and np.any(run.voltage != 0)


@pytest.mark.parametrize('board', [('lockstep', 'toy')], indirect=True)
def test_the_toy_board_echoes_a_motor_that_turns(board, tmp_path, ros_domain_id):
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'run',
        duration=0.1,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params={'hardware.plugin': PLUGIN, 'hardware.params.port': board},
    )
    run = read_run(res.bag)
    assert run.t.size == 101 and np.any(run.theta_m_dot != 0)


def test_no_board_is_a_clear_configuration_error(ros_domain_id):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    cm = 'controller_manager:'
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'fjr_manager.node',
            '--ros-args',
            '-p',
            f'{cm}hardware.plugin:={PLUGIN}',
            '-p',
            f'{cm}hardware.params.port:={port}',
            '-p',
            f'{cm}hardware.params.deadline_s:=0.2',
            '-p',
            f'{cm}joint_names:=[joint1]',
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id)),
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert 'on_configure failed: UdpMotorBoard' in proc.stderr, proc.stderr
