"""The controller manager node: owns the control loop (read hardware, update controllers, write).

Loads the hardware class its configuration names (``hardware.plugin`` or the robot
description's ``<ros2_control>`` block) and hosts one ``VoltageController`` node per joint
(each keeps its parameters, live gains, controller state and diagnostics). It publishes
``/joint_states``, ``/clock`` (lockstep) and its loop statistics on ``/diagnostics``; each
hosted controller publishes its ``/<joint>/voltage_command`` once the step is written.
Lockstep: simulated time, one step whenever every controller has its reference (bit-for-bit
the same as ``fjr simulate`` with fjr/SimPlant). Real time: the manager keeps the period
itself (fjr_manager/runner.py). Faults and the end put 0 V on every motor. Exit codes: 0
done, 2 bad parameter, 3 divergence, 4 no reference, 5 not ready, 6 foreign publisher, 7
hardware fault, 8 statistics beyond error thresholds, 9 controller fault. Services
``~/emergency_stop`` and ``~/reset`` (std_srvs/Trigger): 0 V on every motor at once and in
every period, latched until reset.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fjr_hardware.loader import HardwareConfigError, load_hardware
from fjr_manager.hosting import declare_manager_parameters, host_controllers
from fjr_manager.loop import ControlLoop
from fjr_manager.node_params import MANAGER_SPECS
from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_manager.stats import ERROR, Thresholds, verdict
from fjr_msgs_py.cdr import ContractEncoder, encode_clock
from fjr_msgs_py.contract import (CLOCK, CLOCK_QOS, CONTROLLER_STATE_FIELDS,
                                  DIAGNOSTICS, DIAGNOSTICS_QOS,
                                  JOINT_STATES, LATCHED_QOS, MODES, ROBOT_DESCRIPTION,
                                  STREAM_QOS)
from fjr_msgs_py.convert import make_time, period_ns
from fjr_msgs_py.guard import EXIT_FOREIGN_PUBLISHER, FINAL_REPORT_ACK_S
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.params import node_help, ParamError
from fjr_msgs_py.ros import diagnostic_array, qos_profile, RCLPY_CLASSES
from fjr_msgs_py.ros_params import ParameterStartupError
from fjr_msgs_py.spin import run_node
from fjr_plant.errors import EXIT_DIVERGED, EXIT_NO_COMMAND, EXIT_NOT_READY, PlantDivergedError

#: Exit code of a hardware or controller fault, and of statistics beyond an error threshold.
EXIT_FAULT = ExitCode.HARDWARE_FAULT
EXIT_CONTROLLER_FAULT = ExitCode.CONTROLLER_FAULT
EXIT_THRESHOLDS = ExitCode.THRESHOLDS
_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


class ControllerManager(Node):
    """The loop's owner (module docstring); stepped by :mod:`fjr_manager.runner`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('controller_manager',
                         automatically_declare_parameters_from_overrides=True, **kwargs)
        values, hw_params = declare_manager_parameters(self)
        try:
            p = ManagerNodeParams.from_values(values)
        except ParamError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        if p.mode not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        self.p, self.mode, self.eps = p, p.mode, p.control_period_s
        self.period_ns = period_ns(self.eps)
        # a hardware class takes the joints by the same name (hardware.params.joint_names)
        joints = tuple(p.joint_names
                       or hw_params.get(str(ManagerNodeParams.names().joint_names)) or ())
        try:
            self.hardware = load_hardware(p.hardware.plugin, joint_names=joints,
                                          parameters=hw_params, control_period_s=self.eps,
                                          mode=self.mode,
                                          robot_description=p.robot_description)
        except HardwareConfigError as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.plugin = self.hardware.info.plugin
        self.names = list(self.hardware.info.joint_names)
        self.controllers = host_controllers(p.controllers, self.names, self.mode, self.eps,
                                            kwargs.get('cli_args'))
        self.n_steps = round(p.duration_s / self.eps) if p.duration_s > 0 else 0
        rt = self.mode == 'realtime'
        self.loop = ControlLoop(
            self.hardware, self.controllers, period_ns=self.period_ns, eps=self.eps,
            hold_unanswered=rt, clock_ns=self.now_ns if rt else None,
            command_timeout_ns=round(p.realtime.command_timeout_s * 1e9) if rt else 0,
            jump_v=p.thresholds.chatter_jump_v,
            deadline_ns=round(p.fault_detection.io_deadline_s * 1e9) if rt else 0,
            frozen_periods=p.fault_detection.frozen_periods,
            on_controller_fault=p.on_controller_fault, on_watchdog=self._on_watchdog)
        self.holding: tuple[int, str] | None = None  # on_fault = hold: (code, message)
        self._held_reported = 0
        self._estop_stamps = [-1, -1]  # the last sample stamp before the trigger, the reset
        self.create_service(Trigger, '~/emergency_stop', self._on_emergency_stop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.thresholds = Thresholds.of(p.thresholds)
        self._enc = ContractEncoder(self.names, [f for f, _ in CONTROLLER_STATE_FIELDS])
        q = qos_profile(STREAM_QOS)
        # A hardware on the topic contract (fjr/TopicBridge): its driver publishes
        # /joint_states and /clock (publishes_states), the bridge the commands
        # (publishes_commands). The manager then does not even create those publishers: a
        # second publisher in the graph is foreign to the trajectory node and the recorder.
        self.pub_state = (None if self.hardware.publishes_states
                          else self.create_publisher(JointState, JOINT_STATES, q))
        self.pub_clock = (None if self.hardware.publishes_states
                          else self.create_publisher(Clock, CLOCK, qos_profile(CLOCK_QOS)))
        self.publish_commands = not getattr(self.hardware, 'publishes_commands', False)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                              qos_profile(DIAGNOSTICS_QOS))
        description = p.robot_description or getattr(self.hardware, 'robot_description', '')
        if description:
            self.create_publisher(String, ROBOT_DESCRIPTION, qos_profile(LATCHED_QOS)).publish(
                String(data=description))
        self.k = 0  # the next step (lockstep); real time: the last sample's grid index
        self.t0_ns: int | None = None
        self.started = False
        self.finished: tuple[int, str] | None = None
        self.wall0 = time.monotonic()
        self.mono0_ns, self.ros0_ns = time.monotonic_ns(), time.time_ns()
        self._waiting_since: float | None = None
        self._stopped = False
        self._answers = [0] * len(self.names)
        self._last_report = self.wall0
        self.get_logger().info(
            f'{self.mode} controller manager: hardware {self.plugin}, joints {self.names}, '
            f'ε = {self.eps} s, ' + (f'{self.n_steps} steps' if self.n_steps else 'no end'))

    # -- start, one step, the end ------------------------------------------------------------
    def ready(self) -> bool:
        """Whether step 0 may go: every subscriber there (exit 5 after the startup timeout)."""
        n, m = self.p.lockstep.min_subscribers, self.p.lockstep.min_command_subscribers
        short = [JOINT_STATES] if self.pub_state is not None and \
            self.pub_state.get_subscription_count() < n else []
        short += [c.pub_cmd.topic_name for c in self.controllers
                  if c.pub_cmd.get_subscription_count() < m]
        short += [c.pub_state.topic_name for c in self.controllers
                  if c.state_every and c.pub_state.get_subscription_count() < m]
        if not short:
            self.hardware.on_activate()
            self.started, self.wall0 = True, time.monotonic()
            self.mono0_ns, self.ros0_ns = time.monotonic_ns(), time.time_ns()
            return True
        if time.monotonic() - self.wall0 > self.p.lockstep.startup_timeout_s:
            self.finish(EXIT_NOT_READY, f'not ready after lockstep.startup_timeout_s = '
                        f'{self.p.lockstep.startup_timeout_s} s: too few subscribers on '
                        f'{", ".join(short)}', ERROR)
        return False

    def now_ns(self) -> int:
        """The manager's real-time clock [ns]: the ROS system clock at the start, then steady."""
        return self.ros0_ns + time.monotonic_ns() - self.mono0_ns

    def step(self, period: int = 0) -> bool:
        """One step (lockstep: False while a reference window is awaited); publishes it.

        Real time: ``period`` is the index of the period the runner woke up for; the
        hardware reads the instant it began, ``ros0_ns + period · ε``, and writes now.
        """
        loop = self.loop
        if self.holding is not None:
            return False  # on_fault = hold: 0 V written, nothing stepped until stopped
        stop = next((c.stop_code for c in self.controllers if c.stop_code is not None), None)
        if stop is not None:
            self.finish(EXIT_FOREIGN_PUBLISHER, 'a hosted controller stopped (foreign '
                        'publisher)', ERROR)
            return False
        try:
            if self.mode == 'lockstep':
                if loop.sample is None:
                    stamp = self.k * self.period_ns
                    if self.pub_clock is not None:
                        self.pub_clock.publish(encode_clock(stamp))
                    loop.read(stamp)
                    self._waiting_since = time.monotonic()
                if not loop.update():
                    return self._awaiting_reference()
                res = loop.write(loop.sample.stamp_ns)
            else:
                loop.read(self.ros0_ns + period * self.period_ns)
                loop.update()
                res = loop.write(self.now_ns())
                if self.t0_ns is None:
                    self.t0_ns = res.sample.stamp_ns
                self.k = round((res.sample.stamp_ns - self.t0_ns) / self.period_ns)
        except Exception as exc:  # noqa: BLE001 - every fault ends the run at 0 V
            self._fault(exc)
            return False
        if len(loop.held) > self._held_reported:  # on_controller_fault = hold_joint
            self._held_reported = len(loop.held)
            said = '; '.join(loop.held.values())
            self.get_logger().error(said)
            self.report(ERROR, said)
        self._publish(res)
        if self.mode == 'lockstep':
            self.k += 1
            if self.n_steps and self.k > self.n_steps and self.loop.held:
                self.finish(EXIT_CONTROLLER_FAULT, 'run complete; ' + '; '.join(
                    self.loop.held.values()), ERROR)
            elif self.n_steps and self.k > self.n_steps:
                self.finish(0, f'run complete: {self.n_steps * self.eps:.6f} s simulated in '
                            f'{time.monotonic() - self.wall0:.2f} s wall')
        elif self.n_steps and self.k >= self.n_steps:
            self.finish_realtime()
        return True

    def _fault(self, exc: Exception) -> None:
        """A fault in the step: end the run, or (on_fault = hold) hold 0 V and wait."""
        loop = self.loop
        kind = loop.fault_kind
        code = (EXIT_DIVERGED if isinstance(exc, PlantDivergedError) else
                EXIT_CONTROLLER_FAULT if kind.startswith('controller') else EXIT_FAULT)
        what = f'{loop.fault or exc}'
        if code == EXIT_FAULT and self.p.on_fault == 'hold':
            self.holding = (code, what)
            what += '; 0 V on every motor, holding (on_fault = hold) until stopped'
            self.get_logger().error(what)
            self.report(ERROR, what)
            return
        self.finish(code, what + '; run stopped', ERROR)

    def _on_watchdog(self, what: str) -> None:
        """The I/O watchdog's thread: a hardware call blocks past the deadline (0 V sent)."""
        self.get_logger().error(what)
        self.report(ERROR, what)

    def _on_emergency_stop(self, request: Any, response: Any) -> Any:
        """``~/emergency_stop``: 0 V on every motor now and in every period, latched."""
        engaged = self.loop.estop.engaged
        response.success, response.message = self.loop.emergency_stop()
        if not engaged:
            self._estop_stamps[0] = self.loop.stats_last_stamp()
            self.get_logger().error(response.message)
            self.report(ERROR, response.message)
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        """``~/reset``: release the emergency stop; the controllers answer again."""
        response.success, response.message = self.loop.reset_emergency_stop()
        if response.success:
            self._estop_stamps[1] = self.loop.stats_last_stamp()
            self.get_logger().info(response.message)
            self.report(0, response.message)
        return response

    def _awaiting_reference(self) -> bool:
        if time.monotonic() - self._waiting_since > self.p.lockstep.reference_timeout_s:
            missing = [j for j, a in zip(self.names, self.loop.answered) if not a]
            self.finish(EXIT_NO_COMMAND, f'no reference for {", ".join(missing)} at step '
                        f'{self.k} within lockstep.reference_timeout_s = '
                        f'{self.p.lockstep.reference_timeout_s} s (is the trajectory node '
                        'running?)', ERROR)
        return False

    def _publish(self, res: Any) -> None:
        stamp = res.sample.stamp_ns
        if self.pub_state is not None:
            self.pub_state.publish(self._enc.state(stamp, res.sample))
        zero = self.loop.forced_zero() if self.loop.held or self.loop.estop.engaged else None
        for j, c in enumerate(self.controllers):
            if zero is not None and zero[j]:  # what was written: 0 V, on the record
                if self.publish_commands:
                    c.publish_command(stamp, 0.0)
            elif res.answered[j]:
                index = stamp // self.period_ns if self.mode == 'lockstep' else self._answers[j]
                if self.publish_commands:
                    c.publish_output(stamp, index)
                else:  # the hardware published the command: the controller state only
                    c.publish_state(stamp, c.last_output, index)
                self._answers[j] += 1

    def finish_realtime(self) -> None:
        """End a real-time run: its statistics against the error thresholds."""
        level, crossed = verdict(self.loop.stats.values(), self.thresholds)
        s = self.loop.stats
        summary = (f'run complete: {self.k * self.eps:.3f} s at real time, {s.served} of '
                   f'{s.periods} periods served, {s.missed} missed')
        if self.loop.held:
            self.finish(EXIT_CONTROLLER_FAULT, summary + '; ' + '; '.join(
                self.loop.held.values()), ERROR)
        elif level == ERROR:
            errors = [c for c in crossed if 'error threshold' in c]
            self.finish(EXIT_THRESHOLDS, summary + '; statistics beyond the error thresholds: '
                        + '; '.join(errors + [c for c in crossed if c not in errors]), ERROR)
        else:
            self.finish(0, summary + ''.join('; ' + c for c in crossed), _LEVELS[level])

    def finish(self, code: int, message: str, level: bytes | int = 0) -> None:
        """End the run: 0 V on every motor (deactivate), the final report, the exit code."""
        if self.finished is not None:
            return
        self.finished = (code, message)
        self.loop.close()
        if not self.stop_hardware():
            message += f'; {self.loop.fault}'
        message += '; 0 V on every motor'
        self.report(level, message)
        deadline = time.monotonic() + FINAL_REPORT_ACK_S
        for pub in (self.pub_state, self.pub_clock, self.pub_diag,
                    *(c.pub_cmd for c in self.controllers)):
            if pub is None:
                continue
            pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        (self.get_logger().info if code == 0 else self.get_logger().error)(message)

    def stop_hardware(self) -> bool:
        """0 V on every motor: deactivate the hardware, once (False if that failed)."""
        if self.started and self.loop.fault is None and not self._stopped:
            self._stopped = True
            try:
                self.loop.deactivate()
            except Exception:  # noqa: BLE001 - the fault is in loop.fault
                return False
        return True

    def report(self, level: bytes | int, message: str, stats: dict | None = None) -> None:
        """The loop statistics on ``/diagnostics`` (docs/manager.md); None: the whole run's."""
        loop = self.loop
        values: dict[str, Any] = {'hardware': self.plugin, 'fault': loop.fault or '-',
                                  'fault_kind': loop.fault_kind or '-',
                                  'fault_joints': ','.join(loop.fault_joints) or '-',
                                  'held_joints': ','.join(loop.held) or '-',
                                  **loop.estop.status(),
                                  'emergency_stop_after_stamp_ns': self._estop_stamps[0],
                                  'emergency_stop_reset_after_stamp_ns': self._estop_stamps[1],
                                  'sim_time_s': self.k * self.eps,
                                  'wall_time_s': time.monotonic() - self.wall0,
                                  **(stats or self.loop.stats.values())}
        if isinstance(level, int):
            level = _LEVELS[level]
        stamp = (self.k * self.period_ns if self.mode == 'lockstep'
                 else self.get_clock().now().nanoseconds)
        self.pub_diag.publish(diagnostic_array(make_time(RCLPY_CLASSES, stamp),
                                               'controller_manager', level, message,
                                               self.plugin, values))

    def progress(self) -> None:
        """Every ``progress_period_s``: the statistics (and their threshold level)."""
        now = time.monotonic()
        if now - self._last_report < self.p.progress_period_s or self.finished:
            return
        self._last_report = now
        stats = self.loop.stats.values(since_last=True)
        level, crossed = verdict(stats, self.thresholds) if self.mode == 'realtime' else (0, [])
        said = '; '.join(crossed) or 'running'
        faults = [*self.loop.held.values()]
        if self.holding is not None:
            faults.insert(0, self.holding[1] + '; holding 0 V (on_fault = hold)')
        if self.loop.estop.engaged:
            faults.insert(0, f'emergency stop engaged since step {self.loop.estop.stop_step}: '
                          '0 V on every motor')
        if faults:
            level, said = ERROR, '; '.join(faults + [said])
        self.report(level, said, stats)
        self.get_logger().info(f't = {self.k * self.eps:.3f} s, {now - self.wall0:.1f} s wall')

    def on_shutdown(self) -> None:
        """Stopped from outside (a signal): 0 V on every motor and a final report."""
        if self.holding is not None:
            self.finish(self.holding[0], self.holding[1] + '; held 0 V until stopped', ERROR)
        self.finish(0, 'stopped')

    def destroy_node(self) -> None:
        """Destroy the hosted controllers too."""
        for c in self.controllers:
            c.destroy_node()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_manager``."""
    from fjr_manager.runner import spin_manager
    return run_node('controller_manager', ControllerManager, lambda: node_help(
        'controller_manager', __doc__.strip().splitlines()[0] + ' ' + ' '.join(
            __doc__.strip().split('\n\n')[1].split()), MANAGER_SPECS, extra=(
            'Hardware parameters: hardware.params.<name>:=VALUE (see docs/manager.md).')),
        args, exit_code=lambda node: node.finished[0] if node.finished else None,
        spin_with=spin_manager)


if __name__ == '__main__':
    sys.exit(main())
