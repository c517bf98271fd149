"""Hardware faults in the control loop, injected by fjr/Faulty (ROS-free).

Every check of 0 V is on the applied-voltage record (the wrapped Mock's write log), never on
time: the first write after the faulty call is 0 V on the affected motors.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from fjr_hardware.faulty import Faulty
from fjr_hardware.interface import HardwareError, HardwareInfo
from fjr_hardware.loader import HardwareConfigError, load_hardware
from fjr_manager.loop import BadSampleError, ControlLoop, DeadlineError, NonFiniteSampleError

NAMES = ('joint1', 'joint2', 'joint3')
PNS = 1_000_000
V = 7.0


class _Constant:
    def __init__(self, v=V):
        self.v = v

    def reference(self, stamp_ns):
        return 0.0, 0.0

    def update(self, inputs, reference, dt):
        if callable(self.v):
            return self.v(inputs)
        return self.v


def _faulty(**params):
    hw = Faulty()
    hw.on_init(HardwareInfo('hw', 'fjr/Faulty', NAMES, parameters=params, control_period_s=0.001))
    hw.on_configure()
    hw.on_activate()
    return hw


def _loop(hw, controllers=None, **kw):
    return ControlLoop(hw, controllers or [_Constant() for _ in NAMES], period_ns=PNS, **kw)


def _run_until_fault(loop, error, steps=20):
    with pytest.raises(error):
        for k in range(steps):
            loop.step(k * PNS)
    return k


def _written(hw):
    return [w[1].tolist() for w in hw.writes]


@pytest.mark.parametrize(
    'params,error,kind,joints',
    [
        ({'fault.read_error_at': 4}, HardwareError, 'read_error', list(NAMES)),
        ({'fault.write_error_at': 4}, HardwareError, 'write_error', list(NAMES)),
        (
            {'fault.nan_at': 4, 'fault.joint': 'joint2'},
            NonFiniteSampleError,
            'non_finite',
            ['joint2'],
        ),
        ({'fault.past_at': 4}, BadSampleError, 'past_sample', list(NAMES)),
    ],
)
def test_each_hardware_fault_puts_0_v_on_every_motor_at_once(params, error, kind, joints):
    hw = _faulty(**params)
    loop = _loop(hw)
    k = _run_until_fault(loop, error)
    assert k == 4 and loop.fault_kind == kind and loop.fault_joints == joints
    written = _written(hw)
    assert written[:4] == [[V] * 3] * 4  # the good steps
    assert written[4:] == [[0.0] * 3]  # the next write after the fault: 0 V
    for j in joints:
        assert j in loop.fault or kind in ('read_error', 'write_error')


def test_a_frozen_joint_is_a_fault_after_frozen_periods_repeats():
    """joint3's encoder replays read 5 from read 5 on: repeat 3 (read 8) is the fault."""
    hw = _faulty(**{'fault.frozen_at': 5, 'fault.joint': 'joint3'})
    ramp = [_Constant(lambda i: i.theta + 1.0) for _ in NAMES]  # every sample moves
    loop = _loop(hw, ramp, frozen_periods=3)
    k = _run_until_fault(loop, BadSampleError)
    assert k == 8 and loop.fault_kind == 'frozen' and loop.fault_joints == ['joint3']
    assert 'joint3' in loop.fault and 'joint1' not in loop.fault
    assert _written(hw)[-1] == [0.0] * 3 and len(hw.writes) == 9
    # off by default: the same run goes on
    hw = _faulty(**{'fault.frozen_at': 5, 'fault.joint': 'joint3'})
    loop = _loop(hw, [_Constant(lambda i: i.theta + 1.0) for _ in NAMES])
    for k in range(20):
        loop.step(k * PNS)
    assert loop.fault is None


@pytest.mark.parametrize(
    'params,kind,held',
    [
        ({'fault.nan_at': 4, 'fault.joint': 'joint2'}, 'non_finite', 1),
        ({'fault.frozen_at': 1, 'fault.joint': 'joint3'}, 'frozen', 2),
    ],
)
def test_hold_faulty_joints_zeroes_only_the_faulty_joint_and_goes_on(params, kind, held):
    """A per-joint fault with ``hold_faulty_joints``: 0 V on that joint's motor in the write
    of the faulty sample and every write after it, latched; the others keep their voltage."""
    hw = _faulty(**params)
    ramp = [_Constant(lambda i: i.theta + 1.0) for _ in NAMES]  # every sample moves
    loop = _loop(hw, ramp, frozen_periods=3, hold_faulty_joints=True)
    for k in range(20):
        loop.step(k * PNS)
    assert loop.fault is None and loop.fault_kind == kind
    assert list(loop.held) == [NAMES[held]] == loop.held_hardware
    assert 'held at 0 V' in loop.held[NAMES[held]]
    volts = np.array(_written(hw))
    first = 4  # nan_at = 4; frozen from read 1: repeats at reads 2, 3, 4
    assert np.all(volts[:first, held] != 0.0) and np.all(volts[first:, held] == 0.0)
    others = [j for j in range(3) if j != held]
    assert np.all(volts[:, others] != 0.0)


def test_hold_faulty_joints_zeroes_every_motor_when_every_joint_is_faulty():
    hw = _faulty(**{'fault.nan_at': 4})  # every joint
    loop = _loop(hw, hold_faulty_joints=True)
    assert _run_until_fault(loop, NonFiniteSampleError) == 4
    assert loop.held == {} and loop.fault_joints == list(NAMES)
    assert _written(hw)[-1] == [0.0] * 3


def test_a_joint_at_rest_at_0_v_is_not_frozen():
    """Repeats count only while the motor is driven: a Mock at 0 V echoes the same sample
    every period (a real joint at rest reads the same too), which is no fault."""
    hw = _faulty(**{'fault.frozen_at': 1})
    loop = _loop(hw, [_Constant(0.0) for _ in NAMES], frozen_periods=3)
    for k in range(20):
        loop.step(k * PNS)
    assert loop.fault is None and hw.reads == 20
    hw = _faulty(**{'fault.frozen_at': 1})
    loop = _loop(hw, [_Constant(0.0), _Constant(0.0), _Constant(V)], frozen_periods=3)
    _run_until_fault(loop, BadSampleError)
    assert loop.fault_joints == ['joint3']


def test_the_deadline_holds_from_the_first_sample_on():
    """The first read may wait for the hardware's start-up (a driver's first sample)."""
    hw = _faulty(**{'fault.read_block_at': 0, 'fault.block_s': 0.05})
    loop = _loop(hw, deadline_ns=10 * PNS)
    for k in range(5):
        loop.step(k * PNS)
    assert loop.fault is None and loop.watchdog is not None and not loop.watchdog.fired_calls
    loop.close()


def test_a_call_that_returns_past_the_deadline_is_a_fault():
    hw = _faulty(**{'fault.write_block_at': 3, 'fault.block_s': 0.05})
    loop = _loop(hw, deadline_ns=10 * PNS)
    k = _run_until_fault(loop, DeadlineError)
    assert k == 3 and loop.fault_kind == 'deadline' and 'write' in loop.fault
    # the blocked write reaches the Mock when it returns, on_error's 0 V right after it (and
    # the watchdog's 0 V during the block, when its thread got the CPU in time)
    written = _written(hw)
    assert written[:4] == [[V] * 3] * 4 or written[:5] == [[V] * 3] * 3 + [[0.0] * 3, [V] * 3]
    assert written[-1] == [0.0] * 3 and written.count([V] * 3) == 4
    loop.close()


def test_a_call_that_does_not_return_is_zeroed_by_the_watchdog_while_it_blocks():
    """The read blocks until released: the watchdog's on_error writes 0 V meanwhile."""
    hw = _faulty(**{'fault.read_block_at': 3, 'fault.block_s': -1})
    fired = threading.Event()
    reports = []
    loop = _loop(
        hw, deadline_ns=20 * PNS, on_watchdog=lambda what: (reports.append(what), fired.set())
    )
    errors = []

    def run():
        try:
            for k in range(10):
                loop.step(k * PNS)
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    t = threading.Thread(target=run)
    t.start()
    assert fired.wait(30), 'the watchdog did not fire'
    assert hw.blocked.is_set()  # still blocked: the 0 V came through the separate path
    assert _written(hw) == [[V] * 3] * 3 + [[0.0] * 3]
    assert 'hardware read' in reports[0] and 'has not returned' in reports[0]
    hw.release()
    t.join(30)
    assert isinstance(errors[0], DeadlineError) and loop.fault_kind == 'deadline'
    loop.close()


def test_faulty_wraps_any_plugin_and_refuses_bad_options():
    hw = load_hardware(
        'fjr/Faulty',
        joint_names=NAMES,
        control_period_s=1e-3,
        mode='lockstep',
        parameters={'faulty.plugin': 'fjr/Mock', 'amps_per_volt': 2.0},
    )
    hw.write(0, PNS, np.ones(3))
    np.testing.assert_array_equal(hw.read(PNS, PNS).current, 2 * np.ones(3))
    for bad, said in (
        ({'fault.nope': 1}, 'unknown parameter'),
        ({'fault.joint': 'joint9'}, 'joint9'),
        ({'volts': 1}, 'unknown parameter'),
        ({'faulty.plugin': 'fjr/Nope'}, 'fjr/Nope'),
    ):
        with pytest.raises((HardwareConfigError, ValueError), match=said):
            load_hardware(
                'fjr/Faulty',
                joint_names=NAMES,
                control_period_s=1e-3,
                mode='lockstep',
                parameters=bad,
            )


@pytest.mark.parametrize('v', ['raise', float('nan')])
def test_a_failing_controller_holds_its_joint_at_0_v_while_the_others_go_on(v):
    def bad(inputs):
        if inputs.stamp >= 3 * PNS:
            if v == 'raise':
                raise ZeroDivisionError('boom')
            return v
        return V

    hw = _faulty()
    loop = _loop(
        hw,
        [_Constant(), _Constant(bad), _Constant()],
        on_controller_fault='hold_joint',
        hold_unanswered=True,
    )
    for k in range(8):
        res = loop.step(k * PNS)
    assert loop.fault is None and list(loop.held) == ['joint2']
    assert ('boom' if v == 'raise' else 'non-finite') in loop.held['joint2']
    assert _written(hw) == [[V] * 3] * 3 + [[V, 0.0, V]] * 5
    assert res.answered == [True, False, True] and loop.forced_zero() == [False, True, False]


def test_a_failing_controller_stops_the_loop_by_default():
    hw = _faulty()
    loop = _loop(hw, [_Constant(), _Constant(float('inf')), _Constant()])
    with pytest.raises(ArithmeticError):
        loop.step(0)
    assert loop.fault_kind == 'controller_non_finite' and loop.fault_joints == ['joint2']
    assert _written(hw) == [[0.0] * 3]


def test_the_emergency_stop_latches_0_v_until_reset():
    hw = _faulty()
    loop = _loop(hw, hold_unanswered=True)
    for k in range(3):
        loop.step(k * PNS)
    ok, said = loop.emergency_stop()
    assert ok and 'step 3' in said
    assert _written(hw)[-1] == [0.0] * 3  # at once
    for k in range(3, 8):
        assert loop.step(k * PNS).voltages.tolist() == [0.0] * 3
    assert loop.reset_emergency_stop()[0] and not loop.reset_emergency_stop()[0]
    loop.step(8 * PNS)
    assert _written(hw) == [[V] * 3] * 3 + [[0.0] * 3] * 6 + [[V] * 3]
