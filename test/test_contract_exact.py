"""The driver contract, exact (docs/contract.md): what a driver gets wrong becomes an error.

Each test is one gap a driver written from the docs alone found: a missing ``/clock`` in
lockstep is an ERROR naming it (not a silent stall at step 2 W + 1), lockstep stamps not
starting at 0 are an ERROR once (not a WARN per re-send), every node says its default name in
``--help``, the QoS table of the contract page is the contract's constants, the state layout
is matched by name. None is timed: waits are for events, bounded.
"""

from __future__ import annotations

from pathlib import Path
import re
import subprocess
import sys

from conftest import wait_for
import pytest

from fjr_msgs_py.cdr import JointStateReader, encode_joint_state
from fjr_msgs_py.contract import qos_table, state_names
from fjr_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
JOINTS = ['joint1', 'joint2', 'joint3']
WAIT_S = 60.0


def _overrides(p: dict) -> list:
    from rclpy.parameter import Parameter

    return [
        Parameter(
            k,
            value=float(v)
            if isinstance(v, int)
            and k not in ('min_command_subscribers', 'controller_state_every_n')
            else v,
        )
        for k, v in p.items()
    ]


# -- help and docs (no ROS) ------------------------------------------------------------------
@pytest.mark.parametrize(
    'module, name',
    [
        ('fjr_controller.trajectory_node', 'trajectory'),
        ('fjr_plant.node', 'plant'),
        ('fjr_controller.node', '<joint>_controller'),
        ('fjr_controller.node', 'Default node name: voltage_controller'),
        ('fjr_manager.node', 'Default node name: controller_manager'),
        ('fjr_record.recorder', 'Default node name: recorder'),
    ],
)
def test_every_node_states_its_default_name_in_help(module, name):
    out = subprocess.run(
        [sys.executable, '-m', module, '--help'],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert name in out or re.search(
        rf'[Nn]ode name[: ].*{re.escape(name)}|expect {re.escape(name)}', out
    ), out
    assert out.count('Default node name: ') == 1, out  # every executable, once


def test_contract_page_qos_table_is_the_contracts_constants():
    """docs/contract.md holds the QoS table generated from fjr_msgs_py/contract.py."""
    page = (ROOT / 'docs' / 'contract.md').read_text()
    assert qos_table() in page


def test_state_layout_is_matched_by_name_not_position():
    """A driver may order /joint_states as it likes and add entries; readers go by name."""
    names = state_names(JOINTS)
    order = [4, 0, 5, 2, 1, 3]
    values = [[float(10 * f + i) for i in range(6)] for f in range(3)]
    data = encode_joint_state(
        7,
        [names[i] for i in order] + ['gripper'],
        *([v[i] for i in order] + [99.0] for v in values),
    )
    stamp, pos, vel, eff = JointStateReader(['joint2', 'joint2_motor']).read(data)
    assert stamp == 7
    assert pos.tolist() == [1.0, 4.0] and vel.tolist() == [11.0, 14.0]
    assert eff.tolist() == [21.0, 24.0]


# -- nodes (graph) ---------------------------------------------------------------------------
def test_lockstep_without_clock_is_an_error_naming_it(rclpy_context):
    """Samples but no /clock publisher: the trajectory node reports an ERROR naming /clock."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from fjr_controller.trajectory_node import TrajectoryNode
    from fjr_msgs_py.contract import DIAGNOSTICS_QOS, STREAM_QOS
    from fjr_ros.ros import qos_profile

    p = load_scenario('sim1').node_params_for_graph()['trajectory']
    p.update(mode='lockstep', foreign_publishers='warn')
    node = TrajectoryNode(context=rclpy_context, parameter_overrides=_overrides(p))
    driver = rclpy.create_node('plant', context=rclpy_context)
    driver.create_publisher(JointState, '/joint_states', qos_profile(STREAM_QOS))
    errors: list[str] = []
    driver.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda m: errors.extend(
            s.message
            for s in m.status
            if s.name == 'trajectory' and s.level == DiagnosticStatus.ERROR
        ),
        qos_profile(DIAGNOSTICS_QOS),
    )
    ex = EventsExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(driver)
    try:
        wait_for(
            lambda: ex.spin_once(timeout_sec=0.1) or errors,
            WAIT_S,
            'the trajectory node to report the missing /clock',
        )
    finally:
        ex.shutdown()
        node.destroy_node()
        driver.destroy_node()
    assert '/clock has none' in errors[0] and 'stalls at step 1001' in errors[0], errors


def test_lockstep_stamps_not_from_0_are_one_error_not_a_warn_per_resend(rclpy_context):
    from diagnostic_msgs.msg import DiagnosticStatus

    from fjr_controller.node import VoltageController

    p = load_scenario('sim1').controller_params('joint2')
    p.update(joint='joint2', mode='lockstep', foreign_publishers='warn')
    node = VoltageController(context=rclpy_context, parameter_overrides=_overrides(p))
    diags: list = []
    node.pub_diag.publish = diags.append
    node.pub_cmd.publish = lambda data: pytest.fail('answered a sample it must reject')
    errors: list[str] = []
    node.get_logger().error = errors.append
    try:
        wall = 1_700_000_000 * 10**9  # a driver stamping with the system clock
        sample = encode_joint_state(wall, state_names(JOINTS), [0.0] * 6, [0.0] * 6, [0.0] * 6)
        for _ in range(3):  # sample 0, re-sent twice
            node._on_sample(sample)
        assert len(errors) == 1 and 'stamped with simulated time' in errors[0], errors
        assert node.rejected == 3
        node._report()
        levels = [d.status[0].level for d in diags]
        assert levels == [DiagnosticStatus.ERROR] * 2  # at once, then in every report
        assert 'from 0' in diags[-1].status[0].message
    finally:
        node.destroy_node()


# -- fjr domain: a hand-started graph joins the domain leasing --------------------------------
def _held(domain: int) -> bool:
    """Whether some process holds the lease of ``domain`` (its lock file is locked)."""
    import fcntl

    from fjr_bringup.rosenv import LOCK_DIR

    with open(LOCK_DIR / f'{domain}.lock', 'w') as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
        return False


def test_fjr_domain_runs_a_command_on_a_leased_domain(ros_domain_id):
    probe = (
        'import os, sys; sys.path.insert(0, os.getcwd()); from test_contract_exact import '
        "_held; d = int(os.environ['ROS_DOMAIN_ID']); "
        "print(d, os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], _held(d))"
    )
    out = subprocess.run(
        [sys.executable, '-m', 'fjr_bringup.cli', 'domain', '--', sys.executable, '-c', probe],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT / 'test',
        check=True,
    ).stdout.split()
    domain, discovery, held = int(out[0]), out[1], out[2]
    assert 1 <= domain <= 101 and domain != ros_domain_id  # this session holds its own
    assert discovery == 'LOCALHOST' and held == 'True'  # leased while the command runs
    assert not _held(domain)  # and given back after


def test_fjr_domain_prints_and_holds_until_signalled():
    import signal

    proc = subprocess.Popen(
        [sys.executable, '-m', 'fjr_bringup.cli', 'domain'], stdout=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline()
        m = re.fullmatch(
            r'export ROS_DOMAIN_ID=(\d+) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST\n', line
        )
        assert m, line
        assert _held(int(m.group(1)))
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
        assert not _held(int(m.group(1)))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_realtime_controller_answers_off_grid_stamps_echoing_them(rclpy_context):
    """Real time: a sample stamped at its true (jittery) instant is answered, stamp echoed,
    with ε the time between the stamps used and the reference between grid points."""
    import numpy as np

    from fjr_controller.law import VoltageLaw
    from fjr_controller.node import VoltageController
    from fjr_controller.trajectory import window_points
    from fjr_msgs_py.cdr import decode_joint_state
    from fjr_msgs_py.reference import ReferenceTrack, encode_window, grid_window

    scenario = load_scenario('sim1')
    p = scenario.controller_params('joint2')
    p.update(
        joint='joint2',
        mode='realtime',
        foreign_publishers='warn',
        **{'realtime.max_sample_age_periods': 0.0},
    )
    node = VoltageController(context=rclpy_context, parameter_overrides=_overrides(p))
    sent: list[bytes] = []
    node.pub_cmd.publish = sent.append
    node.pub_state.publish = lambda data: None
    try:
        period = 1_000_000
        t0 = 1_700_000_000 * 10**9
        pos, vel = window_points(scenario.trajectory_params(), 0, 501, 0.001)
        window = grid_window(t0, JOINTS, 0, period, pos, vel)
        node._on_reference(encode_window(window))
        track = ReferenceTrack(['joint2'])
        track.add(window)
        law = VoltageLaw(scenario.law_params('joint2'))
        stamps = [t0 + 3 * period + 137_000, t0 + 4 * period + 611_003, t0 + 5 * period + 2]
        expected, last = [], None
        for i, st in enumerate(stamps):
            vals = np.full((3, 6), 0.01 * (i + 1))
            node._on_sample(encode_joint_state(st, state_names(JOINTS), *vals))
            ref = track.sample(st)
            dt = 0.001 if last is None else (st - last) / 1e9
            out = law.step(
                theta_d=float(ref[0][0]),
                theta_d_dot=float(ref[1][0]),
                theta=vals[0, 1],
                theta_dot=vals[1, 1],
                theta_m=vals[0, 4],
                theta_m_dot=vals[1, 4],
                i_a=vals[2, 4],
                dt=dt,
            )
            expected.append((st, out.v))
            last = st
        got = [(decode_joint_state(b)[0], float(decode_joint_state(b)[4][0])) for b in sent]
        assert got == expected and node.rejected == 0
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    'mode, stamp, names, match',
    [
        ('lockstep', 0, ['joint1', 'joint2', 'joint3'], r"joint\(s\) \['joint2_motor'\] missing"),
        ('realtime', 5 * 3600 * 10**9, state_names(JOINTS), 'stamp samples with the system clock'),
    ],
)
def test_a_sample_the_run_cannot_start_with_is_one_error(rclpy_context, mode, stamp, names, match):
    """A layout without motor entries, or real-time stamps from a steady clock (hours since
    boot): an ERROR naming the cause, once, while nothing was answered."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from fjr_controller.node import VoltageController

    p = load_scenario('sim1').controller_params('joint2')
    p.update(joint='joint2', mode=mode, foreign_publishers='warn')
    node = VoltageController(context=rclpy_context, parameter_overrides=_overrides(p))
    diags: list = []
    node.pub_diag.publish = diags.append
    errors: list[str] = []
    node.get_logger().error = errors.append
    try:
        n = len(names)
        sample = encode_joint_state(stamp, names, [0.0] * n, [0.0] * n, [0.0] * n)
        for _ in range(3):
            node._on_sample(sample)
        assert len(errors) == 1 and re.search(match, errors[0]), errors
        assert diags and diags[-1].status[0].level == DiagnosticStatus.ERROR
    finally:
        node.destroy_node()
