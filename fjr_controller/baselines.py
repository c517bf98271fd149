"""Baseline controllers to compare the voltage law with (torque-control strategy, SPEC-free).

Both are per-joint and use only the joint's own measurements, like the voltage law, and end in
the same saturated voltage ``v = clip(u, -u_max, u_max)``:

``cascade``: the industrial cascade. A joint-position PID gives a motor-current reference, a
PI current loop with back-emf feed-forward gives the voltage::

    e_k   = θd_k − θ_k,  ė_k = θ̇d_k − θ̇_k
    i*_k  = clip(kp e_k + kd ė_k + ki S_k − kf (r̂ θ̇m_k − θ̇_k), −i_max, i_max)
    u_k   = kpi (i*_k − Ia_k) + kii Si_k + k̂b θ̇m_k
    v_k   = clip(u_k, −u_max, u_max)

with S_k = S_{k−1} + ε e_k and Si_k = Si_{k−1} + ε (i*_k − Ia_k), each integrated only while
its loop is not saturated in the direction of its error (conditional integration, the usual
anti-windup). ``kf = 0``.

``composite``: a decentralised form of the singular-perturbation *composite* controller for
flexible joints (Spong, Khorasani & Kokotović, "An integral manifold approach to the feedback
control of flexible joint robots", IEEE J. Robotics and Automation 3(4), 1987): the slow
control is the joint PID above; the fast control damps the spring's deflection rate,
``−kf (r̂ θ̇m − θ̇)`` in the motor-current reference; the torque is realised by the same PI
current loop (the torque-control strategy: the controller computes a motor torque and needs a
current loop to apply it). ``kf > 0``.

Measurements: θ, θ̇, θ̇m and Ia (the voltage law also needs θm; it uses Ia only for v̂d).
Model parameters: R̂, L̂ (current loop), k̂b (feed-forward), k̂m and r̂ (torque to current),
and the link inertia M̂ seen by the joint (position gains), see
:func:`fjr_sim.tuning_rule.tuning_rule`.

The step is one Numba kernel, :func:`cascade_step_kernel`, with the signature of
:func:`fjr_controller.law.law_step_kernel`, so the controller node and the offline
simulator's compiled loop run the very same code.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import GAIN_FIELDS, STATE_FIELDS, KernelLaw, clip_voltage, finite_number
from fjr_jit.jit import lazy_njit

#: Columns of a packed cascade gain row.
CASCADE_FIELDS = ('kp', 'kd', 'ki', 'kf', 'r_hat', 'kpi', 'kii', 'kb_hat', 'i_max', 'u_max')
#: Width of a packed gain row and of a law state (every controller's fits).
GAIN_WIDTH = max(len(CASCADE_FIELDS), len(GAIN_FIELDS))
STATE_WIDTH = len(STATE_FIELDS)


@dataclass(frozen=True)
class CascadeParams:
    """Gains and limits of one joint's cascade / composite controller.

    Attributes
    ----------
    kp : float
        Position gain [A/rad] (joint error to current reference), >= 0.
    kd : float
        Velocity gain [A s/rad], >= 0.
    ki : float
        Integral gain [A/(rad s)], >= 0.
    kf : float
        Deflection-rate damping [A s/rad], >= 0 (0: the plain cascade).
    r_hat : float
        Nominal gear ratio r̂ (θ ≈ r θm), > 0.
    kpi : float
        Current-loop proportional gain [V/A], > 0.
    kii : float
        Current-loop integral gain [V/(A s)], >= 0.
    kb_hat : float
        Back-emf feed-forward k̂b [V s/rad], >= 0.
    i_max : float
        Current-reference limit [A], > 0.
    u_max : float
        Voltage limit [V], > 0.
    """

    kp: float
    kd: float
    ki: float
    kf: float
    r_hat: float
    kpi: float
    kii: float
    kb_hat: float
    i_max: float
    u_max: float

    def __post_init__(self) -> None:
        for name in CASCADE_FIELDS:
            value = finite_number(name, getattr(self, name))
            object.__setattr__(self, name, value)
            if value < 0.0:
                raise ControllerParameterError(f'{name}: must be >= 0, got {value}')
        for name in ('r_hat', 'kpi', 'i_max', 'u_max'):
            if getattr(self, name) <= 0.0:
                raise ControllerParameterError(f'{name}: must be > 0, got {getattr(self, name)}')

    def packed(self) -> np.ndarray:
        """The gains as a float64 row in :data:`CASCADE_FIELDS` order."""
        return np.array([getattr(self, f) for f in CASCADE_FIELDS], dtype=np.float64)


@lazy_njit(cache=True, error_model='numpy')
def cascade_step_kernel(
    g: np.ndarray,
    s: np.ndarray,
    theta_d: float,
    theta_d_dot: float,
    theta: float,
    theta_dot: float,
    theta_m: float,
    theta_m_dot: float,
    i_a: float,
    dt: float,
    out: np.ndarray,
) -> bool:  # pragma: no cover
    """One cascade / composite step (module docstring), in place.

    ``g``: :data:`CASCADE_FIELDS`; ``s``: [S (position integral), Si (current integral), v,
    unused]; ``out``: as :data:`fjr_controller.law.OUTPUT_FIELDS`, with ``theta_md`` the
    current reference i* [A], ``theta_md_dot`` the current error i* − Ia [A], ``vd_hat`` 0
    and ``integral`` S. False (``s`` unchanged) when an output is non-finite.
    """
    kp, kd, ki, kf, r_hat = g[0], g[1], g[2], g[3], g[4]
    kpi, kii, kb_hat, i_max, u_max = g[5], g[6], g[7], g[8], g[9]
    e = theta_d - theta
    e_dot = theta_d_dot - theta_dot
    S = s[0] + dt * e
    i_u = kp * e + kd * e_dot + ki * S - kf * (r_hat * theta_m_dot - theta_dot)
    if i_u > i_max:
        i_ref = i_max
    elif i_u < -i_max:
        i_ref = -i_max
    else:
        i_ref = i_u
    if i_ref != i_u and e * i_u > 0.0:
        S = s[0]  # the current reference is saturated: hold the position integral
        i_u = kp * e + kd * e_dot + ki * S - kf * (r_hat * theta_m_dot - theta_dot)
        i_ref = min(max(i_u, -i_max), i_max)
    ei = i_ref - i_a
    Si = s[1] + dt * ei
    u = kpi * ei + kii * Si + kb_hat * theta_m_dot
    if (u > u_max or u < -u_max) and ei * u > 0.0:
        Si = s[1]  # the voltage is saturated: hold the current integral
        u = kpi * ei + kii * Si + kb_hat * theta_m_dot
    v, saturated = clip_voltage(u, u_max)
    out[0] = v
    out[1] = u
    out[2] = saturated
    out[3] = 0.0
    out[4] = i_ref
    out[5] = ei
    out[6] = e
    out[7] = S
    if not (
        math.isfinite(u)
        and math.isfinite(i_ref)
        and math.isfinite(S)
        and math.isfinite(Si)
        and math.isfinite(e)
        and math.isfinite(e_dot)
        and math.isfinite(i_u)
    ):
        return False  # also for an infinite input that the clipping would hide
    s[0] = S
    s[1] = Si
    s[2] = v
    return True


def cascade_failure(out: np.ndarray) -> str:
    """The message of a non-finite cascade / composite step, from its output vector."""
    return f'non-finite step (U = {out[1]}, i* = {out[4]}); state unchanged'


class CascadeLaw(KernelLaw):
    """Stateful cascade / composite controller of one joint (VoltageLaw's interface).

    Parameters
    ----------
    params : CascadeParams

    Notes
    -----
    Its LawOutput carries the current reference i* [A] in ``theta_md`` and the current error
    i* − Ia [A] in ``theta_md_dot`` (:func:`cascade_step_kernel`).
    """

    kernel = staticmethod(cascade_step_kernel)
    failure = staticmethod(cascade_failure)
