"""Reference windows and their sampling (fjr_msgs_py/reference.py): ``/reference`` as
trajectory_msgs/JointTrajectory windows on the control grid, byte-identical to rosbags.
"""

from __future__ import annotations

import math
import re
import struct

from contract_cases import TRAJ, _bits, _cdr_ns, _finite, _name, _ser
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from fjr_bag.bag_write import TYPESTORE
from fjr_msgs_py.convert import NS_PER_S, stamp_to_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import (
    ReferenceTrack,
    ReferenceWindow,
    decode_window,
    encode_window,
    grid_window,
)

# -- reference windows -------------------------------------------------------------------------


def _traj_msg(t0_ns: int, names: list, points: list, frame_id: str = '') -> object:
    """A rosbags JointTrajectory; points ``(positions, velocities, accelerations, effort,
    time_from_start_ns)``."""
    t = TYPESTORE.types
    pts = [
        t['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=np.asarray(p, dtype=float),
            velocities=np.asarray(v, dtype=float),
            accelerations=np.asarray(a, dtype=float),
            effort=np.asarray(e, dtype=float),
            time_from_start=t['builtin_interfaces/msg/Duration'](
                sec=s // NS_PER_S, nanosec=s % NS_PER_S
            ),
        )
        for p, v, a, e, s in points
    ]
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=t0_ns // NS_PER_S, nanosec=t0_ns % NS_PER_S),
        frame_id=frame_id,
    )
    return t[TRAJ](header=header, joint_names=list(names), points=pts)


def _window_cdr(win: ReferenceWindow) -> bytes:
    """rosbags' serialisation of a window (empty accelerations and effort)."""
    return _ser(
        _traj_msg(
            win.t0_ns,
            list(win.joint_names),
            [
                (win.positions[i], win.velocities[i], [], [], int(win.tfs_ns[i]))
                for i in range(win.tfs_ns.shape[0])
            ],
        ),
        TRAJ,
    )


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
        lambda v: np.array(v, dtype=float).reshape(m, n)
    )
    period = draw(
        st.one_of(st.sampled_from([1, 1_000_000, 10_000_000, NS_PER_S]), st.integers(1, 10**8))
    )
    return grid_window(
        draw(_cdr_ns), names, draw(st.integers(0, 10**4)), period, draw(grid), draw(grid)
    )


@settings(max_examples=120, deadline=None)
@given(win=windows())
def test_encode_window_matches_rosbags_and_round_trips(win: ReferenceWindow) -> None:
    raw = encode_window(win)
    assert raw == _window_cdr(win)
    _same_window(decode_window(raw), win)
    msg = TYPESTORE.deserialize_cdr(raw, TRAJ)
    assert stamp_to_ns(msg.header.stamp) == win.t0_ns and list(msg.joint_names) == list(
        win.joint_names
    )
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
        raw = _ser(
            _traj_msg(7, [], [([], [], extra, extra, i * 1_000_000) for i in range(m)]), TRAJ
        )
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
    return (
        draw(_cdr_ns),
        names,
        points,
        draw(st.text(max_size=5).filter(lambda s: '\x00' not in s)),
    )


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


@pytest.mark.parametrize(
    'data,match',
    [
        (_ser(_traj_msg(0, ['a', 'b'], []), TRAJ), '0 points'),
        (
            _ser(_traj_msg(0, ['a', 'b'], [([0.1], [0.3, 0.4], [], [], 0)]), TRAJ),
            '1 positions and 2 velocities',
        ),
        (
            _ser(
                _traj_msg(0, ['a', 'b'], [*_rows(0), ([0.1, 0.2], [0.3, 0.4, 0.5], [], [], 1)]),
                TRAJ,
            ),
            '2 positions and 3 velocities',
        ),
        (
            _ser(_traj_msg(0, ['a', 'b'], [([0.1, math.nan], [0.3, 0.4], [], [], 0)]), TRAJ),
            'non-finite',
        ),
        (
            _ser(
                _traj_msg(0, ['a', 'b'], [*_rows(0), ([0.1, 0.2], [math.inf, 0.4], [], [], 5)]),
                TRAJ,
            ),
            'non-finite',
        ),
        (_ser(_traj_msg(0, ['a', 'b'], _rows(0, 5, 5)), TRAJ), 'not strictly increasing'),
        (_ser(_traj_msg(0, ['a', 'b'], _rows(0, 5, 3)), TRAJ), 'not strictly increasing'),
        (_ser(_traj_msg(0, ['a', 'b'], _rows(-1, 5)), TRAJ), 'negative time_from_start'),
        (_ser(_traj_msg(-1, ['a', 'b'], _rows(0, 5)), TRAJ), 'negative header stamp'),
        (_ser(_traj_msg(0, ['a', 'a'], _rows(0, 5)), TRAJ), 'duplicate joint names'),
        (b'\x00\x00' + _ser(_traj_msg(0, ['a', 'b'], _rows(0)), TRAJ)[2:], 'not little-endian'),
        (b'', 'JointTrajectory: not little-endian'),
        (b'\x00\x01\x00\x00\x00\x00', 'JointTrajectory: malformed'),
        (_ser(_traj_msg(0, [], [([], [], [], [], 0)]), TRAJ), 'JointTrajectory: no joints'),
    ],
)
def test_decode_window_rejects(data: bytes, match: str) -> None:
    with pytest.raises(ContractError, match=match):
        decode_window(data)


@pytest.mark.parametrize('claim', ['one_more', 'fits_max', 'over_max', 'u32_max'])
def test_decode_window_rejects_point_count_beyond_the_message(claim: str) -> None:
    """Regression: a point count that cannot fit in the bytes left (24 bytes at least per
    point) is rejected before anything of that size is allocated."""
    names = [f'j{i:04d}' for i in range(1000)]
    n = len(names)
    raw = bytearray(
        encode_window(grid_window(0, names, 0, 1_000_000, np.zeros((2, n)), np.zeros((2, n))))
    )
    off = len(_ser(_traj_msg(0, names, []), TRAJ)) - 4  # the point count ends the header
    assert raw[off : off + 4] == (2).to_bytes(4, 'little')
    left = len(raw) - off - 4
    m = {
        'one_more': left // 24 + 1,
        'fits_max': 10**6,
        'over_max': 10**6 + 1,
        'u32_max': 2**32 - 1,
    }[claim]
    assert m * 24 > left
    raw[off : off + 4] = m.to_bytes(4, 'little')
    with pytest.raises(ContractError, match=f'JointTrajectory: {m} points in {len(raw)} bytes'):
        decode_window(bytes(raw))


@settings(max_examples=30, deadline=None)
@given(win=windows(max_joints=3))
def test_decode_window_rejects_every_truncation(win: ReferenceWindow) -> None:
    raw = encode_window(win)
    for cut in range(len(raw)):
        with pytest.raises(ContractError):
            decode_window(raw[:cut])


@settings(max_examples=150, deadline=None)
@given(
    data=st.one_of(
        st.binary(max_size=300),
        st.tuples(windows(max_joints=3), st.data()).map(
            lambda wd: _flip(encode_window(wd[0]), wd[1])
        ),
    )
)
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
@given(
    t0=_cdr_ns,
    k0=st.integers(0, 10**6),
    period=st.integers(1, 10**7),
    m=st.integers(1, 8),
    n=st.integers(1, 3),
)
def test_grid_window_points_on_the_grid(t0: int, k0: int, period: int, m: int, n: int) -> None:
    pos = np.arange(m * n, dtype=np.float32).reshape(m, n)
    win = grid_window(t0, [f'j{i}' for i in range(n)], k0, period, pos, -pos)
    assert win.tfs_ns.dtype == np.int64
    assert win.tfs_ns.tolist() == [(k0 + i) * period for i in range(m)]
    assert win.start_ns == t0 + k0 * period and win.end_ns == t0 + (k0 + m - 1) * period
    assert win.positions.dtype == np.float64 and win.positions.flags.c_contiguous
    assert_array_equal(win.velocities, -pos)


@pytest.mark.parametrize(
    'kwargs,match',
    [
        ({'pos': np.zeros((0, 2)), 'vel': np.zeros((0, 2))}, '0 points'),
        ({'pos': np.zeros((3, 1))}, 'positions'),
        ({'vel': np.zeros((2, 2))}, 'velocities'),
        ({'pos': np.array([[0.0, math.nan]] * 3)}, 'non-finite'),
        ({'vel': np.array([[math.inf, 0.0]] * 3)}, 'non-finite'),
        ({'k0': -1}, 'negative time_from_start'),
        ({'period': 0}, 'not strictly increasing'),
        ({'period': -5}, 'not strictly increasing'),
    ],
)
def test_grid_window_rejects(kwargs: dict, match: str) -> None:
    args = {'pos': np.zeros((3, 2)), 'vel': np.zeros((3, 2)), 'k0': 0, 'period': 10, **kwargs}
    with pytest.raises(ContractError, match=match):
        grid_window(0, ['a', 'b'], args['k0'], args['period'], args['pos'], args['vel'])


# -- ReferenceTrack ----------------------------------------------------------------------------


def _hermite_model(
    pa: np.ndarray, va: np.ndarray, pb: np.ndarray, vb: np.ndarray, h: float, s: float
) -> tuple[np.ndarray, np.ndarray]:
    """The cubic with p(0) = pa, p'(0) = va, p(h) = pb, p'(h) = vb, and its slope, at s [s]."""
    c2 = (3 * (pb - pa) / h - 2 * va - vb) / h
    c3 = (2 * (pa - pb) / h + va + vb) / h**2
    return pa + va * s + c2 * s**2 + c3 * s**3, va + 2 * c2 * s + 3 * c3 * s**2


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 7),
    ta=st.integers(0, 10**12),
    dt=st.integers(1, 10**8),
    frac=st.floats(0, 1),
)
def test_hermite_is_the_array_formula_bit_for_bit(
    seed: int, n: int, ta: int, dt: int, frac: float
) -> None:
    """The element-wise interpolation equals the array expressions it replaced, bit for bit."""
    from fjr_msgs_py.reference import _hermite

    pa, va, pb, vb = np.random.default_rng(seed).normal(size=(4, n)) * [[1], [10], [1], [10]]
    tb, tau = ta + dt, ta + round(frac * dt)
    h = (tb - ta) / NS_PER_S
    s = (tau - ta) / (tb - ta)
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    p = h00 * pa + h10 * h * va + h01 * pb + h11 * h * vb
    v = (d00 * pa + d10 * h * va + d01 * pb + d11 * h * vb) / h
    got = _hermite(tau, ta, tb, pa, va, pb, vb)
    assert _bits(got[0]) == _bits(p) and _bits(got[1]) == _bits(v)


TRACK_JOINTS = ['a', 'b', 'c']
WANTED = ['c', 'a']  # a subset, in another order


@st.composite
def track_run(draw: st.DrawFn) -> tuple:
    period = draw(st.sampled_from([1_000, 1_000_000, 3_000_001]))
    t0s = draw(st.lists(st.integers(0, 10**12), min_size=1, max_size=2, unique=True))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    tables = [rng.normal(size=(2, 20, 3)) for _ in t0s]  # θd, θ̇d at grid points 0 … 19
    adds = draw(
        st.lists(
            st.tuples(
                st.integers(0, len(t0s) - 1),
                st.integers(0, 12),
                st.integers(1, 7),
                st.permutations(range(3)),
            ),
            min_size=1,
            max_size=8,
        )
    )
    queries = st.lists(
        st.tuples(st.integers(-3, 21), st.sampled_from([0, 0, 1, period // 2, period - 1, 'any'])),
        min_size=1,
        max_size=8,
    )
    return (
        draw(st.integers(1, 4)),
        period,
        t0s,
        tables,
        adds,
        [draw(queries) for _ in adds],
        draw(st.data()),
    )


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
        track.add(
            grid_window(
                t0s[t],
                names,
                k0,
                period,
                table[0, k0 : k0 + m][:, perm],
                table[1, k0 : k0 + m][:, perm],
            )
        )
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
@given(
    coef=st.lists(st.floats(-10, 10), min_size=4, max_size=4),
    period=st.integers(10**5, 10**8),
    k0=st.integers(0, 5),
    m=st.integers(2, 6),
    t0=_cdr_ns,
    frac=st.floats(0, 1),
)
def test_track_reproduces_a_cubic(
    coef: list, period: int, k0: int, m: int, t0: int, frac: float
) -> None:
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
        assert (
            got is not None and got[0].tolist() == [pos[k, 1]] and got[1].tolist() == [vel[k, 1]]
        )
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


@settings(max_examples=150, deadline=None)
@given(run=track_run())
def test_track_add_many_and_sample_many_are_add_and_sample_bit_for_bit(run: tuple) -> None:
    """``add_many`` holds what ``add`` one by one holds; ``sample_many`` is ``sample`` at each
    stamp (the bag reader's vectorised path, fjr_bag/bag_read.py)."""
    keep, period, t0s, tables, adds, queries, data = run
    windows = [
        grid_window(
            t0s[t],
            [TRACK_JOINTS[i] for i in perm],
            k0,
            period,
            tables[t][0, k0 : k0 + m][:, perm],
            tables[t][1, k0 : k0 + m][:, perm],
        )
        for t, k0, m, perm in adds
    ]
    one, many = ReferenceTrack(WANTED, keep=keep), ReferenceTrack(WANTED, keep=keep)
    for win in windows:
        one.add(win)
    many.add_many(windows)
    assert many.t0_ns == one.t0_ns
    assert [w[:2] for w in many._windows] == [w[:2] for w in one._windows]
    for a, b in zip(many._windows, one._windows):
        assert all(_bits(x) == _bits(y) for x, y in zip(a[2:], b[2:]))
    offsets = [
        k * period + (data.draw(st.integers(0, period - 1)) if r == 'any' else r)
        for qs in queries
        for k, r in qs
    ]
    stamps = np.array([one.t0_ns + o for o in offsets] + [0, 2 * one.t0_ns + 1], dtype=np.int64)
    covered, pos, vel = many.sample_many(stamps)
    expect = [one.sample(int(s)) for s in stamps]
    assert covered.tolist() == [e is not None for e in expect]
    got = [e for e in expect if e is not None]
    assert pos.shape == vel.shape == (len(got), len(WANTED))
    assert _bits(pos) == _bits(np.array([e[0] for e in got]).reshape(-1, len(WANTED)))
    assert _bits(vel) == _bits(np.array([e[1] for e in got]).reshape(-1, len(WANTED)))


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 4),
    sizes=st.lists(st.integers(1, 6), min_size=1, max_size=12),
    t0=st.integers(0, 10**15),
    period=st.integers(1, 10**8),
    seed=st.integers(0, 2**32 - 1),
    spoil=st.lists(st.integers(0, 11), max_size=3),
)
def test_decode_windows_is_decode_window_of_each(
    n: int, sizes: list[int], t0: int, period: int, seed: int, spoil: list[int]
) -> None:
    """The vectorised decode gives the windows one decode at a time gives, and raises what it
    raises (a non-finite value, another layout in between)."""
    from fjr_bag.bag_decode import decode_windows

    rng = np.random.default_rng(seed)
    names = [f'j{i}' for i in range(n)]
    datas = [
        encode_window(
            grid_window(t0 + i, names, i, period, rng.normal(size=(m, n)), rng.normal(size=(m, n)))
        )
        for i, m in enumerate(sizes)
    ]
    for i in spoil:
        if i < len(datas):  # a NaN in the last velocity of window i
            datas[i] = datas[i][:-24] + struct.pack('<d', float('nan')) + datas[i][-16:]
    try:
        expect = [decode_window(d) for d in datas]
    except ContractError as exc:
        with pytest.raises(ContractError, match=re.escape(str(exc))):
            decode_windows(datas, batch=3)
        return
    got = decode_windows(datas, batch=3)
    assert len(got) == len(expect)
    for a, b in zip(got, expect):
        assert (a.t0_ns, a.joint_names) == (b.t0_ns, b.joint_names)
        for x, y in (
            (a.tfs_ns, b.tfs_ns),
            (a.positions, b.positions),
            (a.velocities, b.velocities),
        ):
            assert x.dtype == y.dtype and _bits(x) == _bits(y)


def test_a_trusted_window_is_the_checked_one_without_the_checks() -> None:
    """ReferenceWindow.trusted sets every field the constructor sets, to the same objects, and
    the window stays frozen; it checks nothing (the caller has)."""
    import dataclasses

    args = (
        7,
        ('j0', 'j1'),
        np.array([0, 5], dtype=np.int64),
        np.arange(4.0).reshape(2, 2),
        np.ones((2, 2)),
    )
    checked, trusted = ReferenceWindow(*args), ReferenceWindow.trusted(*args)
    for field in dataclasses.fields(ReferenceWindow):
        assert getattr(trusted, field.name) is getattr(checked, field.name), field.name
    assert (trusted.start_ns, trusted.end_ns) == (7, 12)
    with pytest.raises(dataclasses.FrozenInstanceError):
        trusted.t0_ns = 8  # type: ignore[misc]
    bad = (7, ('j0', 'j1'), np.array([5, 0]), np.ones((2, 2)), np.ones((2, 2)))
    with pytest.raises(ContractError, match='strictly increasing'):
        ReferenceWindow(*bad)
    assert ReferenceWindow.trusted(*bad).tfs_ns.tolist() == [5, 0]
