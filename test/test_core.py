"""The plant's step loop (fjr_plant/core.py): voltage switches within a period."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal

from fjr_plant.core import PlantCore
from fjr_sim.scenario import load_scenario


def test_plant_advance_switch_limits() -> None:
    """A switch at offset 0 is the new voltage held over the period, one at offset ε the old
    one (bit for bit); offsets outside [0, ε] are clipped to it."""
    s = load_scenario('sim1')
    params, eps = s.plant_params(), s.control_period
    warm = PlantCore(params, eps)
    for _ in range(30):
        warm.advance(np.array([5.0, -3.0, 2.0]))
    v_old, v_new = np.array([5.0, -3.0, 2.0]), np.array([-4.0, 6.0, 1.5])

    def step(
        v: np.ndarray, switches: list[tuple[float, int, float]] = ()
    ) -> tuple[bytes, np.ndarray]:
        core = PlantCore(params, eps, x0=warm.x)
        v_end = core.advance(v, switches)
        assert core.k == 1
        return core.x.tobytes(), v_end

    def all_at(offset: float) -> list[tuple[float, int, float]]:
        return [(offset, j, float(v_new[j])) for j in range(3)]

    held_new, v = step(v_new)
    assert_array_equal(v, v_new)
    held_old, v = step(v_old)
    assert_array_equal(v, v_old)
    assert held_new != held_old
    for offset in (0.0, -1e-3, -1.0):  # at the start, or clipped to it
        x, v = step(v_old, all_at(offset))
        assert x == held_new, offset
        assert_array_equal(v, v_new)
    for offset in (eps, 1.5 * eps, 1.0):  # at the end, or clipped to it
        x, v = step(v_old, all_at(offset))
        assert x == held_old, offset
        assert_array_equal(v, v_new)  # in force from t_{k+1} on
    mid, v = step(v_old, all_at(0.5 * eps))
    assert mid not in (held_new, held_old)
    assert_array_equal(v, v_new)
    # One joint's switch at 0 is that joint's new voltage held; a later switch at the same
    # instant overrides an earlier one.
    v_one = v_old.copy()
    v_one[1] = v_new[1]
    assert step(v_old, [(0.0, 1, 99.0), (0.0, 1, float(v_new[1]))])[0] == step(v_one)[0]
