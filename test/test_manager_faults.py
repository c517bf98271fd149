"""Hardware and controller faults, and the emergency stop, through the controller manager.

Faults injected by fjr/Faulty around fjr/Mock in composed runs; each checks the exit code,
the ERROR on /diagnostics naming the fault and its joints, and that the bag holds every
step up to the fault. The emergency stop: a real-time run, the service called mid-run, 0 V
checked on the recorded commands (what the manager wrote), never by time.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fjr_bag.bag_read import read_run
from fjr_bringup.graph import manager_params_of, run_graph
from fjr_msgs_py.errors import FjrError
from fjr_sim.scenario import load_scenario

DURATION = 0.2
AT = 50
#: Wall bound [s] on start-up and on each awaited event (a loaded machine).
WAIT_S = 120.0
#: What the manager's clock may drift from this process's system clock in a test run [ns].
CLOCK_MARGIN_NS = 50_000_000


def _reports(bag):
    return [
        (d['level'], d['message'], d['values'])
        for d in read_run(bag).diagnostics
        if d['name'] == 'controller_manager'
    ]


def _faulty_run(tmp_path, ros_domain_id, sets, code):
    params = manager_params_of('fjr/Faulty', ['hardware.params.faulty.plugin=fjr/Mock', *sets])
    with pytest.raises(FjrError, match=f'controller_manager exited with code {code}'):
        run_graph(
            load_scenario('sim1'),
            tmp_path / 'run',
            duration=DURATION,
            composed=True,
            domain_id=ros_domain_id,
            echo_plant=False,
            manager_params=params,
        )
    return tmp_path / 'run' / 'bag'


@pytest.mark.parametrize(
    'sets,kind,joints,said',
    [
        (
            ['hardware.params.fault.read_error_at=50'],
            'read_error',
            'joint1,joint2,joint3',
            'injected read error',
        ),
        (
            ['hardware.params.fault.write_error_at=50'],
            'write_error',
            'joint1,joint2,joint3',
            'injected write error',
        ),
        (
            ['hardware.params.fault.nan_at=50', 'hardware.params.fault.joint=joint2'],
            'non_finite',
            'joint2',
            'non-finite',
        ),
        (
            ['hardware.params.fault.past_at=50'],
            'past_sample',
            'joint1,joint2,joint3',
            'sample from the past',
        ),
        (
            [
                'hardware.params.fault.frozen_at=46',
                'hardware.params.fault.joint=joint3',
                'fault_detection.frozen_periods=4',
            ],
            'frozen',
            'joint3',
            'frozen sample',
        ),
    ],
)
def test_a_hardware_fault_ends_the_run_with_exit_7_naming_it(
    tmp_path, ros_domain_id, sets, kind, joints, said
):
    bag = _faulty_run(tmp_path, ros_domain_id, sets, 7)
    level, message, values = _reports(bag)[-1]
    assert level == 2 and said in message and '0 V on every motor' in message, message
    assert values['fault_kind'] == kind and values['fault_joints'] == joints
    run = read_run(bag)
    # everything up to the fault: the AT samples and commands before it (write k = AT fails
    # after its commands were computed but before they were published)
    assert run.t.size == AT and np.all(np.isfinite(run.voltage))
    np.testing.assert_array_equal(run.current[1:40], run.voltage[:39])  # the echo, unfaulted


def test_on_fault_hold_keeps_0_v_and_waits_until_stopped(tmp_path, ros_domain_id):
    """on_fault = hold: the manager reports, holds and waits; SIGINT ends it with exit 7."""
    from fjr_sim.scenario import write_params_file

    pfile = write_params_file(load_scenario('sim1').node_params_for_graph(), tmp_path / 'p.yaml')
    cm = 'controller_manager:'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fjr_manager.node',
            '--ros-args',
            '--params-file',
            str(pfile),
            '-p',
            f'{cm}hardware.plugin:=fjr/Faulty',
            '-p',
            f'{cm}on_fault:=hold',
            '-p',
            f'{cm}hardware.params.faulty.plugin:=fjr/Mock',
            '-p',
            f'{cm}hardware.params.fault.read_error_at:=0',
            '-p',
            f'{cm}joint_names:=[joint1, joint2, joint3]',
            '-p',
            f'{cm}duration_s:=0.01',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines = []
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if 'holding (on_fault = hold)' in line or not line:
                break
        assert 'injected read error' in lines[-1], ''.join(lines)
        assert proc.poll() is None  # waits (the 0.01 s duration long past in lockstep time)
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=WAIT_S)[0]
    finally:
        proc.kill()
    assert proc.returncode == 7, ''.join(lines) + out
    assert 'held 0 V until stopped' in out


@pytest.mark.parametrize(
    'sets,kind,j',
    [
        (
            ['hardware.params.fault.nan_at=50', 'hardware.params.fault.joint=joint2'],
            'non_finite',
            1,
        ),
        (
            [
                'hardware.params.fault.frozen_at=46',
                'hardware.params.fault.joint=joint3',
                'fault_detection.frozen_periods=4',
            ],
            'frozen',
            2,
        ),
    ],
)
def test_on_fault_hold_joint_zeroes_the_faulty_joint_and_runs_on(
    tmp_path, ros_domain_id, sets, kind, j
):
    """on_fault = hold_joint: a non-finite or frozen joint at 0 V from the faulty sample on
    (the recorded commands: what the manager wrote), the others to the run's end, exit 7."""
    bag = _faulty_run(tmp_path, ros_domain_id, ['on_fault=hold_joint', *sets], 7)
    joint = f'joint{j + 1}'
    errors = [(m, v) for level, m, v in _reports(bag) if level == 2]
    assert errors and all(joint in m for m, _ in errors), errors
    assert errors[-1][1]['held_joints'] == joint and errors[-1][1]['fault_kind'] == kind
    assert 'run complete' in errors[-1][0]
    run = read_run(bag)
    assert run.t.size == round(DURATION / 1e-3) + 1
    assert np.all(run.voltage[AT:, j] == 0.0) and np.any(run.voltage[:AT, j] != 0.0)
    others = [i for i in range(3) if i != j]
    assert np.all(np.any(run.voltage[AT:, others] != 0.0, axis=0))


@pytest.mark.parametrize('policy', ['stop', 'hold_joint'])
def test_a_failing_controller_stops_the_run_or_holds_its_joint(tmp_path, ros_domain_id, policy):
    """joint2's sample 50 is an encoder glitch (1e308 rad): its law overflows."""
    params = manager_params_of(
        'fjr/Faulty',
        [
            'hardware.params.faulty.plugin=fjr/Mock',
            f'on_controller_fault={policy}',
            f'hardware.params.fault.glitch_at={AT}',
            'hardware.params.fault.joint=joint2',
        ],
    )
    with pytest.raises(FjrError, match='controller_manager exited with code 10'):
        run_graph(
            load_scenario('sim1'),
            tmp_path / 'run',
            duration=DURATION,
            composed=True,
            domain_id=ros_domain_id,
            echo_plant=False,
            manager_params=params,
        )
    bag = tmp_path / 'run' / 'bag'
    errors = [(m, v) for level, m, v in _reports(bag) if level == 2]
    assert errors and all('joint2' in m for m, _ in errors), errors
    run = read_run(bag)
    if policy == 'stop':
        assert errors[-1][1]['fault_kind'] == 'controller_error'
        assert '0 V on every motor' in errors[-1][0] and run.t.size == AT
        return
    # hold_joint: the run goes to its end; joint2's recorded commands are 0 V from sample AT
    # on (the very sample whose update failed), the others' are not
    assert run.t.size == round(DURATION / 1e-3) + 1
    assert errors[-1][1]['held_joints'] == 'joint2' and 'run complete' in errors[-1][0]
    assert np.all(run.voltage[AT:, 1] == 0.0) and np.any(run.voltage[:AT, 1] != 0.0)
    assert np.all(np.any(run.voltage[AT:, [0, 2]] != 0.0, axis=0))


def test_the_emergency_stop_holds_0_v_from_the_next_period_until_reset(tmp_path, ros_domain_id):
    """Real time, fjr/Mock: ~/emergency_stop mid-run, ~/reset later, then SIGINT.

    From the record: every sample after the last one read before the trigger, up to the
    last one read before the reset, has 0 V in force on every motor (the manager publishes
    what it wrote); the run drove the motors before and after.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from fjr_msgs_py.contract import STREAM_QOS
    from fjr_ros.ros import qos_profile

    out = tmp_path / 'run'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fjr_bringup.cli',
            'run',
            'sim1',
            '--composed',
            '--realtime',
            '--hardware',
            'fjr/Mock',
            '--duration',
            '600',
            '--out',
            str(out),
            '--domain-id',
            str(ros_domain_id),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('estop_operator', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    # The samples' stamps [ns]: the manager's clock is the system clock from its start on
    # (steady since), so a sample stamped after a service response arrived here was read
    # after the call took effect -- however far this process's queue lags behind.
    stamps: list[int] = []
    node.create_subscription(
        JointState,
        '/joint_states',
        lambda m: stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec),
        qos_profile(STREAM_QOS),
    )

    def after(t_ns):
        return sum(1 for s in stamps if s > t_ns + CLOCK_MARGIN_NS)

    clients = {
        n: node.create_client(Trigger, f'/controller_manager/{n}')
        for n in ('emergency_stop', 'reset')
    }

    def wait(cond, what):
        deadline = time.monotonic() + WAIT_S
        while not cond():
            assert time.monotonic() < deadline and proc.poll() is None, f'no {what}'
            ex.spin_once(timeout_sec=0.05)

    def call(name):
        future = clients[name].call_async(Trigger.Request())
        wait(future.done, f'{name} response')
        return future.result()

    try:
        wait(lambda: len(stamps) > 300, 'samples')
        res = call('emergency_stop')
        assert res.success and 'emergency stop' in res.message
        t = time.time_ns()
        wait(lambda: after(t) >= 300, 'samples while stopped')
        assert call('reset').success
        t = time.time_ns()
        wait(lambda: after(t) >= 300, 'samples after the reset')
        proc.send_signal(signal.SIGINT)
        text = proc.communicate(timeout=WAIT_S)[0]
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert (out / 'bag' / 'metadata.yaml').exists(), text
    run = read_run(out / 'bag')
    values = [v for _, _, v in _reports(out / 'bag')][-1]
    assert int(values['emergency_stops']) == 1 and values['emergency_stop'] == 'released'
    stop_after = int(values['emergency_stop_after_stamp_ns']) / 1e9
    reset_after = int(values['emergency_stop_reset_after_stamp_ns']) / 1e9
    assert 0 < stop_after < reset_after
    held = (run.t_cmd > stop_after) & (run.t_cmd <= reset_after)
    assert held.sum() >= 300
    np.testing.assert_array_equal(run.voltage[held], 0.0)
    assert np.any(run.voltage[run.t_cmd <= stop_after] != 0.0)
    assert np.any(run.voltage[run.t_cmd > reset_after] != 0.0)
    assert any(level == 2 and 'emergency stop' in m for level, m, _ in _reports(out / 'bag'))


def test_a_blocked_write_in_real_time_is_caught_by_the_deadline(tmp_path, ros_domain_id):
    """Write 300 blocks 5 s, io_deadline 1 s: the watchdog's ERROR, then exit 7 (deadline).

    A deadline of 1 s, not less: a loaded machine may stall an ordinary read or write for a
    good part of a second, and that fault would come before write 300's."""
    params = manager_params_of(
        'fjr/Faulty',
        [
            'hardware.params.faulty.plugin=fjr/Mock',
            'hardware.params.fault.write_block_at=300',
            'hardware.params.fault.block_s=5.0',
            'fault_detection.io_deadline_s=1.0',
        ],
    )
    with pytest.raises(FjrError, match='controller_manager exited with code 7'):
        run_graph(
            load_scenario('sim1'),
            tmp_path / 'run',
            duration=30.0,
            composed=True,
            realtime=True,
            domain_id=ros_domain_id,
            echo_plant=False,
            manager_params=params,
        )
    reports = _reports(tmp_path / 'run' / 'bag')
    level, message, values = reports[-1]
    assert level == 2 and values['fault_kind'] == 'deadline', message
    assert 'beyond the deadline' in message and '0 V on every motor' in message
    assert any('has not returned within the deadline' in m for _, m, _ in reports)


def _bridge_manager(
    tmp_path: Path, sample_timeout_s: float, **manager: object
) -> list[subprocess.Popen]:
    """Trajectory node and controller manager (fjr/TopicBridge, real time, 600 s) started."""
    from bench.topic_bridge_bench import manager_params

    pfile = manager_params(
        tmp_path,
        'realtime',
        600.0,
        **{
            'hardware.params.realtime.sample_timeout_s': sample_timeout_s,
            'realtime.priority': 0,
            'realtime.pin_cpu': False,
            **manager,
        },
    )
    return [
        subprocess.Popen(
            [sys.executable, '-m', module, '--ros-args', '--params-file', str(pfile)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for module in ('fjr_controller.trajectory_node', 'fjr_manager.node')
    ]


@pytest.mark.graph
def test_a_topic_bridge_driver_that_ends_is_a_hardware_fault(tmp_path, ros_domain_id):
    """Real time: the example driver stops after 0.3 s; the manager names a silent driver."""
    from conftest import stop_process

    driver_path = Path(__file__).resolve().parents[1] / 'examples' / 'hardware_driver.py'
    procs = _bridge_manager(tmp_path, 0.5)
    try:
        driver = subprocess.run(
            [
                sys.executable,
                str(driver_path),
                '--mode',
                'realtime',
                '--duration',
                '0.3',
                '--wait-for',
                'topic_bridge,trajectory',
            ],
            capture_output=True,
            text=True,
            timeout=WAIT_S,
        )
        code = procs[1].wait(WAIT_S)
    finally:
        for p in procs:
            stop_process(p)
        log = procs[1].stdout.read()
    assert driver.returncode == 0, driver.stdout + driver.stderr
    assert code == 7, log
    assert 'hardware read failed' in log and '0 V on every motor' in log, log


@pytest.mark.graph
def test_a_silent_topic_bridge_driver_is_caught_by_the_watchdog_with_0_v(tmp_path, ros_domain_id):
    """Real time: the driver pauses (a blocked read), io_deadline 3 s: the watchdog's on_error
    works (the ERROR on /diagnostics, no "on_error failed"), every command answering a sample
    published after it is 0 V, and the late read ends the run (exit 7, deadline)."""
    from conftest import stop_process, wait_for
    from test_topic_bridge import JOINTS, FakeDriver

    procs = _bridge_manager(tmp_path, WAIT_S, **{'fault_detection.io_deadline_s': 3.0})
    drv = FakeDriver('realtime')

    def watchdog_errors() -> list[tuple[int, str]]:
        return [
            (t, m)
            for t, name, level, m in list(drv.statuses)
            if name == 'controller_manager'
            and level == 2
            and 'has not returned within the deadline' in m
        ]

    try:
        wait_for(lambda: drv.complete >= 20, WAIT_S, 'the manager answering samples')
        drv.paused.set()  # the driver falls silent: the manager's read blocks
        wait_for(watchdog_errors, WAIT_S, "the watchdog's ERROR on /diagnostics")
        drv.paused.clear()
        code = procs[1].wait(WAIT_S)
        t_error, message = watchdog_errors()[0]
        with drv.lock:
            after = {st: c for st, c in drv.commands.items() if st > t_error}
    finally:
        drv.close()
        for p in procs:
            stop_process(p)
        log = procs[1].stdout.read()
    assert 'on_error called from the watchdog' in message and 'failed' not in message, message
    assert after and all(c == {j: 0.0 for j in JOINTS} for c in after.values()), after
    assert code == 7 and 'beyond the deadline' in log, log
