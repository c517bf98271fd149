"""When a voltage controller answers which sample (ROS-free): its lockstep and real-time steppers.

Lockstep (:class:`LockstepStepper`): each sample is answered exactly once with ε = the
nominal period (a re-sent sample gets the same answer again); a sample waits for its
reference; the first outputs are held until their subscribers matched. Real time
(:class:`RealtimeStepper`): the newest sample wins; a sample older than
``realtime.max_sample_age_periods`` on arrival, or one without reference, is skipped, never
queued; ε = the time between the samples used. Both step a
:class:`~fjr_controller.run.ControllerRun` (the node).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from fjr_controller.run import ControllerRun
from fjr_hardware.interface import JointInputs
from fjr_msgs_py.convert import MAX_FUTURE_NS, NS_PER_S, lockstep_stamp_problem

#: Wall period [s] of the check that holds a first output until subscribers match.
HOLD_POLL_S = 0.002


def first_stamp_error(problem: str) -> str:
    """The error for a lockstep run whose first sample has an unacceptable stamp."""
    return (
        f'lockstep: first sample rejected: {problem}; lockstep samples are stamped with '
        'simulated time, sample k at k * period_ns from 0 (is the driver running in real '
        'time, or stamping with the system clock?)'
    )


def stale_stamp_error(stamp: int, now: int) -> str:
    """The error for real-time samples far older than any transport delay."""
    return (
        f'real time: sample stamped {stamp} ns is {(now - stamp) / NS_PER_S:.6g} s old on '
        'arrival: stamp samples with the system clock (ROS time, use_sim_time false) on a '
        'host sharing this clock; a steady-clock or simulated-time stamp looks this old'
    )


class LockstepStepper:
    """Answers each sample stamp exactly once, ε nominal; waits for the reference."""

    def __init__(self, node: ControllerRun, min_subscribers: int) -> None:
        self.node = node
        self.min_subscribers = min_subscribers
        self.last_stamp: int | None = None
        self.last_cmd: bytes | None = None
        self.pending: JointInputs | None = None
        self._held_states: list[bytes] = []
        self.waiting_for_reference = 0
        self._held: bytes | None = None
        self._hold_timer: Any = None

    def sample(self, inputs: JointInputs) -> None:
        """Answer a new sample, re-send the answer to a repeated one, ignore an older one."""
        node, last = self.node, self.last_stamp
        stamp = inputs.stamp
        problem = lockstep_stamp_problem(stamp, last, node.period_ns)
        if problem and last is None:
            node.contract_error(first_stamp_error(problem))
            return
        if problem:
            node.reject(problem)
            return
        if last is not None and stamp <= last:
            if stamp == last and self.last_cmd is not None:
                self._publish(self.last_cmd, None)  # the plant retransmitted: answer again
            return
        self.pending = inputs
        self._try()

    def reference_arrived(self) -> None:
        """A window came: answer the sample that was waiting for it."""
        self._try()

    def _try(self) -> None:
        inputs = self.pending
        if inputs is None:
            return
        node = self.node
        result = node.compute(inputs, node.eps)
        if result is None:
            if node.track.sample(inputs.stamp) is None:
                self.waiting_for_reference += 1
            return
        self.pending = None
        cmd, out = result
        self.last_stamp = inputs.stamp
        self.last_cmd = cmd
        self._publish(cmd, node.state_bytes(inputs.stamp, out, inputs.stamp // node.period_ns))

    def _ready(self) -> bool:
        """Whether the first outputs may go (their subscribers are matched).

        The command's: plant and recorder; the controller state's: the recorder (one fewer).
        """
        commands, states = self.node.output_subscribers()
        return commands >= self.min_subscribers and states >= self.min_subscribers - 1

    def _publish(self, cmd: bytes, state: bytes | None) -> None:
        node = self.node
        if self._held is None and self.min_subscribers and not self._ready():
            self._held = cmd
            self._held_states = [state] if state is not None else []
            if self._hold_timer is None:
                # Steady clock: in lockstep, simulated time stands still until we answer.
                self._hold_timer = node.start_timer(HOLD_POLL_S, self._release_held)
            return
        if self._held is not None:
            self._held = cmd  # a newer output replaces a held one
            if state is not None and state not in self._held_states:
                self._held_states.append(state)
            return
        node.send_command(cmd)
        if state is not None:
            node.send_state(state)

    def _release_held(self) -> None:
        node = self.node
        if self._ready() and self._held:
            cmd, self._held = self._held, None
            node.stop_timer(self._hold_timer)
            self._hold_timer = None
            self.min_subscribers = 0
            node.send_command(cmd)
            for state in self._held_states:
                node.send_state(state)
            self._held_states = []

    def stats(self) -> dict[str, Any]:
        """Counters for ``/diagnostics``."""
        return {'samples_waiting_for_reference': self.waiting_for_reference}


class RealtimeStepper:
    """Acts on the newest sample only; skips a late or reference-less one; ε from stamps."""

    def __init__(self, node: ControllerRun, max_age_periods: float) -> None:
        self.node = node
        self.max_age_ns = max_age_periods * node.period_ns
        self.last_stamp: int | None = None
        self.skipped_late = 0
        self.skipped_no_reference = 0
        self.unseen = 0
        self.latencies: list[float] = []
        self.index = 0

    def reference_arrived(self) -> None:
        """Nothing waits for the reference in real time."""

    def sample(self, inputs: JointInputs) -> None:
        """Answer a sample now, or skip it."""
        node = self.node
        now = time.time_ns()  # the ROS system clock (no simulated time in real time)
        stamp, last = inputs.stamp, self.last_stamp
        if last is not None and stamp <= last:
            node.reject(f'stamp {stamp} ns not after the last sample {last} ns (out of order)')
            return
        if stamp > now + MAX_FUTURE_NS:
            node.reject(f'stamp {stamp} ns is in the future')
            return
        if self.max_age_ns and now - stamp > self.max_age_ns:
            if now - stamp > MAX_FUTURE_NS and node.steps == 0:
                node.contract_error(stale_stamp_error(stamp, now), count=False)
            self.skipped_late += 1
            return
        gap = 1 if last is None else (stamp - last)
        dt = node.eps if last is None or gap == node.period_ns else gap / NS_PER_S
        result = node.compute(inputs, dt)
        if result is None:
            self.skipped_no_reference += 1
            return
        cmd, out = result
        node.send_command(cmd)
        self.latencies.append((time.time_ns() - stamp) / NS_PER_S)
        if last is not None and gap % node.period_ns == 0:
            self.unseen += gap // node.period_ns - 1
        self.last_stamp = stamp
        node.publish_state(stamp, out, self.index)
        self.index += 1

    def stats(self) -> dict[str, Any]:
        """Counters and the sample→publish latency [ms] since the last report."""
        out: dict[str, Any] = {
            'skipped_samples': self.skipped_late + self.skipped_no_reference + self.unseen,
            'skipped_late': self.skipped_late,
            'skipped_no_reference': self.skipped_no_reference,
            'unseen_samples': self.unseen,
        }
        if self.latencies:
            a = np.asarray(self.latencies) * 1e3
            out.update(
                {
                    'latency_p50_ms': float(np.percentile(a, 50)),
                    'latency_p99_ms': float(np.percentile(a, 99)),
                    'latency_max_ms': float(a.max()),
                }
            )
            self.latencies.clear()
        return out
