"""Section ``offline``: wall time of the offline simulator (``fjr_sim.simulate``) for sim1,
split into the plant kernel and everything else, and plant-kernel scaling with joint count.

Figures per run length L (simulated seconds):

* ``loop_wall_s``: ``SimResult.wall_s`` = the simulate loop (plant, laws, trajectory, message
  building, bag writing) — what `fjr simulate` reports and what the target is about.
* ``total_wall_s``: the whole ``simulate()`` call, i.e. also reading the bag back for metrics.
* ``plant_kernel_s``: a bare loop of ``PlantKernel.step`` for the same number of steps.
* ``plant_core_s``: the same with ``PlantCore.advance`` (what the simulator calls).

``per_step_breakdown_us`` times each ingredient of one simulator step in isolation, so the
non-kernel remainder can be attributed.
"""

from __future__ import annotations

from pathlib import Path
import tempfile
import time
from typing import Any

from numba import njit
import numpy as np

from bench.arms import plant_params
from bench.common import best_of, log, ratio, rnd
from fjr_jit.jit import resolve
from fjr_plant.core import PlantCore
from fjr_plant.model import PlantKernel, pack_plant, rk4_period_kernel
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

resolve(globals())  # the plant's lazy kernels: real dispatchers for the loop below


@njit(cache=True, error_model='numpy')
def _rk4_loop(P, gz, x, v, eps, nsub, steps, out):  # noqa: ANN001 - numba
    """``steps`` RK4 periods inside numba (no Python dispatch): the compute floor."""
    tmp = x.copy()
    for _ in range(steps):
        rk4_period_kernel(P, gz, tmp, v, 0.0, eps, nsub, False, out)
        tmp[:] = out
    return tmp


def _state(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A state near sim1's operating point (springs loaded, motors turning) and voltages."""
    x = np.zeros(5 * n)
    x[:n] = 0.3
    x[n : 2 * n] = 0.2
    x[2 * n : 3 * n] = 30.0
    x[3 * n : 4 * n] = 20.0
    x[4 * n :] = 2.0
    return x, np.full(n, 6.0)


def kernel_loop_s(params: Any, steps: int, eps: float, repeat: int = 3) -> dict[str, float]:
    """Wall time [s] of ``steps`` control periods: njit floor, PlantKernel.step, PlantCore."""
    kern = PlantKernel(params)
    x, v = _state(params.n)
    out = np.empty_like(x)
    kern.step(x, v, 0.0, eps, out=out)
    P = pack_plant(params)
    nsub = kern.substeps(eps)
    _rk4_loop(P, float(params.arm.gravity), x, v, eps, nsub, 2, out)

    def bare() -> None:
        for _ in range(steps):
            kern.step(x, v, 0.0, eps, out=out)

    def core() -> None:
        c = PlantCore(params, eps, x0=x)
        for _ in range(steps):
            c.advance(v)
            c.x = x  # keep the operating point

    return {
        'njit_floor_s': best_of(
            lambda: _rk4_loop(P, float(params.arm.gravity), x, v, eps, nsub, steps, out), repeat
        ),
        'plant_kernel_s': best_of(bare, repeat),
        'plant_core_s': best_of(core, repeat),
    }


def per_step_breakdown(scenario: Any, steps: int) -> dict[str, float]:
    """Microseconds per simulator step of each ingredient, timed in isolation."""
    from fjr_bag.bag_write import BagWriter
    from fjr_controller.law import VoltageLaw
    from fjr_controller.trajectory import evaluate
    from fjr_msgs_py.cdr import ContractEncoder, encode_clock
    from fjr_msgs_py.contract import (
        CLOCK,
        CONTROLLER_STATE_FIELDS,
        JOINT_STATES,
        MOTOR_CURRENTS,
        MOTOR_STATES,
        REFERENCE,
        command_topic,
        controller_state_topic,
    )

    eps = scenario.control_period
    names = scenario.joint_names
    params = scenario.plant_params()
    core = PlantCore(params, eps)
    x, v = _state(params.n)
    core.x = x.copy()
    laws = [VoltageLaw(scenario.law_params(j)) for j in names]
    traj = scenario.trajectory_params()
    s = core.sample()
    thd, thdd = evaluate(traj, 0.1)
    out = laws[0].step(
        theta_d=0.1,
        theta_d_dot=0.1,
        theta=0.0,
        theta_dot=0.0,
        theta_m=0.0,
        theta_m_dot=0.0,
        i_a=0.0,
        dt=eps,
    )

    def f_advance() -> None:
        for _ in range(steps):
            core.advance(v)
            core.x = x

    def f_sample() -> None:
        for _ in range(steps):
            core.sample()

    def f_traj() -> None:
        for k in range(steps):
            evaluate(traj, k * eps)

    def f_laws() -> None:
        for _ in range(steps):
            for j, law in enumerate(laws):
                law.step(
                    theta_d=float(thd[j]),
                    theta_d_dot=float(thdd[j]),
                    theta=float(s.theta[j]),
                    theta_dot=float(s.theta_dot[j]),
                    theta_m=float(s.theta_m[j]),
                    theta_m_dot=float(s.theta_m_dot[j]),
                    i_a=float(s.current[j]),
                    dt=eps,
                )

    enc = ContractEncoder(names, [f for f, _ in CONTROLLER_STATE_FIELDS])

    def encode(stamp: int) -> list[tuple[str, bytes]]:
        """The 11 messages of one step, as the simulator and the nodes encode them."""
        msgs = [(CLOCK, encode_clock(stamp))]
        msgs += list(zip((JOINT_STATES, MOTOR_STATES, MOTOR_CURRENTS), enc.plant(stamp, s)))
        msgs.append((REFERENCE, enc.reference(stamp, thd.tolist(), thdd.tolist())))
        for j in names:
            msgs.append((command_topic(j), enc.command(j, stamp, out.v)))
            msgs.append((controller_state_topic(j), enc.controller_state(j, stamp, out)))
        return msgs

    def f_encode() -> None:
        for k in range(steps):
            encode(k)

    raw = encode(0)

    with tempfile.TemporaryDirectory() as tmp:
        with BagWriter(Path(tmp) / 'bag', names) as bag:

            def f_write() -> None:
                for k in range(steps):
                    for t, data in raw:
                        bag.write_raw(t, k, data)

            write_s = best_of(f_write, 2)
    us = 1e6 / steps
    res = {
        'plant_core_advance': best_of(f_advance, 2) * us,
        'plant_sample': best_of(f_sample, 2) * us,
        'trajectory_evaluate': best_of(f_traj, 2) * us,
        'voltage_laws_x3': best_of(f_laws, 2) * us,
        'encode_11_messages_cdr': best_of(f_encode, 2) * us,
        'bag_write_11_messages': write_s * us,
    }
    res['sum'] = sum(res.values())
    return {k: rnd(v) for k, v in res.items()}


def run(quick: bool) -> dict[str, Any]:
    """The ``offline`` section."""
    scenario = load_scenario('sim1')
    eps = scenario.control_period
    lengths = (0.5, 1.0) if quick else (5.0, 10.0, 20.0)
    runs = []
    with tempfile.TemporaryDirectory(prefix='fjr-bench-offline-') as tmp:
        for L in lengths:
            log(f'offline: simulate sim1 for {L:g} s')
            t0 = time.perf_counter()
            res = simulate(scenario, Path(tmp) / f'run_{L:g}', L)
            total = time.perf_counter() - t0
            steps = round(L / eps)
            k = kernel_loop_s(scenario.plant_params(), steps, eps, repeat=1 if L >= 10 else 2)
            runs.append(
                {
                    'sim_s': L,
                    'steps': steps,
                    'loop_wall_s': rnd(res.wall_s),
                    'total_wall_s': rnd(total),
                    'loop_wall_per_sim_s': rnd(res.wall_s / L),
                    'total_wall_per_sim_s': rnd(total / L),
                    'plant_kernel_s': rnd(k['plant_kernel_s']),
                    'plant_core_s': rnd(k['plant_core_s']),
                    'njit_floor_s': rnd(k['njit_floor_s']),
                    'plant_kernel_share_of_loop': ratio(k['plant_kernel_s'], res.wall_s),
                    'non_kernel_s': rnd(res.wall_s - k['plant_kernel_s']),
                    'metrics_readback_s': rnd(total - res.wall_s),
                }
            )
    log('offline: per-step breakdown')
    breakdown = per_step_breakdown(scenario, 1000 if quick else 3000)
    scaling = {}
    for n in (3, 6, 7):
        log(f'offline: plant kernel scaling, {n} joints')
        params = plant_params(n)
        steps = 1000 if quick else 5000
        k = kernel_loop_s(params, steps, eps)
        scaling[f'{n}_joints'] = {
            'plant_kernel_us_per_step': rnd(k['plant_kernel_s'] / steps * 1e6),
            'njit_floor_us_per_step': rnd(k['njit_floor_s'] / steps * 1e6),
            'plant_core_us_per_step': rnd(k['plant_core_s'] / steps * 1e6),
            'plant_kernel_wall_per_20_sim_s': rnd(k['plant_kernel_s'] / steps * 20 / eps),
        }
    base = scaling['3_joints']['plant_kernel_us_per_step']
    for row in scaling.values():
        row['ratio_to_3_joints'] = ratio(row['plant_kernel_us_per_step'], base)
    last = runs[-1]
    return {
        'what': 'offline simulator sim1 (fjr_sim.simulate.simulate): wall seconds per '
        'simulated second; plant kernel alone (bare PlantKernel.step loop) vs total',
        'runs': runs,
        'per_step_breakdown_us': breakdown,
        'per_step_breakdown_note': 'each ingredient timed alone in a loop; the simulator loop '
        'per step is loop_wall_s / steps',
        'loop_us_per_step': rnd(last['loop_wall_s'] / last['steps'] * 1e6),
        'joint_scaling_plant_kernel': scaling,
        'projected_20_s_loop_wall_s': rnd(last['loop_wall_per_sim_s'] * 20.0),
        'projected_from_sim_s': last['sim_s'],
    }
