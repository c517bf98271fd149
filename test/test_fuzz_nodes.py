"""Property tests: random and malformed messages fed straight to each node's callbacks.

The nodes run in-process (real rclpy, a private context, publishers intercepted). Two
properties per node:

* it never raises on any input and never publishes a non-finite number;
* malformed messages (wrong lengths, unknown or missing names, NaN/Inf, off-grid, past or far
  future stamps, random bytes) are ignored and counted: interleaving them with a clean input
  sequence leaves every published byte unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import rclpy
from hypothesis import given, HealthCheck, settings, strategies as st
from rclpy.context import Context

from fjr_msgs_py.cdr import decode_joint_state, encode_joint_state
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.contract import JOINT_STATES, MOTOR_CURRENTS, MOTOR_STATES, REFERENCE

JOINTS = ['joint1', 'joint2', 'joint3']
STEP_NS = 1_000_000
KEYS = {'js': JOINT_STATES, 'ms': MOTOR_STATES, 'cur': MOTOR_CURRENTS, 'ref': REFERENCE}
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


@pytest.fixture(scope='module')
def params_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Sim 1's parameters for every node, renamed to the fuzz nodes' names."""
    from fjr_bringup.scenario import load_scenario, write_params_file
    params = load_scenario('sim1').node_params_for_graph()
    renamed = {'/**': params.get('/**', {}),
               'fuzz_controller': params['joint2_controller'],
               'fuzz_trajectory': params['trajectory'], 'fuzz_plant': params['plant']}
    return str(write_params_file(renamed, tmp_path_factory.mktemp('fuzz') / 'params.yaml'))


@pytest.fixture(scope='module')
def context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


class Capture:
    """Replaces a publisher's ``publish``; keeps the serialized messages."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def __call__(self, msg: Any) -> None:
        assert isinstance(msg, (bytes, bytearray)), type(msg)
        self.sent.append(bytes(msg))


def _finite_payload(data: bytes) -> bool:
    _, _, pos, vel, eff = decode_joint_state(data)
    return all(np.all(np.isfinite(a)) for a in (pos, vel, eff))


def _unparseable(data: bytes) -> bool:
    """True if ``data`` is not a well-formed JointState (random bytes rarely are)."""
    try:
        decode_joint_state(data)
    except ContractError:
        return True
    return False


def clean_inputs(k: int, rng: np.random.Generator) -> list[tuple[str, bytes]]:
    """The four inputs of step k, as the plant and the trajectory node publish them."""
    stamp = k * STEP_NS
    th, thd, thm, thmd, cur = (rng.normal(size=3) * 0.1 for _ in range(5))
    ref = np.cos(np.full(3, k * 1e-3)), -np.sin(np.full(3, k * 1e-3))
    return [('js', encode_joint_state(stamp, JOINTS, th, thd, [0.0] * 3)),
            ('ms', encode_joint_state(stamp, JOINTS, thm, thmd)),
            ('cur', encode_joint_state(stamp, JOINTS, effort=cur)),
            ('ref', encode_joint_state(stamp, JOINTS, ref[0], ref[1]))]


bad_float = st.sampled_from([math.nan, math.inf, -math.inf, 1e300])


@st.composite
def malformed(draw: Any, k: int) -> tuple[str, bytes]:
    """A message the contract rejects, for a node that has answered up to step k - 1."""
    key = draw(st.sampled_from(sorted(KEYS)))
    kind = draw(st.sampled_from(['bytes', 'length', 'names', 'nonfinite', 'offgrid', 'past',
                                 'future']))
    stamp = k * STEP_NS
    vals = [0.1, 0.2, 0.3]
    if kind == 'bytes':
        return key, draw(st.binary(max_size=200))
    if kind == 'length':
        n = draw(st.sampled_from([0, 1, 2, 4]))
        arr = [0.1] * n
        data = (encode_joint_state(stamp, JOINTS, effort=arr) if key == 'cur'
                else encode_joint_state(stamp, JOINTS, arr, arr))
        return key, data
    if kind == 'names':
        # the controller is joint2's: none of these gives it one clean joint2 entry
        names = draw(st.sampled_from([['joint1', 'joint3'], ['a', 'b', 'c'],
                                      ['jointX', 'joint1', 'joint3'], [],
                                      ['joint2', 'joint2']]))
        n = len(names)
        return key, encode_joint_state(stamp, names, [0.1] * n, [0.1] * n, [0.1] * n)
    if kind == 'nonfinite':
        bad = list(vals)
        bad[1] = draw(bad_float)  # joint2's entry
        data = (encode_joint_state(stamp, JOINTS, effort=bad) if key == 'cur'
                else encode_joint_state(stamp, JOINTS, bad, vals))
        return key, data
    if kind == 'offgrid':
        stamp += draw(st.integers(1, STEP_NS - 1))
    elif kind == 'past':
        if k < 2:
            return key, b'\x00\x01'
        stamp = draw(st.integers(0, k - 2)) * STEP_NS
    else:  # far future
        stamp += draw(st.integers(10**6, 10**9)) * STEP_NS
    data = (encode_joint_state(stamp, JOINTS, effort=vals) if key == 'cur'
            else encode_joint_state(stamp, JOINTS, vals, vals))
    return key, data


def make_node(cls: type, context: Context, params_file: str, name: str, *overrides: str) -> Any:
    """``cls`` in ``context`` under node name ``name``, with ``-p`` ``overrides``."""
    args = ['--ros-args', '--params-file', params_file, '-r', f'__node:={name}']
    for item in overrides:
        args += ['-p', item]
    return cls(context=context, cli_args=args, use_global_arguments=False)


def make_controller(context: Context, params_file: str) -> tuple[Any, Capture]:
    from fjr_controller.node import VoltageController
    node = make_node(VoltageController, context, params_file, 'fuzz_controller',
                     'joint:=joint2', 'min_command_subscribers:=0')
    cap = Capture()
    node.pub_cmd.publish = cap
    node.pub_state.publish = cap
    return node, cap


@SETTINGS
@given(data=st.data(), steps=st.integers(2, 6))
def test_controller_ignores_malformed_input(context, params_file, data, steps):
    rng_seed = data.draw(st.integers(0, 2**32 - 1))
    clean_node, clean = make_controller(context, params_file)
    node, cap = make_controller(context, params_file)
    try:
        rejected = 0
        for k in range(steps):
            for key, msg in clean_inputs(k, np.random.default_rng(rng_seed + k)):
                clean_node._on_input(key, KEYS[key], msg)
                for key_bad, bad in data.draw(st.lists(malformed(k), max_size=2)):
                    before = node.rejected
                    node._on_input(key_bad, KEYS[key_bad], bad)
                    assert node.rejected == before + 1, (key_bad, bad)
                    rejected += 1
                node._on_input(key, KEYS[key], msg)
        assert node.rejected == rejected
        assert len(clean.sent) == 2 * steps
        assert cap.sent == clean.sent  # byte for byte: garbage changed nothing
        assert all(_finite_payload(m) for m in cap.sent)
    finally:
        clean_node.destroy_node()
        node.destroy_node()


@SETTINGS
@given(msgs=st.lists(st.tuples(st.sampled_from(sorted(KEYS)),
                               st.one_of(st.binary(max_size=300),
                                         st.builds(lambda s, n, p, e: encode_joint_state(
                                             s, n, p, p, e),
                                             st.integers(0, 2**40),
                                             st.lists(st.sampled_from(JOINTS + ['x']),
                                                      max_size=4),
                                             st.lists(st.floats(allow_nan=True,
                                                                allow_infinity=True),
                                                      max_size=4),
                                             st.lists(st.floats(allow_nan=True,
                                                                allow_infinity=True),
                                                      max_size=4)))),
                     max_size=30))
def test_controller_never_raises_nor_publishes_non_finite(context, params_file, msgs):
    node, cap = make_controller(context, params_file)
    try:
        for key, msg in msgs:
            node._on_input(key, KEYS[key], msg)
        assert all(_finite_payload(m) for m in cap.sent)
    finally:
        node.destroy_node()


@SETTINGS
@given(data=st.data())
def test_trajectory_node_ignores_malformed_joint_states(context, params_file, data):
    from fjr_controller.trajectory_node import TrajectoryNode
    node = make_node(TrajectoryNode, context, params_file, 'fuzz_trajectory',
                     'min_subscribers:=0')
    cap = Capture()
    node.pub.publish = cap
    try:
        garbage = data.draw(st.lists(st.binary(max_size=120).filter(_unparseable),
                                     max_size=10))
        for g in garbage:
            node._on_state(g)
        node._on_state(encode_joint_state(0, JOINTS, [0.0] * 3, [0.0] * 3, [0.0] * 3))
        assert len(cap.sent) == 1 and _finite_payload(cap.sent[0])
        assert node.rejected == len(garbage)
        node._on_state(encode_joint_state(5 * STEP_NS, JOINTS, [0.0] * 3, [0.0] * 3))
        node._on_state(encode_joint_state(2 * STEP_NS, JOINTS, [0.0] * 3, [0.0] * 3))
        assert len(cap.sent) == 2  # the out-of-order sample got no reference
        assert node.rejected == len(garbage) + 1
        # Off-grid and far-future stamps are rejected too, and do not poison what follows.
        node._on_state(encode_joint_state(5 * STEP_NS + 1, JOINTS, [0.0] * 3, [0.0] * 3))
        node._on_state(encode_joint_state(10**9 * STEP_NS, JOINTS, [0.0] * 3, [0.0] * 3))
        assert node.rejected == len(garbage) + 3
        node._on_state(encode_joint_state(6 * STEP_NS, JOINTS, [0.0] * 3, [0.0] * 3))
        assert len(cap.sent) == 3 and decode_joint_state(cap.sent[-1])[0] == 6 * STEP_NS
    finally:
        node.destroy_node()


@SETTINGS
@given(data=st.data())
def test_plant_ignores_malformed_commands(context, params_file, data):
    from fjr_plant.node import PlantNode
    node = make_node(PlantNode, context, params_file, 'fuzz_plant',
                     'lockstep.min_subscribers:=0')
    try:
        node._started = True
        stamp = node._stamp()
        for _ in range(data.draw(st.integers(1, 10))):
            joint = data.draw(st.sampled_from(JOINTS))
            kind = data.draw(st.sampled_from(['bytes', 'nonfinite', 'name', 'length',
                                              'absurd', 'future']))
            if kind == 'bytes':
                msg = data.draw(st.binary(max_size=120))
            elif kind == 'nonfinite':
                msg = encode_joint_state(stamp, [joint], effort=[data.draw(bad_float)])
            elif kind == 'absurd':
                msg = encode_joint_state(stamp, [joint], effort=[1e6])  # > limits.command_v
            elif kind == 'future':
                msg = encode_joint_state(stamp + data.draw(st.integers(1, 10**6)) * STEP_NS,
                                         [joint], effort=[1.0])
            elif kind == 'name':
                msg = encode_joint_state(stamp, ['other'], effort=[1.0])
            else:
                msg = encode_joint_state(stamp, [joint], effort=[1.0, 2.0])
            before = node.rejected
            node._on_command(joint, msg)
            assert node.rejected == before + 1
        assert node.commands == {}  # nothing garbage reached the motors
        assert node.core.k == 0
    finally:
        node.destroy_node()
