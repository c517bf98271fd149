"""``python -m bench.restart_loop [--cycles N] [--hogs H] [--set NODE:KEY=VALUE ...]``: SIGKILL
and restart joint2's controller of one real-time ``fjr run sim1`` again and again.

Each cycle kills ``joint2_controller``, restarts it at once with the same command line and
environment (as ``test_realtime_controller_restart_resumes_tracking`` does) and waits up to
``--wait`` s for 100 new commands on ``/joint2/voltage_command``. Prints one JSON line per
cycle (``resumed``, ``resume_s``) and a summary; a cycle that does not resume stops the loop
and prints every node's last ``/diagnostics`` status (docs/safety.md, *Restarting a killed
controller*). ``--hogs`` busy processes run meanwhile (the failure needs a loaded machine).
Counts, not timing, are the result: how many restarts never resumed.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

from bench.common import node_pid
from fjr_bringup.rosenv import lease_domain, ros_env

NODES = ('plant', 'trajectory', 'joint1_controller', 'joint2_controller')


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(
        prog='python -m bench.restart_loop', description=__doc__.split('\n\n')[1]
    )
    ap.add_argument('--cycles', type=int, default=30)
    ap.add_argument('--hogs', type=int, default=2, help='busy processes meanwhile')
    ap.add_argument('--wait', type=float, default=40.0, help='wall s a restart may take')
    ap.add_argument('--set', action='append', default=[], help='passed to fjr run --set')
    args = ap.parse_args(argv)
    lease = lease_domain()
    env = ros_env(lease.domain_id)
    os.environ.update(env)
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('restart_loop', context=ctx)
    seen: list[int] = []
    node.create_subscription(JointState, '/joint2/voltage_command', lambda m: seen.append(1), 10)
    latest: dict[str, str] = {}

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name in NODES:
                latest[st.name] = f'{st.message}: ' + ', '.join(
                    f'{kv.key}={kv.value}' for kv in st.values
                )

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_until(cond: Any, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not cond() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        return bool(cond())

    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(args.hogs)]
    tmp = tempfile.TemporaryDirectory(prefix='fjr-restart-')
    out = Path(tmp.name) / 'run'
    sets = [a for s in ['plant:progress_period_s=0.2', *args.set] for a in ('--set', s)]
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fjr_bringup.cli',
            'run',
            'sim1',
            '--duration',
            '100000',
            '--out',
            str(out),
            '--domain-id',
            str(lease.domain_id),
            '--realtime',
            *sets,
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    restarted: subprocess.Popen[bytes] | None = None
    results = []
    try:
        if not spin_until(lambda: len(seen) >= 200, 120.0):
            print(json.dumps({'error': 'no commands at the start'}))
            return 1
        for c in range(args.cycles):
            pid = node_pid(out, 'joint2_controller')
            if pid is None:
                break
            cmd = [a.decode() for a in Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0') if a]
            cenv = dict(
                e.decode().split('=', 1)
                for e in Path(f'/proc/{pid}/environ').read_bytes().split(b'\0')
                if b'=' in e
            )
            os.kill(pid, signal.SIGKILL)
            if restarted is not None:
                restarted.wait()
            before, t0 = len(seen), time.monotonic()
            restarted = subprocess.Popen(
                cmd, env=cenv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
            ok = spin_until(lambda b=before: len(seen) > b + 100, args.wait)
            results.append(ok)
            print(
                json.dumps(
                    {'cycle': c, 'resumed': ok, 'resume_s': round(time.monotonic() - t0, 1)}
                ),
                flush=True,
            )
            if not ok:
                print(json.dumps({'last_statuses': latest}), flush=True)
                break
    finally:
        for p in [restarted, proc]:
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in [restarted, proc]:
            if p is not None:
                try:
                    p.wait(60)
                except subprocess.TimeoutExpired:
                    p.kill()
        for h in hogs:
            h.kill()
            h.wait()
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        lease.release()
        tmp.cleanup()
    print(
        json.dumps(
            {
                'restarts': len(results),
                'never_resumed': results.count(False),
                'hogs': args.hogs,
                'set': args.set,
            }
        )
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
