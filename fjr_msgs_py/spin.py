"""How every fjr node process spins: one executor per process, chosen in one place."""

from __future__ import annotations

import os
import sys
from typing import Callable

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from fjr_msgs_py.params import wants_help
from fjr_msgs_py.ros_params import ParameterStartupError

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


def run_node(executable: str, make_node: Callable[[], Node], help_text: Callable[[], str],
             args: list[str] | None = None,
             exit_code: Callable[[Node], int | None] = lambda node: None) -> int:
    """The ``main()`` of an fjr node executable, in the shape of ros2/examples.

    ``--help`` prints ``help_text()``; otherwise ``rclpy.init``, build the node, spin until
    shutdown (or until ``exit_code(node)`` returns a code), ``destroy_node`` and
    ``rclpy.try_shutdown``. A :class:`~fjr_msgs_py.ros_params.ParameterStartupError` prints
    ``<executable>: error: ...`` and returns 2; Ctrl-C and an external shutdown return 0.

    Parameters
    ----------
    executable : str
        Name in messages (``plant``, ``voltage_controller`` ...).
    make_node : callable
        Builds the node (after ``rclpy.init``).
    help_text : callable
        The ``--help`` text.
    args : list of str, optional
        Command line (default ``sys.argv``).
    exit_code : callable, optional
        The node's own exit code once it has finished, else None (keep spinning).

    Returns
    -------
    int
        The process exit code.
    """
    if wants_help(sys.argv if args is None else args):
        print(help_text())
        return 0
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        spin(node, until=lambda: exit_code(node) is not None)
        code = exit_code(node) or 0
    except ParameterStartupError as exc:
        print(f'{executable}: error: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
