"""SimPlant's compiled real-time read (fjr_plant/read_kernel.py) is the Python path, bit for bit.

:func:`fjr_plant.piecewise.integrate_events_compiled` (one Numba call for the periods since
the last read) against the reference :func:`fjr_plant.piecewise.integrate_events` with the
sensors sampling after each period: random switch instants, joints and voltages over several
reads of several periods, ideal and non-ideal sensors, a disturbance that switches within
the run, and divergence (the same error, the state, record and sensors left at the last good
step). ``np.testing.assert_array_equal``: the same bits.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_array_equal
import pytest

from fjr_jit.jit import LazyKernel
from fjr_msgs_py.convert import period_ns
from fjr_plant import read_kernel
from fjr_plant.core import PlantCore
from fjr_plant.hardware import SimPlant
from fjr_plant.piecewise import AppliedRecord, integrate_events, integrate_events_compiled
from fjr_robot.errors import PlantDivergedError
from fjr_robot.params import DisturbanceParams
from fjr_robot.sensor import SensorParams
from fjr_sim.scenario import load_scenario

SC = load_scenario('sim1')
PARAMS = SC.plant_params()
EPS = SC.control_period
PNS = period_ns(EPS)
N = PARAMS.n

SENSORS = {
    'ideal': SensorParams(),
    'noisy_difference': SensorParams(
        counts_per_rev=4096, noise_rad=1e-4, velocity='difference', seed=7
    ),
    'quantised': SensorParams(counts_per_rev=1000, velocity='measured'),
}


def _params(sensor: str, on_time_periods: float, current_bound: float | None) -> Any:
    """sim1's plant with another sensor model, a disturbance switching every few periods
    and, optionally, a current bound the run may cross (divergence)."""
    bounds = (
        PARAMS.bounds
        if current_bound is None
        else dataclasses.replace(PARAMS.bounds, current_a=current_bound)
    )
    return dataclasses.replace(
        PARAMS,
        sensor=SENSORS[sensor],
        disturbance=DisturbanceParams(
            amplitude=2.5, period=4 * EPS, on_time=on_time_periods * EPS
        ),
        bounds=bounds,
    )


def _state(core: PlantCore, rec: AppliedRecord) -> tuple[Any, ...]:
    return (
        core.k,
        core.x.copy(),
        core.measured().copy(),
        core.previous_measurement,
        rec.table.copy(),
    )


def _assert_same(a: tuple[Any, ...], b: tuple[Any, ...]) -> None:
    assert a[0] == b[0]
    for x, y in zip(a[1:], b[1:]):
        assert_array_equal(x, y)


def _run(integrate: Any, params: Any, reads: list[tuple[int, list[Any]]]) -> list[Any]:
    """Each read: its events appended, then integrate to its step; what each read left."""
    core = PlantCore(params, EPS)
    rec = AppliedRecord(N)
    v = np.zeros(N)
    events: list[tuple[float, int, float]] = []
    seen: list[Any] = []
    for k_due, new in reads:
        events.extend(new)
        try:
            v = integrate(core, v, events, k_due, rec)
            err = None
        except PlantDivergedError as exc:
            err = str(exc)
        seen.append((v.copy(), list(events), err, _state(core, rec)))
        if err is not None:
            break
    return seen


def _reference(core: PlantCore, v: np.ndarray, events: Any, k_due: int, rec: Any) -> Any:
    return integrate_events(
        core, v, events, k_due, after_period=lambda _p: core.measured(), applied=rec
    )


def _compiled(core: PlantCore, v: np.ndarray, events: Any, k_due: int, rec: Any) -> Any:
    return integrate_events_compiled(core, v, events, k_due, rec)


@st.composite
def _reads(draw: Any) -> list[tuple[int, list[tuple[float, int, float]]]]:
    """Reads of 0-4 periods each, with 0-6 writes per read at instants from one period
    before the read's first period (offsets clipped to 0) to past its end (taken by a later
    read), some exactly on the grid."""
    out = []
    k = 0
    last = 0
    for _ in range(draw(st.integers(1, 5))):
        k_due = k + draw(st.integers(0, 4))
        ns = []
        for _ in range(draw(st.integers(0, 6))):
            if draw(st.booleans()):
                t = draw(st.integers(max(0, k - 1) * PNS, (k_due + 1) * PNS))
            else:
                t = draw(st.integers(max(0, k - 1), k_due + 1)) * PNS
            ns.append(t)
        new = []
        for t in sorted(ns):
            at = max(t / 1e9, last / 1e9)  # as SimPlant.write keeps them in time order
            last = max(last, t)
            volts = draw(st.floats(-24.0, 24.0, allow_nan=False, allow_subnormal=False))
            new.append((at, draw(st.integers(0, N - 1)), volts))
        out.append((k_due, new))
        k = k_due
    return out


@settings(max_examples=60, deadline=None)
@given(
    reads=_reads(),
    sensor=st.sampled_from(sorted(SENSORS)),
    on_time=st.sampled_from([0.0, 1.0, 1.5, 2.0, 4.0]),
    current_bound=st.one_of(st.none(), st.floats(0.0, 0.5)),
)
def test_compiled_read_is_the_python_path_bit_for_bit(reads, sensor, on_time, current_bound):
    params = _params(sensor, on_time, current_bound)
    want = _run(_reference, params, reads)
    got = _run(_compiled, params, reads)
    assert len(got) == len(want)
    for (gv, gev, gerr, gst), (wv, wev, werr, wst) in zip(got, want):
        assert gerr == werr
        assert gev == wev
        assert_array_equal(gv, wv)
        _assert_same(gst, wst)


def test_a_divergence_raises_the_python_paths_error_at_the_last_good_step():
    """Not only some random case: full voltage from the middle of the third period of a
    read of five against a current bound of 1 A (sim1 reaches 4.6 A) diverges there; the
    same error, state and record as the Python path (k = 2), the events of the periods
    integrated taken, the failing period's too, the later ones left."""
    params = _params('noisy_difference', 2.0, 1.0)
    events = [(2.5 * EPS, j, 24.0) for j in range(N)] + [(4.5 * EPS, 0, 1.0)]
    seen = {}
    for name, integrate in (('ref', _reference), ('compiled', _compiled)):
        core, rec = PlantCore(params, EPS), AppliedRecord(N)
        left = list(events)
        with pytest.raises(PlantDivergedError) as exc:
            integrate(core, np.zeros(N), left, 5, rec)
        seen[name] = (str(exc.value), left, _state(core, rec))
    assert seen['ref'][2][0] == 2 and 'current_a' in seen['ref'][0]
    assert seen['ref'][1] == events[N:]
    assert seen['compiled'][:2] == seen['ref'][:2]
    _assert_same(seen['compiled'][2], seen['ref'][2])


@pytest.mark.parametrize('sensor', ['ideal', 'noisy_difference'])
def test_simplant_read_is_compiled_and_loaded_before_the_loop(sensor):
    """The read's kernel is made when the SimPlant is (configure), with the types the loop
    calls it with: the reads compile nothing more; their samples are the Python path's."""
    params = _params(sensor, 2.0, None)
    hw = SimPlant.from_params(params, EPS, 'realtime')
    kernel = read_kernel.events_kernel
    assert not isinstance(kernel, LazyKernel)
    compiled = len(kernel.signatures)
    ref = SimPlant.from_params(params, EPS, 'realtime')
    ref.compiled_read = False  # the Python path
    t0 = 10**12
    rng = np.random.default_rng(3)
    for plant in (hw, ref):
        plant.read(t0, PNS)
    for i in range(1, 30):
        at = t0 + (i - 1) * PNS + np.sort(rng.integers(0, 2 * PNS, 3))
        volts = rng.normal(0.0, 5.0, (3, N))
        late = int(rng.integers(0, 2))
        for plant in (hw, ref):
            for t, v in zip(at, volts):
                plant.write(int(t), PNS, v, joints=(int(t) % N,))
        a, b = (plant.read(t0 + (i + late) * PNS, PNS) for plant in (hw, ref))
        assert a.stamp_ns == b.stamp_ns
        for f in ('theta', 'theta_dot', 'theta_m', 'theta_m_dot', 'current', 'joint_torque'):
            assert_array_equal(getattr(a, f), getattr(b, f))
        assert a.applied is not None and b.applied is not None
        for f in ('volt_seconds', 'volts', 'since_ns'):
            assert_array_equal(getattr(a.applied, f), getattr(b.applied, f))
        assert_array_equal(hw.pending_voltage, ref.pending_voltage)
    assert len(kernel.signatures) == compiled
