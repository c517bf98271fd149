"""Offline simulator: plant, one voltage law per joint and the trajectory in one process.

It runs the very objects the nodes run (``PlantCore``, ``VoltageLaw``, ``trajectory.evaluate``
and the contract's message builders), in the order the lockstep graph runs them, and records
the same topics with the same stamps into a rosbag2 bag.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import sys
import time
from typing import Any, Callable, TextIO

from fjr_bringup.bag import BagWriter, read_run
from fjr_bringup.errors import ScenarioError
from fjr_bringup.metrics import run_metrics
from fjr_bringup.scenario import Scenario, write_params_file
from fjr_controller.law import VoltageLaw
from fjr_controller.trajectory import evaluate
from fjr_msgs_py.cdr import ContractEncoder, encode_clock
from fjr_msgs_py.contract import (CLOCK, CONTROLLER_STATE_FIELDS, JOINT_STATES, MOTOR_CURRENTS,
                                  MOTOR_STATES, REFERENCE, command_topic,
                                  controller_state_topic)
from fjr_msgs_py.convert import period_ns
from fjr_plant.core import PlantCore

ProgressFn = Callable[[int, int, float], None]


def run_info(scenario: Scenario, mode: str, duration: float) -> dict[str, Any]:
    """The run description recorded on ``/fjr/run_info`` (what reports need besides data)."""
    names = scenario.joint_names
    plant = scenario.plant_params()
    return {
        'scenario': scenario.name,
        'mode': mode,
        'joint_names': list(names),
        'control_period_s': scenario.control_period,
        'duration_s': duration,
        'u_max_v': {j: scenario.law_params(j).u_max for j in names},
        'kb_hat_v_s_per_rad': {j: scenario.law_params(j).kb_hat for j in names},
        'kb_v_s_per_rad': dict(zip(names, plant.motor.kb.tolist())),
        'disturbance_amplitude_v': plant.disturbance.amplitude,
        'params': scenario.node_params_for_graph(),
    }


def steps_for(duration: float, eps: float) -> int:
    """Number of control periods N in a run of ``duration`` [s] (the run ends at t_N)."""
    n = round(duration / eps)
    if n < 1:
        raise ScenarioError(f'duration {duration} s is shorter than one control period {eps} s')
    return n


@dataclass(frozen=True)
class SimResult:
    """Where a run went and what it measured."""

    out_dir: Path
    bag: Path
    metrics: dict[str, Any]
    wall_s: float


def simulate_to_bag(scenario: Scenario, bag_path: Path, duration: float | None = None,
                    progress: ProgressFn | None = None) -> float:
    """Run one scenario offline and record it; returns the wall time [s] of the loop."""
    eps = scenario.control_period
    duration = scenario.duration if duration is None else float(duration)
    n_steps = steps_for(duration, eps)
    names = scenario.joint_names
    plant = PlantCore(scenario.plant_params(), eps)
    laws = [VoltageLaw(scenario.law_params(j)) for j in names]
    traj = scenario.trajectory_params()
    pns = period_ns(eps)
    enc = ContractEncoder(names, [f for f, _ in CONTROLLER_STATE_FIELDS])
    cmd_topics = [command_topic(j) for j in names]
    cs_topics = [controller_state_topic(j) for j in names]
    t0 = time.perf_counter()
    with BagWriter(bag_path, names) as bag:
        bag.write_run_info(0, run_info(scenario, 'offline', duration))
        for k in range(n_steps + 1):
            stamp = k * pns
            s = plant.sample()
            js, ms, cur = enc.plant(stamp, s)
            thd, thdd = evaluate(traj, k * eps)
            msgs = [(CLOCK, encode_clock(stamp)), (JOINT_STATES, js), (MOTOR_STATES, ms),
                    (MOTOR_CURRENTS, cur),
                    (REFERENCE, enc.reference(stamp, thd.tolist(), thdd.tolist()))]
            th, thdot, thm = s.theta.tolist(), s.theta_dot.tolist(), s.theta_m.tolist()
            thmd, ia, ref, refd = (s.theta_m_dot.tolist(), s.current.tolist(), thd.tolist(),
                                   thdd.tolist())
            v = []
            for j, law in enumerate(laws):
                out = law.step(ref[j], refd[j], th[j], thdot[j], thm[j], thmd[j], ia[j], eps)
                msgs.append((cmd_topics[j], enc.command(names[j], stamp, out.v)))
                msgs.append((cs_topics[j], enc.controller_state(names[j], stamp, out)))
                v.append(out.v)
            bag.write_step(stamp, msgs)
            if k == n_steps:
                break
            plant.advance(v)
            if progress is not None:
                progress(k + 1, n_steps, time.perf_counter() - t0)
    return time.perf_counter() - t0


def progress_printer(label: str, stream: TextIO = sys.stderr,
                     every_s: float = 1.0) -> ProgressFn:
    """A progress callback printing one updating line at most every ``every_s`` wall seconds."""
    state = {'next': every_s}

    def show(k: int, n: int, wall: float) -> None:
        if wall >= state['next'] or k == n:
            state['next'] = wall + every_s
            tty = stream.isatty()
            end = '\n' if (k == n or not tty) else ''
            stream.write(f'{chr(13) if tty else ""}{label}: step {k}/{n} '
                         f'({100.0 * k / n:5.1f} %), {wall:6.1f} s wall{end}')
            stream.flush()
    return show


def simulate(scenario: Scenario, out_dir: Path, duration: float | None = None,
             progress: ProgressFn | None = None) -> SimResult:
    """Simulate one scenario into ``out_dir`` (``bag/``, ``metrics.json``, ``params.yaml``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_params_file(scenario.node_params_for_graph(), out_dir / 'params.yaml')
    bag = out_dir / 'bag'
    wall = simulate_to_bag(scenario, bag, duration, progress)
    metrics = run_metrics(read_run(bag))
    metrics['wall_s'] = wall
    (out_dir / 'metrics.json').write_text(json.dumps(metrics, indent=2, sort_keys=True))
    return SimResult(out_dir, bag, metrics, wall)


def sweep_runs(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """``(sub-directory, scenario)`` per value of a declared sweep, or one run ``('', s)``."""
    sweep = scenario.sweep()
    if sweep is None:
        return [('', scenario)]
    name, values = sweep
    return [(f'{name}_{v}', scenario.with_sets([f'{name}={v}'])) for v in values]
