"""DDS discovery on loopback (the environment fjr gives its processes) reaches every process.

A graph is six processes plus whatever tool a user attaches; eight processes on the session's
domain must all see each other with discovery confined to 127.0.0.1.
"""

from __future__ import annotations

import subprocess
import sys

from fjr_bringup.rosenv import ros_env

N_PROCESSES = 8
#: Wall bound [s] for each process to exit once its stdin is closed.
EXIT_TIMEOUT_S = 180

CHILD = r"""
import sys, time
import rclpy
want = {f"peer{i}" for i in range(int(sys.argv[2]))}
rclpy.init()
node = rclpy.create_node(sys.argv[1])
deadline = time.monotonic() + 60
seen = set()
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
    seen = set(node.get_node_names())
    if want <= seen:
        break
missing = sorted(want - seen)
print("missing", missing, flush=True)
# Stay discoverable until every peer is done with us (the parent closes stdin).
sys.stdin.read()
node.destroy_node()
rclpy.try_shutdown()
sys.exit(1 if missing else 0)
"""


def test_every_local_process_discovers_every_other(ros_domain_id):
    env = ros_env(ros_domain_id)
    procs = [
        subprocess.Popen(
            [sys.executable, '-c', CHILD, f'peer{i}', str(N_PROCESSES)],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for i in range(N_PROCESSES)
    ]
    try:
        lines = [p.stdout.readline().strip() for p in procs]
    finally:
        for p in procs:
            p.stdin.close()
        codes = []
        for i, p in enumerate(procs):
            # Eight DDS participants leaving at once on two busy cores can take a while;
            # bounded, and a process that does not leave is named, not waited for forever.
            try:
                codes.append(p.wait(timeout=EXIT_TIMEOUT_S))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                codes.append(f'peer{i} did not exit within {EXIT_TIMEOUT_S} s')
    assert lines == ['missing []'] * N_PROCESSES, lines
    assert codes == [0] * N_PROCESSES
