"""The compiled offline loop (fjr_sim.fastsim) against the step-by-step loop it replaces.

The step-by-step loop (``simulate_to_bag``) runs the very objects the nodes run; the compiled
loop must write the same bag byte for byte, give the same Run as reading that bag back, and
fail where and how it fails.
"""

from __future__ import annotations

import filecmp
import json
from pathlib import Path

from conftest import RUN_ARRAYS
import numpy as np
import pytest

from fjr_bag.bag_read import read_run
from fjr_controller.errors import NonFiniteOutputError
from fjr_robot.errors import PlantDivergedError
from fjr_sim.metrics import run_metrics
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate, simulate_to_bag

CASES = {
    # window boundary at 0.5 s crossed; the default controller-state decimation
    'sim1': ('sim1', [], 0.6),
    'every-3': ('sim1', ['controller_state_every_n=3', 'kp=1e3'], 0.25),
    'no-states': ('sim1', ['controller_state_every_n=0'], 0.05),
    'eps-0.5ms': ('sim1', ['control_period_s=0.0005', 'window_s=0.1'], 0.3),
    'setpoint': ('sim5', [], 0.2),
    'cascade': ('sim1', ['controller=cascade'], 0.3),
    'composite-mixed': (
        'sim1',
        ['controller=composite', 'joint1_controller:controller=voltage'],
        0.3,
    ),
    'hardware-law': ('sim1_hardware', ['controller_state_every_n=1'], 0.3),
    'sensors': (
        'sim1',
        [
            'sensor.encoder_counts_per_rev=4096',
            'sensor.velocity=difference',
            'sensor.noise_rad=1e-4',
            'sensor.seed=3',
        ],
        0.3,
    ),
}
FAILING = {
    'plant-bounds': (['u_max_v=1e12', 'kp=1e9'], PlantDivergedError, 'diverged at t = 0.002'),
    'plant-non-finite': (['u_max_v=1e300', 'kp=1e150'], PlantDivergedError, 'non-finite'),
    'law-non-finite': (['kp=1e308', 'kd=1e308'], NonFiniteOutputError, 'U = inf'),
}


def _json(metrics: dict) -> str:
    """Metrics as text (NaN equal to NaN)."""
    return json.dumps(metrics, sort_keys=True)


def _same_bags(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        assert filecmp.cmp(a / name, b / name, shallow=False), name


@pytest.mark.parametrize('case', sorted(CASES))
def test_compiled_loop_writes_the_step_loops_bag(tmp_path, case):
    sid, sets, duration = CASES[case]
    sc = load_scenario(sid, sets)
    res = simulate(sc, tmp_path / 'fast', duration)
    simulate_to_bag(sc, tmp_path / 'slow' / 'bag', duration)
    _same_bags(res.bag, tmp_path / 'slow' / 'bag')
    # The metrics come from the arrays in memory: as if read back from the bag.
    back = run_metrics(read_run(res.bag))
    assert _json({k: v for k, v in res.metrics.items() if k != 'wall_s'}) == _json(back)


def test_run_from_arrays_equals_the_bag_read_back(tmp_path):
    from fjr_sim.fastsim import run_lockstep
    from fjr_sim.simulate import loop_settings, run_info

    sc = load_scenario('sim1', ['controller_state_every_n=4'])
    arrays = run_lockstep(sc, 300)
    simulate_to_bag(sc, tmp_path / 'bag', 0.3)
    back = read_run(tmp_path / 'bag')
    run = arrays.to_run(run_info(sc, 'offline', 0.3), tmp_path / 'bag', loop_settings(sc)[1])
    assert run.info == back.info and run.joint_names == back.joint_names
    for name in RUN_ARRAYS:
        np.testing.assert_array_equal(getattr(run, name), getattr(back, name), err_msg=name)
    assert sorted(run.controller_state) == sorted(back.controller_state)
    for name, values in back.controller_state.items():
        np.testing.assert_array_equal(run.controller_state[name], values, err_msg=name)


@pytest.mark.parametrize('case', sorted(FAILING))
def test_a_failing_run_fails_alike_and_keeps_what_was_run(tmp_path, case):
    sets, error, text = FAILING[case]
    sc = load_scenario('sim1', sets)
    with pytest.raises(error, match=text) as fast:
        simulate(sc, tmp_path / 'fast', 0.5)
    with pytest.raises(error) as slow:
        simulate_to_bag(sc, tmp_path / 'slow' / 'bag', 0.5)
    assert str(fast.value) == str(slow.value)
    _same_bags(tmp_path / 'fast' / 'bag', tmp_path / 'slow' / 'bag')


def test_no_bag_keeps_the_record_and_the_same_metrics(tmp_path):
    sc = load_scenario('sim1')
    with_bag = simulate(sc, tmp_path / 'bag', 0.2)
    seen = []
    without = simulate(
        sc, tmp_path / 'nobag', 0.2, bag=False, progress=lambda k, n, wall: seen.append((k, n))
    )
    assert without.bag is None and not (tmp_path / 'nobag' / 'bag').exists()
    assert seen and seen[-1] == (200, 200)
    assert _json({k: v for k, v in without.metrics.items() if k != 'wall_s'}) == _json(
        {k: v for k, v in with_bag.metrics.items() if k != 'wall_s'}
    )
    rec = np.load(tmp_path / 'nobag' / 'record.npz')
    run = read_run(with_bag.bag)
    np.testing.assert_array_equal(rec['theta'], run.theta)
    np.testing.assert_array_equal(rec['voltage'], run.voltage)
    np.testing.assert_array_equal(rec['t_s'], run.t)
    assert list(rec['joint_names']) == run.joint_names


def test_no_bag_with_the_latency_emulator(tmp_path):
    from fjr_sim.latency import LatencyModel

    res = simulate(
        load_scenario('sim1'),
        tmp_path / 'run',
        0.1,
        bag=False,
        latency=LatencyModel(latency_s=3e-4, jitter_s=1e-4, seed=2),
    )
    assert res.bag is None and not (tmp_path / 'run' / 'bag').exists()
    assert np.load(tmp_path / 'run' / 'record.npz')['theta'].shape == (101, 3)
