"""Electro-mechanical model of the electrically driven flexible-joint arm (SPEC §1).

State ``x = [theta, theta_dot, theta_m, theta_m_dot, Ia]`` (each block n values, 5n total;
the paper's ordering (5)); units rad, rad/s, rad, rad/s, A.  Equations::

    D(theta) theta_dd + C theta_dot + g = K (r theta_m - theta)              (1)
    J theta_m_dd + B theta_m_dot + r K (r theta_m - theta) = km Ia           (2), (4)
    L Ia_dot = v - R Ia - kb theta_m_dot - phi                               (6)

with diagonal motor matrices stored as vectors.  The reference integrator is classical
fixed-step RK4 with :func:`substeps` equal substeps per control period, the voltage ``v`` and
the disturbance ``phi`` held constant over the period (zero-order hold).  One control period
runs inside a single Numba call (:class:`PlantKernel`); the kernels use no fastmath, so a given
(x, v, phi, eps) always gives the same bits.

Numba's on-disk cache (``cache=True``) keys each kernel on its own source file only: the
kernels here compile the Newton-Euler cores of :mod:`fjr_robot.dynamics` into themselves, so
after editing ``dynamics.py`` delete ``fjr_plant/__pycache__/model.*.nbi`` (or touch this file)
to avoid running a stale cached build.
"""

from __future__ import annotations

import math
from typing import Sequence
import weakref

import numpy as np
from numpy.typing import ArrayLike

from fjr_jit.jit import lazy_njit
from fjr_robot.dynamics import ARM_COLS, forward_dynamics_core, pack_arm
from fjr_robot.errors import PlantDivergedError, PlantParameterError
from fjr_robot.params import PlantParams

# Packed plant array: the ARM_COLS arm columns of fjr_robot.dynamics.pack_arm, then these.
_R, _L, _KB, _KM, _J, _B, _GR, _K = range(ARM_COLS, ARM_COLS + 8)
PLANT_COLS = ARM_COLS + 8


def substeps(eps: float, max_substep: float) -> int:
    """Number of equal RK4 substeps per control period.

    The smallest integer n with ``eps / n <= max_substep``, computed as
    ``ceil(eps / max_substep - 1e-9)`` so that 1 ms / 1e-4 s gives 10, not 11 (SPEC §1).

    Parameters
    ----------
    eps : float
        Control period [s], > 0.
    max_substep : float
        Largest allowed substep [s], > 0.

    Returns
    -------
    int
        Substep count, >= 1.

    Raises
    ------
    PlantParameterError
        If eps or max_substep is not a finite positive number.
    """
    eps = float(eps)
    max_substep = float(max_substep)
    if not (math.isfinite(eps) and eps > 0):
        raise PlantParameterError(f'control period eps must be finite and > 0, got {eps}')
    if not (math.isfinite(max_substep) and max_substep > 0):
        raise PlantParameterError(f'max_substep must be finite and > 0, got {max_substep}')
    return max(1, math.ceil(eps / max_substep - 1e-9))


def initial_state(n: int) -> np.ndarray:
    """SPEC §1 initial state: all zero (springs relaxed, arm at theta = 0, no current).

    Parameters
    ----------
    n : int
        Number of joints.

    Returns
    -------
    ndarray, shape (5n,)
    """
    if n < 1:
        raise PlantParameterError(f'number of joints must be >= 1, got {n}')
    return np.zeros(5 * int(n))


# --------------------------------------------------------------------------------------------
# Numba kernels
# --------------------------------------------------------------------------------------------


@lazy_njit(cache=True, error_model='numpy')
def workspace(
    n: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scratch arrays of one state-derivative evaluation (the kernels' "Data", as pinocchio's).

    ``(sin q, cos q, spring torque, Newton–Euler scratch (n, 6), inertia matrix (n, n),
    zeros (n,))``; the packed plant ``P`` is the constant "Model".
    """
    return (np.empty(n), np.empty(n), np.empty(n), np.empty((n, 6)), np.empty((n, n)), np.zeros(n))


@lazy_njit(cache=True, error_model='numpy')
def _derivative_core(
    P: np.ndarray,
    gz: float,
    x: np.ndarray,
    v: np.ndarray,
    phi: float,
    open_circuit: bool,
    work: tuple,
    xdot: np.ndarray,
) -> bool:
    n = P.shape[0]
    sq, cq, tau, ws, D, zeros = work
    for i in range(n):
        sq[i] = math.sin(x[i])
        cq[i] = math.cos(x[i])
        # transmitted (spring) torque K (r theta_m - theta)
        tau[i] = P[i, _K] * (P[i, _GR] * x[2 * n + i] - x[i])
    ok = forward_dynamics_core(P, gz, sq, cq, x[n : 2 * n], tau, ws, D, zeros, xdot[n : 2 * n])
    for i in range(n):
        xdot[i] = x[n + i]
        wm = x[3 * n + i]
        xdot[2 * n + i] = wm
        ia = x[4 * n + i]
        if open_circuit:
            xdot[3 * n + i] = (-P[i, _B] * wm - P[i, _GR] * tau[i]) / P[i, _J]
            xdot[4 * n + i] = 0.0
        else:
            xdot[3 * n + i] = (P[i, _KM] * ia - P[i, _B] * wm - P[i, _GR] * tau[i]) / P[i, _J]
            xdot[4 * n + i] = (v[i] - P[i, _R] * ia - P[i, _KB] * wm - phi) / P[i, _L]
    return ok


@lazy_njit(cache=True, error_model='numpy')
def derivative_kernel(
    P: np.ndarray,
    gz: float,
    x: np.ndarray,
    v: np.ndarray,
    phi: float,
    open_circuit: bool,
    xdot: np.ndarray,
) -> bool:
    """State derivative into ``xdot`` (shape (5n,)); False if D(theta) was not PD."""
    return _derivative_core(P, gz, x, v, phi, open_circuit, workspace(P.shape[0]), xdot)


@lazy_njit(cache=True, error_model='numpy')
def rk4_period_kernel(
    P: np.ndarray,
    gz: float,
    x0: np.ndarray,
    v: np.ndarray,
    phi: float,
    eps: float,
    nsub: int,
    open_circuit: bool,
    out: np.ndarray,
) -> bool:
    """Classical RK4 over one control period: nsub substeps of h = eps / nsub.

    ``out`` (shape (5n,)) receives the state at the end of the period; x0 is not modified.
    Returns False if the state became non-finite (or D not PD); out then holds the last state.
    """
    n = P.shape[0]
    m = x0.shape[0]
    h = eps / nsub
    h2 = 0.5 * h
    h6 = h / 6.0
    work = workspace(n)
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    xt = np.empty(m)
    for j in range(m):
        out[j] = x0[j]
    for _ in range(nsub):
        ok = _derivative_core(P, gz, out, v, phi, open_circuit, work, k1)
        for j in range(m):
            xt[j] = out[j] + h2 * k1[j]
        ok &= _derivative_core(P, gz, xt, v, phi, open_circuit, work, k2)
        for j in range(m):
            xt[j] = out[j] + h2 * k2[j]
        ok &= _derivative_core(P, gz, xt, v, phi, open_circuit, work, k3)
        for j in range(m):
            xt[j] = out[j] + h * k3[j]
        ok &= _derivative_core(P, gz, xt, v, phi, open_circuit, work, k4)
        finite = True
        for j in range(m):
            out[j] = out[j] + h6 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
            finite &= math.isfinite(out[j])
        if not (ok and finite):
            return False
    return True


@lazy_njit(cache=True, error_model='numpy')
def rk4_piecewise_kernel(
    P: np.ndarray,
    gz: float,
    x0: np.ndarray,
    v0: np.ndarray,
    sw_t: np.ndarray,
    sw_j: np.ndarray,
    sw_v: np.ndarray,
    phi: float,
    eps: float,
    max_substep: float,
    open_circuit: bool,
    out: np.ndarray,
    v_out: np.ndarray,
) -> bool:
    """One control period in pieces: voltages switch part-way through it.

    From ``x0`` with voltages ``v0``; at offset ``sw_t[i]`` [s] (sorted, clipped to
    [0, eps]) joint ``sw_j[i]`` switches to ``sw_v[i]``. Each piece of length h gets
    ``max(1, ceil(h / max_substep - 1e-9))`` RK4 substeps (as :func:`substeps`). ``out``
    receives the final state, ``v_out`` the final voltages. False if the state became
    non-finite.
    """
    m = x0.shape[0]
    for j in range(m):
        out[j] = x0[j]
    for j in range(v0.shape[0]):
        v_out[j] = v0[j]
    piece = np.empty(m)
    t = 0.0
    for i in range(sw_t.shape[0]):
        off = min(max(sw_t[i], 0.0), eps)
        if off > t:
            h = off - t
            for j in range(m):
                piece[j] = out[j]
            if not rk4_period_kernel(
                P,
                gz,
                piece,
                v_out,
                phi,
                h,
                max(1, math.ceil(h / max_substep - 1e-9)),
                open_circuit,
                out,
            ):
                return False
            t = off
        v_out[sw_j[i]] = sw_v[i]
    if eps > t:
        h = eps - t
        for j in range(m):
            piece[j] = out[j]
        return rk4_period_kernel(
            P,
            gz,
            piece,
            v_out,
            phi,
            h,
            max(1, math.ceil(h / max_substep - 1e-9)),
            open_circuit,
            out,
        )
    return True


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------


def pack_plant(params: PlantParams) -> np.ndarray:
    """Pack the arm and motor parameters into one array for the kernels.

    Parameters
    ----------
    params : PlantParams
        n-joint plant.

    Returns
    -------
    ndarray, shape (n, PLANT_COLS), C-contiguous float64
        Columns 0..ARM_COLS-1 as :func:`fjr_robot.dynamics.pack_arm`, then
        R [ohm], L [H], kb [V s/rad], km [N m/A], J [kg m^2], B [N m s/rad], r [-], k [N m/rad].
    """
    m = params.motor
    p = np.empty((params.n, PLANT_COLS))
    p[:, :ARM_COLS] = pack_arm(params.arm)
    for col, val in (
        (_R, m.R),
        (_L, m.L),
        (_KB, m.kb),
        (_KM, m.km),
        (_J, m.J),
        (_B, m.B),
        (_GR, m.r),
        (_K, m.k),
    ):
        p[:, col] = val
    return p


def _f64(a: ArrayLike, size: int, name: str) -> np.ndarray:
    if (
        type(a) is np.ndarray
        and a.dtype == np.float64
        and a.ndim == 1
        and a.shape[0] == size
        and a.flags.c_contiguous
        and a.flags.writeable
    ):
        return a
    out = np.array(a, dtype=np.float64).reshape(-1)
    if out.shape != (size,):
        raise PlantParameterError(f'{name}: expected shape ({size},), got {np.shape(a)}')
    return out


class PlantKernel:
    """Packed, ready-to-run plant: one control period per Numba call.

    Parameters
    ----------
    params : PlantParams
        The plant; packed once at construction.

    Attributes
    ----------
    params : PlantParams
    n : int
        Number of joints; the state has 5n entries.
    """

    def __init__(self, params: PlantParams) -> None:
        self.params = params
        self.n = params.n
        self._packed = pack_plant(params)  # private: never modified after packing
        self._gz = float(params.arm.gravity)
        self._nsub: dict[float, int] = {}

    @property
    def packed(self) -> np.ndarray:
        """The packed plant array (read-only view) the kernels take, see :func:`pack_plant`."""
        view = self._packed.view()
        view.flags.writeable = False
        return view

    @property
    def gravity(self) -> float:
        """Gravity along the base z axis the kernels take [m/s^2]."""
        return self._gz

    def substeps(self, eps: float) -> int:
        """RK4 substeps per control period eps [s] (see :func:`substeps`)."""
        ns = self._nsub.get(eps)
        if ns is None:
            ns = substeps(eps, self.params.max_substep)
            if len(self._nsub) >= 256:  # free-running callers pass a new eps every period
                self._nsub.clear()
            self._nsub[eps] = ns
        return ns

    def derivative(
        self, x: ArrayLike, v: ArrayLike, phi: float, open_circuit: bool = False
    ) -> np.ndarray:
        """State derivative, see :func:`state_derivative`."""
        n5 = 5 * self.n
        xdot = np.empty(n5)
        ok = derivative_kernel(
            self._packed,
            self._gz,
            _f64(x, n5, 'x'),
            _f64(v, self.n, 'v'),
            float(phi),
            bool(open_circuit),
            xdot,
        )
        if not ok:
            raise PlantDivergedError(
                'state derivative: inertia matrix not positive definite (non-finite state?)'
            )
        return xdot

    def step(
        self,
        x: ArrayLike,
        v: ArrayLike,
        phi: float,
        eps: float,
        open_circuit: bool = False,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Integrate one control period with classical RK4 (see :func:`step_period`).

        Parameters
        ----------
        x : array_like, shape (5n,)
            State at the start of the period.
        v : array_like, shape (n,)
            Armature voltages held over the period [V].
        phi : float
            Disturbance voltage held over the period, same on every motor [V].
        eps : float
            Control period [s], > 0.
        open_circuit : bool
            Motors electrically disconnected (Ia frozen, no motor torque).
        out : ndarray, shape (5n,), optional
            Float64 C-contiguous writeable buffer for the result; may be ``x`` itself
            (in-place step).

        Returns
        -------
        ndarray, shape (5n,)
            State at the end of the period.

        Raises
        ------
        PlantDivergedError
            If the state became non-finite.
        """
        n5 = 5 * self.n
        if out is None:
            out = np.empty(n5)
        elif not (
            type(out) is np.ndarray
            and out.dtype == np.float64
            and out.shape == (n5,)
            and out.flags.c_contiguous
            and out.flags.writeable
        ):
            raise PlantParameterError(f'out: expected a writeable float64 array of shape ({n5},)')
        ok = rk4_period_kernel(
            self._packed,
            self._gz,
            _f64(x, n5, 'x'),
            _f64(v, self.n, 'v'),
            float(phi),
            float(eps),
            self.substeps(eps),
            bool(open_circuit),
            out,
        )
        if not ok:
            raise PlantDivergedError('plant state became non-finite during an RK4 period')
        return out

    def step_piecewise(
        self,
        x: np.ndarray,
        v: np.ndarray,
        switches: Sequence[tuple[float, int, float]],
        phi: float,
        eps: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One period with voltages switching part-way (see :func:`rk4_piecewise_kernel`).

        Parameters
        ----------
        x : ndarray, shape (5n,)
        v : ndarray, shape (n,)
            Voltages [V] at the start of the period.
        switches : sequence of (offset [s], joint index, volts [V]), in time order
        phi, eps : float
            Disturbance [V] held over the period; period [s].

        Returns
        -------
        x_next : ndarray, shape (5n,)
        v_next : ndarray, shape (n,)
            The voltages in force at the end.
        """
        n5 = 5 * self.n
        sw_t = np.array([s[0] for s in switches], dtype=np.float64)
        sw_j = np.array([s[1] for s in switches], dtype=np.int64)
        sw_v = np.array([s[2] for s in switches], dtype=np.float64)
        if sw_j.size and (sw_j.min() < 0 or sw_j.max() >= self.n or not np.all(np.isfinite(sw_v))):
            raise PlantParameterError(f'switches: bad joint index or voltage in {switches}')
        out = np.empty(n5)
        v_out = np.empty(self.n)
        ok = rk4_piecewise_kernel(
            self._packed,
            self._gz,
            _f64(x, n5, 'x'),
            _f64(v, self.n, 'v'),
            sw_t,
            sw_j,
            sw_v,
            float(phi),
            float(eps),
            float(self.params.max_substep),
            False,
            out,
            v_out,
        )
        if not ok:
            raise PlantDivergedError('plant state became non-finite during an RK4 period')
        return out, v_out


_KERNELS: dict[int, tuple[weakref.ref, PlantKernel]] = {}


def plant_kernel(params: PlantParams) -> PlantKernel:
    """The cached :class:`PlantKernel` of ``params`` (packed once per params object)."""
    key = id(params)
    hit = _KERNELS.get(key)
    if hit is not None and hit[0]() is params:
        return hit[1]
    kern = PlantKernel(params)
    cache = _KERNELS  # bound now, for a callback at interpreter exit
    _KERNELS[key] = (weakref.ref(params, lambda _r: cache.pop(key, None)), kern)
    return kern


def state_derivative(
    params: PlantParams, x: ArrayLike, v: ArrayLike, phi: float, open_circuit: bool = False
) -> np.ndarray:
    """Right-hand side of the 5n-state model.

    Parameters
    ----------
    params : PlantParams
        n-joint plant.
    x : array_like, shape (5n,)
        State ``[theta, theta_dot, theta_m, theta_m_dot, Ia]`` [rad, rad/s, rad, rad/s, A].
    v : array_like, shape (n,)
        Armature voltages [V].
    phi : float
        Disturbance voltage, same on every motor [V].
    open_circuit : bool
        If True the motors are electrically disconnected: ``Ia_dot = 0`` and the motor
        torque ``km Ia`` is not applied (v and phi are then ignored).

    Returns
    -------
    ndarray, shape (5n,)
        ``dx/dt`` [rad/s, rad/s^2, rad/s, rad/s^2, A/s].
    """
    return plant_kernel(params).derivative(x, v, phi, open_circuit)


def step_period(
    params: PlantParams,
    x: ArrayLike,
    v: ArrayLike,
    phi: float,
    eps: float,
    open_circuit: bool = False,
) -> np.ndarray:
    """Advance the plant by one control period (classical RK4, zero-order-hold inputs).

    ``substeps(eps, params.max_substep)`` equal substeps ``h = eps / n_sub``; v and phi are
    held constant over the whole period.

    Parameters
    ----------
    params : PlantParams
        n-joint plant.
    x : array_like, shape (5n,)
        State at the start of the period.
    v : array_like, shape (n,)
        Armature voltages [V].
    phi : float
        Disturbance voltage [V].
    eps : float
        Control period [s], > 0.
    open_circuit : bool
        See :func:`state_derivative`.

    Returns and raises as :meth:`PlantKernel.step`.
    """
    return plant_kernel(params).step(x, v, phi, eps, open_circuit)


def transmitted_torque(params: PlantParams, x: ArrayLike) -> np.ndarray:
    """Torque the joint springs transmit to the links, ``K (r theta_m - theta)``.

    Parameters
    ----------
    params : PlantParams
        n-joint plant.
    x : array_like, shape (5n,)
        State.

    Returns
    -------
    ndarray, shape (n,)
        Spring torques [N m].
    """
    n = params.n
    xv = _f64(x, 5 * n, 'x')
    m = params.motor
    return m.k * (m.r * xv[2 * n : 3 * n] - xv[:n])
