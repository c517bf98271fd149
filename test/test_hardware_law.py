"""The voltage law's opt-in hardware settings (fjr_controller/law.py, docs/hardware_law.md).

Each element on an analytic or limiting case; settings off = the paper's law bit for bit;
the compiled loop and the lockstep node graph run the hardware settings identically.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fjr_bringup.bag_read import read_run
from fjr_bringup.scenario import load_scenario
from fjr_bringup.simulate import LatencyModel, simulate, simulate_to_bag
from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import (md_filter_step, observer_gains, observer_step, received_voltage,
                                VoltageLaw, VoltageLawParams)
from fjr_controller.params import law_params_from_ros

GAINS = {'kp': 2.0, 'kd': 0.5, 'ki': 4.0, 'beta': 3.0, 'kb_hat': 0.5, 'u_max': 50.0,
         'r_hat': 1.5}
HW = {'observer_bandwidth': 300.0, 'md_filter_tau': 0.002, 'md_filter_order': 1,
      'latency': 0.0004}


def _steps(law: VoltageLaw, rows: np.ndarray, dt: float) -> np.ndarray:
    return np.array([law.step(theta_d=r[0], theta_d_dot=r[1], theta=r[2], theta_dot=r[3],
                              theta_m=r[4], theta_m_dot=r[5], i_a=r[6], dt=dt).v
                     for r in rows])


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
        o = law.step(theta_d=0.0, theta_d_dot=0.0, theta=x, theta_dot=0.0, theta_m=0.0,
                     theta_m_dot=0.0, i_a=0.0, dt=0.001)
        r = ref.step(theta_d=0.0, theta_d_dot=0.0, theta=x, theta_dot=0.0, theta_m=0.0,
                     theta_m_dot=0.0, i_a=0.0, dt=0.001)
        assert_allclose(o.error, r.error, rtol=1e-12, atol=1e-15)


def test_observer_tracks_constant_acceleration_without_lag() -> None:
    """Type 3: on θ = ½ a t² (no spring model) θ̂ → θ, θ̂̇ → a t and b̂ → a."""
    a, dt = 3.0, 0.001
    law = VoltageLaw(VoltageLawParams(**GAINS, observer_bandwidth=100.0))
    for k in range(800):
        o = law.step(theta_d=0.0, theta_d_dot=0.0, theta=0.5 * a * (k * dt) ** 2,
                     theta_dot=0.0, theta_m=0.0, theta_m_dot=0.0, i_a=0.0, dt=dt)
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
            want = (1 - (1 + t / tau) * math.exp(-t / tau), t * math.exp(-t / tau) / tau ** 2)
        assert_allclose((y, yd), want, rtol=1e-10, atol=1e-12)


def test_md_filter_feeds_the_law() -> None:
    """θmd jumps to kp e at step 1: the law's θmd is the filter's output, θ̇md its derivative."""
    law = VoltageLaw(VoltageLawParams(**{**GAINS, 'kd': 0.0, 'ki': 0.0}, md_filter_tau=0.05,
                                      md_filter_order=2))
    law.step(theta_d=0.0, theta_d_dot=0.0, theta=0.0, theta_dot=0.0, theta_m=0.0,
             theta_m_dot=0.0, i_a=0.0, dt=0.01)
    o = law.step(theta_d=1.0, theta_d_dot=0.0, theta=0.0, theta_dot=0.0, theta_m=0.0,
                 theta_m_dot=0.0, i_a=0.0, dt=0.01)
    want = md_filter_step(0.0, 0.0, 2.0, 0.05, 2.0, 0.01)
    assert_allclose((o.theta_md, o.theta_md_dot), want)
    assert_allclose(o.theta_md, 2.0 * (1 - 1.2 * math.exp(-0.2)))


@pytest.mark.parametrize('d, dt_prev, want', [
    (0.0, 1.0, (1.0, 0.0, 0.0)),      # no delay: v_{k−1}
    (0.4, 1.0, (0.6, 0.4, 0.0)),      # v_{k−2} for d, v_{k−1} for ε − d
    (1.0, 1.0, (0.0, 1.0, 0.0)),      # one full period: v_{k−2}
    (1.5, 1.0, (0.0, 0.5, 0.5)),      # v_{k−3} until t_{k−2} + d
    (1.5, 2.0, (0.0, 1.0, 0.0)),      # a long previous interval: v_{k−2} all along
])
def test_received_voltage_is_the_mean_of_what_the_motor_had(d, dt_prev, want) -> None:
    v1, v2, v3 = 7.0, -3.0, 11.0
    assert_allclose(received_voltage(v1, v2, v3, d, 1.0, dt_prev),
                    want[0] * v1 + want[1] * v2 + want[2] * v3)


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
    applied = np.vstack([np.zeros((1, 3)), v[:-1]])   # v_{k−1} (0 before the first)
    before = np.vstack([np.zeros((2, 3)), v[:-2]])    # v_{k−2}
    want = ((eps - d) * applied + d * before) / eps
    assert_allclose(base[2:], want[2:], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('name, value, match', [
    ('hw.md_filter_order', 3, 'md_filter_order: must be 1 or 2'),
    ('hw.md_filter_s', -1e-3, 'hw.md_filter_s: must be >= 0'),
    ('hw.observer_bandwidth_rad_per_s', float('nan'), 'must be finite'),
    ('hw.latency_s', -1.0, 'hw.latency_s: must be >= 0'),
])
def test_bad_hardware_settings_are_refused_by_name(name, value, match) -> None:
    p = {'kp': 1.0, 'kd': 0.0, 'ki': 0.0, 'beta': 1.0, 'kb_hat_v_s_per_rad': 0.2,
         'u_max_v': 10.0, 'r_hat_ohm': 0.0, name: value}
    with pytest.raises(ControllerParameterError, match=match):
        law_params_from_ros(p)


def test_absent_hardware_settings_default_to_off() -> None:
    p = law_params_from_ros({'kp': 1.0, 'kd': 0.0, 'ki': 0.0, 'beta': 1.0,
                             'kb_hat_v_s_per_rad': 0.2, 'u_max_v': 10.0, 'r_hat_ohm': 0.0})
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


def test_sim1_hardware_lockstep_graph_equals_simulate(tmp_path: Path, ros_domain_id) -> None:
    """The node graph (the controller nodes' parameters) runs the hardware settings bit for
    bit as ``fjr simulate sim1_hardware``."""
    from fjr_bringup.graph import run_graph

    sc = load_scenario('sim1_hardware')
    off = simulate(sc, tmp_path / 'offline', 0.2)
    res = run_graph(sc, tmp_path / 'graph', duration=0.2, domain_id=ros_domain_id,
                    echo_plant=False)
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    g, o = read_run(res.bag), read_run(off.bag)
    assert_array_equal(g.theta, o.theta)
    assert_array_equal(g.voltage, o.voltage)
    assert_array_equal(g.controller_state['vd_hat'], o.controller_state['vd_hat'])
