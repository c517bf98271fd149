"""The real-time read's periods in one Numba call (ROS-free; :meth:`PlantCore.advance_events`).

Per period what :func:`fjr_plant.piecewise.integrate_events` does (no ``before_period``, the
sensors sampling after each period, an :class:`~fjr_plant.piecewise.AppliedRecord`) through
:meth:`fjr_plant.core.PlantCore.advance` -- φ_k, the same RK4 kernels, the bounds, the record,
:func:`fjr_robot.sensor.measure_kernel` -- with the same floating-point operations in the
same order: the same bits (test/test_read_kernel.py).
"""

from __future__ import annotations

import math

import numpy as np

from fjr_jit.jit import lazy_njit
from fjr_plant.model import rk4_period_kernel, rk4_piecewise_kernel
from fjr_robot.sensor import measure_kernel


@lazy_njit(cache=True, error_model='numpy')
def events_kernel(
    x: np.ndarray,
    v: np.ndarray,
    events: np.ndarray,
    k0: int,
    k_due: int,
    memory: tuple[np.ndarray, np.ndarray, np.ndarray],
    model: tuple[np.ndarray, float, float, float, int, np.ndarray, np.ndarray, np.ndarray],
) -> tuple[int, int]:  # pragma: no cover - numba
    """Integrate from step ``k0`` to ``k_due``: (periods integrated, event rows they took).

    ``x`` (5n) and ``v`` (n) [V], the state and voltages at ``k0``, become those after the
    last good period; ``events`` (m, 3): rows (time [s] since t_0, joint, volts [V]) in time
    order. ``memory``: the sensors' previous angles (2n) and measurement (5n), the record
    (3, n; or (0, n): none), updated in place. ``model``: the packed plant, gravity
    [m/s^2], ε and the substep bound [s], a whole period's substeps, the bounds (5n), the
    disturbance (amplitude [V], period, on-time [s]) and the packed sensors (empty: ideal).
    Stops before a period with a non-finite voltage, a bad switch, or that diverges.
    """
    prev_meas, meas, applied = memory
    P, gz, eps, max_substep, nsub, bounds, dist, sensor = model
    m, n = x.shape[0], v.shape[0]
    xn, vn, at = np.empty(m), np.empty(n), np.empty(n)
    used = 0
    for p in range(k0, k_due):
        base, end, last = p * eps, (p + 1) * eps, used
        ok = True
        for j in range(n):
            ok &= math.isfinite(v[j])
        while last < events.shape[0] and events[last, 0] < end:
            j = int(events[last, 1])
            ok &= 0 <= j < n and math.isfinite(events[last, 2])
            last += 1
        if not ok:
            return p - k0, used
        # math.fmod as disturbance_at_step: exact (IEEE remainder), as is np.fmod
        phi = dist[0] if np.fmod(p * eps + 0.5 * eps, dist[1]) < dist[2] else 0.0
        if last == used:
            ok = rk4_period_kernel(P, gz, x, v, phi, eps, nsub, False, xn)
            vn[:] = v
        else:
            sw_t = events[used:last, 0] - base
            sw_j = events[used:last, 1].astype(np.int64)
            sw_v = events[used:last, 2].copy()
            ok = rk4_piecewise_kernel(
                P, gz, x, v, sw_t, sw_j, sw_v, phi, eps, max_substep, False, xn, vn
            )
        for i in range(m):
            ok &= math.isfinite(xn[i]) and abs(xn[i]) <= bounds[i]
        if not ok:
            return p - k0, used
        x[:] = xn
        v[:] = vn
        if applied.shape[0]:  # AppliedRecord.period, operation for operation
            at[:] = 0.0
            for i in range(used, last):
                off = events[i, 0] - base
                off = 0.0 if 0.0 > off else off  # min(max(off, 0.0), eps) as in Python
                off = eps if eps < off else off
                j = int(events[i, 1])
                applied[0, j] += applied[1, j] * (off - at[j])
                at[j] = off
                applied[1, j] = events[i, 2]
                applied[2, j] = base + off
            for j in range(n):
                applied[0, j] += applied[1, j] * (eps - at[j])
        if sensor.shape[0]:
            measure_kernel(x, prev_meas, sensor, p + 1, eps, meas)
        used = last
    return k_due - k0, used
