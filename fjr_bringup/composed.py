"""The controller manager and the other nodes of a graph in one process on one executor.

``fjr run --composed`` in lockstep: the recorder and the trajectory node join the
controller manager's process (:mod:`fjr_manager.node`). The loop's own data (samples,
commands, controller states, and ``/tf`` from them) goes from the manager straight into the
recorder's bag (:meth:`~fjr_record.recorder.Recorder.record_at_source`, a block of steps at
a time, into its :class:`~fjr_record.recording.Recording`); the recorder takes every other
topic from DDS into the same bag.
Usage: ``python -m fjr_bringup.composed SPEC.json`` where the JSON lists
``[module, node_name, ros_args]`` as :func:`fjr_bringup.graph.plan_graph` plans them.
"""

from __future__ import annotations

import json
from pathlib import Path
import sys
import time
from typing import Any, Callable

import rclpy
from rclpy.executors import Executor

from fjr_msgs_py.exit_codes import ExitCode
from fjr_ros.spin import NodeProcess, make_executor, run_process, spin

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


class ComposedProcess(NodeProcess):
    """The planned nodes on one executor, run by :func:`fjr_ros.spin.run_process`."""

    executable = 'composed'

    def __init__(self, plan: list[list[Any]]) -> None:
        super().__init__()
        self.plan = plan
        self.manager: Any = None
        self.recorder: Any = None
        self.stoppers: list[Any] = []

    def build(self) -> None:  # noqa: D102
        import importlib

        from fjr_bringup.manager_blocks import compiled_blocks

        for module, _name, ros_args in self.plan:
            mod_name, cls_name = NODE_CLASSES[module]
            cls = getattr(importlib.import_module(mod_name), cls_name)
            node = cls(cli_args=ros_args, use_global_arguments=False)
            self.nodes.append(node)
            if module == 'fjr_manager.node':
                self.manager = node
            elif module == 'fjr_record.recorder':
                self.recorder = node
        if self.recorder is not None and self.manager.mode == 'lockstep':
            self.manager.record_to(self.recorder.record_at_source())  # the loop's data, bagged
            self.manager.use_compiled_blocks(compiled_blocks(self.manager))  # fjr/SimPlant
        self.stoppers = [n for n in self.nodes if hasattr(n, 'stop_code')]

    def make_executor(self) -> Executor:  # noqa: D102
        return make_executor()

    def spin(self, executor: Executor | None, until: Callable[[], bool]) -> None:
        """The manager's loop; the other nodes on the same executor."""
        from fjr_manager.runner import spin_manager

        assert executor is not None
        for node in self.nodes:
            if node is not self.manager:  # the manager adds itself and its controllers
                executor.add_node(node)
        spin_manager(self.manager, until=until, executor=executor)

    def _stopped(self) -> int | None:
        return next((n.stop_code for n in self.stoppers if n.stop_code is not None), None)

    def exit_code(self) -> int | None:  # noqa: D102
        if self.manager is not None and self.manager.finished is not None:
            return self.manager.finished[0]
        return self._stopped()

    def drain(self, executor: Executor | None, reason: str) -> None:
        """The recorder, once the manager finished: until its last stamp, then idle."""
        manager = self.manager
        assert executor is not None
        for node in (manager, *manager.controllers):
            executor.remove_node(node)
        manager.flush_record()
        if self.recorder is None or reason != 'finished':
            return  # interrupted: what arrived is kept (close)
        recorder = self.recorder.recording  # the bag's side of the recorder node
        # The recorder stops by itself at the last stamp; what has arrived is drained.
        deadline = time.monotonic() + RECORDER_DRAIN_S
        if not self.exit_code() and recorder.stop_after_stamp_ns:
            spin([], lambda: recorder.finished or time.monotonic() >= deadline, executor)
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
        recorder.drain(executor)  # not waiting for the producers: they are in this process
        recorder.close()

    def on_shutdown(self) -> None:
        """Interrupted: 0 V on every motor and the manager's final report."""
        if self.manager is not None and self.manager.finished is None:
            try:
                self.manager.on_shutdown()
            except Exception:  # noqa: BLE001 - the context went away: 0 V at least
                self.manager.stop_hardware()

    def close(self) -> int | None:
        """0 V, what was stepped into the bag and the bag closed, also when interrupted."""
        if self.manager is not None:
            if self.manager.finished is None:
                self.manager.stop_hardware()  # idempotent; the context may be gone
            self.manager.flush_record()
        if self.recorder is not None:
            self.recorder.recording.close()  # idempotent: interrupted, what arrived is kept
        return None


def main(argv: list[str] | None = None) -> int:
    """Run the planned nodes until the manager finishes and the recorder has closed its bag."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: python -m fjr_bringup.composed SPEC.json', file=sys.stderr)
        return ExitCode.BAD_PARAMETER
    return run_process(ComposedProcess(json.loads(Path(argv[0]).read_text())), [])


if __name__ == '__main__':
    sys.exit(main())
