"""The contract's CDR codecs (fjr_msgs_py/cdr.py): byte-identical to rosbags' serialiser.

Every hand-written encoder must write rosbags' bytes; every reader must reject malformed
input with ContractError only.
"""

from __future__ import annotations

import math

from contract_cases import (
    CLS,
    FIELDS,
    JS,
    _bits,
    _cdr,
    _cdr_ns,
    _finite,
    _joints,
    _name,
    _ser,
    joint_state_case,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from message_reference import (
    command_message,
    controller_state_message,
    controller_state_names,
    make_joint_state,
    plant_messages,
    read_joint_state,
)
import numpy as np
from numpy.testing import assert_array_equal
import pytest

from fjr_bag.bag_write import TYPESTORE
from fjr_msgs_py import contract as c
from fjr_msgs_py.cdr import (
    ContractEncoder,
    JointStateReader,
    decode_joint_state,
    decode_joint_states,
    encode_joint_state,
)
from fjr_msgs_py.convert import NS_PER_S, stamp_to_ns
from fjr_msgs_py.errors import ContractError

# -- messages of one step ----------------------------------------------------------------------

CS_FIELDS = [f for f, _ in c.CONTROLLER_STATE_FIELDS]
SAMPLE_FIELDS = ('theta', 'theta_dot', 'joint_torque', 'theta_m', 'theta_m_dot', 'current')


class _Sample:
    """A ``JointSample``-like object: arrays (n,) per field."""

    def __init__(self, arrays: list[np.ndarray]) -> None:
        for f, a in zip(SAMPLE_FIELDS, arrays):
            setattr(self, f, np.asarray(a, dtype=float))


@st.composite
def plant_sample(draw: st.DrawFn) -> tuple[list[str], _Sample]:
    joints = draw(_joints)
    n = len(joints)
    return joints, _Sample(
        [np.array(draw(st.lists(_finite, min_size=n, max_size=n))) for _ in SAMPLE_FIELDS]
    )


@settings(max_examples=80, deadline=None)
@given(case=plant_sample(), stamp=_cdr_ns, data=st.data())
def test_plant_messages_one_joint_states_sample(
    case: tuple, stamp: int, data: st.DataObject
) -> None:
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
    for names, fields in (
        (joints, ('theta', 'theta_dot', 'joint_torque')),
        (motors, ('theta_m', 'theta_m_dot', 'current')),
    ):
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
        60.0,
        -1.0,
        2.0,
        3.0,
        0.01,
        0.001,
        True,
    )


def test_step_messages_example() -> None:
    names = ['j1', 'j2']
    sample = _Sample(
        [[0.1, 0.2], [1.0, -2.0], [3.0, 4.0], [10.0, 20.0], [100.0, -200.0], [-1.5, 2.5]]
    )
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
    assert (
        list(cs.name)
        == controller_state_names('j1')
        == [f'j1/{f}' for f, _ in c.CONTROLLER_STATE_FIELDS]
    )
    assert_array_equal(cs.position, [60.0, -1.0, 2.0, 3.0, 0.01, 0.001, 1.0])
    assert len(cs.velocity) == 0 and len(cs.effort) == 0


@settings(max_examples=60, deadline=None)
@given(
    joint=_name,
    v=st.floats(),
    stamp=_cdr_ns,
    values=st.lists(st.floats(), min_size=len(CS_FIELDS) - 1, max_size=len(CS_FIELDS) - 1),
    saturated=st.booleans(),
)
def test_encoder_command_and_controller_state_match_rosbags(
    joint: str, v: float, stamp: int, values: list, saturated: bool
) -> None:
    enc = ContractEncoder([joint], CS_FIELDS)
    assert enc.command(joint, stamp, v) == _ser(command_message(CLS, stamp, joint, v))
    out = type('Out', (), dict(zip(CS_FIELDS, [*values, saturated])))
    assert enc.controller_state(joint, stamp, out) == _ser(
        controller_state_message(CLS, stamp, joint, out)
    )


@settings(max_examples=100, deadline=None)
@given(names=st.lists(_name, max_size=6), stamp=_cdr_ns, data=st.data())
def test_encode_joint_state_matches_rosbags(names: list, stamp: int, data: st.DataObject) -> None:
    arrays = [data.draw(st.lists(st.floats(), max_size=8)) for _ in FIELDS]  # any length
    raw = encode_joint_state(stamp, names, *arrays)
    assert raw == _ser(make_joint_state(CLS, stamp, names, *arrays))
    got_stamp, got_names, *got = decode_joint_state(raw)
    assert got_stamp == stamp and got_names == names
    for arr, want in zip(got, arrays):
        assert _bits(arr) == _bits(np.array(want, dtype=float))


# -- batch decoding ----------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 2**40), st.lists(st.floats(allow_nan=False), min_size=3, max_size=3)
        ),
        min_size=1,
        max_size=20,
    )
)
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
@given(case=joint_state_case(), present=st.tuples(st.booleans(), st.booleans(), st.booleans()))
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
                assert _bits(arr) == _bits(
                    np.array([values[f][names.index(j)] for j in wanted])
                ), f
            else:  # an empty array reads as NaN
                assert arr.shape == (len(wanted),) and np.all(np.isnan(arr)), f
    if all(present):  # agrees with the message-object reader
        msg = TYPESTORE.deserialize_cdr(raw, JS)
        for arr, want in zip(reader.read(raw)[1:], read_joint_state(msg, wanted, FIELDS)):
            assert _bits(arr) == _bits(want)


_LAYOUTS = [
    ['a', 'b', 'c'],
    ['c', 'a', 'b'],
    ['a', 'b'],
    ['a', 'b', 'c', 'd'],
    ['b', 'a', 'a'],
    ['a', 'bb', 'c'],
    ['c', 'b', 'x'],
    [],
]


@st.composite
def reader_message(draw: st.DrawFn) -> bytes:
    """JointState CDR of a few layouts, some malformed: lengths, values, stamps, bytes."""
    names = draw(st.sampled_from(_LAYOUTS))
    n = len(names)
    lengths = [draw(st.sampled_from([n, n, n, 0, n + 1] + ([n - 1] if n else []))) for _ in FIELDS]
    arrays = [draw(st.lists(st.floats(-1e3, 1e3), min_size=k, max_size=k)) for k in lengths]
    if draw(st.integers(0, 4)) == 0 and any(lengths):  # one non-finite value somewhere
        f = draw(st.sampled_from([i for i, k in enumerate(lengths) if k]))
        arrays[f][draw(st.integers(0, lengths[f] - 1))] = draw(
            st.sampled_from([math.nan, math.inf, -math.inf])
        )
    stamp = draw(st.one_of(_cdr_ns, st.integers(-(2**31) * NS_PER_S, -1)))
    data = bytearray(encode_joint_state(stamp, names, *arrays))
    kind = draw(st.sampled_from(['clean'] * 4 + ['flip', 'truncate', 'extend']))
    if kind == 'flip':  # any byte, the encapsulation header included
        data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
    elif kind == 'truncate':
        del data[draw(st.integers(0, len(data) - 1)) :]
    elif kind == 'extend':
        data += draw(st.binary(min_size=1, max_size=16))
    return bytes(data)


@settings(max_examples=200, deadline=None)
@given(
    wanted=st.sampled_from(
        [['a'], ['c', 'a'], ['b', 'a', 'c'], [], ['a', 'd'], ['x'], ['a', 'b', 'c'], ['a', 'b']]
    ),
    msgs=st.lists(reader_message(), min_size=1, max_size=12),
    exact=st.booleans(),
)
def test_reader_cached_layout_equals_fresh_reader(wanted: list, msgs: list, exact: bool) -> None:
    """One reader over messages of mixed layouts == a fresh reader per message."""
    shared = JointStateReader(wanted, 'T', exact=exact)
    for data in msgs:
        assert _outcome(shared, data) == _outcome(JointStateReader(wanted, 'T', exact=exact), data)


_GOOD = (['a', 'b'], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])


@pytest.mark.parametrize('cached', [False, True], ids=['first', 'cached'])
@pytest.mark.parametrize(
    'data,match',
    [
        (encode_joint_state(1, ['a', 'c'], [1.0, 2.0]), r"T: joint\(s\) \['b'\] missing"),
        (encode_joint_state(1, [], []), r"\['a', 'b'\] missing"),
        (encode_joint_state(1, ['a', 'b', 'a'], [1.0] * 3), 'T: duplicate joint names'),
        (encode_joint_state(1, ['a', 'b'], [1.0] * 3), 'T: 3 values for 2 names'),
        (encode_joint_state(1, ['a', 'b'], [1.0], [1.0, 1.0]), 'T: 1 values for 2 names'),
        (
            encode_joint_state(1, ['a', 'b'], [1.0, 2.0], [3.0, math.nan], [5.0, 6.0]),
            'T: non-finite value',
        ),
        (
            encode_joint_state(1, ['a', 'b'], [1.0, 2.0], [3.0, 4.0], [-math.inf, 6.0]),
            'T: non-finite value',
        ),
        (encode_joint_state(-1, *_GOOD), 'negative stamp'),
        (encode_joint_state(-(2**31) * NS_PER_S, *_GOOD), 'negative stamp'),
        (encode_joint_state(1, *_GOOD)[:-1], 'truncated'),
        (b'', 'malformed'),
        (b'\x00\x01\x00\x00', 'malformed'),
    ],
)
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
        stamp, pos, _, _ = reader.read(
            encode_joint_state(3, ['a', 'b'], [1.0, math.nan], [1.0, math.inf], [1.0, 1e308])
        )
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
        assert _outcome(reader, good) == (
            2,
            _bits(np.array([1.0, 2.0])),
            _bits(np.array([3.0, 4.0])),
            _bits(np.array([5.0, 6.0])),
        )
    with pytest.raises(ContractError, match=r"T: expected name \['a', 'b'\]"):
        reader.read(encode_joint_state(2, ['a', 'b', 'c'], [1.0] * 3))
    # not exact: extra entries and any order are fine
    loose = JointStateReader(['a', 'b'], 'T')
    assert loose.read(encode_joint_state(2, ['c', 'b', 'a'], [3.0, 2.0, 1.0]))[1].tolist() == [
        1.0,
        2.0,
    ]
