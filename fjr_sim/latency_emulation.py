"""The offline latency emulator's pieces (``fjr simulate --latency``): late commands, skips.

:func:`fjr_sim.simulate.simulate_to_bag` runs the control loop with these when given a
:class:`~fjr_sim.latency.LatencyModel`: :class:`EmulatedController` (a law that skips a
sample with probability ``drop`` and answers with a delay) and :class:`DelayedSimPlant`
(fjr/SimPlant whose commands take effect at t_k + their delay, and whose samples say what
the motors received: ``JointSample.applied``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from fjr_hardware.interface import HardwareInfo, JointSample
from fjr_manager.controllers import LawController, SharedReference
from fjr_plant.hardware import SimPlant
from fjr_plant.piecewise import AppliedRecord, integrate_events

if TYPE_CHECKING:
    from fjr_sim.latency import LatencyModel


class Emulation:
    """The latency model's random draws, in the order the loop has always made them.

    Per joint: the drop, then (if it answered) the delay.
    """

    def __init__(self, latency: LatencyModel, n: int) -> None:
        self.model = latency
        self.rng = np.random.default_rng(latency.seed)
        self.delays: list[tuple[int, float]] = []  # (joint, delay [s]) of this step
        self.last_apply = [0.0] * n


class EmulatedController(LawController):
    """A law that skips a sample with probability ``drop`` and answers with a delay.

    The controller side of :class:`LatencyModel`.
    """

    def __init__(self, law: Any, reference: SharedReference, j: int, emu: Emulation) -> None:
        super().__init__(law, reference, j)
        self.emu = emu

    def update(self, inputs: Any, reference: tuple[float, float], dt: float) -> float | None:
        """The law's voltage [V], or None (the sample skipped); its delay is drawn."""
        m, rng = self.emu.model, self.emu.rng
        if m.drop and rng.random() < m.drop:
            return None  # this controller skips the sample
        v = super().update(inputs, reference, dt)
        self.emu.delays.append(
            (self.j, m.latency_s + (m.jitter_s * rng.random() if m.jitter_s else 0.0))
        )
        return v


class DelayedSimPlant(SimPlant):
    """SimPlant in simulated time whose commands take effect at t_k + their delay."""

    def __init__(self, params: Any, eps: float, emu: Emulation) -> None:
        super().__init__()
        self._start(
            HardwareInfo(
                name='sim',
                plugin='fjr/SimPlant',
                joint_names=tuple(params.joint_names),
                control_period_s=eps,
                mode='lockstep',
            ),
            params,
        )
        self.emu = emu
        self._applied = AppliedRecord(len(params.joint_names))  # JointSample.applied
        self.pending: list[tuple[float, int, float]] = []
        self.v_now = np.zeros(len(params.joint_names))

    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """The sample of ``time_ns``, the period integrated with the commands as they came."""
        core = self.core
        if time_ns == (core.k + 1) * self.period_ns:
            self.pending.sort(key=lambda e: e[0])
            self.v_now = integrate_events(
                core, self.v_now, self.pending, core.k + 1, applied=self._applied
            )
        return self._sample(time_ns)

    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """The step's commands, each pending until its delay has passed."""
        k_eps = self.core.k * self.core.eps
        m = self.emu.model
        if m.stall and self.emu.rng.random() < m.stall:  # the step stalled before its write
            extra = self.emu.rng.uniform(m.stall_min_s, m.stall_max_s)
            self.emu.delays[:] = [(j, d + extra) for j, d in self.emu.delays]
        for j, d in self.emu.delays:
            at = max(k_eps + d, self.emu.last_apply[j])
            self.emu.last_apply[j] = at
            self.pending.append((at, j, float(voltages[j])))
        self.emu.delays.clear()
