"""Sections ``graph_lockstep`` and ``graph_realtime``: the ROS 2 node graph of sim1, run with
``fjr_bringup.graph.run_graph`` exactly as ``fjr run`` does, on a domain of our own.

Real-time factor (RTF) is simulated seconds per wall second, given two ways:

* ``rtf_stepping``: over the stepping phase only (the plant's own clock, from its final
  diagnostics / log line: first published state to last step) — the steady-state figure.
* ``rtf_total``: duration / ``GraphResult.wall_s`` (process start-up, discovery and shutdown
  included), what ``fjr run`` prints.

Latency and round trip come from the plant's ``/diagnostics`` (windowed p50/p99/max over each
``progress_period_s``, which the benchmark sets to 0.5 s): ``latency`` is the time the plant
spends per step (integrate + publish), ``round_trip`` the time from publishing state k to holding
every command for step k. CPU per node is sampled from /proc while the run is in progress.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import statistics
import tempfile
import time
from typing import Any

import numpy as np

from bench.common import ChildCpuSampler, children_rusage_s, log, ratio, rnd, summarize
from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_sim.scenario import Scenario, load_scenario

PROGRESS_PERIOD_S = 0.5


def bench_scenario(name: str = 'sim1') -> Scenario:
    """sim1 with a shorter diagnostics window (more timing windows in a short run)."""
    s = load_scenario(name)
    params = {k: dict(v) for k, v in s.params.items()}
    params.setdefault('plant', {})['progress_period_s'] = PROGRESS_PERIOD_S
    return Scenario(s.name, s.files, params)


def _f(x: Any) -> float | None:
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def _windows(diags: list[dict[str, Any]], prefix: str) -> dict[str, Any] | None:
    rows = [d['values'] for d in diags if f'{prefix}_p50_ms' in d['values']]
    if not rows:
        return None
    p50 = [_f(r[f'{prefix}_p50_ms']) for r in rows]
    p99 = [_f(r[f'{prefix}_p99_ms']) for r in rows]
    mx = [_f(r[f'{prefix}_max_ms']) for r in rows]
    return {
        'p50_ms': rnd(statistics.median(p50)),
        'p99_ms_median_of_windows': rnd(statistics.median(p99)),
        'p99_ms_worst_window': rnd(max(p99)),
        'max_ms': rnd(max(mx)),
        'windows': len(rows),
    }


_COMPLETE = re.compile(r'run complete: ([0-9.]+) s simulated in ([0-9.]+) s wall')
_COMPLETE_RT = re.compile(
    r'run complete: ([0-9.]+) s at real time, \d+ of \d+ periods served, '
    r'(\d+) samples missed'
)


def _stepping(out_dir: Path, diags: list[dict[str, Any]], composed: bool) -> dict[str, Any]:
    """Simulated and wall seconds of the stepping phase (plant's final report or its log)."""
    for d in reversed(diags):
        if d['message'].startswith('run complete'):
            v = d['values']
            return {
                'sim_s': _f(v.get('sim_time_s')),
                'wall_s': _f(v.get('wall_time_s')),
                'source': 'final /diagnostics',
            }
    log_file = out_dir / 'logs' / ('controller_manager.log' if composed else 'plant.log')
    try:
        text = log_file.read_text(errors='replace')
    except OSError:
        text = ''
    m = _COMPLETE.search(text)
    if m:
        return {'sim_s': float(m.group(1)), 'wall_s': float(m.group(2)), 'source': 'plant log'}
    last = [d for d in diags if 'wall_time_s' in d['values']]
    if last:
        v = last[-1]['values']
        return {
            'sim_s': _f(v.get('sim_time_s')),
            'wall_s': _f(v.get('wall_time_s')),
            'source': 'last progress /diagnostics (partial)',
        }
    return {'sim_s': None, 'wall_s': None, 'source': 'none'}


def graph_run(
    scenario: Scenario,
    duration: float,
    domain: int,
    realtime: bool,
    composed: bool,
    root: Path,
    label: str,
) -> dict[str, Any]:
    """One run_graph call with CPU sampling; returns its figures (or an error)."""
    out_dir = root / label
    log(
        f'{label}: run_graph({scenario.name}, {duration:g} s, realtime={realtime}, '
        f'composed={composed}) on ROS_DOMAIN_ID {domain}'
    )
    ru0 = children_rusage_s()
    t0 = time.monotonic()
    try:
        with ChildCpuSampler(0.1) as sampler:
            res = run_graph(
                scenario,
                out_dir,
                duration,
                realtime=realtime,
                composed=composed,
                domain_id=domain,
                echo_plant=False,
                manager_params=NO_THRESHOLDS if realtime else None,
            )
    except Exception as exc:  # noqa: BLE001 - reported in the JSON
        return {
            'error': f'{type(exc).__name__}: {str(exc)[:1500]}',
            'wall_s': rnd(time.monotonic() - t0),
        }
    cpu_children = children_rusage_s() - ru0
    run = read_run(res.bag)
    diags = [d for d in run.diagnostics if d['name'] in ('plant', 'controller_manager')]
    step = _stepping(out_dir, diags, composed)
    out: dict[str, Any] = {
        'duration_s': duration,
        'wall_s': rnd(res.wall_s),
        'rtf_total': rnd(duration / res.wall_s),
        'stepping_sim_s': rnd(step['sim_s']),
        'stepping_wall_s': rnd(step['wall_s']),
        'stepping_source': step['source'],
        'rtf_stepping': rnd(step['sim_s'] / step['wall_s'])
        if step['sim_s'] and step['wall_s']
        else None,
        'startup_and_shutdown_s': rnd(res.wall_s - step['wall_s']) if step['wall_s'] else None,
        'latency_ms': _windows(diags, 'latency'),
        'round_trip_ms': _windows(diags, 'round_trip'),
        'cpu_s_all_processes': rnd(cpu_children, 3),
        'cpu_s_per_sim_s': rnd(cpu_children / duration, 3),
        'cpu_per_node': sampler.summary(step['wall_s']),
        'messages_recorded': sum(run.counts.values()),
    }
    if step['sim_s'] and step['wall_s']:
        out['wall_us_per_step_stepping'] = rnd(
            step['wall_s'] / (step['sim_s'] / scenario.control_period) * 1e6
        )
    if realtime:
        out.update(_realtime_figures(run, diags, out_dir, scenario.control_period))
    return out


def _realtime_figures(
    run: Any, diags: list[dict[str, Any]], out_dir: Path, eps: float
) -> dict[str, Any]:
    t = np.asarray(run.t, dtype=float)
    out: dict[str, Any] = {}
    if t.size > 2:
        dt_ms = np.diff(t) * 1e3
        out['achieved_rate_hz'] = rnd((t.size - 1) / (t[-1] - t[0]))
        out['nominal_rate_hz'] = rnd(1.0 / eps)
        out['sample_interval_ms'] = summarize(dt_ms.tolist())
        out['sample_intervals_over_1_5_eps'] = int(np.sum(dt_ms > 1.5e3 * eps))
    missed = None
    steps = None
    for d in reversed(diags):
        if d['message'].startswith('run complete'):
            m = _COMPLETE_RT.search(d['message'])
            if m:
                missed = int(m.group(2))
            steps = int(_f(d['values'].get('step')) or 0)
            break
    if missed is None:
        try:
            m = _COMPLETE_RT.search((out_dir / 'logs' / 'plant.log').read_text(errors='replace'))
        except OSError:
            m = None
        if m:
            missed = int(m.group(2))
            steps = round(float(m.group(1)) / eps)
    if missed is None:
        rows = [d['values'] for d in diags if 'missed_steps' in d['values']]
        if rows:
            missed = int(_f(rows[-1]['missed_steps']) or 0)
            steps = int(_f(rows[-1]['step']) or 0)
    out['missed_steps'] = missed
    out['steps_executed'] = steps
    out['missed_fraction'] = (
        rnd(missed / (missed + steps), 3) if missed is not None and steps else None
    )
    return out


def run_lockstep(quick: bool, domain: int) -> dict[str, Any]:
    """The ``graph_lockstep`` section: separate processes vs composed, sim1."""
    duration = 0.3 if quick else 2.0
    scenario = bench_scenario()
    with tempfile.TemporaryDirectory(prefix='fjr-bench-graph-') as tmp:
        sep = graph_run(scenario, duration, domain, False, False, Path(tmp), 'lockstep_separate')
        comp = graph_run(scenario, duration, domain, False, True, Path(tmp), 'lockstep_composed')
    return {
        'what': 'sim1 lockstep node graph (run_graph): separate processes vs composed (one '
        'process, one SingleThreadedExecutor)',
        'separate': sep,
        'composed': comp,
        'ratio_rtf_stepping_composed_over_separate': ratio(
            comp.get('rtf_stepping'), sep.get('rtf_stepping')
        ),
        'ratio_rtf_total_composed_over_separate': ratio(
            comp.get('rtf_total'), sep.get('rtf_total')
        ),
    }


def run_realtime(quick: bool, domain: int) -> dict[str, Any]:
    """The ``graph_realtime`` section: sim1 against the wall clock at 1 kHz."""
    duration = 1.0 if quick else 3.0
    scenario = bench_scenario()
    with tempfile.TemporaryDirectory(prefix='fjr-bench-graph-') as tmp:
        rt = graph_run(scenario, duration, domain, True, False, Path(tmp), 'realtime_separate')
    return {
        'what': 'sim1 real-time node graph (run_graph realtime=True, separate processes): '
        'plant on a 1 kHz wall timer',
        'separate': rt,
        'executor': os.environ.get('FJR_EXECUTOR', 'events (project default)'),
    }
