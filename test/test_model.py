"""Tests of the electro-mechanical plant model and its RK4 integrator (SPEC §1)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose
import pytest
from scipy.integrate import solve_ivp
import yaml

from fjr_plant.energy import mechanical_energy
from fjr_plant.model import (
    PlantKernel,
    initial_state,
    plant_kernel,
    state_derivative,
    step_period,
    substeps,
    transmitted_torque,
)
from fjr_robot import dynamics as dyn
from fjr_robot.errors import PlantDivergedError, PlantParameterError
from fjr_robot.from_ros import plant_params_from_ros
from fjr_robot.params import PlantParams

ROBOT_YAML = Path(__file__).resolve().parents[1] / 'config' / 'robot.yaml'


def flatten_params(d: dict, prefix: str = '') -> dict:
    """Flatten nested ROS-parameter dicts to dotted names ({'dh': {'d_m': x}} -> 'dh.d_m')."""
    out: dict = {}
    for key, val in d.items():
        name = f'{prefix}{key}'
        if isinstance(val, dict):
            out.update(flatten_params(val, name + '.'))
        else:
            out[name] = val
    return out


def spec_params() -> PlantParams:
    with open(ROBOT_YAML) as f:
        raw = yaml.safe_load(f)['plant']['ros__parameters']
    return plant_params_from_ros(flatten_params(raw))


P = spec_params()
N = P.n


def with_motor(params: PlantParams, **changes: object) -> PlantParams:
    motor = params.motor
    kw = {f.name: getattr(motor, f.name) for f in dataclasses.fields(motor)}
    kw.update({k: np.full(params.n, v) if np.isscalar(v) else v for k, v in changes.items()})
    return dataclasses.replace(params, motor=type(motor)(**kw))


def random_state(rng: np.random.Generator, params: PlantParams = P) -> np.ndarray:
    """A non-trivial state: arm anywhere, moving; rotors near r-scaled link motion."""
    n, r = params.n, params.motor.r
    th = rng.uniform(-1.5, 1.5, n)
    thd = rng.uniform(-1.0, 1.0, n)
    thm = (th + rng.uniform(-0.02, 0.02, n)) / r
    thmd = thd / r + rng.uniform(-5.0, 5.0, n)
    ia = rng.uniform(-3.0, 3.0, n)
    return np.concatenate([th, thd, thm, thmd, ia])


def blocks(x: np.ndarray, n: int = N) -> list[np.ndarray]:
    return [x[i * n : (i + 1) * n] for i in range(5)]


# --------------------------------------------------------------------------------------------
# Substeps and trivial API
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'eps, expected',
    [
        (1e-3, 10),
        (1e-2, 100),
        (5e-4, 5),
        (1.5e-4, 2),
        (1e-4, 1),
        (1e-6, 1),
        (0.005, 50),
        (0.001001, 11),
    ],
)
def test_substeps(eps: float, expected: int) -> None:
    assert substeps(eps, 1e-4) == expected
    assert eps / expected <= 1e-4 * (1 + 1e-9)


@pytest.mark.parametrize('eps', [0.0, -1e-3, math.nan, math.inf])
def test_substeps_rejects_bad_period(eps: float) -> None:
    with pytest.raises(PlantParameterError):
        substeps(eps, 1e-4)


def test_initial_state_and_transmitted_torque() -> None:
    x0 = initial_state(N)
    assert x0.shape == (15,) and not x0.any()
    x = np.arange(15, dtype=float)
    th, _, thm, _, _ = blocks(x)
    assert_allclose(transmitted_torque(P, x), 500.0 * (0.01 * thm - th), rtol=1e-15)


def test_energy_at_rest_is_gravity_potential_by_hand() -> None:
    # q = 0: CoM heights 0.2, 0.4, 0.4 m -> V = 9.81 (10*0.2 + 5*0.4 + 3*0.4) = 51.012 J
    assert mechanical_energy(P, initial_state(N)) == pytest.approx(51.012, rel=1e-14)


# --------------------------------------------------------------------------------------------
# State derivative
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize('open_circuit', [False, True])
def test_state_derivative_matches_equations(open_circuit: bool) -> None:
    rng = np.random.default_rng(10)
    m = P.motor
    for _ in range(10):
        x = random_state(rng)
        v, phi = rng.uniform(-20, 20, N), float(rng.uniform(-1, 1))
        th, thd, thm, thmd, ia = blocks(x)
        spring = m.k * (m.r * thm - th)
        # (1): D thdd + C thd + g = K (r thm - th)
        thdd = np.linalg.solve(
            dyn.mass_matrix(P.arm, th), spring - dyn.bias_forces(P.arm, th, thd)
        )
        motor_torque = 0.0 if open_circuit else m.km * ia
        thmdd = (motor_torque - m.B * thmd - m.r * spring) / m.J  # (2), (4)
        iad = np.zeros(N) if open_circuit else (v - m.R * ia - m.kb * thmd - phi) / m.L  # (6)
        xd = state_derivative(P, x, v, phi, open_circuit=open_circuit)
        assert_allclose(xd, np.concatenate([thd, thdd, thmd, thmdd, iad]), rtol=1e-10, atol=1e-9)


def test_energy_rate_equals_motor_power() -> None:
    # dE/dt along the vector field = sum thm_dot (km Ia - B thm_dot): checks every coupling
    # sign and every r / K factor of (1)-(2) against the energy function.  dE/dt = grad E . f
    # is taken block by block: E is quadratic in (theta_dot, theta_m, theta_m_dot), where the
    # five-point difference is exact for any step, so those use a unit step (no roundoff
    # amplification); only the theta block needs a small step.
    rng = np.random.default_rng(11)
    m = P.motor
    for _ in range(10):
        x = random_state(rng)
        v, phi = rng.uniform(-20, 20, N), 0.3
        f = state_derivative(P, x, v, phi)
        rate = 0.0
        for b in range(4):  # the Ia block does not enter E
            fb = np.zeros_like(f)
            fb[b * N : (b + 1) * N] = f[b * N : (b + 1) * N]
            s = (1e-3 if b == 0 else 1.0) / np.abs(fb).max()
            e = [mechanical_energy(P, x + k * s * fb) for k in (-2, -1, 1, 2)]
            rate += (e[0] - 8 * e[1] + 8 * e[2] - e[3]) / (12 * s)
        thmd, ia = blocks(x)[3], blocks(x)[4]
        power = float(np.sum(thmd * (m.km * ia - m.B * thmd)))
        assert rate == pytest.approx(power, rel=1e-7, abs=1e-9)


def test_static_equilibrium_under_gravity() -> None:
    # Hold the arm at rest at theta: the springs must carry gravity, K (r thm - th) = g(th),
    # and the motors must hold the springs, km Ia = r K (r thm - th), which at rest needs
    # v = R Ia + phi.  Then every derivative vanishes.
    rng = np.random.default_rng(12)
    m = P.motor
    for _ in range(10):
        th = rng.uniform(-math.pi, math.pi, N)
        g = dyn.gravity_torque(P.arm, th)
        thm = (th + g / m.k) / m.r
        ia = m.r * g / m.km
        phi = 1.0
        v = m.R * ia + phi
        x = np.concatenate([th, np.zeros(N), thm, np.zeros(N), ia])
        assert_allclose(transmitted_torque(P, x), g, rtol=1e-9, atol=1e-9)
        assert_allclose(state_derivative(P, x, v, phi), 0.0, atol=1e-8)
        # open circuit: the links still balance, the rotors feel the bare spring torque
        xd = state_derivative(P, x, v, phi, open_circuit=True)
        assert_allclose(xd[N : 2 * N], 0.0, atol=1e-9)
        assert_allclose(xd[3 * N : 4 * N], -m.r * g / m.J, rtol=1e-9, atol=1e-6)
        # and it stays there when integrated (0.1 s)
        k = plant_kernel(P)
        y = x
        for _ in range(100):
            y = k.step(y, v, phi, 1e-3)
        assert_allclose(y, x, rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Integrator
# --------------------------------------------------------------------------------------------


def _rk4_python(
    params: PlantParams, x: np.ndarray, v: np.ndarray, phi: float, eps: float
) -> np.ndarray:
    ns = substeps(eps, params.max_substep)
    h = eps / ns
    for _ in range(ns):
        k1 = state_derivative(params, x, v, phi)
        k2 = state_derivative(params, x + h / 2 * k1, v, phi)
        k3 = state_derivative(params, x + h / 2 * k2, v, phi)
        k4 = state_derivative(params, x + h * k3, v, phi)
        x = x + h / 6 * (k1 + 2 * (k2 + k3) + k4)
    return x


@pytest.mark.parametrize('eps', [1e-3, 5e-4, 1.5e-4, 1e-2])
def test_step_period_is_classical_rk4_with_held_inputs(eps: float) -> None:
    rng = np.random.default_rng(13)
    x = random_state(rng)
    v = rng.uniform(-10, 10, N)
    assert_allclose(
        step_period(P, x, v, 0.7, eps), _rk4_python(P, x, v, 0.7, eps), rtol=1e-12, atol=1e-12
    )


def _ivp_reference(
    params: PlantParams, x0: np.ndarray, v: np.ndarray, phi: float, eps: float
) -> np.ndarray:
    sol = solve_ivp(
        lambda _t, x: state_derivative(params, x, v, phi),
        (0.0, eps),
        x0,
        method='DOP853',
        rtol=1e-13,
        atol=1e-13,
    )
    assert sol.success
    return sol.y[:, -1]


def test_step_period_matches_solve_ivp() -> None:
    rng = np.random.default_rng(14)
    x0 = random_state(rng)
    v, phi, eps = rng.uniform(-10, 10, N), 1.0, 1e-3
    ref = _ivp_reference(P, x0, v, phi, eps)
    scale = np.abs(ref) + 1.0
    # fine substeps: RK4 converges to the ODE solution
    fine = step_period(dataclasses.replace(P, max_substep=1e-6), x0, v, phi, eps)
    assert np.max(np.abs(fine - ref) / scale) < 1e-9
    # SPEC reference substep (1e-4 s): link angles and rates are very accurate over a period;
    # the fast electrical states (h R / L = 0.5) carry the usual RK4 error
    x = step_period(P, x0, v, phi, eps)
    err = np.abs(x - ref)
    assert err[:N].max() < 1e-10
    assert err[N : 2 * N].max() < 1e-6
    assert np.max(err / scale) < 1e-2
    # fourth order: halving h divides the error by ~16
    e1 = np.max(
        np.abs(step_period(dataclasses.replace(P, max_substep=2.5e-5), x0, v, phi, eps) - ref)
        / scale
    )
    e2 = np.max(
        np.abs(step_period(dataclasses.replace(P, max_substep=1.25e-5), x0, v, phi, eps) - ref)
        / scale
    )
    assert 12.0 < e1 / e2 < 20.0


def test_electrical_subsystem_closed_form() -> None:
    # Huge rotor inertia keeps thm_dot ~ 0 (back-emf ~ 0), so L dIa/dt = v - R Ia - phi:
    # Ia(t) = (v - phi)/R (1 - exp(-R t / L)).  RK4 with step h maps the error
    # e = Ia - Ia_inf by rho = 1 + z + z^2/2 + z^3/6 + z^4/24 per step (z = -R h / L), which
    # must hold to rounding; the continuous exponential is approached as h -> 0.
    params = with_motor(P, J=1e8)
    m = params.motor
    v, phi, eps = np.array([5.0, -3.0, 12.0]), 0.5, 1e-3
    ia_inf = (v - phi) / m.R
    tau_e = m.L / m.R
    for max_sub, n_periods, rtol_exp in ((1e-4, 3, 1e-2), (1e-6, 1, 1e-10)):
        p = dataclasses.replace(params, max_substep=max_sub)
        x = initial_state(N)
        ns = substeps(eps, max_sub)
        z = -m.R * (eps / ns) / m.L
        rho = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
        for k in range(1, n_periods + 1):
            x = step_period(p, x, v, phi, eps)
            ia = x[4 * N :]
            assert_allclose(ia, ia_inf * (1 - rho ** (k * ns)), rtol=1e-9)
            assert_allclose(ia, ia_inf * (1 - np.exp(-k * eps / tau_e)), rtol=rtol_exp)
        assert np.abs(x[3 * N : 4 * N]).max() < 1e-6  # the rotors barely moved


def test_energy_conserved_without_damping_open_circuit() -> None:
    # B = 0 and the motors disconnected: the arm + rotors + springs are conservative.
    params = with_motor(P, B=0.0)
    rng = np.random.default_rng(15)
    x = random_state(rng, params)
    e0 = mechanical_energy(params, x)
    k = PlantKernel(params)
    v = np.zeros(N)
    energies = []
    moved = 0.0
    for _ in range(1000):  # 1 s at eps = 1 ms, 10 RK4 substeps each
        y = k.step(x, v, 0.0, 1e-3, open_circuit=True)
        moved = max(moved, float(np.abs(y[:N] - x[:N]).max()))
        x = y
        energies.append(mechanical_energy(params, x))
    drift = np.max(np.abs(np.array(energies) - e0)) / abs(e0)
    assert drift < 1e-10  # observed ~2e-13
    assert moved > 1e-4  # the motion was non-trivial
    # with rotor damping the same motion only loses energy
    kd = PlantKernel(P)
    x = random_state(np.random.default_rng(15), P)
    e_prev = mechanical_energy(P, x)
    for _ in range(200):
        x = kd.step(x, v, 0.0, 1e-3, open_circuit=True)
        e = mechanical_energy(P, x)
        assert e <= e_prev + 1e-9 * abs(e_prev)
        e_prev = e


# --------------------------------------------------------------------------------------------
# Kernel behaviour
# --------------------------------------------------------------------------------------------


def test_step_is_bitwise_reproducible_and_consistent() -> None:
    rng = np.random.default_rng(16)
    x = random_state(rng)
    v = rng.uniform(-10, 10, N)
    k = PlantKernel(P)
    a = k.step(x, v, 1.0, 1e-3)
    b = step_period(P, x.copy(), list(v), 1.0, 1e-3)
    out = np.empty(5 * N)
    c = k.step(x, v, 1.0, 1e-3, out=out)
    assert c is out
    y = x.copy()
    assert k.step(y, v, 1.0, 1e-3, out=y) is y  # in place
    assert y.tobytes() == a.tobytes()
    assert a.tobytes() == b.tobytes() == c.tobytes()
    # the input state is not modified, read-only inputs are accepted
    x_ro = x.copy()
    x_ro.setflags(write=False)
    assert k.step(x_ro, v, 1.0, 1e-3).tobytes() == a.tobytes()
    assert plant_kernel(P) is plant_kernel(P)


def test_initial_state_falls_under_gravity() -> None:
    # SPEC §1: from x = 0 gravity loads joints 2 and 3 immediately; joint 1 stays put.  The
    # shoulder falls (thdd2 < 0); through the coupling of D the elbow angle opens (thdd3 > 0).
    x = initial_state(N)
    xd = state_derivative(P, x, np.zeros(N), 0.0)
    thdd = xd[N : 2 * N]
    assert thdd[0] == pytest.approx(0.0, abs=1e-12)
    assert thdd[1] < 0 < thdd[2]
    assert_allclose(
        thdd,
        np.linalg.solve(
            dyn.mass_matrix(P.arm, np.zeros(3)), -dyn.gravity_torque(P.arm, np.zeros(3))
        ),
    )


def test_non_finite_state_raises() -> None:
    x = initial_state(N)
    x[1] = math.nan
    with pytest.raises(PlantDivergedError):
        step_period(P, x, np.zeros(N), 0.0, 1e-3)


def test_wrong_shapes_are_rejected() -> None:
    with pytest.raises(PlantParameterError):
        step_period(P, np.zeros(14), np.zeros(N), 0.0, 1e-3)
    with pytest.raises(PlantParameterError):
        state_derivative(P, np.zeros(15), np.zeros(2), 0.0)
    with pytest.raises(PlantParameterError):
        step_period(P, np.zeros(15), np.zeros(N), 0.0, 0.0)
