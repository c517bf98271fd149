"""The plant node: integrates the electro-mechanical model and publishes its measurements.

Publishes one ``/joint_states`` message per sample (joints, then ``<joint>_motor``
entries; ``/clock`` too in lockstep) and ``/diagnostics``; subscribes one
``/<joint>/voltage_command`` per joint. A hardware driver that replaces it speaks the same
topics.

Lockstep (default): the plant publishes the sample at t_k, waits until it holds every
joint's command stamped t_k, integrates one period and publishes t_{k+1}. Real time: a
steady timer at the control rate; each sample is stamped with its nominal instant
t_0 + k ε; a command takes effect when it arrives, part-way through the period (as on real
hardware), and 0 V replaces a command older than ``realtime.command_timeout_s``.

Services ``~/emergency_stop`` and ``~/reset`` (``std_srvs/srv/Trigger``): 0 V on every
motor from the next period on, latched until reset (:mod:`fjr_msgs_py.estop`).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import rclpy.clock
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fjr_msgs_py.cdr import ContractEncoder, encode_clock, JointStateReader
from fjr_msgs_py.contract import (CLOCK, CLOCK_QOS, command_topic, CONTROLLER_STATE_FIELDS,
                                  DIAGNOSTICS, DIAGNOSTICS_QOS, JOINT_STATES, LATCHED_QOS,
                                  MODES, reader_qos, ROBOT_DESCRIPTION, STREAM_QOS)
from fjr_msgs_py.convert import make_time, NS_PER_S, period_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.estop import EmergencyStop
from fjr_plant.urdf import to_urdf
from fjr_msgs_py.guard import (check_policy, EXIT_FOREIGN_PUBLISHER, expected_from_params,
                              FINAL_REPORT_ACK_S, FOREIGN_KEY, ForeignPublisher,
                              PublisherGuard, watch)
from fjr_msgs_py.params import node_help
from fjr_msgs_py.ros import diagnostic_array, qos_profile, RCLPY_CLASSES
from fjr_msgs_py.ros_params import declare_specs, ParameterStartupError
from fjr_msgs_py.spin import realtime_priority, run_node
from fjr_plant.core import PlantCore
from fjr_plant.errors import (EXIT_DIVERGED, EXIT_NO_COMMAND, EXIT_NOT_READY, PlantDivergedError,
                              PlantError)
from fjr_plant.node_params import PLANT_SPECS
from fjr_plant.from_ros import plant_node_params, plant_params_from_ros
from fjr_plant.node_params_gen import PlantNodeParams

#: Wall period [s] of the watchdog (start-up wait, lockstep retransmission and timeout).
WATCHDOG_PERIOD_S = 0.01
#: Real time: samples whose answers are still being counted.
PENDING_SAMPLES = 1000
#: Real time: a tick this fraction of a period early still takes its sample (float rounding).
TICK_TOLERANCE = 1e-6


class RunFinished(Exception):
    """How a run ended: the exit code and the message (set on the node, never raised)."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def _percentiles_ms(samples: list[float], prefix: str, suffix: str = '') -> dict[str, float]:
    if not samples:
        return {}
    a = np.asarray(samples) * 1e3
    return {f'{prefix}_p50_ms{suffix}': float(np.percentile(a, 50)),
            f'{prefix}_p99_ms{suffix}': float(np.percentile(a, 99)),
            f'{prefix}_max_ms{suffix}': float(a.max())}


class PlantNode(Node):
    """The simulated robot as a ROS 2 node (lockstep or real time)."""

    def __init__(self, **kwargs: Any) -> None:
        # declare_specs sees what the params file sets as declared parameters
        super().__init__('plant',
                         automatically_declare_parameters_from_overrides=True, **kwargs)
        try:
            p = plant_node_params(declare_specs(self, PLANT_SPECS))
        except PlantError as exc:
            raise ParameterStartupError(str(exc)) from exc
        if p.mode not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        try:
            self.params = plant_params_from_ros(p)
            self.core = PlantCore(self.params, p.control_period_s)
        except PlantError as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.mode: str = p.mode
        try:
            self.foreign_policy = check_policy(p.foreign_publishers)
        except ValueError as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.names = list(self.params.joint_names)
        self.eps: float = p.control_period_s
        self.period_ns = period_ns(self.eps)
        self.n_steps = round(p.duration_s / self.eps) if p.duration_s > 0 else 0
        self.p = p

        self.pub_state = self.create_publisher(JointState, JOINT_STATES,
                                               qos_profile(STREAM_QOS))
        self.pub_clock = self.create_publisher(Clock, CLOCK, qos_profile(CLOCK_QOS))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                              qos_profile(DIAGNOSTICS_QOS))
        # The arm's URDF, latched, as robot_state_publisher offers it.
        self.pub_description = self.create_publisher(String, ROBOT_DESCRIPTION,
                                                     qos_profile(LATCHED_QOS))
        self.pub_description.publish(String(data=to_urdf(self.params)))
        # Messages travel as CDR bytes (raw): built and parsed by fjr_msgs_py.cdr, the very
        # encoder the offline simulator writes its bags with.
        self._enc = ContractEncoder(self.names, [f for f, _ in CONTROLLER_STATE_FIELDS])
        self._readers = {j: JointStateReader([j], command_topic(j), exact=True)
                         for j in self.names}
        cmd_qos = qos_profile(reader_qos(self.mode))
        self._cmd_subs = [self.create_subscription(JointState, command_topic(j),
                                                   lambda data, i=i: self._on_command(i, data),
                                                   cmd_qos, raw=True)
                          for i, j in enumerate(self.names)]
        self.rejected = 0
        self.finished: RunFinished | None = None
        #: True once the clock started (every subscriber and command publisher matched).
        self.started = False
        #: Steady-clock time [s] of the start (node creation, then the clock's start).
        self.wall0 = time.monotonic()
        self._last_progress = self.wall0
        self.loop: LockstepLoop | RealtimeLoop = (
            LockstepLoop(self) if self.mode == 'lockstep' else RealtimeLoop(self))
        # Emergency stop (fjr_msgs_py.estop): 0 V on every motor, latched until ~/reset.
        self.estop = EmergencyStop()
        self.create_service(Trigger, '~/emergency_stop', self._on_emergency_stop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog, clock=steady)
        self.guard = PublisherGuard(self, expected_from_params(
            p, self.names, {command_topic(j): f'command:{j}' for j in self.names}))
        self._guard_timer = watch(self, self.guard, p.foreign_publishers_check_period_s,
                                  self.on_foreign)
        if self.mode == 'realtime' and p.realtime.priority > 0:
            self.get_logger().info(realtime_priority(priority=p.realtime.priority))
        self.get_logger().info(
            f'{self.mode} plant, {len(self.names)} joints, ε = {self.eps} s, '
            f'{self.core.kernel.substeps(self.eps)} RK4 substeps, '
            + (f'{self.n_steps} steps' if self.n_steps else 'no end'))

    # -- shared by both loops --------------------------------------------------------------
    def publish_sample(self, stamp: int) -> None:
        """Publish the current state as the sample stamped ``stamp`` [ns]."""
        self.pub_state.publish(self._enc.state(stamp, self.core.sample()))

    def finish(self, code: int, message: str, level: bytes = DiagnosticStatus.OK) -> None:
        """End the run: final diagnostics, log, exit code.

        The plant is the first node to exit: before it does, every subscriber must have
        acknowledged what it published (the last samples, /clock, the final report), or a
        subscriber that lags -- the recorder on a loaded machine -- would lose the samples still
        in flight when the process ends. Waited for up to FINAL_REPORT_ACK_S in all.
        """
        self.diagnostics(level, message, self.loop.stats(final=True))
        deadline = time.monotonic() + FINAL_REPORT_ACK_S
        for pub in (self.pub_state, self.pub_clock, self.pub_diag):
            pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        (self.get_logger().info if code == 0 else self.get_logger().error)(message)
        self.finished = RunFinished(code, message)

    def _on_emergency_stop(self, request: Any, response: Any) -> Any:
        """``~/emergency_stop``: 0 V on every motor from the next period on, latched."""
        if not self.estop.engaged:
            step = self.loop.stop_all()
            response.success, response.message = self.estop.trigger(step)
            self.get_logger().error(response.message)
            self.diagnostics(DiagnosticStatus.ERROR, response.message)
        else:
            response.success, response.message = self.estop.trigger(self.estop.stop_step)
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        """``~/reset``: release the emergency stop; later commands take effect again."""
        response.success, response.message = self.estop.reset(self.loop.current_step())
        if response.success:
            self.get_logger().info(response.message)
            self.diagnostics(DiagnosticStatus.OK, response.message)
        return response

    def on_shutdown(self) -> None:
        """Stopped by a signal: the final report, naming the last step, as at a run's end."""
        if self.finished is None and self.started:
            self.diagnostics(DiagnosticStatus.OK, f'interrupted at step {self.core.k}',
                             self.loop.stats(final=True))

    def diagnostics(self, level: bytes, message: str,
                    extra: dict[str, Any] | None = None) -> None:
        """Publish one plant status on ``/diagnostics``."""
        values = {'step': self.core.k, 'sim_time_s': self.core.t,
                  'wall_time_s': time.monotonic() - self.wall0,
                  'rejected_messages': self.rejected}
        if extra:
            values.update(extra)
        if self.estop.stops:
            values.update(self.estop.status(),
                          emergency_stop_stamp_ns=self.loop.stamp_of(self.estop.stop_step))
        self.pub_diag.publish(diagnostic_array(
            make_time(RCLPY_CLASSES, self.loop.diagnostics_stamp()), 'plant', level, message,
            'fjr_sim', values))

    def progress(self) -> None:
        """Progress and timing on ``/diagnostics`` and the log, every progress period."""
        now = time.monotonic()
        if now - self._last_progress < self.p.progress_period_s:
            return
        self._last_progress = now
        extra = self.loop.stats(final=False)
        wall = now - self.wall0
        rtf = self.core.t / wall if wall > 0 else 0.0
        extra['real_time_factor'] = rtf
        level, message = self.loop.health()
        if self.estop.engaged:
            level, message = DiagnosticStatus.ERROR, (
                f'emergency stop: 0 V on every motor since step {self.estop.stop_step}')
        if self.rejected:
            level = max(level, DiagnosticStatus.WARN)
            message += f'; {self.rejected} malformed message(s) ignored'
        self.diagnostics(level, message, extra)
        total = f'/{self.n_steps * self.eps:g}' if self.n_steps else ''
        self.get_logger().info(f't = {self.core.t:.3f}{total} s simulated, '
                               f'real-time factor {rtf:.2f}')

    def on_foreign(self, found: list[ForeignPublisher]) -> None:
        """A foreign publisher on a command topic: report; with ``stop``, end the run.

        Real time: the affected motors get 0 V at once, then the run ends (exit code
        :data:`~fjr_msgs_py.guard.EXIT_FOREIGN_PUBLISHER`); lockstep: the run ends before the
        next step.
        """
        what = f'foreign publisher(s): {PublisherGuard.describe(found)}'
        extra = {FOREIGN_KEY: PublisherGuard.describe(self.guard.foreign)}
        if self.foreign_policy == 'warn' or self.finished is not None:
            self.diagnostics(DiagnosticStatus.ERROR, what + ' (foreign_publishers = warn: '
                             'the run goes on)', extra)
            return
        joints = [i for i, j in enumerate(self.names)
                  if any(f.topic == command_topic(j) for f in found)]
        if self.mode == 'realtime' and joints:
            self.loop.zero(joints)
            what += '; 0 V applied to ' + ', '.join(self.names[i] for i in joints)
        self.finish(EXIT_FOREIGN_PUBLISHER, what + '; run stopped (foreign_publishers = stop)',
                    DiagnosticStatus.ERROR)

    def reject(self, why: str) -> None:
        """Count and (throttled) log an ignored message."""
        self.rejected += 1
        self.get_logger().warning(f'ignored command: {why}', throttle_duration_sec=1.0)

    def graph_ready(self, now: float) -> bool:
        """Whether the sample topic has its subscribers and every joint a commander.

        Stops the run with exit code 5 once ``lockstep.startup_timeout_s`` has passed.
        """
        n = self.p.lockstep.min_subscribers
        short = self.pub_state.get_subscription_count() < n
        silent = [j for j in self.names if self.count_publishers(command_topic(j)) < 1]
        if not short and not silent:
            return True
        if now - self.wall0 > self.p.lockstep.startup_timeout_s:
            self.finish(EXIT_NOT_READY, 'graph not ready after '
                        f'{self.p.lockstep.startup_timeout_s} s: no command publisher for '
                        f'{silent or "-"}; '
                        f'{self.pub_state.get_subscription_count()} of {n} subscribers on '
                        f'{JOINT_STATES}', DiagnosticStatus.ERROR)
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
                raise ContractError(f'{command_topic(name)}: |v| = {abs(v):.3g} V beyond '
                                    f"limits.command_v = {self.p.limits.command_v:g} V")
        except ContractError as exc:
            self.reject(str(exc))
            return
        if self.started:
            self.loop.command(joint, stamp, v)


class LockstepLoop:
    """Simulated time: one period per complete set of commands for the current sample."""

    def __init__(self, node: PlantNode) -> None:
        self.node = node
        self.commands: dict[int, float] = {}
        self.published_at = 0.0  # last (re)transmission of the current sample [s, monotonic]
        self.step_published_at = 0.0  # its first transmission: the timeout counts from here
        self.retransmits = 0
        self.latencies: list[float] = []
        self.round_trips: list[float] = []

    def stamp(self) -> int:
        """Stamp of the current sample, k · period_ns."""
        return self.node.core.k * self.node.period_ns

    def diagnostics_stamp(self) -> int:
        """Simulated time of the current sample [ns]."""
        return self.stamp()

    def current_step(self) -> int:
        """Index of the current sample."""
        return self.node.core.k

    def stamp_of(self, k: int) -> int:
        """Stamp [ns] of sample ``k``."""
        return k * self.node.period_ns

    def stop_all(self) -> int:
        """Emergency stop: the current sample's period is integrated at 0 V; its index."""
        return self.node.core.k

    def start(self, now: float) -> None:
        """Publish sample 0."""
        self._publish(now)

    def _publish(self, now: float, first: bool = True) -> None:
        node = self.node
        stamp = self.stamp()
        node.pub_clock.publish(encode_clock(stamp))
        node.publish_sample(stamp)
        if first:
            self.step_published_at = now
        self.published_at = now

    def command(self, joint: int, stamp: int, v: float) -> None:
        """Take joint's command; advance once every joint answered the current sample."""
        node = self.node
        current = self.stamp()
        if stamp < current:
            return  # a late answer to an earlier (re-sent) sample: harmless, not counted
        if stamp != current:
            node.reject(f'command from {node.names[joint]}: stamp {stamp} ns is not the '
                        f'current step {current} ns')
            return
        self.commands[joint] = v
        if len(self.commands) == len(node.names):
            self._advance()

    def _advance(self) -> None:
        node, core = self.node, self.node.core
        if node.n_steps and core.k >= node.n_steps:
            node.finish(0, f'run complete: {core.t:.6f} s simulated in '
                        f'{time.monotonic() - node.wall0:.2f} s wall')
            return
        t_start = time.monotonic()
        self.round_trips.append(t_start - self.published_at)
        v = np.array([self.commands[i] for i in range(len(node.names))])
        if node.estop.engaged:
            v[:] = 0.0
        self.commands.clear()
        try:
            core.advance(v)
        except PlantDivergedError as exc:
            node.finish(EXIT_DIVERGED, str(exc), DiagnosticStatus.ERROR)
            return
        self._publish(time.monotonic())
        self.latencies.append(time.monotonic() - t_start)
        node.progress()

    def watchdog(self, now: float) -> None:
        """Command timeout (exit 4) and retransmission of an unanswered sample."""
        node = self.node
        # Step 0's answers include the controllers' start-up (discovery, first matching), so
        # they get the start-up allowance; every later step the command timeout.
        names = PlantNodeParams.names().lockstep
        name, limit = ((names.startup_timeout_s, node.p.lockstep.startup_timeout_s)
                       if node.core.k == 0 else
                       (names.command_timeout_s, node.p.lockstep.command_timeout_s))
        if now - self.step_published_at > limit:
            missing = [j for i, j in enumerate(node.names) if i not in self.commands]
            node.finish(EXIT_NO_COMMAND, f'no command from {", ".join(missing)} for step '
                        f'{node.core.k} within {name} = {limit} s; stopping',
                        DiagnosticStatus.ERROR)
            return
        if now - self.published_at > node.p.lockstep.retransmit_period_s:
            # Start-up race or a sample lost under load: send the same sample again; the
            # controllers answer a repeated stamp with the same command.
            self.retransmits += 1
            self._publish(now, first=False)

    def health(self) -> tuple[bytes, str]:
        """Level and message of a progress report."""
        return DiagnosticStatus.OK, 'running'

    def stats(self, final: bool) -> dict[str, Any]:
        """Timing since the last report: step latency and round trip [ms]."""
        out: dict[str, Any] = {'retransmits': self.retransmits, 'missed_steps': 0}
        out.update(_percentiles_ms(self.latencies, 'latency'))
        out.update(_percentiles_ms(self.round_trips, 'round_trip'))
        self.latencies.clear()
        self.round_trips.clear()
        return out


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

    def __init__(self, node: PlantNode) -> None:
        self.node = node
        n = len(node.names)
        self.t0_ns = 0
        self.wall0 = 0.0
        self.published_k = -1
        self.v = np.zeros(n)
        self.events: list[tuple[float, int, float]] = []  # (time since wall0 [s], joint, v)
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
        self.reported = [0] * n  # latencies already summarised in a progress report
        self.tick_lateness: list[float] = []
        self._timer: Any = None
        self.started = False

    def diagnostics_stamp(self) -> int:
        """The ROS clock now [ns]."""
        return self.node.get_clock().now().nanoseconds

    def start(self, now: float) -> None:
        """Start the steady timer at the control rate; its first tick takes sample 0."""
        self.started = True
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._timer = self.node.create_timer(self.node.eps, self._tick, clock=steady)

    def _anchor(self) -> None:
        """At the first tick: anchor the sample grid on the timer's own schedule.

        rcl timers keep their phase, so a tick's lateness is then the executor's, not the
        timer's phase.
        """
        node = self.node
        now = time.monotonic()
        ros_now = node.get_clock().now().nanoseconds
        until_next = self._timer.time_until_next_call() or 0
        scheduled = now + until_next / NS_PER_S - node.eps
        if not now - node.eps < scheduled <= now:
            scheduled = now
        self.wall0 = scheduled
        self.t0_ns = ros_now - round((now - scheduled) * NS_PER_S)
        self._publish(0)

    def _publish(self, k: int) -> None:
        self.node.publish_sample(self.t0_ns + k * self.node.period_ns)
        self.published_k = k
        self.published += 1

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
        if self.published_k < 0:
            self.v[:] = 0.0
            return 0
        arrival = time.monotonic() - self.wall0
        self.events += [(arrival, j, 0.0) for j in range(len(self.node.names))]
        return int(arrival / self.node.eps) + 1

    def zero(self, joints: list[int]) -> None:
        """0 V on these motors from now on (pending commands for them dropped)."""
        self.events = [e for e in self.events if e[1] not in joints]
        for i in joints:
            self.v[i] = 0.0

    def watchdog(self, now: float) -> None:
        """Nothing to watch: the timer drives the loop."""

    def command(self, joint: int, stamp: int, v: float) -> None:
        """Apply a command from now on, if it answers a published sample newer than the last."""
        node = self.node
        arrival = time.monotonic() - self.wall0
        k, rem = divmod(stamp - self.t0_ns, node.period_ns)
        if rem or k < 0 or k > self.published_k:
            node.reject(f'command from {node.names[joint]}: stamp {stamp} ns answers no '
                        'sample this plant published')
            return
        if k <= self.last_cmd_k[joint]:
            node.reject(f'command from {node.names[joint]}: sample {k} already answered')
            return
        self.last_cmd_k[joint] = k
        if node.estop.admits(k):
            self.events.append((arrival, joint, v))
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

    def _tick(self) -> None:
        node, core = self.node, self.node.core
        if node.finished is not None:
            return
        if self.published_k < 0:
            self._anchor()
            return
        now = time.monotonic() - self.wall0
        k_due = int(now / node.eps + TICK_TOLERANCE)
        if node.n_steps:
            k_due = min(k_due, node.n_steps)
        if k_due <= core.k:
            return
        self.tick_lateness.append(now - k_due * node.eps)
        timeout = node.p.realtime.command_timeout_s
        first = core.k
        try:
            while core.k < k_due:
                p = core.k
                self._timeouts(p, timeout)
                end = (p + 1) * node.eps
                switches = []
                while self.events and self.events[0][0] < end:
                    t, j, v = self.events.pop(0)
                    switches.append((t - p * node.eps, j, v))
                self.v = core.advance(self.v, switches)
        except PlantDivergedError as exc:
            node.finish(EXIT_DIVERGED, str(exc), DiagnosticStatus.ERROR)
            return
        self.missed += k_due - first - 1
        if node.n_steps and core.k >= node.n_steps:
            self._publish(core.k)
            node.finish(0, f'run complete: {core.t:.3f} s at real time, '
                        f'{self.served} of {core.k} periods served, {self.missed} samples '
                        'missed')
            return
        self._publish(core.k)
        node.progress()

    def _timeouts(self, p: int, timeout: float) -> None:
        """0 V for a motor whose last command answers a sample older than ``timeout``."""
        node = self.node
        stale = []
        for j, name in enumerate(node.names):
            k = max(self.last_cmd_k[j], 0)  # before a first command: from the start
            if (p - k) * node.eps > timeout:
                self.v[j] = 0.0
                stale.append(name)
                self.stale_steps[j] += 1
        if stale != self.stale:
            self.stale = stale
            if stale:
                node.get_logger().warning(
                    f'no command within realtime.command_timeout_s = {timeout} s from '
                    f'{", ".join(stale)}: applying 0 V to its motor', throttle_duration_sec=1.0)
            node.diagnostics(DiagnosticStatus.WARN if stale else DiagnosticStatus.OK,
                             f'0 V (stale command): {", ".join(stale)}' if stale
                             else 'every motor commanded', self.counters())

    def health(self) -> tuple[bytes, str]:
        """Level and message of a progress report."""
        if self.stale:
            return DiagnosticStatus.WARN, f'0 V (stale command): {", ".join(self.stale)}'
        return DiagnosticStatus.OK, 'running'

    def counters(self) -> dict[str, Any]:
        """Cumulative counters of the run, per joint where they are per joint."""
        node = self.node
        periods = node.core.k
        out: dict[str, Any] = {
            'periods': periods, 'served_periods': self.served,
            'served_fraction': self.served / periods if periods else 0.0,
            'served_in_time_periods': self.served_in_time,
            'served_in_time_fraction': self.served_in_time / periods if periods else 0.0,
            'missed_steps': self.missed, 'published_samples': self.published,
            'stale_command_joints': ','.join(self.stale) or '-'}
        for j, name in enumerate(node.names):
            out[f'skipped_samples.{name}'] = max(0, self.published - self.answered[j])
            out[f'late_commands.{name}'] = self.late[j]
            out[f'stale_command_steps.{name}'] = self.stale_steps[j]
        return out

    def stats(self, final: bool) -> dict[str, Any]:
        """Counters, plus latency [ms] per joint: whole run if ``final``, else since last."""
        out = self.counters()
        lateness: list[float] = self.tick_lateness
        out.update(_percentiles_ms(lateness, 'tick_lateness'))
        self.tick_lateness = []
        everyone: list[float] = []
        for j, name in enumerate(self.node.names):
            samples = self.latency[j] if final else self.latency[j][self.reported[j]:]
            self.reported[j] = len(self.latency[j])
            out.update(_percentiles_ms(samples, 'latency', f'.{name}'))
            everyone.extend(samples)
        out.update(_percentiles_ms(everyone, 'latency'))
        return out


def main(args: list[str] | None = None) -> int:
    """Entry point of ``plant``; exits 0 at the end of ``duration_s``, non-zero on faults."""
    return run_node(
        'plant', PlantNode,
        lambda: node_help('plant', __doc__.strip().splitlines()[0] + ' Node name: plant (the '
                          "other nodes' expected_publishers.states). Exit codes: 0 done, "
                          '2 bad parameter, 3 divergence, 4 command timeout, 5 graph not '
                          'ready.', PLANT_SPECS),
        args, exit_code=lambda node: node.finished.code if node.finished is not None else None)


if __name__ == '__main__':
    sys.exit(main())
