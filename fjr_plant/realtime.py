"""The plant's real-time loop (ROS-free): a sample every period of the wall clock.

Each sample is stamped with its nominal instant t_0 + k ε; a command takes effect when it
arrives, part-way through the period (as on real hardware), and 0 V replaces a command older
than ``realtime.command_timeout_s``. The loop drives its hardware (``fjr/SimPlant``) through
``read`` / ``write`` as the controller manager's real-time loop does: each command is a
``write`` of its joint at its arrival instant, each tick a ``read`` of the newest period due
(:func:`fjr_plant.piecewise.integrate_events` integrates the switches there), and the command
timeout the hardware's :attr:`~fjr_plant.hardware.SimPlant.before_period`. Instants are on
the manager's real-time clock: the ROS clock at t_0, then the steady clock. The node that
runs the loop is a :class:`~fjr_plant.run.PlantRun`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from fjr_hardware.interface import JointSample
from fjr_msgs_py.chatter import CHATTER_FROM_S
from fjr_msgs_py.contract import ERROR, OK, WARN
from fjr_msgs_py.convert import NS_PER_S
from fjr_msgs_py.exit_codes import ExitCode
from fjr_plant.piecewise import TICK_TOLERANCE
from fjr_plant.run import PlantRun, Timer, percentiles_ms
from fjr_robot.errors import PlantDivergedError
from fjr_rt.thresholds import Thresholds, ending

#: Samples whose answers are still being counted.
PENDING_SAMPLES = 1000


class RealtimeLoop:
    """Wall clock: a sample every period; commands applied on arrival, part-way through.

    Sample k is stamped ``t0 + k · period_ns`` (t0: the ROS clock when the run starts) and
    taken at the steady-clock instant ``wall0 + k ε``. A command is accepted only if it
    answers a sample this plant published and is newer than the joint's last one; it takes
    effect at its arrival, measured on the steady clock. Its latency is the arrival minus its
    sample's instant; it is *late* when it arrives after the next sample's instant. A period k
    is *served* when every joint answered sample k, *served in time* when every answer arrived
    before t_{k+1}.
    """

    def __init__(self, node: PlantRun) -> None:
        self.node = node
        n = len(node.names)
        self.t0_ns = 0
        self.wall0 = 0.0
        self.published_k = -1
        #: The hardware's step: its state is that of t_0 + k ε.
        self.k = 0
        self._command = np.zeros(n)  # the voltages of a one-joint write
        node.hw.before_period = self._timeouts  # the command timeout, period by period
        self.last_cmd_k = [-1] * n
        self.pending: dict[int, tuple[int, int]] = {}  # sample -> (answers, answers in time)
        self.served = 0
        self.served_in_time = 0
        self.missed = 0
        self.published = 0
        self.late = [0] * n
        self.answered = [0] * n
        self.stale_steps = [0] * n
        self.stale: list[str] = []
        self.latency: list[list[float]] = [[] for _ in range(n)]
        self.jumps = [0] * n  # chatter: |Δv| > thresholds.chatter_jump_v between commands
        self._applied_v = [0.0] * n
        self.reported = [0] * n  # latencies already summarised in a progress report
        self.tick_lateness: list[float] = []
        self._timer: Timer | None = None
        self.started = False

    def diagnostics_stamp(self) -> int:
        """The ROS clock now [ns]."""
        return self.node.ros_now_ns()

    def start(self, now: float) -> None:
        """Start the steady timer at the control rate; its first tick takes sample 0."""
        self.started = True
        self._timer = self.node.start_timer(self.node.eps, self.tick)

    def _anchor(self) -> None:
        """At the first tick: anchor the sample grid on the timer's own schedule.

        rcl timers keep their phase, so a tick's lateness is then the executor's, not the
        timer's phase.
        """
        node = self.node
        now = time.monotonic()
        ros_now = node.ros_now_ns()
        assert self._timer is not None, 'start() first'
        until_next = self._timer.time_until_next_call() or 0
        scheduled = now + until_next / NS_PER_S - node.eps
        if not now - node.eps < scheduled <= now:
            scheduled = now
        self.wall0 = scheduled
        self.t0_ns = ros_now - round((now - scheduled) * NS_PER_S)
        self._publish(self.node.hw.read(self.t0_ns, self.node.period_ns))

    def _publish(self, sample: JointSample) -> None:
        """Publish ``sample`` (it carries what the motors received: ``<joint>_applied``)."""
        self.node.publish_sample(sample)
        self.published_k = self.k
        self.published += 1

    def _clock_ns(self, since_wall0_s: float) -> int:
        """The instant ``since_wall0_s`` [s] after the start on the hardware's clock [ns]."""
        return self.t0_ns + round(since_wall0_s * NS_PER_S)

    def current_step(self) -> int:
        """Index of the newest published sample."""
        return self.published_k

    def stamp_of(self, k: int) -> int:
        """Stamp [ns] of sample ``k``."""
        return self.t0_ns + k * self.node.period_ns

    def stop_all(self) -> int:
        """Emergency stop: 0 V on every motor from this instant (a switch now, in its period).

        Returns the first step whose period is at 0 V throughout: the next one.
        """
        node = self.node
        zeros = np.zeros(len(node.names))
        if self.published_k < 0:
            node.hw.write(0, node.period_ns, zeros)
            return 0
        arrival = time.monotonic() - self.wall0
        node.hw.write(self._clock_ns(arrival), node.period_ns, zeros)
        return int(arrival / node.eps) + 1

    def zero(self, joints: list[int]) -> None:
        """0 V on these motors from now on."""
        node = self.node
        now = self._clock_ns(time.monotonic() - self.wall0) if self.published_k >= 0 else 0
        node.hw.write(now, node.period_ns, np.zeros(len(node.names)), joints)

    def watchdog(self, now: float) -> None:
        """Nothing to watch: the timer drives the loop."""

    def command(self, joint: int, stamp: int, v: float) -> None:
        """Apply a command from now on, if it answers a published sample newer than the last."""
        node = self.node
        arrival = time.monotonic() - self.wall0
        k, rem = divmod(stamp - self.t0_ns, node.period_ns)
        if rem or k < 0 or k > self.published_k:
            node.reject(
                f'command from {node.names[joint]}: stamp {stamp} ns answers no '
                'sample this plant published'
            )
            return
        if k <= self.last_cmd_k[joint]:
            node.reject(f'command from {node.names[joint]}: sample {k} already answered')
            return
        self.last_cmd_k[joint] = k
        if node.estop.admits(k):
            if (
                abs(v - self._applied_v[joint]) > node.p.thresholds.chatter_jump_v
                and arrival >= CHATTER_FROM_S
            ):
                self.jumps[joint] += 1
            self._applied_v[joint] = v
            self._command[joint] = v
            node.hw.write(self._clock_ns(arrival), node.period_ns, self._command, (joint,))
        latency = arrival - k * node.eps
        self.latency[joint].append(latency)
        self.answered[joint] += 1
        late = latency > node.eps
        if late:
            self.late[joint] += 1
        answered, in_time = self.pending.get(k, (0, 0))
        answered, in_time = answered + 1, in_time + (not late)
        if answered == len(node.names):
            self.served += 1
            self.served_in_time += in_time == answered
            self.pending.pop(k, None)
        else:
            self.pending[k] = (answered, in_time)
        if len(self.pending) > PENDING_SAMPLES:  # samples never completed: forget the oldest
            self.pending.pop(min(self.pending))

    def tick(self) -> None:
        """The timer's tick: read the hardware at the period due, publish its sample."""
        node = self.node
        if node.finished is not None:
            return
        if self.published_k < 0:
            self._anchor()
            return
        now = time.monotonic() - self.wall0
        k_due = int(now / node.eps + TICK_TOLERANCE)
        if node.n_steps:
            k_due = min(k_due, node.n_steps)
        if k_due <= self.k:
            return
        self.tick_lateness.append(now - k_due * node.eps)
        first = self.k
        try:
            sample = node.hw.read(self.stamp_of(k_due), node.period_ns)
        except PlantDivergedError as exc:
            node.finish(ExitCode.DIVERGED, str(exc), ERROR)
            return
        self.k = k_due
        self.missed += k_due - first - 1
        self._publish(sample)
        if node.n_steps and self.k >= node.n_steps:
            self._complete()
            return
        node.progress()

    def judged(self) -> dict[str, float]:
        """The statistics the thresholds judge (:func:`fjr_rt.thresholds.verdict`'s keys)."""
        span_s = self.k * self.node.eps - CHATTER_FROM_S
        out = {
            'served_fraction': self.counters()['served_fraction'],
            'chatter.jumps_per_s': max(self.jumps) / span_s if span_s > 0 else 0.0,
        }
        latency = percentiles_ms([x for lat in self.latency for x in lat], 'latency')
        if latency:  # as the final report's latency_p99_ms (stats)
            out['latency.p99_ms'] = latency['latency_p99_ms']
        return out

    def _complete(self) -> None:
        """The run's end: its verdict on the thresholds (ERROR: exit 8), then finish."""
        node = self.node
        summary = (
            f'run complete: {self.k * node.eps:.3f} s at real time, '
            f'{self.served} of {self.k} periods served, {self.missed} samples missed'
        )
        node.finish(*ending(summary, self.judged(), Thresholds.of(node.p.thresholds)))

    def _timeouts(self, p: int, v: np.ndarray) -> None:
        """The hardware's ``before_period``: 0 V in ``v`` for a stale motor.

        Stale: its last command answers a sample older than ``realtime.command_timeout_s``.
        """
        node = self.node
        self.k = p  # the hardware integrates period p: its state is that of t_p
        timeout = node.p.realtime.command_timeout_s
        stale = []
        for j, name in enumerate(node.names):
            k = max(self.last_cmd_k[j], 0)  # before a first command: from the start
            if (p - k) * node.eps > timeout:
                v[j] = 0.0
                stale.append(name)
                self.stale_steps[j] += 1
        if stale != self.stale:
            self.stale = stale
            if stale:
                node.warn(
                    f'no command within realtime.command_timeout_s = {timeout} s from '
                    f'{", ".join(stale)}: applying 0 V to its motor'
                )
            node.diagnostics(
                WARN if stale else OK,
                f'0 V (stale command): {", ".join(stale)}' if stale else 'every motor commanded',
                self.counters(),
            )

    def health(self) -> tuple[int, str]:
        """Level and message of a progress report."""
        if self.stale:
            return WARN, f'0 V (stale command): {", ".join(self.stale)}'
        return OK, 'running'

    def counters(self) -> dict[str, Any]:
        """Cumulative counters of the run, per joint where they are per joint."""
        node = self.node
        periods = self.k
        out: dict[str, Any] = {
            'periods': periods,
            'served_periods': self.served,
            'served_fraction': self.served / periods if periods else 0.0,
            'served_in_time_periods': self.served_in_time,
            'served_in_time_fraction': self.served_in_time / periods if periods else 0.0,
            'missed_steps': self.missed,
            'published_samples': self.published,
            'stale_command_joints': ','.join(self.stale) or '-',
        }
        for j, name in enumerate(node.names):
            out[f'skipped_samples.{name}'] = max(0, self.published - self.answered[j])
            out[f'late_commands.{name}'] = self.late[j]
            out[f'stale_command_steps.{name}'] = self.stale_steps[j]
            out[f'chatter_jumps.{name}'] = self.jumps[j]
        return out

    def stats(self, final: bool) -> dict[str, Any]:
        """Counters, plus latency [ms] per joint: whole run if ``final``, else since last."""
        out = self.counters()
        lateness: list[float] = self.tick_lateness
        out.update(percentiles_ms(lateness, 'tick_lateness'))
        self.tick_lateness = []
        everyone: list[float] = []
        for j, name in enumerate(self.node.names):
            samples = self.latency[j] if final else self.latency[j][self.reported[j] :]
            self.reported[j] = len(self.latency[j])
            out.update(percentiles_ms(samples, 'latency', f'.{name}'))
            everyone.extend(samples)
        out.update(percentiles_ms(everyone, 'latency'))
        return out
