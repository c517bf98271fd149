"""The plant node: integrates the electro-mechanical model and publishes its measurements.

Publishes ``/joint_states``, ``/motor_states``, ``/motor_currents`` (and ``/clock`` in
lockstep mode, ``/diagnostics`` always); subscribes one ``/<joint>/voltage_command`` per
joint. A hardware driver that replaces it speaks the same topics.

Lockstep (default): the plant publishes the state at t_k, waits until it holds every
joint's command stamped t_k, integrates one period and publishes t_{k+1}. Real time: a wall
timer at the control rate integrates with the latest commands (0 V for a stale one).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from fjr_msgs_py.params import node_help
from fjr_msgs_py.cdr import ContractEncoder, DecodedJointState, encode_clock
from fjr_msgs_py.contract import (CLOCK, CLOCK_QOS, command_topic, CONTROLLER_STATE_FIELDS,
                                  DIAGNOSTICS, DIAGNOSTICS_QOS, JOINT_STATES, MOTOR_CURRENTS,
                                  MOTOR_STATES, STREAM_QOS)
from fjr_msgs_py.convert import make_time, NS_PER_S, period_ns, read_command
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.ros import diagnostic_array, qos_profile, RCLPY_CLASSES
from fjr_msgs_py.ros_params import declare_specs, ParameterStartupError
from fjr_msgs_py.spin import run_node
from fjr_plant.core import DEFAULT_STATE_BOUNDS, PlantCore
from fjr_plant.errors import PlantDivergedError, PlantError
from fjr_plant.node_params import MODES, PLANT_SPECS
from fjr_plant.params import plant_params_from_ros

#: Wall period [s] of the lockstep watchdog (start-up wait, retransmission, timeout).
WATCHDOG_PERIOD_S = 0.01


class RunFinished(Exception):
    """How a run ended: the exit code and the message (set on the node, never raised)."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class PlantNode(Node):
    """The simulated robot as a ROS 2 node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('plant', **kwargs)
        p = declare_specs(self, PLANT_SPECS)
        if p['mode'] not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        try:
            self.params = plant_params_from_ros(p)
            bounds = {k: p[f'limits.{k}'] for k in DEFAULT_STATE_BOUNDS}
            self.core = PlantCore(self.params, p['control_period_s'], bounds=bounds)
        except PlantError as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.mode: str = p['mode']
        self.names = list(self.params.joint_names)
        self.eps: float = p['control_period_s']
        self.period_ns = period_ns(self.eps)
        self.n_steps = round(p['duration_s'] / self.eps) if p['duration_s'] > 0 else 0
        self.p = p

        state_qos = qos_profile(STREAM_QOS)
        self.pub_js = self.create_publisher(JointState, JOINT_STATES, state_qos)
        self.pub_ms = self.create_publisher(JointState, MOTOR_STATES, state_qos)
        self.pub_cur = self.create_publisher(JointState, MOTOR_CURRENTS, state_qos)
        self.pub_clock = self.create_publisher(Clock, CLOCK, qos_profile(CLOCK_QOS))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                              qos_profile(DIAGNOSTICS_QOS))
        self._pubs = {JOINT_STATES: self.pub_js, MOTOR_STATES: self.pub_ms,
                      MOTOR_CURRENTS: self.pub_cur}
        # Messages travel as CDR bytes (raw): built and parsed by fjr_msgs_py.cdr, the very
        # encoder the offline simulator writes its bags with.
        self._enc = ContractEncoder(self.names, [f for f, _ in CONTROLLER_STATE_FIELDS])
        for j in self.names:
            self.create_subscription(JointState, command_topic(j),
                                     lambda data, joint=j: self._on_command(joint, data),
                                     state_qos, raw=True)
        self.commands: dict[str, float] = {}
        self.command_stamp: dict[str, int] = {}
        self.rejected = 0
        self.finished: RunFinished | None = None
        self._started = False
        self._published_at = 0.0  # last (re)transmission of the current state [s, monotonic]
        self._stale: list[str] = []  # real time: joints whose motor gets 0 V right now
        self._stale_steps = {j: 0 for j in self.names}  # real time: steps at 0 V, per joint
        self._step_stamp: int | None = None  # stamp of the current state
        self._step_published_at = 0.0  # its first transmission: the command timeout counts here
        self._wall0 = time.monotonic()
        self._last_progress = self._wall0
        self._latencies: list[float] = []
        self._round_trips: list[float] = []
        self._retransmits = 0
        self._missed = 0
        self.v = np.zeros(len(self.names))
        if self.mode == 'lockstep':
            self._watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._lockstep_watchdog)
        else:
            # The wall clock starts once the graph is connected (as in lockstep), so that a
            # slow start-up under load is not integrated as 0 V on every motor.
            self._next_tick = None
            self._timer = None
            self._watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._realtime_start)
        self.get_logger().info(
            f'{self.mode} plant, {len(self.names)} joints, ε = {self.eps} s, '
            f'{self.core.kernel.substeps(self.eps)} RK4 substeps, '
            + (f'{self.n_steps} steps' if self.n_steps else 'no end'))

    # -- publishing ---------------------------------------------------------------------
    def _stamp(self) -> int:
        if self.mode == 'lockstep':
            return self.core.k * self.period_ns
        return self.get_clock().now().nanoseconds

    def _publish_state(self, stamp: int) -> None:
        if self.mode == 'lockstep':
            self.pub_clock.publish(encode_clock(stamp))
        for pub, data in zip((self.pub_js, self.pub_ms, self.pub_cur),
                             self._enc.plant(stamp, self.core.sample())):
            pub.publish(data)
        now = time.monotonic()
        if stamp != self._step_stamp:
            self._step_stamp, self._step_published_at = stamp, now
        self._published_at = now

    def _finish(self, code: int, message: str, level: bytes = DiagnosticStatus.OK) -> None:
        self._diagnostics(level, message, self._stats())
        (self.get_logger().info if code == 0 else self.get_logger().error)(message)
        self.finished = RunFinished(code, message)

    def _diagnostics(self, level: bytes, message: str,
                     extra: dict[str, Any] | None = None) -> None:
        values = {'step': self.core.k, 'sim_time_s': self.core.t,
                  'wall_time_s': time.monotonic() - self._wall0,
                  'rejected_messages': self.rejected, 'retransmits': self._retransmits}
        if extra:
            values.update(extra)
        self.pub_diag.publish(diagnostic_array(make_time(RCLPY_CLASSES, self._stamp()), 'plant',
                                               level, message, 'fjr_sim', values))

    def _progress(self) -> None:
        now = time.monotonic()
        if now - self._last_progress < self.p['progress_period_s']:
            return
        self._last_progress = now
        extra = self._stats()
        self._diagnostics(DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK,
                          f'running; {self.rejected} malformed message(s) ignored'
                          if self.rejected else 'running', extra)
        total = f'/{self.n_steps * self.eps:g}' if self.n_steps else ''
        self.get_logger().info(f't = {self.core.t:.3f}{total} s simulated, '
                               f'real-time factor {extra["real_time_factor"]:.2f}')

    def _stats(self, clear: bool = True) -> dict[str, Any]:
        """Timing statistics since the last report (and clear the samples unless told)."""
        wall = time.monotonic() - self._wall0
        extra: dict[str, Any] = {'real_time_factor': self.core.t / wall if wall > 0 else 0.0,
                                 'missed_steps': self._missed}
        if self.mode == 'realtime':
            extra['stale_command_joints'] = ','.join(self._stale) or '-'
            extra.update({f'stale_command_steps.{j}': n for j, n in self._stale_steps.items()})
        if not clear:
            return extra
        if self._latencies:
            lat = np.array(self._latencies) * 1e3
            extra.update({'latency_p50_ms': float(np.percentile(lat, 50)),
                          'latency_p99_ms': float(np.percentile(lat, 99)),
                          'latency_max_ms': float(lat.max())})
            self._latencies.clear()
        if self._round_trips:
            rt = np.array(self._round_trips) * 1e3
            extra.update({'round_trip_p50_ms': float(np.percentile(rt, 50)),
                          'round_trip_p99_ms': float(np.percentile(rt, 99)),
                          'round_trip_max_ms': float(rt.max())})
            self._round_trips.clear()
        return extra

    # -- commands -----------------------------------------------------------------------
    def _on_command(self, joint: str, data: bytes) -> None:
        if self.finished is not None:
            return
        try:
            msg = DecodedJointState(data)
            v = read_command(msg, joint, command_topic(joint))
            if abs(v) > self.p['limits.command_v']:
                raise ContractError(f'{command_topic(joint)}: |v| = {abs(v):.3g} V beyond '
                                    f"limits.command_v = {self.p['limits.command_v']:g} V")
        except ContractError as exc:
            self.rejected += 1
            self.get_logger().warning(f'ignored command: {exc}', throttle_duration_sec=1.0)
            return
        stamp = msg.stamp_ns
        if self.mode == 'realtime':
            self.commands[joint] = v
            self.command_stamp[joint] = stamp
            return
        if not self._started or stamp < self._stamp():
            return  # a late answer to an earlier (re-sent) state: harmless, not counted
        if stamp != self._stamp():
            self.rejected += 1
            self.get_logger().warning(f'ignored command from {joint}: stamp {stamp} ns is not '
                                      f'the current step {self._stamp()} ns',
                                      throttle_duration_sec=1.0)
            return
        self.commands[joint] = v
        if len(self.commands) == len(self.names):
            self._lockstep_advance()

    def _lockstep_advance(self) -> None:
        if self.n_steps and self.core.k >= self.n_steps:
            self._finish(0, f'run complete: {self.core.t:.6f} s simulated in '
                         f'{time.monotonic() - self._wall0:.2f} s wall')
            return
        t_start = time.monotonic()
        self._round_trips.append(t_start - self._published_at)
        v = np.array([self.commands[j] for j in self.names])
        self.commands.clear()
        try:
            self.core.advance(v)
        except PlantDivergedError as exc:
            self._finish(3, str(exc), DiagnosticStatus.ERROR)
            return
        self._publish_state(self._stamp())
        self._latencies.append(time.monotonic() - t_start)
        self._progress()

    def _graph_ready(self, now: float) -> bool:
        """Whether every state topic has its subscribers and every joint a commander.

        Stops the run with exit code 5 once ``lockstep.startup_timeout_s`` has passed.
        """
        n = self.p['lockstep.min_subscribers']
        short = [t for t, pub in self._pubs.items() if pub.get_subscription_count() < n]
        silent = [j for j in self.names if self.count_publishers(command_topic(j)) < 1]
        if not short and not silent:
            return True
        if now - self._wall0 > self.p['lockstep.startup_timeout_s']:
            self._finish(5, f'graph not ready after {self.p["lockstep.startup_timeout_s"]} s: '
                         f'no command publisher for {silent or "-"}; fewer than {n} '
                         f'subscribers on {short or "-"}', DiagnosticStatus.ERROR)
        return False

    def _realtime_start(self) -> None:
        if self.finished is not None or self._started:
            return
        now = time.monotonic()
        if self._graph_ready(now):
            self._started = True
            self._watchdog.cancel()
            self._timer = self.create_timer(self.eps, self._realtime_tick)

    def _lockstep_watchdog(self) -> None:
        if self.finished is not None:
            return
        now = time.monotonic()
        if not self._started:
            if self._graph_ready(now):
                self._started = True
                self._wall0 = now
                self._last_progress = now
                self._publish_state(self._stamp())
            return
        waited = now - self._published_at
        # Step 0's answers include the controllers' start-up (discovery, first matching), so
        # they get the start-up allowance; every later step the command timeout.
        limit_name = 'lockstep.startup_timeout_s' if self.core.k == 0 else \
            'lockstep.command_timeout_s'
        if now - self._step_published_at > self.p[limit_name]:
            missing = [j for j in self.names if j not in self.commands]
            self._finish(4, f'no command from {", ".join(missing)} for step {self.core.k} '
                         f'within {limit_name} = {self.p[limit_name]} s; stopping',
                         DiagnosticStatus.ERROR)
            return
        if waited > self.p['lockstep.retransmit_period_s']:
            # Start-up race or a sample lost under load: send the same state again; the
            # controllers answer a repeated stamp with the same command.
            self._retransmits += 1
            self._publish_state(self._stamp())

    # -- real time ----------------------------------------------------------------------
    def _realtime_tick(self) -> None:
        if self.finished is not None:
            return
        now = time.monotonic()
        if self._next_tick is None:
            self._next_tick = now
            self._wall0 = now
        late = now - self._next_tick
        missed = int(late // self.eps) if late > self.eps else 0
        if missed:
            # The physics does not wait: the periods this tick came too late for are
            # integrated with the held voltages (no sample published for them) and counted.
            self._next_tick += missed * self.eps
            if self.n_steps:
                missed = min(missed, max(0, self.n_steps - self.core.k - 1))
            self._missed += missed
        self._next_tick += self.eps
        stamp_now = self.get_clock().now().nanoseconds
        timeout_ns = self.p['realtime.command_timeout_s'] * NS_PER_S
        stale = []
        for i, j in enumerate(self.names):
            fresh = j in self.commands and stamp_now - self.command_stamp[j] <= timeout_ns
            self.v[i] = self.commands[j] if fresh else 0.0
            if not fresh and self.core.k > 0:
                stale.append(j)
                self._stale_steps[j] += 1
        if stale != self._stale:
            self._stale = stale
            if stale:
                self.get_logger().warning(
                    f'no command within realtime.command_timeout_s = '
                    f"{self.p['realtime.command_timeout_s']} s from {', '.join(stale)}: "
                    f'applying 0 V to its motor', throttle_duration_sec=1.0)
            self._diagnostics(DiagnosticStatus.WARN if stale else DiagnosticStatus.OK,
                              f'0 V (stale command): {", ".join(stale)}' if stale
                              else 'every motor commanded', self._stats(clear=False))
        if self.n_steps and self.core.k >= self.n_steps:
            self._finish(0, f'run complete: {self.core.t:.3f} s at real time, '
                         f'{self._missed} missed steps')
            return
        if self.core.k == 0:
            self._publish_state(stamp_now)
        try:
            for _ in range(missed):
                self.core.advance(self.v)
            self.core.advance(self.v)
        except PlantDivergedError as exc:
            self._finish(3, str(exc), DiagnosticStatus.ERROR)
            return
        self._publish_state(self.get_clock().now().nanoseconds)
        self._latencies.append(time.monotonic() - now)
        self._progress()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``plant``; exits 0 at the end of ``duration_s``, non-zero on faults."""
    return run_node(
        'plant', PlantNode,
        lambda: node_help('plant', __doc__.strip().splitlines()[0] + ' Exit codes: 0 done, '
                          '2 bad parameter, 3 divergence, 4 command timeout, 5 graph not '
                          'ready.', PLANT_SPECS),
        args, exit_code=lambda node: node.finished.code if node.finished is not None else None)



if __name__ == '__main__':
    sys.exit(main())
