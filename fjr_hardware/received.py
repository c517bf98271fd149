"""What a motor received between two of its law's steps (ROS-free).

A hardware that knows when each command took effect reports, with every sample, the
voltage its motors received (:class:`fjr_hardware.interface.AppliedVoltage`: ∫ v dt, the
voltage in force and since when). :class:`ReceivedVoltage` turns such reports into what a
law with ``hw.received_voltage`` uses in place of its own v_{k−1} (docs/hardware_law.md,
"The voltage the motor received"): ``held``, the voltage in force at the sample t_k once
the loop stalled (no command took effect for 2.5 intervals); ``mean``, the mean over the
law's interval (t_{k−1}, t_k].
"""

from __future__ import annotations

from typing import Any

#: ``held``: no command took effect for more than this many of the law's intervals = a stall.
#: Above 2: a latency jittered up to two periods applies a command at least every 2 ε.
STALL_INTERVALS = 2.5


class ReceivedVoltage:
    """One joint's received voltages, step by step.

    Call :meth:`report` once per law step with the step's sample stamp and the sample's
    applied-voltage triple (``JointInputs.applied``).
    """

    def __init__(self) -> None:
        self._last: tuple[int, float] | None = None  # (stamp [ns], ∫ v dt [V s]) of the last step

    def reset(self) -> None:
        """Forget the previous step (the next :meth:`report` is None)."""
        self._last = None

    def report(
        self, stamp_ns: int, applied: tuple[float, float, int] | None, mode: str = 'mean'
    ) -> float | None:
        """What the motor received [V] since the previous call's stamp.

        ``applied`` = (∫ v dt [V s], volts in force [V], since [ns]). ``mode`` ``'held'``:
        the volts in force when no command has taken effect for more than
        :data:`STALL_INTERVALS` of the law's intervals (the loop stalled: its commands are
        late, and the law's own v_{k−1} never reached the motor), else None (v_{k−1}, as a
        regular latency up to two intervals needs). ``'mean'``: the mean over the interval,
        exactly the volts in force when they took effect at or before the previous stamp
        (one command over the whole interval: no rounding), else the difference of the
        integrals over the interval's length. None on the first call, when the hardware
        reports nothing, for a stamp not newer, or for ``mode`` ``'paper'``.
        """
        if applied is None:
            self._last = None
            return None
        last, self._last = self._last, (stamp_ns, applied[0])
        if last is None or stamp_ns <= last[0] or mode == 'paper':
            return None
        if mode == 'held':
            stalled = applied[2] < stamp_ns - STALL_INTERVALS * (stamp_ns - last[0])
            return applied[1] if stalled else None
        if applied[2] <= last[0]:
            return applied[1]
        return (applied[0] - last[1]) / ((stamp_ns - last[0]) * 1e-9)


def step_law(
    law: Any, received: ReceivedVoltage, inputs: Any, reference: tuple[float, float], dt: float
) -> Any:
    """``law.step`` on one joint's sample (``JointInputs``): the one call every loop makes.

    ``v_received`` is passed only when the law asks for it (``hw.received_voltage``) and the
    hardware reported what the motor received; any other law is stepped as before.
    """
    mode = getattr(law.params, 'received_voltage', 'paper')
    v_rec = received.report(inputs.stamp, inputs.applied, mode)
    extra = {} if v_rec is None else {'v_received': v_rec}
    return law.step(
        theta_d=reference[0],
        theta_d_dot=reference[1],
        theta=inputs.theta,
        theta_dot=inputs.theta_dot,
        theta_m=inputs.theta_m,
        theta_m_dot=inputs.theta_m_dot,
        i_a=inputs.current,
        dt=dt,
        **extra,
    )
