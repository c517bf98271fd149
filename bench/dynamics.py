"""Section ``dynamics``: one forward-dynamics evaluation, fjr (numba RNEA + CRBA-by-RNEA +
Cholesky) vs pinocchio's ABA on the same arm, plus a numerical cross-check of the two.

Timed variants (all on the same pre-generated random states, best of several repeats):

* ``fjr_njit_ns``: ``forward_dynamics_core`` called from an njit loop (sin/cos included),
  i.e. the cost inside the plant integrator, with no Python call overhead.
* ``fjr_rhs_njit_ns``: the whole 5n-state right-hand side ``_derivative_core`` (what RK4 calls
  4 x 10 times per control period) from an njit loop.
* ``fjr_kernel_py_ns``: ``forward_dynamics_kernel(P, gz, q, qd, tau)`` called from Python.
* ``fjr_wrapper_py_ns``: the typed wrapper ``forward_dynamics(arm, q, qd, tau)``.
* ``pin_cpp_ns``: ``pinocchio::aba`` in C++ (bench/cpp, header-only -O3 -march=native build).
* ``pin_py_ns``: ``pinocchio.aba(model, data, q, v, tau)`` called from Python.
* ``numba_dispatch_floor_ns``: a Python call of a trivial njit function of one array.
"""

from __future__ import annotations

import json
import math
import subprocess
from typing import Any

from numba import njit
import numpy as np

from bench import cpp_build
from bench.arms import plant_params
from bench.common import best_of, log, ratio, rnd
from fjr_jit.jit import resolve
from fjr_plant.model import _derivative_core, pack_plant, workspace
from fjr_robot.dynamics import (
    forward_dynamics,
    forward_dynamics_core,
    forward_dynamics_kernel,
    mass_matrix,
    pack_arm,
    rnea,
)
from fjr_robot.kinematics import link_transforms
from fjr_robot.params import ArmParams, PlantParams

resolve(globals())  # the plant's lazy kernels: dispatchers (compiled callers, timed calls)

CROSS_CHECK_STATES = 100
CROSS_CHECK_TOL = 1e-9


@njit(cache=True, error_model='numpy')
def fd_loop(P, gz, Q, QD, T, OUT):  # noqa: ANN001 - numba
    sq, cq, _, ws, D, zeros = workspace(P.shape[0])
    for k in range(Q.shape[0]):
        for i in range(P.shape[0]):
            sq[i] = math.sin(Q[k, i])
            cq[i] = math.cos(Q[k, i])
        forward_dynamics_core(P, gz, sq, cq, QD[k], T[k], ws, D, zeros, OUT[k])


@njit(cache=True, error_model='numpy')
def rhs_loop(P, gz, X, V, OUT):  # noqa: ANN001 - numba
    work = workspace(P.shape[0])
    for k in range(X.shape[0]):
        _derivative_core(P, gz, X[k], V[k], 0.5, False, work, OUT[k])


@njit(cache=True)
def _noop(x):  # noqa: ANN001 - numba
    return x[0]


def random_states(n: int, count: int, seed: int) -> tuple[np.ndarray, ...]:
    """q in [-pi, pi], qd in [-3, 3] rad/s, tau in [-50, 50] N m; shapes (count, n)."""
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-np.pi, np.pi, (count, n)),
        rng.uniform(-3.0, 3.0, (count, n)),
        rng.uniform(-50.0, 50.0, (count, n)),
    )


def cross_check(arm: ArmParams, count: int = CROSS_CHECK_STATES) -> dict[str, Any]:
    """fjr vs pinocchio: ABA vs forward_dynamics, CRBA vs mass_matrix, RNEA, kinematics."""
    import pinocchio as pin

    from bench.pin_model import pinocchio_model

    model = pinocchio_model(arm)
    data = model.createData()
    Q, QD, T = random_states(arm.n, count, seed=7)
    # Negative control: the check must fail for a model with mis-placed link inertias.
    bad = pinocchio_model(arm, naive_inertia=True)
    bad_data = bad.createData()
    neg = max(
        float(
            np.max(np.abs(forward_dynamics(arm, q, qd, tau) - pin.aba(bad, bad_data, q, qd, tau)))
            / np.max(np.abs(pin.aba(bad, bad_data, q, qd, tau)))
        )
        for q, qd, tau in zip(Q[:10], QD[:10], T[:10])
    )
    rel_qdd = abs_qdd = rel_m = abs_m = rel_tau = fk = 0.0
    for q, qd, tau in zip(Q, QD, T):
        a = forward_dynamics(arm, q, qd, tau)
        b = pin.aba(model, data, q, qd, tau)
        abs_qdd = max(abs_qdd, float(np.max(np.abs(a - b))))
        rel_qdd = max(rel_qdd, float(np.max(np.abs(a - b)) / np.max(np.abs(b))))
        m1 = mass_matrix(arm, q)
        m2 = np.array(pin.crba(model, data, q))
        m2 = np.triu(m2) + np.triu(m2, 1).T  # pinocchio fills the upper triangle
        abs_m = max(abs_m, float(np.max(np.abs(m1 - m2))))
        rel_m = max(rel_m, float(np.max(np.abs(m1 - m2)) / np.max(np.abs(m2))))
        qdd = QD[0]  # any acceleration: reuse a random vector
        t1 = rnea(arm, q, qd, qdd)
        t2 = pin.rnea(model, data, q, qd, qdd)
        rel_tau = max(rel_tau, float(np.max(np.abs(t1 - t2)) / np.max(np.abs(t2))))
        pin.framesForwardKinematics(model, data, q)
        tf = link_transforms(arm, q)
        for i in range(arm.n):
            oMf = data.oMf[model.getFrameId(f'link{i + 1}')]
            fk = max(
                fk,
                float(np.max(np.abs(tf[i][:3, :3] - oMf.rotation))),
                float(np.max(np.abs(tf[i][:3, 3] - oMf.translation))),
            )
    return {
        'states': count,
        'max_rel_err_qdd': rnd(rel_qdd, 3),
        'max_abs_err_qdd_rad_s2': rnd(abs_qdd, 3),
        'max_rel_err_mass_matrix': rnd(rel_m, 3),
        'max_abs_err_mass_matrix': rnd(abs_m, 3),
        'max_rel_err_rnea_tau': rnd(rel_tau, 3),
        'max_abs_err_link_poses_fk': rnd(fk, 3),
        'relative_error_definition': 'max over states of max_i|x_fjr-x_pin| / max_i|x_pin|',
        'tolerance': CROSS_CHECK_TOL,
        'negative_control_rel_err_qdd': rnd(neg, 3),
        'negative_control': 'same check against a pinocchio model whose link inertias are '
        'NOT moved from DH frame i into the joint frame (must be large)',
        'passed': bool(max(rel_qdd, rel_m, rel_tau) <= CROSS_CHECK_TOL and fk <= 1e-12),
    }


def _cpp_time(binary: Any, arm: ArmParams, count: int) -> dict[str, float] | None:
    if binary is None:
        return None
    rows = [f'{arm.n} {arm.gravity!r} {count}']
    for i in range(arm.n):
        vals = [arm.d[i], arm.a[i], arm.alpha[i], arm.mass[i], *arm.com[i], *arm.inertia[i]]
        rows.append(' '.join(repr(float(v)) for v in vals))
    res = subprocess.run(
        [str(binary)], input='\n'.join(rows) + '\n', capture_output=True, text=True, timeout=120
    )
    if res.returncode != 0:
        return None
    return json.loads(res.stdout)


def time_arm(
    params: PlantParams, binary: Any, n_time: int, n_py: int, rounds: int
) -> dict[str, Any]:
    """All timings for one arm; fjr-njit and C++ pinocchio interleaved over ``rounds``."""
    import pinocchio as pin

    from bench.pin_model import pinocchio_model

    arm = params.arm
    P = pack_arm(arm)
    gz = float(arm.gravity)
    Q, QD, T = random_states(arm.n, n_time, seed=1)
    out = np.empty_like(Q)
    fd_loop(P, gz, Q[:4], QD[:4], T[:4], out[:4])
    pp = pack_plant(params)
    rng = np.random.default_rng(3)
    X = np.concatenate(
        [
            Q,
            QD,
            rng.uniform(-100, 100, (n_time, arm.n)),
            rng.uniform(-300, 300, (n_time, arm.n)),
            rng.uniform(-10, 10, (n_time, arm.n)),
        ],
        axis=1,
    )
    V = rng.uniform(-50, 50, (n_time, arm.n))
    xo = np.empty_like(X)
    rhs_loop(pp, gz, X[:4], V[:4], xo[:4])
    fjr_njit = cpp_aba = cpp_rnea = rhs = float('inf')
    cpp_check = None
    for _ in range(rounds):
        fjr_njit = min(fjr_njit, best_of(lambda: fd_loop(P, gz, Q, QD, T, out), 5) / n_time)
        rhs = min(rhs, best_of(lambda: rhs_loop(pp, gz, X, V, xo), 3) / n_time)
        c = _cpp_time(binary, arm, n_time)
        if c is not None:
            if cpp_check is None and 'ddq' in c:
                ref = forward_dynamics(arm, c['q'], c['v'], c['tau'])
                cpp_check = float(np.max(np.abs(ref - np.array(c['ddq']))) / np.max(np.abs(ref)))
            cpp_aba = min(cpp_aba, c['aba_ns'] * 1e-9)
            cpp_rnea = min(cpp_rnea, c['rnea_ns'] * 1e-9)
    model = pinocchio_model(arm)
    data = model.createData()
    q, qd, tau = Q[:n_py], QD[:n_py], T[:n_py]

    def py_loop(fn: Any) -> float:
        def body() -> None:
            for i in range(n_py):
                fn(q[i], qd[i], tau[i])

        body()
        return best_of(body, 3) / n_py

    pin_py = py_loop(lambda a, b, c: pin.aba(model, data, a, b, c))
    kern_py = py_loop(lambda a, b, c: forward_dynamics_kernel(P, gz, a, b, c))
    wrap_py = py_loop(lambda a, b, c: forward_dynamics(arm, a, b, c))
    floor = py_loop(lambda a, b, c: _noop(a))
    us = 1e6
    res = {
        'n_joints': arm.n,
        'fjr_njit_us': rnd(fjr_njit * us),
        'fjr_rhs_njit_us': rnd(rhs * us),
        'pin_cpp_aba_us': rnd(cpp_aba * us) if cpp_aba < float('inf') else None,
        'pin_cpp_rnea_us': rnd(cpp_rnea * us) if cpp_rnea < float('inf') else None,
        'fjr_kernel_py_us': rnd(kern_py * us),
        'fjr_wrapper_py_us': rnd(wrap_py * us),
        'pin_py_aba_us': rnd(pin_py * us),
        'numba_dispatch_floor_py_us': rnd(floor * us),
        'cpp_model_rel_err_qdd_vs_fjr': rnd(cpp_check, 3),
    }
    res['ratio_fjr_njit_over_pin_cpp'] = ratio(res['fjr_njit_us'], res['pin_cpp_aba_us'])
    res['ratio_fjr_kernel_py_over_pin_py'] = ratio(res['fjr_kernel_py_us'], res['pin_py_aba_us'])
    res['ratio_fjr_wrapper_py_over_pin_py'] = ratio(res['fjr_wrapper_py_us'], res['pin_py_aba_us'])
    return res


def run(quick: bool) -> dict[str, Any]:
    """The ``dynamics`` section."""
    binary, note = cpp_build.build(allow_compile=not quick)
    log(f'dynamics: C++ pinocchio timer {note}')
    n_time, n_py, rounds = (20000, 3000, 2) if quick else (100000, 20000, 3)
    plants = {n: plant_params(n) for n in (3, 6, 7)}
    checks = {}
    for n, params in plants.items():
        log(f'dynamics: cross-check {n}-joint arm against pinocchio')
        checks[f'{n}_joints'] = cross_check(params.arm)
    timings = {}
    for n, params in plants.items():
        if quick and n != 3:
            continue
        log(f'dynamics: timing {n}-joint arm')
        timings[f'{n}_joints'] = time_arm(params, binary, n_time, n_py, rounds)
    t3 = timings['3_joints']
    return {
        'what': 'cost of one forward-dynamics evaluation qdd = f(q, qd, tau) at random states',
        'unit': 'microseconds per call',
        'cpp_pinocchio_binary': note,
        'cross_check_vs_pinocchio': checks,
        'timings': timings,
        'headline_3_joints': {
            'fjr_njit_us': t3['fjr_njit_us'],
            'pin_cpp_aba_us': t3['pin_cpp_aba_us'],
            'ratio_fjr_njit_over_pin_cpp': t3['ratio_fjr_njit_over_pin_cpp'],
            'fjr_kernel_py_us': t3['fjr_kernel_py_us'],
            'pin_py_aba_us': t3['pin_py_aba_us'],
            'ratio_fjr_kernel_py_over_pin_py': t3['ratio_fjr_kernel_py_over_pin_py'],
            'fjr_wrapper_py_us': t3['fjr_wrapper_py_us'],
            'ratio_fjr_wrapper_py_over_pin_py': t3['ratio_fjr_wrapper_py_over_pin_py'],
        },
    }
