"""The plant's step loop: the one object the offline simulator and the plant node both call."""

from __future__ import annotations

from dataclasses import fields
from typing import Sequence

import numpy as np

from fjr_hardware.interface import AppliedVoltage, JointSample
from fjr_jit.jit import lazy_njit
from fjr_plant.disturbance import disturbance_at_step
from fjr_plant.model import PlantKernel
from fjr_plant.read_kernel import events_kernel
from fjr_robot.errors import PlantDivergedError, PlantParameterError
from fjr_robot.params import DivergenceBounds, PlantParams
from fjr_robot.sensor import measure_kernel

_BOUND_FIELDS = fields(DivergenceBounds)


@lazy_njit(cache=True)
def _first_outside(x: np.ndarray, bounds: np.ndarray) -> int:  # pragma: no cover - numba
    """Index of the first entry of ``x`` that is non-finite or beyond ``bounds``, else -1."""
    for i in range(x.size):
        if not np.isfinite(x[i]) or abs(x[i]) > bounds[i]:
            return i
    return -1


class PlantCore:
    """Plant integrated one control period at a time, voltages held (zero-order hold).

    Parameters
    ----------
    params : PlantParams
    eps : float
        Control period ε [s] (> 0).
    x0 : ndarray, shape (5n,), optional
        Initial state [θ, θ̇, θm, θ̇m, Ia]; zeros (SPEC §1) by default.
    warm_up : bool
        Load the piecewise kernel at once (so that a real-time loop's first period does not
        pay for it); the offline compiled loop, which does not use it, passes False.
    """

    def __init__(
        self,
        params: PlantParams,
        eps: float,
        x0: np.ndarray | None = None,
        *,
        warm_up: bool = True,
    ) -> None:
        if not (np.isfinite(eps) and eps > 0):
            raise PlantParameterError(f'control_period_s: must be > 0, got {eps}')
        self.params = params
        self.eps = float(eps)
        self.kernel = PlantKernel(params)
        n = params.n
        self.x = np.zeros(5 * n) if x0 is None else np.array(x0, dtype=float)
        if self.x.shape != (5 * n,):
            raise PlantParameterError(f'initial state: expected shape ({5 * n},)')
        self.k = 0
        # in the order of the state vector [θ, θ̇, θm, θ̇m, Ia]
        self._bounds = np.repeat([getattr(params.bounds, f.name) for f in _BOUND_FIELDS], n)
        self._no_bounds = np.full(n, np.inf)
        m = params.motor
        self._r, self._k = m.r, m.k
        self._sensor = params.sensor
        self._sensor_packed = params.sensor.packed()
        self._prev_meas = np.zeros(2 * n)
        self._meas = np.zeros(5 * n)
        self._meas_k = -1
        d = params.disturbance
        self._model = (  # what advance_events' kernel takes of the model (events_kernel)
            self.kernel.packed,
            self.kernel.gravity,
            self.eps,
            float(params.max_substep),
            self.kernel.substeps(self.eps),
            self._bounds,
            np.array([d.amplitude, d.period, d.on_time]),
            np.zeros(0) if self._sensor.ideal else self._sensor_packed,
        )
        if warm_up and not self._sensor.ideal:  # the sensor kernel too, on scratch arrays
            measure_kernel(
                self.x.copy(), np.zeros(2 * n), self._sensor_packed, 0, self.eps, np.zeros(5 * n)
            )
        if warm_up:  # load (or compile) the piecewise kernel now, not in a real-time period
            self.kernel.step_piecewise(
                self.x, np.zeros(n), ((0.5 * self.eps, 0, 0.0),), 0.0, self.eps
            )
            # and the compiled read's (advance_events), on scratch arrays of the same types
            memory = (self._prev_meas.copy(), self._meas.copy(), np.zeros((3, n)))
            events_kernel(self.x.copy(), np.zeros(n), np.zeros((1, 3)), 0, 1, memory, self._model)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.params.n

    @property
    def state_bounds(self) -> np.ndarray:
        """Divergence bounds per state entry, shape (5n,) (a copy)."""
        return self._bounds.copy()

    @property
    def t(self) -> float:
        """Current time t_k = k ε [s]."""
        return self.k * self.eps

    @property
    def previous_measurement(self) -> np.ndarray:
        """The sensor model's memory of the previous sample, shape (2n,) (a copy)."""
        return self._prev_meas.copy()

    def resume(self, x: np.ndarray, k: int, previous_measurement: np.ndarray) -> None:
        """Go on from state ``x`` at step ``k`` with the sensors' ``previous_measurement``.

        What the compiled loop leaves after it ran steps of this model
        (:class:`fjr_bringup.manager_blocks.CompiledBlocks`).
        """
        self.x, self.k = x, k
        self._prev_meas[:] = previous_measurement
        self._meas_k = -1

    def measured(self) -> np.ndarray:
        """What the sensors report of the current state, shape (5n,).

        The state itself when they are ideal (:mod:`fjr_robot.sensor`); computed once per step.
        """
        if self._sensor.ideal:
            return self.x
        if self._meas_k != self.k:
            measure_kernel(
                self.x, self._prev_meas, self._sensor_packed, self.k, self.eps, self._meas
            )
            self._meas_k = self.k
        return self._meas

    def sample(self, stamp_ns: int = 0, applied: AppliedVoltage | None = None) -> JointSample:
        """Measurements of the current state (copies), as the hardware interface reads them.

        ``stamp_ns`` is the instant [ns] the sample carries (the plant node stamps its
        messages itself and leaves it 0); the joint torque is K (r θm − θ) [N m];
        ``applied``: what the motors received (:attr:`JointSample.applied`).
        """
        th, thd, thm, thmd, ia = self.measured().reshape(5, self.n).copy()  # one copy
        return JointSample(
            stamp_ns=stamp_ns,
            theta=th,
            theta_dot=thd,
            theta_m=thm,
            theta_m_dot=thmd,
            current=ia,
            joint_torque=self._k * (self._r * thm - th),
            applied=applied,
        )

    def disturbance(self) -> float:
        """φ_k [V] held over the current period."""
        return disturbance_at_step(self.params.disturbance, self.k, self.eps)

    def advance(
        self, v: np.ndarray, switches: Sequence[tuple[float, int, float]] = ()
    ) -> np.ndarray:
        """Integrate from t_k to t_{k+1} with voltages ``v`` (shape (n,), [V]) held.

        Parameters
        ----------
        v : ndarray, shape (n,)
            Voltages [V] in force at t_k.
        switches : sequence of (offset [s], joint index, volts [V]), optional
            Commands that take effect part-way through the period, in time order: from
            ``t_k + offset`` on, the joint's motor gets the new voltage (how a real loop
            applies a command that arrives after its sample). Offsets are clipped to
            [0, ε]. Each piece is integrated with RK4 at the substep bound; the disturbance
            stays φ_k over the whole period. Without switches the period is one RK4 call,
            as in lockstep.

        Returns
        -------
        ndarray, shape (n,)
            The voltages in force at t_{k+1}.

        Raises
        ------
        PlantDivergedError
            When the new state is non-finite or beyond the stated bounds; the state is
            left at t_k.
        """
        v = np.array(v, dtype=float)
        if v.shape != (self.n,) or _first_outside(v, self._no_bounds) >= 0:
            raise PlantParameterError(f'voltages: expected {self.n} finite values, got {v}')
        phi = self.disturbance()
        if not switches:
            x_next = self.kernel.step(self.x, v, phi, self.eps)
        else:
            x_next, v = self.kernel.step_piecewise(self.x, v, switches, phi, self.eps)
        self._check(x_next)
        self.x = x_next
        self.k += 1
        return v

    def advance_events(
        self, v: np.ndarray, events: np.ndarray, k_due: int, applied: np.ndarray | None = None
    ) -> tuple[np.ndarray, int]:
        """Integrate up to step ``k_due`` with switching commands, in one compiled call.

        Period by period :meth:`advance` with the switches of the ``events`` rows (time [s]
        since t_0, joint, volts [V]; shape (m, 3), in time order) before the period's end,
        then :meth:`measured`, bit for bit (:func:`fjr_plant.read_kernel.events_kernel`);
        ``applied``: :attr:`fjr_plant.piecewise.AppliedRecord.table`, updated too. Returns
        the voltages [V] in force at the step reached (a new array) and the rows taken. That
        step is short of ``k_due`` (state, sensors and record at the last good step) before a
        period :meth:`advance` refuses (bad voltage or switch, divergence): it raises there.
        """
        v = np.array(v, dtype=float)
        if self.k >= k_due or v.shape != (self.n,):
            return v, 0
        x, table = self.x.copy(), np.zeros((0, self.n)) if applied is None else applied
        memory = (self._prev_meas, self._meas, table)
        done, used = events_kernel(x, v, events, self.k, k_due, memory, self._model)
        if done:
            self.x, self.k = x, self.k + done
            self._meas_k = self.k if not self._sensor.ideal else self._meas_k
        return v, used

    def _check(self, x_next: np.ndarray) -> None:
        if _first_outside(x_next, self._bounds) >= 0:
            bad = np.flatnonzero(~np.isfinite(x_next) | (np.abs(x_next) > self._bounds))
            keys = [f.name for f in _BOUND_FIELDS]
            names = self.params.joint_names
            what = '; '.join(
                f'{keys[i // self.n]} of {names[i % self.n]} = {x_next[i]:.6g} '
                f'(bound {self._bounds[i]:g})'
                for i in bad[:6]
            )
            raise PlantDivergedError(
                f'plant state diverged at t = {self.t + self.eps:.6f} s: {what}; '
                'state kept at the last good step'
            )
