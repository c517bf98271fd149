"""The compiled-block path of the lockstep controller manager (fjr_bringup/manager_blocks.py).

Its graph-level identity with ``fjr simulate`` (both paths, a divergence inside a block) is in
test_manager.py; here: the statistics of a block equal those of its steps one by one.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from fjr_manager.stats import LoopStats

PERIOD = 1_000_000


def _stats() -> LoopStats:
    return LoopStats(['a', 'b'], PERIOD, jump_v=2.0, chatter_from_s=0.003)


@settings(max_examples=40, deadline=None)
@given(
    blocks=st.lists(st.integers(1, 12), min_size=1, max_size=4),
    gap=st.integers(0, 3),
    each=st.integers(1, 2 * PERIOD),
    seed=st.integers(0, 2**16),
)
def test_a_block_counts_as_its_steps_one_by_one(blocks, gap, each, seed):
    rng = np.random.default_rng(seed)
    one, block = _stats(), _stats()
    k, t = 0, 10**9
    for b in blocks:
        stamps = (k + np.arange(b)) * PERIOD
        v = rng.uniform(-5, 5, (b, 2))
        for i in range(b):
            one.record(int(stamps[i]), t + i * each, t + i * each + each, each, v[i], True)
        block.record_block(stamps.astype(np.int64), t, each, v)
        k, t = k + b + gap, t + (b + gap) * each + 17
    assert one.values() == block.values()
    np.testing.assert_array_equal(one.jumps, block.jumps)
