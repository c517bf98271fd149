"""The control loop core, the hardware classes and the plugin loader (ROS-free)."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_controller.trajectory import window_points
from fjr_hardware.interface import HardwareError, HardwareInfo, HardwareInterface, JointSample
from fjr_hardware.loader import REGISTRY, HardwareConfigError, describe, load_hardware, resolve
from fjr_hardware.mock import Mock
from fjr_manager.controllers import LawController, SharedReference
from fjr_manager.loop import ControlLoop, NonFiniteSampleError
from fjr_manager.stats import LoopStats
from fjr_msgs_py.contract import ERROR, OK, WARN
from fjr_msgs_py.reference import ReferenceTrack, grid_window
from fjr_plant.hardware import SimPlant
from fjr_robot.urdf import to_urdf
from fjr_rt.thresholds import Thresholds, verdict
from fjr_sim.fastsim import run_lockstep
from fjr_sim.scenario import load_scenario

NAMES = ('joint1', 'joint2', 'joint3')
PNS = 1_000_000
STEPS = 300


def _reference(scenario, steps):
    track = ReferenceTrack(list(scenario.joint_names))
    pos, vel = window_points(scenario.trajectory_params(), 0, steps + 1, scenario.control_period)
    track.add(grid_window(0, list(scenario.joint_names), 0, PNS, pos, vel))
    return SharedReference(track)


def _sim1_loop(hardware=None, steps=STEPS):
    sc = load_scenario('sim1')
    ref = _reference(sc, steps)
    hw = hardware or SimPlant.from_params(sc.plant_params(), sc.control_period)
    ctrls = [LawController(sc.law(j), ref, i) for i, j in enumerate(sc.joint_names)]
    return sc, ControlLoop(hw, ctrls, period_ns=PNS, eps=sc.control_period)


class _Constant:
    """A controller answering v [V] with the reference (0, 0)."""

    def __init__(self, v=1.5):
        self.v = v
        self.calls = 0

    def reference(self, stamp_ns):
        return 0.0, 0.0

    def update(self, inputs, reference, dt):
        self.calls += 1
        return self.v(inputs) if callable(self.v) else self.v


def _mock(**params):
    hw = Mock()
    hw.on_init(HardwareInfo('mock', 'fjr/Mock', NAMES, parameters=params, control_period_s=0.001))
    hw.on_configure()
    hw.on_activate()
    return hw


def test_the_loop_with_simplant_is_the_compiled_lockstep_loop():
    sc, loop = _sim1_loop()
    X, V = [], []
    for k in range(STEPS + 1):
        res = loop.step(k * PNS)
        s = res.sample
        X.append(np.concatenate([s.theta, s.theta_dot, s.theta_m, s.theta_m_dot, s.current]))
        V.append(res.voltages)
    arrays = run_lockstep(sc, STEPS)
    np.testing.assert_array_equal(np.array(X), arrays.x)
    np.testing.assert_array_equal(np.array(V), arrays.law[:, :, 0])


def test_simplant_from_its_urdf_alone_is_the_same_model():
    sc = load_scenario('sim1')
    params = sc.plant_params()
    hw = load_hardware(
        '', robot_description=to_urdf(params), control_period_s=0.001, mode='lockstep'
    )
    assert type(hw) is SimPlant
    assert hw.info.joint_names == NAMES
    assert hw.params.disturbance == params.disturbance
    assert hw.params.max_substep == params.max_substep
    np.testing.assert_allclose(hw.params.motor.R, params.motor.R)
    _, a = _sim1_loop(hw, 50)
    _, b = _sim1_loop(None, 50)
    for k in range(51):
        sa, sb = a.step(k * PNS).sample, b.step(k * PNS).sample
    np.testing.assert_allclose(sa.theta, sb.theta, rtol=1e-9, atol=1e-12)


def test_simplant_in_real_time_applies_each_write_at_its_instant():
    """Writes at the sample instants (offset 0) give lockstep's run; later ones lag."""
    sc = load_scenario('sim1')
    lock = SimPlant.from_params(sc.plant_params(), 0.001)
    rt = SimPlant.from_params(sc.plant_params(), 0.001, mode='realtime')
    late = SimPlant.from_params(sc.plant_params(), 0.001, mode='realtime')
    t0 = 5 * 10**9
    v = np.array([3.0, -2.0, 1.0])
    for k in range(20):
        a, b = lock.read(k * PNS, PNS), rt.read(t0 + k * PNS, PNS)
        c = late.read(t0 + k * PNS, PNS)
        assert b.stamp_ns == c.stamp_ns == t0 + k * PNS
        lock.write(k * PNS, PNS, v)
        rt.write(t0 + k * PNS, PNS, v)
        late.write(t0 + k * PNS + PNS // 2, PNS, v)
    np.testing.assert_allclose(b.theta_m, a.theta_m, rtol=1e-9)
    assert np.all(np.abs(c.theta_m) < np.abs(a.theta_m))
    # a read that comes late integrates the missed periods: the grid stamp of now
    s = rt.read(t0 + 23 * PNS + PNS // 3, PNS)
    assert s.stamp_ns == t0 + 23 * PNS


def test_mock_echoes_the_written_voltages():
    hw = _mock(amps_per_volt=0.5, rad_per_s_per_volt='2')
    v = np.array([1.0, -2.0, 4.0])
    s0 = hw.read(0, PNS)
    assert np.all(s0.current == 0) and np.all(s0.theta == 0)
    hw.write(0, PNS, v)
    s1 = hw.read(PNS, PNS)
    np.testing.assert_array_equal(s1.current, 0.5 * v)
    np.testing.assert_array_equal(s1.theta_dot, 2 * v)
    np.testing.assert_array_equal(s1.theta_m_dot, 2 * v)
    np.testing.assert_allclose(s1.theta, 2 * v * 1e-3)
    assert s1.stamp_ns == PNS
    np.testing.assert_array_equal(hw.writes[-1][1], v)


def test_the_loop_round_trips_commands_through_the_mock():
    hw = _mock()
    ctrls = [_Constant(lambda i: i.current + 1.0) for _ in NAMES]
    loop = ControlLoop(hw, ctrls, period_ns=PNS)
    for k in range(5):
        res = loop.step(k * PNS)
    # each step answers the echo of the last: v_k = Ia_k + 1 = v_{k-1} + 1
    np.testing.assert_array_equal(res.voltages, np.full(3, 5.0))
    assert [w[1][0] for w in hw.writes] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert loop.stats.values()['served_fraction'] == 1.0


def _zeros_written(hw):
    return np.array_equal(hw.writes[-1][1], np.zeros(3))


@pytest.mark.parametrize(
    'fault,error', [('read_error_at', HardwareError), ('nan_at', NonFiniteSampleError)]
)
def test_a_read_error_or_a_non_finite_sample_puts_0_v_on_every_motor(fault, error):
    hw = _mock(**{f'fault.{fault}': 3})
    loop = ControlLoop(hw, [_Constant(7.0) for _ in NAMES], period_ns=PNS)
    for k in range(3):
        loop.step(k * PNS)
    assert np.array_equal(hw.writes[-1][1], np.full(3, 7.0))
    with pytest.raises(error):
        loop.step(3 * PNS)
    assert _zeros_written(hw)
    assert loop.fault and (
        'read' in loop.fault if fault == 'read_error_at' else 'non-finite' in loop.fault
    )


def test_a_write_error_and_a_failing_controller_put_0_v_on_every_motor():
    hw = _mock(**{'fault.write_error_at': 2})
    loop = ControlLoop(hw, [_Constant(7.0) for _ in NAMES], period_ns=PNS)
    loop.step(0)
    loop.step(PNS)
    with pytest.raises(HardwareError):
        loop.step(2 * PNS)
    assert _zeros_written(hw) and 'write failed' in loop.fault

    def boom(inputs):
        raise ArithmeticError('non-finite law output')

    hw = _mock()
    loop = ControlLoop(hw, [_Constant(7.0), _Constant(boom), _Constant(7.0)], period_ns=PNS)
    with pytest.raises(ArithmeticError):
        loop.step(0)
    assert _zeros_written(hw) and 'joint2' in loop.fault


def test_a_non_finite_voltage_puts_0_v_on_every_motor():
    hw = _mock()
    loop = ControlLoop(
        hw, [_Constant(1.0), _Constant(float('nan')), _Constant(1.0)], period_ns=PNS
    )
    with pytest.raises(ArithmeticError):
        loop.step(0)
    assert _zeros_written(hw) and 'non-finite voltage' in loop.fault


def test_deactivate_puts_0_v_on_every_motor():
    hw = _mock()
    loop = ControlLoop(hw, [_Constant(7.0) for _ in NAMES], period_ns=PNS)
    loop.step(0)
    loop.deactivate()
    assert _zeros_written(hw)


def test_real_time_holds_then_zeroes_an_unanswered_motor():
    class NoReference(_Constant):
        def reference(self, stamp_ns):
            return None if stamp_ns >= 2 * PNS else (0.0, 0.0)

    hw = _mock()
    loop = ControlLoop(
        hw,
        [_Constant(1.0), NoReference(2.0), _Constant(3.0)],
        period_ns=PNS,
        hold_unanswered=True,
        command_timeout_ns=3 * PNS,
    )
    volts = [loop.step(k * PNS).voltages[1] for k in range(8)]
    assert volts == [2.0, 2.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0]
    v = loop.stats.values()
    assert v['served_periods'] == 2 and v['zeroed_periods.joint2'] == 3


def test_lockstep_step_refuses_a_missing_reference():
    class NoReference(_Constant):
        def reference(self, stamp_ns):
            return None

    hw = _mock()
    loop = ControlLoop(hw, [_Constant(), NoReference(), _Constant()], period_ns=PNS)
    with pytest.raises(LookupError, match='joint2'):
        loop.step(0)
    assert hw.n_writes == 0


def test_loop_statistics_and_thresholds():
    st = LoopStats(list(NAMES), PNS, jump_v=2.0, chatter_from_s=0.0)
    v = np.zeros(3)
    t = 0
    for k in (0, 1, 2, 5, 6):  # periods 3 and 4 missed
        v = v + (3.0 if k == 5 else 0.0)  # one jump of 3 V on every joint
        st.record(k * PNS, t, t + 200_000, 300_000, v, served=k != 6)
        t += PNS
    out = st.values()
    assert (out['periods'], out['steps'], out['missed_periods']) == (7, 5, 2)
    assert out['served_periods'] == 4 and out['served_fraction'] == pytest.approx(4 / 7)
    assert out['periodicity.mean_ms'] == pytest.approx(1.0)
    assert out['execution_time.max_ms'] == pytest.approx(0.2)
    assert out['latency.p99_ms'] == pytest.approx(0.3)
    assert out['chatter.jumps_per_s'] == pytest.approx(1 / 0.006)  # one jump in t0 … t6
    assert out['overruns'] == 0
    assert verdict(out, Thresholds(0, 0, 0, 0, 0, 0)) == (OK, [])
    level, said = verdict(out, Thresholds(0.9, 0.5, 0, 0, 0, 0))
    assert level == WARN and 'served_fraction' in said[0]
    level, said = verdict(out, Thresholds(0, 0, 0, 0.25, 0, 0))
    assert level == ERROR and any('latency.p99_ms' in s for s in said)
    late = LoopStats(list(NAMES), PNS, chatter_from_s=0.004)  # the jump at t5 counts, …
    early = LoopStats(list(NAMES), PNS, chatter_from_s=0.0055)  # … or not
    for st in (late, early):
        v = np.zeros(3)
        for k in (0, 1, 2, 5, 6):
            v = v + (3.0 if k == 5 else 0.0)
            st.record(k * PNS, k * PNS, k * PNS + 1, 1, v, served=True)
    assert late.jumps.tolist() == [1, 1, 1] and early.jumps.tolist() == [0, 0, 0]


# -- the plugin loader ------------------------------------------------------------------------
class NotHardware:
    pass


class Incomplete(HardwareInterface):
    pass


def test_bad_plugin_strings_are_refused_clearly():
    with pytest.raises(HardwareConfigError, match="unknown hardware plugin 'fjr/Nope'"):
        resolve('fjr/Nope')
    with pytest.raises(HardwareConfigError, match="cannot import module 'no_such_module'"):
        resolve('no_such_module:X')
    with pytest.raises(HardwareConfigError, match="has no 'Missing'"):
        resolve('test_manager_loop:Missing')
    with pytest.raises(HardwareConfigError, match='not a subclass'):
        resolve('test_manager_loop:NotHardware')
    with pytest.raises(HardwareConfigError, match='Incomplete'):
        load_hardware(
            'test_manager_loop:Incomplete',
            joint_names=NAMES,
            control_period_s=1e-3,
            mode='lockstep',
        )
    with pytest.raises(HardwareConfigError, match='unknown parameter'):
        load_hardware(
            'fjr/Mock',
            joint_names=NAMES,
            parameters={'volts': 1},
            control_period_s=1e-3,
            mode='lockstep',
        )
    with pytest.raises(HardwareConfigError, match='no joints'):
        load_hardware('fjr/Mock', control_period_s=1e-3, mode='lockstep')


def test_a_joint_mismatch_is_refused():
    sc = load_scenario('sim1')
    params = sc.node_params_for_graph()['plant']
    model = {k: v for k, v in params.items() if k != 'duration_s'}
    with pytest.raises(HardwareConfigError, match='joints'):
        load_hardware(
            'fjr/SimPlant',
            joint_names=('a', 'b', 'c'),
            parameters=model,
            control_period_s=1e-3,
            mode='lockstep',
        )
    with pytest.raises(HardwareConfigError, match='differ'):
        load_hardware(
            'fjr/Mock',
            joint_names=('a', 'b', 'c'),
            robot_description=to_urdf(sc.plant_params()),
            control_period_s=1e-3,
            mode='lockstep',
        )


def test_the_registry_and_the_robot_description_choose_the_class():
    assert REGISTRY['fjr/TopicBridge'] == 'fjr_hardware.topic_bridge:TopicBridge'
    assert resolve('fjr/Mock') is Mock
    assert resolve('fjr_hardware.mock:Mock') is Mock
    urdf = to_urdf(load_scenario('sim1').plant_params())
    d = describe(urdf)
    assert d.plugin == 'fjr/SimPlant' and d.joint_names == NAMES
    assert d.parameters['disturbance.amplitude_v'] == '1.0'
    # a parameter overrides the description's plugin (its SimPlant params are not passed)
    hw = load_hardware('fjr/Mock', robot_description=urdf, control_period_s=1e-3, mode='lockstep')
    assert type(hw) is Mock and hw.info.joint_names == NAMES
    assert isinstance(hw.read(0, PNS), JointSample)


class _Lifecycle(Mock):
    """A mock that records its lifecycle calls; ``fail`` names the ones that raise."""

    def __init__(self, fail=()):
        super().__init__()
        self.log, self.fail = [], set(fail)

    def _call(self, name):
        self.log.append(name)
        if name in self.fail:
            raise OSError(f'{name}: port gone')

    def on_deactivate(self):
        super().on_deactivate()
        self._call('deactivate')

    def on_cleanup(self):
        self._call('cleanup')


@pytest.mark.parametrize(
    'deactivate, fail, log, errors',
    [
        (True, (), ['deactivate', 'cleanup'], []),
        (False, (), ['cleanup'], []),
        (True, ('deactivate',), ['deactivate', 'cleanup'], ['deactivate']),
        (True, ('deactivate', 'cleanup'), ['deactivate', 'cleanup'], ['deactivate', 'cleanup']),
    ],
)
def test_release_after_a_fault_deactivates_and_cleans_up_whatever_raises(
    deactivate, fail, log, errors
):
    hw = _Lifecycle(fail)
    hw.on_init(_mock().info)
    hw.on_configure()
    hw.on_activate()
    loop = ControlLoop(hw, [_Constant() for _ in hw.info.joint_names], period_ns=1_000_000)
    loop.step(0)
    said = loop.release(deactivate=deactivate)
    assert hw.log == log
    assert [s.split(' failed')[0] for s in said] == [f'hardware {e}' for e in errors]
    assert all('port gone' in s for s in said)
    assert not loop.v.any()  # 0 V held
