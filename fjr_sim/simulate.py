"""Offline simulator: plant, one voltage law per joint and the trajectory in one process.

It runs the very objects the nodes run (``PlantCore``, ``VoltageLaw``, ``trajectory.evaluate``
and the contract's message builders), in the order the lockstep graph runs them, and records
the same topics with the same stamps into a rosbag2 bag.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import shutil
import sys
import time
from typing import TYPE_CHECKING, Any, Callable, TextIO

from fjr_controller.trajectory import window_points, window_steps
from fjr_manager.controllers import LawController, SharedReference
from fjr_manager.loop import ControlLoop
from fjr_msgs_py.cdr import ContractEncoder
from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS, REFERENCE
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.loop_record import StepRecord
from fjr_msgs_py.reference import ReferenceTrack, encode_window, grid_window
from fjr_sim.errors import ScenarioError
from fjr_sim.latency import LatencyModel
from fjr_sim.metrics import run_metrics
from fjr_sim.scenario import Scenario, write_params_file

if TYPE_CHECKING:
    from fjr_bag.bag_read import Run

ProgressFn = Callable[[int, int, float], None]


def run_info(
    scenario: Scenario, mode: str, duration: float, latency: 'LatencyModel | None' = None
) -> dict[str, Any]:
    """The run description recorded on ``/fjr/run_info`` (what reports need besides data)."""
    names = scenario.joint_names
    plant = scenario.plant_params()
    info = {
        'scenario': scenario.name,
        'mode': mode,
        'joint_names': list(names),
        'control_period_s': scenario.control_period,
        'duration_s': duration,
        'controller': {j: scenario.controller_name(j) for j in names},
        'u_max_v': {j: scenario.law_params(j).u_max for j in names},
        'kb_hat_v_s_per_rad': {j: scenario.law_params(j).kb_hat for j in names},
        'kb_v_s_per_rad': dict(zip(names, plant.motor.kb.tolist())),
        'km_nm_per_a': plant.motor.km.tolist(),
        'disturbance_amplitude_v': plant.disturbance.amplitude,
        'params': scenario.node_params_for_graph(),
    }
    if scenario.overrides:
        info['overrides'] = list(scenario.overrides)
    if latency is not None:
        info['latency'] = latency.as_dict()
    return info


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
    bag: Path | None
    metrics: dict[str, Any]
    wall_s: float
    #: The run's arrays (what reading its bag or record back gives).
    run: Run | None = None


def loop_settings(scenario: Scenario) -> tuple[int, list[int]]:
    """The trajectory's window W [periods] and each controller's controller-state every-n."""
    W = window_steps(scenario.trajectory_node().window_s, scenario.control_period)
    every = [scenario.controller_node(j).controller_state_every_n for j in scenario.joint_names]
    return W, every


def simulate_to_bag(
    scenario: Scenario,
    bag_path: Path,
    duration: float | None = None,
    progress: ProgressFn | None = None,
    latency: LatencyModel | None = None,
    before_step: Callable[[int, list[Any]], None] | None = None,
) -> float:
    """Run one scenario offline, step by step, and record it; returns the loop's wall time [s].

    This is the general loop (any latency model, a per-step hook); :func:`simulate` runs a
    plain lockstep run through the compiled loop of :mod:`fjr_sim.fastsim` instead,
    which writes the same bag byte for byte.

    Each step is the control loop's (:class:`fjr_manager.loop.ControlLoop`, the controller
    manager's): the ``fjr/SimPlant`` hardware's sample, each joint's law on that sample and
    the reference sampled at its stamp, the write. Around it, as the lockstep graph does:
    the trajectory's windows (published when the run enters the previous one), the sample,
    the commands and the controller states every n-th step go into the bag. With
    ``latency`` the commands take effect part-way through the period instead
    (:class:`LatencyModel`). ``before_step(k, laws)`` is called before the laws answer
    sample k (e.g. to replay a live gain change: assign ``laws[j].params``).
    """
    eps = scenario.control_period
    duration = scenario.duration if duration is None else float(duration)
    n_steps = steps_for(duration, eps)
    names = scenario.joint_names
    plant_params = scenario.plant_params()
    traj = scenario.trajectory_params()
    W, every = loop_settings(scenario)
    pns = period_ns(eps)
    enc = ContractEncoder(names, [f for f, _ in CONTROLLER_STATE_FIELDS])
    track = ReferenceTrack(names)
    shared = SharedReference(track)
    from fjr_plant.hardware import SimPlant  # the model's kernels: imported when run

    if latency is None:
        hardware: SimPlant = SimPlant.from_params(plant_params, eps)
        controllers = [LawController(scenario.law(j), shared, i) for i, j in enumerate(names)]
    else:
        from fjr_sim.latency_emulation import DelayedSimPlant, EmulatedController, Emulation

        emu = Emulation(latency, len(names))
        hardware = DelayedSimPlant(plant_params, eps, emu)
        controllers = [
            EmulatedController(scenario.law(j), shared, i, emu) for i, j in enumerate(names)
        ]
    loop = ControlLoop(
        hardware, controllers, period_ns=pns, eps=eps, hold_unanswered=latency is not None
    )
    laws = [c.law for c in controllers]
    next_window = 0

    def window(j: int) -> bytes:
        pos, vel = window_points(traj, j * W, W + 1, eps)
        win = grid_window(0, names, j * W, pns, pos, vel)
        track.add(win)
        return encode_window(win)

    t0 = time.perf_counter()
    from fjr_bag.bag_write import BagExtras, BagWriter, write_loop_block

    extras = BagExtras(plant_params, pns)
    record = StepRecord(len(names))
    with BagWriter(bag_path, names) as bag:

        def flush() -> None:
            block = record.take()
            if block is not None:
                write_loop_block(bag, enc, block, extras)

        bag.write_run_info(0, run_info(scenario, 'offline', duration, latency))
        extras.write_description(bag)
        try:  # what was stepped goes into the bag, also when a step raises
            for k in range(n_steps + 1):
                stamp = k * pns
                while next_window <= k // W + 1:  # as the trajectory node does on /clock
                    flush()
                    bag.write_step(0, ((REFERENCE, window(next_window)),))
                    next_window += 1
                s = loop.read(stamp)
                if k and progress is not None:
                    progress(k, n_steps, time.perf_counter() - t0)
                if before_step is not None:
                    before_step(k, laws)
                if not loop.update():
                    raise ScenarioError(f'no reference at step {k}')
                answered = loop.write(stamp).answered
                record.add(
                    k,
                    s,
                    [c.last.v if a else 0.0 for c, a in zip(controllers, answered)],
                    answered,
                    [
                        c.last if a and every[j] and k % every[j] == 0 else None
                        for j, (c, a) in enumerate(zip(controllers, answered))
                    ],
                )
                if record.full:
                    flush()
        finally:
            flush()
    return time.perf_counter() - t0


def progress_printer(label: str, stream: TextIO = sys.stderr, every_s: float = 1.0) -> ProgressFn:
    """A progress callback printing one updating line at most every ``every_s`` wall seconds."""
    state = {'next': every_s}

    def show(k: int, n: int, wall: float) -> None:
        if wall >= state['next'] or k == n:
            state['next'] = wall + every_s
            tty = stream.isatty()
            end = '\n' if (k == n or not tty) else ''
            stream.write(
                f'{chr(13) if tty else ""}{label}: step {k}/{n} '
                f'({100.0 * k / n:5.1f} %), {wall:6.1f} s wall{end}'
            )
            stream.flush()

    return show


def simulate(
    scenario: Scenario,
    out_dir: Path,
    duration: float | None = None,
    progress: ProgressFn | None = None,
    latency: LatencyModel | None = None,
    *,
    bag: bool = True,
) -> SimResult:
    """Simulate one scenario into ``out_dir``.

    Writes ``params.yaml``, ``metrics.json`` and either the bag (``bag/``) or, with
    ``bag=False``, the compact ``record.npz`` (:meth:`~fjr_sim.fastsim.SimArrays.save_npz`).
    A lockstep run goes through the compiled loop and its metrics come from the arrays it
    holds (the bag is not read back); with ``latency`` the step-by-step loop runs and the
    metrics are read from its bag.

    Raises
    ------
    PlantDivergedError, NonFiniteOutputError
        When the run fails; what was run up to the failure is written first.
    """
    from fjr_sim.fastsim import FailedRun, run_lockstep, save_record, write_bag

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_params_file(scenario.node_params_for_graph(), out_dir / 'params.yaml')
    bag_path = out_dir / 'bag'
    duration = scenario.duration if duration is None else float(duration)
    t0 = time.perf_counter()
    if latency is not None:
        simulate_to_bag(scenario, bag_path, duration, progress, latency)
        from fjr_bag.bag_read import read_run

        run = read_run(bag_path)
        if not bag:
            save_record(run, out_dir / 'record.npz')
            shutil.rmtree(bag_path)
    else:
        W, every = loop_settings(scenario)
        info = run_info(scenario, 'offline', duration)
        error: Exception | None = None
        try:
            arrays = run_lockstep(scenario, steps_for(duration, scenario.control_period), progress)
        except FailedRun as failed:
            arrays, error = failed.arrays, failed.error
        run = arrays.to_run(info, bag_path, every)
        if bag:
            from fjr_bag.bag_write import BagWriter

            with BagWriter(bag_path, scenario.joint_names) as writer:
                write_bag(arrays, writer, scenario, info, W, every)
        else:
            save_record(run, out_dir / 'record.npz')
        if error is not None:
            raise error
    wall = time.perf_counter() - t0
    metrics = run_metrics(run)
    metrics['wall_s'] = wall
    (out_dir / 'metrics.json').write_text(json.dumps(metrics, indent=2, sort_keys=True))
    return SimResult(out_dir, bag_path if bag else None, metrics, wall, run)


def sweep_runs(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """``(sub-directory, scenario)`` per value of a declared sweep, or one run ``('', s)``."""
    sweep = scenario.sweep()
    if sweep is None:
        return [('', scenario)]
    name, values = sweep
    return [(f'{name}_{v}', scenario.with_sets([f'{name}={v}'])) for v in values]
