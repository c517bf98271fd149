"""The motor-voltage disturbance phi(t) of SPEC §1, sampled once per control period."""

from __future__ import annotations

import math

from fjr_robot.params import DisturbanceParams


def disturbance(params: DisturbanceParams, t: float) -> float:
    """Pulse train phi(t) [V] at time t [s]: amplitude while (t mod period) < on_time, else 0."""
    return params.amplitude if math.fmod(t, params.period) < params.on_time else 0.0


def disturbance_at_step(params: DisturbanceParams, k: int, eps: float) -> float:
    """Phi held over control period k: phi_k = phi(t_k + eps/2), t_k = k * eps (SPEC §1).

    Parameters
    ----------
    params : DisturbanceParams
    k : int
        Control-step index, >= 0.
    eps : float
        Control period [s].

    Returns
    -------
    float
        The disturbance voltage [V] applied from t_k to t_{k+1}.
    """
    return disturbance(params, k * eps + 0.5 * eps)
