"""``fjr tune``: the gains of a controller by global optimisation over offline runs.

The gains shared by every joint's controller (voltage law: kp, kd, ki, β; cascade: kp, kd,
ki of the position loop; composite: also kf) are searched with
:func:`scipy.optimize.differential_evolution` within stated bounds. A candidate is one
lockstep run of the scenario (the compiled loop, no bag), scored by the worst joint's
``--objective`` metric plus ``--penalty-weight`` × the worst joint's chatter when
``--penalty chatter``; a run that fails scores :data:`FAILED_SCORE`. Each generation's
candidates run in parallel through the same engines as ``fjr sweep``: a local process pool
or a Dask cluster (``updating='deferred'``, so the population is evaluated as one batch).

Writes ``DIR/tuned.yaml`` (the whole scenario as a params file, the tuned gains in every
controller node: ``fjr simulate DIR/tuned.yaml`` and ``fjr run DIR/tuned.yaml`` run it),
``DIR/history.csv`` (the best score per generation), ``DIR/convergence.png`` and
``DIR/tune.json`` (bounds, the start and the best score, the gains).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
from dataclasses import dataclass
import json
import math
import multiprocessing
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from fjr_bringup.errors import FjrError

#: Score of a candidate whose run failed (diverged, non-finite law output).
FAILED_SCORE = 1e3
OBJECTIVES = ('rms_error', 'max_error')
_METRIC = {'rms_error': 'rms_error_rad', 'max_error': 'max_abs_error_rad'}

#: Tuned parameters and their search bounds, per controller: (ROS name, low, high).
SEARCH: dict[str, list[tuple[str, float, float]]] = {
    'voltage': [('kp', 50.0, 3000.0), ('kd', 0.0, 60.0), ('ki', 0.0, 2000.0),
                ('beta', 0.1, 20.0)],
    'cascade': [('cascade.kp_a_per_rad', 0.0, 200.0), ('cascade.kd_a_s_per_rad', 0.0, 20.0),
                ('cascade.ki_a_per_rad_s', 0.0, 500.0)],
    'composite': [('cascade.kp_a_per_rad', 0.0, 200.0), ('cascade.kd_a_s_per_rad', 0.0, 20.0),
                  ('cascade.ki_a_per_rad_s', 0.0, 500.0),
                  ('cascade.kf_a_s_per_rad', 0.0, 50.0)],
}


@dataclass(frozen=True)
class Problem:
    """What one candidate evaluation needs (picklable: it travels to the workers)."""

    scenario: str
    sets: tuple[str, ...]
    duration: float | None
    controller: str
    names: tuple[str, ...]
    objective: str
    penalty_weight: float
    robot: str | None = None

    def sets_for(self, x: Sequence[float]) -> list[str]:
        """The ``--set`` items of candidate ``x`` (every joint's controller)."""
        return [*self.sets, f'controller={self.controller}',
                *(f'{n}={float(v)!r}' for n, v in zip(self.names, x))]


def score(problem: Problem, x: Sequence[float]) -> float:
    """The objective of one candidate (runs it: compiled loop, no bag)."""
    from fjr_bringup.fastsim import FailedRun, run_lockstep
    from fjr_bringup.metrics import run_metrics
    from fjr_bringup.scenario import load_scenario
    from fjr_bringup.simulate import loop_settings, run_info, steps_for

    try:
        sc = load_scenario(problem.scenario, problem.sets_for(x), problem.robot)
        duration = sc.duration if problem.duration is None else problem.duration
        arrays = run_lockstep(sc, steps_for(duration, sc.control_period))
        run = arrays.to_run(run_info(sc, 'offline', duration), Path('-'), loop_settings(sc)[1])
        m = run_metrics(run)
    except FailedRun:
        return FAILED_SCORE
    joints = m['joints'].values()
    value = max(j[_METRIC[problem.objective]] for j in joints)
    if problem.penalty_weight:
        chatter = [j['chattering_steps_per_s'] for j in joints]
        value += problem.penalty_weight * max(c for c in chatter if math.isfinite(c)) \
            if any(math.isfinite(c) for c in chatter) else 0.0
    return float(value) if math.isfinite(value) else FAILED_SCORE


class _Mapper:
    """A map-like callable for differential_evolution's ``workers`` (pool or Dask)."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        self.client = None
        self.pool = None
        if scheduler:
            from dask.distributed import Client
            try:
                self.client = Client(scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise FjrError(f'--scheduler {scheduler}: cannot connect ({exc})') from exc
        elif workers > 1:
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context('fork' if 'fork' in methods else 'spawn')
            self.pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)

    def __call__(self, func: Callable[[Any], float], xs: Iterable[Any]) -> list[float]:
        items = list(xs)
        if self.client is not None:
            return self.client.gather(self.client.map(func, items, pure=False))
        if self.pool is not None:
            return list(self.pool.map(func, items))
        return [func(x) for x in items]

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self.pool is not None:
            self.pool.shutdown()


class _Objective:
    """Picklable objective of x for scipy (wraps :func:`score`)."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem

    def __call__(self, x: np.ndarray) -> float:
        return score(self.problem, x)


def tune(scenario: str, out_dir: Path, *, robot: str | None = None, sets: Sequence[str] = (),
         controller: str = 'voltage',
         duration: float | None = None, objective: str = 'rms_error',
         penalty: str | None = None, penalty_weight: float = 1e-3, maxiter: int = 20,
         popsize: int = 10, seed: int = 0, workers: int | None = None,
         scheduler: str | None = None, progress: Callable[[str], None] | None = None
         ) -> dict[str, Any]:
    """Tune a controller's shared gains on a scenario; the summary written to ``tune.json``.

    Raises
    ------
    FjrError
        On a bad objective, penalty or controller, or an ``out_dir`` that is not empty.
    """
    from scipy.optimize import differential_evolution

    from fjr_bringup.scenario import load_scenario, write_params_file

    if objective not in OBJECTIVES:
        raise FjrError(f"--objective: must be one of {', '.join(OBJECTIVES)}")
    if penalty not in (None, 'chatter'):
        raise FjrError('--penalty: only chatter is known')
    if controller not in SEARCH:
        raise FjrError(f"--controller: must be one of {', '.join(SEARCH)}")
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FjrError(f'{out_dir} exists and is not empty; choose a new --out')
    out_dir.mkdir(parents=True, exist_ok=True)
    base = load_scenario(scenario, [*sets, f'controller={controller}'], robot)
    names = tuple(n for n, _, _ in SEARCH[controller])
    bounds = [(lo, hi) for _, lo, hi in SEARCH[controller]]
    problem = Problem(scenario, tuple(sets), duration, controller, names, objective,
                      penalty_weight if penalty == 'chatter' else 0.0, robot)
    joint0 = base.controller_params(base.joint_names[0])
    start = [float(joint0[n]) for n in names]
    start_score = score(problem, start)
    history: list[tuple[int, float, float]] = []
    t0 = time.perf_counter()

    def callback(intermediate_result: Any) -> None:
        history.append((len(history) + 1, float(intermediate_result.fun),
                        time.perf_counter() - t0))
        if progress is not None:
            progress(f'tune: generation {len(history)}/{maxiter}: best '
                     f'{intermediate_result.fun:.6g} ({time.perf_counter() - t0:.0f} s)')

    mapper = _Mapper(max(1, workers or os.cpu_count() or 1), scheduler)
    try:
        res = differential_evolution(
            _Objective(problem), bounds, maxiter=maxiter, popsize=popsize, seed=seed,
            polish=False, updating='deferred', workers=mapper, callback=callback,
            x0=np.clip(start, [b[0] for b in bounds], [b[1] for b in bounds]), tol=1e-6)
    finally:
        mapper.close()
    best = {n: float(v) for n, v in zip(names, res.x)}
    tuned = base.with_sets([f'{n}={v!r}' for n, v in best.items()])
    write_params_file(tuned.node_params_for_graph(), out_dir / 'tuned.yaml')
    with (out_dir / 'history.csv').open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['generation', 'best_score', 'wall_s'])
        w.writerows(history)
    summary = {'scenario': scenario, 'controller': controller, 'objective': objective,
               'penalty_weight': problem.penalty_weight, 'duration_s': duration,
               'bounds': {n: [lo, hi] for n, lo, hi in SEARCH[controller]},
               'start': dict(zip(names, start)), 'start_score': start_score,
               'best': best, 'best_score': float(res.fun), 'evaluations': int(res.nfev),
               'generations': len(history), 'wall_s': time.perf_counter() - t0,
               'message': str(res.message)}
    (out_dir / 'tune.json').write_text(json.dumps(summary, indent=2))
    _convergence_figure(history, start_score, summary, out_dir / 'convergence.png')
    return summary


def _convergence_figure(history: list[tuple[int, float, float]], start: float,
                        summary: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    from fjr_bringup.figures import save_figure

    fig = Figure(figsize=(6.5, 3.4), layout='constrained')
    ax = fig.add_subplot()
    if history:
        gens, best, _ = zip(*history)
        ax.plot(gens, best, marker='o', label='best of the population')
    ax.axhline(start, color='k', ls='--', lw=1, label='the scenario\'s own gains')
    ax.set_xlabel('generation')
    ax.set_ylabel(f'worst-joint {summary["objective"]}'
                  + (' + penalty' if summary['penalty_weight'] else ''))
    ax.set_title(f'fjr tune {summary["scenario"]} --controller {summary["controller"]}',
                 fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def print_progress(line: str) -> None:
    """Progress lines on stderr."""
    print(line, file=sys.stderr, flush=True)
