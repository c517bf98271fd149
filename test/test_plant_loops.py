"""The plant node's ROS-free run and loops (fjr_plant.run, .lockstep, .realtime), without ROS.

A :class:`FakePlant` implements the node's I/O primitives with lists; the loops then run
exactly as in the node, driving their ``fjr/SimPlant`` through read / write, and what they
integrate is compared with a PlantCore stepped by hand.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
import pytest

from fjr_hardware.interface import AppliedVoltage, JointSample
from fjr_msgs_py.cdr import JointStateReader, encode_joint_state
from fjr_msgs_py.contract import ERROR, OK, WARN, command_topic
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.estop import EmergencyStop
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import ForeignPublisher
from fjr_plant import realtime as realtime_module
from fjr_plant.core import PlantCore
from fjr_plant.hardware import SimPlant
from fjr_plant.lockstep import LockstepLoop
from fjr_plant.piecewise import integrate_events
from fjr_plant.realtime import RealtimeLoop
from fjr_plant.run import PlantRun
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_sim.scenario import load_scenario

SC = load_scenario('sim1')
PARAMS = SC.plant_params()
EPS = SC.control_period
PNS = period_ns(EPS)
NAMES = list(PARAMS.joint_names)


class FakeTimer:
    def __init__(self, callback: Callable[[], None]) -> None:
        self.callback = callback

    def time_until_next_call(self) -> int | None:
        return 0


class FakeGuard:
    foreign: list[ForeignPublisher] = []


class FakePlant(PlantRun):
    """A PlantRun whose I/O goes to lists."""

    def __init__(
        self, mode: str = 'lockstep', n_steps: int = 0, params: Any = PARAMS, **p: Any
    ) -> None:
        self.hw = SimPlant.from_params(
            params, EPS, 'realtime' if mode == 'realtime' else 'lockstep'
        )
        self.names = NAMES
        self.mode = mode
        self.eps, self.period_ns, self.n_steps = EPS, PNS, n_steps
        self.p = PlantNodeParams.from_values(
            {**SC.plant_node().to_dict(), 'lockstep.min_subscribers': 1, **p}, ranges=False
        )
        self._readers = {j: JointStateReader([j], command_topic(j), exact=True) for j in NAMES}
        self.rejected = 0
        self.finished = None
        self.started = False
        self.wall0 = self._last_progress = 0.0
        self.estop = EmergencyStop()
        self.guard = FakeGuard()  # type: ignore[assignment]
        self.foreign_policy = 'stop'
        self.loop = LockstepLoop(self) if mode == 'lockstep' else RealtimeLoop(self)
        self.samples: list[tuple[int, np.ndarray]] = []
        self.sent: list[JointSample] = []
        self.applied: list[AppliedVoltage | None] = []
        self.clock: list[int] = []
        self.status: list[tuple[int, str, dict[str, Any]]] = []
        self.logs: list[tuple[int, str]] = []
        self.timers: list[FakeTimer] = []
        self.subscribers, self.silent = 1, []

    def publish_sample(self, sample: JointSample) -> None:
        self.samples.append((sample.stamp_ns, self.hw.core.x.copy()))
        self.sent.append(sample)
        self.applied.append(sample.applied)

    def publish_clock(self, stamp: int) -> None:
        self.clock.append(stamp)

    def publish_status(self, stamp: int, level: int, message: str, values: dict[str, Any]) -> None:
        self.status.append((level, message, values))

    def flush(self, timeout_s: float) -> None:
        pass

    def log(self, level: int, message: str) -> None:
        self.logs.append((level, message))

    def warn(self, message: str) -> None:
        self.logs.append((WARN, message))

    def reject(self, why: str) -> None:
        self.rejected += 1

    def ros_now_ns(self) -> int:
        return 10**18

    def start_timer(self, period_s: float, callback: Callable[[], None]) -> FakeTimer:
        self.timers.append(FakeTimer(callback))
        return self.timers[-1]

    def matches(self) -> tuple[int, list[str]]:
        return self.subscribers, self.silent


def command(stamp: int, joint: str, v: float) -> bytes:
    return encode_joint_state(stamp, [joint], effort=[v])


def answer(plant: FakePlant, stamp: int, volts: np.ndarray) -> None:
    for i, j in enumerate(NAMES):
        plant._on_command(i, command(stamp, j, float(volts[i])))


@pytest.fixture(autouse=True)
def steady_clock(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """The real-time loop's steady clock [s], standing still unless a test moves it.

    The tests make periods due by moving the loop's ``wall0``; a clock that ran on would add
    periods whenever the machine is slow between two ticks (it did, in ``make stress``).
    """
    now = [1000.0]
    monkeypatch.setattr(realtime_module, 'time', SimpleNamespace(monotonic=lambda: now[0]))
    return now


def started(plant: FakePlant) -> FakePlant:
    plant._on_watchdog()  # the graph is "ready" (FakePlant.matches)
    assert plant.started
    return plant


def test_lockstep_integrates_each_complete_set_of_commands_as_the_core_does():
    plant = started(FakePlant())
    ref = PlantCore(PARAMS, EPS)
    rng = np.random.default_rng(3)
    assert plant.samples[0][0] == 0 and plant.clock == [0]
    for k in range(5):
        volts = rng.uniform(-3, 3, len(NAMES))
        for i, j in enumerate(NAMES[:-1]):  # all but the last: no step yet
            plant._on_command(i, command(k * PNS, j, float(volts[i])))
        assert plant.hw.core.k == k
        plant._on_command(len(NAMES) - 1, command(k * PNS, NAMES[-1], float(volts[-1])))
        ref.advance(volts)
        assert plant.hw.core.k == k + 1
        np.testing.assert_array_equal(plant.hw.core.x, ref.x)
    assert [s for s, _ in plant.samples] == [k * PNS for k in range(6)] == plant.clock
    assert plant.rejected == 0


def test_lockstep_rejects_a_future_stamp_and_ignores_a_late_one():
    plant = started(FakePlant())
    answer(plant, 0, np.zeros(len(NAMES)))
    plant._on_command(0, command(0, NAMES[0], 1.0))  # late answer to sample 0: not counted
    assert plant.rejected == 0 and plant.loop.commands == {}
    plant._on_command(0, command(5 * PNS, NAMES[0], 1.0))
    plant._on_command(0, b'\x00\x01garbage')
    plant._on_command(0, command(PNS, NAMES[0], 1e6))  # beyond limits.command_v
    assert plant.rejected == 3 and plant.loop.commands == {} and plant.hw.core.k == 1


def test_lockstep_watchdog_retransmits_then_times_out():
    plant = FakePlant(**{'lockstep.retransmit_period_s': 0.1, 'lockstep.startup_timeout_s': 1.0})
    plant.started = True
    plant.loop.start(0.0)
    plant._on_command(0, command(0, NAMES[0], 0.5))
    assert plant.loop.commands == {0: 0.5}
    plant.loop.watchdog(0.05)
    assert len(plant.samples) == 1
    plant.loop.watchdog(0.2)
    assert len(plant.samples) == 2 and plant.loop.retransmits == 1
    assert plant.samples[1][0] == 0 and plant.clock == [0, 0]
    plant.loop.watchdog(1.5)
    assert plant.finished is not None and plant.finished.code == ExitCode.NO_COMMAND
    assert f'no command from {", ".join(NAMES[1:])} for step 0' in str(plant.finished)
    assert plant.status[-1][0] == ERROR and plant.logs[-1][0] == ERROR


def test_lockstep_run_ends_after_n_steps_and_emergency_stop_zeroes_the_period():
    plant = started(FakePlant(n_steps=3))
    ref = PlantCore(PARAMS, EPS)
    volts = np.full(len(NAMES), 2.0)
    answer(plant, 0, volts)
    ref.advance(volts)
    ok, message = plant.emergency_stop()
    assert ok and 'from step 1' in message and plant.status[-1][0] == ERROR
    answer(plant, PNS, volts)
    ref.advance(np.zeros(len(NAMES)))
    np.testing.assert_array_equal(plant.hw.core.x, ref.x)
    ok, message = plant.reset()
    assert ok and 'reset at step 2' in message and plant.status[-1][0] == OK
    assert plant.reset()[0] is False  # not engaged any more
    answer(plant, 2 * PNS, volts)
    assert plant.finished is None and plant.hw.core.k == 3
    answer(plant, 3 * PNS, volts)
    assert plant.finished is not None and plant.finished.code == 0 and plant.hw.core.k == 3
    assert plant.status[-1][2]['emergency_stops'] == 1


def test_graph_not_ready_ends_the_run_after_the_startup_timeout():
    plant = FakePlant(**{'lockstep.startup_timeout_s': 0.0})
    plant.subscribers, plant.silent = 0, [NAMES[1]]
    plant.wall0 = -1.0
    plant._on_watchdog()
    assert not plant.started and plant.finished is not None
    assert plant.finished.code == ExitCode.NOT_READY and NAMES[1] in str(plant.finished)
    assert '0 of 1 subscribers' in str(plant.finished)


def spy_writes(plant: FakePlant) -> list[tuple[int, list[float], Any]]:
    """The writes the loop makes to its hardware, as (time_ns, voltages, joints)."""
    writes: list[tuple[int, list[float], Any]] = []
    write = plant.hw.write

    def spy(time_ns: int, period_ns: int, voltages: np.ndarray, joints: Any = None) -> None:
        writes.append((time_ns, list(voltages), joints))
        write(time_ns, period_ns, voltages, joints)

    plant.hw.write = spy  # type: ignore[method-assign]
    return writes


def at(plant: FakePlant, clock: list[float], s: float) -> None:
    """Move the steady clock to ``s`` [s] after the loop's anchor (sample 0's instant)."""
    clock[0] = plant.loop.wall0 + s  # type: ignore[attr-defined]


def test_foreign_commander_stops_a_realtime_run_with_its_motor_at_zero():
    plant = FakePlant('realtime')
    plant.hw.write(0, PNS, np.ones(len(NAMES)))
    writes = spy_writes(plant)
    found = [ForeignPublisher(command_topic(NAMES[0]), '/intruder', 'not expected')]
    plant.on_foreign(found)
    assert writes[0][1:] == ([0.0] * len(NAMES), [0])  # that motor first, then the run ends
    assert not plant.hw.pending_voltage.any()  # the end: the hardware deactivated, 0 V
    assert plant.finished is not None and plant.finished.code == ExitCode.FOREIGN_PUBLISHER
    plant = FakePlant('realtime')
    plant.foreign_policy = 'warn'
    plant.on_foreign(found)
    assert plant.finished is None and plant.status[-1][0] == ERROR


def test_realtime_accepts_only_new_answers_to_published_samples():
    plant = started(FakePlant('realtime'))
    plant.timers[0].callback()  # the first tick: sample 0, anchored on the timer
    loop = plant.loop
    assert isinstance(loop, RealtimeLoop) and loop.published_k == 0
    t0 = loop.t0_ns
    assert plant.samples == [(t0, plant.samples[0][1])]
    writes = spy_writes(plant)
    plant._on_command(0, command(t0, NAMES[0], 1.0))
    plant._on_command(0, command(t0, NAMES[0], 1.0))  # answered already
    plant._on_command(1, command(t0 + PNS, NAMES[1], 1.0))  # not published
    plant._on_command(1, command(t0 + 1, NAMES[1], 1.0))  # off the grid
    assert plant.rejected == 3 and loop.last_cmd_k[:2] == [0, -1]
    assert [(w[0], w[1][0], w[2]) for w in writes] == [(t0, 1.0, (0,))]


def switched_run(clock: list[float]) -> FakePlant:
    """A real-time run: joint 0 commanded 2 V at 0.4 ε, joint 1 −1 V at 1.5 ε (answers to
    sample 0), then a tick at 3 ε."""
    plant = started(FakePlant('realtime', **{'realtime.command_timeout_s': 1.0}))
    plant.timers[0].callback()
    t0 = plant.loop.t0_ns  # type: ignore[attr-defined]
    at(plant, clock, 0.4 * EPS)
    plant._on_command(0, command(t0, NAMES[0], 2.0))
    at(plant, clock, 1.5 * EPS)
    plant._on_command(1, command(t0, NAMES[1], -1.0))
    at(plant, clock, 3 * EPS)  # three periods are due
    plant.timers[0].callback()
    return plant


def test_realtime_tick_integrates_the_periods_due_with_the_commands_as_switches(steady_clock):
    plant = switched_run(steady_clock)
    loop = plant.loop
    assert isinstance(loop, RealtimeLoop)
    ref = PlantCore(PARAMS, EPS)
    v = ref.advance(np.zeros(len(NAMES)), [(4 * PNS // 10 / 1e9, 0, 2.0)])
    v = ref.advance(v, [(3 * PNS // 2 / 1e9 - EPS, 1, -1.0)])
    ref.advance(v)
    assert plant.hw.core.k == 3 and loop.missed == 2 and loop.published_k == 3
    np.testing.assert_array_equal(plant.hw.core.x, ref.x)
    assert loop.late == [0, 1] + [0] * (len(NAMES) - 2)


def test_realtime_samples_carry_what_the_motors_received(steady_clock):
    """The record published with each real-time sample (``<joint>_applied``): joint 0 at
    2 V from 0.4 ε, joint 1 at −1 V from 1.5 ε, joint 2 at 0 V from sample 0; three periods
    later ∫ v dt is each voltage times the time since it took effect. Lockstep samples
    carry none (each command acts from its sample on: the lockstep bags stay as they were)."""
    assert started(FakePlant()).applied == [None]
    plant = switched_run(steady_clock)
    t0 = plant.loop.t0_ns  # type: ignore[attr-defined]
    first = plant.applied[0]
    assert first is not None and not first.volt_seconds.any() and not first.volts.any()
    np.testing.assert_array_equal(first.since_ns, [t0] * len(NAMES))
    got = plant.applied[-1]
    assert got is not None and plant.samples[-1][0] == t0 + 3 * PNS
    want = np.zeros(len(NAMES))
    want[:2] = [2.0 * 2.6 * EPS, -1.0 * 1.5 * EPS]
    np.testing.assert_allclose(got.volt_seconds, want, rtol=1e-12)
    np.testing.assert_array_equal(got.volts[:2], [2.0, -1.0])
    since = [t0 + 4 * PNS // 10, t0 + 3 * PNS // 2] + [t0] * (len(NAMES) - 2)
    np.testing.assert_array_equal(got.since_ns, since)


def test_realtime_record_says_a_stale_motor_is_at_0_v_from_its_period_on(steady_clock):
    plant = started(FakePlant('realtime', **{'realtime.command_timeout_s': 0.0}))
    plant.timers[0].callback()
    loop = plant.loop
    assert isinstance(loop, RealtimeLoop)
    at(plant, steady_clock, 0.5 * EPS)
    answer(plant, loop.t0_ns, np.full(len(NAMES), 3.0))
    at(plant, steady_clock, EPS)
    plant.timers[0].callback()  # period 0: the commands at 0.5 ε (no timeout before p = 1)
    at(plant, steady_clock, 2 * EPS)
    plant.timers[0].callback()  # period 1: 0 V by the timeout, from its start
    got = plant.applied[-1]
    assert got is not None and not got.volts.any()
    np.testing.assert_allclose(got.volt_seconds, [3.0 * 0.5 * EPS] * len(NAMES), rtol=1e-12)
    np.testing.assert_array_equal(got.since_ns, [loop.t0_ns + PNS] * len(NAMES))


def test_realtime_zeroes_a_motor_whose_command_is_stale(steady_clock):
    plant = started(FakePlant('realtime', **{'realtime.command_timeout_s': 0.0}))
    plant.timers[0].callback()
    loop = plant.loop
    assert isinstance(loop, RealtimeLoop)
    answer(plant, loop.t0_ns, np.ones(len(NAMES)))  # at sample 0's instant: 1 V in period 0
    at(plant, steady_clock, 2 * EPS)
    plant.timers[0].callback()
    ref = PlantCore(PARAMS, EPS)
    ref.advance(np.ones(len(NAMES)), [(0.0, j, 1.0) for j in range(len(NAMES))])
    ref.advance(np.zeros(len(NAMES)))
    assert plant.hw.core.k == 2 and not plant.hw.pending_voltage.any()
    np.testing.assert_array_equal(plant.hw.core.x, ref.x)
    assert loop.stale == NAMES and loop.stale_steps == [1] * len(NAMES)
    level, message, values = plant.status[-1]
    assert level == WARN and message.startswith('0 V (stale command)')
    assert values['stale_command_joints'] == ','.join(NAMES) and values['step'] == 1
    assert loop.health()[0] == WARN and plant.logs[-1][0] == WARN


def test_realtime_emergency_stop_is_a_0_v_write_of_every_motor_at_its_instant(steady_clock):
    plant = started(FakePlant('realtime', **{'realtime.command_timeout_s': 1.0}))
    plant.timers[0].callback()
    loop = plant.loop
    assert isinstance(loop, RealtimeLoop)
    answer(plant, loop.t0_ns, np.full(len(NAMES), 2.0))
    at(plant, steady_clock, 0.25 * EPS)
    ok, message = plant.emergency_stop()
    assert ok and 'from step 1' in message
    at(plant, steady_clock, 1.5 * EPS)
    plant.timers[0].callback()
    answer(plant, loop.stamp_of(1), np.full(len(NAMES), 2.0))  # not admitted: stopped
    at(plant, steady_clock, 2 * EPS)
    plant.timers[0].callback()
    ref = PlantCore(PARAMS, EPS)
    n = len(NAMES)
    v = ref.advance(
        np.zeros(n),
        [(0.0, j, 2.0) for j in range(n)] + [(PNS // 4 / 1e9, j, 0.0) for j in range(n)],
    )
    ref.advance(v)
    np.testing.assert_array_equal(plant.hw.core.x, ref.x)
    assert plant.hw.core.k == 2 and not plant.hw.pending_voltage.any()


def test_integrate_events_is_the_simplants_realtime_read():
    hw = SimPlant.from_params(PARAMS, EPS, mode='realtime')
    t0 = 10**12
    hw.read(t0, PNS)
    hw.write(t0 + PNS // 3, PNS, np.full(len(NAMES), 1.5))
    got = hw.read(t0 + 4 * PNS, PNS)
    ref = PlantCore(PARAMS, EPS)
    events = [(PNS // 3 / 1e9, j, 1.5) for j in range(len(NAMES))]
    integrate_events(ref, np.zeros(len(NAMES)), events, 4)
    assert got.stamp_ns == t0 + 4 * PNS and not events
    np.testing.assert_array_equal(hw.core.x, ref.x)


def test_realtime_late_tick_publishes_velocities_over_one_period(steady_clock):
    """A tick three periods late with a sensor model that differentiates (sim1_hardware):
    the published sample is the offline plant's at that step -- the sensors sample every
    period on the way (SimPlant's read), not three periods' motion over one ε."""
    params = load_scenario('sim1_hardware').plant_params()
    assert not params.sensor.ideal and list(params.joint_names) == NAMES
    plant = started(FakePlant('realtime', params=params, **{'realtime.command_timeout_s': 1.0}))
    plant.timers[0].callback()
    v = np.array([5.0, -3.0, 4.0])
    answer(plant, plant.loop.t0_ns, v)  # type: ignore[attr-defined]
    at(plant, steady_clock, 3 * EPS)
    plant.timers[0].callback()
    ref = PlantCore(params, EPS)
    ref.measured()
    ref.advance(np.zeros(3), [(0.0, j, v[j]) for j in range(3)])
    for _ in range(3):
        ref.measured()
        if ref.k < 3:
            ref.advance(v)
    got, want = plant.sent[-1], ref.sample()
    assert got.stamp_ns == plant.loop.t0_ns + 3 * PNS  # type: ignore[attr-defined]
    np.testing.assert_array_equal(got.theta_m_dot, want.theta_m_dot)
    np.testing.assert_array_equal(got.theta, want.theta)


def test_simplant_one_joint_write_switches_that_motor_only():
    """``write(..., joints)`` (the plant node's command of one joint): only that motor
    switches, at the write's instant; the others keep their voltage and their record."""
    n = len(NAMES)
    hw = SimPlant.from_params(PARAMS, EPS, mode='realtime')
    hw.write(0, PNS, np.full(n, 9.0), joints=(0,))  # before t_0: held from the start
    np.testing.assert_array_equal(hw.pending_voltage, [9.0] + [0.0] * (n - 1))
    t0 = 10**12
    hw.read(t0, PNS)
    hw.write(t0 + PNS // 4, PNS, np.ones(n))
    hw.write(t0 + PNS // 2, PNS, np.full(n, 3.0), joints=(1,))
    seen: list[int] = []
    hw.before_period = lambda p, v: seen.append(p)
    got = hw.read(t0 + 2 * PNS, PNS)
    ref = PlantCore(PARAMS, EPS)
    events = [(PNS // 4 / 1e9, j, 1.0) for j in range(n)] + [(PNS // 2 / 1e9, 1, 3.0)]
    integrate_events(ref, np.r_[9.0, np.zeros(n - 1)], events, 2)
    np.testing.assert_array_equal(hw.core.x, ref.x)
    assert seen == [0, 1] and got.applied is not None
    np.testing.assert_array_equal(got.applied.volts, [1.0, 3.0] + [1.0] * (n - 2))
    since = [t0 + PNS // 4, t0 + PNS // 2] + [t0 + PNS // 4] * (n - 2)
    np.testing.assert_array_equal(got.applied.since_ns, since)
    lock = SimPlant.from_params(PARAMS, EPS)
    lock.write(0, PNS, np.full(n, 2.0))
    lock.write(0, PNS, np.full(n, 5.0), joints=[n - 1])
    np.testing.assert_array_equal(lock.pending_voltage, [2.0] * (n - 1) + [5.0])


def test_integrate_events_hook_runs_before_each_period():
    core = PlantCore(PARAMS, EPS)
    seen: list[int] = []

    def zero_first(p: int, v: np.ndarray) -> None:
        seen.append(p)
        v[0] = 0.0

    v = integrate_events(core, np.ones(len(NAMES)), [], 3, zero_first)
    ref = PlantCore(PARAMS, EPS)
    for _ in range(3):
        ref.advance(np.r_[0.0, np.ones(len(NAMES) - 1)])
    assert seen == [0, 1, 2] and v[0] == 0.0
    np.testing.assert_array_equal(core.x, ref.x)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_shutdown_and_progress_reports(mode):
    plant = FakePlant(mode, **{'progress_period_s': 0.0})
    plant.on_shutdown()
    assert plant.status == []  # not started: nothing to report
    started(plant)
    plant.rejected = 2
    plant.progress()
    level, message, values = plant.status[-1]
    assert level == WARN and message.endswith('2 malformed message(s) ignored')
    assert 'real_time_factor' in values and plant.logs[-1][0] == OK
    plant.on_shutdown()
    assert plant.status[-1][1] == 'interrupted at step 0'


def _judged_run(clock: list[float], volts: Callable[[int], float], **p: Any) -> FakePlant:
    """A real-time run of 1.1 s, every sample answered 0.3 ε after it (joint 0: volts(k))."""
    n = 1100
    plant = started(FakePlant('realtime', n_steps=n, **p))
    plant.timers[0].callback()  # sample 0
    t0 = plant.loop.t0_ns  # type: ignore[attr-defined]
    for k in range(n):
        at(plant, clock, (k + 0.3) * EPS)
        answer(plant, t0 + k * PNS, np.array([volts(k)] + [1.0] * (len(NAMES) - 1)))
        at(plant, clock, (k + 1) * EPS)
        plant.timers[0].callback()
    assert plant.finished is not None
    return plant


def test_a_realtime_run_is_judged_on_the_thresholds_at_its_end(steady_clock):
    calm = _judged_run(steady_clock, lambda k: 1.0)
    assert calm.finished.code == 0 and 'threshold' not in str(calm.finished)
    loop = calm.loop
    assert isinstance(loop, RealtimeLoop)
    assert loop.judged()['served_fraction'] == 1.0 and loop.jumps == [0] * len(NAMES)
    # joint 0 switching ±5 V every period: 100 jumps in the 0.1 s after CHATTER_FROM_S
    chatter = _judged_run(steady_clock, lambda k: 5.0 * (-1) ** k)
    assert chatter.finished.code == ExitCode.THRESHOLDS
    assert 'chatter.jumps_per_s = 1000 > error threshold 50' in str(chatter.finished)
    assert chatter.loop.jumps[0] == 100  # type: ignore[attr-defined]
    off = _judged_run(
        steady_clock, lambda k: 5.0 * (-1) ** k, **{'thresholds.chatter_jumps_per_s.error': 0.0}
    )
    assert off.finished.code == 0  # off: only the warning is said
    assert 'chatter.jumps_per_s = 1000 > warn threshold 5' in str(off.finished)
