"""``fjr/SimPlant``: the simulated arm as a hardware interface of the controller manager.

The model is :class:`fjr_plant.core.PlantCore` (the electro-mechanical model, RK4, the
divergence bounds and the sensor model), the very object the offline simulator steps.

Parameters (:attr:`HardwareInfo.parameters`): the plant parameters of docs/nodes.md's
``plant`` table that describe the robot and the model (:data:`SIM_PLANT_PARAMETERS`: the
arm, motors, joint springs, integrator, disturbance, sensor model, divergence bounds), as
strings (``<param>`` entries) or typed values (``hardware.params.*``);
``limits.command_v`` is accepted and unused (the plant node's filter of command messages).
With a robot description (``HardwareInfo.robot_description``) and no DH parameters, the
arm comes from the URDF and the motor parameters from its ``<ros2_control>`` joints, as
``fjr urdf`` writes them.

Timing:

- lockstep: ``read(t_k)`` first integrates one period with the voltages last written
  (except at k = 0), then returns the sample of t_k = k ε, stamped k ε (``time_ns`` must be
  on that grid; a read at the same t_k again returns the same sample);
- real time: the first ``read`` fixes t_0 = its ``time_ns``; each later read integrates from
  the last read's period to the newest grid instant t_0 + k ε <= ``time_ns`` and returns the
  sample stamped there (the sensors sample every period on the way, so a velocity by
  differences is one period's, however late the read). Each ``write`` takes effect at its
  ``time_ns`` (part-way through a period, as a real motor driver applies a command the
  moment it arrives; :func:`fjr_plant.piecewise.integrate_events`); a ``write`` given
  ``joints`` changes only those motors' voltages (one joint's command arriving on its own,
  as the plant node takes them from the topic contract), and :attr:`SimPlant.before_period`,
  if set, may change the voltages at the start of each period (the plant node's command
  timeout: 0 V on a motor whose command is stale).

The plant node (:mod:`fjr_plant.node`) drives a SimPlant through this ``read`` / ``write``
in both modes, as the controller manager does: the physics of a period is defined here once.
"""

from __future__ import annotations

import copy
import math
from typing import Callable, Sequence

import numpy as np

from fjr_hardware.interface import (
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    JointSample,
    Mode,
    param_value,
)
from fjr_plant.core import PlantCore
from fjr_plant.piecewise import (
    TICK_TOLERANCE,
    AppliedRecord,
    integrate_events,
    integrate_events_compiled,
)
from fjr_robot.errors import PlantError
from fjr_robot.from_ros import plant_params_from_ros
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_robot.params import GEOMETRY_PARAMETER_NAMES, PlantParams

#: The plant parameters a SimPlant takes (the model's, not the plant node's loop settings).
_N = PlantNodeParams.names()
SIM_PLANT_PARAMETERS: tuple[str, ...] = (
    str(_N.robot_description),
    str(_N.joint_names),
    str(_N.gravity_mps2),
    *(
        name
        for group in (
            _N.dh,
            _N.link,
            _N.motor,
            _N.joint,
            _N.integrator,
            _N.disturbance,
            _N.sensor,
            _N.limits,
        )
        for name in PlantNodeParams.group_names(group)
    ),
)


def sim_plant_params(info: HardwareInfo) -> PlantParams:
    """The model's parameters from a :class:`HardwareInfo` (see the module docstring).

    Raises
    ------
    ValueError
        Naming an unknown or invalid parameter, or joints that differ from the model's.
    """
    unknown = sorted(set(info.parameters) - set(SIM_PLANT_PARAMETERS))
    if unknown:
        raise ValueError(
            f'fjr/SimPlant: unknown parameter(s) {", ".join(unknown)} '
            f'(known: {", ".join(SIM_PLANT_PARAMETERS)})'
        )
    p = {k: param_value(v) for k, v in info.parameters.items()}
    urdf, joints = str(_N.robot_description), str(_N.joint_names)
    if (
        urdf not in p
        and info.robot_description
        and not any(k in p for k in GEOMETRY_PARAMETER_NAMES)
    ):
        p[urdf] = info.robot_description
    if p.get(urdf) and not any(k in p for k in PlantNodeParams.group_names(_N.motor)):
        from fjr_robot.urdf import motor_params_from_urdf, parse_urdf

        p.update(motor_params_from_urdf(parse_urdf(p[urdf])))
    if joints not in p and not p.get(urdf):
        p[joints] = list(info.joint_names)
    try:
        params = plant_params_from_ros(p)
    except PlantError as exc:
        raise ValueError(f'fjr/SimPlant: {exc}') from exc
    if tuple(params.joint_names) != tuple(info.joint_names):
        raise ValueError(
            f'fjr/SimPlant: the model has joints {list(params.joint_names)}, the '
            f'manager drives {list(info.joint_names)}'
        )
    return params


class SimPlant(HardwareInterface):
    """The simulated arm (module docstring): ``PlantCore`` behind ``read`` / ``write``."""

    core: PlantCore
    #: Real time: called as ``before_period(p, v)`` at the start of each period p a read
    #: integrates, ``v`` [V] the voltages in force then, which it may change in place (the
    #: record of what the motors received takes such a change as a switch at the period's
    #: start); None: nothing.
    before_period: Callable[[int, np.ndarray], None] | None = None
    #: Real time without ``before_period``: integrate a read's periods in one compiled call
    #: (:func:`fjr_plant.piecewise.integrate_events_compiled`); False: the Python reference
    #: path (:func:`~fjr_plant.piecewise.integrate_events`), the same bits, slower.
    compiled_read: bool = True

    @classmethod
    def from_params(cls, params: PlantParams, eps: float, mode: Mode = 'lockstep') -> SimPlant:
        """A SimPlant of an existing :class:`PlantParams` (the offline simulator), active."""
        hw = cls()
        hw._start(
            HardwareInfo(
                name='sim',
                plugin='fjr/SimPlant',
                joint_names=tuple(params.joint_names),
                control_period_s=eps,
                mode=mode,
            ),
            params,
        )
        hw.on_activate()
        return hw

    def on_init(self, info: HardwareInfo) -> None:
        """Build the model from the parameters (``ValueError`` naming a bad one)."""
        self._start(info, sim_plant_params(info))

    def _start(self, info: HardwareInfo, params: PlantParams) -> None:
        super().on_init(info)
        self.params = params
        try:
            # lockstep integrates whole periods: the piecewise kernel is for real time only
            self.core = PlantCore(
                self.params, info.control_period_s, warm_up=info.mode == 'realtime'
            )
        except PlantError as exc:
            raise ValueError(f'fjr/SimPlant: {exc}') from exc
        self.period_ns = round(info.control_period_s * 1e9)
        self._v = np.zeros(info.n)
        self._written = False
        self._t0: int | None = None
        self._events: list[tuple[float, int, float]] = []  # (s since t0, joint, volts)
        self._stamp = 0
        # real time: what the motors received (JointSample.applied; lockstep: v_{k-1} exactly)
        self._applied = AppliedRecord(info.n) if info.mode == 'realtime' else None

    def on_activate(self) -> None:
        """Start from the model's initial state (t = 0, 0 V)."""
        self._v[:] = 0.0
        self._written = False
        self._t0 = None
        self._events.clear()
        if self._applied is not None:
            self._applied = AppliedRecord(self.info.n)
        if self.info.mode == 'realtime':
            # the kernels of a period with a switch loaded now, not in the loop's second
            # period (3-15 ms there): one such period on a shallow copy (advance rebinds,
            # never mutates, the state; the disturbance is a function of k)
            copy.copy(self.core).advance(self._v, [(0.0, 0, 0.0)])
            copy.copy(self.core).advance(self._v)  # and of a period without one

    @property
    def robot_description(self) -> str:
        """The model as URDF (what the manager publishes on ``/robot_description``)."""
        from fjr_robot.urdf import to_urdf

        return to_urdf(self.params)

    def on_deactivate(self) -> None:
        """0 V on every motor from now on (pending writes dropped)."""
        self._events.clear()
        self._v = np.zeros(self.info.n)
        if self._applied is not None:
            self._applied.set(self._v, self.core.k * self.core.eps)

    on_error = on_deactivate

    def _sample(self, stamp: int) -> JointSample:
        applied = None if self._applied is None else self._applied.snapshot(self._t0 or 0)
        return self.core.sample(stamp, applied)

    @property
    def pending_voltage(self) -> np.ndarray:
        """The voltages [V] of the last write, held over the current period (a copy)."""
        return self._v.copy()

    def resume(
        self, x: np.ndarray, k: int, previous_measurement: np.ndarray, v: np.ndarray
    ) -> None:
        """Lockstep: go on from state ``x`` at step ``k``, ``v`` [V] the last write.

        What the compiled loop leaves after it ran steps of this model
        (:class:`fjr_bringup.manager_blocks.CompiledBlocks`); see :meth:`PlantCore.resume`.
        """
        self.core.resume(x, k, previous_measurement)
        self._v = np.array(v, dtype=float)

    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """The sample of ``time_ns`` (module docstring); raises ``PlantDivergedError``."""
        if self.info.mode == 'lockstep':
            k, rem = divmod(time_ns, self.period_ns)
            if rem or k not in (self.core.k, self.core.k + 1):
                raise HardwareError(
                    f'fjr/SimPlant: lockstep read at {time_ns} ns is not the '
                    f'current or next step of the {self.period_ns} ns grid '
                    f'(step {self.core.k})'
                )
            if k == self.core.k + 1:
                self.core.advance(self._v)
            return self._sample(time_ns)
        if self._t0 is None:
            self._t0 = time_ns
            return self._sample(time_ns)
        k_due = int((time_ns - self._t0) / self.period_ns + TICK_TOLERANCE)
        # the sensors sample every period, read or not (a drive differentiates its encoder at
        # its own rate): a late read sees one period's difference, as offline
        if self.before_period is None and self.compiled_read:  # the same, in one call
            self._v = integrate_events_compiled(
                self.core, self._v, self._events, k_due, self._applied
            )
            return self._sample(self._t0 + self.core.k * self.period_ns)
        self._v = integrate_events(
            self.core,
            self._v,
            self._events,
            k_due,
            self.before_period,
            after_period=lambda _p: self.core.measured(),
            applied=self._applied,
        )
        return self._sample(self._t0 + self.core.k * self.period_ns)

    def write(
        self,
        time_ns: int,
        period_ns: int,
        voltages: np.ndarray,
        joints: Sequence[int] | None = None,
    ) -> None:
        """Hold ``voltages`` from ``time_ns`` on (lockstep: over the next period).

        ``joints``: only these joints' entries take effect (and must be finite), the other
        motors keep theirs (None: every joint).
        """
        v = np.asarray(voltages, dtype=float)
        which = range(self.info.n) if joints is None else list(joints)
        if v.shape != (self.info.n,) or not (
            np.all(np.isfinite(v)) if joints is None else all(math.isfinite(v[j]) for j in which)
        ):
            raise HardwareError(
                f'fjr/SimPlant: voltages {v.tolist()} are not {self.info.n} finite values'
            )
        if self.info.mode == 'lockstep' or self._t0 is None:
            if joints is None:
                self._v = v.copy()
            else:
                self._v = self._v.copy()
                self._v[which] = v[which]
            if self._applied is not None:
                self._applied.set(self._v, 0.0)
            return
        at = max(0.0, (time_ns - self._t0) / 1e9, self._events[-1][0] if self._events else 0.0)
        self._events.extend((at, j, float(v[j])) for j in which)
