"""The per-joint voltage control law of Fateh's paper, in the discrete form of SPEC §2.

One :class:`VoltageLaw` per joint (decentralised control): it sees only its own joint's
measurements. At step k, with measurements taken at t_k::

    e_k     = thd_k - th_k,   de_k = dthd_k - dth_k                      (18)
    S_k     = S_{k-1} + eps e_k,          S_{-1} = 0
    thmd_k  = kd de_k + kp e_k + ki S_k                                  (17)
    dthmd_k = (thmd_k - thmd_{k-1}) / eps,  dthmd_0 = 0
    U_k     = v_{k-1} + kb_hat (dthmd_k - dthm_k + beta (thmd_k - thm_k))   (16)
    v_k     = clip(U_k, -u_max, u_max)                                   (14), (15)

v_{k-1} is the previously *applied* (clipped) voltage, the paper's v(t - eps).

Opt-in hardware settings (:class:`VoltageLawParams`, docs/hardware_law.md; each 0 = off, and
all off is the paper's law operation for operation): a joint observer replaces th, dth by
estimates from the measured joint and rotor angles (:func:`observer_step`); a low-pass filter
replaces thmd and its difference by its output and exact derivative (:func:`md_filter_step`);
a known latency makes v_{k-1} the mean voltage the motor received (:func:`received_voltage`),
and a measured one (``received_voltage``) the voltage the loop reports for each step;
gap-aware stepping runs the observer and the filter through samples the law missed
(:func:`gap_substeps`); a low-pass filters the time-delay estimate v_{k-1} - kb_hat dthm_k.

The arithmetic is one Numba kernel, :func:`law_step_kernel` (no fastmath: IEEE double, in the
order written above); the controller node calls it through :class:`VoltageLaw`, and the
offline simulator's compiled loop calls it directly, so both run the very same code.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from fjr_controller.errors import ControllerParameterError, NonFiniteOutputError
from fjr_jit.jit import LazyKernel, dispatcher, lazy_njit
from fjr_msgs_py.controller_params_gen import ControllerNodeParams, ControllerNodeParamsHw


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
    """Gains and limits of one joint's voltage law, and its opt-in hardware settings.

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
    observer_bandwidth : float
        ω_o [rad/s] of the joint observer that estimates θ and θ̇ from the measured joint
        and rotor angles (:func:`observer_step`); 0 (default): θ and θ̇ as measured.
    spring_rate : float
        K̂/M̂ [1/s²]: the joint stiffness over the link inertia it moves, the observer's
        model of the link's acceleration; 0: no model (an α-β-γ tracker of θ).
    gear_ratio : float
        r̂ (θ ≈ r̂ θm) of the observer's model, > 0.
    md_filter_tau : float
        τ [s] of the low-pass filter whose output and exact derivative replace θmd and its
        backward difference (:func:`md_filter_step`); 0 (default): the paper's difference.
    md_filter_order : int
        1 or 2: first-order, or critically damped second-order (two poles at −1/τ).
    latency : float
        d [s], the known delay from a sample to its command taking effect, in [0, 2 dt);
        > 0: the law's v_{k−1} term is the mean voltage the motor actually received over
        the last interval (:func:`received_voltage`); 0 (default): v_{k−1}.
    gap_aware : bool
        True: an interval dt of n = round(dt / ``period``) >= 2 periods (samples the law
        did not get) is stepped by the observer and the θmd filter as n sub-steps of dt / n
        (:func:`gap_substeps`); False (default): one step over dt. Either way a regular
        interval (n = 1) is the same single step.
    period : float
        The nominal sample period ε [s] (``control_period_s``), > 0; used only by
        ``gap_aware``.
    tde_filter_tau : float
        τd [s] of a first-order low-pass on the law's time-delay estimate v_{k−1} − k̂b θ̇m_k
        (exact for the interval dt: α = e^(−dt/τd)); the law is then U = that filtered
        estimate + k̂b (θ̇md + β (θmd − θm)). 0 (default): unfiltered, the paper's
        U = v_{k−1} + k̂b (θ̇md − θ̇m + β (θmd − θm)).
    received_voltage : str
        ``'held'`` or ``'mean'``: when the loop reports what the motor received
        (``v_received`` of :meth:`KernelLaw.step`, from the hardware's
        :class:`~fjr_hardware.interface.AppliedVoltage` by
        :class:`~fjr_hardware.received.ReceivedVoltage`: the voltage in force at the
        sample, or the mean over the interval), the law's v_{k−1} term is that report; a
        step without one uses ``latency`` (0: v_{k−1}). ``'paper'`` (default): no report is
        used.
    """

    kp: float
    kd: float
    ki: float
    beta: float
    kb_hat: float
    u_max: float
    r_hat: float = ControllerNodeParams.r_hat_ohm
    observer_bandwidth: float = ControllerNodeParamsHw.observer_bandwidth_rad_per_s
    spring_rate: float = ControllerNodeParamsHw.observer_spring_rate_per_s2
    gear_ratio: float = ControllerNodeParamsHw.observer_gear_ratio
    md_filter_tau: float = ControllerNodeParamsHw.md_filter_s
    md_filter_order: int = ControllerNodeParamsHw.md_filter_order
    latency: float = ControllerNodeParamsHw.latency_s
    gap_aware: bool = ControllerNodeParamsHw.gap_aware
    period: float = ControllerNodeParams.control_period_s
    tde_filter_tau: float = ControllerNodeParamsHw.tde_filter_s
    received_voltage: str = ControllerNodeParamsHw.received_voltage

    def __post_init__(self) -> None:
        if not isinstance(self.gap_aware, bool):
            raise ControllerParameterError(
                f'gap_aware: expected true or false, got {self.gap_aware!r}'
            )
        if self.received_voltage not in RECEIVED_MODES:
            raise ControllerParameterError(
                f'received_voltage: must be one of {", ".join(RECEIVED_MODES)}, got '
                f'{self.received_voltage!r}'
            )
        for name in GAIN_FIELDS:
            if name not in ('gap_aware', 'received_voltage'):
                object.__setattr__(self, name, finite_number(name, getattr(self, name)))
        for name in ('kp', 'beta', 'kb_hat', 'u_max', 'period'):
            if getattr(self, name) <= 0.0:
                raise ControllerParameterError(f'{name}: must be > 0, got {getattr(self, name)}')
        for name in (
            'kd',
            'ki',
            'r_hat',
            'observer_bandwidth',
            'spring_rate',
            'gear_ratio',
            'md_filter_tau',
            'latency',
            'tde_filter_tau',
        ):
            if getattr(self, name) < 0.0:
                raise ControllerParameterError(f'{name}: must be >= 0, got {getattr(self, name)}')
        if self.md_filter_order not in (1.0, 2.0):
            raise ControllerParameterError(
                f'md_filter_order: must be 1 or 2, got {self.md_filter_order}'
            )
        object.__setattr__(self, 'md_filter_order', int(self.md_filter_order))

    @property
    def paper(self) -> bool:
        """True when every hardware setting is off: the step is the paper's law exactly."""
        return not (
            self.observer_bandwidth or self.md_filter_tau or self.latency or self.tde_filter_tau
        )

    def packed(self) -> np.ndarray:
        """The gains as a float64 row in :data:`GAIN_FIELDS` order (for the kernels)."""
        return np.array(
            [
                float(RECEIVED_MODES.index(self.received_voltage))
                if f == 'received_voltage'
                else float(getattr(self, f))
                for f in GAIN_FIELDS
            ],
            dtype=np.float64,
        )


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


#: ``received_voltage`` settings, packed as their index (0: paper, the law's own v_{k-1}).
RECEIVED_MODES = ('paper', 'held', 'mean')
#: Columns of a packed gain row (:meth:`VoltageLawParams.packed`).
GAIN_FIELDS = (
    'kp',
    'kd',
    'ki',
    'beta',
    'kb_hat',
    'u_max',
    'r_hat',
    'observer_bandwidth',
    'spring_rate',
    'gear_ratio',
    'md_filter_tau',
    'md_filter_order',
    'latency',
    'gap_aware',
    'period',
    'tde_filter_tau',
    'received_voltage',
)
#: Entries of the law's state vector: v_{k-1} [V], S_{k-1} [rad s], θmd_{k-1} [rad], 1.0
#: once θmd_{k-1} exists (after the first step), else 0.0; then the hardware settings'
#: state: the tracker's θ̂ [rad] and θ̂̇ [rad/s], the θmd filter's output [rad] and its
#: derivative [rad/s], v_{k-2} and v_{k-3} [V], the previous interval dt_{k-1} [s], the
#: observer's acceleration b̂ [rad/s²], the measured rotor and joint angles θm_{k-1},
#: θ_{k-1} of the previous sample [rad] and the filtered time-delay estimate [V]; then the
#: loop's report for this step (:meth:`KernelLaw.step`'s ``v_received``): the mean voltage
#: [V] the motor received over the interval, and 1.0 when there is one, else 0.0.
STATE_FIELDS = (
    'v_prev',
    'integral',
    'theta_md_prev',
    'has_prev',
    'theta_hat',
    'theta_hat_dot',
    'md_filtered',
    'md_filtered_dot',
    'v_prev2',
    'v_prev3',
    'dt_prev',
    'accel_bias',
    'theta_m_prev',
    'theta_prev',
    'tde_filtered',
    'v_received',
    'has_received',
)
#: Index of ``v_received`` in the state (``has_received`` follows).
RECEIVED = STATE_FIELDS.index('v_received')
#: Entries of the output vector of :func:`law_step_kernel`, as the :class:`LawOutput` fields.
OUTPUT_FIELDS = (
    'v',
    'u_unclipped',
    'saturated',
    'vd_hat',
    'theta_md',
    'theta_md_dot',
    'error',
    'integral',
)


@lazy_njit(cache=True, error_model='numpy', inline='always')
def clip_voltage(u: float, u_max: float) -> tuple[float, float]:
    """``(v, saturated)``: ``u`` [V] clipped to ±``u_max``, and 1.0 if it was clipped else 0.0."""
    if u > u_max:
        return u_max, 1.0
    if u < -u_max:
        return -u_max, 1.0
    return u, 0.0


@lazy_njit(cache=True, error_model='numpy', inline='always')
def observer_gains(w: float, dt: float) -> tuple[float, float, float]:
    """``(l1, l2, l3)`` of the 3-state joint observer with all poles at z = exp(−ω dt).

    States θ̂, θ̂̇ and an acceleration b̂ (what the spring model does not explain: gravity,
    coupling, model error); scaled by dt the error dynamics are (I − l cᵀ) Ã with
    Ã = [[1, 1, ½], [0, 1, 1], [0, 0, 1]], whose characteristic polynomial is (z − p)³ for
    l1 = 1 − p³, l2 = 1.5 (1 − p)² (1 + p), l3 = (1 − p)³ (bandwidth parameterisation, Gao
    2003; with no model input this is the α-β-γ tracker, Kalata 1984). Unscaled, the
    corrections are l1 r, (l2 / dt) r and (l3 / dt²) r for the innovation r.
    """
    p = math.exp(-w * dt)
    q = 1.0 - p
    return 1.0 - p * p * p, 1.5 * q * q * (1.0 + p), q * q * q


@lazy_njit(cache=True, error_model='numpy', inline='always')
def observer_step(
    th: float,
    th_dot: float,
    bias: float,
    theta: float,
    theta_m: float,
    w: float,
    spring_rate: float,
    gear: float,
    dt: float,
) -> tuple[float, float, float]:
    """One predict-correct step of the joint observer: the new θ̂, θ̂̇, b̂.

    The model: θ̈ = a + b with a = (K̂/M̂)(r̂ θm − θ̂) the spring's acceleration of the link
    (``spring_rate`` = K̂/M̂ [1/s²], ``gear`` = r̂; 0: no model) and b a constant;
    ``theta`` is the measured joint angle, ``theta_m`` the measured rotor angle.
    """
    a = spring_rate * (gear * theta_m - th) + bias
    pred = th + dt * th_dot + 0.5 * dt * dt * a
    pred_dot = th_dot + dt * a
    l1, l2, l3 = observer_gains(w, dt)
    r = theta - pred
    return pred + l1 * r, pred_dot + l2 / dt * r, bias + l3 / (dt * dt) * r


@lazy_njit(cache=True, error_model='numpy', inline='always')
def md_filter_step(
    y: float, yd: float, u: float, tau: float, order: float, dt: float
) -> tuple[float, float]:
    """One exact (zero-order-hold) step of the θmd low-pass: the new output and derivative.

    ``u`` is held over the interval ``dt`` [s]. Order 1: ẏ = (u − y)/τ, so
    y = u + e^(−dt/τ)(y − u) and ẏ = (u − y)/τ. Order 2, two poles at −ω = −1/τ:
    the deviation (y − u, ẏ) is multiplied by e^(−ω dt) [[1 + ω dt, dt], [−ω² dt, 1 − ω dt]]
    (the step response is 1 − (1 + t/τ) e^(−t/τ)).
    """
    if order == 1.0:
        yn = u + math.exp(-dt / tau) * (y - u)
        return yn, (u - yn) / tau
    w = 1.0 / tau
    a = math.exp(-w * dt)
    z0, z1 = y - u, yd
    return (u + a * ((1.0 + w * dt) * z0 + dt * z1), a * (-w * w * dt * z0 + (1.0 - w * dt) * z1))


#: The most sub-steps :func:`gap_substeps` makes of one interval (a longer one is cut into
#: this many longer sub-steps).
MAX_SUBSTEPS = 1000


@lazy_njit(cache=True, error_model='numpy', inline='always')
def gap_substeps(dt: float, period: float) -> int:
    """n: how many sample periods ``period`` [s] the interval ``dt`` [s] spans, in [1, 1000].

    round(dt / period), at least 1 and at most :data:`MAX_SUBSTEPS`: 1 for a regular or a
    jittered interval, n >= 2 when n − 1 samples were missed (real time: the loop was late,
    or a sample was lost). The law's observer and θmd filter then take n sub-steps of dt / n
    through the missed samples' instants (:func:`law_step_kernel`).
    """
    n = int(dt / period + 0.5)
    return 1 if n < 1 else (MAX_SUBSTEPS if n > MAX_SUBSTEPS else n)


@lazy_njit(cache=True, error_model='numpy', inline='always')
def received_voltage(
    v1: float, v2: float, v3: float, d: float, dt: float, dt_prev: float
) -> float:
    """The mean voltage [V] the motor received over the last interval (t_{k−1}, t_k].

    Command v_j (computed at t_j) takes effect at t_j + d: in the interval, of length
    ``dt``, the motor had v3 = v_{k−3} until t_{k−2} + d, then v2 = v_{k−2} until
    t_{k−1} + d, then v1 = v_{k−1}. Exact for 0 <= d < dt + dt_prev (and v_{k−4} = v3).
    """
    t1 = d  # v1 takes effect, measured from t_{k−1}
    t2 = d - dt_prev  # v2 took effect
    len1 = min(max(dt - t1, 0.0), dt)
    len3 = min(max(t2, 0.0), dt)
    return (len1 * v1 + (dt - len1 - len3) * v2 + len3 * v3) / dt


@lazy_njit(cache=True, error_model='numpy')
def law_step_kernel(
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
    """One step of SPEC §2 (see the module docstring), in place.

    With the hardware settings of ``g`` (each 0: off) the step differs in four places
    only: θ, θ̇ are the joint observer's estimates; θmd and θ̇md are the low-pass filter's
    output and derivative; v_{k−1} is the voltage the motor received (``received_voltage``
    and a report in ``s``: the reported voltage; else :func:`received_voltage`);
    the time-delay estimate v_{k−1} − k̂b θ̇m_k is low-pass filtered (``tde_filter_tau``).
    With all four off the arithmetic is the paper's, operation for operation.

    Gap-aware (``gap_aware`` on and dt spanning n = :func:`gap_substeps` >= 2 periods, i.e.
    n − 1 samples missed): the observer and the θmd filter take n sub-steps of dt / n, fed at
    the n − 1 missed instants with the measured θ, θm and the θmd of the two samples
    interpolated linearly (a first-order hold of the measurements), then with this sample's;
    the integral, the paper's difference and v_{k−1} (the voltage the motor held over the
    whole gap) use dt itself. n = 1: the single step above, bit for bit.

    Parameters
    ----------
    g : ndarray, shape (17,)
        Gains in :data:`GAIN_FIELDS` order.
    s : ndarray, shape (17,)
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
    w_obs, spring_rate, gear, tau, order, delay = g[7], g[8], g[9], g[10], g[11], g[12]
    first = s[3] == 0.0
    n = gap_substeps(dt, g[14]) if g[13] != 0.0 and not first else 1
    h = dt / n if n > 1 else dt
    th, th_dot, bias = theta, theta_dot, 0.0
    if w_obs > 0.0 and not first:
        th, th_dot, bias = s[4], s[5], s[11]
        for i in range(1, n):  # the missed samples, as if the angles had moved linearly
            f = i / n
            th, th_dot, bias = observer_step(
                th,
                th_dot,
                bias,
                s[13] + f * (theta - s[13]),
                s[12] + f * (theta_m - s[12]),
                w_obs,
                spring_rate,
                gear,
                h,
            )
        th, th_dot, bias = observer_step(
            th, th_dot, bias, theta, theta_m, w_obs, spring_rate, gear, h
        )
    e = theta_d - th
    e_dot = theta_d_dot - th_dot
    integral = s[1] + dt * e
    theta_md = kd * e_dot + kp * e + ki * integral
    md, md_dot = theta_md, 0.0
    if tau > 0.0:
        if not first:
            md, md_dot = s[6], s[7]
            for i in range(1, n):  # θmd at the missed samples: linear in between
                md, md_dot = md_filter_step(
                    md, md_dot, s[2] + i / n * (theta_md - s[2]), tau, order, h
                )
            md, md_dot = md_filter_step(md, md_dot, theta_md, tau, order, h)
    elif not first:
        md_dot = (theta_md - s[2]) / dt
    v_prev = s[0]
    if g[16] != 0.0 and s[16] != 0.0:  # what the motor received, as the loop reports it
        v_prev = s[15]
    elif delay > 0.0:
        v_prev = received_voltage(s[0], s[8], s[9], delay, dt, s[10])
    tde = 0.0
    if g[15] > 0.0:  # the time-delay estimate, low-pass filtered (exact for a held input)
        tde = v_prev - kb_hat * theta_m_dot
        if not first:
            tde = tde + math.exp(-dt / g[15]) * (s[14] - tde)
        u = tde + kb_hat * (md_dot + beta * (md - theta_m))
    else:
        u = v_prev + kb_hat * (md_dot - theta_m_dot + beta * (md - theta_m))
    v, saturated = clip_voltage(u, u_max)
    vd_hat = v_prev - r_hat * i_a - kb_hat * theta_m_dot
    out[0] = v
    out[1] = u
    out[2] = saturated
    out[3] = vd_hat
    out[4] = md
    out[5] = md_dot
    out[6] = e
    out[7] = integral
    if not (
        math.isfinite(u)
        and math.isfinite(vd_hat)
        and math.isfinite(md_dot)
        and math.isfinite(integral)
        and math.isfinite(md)
        and math.isfinite(th_dot)
    ):
        return False
    s[9], s[8], s[0], s[1], s[2], s[3] = s[8], s[0], v, integral, theta_md, 1.0
    s[4], s[5], s[6], s[7], s[10], s[11], s[12] = th, th_dot, md, md_dot, dt, bias, theta_m
    s[13], s[14] = theta, tde
    return True


def voltage_failure(out: np.ndarray) -> str:
    """The message of a non-finite voltage-law step, from its output vector."""
    return f'non-finite step (U = {out[1]}, v̂d = {out[3]}, θ̇md = {out[5]}); state unchanged'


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
        # The compiled kernel is loaded on the first step (or by :meth:`load`): a run that
        # never steps the law in Python (the manager's compiled blocks) imports no Numba.
        self.kernel = type(self).kernel
        self._state = np.zeros(len(STATE_FIELDS))
        self._out = np.zeros(len(OUTPUT_FIELDS))
        self.params = params

    def load(self) -> None:
        """Load (or compile) the law's kernel now, not in its first step.

        Where the first step is on a deadline (real time); idempotent. The dispatcher alone
        loads no machine code: that happens at its first call for a signature (measured:
        the manager's first step took 253 ms for its three hosted controllers, 257 periods
        missed). So it is called once here, with the step's argument types, on scratch
        copies of the gains, state and output: the law's own state is untouched.
        """
        self.kernel = dispatcher(self.kernel)  # the compiled one, called directly
        self.kernel(self._gains.copy(), self._state.copy(), *([0.0] * 7), 1e-3, self._out.copy())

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

    @property
    def state(self) -> np.ndarray:
        """The state vector (the kernel's, :data:`STATE_FIELDS` in order; a copy)."""
        return self._state.copy()

    @property
    def packed_gains(self) -> np.ndarray:
        """The gains as the kernel takes them (``params.packed()``; a copy)."""
        return self._gains.copy()

    def resume(self, state: np.ndarray, output: np.ndarray) -> None:
        """Go on from ``state`` with ``output`` (:data:`OUTPUT_FIELDS`) as the last step's.

        What the compiled loop leaves after it ran this law's steps
        (:class:`fjr_bringup.manager_blocks.CompiledBlocks`); ``state`` may be longer than
        the state vector (the loop's rows are :data:`~fjr_controller.baselines.STATE_WIDTH`).
        """
        self._state[:] = state[: self._state.size]
        self._out[:] = output

    def step(
        self,
        *,
        theta_d: float,
        theta_d_dot: float,
        theta: float,
        theta_dot: float,
        theta_m: float,
        theta_m_dot: float,
        i_a: float,
        dt: float,
        v_received: float | None = None,
    ) -> LawOutput:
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
        v_received : float or None
            What the motor received [V] (the voltage in force at the sample, or the mean
            over the interval), when the loop knows it
            (:class:`fjr_hardware.received.ReceivedVoltage`); used by a law with
            ``received_voltage`` on only.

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
        if v_received is None:
            self._state[RECEIVED + 1] = 0.0
        else:
            self._state[RECEIVED], self._state[RECEIVED + 1] = v_received, 1.0
        if isinstance(self.kernel, LazyKernel):
            self.load()
        if not self.kernel(
            self._gains,
            self._state,
            theta_d,
            theta_d_dot,
            theta,
            theta_dot,
            theta_m,
            theta_m_dot,
            i_a,
            dt,
            o,
        ):
            raise NonFiniteOutputError(self.failure(o))
        v, u, sat, vd_hat, theta_md, theta_md_dot, e, integral = o.tolist()
        return LawOutput(
            v=v,
            u_unclipped=u,
            saturated=bool(sat),
            vd_hat=vd_hat,
            theta_md=theta_md,
            theta_md_dot=theta_md_dot,
            error=e,
            integral=integral,
        )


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
