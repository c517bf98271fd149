"""The public Python API of fjr (``import fjr``): scenarios, runs, sweeps and tuning.

Every function here is what a command of ``fjr`` does, without the command line:
:func:`load_scenario` (the scenario files and ``--set``), :func:`simulate` (``fjr simulate``),
:func:`read_run` (what ``fjr report`` reads), :func:`sweep` (``fjr sweep``) and :func:`tune`
(``fjr tune``). Units are SI throughout (s, rad, A, V).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import tempfile
from typing import Any, Iterable, Sequence

import numpy as np

from fjr_sim.latency import LatencyModel
from fjr_sim.scenario import Scenario

__all__ = [
    'LatencyModel',
    'Run',
    'Scenario',
    'TuneResult',
    'load_scenario',
    'read_run',
    'simulate',
    'sweep',
    'tune',
]

#: ``Run.plot`` kinds: the report's figures (paper Figs. 3, 4, 5, 10 and more).
PLOT_KINDS = (
    'tracking_error',
    'voltage',
    'joint_torque',
    'current',
    'vd_hat',
    'tracking',
    'timing',
)


def load_scenario(
    name_or_path: str | Path,
    *,
    set: Iterable[str] | None = None,  # noqa: A002
    robot: str | Path | None = None,
) -> Scenario:
    """A scenario by id (``'sim1'`` … ``'sim6'``, ``'arm6'``) or params-file path.

    Parameters
    ----------
    name_or_path : str or Path
        Scenario id or a ROS 2 params file (node-name keyed ``ros__parameters``), e.g. a run's
        ``params.yaml`` or ``fjr tune``'s ``tuned.yaml``.
    set : iterable of str, optional
        ``[node:]name=value`` overrides, as ``--set`` (e.g. ``['kp=600']``).
    robot : str or Path, optional
        A robot params file or URDF (default ``config/robot.yaml``).

    Returns
    -------
    Scenario
        The resolved scenario (:class:`fjr_sim.scenario.Scenario`; ``.with_sets`` makes
        variants).

    Raises
    ------
    fjr_sim.errors.ScenarioError
        On an unknown scenario, file, node or parameter.
    """
    from fjr_sim.scenario import load_scenario as _load

    return _load(str(name_or_path), list(set or ()), None if robot is None else str(robot))


class Run:
    """One run's signals as arrays, its metrics, claims, table and figures.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Sample stamps [s] (from 0 in lockstep runs).
    theta, theta_d, theta_m, current, voltage : ndarray, shape (N, n)
        Link angle θ [rad], its reference θd [rad], motor angle θm [rad] (motor side),
        armature current Ia [A] and the motor voltage in force at each sample [V] (NaN where a
        sample has no reference or no command yet).
    joint_names : list of str
    info : dict
        The run description (scenario, controller, ε, parameters, latency).
    path : Path or None
        Where the run is stored (bag or record), None for a run kept in memory.
    raw : fjr_bag.bag_read.Run
        Every recorded array (velocities, torques, controller states, diagnostics).
    """

    def __init__(self, raw: Any, wall_s: float | None = None) -> None:
        self.raw = raw
        self.wall_s = wall_s
        self.joint_names: list[str] = list(raw.joint_names)
        self.info: dict[str, Any] = raw.info
        self.path: Path | None = None if str(raw.path) == '-' else Path(raw.path)
        self.time: np.ndarray = raw.t
        self.theta: np.ndarray = raw.theta
        self.theta_m: np.ndarray = raw.theta_m
        self.current: np.ndarray = raw.current
        self.theta_d = _on_samples(raw.t, raw.t_ref, raw.theta_d)
        self.voltage = _on_samples(raw.t, raw.t_cmd, raw.voltage)

    def __repr__(self) -> str:
        return (
            f'<fjr.Run {self.info.get("scenario")}: {len(self.joint_names)} joints, '
            f'{self.time.size} samples, {self.time[-1] if self.time.size else 0:g} s>'
        )

    def metrics(self) -> dict[str, Any]:
        """The metrics of SPEC §5 (``metrics.json``): per joint under ``'joints'``."""
        from fjr_sim.metrics import run_metrics

        return run_metrics(self.raw)

    def claims(self) -> list[Any]:
        """The paper's claims of SPEC §6 checked on this run alone.

        Returns
        -------
        list of fjr_sim.claims.Claim
            ``.claim``, ``.scenario``, ``.holds`` (True, False or None: not judged) and
            ``.verdict``, ``.measured``. Claims comparing scenarios need several runs: see
            :func:`fjr_sim.claims.check_claims`.
        """
        from fjr_sim.claims import check_claims

        m = self.metrics()
        return check_claims({str(m['scenario']): m})

    def to_pandas(self) -> Any:
        """A tidy :class:`pandas.DataFrame`: one row per (sample, joint).

        Columns ``time_s``, ``joint``, ``theta_rad``, ``theta_d_rad``, ``error_rad``
        (θd − θ), ``theta_m_rad``, ``current_a``, ``voltage_v``.
        """
        import pandas as pd

        n, k = len(self.joint_names), self.time.size
        return pd.DataFrame(
            {
                'time_s': np.repeat(self.time, n),
                'joint': np.tile(np.array(self.joint_names, dtype=object), k),
                'theta_rad': self.theta.ravel(),
                'theta_d_rad': self.theta_d.ravel(),
                'error_rad': (self.theta_d - self.theta).ravel(),
                'theta_m_rad': self.theta_m.ravel(),
                'current_a': self.current.ravel(),
                'voltage_v': self.voltage.ravel(),
            }
        )

    def plot(self, kind: str = 'tracking_error', label: str | None = None) -> Any:
        """One of the report's figures of this run.

        Parameters
        ----------
        kind : str
            One of :data:`PLOT_KINDS` (``tracking_error`` is the paper's Fig. 3).
        label : str, optional
            Run label in the title (default: the scenario).

        Returns
        -------
        matplotlib.figure.Figure or None
            None when the run lacks the data (``timing`` of an offline run).
        """
        from fjr_report import figures

        if kind not in PLOT_KINDS:
            raise ValueError(f'kind: one of {", ".join(PLOT_KINDS)}, got {kind!r}')
        make = getattr(figures, 'fig_' + kind)
        return make(self.raw, label or str(self.info.get('scenario')))


def _on_samples(t: np.ndarray, t_other: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` (stamped ``t_other``) on the stamps ``t``; NaN where a stamp has none."""
    if t_other.shape == t.shape and np.array_equal(t_other, t):
        return values
    out = np.full((t.size, values.shape[1] if values.ndim == 2 else 0), np.nan)
    _, i, j = np.intersect1d(
        np.round(t * 1e9).astype(np.int64),
        np.round(t_other * 1e9).astype(np.int64),
        return_indices=True,
    )
    out[i] = values[j]
    return out


def _latency_model(
    latency: LatencyModel | float | None, jitter: float, drop: float, seed: int
) -> LatencyModel | None:
    if isinstance(latency, LatencyModel):
        return latency
    if latency is None and not jitter and not drop:
        return None
    return LatencyModel(
        latency_s=float(latency or 0.0), jitter_s=float(jitter), drop=float(drop), seed=int(seed)
    )


def simulate(
    scenario: Scenario | str,
    *,
    duration: float | None = None,
    out: str | Path | None = None,
    controller: str | None = None,
    latency: LatencyModel | float | None = None,
    jitter: float = 0.0,
    drop: float = 0.0,
    seed: int = 0,
    set: Iterable[str] | None = None,  # noqa: A002
    bag: bool = True,
    progress: bool = False,
) -> Run:
    """Simulate a scenario offline (``fjr simulate``) and return its :class:`Run`.

    Parameters
    ----------
    scenario : Scenario or str
        A :func:`load_scenario` result, or a scenario id / params file.
    duration : float, optional
        Simulated time [s] (default: the scenario's ``plant.duration_s``).
    out : str or Path, optional
        Directory to write the run to, as ``fjr simulate --out`` does (``params.yaml``,
        ``metrics.json`` and ``bag/``, or ``record.npz`` with ``bag=False``); None keeps the
        run in memory only (a latency run then uses a temporary directory).
    controller : str, optional
        The law of every joint: ``voltage``, ``cascade`` or ``composite``.
    latency, jitter, drop, seed
        The latency emulator (``--latency/--jitter/--drop/--seed``): latency and jitter in
        seconds, or a :class:`LatencyModel`.
    set : iterable of str, optional
        More ``--set`` overrides.
    bag : bool
        With ``out``: write the bag (default) or only ``record.npz``.
    progress : bool
        Print a progress line on stderr.

    Returns
    -------
    Run
        The same arrays as ``fjr simulate`` records (bit for bit).

    Raises
    ------
    fjr_sim.errors.ScenarioError
        On a bad scenario or override.
    PlantDivergedError, NonFiniteOutputError
        When the run fails (with ``out``, what ran is written first).
    """
    from fjr_sim.simulate import progress_printer
    from fjr_sim.simulate import simulate as _simulate

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    sets = [*(set or ()), *([f'controller={controller}'] if controller else [])]
    if sets:
        sc = sc.with_sets(sets)
    lat = _latency_model(latency, jitter, drop, seed)
    show = progress_printer(sc.name) if progress else None
    if out is None and lat is None:
        return Run(_in_memory(sc, duration, show))
    if out is None:
        with tempfile.TemporaryDirectory(prefix='fjr-') as tmp:
            res = _simulate(sc, Path(tmp), duration, show, latency=lat, bag=False)
        run = Run(res.run, res.wall_s)
        run.path = None
        return run
    res = _simulate(sc, Path(out), duration, show, latency=lat, bag=bag)
    run = Run(res.run, res.wall_s)
    run.path = res.bag if res.bag is not None else Path(out) / 'record.npz'
    return run


def _in_memory(sc: Scenario, duration: float | None, progress: Any) -> Any:
    """The compiled lockstep run of ``simulate`` without files (the arrays its bag holds)."""
    from fjr_sim.fastsim import FailedRun, run_lockstep
    from fjr_sim.simulate import loop_settings, run_info, steps_for

    d = sc.duration if duration is None else float(duration)
    try:
        arrays = run_lockstep(sc, steps_for(d, sc.control_period), progress)
    except FailedRun as failed:
        raise failed.error from None
    return arrays.to_run(run_info(sc, 'offline', d), Path('-'), loop_settings(sc)[1])


def read_run(path: str | Path) -> Run:
    """The :class:`Run` of any fjr run on disk.

    Parameters
    ----------
    path : str or Path
        A bag directory (``fjr simulate``, ``fjr run``, recorded or offline, also an
        unfinalised one), a run directory holding ``bag/`` or ``record.npz`` (``--no-bag``),
        or a ``record.npz``.

    Raises
    ------
    fjr_bag.errors.BagError
        If ``path`` holds no run.
    """
    from fjr_sim.record import read_any

    return Run(read_any(Path(path)))


def sweep(
    scenario: str,
    *,
    vary: Sequence[str] = (),
    sample: Sequence[str] = (),
    samples: int = 0,
    seed: int = 0,
    duration: float | None = None,
    set: Iterable[str] | None = None,
    robot: str | None = None,  # noqa: A002
    out: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    bag: bool = False,
) -> Any:
    """A study of offline runs (``fjr sweep``) as a :class:`pandas.DataFrame`.

    Parameters
    ----------
    scenario : str
        Scenario id or params file.
    vary : sequence of str
        ``NAME=V1,V2,...`` grid axes (the cartesian grid).
    sample, samples, seed
        Monte-Carlo parameters (``NAME=uniform:LO:HI``, ``normal:MU:SIGMA``,
        ``scale:LO:HI``), draws per grid point, seed.
    out : str or Path, optional
        Study directory (resumable, ``fjr report`` reads it); None: a temporary one.
    workers, scheduler
        Local worker processes (default every core) or a Dask scheduler address.
    bag : bool
        Write a bag per run (default: ``record.npz`` only).

    Returns
    -------
    pandas.DataFrame
        One row per run: the varied values, ``status``, ``error``, every SPEC §5 metric as
        ``<joint>.<metric>``, the claim verdicts and ``wall_s``.
    """
    import pandas as pd

    from fjr_study.sweep import make_study, run_study

    study = make_study(
        scenario,
        robot=robot,
        sets=list(set or ()),
        duration=duration,
        vary=list(vary),
        sample=list(sample),
        samples=samples,
        seed=seed,
        bag=bag,
    )
    if out is not None:
        rows = run_study(study, Path(out), workers=workers, scheduler=scheduler)
    else:
        with tempfile.TemporaryDirectory(prefix='fjr-sweep-') as tmp:
            rows = run_study(study, Path(tmp) / 'study', workers=workers, scheduler=scheduler)
    from fjr_study.sweep import columns

    return pd.DataFrame(rows, columns=columns(study, rows))


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found.

    Attributes
    ----------
    best : dict
        The best gains (parameter name -> value).
    best_score : float
        Their score (worst-joint objective [rad], plus the chatter penalty).
    start_score : float
        The scenario's own gains' score.
    on_bound : dict
        Gains found within 1 % of a search bound: name -> ``'lower'`` / ``'upper'``.
    history : pandas.DataFrame
        One row per trial (``history.csv``).
    summary : dict
        Everything ``tune.json`` holds.
    out : Path or None
        The output directory (None: a temporary one, removed).
    """

    best: dict[str, float]
    best_score: float
    start_score: float
    on_bound: dict[str, str]
    history: Any
    summary: dict[str, Any]
    out: Path | None


def tune(scenario: str, *, out: str | Path | None = None, **options: Any) -> TuneResult:
    """Tune a controller's gains (``fjr tune``); resumable with the same ``out``.

    Parameters
    ----------
    scenario : str
        Scenario id or params file.
    out : str or Path, optional
        Output directory holding the Optuna storage ``study.db`` (None: a temporary one).
    **options
        The keywords of :func:`fjr_study.tune.tune`: ``controller``, ``search``
        (``['kp=100:3000', 'ki=1:2000:log']``), ``sets``, ``robot``, ``duration``,
        ``objective``, ``penalty``, ``trials``, ``sampler`` (tpe, cmaes, random, qmc, de),
        ``pruner``, ``batch``, ``seed``, ``latency``, ``storage``, ``workers``, ``scheduler``.

    Returns
    -------
    TuneResult
    """
    import pandas as pd

    from fjr_report.tune_report import write_convergence_figure
    from fjr_study.tune import tune as _tune

    def result(d: Path, keep: bool) -> TuneResult:
        try:
            s = _tune(scenario, d, **options)
        finally:
            write_convergence_figure(d)
        hist = pd.read_csv(d / 'history.csv')
        return TuneResult(
            s['best'],
            s['best_score'],
            s['start_score'],
            s['on_bound'],
            hist,
            s,
            d if keep else None,
        )

    if out is not None:
        return result(Path(out), True)
    with tempfile.TemporaryDirectory(prefix='fjr-tune-') as tmp:
        return result(Path(tmp) / 'tune', False)
