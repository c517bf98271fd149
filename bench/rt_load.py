"""Section ``rt_load``: the real-time manager with fjr/SimPlant with and without a CPU hog.

``python -m bench.rt_load [--duration S] [--repeat N]`` (= ``python -m bench --only rt_load``)
runs ``fjr run sim1 --composed --realtime`` (thresholds off) in four configurations, one
after the other and repeated in that order, so that each pair is measured side by side:

* ``loop_only``: SCHED_FIFO and the pinned CPU for the loop thread alone, the process's
  other threads, the trajectory node and the recorder at normal priority, synchronous
  publishing — the scheduling before issue 20's load fix
  (``realtime.other_threads_priority=0``, ``RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS``);
* ``process``: the default — the other threads SCHED_FIFO below the loop on the other CPU,
  the trajectory node and the recorder below them, asynchronous publishing
  (fjr_rt/process.py);

each without and with a CPU hog (:data:`HOGS` busy processes at normal priority, one per
CPU, for the whole run). Per run: the manager's final statistics (served fraction, missed
periods, p50/p99/max sample→command latency), the bag's completeness, and the pacing trace
(``FJR_RT_TRACE``, fjr_rt/trace.py): missed periods by cause. Both kernel warm-up
and the sleep before the busy-wait tail are in both configurations. The machine may be
shared: compare the pairs, not the values (``load_average`` per run).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np

from bench.common import log, manager_counts, print_on_a_domain, rnd
from bench.manager_bench import NO_THRESHOLDS, manager_final

#: Busy processes of the CPU hog (normal priority), one per CPU.
HOGS = os.cpu_count() or 2
CONFIGS: dict[str, tuple[dict[str, Any], dict[str, str]]] = {
    'loop_only': (
        {'realtime.other_threads_priority': 0},
        {'RMW_FASTRTPS_PUBLICATION_MODE': 'SYNCHRONOUS'},
    ),
    'process': ({}, {}),
}
#: Issue 20's targets for this run.
SERVED_MIN, P99_MAX_MS = 0.999, 0.3
#: What the progress lines and the side-by-side table show of each run.
SHOWN = (
    'served_fraction',
    'missed_periods',
    'unserved_steps',
    'latency_p99_ms',
    'bag_holds_every_served_sample',
)


def one_run(label: str, root: Path, duration: float, domain: int, hog: bool) -> dict[str, Any]:
    """One ``fjr run sim1 --composed --realtime`` of configuration ``label``."""
    from fjr_bag.bag_read import read_run
    from fjr_bringup.graph import run_graph
    from fjr_rt.trace import TRACE_ENV, summarise
    from fjr_sim.scenario import load_scenario

    params, env = CONFIGS[label]
    name = f'{label}_{"hog" if hog else "idle"}_{len(list(root.glob("*")))}'
    trace = root / f'{name}.npz'
    saved = {k: os.environ.get(k) for k in (*env, TRACE_ENV)}
    os.environ.update({**env, TRACE_ENV: str(trace)})
    hogs = (
        [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(HOGS)]
        if hog
        else []
    )
    try:
        res = run_graph(
            load_scenario('sim1'),
            root / name,
            duration,
            realtime=True,
            composed=True,
            domain_id=domain,
            echo_plant=False,
            manager_params={**NO_THRESHOLDS, **params},
        )
    except Exception as exc:  # noqa: BLE001 - reported in the JSON
        return {'error': f'{type(exc).__name__}: {str(exc)[:1500]}'}
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    load = os.getloadavg()
    run = read_run(res.bag)
    v = manager_final(run)
    # the manager's last log line has the counts even when the bag lacks its final report
    last = (root / name / 'logs' / 'controller_manager.log').read_text(errors='replace')
    c = manager_counts(last) or {'served_periods': 0, 'periods': 0, 'missed_periods': 0}
    served, periods, missed = c['served_periods'], c['periods'], c['missed_periods']
    steps = periods - missed
    commands = [run.counts.get(f'/{j}/voltage_command', 0) for j in run.joint_names]

    def f(key: str) -> float | None:
        return rnd(float(v[key]), 4) if key in v else None

    out: dict[str, Any] = {
        'periods': periods,
        'steps': steps,
        'served_fraction': rnd(served / periods, 5) if periods else None,
        'missed_periods': missed,
        'unserved_steps': steps - served,
        'latency_p50_ms': f('latency.p50_ms'),
        'latency_p99_ms': f('latency.p99_ms'),
        'latency_max_ms': f('latency.max_ms'),
        'execution_time_max_ms': f('execution_time.max_ms'),
        'bag_has_the_final_report': bool(v),
        'bag_holds_every_served_sample': bool(run.t.size >= steps and min(commands) >= served),
        'bag_samples': int(run.t.size),
        'load_average_1min_after': rnd(load[0], 2),
    }
    if trace.exists():
        s = summarise(np.load(trace), 1_000_000)
        out['trace'] = {
            k: s.get(k)
            for k in (
                'missed_periods',
                'missed_periods_by_cause',
                'unserved_in_first_s',
                'step_ms',
                'publish_ms',
                'wake_late_ms',
                'step_blocked_steps',
            )
        }
    return out


def run(
    quick: bool, domain: int, duration: float | None = None, repeat: int = 1
) -> dict[str, Any]:
    """The section: every configuration without and with the hog, ``repeat`` rounds."""
    duration = duration or (3.0 if quick else 20.0)
    root = Path(tempfile.mkdtemp(prefix='fjr-bench-rtload-'))
    runs: dict[str, list[dict[str, Any]]] = {}
    for r in range(repeat):
        for hog in (False, True):
            for label in CONFIGS:
                key = f'{label}_{"hog" if hog else "idle"}'
                log(f'rt_load round {r + 1}/{repeat}: {key}, {duration:g} s')
                try:
                    res = one_run(label, root, duration, domain, hog)
                except Exception as exc:  # noqa: BLE001 - one failed run must not hide the rest
                    res = {'error': f'{type(exc).__name__}: {str(exc)[:1500]}'}
                runs.setdefault(key, []).append(res)
                log(f'rt_load {key}: {json.dumps({k: res.get(k) for k in SHOWN})}')
    table = []
    for key, rs in runs.items():
        ok = [x for x in rs if 'error' not in x]
        table.append(
            {
                'run': key,
                **{k: [x[k] for x in ok] for k in SHOWN},
                'met': bool(ok)
                and all(
                    (x['served_fraction'] or 0) >= SERVED_MIN
                    and x['latency_p99_ms'] is not None
                    and x['latency_p99_ms'] <= P99_MAX_MS
                    for x in ok
                ),
            }
        )
    return {
        'root': str(root),
        'duration_s': duration,
        'hog_processes': HOGS,
        'cpus': os.cpu_count(),
        'runs': runs,
        'side_by_side': table,
        'target': f'served >= {SERVED_MIN}, p99 sample->command <= {P99_MAX_MS} ms',
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point: the JSON document on stdout."""
    ap = argparse.ArgumentParser(
        prog='python -m bench.rt_load', description=__doc__.split('\n\n')[0]
    )
    ap.add_argument('--duration', type=float, default=20.0, help='each run [s]')
    ap.add_argument('--repeat', type=int, default=1, help='rounds of the four runs')
    a = ap.parse_args(argv)
    return print_on_a_domain(lambda did: run(False, did, a.duration, a.repeat))


if __name__ == '__main__':
    sys.exit(main())
