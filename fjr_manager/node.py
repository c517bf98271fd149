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
hardware fault, 8 statistics beyond error thresholds, 10 controller fault. Services
``~/emergency_stop`` and ``~/reset`` (std_srvs/Trigger): 0 V on every motor at once and in
every period, latched until reset.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.duration import Duration
from rclpy.node import Node
from std_srvs.srv import Trigger

from fjr_hardware.loader import HardwareConfigError, load_hardware
from fjr_manager.core import ManagerCore
from fjr_manager.hosting import (
    create_loop_publishers,
    declare_manager_parameters,
    host_controllers,
    reference_hint,
)
from fjr_manager.loop import StepResult
from fjr_manager.node_params import MANAGER_SPECS
from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_msgs_py.cdr import ContractEncoder, encode_clock
from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS, JOINT_STATES, MODES
from fjr_msgs_py.convert import make_time
from fjr_params.spec import ParamError, node_help
from fjr_ros.ros import RCLPY_CLASSES, diagnostic_array
from fjr_ros.ros_params import ParameterStartupError
from fjr_ros.spin import run_node

_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


class ControllerManager(ManagerCore, Node):
    """The loop's owner (module docstring); stepped by :mod:`fjr_manager.runner`.

    The behaviour is :class:`~fjr_manager.core.ManagerCore`'s; this node declares the
    parameters, builds the hardware, the hosted controllers and the loop, and publishes.
    """

    def __init__(self, **kwargs: Any) -> None:
        Node.__init__(
            self,
            'controller_manager',
            automatically_declare_parameters_from_overrides=True,
            **kwargs,
        )
        values, hw_params = declare_manager_parameters(self)
        try:
            p = ManagerNodeParams.from_values(values)
        except ParamError as exc:
            raise ParameterStartupError(f'parameter {exc}') from exc
        if p.mode not in MODES:
            raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
        self.p, mode, eps = p, p.mode, p.control_period_s
        # a hardware class takes the joints by the same name (hardware.params.joint_names)
        joints = tuple(
            p.joint_names or hw_params.get(str(ManagerNodeParams.names().joint_names)) or ()
        )
        try:
            self.hardware = load_hardware(
                p.hardware.plugin,
                joint_names=joints,
                parameters=hw_params,
                control_period_s=eps,
                mode=mode,
                robot_description=p.robot_description,
            )
        except HardwareConfigError as exc:
            raise ParameterStartupError(str(exc)) from exc
        self.names = list(self.hardware.info.joint_names)
        self.controllers = host_controllers(
            p.controllers, self.names, mode, eps, kwargs.get('cli_args')
        )
        self.setup_core(self.hardware)
        self.create_service(Trigger, '~/emergency_stop', self._on_emergency_stop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._enc = ContractEncoder(self.names, [f for f, _ in CONTROLLER_STATE_FIELDS])
        self.pub_state, self.pub_clock, self.pub_diag = create_loop_publishers(
            self, self.hardware, p.robot_description
        )
        self.publish_commands = not getattr(self.hardware, 'publishes_commands', False)
        #: With a record sink: (states, commands, controller states) published through DDS
        #: only while subscribed (per joint); None: always (docs/manager.md).
        self._live: tuple[bool, list[bool], list[bool]] | None = None
        self.get_logger().info(
            f'{self.mode} controller manager: hardware {self.plugin}, joints {self.names}, '
            f'ε = {self.eps} s, ' + (f'{self.n_steps} steps' if self.n_steps else 'no end')
        )

    def ready(self) -> bool:
        """Whether step 0 may go: every subscriber there (exit 5 after the startup timeout).

        Real time: and every hosted controller holds a reference window (the trajectory
        node's first point), for up to ``realtime.reference_wait_s``.

        With a record sink (:meth:`record_to`) the in-process recorder is one of the
        subscribers each loop topic needs.
        """
        own = 1 if self.record is not None else 0
        n = self.p.lockstep.min_subscribers - own
        m = self.p.lockstep.min_command_subscribers - own
        short = (
            [JOINT_STATES]
            if self.pub_state is not None and self.pub_state.get_subscription_count() < n
            else []
        )
        short += [
            c.pub_cmd.topic_name
            for c in self.controllers
            if c.pub_cmd.get_subscription_count() < m
        ]
        short += [
            c.pub_state.topic_name
            for c in self.controllers
            if c.state_every and c.pub_state.get_subscription_count() < m
        ]
        return self.start_when_ready(short)

    # -- the core's hooks --------------------------------------------------------------------
    def publish_clock(self, stamp_ns: int) -> None:
        """``/clock`` of the sample about to be read."""
        if self.pub_clock is not None:
            self.pub_clock.publish(encode_clock(stamp_ns))

    def refresh_live(self) -> None:
        """Which of the loop's topics have a subscriber of their own (a live tool)."""
        self._live = (
            self.pub_state is not None and self.pub_state.get_subscription_count() > 0,
            [c.pub_cmd.get_subscription_count() > 0 for c in self.controllers],
            [c.pub_state.get_subscription_count() > 0 for c in self.controllers],
        )

    def reference_hint(self) -> str:  # noqa: D102
        return reference_hint(self, self.mode)

    def listened_to(self) -> bool:
        """Whether a live tool subscribes to a loop topic (as of :meth:`refresh_live`)."""
        live = self._live
        return live is None or live[0] or any(live[1]) or any(live[2])

    def publish_step(self, res: StepResult, zero: list[bool] | None) -> None:
        """The sample, each joint's command and (every n-th) controller state."""
        stamp = res.sample.stamp_ns
        live = self._live
        if self.pub_state is not None and (live is None or live[0]):
            self.pub_state.publish(self._enc.state(stamp, res.sample))
        for j, c in enumerate(self.controllers):
            cmd = self.publish_commands and (live is None or live[1][j])
            if zero is not None and zero[j]:  # what was written: 0 V, on the record
                if cmd:
                    c.publish_command(stamp, 0.0)
            elif res.answered[j]:
                index = self.answer_index(j, stamp)
                if cmd:
                    c.publish_command(stamp, c.last_output.v)
                if live is None or live[2][j]:  # the hardware published the command itself
                    c.publish_state(stamp, c.last_output, index)

    def publish_report(self, level: int, message: str, values: dict[str, Any]) -> None:
        """The manager's status on ``/diagnostics``."""
        stamp = (
            self.k * self.period_ns
            if self.mode == 'lockstep'
            else self.get_clock().now().nanoseconds
        )
        self.pub_diag.publish(
            diagnostic_array(
                make_time(RCLPY_CLASSES, stamp),
                'controller_manager',
                _LEVELS[level],
                message,
                self.plugin,
                values,
            )
        )

    def log(self, error: bool, message: str) -> None:
        """An ERROR or INFO line of the manager's logger."""
        if error:  # one call site per severity: rclpy refuses a change at the same line
            self.get_logger().error(message)
        else:
            self.get_logger().info(message)

    def await_acks(self, timeout_s: float) -> None:
        """Until every subscriber acknowledged what the loop's publishers sent."""
        deadline = time.monotonic() + timeout_s
        for pub in (
            self.pub_state,
            self.pub_clock,
            self.pub_diag,
            *(c.pub_cmd for c in self.controllers),
        ):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))

    def _on_emergency_stop(self, request: Any, response: Any) -> Any:
        response.success, response.message = self.emergency_stop()
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        response.success, response.message = self.reset_emergency_stop()
        return response

    def destroy_node(self) -> None:
        """Destroy the hosted controllers too."""
        for c in self.controllers:
            c.destroy_node()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_manager``."""
    from fjr_manager.runner import spin_manager

    return run_node(
        'controller_manager',
        ControllerManager,
        lambda: node_help(
            'controller_manager',
            __doc__.strip().splitlines()[0]
            + ' '
            + ' '.join(__doc__.strip().split('\n\n')[1].split()),
            MANAGER_SPECS,
            extra=('Hardware parameters: hardware.params.<name>:=VALUE (see docs/manager.md).'),
        ),
        args,
        exit_code=lambda node: node.finished[0] if node.finished else None,
        spin_with=spin_manager,
    )


if __name__ == '__main__':
    sys.exit(main())
