"""The per-joint voltage control law of Fateh's paper, in the discrete form of SPEC §2.

One :class:`VoltageLaw` per joint (decentralised control): it sees only its own joint's
measurements. At step k, with measurements taken at t_k::

    e_k     = thd_k - th_k,   de_k = dthd_k - dth_k                      (18)
    S_k     = S_{k-1} + eps e_k,          S_{-1} = 0
    thmd_k  = kd de_k + kp e_k + ki S_k                                  (17)
    dthmd_k = (thmd_k - thmd_{k-1}) / eps,  dthmd_0 = 0
    U_k     = v_{k-1} + kb_hat (dthmd_k - dthm_k + beta (thmd_k - thm_k))   (16)
    v_k     = clip(U_k, -u_max, u_max)                                   (14), (15)

v_{k-1} is the previously *applied* (clipped) voltage, the paper's v(t - eps). The arithmetic
is one Numba kernel, :func:`law_step_kernel` (no fastmath: IEEE double, in the order written
above); the controller node calls it through :class:`VoltageLaw`, and the offline simulator's
compiled loop calls it directly, so both run the very same code.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from fjr_controller.jit import dispatcher, lazy_njit
from fjr_controller.errors import ControllerParameterError, NonFiniteOutputError
from fjr_controller.node_params import CONTROLLER_DEFAULTS


def finite_number(name: str, value: Any) -> float:
    """``value`` as a float, refused unless it is a finite int or float (bool is not).

    Raises
    ------
    ControllerParameterError
        Naming ``name``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ControllerParameterError(f'{name}: expected a number, got {value!r}')
    if not math.isfinite(value):
        raise ControllerParameterError(f'{name}: must be finite, got {value}')
    return float(value)


@dataclass(frozen=True)
class VoltageLawParams:
    """Gains and limits of one joint's voltage law.

    Attributes
    ----------
    kp : float
        Proportional gain of the outer PID loop [rad_motor / rad_joint], > 0.
    kd : float
        Derivative gain [rad_motor s / rad_joint], >= 0.
    ki : float
        Integral gain [rad_motor / (rad_joint s)], >= 0.
    beta : float
        Inner-loop motor-position gain [1/s], > 0.
    kb_hat : float
        Nominal back-emf constant k̂b [V s/rad], > 0.
    u_max : float
        Voltage limit [V], > 0.
    r_hat : float
        Nominal armature resistance R̂ [ohm], >= 0; used only for the v̂d estimate (9).
    """

    kp: float
    kd: float
    ki: float
    beta: float
    kb_hat: float
    u_max: float
    r_hat: float = CONTROLLER_DEFAULTS['r_hat_ohm']

    def __post_init__(self) -> None:
        for name in ('kp', 'kd', 'ki', 'beta', 'kb_hat', 'u_max', 'r_hat'):
            object.__setattr__(self, name, finite_number(name, getattr(self, name)))
        for name in ('kp', 'beta', 'kb_hat', 'u_max'):
            if getattr(self, name) <= 0.0:
                raise ControllerParameterError(
                    f'{name}: must be > 0, got {getattr(self, name)}')
        for name in ('kd', 'ki', 'r_hat'):
            if getattr(self, name) < 0.0:
                raise ControllerParameterError(
                    f'{name}: must be >= 0, got {getattr(self, name)}')

    def packed(self) -> np.ndarray:
        """The gains as a float64 row in :data:`GAIN_FIELDS` order (for the kernels)."""
        return np.array([getattr(self, f) for f in GAIN_FIELDS], dtype=np.float64)


@dataclass(frozen=True)
class LawOutput:
    """Result of one control step.

    Attributes
    ----------
    v : float
        Applied (clipped) voltage v_k [V].
    u_unclipped : float
        U_k before saturation [V].
    saturated : bool
        True when |U_k| > u_max.
    vd_hat : float
        Lumped-uncertainty estimate v̂d_k = v_{k-1} - R̂ Ia_k - k̂b dthm_k [V] (eq. 9).
    theta_md : float
        Desired rotor angle θmd_k [rad].
    theta_md_dot : float
        Its backward difference θ̇md_k [rad/s].
    error : float
        Joint error e_k [rad].
    integral : float
        S_k [rad s].
    """

    v: float
    u_unclipped: float
    saturated: bool
    vd_hat: float
    theta_md: float
    theta_md_dot: float
    error: float
    integral: float


#: Columns of a packed gain row (:meth:`VoltageLawParams.packed`).
GAIN_FIELDS = ('kp', 'kd', 'ki', 'beta', 'kb_hat', 'u_max', 'r_hat')
#: Entries of the law's state vector: v_{k-1} [V], S_{k-1} [rad s], θmd_{k-1} [rad], and 1.0
#: once θmd_{k-1} exists (after the first step), else 0.0.
STATE_FIELDS = ('v_prev', 'integral', 'theta_md_prev', 'has_prev')
#: Entries of the output vector of :func:`law_step_kernel`, as the :class:`LawOutput` fields.
OUTPUT_FIELDS = ('v', 'u_unclipped', 'saturated', 'vd_hat', 'theta_md', 'theta_md_dot',
                 'error', 'integral')


@lazy_njit(cache=True, error_model='numpy', inline='always')
def clip_voltage(u: float, u_max: float) -> tuple[float, float]:
    """``(v, saturated)``: ``u`` [V] clipped to ±``u_max``, and 1.0 if it was clipped else 0.0."""
    if u > u_max:
        return u_max, 1.0
    if u < -u_max:
        return -u_max, 1.0
    return u, 0.0


@lazy_njit(cache=True, error_model='numpy')
def law_step_kernel(g: np.ndarray, s: np.ndarray, theta_d: float, theta_d_dot: float,
                    theta: float, theta_dot: float, theta_m: float, theta_m_dot: float,
                    i_a: float, dt: float, out: np.ndarray) -> bool:  # pragma: no cover
    """One step of SPEC §2 (see the module docstring), in place.

    Parameters
    ----------
    g : ndarray, shape (7,)
        Gains in :data:`GAIN_FIELDS` order.
    s : ndarray, shape (4,)
        State in :data:`STATE_FIELDS` order; updated only when the step is finite.
    theta_d, theta_d_dot, theta, theta_dot, theta_m, theta_m_dot, i_a, dt : float
        As :meth:`VoltageLaw.step`.
    out : ndarray, shape (8,)
        Receives the outputs in :data:`OUTPUT_FIELDS` order (``saturated`` as 0.0 / 1.0).

    Returns
    -------
    bool
        False when an output is non-finite (``s`` is then unchanged).
    """
    kp, kd, ki, beta, kb_hat, u_max, r_hat = g[0], g[1], g[2], g[3], g[4], g[5], g[6]
    e = theta_d - theta
    e_dot = theta_d_dot - theta_dot
    integral = s[1] + dt * e
    theta_md = kd * e_dot + kp * e + ki * integral
    if s[3] == 0.0:
        theta_md_dot = 0.0
    else:
        theta_md_dot = (theta_md - s[2]) / dt
    v_prev = s[0]
    u = v_prev + kb_hat * (theta_md_dot - theta_m_dot + beta * (theta_md - theta_m))
    v, saturated = clip_voltage(u, u_max)
    vd_hat = v_prev - r_hat * i_a - kb_hat * theta_m_dot
    out[0] = v
    out[1] = u
    out[2] = saturated
    out[3] = vd_hat
    out[4] = theta_md
    out[5] = theta_md_dot
    out[6] = e
    out[7] = integral
    if not (math.isfinite(u) and math.isfinite(vd_hat) and math.isfinite(theta_md_dot)
            and math.isfinite(integral)):
        return False
    s[0] = v
    s[1] = integral
    s[2] = theta_md
    s[3] = 1.0
    return True


def voltage_failure(out: np.ndarray) -> str:
    """The message of a non-finite voltage-law step, from its output vector."""
    return (f'non-finite step (U = {out[1]}, v̂d = {out[3]}, θ̇md = {out[5]}); '
            'state unchanged')


class KernelLaw:
    """A per-joint law whose step is one Numba kernel of :func:`law_step_kernel`'s signature.

    Holds the gains (packed once per assignment), the state vector and the output vector;
    subclasses set :attr:`kernel` and :attr:`failure` (the message of a non-finite step).

    Parameters
    ----------
    params
        Gains and limits with a ``packed()`` row; may be replaced between steps via
        :attr:`params` (live tuning), which keeps the state.
    """

    kernel: Any = None
    failure: Any = None

    def __init__(self, params: Any) -> None:
        self.kernel = dispatcher(type(self).kernel)  # the compiled one, called directly
        self._state = np.zeros(len(STATE_FIELDS))
        self._out = np.zeros(len(OUTPUT_FIELDS))
        self.params = params

    @property
    def params(self) -> Any:
        """Gains and limits in use; assigning new ones keeps the state (live tuning)."""
        return self._params

    @params.setter
    def params(self, params: Any) -> None:
        self._params = params
        self._gains = params.packed()

    def reset(self) -> None:
        """Return to the state before step 0."""
        self._state[:] = 0.0

    def step(self, *, theta_d: float, theta_d_dot: float, theta: float, theta_dot: float,
             theta_m: float, theta_m_dot: float, i_a: float, dt: float) -> LawOutput:
        """Compute v_k from the measurements at t_k (keyword arguments only).

        Parameters
        ----------
        theta_d, theta_d_dot : float
            Desired joint angle [rad] and velocity [rad/s] at t_k.
        theta, theta_dot : float
            Measured joint angle [rad] and velocity [rad/s].
        theta_m, theta_m_dot : float
            Measured rotor angle [rad] and velocity [rad/s] (motor side of the gear).
        i_a : float
            Measured armature current [A].
        dt : float
            Time since the previous sample [s]: the nominal period ε in lockstep, the
            measured interval in free-running mode. Must be > 0.

        Returns
        -------
        LawOutput

        Raises
        ------
        NonFiniteOutputError
            If the inputs make any output non-finite; the state is then left unchanged, so
            the law keeps its last safe state.
        """
        if not dt > 0.0:
            raise ControllerParameterError(f'dt: must be > 0, got {dt}')
        o = self._out
        if not self.kernel(self._gains, self._state, theta_d, theta_d_dot, theta, theta_dot,
                           theta_m, theta_m_dot, i_a, dt, o):
            raise NonFiniteOutputError(self.failure(o))
        v, u, sat, vd_hat, theta_md, theta_md_dot, e, integral = o.tolist()
        return LawOutput(v=v, u_unclipped=u, saturated=bool(sat), vd_hat=vd_hat,
                         theta_md=theta_md, theta_md_dot=theta_md_dot, error=e,
                         integral=integral)


class VoltageLaw(KernelLaw):
    """Stateful discrete voltage law of one joint (SPEC §2).

    Parameters
    ----------
    params : VoltageLawParams
        Gains and limits; may be replaced between steps via :attr:`params` (live tuning),
        which keeps the state.

    Notes
    -----
    State: the previous applied voltage v_{k-1}, the integral S_{k-1} and θmd_{k-1}, held in
    one float64 vector (:data:`STATE_FIELDS`) that :func:`law_step_kernel` updates; Ia is
    used only for the v̂d estimate.
    """

    kernel = staticmethod(law_step_kernel)
    failure = staticmethod(voltage_failure)

    @property
    def v_prev(self) -> float:
        """v_{k-1}: the last applied voltage [V]."""
        return float(self._state[0])

    @property
    def integral(self) -> float:
        """S_{k-1} [rad s]."""
        return float(self._state[1])

    @property
    def theta_md_prev(self) -> float | None:
        """θmd_{k-1} [rad], None before the first step."""
        return float(self._state[2]) if self._state[3] else None
