"""``python -m bench.flood_rate [--pairs N] [--duration S] [--hog]``: the lockstep step rate
under a garbage flood, side by side with the rate without it.

Composed lockstep ``sim1`` (``foreign_publishers=warn``), alternately without and with the
floods of ``test_warn_a_garbage_flood_leaves_the_lockstep_run_bit_identical`` (garbage
JointState at 3 000/s on ``/joint_states`` and 2 000/s on ``/joint2/voltage_command``, from
``test/foreign_publisher.py``), optionally with one busy process (``--hog``). Prints one JSON
line per run (the plant's wall time for the run, from its final report) and a last line with
the ratio of step rates, flood / no flood, per pair. Figures on a shared machine are noisy:
compare the ratios of one invocation.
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


def run_once(root: Path, domain: int, flood: bool, duration: float) -> float:
    """The plant's wall time [s] for ``duration`` simulated seconds."""
    env = ros_env(domain)
    floods = [_flood(env, *f) for f in FLOODS] if flood else []
    try:
        sc = load_scenario('sim1', ['foreign_publishers=warn',
                                    f'plant:lockstep.min_subscribers={1 + len(floods)}'])
        res = run_graph(sc, root, duration=duration, composed=True, domain_id=domain,
                        echo_plant=False)
    finally:
        for p in floods:
            p.terminate()
            p.wait()
    final = [d for d in read_run(res.bag).diagnostics if d['name'] == 'plant'][-1]
    return float(final['values']['wall_time_s'])


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(prog='python -m bench.flood_rate',
                                 description=__doc__.split('\n\n')[1])
    ap.add_argument('--pairs', type=int, default=2, help='no-flood / flood pairs (default 2)')
    ap.add_argument('--duration', type=float, default=1.0, help='simulated s per run')
    ap.add_argument('--hog', action='store_true', help='one busy process during the runs')
    args = ap.parse_args(argv)
    lease = lease_domain()
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass']) if args.hog else None
    ratios = []
    try:
        with tempfile.TemporaryDirectory(prefix='fjr-flood-') as tmp:
            for i in range(args.pairs):
                walls = {}
                for flood in (False, True):
                    walls[flood] = run_once(Path(tmp) / f'{i}-{int(flood)}',
                                            lease.domain_id, flood, args.duration)
                    print(json.dumps({'flood': flood, 'plant_wall_s': walls[flood],
                                      'steps': round(args.duration / 0.001)}), flush=True)
                ratios.append(walls[False] / walls[True])
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
        lease.release()
    print(json.dumps({'step_rate_ratio_flood_over_no_flood': ratios, 'hog': args.hog}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
