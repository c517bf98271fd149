"""fjr/TopicBridge against ``examples/hardware_driver.py`` in its own process, real time.

``python -m bench.topic_bridge_bench [--quick] [--duration S]`` prints one JSON document:
the driver's sample→command latency (command arrival at the driver minus its sample's
publication, on the driver's steady clock) when this process answers every sample through
the bridge's ``read``/``write`` in a loop (a damping law, no controller manager), the fraction
of samples answered, and, in the same run, the inter-process ping-pong round trip
(``bench.pingpong``, EventsExecutor) measured just before and just after. The issue-20 target:
p99 sample→command <= 1.5x the ping-pong p99. Also a lockstep run: steps per second through
the bridge. Figures on a shared machine are noisy: compare the ratio, not the values.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any

from bench.common import bench_domain, log

DRIVER = Path(__file__).resolve().parents[1] / 'examples' / 'hardware_driver.py'
JOINTS = ('joint1', 'joint2', 'joint3')
PERIOD_S = 0.001
#: Damping gain of the bench's stand-in law [V s/rad]: v = -K_DAMP * θ̇m (keeps the toy still).
K_DAMP = 0.01


def pingpong(n: int) -> dict[str, Any]:
    """One ``bench.pingpong`` run between two processes (EventsExecutor), its JSON line."""
    out = subprocess.run([sys.executable, '-m', 'bench.pingpong', '--executor', 'events',
                          '--n', str(n)], capture_output=True, text=True, timeout=300,
                         env=dict(os.environ))
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if not lines:
        raise RuntimeError(f'bench.pingpong failed: {out.stderr[-2000:]}')
    return json.loads(lines[-1])


def bridge_run(mode: str, duration: float) -> dict[str, Any]:
    """The example driver in its own process, answered through a TopicBridge here."""
    import numpy as np
    import rclpy
    from rclpy.context import Context

    from fjr_hardware.interface import HardwareError, HardwareInfo
    from fjr_hardware.topic_bridge import PLUGIN, TopicBridge

    proc = subprocess.Popen([sys.executable, str(DRIVER), '--mode', mode, '--duration',
                             str(duration), '--wait-for', 'topic_bridge'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    ctx = Context()
    rclpy.init(context=ctx)
    hw = TopicBridge()
    hw.attach(ctx)
    hw.on_init(HardwareInfo(name='bench', plugin=PLUGIN, joint_names=JOINTS,
                            parameters={'realtime.sample_timeout_s': '1.0'},
                            control_period_s=PERIOD_S, mode=mode))
    steps = 0
    ended = ''
    try:
        hw.on_configure()
        hw.on_activate()
        t_first = None
        k = 0
        while True:
            try:
                s = hw.read(k * round(PERIOD_S * 1e9) if mode == 'lockstep' else time.time_ns(),
                            round(PERIOD_S * 1e9))
            except HardwareError as exc:  # the driver finished and fell silent
                ended = str(exc)
                break
            t_first = t_first or time.monotonic()
            hw.write(0, 0, -K_DAMP * np.asarray(s.theta_m_dot))
            steps += 1
            k += 1
            if mode == 'lockstep' and k > round(duration / PERIOD_S):
                break
        wall = time.monotonic() - (t_first or time.monotonic())
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        hw.on_cleanup()
        ctx.try_shutdown()
    lines = [ln for ln in out.splitlines() if ln.startswith('{')]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f'driver exited {proc.returncode}: {err[-2000:]}')
    summary = json.loads(lines[-1])
    res: dict[str, Any] = {'mode': mode, 'duration_s': duration, 'steps_answered': steps,
                           'published': summary['published'], 'received': summary['received'],
                           'unknown_stamps': summary['unknown_stamps'],
                           'bridge': hw.stats(), 'ended_by': ended[:200]}
    if mode == 'realtime':
        res['answered_fraction'] = round(min(summary['received'].values())
                                         / max(1, summary['published']), 4)
        res['sample_to_command_ms'] = summary['latency']
    else:
        res['steps_per_s'] = round(steps / wall, 1) if wall > 0 else None
        res['round_trip_ms'] = summary['round_trip']
    return res


def run(quick: bool, domain_id: int | None = None) -> dict[str, Any]:
    """Ping-pong, real-time bridge run, ping-pong again; a lockstep run; ratios."""
    duration = 3.0 if quick else 20.0
    n = 1000 if quick else 3000
    log('topic_bridge: ping-pong (before)')
    before = pingpong(n)
    log(f'topic_bridge: real time, {duration} s')
    rt = bridge_run('realtime', duration)
    log('topic_bridge: ping-pong (after)')
    after = pingpong(n)
    log('topic_bridge: lockstep')
    lock = bridge_run('lockstep', 2.0 if quick else 5.0)
    pp99 = [p.get('p99_ms') for p in (before, after) if p.get('p99_ms') is not None]
    b99 = rt.get('sample_to_command_ms', {}).get('p99_ms')
    return {'pingpong_before': before, 'pingpong_after': after, 'realtime': rt,
            'lockstep': lock,
            'ratio_p99_bridge_over_pingpong_mean': (round(b99 / (sum(pp99) / len(pp99)), 3)
                                                    if b99 and pp99 else None),
            'ratio_p99_bridge_over_pingpong_before_after': [
                round(b99 / p, 3) if b99 and p else None for p in pp99],
            'target': 'p99 sample->command <= 1.5x the inter-process ping-pong p99; '
                      '>= 99 % of samples answered',
            'load_average_at_end': list(os.getloadavg())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m bench.topic_bridge_bench', description=__doc__)
    ap.add_argument('--quick', action='store_true', help='3 s instead of 20 s')
    args = ap.parse_args(argv)
    with bench_domain() as did:
        doc = run(args.quick, did)
        doc['ros_domain_id'] = did
    json.dump(doc, sys.stdout, indent=2)
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
