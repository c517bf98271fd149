"""The recorder's health counters (fjr_record.record_health): lag, losses, bounded memory."""

from __future__ import annotations

import numpy as np

from fjr_record.record_health import LAG_WARN_S, RECENT_LAGS, RecordHealth


def test_lag_and_losses_are_reported_and_memory_stays_bounded():
    h = RecordHealth(realtime=True)
    lags = np.arange(RECENT_LAGS + 500) * 1000  # ns: 0, 1 us, ...
    for k, lag in enumerate(lags):
        h.sample(k * 1_000_000, k * 1_000_000 + int(lag))
    assert not h.behind()
    h.sample(0, int(LAG_WARN_S * 1e9) + 1)  # one sample more than LAG_WARN_S late
    assert h.behind() and h._recent.size == RECENT_LAGS
    h.message_lost('/joint_states', 3)
    h.message_lost('/joint_states', 0)
    v = h.values(received=100, written=98)
    assert v['lost_messages'] == v['lost_messages./joint_states'] == 3
    assert v['lag_max_ms'] == (int(LAG_WARN_S * 1e9) + 1) / 1e6
    newest = np.append(lags[-(RECENT_LAGS - 1) :], int(LAG_WARN_S * 1e9) + 1) / 1e6
    assert v['lag_p99_ms.recent'] == float(np.percentile(newest, 99))
    assert (v['received_messages'], v['written_messages']) == (100, 98)


def test_lockstep_measures_no_lag():
    h = RecordHealth(realtime=False)
    h.sample(0, 10**18)
    assert not h.behind() and 'lag_max_ms' not in h.values(1, 1)
