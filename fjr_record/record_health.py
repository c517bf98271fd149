"""How far the recorder is behind, and what it did not write: its health counters (ROS-free).

The recorder takes messages from DDS queues of :data:`~fjr_record.recorder.RECORD_DEPTH`;
on a loaded machine it may fall behind. What it can measure without guessing:

- **lag** -- in real time, the receipt time (system clock) minus the header stamp of each
  ``/joint_states`` sample (stamped with its nominal instant by the plant): how far behind
  the run the recorder writes; the backlog in its queue is about ``lag`` times the sample
  rate. In lockstep the stamps are simulated time: no lag is measured.
- **lost** -- messages DDS reports lost to a subscription (the ``message_lost`` QoS event:
  dropped before the recorder could take them); never silent: counted per topic.
- **received vs written** -- every message taken, against those in the bag (the rest held
  back or kept out as suspect by the foreign-publisher filter, or arriving after a write
  error).
"""

from __future__ import annotations

import numpy as np

#: A lag beyond this [s] is reported as a warning (the recorder is behind the run).
LAG_WARN_S = 1.0
#: Lags kept for the percentile of the report (the newest samples).
RECENT_LAGS = 10_000


class RecordHealth:
    """Counters of one recording; O(1) per message, bounded memory.

    Parameters
    ----------
    realtime : bool
        Whether the sample stamps are wall-clock instants (a real-time run): lag is measured.
    """

    def __init__(self, realtime: bool) -> None:
        self.realtime = realtime
        self.lost: dict[str, int] = {}
        self.lag_max_ns = 0
        self.lag_ns = 0
        self.samples = 0
        self._recent = np.zeros(RECENT_LAGS, dtype=np.int64)  # ring of the newest lags

    def sample(self, stamp_ns: int, now_ns: int) -> None:
        """A sample stamped ``stamp_ns`` was received at ``now_ns`` (system clock) [ns]."""
        if not self.realtime:
            return
        lag = now_ns - stamp_ns
        self._recent[self.samples % RECENT_LAGS] = lag
        self.samples += 1
        self.lag_ns = lag
        if lag > self.lag_max_ns:
            self.lag_max_ns = lag

    def message_lost(self, topic: str, count: int) -> None:
        """DDS reported ``count`` more messages of ``topic`` lost."""
        if count > 0:
            self.lost[topic] = self.lost.get(topic, 0) + count

    def behind(self) -> bool:
        """Whether the newest sample's lag exceeds :data:`LAG_WARN_S`."""
        return self.lag_ns > LAG_WARN_S * 1e9

    def values(self, received: int, written: int) -> dict[str, float | int]:
        """The counters for a status.

        Parameters
        ----------
        received, written : int
            Messages taken from DDS, and messages in the bag.
        """
        out: dict[str, float | int] = {
            'received_messages': received,
            'written_messages': written,
            'lost_messages': sum(self.lost.values()),
        }
        out.update({f'lost_messages.{t}': n for t, n in sorted(self.lost.items())})
        if self.realtime:
            out['lag_max_ms'] = self.lag_max_ns / 1e6
            if self.samples:
                recent = self._recent[: min(self.samples, RECENT_LAGS)] / 1e6
                out['lag_p99_ms.recent'] = float(np.percentile(recent, 99))
        return out
