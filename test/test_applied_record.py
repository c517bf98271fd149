"""The applied-voltage record on ``/joint_states`` (``<joint>_applied``, docs/contract.md § 2).

Its encoding is exact (hypothesis round trip through the CDR bytes); a message without it is
the bytes it always was; readers that do not ask for it read the same values with or without
it; a bag with it reads as the same run; the controller passes it to the law, so that
``hw.received_voltage: held`` uses it, and without it steps exactly as before.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_array_equal
import pytest
from test_controller_steppers import JOINT, PNS, FakeController, window

from fjr_controller.law import VoltageLaw
from fjr_controller.run import ControllerRun
from fjr_hardware.interface import AppliedVoltage, JointInputs, JointSample
from fjr_hardware.received import ReceivedVoltage, step_law
from fjr_msgs_py.cdr import ContractEncoder, JointStateReader, joint_state_layout
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    applied_entries,
    applied_from_entries,
    applied_name,
    applied_names,
    motor_name,
    state_names,
)
from fjr_msgs_py.errors import ContractError
from fjr_sim.scenario import load_scenario

JOINTS = ('joint1', 'joint2', 'joint3')
FIELDS = [f for f, _ in CONTROLLER_STATE_FIELDS]
ENC = ContractEncoder(JOINTS, FIELDS)
N = len(JOINTS)


def joint_sample(stamp: int, values: np.ndarray, applied: AppliedVoltage | None = None):
    """A JointSample from (6, n) values (θ, θ̇, θm, θ̇m, Ia, τ)."""
    return JointSample(stamp, *(np.asarray(v, dtype=float) for v in values), applied=applied)


_finite = st.floats(-1e6, 1e6, allow_nan=False)
_values = st.lists(st.lists(_finite, min_size=N, max_size=N), min_size=6, max_size=6)


@settings(max_examples=200, deadline=None)
@given(
    stamp=st.integers(0, (2**31 - 1) * 10**9),  # builtin_interfaces/Time's int32 seconds
    ages=st.lists(st.integers(0, 2**51 - 1), min_size=N, max_size=N),
    volt_seconds=st.lists(_finite, min_size=N, max_size=N),
    volts=st.lists(_finite, min_size=N, max_size=N),
    values=_values,
)
def test_record_round_trips_exactly_through_the_message(stamp, ages, volt_seconds, volts, values):
    """∫ v dt and the volts come back bit for bit, 'since' to the nanosecond (ages below
    2^51 ns, 26 days); the measurements read as without the record."""
    since = np.array([stamp - a for a in ages], dtype=np.int64)
    rec = AppliedVoltage(np.array(volt_seconds), np.array(volts), since)
    data = ENC.state(stamp, joint_sample(stamp, values, rec))
    reader = JointStateReader(state_names(JOINTS), JOINT_STATES, optional=applied_names(JOINTS))
    got_stamp, pos, vel, eff = reader.read(data)
    assert got_stamp == stamp and reader.has_optional
    back = AppliedVoltage.from_entries(stamp, pos[2 * N :], vel[2 * N :], eff[2 * N :])
    assert_array_equal(back.volt_seconds, rec.volt_seconds)
    assert_array_equal(back.volts, rec.volts)
    assert_array_equal(back.since_ns, since)
    plain = JointStateReader(state_names(JOINTS), JOINT_STATES)  # does not know the field
    without = plain.read(ENC.state(stamp, joint_sample(stamp, values)))
    for a, b in zip(plain.read(data), without):
        assert_array_equal(a, b)
    assert (
        not JointStateReader(state_names(JOINTS), optional=applied_names(JOINTS))
        .read(ENC.state(stamp, joint_sample(stamp, values)))[1]
        .size
        > 2 * N
    )


def test_without_a_record_the_sample_is_the_bytes_it_always_was():
    values = np.arange(6 * N, dtype=float).reshape(6, N)
    sample = joint_sample(5_000_000, values)
    layout = joint_state_layout(tuple(state_names(JOINTS)), 2 * N, 2 * N, 2 * N)
    old = layout.encode(
        5_000_000, [*values[0], *values[2]], [*values[1], *values[3]], [*values[5], *values[4]]
    )
    assert ENC.state(5_000_000, sample) == old
    assert ENC.state(5_000_000, sample, None) == old


def test_record_layout_names_and_units():
    """Entries after the motors, in joint order: position ∫ v dt [V s], velocity the volts
    [V], effort the age [s] = stamp − since."""
    rec = AppliedVoltage(
        np.array([0.5, 1.0, -2.0]), np.array([3.0, 4.0, -5.0]), np.array([0, 250_000, 1_000_000])
    )
    data = ENC.state(1_000_000, joint_sample(1_000_000, np.zeros((6, N)), rec))
    from fjr_msgs_py.cdr import decode_joint_state

    _, names, pos, vel, eff = decode_joint_state(data)
    assert names == [*state_names(JOINTS), 'joint1_applied', 'joint2_applied', 'joint3_applied']
    assert applied_name('joint2') == 'joint2_applied'
    assert_array_equal(pos[2 * N :], [0.5, 1.0, -2.0])
    assert_array_equal(vel[2 * N :], [3.0, 4.0, -5.0])
    assert_array_equal(eff[2 * N :], [1e-3, 0.75e-3, 0.0])
    assert applied_entries(10, [1.0], [2.0], [4]) == ([1.0], [2.0], [6e-9])


def test_some_but_not_all_entries_or_a_negative_age_are_errors():
    from fjr_msgs_py.cdr import encode_joint_state

    names = [*state_names(JOINTS), 'joint1_applied']
    data = encode_joint_state(0, names, *np.zeros((3, len(names))))
    reader = JointStateReader(state_names(JOINTS), JOINT_STATES, optional=applied_names(JOINTS))
    with pytest.raises(ContractError, match='all or none'):
        reader.read(data)
    # a reader of one joint asks for its entry only
    one = JointStateReader(['joint1', motor_name('joint1')], optional=['joint1_applied'])
    one.read(data)
    assert one.has_optional
    with pytest.raises(ContractError, match='>= 0'):
        applied_from_entries(0, [0.0], [1.0], [-1e-9])


def test_an_exact_reader_takes_the_layout_with_or_without_the_record():
    """The recorder's filter: exactly the contract's names, or those and the record."""
    exact = JointStateReader(
        state_names(JOINTS), JOINT_STATES, exact=True, optional=applied_names(JOINTS)
    )
    rec = AppliedVoltage(np.zeros(N), np.ones(N), np.zeros(N, dtype=np.int64))
    for applied in (rec, None, rec):
        exact.read(ENC.state(10**6, joint_sample(10**6, np.zeros((6, N)), applied)))
        assert exact.has_optional == (applied is not None)
    from fjr_msgs_py.cdr import encode_joint_state

    other = [*state_names(JOINTS), *applied_names(JOINTS), 'gripper']
    with pytest.raises(ContractError, match='expected name'):
        exact.read(encode_joint_state(0, other, *np.zeros((3, len(other)))))


def test_a_bag_with_the_record_reads_as_the_same_run(tmp_path: Path):
    """The bag reader ignores the entries: every array of the run is the same."""
    from rosbags.highlevel import AnyReader

    from fjr_bag.bag_read import read_run
    from fjr_bag.bag_write import BagWriter
    from fjr_msgs_py.cdr import decode_joint_state, encode_joint_state
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    sc = load_scenario('sim1')
    simulate(sc, tmp_path / 'a', duration=0.05)
    with AnyReader([tmp_path / 'a' / 'bag']) as reader:
        msgs = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    joints = list(sc.joint_names)
    with BagWriter(tmp_path / 'b', joints) as out:
        for topic, t, data in msgs:
            if topic == JOINT_STATES:
                stamp, names, pos, vel, eff = decode_joint_state(data)
                k = len(joints)
                data = encode_joint_state(
                    stamp,
                    [*names, *applied_names(joints)],
                    [*pos, *np.full(k, 0.1)],
                    [*vel, *np.full(k, 2.0)],
                    [*eff, *np.zeros(k)],
                )
            out.write_raw(topic, t, data)
    a, b = read_run(tmp_path / 'a' / 'bag'), read_run(tmp_path / 'b')
    for name in ('t', 'theta', 'theta_dot', 'theta_m', 'theta_m_dot', 'current', 'voltage'):
        assert_array_equal(getattr(a, name), getattr(b, name))


# -- the controller passes the record to the law -----------------------------------------------


def _hw_law(received: str) -> VoltageLaw:
    """Sim 1's hardware-ready law of joint2 with ``hw.received_voltage = received``."""
    params = load_scenario('sim1_hardware').law_params(JOINT)
    return VoltageLaw(dataclasses.replace(params, received_voltage=received))


def _samples(records: list[AppliedVoltage | None]) -> list[tuple[int, np.ndarray, bytes]]:
    """Lockstep samples 0, 1, … (random measurements) carrying ``records``."""
    rng = np.random.default_rng(7)
    out = []
    for k, rec in enumerate(records):
        x = 1e-3 * rng.normal(size=(6, N))  # small: the law does not saturate
        out.append((k * PNS, x, ENC.state(k * PNS, joint_sample(k * PNS, x, rec))))
    return out


def _run_controller(records: list[AppliedVoltage | None], received: str) -> list[bytes]:
    """The voltage controller (its ``/joint_states`` reader as the node builds it) on the
    samples of ``records``: its commands."""
    c = FakeController()
    c._reader = ControllerRun.sample_reader(JOINT)
    c.law = _hw_law(received)
    c._on_reference(window(0)[0])
    for _, _, data in _samples(records):
        c._on_sample(data)
    assert c.rejected == 0 and c.steps == len(records)
    return c.commands


def _record(volts: float, since_ns: int) -> AppliedVoltage:
    return AppliedVoltage(np.zeros(N), np.full(N, volts), np.full(N, since_ns, dtype=np.int64))


def test_held_uses_the_record_the_driver_sends_and_nothing_without_one():
    """``held``: once the voltage in force is older than 2.5 intervals (a stall), the law's
    v_{k−1} is that voltage, as the law stepped by hand with it; the same law with the
    record in force since the previous sample (no stall), or without any record, answers
    exactly as ``paper``."""
    steps = 8
    paper = _run_controller([None] * steps, 'paper')
    assert _run_controller([None] * steps, 'held') == paper  # no record: as before
    fresh = [_record(1.0, max(k - 1, 0) * PNS) for k in range(steps)]
    assert _run_controller(fresh, 'held') == paper  # a command took effect each period
    stalled = [_record(7.0, 0) for _ in range(steps)]  # 7 V since sample 0: none acted since
    got = _run_controller(stalled, 'held')
    assert got[:3] == paper[:3] and got[3:] != paper[3:]
    law, r, (_, pos, vel) = _hw_law('held'), ReceivedVoltage(), window(0)
    j, want = JOINTS.index(JOINT), []
    for stamp, x, _ in _samples(stalled):
        k = stamp // PNS
        inputs = JointInputs(stamp, *(float(x[i, j]) for i in range(5)), (0.0, 7.0, 0))
        out = step_law(law, r, inputs, (pos[k, j], vel[k, j]), PNS / 1e9)
        want.append(ENC.command(JOINT, stamp, out.v))
    assert got == want
