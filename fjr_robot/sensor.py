"""What the plant's sensors report: encoder quantisation, noise, velocities by differences.

By default the sensors are ideal: ``/joint_states`` carries the true state (SPEC). With
``sensor.*`` parameters the plant publishes measurements instead, as hardware would:

- ``sensor.encoder_counts_per_rev`` N > 0: θ and θm are read by encoders of N counts per
  revolution, ``q · floor(angle / q + 1/2)`` with q = 2π / N;
- ``sensor.noise_rad`` σ > 0: white Gaussian noise of σ on θ and θm before quantisation,
  drawn from a counter-based generator (SplitMix64 of seed, step and channel), so every run
  with the same seed measures the same, in the node and offline alike;
- ``sensor.velocity = difference``: θ̇ and θ̇m are the backward differences of the measured
  angles over ε (0 at step 0) instead of measured.

Ia is reported as it is. The integration always uses the true state; the measurement is one
Numba kernel (:func:`measure_kernel`) that :class:`fjr_plant.core.PlantCore` and the offline
simulator's compiled loop both call.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fjr_jit.jit import lazy_njit
from fjr_robot.errors import PlantParameterError
from fjr_robot.node_params_gen import PlantNodeParams, PlantNodeParamsSensor

VELOCITY_MODES = ('measured', 'difference')


@dataclass(frozen=True)
class SensorParams:
    """The sensor model (defaults: ideal).

    Attributes
    ----------
    counts_per_rev : int
        Encoder counts per revolution on θ and θm (0: not quantised), >= 0.
    noise_rad : float
        σ of the angle noise [rad], >= 0.
    velocity : str
        ``measured`` or ``difference``.
    seed : int
        Seed of the noise, >= 0.
    """

    counts_per_rev: int = PlantNodeParamsSensor.encoder_counts_per_rev
    noise_rad: float = PlantNodeParamsSensor.noise_rad
    velocity: str = PlantNodeParamsSensor.velocity
    seed: int = PlantNodeParamsSensor.seed

    def __post_init__(self) -> None:
        n = PlantNodeParams.names().sensor
        if (
            isinstance(self.counts_per_rev, bool)
            or not isinstance(self.counts_per_rev, int)
            or self.counts_per_rev < 0
        ):
            raise PlantParameterError(
                f'{n.encoder_counts_per_rev}: must be an integer >= 0, got {self.counts_per_rev!r}'
            )
        if not (math.isfinite(self.noise_rad) and self.noise_rad >= 0):
            raise PlantParameterError(f'{n.noise_rad}: must be >= 0, got {self.noise_rad}')
        if self.velocity not in VELOCITY_MODES:
            raise PlantParameterError(
                f'{n.velocity}: must be one of {", ".join(VELOCITY_MODES)}, got {self.velocity!r}'
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PlantParameterError(f'{n.seed}: must be an integer >= 0, got {self.seed!r}')

    @property
    def ideal(self) -> bool:
        """True when the sensors report the true state."""
        return self.counts_per_rev == 0 and self.noise_rad == 0.0 and self.velocity == 'measured'

    def packed(self) -> np.ndarray:
        """[counts per rev, σ, 1.0 for differences else 0.0, seed] for the kernel."""
        return np.array(
            [
                float(self.counts_per_rev),
                self.noise_rad,
                1.0 if self.velocity == 'difference' else 0.0,
                float(self.seed),
            ]
        )


@lazy_njit(cache=True)
def _splitmix(z: np.uint64) -> np.uint64:  # pragma: no cover - numba
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@lazy_njit(cache=True)
def _uniform(seed: np.uint64, k: np.uint64, ch: np.uint64) -> float:  # pragma: no cover
    z = _splitmix(_splitmix(_splitmix(seed) ^ k) ^ ch)
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@lazy_njit(cache=True, error_model='numpy')
def measure_kernel(
    x: np.ndarray, prev: np.ndarray, sp: np.ndarray, k: int, eps: float, out: np.ndarray
) -> None:  # pragma: no cover - numba
    """The measurement of state ``x`` (5n) at step k into ``out`` (5n).

    ``prev`` (2n: measured θ then θm of step k − 1) is updated to this step's measured
    angles; ``sp`` as :meth:`SensorParams.packed`.
    """
    n = x.shape[0] // 5
    cpr, sigma, diff, seed = sp[0], sp[1], sp[2], np.uint64(int(sp[3]))
    q = 2.0 * math.pi / cpr if cpr > 0.0 else 0.0
    for block in range(2):  # θ (block 0), θm (block 1)
        src = 0 if block == 0 else 2 * n
        for i in range(n):
            a = x[src + i]
            if sigma > 0.0:
                ch = np.uint64(2 * (block * n + i))
                u1 = _uniform(seed, np.uint64(k), ch)
                u2 = _uniform(seed, np.uint64(k), ch + np.uint64(1))
                a += sigma * math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
            if q > 0.0:
                a = q * math.floor(a / q + 0.5)
            out[src + i] = a
            j = block * n + i
            if diff > 0.0:
                out[src + n + i] = 0.0 if k == 0 else (a - prev[j]) / eps
            else:
                out[src + n + i] = x[src + n + i]
            prev[j] = a
    for i in range(n):
        out[4 * n + i] = x[4 * n + i]
