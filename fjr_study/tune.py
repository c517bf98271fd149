"""``fjr tune``: a controller's gains by global optimisation over offline runs, on Optuna.

What is searched
    Any numeric controller parameter, by its ParamSpec name (``--search kp=100:3000``,
    ``--search ki=1:2000:log``; checked against the spec's range), shared by every joint's
    controller; the default bounds per law are :data:`SEARCH`. The scenario (its sensor model
    included), ``--set`` overrides and an emulated latency (``--latency``/``--jitter``/``--drop``
    as ``fjr simulate`` takes them) define every run.

A trial
    One run of the scenario (the compiled lockstep loop, no bag; with a latency, the
    step-by-step loop), scored by the worst joint's ``--objective`` plus ``--penalty-weight`` ×
    the worst joint's chatter with ``--penalty chatter``. The score of the run so far is
    reported every ``report_every_s`` simulated seconds as a lower bound of the final score
    (:func:`score_bound`), so a trial is pruned as soon as it cannot end better than the
    median (``--pruner median``) or the best (``--pruner best``) of the finished trials of
    the batches before; a trial whose chatter passes ``--max-chatter`` stops there, and one
    whose plant diverges scores :data:`FAILED_SCORE`.

Samplers
    ``tpe`` (default), ``cmaes``, ``random``, ``qmc`` (Optuna) and ``de`` (SciPy's
    differential evolution, no pruning). Trials run in batches of ``--batch`` on a local
    process pool or a Dask cluster; an Optuna batch is proposed from an in-memory copy of the
    finished trials of the batches before it by a sampler seeded with (seed, batch index), so
    the proposals are a function of the seed and the results alone -- the number of workers,
    the order in which trials finish and an interruption do not change them.

Storage and resume
    Every finished trial is added to an Optuna study in ``--storage`` (default an SQLite file
    ``DIR/study.db``) as soon as it finishes: its parameters, score, state (complete, pruned,
    failed), intermediate scores and, as user attributes, its batch and slot, status, the
    worst-joint metrics and its wall time. Started again with the same arguments, ``fjr tune``
    runs only the trials that are missing (a larger ``--trials`` extends the study); DE replays
    its generations from the stored scores. Written at the end (also when interrupted):
    ``DIR/tuned.yaml`` (the whole scenario as a params file with the best gains),
    ``DIR/history.csv`` (one row per trial) and ``DIR/tune.json``; ``fjr tune`` then draws
    ``DIR/convergence.png`` from them (:mod:`fjr_report.tune_report`).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import Any, Callable, Iterable, Iterator, Sequence
import warnings

from fjr_msgs_py.controller_params_gen import ControllerNodeParams
from fjr_msgs_py.errors import FjrError

#: Score of a trial whose run failed (diverged, non-finite law output, chattering for DE).
FAILED_SCORE = 1e3
OBJECTIVES = ('rms_error', 'max_error')
SAMPLERS = ('tpe', 'cmaes', 'random', 'qmc', 'de')
PRUNERS = ('median', 'best', 'none')
STUDY_NAME = 'fjr-tune'
STORAGE_FILE = 'study.db'
#: A best value within this fraction of its range from a bound is reported as on that bound.
ON_BOUND_FRACTION = 0.01
_METRIC = {'rms_error': 'rms_error_rad', 'max_error': 'max_abs_error_rad'}

#: Default search bounds per controller: (ParamSpec name, low, high).
_C = ControllerNodeParams.names()
_CASCADE = [
    (str(_C.cascade.kp_a_per_rad), 0.0, 200.0),
    (str(_C.cascade.kd_a_s_per_rad), 0.0, 20.0),
    (str(_C.cascade.ki_a_per_rad_s), 0.0, 500.0),
]
SEARCH: dict[str, list[tuple[str, float, float]]] = {
    'voltage': [
        (str(_C.kp), 50.0, 3000.0),
        (str(_C.kd), 0.0, 60.0),
        (str(_C.ki), 0.0, 2000.0),
        (str(_C.beta), 0.1, 20.0),
    ],
    'cascade': list(_CASCADE),
    'composite': [*_CASCADE, (str(_C.cascade.kf_a_s_per_rad), 0.0, 50.0)],
}


@dataclass(frozen=True)
class Bound:
    """The search range of one controller parameter (``NAME=LO:HI[:log]``)."""

    name: str
    low: float
    high: float
    log: bool = False

    def text(self) -> str:
        """As ``--search`` takes it."""
        return f'{self.name}={self.low!r}:{self.high!r}' + (':log' if self.log else '')

    def to_unit(self, value: float) -> float:
        """``value`` in the search space (log for ``log``)."""
        return math.log(value) if self.log else value

    def from_unit(self, u: float) -> float:
        """Inverse of :meth:`to_unit`, clipped into the bounds."""
        return min(self.high, max(self.low, math.exp(u) if self.log else u))

    def clip(self, value: float) -> float:
        """``value`` clipped into the bounds."""
        return min(self.high, max(self.low, float(value)))

    def on_bound(self, value: float) -> str | None:
        """``'lower'``/``'upper'`` when ``value`` is within 1 % of the range from a bound."""
        lo, hi, v = self.to_unit(self.low), self.to_unit(self.high), self.to_unit(value)
        tol = ON_BOUND_FRACTION * (hi - lo)
        if v - lo <= tol:
            return 'lower'
        if hi - v <= tol:
            return 'upper'
        return None


def parse_search(item: str) -> Bound:
    """``NAME=LO:HI`` or ``NAME=LO:HI:log``, NAME a numeric controller ParamSpec.

    Raises
    ------
    FjrError
        On bad syntax, an unknown or non-numeric parameter, bounds outside the spec's range,
        ``LO >= HI`` or a log range that does not start above 0.
    """
    from fjr_msgs_py.controller_params import CONTROLLER_SPECS

    name, sep, rhs = item.partition('=')
    parts = rhs.split(':')
    if not sep or not name or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != 'log'):
        raise FjrError(f'--search {item!r}: expected NAME=LO:HI or NAME=LO:HI:log')
    spec = next((s for s in CONTROLLER_SPECS if s.name == name), None)
    if spec is None:
        raise FjrError(f'--search {item!r}: {name!r} is no controller parameter')
    if spec.type != 'double':
        raise FjrError(f'--search {item!r}: {name} is a {spec.type}, not a number to search')
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise FjrError(f'--search {item!r}: bounds must be numbers') from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise FjrError(f'--search {item!r}: need finite LO < HI')
    smin = -math.inf if spec.min is None else spec.min
    smax = math.inf if spec.max is None else spec.max
    if lo < smin or hi > smax:
        raise FjrError(
            f'--search {item!r}: outside the range of {name}, [{spec.min:g}, {spec.max:g}]'
        )
    if len(parts) == 3 and not lo > 0:
        raise FjrError(f'--search {item!r}: a log range needs LO > 0')
    return Bound(name, lo, hi, len(parts) == 3)


def search_space(controller: str, search: Sequence[str] = ()) -> tuple[Bound, ...]:
    """The bounds of a tuning: ``--search`` items, else the controller's :data:`SEARCH`.

    Raises
    ------
    FjrError
        On an unknown controller without ``--search``, a bad item, or a parameter given twice.
    """
    if search:
        bounds = tuple(parse_search(s) for s in search)
    elif controller in SEARCH:
        bounds = tuple(Bound(n, lo, hi) for n, lo, hi in SEARCH[controller])
    else:
        raise FjrError(f'--controller: must be one of {", ".join(SEARCH)}')
    names = [b.name for b in bounds]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise FjrError(f'--search: {", ".join(dupes)} given twice')
    return bounds


@dataclass(frozen=True)
class Problem:
    """What one trial needs (picklable: it travels to the workers)."""

    scenario: str
    sets: tuple[str, ...]
    duration: float | None
    controller: str
    bounds: tuple[Bound, ...]
    objective: str
    penalty_weight: float
    robot: str | None = None
    #: The latency emulator (:class:`~fjr_sim.latency.LatencyModel` fields) or None.
    latency: dict[str, float] | None = None
    report_every_s: float = 1.0
    pruner: str = 'median'
    max_chatter: float | None = None

    @property
    def names(self) -> tuple[str, ...]:
        """The searched parameters."""
        return tuple(b.name for b in self.bounds)

    def sets_for(self, params: dict[str, float]) -> list[str]:
        """The ``--set`` items of a trial (every joint's controller)."""
        return [
            *self.sets,
            f'controller={self.controller}',
            *(f'{n}={float(params[n])!r}' for n in self.names),
        ]


def objective_of(metrics: dict[str, Any], objective: str, penalty_weight: float) -> float:
    """The score of a run's metrics: the worst joint's objective (+ chatter penalty)."""
    joints = metrics['joints'].values()
    value = max(j[_METRIC[objective]] for j in joints)
    if penalty_weight:
        chatter = [c for c in (j['chattering_steps_per_s'] for j in joints) if math.isfinite(c)]
        value += penalty_weight * max(chatter) if chatter else 0.0
    return float(value) if math.isfinite(value) else FAILED_SCORE


def _worst(metrics: dict[str, Any]) -> dict[str, float]:
    """The worst joint's RMS and max error and chatter (what history.csv lists)."""
    joints = list(metrics['joints'].values())

    def worst(key: str) -> float:
        vals = [j[key] for j in joints if math.isfinite(j[key])]
        return max(vals) if vals else math.nan

    return {
        'rms_error_rad': worst('rms_error_rad'),
        'max_abs_error_rad': worst('max_abs_error_rad'),
        'chattering_steps_per_s': worst('chattering_steps_per_s'),
    }


class _Stop(Exception):
    """Raised from the chunk hook: the trial ends here (``status``: pruned, chatter)."""

    def __init__(self, status: str) -> None:
        super().__init__(status)
        self.status = status


#: Finished trials a pruner needs before it prunes.
PRUNER_STARTUP_TRIALS = 5


def prune_threshold(name: str, finals: Sequence[float]) -> float | None:
    """The score above which a trial is stopped (None: none is).

    ``median``: the median of the finished trials' final scores, ``best``: the best of them
    (a trial is stopped only once it cannot become the best); none before
    :data:`PRUNER_STARTUP_TRIALS` trials have finished.
    """
    finals = sorted(f for f in finals if math.isfinite(f))
    if name == 'none' or len(finals) < PRUNER_STARTUP_TRIALS:
        return None
    if name == 'best':
        return finals[0]
    mid = len(finals) // 2
    return finals[mid] if len(finals) % 2 else 0.5 * (finals[mid - 1] + finals[mid])


def score_bound(
    arrays: Any, n_steps: int, objective: str, penalty_weight: float
) -> tuple[float, dict[str, float]]:
    """A lower bound of a run's final score from its first samples (what a trial reports).

    The RMS error of the whole run is at least sqrt(Σ e² so far / (N + 1)), its max |e| at
    least the max so far, its chatter at least the jumps so far over the whole window; so
    the bound grows with every step and ends at the score. A trial whose bound passes the
    pruning threshold cannot end below it.

    Returns
    -------
    (bound, metrics)
        The bound and, per :data:`HISTORY_COLUMNS`, the worst joint's bounds.
    """
    import numpy as np

    from fjr_controller.law import OUTPUT_FIELDS
    from fjr_msgs_py.chatter import CHATTER_FROM_S, CHATTER_JUMP_V
    from fjr_sim.metrics import chatter_span

    n = len(arrays.joint_names)
    e = arrays.theta_d - arrays.x[:, :n]
    rms = np.sqrt(np.sum(e**2, axis=0) / (n_steps + 1))
    mx = np.max(np.abs(e), axis=0)
    t = arrays.stamps_ns / 1e9
    v = arrays.law[:, :, OUTPUT_FIELDS.index('v')]
    jumps = (np.abs(np.diff(v, axis=0)) > CHATTER_JUMP_V) & (t[1:, None] >= CHATTER_FROM_S - 1e-12)
    span = chatter_span(n_steps * arrays.period_ns / 1e9)  # the final run's window
    judged = math.isfinite(span)
    chatter = jumps.sum(axis=0) / span if judged else np.full(n, np.nan)
    err = float(np.max(rms if objective == 'rms_error' else mx))
    worst_chatter = float(np.max(chatter)) if judged else math.nan
    bound = err + (penalty_weight * worst_chatter if penalty_weight and judged else 0.0)
    return bound, {
        'rms_error_rad': float(np.max(rms)),
        'max_abs_error_rad': float(np.max(mx)),
        'chattering_steps_per_s': worst_chatter,
    }


def evaluate(
    problem: Problem, params: dict[str, float], threshold: float | None = None
) -> dict[str, Any]:
    """Run one trial; never raises for a run's failure.

    Parameters
    ----------
    problem : Problem
    params : dict
        The searched parameters' values.
    threshold : float, optional
        Stop the run once the lower bound of its score (:func:`score_bound`, every
        ``report_every_s``) passes this (None: never).

    Returns
    -------
    dict
        ``status`` (ok, diverged, pruned, chatter, error), ``value`` (the score; for a stopped
        trial the bound it was stopped with), ``intermediate`` ({step: bound}), ``metrics``
        (worst joint; bounds for a stopped trial), ``error`` and ``wall_s``.
    """
    from fjr_sim.fastsim import FailedRun, run_lockstep
    from fjr_sim.metrics import run_metrics
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import loop_settings, run_info, steps_for

    t0 = time.perf_counter()
    out: dict[str, Any] = {
        'status': 'ok',
        'value': FAILED_SCORE,
        'intermediate': {},
        'metrics': {},
        'error': '',
    }
    try:
        sc = load_scenario(problem.scenario, problem.sets_for(params), problem.robot)
        duration = sc.duration if problem.duration is None else problem.duration
        if problem.latency is not None:
            metrics = _latency_run(sc, duration, problem.latency)
        else:
            info = run_info(sc, 'offline', duration)
            every = loop_settings(sc)[1]
            n_steps = steps_for(duration, sc.control_period)
            chunk = max(1, round(problem.report_every_s / sc.control_period))

            def on_chunk(arrays: Any) -> None:
                if arrays.x.shape[0] > n_steps:
                    return  # the whole run: its score is the final one
                value, bounds = score_bound(
                    arrays, n_steps, problem.objective, problem.penalty_weight
                )
                out['intermediate'][len(out['intermediate']) + 1] = value
                out['value'], out['metrics'] = value, bounds
                chatter = bounds['chattering_steps_per_s']
                if problem.max_chatter is not None and chatter > problem.max_chatter:
                    raise _Stop('chatter')
                if threshold is not None and value > threshold:
                    raise _Stop('pruned')

            arrays = run_lockstep(sc, n_steps, chunk_steps=chunk, on_chunk=on_chunk)
            metrics = run_metrics(arrays.to_run(info, Path('-'), every))
        out['value'] = objective_of(metrics, problem.objective, problem.penalty_weight)
        out['metrics'] = _worst(metrics)
    except _Stop as stop:
        out['status'] = stop.status
    except FailedRun as failed:
        out.update(status='diverged', value=FAILED_SCORE, error=str(failed.error))
    except Exception as exc:  # noqa: BLE001 - a failed trial is a record, not a failed tuning
        out.update(status='error', value=FAILED_SCORE, error=f'{type(exc).__name__}: {exc}')
    out['wall_s'] = time.perf_counter() - t0
    return out


def _latency_run(sc: Any, duration: float, latency: dict[str, float]) -> dict[str, Any]:
    """Metrics of a run with the latency emulator (step-by-step loop, a temporary bag)."""
    from fjr_sim.fastsim import FailedRun
    from fjr_sim.latency import LatencyModel
    from fjr_sim.simulate import simulate

    with tempfile.TemporaryDirectory(prefix='fjr-tune-') as tmp:
        try:
            res = simulate(sc, Path(tmp), duration, latency=LatencyModel(**latency), bag=False)
        except Exception as exc:
            from fjr_controller.errors import NonFiniteOutputError
            from fjr_robot.errors import PlantDivergedError

            if isinstance(exc, (PlantDivergedError, NonFiniteOutputError)):
                raise FailedRun(None, exc) from exc  # type: ignore[arg-type]
            raise
    return res.metrics


# -- where trials run --------------------------------------------------------------------------


class _Engine:
    """Runs trials: serially, on a local pool (:func:`~fjr_study.pool.worker_pool`) or Dask."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        self.workers, self.scheduler = workers, scheduler
        self.client: Any = None
        self.pool: Any = None
        self._ctx: Any = None

    def __enter__(self) -> '_Engine':
        if self.scheduler:
            from dask.distributed import Client

            try:
                self.client = Client(self.scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise FjrError(f'--scheduler {self.scheduler}: cannot connect ({exc})') from exc
        elif self.workers > 1:
            from fjr_study.pool import worker_pool

            self._ctx = worker_pool(self.workers)
            self.pool = self._ctx.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.client is not None:
            self.client.close()
        if self._ctx is not None:
            self._ctx.__exit__(*exc)

    def run(
        self, problem: Problem, tasks: list[tuple[int, dict[str, float]]], threshold: float | None
    ) -> Iterator[tuple[int, dict[str, Any]]]:
        """``(key, outcome)`` of each ``(key, params)`` task, as they finish."""
        if self.client is not None:
            from dask.distributed import as_completed

            futs = {
                self.client.submit(evaluate, problem, p, threshold, pure=False): k
                for k, p in tasks
            }
            try:
                for fut in as_completed(list(futs)):
                    yield futs[fut], fut.result()
            except BaseException:
                self.client.cancel(list(futs))
                raise
        elif self.pool is not None:
            futs = {self.pool.submit(evaluate, problem, p, threshold): k for k, p in tasks}
            for fut in cf.as_completed(futs):
                yield futs[fut], fut.result()
        else:
            for k, p in tasks:
                yield k, evaluate(problem, p, threshold)


# -- the tuning --------------------------------------------------------------------------------


@dataclass
class _State:
    """What the tuning has: its study, the finished trials, progress reporting."""

    study: Any
    problem: Problem
    sampler: str
    total: int
    progress: Callable[[str], None] | None
    finished: list[Any] = field(default_factory=list)
    ran: int = 0
    t0: float = field(default_factory=time.perf_counter)

    def distributions(self) -> dict[str, Any]:
        import optuna

        return {
            b.name: optuna.distributions.FloatDistribution(b.low, b.high, log=b.log)
            for b in self.problem.bounds
        }

    def record(
        self,
        batch: int,
        slot: int,
        params: dict[str, float],
        out: dict[str, Any],
        system_attrs: dict[str, Any] | None = None,
    ) -> Any:
        """Add one finished trial to the study (and to :attr:`finished`)."""
        import optuna
        from optuna.trial import TrialState

        status = out['status']
        stopped = status in ('pruned', 'chatter')
        score = FAILED_SCORE if stopped and self.sampler == 'de' else out['value']
        state = (
            TrialState.FAIL
            if status == 'error'
            else TrialState.PRUNED
            if status in ('pruned', 'chatter') and self.sampler != 'de'
            else TrialState.COMPLETE
        )
        trial = optuna.trial.create_trial(
            state=state,
            value=score if state == TrialState.COMPLETE else None,
            params=dict(params),
            distributions=self.distributions(),
            intermediate_values={int(k): float(v) for k, v in out['intermediate'].items()},
            system_attrs=system_attrs or {},
            user_attrs={
                'batch': batch,
                'slot': slot,
                'status': status,
                'error': out['error'],
                'wall_s': out['wall_s'],
                'score': score,
                **out['metrics'],
            },
        )
        self.study.add_trial(trial)
        self.finished.append(trial)
        self.ran += 1
        if self.progress is not None:
            best = _best(self.finished)
            self.progress(
                f'tune: {len(self.finished)}/{self.total} trials finished; batch {batch} slot '
                f'{slot}: {status} {out["value"]:.6g}; best '
                f'{"-" if best is None else format(best.value, ".6g")} '
                f'({time.perf_counter() - self.t0:.0f} s)'
            )
        return trial


def _best(trials: Iterable[Any]) -> Any:
    from optuna.trial import TrialState

    done = [t for t in trials if t.state == TrialState.COMPLETE]
    return (
        min(done, key=lambda t: (t.value, t.user_attrs['batch'], t.user_attrs['slot']))
        if done
        else None
    )


def _order(trials: Iterable[Any]) -> list[Any]:
    """Trials in (batch, slot) order: the order of an uninterrupted tuning."""
    return sorted(trials, key=lambda t: (t.user_attrs['batch'], t.user_attrs['slot']))


def _seed(seed: int, batch: int) -> int:
    """The sampler's seed of one batch (a function of the tuning's seed and the batch)."""
    return (seed * 1_000_003 + batch * 7_919) % 2**32


def make_sampler(name: str, seed: int) -> Any:
    """An Optuna sampler by name, seeded (``qmc``: one scrambled sequence, indexed by trial)."""
    import optuna

    s = optuna.samplers
    if name == 'tpe':
        return s.TPESampler(seed=seed, multivariate=True)
    if name == 'cmaes':  # the scenario's gains are its first trial (enqueued)
        return s.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if name == 'random':
        return s.RandomSampler(seed=seed)
    if name == 'qmc':
        warnings.filterwarnings('ignore', category=optuna.exceptions.ExperimentalWarning)
        return s.QMCSampler(
            seed=seed,
            scramble=True,
            warn_asynchronous_seeding=False,
            warn_independent_sampling=False,
        )
    raise FjrError(f'--sampler: must be one of {", ".join(SAMPLERS)}')


def _propose(
    state: _State, batch: int, size: int, start: dict[str, float], seed: int
) -> list[tuple[dict[str, float], dict[str, Any]]]:
    """The ``size`` parameter sets of one batch and the sampler's attributes of each."""
    import optuna

    history = _order(t for t in state.finished if t.user_attrs['batch'] < batch)
    sampler_seed = seed if state.sampler == 'qmc' else _seed(seed, batch)
    mem = optuna.create_study(
        direction='minimize', sampler=make_sampler(state.sampler, sampler_seed)
    )
    mem.add_trials(history)
    if batch == 0:
        mem.enqueue_trial(start)
    out = []
    dists = state.distributions()
    for _ in range(size):
        trial = mem.ask(dists)
        out.append((dict(trial.params), trial.number))
    frozen = {t.number: t for t in mem.get_trials(deepcopy=False)}
    return [(p, dict(frozen[n].system_attrs)) for p, n in out]


def _run_optuna(
    state: _State, engine: _Engine, batch_size: int, start: dict[str, float], seed: int
) -> None:
    problem = state.problem
    done = {(t.user_attrs['batch'], t.user_attrs['slot']) for t in state.finished}
    for batch in range(math.ceil(state.total / batch_size)):
        size = min(batch_size, state.total - batch * batch_size)
        if all((batch, s) in done for s in range(size)):
            continue
        proposals = _propose(state, batch, size, start, seed)
        threshold = prune_threshold(
            problem.pruner,
            [
                t.value
                for t in state.finished
                if t.user_attrs['batch'] < batch and t.state.name == 'COMPLETE'
            ],
        )
        tasks = [(slot, p) for slot, (p, _) in enumerate(proposals) if (batch, slot) not in done]
        for slot, out in engine.run(problem, tasks, threshold):
            state.record(batch, slot, proposals[slot][0], out, proposals[slot][1])


def _run_de(
    state: _State, engine: _Engine, popsize: int, start: dict[str, float], seed: int
) -> None:
    """SciPy's differential evolution, each generation a batch; finished trials replayed."""
    import numpy as np
    from scipy.optimize import differential_evolution

    problem = state.problem
    bounds = problem.bounds
    names = problem.names
    cache = {tuple(t.params[n] for n in names): t.user_attrs['score'] for t in state.finished}
    pop = popsize * len(bounds)
    maxiter = max(1, math.ceil(state.total / pop) - 1)
    generation = [0]

    def mapper(_func: Any, xs: Iterable[Any]) -> list[float]:
        batch = generation[0]
        generation[0] += 1
        params = [{b.name: b.from_unit(float(u)) for b, u in zip(bounds, x)} for x in xs]
        values: dict[int, float] = {}
        tasks = []
        for slot, p in enumerate(params):
            key = tuple(p[n] for n in names)
            if key in cache:
                values[slot] = cache[key]
            else:
                tasks.append((slot, p))
        for slot, out in engine.run(problem, tasks, None):
            trial = state.record(batch, slot, params[slot], out)
            values[slot] = cache[tuple(params[slot][n] for n in names)] = trial.user_attrs['score']
        return [values[i] for i in range(len(params))]

    lo = [b.to_unit(b.low) for b in bounds]
    hi = [b.to_unit(b.high) for b in bounds]
    x0 = np.clip([b.to_unit(start[b.name]) for b in bounds], lo, hi)
    state.total = pop * (maxiter + 1)
    differential_evolution(
        _unused,
        list(zip(lo, hi)),
        maxiter=maxiter,
        popsize=popsize,
        seed=seed,
        polish=False,
        updating='deferred',
        workers=mapper,
        x0=x0,
        tol=0.0,
        atol=0.0,
    )


def _unused(x: Any) -> float:  # pragma: no cover - the mapper evaluates the population
    raise AssertionError('differential_evolution called the objective directly')


def storage_url(storage: str | None, out_dir: Path) -> str:
    """``--storage``: an SQLAlchemy URL as it is, a file path as SQLite (default DIR/study.db)."""
    if storage is None:
        return f'sqlite:///{(Path(out_dir) / STORAGE_FILE).resolve()}'
    if '://' in storage:
        return storage
    return f'sqlite:///{Path(storage).resolve()}'


def tune(
    scenario: str,
    out_dir: Path,
    *,
    robot: str | None = None,
    sets: Sequence[str] = (),
    controller: str = ControllerNodeParams.controller,
    search: Sequence[str] = (),
    duration: float | None = None,
    objective: str = 'rms_error',
    penalty: str | None = None,
    penalty_weight: float = 1e-3,
    trials: int | None = None,
    sampler: str = 'tpe',
    pruner: str = 'median',
    batch: int = 4,
    report_every_s: float = 1.0,
    max_chatter: float | None = None,
    latency: dict[str, float] | None = None,
    maxiter: int | None = None,
    popsize: int = 10,
    seed: int = 0,
    storage: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Tune a controller's shared gains on a scenario (or resume a tuning).

    Parameters
    ----------
    scenario : str
        Scenario id or params file.
    out_dir : Path
        Output directory (and the default storage ``DIR/study.db``); a directory that holds
        the same tuning is resumed.
    search : sequence of str
        ``NAME=LO:HI[:log]`` items (default: :data:`SEARCH` of ``controller``).
    trials : int, optional
        Trial budget (default 200, or ``popsize`` × parameters × (``maxiter`` + 1)).
    sampler, pruner : str
        :data:`SAMPLERS`, :data:`PRUNERS` (``de`` never prunes).
    batch : int
        Trials proposed and run together (Optuna samplers; DE: a generation).
    report_every_s : float
        Simulated seconds between intermediate scores [s].
    max_chatter : float, optional
        Stop a trial whose worst chatter passes this [jumps/s].
    latency : dict, optional
        ``latency_s``, ``jitter_s``, ``drop``, ``seed`` of the latency emulator.
    storage : str, optional
        SQLAlchemy URL or SQLite file (default ``DIR/study.db``).

    Returns
    -------
    dict
        The summary written to ``tune.json`` (``best``, ``best_score``, ``start_score``,
        ``on_bound``, ``trials``, ``interrupted`` …).

    Raises
    ------
    FjrError
        On a bad argument, or an ``out_dir`` / storage that holds something else.
    """
    import optuna

    from fjr_sim.scenario import load_scenario

    if objective not in OBJECTIVES:
        raise FjrError(f'--objective: must be one of {", ".join(OBJECTIVES)}')
    if penalty not in (None, 'chatter'):
        raise FjrError('--penalty: only chatter is known')
    if sampler not in SAMPLERS:
        raise FjrError(f'--sampler: must be one of {", ".join(SAMPLERS)}')
    if pruner not in PRUNERS:
        raise FjrError(f'--pruner: must be one of {", ".join(PRUNERS)}')
    bounds = search_space(controller, search)
    if trials is None:
        trials = popsize * len(bounds) * (maxiter + 1) if maxiter else 200
    out_dir = Path(out_dir)
    url = storage_url(storage, out_dir)
    base = load_scenario(scenario, [*sets, f'controller={controller}'], robot)
    problem = Problem(
        scenario,
        tuple(sets),
        duration,
        controller,
        bounds,
        objective,
        penalty_weight if penalty == 'chatter' else 0.0,
        robot,
        latency,
        report_every_s,
        'none' if sampler == 'de' else pruner,
        max_chatter,
    )
    definition = {
        'scenario': scenario,
        'robot': robot,
        'sets': list(sets),
        'controller': controller,
        'duration_s': duration,
        'objective': objective,
        'penalty_weight': problem.penalty_weight,
        'search': [b.text() for b in bounds],
        'sampler': sampler,
        'pruner': problem.pruner,
        'batch': batch,
        'popsize': popsize,
        'seed': seed,
        'report_every_s': report_every_s,
        'max_chatter': max_chatter,
        'latency': latency,
    }
    joint0 = base.controller_params(base.joint_names[0])
    start = {b.name: b.clip(joint0.get(b.name, b.low) or 0.0) for b in bounds}
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    fresh_dir = not out_dir.exists() or not any(out_dir.iterdir())
    if storage is None and not fresh_dir and not (out_dir / STORAGE_FILE).is_file():
        raise FjrError(f'{out_dir} exists, is not empty and holds no tuning; choose a new --out')
    out_dir.mkdir(parents=True, exist_ok=True)
    if problem.latency is None:
        _warm_up(base)  # loaded here, the forked workers inherit the compiled loop
    with _Engine(max(1, workers or os.cpu_count() or 1), scheduler) as engine:
        # the storage is opened after the workers are forked: they hold no connection of it
        study = optuna.create_study(
            storage=url, study_name=STUDY_NAME, direction='minimize', load_if_exists=True
        )
        known = study.user_attrs.get('definition')
        if known is None:
            study.set_user_attr('definition', definition)
        elif json.loads(json.dumps(known)) != json.loads(json.dumps(definition)):
            raise FjrError(
                f'{url} holds another tuning (its definition differs: '
                f'{_difference(known, definition)}); choose a new --out/--storage, '
                'or repeat the arguments it was started with'
            )
        state = _State(study, problem, sampler, trials, progress)
        state.finished = [t for t in study.get_trials(deepcopy=False) if 'batch' in t.user_attrs]
        kept = len(state.finished)
        if kept and progress is not None:
            progress(f'tune: resuming {url}: {kept} finished trial(s) kept')
        interrupted = True
        try:
            if sampler == 'de':
                _run_de(state, engine, popsize, start, seed)
            else:
                _run_optuna(state, engine, batch, start, seed)
            interrupted = False
        finally:
            summary = _write_outputs(
                state, base, out_dir, definition, url, start, kept, interrupted
            )
    return summary


def _difference(a: dict[str, Any], b: dict[str, Any]) -> str:
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return ', '.join(f'{k}: {a.get(k)!r} then, {b.get(k)!r} now' for k in keys)


def _warm_up(base: Any) -> None:
    """Load the compiled loop in this process (the workers fork from it)."""
    from fjr_sim.fastsim import run_lockstep

    try:
        run_lockstep(base, 1)
    except Exception:  # noqa: BLE001 - a trial's own error shows in its record
        pass


def _write_outputs(
    state: _State,
    base: Any,
    out_dir: Path,
    definition: dict[str, Any],
    url: str,
    start: dict[str, float],
    kept: int,
    interrupted: bool,
) -> dict[str, Any]:
    """``tuned.yaml``, ``history.csv``, ``tune.json``; the summary (drawn by fjr_report)."""
    from fjr_sim.scenario import write_params_file

    trials = _order(state.finished)
    best = _best(trials)
    first = next(
        (t for t in trials if t.user_attrs['batch'] == 0 and t.user_attrs['slot'] == 0), None
    )
    bounds = state.problem.bounds
    summary: dict[str, Any] = {
        **definition,
        'storage': url,
        'study_name': STUDY_NAME,
        'bounds': {b.name: [b.low, b.high] + (['log'] if b.log else []) for b in bounds},
        'start': start,
        'start_score': None if first is None else first.user_attrs['score'],
        'trials': len(trials),
        'budget': state.total,
        'ran_now': state.ran,
        'kept': kept,
        'evaluations': len(trials),
        'states': {
            s: sum(t.user_attrs['status'] == s for t in trials)
            for s in ('ok', 'diverged', 'pruned', 'chatter', 'error')
        },
        'interrupted': interrupted,
        'wall_s': time.perf_counter() - state.t0,
        'best': None,
        'best_score': None,
        'on_bound': {},
    }
    if best is not None:
        gains = {n: float(best.params[n]) for n in state.problem.names}
        summary.update(
            best=gains,
            best_score=float(best.value),
            best_trial={'batch': best.user_attrs['batch'], 'slot': best.user_attrs['slot']},
            on_bound={
                b.name: side for b in bounds if (side := b.on_bound(gains[b.name])) is not None
            },
        )
        tuned = base.with_sets([f'{n}={v!r}' for n, v in gains.items()])
        write_params_file(tuned.node_params_for_graph(), out_dir / 'tuned.yaml')
    write_history(out_dir / 'history.csv', trials, state.problem.names)
    (out_dir / 'tune.json').write_text(json.dumps(summary, indent=2))
    return summary


HISTORY_COLUMNS = (
    'trial',
    'batch',
    'slot',
    'state',
    'status',
    'score',
    'best_so_far',
    'rms_error_rad',
    'max_abs_error_rad',
    'chattering_steps_per_s',
    'last_step',
    'wall_s',
    'error',
)


def write_history(path: Path, trials: Sequence[Any], names: Sequence[str]) -> None:
    """``history.csv``: one row per trial in (batch, slot) order (floats exactly, ``repr``)."""
    best = math.inf
    with Path(path).open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow([*HISTORY_COLUMNS[:6], *names, *HISTORY_COLUMNS[6:]])
        for i, t in enumerate(trials):
            a = t.user_attrs
            if t.state.name == 'COMPLETE':
                best = min(best, t.value)
            steps = t.intermediate_values
            w.writerow(
                [
                    i,
                    a['batch'],
                    a['slot'],
                    t.state.name.lower(),
                    a['status'],
                    repr(a['score']),
                    *(repr(t.params[n]) for n in names),
                    repr(best) if math.isfinite(best) else '',
                    *(repr(a.get(k, math.nan)) for k in HISTORY_COLUMNS[7:10]),
                    max(steps) if steps else '',
                    repr(a['wall_s']),
                    a['error'],
                ]
            )


def print_progress(line: str) -> None:
    """Progress lines on stderr."""
    print(line, file=sys.stderr, flush=True)


__all__ = [
    'Bound',
    'FAILED_SCORE',
    'Problem',
    'SEARCH',
    'evaluate',
    'objective_of',
    'parse_search',
    'search_space',
    'storage_url',
    'tune',
    'write_history',
]
