"""Reading fjr bags (fjr_bag/bag_read.py); a simulated run's bag: test_simulate.py.

The vectorised reader against the one it replaced (test/bag_read_reference.py, message by
message through rosbags): the same :class:`Run`, array for array and bit for bit, the same
warnings and the same errors, on bags built to hold every case the decode distinguishes --
retransmissions with other values, malformed and foreign-layout messages, log times out of
file order, several chunks, controller states present, partial or absent -- read by the
MCAP indexes, by rosbags' reader and recovered from an unfinalised file.
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
import shutil
import struct
import tempfile
from typing import Any, Callable
from unittest import mock
import warnings

from bag_read_reference import reference_read, same
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from fjr_bag import bag_index, bag_read
from fjr_bag.bag_read import BagMalformedWarning, Run, read_run
from fjr_bag.bag_write import TYPESTORE, BagWriter
from fjr_bag.errors import BagError
from fjr_msgs_py.cdr import encode_joint_state
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    REFERENCE,
    command_topic,
    controller_state_topic,
    state_names,
)
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import T0_NOT_STARTED_NS, encode_window, grid_window
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import run_info, simulate

JOINTS = ['joint1', 'joint2', 'joint3']
PERIOD_NS = 1_000_000
FIELDS = [f for f, _ in CONTROLLER_STATE_FIELDS]
INFO = run_info(load_scenario('sim1'), 'lockstep', 0.05)


def test_read_run_rejects_non_bags(tmp_path: Path) -> None:
    with pytest.raises(BagError):
        read_run(tmp_path)


# -- equality with the reference ---------------------------------------------------------------


def outcome(read: Callable[[], Run]) -> tuple[Any, ...]:
    """``('run', Run, warnings)`` or ``('error', type, message)`` of one read."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        try:
            run = read()
        except (BagError, ContractError) as exc:
            return ('error', type(exc), str(exc))
    return ('run', run, sorted(f'{w.category.__name__}: {w.message}' for w in caught))


def assert_same_reading(new: tuple[Any, ...], old: tuple[Any, ...]) -> None:
    assert new[0] == old[0], (new, old)
    if new[0] == 'error':
        assert new[1:] == old[1:]
        return
    assert new[2] == old[2]
    for f in Run.__dataclass_fields__:
        same(getattr(new[1], f), getattr(old[1], f), f)


def check_against_reference(bag: Path) -> None:
    """Every way ``read_run`` can read ``bag`` gives what the reference reads."""
    old = outcome(lambda: reference_read(bag))
    assert_same_reading(outcome(lambda: read_run(bag)), old)
    with mock.patch.object(bag_index, 'SEGMENT_BYTES', 1):  # a read per chunk
        assert_same_reading(outcome(lambda: read_run(bag)), old)
    with ExitStack() as stack:  # rosbags' reader, small batches
        stack.enter_context(mock.patch.object(bag_read, '_read_indexed', lambda path: None))
        stack.enter_context(mock.patch.object(bag_index, 'READER_BATCH', 3))
        assert_same_reading(outcome(lambda: read_run(bag)), old)
    unclosed = bag.with_name(bag.name + '_unclosed')
    unclosed.mkdir()
    shutil.copy(next(bag.glob('*.mcap')), unclosed / 'x.mcap')  # no metadata.yaml
    assert_same_reading(
        outcome(lambda: read_run(unclosed)), outcome(lambda: reference_read(unclosed))
    )


# -- bags holding every case -------------------------------------------------------------------


def _state(stamp: int, value: float, names: list[str] | None = None) -> bytes:
    names = names or state_names(JOINTS)
    k = len(names)
    base = value + np.arange(k)
    return encode_joint_state(stamp, names, base, base + 0.5, base + 0.25)


def _negative(data: bytes) -> bytes:
    return data[:4] + struct.pack('<i', -1) + data[8:]


#: What a step writes besides a clean sample and clean commands.
EXTRAS = [
    'resend',  # the sample again, same stamp, other values
    'resend_cmd',  # joint2's command again, same stamp, other value
    'garbage',  # bytes that are no JointState, on /joint_states and a command topic
    'short',  # a sample lacking joints
    'permuted',  # a sample with its entries in another order (usable, another layout)
    'negative',  # a sample with a negative stamp
    'wrong_joint',  # joint1's command naming joint3
    'no_cmd',  # joint3 sends no command this step
    'late_log',  # the sample logged at time 0 (read before everything of its stamp)
    'diagnostics',
]


@st.composite
def bag_plan(draw: st.DrawFn) -> dict[str, Any]:
    steps = draw(st.integers(1, 25))
    return {
        'steps': steps,
        'extras': [draw(st.sets(st.sampled_from(EXTRAS), max_size=3)) for _ in range(steps)],
        'cs_every': draw(st.sampled_from([0, 1, 3])),  # 0: no controller state
        'cs_joints': draw(st.sampled_from([JOINTS, JOINTS[:2]])),
        'windows': draw(st.sampled_from(['none', 'placeholder', 'both', 'real'])),
        'chunk': draw(st.sampled_from([300, 2_000, 2**20])),
        'values': draw(st.floats(-1e3, 1e3)),
        'run_info': draw(st.sampled_from([True, True, True, False])),
    }


def write_bag(path: Path, plan: dict[str, Any]) -> Path:
    v = plan['values']
    with BagWriter(path, JOINTS, chunk_size=plan['chunk']) as bag:
        if plan['run_info']:
            bag.write_run_info(0, INFO)
        if plan['windows'] in ('placeholder', 'both'):
            win = grid_window(
                T0_NOT_STARTED_NS, JOINTS, 0, PERIOD_NS, np.ones((3, 3)), np.zeros((3, 3))
            )
            bag.write_raw(REFERENCE, T0_NOT_STARTED_NS, encode_window(win))
        if plan['windows'] in ('real', 'both'):
            for k0 in range(0, plan['steps'], 4):
                pos = v + np.arange(15.0).reshape(5, 3) + k0
                win = grid_window(0, JOINTS, k0, PERIOD_NS, pos, -pos)
                bag.write_raw(REFERENCE, k0 * PERIOD_NS, encode_window(win))
        for k, extras in enumerate(plan['extras']):
            stamp = k * PERIOD_NS
            msgs = [(JOINT_STATES, _state(stamp, v + k))]
            for i, j in enumerate(JOINTS):
                if not (j == 'joint3' and 'no_cmd' in extras):
                    msgs.append(
                        (command_topic(j), encode_joint_state(stamp, [j], (), (), [v + i]))
                    )
            if plan['cs_every'] and k % plan['cs_every'] == 0:
                for j in plan['cs_joints']:
                    names = [f'{j}/{f}' for f in FIELDS]
                    vals = v + k + np.arange(len(FIELDS), dtype=float)
                    msgs.append(
                        (controller_state_topic(j), encode_joint_state(stamp, names, vals))
                    )
            if 'resend' in extras:
                msgs.append((JOINT_STATES, _state(stamp, v - k)))
            if 'resend_cmd' in extras:
                msgs.append(
                    (command_topic('joint2'), encode_joint_state(stamp, ['joint2'], (), (), [-v]))
                )
            if 'garbage' in extras:
                msgs += [(JOINT_STATES, b'\x00\x01\x00\x00\xff'), (command_topic('joint1'), b'')]
            if 'short' in extras:
                msgs.append((JOINT_STATES, encode_joint_state(stamp, ['joint1'], [v])))
            if 'permuted' in extras:
                names = state_names(JOINTS)[::-1]
                msgs.append((JOINT_STATES, _state(stamp + 1, v * 2, names)))
            if 'negative' in extras:
                msgs.append((JOINT_STATES, _negative(_state(stamp + 2, v))))
            if 'wrong_joint' in extras:
                wrong = encode_joint_state(stamp, ['joint3'], (), (), [9.0])
                msgs.append((command_topic('joint1'), wrong))
            bag.write_step(stamp, msgs)
            if 'late_log' in extras:
                bag.write_raw(JOINT_STATES, 0, _state(stamp + 3, -v))
            if 'diagnostics' in extras:
                diag = TYPESTORE.types['diagnostic_msgs/msg/DiagnosticArray']
                status = TYPESTORE.types['diagnostic_msgs/msg/DiagnosticStatus']
                kv = TYPESTORE.types['diagnostic_msgs/msg/KeyValue']
                header = TYPESTORE.types['std_msgs/msg/Header']
                time = TYPESTORE.types['builtin_interfaces/msg/Time']
                msg = diag(
                    header=header(stamp=time(sec=0, nanosec=stamp), frame_id=''),
                    status=[
                        status(
                            level=1,
                            name='x',
                            message=f'step {k}',
                            hardware_id='',
                            values=[kv(key='k', value=str(k))],
                        )
                    ],
                )
                bag.write('/diagnostics', stamp, msg)
    return path


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(plan=bag_plan())
def test_read_run_is_the_reference_reader_on_built_bags(plan: dict[str, Any]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        check_against_reference(write_bag(Path(tmp) / 'bag', plan))


def test_malformed_messages_are_counted_as_before(tmp_path: Path) -> None:
    """A bag with every malformed kind: the same counts in the warning as the reference."""
    plan = {
        'steps': 6,
        'extras': [set(EXTRAS)] * 6,
        'cs_every': 1,
        'cs_joints': JOINTS,
        'windows': 'both',
        'chunk': 2_000,
        'values': 0.5,
        'run_info': True,
    }
    bag = write_bag(tmp_path / 'bag', plan)
    new = outcome(lambda: read_run(bag))
    assert new[0] == 'run'
    [warning] = [w for w in new[2] if w.startswith(BagMalformedWarning.__name__)]
    assert f'{JOINT_STATES} 18' in warning  # garbage, short, negative: 3 a step
    assert f'{command_topic("joint1")} 12' in warning  # garbage, a wrong joint's name
    check_against_reference(bag)


def test_read_run_is_the_reference_reader_on_a_lockstep_bag(tmp_path: Path) -> None:
    sim = simulate(load_scenario('sim1'), tmp_path / 'sim', 0.3)
    check_against_reference(sim.bag)
