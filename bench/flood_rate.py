"""``python -m bench.flood_rate [--pairs N] [--duration S] [--hog] [--graph G] [--realtime]``:
the loop's rate under a garbage flood, side by side with the rate without it.

``sim1`` (``foreign_publishers=warn``) as the composed manager (``--graph composed``,
default) or the six processes (``--graph processes``), alternately without and with the
floods of ``test_warn_a_garbage_flood_leaves_the_lockstep_run_bit_identical`` (garbage
JointState at 3 000/s on ``/joint_states`` and 2 000/s on ``/joint2/voltage_command``, from
``test/foreign_publisher.py``), optionally with one busy process (``--hog``). Lockstep: one
JSON line per run with the loop's wall time (its final report) and a last line with the
ratio of step rates, flood / no flood, per pair. ``--realtime``: the served fraction of each
run (periods every controller answered) instead, and a last line with those of the flooded
runs. Figures on a shared machine are noisy: compare the pairs of one invocation.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import tempfile

from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_bringup.rosenv import lease_domain, ros_env
from fjr_sim.scenario import load_scenario

INTRUDER = Path(__file__).resolve().parents[1] / 'test' / 'foreign_publisher.py'
FLOODS = (('/joint_states', 3000, 'flood_states'),
          ('/joint2/voltage_command', 2000, 'flood_commands'))


def _flood(env: dict[str, str], topic: str, rate: int, name: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, str(INTRUDER), topic, str(rate), 'garbage', name,
                             'listen'], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == 'publishing'
    return proc


def run_once(root: Path, domain: int, flood: bool, duration: float, composed: bool = True,
             realtime: bool = False) -> float:
    """Lockstep: the loop's wall time [s] for ``duration`` simulated seconds; real time: the
    run's served fraction."""
    env = ros_env(domain)
    floods = [_flood(env, *f) for f in FLOODS] if flood else []
    try:
        sets = ['foreign_publishers=warn']
        if not realtime and not composed:
            sets.append(f'plant:lockstep.min_subscribers={1 + len(floods)}')
        manager = ({'lockstep.min_subscribers': 1 + len(floods)}
                   if composed and not realtime else None)
        res = run_graph(load_scenario('sim1', sets), root, duration=duration,
                        composed=composed, realtime=realtime, domain_id=domain,
                        echo_plant=False, manager_params=manager)
    finally:
        for p in floods:
            p.terminate()
            p.wait()
    final = [d for d in read_run(res.bag).diagnostics
             if d['name'] in ('plant', 'controller_manager')][-1]['values']
    return float(final['served_fraction' if realtime else 'wall_time_s'])


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(prog='python -m bench.flood_rate',
                                 description=__doc__.split('\n\n')[1])
    ap.add_argument('--pairs', type=int, default=2, help='no-flood / flood pairs (default 2)')
    ap.add_argument('--duration', type=float, default=1.0, help='simulated s per run')
    ap.add_argument('--hog', action='store_true', help='one busy process during the runs')
    ap.add_argument('--graph', choices=('composed', 'processes'), default='composed')
    ap.add_argument('--realtime', action='store_true', help='real time: served fractions')
    args = ap.parse_args(argv)
    what = 'served_fraction' if args.realtime else 'wall_s'
    lease = lease_domain()
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass']) if args.hog else None
    results = []
    try:
        with tempfile.TemporaryDirectory(prefix='fjr-flood-') as tmp:
            for i in range(args.pairs):
                got = {}
                for flood in (False, True):
                    got[flood] = run_once(Path(tmp) / f'{i}-{int(flood)}', lease.domain_id,
                                          flood, args.duration, args.graph == 'composed',
                                          args.realtime)
                    print(json.dumps({'flood': flood, what: got[flood], 'graph': args.graph,
                                      'steps': round(args.duration / 0.001)}), flush=True)
                results.append(got[True] if args.realtime else got[False] / got[True])
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
        lease.release()
    key = ('served_fraction_with_flood' if args.realtime
           else 'step_rate_ratio_flood_over_no_flood')
    print(json.dumps({key: results, 'hog': args.hog, 'graph': args.graph,
                      'realtime': args.realtime}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
