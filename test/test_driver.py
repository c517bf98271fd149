"""The example hardware driver (examples/, written from the README) drives the controllers.

The controllers and the trajectory node run as their own processes, started by hand as a
user with a real driver would (``python -m fjr_controller.node --ros-args ...``); the
driver is ``examples/hardware_driver.py``, which imports nothing from fjr.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import struct
import subprocess
import sys

from conftest import stop_process
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from fjr_msgs_py.contract import controller_node_name
from fjr_sim.scenario import load_scenario, write_params_file

DRIVER = Path(__file__).resolve().parents[1] / 'examples' / 'hardware_driver.py'
JOINTS = ['joint1', 'joint2', 'joint3']
#: Wall bound [s] on each process (start-up included).
WAIT_S = 150.0


def _stop(proc: subprocess.Popen) -> str:
    stop_process(proc)
    return proc.stdout.read() if proc.stdout else ''


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_example_driver_drives_the_controllers(tmp_path, mode):
    params = load_scenario('sim1').node_params_for_graph()
    for j in JOINTS:
        # Only the driver subscribes to the commands (no recorder here).
        params[controller_node_name(j)].update(joint=j, mode=mode, min_command_subscribers=1)
    params['trajectory'].update(mode=mode)
    pfile = write_params_file(params, tmp_path / 'params.yaml')
    env = dict(os.environ)
    nodes = []
    try:
        for name, module in [(controller_node_name(j), 'fjr_controller.node') for j in JOINTS] + [
            ('trajectory', 'fjr_controller.trajectory_node')
        ]:
            nodes.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        '-m',
                        module,
                        '--ros-args',
                        '--params-file',
                        str(pfile),
                        '-r',
                        f'__node:={name}',
                    ],
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                )
            )
        # real time: 2 s, so a loaded machine still leaves every controller fresh samples
        duration = 0.5 if mode == 'lockstep' else 2.0
        driver = subprocess.run(
            [sys.executable, str(DRIVER), '--mode', mode, '--duration', str(duration)],
            env=env,
            capture_output=True,
            text=True,
            timeout=WAIT_S,
        )
    finally:
        logs = [_stop(p) for p in nodes]
    assert driver.returncode == 0, driver.stdout + driver.stderr + '\n'.join(logs)
    summary = json.loads(driver.stdout.strip().splitlines()[-1])
    steps = round(duration / 0.001)
    assert summary['unknown_stamps'] == 0, summary  # every command answers a sample stamp
    # The start-up handshake: the trajectory's t_0 is exactly the driver's sample 0.
    assert summary['reference_t0_ns'] == summary['t0_ns'], summary
    if mode == 'lockstep':
        # Every sample 0..N answered by every joint, exactly once each.
        assert summary['stamps_answered_by_all'] == steps + 1, summary
        assert summary['received'] == {j: steps + 1 for j in JOINTS}, summary
    else:
        # Real time: never more answers than samples, and the controllers answered.
        assert all(0 < n <= summary['published'] for n in summary['received'].values()), summary
    assert all(p.returncode == 0 for p in nodes), [p.returncode for p in nodes]


def _example_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location('hardware_driver_example', DRIVER)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_text = st.text(
    st.characters(blacklist_categories=['Cs'], blacklist_characters='\x00'), max_size=9
)
_floats = st.lists(st.floats(allow_nan=False), max_size=4)


@settings(max_examples=150, deadline=None)
@given(
    frame=_text,
    names=st.lists(_text, max_size=4),
    pos=_floats,
    vel=_floats,
    eff=_floats,
    sec=st.integers(0, 2**31 - 1),
    nanosec=st.integers(0, 10**9 - 1),
)
def test_the_example_reads_raw_commands_as_rclpy_serialises_them(
    frame, names, pos, vel, eff, sec, nanosec
):
    """The example driver's raw command decoder against rclpy's own serialisation."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    msg = JointState(name=names, position=pos, velocity=vel, effort=eff)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    decode = _EXAMPLE.decode_command
    assert decode(serialize_message(msg)) == (sec * 10**9 + nanosec, names, eff)
    with pytest.raises(ValueError):
        decode(b'\x01\x00\x00\x00' + bytes(8))  # big-endian CDR


@settings(max_examples=150, deadline=None)
@given(
    entries=st.lists(
        st.tuples(
            st.sampled_from(JOINTS + ['gripper', 'joint1_motor']),
            st.floats(allow_nan=True, allow_infinity=True),
        ),
        max_size=6,
    ),
    extra_effort=st.integers(-1, 1),
    stamp=st.integers(0, 2**31 * 10**9 - 1),  # sec is an int32
    position=_floats,
)
def test_the_example_matches_a_combined_command_by_name_as_rclpy_serialises_it(
    entries, extra_effort, stamp, position
):
    """``--joint-commands-topic``: one JointState with every joint, in any order, matched by
    name (other names ignored, a joint left out absent); name and effort of different lengths
    or a repeated name: rejected whole (None). Against rclpy's serialisation."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    names = [n for n, _ in entries]
    effort = [v for _, v in entries] + [0.5] * max(0, extra_effort)
    if extra_effort < 0:
        effort = effort[:-1]
    msg = JointState(name=names, effort=effort, position=position)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
    got = _EXAMPLE.joint_commands(serialize_message(msg), JOINTS)
    if len(names) != len(effort) or len(set(names)) != len(names):
        assert got is None
        return
    assert got is not None
    assert got[0] == stamp
    expected = {n: v for n, v in entries if n in JOINTS}
    assert got[1].keys() == expected.keys()
    for n, v in expected.items():  # NaN compares unequal: compare the bits
        assert struct.pack('<d', got[1][n]) == struct.pack('<d', v)


_EXAMPLE = _example_module()
