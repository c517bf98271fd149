"""``fjr sweep``: grids and Monte-Carlo studies of offline runs, on this machine or on Dask.

A study is a list of runs, each the scenario with some ``--set`` overrides (:class:`RunSpec`):
the cartesian grid of the ``--vary`` values, times ``--samples`` draws of the ``--sample``
distributions (seeded). Each run is one :func:`~fjr_sim.simulate.simulate` call into its
own directory ``DIR/runs/<run id>/``; its result row (the values, every SPEC §5 metric per
joint, the claim verdicts, the wall time, or its error) is written there as ``row.json``
last, so a study that is interrupted and started again with the same arguments runs only
what has no row yet. ``DIR/results.csv`` holds every row, in run order.

Runs execute in a local process pool (default: one worker per core) or, with a scheduler
address, on a Dask distributed cluster through ``dask.distributed.Client``. A run is
deterministic, so both give the same rows bit for bit (wall times aside).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
from dataclasses import dataclass
import hashlib
import itertools
import json
import math
import os
from pathlib import Path
import shutil
import sys
import time
from typing import Any, Callable, Iterable, Iterator, Sequence, TextIO

import numpy as np

from fjr_msgs_py.errors import FjrError
from fjr_sim.errors import ScenarioError

#: File of a study's definition (what resume compares).
STUDY_FILE = 'sweep.json'
RESULTS_FILE = 'results.csv'
ROW_FILE = 'row.json'
DISTRIBUTIONS = ('uniform', 'normal', 'scale')


@dataclass(frozen=True)
class Sampled:
    """One Monte-Carlo parameter.

    ``NAME=uniform:LO:HI`` or ``NAME=normal:MU:SIGMA`` draw the value itself (one value for
    every joint of an array parameter); ``NAME=scale:LO:HI`` draws a factor, uniform in
    [LO, HI], that multiplies the scenario's own value (each joint's, for an array), e.g.
    ``link.mass_kg=scale:0.8:1.2`` for ±20 %.
    """

    name: str
    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` values (factors for ``scale``)."""
        if self.kind in ('uniform', 'scale'):
            return rng.uniform(self.a, self.b, count)
        return rng.normal(self.a, self.b, count)


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: its id, the varied values and the overrides they make."""

    index: int
    run_id: str
    values: dict[str, Any]

    @property
    def sets(self) -> list[str]:
        """The ``--set`` items of this run."""
        return [f'{k}={_text(v)}' for k, v in self.values.items() if k != 'sample']


@dataclass(frozen=True)
class Study:
    """A study's definition: everything that decides its runs (compared on resume)."""

    scenario: str
    sets: tuple[str, ...] = ()
    duration: float | None = None
    vary: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    sample: tuple[Sampled, ...] = ()
    samples: int = 0
    seed: int = 0
    bag: bool = True
    #: The scenario's own values of the ``scale``-sampled parameters.
    base: tuple[tuple[str, Any], ...] = ()
    #: The robot file (``--robot``; None: the scenario's own).
    robot: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (``sweep.json``)."""
        return {
            'scenario': self.scenario,
            'sets': list(self.sets),
            'duration_s': self.duration,
            'vary': [[n, list(v)] for n, v in self.vary],
            'sample': [[s.name, s.kind, s.a, s.b] for s in self.sample],
            'samples': self.samples,
            'seed': self.seed,
            'bag': self.bag,
            **({'robot': self.robot} if self.robot else {}),
        }

    @property
    def varied(self) -> list[str]:
        """Names of the varied parameters, grid first, then the sampled ones."""
        return [n for n, _ in self.vary] + [s.name for s in self.sample]

    def runs(self) -> list[RunSpec]:
        """Every run: the grid (last ``--vary`` fastest) times the samples."""
        grid = [
            dict(zip([n for n, _ in self.vary], combo))
            for combo in itertools.product(*(v for _, v in self.vary))
        ]
        if self.sample:
            rng = np.random.default_rng(self.seed)
            draws = [s.draw(rng, self.samples) for s in self.sample]
            base = dict(self.base)
            points = [
                {
                    s.name: _scaled(base.get(s.name), float(d[i]))
                    if s.kind == 'scale'
                    else float(d[i])
                    for s, d in zip(self.sample, draws)
                }
                for i in range(self.samples)
            ]
            grid = [{**g, **p, 'sample': i} for g in grid for i, p in enumerate(points)]
        out = []
        for i, values in enumerate(grid):
            sets = {k: v for k, v in values.items() if k != 'sample'}
            digest = hashlib.sha1(
                json.dumps(
                    [
                        self.scenario,
                        list(self.sets),
                        self.duration,
                        sorted(values.items()),
                        *([self.robot] if self.robot else []),
                    ],
                    default=str,
                ).encode()
            ).hexdigest()[:8]
            out.append(
                RunSpec(
                    i,
                    f'r{i:04d}-{digest}',
                    {**sets, **({'sample': values['sample']} if 'sample' in values else {})},
                )
            )
        return out


def _scaled(value: Any, factor: float) -> Any:
    """``value`` (a number or a per-joint list) times ``factor``."""
    if isinstance(value, list):
        return [float(v) * factor for v in value]
    return float(value) * factor


def _text(value: Any) -> str:
    """A value as ``--set`` text that reads back as the same value (floats exactly)."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return '[' + ', '.join(_text(v) for v in value) + ']'
    return str(value)


def parse_vary(item: str) -> tuple[str, tuple[Any, ...]]:
    """``NAME=V1,V2,…`` -> ``(NAME, values)``; values parsed as ``--set`` values are."""
    from fjr_sim.scenario import parse_set

    name, sep, rhs = item.partition('=')
    if not sep or not name or not rhs:
        raise ScenarioError(f'--vary {item!r}: expected NAME=V1,V2,...')
    values = tuple(parse_set(f'{name}={v.strip()}')[2] for v in rhs.split(','))
    if any(v is None or v == '' for v in values):
        raise ScenarioError(f'--vary {item!r}: an empty value')
    if len(set(map(str, values))) != len(values):
        raise ScenarioError(f'--vary {item!r}: a value is repeated')
    return name, values


def parse_sample(item: str) -> Sampled:
    """``NAME=uniform:LO:HI`` or ``NAME=normal:MU:SIGMA``."""
    name, sep, rhs = item.partition('=')
    parts = rhs.split(':')
    if not sep or not name or len(parts) != 3 or parts[0] not in DISTRIBUTIONS:
        raise ScenarioError(
            f'--sample {item!r}: expected NAME=uniform:LO:HI, '
            'NAME=normal:MU:SIGMA or NAME=scale:LO:HI'
        )
    try:
        a, b = float(parts[1]), float(parts[2])
    except ValueError:
        raise ScenarioError(f'--sample {item!r}: bounds must be numbers') from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ScenarioError(f'--sample {item!r}: bounds must be finite')
    if parts[0] in ('uniform', 'scale') and not a < b:
        raise ScenarioError(f'--sample {item!r}: need LO < HI')
    if parts[0] == 'normal' and not b > 0:
        raise ScenarioError(f'--sample {item!r}: need SIGMA > 0')
    return Sampled(name, parts[0], a, b)


def make_study(
    scenario: str,
    *,
    robot: str | None = None,
    sets: Sequence[str] = (),
    duration: float | None = None,
    vary: Sequence[str] = (),
    sample: Sequence[str] = (),
    samples: int = 0,
    seed: int = 0,
    bag: bool = True,
) -> Study:
    """Parse and check a study's arguments (every run's overrides are tried first).

    A scenario that declares its own sweep (Sim 2: ε) adds it as a ``--vary`` unless that
    parameter is varied already.

    Raises
    ------
    ScenarioError
        On a bad ``--vary`` / ``--sample`` item, a parameter given twice, a study of no run,
        or an override no run could apply.
    """
    from fjr_sim.scenario import load_scenario

    base = load_scenario(scenario, sets, robot)
    grid = [parse_vary(v) for v in vary]
    sampled = tuple(parse_sample(s) for s in sample)
    declared = base.sweep()
    if declared is not None and declared[0] not in {n for n, _ in grid}:
        grid.insert(0, (declared[0], tuple(declared[1])))
    names = [n for n, _ in grid] + [s.name for s in sampled]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ScenarioError(f'parameter(s) varied twice: {", ".join(dupes)}')
    if sampled and samples < 1:
        raise ScenarioError('--sample needs --samples N (N >= 1)')
    if samples and not sampled:
        raise ScenarioError('--samples needs at least one --sample NAME=DIST')
    if not grid and not sampled:
        raise ScenarioError('nothing to sweep: give --vary NAME=V1,V2,... or --sample')
    base_values = []
    for s in sampled:
        if s.kind == 'scale':
            from fjr_sim.scenario import node_params

            owners = (
                [n for n in base.params if s.name.split(':')[-1] in node_params(base.params, n)]
                if ':' not in s.name
                else [s.name.split(':')[0]]
            )
            if not owners:
                raise ScenarioError(
                    f'--sample {s.name}=scale:...: the scenario does not set '
                    f'{s.name!r}, so there is nothing to scale'
                )
            base_values.append(
                (s.name, node_params(base.params, owners[0])[s.name.split(':')[-1]])
            )
    study = Study(
        scenario=scenario,
        sets=tuple(sets),
        duration=duration,
        vary=tuple(grid),
        sample=sampled,
        samples=samples,
        seed=seed,
        bag=bag,
        base=tuple(base_values),
        robot=robot,
    )
    for name, values in grid:  # every value must be a valid override (fail before running)
        for v in values:
            base.with_sets([f'{name}={_text(v)}'])
    for s in sampled:
        if s.kind != 'scale':
            base.with_sets([f'{s.name}={_text(s.a)}'])
    return study


# -- one run (in a worker) --------------------------------------------------------------------


def run_one(study: Study, spec: RunSpec, out_dir: str) -> dict[str, Any]:
    """Run one study run into ``out_dir/runs/<id>``; its row (never raises for a run error).

    The row is also written to ``row.json`` in the run's directory, last.
    """
    from fjr_sim.claims import check_claims
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    run_dir = Path(out_dir) / 'runs' / spec.run_id
    row: dict[str, Any] = {'run': spec.index, 'run_id': spec.run_id, **spec.values}
    t0 = time.perf_counter()
    try:
        if run_dir.exists():  # a run cut short before: start it afresh
            shutil.rmtree(run_dir)
        sc = load_scenario(study.scenario, [*study.sets, *spec.sets], study.robot)
        res = simulate(sc, run_dir, study.duration, bag=study.bag)
        row['status'] = 'ok'
        row['error'] = ''
        for joint, jm in res.metrics['joints'].items():
            for key, value in jm.items():
                row[f'{joint}.{key}'] = value
        row['all_finite'] = res.metrics['all_finite']
        for claim in check_claims({str(res.metrics['scenario']): res.metrics}):
            row[f'claim: {claim.claim}'] = claim.verdict
    except Exception as exc:  # noqa: BLE001 - a failed run is a row, not a failed study
        row['status'] = 'error'
        row['error'] = f'{type(exc).__name__}: {exc}'
    row['wall_s'] = time.perf_counter() - t0
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / (ROW_FILE + '.tmp')
    tmp.write_text(json.dumps(row, sort_keys=True))
    os.replace(tmp, run_dir / ROW_FILE)
    return row


# -- executors --------------------------------------------------------------------------------


def _local(
    study: Study, specs: list[RunSpec], out_dir: str, workers: int
) -> Iterator[dict[str, Any]]:
    """Rows as runs finish, from a local process pool (:func:`fjr_study.pool.worker_pool`)."""
    if workers == 1:
        for spec in specs:
            yield run_one(study, spec, out_dir)
        return
    from fjr_study.pool import worker_pool

    with worker_pool(workers) as pool:  # on Ctrl-C: queued runs cancelled, workers stopped
        futures = [pool.submit(run_one, study, spec, out_dir) for spec in specs]
        for fut in cf.as_completed(futures):
            yield fut.result()


def _dask(
    study: Study, specs: list[RunSpec], out_dir: str, address: str
) -> Iterator[dict[str, Any]]:
    """Rows as runs finish, from a Dask distributed cluster (``dask.distributed.Client``)."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - a pinned dependency
        raise FjrError(f'--scheduler needs dask.distributed: {exc}') from exc
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise FjrError(f'--scheduler {address}: cannot connect ({exc})') from exc
    try:
        futures = client.map(
            run_one,
            [study] * len(specs),
            specs,
            [str(Path(out_dir).resolve())] * len(specs),
            pure=False,
        )
        try:
            for fut in as_completed(futures):
                yield fut.result()
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        client.close()


# -- the study --------------------------------------------------------------------------------

ProgressFn = Callable[[int, int, int, float], None]


def run_study(
    study: Study,
    out_dir: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: ProgressFn | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume) a study into ``out_dir``; every row, in run order.

    Parameters
    ----------
    study : Study
    out_dir : Path
        Study directory: ``sweep.json``, ``results.csv``, ``runs/<id>/``.
    workers : int, optional
        Local worker processes (default: every core); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``).
    progress : callable, optional
        ``progress(done, failed, total, wall_s)`` after each run (resumed runs count done).

    Raises
    ------
    FjrError
        When ``out_dir`` holds a different study.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    definition = study.as_dict()
    study_file = out_dir / STUDY_FILE
    if study_file.exists():
        if json.loads(study_file.read_text()) != json.loads(json.dumps(definition)):
            raise FjrError(
                f'{out_dir} holds another study ({STUDY_FILE} differs); choose a '
                'new --out, or repeat the arguments it was started with'
            )
    elif any(out_dir.iterdir()):
        raise FjrError(f'{out_dir} exists, is not empty and holds no study; choose a new --out')
    else:
        study_file.write_text(json.dumps(definition, indent=2))
    specs = study.runs()
    rows: dict[int, dict[str, Any]] = {}
    for spec in specs:
        done = out_dir / 'runs' / spec.run_id / ROW_FILE
        if done.is_file():
            rows[spec.index] = json.loads(done.read_text())
    todo = [s for s in specs if s.index not in rows]
    t0 = time.perf_counter()
    failed = sum(r['status'] != 'ok' for r in rows.values())
    if progress is not None:
        progress(len(rows), failed, len(specs), 0.0)
    try:
        if todo:
            _warm_up(study)
            source = (
                _dask(study, todo, str(out_dir), scheduler)
                if scheduler
                else _local(
                    study,
                    todo,
                    str(out_dir),
                    max(1, min(workers or os.cpu_count() or 1, len(todo))),
                )
            )
            try:
                for row in source:
                    rows[row['run']] = row
                    failed += row['status'] != 'ok'
                    if progress is not None:
                        progress(len(rows), failed, len(specs), time.perf_counter() - t0)
            finally:  # on Ctrl-C: the workers stop now, not when the generator is collected
                source.close()
    finally:  # what has finished, also when interrupted
        write_results(out_dir / RESULTS_FILE, study, [rows[i] for i in sorted(rows)])
    return [rows[i] for i in sorted(rows)]


def _warm_up(study: Study) -> None:
    """Load the compiled loop once here, so forked workers inherit it."""
    from fjr_sim.fastsim import run_lockstep
    from fjr_sim.scenario import load_scenario

    try:
        run_lockstep(load_scenario(study.scenario, study.sets, study.robot), 1)
    except Exception:  # noqa: BLE001 - a run's own error shows in its row
        pass


def columns(study: Study, rows: Iterable[dict[str, Any]]) -> list[str]:
    """CSV columns: run, run id, the varied values, status, error, then the rest sorted."""
    head = [
        'run',
        'run_id',
        *study.varied,
        *(['sample'] if study.sample else []),
        'status',
        'error',
    ]
    rest = sorted({k for r in rows for k in r} - set(head) - {'wall_s'})
    return head + rest + ['wall_s']


def write_results(path: Path, study: Study, rows: list[dict[str, Any]]) -> None:
    """``results.csv``: one row per finished run (floats written exactly, ``repr``)."""
    cols = columns(study, rows)
    tmp = path.with_suffix('.csv.tmp')
    with tmp.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    os.replace(tmp, path)


def _cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, (float, list)):
        return _text(value)
    return str(value)


def read_results(path: Path) -> list[dict[str, Any]]:
    """Rows of a ``results.csv`` (numbers as floats, the rest as text)."""
    out = []
    with Path(path).open(newline='') as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in r.items():
                try:
                    row[k] = float(v)
                except (TypeError, ValueError):
                    row[k] = v
            out.append(row)
    return out


def progress_line(stream: TextIO = sys.stderr, every_s: float = 0.5) -> ProgressFn:
    """Progress callback: ``runs done/total (failed), ETA`` on one updating line."""
    state = {'next': 0.0, 'first': None}

    def show(done: int, failed: int, total: int, wall: float) -> None:
        if state['first'] is None:
            state['first'] = done  # resumed runs do not count for the rate
        ran = done - state['first']
        if wall < state['next'] and done < total:
            return
        state['next'] = wall + every_s
        eta = f'{(total - done) * wall / ran:5.0f} s' if ran and done < total else '    -'
        tty = stream.isatty()
        stream.write(
            f'{chr(13) if tty else ""}sweep: {done}/{total} runs done, {failed} '
            f'failed, {wall:6.1f} s wall, ETA {eta}'
            f'{"" if tty and done < total else chr(10)}'
        )
        stream.flush()

    return show
