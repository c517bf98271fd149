"""Property tests: random and malformed messages fed straight to each node's callbacks.

The nodes run in-process (real rclpy, a private context, ``Publisher.publish`` intercepted, no
executor spinning, so no timer ever fires). Properties per node:

* it never raises on any input and never publishes a non-finite number;
* malformed messages (random bytes, truncations, wrong lengths, unknown, missing or
  duplicate names, NaN/Inf, absurd values, off-grid, negative, past or far future stamps)
  are ignored and counted in ``.rejected``: interleaving them with a clean input sequence
  leaves every published byte unchanged (compared with a twin node fed the clean sequence).

Topics and callbacks (contract of fjr_msgs_py.contract): the controller takes one
``/joint_states`` sample (joints, then ``<joint>_motor``) and ``/reference`` windows
(trajectory_msgs/JointTrajectory); the plant takes ``/<joint>/voltage_command`` by joint
index; the trajectory node takes ``/clock`` (lockstep) or its first sample (real time).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
import math
import time
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.context import Context
from rclpy.publisher import Publisher

from fjr_bag.bag_write import TYPESTORE
from fjr_msgs_py.cdr import JointStateReader, decode_joint_state, encode_clock, encode_joint_state
from fjr_msgs_py.contract import TRAJECTORY_TYPE, motor_name, state_names
from fjr_msgs_py.convert import MAX_FUTURE_NS, NS_PER_S
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import (
    T0_NOT_STARTED_NS,
    ReferenceTrack,
    decode_window,
    encode_window,
    grid_window,
)

JOINTS = ['joint1', 'joint2', 'joint3']
JOINT = 'joint2'  # the fuzzed controller's joint
NAMES = state_names(JOINTS)  # joint1..3, joint1_motor..joint3_motor
J_IDX, M_IDX = NAMES.index(JOINT), NAMES.index(motor_name(JOINT))
STEP_NS = 1_000_000  # sim 1: ε = 1 ms
W = 4  # points per window in these tests (window_s = W ε)
RT_BASE = 10**15  # real-time stamps: long past (only the future checks look at the clock)
COMMAND_V = 1e3  # plant parameter limits.command_v (default)
WINDOWS_AHEAD = 100  # trajectory_node.MAX_WINDOWS_AHEAD: a /clock further ahead is rejected
SETTINGS = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
    ],
)
bad_float = st.sampled_from([math.nan, math.inf, -math.inf])
absurd = st.floats(1.01 * 1e9, 1e300).flatmap(lambda x: st.sampled_from([x, -x]))


@pytest.fixture(scope='module')
def params_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Sim 1's parameters for every node, renamed to the fuzz nodes' names."""
    from fjr_sim.scenario import load_scenario, write_params_file

    params = load_scenario('sim1').node_params_for_graph()
    renamed = {
        '/**': params.get('/**', {}),
        'fuzz_controller': params['joint2_controller'],
        'fuzz_trajectory': params['trajectory'],
        'fuzz_plant': params['plant'],
    }
    return str(write_params_file(renamed, tmp_path_factory.mktemp('fuzz') / 'params.yaml'))


@pytest.fixture(scope='module')
def context(rclpy_context: Context) -> Context:
    """The module's rclpy context (test/conftest.py)."""
    return rclpy_context


@contextmanager
def intercept() -> Iterator[list[tuple[Any, Any]]]:
    """Every ``Publisher.publish`` in the block: ``(publisher, message)``, nothing sent."""
    sent: list[tuple[Any, Any]] = []
    original = Publisher.publish
    Publisher.publish = lambda self, msg: sent.append((self, msg))  # type: ignore[method-assign]
    try:
        yield sent
    finally:
        Publisher.publish = original  # type: ignore[method-assign]


def sent_by(sent: list[tuple[Any, Any]], *pubs: Any) -> list[bytes]:
    """The raw messages ``pubs`` published, in order."""
    out = []
    for pub, msg in sent:
        if any(pub is p for p in pubs):
            assert isinstance(msg, (bytes, bytearray)), type(msg)
            out.append(bytes(msg))
    return out


def make_node(cls: type, context: Context, params_file: str, name: str, *overrides: str) -> Any:
    """``cls`` in ``context`` under node name ``name``, with ``-p`` ``overrides``.

    The test's own publishers are foreign to these nodes: they report them and go on
    (``foreign_publishers:=warn``); test_foreign.py covers the ``stop`` default.
    """
    args = [
        '--ros-args',
        '--params-file',
        params_file,
        '-r',
        f'__node:={name}',
        '-p',
        'foreign_publishers:=warn',
    ]
    for item in overrides:
        args += ['-p', item]
    return cls(context=context, cli_args=args, use_global_arguments=False)


def finite_joint_state(data: bytes) -> bool:
    _, _, pos, vel, eff = decode_joint_state(data)
    return all(bool(np.all(np.isfinite(a))) for a in (pos, vel, eff))


def rejected_by(reader_factory: Any, data: bytes) -> bool:
    """True if a fresh reader rejects ``data``."""
    try:
        reader_factory().read(data)
    except ContractError:
        return True
    return False


def window_rejected(data: bytes) -> bool:
    try:
        decode_window(data)
    except ContractError:
        return True
    return False


def trajectory_cdr(t0_ns: int, names: list[str], points: list[tuple]) -> bytes:
    """Any JointTrajectory (rosbags' serialiser): points ``(pos, vel, acc, eff, tfs_ns)``."""
    t = TYPESTORE.types
    pts = [
        t['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=np.asarray(p, dtype=float),
            velocities=np.asarray(v, dtype=float),
            accelerations=np.asarray(a, dtype=float),
            effort=np.asarray(e, dtype=float),
            time_from_start=t['builtin_interfaces/msg/Duration'](
                sec=tfs // NS_PER_S, nanosec=tfs % NS_PER_S
            ),
        )
        for p, v, a, e, tfs in points
    ]
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=t0_ns // NS_PER_S, nanosec=t0_ns % NS_PER_S),
        frame_id='',
    )
    msg = t[TRAJECTORY_TYPE](header=header, joint_names=list(names), points=pts)
    return bytes(TYPESTORE.serialize_cdr(msg, TRAJECTORY_TYPE))


# -- the voltage controller ---------------------------------------------------------------------


def make_controller(context: Context, params_file: str, mode: str) -> Any:
    from fjr_controller.node import VoltageController

    return make_node(
        VoltageController,
        context,
        params_file,
        'fuzz_controller',
        f'joint:={JOINT}',
        'min_command_subscribers:=0',
        f'mode:={mode}',
        'realtime.max_sample_age_periods:=0.0',
        'controller_state_every_n:=2',
    )


def sample_bytes(
    stamp: int, pos: np.ndarray, vel: np.ndarray, eff: np.ndarray, order: list[int] | None = None
) -> bytes:
    """A ``/joint_states`` sample; ``order`` permutes the entries (values follow names)."""
    idx = list(range(len(NAMES))) if order is None else order
    return encode_joint_state(
        stamp,
        [NAMES[i] for i in idx],
        [pos[i] for i in idx],
        [vel[i] for i in idx],
        [eff[i] for i in idx],
    )


@st.composite
def clean_controller_run(draw: Any, mode: str) -> list[tuple[str, bytes]]:
    """Windows 0 and 1 of one trajectory and samples on its grid, as plant and trajectory
    node send them: window 0 first or after the first sample, window 1 anywhere later,
    samples in some entry order, (lockstep) retransmitted, (real time) sometimes a step apart.
    """
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    base = 0 if mode == 'lockstep' else RT_BASE
    table = rng.normal(size=(2, 2 * W + 1, 3))  # θd, θ̇d at grid points 0 … 2W
    windows = [
        (
            'ref',
            encode_window(
                grid_window(
                    base,
                    JOINTS,
                    j * W,
                    STEP_NS,
                    table[0, j * W : j * W + W + 1],
                    table[1, j * W : j * W + W + 1],
                )
            ),
        )
        for j in (0, 1)
    ]
    samples = []
    k = 0
    while k <= 2 * W:
        pos, vel, eff = (rng.normal(size=len(NAMES)) * 0.1 for _ in range(3))
        order = draw(st.one_of(st.none(), st.permutations(range(len(NAMES)))))
        msg = sample_bytes(base + k * STEP_NS, pos, vel, eff, order)
        samples.append(('sample', msg))
        if mode == 'lockstep' and draw(st.booleans()) and draw(st.booleans()):
            samples.append(('sample', msg))  # the plant retransmitted
        if draw(st.integers(0, 3)) == 0:
            break
        k += 1 if mode == 'lockstep' else draw(st.sampled_from([1, 1, 2]))
    first = draw(st.integers(0, 1)) if mode == 'lockstep' else 0
    events = samples[:]
    events.insert(first, windows[0])
    events.insert(draw(st.integers(first + 1, len(events))), windows[1])
    return events


def _bad_sample(draw: Any, mode: str, stamp: int, last: int | None) -> tuple[bytes, int]:
    """A sample the controller must ignore, and how much it adds to ``rejected``."""
    reader = lambda: JointStateReader([JOINT, motor_name(JOINT)])  # noqa: E731
    n = len(NAMES)
    pos, vel, eff = ([0.1 * (i + 1) for i in range(n)] for _ in range(3))
    kinds = ['bytes', 'truncated', 'length', 'names', 'nonfinite', 'absurd', 'negative', 'future']
    kinds += ['offgrid', 'stale'] if mode == 'lockstep' else ['past']
    kind = draw(st.sampled_from(kinds))
    if kind in ('stale', 'past') and not last:
        kind = 'negative'
    if kind == 'bytes':
        return draw(st.binary(max_size=300).filter(lambda b: rejected_by(reader, b))), 1
    if kind == 'truncated':
        full = sample_bytes(stamp, pos, vel, eff)
        return full[: draw(st.integers(0, len(full) - 1))], 1
    if kind == 'length':  # one array of another length; an empty one is NaN, unusable too
        arrays = [pos, vel, eff]
        which = draw(st.integers(0, 2))
        arrays[which] = [0.5] * draw(st.sampled_from([0, 1, n - 1, n + 1]))
        return encode_joint_state(stamp, NAMES, *arrays), 1
    if kind == 'names':
        names = list(NAMES)
        variant = draw(st.sampled_from(['no_joint', 'no_motor', 'renamed', 'duplicate', 'empty']))
        if variant == 'no_joint':
            names[J_IDX] = 'jointX'
        elif variant == 'no_motor':
            names[M_IDX] = 'joint2_motr'
        elif variant == 'renamed':
            names = [f'/{s}' for s in names]
        elif variant == 'duplicate':
            names.append(draw(st.sampled_from([JOINT, motor_name(JOINT)])))
        else:
            names = []
        k = len(names)
        return encode_joint_state(stamp, names, [0.1] * k, [0.1] * k, [0.1] * k), 1
    if kind in ('nonfinite', 'absurd'):
        arrays = [list(pos), list(vel), list(eff)]
        if kind == 'nonfinite':  # every value read is checked, joint torque included
            f, i = draw(st.sampled_from([(f, i) for f in range(3) for i in (J_IDX, M_IDX)]))
            arrays[f][i] = draw(bad_float)
        else:  # the five inputs of the law; the joint torque is not one
            f, i = draw(
                st.sampled_from([(0, J_IDX), (0, M_IDX), (1, J_IDX), (1, M_IDX), (2, M_IDX)])
            )
            arrays[f][i] = draw(absurd)
        return encode_joint_state(stamp, NAMES, *arrays), 1
    if kind == 'negative':
        return sample_bytes(-draw(st.integers(1, 10**12)), pos, vel, eff), 1
    if kind == 'offgrid':
        return sample_bytes(stamp + draw(st.integers(1, STEP_NS - 1)), pos, vel, eff), 1
    if kind == 'stale':  # lockstep: an answer to an earlier sample is harmless, not counted
        assert last is not None
        return sample_bytes(draw(st.integers(0, last // STEP_NS - 1)) * STEP_NS, pos, vel, eff), 0
    if kind == 'past':  # real time: not after the last sample used
        assert last is not None
        return sample_bytes(draw(st.integers(RT_BASE - 10 * STEP_NS, last)), pos, vel, eff), 1
    # future: lockstep, more than MAX_PERIODS_AHEAD periods past the last; real time, more
    # than MAX_FUTURE_NS past the receiver's clock
    if mode == 'lockstep':
        ahead = (last or 0) + (1001 + draw(st.integers(0, 10**6))) * STEP_NS
    else:
        ahead = time.time_ns() + draw(st.integers(10, 10**4)) * NS_PER_S
    return sample_bytes(ahead, pos, vel, eff), 1


def _bad_window(draw: Any, t0: int) -> tuple[bytes, int]:
    """A /reference message the controller must reject (counted once)."""
    t0 = draw(st.sampled_from([t0, t0 + STEP_NS, t0 + 7]))  # a bad one must not reset
    m, n = W + 1, len(JOINTS)
    rows = [([0.1] * n, [0.2] * n, [], [], k * STEP_NS) for k in range(m)]
    kind = draw(
        st.sampled_from(
            [
                'bytes',
                'truncated',
                'missing',
                'renamed',
                'duplicate',
                'nonfinite',
                'ragged',
                'order',
                'negative_tfs',
                'negative_t0',
                'empty',
                'no_joints',
            ]
        )
    )
    if kind == 'bytes':
        return draw(st.binary(max_size=300).filter(window_rejected)), 1
    if kind == 'no_joints':  # well formed but for naming no joint at all
        return trajectory_cdr(t0, [], [([], [], [], [], s) for *_, s in rows]), 1
    if kind == 'truncated':
        full = trajectory_cdr(t0, JOINTS, rows)
        return full[: draw(st.integers(0, len(full) - 1))], 1
    if kind == 'missing':  # well formed, but without this controller's joint
        return trajectory_cdr(
            t0, ['joint1', 'joint3'], [(p[:2], v[:2], a, e, s) for p, v, a, e, s in rows]
        ), 1
    if kind == 'renamed':
        return trajectory_cdr(t0, ['joint1', 'Joint2', 'joint3'], rows), 1
    if kind == 'duplicate':
        return trajectory_cdr(t0, ['joint1', JOINT, JOINT], rows), 1
    i = draw(st.integers(0, m - 1))
    if kind in ('nonfinite', 'ragged'):
        which = draw(st.integers(0, 1))  # positions or velocities
        arr = list(rows[i][which])
        if kind == 'nonfinite':
            arr[draw(st.integers(0, n - 1))] = draw(bad_float)
        else:
            arr = [0.3] * draw(st.sampled_from([0, n - 1, n + 1]))
        rows[i] = (arr, *rows[i][1:]) if which == 0 else (rows[i][0], arr, *rows[i][2:])
    elif kind == 'order':  # two points swapped, or one repeated
        j = draw(st.integers(0, m - 1).filter(lambda j: j != i))
        lo, hi = min(i, j), max(i, j)
        tfs = [r[4] for r in rows]
        tfs[lo], tfs[hi] = (tfs[hi], tfs[lo]) if draw(st.booleans()) else (tfs[lo], tfs[lo])
        rows = [(*r[:4], t) for r, t in zip(rows, tfs)]
    elif kind == 'negative_tfs':
        rows[0] = (*rows[0][:4], -draw(st.integers(1, 10**12)))
    elif kind == 'negative_t0':
        t0 = -draw(st.integers(1, 10**12))
    else:
        rows = []
    return trajectory_cdr(t0, JOINTS, rows), 1


def feed_controller(node: Any, kind: str, data: bytes) -> None:
    (node._on_reference if kind == 'ref' else node._on_sample)(data)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
@SETTINGS
@given(data=st.data())
def test_controller_ignores_malformed_input(context, params_file, mode, data):
    clean_run = data.draw(clean_controller_run(mode))
    base = 0 if mode == 'lockstep' else RT_BASE
    with intercept() as sent:
        clean_node = make_controller(context, params_file, mode)
        node = make_controller(context, params_file, mode)
        try:
            rejected = 0
            stamp = base  # of the latest clean sample
            for kind, msg in clean_run:
                if kind == 'sample':
                    stamp = decode_joint_state(msg)[0]
                for _ in range(data.draw(st.integers(0, 2))):
                    if data.draw(st.booleans()):
                        bad, counted = _bad_sample(data.draw, mode, stamp, node.stepper.last_stamp)
                        bad_kind = 'sample'
                    else:
                        (bad, counted), bad_kind = _bad_window(data.draw, base), 'ref'
                    before = node.rejected
                    feed_controller(node, bad_kind, bad)
                    assert node.rejected == before + counted, (bad_kind, bad)
                    rejected += counted
                feed_controller(clean_node, kind, msg)
                feed_controller(node, kind, msg)
            assert clean_node.rejected == 0 and node.rejected == rejected
            clean = sent_by(sent, clean_node.pub_cmd, clean_node.pub_state)
            got = sent_by(sent, node.pub_cmd, node.pub_state)
            assert sent_by(sent, clean_node.pub_cmd)  # the clean run is answered
            assert got == clean  # byte for byte: garbage changed nothing
            assert all(finite_joint_state(m) for m in got)
        finally:
            clean_node.destroy_node()
            node.destroy_node()


_stamp = st.integers(-(2**31) * NS_PER_S, 2**31 * NS_PER_S - 1)


@st.composite
def any_sample(draw: Any) -> bytes:
    names = draw(st.lists(st.sampled_from(NAMES + ['x']), max_size=8))
    arrays = [
        draw(st.lists(st.floats(), min_size=size, max_size=size))
        for size in (draw(st.sampled_from([0, len(names), len(names) + 1])) for _ in range(3))
    ]
    stamp = draw(
        st.one_of(
            _stamp,
            st.integers(0, 3000).map(lambda k: k * STEP_NS),
            st.integers(0, 3000).map(lambda k: RT_BASE + k * STEP_NS),
        )
    )
    return encode_joint_state(stamp, names, *arrays)


@st.composite
def any_window(draw: Any) -> bytes:
    names = draw(
        st.one_of(
            st.permutations(JOINTS),
            st.lists(st.sampled_from(JOINTS + ['x']), unique=True, max_size=4),
        )
    )
    m, n = draw(st.integers(1, 6)), len(names)
    if names and draw(st.booleans()):  # well formed, any finite value (huge ones overflow)
        vals = st.lists(
            st.floats(allow_nan=False, allow_infinity=False), min_size=m * n, max_size=m * n
        ).map(lambda v: np.reshape(np.array(v), (m, n)))
        t0 = draw(st.sampled_from([0, RT_BASE, 5 * STEP_NS]))
        return encode_window(
            grid_window(
                t0,
                names,
                draw(st.integers(0, 3000)),
                draw(st.sampled_from([STEP_NS, 1, 3 * STEP_NS])),
                draw(vals),
                draw(vals),
            )
        )
    point = st.tuples(
        st.lists(st.floats(), max_size=4),
        st.lists(st.floats(), max_size=4),
        st.lists(st.floats(), max_size=2),
        st.lists(st.floats(), max_size=2),
        st.integers(-(2**31) * NS_PER_S, 2**31 * NS_PER_S - 1),
    )
    return trajectory_cdr(draw(_stamp), names, draw(st.lists(point, max_size=4)))


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
@SETTINGS
@given(
    msgs=st.lists(
        st.one_of(
            st.tuples(st.just('sample'), st.one_of(any_sample(), st.binary(max_size=300))),
            st.tuples(st.just('ref'), st.one_of(any_window(), st.binary(max_size=300))),
        ),
        max_size=30,
    )
)
def test_controller_never_raises_nor_publishes_non_finite(context, params_file, mode, msgs):
    with intercept() as sent:
        node = make_controller(context, params_file, mode)
        try:
            for kind, msg in msgs:
                feed_controller(node, kind, msg)
            assert all(finite_joint_state(m) for m in sent_by(sent, node.pub_cmd, node.pub_state))
        finally:
            node.destroy_node()


def _huge_window() -> bytes:
    """A 160 kB JointTrajectory: 10 000 joints, one point, but a point count of 10^6."""
    n = 10_000
    names = [f'j{i:05d}' for i in range(n)]
    data = bytearray(
        encode_window(grid_window(0, names, 0, STEP_NS, np.zeros((1, n)), np.zeros((1, n))))
    )
    off = len(trajectory_cdr(0, names, [])) - 4  # the point count ends the header
    assert data[off : off + 4] == (1).to_bytes(4, 'little')
    data[off : off + 4] = (10**6).to_bytes(4, 'little')
    return bytes(data)


def test_controller_survives_a_window_claiming_absurd_sizes(context, params_file):
    """Regression: the point count is checked against the message size before decode_window
    allocates (10^6 x 10^4 float64 would be 80 GB): ContractError, counted, nothing sent."""
    huge = _huge_window()
    with pytest.raises(ContractError, match='points in'):
        decode_window(huge)
    with intercept() as sent:
        node = make_controller(context, params_file, 'lockstep')
        try:
            node._on_reference(huge)
            assert node.rejected == 1
            assert sent_by(sent, node.pub_cmd, node.pub_state) == []
        finally:
            node.destroy_node()


def test_controller_rejects_big_endian_sample_after_a_good_one(context, params_file):
    with intercept() as sent:
        node = make_controller(context, params_file, 'lockstep')
        try:
            node._on_reference(
                encode_window(
                    grid_window(0, JOINTS, 0, STEP_NS, np.zeros((3, 3)), np.zeros((3, 3)))
                )
            )
            zeros = (np.zeros(len(NAMES)),) * 3
            node._on_sample(sample_bytes(0, *zeros))
            assert len(sent_by(sent, node.pub_cmd)) == 1
            node._on_sample(b'\x00\x00' + sample_bytes(STEP_NS, *zeros)[2:])
            assert node.rejected == 1 and len(sent_by(sent, node.pub_cmd)) == 1
        finally:
            node.destroy_node()


# -- the trajectory node ------------------------------------------------------------------------


def make_trajectory(context: Context, params_file: str, mode: str) -> Any:
    from fjr_controller.trajectory_node import TrajectoryNode

    return make_node(
        TrajectoryNode,
        context,
        params_file,
        'fuzz_trajectory',
        f'mode:={mode}',
        f'window_s:={W * STEP_NS / NS_PER_S}',
    )


def expected_window(node: Any, j: int, t0: int) -> bytes:
    """Window j as SPEC §3 gives it: θd(k ε), θ̇d(k ε) at the points jW … (j + 1)W (W: node.W)."""
    from fjr_controller.trajectory import window_points

    w = node.W  # the node's window in its mode (real time: realtime.window_s)
    pos, vel = window_points(node.traj, j * w, w + 1, node.eps)
    return encode_window(grid_window(t0, JOINTS, j * w, STEP_NS, pos, vel))


@st.composite
def unreadable_stamp(draw: Any, allow_zero: bool) -> bytes:
    """A message whose stamp the trajectory node cannot use: short, foreign encapsulation,
    negative (or, for a first sample, zero)."""
    kind = draw(
        st.sampled_from(['short', 'encapsulation', 'negative'] + (['zero'] if allow_zero else []))
    )
    if kind == 'short':
        return draw(st.binary(max_size=11))
    tail = draw(st.binary(max_size=40))
    if kind == 'encapsulation':
        head = draw(
            st.tuples(st.integers(0, 255), st.integers(0, 255)).filter(
                lambda h: h[0] != 0 or h[1] not in (0, 1, 6, 7)
            )
        )
        return bytes(head) + draw(st.binary(min_size=10, max_size=10)) + tail
    sec = -draw(st.integers(1, 2**31)) if kind == 'negative' else 0
    nsec = draw(st.integers(0, 2**32 - 1)) if kind == 'negative' else 0
    little = draw(st.booleans())
    return (
        b'\x00\x01\x00\x00' + sec.to_bytes(4, 'little', signed=True) + nsec.to_bytes(4, 'little')
        if little
        else b'\x00\x00\x00\x00' + sec.to_bytes(4, 'big', signed=True) + nsec.to_bytes(4, 'big')
    ) + tail


@st.composite
def bad_clock(draw: Any, next_window: int) -> bytes:
    """A /clock message the lockstep trajectory node at ``next_window`` must reject: an
    unusable stamp, not 12 bytes, or more than WINDOWS_AHEAD windows past ``next_window``."""
    kind = draw(st.sampled_from(['stamp', 'length', 'ahead']))
    if kind == 'stamp':
        return draw(unreadable_stamp(False))
    if kind == 'length':  # a usable stamp, but not (only) a Clock
        return encode_clock(draw(st.integers(0, 6 * W * STEP_NS))) + draw(
            st.binary(min_size=1, max_size=40)
        )
    first_bad = (next_window + WINDOWS_AHEAD + 1) * W * STEP_NS
    return encode_clock(draw(st.integers(first_bad, (2**31 - 1) * NS_PER_S)))


@SETTINGS
@given(data=st.data())
def test_trajectory_lockstep_windows_follow_the_clock(context, params_file, data):
    clocks = data.draw(st.lists(st.integers(0, 6 * W), min_size=1, max_size=12))
    with intercept() as sent:
        clean_node = make_trajectory(context, params_file, 'lockstep')
        node = make_trajectory(context, params_file, 'lockstep')
        try:
            rejected = 0
            furthest = 0
            for k in clocks:
                for g in data.draw(st.lists(bad_clock(node.next_window), max_size=2)):
                    before = node.next_window
                    node._on_clock(g)
                    rejected += 1
                    assert node.rejected == rejected and node.next_window == before, g
                stamp = k * STEP_NS + data.draw(st.sampled_from([0, 0, 1, STEP_NS - 1]))
                clean_node._on_clock(encode_clock(stamp))
                node._on_clock(encode_clock(stamp))
                furthest = max(furthest, k)
                # windows 0 and 1 at once; then the one after the window the run is in
                assert node.next_window == max(2, furthest // W + 2)
            assert clean_node.rejected == 0
            got = sent_by(sent, node.pub)
            assert got == sent_by(sent, clean_node.pub)
            assert got == [expected_window(node, j, 0) for j in range(node.next_window)]
            # sampled at each grid stamp, the windows are the offline reference, bit for bit
            from fjr_controller.trajectory import evaluate

            track = ReferenceTrack(JOINTS, keep=len(got))
            for w in got:
                track.add(decode_window(w))
            for k in range(0, node.next_window * W + 1, max(1, W // 2)):
                want = evaluate(node.traj, k * node.eps)
                got_k = track.sample(k * STEP_NS)
                assert got_k is not None
                assert got_k[0].tobytes() == want[0].tobytes()
                assert got_k[1].tobytes() == want[1].tobytes()
            assert track.sample((node.next_window * W + 1) * STEP_NS) is None
        finally:
            clean_node.destroy_node()
            node.destroy_node()


@st.composite
def bad_first_sample(draw: Any) -> bytes:
    """A first sample the real-time trajectory node must reject: not a JointState with every
    joint and its motor (finite, consistent lengths), or a stamp not in (0, now + MAX_FUTURE_NS].
    """
    kind = draw(
        st.sampled_from(['stamp', 'names', 'length', 'nonfinite', 'zero', 'negative', 'future'])
    )
    n = len(NAMES)
    arrays = [[0.0] * n for _ in range(3)]
    if kind == 'stamp':
        return draw(unreadable_stamp(True))
    if kind == 'names':  # a joint or a motor missing, or a name twice
        names = draw(
            st.lists(st.sampled_from(NAMES + ['x']), max_size=8).filter(
                lambda ns: not set(NAMES) <= set(ns) or len(set(ns)) != len(ns)
            )
        )
        k = len(names)
        return encode_joint_state(RT_BASE, names, [0.0] * k, [0.0] * k, [0.0] * k)
    if kind == 'length':
        arrays[draw(st.integers(0, 2))] = [0.0] * draw(st.sampled_from([1, n - 1, n + 1]))
        return encode_joint_state(RT_BASE, NAMES, *arrays)
    if kind == 'nonfinite':
        arrays[draw(st.integers(0, 2))][draw(st.integers(0, n - 1))] = draw(bad_float)
        return encode_joint_state(RT_BASE, NAMES, *arrays)
    if kind == 'zero':
        return encode_joint_state(0, NAMES, *arrays)
    if kind == 'negative':
        return encode_joint_state(-draw(st.integers(1, 2**31 * NS_PER_S)), NAMES, *arrays)
    # future: beyond now + MAX_FUTURE_NS by at least 10 s (the node reads its clock later)
    ahead = time.time_ns() + MAX_FUTURE_NS + draw(st.integers(10, 10**6)) * NS_PER_S
    return encode_joint_state(min(ahead, (2**31 - 1) * NS_PER_S), NAMES, *arrays)


@SETTINGS
@given(data=st.data(), t0=st.integers(1, time.time_ns()))  # not after now
def test_trajectory_realtime_starts_at_the_first_sample(context, params_file, data, t0):
    with intercept() as sent:
        node = make_trajectory(context, params_file, 'realtime')
        try:
            # before the first sample: windows 0 and 1 holding the first point
            held = [expected_window(node, j, T0_NOT_STARTED_NS) for j in (0, 1)]
            assert sent_by(sent, node.pub) == held
            garbage = data.draw(st.lists(bad_first_sample(), max_size=6))
            for g in garbage:
                node._on_first(g)
            assert node.rejected == len(garbage) and node.t0 == T0_NOT_STARTED_NS
            assert sent_by(sent, node.pub) == held
            first = sample_bytes(t0, *(np.zeros(len(NAMES)),) * 3)
            node._on_first(first)
            assert node.t0 == t0
            windows = sent_by(sent, node.pub)
            assert windows == held + [expected_window(node, j, t0) for j in (0, 1)]
            node._on_first(sample_bytes(t0 + STEP_NS, *(np.zeros(len(NAMES)),) * 3))
            assert node.t0 == t0 and sent_by(sent, node.pub) == windows  # t0 is kept
            assert node.rejected == len(garbage)
        finally:
            node.destroy_node()


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
@SETTINGS
@given(
    msgs=st.lists(
        st.one_of(
            st.binary(max_size=80),
            st.integers(-(2**31) * NS_PER_S, 2**31 * NS_PER_S - 1).map(encode_clock),
            any_sample(),
        ),
        max_size=20,
    )
)
def test_trajectory_never_raises_nor_publishes_non_finite(context, params_file, mode, msgs):
    with intercept() as sent:
        node = make_trajectory(context, params_file, mode)
        try:
            for msg in msgs:
                (node._on_clock if mode == 'lockstep' else node._on_first)(msg)
            for w in sent_by(sent, node.pub):
                win = decode_window(w)  # well formed: finite, increasing, on the grid
                assert win.joint_names == tuple(JOINTS)
                assert np.all(win.tfs_ns % STEP_NS == 0)
        finally:
            node.destroy_node()


class Runaway(Exception):
    """Raised by a publisher that was asked for too many messages."""


def test_trajectory_far_future_clock_is_bounded(context, params_file):
    """Regression: one far-future /clock (2^31 s / 4 ms = 5e11 windows) is rejected, not
    answered with every window up to it."""
    with intercept():
        node = make_trajectory(context, params_file, 'lockstep')
        limit = 1000 // W + 3  # the controllers accept stamps <= 1000 periods ahead
        count = [0]

        def publish(_msg: bytes) -> None:
            count[0] += 1
            if count[0] > limit:
                raise Runaway(f'{count[0]} windows for one /clock message')

        node.pub.publish = publish
        try:
            node._on_clock(encode_clock((2**31 - 1) * NS_PER_S))
            assert count[0] == 0 and node.rejected == 1 and node.next_window == 2
        finally:
            node.destroy_node()


def test_trajectory_clock_bound_is_max_windows_ahead(context, params_file):
    """A /clock in window next_window + MAX_WINDOWS_AHEAD is answered with the windows up to
    the one after it; one a period later is rejected."""
    from fjr_controller.trajectory_node import MAX_WINDOWS_AHEAD

    assert MAX_WINDOWS_AHEAD == WINDOWS_AHEAD
    with intercept() as sent:
        node = make_trajectory(context, params_file, 'lockstep')
        try:
            assert node.next_window == 2  # windows 0 and 1 at start
            first_bad = (2 + WINDOWS_AHEAD + 1) * W * STEP_NS
            for bad in (encode_clock(first_bad), encode_clock(0) + b'\x00', encode_clock(0)[:-1]):
                node._on_clock(bad)
            assert node.rejected == 3 and node.next_window == 2
            node._on_clock(encode_clock(first_bad - 1))  # the last period still accepted
            assert node.rejected == 3 and node.next_window == 2 + WINDOWS_AHEAD + 2
            assert sent_by(sent, node.pub) == [
                expected_window(node, j, 0) for j in range(node.next_window)
            ]
            node._on_clock(encode_clock(first_bad))  # now within the bound: one window more
            assert node.rejected == 3 and node.next_window == 2 + WINDOWS_AHEAD + 3
            assert len(sent_by(sent, node.pub)) == node.next_window
        finally:
            node.destroy_node()


@pytest.mark.parametrize(
    'first',
    [
        b'\x00\x01\x00\x00' + (5).to_bytes(4, 'little') + bytes(4),  # a stamp, no JointState
        encode_joint_state((2**31 - 1) * NS_PER_S, NAMES, *([0.0] * 6,) * 3),  # year 2038
        encode_joint_state(RT_BASE, JOINTS, *([0.0] * 3,) * 3),  # no <joint>_motor entries
        encode_joint_state(RT_BASE, NAMES[1:], *([0.0] * 5,) * 3),  # joint1 missing
        encode_joint_state(0, NAMES, *([0.0] * 6,) * 3),  # stamp 0
    ],
    ids=['not_a_joint_state', 'far_future', 'no_motors', 'joint_missing', 'zero_stamp'],
)
def test_trajectory_realtime_rejects_bad_first_sample(context, params_file, first):
    """Regression: the first sample must be a /joint_states JointState with every joint and
    its motor, stamped in (0, now + MAX_FUTURE_NS]; else it is counted and t0 stays not
    started (only the windows holding the first point went out)."""
    with intercept() as sent:
        node = make_trajectory(context, params_file, 'realtime')
        try:
            node._on_first(first)
            assert node.t0 == T0_NOT_STARTED_NS and node.rejected == 1
            assert sent_by(sent, node.pub) == [
                expected_window(node, j, T0_NOT_STARTED_NS) for j in (0, 1)
            ]
        finally:
            node.destroy_node()


# -- the plant ----------------------------------------------------------------------------------


def make_plant(context: Context, params_file: str, mode: str = 'lockstep') -> Any:
    """A plant that has started (sample 0 out in lockstep) without waiting for a graph."""
    from fjr_plant.node import PlantNode

    node = make_node(
        PlantNode,
        context,
        params_file,
        'fuzz_plant',
        f'mode:={mode}',
        'lockstep.min_subscribers:=0',
    )
    node.started = True
    if mode == 'lockstep':
        node.loop.start(time.monotonic())
    return node


def command(stamp: int, joint: str, v: float) -> bytes:
    return encode_joint_state(stamp, [joint], effort=[v])


def _bad_command(draw: Any, joint: str, stamp: int) -> tuple[bytes, int]:
    """A command for ``joint`` the lockstep plant at sample ``stamp`` must ignore."""
    reader = lambda: JointStateReader([joint], exact=True)  # noqa: E731
    kind = draw(
        st.sampled_from(
            [
                'bytes',
                'truncated',
                'nonfinite',
                'absurd',
                'name',
                'extra_name',
                'no_names',
                'duplicate',
                'no_effort',
                'length',
                'bad_position',
                'negative',
                'future',
                'stale',
            ]
        )
    )
    if kind == 'stale' and stamp == 0:
        kind = 'future'
    if kind == 'bytes':
        return draw(st.binary(max_size=120).filter(lambda b: rejected_by(reader, b))), 1
    if kind == 'truncated':
        full = command(stamp, joint, 1.0)
        return full[: draw(st.integers(0, len(full) - 1))], 1
    if kind == 'nonfinite':
        return command(stamp, joint, draw(bad_float)), 1
    if kind == 'absurd':  # beyond limits.command_v
        v = draw(st.floats(COMMAND_V, 1e300, exclude_min=True))
        return command(stamp, joint, v if draw(st.booleans()) else -v), 1
    if kind == 'name':
        return command(stamp, draw(st.sampled_from(['other', f'/{joint}', joint.upper()])), 1.0), 1
    if kind == 'extra_name':  # the joint and another entry, in either order
        names = [joint, draw(st.sampled_from([j for j in JOINTS if j != joint] + ['x']))]
        if draw(st.booleans()):
            names.reverse()
        return encode_joint_state(stamp, names, effort=[1.0, 1.0]), 1
    if kind == 'no_names':
        return encode_joint_state(stamp, [], effort=[]), 1
    if kind == 'duplicate':
        return encode_joint_state(stamp, [joint, joint], effort=[1.0, 1.0]), 1
    if kind == 'no_effort':
        return encode_joint_state(stamp, [joint], [1.0], [1.0]), 1
    if kind == 'length':
        return encode_joint_state(stamp, [joint], effort=[1.0, 2.0]), 1
    if kind == 'bad_position':  # a non-finite value anywhere in the message
        return encode_joint_state(stamp, [joint], [draw(bad_float)], [], [1.0]), 1
    if kind == 'negative':
        return command(-draw(st.integers(1, 10**12)), joint, 1.0), 1
    if kind == 'future':  # not the current sample, on the grid or off it
        return command(stamp + draw(st.integers(1, 10**6 * STEP_NS)), joint, 1.0), 1
    # stale: an answer to an earlier (re-sent) sample, harmless and not counted
    return command(draw(st.integers(0, stamp - 1)), joint, 1.0), 0


@SETTINGS
@given(data=st.data(), steps=st.integers(1, 5), seed=st.integers(0, 2**32 - 1))
def test_plant_ignores_malformed_commands(context, params_file, data, steps, seed):
    rng = np.random.default_rng(seed)
    with intercept() as sent:
        clean_node = make_plant(context, params_file)
        node = make_plant(context, params_file)
        try:
            rejected = 0
            for k in range(steps):
                stamp = k * STEP_NS
                volts = rng.uniform(-COMMAND_V, COMMAND_V, size=len(JOINTS)) * 0.05
                for i in data.draw(st.permutations(range(len(JOINTS)))):
                    for _ in range(data.draw(st.integers(0, 2))):
                        bad_i = data.draw(st.integers(0, len(JOINTS) - 1))
                        bad, counted = _bad_command(data.draw, JOINTS[bad_i], stamp)
                        before = node.rejected
                        node._on_command(bad_i, bad)
                        assert node.rejected == before + counted, (bad_i, bad)
                        rejected += counted
                        assert node.hw.core.k == k
                    msg = command(stamp, JOINTS[i], float(volts[i]))
                    clean_node._on_command(i, msg)
                    node._on_command(i, msg)
            assert clean_node.rejected == 0 and node.rejected == rejected
            assert node.hw.core.k == clean_node.hw.core.k == steps
            clean = sent_by(sent, clean_node.pub_state, clean_node.pub_clock)
            got = sent_by(sent, node.pub_state, node.pub_clock)
            assert len(clean) == 2 * (steps + 1)  # /clock and /joint_states per sample
            assert got == clean  # byte for byte: garbage changed nothing
            states = sent_by(sent, node.pub_state)
            assert all(finite_joint_state(m) for m in states)
            assert [decode_joint_state(m)[:2] for m in states] == [
                (k * STEP_NS, NAMES) for k in range(steps + 1)
            ]
        finally:
            clean_node.destroy_node()
            node.destroy_node()


@pytest.mark.parametrize(
    'names', [['joint1', 'joint2'], ['joint2', 'joint1'], ['joint1', 'x', 'joint3']]
)
def test_plant_rejects_command_with_extra_names(context, params_file, names):
    """Regression: a voltage_command must name exactly [joint] (contract: name = [joint])."""
    with intercept():
        node = make_plant(context, params_file)
        try:
            node._on_command(0, encode_joint_state(0, names, effort=[1.0] * len(names)))
            assert node.rejected == 1 and node.loop.commands == {}
            node._on_command(0, command(0, 'joint1', 1.0))  # the plain command still applies
            assert node.rejected == 1 and node.loop.commands != {}
        finally:
            node.destroy_node()


@SETTINGS
@given(
    msgs=st.lists(
        st.tuples(
            st.integers(0, len(JOINTS) - 1),
            st.one_of(
                st.binary(max_size=120),
                st.builds(
                    command,
                    st.integers(0, 3).map(lambda k: k * STEP_NS),
                    st.sampled_from(JOINTS),
                    st.floats(),
                ),
                any_sample(),
            ),
        ),
        max_size=30,
    )
)
def test_plant_never_raises_nor_publishes_non_finite(context, params_file, msgs):
    with intercept() as sent:
        node = make_plant(context, params_file)
        try:
            for i, msg in msgs:
                node._on_command(i, msg)
            assert all(finite_joint_state(m) for m in sent_by(sent, node.pub_state))
        finally:
            node.destroy_node()


@SETTINGS
@given(
    published_k=st.integers(0, 20),
    t0=st.integers(0, 10**15),
    cmds=st.lists(
        st.tuples(
            st.integers(0, len(JOINTS) - 1),
            st.integers(-3, 25),
            st.sampled_from([0, 0, 0, 1, STEP_NS // 2]),
        ),
        max_size=25,
    ),
)
def test_plant_realtime_accepts_only_new_answers_to_published_samples(
    context, params_file, published_k, t0, cmds
):
    with intercept():
        node = make_plant(context, params_file, 'realtime')
        try:
            loop = node.loop
            loop.t0_ns, loop.published_k, loop.wall0 = t0, published_k, time.monotonic()
            writes: list[tuple[Any, ...]] = []  # the commands written to the hardware
            write = node.hw.write
            node.hw.write = lambda *a: (writes.append(a), write(*a))[1]
            last = [-1] * len(JOINTS)
            rejected = 0
            for i, k, off in cmds:
                node._on_command(i, command(t0 + k * STEP_NS + off, JOINTS[i], 1.0))
                if off == 0 and 0 <= k <= published_k and k > last[i]:
                    last[i] = k
                else:  # answers no published sample (or a negative stamp), or answered
                    rejected += 1
                assert node.rejected == rejected, (i, k, off)
            assert loop.last_cmd_k == last
            assert len(writes) == len(cmds) - rejected
        finally:
            node.destroy_node()
