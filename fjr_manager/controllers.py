"""A control law as a loop controller, without ROS (the offline simulator's controllers).

The controller manager hosts :class:`fjr_controller.node.VoltageController` nodes instead;
both give the loop (:mod:`fjr_manager.loop`) the same two calls.
"""

from __future__ import annotations

from typing import Any

from fjr_hardware.interface import JointInputs
from fjr_hardware.received import ReceivedVoltage, step_law
from fjr_msgs_py.reference import ReferenceTrack


class SharedReference:
    """One :class:`ReferenceTrack` of every joint, sampled once per stamp for all of them."""

    def __init__(self, track: ReferenceTrack) -> None:
        self.track = track
        self._stamp: int | None = None
        self._ref: tuple[list[float], list[float]] | None = None

    def at(self, stamp_ns: int, j: int) -> tuple[float, float] | None:
        """(θd, θ̇d) of joint j at ``stamp_ns``, None when no window covers it."""
        if stamp_ns != self._stamp:
            ref = self.track.sample(stamp_ns)
            self._ref = None if ref is None else (ref[0].tolist(), ref[1].tolist())
            self._stamp = stamp_ns
        if self._ref is None:
            return None
        return self._ref[0][j], self._ref[1][j]


class LawController:
    """Joint j's law (``VoltageLaw`` or a baseline: anything with ``step(**inputs)``).

    Attributes
    ----------
    law : object
        The law; its ``params`` may be replaced between steps (a live gain change).
    last : object or None
        The law's output of the last update (``LawOutput``), for the controller state.
    """

    def __init__(self, law: Any, reference: SharedReference, j: int) -> None:
        self.law = law
        self._reference = reference
        self.j = j
        self.last: Any = None
        self.received = ReceivedVoltage()

    def reference(self, stamp_ns: int) -> tuple[float, float] | None:
        """The shared track's reference of this joint."""
        return self._reference.at(stamp_ns, self.j)

    def update(
        self, inputs: JointInputs, reference: tuple[float, float], dt: float
    ) -> float | None:
        """One law step; the voltage [V] (raises ``NonFiniteOutputError`` as the law does).

        With the hardware's record of what the motor received (``inputs.applied``), the law
        also gets the mean voltage over the interval (``v_received``).
        """
        self.last = step_law(self.law, self.received, inputs, reference, dt)
        return self.last.v
