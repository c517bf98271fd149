"""The emergency stop's contract, ROS-free: a latch that a control loop asks every period.

A node (the plant, later the controller manager) offers two ``std_srvs/srv/Trigger``
services, ``~/emergency_stop`` and ``~/reset``, and hands their calls to one
:class:`EmergencyStop`. The contract (docs/safety.md):

- ``trigger``: from the step :attr:`EmergencyStop.stop_step` on -- at the latest the period
  after the call -- every motor gets 0 V; commands that arrive meanwhile are ignored
  (counted). Always succeeds; a second trigger while engaged says so and changes nothing.
- latched: it stays engaged until ``reset``; nothing else clears it (not a new command,
  not a restarted controller).
- ``reset``: disengages; commands answering samples after the reset take effect again
  (a joint without one stays at 0 V, by the command timeout). Refused (``success`` False)
  when not engaged.
- every transition is reported (the node: ERROR on ``/diagnostics`` while engaged, so the
  bag records it; OK on reset).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class EmergencyStop:
    """The latched stop.

    Attributes
    ----------
    engaged : bool
        Whether 0 V is forced on every motor.
    stop_step : int
        First step (sample index) whose period is at 0 V throughout (-1: never stopped).
    reset_step : int
        Sample index current at the last reset (-1: never reset).
    reason : str
        Who or what stopped it (the service call, or the caller's text).
    ignored_commands : int
        Commands that arrived while engaged.
    stops : int
        Times it was engaged.
    """

    engaged: bool = False
    stop_step: int = -1
    reset_step: int = -1
    reason: str = ''
    ignored_commands: int = 0
    stops: int = 0

    def trigger(self, stop_step: int, reason: str = 'emergency_stop service') -> tuple[bool, str]:
        """Engage (from ``stop_step`` on): the Trigger response ``(success, message)``."""
        if self.engaged:
            return True, f'already engaged since step {self.stop_step} ({self.reason})'
        self.engaged, self.stop_step, self.reason = True, stop_step, reason
        self.stops += 1
        return True, f'emergency stop: 0 V on every motor from step {stop_step} ({reason})'

    def reset(self, step: int) -> tuple[bool, str]:
        """Disengage at sample index ``step``: the Trigger response ``(success, message)``."""
        if not self.engaged:
            return False, 'not engaged: nothing to reset'
        self.engaged, self.reset_step = False, step
        return True, (
            f'emergency stop reset at step {step}: commands answering later samples take effect'
        )

    def admits(self, sample_index: int) -> bool:
        """Whether a command answering sample ``sample_index`` may be applied.

        Not while engaged, nor one answering a sample from before the last reset; those are
        counted in :attr:`ignored_commands`.
        """
        if self.engaged or sample_index <= self.reset_step:
            self.ignored_commands += 1
            return False
        return True

    def status(self) -> dict[str, int | str]:
        """Key values for ``/diagnostics``."""
        return {
            'emergency_stop': 'engaged' if self.engaged else 'released',
            'emergency_stop_step': self.stop_step,
            'emergency_stop_reset_step': self.reset_step,
            'emergency_stop_ignored_commands': self.ignored_commands,
            'emergency_stops': self.stops,
        }
