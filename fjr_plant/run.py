"""The plant node's run, ROS-free: what the node does between its topics and its loop.

:class:`PlantRun` is the ROS-free half of :class:`fjr_plant.node.PlantNode`: it takes the
command messages (CDR bytes), waits for the graph, runs the loop --
:class:`~fjr_plant.lockstep.LockstepLoop` in simulated time or
:class:`~fjr_plant.realtime.RealtimeLoop` on the wall clock --, reports progress and the end,
and holds the emergency stop and the foreign-publisher policy. The node sets its state
(parameters, hardware, loop) and implements the few I/O primitives (publish, log, count
matches, timers) with rclpy; a test implements them with lists. The model is the node's
hardware, ``fjr/SimPlant`` (:class:`fjr_plant.hardware.SimPlant`), driven by the loops
through its ``read`` / ``write`` as the controller manager drives it: the plant node is a
hardware interface behind the topic contract.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Protocol

import numpy as np

from fjr_hardware.interface import JointSample
from fjr_msgs_py.cdr import JointStateReader
from fjr_msgs_py.contract import ERROR, JOINT_STATES, OK, WARN, command_topic
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.estop import EmergencyStop
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import FINAL_REPORT_ACK_S, FOREIGN_KEY, ForeignPublisher, PublisherGuard
from fjr_plant.hardware import SimPlant
from fjr_robot.node_params_gen import PlantNodeParams


class RunFinished(Exception):
    """How a run ended: the exit code and the message (set on the node, never raised)."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class Timer(Protocol):
    """A periodic timer (an rclpy ``Timer``)."""

    def time_until_next_call(self) -> int | None:
        """Nanoseconds until the next tick (None: cancelled)."""


class PlantLoop(Protocol):
    """What the run asks of its loop (lockstep or real time)."""

    #: The hardware's step: its state is that of t_k = t_0 + k ε.
    k: int

    def start(self, now: float) -> None:
        """The graph is ready: start (``now``: steady clock [s])."""

    def command(self, joint: int, stamp: int, v: float) -> None:
        """A well-formed command of ``v`` [V] for joint index ``joint``, stamped ``stamp``."""

    def watchdog(self, now: float) -> None:
        """The watchdog's tick (``now``: steady clock [s])."""

    def stop_all(self) -> int:
        """Emergency stop: 0 V on every motor; the first step at 0 V throughout."""

    def zero(self, joints: list[int]) -> None:
        """0 V on these motors from now on."""

    def current_step(self) -> int:
        """Index of the current sample."""

    def stamp_of(self, k: int) -> int:
        """Stamp [ns] of sample ``k``."""

    def diagnostics_stamp(self) -> int:
        """Stamp [ns] of a status published now."""

    def health(self) -> tuple[int, str]:
        """Level and message of a progress report."""

    def stats(self, final: bool) -> dict[str, Any]:
        """Timing and counters for ``/diagnostics`` (``final``: of the whole run)."""


def percentiles_ms(samples: list[float], prefix: str, suffix: str = '') -> dict[str, float]:
    """``<prefix>_p50_ms<suffix>``, ``_p99_ms``, ``_max_ms`` of ``samples`` [s] ({} if none)."""
    if not samples:
        return {}
    a = np.asarray(samples) * 1e3
    return {
        f'{prefix}_p50_ms{suffix}': float(np.percentile(a, 50)),
        f'{prefix}_p99_ms{suffix}': float(np.percentile(a, 99)),
        f'{prefix}_max_ms{suffix}': float(a.max()),
    }


class PlantRun:
    """The plant node without ROS (module docstring); the node sets the attributes.

    Attributes
    ----------
    hw : SimPlant
        The model, active, in the run's mode; the loop reads and writes it.
    names : list of str
        The joints, in command-index order.
    mode : {'lockstep', 'realtime'}
    eps, period_ns : float, int
        The control period [s] and [ns].
    n_steps : int
        Periods of the run (0: no end).
    p : dict
        The node's parameter values by name.
    loop : PlantLoop
    estop : EmergencyStop
        The emergency-stop latch.
    guard : PublisherGuard
    foreign_policy : str
        ``foreign_publishers``: ``warn`` or ``stop``.
    rejected : int
        Malformed or unexpected commands ignored.
    finished : RunFinished or None
        Set by :meth:`finish`.
    started : bool
        True once the clock started (every subscriber and command publisher matched).
    wall0 : float
        Steady-clock time [s] of the start (node creation, then the clock's start).
    """

    hw: SimPlant
    names: list[str]
    mode: str
    eps: float
    period_ns: int
    n_steps: int
    p: PlantNodeParams
    loop: PlantLoop
    estop: EmergencyStop
    guard: PublisherGuard
    foreign_policy: str
    rejected: int
    finished: RunFinished | None
    started: bool
    wall0: float
    _last_progress: float
    _readers: dict[str, JointStateReader]

    # -- the I/O primitives (the node implements them) -------------------------------------
    def publish_sample(self, sample: JointSample) -> None:
        """Publish ``sample`` (the hardware's ``read``), stamped ``sample.stamp_ns`` [ns].

        With ``sample.applied`` (real time) the message carries what the motors received
        (``<joint>_applied``, docs/contract.md § 2).
        """
        raise NotImplementedError

    def publish_clock(self, stamp: int) -> None:
        """Publish ``/clock`` at ``stamp`` [ns] (lockstep)."""
        raise NotImplementedError

    def publish_status(self, stamp: int, level: int, message: str, values: dict[str, Any]) -> None:
        """Publish one plant status on ``/diagnostics``, stamped ``stamp`` [ns]."""
        raise NotImplementedError

    def flush(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` [s] until every subscriber acknowledged what went out."""
        raise NotImplementedError

    def log(self, level: int, message: str) -> None:
        """Log ``message`` (OK: info, else error)."""
        raise NotImplementedError

    def warn(self, message: str) -> None:
        """Log a warning, at most once a second."""
        raise NotImplementedError

    def reject(self, why: str) -> None:
        """Count and (throttled) log an ignored message."""
        raise NotImplementedError

    def ros_now_ns(self) -> int:
        """The ROS clock now [ns]."""
        raise NotImplementedError

    def start_timer(self, period_s: float, callback: Callable[[], None]) -> Timer:
        """Call ``callback`` every ``period_s`` [s] of the steady clock from now on."""
        raise NotImplementedError

    def matches(self) -> tuple[int, list[str]]:
        """Subscribers of the samples; the joints without a command publisher."""
        raise NotImplementedError

    # -- the run ---------------------------------------------------------------------------
    def finish(self, code: int, message: str, level: int = OK) -> None:
        """End the run: final diagnostics, log, exit code.

        The plant is the first node to exit: before it does, every subscriber must have
        acknowledged what it published (the last samples, /clock, the final report), or a
        subscriber that lags -- the recorder on a loaded machine -- would lose the samples still
        in flight when the process ends. Waited for up to FINAL_REPORT_ACK_S in all.
        """
        self.diagnostics(level, message, self.loop.stats(final=True))
        self.hw.on_deactivate()  # 0 V on every motor: nothing is integrated any more
        self.flush(FINAL_REPORT_ACK_S)
        self.log(OK if code == 0 else ERROR, message)
        self.finished = RunFinished(code, message)

    def emergency_stop(self) -> tuple[bool, str]:
        """``~/emergency_stop``: 0 V on every motor from the next period on, latched."""
        if not self.estop.engaged:
            step = self.loop.stop_all()
            success, message = self.estop.trigger(step)
            self.log(ERROR, message)
            self.diagnostics(ERROR, message)
            return success, message
        return self.estop.trigger(self.estop.stop_step)

    def reset(self) -> tuple[bool, str]:
        """``~/reset``: release the emergency stop; later commands take effect again."""
        success, message = self.estop.reset(self.loop.current_step())
        if success:
            self.log(OK, message)
            self.diagnostics(OK, message)
        return success, message

    def on_shutdown(self) -> None:
        """Stopped by a signal: the final report, naming the last step, as at a run's end."""
        if self.finished is None and self.started:
            self.diagnostics(OK, f'interrupted at step {self.loop.k}', self.loop.stats(final=True))

    def diagnostics(self, level: int, message: str, extra: dict[str, Any] | None = None) -> None:
        """Publish one plant status on ``/diagnostics``."""
        values: dict[str, Any] = {
            'step': self.loop.k,
            'sim_time_s': self.loop.k * self.eps,
            'wall_time_s': time.monotonic() - self.wall0,
            'rejected_messages': self.rejected,
        }
        if extra:
            values.update(extra)
        if self.estop.stops:
            values.update(
                self.estop.status(),
                emergency_stop_stamp_ns=self.loop.stamp_of(self.estop.stop_step),
            )
        self.publish_status(self.loop.diagnostics_stamp(), level, message, values)

    def progress(self) -> None:
        """Progress and timing on ``/diagnostics`` and the log, every progress period."""
        now = time.monotonic()
        if now - self._last_progress < self.p.progress_period_s:
            return
        self._last_progress = now
        extra = self.loop.stats(final=False)
        wall = now - self.wall0
        t = self.loop.k * self.eps
        rtf = t / wall if wall > 0 else 0.0
        extra['real_time_factor'] = rtf
        level, message = self.loop.health()
        if self.estop.engaged:
            level, message = (
                ERROR,
                (f'emergency stop: 0 V on every motor since step {self.estop.stop_step}'),
            )
        if self.rejected:
            level = max(level, WARN)
            message += f'; {self.rejected} malformed message(s) ignored'
        self.diagnostics(level, message, extra)
        total = f'/{self.n_steps * self.eps:g}' if self.n_steps else ''
        served = (
            f'; served {extra["served_periods"]} of {extra["periods"]} periods'
            if 'served_periods' in extra  # real time
            else ''
        )
        self.log(OK, f't = {t:.3f}{total} s simulated, real-time factor {rtf:.2f}{served}')

    def on_foreign(self, found: list[ForeignPublisher]) -> None:
        """A foreign publisher on a command topic: report; with ``stop``, end the run.

        Real time: the affected motors get 0 V at once, then the run ends (exit code
        ``ExitCode.FOREIGN_PUBLISHER``); lockstep: the run ends before the
        next step.
        """
        what = f'foreign publisher(s): {PublisherGuard.describe(found)}'
        extra = {FOREIGN_KEY: PublisherGuard.describe(self.guard.foreign)}
        if self.foreign_policy == 'warn' or self.finished is not None:
            self.diagnostics(ERROR, what + ' (foreign_publishers = warn: the run goes on)', extra)
            return
        joints = [
            i for i, j in enumerate(self.names) if any(f.topic == command_topic(j) for f in found)
        ]
        if self.mode == 'realtime' and joints:
            self.loop.zero(joints)
            what += '; 0 V applied to ' + ', '.join(self.names[i] for i in joints)
        self.finish(
            ExitCode.FOREIGN_PUBLISHER, what + '; run stopped (foreign_publishers = stop)', ERROR
        )

    def graph_ready(self, now: float) -> bool:
        """Whether the sample topic has its subscribers and every joint a commander.

        Stops the run with exit code 5 once ``lockstep.startup_timeout_s`` has passed.
        """
        n = self.p.lockstep.min_subscribers
        subscribers, silent = self.matches()
        short = subscribers < n
        if not short and not silent:
            return True
        if now - self.wall0 > self.p.lockstep.startup_timeout_s:
            self.finish(
                ExitCode.NOT_READY,
                'graph not ready after '
                f'{self.p.lockstep.startup_timeout_s} s: no command publisher for '
                f'{silent or "-"}; '
                f'{subscribers} of {n} subscribers on '
                f'{JOINT_STATES}',
                ERROR,
            )
        return False

    def _on_watchdog(self) -> None:
        if self.finished is not None:
            return
        now = time.monotonic()
        if not self.started:
            if self.graph_ready(now):
                self.started = True
                self.wall0 = now
                self._last_progress = now
                self.loop.start(now)
            return
        self.loop.watchdog(now)

    def _on_command(self, joint: int, data: bytes) -> None:
        if self.finished is not None:
            return
        name = self.names[joint]
        try:
            stamp, _, _, effort = self._readers[name].read(data)
            v = float(effort[0])
            if not np.isfinite(v):
                raise ContractError(f'{command_topic(name)}: no effort value')
            if abs(v) > self.p.limits.command_v:
                raise ContractError(
                    f'{command_topic(name)}: |v| = {abs(v):.3g} V beyond '
                    f'limits.command_v = {self.p.limits.command_v:g} V'
                )
        except ContractError as exc:
            self.reject(str(exc))
            return
        if self.started:
            self.loop.command(joint, stamp, v)
