"""Property tests of the topic contract (fjr_msgs_py/contract.py).

The contract: one ``/joint_states`` sample (joints, then ``<joint>_motor`` entries),
``/reference`` as trajectory_msgs/JointTrajectory windows on the control grid, voltage
commands and controller states as JointState. Every reader must reject malformed input with
ContractError only. The codecs: test_cdr.py, test_convert.py, test_reference.py.
"""

from __future__ import annotations

import math

from contract_cases import (
    CLS,
    FIELDS,
    TRAJ,
    _bits,
    _cdr,
    _cdr_ns,
    _finite,
    _joints,
    _name,
    joint_state_case,
)
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from message_reference import command_message, make_joint_state, read_command, read_joint_state
import numpy as np
from numpy.testing import assert_array_equal
import pytest

from fjr_bag.bag_write import TYPESTORE
from fjr_msgs_py import contract as c
from fjr_msgs_py import convert
from fjr_msgs_py.cdr import ContractEncoder
from fjr_msgs_py.convert import stamp_to_ns
from fjr_msgs_py.errors import ContractError


@settings(max_examples=150, deadline=None)
@given(case=joint_state_case(), through_cdr=st.booleans())
def test_joint_state_round_trip_exact(case: tuple, through_cdr: bool) -> None:
    names, values, order, wanted, stamp = case
    msg = make_joint_state(
        CLS, stamp, [names[i] for i in order], *([values[f][i] for i in order] for f in FIELDS)
    )
    if through_cdr:
        msg = _cdr(msg)
    assert stamp_to_ns(msg.header.stamp) == stamp
    got = read_joint_state(msg, wanted, FIELDS, '/joint_states')
    assert len(got) == 3
    for f, arr in zip(FIELDS, got):
        want = np.array([values[f][names.index(j)] for j in wanted])
        assert arr.shape == (len(wanted),)
        assert _bits(arr) == _bits(want), f  # bit-exact, -0.0 included
    # the requested field order is honoured
    eff, pos = read_joint_state(msg, wanted, ('effort', 'position'))
    assert _bits(eff) == _bits(got[2]) and _bits(pos) == _bits(got[0])


@settings(max_examples=50, deadline=None)
@given(names=st.lists(_name, min_size=1, max_size=5, unique=True), data=st.data())
def test_empty_fields_allowed_when_not_read(names: list, data: st.DataObject) -> None:
    eff = data.draw(st.lists(_finite, min_size=len(names), max_size=len(names)))
    msg = _cdr(make_joint_state(CLS, 0, names, effort=eff))
    (got,) = read_joint_state(msg, names, ['effort'], '/joint_states')
    assert _bits(got) == _bits(np.array(eff))
    with pytest.raises(ContractError, match='/joint_states: position has 0 values'):
        read_joint_state(msg, names, ['position'], '/joint_states')


# -- malformed messages ------------------------------------------------------------------------


def _msg(names: list, pos: list, vel: list | None = None, eff: list | None = None) -> object:
    return make_joint_state(
        CLS, 0, names, pos, pos if vel is None else vel, pos if eff is None else eff
    )


@pytest.mark.parametrize('field', FIELDS)
@pytest.mark.parametrize('length', [0, 2, 4])
def test_wrong_array_length_rejected(field: str, length: int) -> None:
    good = [1.0, 2.0, 3.0]
    arrays = {f: good for f in FIELDS}
    arrays[field] = [0.5] * length
    msg = make_joint_state(
        CLS, 0, ['a', 'b', 'c'], arrays['position'], arrays['velocity'], arrays['effort']
    )
    with pytest.raises(ContractError, match=f'T: {field} has {length} values, expected 3'):
        read_joint_state(msg, ['a'], FIELDS, 'T')


def test_missing_name_rejected_and_named() -> None:
    msg = _msg(['a', 'b'], [1.0, 2.0])
    with pytest.raises(ContractError, match=r"\['c'\] missing"):
        read_joint_state(msg, ['a', 'c'], ['position'], 'T')


def test_duplicate_name_rejected() -> None:
    msg = _msg(['a', 'b', 'a'], [1.0, 2.0, 3.0])
    with pytest.raises(ContractError, match='duplicate'):
        read_joint_state(msg, ['b'], ['position'], 'T')


@settings(max_examples=60, deadline=None)
@given(
    bad=st.sampled_from([math.nan, math.inf, -math.inf]),
    where=st.integers(0, 2),
    field=st.sampled_from(FIELDS),
)
def test_non_finite_rejected(bad: float, where: int, field: str) -> None:
    arrays = {f: [1.0, 2.0, 3.0] for f in FIELDS}
    arrays[field] = list(arrays[field])
    arrays[field][where] = bad
    msg = _cdr(
        make_joint_state(
            CLS, 5, ['a', 'b', 'c'], arrays['position'], arrays['velocity'], arrays['effort']
        )
    )
    with pytest.raises(ContractError, match=f'{field} contains a non-finite value'):
        read_joint_state(msg, ['a', 'b', 'c'], FIELDS, 'T')
    # the other fields are still readable
    others = [f for f in FIELDS if f != field]
    got = read_joint_state(msg, ['c', 'a'], others, 'T')
    for arr in got:
        assert_array_equal(arr, [3.0, 1.0])


def test_contract_error_is_value_error() -> None:
    assert issubclass(ContractError, ValueError)


# -- commands ----------------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(v=_finite, joint=_name, stamp=_cdr_ns)
def test_command_round_trip(v: float, joint: str, stamp: int) -> None:
    msg = _cdr(command_message(CLS, stamp, joint, v))
    got = read_command(msg, joint, 'cmd')
    assert type(got) is float and _bits(np.array(got)) == _bits(np.array(v))
    assert stamp_to_ns(msg.header.stamp) == stamp
    assert len(msg.position) == 0 and len(msg.velocity) == 0


@settings(max_examples=50, deadline=None)
@given(joint=_name, other=_name)
def test_read_command_name_mismatch(joint: str, other: str) -> None:
    assume(joint != other)
    with pytest.raises(ContractError, match='expected name'):
        read_command(command_message(CLS, 0, other, 1.0), joint)
    two = make_joint_state(CLS, 0, [joint, other], effort=[1.0, 2.0])
    with pytest.raises(ContractError, match='expected name'):
        read_command(two, joint)


@pytest.mark.parametrize('effort', [[], [1.0, 2.0], [math.nan], [math.inf]])
def test_read_command_bad_effort(effort: list) -> None:
    msg = make_joint_state(CLS, 0, ['joint1'], effort=effort)
    with pytest.raises(ContractError):
        read_command(msg, 'joint1')


@settings(max_examples=60, deadline=None)
@given(joints=_joints)
def test_state_names_joints_then_motors(joints: list) -> None:
    names = c.state_names(joints)
    n = len(joints)
    assert names[:n] == joints
    assert names[n:] == [c.motor_name(j) for j in joints] == [f'{j}_motor' for j in joints]
    assert c.MOTOR_SUFFIX == '_motor'
    assert c.state_names(tuple(joints)) == names
    assert len(set(names)) == 2 * n


@pytest.mark.parametrize(
    'joints',
    [
        ['joint1', 'joint1_motor', 'joint3'],
        ['joint1_motor', 'joint2', 'joint1'],
        ['j', 'j_motor', 'j_motor_motor'],
        ['joint1', 'joint2', 'joint1_applied'],  # the applied-voltage entries too
    ],
)
def test_plant_params_reject_joint_named_like_a_motor(joints: list) -> None:
    """Joints ['j', 'j_motor'] would put 'j_motor' twice in /joint_states, which every
    JointStateReader rejects (duplicate names): the plant refuses such joint names."""
    import dataclasses

    from fjr_robot.errors import PlantParameterError
    from fjr_sim.scenario import load_scenario

    good = load_scenario('sim1').plant_params()
    assert len(good.joint_names) == len(joints)
    assert len(set(c.state_names(good.joint_names))) == 2 * len(joints)
    other = ('a', 'a_motor_', 'motor')  # no joint is another's motor: accepted
    assert dataclasses.replace(good, joint_names=other).joint_names == other
    # state_names stays a pure helper: the collision is the parameters' to reject
    names = c.state_names(joints) + c.applied_names(joints)
    assert len(set(names)) < len(names)
    with pytest.raises(PlantParameterError, match='joint_names'):
        dataclasses.replace(good, joint_names=tuple(joints))


# -- the topic list ----------------------------------------------------------------------------


@pytest.mark.parametrize('joints', [('joint1', 'joint2', 'joint3'), ('a',), ()])
def test_contract_topics_each_once_with_standard_types(joints: tuple) -> None:
    topics = c.contract_topics(joints)
    names = [t.name for t in topics]
    assert len(names) == len(set(names))
    expected = {
        '/joint_states',
        '/reference',
        '/diagnostics',
        '/fjr/run_info',
        '/robot_description',
        '/tf',
    }
    for j in joints:
        expected |= {f'/{j}/voltage_command', f'/{j}/controller_state'}
    assert set(names) == expected  # no /clock (the stamps carry it), no motor topics
    by_name = {t.name: t for t in topics}
    for t in topics:
        assert t.msgtype in TYPESTORE.types, t
        assert t.description
    assert TRAJ == 'trajectory_msgs/msg/JointTrajectory'
    assert by_name['/reference'].msgtype == TRAJ
    assert by_name['/reference'].qos == c.REFERENCE_QOS
    assert c.REFERENCE_QOS.reliable and c.REFERENCE_QOS.transient_local
    assert by_name['/diagnostics'].msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
    assert by_name['/fjr/run_info'].msgtype == 'std_msgs/msg/String'
    assert by_name['/fjr/run_info'].qos.transient_local
    assert by_name['/fjr/run_info'].qos.depth == 1
    assert by_name['/robot_description'].msgtype == 'std_msgs/msg/String'
    assert by_name['/robot_description'].qos.transient_local
    assert by_name['/tf'].msgtype == 'tf2_msgs/msg/TFMessage' and not by_name['/tf'].live
    for name in expected - {
        '/reference',
        '/diagnostics',
        '/fjr/run_info',
        '/robot_description',
        '/tf',
    }:
        assert by_name[name].msgtype == 'sensor_msgs/msg/JointState', name
        assert by_name[name].qos == c.STREAM_QOS and c.STREAM_QOS.reliable
        assert not by_name[name].qos.transient_local


def test_old_contract_is_gone() -> None:
    for name in ('MOTOR_STATES', 'MOTOR_CURRENTS'):
        assert not hasattr(c, name)
    assert not hasattr(convert, 'reference_message')
    assert not hasattr(ContractEncoder, 'plant') and not hasattr(ContractEncoder, 'reference')


def test_topic_helpers() -> None:
    assert c.command_topic('joint2') == '/joint2/voltage_command'
    assert c.controller_state_topic('joint2') == '/joint2/controller_state'
    assert c.controller_node_name('joint2') == 'joint2_controller'
    assert c.motor_name('joint2') == 'joint2_motor'
    assert c.reader_qos('realtime') == c.REALTIME_READER_QOS
    assert not c.REALTIME_READER_QOS.reliable and c.REALTIME_READER_QOS.depth == 1
    assert c.reader_qos('lockstep') == c.LOCKSTEP_READER_QOS
    assert c.LOCKSTEP_READER_QOS.reliable
    assert set(c.MODES) == {'lockstep', 'realtime'}
