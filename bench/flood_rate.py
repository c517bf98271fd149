"""``python -m bench.flood_rate [--pairs N] [--duration S] [--hog] [--graph G] [--mode M]``:
the loop's rate under a garbage flood, side by side with the rate without it, in one JSON.

``sim1`` (``foreign_publishers=warn``) as the composed controller manager (``--graph
composed``, default), the six processes (``processes``) or both, in lockstep, real time
(``--mode realtime``) or both, each without and with the floods of
``test_warn_a_garbage_flood_leaves_the_lockstep_run_bit_identical`` (garbage JointState at
3 000/s on ``/joint_states`` and 2 000/s on ``/joint2/voltage_command``, from
``test/foreign_publisher.py``, which also subscribe ``/joint_states``), optionally with one
busy process (``--hog``). One warm-up run first; within a pair the order alternates (no
flood first, then flood first), so that a drift of the machine's load shows in both columns.
Lockstep: the loop's step rate (its final report: steps / ``wall_time_s``); real time: the
served fraction (periods every controller answered). Prints one JSON line per run on stderr
and one JSON document on stdout: per graph and mode the values of each pair, the ratios
flood / no flood, the floods' achieved rates and issue 23's floor judged for the manager
(lockstep: step rate ratio >= 0.5 in every pair; real time: >= 99 % served with the flood).
Figures on a shared machine are noisy: compare the pairs of one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

from bench.common import manager_counts
from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_bringup.rosenv import lease_domain, ros_env
from fjr_msgs_py.errors import FjrError
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_sim.scenario import load_scenario

INTRUDER = Path(__file__).resolve().parents[1] / 'test' / 'foreign_publisher.py'
FLOODS = (
    ('/joint_states', 3000, 'flood_states'),
    ('/joint2/voltage_command', 2000, 'flood_commands'),
)
#: Issue 23's floor for the controller manager under a flood.
LOCKSTEP_FLOOR = 0.5  # of the step rate without the flood
REALTIME_FLOOR = 0.99  # periods served


def _flood(env: dict[str, str], topic: str, rate: int, name: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, str(INTRUDER), topic, str(rate), 'garbage', name, 'listen'],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == 'publishing'
    return proc


def _stop_flood(proc: subprocess.Popen[str]) -> float:
    """SIGTERM one flood; its achieved rate [messages/s] (its last line: ``sent N in S s``)."""
    proc.terminate()
    out = proc.communicate(timeout=30)[0].split()
    try:
        return float(out[-4]) / float(out[-2])
    except (IndexError, ValueError, ZeroDivisionError):
        return float('nan')


def run_once(
    root: Path,
    domain: int,
    flood: bool,
    duration: float,
    composed: bool = True,
    realtime: bool = False,
) -> dict[str, Any]:
    """One run: ``value`` (lockstep: steps per wall second; real time: served fraction from
    the loop's final log line), the floods' achieved rates [1/s] and the graph's error."""
    env = ros_env(domain)
    floods = [_flood(env, *f) for f in FLOODS] if flood else []
    error = ''
    try:
        sets = ['foreign_publishers=warn']
        if not realtime and not composed:
            sets.append(f'plant:lockstep.min_subscribers={1 + len(floods)}')
        manager = (
            {'lockstep.min_subscribers': 1 + len(floods)}
            if composed and not realtime
            else dict(NO_THRESHOLDS)
            if realtime
            else None
        )
        try:
            run_graph(
                load_scenario('sim1', sets),
                root,
                duration=duration,
                composed=composed,
                realtime=realtime,
                domain_id=domain,
                echo_plant=False,
                manager_params=manager,
            )
        except FjrError as exc:  # real time: exit 8 when served < 95 %; reported
            error = str(exc).splitlines()[0]
    finally:
        rates = [_stop_flood(p) for p in floods]
    out = {'flood': flood, 'flood_rates_per_s': rates, 'error': error}
    if realtime:  # the loop's own final line (the bag may lack what the recorder lost)
        log = root / 'logs' / f'{"controller_manager" if composed else "plant"}.log'
        counts = manager_counts(log.read_text(errors='replace')) or {
            'served_periods': 0,
            'periods': 1,
        }
        return {**out, 'value': counts['served_periods'] / counts['periods'], **counts}
    final = [
        d
        for d in read_run(root / 'bag').diagnostics
        if d['name'] in ('plant', 'controller_manager')
    ][-1]['values']
    wall = float(final['wall_time_s'])
    return {**out, 'value': round(duration / 0.001) / wall, 'wall_s': wall}


def measure(
    tmp: Path, domain: int, pairs: int, duration: float, composed: bool, realtime: bool
) -> dict[str, Any]:
    """A warm-up run, then ``pairs`` pairs (alternating order) of one graph and mode."""
    graph = 'composed' if composed else 'processes'
    mode = 'realtime' if realtime else 'lockstep'
    tag = f'{graph}-{mode}'
    run_once(tmp / f'{tag}-warm', domain, False, duration, composed, realtime)
    got: list[dict[bool, dict[str, Any]]] = []
    for i in range(pairs):
        pair: dict[bool, dict[str, Any]] = {}
        for flood in (False, True) if i % 2 == 0 else (True, False):
            pair[flood] = r = run_once(
                tmp / f'{tag}-{i}-{int(flood)}', domain, flood, duration, composed, realtime
            )
            print(
                json.dumps({'graph': graph, 'mode': mode, 'pair': i, **r}),
                file=sys.stderr,
                flush=True,
            )
        got.append(pair)
    ratios = [p[True]['value'] / p[False]['value'] for p in got]
    out: dict[str, Any] = {
        'metric': 'served_fraction' if realtime else 'steps_per_wall_s',
        'no_flood': [p[False]['value'] for p in got],
        'flood': [p[True]['value'] for p in got],
        'ratio_flood_over_no_flood': ratios,
        'flood_rates_per_s': [p[True]['flood_rates_per_s'] for p in got],
    }
    if composed:  # issue 23's floor is the controller manager's
        if realtime:
            out['target'] = f'served fraction with the flood >= {REALTIME_FLOOR}'
            out['met'] = all(v >= REALTIME_FLOOR for v in out['flood'])
        else:
            out['target'] = f'step rate with the flood >= {LOCKSTEP_FLOOR} x without'
            out['met'] = all(r >= LOCKSTEP_FLOOR for r in ratios)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(
        prog='python -m bench.flood_rate', description=__doc__.split('\n\n')[1]
    )
    ap.add_argument('--pairs', type=int, default=2, help='no-flood / flood pairs (default 2)')
    ap.add_argument('--duration', type=float, default=1.0, help='simulated s per run')
    ap.add_argument('--hog', action='store_true', help='one busy process during the runs')
    ap.add_argument('--graph', choices=('composed', 'processes', 'both'), default='composed')
    ap.add_argument('--mode', choices=('lockstep', 'realtime', 'both'), default='lockstep')
    ap.add_argument('--realtime', action='store_true', help='the same as --mode realtime')
    args = ap.parse_args(argv)
    graphs = (True, False) if args.graph == 'both' else (args.graph == 'composed',)
    mode = 'realtime' if args.realtime else args.mode
    modes = (False, True) if mode == 'both' else (mode == 'realtime',)
    lease = lease_domain()
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass']) if args.hog else None
    doc: dict[str, Any] = {
        'hog': args.hog,
        'duration_s': args.duration,
        'pairs': args.pairs,
        'load_average_before': os.getloadavg()[0],
        'started': time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime()),
    }
    try:
        with tempfile.TemporaryDirectory(prefix='fjr-flood-') as tmp:
            for composed in graphs:
                for realtime in modes:
                    key = (
                        f'{"composed" if composed else "processes"}_'
                        f'{"realtime" if realtime else "lockstep"}'
                    )
                    doc[key] = measure(
                        Path(tmp), lease.domain_id, args.pairs, args.duration, composed, realtime
                    )
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
        lease.release()
    doc['load_average_after'] = os.getloadavg()[0]
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
