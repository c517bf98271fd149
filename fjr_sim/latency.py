"""The latency model of the offline latency emulator (``fjr simulate --latency``)."""

from __future__ import annotations

from dataclasses import dataclass
import math

from fjr_sim.errors import ScenarioError


@dataclass(frozen=True)
class LatencyModel:
    """How late commands take effect in an emulated real-time loop (``fjr simulate --latency``).

    Every joint's command for sample k takes effect at t_k + d with d uniform in
    [``latency_s``, ``latency_s`` + ``jitter_s``], drawn independently per joint and step
    from a seeded generator, never before the joint's previous command; with probability
    ``drop`` a joint's controller does not get sample k at all (it skips it: no step of its
    law, the motor holds its voltage, and the next step's ε is the time since the last
    sample it used) — as the real-time controller node does. With probability ``stall`` a
    step stalls between read and write: all its commands take effect a further time uniform
    in [``stall_min_s``, ``stall_max_s``] late (a real-time loop descheduled; drawn after the
    step's per-joint draws, and only when ``stall`` > 0).

    Attributes
    ----------
    latency_s, jitter_s : float
        [s], >= 0 and finite.
    drop, stall : float
        Probabilities in [0, 1).
    stall_min_s, stall_max_s : float
        [s], 0 <= min <= max.
    seed : int
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    drop: float = 0.0
    seed: int = 0
    stall: float = 0.0
    stall_min_s: float = 0.001
    stall_max_s: float = 0.012

    def __post_init__(self) -> None:
        for name in ('latency_s', 'jitter_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ScenarioError(
                    f'{name.replace("_s", "")}: must be finite and >= 0 s, got {value}'
                )
        for name in ('drop', 'stall'):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ScenarioError(f'{name}: must be in [0, 1), got {getattr(self, name)}')
        if not 0.0 <= self.stall_min_s <= self.stall_max_s < math.inf:
            raise ScenarioError(
                f'stall: need 0 <= min <= max < inf s, got {self.stall_min_s}, {self.stall_max_s}'
            )

    def as_dict(self) -> dict[str, float]:
        """For run_info."""
        out = {
            'latency_s': self.latency_s,
            'jitter_s': self.jitter_s,
            'drop': self.drop,
            'seed': self.seed,
        }
        if self.stall:
            out.update(
                stall=self.stall, stall_min_s=self.stall_min_s, stall_max_s=self.stall_max_s
            )
        return out
