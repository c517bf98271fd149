"""The per-joint voltage control law of Fateh's paper, in the discrete form of SPEC §2.

One :class:`VoltageLaw` per joint (decentralised control): it sees only its own joint's
measurements. At step k, with measurements taken at t_k::

    e_k     = thd_k - th_k,   de_k = dthd_k - dth_k                      (18)
    S_k     = S_{k-1} + eps e_k,          S_{-1} = 0
    thmd_k  = kd de_k + kp e_k + ki S_k                                  (17)
    dthmd_k = (thmd_k - thmd_{k-1}) / eps,  dthmd_0 = 0
    U_k     = v_{k-1} + kb_hat (dthmd_k - dthm_k + beta (thmd_k - thm_k))   (16)
    v_k     = clip(U_k, -u_max, u_max)                                   (14), (15)

v_{k-1} is the previously *applied* (clipped) voltage, the paper's v(t - eps). The class is
pure Python on floats, so the offline simulator and the controller node run the very same
arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from fjr_controller.errors import ControllerParameterError, NonFiniteOutputError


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
    r_hat: float = 0.0

    def __post_init__(self) -> None:
        for name in ('kp', 'kd', 'ki', 'beta', 'kb_hat', 'u_max', 'r_hat'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ControllerParameterError(f'{name}: expected a number, got {value!r}')
            if not math.isfinite(value):
                raise ControllerParameterError(f'{name}: must be finite, got {value}')
            object.__setattr__(self, name, float(value))
        for name in ('kp', 'beta', 'kb_hat', 'u_max'):
            if getattr(self, name) <= 0.0:
                raise ControllerParameterError(
                    f'{name}: must be > 0, got {getattr(self, name)}')
        for name in ('kd', 'ki', 'r_hat'):
            if getattr(self, name) < 0.0:
                raise ControllerParameterError(
                    f'{name}: must be >= 0, got {getattr(self, name)}')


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


class VoltageLaw:
    """Stateful discrete voltage law of one joint (SPEC §2).

    Parameters
    ----------
    params : VoltageLawParams
        Gains and limits; may be replaced between steps via :attr:`params` (live tuning),
        which keeps the state.

    Notes
    -----
    State: the previous applied voltage v_{k-1}, the integral S_{k-1} and θmd_{k-1}.
    """

    def __init__(self, params: VoltageLawParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Return to the state before step 0 (v_{-1} = 0, S_{-1} = 0, no θmd_{-1})."""
        self.v_prev = 0.0
        self.integral = 0.0
        self.theta_md_prev: float | None = None

    def step(self, theta_d: float, theta_d_dot: float, theta: float, theta_dot: float,
             theta_m: float, theta_m_dot: float, i_a: float, dt: float) -> LawOutput:
        """Compute v_k from the measurements at t_k.

        Parameters
        ----------
        theta_d, theta_d_dot : float
            Desired joint angle [rad] and velocity [rad/s] at t_k.
        theta, theta_dot : float
            Measured joint angle [rad] and velocity [rad/s].
        theta_m, theta_m_dot : float
            Measured rotor angle [rad] and velocity [rad/s] (motor side of the gear).
        i_a : float
            Measured armature current [A] (used only for v̂d).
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
        p = self.params
        e = theta_d - theta
        e_dot = theta_d_dot - theta_dot
        integral = self.integral + dt * e
        theta_md = p.kd * e_dot + p.kp * e + p.ki * integral
        if self.theta_md_prev is None:
            theta_md_dot = 0.0
        else:
            theta_md_dot = (theta_md - self.theta_md_prev) / dt
        v_prev = self.v_prev
        u = v_prev + p.kb_hat * (theta_md_dot - theta_m_dot + p.beta * (theta_md - theta_m))
        if u > p.u_max:
            v, saturated = p.u_max, True
        elif u < -p.u_max:
            v, saturated = -p.u_max, True
        else:
            v, saturated = u, False
        vd_hat = v_prev - p.r_hat * i_a - p.kb_hat * theta_m_dot
        if not (math.isfinite(u) and math.isfinite(vd_hat) and math.isfinite(theta_md_dot)
                and math.isfinite(integral)):
            raise NonFiniteOutputError(
                f'non-finite step (U = {u}, v̂d = {vd_hat}, θ̇md = {theta_md_dot}); '
                'state unchanged')
        self.v_prev = v
        self.integral = integral
        self.theta_md_prev = theta_md
        return LawOutput(v=v, u_unclipped=u, saturated=saturated, vd_hat=vd_hat,
                         theta_md=theta_md, theta_md_dot=theta_md_dot, error=e,
                         integral=integral)
