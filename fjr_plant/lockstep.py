"""The plant's lockstep loop (ROS-free): one period per complete set of commands.

Simulated time: the plant publishes the sample at t_k = k ε (and ``/clock``), waits until it
holds every joint's command stamped t_k, then steps its hardware (``fjr/SimPlant``) as the
controller manager's loop does -- ``hw.write(t_k, ε, v)``, ``hw.read(t_{k+1}, ε)``: the
period integrated there -- and publishes t_{k+1}. A sample whose answers do not all come
within ``lockstep.retransmit_period_s`` is sent again; no complete answer within
``lockstep.command_timeout_s`` (step 0: ``lockstep.startup_timeout_s``) ends the run
(exit 4). The node that runs it is a :class:`~fjr_plant.run.PlantRun`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from fjr_hardware.interface import JointSample
from fjr_msgs_py.contract import ERROR, OK
from fjr_msgs_py.exit_codes import ExitCode
from fjr_plant.run import PlantRun, percentiles_ms
from fjr_robot.errors import PlantDivergedError
from fjr_robot.node_params_gen import PlantNodeParams


class LockstepLoop:
    """Simulated time: one period per complete set of commands for the current sample."""

    def __init__(self, node: PlantRun) -> None:
        self.node = node
        #: The hardware's step: its state is that of t_k = k ε.
        self.k = 0
        self.sample: JointSample | None = None  # the current sample (re-sent as it is)
        self.commands: dict[int, float] = {}
        self.published_at = 0.0  # last (re)transmission of the current sample [s, monotonic]
        self.step_published_at = 0.0  # its first transmission: the timeout counts from here
        self.retransmits = 0
        self.latencies: list[float] = []
        self.round_trips: list[float] = []

    def stamp(self) -> int:
        """Stamp of the current sample, k · period_ns."""
        return self.k * self.node.period_ns

    def diagnostics_stamp(self) -> int:
        """Simulated time of the current sample [ns]."""
        return self.stamp()

    def current_step(self) -> int:
        """Index of the current sample."""
        return self.k

    def stamp_of(self, k: int) -> int:
        """Stamp [ns] of sample ``k``."""
        return k * self.node.period_ns

    def stop_all(self) -> int:
        """Emergency stop: the current sample's period is integrated at 0 V; its index."""
        return self.k

    def zero(self, joints: list[int]) -> None:
        """Nothing: a lockstep run that must zero motors ends before the next step."""

    def start(self, now: float) -> None:
        """Read and publish sample 0."""
        self.sample = self.node.hw.read(0, self.node.period_ns)
        self._publish(now)

    def _publish(self, now: float, first: bool = True) -> None:
        node = self.node
        assert self.sample is not None, 'start() first'
        node.publish_clock(self.sample.stamp_ns)
        node.publish_sample(self.sample)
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
            node.reject(
                f'command from {node.names[joint]}: stamp {stamp} ns is not the '
                f'current step {current} ns'
            )
            return
        self.commands[joint] = v
        if len(self.commands) == len(node.names):
            self._advance()

    def _advance(self) -> None:
        node = self.node
        if node.n_steps and self.k >= node.n_steps:
            node.finish(
                0,
                f'run complete: {self.k * node.eps:.6f} s simulated in '
                f'{time.monotonic() - node.wall0:.2f} s wall',
            )
            return
        t_start = time.monotonic()
        self.round_trips.append(t_start - self.published_at)
        v = np.array([self.commands[i] for i in range(len(node.names))])
        if node.estop.engaged:
            v[:] = 0.0
        self.commands.clear()
        try:
            node.hw.write(self.stamp(), node.period_ns, v)
            self.sample = node.hw.read(self.stamp_of(self.k + 1), node.period_ns)
        except PlantDivergedError as exc:
            node.finish(ExitCode.DIVERGED, str(exc), ERROR)
            return
        self.k += 1
        self._publish(time.monotonic())
        self.latencies.append(time.monotonic() - t_start)
        node.progress()

    def watchdog(self, now: float) -> None:
        """Command timeout (exit 4) and retransmission of an unanswered sample."""
        node = self.node
        # Step 0's answers include the controllers' start-up (discovery, first matching), so
        # they get the start-up allowance; every later step the command timeout.
        names = PlantNodeParams.names().lockstep
        name, limit = (
            (names.startup_timeout_s, node.p.lockstep.startup_timeout_s)
            if self.k == 0
            else (names.command_timeout_s, node.p.lockstep.command_timeout_s)
        )
        if now - self.step_published_at > limit:
            missing = [j for i, j in enumerate(node.names) if i not in self.commands]
            node.finish(
                ExitCode.NO_COMMAND,
                f'no command from {", ".join(missing)} for step '
                f'{self.k} within {name} = {limit} s; stopping',
                ERROR,
            )
            return
        if now - self.published_at > node.p.lockstep.retransmit_period_s:
            # Start-up race or a sample lost under load: send the same sample again; the
            # controllers answer a repeated stamp with the same command.
            self.retransmits += 1
            self._publish(now, first=False)

    def health(self) -> tuple[int, str]:
        """Level and message of a progress report."""
        return OK, 'running'

    def stats(self, final: bool) -> dict[str, Any]:
        """Timing since the last report: step latency and round trip [ms]."""
        out: dict[str, Any] = {'retransmits': self.retransmits, 'missed_steps': 0}
        out.update(percentiles_ms(self.latencies, 'latency'))
        out.update(percentiles_ms(self.round_trips, 'round_trip'))
        self.latencies.clear()
        self.round_trips.clear()
        return out
