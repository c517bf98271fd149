"""The ``fjr`` command: simulate, run (node graph), report, demo."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

from fjr_bringup.cli_bag import add_bag_parser
from fjr_bringup.domain_cmd import add_domain_parser
from fjr_controller.controllers import CONTROLLERS
from fjr_controller.errors import NonFiniteOutputError
from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.exit_codes import ExitCode
from fjr_report.cli_report import (
    add_compare_parser,
    add_export_parser,
    add_force,
    add_runs_arguments,
    prepare_out,
)
from fjr_robot.errors import PlantDivergedError
from fjr_sim.scenario_names import EXAMPLE_SCENARIOS, SCENARIO_NAMES
from fjr_study.readiness import add_ready_parser

DEFAULT_OUT = Path('runs')


def default_law() -> str:
    """The law of a run that names none (the controller node's ``controller`` default).

    Read when a command needs it: the parameter structs import NumPy, the parser does not.
    """
    from fjr_msgs_py.controller_params_gen import ControllerNodeParams

    return ControllerNodeParams.controller


def _robot_arg(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        '--robot',
        default=None,
        metavar='FILE',
        help='the robot: a URDF (links, revolute joints, inertials; motors, gears and '
        'springs in its <ros2_control> block) or a robot params file (plant: '
        f'ros__parameters); default {default}',
    )


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    ids = ', '.join((*SCENARIO_NAMES, *EXAMPLE_SCENARIOS))
    p.add_argument(
        'scenario',
        help=f'scenario id ({ids}) or a ROS 2 params file (node-name '
        'keyed, ros__parameters); a file of overrides names the scenario it layers '
        'on: fjr_scenario: {ros__parameters: {base: sim1}} (docs/scenarios.md)',
    )
    _robot_arg(p, 'config/robot.yaml (arm6: config/arm6.urdf)')
    p.add_argument(
        '--duration',
        type=_positive_duration,
        default=None,
        metavar='S',
        help="simulated duration [s] (default: the scenario's plant.duration_s)",
    )
    p.add_argument(
        '--set',
        dest='sets',
        action='append',
        default=[],
        metavar='[NODE:]NAME=VALUE',
        help='override a parameter in every node that has it (or in NODE only); '
        'repeatable, e.g. --set kp=600 --set joint2_controller:kd=15',
    )
    p.add_argument(
        '--controller',
        choices=CONTROLLERS,
        default=None,
        action=_ControllerAction,
        help='the law of every joint (= --set controller=NAME): voltage (the '
        "paper's), cascade or composite (baselines, tuned by their rule unless "
        'cascade.* gains are set)',
    )


class _ControllerAction(argparse.Action):
    """``--controller NAME``: appended to ``--set`` as ``controller=NAME``."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        namespace.sets = [*getattr(namespace, 'sets', []), f'controller={values}']


def _latency_args(p: argparse.ArgumentParser) -> None:
    """``--latency``, ``--jitter``, ``--drop``: the latency emulator (simulate, tune)."""
    lat = p.add_argument_group(
        'latency emulator',
        'emulate a real-time loop: each command takes effect part-way '
        'through its period, as on hardware (default: at the sample, as in lockstep)',
    )
    lat.add_argument(
        '--latency',
        type=_non_negative_ms,
        default=None,
        metavar='MS',
        help='sample-to-command latency [ms] (may exceed one period)',
    )
    lat.add_argument(
        '--jitter',
        type=_non_negative_ms,
        default=0.0,
        metavar='MS',
        help='extra latency, uniform in [0, MS) per joint and step',
    )
    lat.add_argument(
        '--drop',
        type=_probability,
        default=0.0,
        metavar='P',
        help='probability that a controller skips a sample (voltage held)',
    )


def _engine_args(p: argparse.ArgumentParser) -> None:
    """Where the runs of a study or a tuning go: local workers or a Dask scheduler."""
    p.add_argument(
        '--workers',
        type=_count,
        default=None,
        metavar='N',
        help='local worker processes (default: every core)',
    )
    p.add_argument(
        '--scheduler',
        default=None,
        metavar='ADDRESS',
        help='run on this Dask distributed scheduler (e.g. tcp://127.0.0.1:8786) '
        'instead of local workers',
    )


def _number(
    convert: Callable[[str], Any], ok: Callable[[Any], bool], what: str, rule: str
) -> Callable[[str], Any]:
    """An argparse ``type``: ``convert(text)``, refused with one line unless ``ok(value)``."""

    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not {what}') from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f'{rule}, got {text}')
        return value

    return parse


_positive_duration = _number(
    float,
    lambda v: 0 < v < math.inf,
    'a number of seconds',
    'must be a finite number of seconds > 0',
)
_domain_id = _number(int, lambda v: 0 <= v <= 101, 'an integer', 'ROS_DOMAIN_ID must be in 0-101')
_non_negative_ms = _number(
    float,
    lambda v: 0 <= v < math.inf,
    'a number of milliseconds',
    'must be a finite number of ms >= 0',
)
_non_negative = _number(float, lambda v: 0 <= v < math.inf, 'a number', 'must be >= 0')
_count = _number(int, lambda v: v >= 1, 'an integer', 'must be an integer >= 1')
_probability = _number(float, lambda v: 0 <= v < 1, 'a number', 'must be in [0, 1)')


def _out_dir(args: argparse.Namespace, name: str) -> Path:
    if args.out is not None:
        return Path(args.out)
    return DEFAULT_OUT / f'{name}-{time.strftime("%Y%m%d-%H%M%S")}'


def cmd_simulate(args: argparse.Namespace) -> int:
    """Offline simulation of a scenario (all sweep values for Sim 2)."""
    from fjr_report.report import rows_report
    from fjr_sim.latency import LatencyModel
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import progress_printer, simulate, sweep_runs

    scenario = load_scenario(args.scenario, args.sets, args.robot)
    out = _out_dir(args, scenario.name)
    prepare_out(out, args.force, [Path(args.scenario)])
    settings = _latency(args)
    latency = None if settings is None else LatencyModel(**settings)
    rows = []
    for sub, sc in sweep_runs(scenario):
        target = out / sub if sub else out
        label = f'{sc.name}{" " + sub if sub else ""}'
        res = simulate(
            sc,
            target,
            args.duration,
            None if args.quiet else progress_printer(label),
            latency=latency,
            bag=not args.no_bag,
        )
        sim_s = res.metrics['duration_s']
        where = res.bag if res.bag is not None else target / 'record.npz'
        print(
            f'{label}: {sim_s:g} s simulated in {res.wall_s:.2f} s wall '
            f'({sim_s / res.wall_s:.1f}x real time) -> {where}'
        )
        rows.append({**res.metrics, 'bag': str(where)})
    text, _, _ = rows_report(rows)
    print(text)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """A study: the scenario over a grid of parameter values and/or Monte-Carlo samples.

    Each run is an offline simulation into DIR/runs/<run id>/; DIR/results.csv has one row per
    run (the varied values, every SPEC metric per joint, the claim verdicts, the wall time, or
    the run's error). Started again with the same arguments, it runs only what is missing.
    """
    from fjr_study.pool import interruptible
    from fjr_study.sweep import make_study, progress_line, run_study

    interruptible()
    study = make_study(
        args.scenario,
        robot=args.robot,
        sets=args.sets,
        duration=args.duration,
        vary=args.vary,
        sample=args.sample,
        samples=args.samples,
        seed=args.seed,
        bag=not args.no_bag,
    )
    out = _out_dir(args, f'sweep-{Path(args.scenario).stem}')
    prepare_out(out, args.force, [Path(args.scenario)], resumable=True)
    runs = study.runs()
    where = (
        f'Dask scheduler {args.scheduler}'
        if args.scheduler
        else (f'{args.workers or os.cpu_count()} local worker(s)')
    )
    print(f'sweep: {len(runs)} runs of {args.scenario} on {where} -> {out}', file=sys.stderr)
    t0 = time.perf_counter()
    rows = run_study(
        study,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=None if args.quiet else progress_line(),
    )
    failed = [r for r in rows if r['status'] != 'ok']
    print(
        f'sweep: {len(rows)} runs, {len(failed)} failed, {time.perf_counter() - t0:.1f} s '
        f'wall -> {out / "results.csv"}'
    )
    for r in failed[:10]:
        print(f'  {r["run_id"]}: {r["error"]}')
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune a controller's gains (shared by every joint) on Optuna, resumable.

    Each trial is an offline run scored by the worst joint's objective (plus a chatter
    penalty with --penalty chatter), its score reported every --report-every simulated
    seconds so that a poor trial is pruned early. Trials run in batches on local workers or a
    Dask cluster; every finished trial goes to --storage (default DIR/study.db, SQLite) at
    once, so the same command started again resumes where it stopped (no trial is run twice).
    Writes DIR/tuned.yaml (a params file fjr simulate / fjr run accept), DIR/history.csv (one
    row per trial), DIR/convergence.png and DIR/tune.json. Query the trials with Optuna:
    optuna.load_study(study_name='fjr-tune', storage='sqlite:///DIR/study.db').
    """
    from fjr_report.tune_report import write_convergence_figure
    from fjr_study.pool import interruptible
    from fjr_study.tune import print_progress, tune

    interruptible()
    out = _out_dir(args, f'tune-{Path(args.scenario).stem}-{args.controller or default_law()}')
    prepare_out(out, args.force, [Path(args.scenario)], resumable=True)
    sets = [s for s in args.sets if not s.startswith('controller=')]
    interrupted = False
    try:
        summary = tune(
            args.scenario,
            out,
            robot=args.robot,
            sets=sets,
            controller=args.controller or default_law(),
            search=args.search,
            duration=args.duration,
            objective=args.objective,
            penalty=args.penalty,
            penalty_weight=args.penalty_weight,
            trials=args.trials,
            sampler=args.sampler,
            pruner=args.pruner,
            batch=args.batch,
            report_every_s=args.report_every,
            max_chatter=args.max_chatter,
            latency=_latency(args),
            maxiter=args.maxiter,
            popsize=args.popsize,
            seed=args.seed,
            storage=args.storage,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=None if args.quiet else print_progress,
        )
    except KeyboardInterrupt:  # Ctrl-C ends at once: drawing takes seconds on a busy machine
        interrupted = True
        print(
            f'tune: interrupted; the finished trials are kept in {out} (the same command '
            'resumes them and draws the convergence figure at its end)',
            file=sys.stderr,
        )
        raise
    finally:  # what the tuning wrote (also after an error), drawn
        if not interrupted:
            write_convergence_figure(out)
    print(tune_text(summary, out))
    return 0


def tune_text(summary: dict[str, Any], out: Path) -> str:
    """What ``fjr tune`` prints at the end: scores, gains, gains on a bound, files."""
    from fjr_study.tune import search_space

    if summary['best'] is None:
        return f'tune: no trial finished; {out / "tune.json"}'
    lines = [
        f'tune: {summary["trials"]} trials ({summary["ran_now"]} run now, '
        f'{summary["kept"]} kept), {summary["wall_s"]:.0f} s, sampler '
        f"{summary['sampler']}: score {summary['start_score']:.6g} (the scenario's gains) "
        f'-> {summary["best_score"]:.6g}'
    ]
    bounds = {b.name: b for b in search_space(summary['controller'], summary['search'])}
    for k, v in summary['best'].items():
        side = summary['on_bound'].get(k)
        b = bounds[k]
        note = (
            f'  <- at the {side} bound of [{b.low:g}, {b.high:g}]: the optimum may lie '
            f'beyond; widen --search {k}=LO:HI'
            if side
            else ''
        )
        lines.append(f'  {k} = {v:.6g}{note}')
    lines.append(f'  -> {out / "tuned.yaml"} (fjr simulate {out / "tuned.yaml"})')
    return '\n'.join(lines)


def _latency(args: argparse.Namespace) -> dict[str, float] | None:
    """The latency emulator's settings of --latency/--jitter/--drop (None: none)."""
    if args.latency is None and not args.jitter and not args.drop:
        return None
    return {
        'latency_s': (args.latency or 0.0) / 1e3,
        'jitter_s': args.jitter / 1e3,
        'drop': args.drop,
        'seed': args.seed,
    }


def cmd_urdf(args: argparse.Namespace) -> int:
    """The arm as a URDF robot description (fjr_robot/urdf.py).

    Links with their inertials, revolute joints, and the motors, joint springs and gears in a
    <ros2_control> block.
    """
    from fjr_robot.urdf import to_urdf
    from fjr_sim.scenario import robot_params

    text = to_urdf(robot_params(args.robot))
    if args.out is None:
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text)
        print(f'urdf written: {args.out}', file=sys.stderr)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Metrics and claims from bags, or the summary and figures of a study (fjr sweep).

    A study gets heatmaps over two varied parameters, lines over one, Monte-Carlo histograms.
    """
    from fjr_report.report import report_text, stderr_progress, write_metrics_json
    from fjr_report.study_report import is_study, study_text, write_study_report

    studies = [d for d in args.dirs if is_study(d)]
    if studies:
        if len(studies) != len(args.dirs) or len(studies) > 1:
            raise FjrError('a study directory (fjr sweep) is reported alone: give one')
        print(study_text(studies[0]))
        if args.out is not None:
            prepare_out(Path(args.out), args.force, args.dirs)
            print(f'report written: {write_study_report(studies[0], Path(args.out))}')
        return 0
    if args.out is not None:
        prepare_out(Path(args.out), args.force, args.dirs)
    progress = None if args.quiet else stderr_progress
    if progress is not None:
        progress('reading the runs and their metrics…')
    text, rows, _ = report_text(args.dirs)
    print(text)
    if args.out is not None:
        from fjr_report.run_report import write_report

        index = write_report(
            Path(args.out), args.dirs, text, rows, gif=not args.no_gif, progress=progress
        )
        print(f'report written: {index}')
    elif args.json is not None:
        write_metrics_json(rows, Path(args.json))
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run a scenario as a ROS 2 node graph."""
    from fjr_bringup.graph import manager_params_of, run_and_report

    if args.no_report and args.report_dir is not None:
        raise FjrError('--no-report and --report-dir exclude each other')
    if args.out is not None:
        prepare_out(Path(args.out), args.force, [Path(args.scenario)])
    return run_and_report(
        args.scenario,
        sets=args.sets,
        robot=args.robot,
        duration=args.duration,
        out=args.out,
        realtime=args.realtime,
        composed=args.composed,
        domain_id=args.domain_id,
        network=args.network,
        quiet=args.quiet,
        report_dir=args.report_dir,
        manager_params=manager_params_of(args.hardware, args.manager_sets),
        read_back=not args.no_report,
    )


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: Sim 1 as the lockstep node graph, recorded and reported."""
    from fjr_bringup.graph import default_graph_out, run_and_report

    out = Path(args.out) if args.out else default_graph_out('sim1')
    prepare_out(out, args.force)
    return run_and_report('sim1', duration=args.duration, out=out, report_dir=out / 'report')


def _command(
    sub: Any, name: str, summary: str, func: Callable[[argparse.Namespace], int], raw: bool = False
) -> argparse.ArgumentParser:
    """A sub-command parser: ``summary`` in the list, ``func``'s docstring as its ``--help``."""
    p = sub.add_parser(
        name,
        help=summary,
        description=func.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter if raw else argparse.HelpFormatter,
    )
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``fjr`` (one sub-command per job)."""
    parser = argparse.ArgumentParser(
        prog='fjr',
        description='Simulate and control a flexible-joint robot arm with '
        "Fateh's robust voltage control law (ROS 2 Jazzy).",
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    p = _command(sub, 'simulate', 'offline simulation (one process) into a bag', cmd_simulate)
    _scenario_arg(p)
    p.add_argument(
        '--out',
        default=None,
        metavar='DIR',
        help='output directory '
        '(default runs/<scenario>-<time>); sim2 writes one sub-directory per ε',
    )
    p.add_argument('--quiet', action='store_true', help='no progress line')
    add_force(p)
    p.add_argument(
        '--no-bag',
        action='store_true',
        help='write no bag: metrics.json and the compact record.npz only (studies)',
    )
    _latency_args(p)
    p.add_argument('--seed', type=int, default=0, help='seed of jitter and drops')

    p = _command(sub, 'run', 'run a scenario as a ROS 2 node graph', cmd_run)
    _scenario_arg(p)
    p.add_argument('--out', default=None, metavar='DIR', help='output directory')
    p.add_argument(
        '--realtime',
        action='store_true',
        help='free-running against the wall clock instead of simulated-time lockstep',
    )
    p.add_argument(
        '--composed',
        action='store_true',
        help='the controller manager: hardware (fjr/SimPlant by default) and '
        'controllers in one loop, one process (faster; docs/manager.md)',
    )
    p.add_argument(
        '--hardware',
        default=None,
        metavar='PLUGIN',
        help='with --composed: the hardware class (fjr/SimPlant, fjr/Mock, '
        'fjr/TopicBridge or package.module:Class)',
    )
    p.add_argument(
        '--manager-set',
        dest='manager_sets',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='with --composed: a controller manager parameter '
        '(hardware.params.<name>, thresholds.* ...); without it: thresholds.* only, '
        'which the plant node judges its real-time run with; repeatable',
    )
    p.add_argument(
        '--domain-id',
        type=_domain_id,
        default=None,
        metavar='ID',
        help='ROS_DOMAIN_ID to use (default: a free one in 1-101)',
    )
    p.add_argument(
        '--network',
        action='store_true',
        help='allow DDS discovery beyond localhost (default: LOCALHOST only)',
    )
    p.add_argument(
        '--report-dir', default=None, metavar='DIR', help='also write the HTML/PNG report there'
    )
    p.add_argument(
        '--no-report',
        action='store_true',
        help='write the bag only, without reading it back for the metrics tables (a long '
        'real-time run; report it later with fjr report BAG)',
    )
    p.add_argument('--quiet', action='store_true', help='no progress line')
    add_force(p)

    p = _command(sub, 'sweep', 'a grid / Monte-Carlo study of offline runs', cmd_sweep, raw=True)
    _scenario_arg(p)
    p.add_argument(
        '--vary',
        action='append',
        default=[],
        metavar='NAME=V1,V2,...',
        help='values of a parameter (NAME as in --set; a single value sets every '
        'joint of a per-joint array); repeatable: the cartesian grid',
    )
    p.add_argument(
        '--sample',
        action='append',
        default=[],
        metavar='NAME=uniform:LO:HI|normal:MU:SIGMA',
        help='a Monte-Carlo parameter; repeatable (drawn together, --samples times)',
    )
    p.add_argument(
        '--samples', type=_count, default=0, metavar='N', help='Monte-Carlo draws (per grid point)'
    )
    p.add_argument('--seed', type=int, default=0, help='seed of the Monte-Carlo draws')
    p.add_argument(
        '--out',
        default=None,
        metavar='DIR',
        help='study directory (default runs/sweep-<scenario>-<time>); give the '
        'same DIR and arguments again to resume',
    )
    _engine_args(p)
    p.add_argument(
        '--no-bag', action='store_true', help='no bag per run: metrics.json and record.npz only'
    )
    p.add_argument('--quiet', action='store_true', help='no progress line')
    add_force(p, 'DIR (start the study afresh instead of resuming it)')

    p = _command(sub, 'tune', "tune a controller's gains (Optuna; resumable)", cmd_tune, raw=True)
    _scenario_arg(p)
    p.add_argument(
        '--search',
        action='append',
        default=[],
        metavar='NAME=LO:HI[:log]',
        help='search NAME (any numeric controller parameter) in [LO, HI], on a log '
        'scale with :log; repeatable (default per controller: voltage kp=50:3000 '
        'kd=0:60 ki=0:2000 beta=0.1:20; cascade/composite the cascade.* gains)',
    )
    p.add_argument(
        '--objective',
        choices=('rms_error', 'max_error'),
        default='rms_error',
        help='worst-joint RMS or max |e| [rad] (default rms_error)',
    )
    p.add_argument(
        '--penalty',
        choices=('chatter',),
        default=None,
        help="add --penalty-weight x the worst joint's chatter [jumps/s]",
    )
    p.add_argument(
        '--penalty-weight',
        type=_non_negative,
        default=1e-3,
        metavar='W',
        help='rad per (jump/s) (default 1e-3)',
    )
    p.add_argument(
        '--sampler',
        choices=('tpe', 'cmaes', 'random', 'qmc', 'de'),
        default='tpe',
        help="Optuna TPE (default), CMA-ES, random, quasi-Monte-Carlo, or SciPy's "
        'differential evolution (de; no pruning)',
    )
    p.add_argument(
        '--trials',
        type=_count,
        default=None,
        metavar='N',
        help='trial budget (default 200, or with --maxiter: popsize x gains x '
        '(maxiter + 1)); a larger N on resume extends the tuning',
    )
    p.add_argument(
        '--batch',
        type=_count,
        default=4,
        metavar='N',
        help='trials proposed and run together (default 4; the proposals do not '
        'depend on --workers)',
    )
    p.add_argument(
        '--pruner',
        choices=('median', 'best', 'none'),
        default='median',
        help='stop a trial as soon as it cannot end better than the median '
        '(default) or the best of the finished trials',
    )
    p.add_argument(
        '--report-every',
        type=_positive_duration,
        default=1.0,
        metavar='S',
        help="simulated seconds between a trial's intermediate scores (default 1)",
    )
    p.add_argument(
        '--max-chatter',
        type=_non_negative,
        default=None,
        metavar='C',
        help='stop a trial whose worst chatter passes C jumps/s (default: never)',
    )
    p.add_argument(
        '--maxiter',
        type=_count,
        default=None,
        metavar='N',
        help='DE generations (sets the default --trials)',
    )
    p.add_argument(
        '--popsize',
        type=_count,
        default=10,
        metavar='M',
        help='DE population = M x the number of gains (default 10)',
    )
    p.add_argument(
        '--seed',
        type=int,
        default=0,
        help="seed of the sampler (and of the latency emulator's jitter and drops)",
    )
    p.add_argument(
        '--storage',
        default=None,
        metavar='URL|FILE',
        help='Optuna storage: an SQLAlchemy URL or an SQLite file (default DIR/study.db)',
    )
    p.add_argument(
        '--out',
        default=None,
        metavar='DIR',
        help='output directory; give the same DIR and arguments again to resume',
    )
    _latency_args(p)
    _engine_args(p)
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    add_force(p, 'DIR (start afresh instead of resuming; an external --storage is kept)')

    p = _command(sub, 'urdf', 'the arm as a URDF robot description', cmd_urdf)
    p.add_argument(
        '--robot',
        default=None,
        metavar='FILE',
        help='robot params file (plant: ros__parameters; default config/robot.yaml),'
        ' a URDF (printed as it is) or a scenario id',
    )
    p.add_argument('--out', default=None, metavar='FILE', help='write there (default: stdout)')

    p = _command(sub, 'report', 'metrics and paper claims from bags, or a study', cmd_report)
    add_runs_arguments(
        p,
        'bag directories or directories containing bags, or a study',
        'write report.md, figures and index.html there',
    )
    p.add_argument('--json', default=None, metavar='FILE', help='write the metrics as JSON')
    p.add_argument(
        '--no-gif',
        action='store_true',
        help='with --out: no GIF of the arm (its slowest part, seconds per run)',
    )
    p.add_argument(
        '--quiet',
        action='store_true',
        help='no progress lines on stderr (one per run and artefact)',
    )
    add_force(p, 'REPORT_DIR')

    p = _command(sub, 'demo', 'Sim 1 as the lockstep node graph, recorded and reported', cmd_demo)
    p.add_argument('--duration', type=_positive_duration, default=None, metavar='S')
    p.add_argument('--out', default=None, metavar='DIR')
    add_force(p)
    add_compare_parser(sub)
    add_export_parser(sub)
    add_domain_parser(sub)
    add_ready_parser(sub)
    add_bag_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fjr``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FjrError as exc:
        print(f'fjr: error: {exc}', file=sys.stderr)
        return ExitCode.USAGE
    except (PlantDivergedError, NonFiniteOutputError) as exc:
        # an offline run that diverged: what ran is kept (bag or record.npz), as the graph's
        # plant keeps its bag and exits 3
        print(
            f'fjr: error: the run failed: {exc} (the recording up to it is kept)', file=sys.stderr
        )
        return ExitCode.DIVERGED
    except KeyboardInterrupt:
        print('fjr: interrupted', file=sys.stderr)
        return ExitCode.INTERRUPTED


def run_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``bringup`` (= ``fjr run``)."""
    return main(['run', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    sys.exit(main())
