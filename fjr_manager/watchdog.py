"""A watchdog thread for the hardware calls of the control loop (ROS-free).

A Python loop cannot interrupt a call that does not return (a driver blocked on a bus).
What it can do: the loop marks each ``read``/``write`` (:meth:`IoWatchdog.arm` before,
:meth:`IoWatchdog.disarm` after: two attribute writes, no lock), and this thread, waking
every half deadline, calls ``fired(call)`` once when a call has been running for longer than
the deadline. The loop's ``fired`` calls the hardware's ``on_error`` from this thread: the
separate safe path to 0 V, which a driver must make callable while its ``read``/``write``
blocks (another socket, a relay, a board's own watchdog). Guaranteed: ``fired`` within 1.5
deadlines of the start of the call as long as this thread gets the interpreter (it needs
the GIL: a call blocked in C code that holds the GIL blocks it too), once per blocked call.
"""

from __future__ import annotations

import threading
import time
from typing import Callable


class IoWatchdog:
    """Calls ``fired(call)`` when an armed call is older than ``deadline_ns``.

    Parameters
    ----------
    deadline_ns : int
        The deadline [ns] (> 0).
    fired : callable
        Called from the watchdog thread with the armed call's description.
    """

    def __init__(self, deadline_ns: int, fired: Callable[[str], None]) -> None:
        self.deadline_ns = int(deadline_ns)
        self._fired = fired
        self._since = 0
        self._call = ''
        self.fired_calls: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='fjr-io-watchdog', daemon=True)
        self._thread.start()

    def arm(self, call: str) -> None:
        """A hardware call starts (``call`` says which)."""
        self._call = call
        self._since = time.perf_counter_ns()

    def disarm(self) -> None:
        """The call returned."""
        self._since = 0

    def stop(self) -> None:
        """End the thread."""
        self._stop.set()

    def _run(self) -> None:
        half = self.deadline_ns / 2e9
        seen = 0
        while not self._stop.wait(half):
            since = self._since
            if since and since != seen and time.perf_counter_ns() - since > self.deadline_ns:
                seen = since
                self.fired_calls.append(self._call)
                self._fired(self._call)
