"""Desired joint trajectories θd(t), θ̇d(t) of SPEC §3 (pure functions)."""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fjr_controller.errors import ControllerParameterError
from fjr_msgs_py.contract import CLOCK, JOINT_STATES
from fjr_msgs_py.controller_params_gen import TrajectoryNodeParams

#: Trajectory shapes understood by :func:`evaluate`.
SHAPES: tuple[str, ...] = ('cosine', 'setpoint', 'sine')


@dataclass(frozen=True)
class TrajectoryParams:
    """Shape and size of the reference, per joint.

    Attributes
    ----------
    shape : str
        ``'cosine'``: θd = A (1 - cos ωt) (SPEC Sim 1-4, 6); ``'setpoint'``: θd = A for t >= 0
        (Sim 5); ``'sine'``: θd = A sin ωt.
    amplitude : tuple of float, length n
        A per joint [rad].
    omega : float
        Angular frequency ω [rad/s], > 0 (ignored by 'setpoint').
    """

    shape: str
    amplitude: tuple[float, ...]
    omega: float = TrajectoryNodeParams.omega_rad_per_s

    def __post_init__(self) -> None:
        n = TrajectoryNodeParams.names()
        if self.shape not in SHAPES:
            raise ControllerParameterError(
                f'{n.shape}: must be one of {", ".join(SHAPES)}, got {self.shape!r}'
            )
        try:
            amp = tuple(float(a) for a in self.amplitude)
        except (TypeError, ValueError) as exc:
            raise ControllerParameterError(
                f'{n.amplitude_rad}: need one number per joint, got {self.amplitude!r}'
            ) from exc
        if not amp or not all(math.isfinite(a) for a in amp):
            raise ControllerParameterError(
                f'{n.amplitude_rad}: need one finite value per joint, got {self.amplitude!r}'
            )
        object.__setattr__(self, 'amplitude', amp)
        if (
            isinstance(self.omega, bool)
            or not isinstance(self.omega, (int, float))
            or not (math.isfinite(self.omega) and self.omega > 0.0)
        ):
            raise ControllerParameterError(
                f'{n.omega_rad_per_s}: must be finite and > 0, got {self.omega}'
            )

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.amplitude)


def evaluate(params: TrajectoryParams, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired angles and velocities at time t.

    Parameters
    ----------
    params : TrajectoryParams
    t : float
        Time [s], t >= 0.

    Returns
    -------
    theta_d : ndarray, shape (n,)
        Desired joint angles [rad].
    theta_d_dot : ndarray, shape (n,)
        Desired joint velocities [rad/s].
    """
    amp = np.asarray(params.amplitude)
    w = params.omega
    if params.shape == 'cosine':
        return amp * (1.0 - math.cos(w * t)), amp * (w * math.sin(w * t))
    if params.shape == 'sine':
        return amp * math.sin(w * t), amp * (w * math.cos(w * t))
    return amp.copy(), np.zeros_like(amp)


def window_points(
    params: TrajectoryParams, k0: int, count: int, eps: float
) -> tuple[np.ndarray, np.ndarray]:
    """θd and θ̇d at the grid points k0 … k0 + count − 1 (t_k = k ε, as the simulator has it).

    Parameters
    ----------
    params : TrajectoryParams
    k0 : int
        First step index, >= 0.
    count : int
        Number of points, >= 1.
    eps : float
        Control period ε [s].

    Returns
    -------
    positions, velocities : ndarray, shape (count, n)
        [rad] and [rad/s]; row i is :func:`evaluate` at t = (k0 + i) · ε, bit for bit.
    """
    if count < 1:
        raise ValueError(f'count: must be >= 1, got {count}')
    # The same IEEE operations as evaluate(), elementwise: t and w t as Python floats would
    # be, sin/cos from the math module (numpy's vectorised trig may differ in the last bit).
    t = (k0 + np.arange(count, dtype=np.int64)) * eps
    amp = np.asarray(params.amplitude, dtype=float)[None, :]
    w = params.omega
    if params.shape in ('cosine', 'sine'):
        wt = (w * t).tolist()
        sin = np.fromiter(map(math.sin, wt), float, count)[:, None]
        cos = np.fromiter(map(math.cos, wt), float, count)[:, None]
        if params.shape == 'cosine':
            return amp * (1.0 - cos), amp * (w * sin)
        return amp * sin, amp * (w * cos)
    return np.repeat(amp, count, axis=0), np.zeros((count, params.n))


def window_steps(window_s: float, eps: float) -> int:
    """Periods per reference window W (>= 1): ``window_s`` [s] in whole control periods ε."""
    return max(1, round(window_s / eps))


def clock_stall_message(window: int) -> str:
    """Why a lockstep run with windows of ``window`` periods stalls without ``/clock``."""
    return (
        f'lockstep: {JOINT_STATES} has a publisher but {CLOCK} has none: the reference '
        f'advances only on {CLOCK}, so the run stalls at step {2 * window + 1}; the '
        "driver must publish rosgraph_msgs/Clock with every sample's stamp"
    )
