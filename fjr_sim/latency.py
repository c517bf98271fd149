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
    sample it used) — as the real-time controller node does.

    Attributes
    ----------
    latency_s, jitter_s : float
        [s], >= 0 and finite.
    drop : float
        Probability in [0, 1).
    seed : int
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    drop: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ('latency_s', 'jitter_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ScenarioError(f'{name.replace("_s", "")}: must be finite and >= 0 s, '
                                    f'got {value}')
        if not 0.0 <= self.drop < 1.0:
            raise ScenarioError(f'drop: must be in [0, 1), got {self.drop}')

    def as_dict(self) -> dict[str, float]:
        """For run_info."""
        return {'latency_s': self.latency_s, 'jitter_s': self.jitter_s, 'drop': self.drop,
                'seed': self.seed}
