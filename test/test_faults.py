"""Faults in real node graphs: dead and restarted controllers, divergence, signals, CPU load.

Every wait is a condition polled against a deadline; processes started here are always
stopped in ``finally``.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any

from conftest import stop_process, wait_for
import numpy as np
import pytest

from bench.common import node_pid
from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.exit_codes import ExitCode
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

WAIT_S = 120.0


def plant_time(out_dir: Path) -> float:
    """Last simulated time [s] the plant's progress log line reported (-1 before any)."""
    log = out_dir / 'logs' / 'plant.log'
    if not log.exists():
        return -1.0
    times = [
        float(line.split('t = ')[1].split('/')[0].split(' ')[0])
        for line in log.read_text().splitlines()
        if ' t = ' in line
    ]
    return times[-1] if times else -1.0


def plant_served(out_dir: Path) -> int:
    """Periods the real-time plant's last progress line reports served (-1 before any)."""
    log = out_dir / 'logs' / 'plant.log'
    lines = log.read_text().splitlines() if log.exists() else []
    served = [
        int(line.split('; served ')[1].split(' ')[0]) for line in lines if '; served ' in line
    ]
    return served[-1] if served else -1


class GraphThread:
    """``run_graph`` in a thread; ``result`` or ``error`` once it has returned."""

    def __init__(
        self, scenario: Any, out_dir: Path, duration: float, domain_id: int, realtime: bool = False
    ) -> None:
        self.out_dir = out_dir
        self.result: Any = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(
            target=self._run, args=(scenario, duration, domain_id, realtime)
        )
        self.thread.start()

    def _run(self, scenario: Any, duration: float, domain_id: int, realtime: bool) -> None:
        try:
            self.result = run_graph(
                scenario,
                self.out_dir,
                duration=duration,
                realtime=realtime,
                domain_id=domain_id,
                echo_plant=False,
            )
        except BaseException as exc:  # noqa: BLE001 - inspected by the test
            self.error = exc

    def join(self, timeout: float = 600.0) -> None:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), 'run_graph did not return'


def plant_statuses(bag: Path) -> list[tuple[int, str, dict[str, str]]]:
    """(level, message, values) of every recorded plant diagnostic."""
    return [
        (d['level'], d['message'], d['values'])
        for d in read_run(bag).diagnostics
        if d['name'] == 'plant'
    ]


def test_lockstep_dead_controller_stops_the_run_naming_its_joint(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    # the default command timeout (10 s): a healthy controller a loaded machine stalls for
    # 2 s must not be the one named
    scenario = load_scenario('sim1', ['plant:progress_period_s=0.2'])
    g = GraphThread(scenario, out, 60.0, ros_domain_id)
    try:
        wait_for(lambda: plant_time(out) > 0.0, WAIT_S, 'the plant to make progress')
        pid = wait_for(lambda: node_pid(out, 'joint2_controller'), WAIT_S, 'joint2_controller')
        os.kill(pid, signal.SIGKILL)
    finally:
        g.join()
    assert isinstance(g.error, FjrError), g.error
    assert 'plant exited with code 4' in str(g.error)
    assert 'no command from joint2' in str(g.error)
    run = read_run(out / 'bag')  # the bag is closed and readable
    assert 0.0 < run.t[-1] < 60.0  # stopped by the kill, not at the run's end
    assert np.all(np.diff(np.round(run.t * 1e9)) == 1_000_000)  # no step lost or repeated
    errors = [m for level, m, _ in plant_statuses(out / 'bag') if level == 2]
    assert any('joint2' in m for m in errors), errors


def test_lockstep_divergence_stops_with_an_error_and_a_readable_bag(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    # A divergence bound the healthy run crosses within a few steps.
    scenario = load_scenario('sim1', ['plant:limits.theta_m_dot_rad_per_s=1.0'])
    with pytest.raises(FjrError, match='plant exited with code 3') as info:
        run_graph(scenario, out, duration=5.0, domain_id=ros_domain_id, echo_plant=False)
    assert 'theta_m_dot_rad_per_s of joint' in str(info.value), str(info.value)
    run = read_run(out / 'bag')
    assert run.t.size >= 1 and run.t[-1] < 5.0
    assert np.all(np.isfinite(run.theta))
    errors = [m for level, m, _ in plant_statuses(out / 'bag') if level == 2]
    assert errors, 'no error diagnostic recorded'


def _fjr_run(out: Path, duration: float, domain_id: int, *extra: str) -> subprocess.Popen:
    """``fjr run sim1``, started with SIGINT ignored (as a script's background job starts).

    fjr must still stop the graph on SIGINT: it installs its own handler.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    return subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fjr_bringup.cli',
            'run',
            'sim1',
            '--duration',
            str(duration),
            '--out',
            str(out),
            '--domain-id',
            str(domain_id),
            '--set',
            'plant:progress_period_s=0.2',
            *extra,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_to_fjr_run_closes_a_complete_bag(tmp_path, ros_domain_id, sig):
    out = tmp_path / 'run'
    proc = _fjr_run(out, 60.0, ros_domain_id)
    try:
        wait_for(lambda: plant_time(out) > 0.2, WAIT_S, 'the plant to make progress')
        proc.send_signal(sig)
        text, _ = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 2, text
    assert 'interrupted' in text, text
    assert (out / 'bag' / 'metadata.yaml').exists(), 'bag not closed'
    run = read_run(out / 'bag')
    assert run.t[-1] > 0.2
    # Complete up to the signal: every step from 0 on, none missing.
    np.testing.assert_array_equal(np.round(run.t * 1e9), np.arange(run.t.size) * 1_000_000)
    assert run.voltage.shape[0] >= run.t.size - 1
    # Nothing in flight lost: the bag ends at the very sample the plant says it stopped at.
    final = [v for _, m, v in plant_statuses(out / 'bag') if m.startswith('interrupted')]
    assert final, 'no final plant report in the bag'
    assert round(run.t[-1] * 1e9) == int(final[-1]['step']) * 1_000_000, final[-1]
    for name in ('plant', 'recorder', 'joint1_controller', 'trajectory'):
        assert node_pid(out, name) is None, f'{name} still running'


@pytest.fixture
def cpu_hog():
    """Two busy processes, one per core of the CI machine, for the duration of a test."""
    hogs = [
        subprocess.Popen([sys.executable, '-c', 'while True: pass'])
        for _ in range(os.cpu_count() or 2)
    ]
    try:
        yield hogs
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def test_lockstep_is_identical_under_cpu_load(tmp_path, ros_domain_id, cpu_hog):
    duration = 0.3
    simulate(load_scenario('sim1'), tmp_path / 'offline', duration=duration)
    offline = read_run(tmp_path / 'offline' / 'bag')
    assert all(h.poll() is None for h in cpu_hog)
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'graph',
        duration=duration,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    assert all(h.poll() is None for h in cpu_hog), 'the load stopped during the run'
    run = read_run(res.bag)
    np.testing.assert_array_equal(run.theta, offline.theta)
    np.testing.assert_array_equal(run.voltage, offline.voltage)


def test_realtime_reports_missed_steps_under_cpu_load(tmp_path, ros_domain_id, cpu_hog):
    from fjr_rt.thresholds import THRESHOLDS_OFF

    duration = 2.0
    res = run_graph(
        load_scenario('sim1'),
        tmp_path / 'rt',
        duration=duration,
        realtime=True,
        domain_id=ros_domain_id,
        echo_plant=False,
        manager_params=THRESHOLDS_OFF,  # the plant's: measured under the hog, not judged
    )
    final = plant_statuses(res.bag)[-1][2]
    steps, missed = int(final['step']), int(final['missed_steps'])
    wall = float(final['wall_time_s'])
    run = read_run(res.bag)
    # The physics keeps pace with the wall clock, late ticks or not: the run ends at its
    # step count, never ahead of the clock (how late its last tick comes is the scheduler's:
    # 0.5 s at load 30, so no upper bound on the wall time) ...
    assert steps == round(duration / 0.001)
    assert wall >= (steps - 1) * 0.001, (steps, wall)
    # ... and every period without a published sample is reported as missed: recorded
    # samples (after the initial one) plus reported misses account for every step.
    published = int(final['published_samples'])
    rec = [d['values'] for d in run.diagnostics if d['name'] == 'recorder']
    why = (run.t.size, published, missed, steps, rec[-1] if rec else 'no recorder report')
    assert abs(published + missed - steps) <= 2, why  # the plant's own account
    assert abs((run.t.size - 1) + missed - steps) <= 2, why  # and the bag holds every sample


def test_realtime_controller_restart_resumes_tracking(tmp_path, ros_domain_id):
    """Kill joint2's controller mid-run: its motor gets 0 V; restarted, it tracks again.

    Stated recovery, in the run's last 2 s (>= 4 s after joint2's first new command): joint2's
    max |e| is at most half its peak of the fall and within 2x + 0.1 rad of the joints whose
    controllers never stopped, in the same window. Not closer: the six-process real-time graph
    is past the paper's law's latency budget (docs/hardware_law.md), so every joint's tracking
    there is as good as that run's latency, and joint2 (the most loaded) tracks worst of the
    three even before the kill (measured 1.3-1.5x the others after recovery, and 2.1x once,
    in the first second of a 3-s window).
    Every phase waits for its event (commands seen, the plant's 0 V report, 6 s of new
    commands), then ``fjr run`` is stopped with SIGINT: no phase depends on how fast the
    machine starts a process.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    out = tmp_path / 'run'
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('restart_watcher', context=context)
    seen: list[int] = []  # stamps [ns] of joint2's commands
    node.create_subscription(
        JointState,
        '/joint2/voltage_command',
        lambda m: seen.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
        10,
    )
    stale: list[str] = []  # the plant's stale-command joints, as it reports them
    # The newest status of every node, for a failure: a restarted controller without any
    # reference while the trajectory node keeps sending windows, and the other controllers
    # without reference too, is the transport stall docs/safety.md describes.
    latest: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == 'plant':
                stale.extend(kv.value for kv in st.values if kv.key == 'stale_command_joints')
            if st.name in ('plant', 'trajectory', 'joint1_controller', 'joint2_controller'):
                latest[st.name] = f'{st.message}: ' + ', '.join(
                    f'{kv.key}={kv.value}' for kv in st.values
                )

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_until(cond: Any, timeout: float, what: str) -> None:
        """Spin until ``cond()``; fail at the deadline, or as soon as fjr run or the restarted
        controller exits, with what the nodes last said (so a failure names its cause)."""
        deadline = time.monotonic() + timeout
        while not cond():
            gone = restarted is not None and restarted.poll() is not None
            if time.monotonic() > deadline or proc.poll() is not None or gone:
                log = out / 'logs' / 'joint2_controller.restarted.log'
                tail = log.read_text(errors='replace')[-3000:] if log.exists() else ''
                state = 'not started' if restarted is None else f'exit code {restarted.poll()}'
                pytest.fail(
                    f'{what} (fjr run exit code {proc.poll()}, restarted controller '
                    f'{state}); last statuses: {latest}; restarted log:\n{tail}'
                )
            executor.spin_once(timeout_sec=0.1)

    proc = _fjr_run(out, 600.0, ros_domain_id, '--realtime')
    restarted = None
    try:
        spin_until(lambda: len(seen) >= 200, WAIT_S, 'joint2_controller never commanded')
        pid = wait_for(lambda: node_pid(out, 'joint2_controller'), WAIT_S, 'joint2_controller')
        argv = [a.decode() for a in Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0') if a]
        env = dict(
            e.decode().split('=', 1)
            for e in Path(f'/proc/{pid}/environ').read_bytes().split(b'\0')
            if b'=' in e
        )
        os.kill(pid, signal.SIGKILL)
        stale.clear()
        # The event itself: the plant's diagnostic (not its throttled log) naming joint2.
        spin_until(
            lambda: any('joint2' in v for v in stale),
            WAIT_S,
            'the plant never reported joint2 at 0 V',
        )
        before = len(seen)
        log = open(out / 'logs' / 'joint2_controller.restarted.log', 'w')  # noqa: SIM115
        restarted = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
        spin_until(lambda: len(seen) > before, WAIT_S, 'the restarted controller never commanded')
        first_new = seen[before]
        spin_until(
            lambda: seen[-1] > first_new + 6e9,
            WAIT_S,
            'the restarted controller did not command for 6 s',
        )
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=WAIT_S)
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if restarted is not None:
            stop_process(restarted)
    # The bringup reports the killed process (nothing silently lost).
    assert proc.returncode == 2, text
    assert 'joint2_controller exited with code -9' in text, text
    assert 'plant exited' not in text, text
    run = read_run(out / 'bag')
    statuses = plant_statuses(out / 'bag')
    assert any(level == 1 and 'joint2' in m for level, m, _ in statuses), (
        'the plant did not report joint2 at 0 V'
    )
    t2 = np.array(seen) / 1e9  # every joint2 command, as seen live
    gap = np.diff(t2)
    assert gap.max() > 0.05, 'no gap in joint2 commands: the kill did not take effect'
    resumed_at = first_new / 1e9
    err = np.abs(
        run.theta - np.array([np.interp(run.t, run.t_ref, run.theta_d[:, j]) for j in range(3)]).T
    )
    # The run goes on >= 6 s after the first new command: its last 2 s are the resumed state.
    assert run.t[-1] >= resumed_at + 5.0, (resumed_at - run.t[0], run.t[-1] - run.t[0])
    window = run.t > run.t[-1] - 2.0
    assert window.sum() >= 20, (resumed_at - run.t[0], run.t[-1] - run.t[0])
    killed_at = t2[int(np.argmax(gap))]  # joint2's last command before the longest gap
    outage = err[(run.t >= killed_at) & (run.t < resumed_at + 2.0), 1].max()
    healthy = max(err[window, 0].max(), err[window, 2].max())
    resumed = err[window, 1].max()
    why = (err[window].max(axis=0), healthy, outage)
    assert resumed <= 0.5 * outage, why  # out of the fall ...
    assert resumed <= 2.0 * healthy + 0.1, why  # ... and tracking as the graph's other joints


def _zero_volt_period(core: Any, run: Any, i: int, k: int) -> bool:
    """Whether recorded sample ``i + 1`` is sample ``i`` integrated one period at 0 V.

    ``k`` is sample i's index (the disturbance φ_k); the replay is bit-exact (same kernel,
    same state from the recorded float64 values), so any volt on any motor shows.
    """
    state = [run.theta, run.theta_dot, run.theta_m, run.theta_m_dot, run.current]
    core.x = np.concatenate([a[i] for a in state])
    core.k = k
    core.advance(np.zeros(core.n))
    return bool(np.array_equal(core.x, np.concatenate([a[i + 1] for a in state])))


def test_realtime_emergency_stop_puts_every_motor_at_0_v_until_reset(tmp_path, ros_domain_id):
    """``/plant/emergency_stop`` mid-run: from the next period on every motor gets 0 V --
    checked on the recorded samples (each period replayed at 0 V reproduces the next sample
    exactly), not by time -- latched while the controllers keep commanding, until
    ``/plant/reset``; the stop and the reset are in the bag as plant statuses."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    from fjr_plant.core import PlantCore
    from fjr_robot.from_ros import plant_params_of

    out = tmp_path / 'run'
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node('estop_operator', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = node.create_client(Trigger, '/plant/emergency_stop')
    reset = node.create_client(Trigger, '/plant/reset')

    def call(client: Any) -> Any:
        deadline = time.monotonic() + WAIT_S
        while not client.service_is_ready():
            assert time.monotonic() < deadline, f'{client.srv_name} never appeared'
            executor.spin_once(timeout_sec=0.1)
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=WAIT_S)
        assert future.done(), f'{client.srv_name}: no response'
        return future.result()

    scenario = load_scenario('sim1', ['plant:progress_period_s=0.2'])
    g = GraphThread(scenario, out, 600.0, ros_domain_id, realtime=True)
    try:
        # Driven before the stop: periods every controller answered (on a loaded machine
        # the first ones may come late and leave the motors at 0 V for a while).
        wait_for(lambda: plant_served(out) > 100, WAIT_S, 'the controllers to drive the motors')
        stopped = call(stop)
        assert stopped.success and 'emergency stop: 0 V on every motor' in stopped.message
        again = call(stop)  # latched: a second call changes nothing
        assert again.success and 'already engaged' in again.message
        t_stop = plant_time(out)
        wait_for(lambda: plant_time(out) > t_stop + 1.0, WAIT_S, 'the stop to last')
        released = call(reset)
        assert released.success, released.message
        assert not call(reset).success  # nothing to reset any more
        t_reset = plant_time(out)
        wait_for(lambda: plant_time(out) > t_reset + 0.6, WAIT_S, 'the run after the reset')
        pid = wait_for(lambda: node_pid(out, 'plant'), WAIT_S, 'the plant process')
        os.kill(pid, signal.SIGINT)  # ends the run: the bringup stops the rest
    finally:
        g.join()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    run = read_run(out / 'bag')
    statuses = plant_statuses(out / 'bag')
    assert any(level == 2 and m.startswith('emergency stop: 0 V') for level, m, _ in statuses)
    assert any(level == 0 and 'emergency stop reset' in m for level, m, _ in statuses)
    final = statuses[-1][2]
    s, r = int(final['emergency_stop_step']), int(final['emergency_stop_reset_step'])
    assert final['emergency_stop'] == 'released' and final['emergency_stops'] == '1'
    assert int(final['emergency_stop_ignored_commands']) > 0  # they kept commanding
    period = 1_000_000
    # sample indices (run.t holds float seconds: about 0.2 us off at today's wall clock)
    k = (
        np.round((run.t - int(final['emergency_stop_stamp_ns']) / 1e9) * 1e9 / period).astype(
            np.int64
        )
        + s
    )
    core = PlantCore(plant_params_of(run.info['params']), 0.001)
    pairs = [i for i in range(k.size - 1) if k[i + 1] == k[i] + 1]
    during = [i for i in pairs if s <= k[i] < r]
    before = [i for i in pairs if k[i] < s - 1]
    after = [i for i in pairs if k[i] > r + 1]
    # >= 1 s stopped: ~1000 periods, of which a loaded machine's late ticks (one sample for
    # the periods they missed) leave fewer consecutive pairs; each pair is checked exactly
    assert len(during) >= 10 and before and after, (len(during), len(before), len(after))
    assert all(_zero_volt_period(core, run, i, int(k[i])) for i in during)
    assert not all(_zero_volt_period(core, run, i, int(k[i])) for i in before)  # driven
    assert not all(_zero_volt_period(core, run, i, int(k[i])) for i in after)  # driven again


def test_composed_run_on_a_full_disk_stops_with_the_recorders_code(tmp_path, ros_domain_id):
    """Lockstep, composed (the recorder in the control loop's process): the disk fills, the
    run ends at once with exit code 9 naming the bag, and the bag recovers to a prefix."""
    from fjr_bag.bag_repair import recover_bag

    disk = tmp_path / 'disk'
    disk.mkdir()
    mounted = subprocess.run(
        ['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(disk)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode:
        pytest.skip(f'cannot mount a 2 MiB tmpfs: {mounted.stderr.strip()}')
    try:
        with pytest.raises(
            FjrError,
            match=f'controller_manager exited with code '
            f'{ExitCode.RECORD_FAILED} '
            r'\(the recorder cannot write the bag\)',
        ) as info:
            run_graph(
                load_scenario('sim1'),
                disk / 'run',
                duration=10.0,
                composed=True,
                domain_id=ros_domain_id,
                echo_plant=False,
            )
        assert 'No space left on device' in str(info.value)
        report = recover_bag(disk / 'run' / 'bag', tmp_path / 'closed')
        assert report.messages > 0 and report.chunks >= 1
        run = read_run(tmp_path / 'closed')
        assert not run.recovered and 0 < run.t[-1] < 10.0
        np.testing.assert_array_equal(np.round(run.t * 1e9), np.arange(run.t.size) * 1_000_000)
    finally:
        subprocess.run(['umount', str(disk)], check=True)
