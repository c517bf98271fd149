"""``python -m bench.read_bench [--reads N] [--rounds R] [--paired | --against TREE ...]``.

SimPlant's read, and with ``--manager`` the manager's real-time run, old against new.

The cost of ``fjr/SimPlant``'s real-time ``read`` (ROS-free, the manager's common case): a
read every period, each period with three commands switching part-way through it (three
one-joint writes at random instants, as the controllers' commands arrive), the read timed
alone (``time.perf_counter_ns``, the garbage collector off). Reports p50 / mean / p99 [µs]
of the reads, and the steal of the CPUs over the run (``/proc/stat``).

``--paired``: in one process, the compiled read against the Python reference path
(``SimPlant.compiled_read = False``), read by read (see :func:`measure`).

``--against TREE``: the same measurement of another checkout of the project (e.g. the commit
before a change, ``git archive COMMIT | tar -x -C TREE``), interleaved with this one's in
separate processes (this tree, the other, this, …), ``--rounds`` of each; JSON on stdout.
``--manager S``: each round also runs ``fjr run sim1 --realtime --composed --duration S``
(the manager with fjr/SimPlant, thresholds off as in ``bench.manager_bench``) of each tree,
and reports its final statistics (sample→command latency p50 / p99 / max, served fraction,
execution time) and the steal over the run.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _steal_s() -> float:
    with open('/proc/stat') as f:
        return sum(
            float(line.split()[8]) / os.sysconf('SC_CLK_TCK')
            for line in f
            if line.startswith('cpu') and line[3].isdigit()
        )


def _stats(took_ns: Any) -> dict[str, float]:
    import numpy as np

    us = took_ns / 1e3
    return {
        'read_p50_us': round(float(np.percentile(us, 50)), 2),
        'read_mean_us': round(float(us.mean()), 2),
        'read_p99_us': round(float(np.percentile(us, 99)), 2),
    }


def measure(reads: int, scenario: str = 'sim1', seed: int = 1, paired: bool = False) -> Any:
    """Time ``reads`` reads of a real-time SimPlant of ``scenario`` (module docstring).

    ``paired``: two SimPlants in this process given the same writes, one reading through
    the compiled path, the other through the Python reference (``compiled_read = False``),
    their reads alternating (which goes first too), so both see the same moments of the
    machine; also the median of the per-read ratios.
    """
    import numpy as np

    from fjr_msgs_py.convert import period_ns
    from fjr_plant.hardware import SimPlant
    from fjr_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    pns = period_ns(sc.control_period)
    plants = [
        SimPlant.from_params(sc.plant_params(), sc.control_period, 'realtime')
        for _ in range(2 if paired else 1)
    ]
    if paired:
        plants[1].compiled_read = False
    n = plants[0].info.n
    rng = np.random.default_rng(seed)
    offsets = np.sort(rng.integers(1, pns, size=(reads, 3)), axis=1)
    volts = rng.normal(0.0, 3.0, size=(reads, 3))
    t0 = 10**12
    for hw in plants:
        hw.read(t0, pns)
    took = np.empty((len(plants), reads), dtype=np.int64)
    steal0 = _steal_s()
    gc.disable()
    for i in range(reads):
        base = t0 + i * pns
        for s in range(3):
            v = np.zeros(n)
            v[s % n] = volts[i, s]
            for hw in plants:
                hw.write(int(base + offsets[i, s]), pns, v, joints=(s % n,))
        for p in range(len(plants)) if i % 2 == 0 else reversed(range(len(plants))):
            a = time.perf_counter_ns()
            plants[p].read(base + pns, pns)
            took[p, i] = time.perf_counter_ns() - a
    gc.enable()
    steal = round(_steal_s() - steal0, 2)
    if paired:
        assert np.array_equal(plants[0].core.x, plants[1].core.x)
        return {
            'reads': reads,
            'compiled': _stats(took[0]),
            'python': _stats(took[1]),
            'median_ratio_python_to_compiled': round(float(np.median(took[1] / took[0])), 3),
            'steal_s': steal,
        }
    return {
        'reads': reads,
        **_stats(took[0]),
        'steal_s': steal,
        'state_sum': float(plants[0].core.x.sum()),  # the same physics in both trees
    }


def _child(tree: Path, reads: int) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), '--child', '--reads', str(reads)],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(out.stdout))


def _manager(tree: Path, duration: float, out: Path) -> dict[str, Any]:
    from bench.manager_bench import NO_THRESHOLDS, manager_final
    from fjr_bag.bag_read import read_run

    sets = [a for k, v in NO_THRESHOLDS.items() for a in ('--manager-set', f'{k}={v}')]
    cmd = ['run', 'sim1', '--realtime', '--composed', '--duration', str(duration)]
    env = dict(os.environ, PYTHONPATH=str(tree))
    steal0 = _steal_s()
    subprocess.run(
        [sys.executable, '-m', 'fjr_bringup.cli', *cmd, '--no-report', '--quiet', '--force']
        + ['--out', str(out), *sets],
        env=env,
        cwd=tree,
        capture_output=True,
        check=True,
        timeout=600,
    )
    final = manager_final(read_run(out / 'bag'))
    keys = ('served_fraction', 'latency.p50_ms', 'latency.p99_ms', 'latency.max_ms')
    return {
        **{k: float(final[k]) for k in (*keys, 'execution_time.mean_ms')},
        'steal_s': round(_steal_s() - steal0, 2),
    }


def main(argv: list[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(
        prog='python -m bench.read_bench', description=__doc__.split('\n\n')[0]
    )
    ap.add_argument('--reads', type=int, default=5000, help='reads per measurement')
    ap.add_argument('--rounds', type=int, default=3, help='measurements per tree')
    ap.add_argument('--against', type=Path, help='another checkout, measured interleaved')
    ap.add_argument('--manager', type=float, help='also the manager, S simulated seconds')
    ap.add_argument(
        '--paired', action='store_true', help='in one process, compiled against Python path'
    )
    ap.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.reads)))
        return 0
    if args.paired:
        doc = {'started': time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}
        doc['rounds'] = [measure(args.reads, paired=True) for _ in range(args.rounds)]
        doc['load_average'] = os.getloadavg()
        print(json.dumps(doc, indent=1))
        return 0
    trees = {'this': ROOT} | ({'against': args.against.resolve()} if args.against else {})
    doc: dict[str, Any] = {name: [] for name in trees}
    doc |= {f'{name}_manager': [] for name in trees if args.manager}
    doc['started'] = time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())
    out = Path(tempfile.mkdtemp(prefix='fjr-read-bench-'))
    for r in range(args.rounds):
        for name, tree in trees.items():
            print(f'[read_bench] round {r + 1}/{args.rounds}: {name} ({tree})', file=sys.stderr)
            doc[name].append(_child(tree, args.reads))
            if args.manager:
                doc[f'{name}_manager'].append(_manager(tree, args.manager, out / name))
    doc['load_average'] = os.getloadavg()
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
