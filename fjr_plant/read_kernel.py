"""The real-time read's periods in one Numba call (ROS-free).

:func:`events_kernel` integrates the periods since the last read, each with the commands that
switched part-way through it, and does per period what
:func:`fjr_plant.piecewise.integrate_events` (with no ``before_period`` hook, the sensors
sampling after each period and an :class:`~fjr_plant.piecewise.AppliedRecord`) does through
:meth:`fjr_plant.core.PlantCore.advance`: the disturbance φ_k, the same RK4 kernels
(:func:`fjr_plant.model.rk4_period_kernel` for a period without a switch,
:func:`~fjr_plant.model.rk4_piecewise_kernel` with them), the divergence bounds, the applied
record and :func:`fjr_robot.sensor.measure_kernel`, with the same floating-point operations in
the same order, so the results are the same bits (test/test_read_kernel.py). It stops before a
period whose input or result the Python path would refuse, leaving the state at the last good
step; the caller (:meth:`fjr_plant.core.PlantCore.advance_events`) then lets the Python path
run that period and raise its exact error.
"""

from __future__ import annotations

import math

import numpy as np

from fjr_jit.jit import lazy_njit
from fjr_plant.model import rk4_period_kernel, rk4_piecewise_kernel
from fjr_robot.sensor import measure_kernel


@lazy_njit(cache=True, error_model='numpy')
def events_kernel(
    P: np.ndarray,
    gz: float,
    x: np.ndarray,
    v: np.ndarray,
    events: np.ndarray,
    k0: int,
    k_due: int,
    eps: float,
    max_substep: float,
    nsub: int,
    bounds: np.ndarray,
    dist: np.ndarray,
    sensor: np.ndarray,
    prev_meas: np.ndarray,
    meas: np.ndarray,
    applied: np.ndarray,
) -> tuple[int, int]:  # pragma: no cover - numba
    """Integrate from step ``k0`` up to ``k_due``; (periods done, events used).

    Parameters
    ----------
    P, gz
        The packed plant and gravity [m/s^2] (:class:`fjr_plant.model.PlantKernel`).
    x : ndarray, shape (5n,)
        The state at ``k0``; updated in place to the state after the last good period.
    v : ndarray, shape (n,)
        The voltages [V] in force at ``k0``; updated in place to those in force after the
        last good period.
    events : ndarray, shape (m, 3)
        Rows (time [s] since t_0, joint index, volts [V]) in time order; a period takes the
        rows before its end.
    k0, k_due : int
        The current step and the step to integrate to.
    eps, max_substep : float
        Control period and largest RK4 substep [s]; ``nsub`` the substeps of a whole period.
    bounds : ndarray, shape (5n,)
        The divergence bounds per state entry.
    dist : ndarray, shape (3,)
        The disturbance's amplitude [V], period [s] and on-time [s].
    sensor : ndarray
        :meth:`fjr_robot.params.SensorParams.packed`, or an empty array for ideal sensors
        (then ``prev_meas`` and ``meas`` are untouched).
    prev_meas, meas : ndarray, shapes (2n,), (5n,)
        The sensor model's memory and measurement (:meth:`PlantCore.measured`), in place.
    applied : ndarray, shape (3, n)
        The applied record (∫ v dt [V s], volts [V], since [s]), in place; or shape (0, n)
        for none.

    Returns
    -------
    (int, int)
        The periods integrated and the event rows they took; fewer periods than
        ``k_due - k0`` when the next one has a non-finite voltage, a bad switch, or
        diverges (non-finite, or beyond ``bounds``).
    """
    m = x.shape[0]
    n = v.shape[0]
    xn = np.empty(m)
    vn = np.empty(n)
    at = np.empty(n)
    amp, d_period, on_time = dist[0], dist[1], dist[2]
    used = 0
    for p in range(k0, k_due):
        for j in range(n):
            if not math.isfinite(v[j]):
                return p - k0, used
        base = p * eps
        end = (p + 1) * eps
        first = used
        last = used
        while last < events.shape[0] and events[last, 0] < end:
            j = int(events[last, 1])
            if j < 0 or j >= n or not math.isfinite(events[last, 2]):
                return p - k0, used
            last += 1
        # math.fmod as disturbance_at_step: exact (IEEE remainder), as is np.fmod
        phi = amp if np.fmod(p * eps + 0.5 * eps, d_period) < on_time else 0.0
        if last == first:
            ok = rk4_period_kernel(P, gz, x, v, phi, eps, nsub, False, xn)
            for j in range(n):
                vn[j] = v[j]
        else:
            k = last - first
            sw_t = np.empty(k)
            sw_j = np.empty(k, dtype=np.int64)
            sw_v = np.empty(k)
            for i in range(k):
                sw_t[i] = events[first + i, 0] - base
                sw_j[i] = int(events[first + i, 1])
                sw_v[i] = events[first + i, 2]
            ok = rk4_piecewise_kernel(
                P, gz, x, v, sw_t, sw_j, sw_v, phi, eps, max_substep, False, xn, vn
            )
        if not ok:
            return p - k0, used
        for i in range(m):
            if not math.isfinite(xn[i]) or abs(xn[i]) > bounds[i]:
                return p - k0, used
        used = last
        for i in range(m):
            x[i] = xn[i]
        for j in range(n):
            v[j] = vn[j]
        if applied.shape[0]:  # AppliedRecord.period, operation for operation
            for j in range(n):
                at[j] = 0.0
            for i in range(first, last):
                off = events[i, 0] - base
                if 0.0 > off:  # min(max(off, 0.0), eps) as Python evaluates it
                    off = 0.0
                if eps < off:
                    off = eps
                j = int(events[i, 1])
                applied[0, j] += applied[1, j] * (off - at[j])
                at[j] = off
                applied[1, j] = events[i, 2]
                applied[2, j] = base + off
            for j in range(n):
                applied[0, j] += applied[1, j] * (eps - at[j])
        if sensor.shape[0]:
            measure_kernel(x, prev_meas, sensor, p + 1, eps, meas)
    return k_due - k0, used
