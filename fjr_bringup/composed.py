"""All nodes of a graph in one process on one single-threaded executor (``fjr run --composed``).

Usage: ``python -m fjr_bringup.composed SPEC.json`` where the JSON lists
``[module, node_name, ros_args]`` as :func:`fjr_bringup.graph.plan_graph` plans them.
"""

from __future__ import annotations

import gc
import json
from pathlib import Path
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException

from fjr_msgs_py.contract import controller_node_name
from fjr_msgs_py.ros_params import (EXIT_BAD_PARAMETER, ParameterStartupError,
                                   report_startup_error)
from fjr_msgs_py.spin import FLUSH_S, flush_publishers, make_executor, realtime_priority

#: Wall bound [s] on one executor wait (shutdown requests are seen within it).
SPIN_PERIOD_S = 0.1
#: Composed real time: the last stretch [s] before a tick waited out without the executor.
TICK_GUARD_S = 0.0003
#: Composed real time: a young-generation collection every GC_PERIOD_S [s], when the next
#: tick is at least GC_BUDGET_S [s] + TICK_GUARD_S away.
GC_PERIOD_S = 0.05
GC_BUDGET_S = 0.0003
#: Wall time [s] the recorder gets, after the plant finished, to receive the last stamp.
RECORDER_DRAIN_S = 10.0

#: Module of the plan -> the node class it runs.
NODE_CLASSES = {
    'fjr_bringup.recorder': ('fjr_bringup.recorder', 'Recorder'),
    'fjr_controller.node': ('fjr_controller.node', 'VoltageController'),
    'fjr_controller.trajectory_node': ('fjr_controller.trajectory_node', 'TrajectoryNode'),
    'fjr_plant.node': ('fjr_plant.node', 'PlantNode'),
}


def main(argv: list[str] | None = None) -> int:
    """Run the planned nodes until the plant finishes and the recorder has closed its bag."""
    import importlib

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: python -m fjr_bringup.composed SPEC.json', file=sys.stderr)
        return EXIT_BAD_PARAMETER
    plan = json.loads(Path(argv[0]).read_text())
    rclpy.init()
    executor = make_executor()
    nodes = {}
    code = 0
    try:
        for module, name, ros_args in plan:
            mod_name, cls_name = NODE_CLASSES[module]
            cls = getattr(importlib.import_module(mod_name), cls_name)
            node = cls(cli_args=ros_args, use_global_arguments=False)
            nodes[name] = node
            executor.add_node(node)
        recorder = nodes.get('recorder')
        plant = nodes['plant']
        controllers = [nodes[controller_node_name(j)] for j in plant.names
                       if controller_node_name(j) in nodes]
        if len(controllers) == len(plant.names):
            plant.attach_local(controllers)
        gc.freeze()  # what start-up built is never collected: shorter collector pauses
        paced = plant.mode == 'realtime' and bool(plant.local)
        if paced:
            print(f'composed: {realtime_priority(pin_cpu=True)}', file=sys.stderr, flush=True)
            # No collector pauses inside the loop: a young-generation pass between ticks.
            gc.disable()
        last_gc = time.monotonic()
        stoppers = [n for n in nodes.values() if hasattr(n, 'stop_code')]

        def stopped() -> int | None:
            return next((n.stop_code for n in stoppers if n.stop_code is not None), None)

        while rclpy.ok() and plant.finished is None and stopped() is None:
            due = plant.loop.next_due() if paced else None
            if due is None:
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
                continue
            # The loop keeps the control rate itself (as ros2_control's controller manager):
            # other callbacks run while the next tick is more than TICK_GUARD_S away, the
            # last stretch is waited out on the clock.
            now = time.monotonic()
            remaining = due - now
            if remaining > TICK_GUARD_S + GC_BUDGET_S and now - last_gc > GC_PERIOD_S:
                gc.collect(0)
                last_gc = now
                continue
            if remaining > TICK_GUARD_S:
                executor.spin_once(timeout_sec=remaining - TICK_GUARD_S)
                continue
            while time.monotonic() < due:
                pass
            plant.loop.tick()
        code = plant.finished.code if plant.finished is not None else (stopped() or 0)
        executor.remove_node(plant)
        if recorder is not None:
            # Lockstep: the recorder stops by itself at the last stamp; real time (no stop
            # stamp): what has arrived is drained. Either way within RECORDER_DRAIN_S.
            deadline = time.monotonic() + RECORDER_DRAIN_S
            while (code == 0 and recorder.stop_after_stamp_ns and not recorder.finished
                   and rclpy.ok() and time.monotonic() < deadline):
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
            recorder.drain(executor, wait_for_producers=False)  # they are in this process
            recorder.close()
    except ParameterStartupError as exc:
        code = report_startup_error('composed', exc)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        gc.enable()
        flush_until = time.monotonic() + FLUSH_S  # what is in flight reaches its subscribers
        for node in nodes.values():
            if rclpy.ok():
                flush_publishers(node, max(0.0, flush_until - time.monotonic()))
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
