"""Tests of the discrete per-joint voltage law (SPEC §2, paper eqs. (9), (14)-(18))."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import subprocess
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
import pytest

from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import LawOutput, VoltageLaw, VoltageLawParams

ROOT = Path(__file__).resolve().parents[1]

GOOD = {'kp': 2.0, 'kd': 0.5, 'ki': 4.0, 'beta': 3.0, 'kb_hat': 0.5, 'u_max': 50.0, 'r_hat': 1.5}


def params(**changes: object) -> VoltageLawParams:
    return VoltageLawParams(**{**GOOD, **changes})


def step(
    law: VoltageLaw,
    thd: float = 0.0,
    thdd: float = 0.0,
    th: float = 0.0,
    thdot: float = 0.0,
    thm: float = 0.0,
    thmdot: float = 0.0,
    ia: float = 0.0,
    dt: float = 0.1,
) -> LawOutput:
    return law.step(
        theta_d=thd,
        theta_d_dot=thdd,
        theta=th,
        theta_dot=thdot,
        theta_m=thm,
        theta_m_dot=thmdot,
        i_a=ia,
        dt=dt,
    )


# -- a worked example over three steps, computed by hand -----------------------------------


def test_worked_example_three_steps() -> None:
    """kp=2, kd=0.5, ki=4, beta=3, kb_hat=0.5, u_max=50, r_hat=1.5, eps=0.1.

    k=0: thd=1.0 thdd=0.5 th=0.2 thdot=0.1 thm=10 thmdot=20 Ia=2
        e0 = 0.8, de0 = 0.4, S0 = 0.1*0.8 = 0.08
        thmd0 = 0.5*0.4 + 2*0.8 + 4*0.08 = 0.2 + 1.6 + 0.32 = 2.12, dthmd0 = 0
        U0 = 0 + 0.5*(0 - 20 + 3*(2.12 - 10)) = 0.5*(-43.64) = -21.82 -> v0 = -21.82
        vd0 = v_{-1} - 1.5*2 - 0.5*20 = 0 - 3 - 10 = -13
    k=1: thd=1.2 thdd=0.6 th=0.5 thdot=0.4 thm=12 thmdot=10 Ia=1
        e1 = 0.7, de1 = 0.2, S1 = 0.08 + 0.07 = 0.15
        thmd1 = 0.1 + 1.4 + 0.6 = 2.1, dthmd1 = (2.1 - 2.12)/0.1 = -0.2
        U1 = -21.82 + 0.5*(-0.2 - 10 + 3*(2.1 - 12)) = -21.82 - 19.95 = -41.77
        vd1 = -21.82 - 1.5 - 5 = -28.32
    k=2: thd=1.3 thdd=0.4 th=0.9 thdot=0.6 thm=11 thmdot=-4 Ia=-2
        e2 = 0.4, de2 = -0.2, S2 = 0.15 + 0.04 = 0.19
        thmd2 = -0.1 + 0.8 + 0.76 = 1.46, dthmd2 = (1.46 - 2.1)/0.1 = -6.4
        U2 = -41.77 + 0.5*(-6.4 + 4 + 3*(1.46 - 11)) = -41.77 - 15.51 = -57.28
        -> saturated, v2 = -50
        vd2 = -41.77 + 3 + 2 = -36.77
    """
    law = VoltageLaw(params())
    o0 = step(law, 1.0, 0.5, 0.2, 0.1, 10.0, 20.0, 2.0)
    o1 = step(law, 1.2, 0.6, 0.5, 0.4, 12.0, 10.0, 1.0)
    o2 = step(law, 1.3, 0.4, 0.9, 0.6, 11.0, -4.0, -2.0)
    got = [
        [o.error, o.integral, o.theta_md, o.theta_md_dot, o.u_unclipped, o.v, o.vd_hat]
        for o in (o0, o1, o2)
    ]
    want = [
        [0.8, 0.08, 2.12, 0.0, -21.82, -21.82, -13.0],
        [0.7, 0.15, 2.1, -0.2, -41.77, -41.77, -28.32],
        [0.4, 0.19, 1.46, -6.4, -57.28, -50.0, -36.77],
    ]
    assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert [o.saturated for o in (o0, o1, o2)] == [False, False, True]
    assert o2.v == -50.0  # exactly the limit


# -- saturation and the clipped previous voltage ----------------------------------------------


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_saturation_clips_and_flags(sign: float) -> None:
    # kp=1, kd=ki=0, beta=1, kb_hat=1: U0 = beta*kp*e0 = 10 -> clipped to +-5.
    law = VoltageLaw(params(kp=1.0, kd=0.0, ki=0.0, beta=1.0, kb_hat=1.0, u_max=5.0))
    out = step(law, thd=sign * 10.0)
    assert out.u_unclipped == pytest.approx(sign * 10.0, rel=1e-15)
    assert out.v == sign * 5.0
    assert out.saturated is True


def test_exactly_at_limit_is_not_saturated() -> None:
    law = VoltageLaw(params(kp=1.0, kd=0.0, ki=0.0, beta=1.0, kb_hat=1.0, u_max=5.0))
    out = step(law, thd=5.0)
    assert out.v == 5.0 and out.u_unclipped == 5.0
    assert out.saturated is False


def test_next_step_uses_clipped_previous_voltage() -> None:
    """U_1 = v_0 + ..., with v_0 = clip(U_0) = 5, not U_0 = 10.

    kp=1, kd=ki=0, beta=1, kb_hat=1, u_max=5, dt=1.
    k=0: e0 = 10, thmd0 = 10, thm0 = 0 -> U0 = 10, v0 = 5 (saturated).
    k=1: e1 = 10, thmd1 = 10, dthmd1 = 0, thm1 = 12 -> U1 = v0 + (10 - 12) = 5 - 2 = 3.
    With the unclipped U0 it would be 10 - 2 = 8, itself clipped to 5.
    """
    law = VoltageLaw(params(kp=1.0, kd=0.0, ki=0.0, beta=1.0, kb_hat=1.0, u_max=5.0))
    o0 = step(law, thd=10.0, dt=1.0)
    assert (o0.u_unclipped, o0.v, o0.saturated) == (10.0, 5.0, True)
    o1 = step(law, thd=10.0, thm=12.0, dt=1.0)
    assert o1.theta_md_dot == 0.0
    assert_allclose([o1.u_unclipped, o1.v], [3.0, 3.0], rtol=0, atol=1e-15)
    assert o1.saturated is False
    assert law.v_prev == 3.0


def test_vd_hat_uses_clipped_previous_voltage() -> None:
    # vd_1 = v_0 - r_hat Ia_1 - kb_hat dthm_1 = 5 - 2*0.5 - 1*3 = 1
    law = VoltageLaw(params(kp=1.0, kd=0.0, ki=0.0, beta=1.0, kb_hat=1.0, u_max=5.0, r_hat=2.0))
    step(law, thd=10.0, dt=1.0)
    o1 = step(law, thd=10.0, thmdot=3.0, ia=0.5, dt=1.0)
    assert_allclose(o1.vd_hat, 1.0, rtol=0, atol=1e-15)


# -- first-step conventions --------------------------------------------------------------------


def test_first_step_conventions() -> None:
    """S_0 = eps e_0, dthmd_0 = 0 (even with thmd_0 != 0), v_{-1} = 0."""
    law = VoltageLaw(params())
    assert (law.v_prev, law.integral, law.theta_md_prev) == (0.0, 0.0, None)
    eps = 0.004
    o = step(law, thd=0.3, thdd=0.2, th=0.1, thdot=-0.1, thm=0.7, thmdot=1.5, ia=0.25, dt=eps)
    e, de = 0.2, 0.3
    s0 = eps * e
    thmd = GOOD['kd'] * de + GOOD['kp'] * e + GOOD['ki'] * s0
    u0 = 0.0 + GOOD['kb_hat'] * (0.0 - 1.5 + GOOD['beta'] * (thmd - 0.7))
    assert_allclose(
        [o.integral, o.theta_md, o.theta_md_dot, o.u_unclipped],
        [s0, thmd, 0.0, u0],
        rtol=1e-14,
        atol=1e-15,
    )
    assert o.theta_md_dot == 0.0
    # v_{-1} = 0 in the estimate too: vd0 = -r_hat Ia - kb_hat dthm
    assert_allclose(o.vd_hat, -1.5 * 0.25 - 0.5 * 1.5, rtol=1e-15)


def test_reset_restores_first_step_conventions() -> None:
    law = VoltageLaw(params())
    first = step(law, 1.0, 0.5, 0.2, 0.1, 10.0, 20.0, 2.0)
    step(law, 1.2, 0.6, 0.5, 0.4, 12.0, 10.0, 1.0)
    law.reset()
    again = step(law, 1.0, 0.5, 0.2, 0.1, 10.0, 20.0, 2.0)
    assert again == first


def test_zero_error_at_rest_gives_zero_voltage() -> None:
    """Limiting case: everything zero -> v = 0 forever, no windup."""
    law = VoltageLaw(params())
    for _ in range(5):
        out = step(law)
        assert (out.v, out.u_unclipped, out.integral, out.saturated) == (0.0, 0.0, 0.0, False)


def test_pure_integral_accumulates_rectangle_rule() -> None:
    """kp/kd tiny, constant error e: S_k = (k+1) eps e exactly (rectangle rule)."""
    law = VoltageLaw(params(kp=1e-9, kd=0.0, ki=1.0, u_max=1e9))
    eps, e = 0.01, 0.5
    for k in range(10):
        out = step(law, thd=e, dt=eps)
        assert_allclose(out.integral, (k + 1) * eps * e, rtol=1e-13)
        assert_allclose(out.error, e, rtol=0)


# -- real-time epsilon -------------------------------------------------------------------------


def test_dt_is_used_in_integral_and_difference() -> None:
    """Free-running mode: the measured interval (0.1, then 0.25) replaces eps.

    kp=2, kd=0, ki=4. k=0 (dt=0.1): e0 = 1, S0 = 0.1, thmd0 = 2 + 0.4 = 2.4.
    k=1 (dt=0.25): e1 = 0.5, S1 = 0.1 + 0.125 = 0.225, thmd1 = 1 + 0.9 = 1.9,
    dthmd1 = (1.9 - 2.4)/0.25 = -2.0.
    """
    law = VoltageLaw(params(kd=0.0))
    step(law, thd=1.0, dt=0.1)
    o1 = step(law, thd=0.5, dt=0.25)
    assert_allclose([o1.integral, o1.theta_md, o1.theta_md_dot], [0.225, 1.9, -2.0], rtol=1e-13)
    nominal = VoltageLaw(params(kd=0.0))
    step(nominal, thd=1.0, dt=0.1)
    o1n = step(nominal, thd=0.5, dt=0.1)
    assert_allclose([o1n.integral, o1n.theta_md_dot], [0.15, (1.6 - 2.4) / 0.1], rtol=1e-13)


@pytest.mark.parametrize('dt', [0.0, -0.001, -1.0, math.nan, -math.inf])
def test_nonpositive_dt_rejected(dt: float) -> None:
    law = VoltageLaw(params())
    with pytest.raises(ControllerParameterError, match='dt'):
        step(law, thd=1.0, dt=dt)
    # the state is untouched by a rejected step
    assert (law.v_prev, law.integral, law.theta_md_prev) == (0.0, 0.0, None)


# -- live tuning -------------------------------------------------------------------------------


def test_live_param_replacement_keeps_state() -> None:
    """Swap gains between k=0 and k=1: S, thmd_{k-1}, v_{k-1} carry over.

    k=0 with GOOD (kp=2, kd=0.5, ki=4, beta=3, kb_hat=0.5), dt=0.1, thd=1:
        e0 = 1, S0 = 0.1, thmd0 = 2 + 0.4 = 2.4, U0 = 0.5*3*2.4 = 3.6 = v0.
    k=1 with kp=10, kd=0, ki=1, beta=2, kb_hat=1, thd=1:
        S1 = 0.2, thmd1 = 10 + 0.2 = 10.2, dthmd1 = (10.2 - 2.4)/0.1 = 78,
        U1 = 3.6 + 1*(78 + 2*10.2) = 3.6 + 98.4 = 102 -> clipped at 50.
    """
    law = VoltageLaw(params())
    o0 = step(law, thd=1.0)
    assert_allclose(o0.v, 3.6, rtol=1e-14)
    law.params = params(kp=10.0, kd=0.0, ki=1.0, beta=2.0, kb_hat=1.0)
    o1 = step(law, thd=1.0)
    assert_allclose(
        [o1.integral, o1.theta_md, o1.theta_md_dot, o1.u_unclipped],
        [0.2, 10.2, 78.0, 102.0],
        rtol=1e-12,
    )
    assert o1.v == 50.0 and o1.saturated
    # a lowered limit takes effect on the next step, v_{k-1} stays the old clipped value
    law.params = dataclasses.replace(law.params, u_max=10.0)
    o2 = step(law, thd=1.0)
    assert o2.v == 10.0 and o2.saturated


# -- parameter validation ----------------------------------------------------------------------


@pytest.mark.parametrize(
    'name,value',
    [
        ('kp', 0.0),
        ('kp', -1.0),
        ('beta', 0.0),
        ('beta', -0.5),
        ('kb_hat', 0.0),
        ('kb_hat', -0.26),
        ('u_max', 0.0),
        ('u_max', -50.0),
        ('kd', -1e-9),
        ('ki', -200.0),
        ('r_hat', -1.26),
        ('kp', math.nan),
        ('kd', math.inf),
        ('u_max', -math.inf),
        ('r_hat', math.nan),
        ('kp', True),
        ('u_max', False),
        ('ki', '200'),
        ('beta', None),
        ('kb_hat', [0.26]),
    ],
)
def test_invalid_params_rejected_naming_parameter(name: str, value: object) -> None:
    with pytest.raises(ControllerParameterError) as exc:
        params(**{name: value})
    assert str(exc.value).startswith(f'{name}:'), str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_valid_params_accept_ints_and_zero_optional_gains() -> None:
    p = params(kp=500, kd=0, ki=0, r_hat=0)
    assert isinstance(p.kp, float) and p.kp == 500.0
    assert (p.kd, p.ki, p.r_hat) == (0.0, 0.0, 0.0)
    assert VoltageLawParams(kp=1, kd=0, ki=0, beta=1, kb_hat=1, u_max=1).r_hat == 0.0


_POSITIVE = ('kp', 'beta', 'kb_hat', 'u_max')
_NONNEGATIVE = ('kd', 'ki', 'r_hat')
_bad_number = st.one_of(st.just(math.nan), st.just(math.inf), st.just(-math.inf))
_non_number = st.one_of(
    st.booleans(), st.text(max_size=5), st.none(), st.lists(st.floats(allow_nan=False), max_size=2)
)


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_random_bad_values_rejected(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(_POSITIVE + _NONNEGATIVE), label='name')
    if name in _POSITIVE:
        bad = st.one_of(
            st.floats(max_value=0.0, allow_nan=False),
            st.integers(max_value=0),
            _bad_number,
            _non_number,
        )
    else:
        bad = st.one_of(
            st.floats(max_value=-1e-300, allow_nan=False),
            st.integers(max_value=-1),
            _bad_number,
            _non_number,
        )
    value = data.draw(bad, label='value')
    with pytest.raises(ControllerParameterError) as exc:
        params(**{name: value})
    assert str(exc.value).startswith(f'{name}:')


@settings(max_examples=100, deadline=None)
@given(
    kp=st.floats(1e-6, 1e6),
    kd=st.floats(0, 1e4),
    ki=st.floats(0, 1e5),
    beta=st.floats(1e-6, 1e3),
    kb=st.floats(1e-3, 10),
    umax=st.floats(1e-3, 1e3),
    e=st.floats(-10, 10),
    thm=st.floats(-1e3, 1e3),
    thmdot=st.floats(-1e3, 1e3),
)
def test_output_always_within_limit(
    kp: float,
    kd: float,
    ki: float,
    beta: float,
    kb: float,
    umax: float,
    e: float,
    thm: float,
    thmdot: float,
) -> None:
    law = VoltageLaw(VoltageLawParams(kp, kd, ki, beta, kb, umax))
    for k in range(3):
        out = step(law, thd=e * (k + 1), thm=thm, thmdot=thmdot, dt=0.001)
        assert abs(out.v) <= umax
        assert out.saturated == (abs(out.u_unclipped) > umax)
        if not out.saturated:
            assert out.v == out.u_unclipped
        else:
            assert out.v == math.copysign(umax, out.u_unclipped)


# -- the compiled kernel is loaded on first use ----------------------------------------------


def test_a_law_loads_its_kernel_on_the_first_step_not_when_made() -> None:
    # A lockstep manager running its steps in the compiled loop makes the laws but never
    # steps them in Python: its process must not import Numba for them.
    code = (
        'import sys; from fjr_controller.law import VoltageLaw; '
        'from fjr_controller.baselines import CascadeLaw; '
        'from fjr_jit.jit import LazyKernel; '
        'from fjr_sim.scenario import load_scenario; '
        'sc = load_scenario("sim1"); law = VoltageLaw(sc.law_params("joint1")); '
        'made = "numba" in sys.modules; '
        'law.step(theta_d=0.1, theta_d_dot=0.0, theta=0.0, theta_dot=0.0, theta_m=0.0, '
        'theta_m_dot=0.0, i_a=0.0, dt=0.001); '
        'print(made, "numba" in sys.modules, isinstance(law.kernel, LazyKernel))'
    )
    proc = subprocess.run(
        [sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ['False', 'True', 'False'], proc.stdout + proc.stderr


def test_load_makes_the_same_steps() -> None:
    lazy, loaded = VoltageLaw(params()), VoltageLaw(params())
    loaded.load()
    loaded.load()  # idempotent
    for k in range(5):
        a, b = step(lazy, thd=0.1 * k, th=0.01 * k), step(loaded, thd=0.1 * k, th=0.01 * k)
        assert a == b


_LOAD_CHECK = r"""
import sys
sys.path.insert(0, sys.argv[1])
from fjr_controller.law import VoltageLaw
from fjr_jit.jit import dispatcher
from fjr_sim.scenario import load_scenario

params = load_scenario('sim1').law_params('joint1')
assert not dispatcher(VoltageLaw.kernel).signatures  # a fresh process: nothing loaded yet
law = VoltageLaw(params)
law.load()
assert dispatcher(VoltageLaw.kernel).signatures, 'load() loaded no machine code'
assert not law.state.any(), 'load() changed the law state'
fresh = VoltageLaw(params)
args = dict(theta_d=0.3, theta_d_dot=0.1, theta=0.2, theta_dot=0.0, theta_m=20.0,
            theta_m_dot=1.0, i_a=0.5, dt=1e-3)
assert law.step(**args) == fresh.step(**args)
print('ok')
"""


def test_load_loads_the_machine_code_before_the_first_step_and_keeps_the_state():
    """Real time calls ``load()`` before the first sample: the first step must not pay for
    the kernel's machine code (a fresh process, so nothing was loaded before)."""
    r = subprocess.run(
        [sys.executable, '-c', _LOAD_CHECK, str(ROOT)], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0 and r.stdout.strip() == 'ok', r.stdout + r.stderr
