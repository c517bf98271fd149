"""How every fjr node process spins: one executor, chosen once for all nodes."""

from __future__ import annotations

import os

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

#: ``FJR_EXECUTOR=events`` selects rclpy's experimental C++ EventsExecutor; the default ``single``
#: is rclpy's SingleThreadedExecutor (the EventsExecutor stalled the lockstep graph here).
EXECUTOR_ENV = 'FJR_EXECUTOR'


def make_executor() -> Executor:
    """The executor of this process (see :data:`EXECUTOR_ENV`)."""
    kind = os.environ.get(EXECUTOR_ENV, 'single')
    if kind == 'single':
        return SingleThreadedExecutor()
    if kind != 'events':
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: expected events or single')
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def spin(node: Node) -> None:
    """Spin one node until shutdown; exceptions raised in callbacks propagate."""
    executor = make_executor()
    executor.add_node(node)
    try:
        executor.spin()
    finally:
        executor.remove_node(node)
        executor.shutdown()


__all__ = ['make_executor', 'rclpy', 'spin']
