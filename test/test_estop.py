"""The emergency stop's latch (fjr_msgs_py.estop): the contract docs/safety.md states."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from fjr_msgs_py.estop import EmergencyStop


def test_trigger_latches_until_reset_and_refuses_commands_meanwhile():
    e = EmergencyStop()
    assert e.admits(0) and not e.engaged and e.status()['emergency_stop'] == 'released'
    ok, msg = e.trigger(12)
    assert ok and e.engaged and e.stop_step == 12 and '0 V on every motor from step 12' in msg
    assert not e.admits(13) and not e.admits(10_000)  # latched: no command gets through
    ok, msg = e.trigger(40)  # a second trigger changes nothing
    assert ok and 'already engaged since step 12' in msg and e.stop_step == 12 and e.stops == 1
    ok, msg = e.reset(50)
    assert ok and not e.engaged and e.reset_step == 50
    assert not e.admits(50)  # a command answering a sample from before the reset
    assert e.admits(51)
    assert e.ignored_commands == 3
    ok, msg = e.reset(60)
    assert not ok and 'not engaged' in msg
    assert e.status() == {
        'emergency_stop': 'released',
        'emergency_stop_step': 12,
        'emergency_stop_reset_step': 50,
        'emergency_stop_ignored_commands': 3,
        'emergency_stops': 1,
    }


@given(
    st.lists(
        st.tuples(st.sampled_from(['trigger', 'reset', 'command']), st.integers(0, 1000)),
        max_size=40,
    )
)
def test_no_command_is_admitted_while_engaged(ops):
    e = EmergencyStop()
    for op, k in ops:
        if op == 'trigger':
            assert e.trigger(k)[0] and e.engaged
        elif op == 'reset':
            was = e.engaged
            assert e.reset(k)[0] == was and not e.engaged
        else:
            engaged = e.engaged
            admitted = e.admits(k)
            assert not (engaged and admitted)
            assert admitted == (not engaged and k > e.reset_step)
