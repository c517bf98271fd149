"""``fjr/Mock``: commands echoed into states, for integration tests without physics.

As ros2_control's mock components mirror a command interface into its state interface,
the voltage written for a joint comes back in the next sample through a fixed, trivial map
(a and b are parameters, defaults 1):

- current Ia = a · v [A] (``amps_per_volt`` a);
- θ̇ = θ̇m = b · v [rad/s] (``rad_per_s_per_volt`` b);
- θ and θm integrate θ̇ over the time since the previous read (θ(0) = θm(0) = 0), the
  explicit Euler way: θ += b · v · Δt, with Δt the read's ``period_ns`` (lockstep: ε);
- joint torque 0.

The sample is stamped with the read's ``time_ns``. Every write is kept in :attr:`Mock.writes`
(``(time_ns, voltages)``, the last ``max_log`` of them) for tests to check. For fault tests,
``fault.read_error_at`` / ``fault.nan_at`` / ``fault.write_error_at`` = k (>= 0) make the
k-th read (counted from 0) raise :class:`~fjr_hardware.interface.HardwareError`, return NaN
angles, or the k-th write raise; -1 (default) never.
"""

from __future__ import annotations

from collections import deque
from dataclasses import fields

import numpy as np

from fjr_hardware.interface import (
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    JointSample,
    param_value,
)
from fjr_hardware.plugin_params import MOCK_SPECS
from fjr_hardware.plugin_params_gen import MockParams
from fjr_params.spec import ParamError

#: The parameters Mock takes.
MOCK_PARAMETERS: tuple[str, ...] = tuple(s.name for s in MOCK_SPECS)


class Mock(HardwareInterface):
    """Echoes written voltages into the next sample (module docstring)."""

    def on_init(self, info: HardwareInfo) -> None:
        """Take ``amps_per_volt``, ``rad_per_s_per_volt``, ``max_log`` and ``fault.*``."""
        super().on_init(info)
        unknown = sorted(set(info.parameters) - set(MOCK_PARAMETERS))
        if unknown:
            raise ValueError(
                f'fjr/Mock: unknown parameter(s) {", ".join(unknown)} '
                f'(known: {", ".join(MOCK_PARAMETERS)})'
            )
        try:
            p = MockParams.from_values({k: param_value(v) for k, v in info.parameters.items()})
        except ParamError as exc:
            raise ValueError(f'fjr/Mock: {exc}') from exc
        n = MockParams.names()
        for name, v in (
            (n.amps_per_volt, p.amps_per_volt),
            (n.rad_per_s_per_volt, p.rad_per_s_per_volt),
        ):
            if not np.isfinite(v):
                raise ValueError(f'fjr/Mock: {name} must be a finite number, got {v!r}')
        self.a, self.b = p.amps_per_volt, p.rad_per_s_per_volt
        self.faults = {f.name: getattr(p.fault, f.name) for f in fields(p.fault)}
        self.writes: deque[tuple[int, np.ndarray]] = deque(maxlen=max(1, p.max_log))
        self.reads = 0
        self.n_writes = 0
        self._v = np.zeros(info.n)
        self._angle = np.zeros(info.n)

    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """The echo of the last write (module docstring)."""
        k, self.reads = self.reads, self.reads + 1
        if k == self.faults['read_error_at']:
            raise HardwareError(f'fjr/Mock: injected read error at read {k}')
        rate = self.b * self._v
        if k:
            self._angle = self._angle + rate * (period_ns / 1e9)
        angle = self._angle.copy()
        if k == self.faults['nan_at']:
            angle[:] = np.nan
        return JointSample(
            int(time_ns),
            angle,
            rate.copy(),
            angle.copy(),
            rate.copy(),
            self.a * self._v,
            np.zeros(self.info.n),
        )

    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """Keep ``voltages`` (echoed by the next read) and log them."""
        k, self.n_writes = self.n_writes, self.n_writes + 1
        if k == self.faults['write_error_at']:
            raise HardwareError(f'fjr/Mock: injected write error at write {k}')
        self._v = np.array(voltages, dtype=float)
        self.writes.append((int(time_ns), self._v.copy()))

    def on_error(self) -> None:
        """0 V, logged as a write (never an injected error)."""
        self._v = np.zeros(self.info.n)
        self.writes.append((-1, self._v.copy()))
