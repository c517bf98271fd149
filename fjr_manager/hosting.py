"""What the controller manager node builds at its start: its parameters, its controllers."""

from __future__ import annotations

from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import ListParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from fjr_controller.node import VoltageController
from fjr_hardware.interface import HardwareInterface
from fjr_manager.node_params import HARDWARE_PARAMS_PREFIX, MANAGER_SPECS
from fjr_msgs_py.contract import (
    CLOCK,
    CLOCK_QOS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    JOINT_STATES,
    LATCHED_QOS,
    REFERENCE,
    ROBOT_DESCRIPTION,
    STREAM_QOS,
    controller_node_name,
)
from fjr_msgs_py.controller_params_gen import ControllerNodeParams
from fjr_ros.ros import qos_profile
from fjr_ros.ros_params import ParameterStartupError, declare_specs

#: Parameters rclpy declares on every node itself.
_RCLPY = frozenset({'use_sim_time', 'start_type_description_service'})


class HostedController(VoltageController):
    """A ``VoltageController`` hosted by the controller manager: no samples of its own.

    It keeps its parameters, live gains, ``/reference`` subscription, controller state and
    diagnostics; the manager's loop calls :meth:`reference` and :meth:`update`, then
    :meth:`publish_output` once the step is written.
    """

    def _take_samples(self, p: ControllerNodeParams) -> dict[str, str]:
        """No stepper, no ``/joint_states``: the manager's loop steps it."""
        self.stepper = None
        return {REFERENCE: 'reference'}

    def publish_output(self, stamp: int, index: int) -> None:
        """The command of the last :meth:`update` and (every n-th) the controller state."""
        out = self.last_output
        assert out is not None, 'update() first'
        self.pub_cmd.publish(self._enc.command(self.joint, stamp, out.v))
        self.publish_state(stamp, out, index)

    def publish_command(self, stamp: int, v: float) -> None:
        """A command of ``v`` [V] for the sample ``stamp`` (the manager forced it)."""
        self.pub_cmd.publish(self._enc.command(self.joint, stamp, v))


def declare_manager_parameters(node: Node) -> tuple[dict[str, Any], dict[str, Any]]:
    """Declare :data:`MANAGER_SPECS`; return their values and the ``hardware.params.*``.

    Raises
    ------
    ParameterStartupError
        A parameter set that is neither declared nor ``hardware.params.<name>``.
    """
    given = set(node.list_parameters([], ListParameters.Request.DEPTH_RECURSIVE).names)
    p = declare_specs(node, MANAGER_SPECS, strict=False)
    prefix = HARDWARE_PARAMS_PREFIX + '.'
    unknown = sorted(
        n for n in given - {s.name for s in MANAGER_SPECS} - _RCLPY if not n.startswith(prefix)
    )
    if unknown:
        raise ParameterStartupError(
            f'unknown parameter(s) for node {node.get_name()!r}: {", ".join(unknown)}'
        )
    return p, {
        n[len(prefix) :]: node.get_parameter(n).value for n in given if n.startswith(prefix)
    }


def controller_args(cli_args: Sequence[str] | None, name: str) -> list[str]:
    """The manager's own ``--ros-args`` (params files, ``-p``) for a hosted controller."""
    args = list(cli_args or [])
    out = [
        a
        for i, a in enumerate(args)
        if not (
            a.startswith('__node:=')
            or (
                a in ('-r', '--remap') and i + 1 < len(args) and args[i + 1].startswith('__node:=')
            )
        )
    ]
    return (out or ['--ros-args']) + ['-r', f'__node:={name}']


def host_controllers(
    names: Sequence[str] | None,
    joints: Sequence[str],
    mode: str,
    eps: float,
    cli_args: Sequence[str] | None,
) -> list[HostedController]:
    """One :class:`HostedController` per joint, with the manager's mode and period.

    ``names``: their node names (default ``<joint>_controller``).
    """
    names = list(names or [controller_node_name(j) for j in joints])
    if len(names) != len(joints):
        raise ParameterStartupError(f"parameter 'controllers': one per joint {list(joints)}")
    c = ControllerNodeParams.names()
    common = [Parameter(str(c.mode), value=mode), Parameter(str(c.control_period_s), value=eps)]
    return [
        HostedController(
            cli_args=controller_args(cli_args, name),
            parameter_overrides=[Parameter(str(c.joint), value=j), *common],
        )
        for name, j in zip(names, joints)
    ]


def create_loop_publishers(
    node: Node, hardware: HardwareInterface, robot_description: str
) -> tuple[Any, Any, Any]:
    """The manager's ``/joint_states``, ``/clock`` and ``/diagnostics`` publishers.

    A hardware on the topic contract (fjr/TopicBridge): its driver publishes
    ``/joint_states`` and ``/clock`` (``publishes_states``), the bridge the commands
    (``publishes_commands``; False for a bridge with ``joint_commands_topic``, which sends one
    combined message: the hosted controllers then publish the per-joint commands after the
    write, for the recorder and tools). The manager then does not even create the states'
    publishers (None): a second publisher in the graph is foreign to the trajectory node and
    the recorder.
    The robot description (``robot_description`` or the hardware's) is published latched.
    """
    own = not hardware.publishes_states
    stream, clock = qos_profile(STREAM_QOS), qos_profile(CLOCK_QOS)
    pub_state = node.create_publisher(JointState, JOINT_STATES, stream) if own else None
    pub_clock = node.create_publisher(Clock, CLOCK, clock) if own else None
    pub_diag = node.create_publisher(DiagnosticArray, DIAGNOSTICS, qos_profile(DIAGNOSTICS_QOS))
    description = robot_description or getattr(hardware, 'robot_description', '')
    if description:
        node.create_publisher(String, ROBOT_DESCRIPTION, qos_profile(LATCHED_QOS)).publish(
            String(data=description)
        )
    return pub_state, pub_clock, pub_diag


def reference_hint(node: Node, mode: str) -> str:
    """Why no reference window covers a step, as far as the graph says.

    No publisher of ``/reference``, or (lockstep) of ``/clock``, which the trajectory node
    steps its windows on.
    """
    if not node.count_publishers(REFERENCE):
        return f'no node publishes {REFERENCE}: is the trajectory node running?'
    if mode == 'lockstep' and not node.count_publishers(CLOCK):
        return (
            f'no node publishes {CLOCK}, which the trajectory node waits for in lockstep: '
            'a driver behind fjr/TopicBridge must publish it (docs/contract.md § 6)'
        )
    return 'the trajectory node publishes, but no window has come for this step'
