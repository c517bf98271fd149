"""Sections ``realtime`` and ``latency_budget``: the targets of the real-time issue.

``realtime`` runs, each alone, as ``fjr run`` does (``run_graph``), on a domain of our own:

* lockstep, 10 s of sim1, composed and six processes: the whole command's wall time
  (start-up included: the CLI is timed as a subprocess) and bit-identity with the offline
  simulator;
* real time at 1 kHz, 20 s, composed (plant and controllers in one loop) and six processes:
  periods served (every joint's command for sample k arrived before t_{k+1}), sample→command
  latency p50/p99/max (plant's whole-run figures), per-joint max |e| against the offline
  (= lockstep) run of the same length, and chatter (jumps > 2 V per second, t >= 1 s).

``latency_budget`` runs the offline latency emulator (``fjr simulate --latency``): tracking and
chatter of sim1 (10 s) against latency 0-1.5 ms and against ε, plus a figure.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from bench.common import log, rnd
from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_sim.latency import LatencyModel
from fjr_sim.metrics import run_metrics
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

LATENCIES_MS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5)
EPSILONS_S = (0.0005, 0.001, 0.002)


def _joint_figures(metrics: dict[str, Any]) -> dict[str, dict[str, float]]:
    return {
        j: {
            'max_abs_error_rad': rnd(m['max_abs_error_rad'], 5),
            'chattering_steps_per_s': rnd(m['chattering_steps_per_s'], 3),
            'saturated_fraction': rnd(m['saturated_fraction'], 4),
        }
        for j, m in metrics['joints'].items()
    }


def _offline(duration: float, root: Path, label: str, **sets: Any) -> dict[str, Any]:
    sc = load_scenario('sim1', [f'{k}={v}' for k, v in sets.items()])
    res = simulate(sc, root / label, duration)
    return res.metrics


def _plant_final(run: Any) -> dict[str, str]:
    """The plant's final report, or the controller manager's in the plant's key names."""
    from bench.manager_bench import manager_final

    final = [
        d
        for d in run.diagnostics
        if d['name'] == 'plant' and d['message'].startswith('run complete')
    ]
    if final:
        return final[-1]['values']
    v = manager_final(run)
    return {
        **v,
        'missed_steps': v.get('missed_periods', 0),
        **{f'latency_{q}_ms': v.get(f'latency.{q}_ms', 'nan') for q in ('p50', 'p99', 'max')},
    }


def _cli_wall(args: list[str], env: dict[str, str]) -> tuple[float, int, str]:
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, '-m', 'fjr_bringup.cli', *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    return time.monotonic() - t0, proc.returncode, proc.stderr[-2000:]


def run_realtime(quick: bool, domain: int) -> dict[str, Any]:
    """The three target groups of the real-time issue."""
    root = Path(tempfile.mkdtemp(prefix='fjr-bench-rt-'))
    out: dict[str, Any] = {'root': str(root)}
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    lock_s = 2.0 if quick else 10.0
    rt_s = 3.0 if quick else 20.0
    # -- lockstep: whole command, bit-identity --------------------------------------------
    offline = root / 'offline_lock'
    simulate(load_scenario('sim1'), offline, lock_s)
    ref = read_run(offline / 'bag')
    lock: dict[str, Any] = {'duration_s': lock_s}
    for label, extra in (('composed', ['--composed']), ('separate', [])):
        d = root / f'lock_{label}'
        log(f'lockstep {label}: fjr run sim1 --duration {lock_s:g} {" ".join(extra)}')
        wall, code, err = _cli_wall(
            [
                'run',
                'sim1',
                '--duration',
                str(lock_s),
                '--out',
                str(d),
                '--domain-id',
                str(domain),
                '--quiet',
                *extra,
            ],
            env,
        )
        entry: dict[str, Any] = {'whole_command_wall_s': rnd(wall), 'exit_code': code}
        if code == 0:
            run = read_run(d / 'bag')
            entry['bit_identical_to_simulate'] = bool(
                np.array_equal(run.theta, ref.theta) and np.array_equal(run.voltage, ref.voltage)
            )
        else:
            entry['stderr_tail'] = err
        lock[label] = entry
    out['lockstep'] = lock
    # -- real time --------------------------------------------------------------------------
    base = _offline(rt_s, root, 'offline_rt')
    base_j = _joint_figures(base)
    out['offline_reference'] = {'duration_s': rt_s, 'joints': base_j}
    rt: dict[str, Any] = {}
    for label, composed in (('composed', True), ('separate', False)):
        log(f'real time {label}: {rt_s:g} s')
        t0 = time.monotonic()
        try:
            res = run_graph(
                load_scenario('sim1'),
                root / f'rt_{label}',
                rt_s,
                realtime=True,
                composed=composed,
                domain_id=domain,
                echo_plant=False,
                manager_params=NO_THRESHOLDS,  # measured here, judged against the targets
            )
        except Exception as exc:  # noqa: BLE001 - reported in the JSON
            rt[label] = {
                'error': f'{type(exc).__name__}: {str(exc)[:1500]}',
                'wall_s': rnd(time.monotonic() - t0),
            }
            continue
        run = read_run(res.bag)
        final = _plant_final(run)
        joints = _joint_figures(run_metrics(run))
        rt[label] = {
            'wall_s': rnd(res.wall_s),
            'periods': int(final.get('periods', 0)),
            'served_fraction': rnd(float(final.get('served_fraction', 'nan')), 5),
            'missed_samples': int(final.get('missed_steps', 0)),
            'latency_p50_ms': rnd(float(final.get('latency_p50_ms', 'nan')), 4),
            'latency_p99_ms': rnd(float(final.get('latency_p99_ms', 'nan')), 4),
            'latency_max_ms': rnd(float(final.get('latency_max_ms', 'nan')), 4),
            'per_joint': {
                j: {
                    **joints[j],
                    'max_abs_error_ratio_to_lockstep': rnd(
                        joints[j]['max_abs_error_rad'] / base_j[j]['max_abs_error_rad'], 4
                    ),
                    'skipped_samples': int(final.get(f'skipped_samples.{j}', 0)),
                    'late_commands': int(final.get(f'late_commands.{j}', 0)),
                    'latency_p99_ms': rnd(float(final.get(f'latency_p99_ms.{j}', 'nan')), 4),
                }
                for j in joints
            },
        }
    out['realtime'] = rt
    return out


def run_latency_budget(quick: bool) -> dict[str, Any]:
    """Offline latency emulator: sim1 against latency and ε; a figure."""
    root = Path(tempfile.mkdtemp(prefix='fjr-bench-lat-'))
    duration = 2.0 if quick else 10.0
    rows = []
    for eps in EPSILONS_S:
        sc = load_scenario('sim1', [f'control_period_s={eps}'])
        for lat in LATENCIES_MS:
            label = f'eps{eps}_lat{lat}'
            model = LatencyModel(latency_s=lat / 1e3) if lat else None
            res = simulate(sc, root / label, duration, latency=model)
            j = _joint_figures(res.metrics)
            rows.append(
                {
                    'eps_s': eps,
                    'latency_ms': lat,
                    'max_abs_error_rad': {k: v['max_abs_error_rad'] for k, v in j.items()},
                    'chattering_steps_per_s': {
                        k: v['chattering_steps_per_s'] for k, v in j.items()
                    },
                }
            )
            log(
                f'latency budget: ε = {eps} s, latency {lat} ms: '
                f'{json.dumps(rows[-1]["max_abs_error_rad"])}'
            )
    jitter = []
    for drop in (0.0, 0.3):
        res = simulate(
            load_scenario('sim1'),
            root / f'jit_{drop}',
            duration,
            latency=LatencyModel(latency_s=2e-4, jitter_s=6e-4, drop=drop, seed=1),
        )
        j = _joint_figures(res.metrics)
        jitter.append({'latency_ms': '0.2-0.8 uniform', 'drop': drop, 'joints': j})
    fig = _figure(
        rows, Path(__file__).resolve().parents[1] / 'docs' / 'img' / 'latency_budget.png'
    )
    return {'duration_s': duration, 'rows': rows, 'jitter': jitter, 'figure': fig}


def _figure(rows: list[dict[str, Any]], path: Path) -> str:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for eps in EPSILONS_S:
        rs = [r for r in rows if r['eps_s'] == eps]
        lat = [r['latency_ms'] for r in rs]
        a1.plot(
            lat,
            [max(r['max_abs_error_rad'].values()) for r in rs],
            'o-',
            label=f'ε = {eps * 1e3:g} ms',
        )
        a2.plot(
            lat,
            [max(r['chattering_steps_per_s'].values()) for r in rs],
            'o-',
            label=f'ε = {eps * 1e3:g} ms',
        )
    a1.set_xlabel('sample → command latency [ms]')
    a1.set_ylabel('max |e| over joints [rad]')
    a2.set_xlabel('sample → command latency [ms]')
    a2.set_ylabel('chatter: jumps > 2 V per s (worst joint)')
    a2.set_yscale('symlog', linthresh=1.0)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend()
    fig.suptitle('Sim 1 (offline latency emulator): what latency the voltage law tolerates')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
