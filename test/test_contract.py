"""Property tests of the topic contract, its conversions and CDR codecs (fjr_msgs_py).

The contract: one ``/joint_states`` sample (joints, then ``<joint>_motor`` entries),
``/reference`` as trajectory_msgs/JointTrajectory windows on the control grid, voltage
commands and controller states as JointState. Every hand-written encoder must be byte-identical
to rosbags' serialiser; every reader must reject malformed input with ContractError only.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from fjr_bag.bag_write import ROSBAGS_CLASSES, TYPESTORE
from fjr_msgs_py import contract as c
from fjr_msgs_py import convert
from fjr_msgs_py.cdr import (
    ContractEncoder,
    decode_joint_state,
    decode_joint_states,
    encode_joint_state,
    JointStateReader,
)
from fjr_msgs_py.convert import make_time, NS_PER_S, period_ns, stamp_to_ns
from fjr_msgs_py.errors import ContractError
from message_reference import (command_message, controller_state_message,
                               controller_state_names, make_clock, make_joint_state,
                               plant_messages, read_command, read_joint_state)
from fjr_msgs_py.reference import (
    decode_window,
    encode_window,
    grid_window,
    ReferenceTrack,
    ReferenceWindow,
)

CLS = ROSBAGS_CLASSES
JS = c.JOINT_STATE_TYPE
TRAJ = c.TRAJECTORY_TYPE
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
    (got,) = read_joint_state(msg, names, ['effort'], '/joint_states')
    assert _bits(got) == _bits(np.array(eff))
    with pytest.raises(ContractError, match='/joint_states: position has 0 values'):
        read_joint_state(msg, names, ['position'], '/joint_states')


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

CS_FIELDS = [f for f, _ in c.CONTROLLER_STATE_FIELDS]
SAMPLE_FIELDS = ('theta', 'theta_dot', 'joint_torque', 'theta_m', 'theta_m_dot', 'current')


class _Sample:
    """A ``PlantSample``-like object: arrays (n,) per field."""

    def __init__(self, arrays: list[np.ndarray]) -> None:
        for f, a in zip(SAMPLE_FIELDS, arrays):
            setattr(self, f, np.asarray(a, dtype=float))


def _ser(msg: object, typename: str = JS) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, typename))


# joint lists whose /joint_states names are all distinct (PlantParams rejects the others: see
# test_plant_params_reject_joint_named_like_a_motor)
_joints = st.lists(_name, min_size=1, max_size=4, unique=True).filter(
    lambda js: len(set(c.state_names(js))) == 2 * len(js))


@st.composite
def plant_sample(draw: st.DrawFn) -> tuple[list[str], _Sample]:
    joints = draw(_joints)
    n = len(joints)
    return joints, _Sample([np.array(draw(st.lists(_finite, min_size=n, max_size=n)))
                            for _ in SAMPLE_FIELDS])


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


@pytest.mark.parametrize('joints', [['joint1', 'joint1_motor', 'joint3'],
                                    ['joint1_motor', 'joint2', 'joint1'],
                                    ['j', 'j_motor', 'j_motor_motor']])
def test_plant_params_reject_joint_named_like_a_motor(joints: list) -> None:
    """Joints ['j', 'j_motor'] would put 'j_motor' twice in /joint_states, which every
    JointStateReader rejects (duplicate names): the plant refuses such joint names."""
    import dataclasses
    from fjr_sim.scenario import load_scenario
    from fjr_plant.errors import PlantParameterError
    good = load_scenario('sim1').plant_params()
    assert len(good.joint_names) == len(joints)
    assert len(set(c.state_names(good.joint_names))) == 2 * len(joints)
    other = ('a', 'a_motor_', 'motor')  # no joint is another's motor: accepted
    assert dataclasses.replace(good, joint_names=other).joint_names == other
    # state_names stays a pure helper: the collision is the parameters' to reject
    assert len(set(c.state_names(joints))) < 2 * len(joints)
    with pytest.raises(PlantParameterError, match='joint_names'):
        dataclasses.replace(good, joint_names=tuple(joints))


@settings(max_examples=80, deadline=None)
@given(case=plant_sample(), stamp=_cdr_ns, data=st.data())
def test_plant_messages_one_joint_states_sample(case: tuple, stamp: int,
                                                data: st.DataObject) -> None:
    joints, sample = case
    msgs = plant_messages(CLS, stamp, joints, sample)
    assert [topic for topic, _ in msgs] == [c.JOINT_STATES]
    raw = _ser(msgs[0][1])
    # the nodes' and the simulator's fast encoder writes the very same bytes
    assert ContractEncoder(joints, CS_FIELDS).state(stamp, sample) == raw
    js = TYPESTORE.deserialize_cdr(raw, JS)
    assert stamp_to_ns(js.header.stamp) == stamp and js.header.frame_id == ''
    assert list(js.name) == c.state_names(joints)
    motors = [c.motor_name(j) for j in joints]
    for names, fields in ((joints, ('theta', 'theta_dot', 'joint_torque')),
                          (motors, ('theta_m', 'theta_m_dot', 'current'))):
        got = read_joint_state(js, names, FIELDS, c.JOINT_STATES)
        for arr, f in zip(got, fields):
            assert _bits(arr) == _bits(getattr(sample, f)), f
    # a controller's view: its joint and its motor, from the raw bytes
    i = data.draw(st.integers(0, len(joints) - 1))
    s, pos, vel, eff = JointStateReader([joints[i], motors[i]], c.JOINT_STATES).read(raw)
    assert s == stamp
    assert _bits(pos) == _bits(np.array([sample.theta[i], sample.theta_m[i]]))
    assert _bits(vel) == _bits(np.array([sample.theta_dot[i], sample.theta_m_dot[i]]))
    assert _bits(eff) == _bits(np.array([sample.joint_torque[i], sample.current[i]]))


class _Out:
    u_unclipped, vd_hat, theta_md, theta_md_dot, error, integral, saturated = (
        60.0, -1.0, 2.0, 3.0, 0.01, 0.001, True)


def test_step_messages_example() -> None:
    names = ['j1', 'j2']
    sample = _Sample([[0.1, 0.2], [1.0, -2.0], [3.0, 4.0], [10.0, 20.0], [100.0, -200.0],
                      [-1.5, 2.5]])
    ((topic, msg),) = plant_messages(CLS, 7, names, sample)
    js = _cdr(msg)
    assert topic == c.JOINT_STATES and stamp_to_ns(js.header.stamp) == 7
    assert list(js.name) == ['j1', 'j2', 'j1_motor', 'j2_motor']
    assert_array_equal(js.position, [0.1, 0.2, 10.0, 20.0])
    assert_array_equal(js.velocity, [1.0, -2.0, 100.0, -200.0])
    assert_array_equal(js.effort, [3.0, 4.0, -1.5, 2.5])
    pos, vel, eff = read_joint_state(js, ['j2_motor', 'j1'], FIELDS)
    assert_array_equal(np.stack([pos, vel, eff]), [[20.0, 0.1], [-200.0, 1.0], [2.5, 3.0]])

    cs = _cdr(controller_state_message(CLS, 9, 'j1', _Out))
    assert list(cs.name) == controller_state_names('j1') == [
        f'j1/{f}' for f, _ in c.CONTROLLER_STATE_FIELDS]
    assert_array_equal(cs.position, [60.0, -1.0, 2.0, 3.0, 0.01, 0.001, 1.0])
    assert len(cs.velocity) == 0 and len(cs.effort) == 0


@settings(max_examples=60, deadline=None)
@given(joint=_name, v=st.floats(), stamp=_cdr_ns,
       values=st.lists(st.floats(), min_size=len(CS_FIELDS) - 1,
                       max_size=len(CS_FIELDS) - 1), saturated=st.booleans())
def test_encoder_command_and_controller_state_match_rosbags(joint: str, v: float, stamp: int,
                                                            values: list,
                                                            saturated: bool) -> None:
    enc = ContractEncoder([joint], CS_FIELDS)
    assert enc.command(joint, stamp, v) == _ser(command_message(CLS, stamp, joint, v))
    out = type('Out', (), dict(zip(CS_FIELDS, [*values, saturated])))
    assert enc.controller_state(joint, stamp, out) == _ser(
        controller_state_message(CLS, stamp, joint, out))


@settings(max_examples=100, deadline=None)
@given(names=st.lists(_name, max_size=6), stamp=_cdr_ns, data=st.data())
def test_encode_joint_state_matches_rosbags(names: list, stamp: int,
                                            data: st.DataObject) -> None:
    arrays = [data.draw(st.lists(st.floats(), max_size=8)) for _ in FIELDS]  # any length
    raw = encode_joint_state(stamp, names, *arrays)
    assert raw == _ser(make_joint_state(CLS, stamp, names, *arrays))
    got_stamp, got_names, *got = decode_joint_state(raw)
    assert got_stamp == stamp and got_names == names
    for arr, want in zip(got, arrays):
        assert _bits(arr) == _bits(np.array(want, dtype=float))


# -- the topic list ----------------------------------------------------------------------------

@pytest.mark.parametrize('joints', [('joint1', 'joint2', 'joint3'), ('a',), ()])
def test_contract_topics_each_once_with_standard_types(joints: tuple) -> None:
    topics = c.contract_topics(joints)
    names = [t.name for t in topics]
    assert len(names) == len(set(names))
    expected = {'/joint_states', '/reference', '/diagnostics', '/fjr/run_info',
                '/robot_description', '/tf'}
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
    for name in expected - {'/reference', '/diagnostics', '/fjr/run_info', '/robot_description',
                            '/tf'}:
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


# -- batch decoding ----------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**40),
                          st.lists(st.floats(allow_nan=False), min_size=3, max_size=3)),
                min_size=1, max_size=20))
def test_batch_decode_equals_one_by_one(rows: list) -> None:
    names = ['joint1', 'joint2', 'joint3']
    datas = [encode_joint_state(s, names, v, v[::-1]) for s, v in rows]
    stamps, got_names, pos, vel, eff = decode_joint_states(datas)
    assert got_names == names
    for i, data in enumerate(datas):
        s, _, p, v, e = decode_joint_state(data)
        assert stamps[i] == s
        assert_array_equal(pos[i], p)
        assert_array_equal(vel[i], v)
        assert eff.shape == (len(datas), 0) and e.size == 0


def test_batch_decode_refuses_mixed_layouts() -> None:
    a = encode_joint_state(0, ['joint1', 'joint2'], [1.0, 2.0])
    b = encode_joint_state(1, ['joint2', 'joint1'], [1.0, 2.0])  # same size, other names
    one = encode_joint_state(2, ['joint1'], [1.0])
    assert decode_joint_states([a, b]) is None
    assert decode_joint_states([a, one]) is None


# -- JointStateReader --------------------------------------------------------------------------

def _outcome(reader: JointStateReader, data: bytes) -> object:
    """What a reader makes of ``data``: 'rejected', or the stamp and the arrays' bits."""
    try:
        stamp, *arrays = reader.read(data)
    except ContractError:
        return 'rejected'
    assert type(stamp) is int
    for arr in arrays:
        assert arr.dtype == np.float64 and arr.shape == (len(reader.wanted),)
    return (stamp, *(_bits(a) for a in arrays))


@settings(max_examples=120, deadline=None)
@given(case=joint_state_case(), present=st.tuples(st.booleans(), st.booleans(),
                                                  st.booleans()))
def test_reader_reads_wanted_entries_exactly(case: tuple, present: tuple) -> None:
    names, values, order, wanted, stamp = case
    arrays = [[values[f][i] for i in order] if keep else [] for f, keep in zip(FIELDS, present)]
    raw = encode_joint_state(stamp, [names[i] for i in order], *arrays)
    reader = JointStateReader(wanted, '/joint_states')
    for _ in range(2):  # the first read learns the layout, the second uses it
        got_stamp, *got = reader.read(raw)
        assert got_stamp == stamp
        for f, keep, arr in zip(FIELDS, present, got):
            if keep:  # bit-exact, -0.0 included
                assert _bits(arr) == _bits(np.array([values[f][names.index(j)]
                                                     for j in wanted])), f
            else:  # an empty array reads as NaN
                assert arr.shape == (len(wanted),) and np.all(np.isnan(arr)), f
    if all(present):  # agrees with the message-object reader
        msg = TYPESTORE.deserialize_cdr(raw, JS)
        for arr, want in zip(reader.read(raw)[1:], read_joint_state(msg, wanted, FIELDS)):
            assert _bits(arr) == _bits(want)


_LAYOUTS = [['a', 'b', 'c'], ['c', 'a', 'b'], ['a', 'b'], ['a', 'b', 'c', 'd'],
            ['b', 'a', 'a'], ['a', 'bb', 'c'], ['c', 'b', 'x'], []]


@st.composite
def reader_message(draw: st.DrawFn) -> bytes:
    """JointState CDR of a few layouts, some malformed: lengths, values, stamps, bytes."""
    names = draw(st.sampled_from(_LAYOUTS))
    n = len(names)
    lengths = [draw(st.sampled_from([n, n, n, 0, n + 1] + ([n - 1] if n else [])))
               for _ in FIELDS]
    arrays = [draw(st.lists(st.floats(-1e3, 1e3), min_size=k, max_size=k)) for k in lengths]
    if draw(st.integers(0, 4)) == 0 and any(lengths):  # one non-finite value somewhere
        f = draw(st.sampled_from([i for i, k in enumerate(lengths) if k]))
        arrays[f][draw(st.integers(0, lengths[f] - 1))] = draw(
            st.sampled_from([math.nan, math.inf, -math.inf]))
    stamp = draw(st.one_of(_cdr_ns, st.integers(-(2**31) * NS_PER_S, -1)))
    data = bytearray(encode_joint_state(stamp, names, *arrays))
    kind = draw(st.sampled_from(['clean'] * 4 + ['flip', 'truncate', 'extend']))
    if kind == 'flip':  # any byte, the encapsulation header included
        data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
    elif kind == 'truncate':
        del data[draw(st.integers(0, len(data) - 1)):]
    elif kind == 'extend':
        data += draw(st.binary(min_size=1, max_size=16))
    return bytes(data)


@settings(max_examples=200, deadline=None)
@given(wanted=st.sampled_from([['a'], ['c', 'a'], ['b', 'a', 'c'], [], ['a', 'd'], ['x'],
                                ['a', 'b', 'c'], ['a', 'b']]),
       msgs=st.lists(reader_message(), min_size=1, max_size=12), exact=st.booleans())
def test_reader_cached_layout_equals_fresh_reader(wanted: list, msgs: list,
                                                  exact: bool) -> None:
    """One reader over messages of mixed layouts == a fresh reader per message."""
    shared = JointStateReader(wanted, 'T', exact=exact)
    for data in msgs:
        assert _outcome(shared, data) == _outcome(JointStateReader(wanted, 'T', exact=exact),
                                                  data)


_GOOD = (['a', 'b'], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])


@pytest.mark.parametrize('cached', [False, True], ids=['first', 'cached'])
@pytest.mark.parametrize('data,match', [
    (encode_joint_state(1, ['a', 'c'], [1.0, 2.0]), r"T: joint\(s\) \['b'\] missing"),
    (encode_joint_state(1, [], []), r"\['a', 'b'\] missing"),
    (encode_joint_state(1, ['a', 'b', 'a'], [1.0] * 3), 'T: duplicate joint names'),
    (encode_joint_state(1, ['a', 'b'], [1.0] * 3), 'T: 3 values for 2 names'),
    (encode_joint_state(1, ['a', 'b'], [1.0], [1.0, 1.0]), 'T: 1 values for 2 names'),
    (encode_joint_state(1, ['a', 'b'], [1.0, 2.0], [3.0, math.nan], [5.0, 6.0]),
     'T: non-finite value'),
    (encode_joint_state(1, ['a', 'b'], [1.0, 2.0], [3.0, 4.0], [-math.inf, 6.0]),
     'T: non-finite value'),
    (encode_joint_state(-1, *_GOOD), 'negative stamp'),
    (encode_joint_state(-(2**31) * NS_PER_S, *_GOOD), 'negative stamp'),
    (encode_joint_state(1, *_GOOD)[:-1], 'truncated'),
    (b'', 'malformed'), (b'\x00\x01\x00\x00', 'malformed'),
])
def test_reader_rejects(data: bytes, match: str, cached: bool) -> None:
    reader = JointStateReader(['a', 'b'], 'T')
    good = encode_joint_state(2, *_GOOD)
    if cached:  # the bad message may share the layout just learned
        reader.read(good)
    with pytest.raises(ContractError, match=match):
        reader.read(data)
    stamp, pos, vel, eff = reader.read(good)  # not poisoned
    assert stamp == 2
    assert_array_equal(np.stack([pos, vel, eff]), [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])


def test_reader_rejects_foreign_encapsulation() -> None:
    good = encode_joint_state(1, *_GOOD)
    for head in (b'\x00\x00', b'\x01\x01', b'\x00\x03'):  # big endian, not CDR, XCDR2
        with pytest.raises(ContractError, match='not little-endian'):
            JointStateReader(['a'], 'T').read(head + good[2:])


def test_reader_checks_only_the_entries_it_reads() -> None:
    reader = JointStateReader(['a'], 'T')
    for _ in range(2):  # first and cached read
        stamp, pos, _, _ = reader.read(encode_joint_state(3, ['a', 'b'], [1.0, math.nan],
                                                          [1.0, math.inf], [1.0, 1e308]))
        assert stamp == 3 and pos.tolist() == [1.0]


def test_reader_cached_rejects_big_endian_like_fresh() -> None:
    """Regression: the cached layout compares the encapsulation header (bytes 0-3) too."""
    good = encode_joint_state(1, *_GOOD)
    reader = JointStateReader(['a'], 'T')
    reader.read(good)
    for head in (b'\x00\x00', b'\x01\x01', b'\x00\x03'):  # a fresh reader rejects these
        assert _outcome(reader, head + good[2:]) == 'rejected'
        with pytest.raises(ContractError, match='not little-endian'):
            reader.read(head + good[2:])
    assert _outcome(reader, good) == _outcome(JointStateReader(['a'], 'T'), good)


@pytest.mark.parametrize('cached', [False, True], ids=['first', 'cached'])
def test_reader_exact_requires_exactly_the_wanted_names(cached: bool) -> None:
    reader = JointStateReader(['a', 'b'], 'T', exact=True)
    good = encode_joint_state(2, *_GOOD)
    if cached:
        reader.read(good)
    for names in (['b', 'a'], ['a'], ['a', 'b', 'c'], ['c', 'a', 'b'], ['a', 'c'], []):
        k = len(names)
        with pytest.raises(ContractError, match='T: '):
            reader.read(encode_joint_state(2, names, [1.0] * k, [1.0] * k, [1.0] * k))
        assert _outcome(reader, good) == (2, _bits(np.array([1.0, 2.0])),
                                          _bits(np.array([3.0, 4.0])),
                                          _bits(np.array([5.0, 6.0])))
    with pytest.raises(ContractError, match=r"T: expected name \['a', 'b'\]"):
        reader.read(encode_joint_state(2, ['a', 'b', 'c'], [1.0] * 3))
    # not exact: extra entries and any order are fine
    loose = JointStateReader(['a', 'b'], 'T')
    assert loose.read(encode_joint_state(2, ['c', 'b', 'a'], [3.0, 2.0, 1.0]))[1].tolist() == [
        1.0, 2.0]


# -- reference windows -------------------------------------------------------------------------

def _traj_msg(t0_ns: int, names: list, points: list, frame_id: str = '') -> object:
    """A rosbags JointTrajectory; points ``(positions, velocities, accelerations, effort,
    time_from_start_ns)``."""
    t = TYPESTORE.types
    pts = [t['trajectory_msgs/msg/JointTrajectoryPoint'](
        positions=np.asarray(p, dtype=float), velocities=np.asarray(v, dtype=float),
        accelerations=np.asarray(a, dtype=float), effort=np.asarray(e, dtype=float),
        time_from_start=t['builtin_interfaces/msg/Duration'](sec=s // NS_PER_S,
                                                           nanosec=s % NS_PER_S))
        for p, v, a, e, s in points]
    header = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
        sec=t0_ns // NS_PER_S, nanosec=t0_ns % NS_PER_S), frame_id=frame_id)
    return t[TRAJ](header=header, joint_names=list(names), points=pts)


def _window_cdr(win: ReferenceWindow) -> bytes:
    """rosbags' serialisation of a window (empty accelerations and effort)."""
    return _ser(_traj_msg(win.t0_ns, list(win.joint_names), [
        (win.positions[i], win.velocities[i], [], [], int(win.tfs_ns[i]))
        for i in range(win.tfs_ns.shape[0])]), TRAJ)


def _same_window(a: ReferenceWindow, b: ReferenceWindow) -> None:
    assert a.t0_ns == b.t0_ns and a.joint_names == b.joint_names
    assert a.tfs_ns.dtype == b.tfs_ns.dtype == np.int64
    assert_array_equal(a.tfs_ns, b.tfs_ns)
    assert a.positions.shape == b.positions.shape
    assert _bits(a.positions) == _bits(b.positions)
    assert _bits(a.velocities) == _bits(b.velocities)


@st.composite
def windows(draw: st.DrawFn, min_joints: int = 1, max_joints: int = 5) -> ReferenceWindow:
    names = draw(st.lists(_name, min_size=min_joints, max_size=max_joints, unique=True))
    m, n = draw(st.integers(1, 6)), len(names)
    grid = st.lists(_finite, min_size=m * n, max_size=m * n).map(
        lambda v: np.array(v, dtype=float).reshape(m, n))
    period = draw(st.one_of(st.sampled_from([1, 1_000_000, 10_000_000, NS_PER_S]),
                            st.integers(1, 10**8)))
    return grid_window(draw(_cdr_ns), names, draw(st.integers(0, 10**4)), period, draw(grid),
                       draw(grid))


@settings(max_examples=120, deadline=None)
@given(win=windows())
def test_encode_window_matches_rosbags_and_round_trips(win: ReferenceWindow) -> None:
    raw = encode_window(win)
    assert raw == _window_cdr(win)
    _same_window(decode_window(raw), win)
    msg = TYPESTORE.deserialize_cdr(raw, TRAJ)
    assert stamp_to_ns(msg.header.stamp) == win.t0_ns and list(msg.joint_names) == list(
        win.joint_names)
    assert [stamp_to_ns(p.time_from_start) for p in msg.points] == win.tfs_ns.tolist()
    assert all(p.accelerations.size == 0 and p.effort.size == 0 for p in msg.points)


@pytest.mark.parametrize('m', [1, 2, 5])
def test_window_without_joints_rejected(m: int) -> None:
    """A window must name at least one joint: constructed, gridded or decoded."""
    empty = np.zeros((m, 0))
    with pytest.raises(ContractError, match='reference window: no joints'):
        ReferenceWindow(0, (), np.arange(m, dtype=np.int64) * 1_000_000, empty, empty)
    with pytest.raises(ContractError, match='reference window: no joints'):
        grid_window(0, [], 0, 1_000_000, empty, empty)
    for extra in ([], [0.5]):  # rosbags' bytes of a JointTrajectory naming no joint
        raw = _ser(_traj_msg(7, [], [([], [], extra, extra, i * 1_000_000)
                                     for i in range(m)]), TRAJ)
        with pytest.raises(ContractError, match='JointTrajectory: no joints'):
            decode_window(raw)


@st.composite
def any_trajectory(draw: st.DrawFn) -> tuple:
    """A well-formed JointTrajectory of any layout a joint_trajectory_controller accepts."""
    names = draw(st.lists(_name, min_size=1, max_size=4, unique=True))
    n = len(names)
    m = draw(st.integers(1, 5))
    gaps = draw(st.lists(st.integers(1, 10**10), min_size=m, max_size=m))
    tfs = np.cumsum([draw(st.integers(0, 10**9)), *gaps[1:]]).tolist()
    vals = st.lists(_finite, min_size=n, max_size=n)
    extra = st.lists(_finite, max_size=n + 1)
    points = [(draw(vals), draw(vals), draw(extra), draw(extra), s) for s in tfs]
    return draw(_cdr_ns), names, points, draw(st.text(max_size=5).filter(
        lambda s: '\x00' not in s))


@settings(max_examples=100, deadline=None)
@given(case=any_trajectory())
def test_decode_window_any_layout(case: tuple) -> None:
    t0, names, points, frame_id = case
    win = decode_window(_ser(_traj_msg(t0, names, points, frame_id), TRAJ))
    assert win.t0_ns == t0 and win.joint_names == tuple(names)
    assert win.tfs_ns.tolist() == [p[4] for p in points]
    for got, field in ((win.positions, 0), (win.velocities, 1)):
        want = np.array([p[field] for p in points], dtype=float).reshape(len(points), len(names))
        assert _bits(got) == _bits(want)


_ROW = ([0.1, 0.2], [0.3, 0.4], [], [], 0)


def _rows(*tfs: int) -> list:
    return [(*_ROW[:4], s) for s in tfs]


@pytest.mark.parametrize('data,match', [
    (_ser(_traj_msg(0, ['a', 'b'], []), TRAJ), '0 points'),
    (_ser(_traj_msg(0, ['a', 'b'], [([0.1], [0.3, 0.4], [], [], 0)]), TRAJ),
     '1 positions and 2 velocities'),
    (_ser(_traj_msg(0, ['a', 'b'], [*_rows(0), ([0.1, 0.2], [0.3, 0.4, 0.5], [], [], 1)]),
          TRAJ), '2 positions and 3 velocities'),
    (_ser(_traj_msg(0, ['a', 'b'], [([0.1, math.nan], [0.3, 0.4], [], [], 0)]), TRAJ),
     'non-finite'),
    (_ser(_traj_msg(0, ['a', 'b'], [*_rows(0), ([0.1, 0.2], [math.inf, 0.4], [], [], 5)]),
          TRAJ), 'non-finite'),
    (_ser(_traj_msg(0, ['a', 'b'], _rows(0, 5, 5)), TRAJ), 'not strictly increasing'),
    (_ser(_traj_msg(0, ['a', 'b'], _rows(0, 5, 3)), TRAJ), 'not strictly increasing'),
    (_ser(_traj_msg(0, ['a', 'b'], _rows(-1, 5)), TRAJ), 'negative time_from_start'),
    (_ser(_traj_msg(-1, ['a', 'b'], _rows(0, 5)), TRAJ), 'negative header stamp'),
    (_ser(_traj_msg(0, ['a', 'a'], _rows(0, 5)), TRAJ), 'duplicate joint names'),
    (b'\x00\x00' + _ser(_traj_msg(0, ['a', 'b'], _rows(0)), TRAJ)[2:], 'not little-endian'),
    (b'', 'JointTrajectory: not little-endian'),
    (b'\x00\x01\x00\x00\x00\x00', 'JointTrajectory: malformed'),
    (_ser(_traj_msg(0, [], [([], [], [], [], 0)]), TRAJ), 'JointTrajectory: no joints'),
])
def test_decode_window_rejects(data: bytes, match: str) -> None:
    with pytest.raises(ContractError, match=match):
        decode_window(data)


@pytest.mark.parametrize('claim', ['one_more', 'fits_max', 'over_max', 'u32_max'])
def test_decode_window_rejects_point_count_beyond_the_message(claim: str) -> None:
    """Regression: a point count that cannot fit in the bytes left (24 bytes at least per
    point) is rejected before anything of that size is allocated."""
    names = [f'j{i:04d}' for i in range(1000)]
    n = len(names)
    raw = bytearray(encode_window(grid_window(0, names, 0, 1_000_000, np.zeros((2, n)),
                                              np.zeros((2, n)))))
    off = len(_ser(_traj_msg(0, names, []), TRAJ)) - 4  # the point count ends the header
    assert raw[off:off + 4] == (2).to_bytes(4, 'little')
    left = len(raw) - off - 4
    m = {'one_more': left // 24 + 1, 'fits_max': 10**6, 'over_max': 10**6 + 1,
         'u32_max': 2**32 - 1}[claim]
    assert m * 24 > left
    raw[off:off + 4] = m.to_bytes(4, 'little')
    with pytest.raises(ContractError,
                       match=f'JointTrajectory: {m} points in {len(raw)} bytes'):
        decode_window(bytes(raw))


@settings(max_examples=30, deadline=None)
@given(win=windows(max_joints=3))
def test_decode_window_rejects_every_truncation(win: ReferenceWindow) -> None:
    raw = encode_window(win)
    for cut in range(len(raw)):
        with pytest.raises(ContractError):
            decode_window(raw[:cut])


@settings(max_examples=150, deadline=None)
@given(data=st.one_of(
    st.binary(max_size=300),
    st.tuples(windows(max_joints=3), st.data()).map(
        lambda wd: _flip(encode_window(wd[0]), wd[1]))))
def test_decode_window_raises_only_contract_error(data: bytes) -> None:
    try:
        win = decode_window(data)
    except ContractError:
        return
    assert isinstance(win, ReferenceWindow)  # validated: finite, increasing, shapes


def _flip(raw: bytes, data: st.DataObject) -> bytes:
    out = bytearray(raw)
    for _ in range(data.draw(st.integers(1, 3))):
        out[data.draw(st.integers(0, len(out) - 1))] ^= data.draw(st.integers(1, 255))
    return bytes(out)


@settings(max_examples=60, deadline=None)
@given(t0=_cdr_ns, k0=st.integers(0, 10**6), period=st.integers(1, 10**7),
       m=st.integers(1, 8), n=st.integers(1, 3))
def test_grid_window_points_on_the_grid(t0: int, k0: int, period: int, m: int,
                                        n: int) -> None:
    pos = np.arange(m * n, dtype=np.float32).reshape(m, n)
    win = grid_window(t0, [f'j{i}' for i in range(n)], k0, period, pos, -pos)
    assert win.tfs_ns.dtype == np.int64
    assert win.tfs_ns.tolist() == [(k0 + i) * period for i in range(m)]
    assert win.start_ns == t0 + k0 * period and win.end_ns == t0 + (k0 + m - 1) * period
    assert win.positions.dtype == np.float64 and win.positions.flags.c_contiguous
    assert_array_equal(win.velocities, -pos)


@pytest.mark.parametrize('kwargs,match', [
    ({'pos': np.zeros((0, 2)), 'vel': np.zeros((0, 2))}, '0 points'),
    ({'pos': np.zeros((3, 1))}, 'positions'),
    ({'vel': np.zeros((2, 2))}, 'velocities'),
    ({'pos': np.array([[0.0, math.nan]] * 3)}, 'non-finite'),
    ({'vel': np.array([[math.inf, 0.0]] * 3)}, 'non-finite'),
    ({'k0': -1}, 'negative time_from_start'),
    ({'period': 0}, 'not strictly increasing'),
    ({'period': -5}, 'not strictly increasing'),
])
def test_grid_window_rejects(kwargs: dict, match: str) -> None:
    args = {'pos': np.zeros((3, 2)), 'vel': np.zeros((3, 2)), 'k0': 0, 'period': 10, **kwargs}
    with pytest.raises(ContractError, match=match):
        grid_window(0, ['a', 'b'], args['k0'], args['period'], args['pos'], args['vel'])


# -- ReferenceTrack ----------------------------------------------------------------------------

def _hermite_model(pa: np.ndarray, va: np.ndarray, pb: np.ndarray, vb: np.ndarray,
                   h: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The cubic with p(0) = pa, p'(0) = va, p(h) = pb, p'(h) = vb, and its slope, at s [s]."""
    c2 = (3 * (pb - pa) / h - 2 * va - vb) / h
    c3 = (2 * (pa - pb) / h + va + vb) / h**2
    return pa + va * s + c2 * s**2 + c3 * s**3, va + 2 * c2 * s + 3 * c3 * s**2


TRACK_JOINTS = ['a', 'b', 'c']
WANTED = ['c', 'a']  # a subset, in another order


@st.composite
def track_run(draw: st.DrawFn) -> tuple:
    period = draw(st.sampled_from([1_000, 1_000_000, 3_000_001]))
    t0s = draw(st.lists(st.integers(0, 10**12), min_size=1, max_size=2, unique=True))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    tables = [rng.normal(size=(2, 20, 3)) for _ in t0s]  # θd, θ̇d at grid points 0 … 19
    adds = draw(st.lists(st.tuples(st.integers(0, len(t0s) - 1), st.integers(0, 12),
                                   st.integers(1, 7), st.permutations(range(3))),
                         min_size=1, max_size=8))
    queries = st.lists(st.tuples(st.integers(-3, 21), st.sampled_from(
        [0, 0, 1, period // 2, period - 1, 'any'])), min_size=1, max_size=8)
    return draw(st.integers(1, 4)), period, t0s, tables, adds, [draw(queries) for _ in adds], \
        draw(st.data())


@settings(max_examples=150, deadline=None)
@given(run=track_run())
def test_track_samples_windows_as_specified(run: tuple) -> None:
    """Against the contract's statement: a point's values exactly on its stamp, the cubic
    Hermite of its neighbours between points, the first point before t0, None outside every
    window held; a new t0 starts over; the ``keep`` latest-starting windows are held."""
    keep, period, t0s, tables, adds, queries, data = run
    track = ReferenceTrack(WANTED, keep=keep)
    cols = [TRACK_JOINTS.index(j) for j in WANTED]
    held: dict[int, int] = {}  # k0 -> k1 of the windows held, current trajectory
    cur: int | None = None
    for (t, k0, m, perm), qs in zip(adds, queries):
        table = tables[t]
        names = [TRACK_JOINTS[i] for i in perm]
        track.add(grid_window(t0s[t], names, k0, period, table[0, k0:k0 + m][:, perm],
                              table[1, k0:k0 + m][:, perm]))
        if t != cur:
            cur, held = t, {}
        held[k0] = k0 + m - 1
        held = {k: held[k] for k in sorted(held)[-keep:]}
        assert track.t0_ns == t0s[t]
        assert track.end_ns == t0s[t] + max(held.values()) * period
        table = tables[cur]
        for k, r in qs:
            if r == 'any':
                r = data.draw(st.integers(1, period - 1)) if period > 1 else 0
            tau = k * period + r
            got = track.sample(t0s[cur] + tau)
            covered = any(a * period <= tau <= b * period for a, b in held.items())
            if not covered:
                if tau < 0 and 0 in held:
                    assert got is not None
                    assert _bits(got[0]) == _bits(table[0, 0, cols])
                    assert _bits(got[1]) == _bits(table[1, 0, cols])
                else:
                    assert got is None, (tau, held)
                continue
            assert got is not None, (tau, held)
            assert got[0].shape == got[1].shape == (len(WANTED),)
            if r == 0:  # on a point: its values, bit for bit
                assert _bits(got[0]) == _bits(table[0, k, cols])
                assert _bits(got[1]) == _bits(table[1, k, cols])
                continue
            h = period / NS_PER_S
            pa, pb = table[0, k, cols], table[0, k + 1, cols]
            va, vb = table[1, k, cols], table[1, k + 1, cols]
            p, v = _hermite_model(pa, va, pb, vb, h, r / NS_PER_S)
            scale = 1 + max(np.abs([pa, pb]).max(), h * np.abs([va, vb]).max())
            assert_allclose(got[0], p, rtol=1e-9, atol=1e-9 * scale)
            assert_allclose(got[1], v, rtol=1e-9, atol=1e-9 * scale / h)


@settings(max_examples=100, deadline=None)
@given(coef=st.lists(st.floats(-10, 10), min_size=4, max_size=4),
       period=st.integers(10**5, 10**8), k0=st.integers(0, 5), m=st.integers(2, 6),
       t0=_cdr_ns, frac=st.floats(0, 1))
def test_track_reproduces_a_cubic(coef: list, period: int, k0: int, m: int, t0: int,
                                  frac: float) -> None:
    """Hermite interpolation of a cubic's values and slopes is that cubic."""
    poly = np.polynomial.Polynomial(coef)
    t = (k0 + np.arange(m)) * period / NS_PER_S
    win = grid_window(t0, ['a'], k0, period, poly(t)[:, None], poly.deriv()(t)[:, None])
    track = ReferenceTrack(['a'])
    track.add(win)
    tau = k0 * period + round(frac * (m - 1) * period)
    got = track.sample(t0 + tau)
    assert got is not None
    s = tau / NS_PER_S
    scale = 1 + sum(abs(a) for a in coef) * (1 + t[-1]) ** 3
    assert_allclose(got[0], [poly(s)], rtol=1e-9, atol=1e-9 * scale)
    assert_allclose(got[1], [poly.deriv()(s)], rtol=1e-9, atol=1e-9 * scale * NS_PER_S / period)


def test_track_limiting_cases() -> None:
    p, t0 = 1_000_000, 5 * NS_PER_S
    pos = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]])
    vel = np.array([[1.0, 20.0], [1.0, 21.0], [1.0, 22.0]]) * 1e3
    win = grid_window(t0, ['a', 'b'], 0, p, pos, vel)
    track = ReferenceTrack(['b'], keep=2)
    assert track.sample(t0) is None and track.end_ns is None  # nothing yet
    with pytest.raises(ContractError, match=r"\['b'\] missing"):
        track.add(grid_window(t0, ['a'], 0, p, pos[:, :1], vel[:, :1]))
    assert track.t0_ns is None  # a rejected window changes nothing
    track.add(win)
    assert track.end_ns == t0 + 2 * p
    for k in range(3):
        got = track.sample(t0 + k * p)
        assert got is not None and got[0].tolist() == [pos[k, 1]] and got[1].tolist() == [
            vel[k, 1]]
    for stamp in (t0 - 1, 0, -(10**12)):  # before t0: the first point
        got = track.sample(stamp)
        assert got is not None and got[0].tolist() == [10.0] and got[1].tolist() == [20e3]
    assert track.sample(t0 + 2 * p + 1) is None  # past the end
    mid = track.sample(t0 + p // 2)
    assert mid is not None and 10.0 < mid[0][0] < 11.0
    # a mutated result does not reach the track
    mid[0][0] = 99.0
    assert track.sample(t0 + p // 2)[0][0] != 99.0
    # a later window (same t0) with a gap before it
    later = grid_window(t0, ['b'], 5, p, np.array([[15.0], [16.0]]), np.zeros((2, 1)))
    track.add(later)
    assert track.sample(t0 + 3 * p) is None and track.sample(t0 + 4 * p) is None
    assert track.sample(t0 + 5 * p)[0].tolist() == [15.0]
    # the same start again replaces that window
    track.add(grid_window(t0, ['b'], 5, p, np.array([[-1.0], [-2.0]]), np.zeros((2, 1))))
    assert track.sample(t0 + 6 * p)[0].tolist() == [-2.0]
    assert track.sample(t0 + p)[0].tolist() == [11.0]  # window 0 still held (keep = 2)
    # keep = 2: a third window drops the earliest-starting one, and before t0 is then None
    track.add(grid_window(t0, ['b'], 8, p, np.array([[8.0]]), np.zeros((1, 1))))
    assert track.sample(t0 + p) is None and track.sample(t0 - 1) is None
    assert track.sample(t0 + 8 * p)[0].tolist() == [8.0]
    # another t0 starts a new trajectory: the old windows go
    t1 = t0 + 100 * p
    track.add(grid_window(t1, ['b', 'a'], 0, p, np.array([[7.0, 0.0]]), np.zeros((1, 2))))
    assert track.t0_ns == t1 and track.end_ns == t1
    assert track.sample(t0 + 5 * p)[0].tolist() == [7.0]  # before t1: its first point
    assert track.sample(t1 + 1) is None
