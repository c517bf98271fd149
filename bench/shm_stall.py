"""``python -m bench.shm_stall [--cycles N] [--size BYTES] [--hogs H]``: the Fast DDS
shared-memory stall without fjr (docs/safety.md, *Restarting a killed controller*).

One publisher process sends ``--size``-byte RELIABLE TRANSIENT_LOCAL messages (depth 4,
like ``/reference``) at 20 Hz and 200 B messages at 1 kHz; subscriber A is never touched,
subscriber B is SIGKILLed and restarted every 2-3 s. A cycle fails when, within 15 s of the
restart, A got fewer than 5 new large messages or B none. One JSON line per cycle and a
summary; run it under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` on a domain of its own
(``fjr domain -- python -m bench.shm_stall``). Counts, not timing, are the result.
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


def _node(role: str, size: int, log: Path) -> None:
    """A publisher (``pub``) or a subscriber that writes its count of large messages."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt8MultiArray

    big = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=4,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    rclpy.init()
    node = rclpy.create_node(role)
    if role == 'pub':
        pb = node.create_publisher(UInt8MultiArray, '/big', big)
        ps = node.create_publisher(UInt8MultiArray, '/small', 1000)
        mb, ms = UInt8MultiArray(data=bytes(size)), UInt8MultiArray(data=bytes(200))
        node.create_timer(0.05, lambda: pb.publish(mb))
        node.create_timer(0.001, lambda: ps.publish(ms))
    else:
        count = [0]
        node.create_subscription(
            UInt8MultiArray, '/big', lambda _m: count.__setitem__(0, count[0] + 1), big
        )
        node.create_subscription(
            UInt8MultiArray, '/small', lambda _m: None, rclpy.qos.qos_profile_sensor_data
        )
        node.create_timer(0.2, lambda: log.write_text(str(count[0])))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(
        prog='python -m bench.shm_stall', description=__doc__.split('\n\n')[1]
    )
    ap.add_argument('--cycles', type=int, default=40)
    ap.add_argument('--size', type=int, default=36000, help='bytes of a large message')
    ap.add_argument('--hogs', type=int, default=1, help='busy processes meanwhile')
    ap.add_argument('--role', help=argparse.SUPPRESS)
    ap.add_argument('--log', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role:
        _node(args.role, args.size, Path(args.log))
        return 0
    tmp = tempfile.TemporaryDirectory(prefix='fjr-shm-stall-')
    logs = {r: Path(tmp.name) / r for r in ('pub', 'A', 'B')}

    def start(role: str) -> subprocess.Popen[bytes]:
        logs[role].write_text('0')
        return subprocess.Popen(
            [
                sys.executable,
                '-m',
                'bench.shm_stall',
                '--role',
                role,
                '--size',
                str(args.size),
                '--log',
                str(logs[role]),
            ],
            env=dict(os.environ),
            stdout=subprocess.DEVNULL,
        )

    def count(role: str) -> int:
        try:
            return int(logs[role].read_text() or 0)
        except (OSError, ValueError):
            return 0

    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(args.hogs)]
    procs = {r: start(r) for r in ('pub', 'A', 'B')}
    fails = 0
    try:
        time.sleep(8)
        for c in range(args.cycles):
            procs['B'].kill()
            procs['B'].wait()
            procs['B'] = start('B')
            a0, t0 = count('A'), time.monotonic()
            while time.monotonic() - t0 < 15 and not (count('A') > a0 + 5 and count('B') > 5):
                time.sleep(0.2)
            ok_a, ok_b = count('A') > a0 + 5, count('B') > 5
            fails += not (ok_a and ok_b)
            print(
                json.dumps(
                    {
                        'cycle': c,
                        'healthy_subscriber_ok': ok_a,
                        'restarted_subscriber_ok': ok_b,
                        'wait_s': round(time.monotonic() - t0, 1),
                    }
                ),
                flush=True,
            )
            time.sleep(0.5 + (c % 5) * 0.2)
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for h in hogs:
            h.kill()
        for p in [*procs.values(), *hogs]:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        tmp.cleanup()
    print(
        json.dumps({'cycles': args.cycles, 'failed': fails, 'size': args.size, 'hogs': args.hogs})
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
