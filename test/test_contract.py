"""Property tests of the topic contract and its message conversions (fjr_msgs_py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from fjr_bringup.bag import ROSBAGS_CLASSES, TYPESTORE
from fjr_msgs_py import contract as c
from fjr_msgs_py.convert import (
    NS_PER_S,
    command_message,
    controller_state_message,
    controller_state_names,
    make_clock,
    make_joint_state,
    make_time,
    period_ns,
    plant_messages,
    read_command,
    read_joint_state,
    reference_message,
    stamp_to_ns,
)
from fjr_msgs_py.errors import ContractError

CLS = ROSBAGS_CLASSES
JS = c.JOINT_STATE_TYPE
FIELDS = ('position', 'velocity', 'effort')

# names CDR can carry: any non-surrogate code point except NUL
_name = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
                min_size=1, max_size=10)
_finite = st.floats(allow_nan=False, allow_infinity=False)
# builtin_interfaces/Time: int32 sec, uint32 nanosec
_cdr_ns = st.integers(0, (2**31 - 1) * NS_PER_S + NS_PER_S - 1)


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def _cdr(msg: object, typename: str = JS) -> object:
    return TYPESTORE.deserialize_cdr(TYPESTORE.serialize_cdr(msg, typename), typename)


@st.composite
def joint_state_case(draw: st.DrawFn) -> tuple:
    names = draw(st.lists(_name, min_size=1, max_size=8, unique=True))
    n = len(names)
    values = {f: draw(st.lists(_finite, min_size=n, max_size=n)) for f in FIELDS}
    order = draw(st.permutations(range(n)))  # message order
    wanted = draw(st.lists(st.sampled_from(names), min_size=1, max_size=n, unique=True))
    stamp = draw(_cdr_ns)
    return names, values, order, wanted, stamp


@settings(max_examples=150, deadline=None)
@given(case=joint_state_case(), through_cdr=st.booleans())
def test_joint_state_round_trip_exact(case: tuple, through_cdr: bool) -> None:
    names, values, order, wanted, stamp = case
    msg = make_joint_state(CLS, stamp, [names[i] for i in order],
                           *([values[f][i] for i in order] for f in FIELDS))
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
    (got,) = read_joint_state(msg, names, ['effort'], '/motor_currents')
    assert _bits(got) == _bits(np.array(eff))
    with pytest.raises(ContractError, match='/motor_currents: position has 0 values'):
        read_joint_state(msg, names, ['position'], '/motor_currents')


# -- malformed messages ------------------------------------------------------------------------

def _msg(names: list, pos: list, vel: list | None = None, eff: list | None = None) -> object:
    return make_joint_state(CLS, 0, names, pos, pos if vel is None else vel,
                            pos if eff is None else eff)


@pytest.mark.parametrize('field', FIELDS)
@pytest.mark.parametrize('length', [0, 2, 4])
def test_wrong_array_length_rejected(field: str, length: int) -> None:
    good = [1.0, 2.0, 3.0]
    arrays = {f: good for f in FIELDS}
    arrays[field] = [0.5] * length
    msg = make_joint_state(CLS, 0, ['a', 'b', 'c'], arrays['position'], arrays['velocity'],
                           arrays['effort'])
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
@given(bad=st.sampled_from([math.nan, math.inf, -math.inf]), where=st.integers(0, 2),
       field=st.sampled_from(FIELDS))
def test_non_finite_rejected(bad: float, where: int, field: str) -> None:
    arrays = {f: [1.0, 2.0, 3.0] for f in FIELDS}
    arrays[field] = list(arrays[field])
    arrays[field][where] = bad
    msg = _cdr(make_joint_state(CLS, 5, ['a', 'b', 'c'], arrays['position'],
                                arrays['velocity'], arrays['effort']))
    with pytest.raises(ContractError, match=f'{field} contains a non-finite value'):
        read_joint_state(msg, ['a', 'b', 'c'], FIELDS, 'T')
    # the other fields are still readable
    others = [f for f in FIELDS if f != field]
    got = read_joint_state(msg, ['c', 'a'], others, 'T')
    for arr in got:
        assert_array_equal(arr, [3.0, 1.0])


def test_contract_error_is_value_error() -> None:
    assert issubclass(ContractError, ValueError)


# -- stamps and periods ------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(ns=st.integers(0, 2**63))
def test_stamp_round_trip(ns: int) -> None:
    t = make_time(CLS, ns)
    assert 0 <= t.nanosec < NS_PER_S
    assert t.sec * NS_PER_S + t.nanosec == ns
    assert stamp_to_ns(t) == ns


@settings(max_examples=100, deadline=None)
@given(ns=_cdr_ns)
def test_stamp_round_trip_through_cdr(ns: int) -> None:
    t = _cdr(make_time(CLS, ns), 'builtin_interfaces/msg/Time')
    assert stamp_to_ns(t) == ns
    clock = _cdr(make_clock(CLS, ns), c.CLOCK_TYPE)
    assert stamp_to_ns(clock.clock) == ns


@pytest.mark.parametrize('ns', [-1, -NS_PER_S, -(2**40)])
def test_negative_stamp_rejected(ns: int) -> None:
    with pytest.raises(ContractError, match='negative'):
        make_time(CLS, ns)


@pytest.mark.parametrize('eps,ns', [(0.01, 10_000_000), (0.005, 5_000_000),
                                    (0.001, 1_000_000), (0.0005, 500_000), (1.0, NS_PER_S),
                                    (1e-9, 1)])
def test_period_ns_exact(eps: float, ns: int) -> None:
    p = period_ns(eps)
    assert type(p) is int and p == ns
    # stamps t_k = k * period_ns are integers: step 20 s / eps lands exactly on 20 s
    k = round(20.0 / eps) if eps >= 1e-4 else 0
    if k:
        assert k * p == 20 * NS_PER_S


@pytest.mark.parametrize('eps', [0.0, -0.001, 1e-10, 4.9e-10])
def test_period_ns_rejects_non_positive(eps: float) -> None:
    with pytest.raises(ContractError):
        period_ns(eps)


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


# -- messages of one step ----------------------------------------------------------------------

class _Sample:
    theta = np.array([0.1, 0.2])
    theta_dot = np.array([1.0, -2.0])
    joint_torque = np.array([3.0, 4.0])
    theta_m = np.array([10.0, 20.0])
    theta_m_dot = np.array([100.0, -200.0])
    motor_torque = np.array([0.3, 0.4])
    current = np.array([-1.5, 2.5])


def test_plant_reference_and_controller_messages() -> None:
    names = ['j1', 'j2']
    msgs = dict(plant_messages(CLS, 7, names, _Sample))
    assert list(msgs) == [c.JOINT_STATES, c.MOTOR_STATES, c.MOTOR_CURRENTS]
    js = _cdr(msgs[c.JOINT_STATES])
    pos, vel, eff = read_joint_state(js, ['j2', 'j1'], FIELDS)
    assert_array_equal(np.stack([pos, vel, eff]), [[0.2, 0.1], [-2.0, 1.0], [4.0, 3.0]])
    ms = _cdr(msgs[c.MOTOR_STATES])
    assert_array_equal(np.stack(read_joint_state(ms, names, FIELDS)),
                       [[10.0, 20.0], [100.0, -200.0], [0.3, 0.4]])
    mc = _cdr(msgs[c.MOTOR_CURRENTS])
    assert len(mc.position) == 0 and len(mc.velocity) == 0
    assert_array_equal(read_joint_state(mc, names, ['effort'])[0], [-1.5, 2.5])
    assert all(stamp_to_ns(m.header.stamp) == 7 for m in msgs.values())

    ref = _cdr(reference_message(CLS, 9, names, [0.5, 0.6], [0.7, 0.8]))
    assert_array_equal(np.stack(read_joint_state(ref, names, ['position', 'velocity'])),
                       [[0.5, 0.6], [0.7, 0.8]])

    class Out:
        u_unclipped, vd_hat, theta_md, theta_md_dot, error, integral, saturated = (
            60.0, -1.0, 2.0, 3.0, 0.01, 0.001, True)

    cs = _cdr(controller_state_message(CLS, 9, 'j1', Out))
    assert list(cs.name) == controller_state_names('j1') == [
        f'j1/{f}' for f, _ in c.CONTROLLER_STATE_FIELDS]
    assert_array_equal(cs.position, [60.0, -1.0, 2.0, 3.0, 0.01, 0.001, 1.0])


# -- the topic list ----------------------------------------------------------------------------

@pytest.mark.parametrize('joints', [('joint1', 'joint2', 'joint3'), ('a',), ()])
def test_contract_topics_each_once_with_standard_types(joints: tuple) -> None:
    topics = c.contract_topics(joints)
    names = [t.name for t in topics]
    assert len(names) == len(set(names))
    expected = {'/clock', '/joint_states', '/motor_states', '/motor_currents', '/reference',
                '/diagnostics', '/fjr/run_info'}
    for j in joints:
        expected |= {f'/{j}/voltage_command', f'/{j}/controller_state'}
    assert set(names) == expected
    standard = {'sensor_msgs/msg/JointState', 'rosgraph_msgs/msg/Clock',
                'diagnostic_msgs/msg/DiagnosticArray', 'std_msgs/msg/String'}
    by_name = {t.name: t for t in topics}
    for t in topics:
        assert t.msgtype in standard and t.msgtype in TYPESTORE.types, t
        assert t.description
    assert by_name['/clock'].msgtype == 'rosgraph_msgs/msg/Clock'
    assert by_name['/diagnostics'].msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
    assert by_name['/fjr/run_info'].msgtype == 'std_msgs/msg/String'
    for name in expected - {'/clock', '/diagnostics', '/fjr/run_info'}:
        assert by_name[name].msgtype == 'sensor_msgs/msg/JointState', name
        assert by_name[name].qos.reliable
    assert by_name['/fjr/run_info'].qos.transient_local
    assert by_name['/fjr/run_info'].qos.depth == 1


def test_topic_helpers() -> None:
    assert c.command_topic('joint2') == '/joint2/voltage_command'
    assert c.controller_state_topic('joint2') == '/joint2/controller_state'
    assert c.controller_node_name('joint2') == 'joint2_controller'


@given(st.lists(st.tuples(st.integers(0, 2**40),
                          st.lists(st.floats(allow_nan=False), min_size=3, max_size=3)),
                min_size=1, max_size=20))
def test_batch_decode_equals_one_by_one(rows) -> None:
    from fjr_msgs_py.cdr import decode_joint_state, decode_joint_states, encode_joint_state
    names = ['joint1', 'joint2', 'joint3']
    datas = [encode_joint_state(s, names, v, v[::-1]) for s, v in rows]
    stamps, got_names, pos, vel, eff = decode_joint_states(datas)
    assert got_names == names
    for i, data in enumerate(datas):
        s, _, p, v, e = decode_joint_state(data)
        assert stamps[i] == s
        np.testing.assert_array_equal(pos[i], p)
        np.testing.assert_array_equal(vel[i], v)
        assert eff.shape == (len(datas), 0) and e.size == 0


def test_batch_decode_refuses_mixed_layouts() -> None:
    from fjr_msgs_py.cdr import decode_joint_states, encode_joint_state
    a = encode_joint_state(0, ['joint1', 'joint2'], [1.0, 2.0])
    b = encode_joint_state(1, ['joint2', 'joint1'], [1.0, 2.0])  # same size, other names
    c = encode_joint_state(2, ['joint1'], [1.0])
    assert decode_joint_states([a, b]) is None
    assert decode_joint_states([a, c]) is None
