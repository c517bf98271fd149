"""The voltage law's opt-in hardware settings (fjr_controller/law.py, docs/hardware_law.md).

Each element on an analytic or limiting case; settings off = the paper's law bit for bit;
the compiled loop and the lockstep node graph run the hardware settings identically.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from fjr_bag.bag_read import read_run
from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import (
    MAX_SUBSTEPS,
    STATE_FIELDS,
    VoltageLaw,
    VoltageLawParams,
    gap_substeps,
    md_filter_step,
    observer_gains,
    observer_step,
    received_voltage,
)
from fjr_controller.params import law_params_from_ros
from fjr_sim.latency import LatencyModel
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate, simulate_to_bag

GAINS = {'kp': 2.0, 'kd': 0.5, 'ki': 4.0, 'beta': 3.0, 'kb_hat': 0.5, 'u_max': 50.0, 'r_hat': 1.5}
HW = {'observer_bandwidth': 300.0, 'md_filter_tau': 0.002, 'md_filter_order': 1, 'latency': 0.0004}


def _steps(law: VoltageLaw, rows: np.ndarray, dt: float) -> np.ndarray:
    return np.array(
        [
            law.step(
                theta_d=r[0],
                theta_d_dot=r[1],
                theta=r[2],
                theta_dot=r[3],
                theta_m=r[4],
                theta_m_dot=r[5],
                i_a=r[6],
                dt=dt,
            ).v
            for r in rows
        ]
    )


def test_settings_off_are_the_papers_law_bit_for_bit() -> None:
    """Zero hardware settings: the same voltages as the law with no settings at all, and as
    SPEC §2 written out here in plain Python."""
    rows = np.random.default_rng(1).normal(size=(50, 7))
    off = {'observer_bandwidth': 0.0, 'md_filter_tau': 0.0, 'latency': 0.0}
    assert VoltageLawParams(**GAINS, **off).paper
    got = _steps(VoltageLaw(VoltageLawParams(**GAINS, **off)), rows, 0.01)
    v_prev, S, md_prev, want = 0.0, 0.0, None, []
    g = GAINS
    for thd, thdd, th, thdot, thm, thmdot, _ in rows:
        e, de = thd - th, thdd - thdot
        S = S + 0.01 * e
        md = g['kd'] * de + g['kp'] * e + g['ki'] * S
        mdd = 0.0 if md_prev is None else (md - md_prev) / 0.01
        u = v_prev + g['kb_hat'] * (mdd - thmdot + g['beta'] * (md - thm))
        v_prev, md_prev = min(max(u, -50.0), 50.0), md
        want.append(v_prev)
    assert_array_equal(got, want)


def test_observer_poles_are_placed_and_its_limit_passes_the_angle_through() -> None:
    """l = (1 − p³, 1.5 (1 − p)² (1 + p), (1 − p)³) puts the triple pole of the scaled error
    dynamics at p = e^(−ω dt); ω → ∞ (p = 0): θ̂ is the measured angle."""
    l1, l2, l3 = observer_gains(100.0, 0.001)
    p = math.exp(-0.1)
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    err = (np.eye(3) - np.outer([l1, l2, l3], [1.0, 0.0, 0.0])) @ A
    assert_allclose(np.poly(err), np.poly([p, p, p]), atol=1e-12)
    law = VoltageLaw(VoltageLawParams(**GAINS, observer_bandwidth=1e9))
    ref = VoltageLaw(VoltageLawParams(**GAINS))
    for x in np.cumsum(np.random.default_rng(2).normal(size=20)) * 1e-3:
        o = law.step(
            theta_d=0.0,
            theta_d_dot=0.0,
            theta=x,
            theta_dot=0.0,
            theta_m=0.0,
            theta_m_dot=0.0,
            i_a=0.0,
            dt=0.001,
        )
        r = ref.step(
            theta_d=0.0,
            theta_d_dot=0.0,
            theta=x,
            theta_dot=0.0,
            theta_m=0.0,
            theta_m_dot=0.0,
            i_a=0.0,
            dt=0.001,
        )
        assert_allclose(o.error, r.error, rtol=1e-12, atol=1e-15)


def test_observer_tracks_constant_acceleration_without_lag() -> None:
    """Type 3: on θ = ½ a t² (no spring model) θ̂ → θ, θ̂̇ → a t and b̂ → a."""
    a, dt = 3.0, 0.001
    law = VoltageLaw(VoltageLawParams(**GAINS, observer_bandwidth=100.0))
    for k in range(800):
        o = law.step(
            theta_d=0.0,
            theta_d_dot=0.0,
            theta=0.5 * a * (k * dt) ** 2,
            theta_dot=0.0,
            theta_m=0.0,
            theta_m_dot=0.0,
            i_a=0.0,
            dt=dt,
        )
    t = 799 * dt
    assert_allclose(-o.error, 0.5 * a * t * t, rtol=1e-9)
    assert_allclose(law._state[[5, 11]], [a * t, a], rtol=1e-7)


def test_observer_step_with_an_exact_spring_model_has_no_innovation() -> None:
    """A link accelerated by K/M (r θm − θ) over one step (θm held, exact for the step's
    constant-acceleration prediction) is predicted exactly: the correction is zero."""
    rate, gear, dt = 400.0, 0.01, 0.001
    th, th_dot, theta_m = 0.2, 0.5, 30.0
    acc = rate * (gear * theta_m - th)
    theta = th + dt * th_dot + 0.5 * dt * dt * acc
    got = observer_step(th, th_dot, 0.0, theta, theta_m, 50.0, rate, gear, dt)
    assert_allclose(got, (theta, th_dot + dt * acc, 0.0), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize('order', [1, 2])
def test_md_filter_step_response_is_analytic(order: int) -> None:
    """A unit step held from t = 0: order 1 gives 1 − e^(−t/τ) with ẏ = e^(−t/τ)/τ;
    order 2 gives 1 − (1 + t/τ) e^(−t/τ) with ẏ = t e^(−t/τ)/τ², at every sample."""
    tau, dt = 0.01, 0.0013
    y, yd = 0.0, 0.0
    for k in range(1, 60):
        y, yd = md_filter_step(y, yd, 1.0, tau, float(order), dt)
        t = k * dt
        if order == 1:
            want = (1 - math.exp(-t / tau), math.exp(-t / tau) / tau)
        else:
            want = (1 - (1 + t / tau) * math.exp(-t / tau), t * math.exp(-t / tau) / tau**2)
        assert_allclose((y, yd), want, rtol=1e-10, atol=1e-12)


def test_md_filter_feeds_the_law() -> None:
    """θmd jumps to kp e at step 1: the law's θmd is the filter's output, θ̇md its derivative."""
    law = VoltageLaw(
        VoltageLawParams(**{**GAINS, 'kd': 0.0, 'ki': 0.0}, md_filter_tau=0.05, md_filter_order=2)
    )
    law.step(
        theta_d=0.0,
        theta_d_dot=0.0,
        theta=0.0,
        theta_dot=0.0,
        theta_m=0.0,
        theta_m_dot=0.0,
        i_a=0.0,
        dt=0.01,
    )
    o = law.step(
        theta_d=1.0,
        theta_d_dot=0.0,
        theta=0.0,
        theta_dot=0.0,
        theta_m=0.0,
        theta_m_dot=0.0,
        i_a=0.0,
        dt=0.01,
    )
    want = md_filter_step(0.0, 0.0, 2.0, 0.05, 2.0, 0.01)
    assert_allclose((o.theta_md, o.theta_md_dot), want)
    assert_allclose(o.theta_md, 2.0 * (1 - 1.2 * math.exp(-0.2)))


@pytest.mark.parametrize(
    'd, dt_prev, want',
    [
        (0.0, 1.0, (1.0, 0.0, 0.0)),  # no delay: v_{k−1}
        (0.4, 1.0, (0.6, 0.4, 0.0)),  # v_{k−2} for d, v_{k−1} for ε − d
        (1.0, 1.0, (0.0, 1.0, 0.0)),  # one full period: v_{k−2}
        (1.5, 1.0, (0.0, 0.5, 0.5)),  # v_{k−3} until t_{k−2} + d
        (1.5, 2.0, (0.0, 1.0, 0.0)),  # a long previous interval: v_{k−2} all along
    ],
)
def test_received_voltage_is_the_mean_of_what_the_motor_had(d, dt_prev, want) -> None:
    v1, v2, v3 = 7.0, -3.0, 11.0
    assert_allclose(
        received_voltage(v1, v2, v3, d, 1.0, dt_prev), want[0] * v1 + want[1] * v2 + want[2] * v3
    )


def test_known_constant_latency_is_compensated_exactly(tmp_path: Path) -> None:
    """With the latency emulator at d and hw.latency_s = d, the law's v_{k−1} term equals
    the mean voltage the plant applied over each interval (recovered from v̂d = v_base −
    R̂ Ia − k̂b θ̇m of every step)."""
    d = 0.0004
    sc = load_scenario('sim1', ['controller_state_every_n=1', f'hw.latency_s={d}'])
    simulate_to_bag(sc, tmp_path / 'bag', 0.05, latency=LatencyModel(latency_s=d))
    run = read_run(tmp_path / 'bag')
    cs, v = run.controller_state, run.voltage
    kb, r = sc.law_params('joint1').kb_hat, sc.law_params('joint1').r_hat
    base = cs['vd_hat'] + r * run.current + kb * run.theta_m_dot
    eps = 0.001
    applied = np.vstack([np.zeros((1, 3)), v[:-1]])  # v_{k−1} (0 before the first)
    before = np.vstack([np.zeros((2, 3)), v[:-2]])  # v_{k−2}
    want = ((eps - d) * applied + d * before) / eps
    assert_allclose(base[2:], want[2:], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    'dt, want',
    [
        (0.001, 1),
        (0.0013, 1),
        (0.0007, 1),
        (0.0002, 1),  # regular or jittered: one step
        (0.002, 2),
        (0.0024, 2),
        (0.0118, 12),  # n − 1 samples missed
        (1e3, MAX_SUBSTEPS),  # capped
    ],
)
def test_gap_substeps_counts_the_periods_an_interval_spans(dt: float, want: int) -> None:
    assert gap_substeps(dt, 0.001) == want


#: (θd, θ̇d, θ, θ̇, θm, θ̇m, Ia) of 60 samples 1 ms apart: smooth, with a spring deflection.
def _smooth_rows(n: int = 60, dt: float = 0.001) -> np.ndarray:
    t = np.arange(n) * dt
    th = 0.3 * np.sin(5 * t)
    thm = (th + 0.002 * np.cos(40 * t)) / 0.01
    return np.column_stack(
        [
            0.3 * np.sin(5 * t + 0.1),
            1.5 * np.cos(5 * t + 0.1),
            th,
            1.5 * np.cos(5 * t),
            thm,
            np.gradient(thm, dt),
            0.1 * np.cos(t),
        ]
    )


def _run(
    params: VoltageLawParams, rows: np.ndarray, keep: np.ndarray, dt: float = 0.001
) -> tuple[np.ndarray, np.ndarray]:
    """The law on the samples ``keep`` of ``rows`` (each dt the time since the last one kept):
    its outputs and its state after each step."""
    law, outs, states, last = VoltageLaw(params), [], [], None
    for k in np.flatnonzero(keep):
        r = rows[k]
        o = law.step(
            theta_d=r[0],
            theta_d_dot=r[1],
            theta=r[2],
            theta_dot=r[3],
            theta_m=r[4],
            theta_m_dot=r[5],
            i_a=r[6],
            dt=dt if last is None else (k - last) * dt,
        )
        outs.append(
            [o.v, o.u_unclipped, o.vd_hat, o.theta_md, o.theta_md_dot, o.error, o.integral]
        )
        states.append(law._state.copy())
        last = k
    return np.array(outs), np.array(states)


HW_ON = {
    'observer_bandwidth': 40.0,
    'spring_rate': 900.0,
    'md_filter_tau': 0.01,
    'latency': 0.0004,
    'period': 0.001,
}


@pytest.mark.parametrize('order', [1, 2])
def test_gap_aware_with_regular_samples_is_the_hw_path_bit_for_bit(order: int) -> None:
    """Every interval one period or jittered within ±40 %: n = 1, the same single step —
    outputs and state bit for bit (and the paper's law is not touched either way)."""
    rows = _smooth_rows()
    dts = 0.001 * (1 + 0.4 * np.random.default_rng(3).uniform(-1, 1, len(rows)))
    for params in ({**HW_ON, 'md_filter_order': order}, {'period': 0.001}):
        laws = [
            VoltageLaw(VoltageLawParams(**GAINS, **params, gap_aware=gap)) for gap in (False, True)
        ]
        for r, dt in zip(rows, dts):
            a, b = (
                law.step(
                    theta_d=r[0],
                    theta_d_dot=r[1],
                    theta=r[2],
                    theta_dot=r[3],
                    theta_m=r[4],
                    theta_m_dot=r[5],
                    i_a=r[6],
                    dt=dt,
                )
                for law in laws
            )
            assert a == b
            assert_array_equal(laws[0]._state, laws[1]._state)


def _keep_with_gaps(n: int) -> np.ndarray:
    keep = np.ones(n, dtype=bool)
    keep[[5, 6, 7, 12, 20, 21, 33, 40, 41, 42, 43, 44, 45, 46, 47, 48]] = False  # gaps 2–10 ε
    return keep


@pytest.mark.parametrize('order', [1, 2])
def test_gap_aware_filter_on_a_ramp_with_gaps_gives_the_regular_samples_output(order: int) -> None:
    """θmd = kp e a ramp (the filter alone): with samples missed, the gap-aware filter gives
    at every sample it got the output and slope of the regularly sampled filter (a first-
    order hold is exact on a ramp); one long step over a gap does not."""
    n = 60
    t = np.arange(n) * 0.001
    rows = np.zeros((n, 7))
    rows[:, 0] = 0.2 + 3.0 * t  # θd: a ramp of 3 rad/s
    params = {
        **GAINS,
        'kd': 0.0,
        'ki': 0.0,
        'md_filter_tau': 0.01,
        'md_filter_order': order,
        'period': 0.001,
    }
    keep = _keep_with_gaps(n)
    regular, _ = _run(VoltageLawParams(**params), rows, np.ones(n, dtype=bool))
    gappy, _ = _run(VoltageLawParams(**params, gap_aware=True), rows, keep)
    plain, _ = _run(VoltageLawParams(**params), rows, keep)
    md = slice(3, 5)  # θmd (the filter's output) and θ̇md (its derivative)
    assert_allclose(gappy[:, md], regular[keep][:, md], rtol=1e-12, atol=1e-12)
    assert np.abs(plain[:, md] - regular[keep][:, md]).max() > 1e-3


def test_gap_aware_observer_with_linear_angles_gives_the_regular_samples_estimates() -> None:
    """θ and θm linear in t (a moving link, a constant spring deflection): the observer
    through a gap, fed the interpolated angles, ends where the regularly sampled one is, in
    θ̂, θ̂̇ and b̂; one long step over a gap does not."""
    n = 60
    t = np.arange(n) * 0.001
    rows = np.zeros((n, 7))
    rows[:, 2] = 0.1 + 0.8 * t  # θ
    rows[:, 4] = (rows[:, 2] + 0.003) / 0.01  # θm: deflection r θm − θ = 3 mrad
    params = {**GAINS, 'observer_bandwidth': 50.0, 'spring_rate': 900.0, 'period': 0.001}
    keep = _keep_with_gaps(n)
    est = [STATE_FIELDS.index(f) for f in ('theta_hat', 'theta_hat_dot', 'accel_bias')]
    _, regular = _run(VoltageLawParams(**params), rows, np.ones(n, dtype=bool))
    _, gappy = _run(VoltageLawParams(**params, gap_aware=True), rows, keep)
    _, plain = _run(VoltageLawParams(**params), rows, keep)
    assert_allclose(gappy[:, est], regular[keep][:, est], rtol=1e-11, atol=1e-12)
    assert np.abs(plain[:, est] - regular[keep][:, est]).max() > 1e-2


def test_gap_aware_law_keeps_the_papers_terms_over_the_whole_gap() -> None:
    """Across a gap the integral, the paper's θmd difference and v_{k−1} use the measured
    interval: the paper's law (observer and filter off) is the same with gap_aware on."""
    rows = _smooth_rows()
    keep = _keep_with_gaps(len(rows))
    a, _ = _run(VoltageLawParams(**GAINS, period=0.001), rows, keep)
    b, _ = _run(VoltageLawParams(**GAINS, period=0.001, gap_aware=True), rows, keep)
    assert_array_equal(a, b)


def test_tde_filter_is_a_low_pass_on_the_time_delay_estimate() -> None:
    """hw.tde_filter_s = τd: with α = e^(−dt/τd) the unclipped law is
    U_k = v_{k−1} + k̂b (q_k − α q_{k−1} − (1 − α) θ̇m_k), q = θ̇md + β (θmd − θm): the
    estimate v_{k−1} − k̂b θ̇m filtered (regular and irregular dt alike)."""
    rows = _smooth_rows()
    dts = 0.001 * (1 + np.random.default_rng(5).integers(0, 3, len(rows)))
    tau, g = 0.002, {**GAINS, 'u_max': 1e6}
    law = VoltageLaw(VoltageLawParams(**g, tde_filter_tau=tau))
    v_prev, q_prev = 0.0, None
    for r, dt in zip(rows, dts):
        o = law.step(
            theta_d=r[0],
            theta_d_dot=r[1],
            theta=r[2],
            theta_dot=r[3],
            theta_m=r[4],
            theta_m_dot=r[5],
            i_a=r[6],
            dt=dt,
        )
        q = o.theta_md_dot + g['beta'] * (o.theta_md - r[4])
        if q_prev is None:  # the first step: the estimate as it is
            want = v_prev + g['kb_hat'] * (q - r[5])
        else:
            a = math.exp(-dt / tau)
            want = v_prev + g['kb_hat'] * (q - a * q_prev - (1 - a) * r[5])
        assert_allclose(o.u_unclipped, want, rtol=1e-11, atol=1e-11)
        assert not o.saturated
        v_prev, q_prev = o.v, q


def test_tde_filter_vanishing_is_the_papers_law() -> None:
    """τd → 0: the estimate unfiltered, the paper's voltages (to rounding: the sum is
    regrouped)."""
    rows = _smooth_rows()
    a = _steps(VoltageLaw(VoltageLawParams(**GAINS, tde_filter_tau=1e-12)), rows, 0.001)
    b = _steps(VoltageLaw(VoltageLawParams(**GAINS)), rows, 0.001)
    assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_drops_do_not_make_sim1_hardware_chatter(tmp_path: Path) -> None:
    """The latency emulator drops 10 % of the samples (gaps of 2 ε and more): without
    gap-aware steps the observer's and filter's long steps kick the voltage by > 2 V after
    gaps (chatter counted from t = 1 s); gap-aware, not once in 2 s (deterministic: seeded).
    On sim1_hardware's settings before 2026-12-22 (joint 1's K̂/M̂ = 7 500 1/s², τd = 1 ms),
    whose stiff observer model makes a gap's long step kick hard enough to show in 2 s."""
    model = LatencyModel(latency_s=0.0002, drop=0.1, seed=4)
    stiff = ['joint1_controller:hw.observer_spring_rate_per_s2=7500', 'hw.tde_filter_s=0.001']
    got = {}
    for gap in (False, True):
        sc = load_scenario('sim1_hardware', [*stiff, f'hw.gap_aware={str(gap).lower()}'])
        m = simulate(sc, tmp_path / str(gap), 2.0, latency=model, bag=False).metrics
        got[gap] = max(j['chattering_steps_per_s'] for j in m['joints'].values())
    assert got[False] > 0.0
    assert got[True] == 0.0


def test_sim_plant_late_read_differentiates_over_one_period() -> None:
    """Real time, a read three periods after the last one (a late loop): the sample equals
    the offline plant's at that step — velocities by differences over one period, not three
    periods' motion divided by ε."""
    from fjr_plant.core import PlantCore
    from fjr_plant.hardware import SimPlant

    params = load_scenario('sim1_hardware').plant_params()
    hw = SimPlant.from_params(params, 0.001, mode='realtime')
    core = PlantCore(params, 0.001)
    v = np.array([5.0, -3.0, 4.0])
    t0 = 10**9
    hw.read(t0, 10**6)
    hw.write(t0, 10**6, v)
    core.measured()
    for _ in range(3):
        core.advance(v)
        core.measured()
    got = hw.read(t0 + 3 * 10**6, 10**6)
    want = core.sample()
    assert got.stamp_ns == t0 + 3 * 10**6
    assert_array_equal(got.theta_m_dot, want.theta_m_dot)
    assert_array_equal(got.theta, want.theta)


@pytest.mark.parametrize(
    'name, value, match',
    [
        ('hw.md_filter_order', 3, 'md_filter_order: must be 1 or 2'),
        ('hw.md_filter_s', -1e-3, 'hw.md_filter_s: must be >= 0'),
        ('hw.observer_bandwidth_rad_per_s', float('nan'), 'must be finite'),
        ('hw.latency_s', -1.0, 'hw.latency_s: must be >= 0'),
        ('hw.gap_aware', 1, 'hw.gap_aware: expected true or false'),
        ('hw.tde_filter_s', -0.1, 'hw.tde_filter_s: must be >= 0'),
        ('control_period_s', 0.0, 'control_period_s: must be > 0'),
    ],
)
def test_bad_hardware_settings_are_refused_by_name(name, value, match) -> None:
    p = {
        'kp': 1.0,
        'kd': 0.0,
        'ki': 0.0,
        'beta': 1.0,
        'kb_hat_v_s_per_rad': 0.2,
        'u_max_v': 10.0,
        'r_hat_ohm': 0.0,
        name: value,
    }
    with pytest.raises(ControllerParameterError, match=match):
        law_params_from_ros(p)


def test_absent_hardware_settings_default_to_off() -> None:
    p = law_params_from_ros(
        {
            'kp': 1.0,
            'kd': 0.0,
            'ki': 0.0,
            'beta': 1.0,
            'kb_hat_v_s_per_rad': 0.2,
            'u_max_v': 10.0,
            'r_hat_ohm': 0.0,
        }
    )
    assert p.paper and p.md_filter_order == 1


def test_sim1_hardware_compiled_loop_equals_the_step_loop(tmp_path: Path) -> None:
    """The compiled offline loop runs the hardware settings as the step-by-step loop does."""
    sc = load_scenario('sim1_hardware', ['controller_state_every_n=1'])
    assert not sc.law_params('joint2').paper
    assert sc.plant_params().sensor.counts_per_rev == 16384
    res = simulate(sc, tmp_path / 'fast', 0.3)
    simulate_to_bag(sc, tmp_path / 'slow', 0.3)
    fast, slow = read_run(res.bag), read_run(tmp_path / 'slow')
    assert_array_equal(fast.voltage, slow.voltage)
    assert_array_equal(fast.theta, slow.theta)
    for f in ('theta_md', 'theta_md_dot', 'vd_hat', 'error'):
        assert_array_equal(fast.controller_state[f], slow.controller_state[f])


@pytest.mark.parametrize('sets', [(), ('hw.received_voltage=paper',)])
def test_sim1_hardware_lockstep_graph_equals_simulate(
    tmp_path: Path, ros_domain_id, sets: tuple[str, ...]
) -> None:
    """The node graph (the controller nodes' parameters) runs the hardware settings bit for
    bit as ``fjr simulate sim1_hardware`` (hw.received_voltage held or paper: in lockstep every
    command acts from its sample on, and the graph's messages carry no record)."""
    from fjr_bringup.graph import run_graph

    sc = load_scenario('sim1_hardware', list(sets))
    off = simulate(sc, tmp_path / 'offline', 0.2)
    res = run_graph(
        sc, tmp_path / 'graph', duration=0.2, domain_id=ros_domain_id, echo_plant=False
    )
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    g, o = read_run(res.bag), read_run(off.bag)
    assert_array_equal(g.theta, o.theta)
    assert_array_equal(g.voltage, o.voltage)
    assert_array_equal(g.controller_state['vd_hat'], o.controller_state['vd_hat'])
