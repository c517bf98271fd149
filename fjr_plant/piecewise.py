"""Integrating the plant with commands that switch part-way through a period (ROS-free).

:func:`integrate_events` is the one definition of integrating up to a grid instant with
commands that take effect at their own instants, part-way through a period (as a real motor
driver applies a command the moment it arrives), and :class:`AppliedRecord` the record of
what the motors received on the way (:attr:`fjr_hardware.interface.JointSample.applied`).
``fjr/SimPlant``'s real-time read (:mod:`fjr_plant.hardware`) -- and with it the plant node's
real-time loop -- and the offline latency emulator (:mod:`fjr_sim.latency_emulation`)
integrate with them.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from fjr_hardware.interface import AppliedVoltage
from fjr_msgs_py.convert import NS_PER_S
from fjr_plant.core import PlantCore

#: A tick this fraction of a period early still takes its sample (float rounding).
TICK_TOLERANCE = 1e-6


class AppliedRecord:
    """The voltage each motor received, kept as the plant applies commands (ROS-free).

    What :class:`fjr_hardware.interface.AppliedVoltage` reports: ∫ v dt [V s] from t_0,
    the voltage in force and since when [s after t_0]. :func:`integrate_events` updates it
    period by period from the same switches the plant integrates with.
    """

    def __init__(self, n: int) -> None:
        #: shape (3, n): the rows below, as :meth:`PlantCore.advance_events` takes them
        self.table = np.zeros((3, n))
        self.volt_seconds, self.volts, self.since_s = self.table

    def set(self, v: np.ndarray, t: float) -> None:
        """Every motor gets ``v`` [V] from ``t`` [s] on (nothing integrated)."""
        self.volts[:] = v
        self.since_s[:] = t

    def period(self, t0: float, eps: float, switches: list[tuple[float, int, float]]) -> None:
        """Integrate one period of length ``eps`` [s] from ``t0`` [s].

        ``switches``: (offset [s], joint, volts) in time order, offsets clipped to [0, ε]
        as the plant clips them.
        """
        at = np.zeros(len(self.volts))  # where each joint's current piece started
        for off, j, volts in switches:
            off = min(max(off, 0.0), eps)
            self.volt_seconds[j] += self.volts[j] * (off - at[j])
            at[j] = off
            self.volts[j] = volts
            self.since_s[j] = t0 + off
        self.volt_seconds += self.volts * (eps - at)

    def snapshot(self, t0_ns: int) -> AppliedVoltage:
        """The record as the sample's :class:`AppliedVoltage` (stamps' clock from ``t0_ns``)."""
        volt_seconds, volts = self.table[:2].copy()  # one copy; np.rint: np.round, faster
        return AppliedVoltage(
            volt_seconds, volts, t0_ns + np.rint(self.since_s * NS_PER_S).astype(np.int64)
        )


def integrate_events(
    core: PlantCore,
    v: np.ndarray,
    events: list[tuple[float, int, float]],
    k_due: int,
    before_period: Callable[[int, np.ndarray], None] | None = None,
    after_period: Callable[[int], object] | None = None,
    applied: AppliedRecord | None = None,
) -> np.ndarray:
    """Integrate ``core`` period by period up to step ``k_due``; the voltages [V] in force then.

    Parameters
    ----------
    core : PlantCore
    v : ndarray, shape (n,)
        The voltages [V] in force at the current step.
    events : list of (time [s] since t_0, joint index, volts [V])
        Commands in time order; those before the end of an integrated period are taken from
        the list and switch within their period (:meth:`PlantCore.advance`).
    k_due : int
        The step to integrate to.
    before_period : callable, optional
        ``before_period(p, v)`` at the start of each period p; may change ``v`` in place
        (``applied`` then records such a change as a switch at the period's start).
    after_period : callable, optional
        ``after_period(p)`` once period p is integrated (e.g. the sensors sampling every
        period, read or not).
    applied : AppliedRecord, optional
        Updated with each period's switches (the voltage the motors received).

    Raises
    ------
    PlantDivergedError
        As :meth:`PlantCore.advance`; the steps integrated so far stay integrated.
    """
    eps = core.eps
    while core.k < k_due:
        p = core.k
        switches: list[tuple[float, int, float]] = []
        if before_period is not None:
            before_period(p, v)
            if applied is not None:  # e.g. 0 V by a command timeout, from the period's start
                switches += [
                    (0.0, int(j), float(v[j])) for j in np.flatnonzero(v != applied.volts)
                ]
        end = (p + 1) * eps
        n_set = len(switches)
        while events and events[0][0] < end:
            t, j, volts = events.pop(0)
            switches.append((t - p * eps, j, volts))
        v = core.advance(v, switches[n_set:])
        if applied is not None:
            applied.period(p * eps, eps, switches)
        if after_period is not None:
            after_period(p)
    return v


def integrate_events_compiled(
    core: PlantCore,
    v: np.ndarray,
    events: list[tuple[float, int, float]],
    k_due: int,
    applied: AppliedRecord | None = None,
) -> np.ndarray:
    """:func:`integrate_events` with the sensors sampling after each period, compiled.

    The same as ``integrate_events(core, v, events, k_due, after_period=lambda _p:
    core.measured(), applied=applied)`` -- state, voltages, events taken, record and
    measurements bit for bit (test/test_read_kernel.py) -- with the periods integrated in one
    call (:meth:`PlantCore.advance_events`). A period that call refuses (it would raise in
    :meth:`PlantCore.advance`) is left to :func:`integrate_events`, which raises the error.
    """
    if core.k >= k_due:
        return v
    table = np.array(events, dtype=np.float64).reshape(-1, 3)
    v, used = core.advance_events(v, table, k_due, None if applied is None else applied.table)
    del events[:used]
    if core.k < k_due:
        return integrate_events(
            core, v, events, k_due, after_period=lambda _p: core.measured(), applied=applied
        )
    return v
