"""How every fjr node process spins: one executor per process, chosen in one place."""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from types import FrameType
from typing import Callable, NoReturn, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from fjr_msgs_py.contract import EXECUTORS
from fjr_params.spec import wants_help
from fjr_ros.ros_params import ParameterStartupError, report_startup_error
from fjr_rt.watchdog import demote, ensure_watchdog

#: Environment variable selecting the executor: ``events`` (default) is rclpy's C++
#: ``rclpy.experimental.EventsExecutor``; ``single`` is the SingleThreadedExecutor.
EXECUTOR_ENV = 'FJR_EXECUTOR'
#: Upper bound [s] on one wait, so shutdown requests are seen promptly.
SPIN_PERIOD_S = 0.1
#: The signals that ask a node process to stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Upper bound [s] on the wait, at a node's exit, for its subscribers to acknowledge what it
#: published (a recorder that lags on a loaded machine still gets the last messages).
FLUSH_S = 2.0


def flush_publishers(node: Node, timeout_s: float = FLUSH_S) -> bool:
    """Wait until every reliable subscriber acknowledged all that ``node`` published.

    Without it, the messages still in flight when a process ends are lost: DDS drops a
    writer's unacknowledged history when the writer goes. Bounded by ``timeout_s`` [s] in
    all (a subscriber that died stays matched until its lease ends and never acknowledges).

    Returns
    -------
    bool
        True when everything was acknowledged in time.
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    acked = True
    for pub in list(node.publishers):
        left = max(0.0, deadline - time.monotonic())
        acked = bool(pub.wait_for_all_acked(Duration(seconds=left))) and acked
    return acked


def make_executor(kind: str | None = None, context: Context | None = None) -> Executor:
    """The one executor factory of fjr's processes.

    Parameters
    ----------
    kind : {'events', 'single'} or None
        ``events``: rclpy's C++ ``rclpy.experimental.EventsExecutor`` (much less overhead per
        message; a SingleThreadedExecutor where rclpy has none); ``single``: the
        SingleThreadedExecutor. None: :data:`EXECUTOR_ENV` (default ``events``).
    context : rclpy.context.Context, optional
        The context (default rclpy's default one).
    """
    kind = os.environ.get(EXECUTOR_ENV, 'events') if kind is None else kind
    if kind not in EXECUTORS:
        raise ValueError(f'executor {kind!r}: expected one of {list(EXECUTORS)}')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor  # Jazzy >= 7.1.4
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin(
    nodes: Node | Sequence[Node],
    until: Callable[[], bool] = lambda: False,
    executor: Executor | None = None,
    tick: Callable[[Executor], None] | None = None,
) -> None:
    """Spin ``nodes`` until shutdown or ``until()``; exceptions in callbacks propagate.

    The one spin loop of fjr's processes. ``executor``: one that may hold other nodes; the
    nodes stay on it at the end (the caller drains with it, then removes them). Default: a
    new one of :func:`make_executor`, shut down at the end. ``tick(executor)``: one pass of
    the loop (default ``spin_once`` up to :data:`SPIN_PERIOD_S`; the controller manager
    paces its real-time loop in it).
    """
    nodes = [nodes] if isinstance(nodes, Node) else list(nodes)
    own = executor is None
    executor = executor or make_executor()
    for node in nodes:
        executor.add_node(node)
    context = nodes[0].context if nodes else None
    try:
        while rclpy.ok(context=context) and not until():
            if tick is None:
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
            else:
                tick(executor)
    finally:
        if own:
            for node in nodes:
                executor.remove_node(node)
            executor.shutdown()


class StopFlag:
    """A flag a signal handler may set: a plain attribute, no lock.

    ``threading.Event.set`` takes a lock; a second signal arriving while the first handler
    is inside it runs the handler again in the same thread and deadlocks on that lock (seen:
    SIGINT then SIGTERM, once in several hundred runs). Assigning an attribute cannot block.
    """

    __slots__ = ('_set',)

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        """Raise the flag."""
        self._set = True

    def is_set(self) -> bool:
        """Whether the flag is raised."""
        return self._set


class StopRequest:
    """A SIGINT/SIGTERM handler that only records the request; the spin loop polls it.

    It never raises, never takes a lock and never touches ROS, so a signal cannot interrupt
    ``destroy_node`` or ``rclpy.try_shutdown``, however many arrive and whenever they arrive.
    """

    def __init__(self) -> None:
        self.event = StopFlag()
        self.signal_name = ''

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        """Record the (first) signal and set :attr:`event`."""
        if not self.signal_name:
            self.signal_name = signal.Signals(signum).name
        self.event.set()

    def install(self) -> bool:
        """Handle :data:`STOP_SIGNALS` with this object; False (and nothing done) off main."""
        if threading.current_thread() is not threading.main_thread():
            return False
        for s in STOP_SIGNALS:
            signal.signal(s, self)
        return True

    @staticmethod
    def ignore() -> None:
        """Ignore :data:`STOP_SIGNALS` from now on.

        Unlike a Python handler, ``SIG_IGN`` survives the interpreter's finalization (which
        resets Python handlers to ``SIG_DFL``), so a late signal cannot kill the exiting process.
        """
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)


class NodeProcess:
    """The hooks of one node process, for :func:`run_process` (override what you need).

    :func:`run_process` calls, in this order: :meth:`build` (after ``rclpy.init``),
    :meth:`make_executor`, :meth:`spin` until a stop signal, an external shutdown or
    :meth:`exit_code` is not None, :meth:`drain` (the executor still holds what the
    process added; skipped after a failure or a lost context), then -- also after a failure
    -- :meth:`on_shutdown` (while the context is valid), :meth:`close` (always), the
    publishers' flush (:func:`flush_publishers`), ``destroy_node`` of every node,
    ``rclpy.try_shutdown``.
    """

    #: Name in messages (``plant``, ``recorder`` ...).
    executable = 'node'
    #: Errors that mean "could not start": ``<executable>: error: ...``, exit 2.
    startup_errors: tuple[type[BaseException], ...] = (ParameterStartupError,)

    def __init__(self) -> None:
        self.nodes: list[Node] = []

    def help_text(self) -> str:
        """The ``--help`` text."""
        return self.executable

    def build(self) -> None:
        """Create the process's nodes into :attr:`nodes`."""
        raise NotImplementedError

    def make_executor(self) -> Executor | None:
        """The executor :meth:`spin` and :meth:`drain` get (None: :meth:`spin` makes its own)."""
        return None

    def spin(self, executor: Executor | None, until: Callable[[], bool]) -> None:
        """Spin until ``until()`` (default :func:`spin` of all :attr:`nodes`)."""
        spin(self.nodes, until, executor)

    def exit_code(self) -> int | None:
        """The process's own exit code once it has finished, else None (keep spinning)."""
        return None

    def drain(self, executor: Executor | None, reason: str) -> None:
        """After spinning stopped (``reason``: the signal's name, or ``finished``)."""

    def on_shutdown(self) -> None:
        """Each node's ``on_shutdown()``, where it has one (a final report, 0 V)."""
        for node in self.nodes:
            hook = getattr(node, 'on_shutdown', None)
            if callable(hook):
                hook()

    def close(self) -> int | None:
        """What must be closed even when the context is gone; an exit code overrides."""
        return None


def run_process(process: NodeProcess, args: list[str] | None = None) -> int:
    """The ``main()`` of an fjr process, in the shape of ros2/examples (:class:`NodeProcess`).

    ``--help`` prints ``process.help_text()``; otherwise the hooks in their order. A startup
    error (:attr:`NodeProcess.startup_errors`) prints ``<executable>: error: ...`` and
    returns 2; an exception of a hook propagates after the clean-up has run.

    Signals: rclpy's own handlers are not installed (they would shut the context down inside
    the signal, so the node's last log lines and publications would fail). Instead SIGINT and
    SIGTERM only set a flag the spin loop polls every :data:`SPIN_PERIOD_S`; further signals
    are ignored, so the clean-up always runs to completion and the process returns 0 (or its
    own exit code) without a traceback. After the clean-up SIGINT and SIGTERM are ignored
    (``SIG_IGN``), so a late signal cannot kill the interpreter's exit either; a caller that
    carries on after ``run_process`` must install its own handlers again. Called off the main
    thread, rclpy's default handlers are used instead.

    Returns
    -------
    int
        The process exit code.
    """
    if wants_help(sys.argv if args is None else args):
        print(process.help_text())
        return 0
    stop = StopRequest()
    own_handlers = stop.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO if own_handlers else None)
    executor = None
    code = 0
    try:
        process.build()
        executor = process.make_executor()
        process.spin(executor, lambda: stop.event.is_set() or process.exit_code() is not None)
        code = process.exit_code() or 0
        if rclpy.ok():
            process.drain(executor, stop.signal_name or 'finished')
    except process.startup_errors as exc:
        code = report_startup_error(process.executable, exc)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if process.nodes and rclpy.ok():
                process.on_shutdown()
        finally:
            # The motors have their last command: nothing from here on is real-time work,
            # and a shutdown that waits on a peer (a flush, DDS's own teardown) must not
            # spin at real-time priority (fjr_rt.watchdog).
            demote(os.getpid())
            try:
                code = process.close() or code
                flush_until = time.monotonic() + FLUSH_S
                for node in process.nodes:
                    if rclpy.ok():
                        flush_publishers(node, max(0.0, flush_until - time.monotonic()))
            finally:
                try:
                    if executor is not None:
                        for node in process.nodes:
                            executor.remove_node(node)
                        executor.shutdown()
                    for node in process.nodes:
                        node.destroy_node()
                    rclpy.try_shutdown()
                finally:
                    if own_handlers:
                        stop.ignore()
    return code


class _OneNode(NodeProcess):
    """A process of one node (:func:`run_node`)."""

    def __init__(
        self,
        executable: str,
        make_node: Callable[[], Node],
        help_text: Callable[[], str],
        exit_code: Callable[[Node], int | None],
        spin_with: Callable[[Node, Callable[[], bool]], None] | None,
    ) -> None:
        super().__init__()
        self.executable = executable
        self._make_node, self._help, self._exit_code = make_node, help_text, exit_code
        self._spin_with = spin_with

    def help_text(self) -> str:  # noqa: D102
        return self._help()

    def build(self) -> None:  # noqa: D102
        self.nodes = [self._make_node()]

    def spin(self, executor: Executor | None, until: Callable[[], bool]) -> None:  # noqa: D102
        (self._spin_with or spin)(self.nodes[0], until)

    def exit_code(self) -> int | None:  # noqa: D102
        return self._exit_code(self.nodes[0]) if self.nodes else None


def run_node(
    executable: str,
    make_node: Callable[[], Node],
    help_text: Callable[[], str],
    args: list[str] | None = None,
    exit_code: Callable[[Node], int | None] = lambda node: None,
    spin_with: Callable[[Node, Callable[[], bool]], None] | None = None,
) -> int:
    """The ``main()`` of a one-node executable: :func:`run_process` of that node.

    Shutdown hook: ``node.on_shutdown()`` (no arguments, return value ignored), when defined,
    is called once after spinning stopped and before ``destroy_node``, while the context is
    still valid, so a node can publish and log a final report. Then
    :func:`flush_publishers` waits (up to :data:`FLUSH_S`) until the subscribers
    acknowledged everything the node published, so a lagging recorder loses nothing at the
    exit. Both are skipped if the node could not be built or the context was shut down from
    outside.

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
    spin_with : callable, optional
        ``spin_with(node, until)`` instead of :func:`spin` (a node that keeps its own pace:
        the controller manager).

    Returns
    -------
    int
        The process exit code.
    """
    return run_process(_OneNode(executable, make_node, help_text, exit_code, spin_with), args)


def exit_process(code: int | None) -> NoReturn:
    """End a node process with ``code`` now, without the interpreter's teardown.

    What ``python -m <node module>`` (each process ``fjr run`` starts) ends with, once
    ``main()`` returned: by then the node has closed what it owns (the bag, its publishers
    acknowledged, rclpy shut down) and the teardown would only free memory -- Numba's, LLVM's
    and every module's objects, about 0.3 s of CPU per process at the end of every run.
    Python's and C's standard streams are flushed first. An exception from ``main()`` never
    gets here: it ends the process the usual way.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed or gone: nothing left to flush
            pass
    try:
        ctypes.CDLL(None).fflush(None)  # C stdio (rcutils' console output)
    except (OSError, AttributeError):
        pass
    os._exit(code or 0)


#: SCHED_FIFO priority of real-time control loops (ros2_control's controller manager: 50).
RT_PRIORITY = 50


def realtime_priority(pin_cpu: bool = False, priority: int = 0) -> str:
    """Give this (control-loop) thread SCHED_FIFO (and the last CPU) where the OS allows it.

    What real-time setups do (ros2_control's controller manager asks for SCHED_FIFO): the
    loop then is not preempted by the recorder or other processes. Each step that the OS
    refuses is skipped and said so; nothing else changes.
    """
    said = [ensure_watchdog()]  # before the thread's priority and CPU: it inherits neither
    priority = priority or RT_PRIORITY
    cpus = sorted(os.sched_getaffinity(0))
    if pin_cpu and len(cpus) > 1:
        try:
            os.sched_setaffinity(0, {cpus[-1]})
            said.append(f'control loop on CPU {cpus[-1]}')
        except OSError as exc:
            said.append(f'no CPU affinity ({exc.strerror})')
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        said.append(f'SCHED_FIFO priority {priority}')
    except (OSError, AttributeError) as exc:
        said.append(f'no SCHED_FIFO ({getattr(exc, "strerror", exc)})')
    return '; '.join(said)
