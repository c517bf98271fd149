"""``fjr/Faulty``: any hardware plugin with faults injected, to test and to rehearse them.

Wraps the plugin ``faulty.plugin`` (default ``fjr/Mock``; every parameter not named
``faulty.*`` or ``fault.*`` is the wrapped plugin's) and, counting its calls from 0:

- ``fault.read_error_at`` = k: the k-th ``read`` raises :class:`HardwareError`;
- ``fault.write_error_at`` = k: the k-th ``write`` raises;
- ``fault.read_block_at`` / ``fault.write_block_at`` = k: the k-th call blocks for
  ``fault.block_s`` [s] (default 1; < 0: until :meth:`Faulty.release`), then goes on — a
  bus that hangs (the manager's ``fault_detection.io_deadline_s`` catches it);
- ``fault.nan_at`` = k: the k-th sample has NaN angles on ``fault.joint``;
- ``fault.frozen_at`` = k: from the k-th read on, ``fault.joint``'s measurements repeat
  those of read k (a dead encoder or a bus that replays its last frame), the stamp advancing;
- ``fault.past_at`` = k: the k-th sample carries the stamp of the one before (a sample from
  the past);
- ``fault.glitch_at`` = k: the k-th sample has angles ``fault.glitch_rad`` (default 1e308,
  finite) on ``fault.joint``: an encoder glitch that passes the sample checks and makes a
  controller's law overflow (a controller fault, to rehearse ``on_controller_fault``);

``fault.joint``: the joint name the per-joint faults hit ('' = every joint). -1 (default)
turns a fault off. ``on_error`` is the wrapped plugin's, callable while a call blocks (the
separate safe path the manager's watchdog uses).
"""

from __future__ import annotations

from dataclasses import fields, replace
import threading
from typing import Any

import numpy as np

from fjr_hardware.interface import (
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    JointSample,
    param_value,
)
from fjr_hardware.plugin_params import FAULTY_SPECS
from fjr_hardware.plugin_params_gen import FaultyParams
from fjr_params.spec import ParamError

#: The injecting parameters (the rest go to the wrapped plugin).
FAULTY_PARAMETERS: tuple[str, ...] = tuple(s.name for s in FAULTY_SPECS)
_N = FaultyParams.names()


#: The measured fields of a JointSample the faults act on (copied, masked per joint).
_MEASURED = ('theta', 'theta_dot', 'theta_m', 'theta_m_dot', 'current', 'joint_torque')


class Faulty(HardwareInterface):
    """A hardware plugin with injected faults (module docstring)."""

    def on_init(self, info: HardwareInfo) -> None:
        """Split the parameters, build and ``on_init`` the wrapped plugin."""
        from fjr_hardware.loader import resolve

        super().on_init(info)
        groups = tuple(f'{g}.' for g in FaultyParams._GROUPS)  # faulty.*, fault.*
        own = {k for k in info.parameters if k.startswith(groups)}
        unknown = sorted(own - set(FAULTY_PARAMETERS))
        if unknown:
            raise ValueError(
                f'fjr/Faulty: unknown parameter(s) {", ".join(unknown)} '
                f'(known: {", ".join(FAULTY_PARAMETERS)})'
            )
        try:
            p = FaultyParams.from_values({k: param_value(info.parameters[k]) for k in own})
        except ParamError as exc:
            raise ValueError(f'fjr/Faulty: {exc}') from exc
        #: The fault counters by name (``read_error_at`` ...): the int fields of fault.*.
        self.at = {
            f.name: getattr(p.fault, f.name) for f in fields(p.fault) if f.name.endswith('_at')
        }
        self.block_s = p.fault.block_s
        self.glitch = p.fault.glitch_rad
        joint = p.fault.joint
        if joint and joint not in info.joint_names:
            raise ValueError(
                f'fjr/Faulty: {_N.fault.joint} {joint!r} is not one of {list(info.joint_names)}'
            )
        self.mask = (
            np.array([j == joint for j in info.joint_names])
            if joint
            else np.ones(info.n, dtype=bool)
        )
        plugin = p.faulty.plugin
        if plugin in ('fjr/Faulty', __name__ + ':Faulty'):
            raise ValueError(f'fjr/Faulty: {_N.faulty.plugin} cannot be fjr/Faulty')
        self.inner = resolve(plugin)()
        self.inner.on_init(
            HardwareInfo(
                info.name,
                plugin,
                info.joint_names,
                {k: v for k, v in info.parameters.items() if k not in own},
                control_period_s=info.control_period_s,
                mode=info.mode,
                robot_description=info.robot_description,
            )
        )
        self.publishes_states = self.inner.publishes_states
        self.reads = self.n_writes = 0
        self.blocked = threading.Event()  # set while an injected block lasts
        self._release = threading.Event()
        self._frozen: JointSample | None = None
        self._last_stamp: int | None = None

    def __getattr__(self, name: str) -> Any:
        """The wrapped plugin's attributes (e.g. Mock's ``writes``, a bridge's counters)."""
        if name == 'inner':
            raise AttributeError(name)
        return getattr(self.inner, name)

    def release(self) -> None:
        """End an injected block now (``fault.block_s`` < 0 waits for this)."""
        self._release.set()

    def _block(self, what: str) -> None:
        self.blocked.set()
        try:
            self._release.wait(None if self.block_s < 0 else self.block_s)
        finally:
            self.blocked.clear()

    # -- lifecycle: the wrapped plugin's ----------------------------------------------------
    def on_configure(self) -> None:
        """The wrapped plugin's."""
        self.inner.on_configure()

    def on_activate(self) -> None:
        """The wrapped plugin's."""
        self.inner.on_activate()

    def on_deactivate(self) -> None:
        """The wrapped plugin's (0 V on every motor)."""
        self.inner.on_deactivate()

    def on_cleanup(self) -> None:
        """The wrapped plugin's."""
        self.inner.on_cleanup()

    def on_error(self) -> None:
        """The wrapped plugin's (0 V on every motor; never an injected fault)."""
        self.inner.on_error()

    # -- I/O with the faults ----------------------------------------------------------------
    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """The wrapped plugin's sample, with the faults of this call (module docstring)."""
        k, self.reads = self.reads, self.reads + 1
        if k == self.at['read_error_at']:
            raise HardwareError(f'fjr/Faulty: injected read error at read {k}')
        if k == self.at['read_block_at']:
            self._block(f'read {k}')
        s = self.inner.read(time_ns, period_ns)
        arrays = {f: np.array(getattr(s, f), dtype=float) for f in _MEASURED}
        stamp = s.stamp_ns
        if k == self.at['frozen_at']:
            self._frozen = s
        if self._frozen is not None:
            for f, a in arrays.items():
                a[self.mask] = np.asarray(getattr(self._frozen, f))[self.mask]
        if k == self.at['nan_at']:
            arrays['theta'][self.mask] = np.nan
            arrays['theta_m'][self.mask] = np.nan
        if k == self.at['glitch_at']:
            arrays['theta'][self.mask] = self.glitch
            arrays['theta_m'][self.mask] = self.glitch
        if k == self.at['past_at'] and self._last_stamp is not None:
            stamp = self._last_stamp
        self._last_stamp = s.stamp_ns
        return replace(
            s,
            stamp_ns=stamp,
            theta=arrays['theta'],
            theta_dot=arrays['theta_dot'],
            theta_m=arrays['theta_m'],
            theta_m_dot=arrays['theta_m_dot'],
            current=arrays['current'],
            joint_torque=arrays['joint_torque'],
        )

    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """The wrapped plugin's write, with the faults of this call."""
        k, self.n_writes = self.n_writes, self.n_writes + 1
        if k == self.at['write_error_at']:
            raise HardwareError(f'fjr/Faulty: injected write error at write {k}')
        if k == self.at['write_block_at']:
            self._block(f'write {k}')
        self.inner.write(time_ns, period_ns, voltages)
