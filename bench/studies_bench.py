"""Section ``studies``: the offline path and ``fjr sweep`` as a user runs them (whole commands).

* ``simulate``: ``fjr simulate sim1`` (20 s simulated), whole command wall time, with the bag
  and with ``--no-bag``; warm (median of 3, numba cache filled) and cold (an empty
  ``NUMBA_CACHE_DIR``: every kernel compiled); plus, in one process side by side, the loop
  of the compiled path (``simulate``) against the step-by-step loop (``simulate_to_bag``),
  which the latency emulator still uses.
* ``sweep``: ``fjr sweep sim1 --duration 5`` over a 64-run grid (kp × J × β, 4 × 4 × 4) with
  ``--no-bag`` on the local pool (every core), then the same study through a local Dask
  scheduler and two single-threaded workers (``dask scheduler`` / ``dask worker`` on
  127.0.0.1), and whether the two ``results.csv`` agree (every column but ``wall_s``).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from bench.common import log, ratio, rnd

FJR = str(Path(sys.executable).with_name('fjr'))
DASK = str(Path(sys.executable).with_name('dask'))
GRID = [
    '--vary',
    'kp=300,500,700,900',
    '--vary',
    'motor.rotor_inertia_kgm2=1e-5,5e-5,1e-4,2e-4',
    '--vary',
    'beta=0.5,1,2,4',
]


def _timed(cmd: list[str], env: dict[str, str] | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t0


def _simulate(tmp: Path, quick: bool) -> dict[str, Any]:
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate, simulate_to_bag

    duration = '5' if quick else '20'
    out: dict[str, Any] = {'sim_s': float(duration)}
    for label, extra in (('bag', []), ('no_bag', ['--no-bag'])):
        walls = []
        for i in range(3):
            d = tmp / f'sim-{label}-{i}'
            walls.append(
                _timed(
                    [
                        FJR,
                        'simulate',
                        'sim1',
                        '--duration',
                        duration,
                        '--quiet',
                        '--out',
                        str(d),
                        *extra,
                    ]
                )
            )
            shutil.rmtree(d)
        out[f'whole_command_{label}_warm_s'] = rnd(statistics.median(walls), 3)
        env = {**os.environ, 'NUMBA_CACHE_DIR': str(tmp / f'numba-cold-{label}')}
        out[f'whole_command_{label}_cold_s'] = rnd(
            _timed(
                [
                    FJR,
                    'simulate',
                    'sim1',
                    '--duration',
                    duration,
                    '--quiet',
                    '--out',
                    str(tmp / f'cold-{label}'),
                    *extra,
                ],
                env,
            ),
            2,
        )
        log(
            f'simulate {label}: warm {out[f"whole_command_{label}_warm_s"]} s, cold '
            f'{out[f"whole_command_{label}_cold_s"]} s'
        )
    sc = load_scenario('sim1')
    dur = float(duration)
    simulate(sc, tmp / 'warm', 0.01)
    t0 = time.perf_counter()
    simulate(sc, tmp / 'fast', dur)
    fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    simulate_to_bag(sc, tmp / 'slow' / 'bag', dur)
    slow = time.perf_counter() - t0
    out['in_process'] = {
        'compiled_simulate_s': rnd(fast, 3),
        'step_by_step_loop_s': rnd(slow, 3),
        'ratio_step_by_step_over_compiled': rnd(ratio(slow, fast), 2),
    }
    return out


def _rows(path: Path) -> list[list[str]]:
    rows = list(csv.reader(path.open()))
    wall = rows[0].index('wall_s')
    return [r[:wall] + r[wall + 1 :] for r in rows]


def _sweep(tmp: Path, quick: bool) -> dict[str, Any]:
    duration = '1' if quick else '5'
    base = [FJR, 'sweep', 'sim1', '--duration', duration, *GRID, '--no-bag', '--quiet']
    local = tmp / 'sweep-local'
    wall_local = _timed([*base, '--out', str(local)])
    log(f'sweep 64 runs local: {wall_local:.1f} s')
    out: dict[str, Any] = {
        'runs': 64,
        'sim_s_per_run': float(duration),
        'workers_local': os.cpu_count(),
        'local_whole_command_s': rnd(wall_local, 2),
    }
    sched_file = tmp / 'scheduler.json'
    procs = [
        subprocess.Popen(
            [
                DASK,
                'scheduler',
                '--host',
                '127.0.0.1',
                '--port',
                '0',
                '--no-dashboard',
                '--scheduler-file',
                str(sched_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 120
        address = None
        while address is None and time.monotonic() < deadline:
            try:
                address = json.loads(sched_file.read_text())['address']
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        if address is None:
            raise RuntimeError('the Dask scheduler did not write its address in 120 s')
        procs.append(
            subprocess.Popen(
                [
                    DASK,
                    'worker',
                    address,
                    '--nworkers',
                    '2',
                    '--nthreads',
                    '1',
                    '--no-dashboard',
                    '--local-directory',
                    str(tmp / 'dask-worker'),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        from dask.distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=180)
        remote = tmp / 'sweep-dask'
        wall_dask = _timed([*base, '--out', str(remote), '--scheduler', address])
        log(f'sweep 64 runs on Dask: {wall_dask:.1f} s')
        out['dask_whole_command_s'] = rnd(wall_dask, 2)
        out['dask_workers'] = 2
        out['dask_results_identical_to_local'] = _rows(local / 'results.csv') == _rows(
            remote / 'results.csv'
        )
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
    return out


def run(quick: bool) -> dict[str, Any]:
    """The section's JSON."""
    with tempfile.TemporaryDirectory(prefix='fjr-bench-studies-') as d:
        tmp = Path(d)
        return {'simulate': _simulate(tmp, quick), 'sweep': _sweep(tmp, quick)}
