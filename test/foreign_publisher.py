"""A foreign process for the tests: publishes on a contract topic from a node of its own.

``python test/foreign_publisher.py TOPIC RATE_HZ KIND [NODE_NAME [listen]]``: KIND ``spoof`` sends
well-formed ``/joint_states`` samples (the sim1 joints, stamps on the 1 ms grid but ahead of
the run); ``garbage`` sends JointState messages with wrong lengths, unknown names and NaN.
It prints ``publishing`` once its publisher exists and runs until SIGINT/SIGTERM, then
prints ``sent N in S s`` (the messages it published and the time it took). With
``listen`` it also subscribes ``/joint_states``, so that a plant told to wait for one more
subscriber (``lockstep.min_subscribers``) starts only once the graph has discovered it.
"""

from __future__ import annotations

import signal
import sys
import time

import rclpy
from sensor_msgs.msg import JointState

NAMES = ['joint1', 'joint2', 'joint3', 'joint1_motor', 'joint2_motor', 'joint3_motor']


def main(argv: list[str]) -> int:
    topic, rate, kind = argv[1], float(argv[2]), argv[3]
    name = argv[4] if len(argv) > 4 else 'intruder'
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    node = rclpy.create_node(name)
    pub = node.create_publisher(JointState, topic, 10)
    if len(argv) > 5 and argv[5] == 'listen':
        node.create_subscription(JointState, '/joint_states', lambda _msg: None, 1)
    print('publishing', flush=True)
    k = 0
    period = 1.0 / rate
    nxt = t0 = time.monotonic()
    while not stop:
        msg = JointState()
        if kind == 'spoof':
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod((k + 20) * 1_000_000, 10**9)
            msg.name = NAMES
            msg.position = [0.5] * 6
            msg.velocity = [0.0] * 6
            msg.effort = [0.0] * 6
        else:
            msg.name = ['joint1', 'nonsense', 'joint1'][: 1 + k % 3]
            msg.position = [float('nan')] * (k % 4)
            msg.effort = [1e12]
        pub.publish(msg)
        k += 1
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))
    print(f'sent {k} in {time.monotonic() - t0:.3f} s', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
