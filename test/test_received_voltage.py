"""The law's v_{k−1} from what the motor received (``hw.received_voltage``, docs/hardware_law.md).

The hardware's record (fjr_plant/piecewise.py ``AppliedRecord``, ``JointSample.applied``), its
reduction per step (fjr_hardware/received.py) and the law using it: analytic cases, a known
constant latency compensated exactly, zero latency and 'paper' = today's law bit for bit.
"""

from __future__ import annotations

from pathlib import Path

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from fjr_bag.bag_read import read_run
from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import VoltageLaw, VoltageLawParams
from fjr_controller.params import law_params_from_ros
from fjr_hardware.received import ReceivedVoltage
from fjr_plant.piecewise import AppliedRecord
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import LatencyModel, simulate, simulate_to_bag

GAINS = {'kp': 2.0, 'kd': 0.5, 'ki': 4.0, 'beta': 3.0, 'kb_hat': 0.5, 'u_max': 50.0}
EPS = 0.001


def test_applied_record_integrates_the_switches_of_a_period() -> None:
    """Joint 0 switches 2 V -> 5 V at 0.3 ms and -> -1 V at 0.8 ms; joint 1 holds 4 V."""
    rec = AppliedRecord(2)
    rec.set(np.array([2.0, 4.0]), 0.0)
    rec.period(0.0, EPS, [(0.0003, 0, 5.0), (0.0008, 0, -1.0)])
    assert_allclose(rec.volt_seconds, [2 * 0.3e-3 + 5 * 0.5e-3 - 1 * 0.2e-3, 4e-3], rtol=1e-12)
    assert_array_equal(rec.volts, [-1.0, 4.0])
    snap = rec.snapshot(10**9)
    assert_array_equal(snap.since_ns, [10**9 + 800_000, 10**9])


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(-30.0, 30.0)), max_size=6),
    st.floats(-30.0, 30.0),
)
@example(switches=[(1.192092896e-07, 0.0)], v0=1.0)  # a switch 0.12 ns into the period
def test_mean_is_the_piecewise_mean_of_what_was_applied(switches, v0) -> None:
    """Any commands at any instants of one period: the reported mean is ∫ v dt / ε, to the
    record's resolution: it says since when the last voltage is in force to the nanosecond
    (docs/contract.md), so a last switch less than 0.5 ns after the period's start counts as
    at the start (the exact voltage in force), an error of at most |Δv| · 0.5 ns / ε."""
    switches = sorted(switches)
    rec = AppliedRecord(1)
    rec.set(np.array([v0]), 0.0)
    r = ReceivedVoltage()
    snap = rec.snapshot(0)
    assert r.report(0, (snap.volt_seconds[0], snap.volts[0], int(snap.since_ns[0]))) is None
    rec.period(0.0, EPS, [(f * EPS, 0, v) for f, v in switches])
    ts = [0.0] + [f for f, _ in switches] + [1.0]
    vs = [v0] + [v for _, v in switches]
    want = sum(v * (b - a) for v, a, b in zip(vs, ts[:-1], ts[1:]))
    snap = rec.snapshot(0)
    got = r.report(1_000_000, (snap.volt_seconds[0], snap.volts[0], int(snap.since_ns[0])))
    assert got is not None
    span = max(vs) - min(vs)
    assert abs(got - want) <= 1e-9 * (1.0 + abs(want)) + span * 0.5e-9 / EPS


def test_report_modes_and_limits() -> None:
    """mean: a command in force since before the previous stamp is returned exactly (no
    rounding). held: the voltage in force only once no command took effect for more than
    2.5 of the law's intervals (a stall), else no report (v_{k−1}). No report on the first
    step, without a record, for a stamp not newer, or 'paper'."""
    r = ReceivedVoltage()
    ms = 1_000_000
    assert r.report(0, (0.0, 0.1, 0)) is None
    assert r.report(ms, (0.1 * 1e-3, 0.1, 0)) == 0.1  # (0.1 V × 1 ms) / 1 ms ≠ 0.1 in floats
    rec = (3e-4, 7.0, ms + ms // 2)  # 7 V in force since 1.5 ms
    assert [r.report(k * ms, rec, 'held') for k in (2, 3, 4, 5)] == [None, None, None, 7.0]
    assert r.report(6 * ms, rec) == 7.0
    assert r.report(7 * ms, rec, 'paper') is None
    assert r.report(7 * ms, rec) is None  # a stamp not newer
    assert r.report(8 * ms, None) is None
    assert r.report(9 * ms, rec) is None  # after a gap in the record


def test_the_law_uses_the_report_only_when_asked() -> None:
    """paper: the report is ignored (the paper's v_{k−1}); held: it replaces v_{k−1}, so a
    report 3 V above v_{k−1} raises U by exactly 3 V (same state otherwise)."""
    inputs = dict(
        theta_d=0.1,
        theta_d_dot=0.0,
        theta=0.0,
        theta_dot=0.0,
        theta_m=0.0,
        theta_m_dot=0.0,
        i_a=0.0,
        dt=EPS,
    )
    off = VoltageLaw(VoltageLawParams(**GAINS, received_voltage='paper'))
    on = VoltageLaw(VoltageLawParams(**GAINS, received_voltage='held'))
    plain = VoltageLaw(VoltageLawParams(**GAINS))
    v0 = [law.step(**inputs).v for law in (off, on, plain)]
    assert v0[0] == v0[1] == v0[2]
    v1 = [
        off.step(**inputs, v_received=v0[0] + 3.0).v,
        on.step(**inputs, v_received=v0[0] + 3.0).v,
        plain.step(**inputs).v,
    ]
    assert v1[0] == v1[2]
    assert_allclose(v1[1] - v1[2], 3.0, rtol=1e-12)


@pytest.mark.parametrize('value', ['on', 1, True])
def test_bad_received_voltage_is_refused_by_name(value) -> None:
    p = {
        'kp': 1.0,
        'kd': 0.0,
        'ki': 0.0,
        'beta': 1.0,
        'kb_hat_v_s_per_rad': 0.2,
        'u_max_v': 10.0,
        'r_hat_ohm': 0.0,
        'hw.received_voltage': value,
    }
    with pytest.raises(ControllerParameterError, match='hw.received_voltage'):
        law_params_from_ros(p)


def _base(sc, run) -> np.ndarray:
    """The law's v_{k−1} term of every step, recovered from v̂d = base − R̂ Ia − k̂b θ̇m."""
    kb, r = sc.law_params('joint1').kb_hat, sc.law_params('joint1').r_hat
    return run.controller_state['vd_hat'] + r * run.current + kb * run.theta_m_dot


@pytest.mark.parametrize('d', [0.0004, 0.0016])
def test_known_constant_latency_is_compensated_exactly_from_the_record(
    tmp_path: Path, d: float
) -> None:
    """Latency emulator at d (less, and more than one period), hw.received_voltage=mean and
    no hw.latency_s: the law's v_{k−1} term is the mean the motor received over each
    interval, ((ε − d') v_{k−1−m} + d' v_{k−2−m}) / ε with d = m ε + d'."""
    sc = load_scenario('sim1', ['controller_state_every_n=1', 'hw.received_voltage=mean'])
    simulate_to_bag(sc, tmp_path / 'bag', 0.05, latency=LatencyModel(latency_s=d))
    run = read_run(tmp_path / 'bag')
    v = run.voltage
    m, frac = int(d / EPS), d - int(d / EPS) * EPS
    pad = np.vstack([np.zeros((m + 2, 3)), v])
    n = len(v)
    newer = pad[1 : n + 1]  # v_{k−1−m}
    older = pad[:n]  # v_{k−2−m}
    want = ((EPS - frac) * newer + frac * older) / EPS
    assert_allclose(_base(sc, run)[m + 2 :], want[m + 2 :], rtol=1e-9, atol=1e-9)
    own = np.vstack([np.zeros((1, 3)), v[:-1]])  # the law's own v_{k−1}
    assert np.abs(want[m + 2 :] - own[m + 2 :]).max() > 0.1


@pytest.mark.parametrize('mode', ['held', 'mean'])
def test_zero_latency_is_todays_hardware_law_bit_for_bit(tmp_path: Path, mode: str) -> None:
    """At zero latency (the emulator's commands take effect at their sample) both modes give
    sim1_hardware's voltages bit for bit; so does 'held' at a latency below one period
    (the command in force at each sample is v_{k−1} itself)."""
    out = {}
    for name, sets, model in (
        ('off', ['hw.received_voltage=paper'], LatencyModel()),
        (mode, [f'hw.received_voltage={mode}'], LatencyModel()),
        (
            'off-lat',
            ['hw.received_voltage=paper'],
            LatencyModel(latency_s=0.0004, jitter_s=0.0004),
        ),
        (
            'held-lat',
            ['hw.received_voltage=held'],
            LatencyModel(latency_s=0.0004, jitter_s=0.0004),
        ),
    ):
        if name == 'held-lat' and mode != 'held':
            continue
        sc = load_scenario('sim1_hardware', sets)
        simulate_to_bag(sc, tmp_path / name, 0.1, latency=model)
        out[name] = read_run(tmp_path / name)
    assert_array_equal(out[mode].voltage, out['off'].voltage)
    assert_array_equal(out[mode].theta, out['off'].theta)
    if mode == 'held':
        assert_array_equal(out['held-lat'].voltage, out['off-lat'].voltage)


def test_held_uses_the_voltage_in_force_when_a_command_is_late(tmp_path: Path) -> None:
    """A stall (every command 1–12 ms late, 5 % of the steps): 'held' makes the law's v_{k−1}
    term the voltage in force once no command took effect for 2.5 periods — an older
    command of the joint, not the law's own v_{k−1}."""
    model = LatencyModel(latency_s=0.0002, stall=0.05, seed=3)
    sc = load_scenario('sim1', ['controller_state_every_n=1', 'hw.received_voltage=held'])
    simulate_to_bag(sc, tmp_path / 'bag', 0.1, latency=model)
    run = read_run(tmp_path / 'bag')
    base, v = _base(sc, run), run.voltage
    own = np.vstack([np.zeros((1, 3)), v[:-1]])
    differs = np.abs(base - own).max(axis=1) > 1e-6
    assert differs.any()
    # where it differs, the base is an older command of the joint (the one still in force)
    k = int(np.flatnonzero(differs)[0])
    j = int(np.argmax(np.abs(base[k] - own[k])))
    assert np.min(np.abs(v[: k - 1, j] - base[k, j])) < 1e-9


def test_compiled_loop_equals_the_step_loop_with_the_setting(tmp_path: Path) -> None:
    """Lockstep (no record: SimPlant applies each command at its sample): the compiled loop
    and the step-by-step loop run hw.received_voltage identically."""
    sc = load_scenario('sim1_hardware', ['controller_state_every_n=1', 'hw.received_voltage=held'])
    res = simulate(sc, tmp_path / 'fast', 0.2)
    simulate_to_bag(sc, tmp_path / 'slow', 0.2)
    fast, slow = read_run(res.bag), read_run(tmp_path / 'slow')
    assert_array_equal(fast.voltage, slow.voltage)
    assert_array_equal(fast.controller_state['vd_hat'], slow.controller_state['vd_hat'])


def test_realtime_sim_plant_reports_what_the_motors_received() -> None:
    """fjr/SimPlant in real time: a command written 0.4 ms after the first sample is in the
    next sample's record from then on."""
    from fjr_plant.hardware import SimPlant

    params = load_scenario('sim1').plant_params()
    hw = SimPlant.from_params(params, EPS, mode='realtime')
    t0 = 10**9
    first = hw.read(t0, 10**6)
    assert first.applied is not None
    assert_array_equal(first.applied.volts, 0.0)
    v = np.array([5.0, -3.0, 4.0])
    hw.write(t0 + 400_000, 10**6, v)
    got = hw.read(t0 + 2 * 10**6, 10**6).applied
    assert got is not None
    assert_allclose(got.volt_seconds, v * 1.6e-3, rtol=1e-12)
    assert_array_equal(got.volts, v)
    assert_array_equal(got.since_ns, t0 + 400_000)


@pytest.mark.parametrize(
    'kw, match',
    [({'stall': 1.0}, 'stall: must be in'), ({'stall': 0.1, 'stall_min_s': 0.02}, 'min <= max')],
)
def test_bad_stalls_are_refused(kw, match) -> None:
    from fjr_sim.errors import ScenarioError

    with pytest.raises(ScenarioError, match=match):
        LatencyModel(**kw)
