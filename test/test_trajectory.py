"""Tests of the desired trajectories θd(t), θ̇d(t) (SPEC §3)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_allclose
import pytest

from fjr_controller.errors import ControllerParameterError
from fjr_controller.params import trajectory_params_from_ros
from fjr_controller.trajectory import SHAPES, TrajectoryParams, evaluate
from fjr_sim.scenario import load_scenario

W = math.pi / 5.0  # SPEC Sim 1-4


def test_cosine_at_known_times() -> None:
    tp = TrajectoryParams('cosine', (1.0, 0.5, -2.0), W)
    # t = 0: at rest at zero
    th, thd = evaluate(tp, 0.0)
    assert_allclose(th, [0, 0, 0], atol=0)
    assert_allclose(thd, [0, 0, 0], atol=0)
    # quarter period (t = 2.5 s): theta = A, velocity = A w (its maximum)
    th, thd = evaluate(tp, 2.5)
    assert_allclose(th, [1.0, 0.5, -2.0], rtol=1e-15, atol=1e-15)
    assert_allclose(thd, np.array([1.0, 0.5, -2.0]) * W, rtol=1e-15)
    # half period (t = 5 s): theta = 2A, velocity 0
    th, thd = evaluate(tp, 5.0)
    assert_allclose(th, [2.0, 1.0, -4.0], rtol=1e-15)
    assert_allclose(thd, [0, 0, 0], atol=1e-15)
    # full period (t = 10 s): back to 0
    th, thd = evaluate(tp, 10.0)
    assert_allclose(th, [0, 0, 0], atol=1e-15)
    # t = 5/3 s: w t = pi/3, cos = 1/2, sin = sqrt(3)/2
    th, thd = evaluate(tp, 5.0 / 3.0)
    assert_allclose(th, [0.5, 0.25, -1.0], rtol=1e-14)
    assert_allclose(thd, np.array([1.0, 0.5, -2.0]) * W * math.sqrt(3) / 2, rtol=1e-14)
    assert th.shape == thd.shape == (3,)


def test_sine_at_known_times() -> None:
    tp = TrajectoryParams('sine', (2.0,), 2.0)
    th, thd = evaluate(tp, 0.0)
    assert_allclose([th[0], thd[0]], [0.0, 4.0], atol=1e-15)
    th, thd = evaluate(tp, math.pi / 4)  # w t = pi/2
    assert_allclose([th[0], thd[0]], [2.0, 0.0], atol=1e-15)
    th, thd = evaluate(tp, math.pi / 12)  # w t = pi/6
    assert_allclose([th[0], thd[0]], [1.0, 4.0 * math.sqrt(3) / 2], rtol=1e-14)


@pytest.mark.parametrize('t', [0.0, 1e-9, 0.001, 3.7, 20.0, 1e4])
def test_setpoint_is_constant(t: float) -> None:
    tp = TrajectoryParams('setpoint', (1.0, 1.0, 0.25), W)
    th, thd = evaluate(tp, t)
    assert_allclose(th, [1.0, 1.0, 0.25], atol=0)
    assert_allclose(thd, [0.0, 0.0, 0.0], atol=0)


def test_setpoint_arrays_are_fresh() -> None:
    """Callers may modify the returned arrays without corrupting the next evaluation."""
    tp = TrajectoryParams('setpoint', (1.0,), W)
    th, _ = evaluate(tp, 0.0)
    th[0] = 99.0
    assert evaluate(tp, 0.0)[0][0] == 1.0


@settings(max_examples=200, deadline=None)
@given(
    shape=st.sampled_from(('cosine', 'sine')),
    t=st.floats(0.0, 100.0),
    amp=st.floats(-5.0, 5.0),
    w=st.floats(0.01, 10.0),
)
def test_velocity_matches_central_difference(shape: str, t: float, amp: float, w: float) -> None:
    tp = TrajectoryParams(shape, (amp, 0.5 * amp), w)
    h = 1e-4 / w  # truncation ~ A w (w h)^2 / 6 ~ 2e-9 A w; rounding ~ 1e-12 A w
    fd = (evaluate(tp, t + h)[0] - evaluate(tp, t - h)[0]) / (2 * h)
    _, thd = evaluate(tp, t)
    assert_allclose(thd, fd, rtol=0, atol=1e-6 * abs(amp) * w + 1e-12)


def test_fast_cosine_has_twice_the_velocity() -> None:
    """Sim 6 vs Sim 1 (from the scenario files): ω doubled, so peak θ̇d doubles."""
    slow = load_scenario('sim1').trajectory_params()
    fast = load_scenario('sim6').trajectory_params()
    assert slow.shape == fast.shape == 'cosine'
    assert_allclose(fast.omega, 2 * slow.omega, rtol=1e-15)
    assert_allclose(slow.omega, W, rtol=1e-15)
    ts = np.linspace(0.0, 20.0, 4001)
    v_slow = np.array([evaluate(slow, t)[1] for t in ts])
    v_fast = np.array([evaluate(fast, t)[1] for t in ts])
    assert_allclose(np.max(np.abs(v_fast), axis=0), 2 * np.max(np.abs(v_slow), axis=0), rtol=1e-6)
    assert_allclose(np.max(np.abs(v_slow), axis=0), W, rtol=1e-6)
    # pointwise: thd_fast(t) = 2 thd_slow(2 t); theta_fast(t) = theta_slow(2 t)
    for t in (0.3, 1.1, 4.0, 7.77):
        assert_allclose(evaluate(fast, t)[1], 2 * evaluate(slow, 2 * t)[1], rtol=1e-12, atol=1e-14)
        assert_allclose(evaluate(fast, t)[0], evaluate(slow, 2 * t)[0], rtol=1e-12, atol=1e-14)


# -- validation ------------------------------------------------------------------------------


def test_shapes_tuple() -> None:
    assert set(SHAPES) >= {'cosine', 'setpoint', 'sine'}


@pytest.mark.parametrize('shape', ['square', 'Cosine', '', 'cos'])
def test_unknown_shape_rejected(shape: str) -> None:
    with pytest.raises(ControllerParameterError, match='^shape:'):
        TrajectoryParams(shape, (1.0,), W)


@pytest.mark.parametrize('amp', [(), [], (math.nan,), (1.0, math.inf), (-math.inf, 0.0)])
def test_bad_amplitude_rejected(amp: tuple) -> None:
    with pytest.raises(ControllerParameterError, match='^amplitude_rad:'):
        TrajectoryParams('cosine', amp, W)


@pytest.mark.parametrize('omega', [0.0, -0.1, -W, math.nan, math.inf, -math.inf])
def test_bad_omega_rejected(omega: float) -> None:
    with pytest.raises(ControllerParameterError, match='^omega_rad_per_s:'):
        TrajectoryParams('cosine', (1.0,), omega)


@pytest.mark.parametrize(
    'amp,omega', [(((1.0, 2.0), (3.0, 4.0)), W), ('abc', W), ((1.0,), 'fast')]
)
def test_non_numeric_amplitude_or_omega_rejected_naming_parameter(
    amp: object, omega: object
) -> None:
    with pytest.raises(ControllerParameterError, match='^(amplitude_rad|omega_rad_per_s):'):
        TrajectoryParams('cosine', amp, omega)  # type: ignore[arg-type]


def test_amplitude_stored_as_float_tuple() -> None:
    tp = TrajectoryParams('cosine', [1, 2, 3], W)
    assert tp.amplitude == (1.0, 2.0, 3.0) and tp.n == 3
    assert all(isinstance(a, float) for a in tp.amplitude)


def test_from_ros_checks_amplitude_length_against_joints() -> None:
    ok = {
        'joint_names': ['a', 'b'],
        'shape': 'sine',
        'amplitude_rad': [1.0, 2.0],
        'omega_rad_per_s': 1.0,
    }
    tp = trajectory_params_from_ros(ok)
    assert (tp.shape, tp.amplitude, tp.omega) == ('sine', (1.0, 2.0), 1.0)
    with pytest.raises(ControllerParameterError, match='^amplitude_rad:'):
        trajectory_params_from_ros({**ok, 'amplitude_rad': [1.0, 2.0, 3.0]})
    for missing in ('joint_names', 'amplitude_rad'):  # shape and ω have declared defaults
        bad = {k: v for k, v in ok.items() if k != missing}
        with pytest.raises(ControllerParameterError, match=f'^{missing}:'):
            trajectory_params_from_ros(bad)


def test_a_real_time_reference_window_is_a_small_message() -> None:
    """Real-time windows stay small: a 40 kB reliable sample over Fast DDS shared memory
    stalls every reader once a subscriber was SIGKILLed (docs/safety.md, the restart flake),
    a 3 kB one did not in the same reproduction."""
    from fjr_controller.trajectory import window_points, window_steps
    from fjr_msgs_py.controller_params_gen import (
        TrajectoryNodeParams,
        TrajectoryNodeParamsRealtime,
    )
    from fjr_msgs_py.reference import encode_window, grid_window

    sc = load_scenario('sim1')
    eps = sc.control_period
    w_rt = window_steps(TrajectoryNodeParamsRealtime.window_s, eps)
    w_lockstep = window_steps(TrajectoryNodeParams.window_s, eps)
    sizes = {}
    for w in (w_rt, w_lockstep):
        pos, vel = window_points(sc.trajectory_params(), 0, w + 1, eps)
        sizes[w] = len(
            encode_window(grid_window(0, sc.joint_names, 0, round(eps * 1e9), pos, vel))
        )
    assert sizes[w_rt] <= 4096 and w_rt < w_lockstep, sizes
