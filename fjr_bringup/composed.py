"""All nodes of a graph in one process on one single-threaded executor (``fjr run --composed``).

Usage: ``python -m fjr_bringup.composed SPEC.json`` where the JSON lists
``[module, node_name, ros_args]`` as :func:`fjr_bringup.graph.plan_graph` plans them.
"""

from __future__ import annotations

import json
from pathlib import Path
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from fjr_msgs_py.ros_params import ParameterStartupError
from fjr_msgs_py.spin import make_executor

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
        return 2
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
        plant_done = False
        plant = nodes['plant']
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
            if not plant_done and plant.finished is not None:
                plant_done = True
                code = plant.finished.code
                executor.remove_node(plant)
                if code != 0:
                    break
            if plant_done and (recorder is None or recorder.finished):
                break
        if recorder is not None:
            recorder.drain(executor)
            recorder.close()
    except ParameterStartupError as exc:
        print(f'composed: error: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes.values():
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
