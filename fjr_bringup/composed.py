"""The controller manager and the other nodes of a graph in one process on one executor.

``fjr run --composed`` in lockstep: the recorder and the trajectory node join the
controller manager's process (:mod:`fjr_manager.node`). The loop's own data (samples,
commands, controller states, and ``/tf`` from them) goes from the manager straight into the
recorder's bag (:meth:`~fjr_record.recorder.Recorder.record_at_source`, a block of steps at
a time); the recorder takes every other topic from DDS into the same bag.
Usage: ``python -m fjr_bringup.composed SPEC.json`` where the JSON lists
``[module, node_name, ros_args]`` as :func:`fjr_bringup.graph.plan_graph` plans them.
"""

from __future__ import annotations

import json
from pathlib import Path
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException

from fjr_ros.ros_params import EXIT_BAD_PARAMETER, ParameterStartupError, report_startup_error
from fjr_ros.spin import FLUSH_S, flush_publishers, make_executor

#: Wall bound [s] on one executor wait (shutdown requests are seen within it).
SPIN_PERIOD_S = 0.1
#: Wall time [s] the recorder gets, after the manager finished, to receive the last stamp.
RECORDER_DRAIN_S = 10.0
#: Wall time [s] without a new message after which what has arrived counts as recorded.
DRAIN_IDLE_S = 0.2

#: Module of the plan -> the node class it runs.
NODE_CLASSES = {
    'fjr_record.recorder': ('fjr_record.recorder', 'Recorder'),
    'fjr_controller.trajectory_node': ('fjr_controller.trajectory_node', 'TrajectoryNode'),
    'fjr_manager.node': ('fjr_manager.node', 'ControllerManager'),
}


def main(argv: list[str] | None = None) -> int:
    """Run the planned nodes until the manager finishes and the recorder has closed its bag."""
    import importlib

    from fjr_bringup.manager_blocks import compiled_blocks
    from fjr_manager.runner import spin_manager

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: python -m fjr_bringup.composed SPEC.json', file=sys.stderr)
        return EXIT_BAD_PARAMETER
    plan = json.loads(Path(argv[0]).read_text())
    rclpy.init()
    executor = make_executor()
    nodes = {}
    manager = recorder = None
    code = 0
    try:
        for module, name, ros_args in plan:
            mod_name, cls_name = NODE_CLASSES[module]
            cls = getattr(importlib.import_module(mod_name), cls_name)
            node = cls(cli_args=ros_args, use_global_arguments=False)
            nodes[name] = node
            if module != 'fjr_manager.node':  # the manager adds itself and its controllers
                executor.add_node(node)
        recorder = nodes.get('recorder')
        manager = next(n for (m, _, _), n in zip(plan, nodes.values()) if m == 'fjr_manager.node')
        if recorder is not None and manager.mode == 'lockstep':
            manager.record_to(recorder.record_at_source())  # the loop's data into the bag
            manager.use_compiled_blocks(compiled_blocks(manager))  # fjr/SimPlant, own laws
        stoppers = [n for n in nodes.values() if hasattr(n, 'stop_code')]

        def stopped() -> int | None:
            return next((n.stop_code for n in stoppers if n.stop_code is not None), None)

        spin_manager(manager, until=lambda: stopped() is not None, executor=executor)
        code = manager.finished[0] if manager.finished is not None else (stopped() or 0)
        for node in (manager, *manager.controllers):
            executor.remove_node(node)
        manager.flush_record()
        if recorder is not None:
            # The recorder stops by itself at the last stamp; what has arrived is drained.
            deadline = time.monotonic() + RECORDER_DRAIN_S
            while (
                code == 0
                and recorder.stop_after_stamp_ns
                and not recorder.finished
                and rclpy.ok()
                and time.monotonic() < deadline
            ):
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
            # Then until nothing new arrived for DRAIN_IDLE_S: after a fault the manager's
            # final report is the last message, and other callbacks on this executor (the
            # trajectory's timers) must not count as "nothing pending".
            idle_since = time.monotonic()
            while (
                rclpy.ok()
                and time.monotonic() - idle_since < DRAIN_IDLE_S
                and time.monotonic() < deadline
            ):
                before = recorder.received
                executor.spin_once(timeout_sec=DRAIN_IDLE_S / 4)
                if recorder.received != before:
                    idle_since = time.monotonic()
            recorder.drain(executor, wait_for_producers=False)  # they are in this process
            recorder.close()
    except ParameterStartupError as exc:
        code = report_startup_error('composed', exc)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if manager is not None and manager.finished is None:
            try:
                # interrupted: 0 V on every motor, a final report -- unless the signal
                # handler invalidates the context meanwhile (a race with rclpy.ok())
                if rclpy.ok():
                    manager.on_shutdown()
                else:
                    manager.stop_hardware()
            except Exception:  # noqa: BLE001 - the context went away: 0 V at least
                manager.stop_hardware()
        if manager is not None:
            manager.flush_record()  # what was stepped is in the bag, also when interrupted
        if recorder is not None:
            recorder.close()  # idempotent: interrupted, what arrived is kept
        flush_until = time.monotonic() + FLUSH_S  # what is in flight reaches its subscribers
        for node in nodes.values():
            if rclpy.ok():
                flush_publishers(node, max(0.0, flush_until - time.monotonic()))
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
