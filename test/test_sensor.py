"""The sensor model: quantisation, noise, velocities by differences (fjr_robot.sensor)."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from fjr_robot.errors import PlantParameterError
from fjr_robot.sensor import SensorParams, measure_kernel

N = 3


def _measure(sp: SensorParams, states: list[np.ndarray], eps: float = 1e-3) -> np.ndarray:
    prev = np.zeros(2 * N)
    out = []
    for k, x in enumerate(states):
        m = np.empty(5 * N)
        measure_kernel(x, prev, sp.packed(), k, eps, m)
        out.append(m)
    return np.array(out)


def _states(count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=5 * N) for _ in range(count)]


def test_ideal_sensors_report_the_state():
    xs = _states(5)
    assert_allclose(_measure(SensorParams(), xs), np.array(xs), rtol=0, atol=0)
    assert SensorParams().ideal and not SensorParams(counts_per_rev=10).ideal


def test_quantisation_and_differences():
    sp = SensorParams(counts_per_rev=1000, velocity='difference')
    xs = _states(4)
    m = _measure(sp, xs)
    q = 2 * math.pi / 1000
    for block in (slice(0, N), slice(2 * N, 3 * N)):
        counts = m[:, block] / q
        assert_allclose(counts, np.round(counts), atol=1e-9)
        assert np.all(np.abs(m[:, block] - np.array(xs)[:, block]) <= q / 2 + 1e-15)
    assert_allclose(m[0, N : 2 * N], 0.0)  # no difference at step 0
    assert_allclose(m[1:, N : 2 * N], np.diff(m[:, :N], axis=0) / 1e-3, rtol=1e-12)
    assert_allclose(m[1:, 3 * N : 4 * N], np.diff(m[:, 2 * N : 3 * N], axis=0) / 1e-3, rtol=1e-12)
    assert_allclose(m[:, 4 * N :], np.array(xs)[:, 4 * N :], rtol=0)  # Ia as it is


def test_noise_is_seeded_gaussian_of_the_stated_sigma():
    zeros = [np.zeros(5 * N) for _ in range(20_000)]
    a = _measure(SensorParams(noise_rad=0.01, seed=5), zeros)
    b = _measure(SensorParams(noise_rad=0.01, seed=5), zeros)
    c = _measure(SensorParams(noise_rad=0.01, seed=6), zeros)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    noise = a[:, [*range(N), *range(2 * N, 3 * N)]]
    # 120 000 draws: the sample mean and sigma of a correct generator are this close
    assert abs(noise.mean()) < 1e-4 and abs(noise.std() / 0.01 - 1) < 0.01
    assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 0.02  # channels independent


@pytest.mark.parametrize(
    'kw,match',
    [
        (dict(counts_per_rev=-1), 'encoder_counts_per_rev'),
        (dict(noise_rad=-1.0), 'noise_rad'),
        (dict(velocity='guess'), 'velocity'),
        (dict(seed=-2), 'seed'),
    ],
)
def test_bad_sensor_parameters(kw, match):
    with pytest.raises(PlantParameterError, match=match):
        SensorParams(**kw)


def test_graph_with_sensors_equals_simulate(tmp_path, ros_domain_id):
    from fjr_bag.bag_read import read_run
    from fjr_bringup.graph import run_graph
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    sc = load_scenario(
        'sim1',
        [
            'sensor.encoder_counts_per_rev=4096',
            'sensor.velocity=difference',
            'sensor.noise_rad=1e-4',
        ],
    )
    res = run_graph(
        sc,
        tmp_path / 'graph',
        duration=0.3,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    graph, offline = read_run(res.bag), read_run(simulate(sc, tmp_path / 'off', 0.3).bag)
    np.testing.assert_array_equal(graph.theta, offline.theta)
    np.testing.assert_array_equal(graph.theta_m_dot, offline.theta_m_dot)
    np.testing.assert_array_equal(graph.voltage, offline.voltage)
