"""Metrics of SPEC §5 (fjr_sim/metrics.py) on hand-made runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose
import pytest

from fjr_bag.bag_read import Run, controlled_span
from fjr_bag.errors import BagError
from fjr_sim.metrics import joint_metrics, motor_velocity_bound, run_metrics

# -- metrics on a hand-made run ----------------------------------------------------------------


def _synthetic_run() -> Run:
    t = np.arange(13) * 0.5  # 0, 0.5, ..., 6.0 s
    e_a = np.array([0.5, -0.3, 0.2, 0.1, 0.0, -0.1, 0.1, 0.05, 0.02, -0.01, 0.03, -0.04, 0.02])
    e_b = np.array([-0.1, 0.2, -0.6, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3])
    theta_d = np.column_stack([np.linspace(0, 1, 13), np.full(13, 2.0)])
    theta = theta_d - np.column_stack([e_a, e_b])
    v_a = np.array([0, 10, -10, 9, 9, 6, 6.5, 3, 1, 1, -10, -10, 0], dtype=float)
    v_b = np.full(13, -5.0)
    z = np.zeros((13, 2))
    return Run(
        path=Path('synthetic'),
        info={'u_max_v': {'a': 10.0, 'b': 5.0}},
        joint_names=['a', 'b'],
        t=t,
        theta=theta,
        theta_dot=z,
        joint_torque=np.column_stack([np.linspace(-3, 2, 13), np.full(13, 0.5)]),
        theta_m=z,
        theta_m_dot=np.column_stack([np.full(13, 7.0), -np.arange(13.0)]),
        motor_torque=z,
        current=np.column_stack([[np.nan, 0.5, -2.5] + [0.0] * 10, np.linspace(0, 1.2, 13)]),
        t_ref=t,
        theta_d=theta_d,
        theta_d_dot=z,
        t_cmd=t,
        voltage=np.column_stack([v_a, v_b]),
    )


def test_joint_metrics_by_hand() -> None:
    """Joint a:
    max|e| = 0.5; t >= 5 s: samples 10..12 (0.03, -0.04, 0.02) -> 0.04; final 0.02;
    t < 1 s: (0.5, -0.3) -> 0.5; RMS = sqrt(sum e^2 / 13) = sqrt(0.4159 / 13).
    v: max 10, |v| = 10 at 4 of 13 steps; jumps |dv| > 2 V stamped t >= 1 s:
    t=1 (20), 1.5 (19), 2.5 (3), 3.5 (3.5), 5 (11), 6 (10) = 6 (t=4: exactly 2, not counted;
    t=0.5: 10, before the window) over 6 - 1 = 5 s -> 1.2 /s.
    Joint b: max|e| 0.6 (t=1), t >= 5 s: 0.3, final 0.3, initial 0.2; RMS sqrt(0.51/13);
    saturated all the time at -5 V (fraction 1), no jumps (0 /s).
    """
    m = joint_metrics(_synthetic_run())
    a, b = m['a'], m['b']
    assert_allclose(
        [
            a['max_abs_error_rad'],
            a['max_abs_error_after_5s_rad'],
            a['final_abs_error_rad'],
            a['initial_max_abs_error_rad'],
            a['rms_error_rad'],
        ],
        [0.5, 0.04, 0.02, 0.5, math.sqrt(0.4159 / 13)],
        rtol=1e-12,
    )
    assert_allclose(
        [a['max_abs_voltage_v'], a['saturated_fraction'], a['chattering_steps_per_s']],
        [10.0, 4 / 13, 1.2],
        rtol=1e-12,
    )
    assert_allclose(
        [
            b['max_abs_error_rad'],
            b['max_abs_error_after_5s_rad'],
            b['final_abs_error_rad'],
            b['initial_max_abs_error_rad'],
            b['rms_error_rad'],
        ],
        [0.6, 0.3, 0.3, 0.2, math.sqrt(0.51 / 13)],
        rtol=1e-12,
    )
    assert_allclose(
        [b['max_abs_voltage_v'], b['saturated_fraction'], b['chattering_steps_per_s']],
        [5.0, 1.0, 0.0],
        rtol=0,
        atol=0,
    )
    assert_allclose([a['max_abs_joint_torque_nm'], b['max_abs_joint_torque_nm']], [3.0, 0.5])
    assert_allclose(
        [a['max_abs_motor_velocity_rad_per_s'], b['max_abs_motor_velocity_rad_per_s']], [7.0, 12.0]
    )
    assert_allclose([a['max_abs_current_a'], b['max_abs_current_a']], [2.5, 1.2])  # NaN-safe


def test_run_metrics_on_synthetic_run() -> None:
    r = _synthetic_run()
    m = run_metrics(r)
    assert m['samples'] == 13 and m['duration_s'] == 6.0 and m['all_finite'] is False  # NaN Ia
    r.current = np.zeros((13, 2))
    assert run_metrics(r)['all_finite'] is True


def test_samples_after_the_last_command_are_left_out_of_the_metrics() -> None:
    """A driver that outlived the controllers (its motors at 0 V): its later samples stay in
    the bag, not in the metrics; a run whose last sample is answered is judged whole."""
    whole = _synthetic_run()
    whole.info['control_period_s'] = 0.5
    assert controlled_span(whole) == (whole, 0, 0)
    assert 'samples_after_last_command' not in run_metrics(whole)
    r = _synthetic_run()
    r.info['control_period_s'] = 0.5
    r.t_cmd, r.voltage = r.t_cmd[:9], r.voltage[:9]  # commands up to t = 4.0 s
    r.theta[10:] += 5.0  # what the driver's samples after the last command + ε show
    cut, before, after = controlled_span(r)
    assert (before, after) == (0, 3) and cut.t.size == 10 and cut.t[-1] == 4.5  # 4.0 s + ε
    assert cut.current.shape == (10, 2) and cut.t_ref.size == 13 and r.t.size == 13
    m = run_metrics(r)
    assert m['samples_after_last_command'] == 3 and m['samples'] == 10
    assert m['duration_s'] == 4.5
    by_hand = _synthetic_run()
    by_hand.t_cmd, by_hand.voltage = by_hand.t_cmd[:9], by_hand.voltage[:9]
    for f in ('t', 'theta', 'theta_dot', 'joint_torque', 'theta_m', 'theta_m_dot'):
        setattr(by_hand, f, getattr(by_hand, f)[:10])
    by_hand.motor_torque, by_hand.current = by_hand.motor_torque[:10], by_hand.current[:10]
    expected = joint_metrics(by_hand)
    for j, got in m['joints'].items():
        assert_allclose(list(got.values()), list(expected[j].values()), rtol=0, atol=0)
    assert_allclose(m['joints']['a']['max_abs_error_rad'], 0.5)  # not the +5 rad after
    # and before the first command (the driver's samples before the manager's first read)
    r.t_cmd, r.voltage = r.t_cmd[2:], r.voltage[2:]  # commands from t = 1.0 s on
    cut, before, after = controlled_span(r)
    assert (before, after) == (2, 3) and cut.t[0] == 1.0 and cut.t.size == 8
    m = run_metrics(r)
    assert m['samples_before_first_command'] == 2 and m['samples'] == 8


def test_metrics_use_only_matching_reference_stamps() -> None:
    r = _synthetic_run()
    r.t_ref, r.theta_d = r.t[::2], r.theta_d[::2]  # reference only at t = 0, 1, ..., 6
    m = joint_metrics(r)
    assert_allclose(m['a']['max_abs_error_rad'], 0.5)
    assert_allclose(
        m['a']['rms_error_rad'],
        math.sqrt(np.mean(np.array([0.5, 0.2, 0.0, 0.1, 0.02, 0.03, 0.02]) ** 2)),
    )
    r.t_ref = r.t_ref + 0.25
    with pytest.raises(BagError, match='no reference stamp'):
        joint_metrics(r)


def test_motor_velocity_bound() -> None:
    info = {'u_max_v': {'a': 50.0}, 'kb_v_s_per_rad': {'a': 0.26}, 'disturbance_amplitude_v': -1.0}
    assert_allclose(motor_velocity_bound(info)['a'], 51.0 / 0.26, rtol=1e-15)
