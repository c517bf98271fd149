"""How every fjr node process spins: one executor per process, chosen in one place."""

from __future__ import annotations

import os
from typing import Callable

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

#: Environment variable selecting the executor: ``events`` (default) is rclpy's C++
#: ``rclpy.experimental.EventsExecutor``; ``single`` is the SingleThreadedExecutor.
EXECUTOR_ENV = 'FJR_EXECUTOR'
#: Upper bound [s] on one wait, so shutdown requests are seen promptly.
SPIN_PERIOD_S = 0.1


def make_executor() -> Executor:
    """The executor of this process (see :data:`EXECUTOR_ENV`)."""
    kind = os.environ.get(EXECUTOR_ENV, 'events')
    if kind == 'single':
        return SingleThreadedExecutor()
    if kind != 'events':
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: expected events or single')
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def spin(node: Node, until: Callable[[], bool] = lambda: False) -> None:
    """Spin one node until shutdown or ``until()``; exceptions in callbacks propagate."""
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not until():
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    finally:
        executor.remove_node(node)
        executor.shutdown()
