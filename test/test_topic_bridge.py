"""fjr/TopicBridge: the hardware interface over the topic contract, against real drivers.

The bridge's lifecycle, ``read`` and ``write`` are called directly in a small loop, as the
controller manager calls them. The drivers: a minimal fake in this process (its own rclpy
context, spun by a thread), which can also misbehave, and ``examples/hardware_driver.py`` in a
process of its own. Nothing here is timed: every wait is for an event, bounded.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import threading
import time
from typing import Any

from conftest import stop_process, wait_for
import numpy as np
import pytest

from fjr_hardware.interface import HardwareError, HardwareInfo
from fjr_hardware.params import hardware_params
from fjr_hardware.topic_bridge import PLUGIN, TopicBridge
from fjr_hardware.topic_bridge_params import TOPIC_BRIDGE_SPECS
from fjr_msgs_py.cdr import decode_joint_state, encode_joint_state
from fjr_msgs_py.contract import command_topic, state_names

JOINTS = ('joint1', 'joint2', 'joint3')
PERIOD_NS = 1_000_000
DRIVER = Path(__file__).resolve().parents[1] / 'examples' / 'hardware_driver.py'
#: Wall bound [s] on start-up waits (discovery on a loaded machine).
WAIT_S = 60.0
#: The bridge's hardware parameter and the example's option for one command message per
#: answer (topic_based_ros2_control's joint_commands_topic); '' = one per joint.
COMBINED = '/joint_commands'
#: Lockstep: the fake driver re-sends a sample unanswered this long [s], as drivers do.
RESEND_S = 0.25


def _info(mode: str, **params: str) -> HardwareInfo:
    base = {'startup_timeout_s': str(WAIT_S), 'realtime.sample_timeout_s': '2.0'}
    base.update(params)
    return HardwareInfo(
        name='arm',
        plugin=PLUGIN,
        joint_names=JOINTS,
        parameters=base,
        control_period_s=PERIOD_NS / 1e9,
        mode=mode,
    )


def _bridge(ctx: Any, mode: str, **params: str) -> TopicBridge:
    hw = TopicBridge()
    hw.attach(ctx)
    hw.on_init(_info(mode, **params))
    hw.on_configure()
    hw.on_activate()
    return hw


class FakeDriver:
    """A driver on the contract in this process: its own context, node and spinning thread.

    Lockstep: sample k (stamp ``first_stamp + k * period``) once every joint answered k - 1.
    Real time: a sample every period stamped with the system clock (off the grid), until
    ``answers`` samples were answered by every joint (then it falls silent), or while
    ``paused`` is set (a driver blocked on its bus). Commands are recorded by stamp.
    """

    def __init__(
        self,
        mode: str,
        first_stamp: int = 0,
        answers: int = 10**9,
        reliable: bool = True,
        nan: bool = False,
        lose_first: bool = False,
        commands_topic: str = '',
    ) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from fjr_msgs_py.contract import STREAM_QOS
        from fjr_ros.ros import qos_profile

        self.mode, self.stamp, self.answers, self.nan = mode, first_stamp, answers, nan
        self.complete = 0  # samples every joint answered
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('plant', context=self.ctx)
        qos = qos_profile(STREAM_QOS)
        if not reliable:
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        self.pub = self.node.create_publisher(JointState, '/joint_states', qos)
        self.commands: dict[int, dict[str, float]] = {}
        self.published: list[tuple[int, np.ndarray]] = []
        self.lock = threading.Lock()
        # A recording fake: a reliable, deep reader in both modes, so that it loses nothing.
        record = qos_profile(STREAM_QOS)
        #: the command topics: one per joint, or ``commands_topic`` (every joint in one message)
        self.topics = [commands_topic] if commands_topic else [command_topic(j) for j in JOINTS]
        self.combined: list[tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray]] = []
        for j, topic in zip([None] if commands_topic else JOINTS, self.topics):
            self.node.create_subscription(
                JointState, topic, lambda data, j=j: self._on_command(j, data), record, raw=True
            )
        from diagnostic_msgs.msg import DiagnosticArray

        from fjr_msgs_py.contract import DIAGNOSTICS_QOS

        self.statuses: list[tuple[int, str, int, str]] = []  # (arrival [ns], name, level, text)
        self.node.create_subscription(
            DiagnosticArray,
            '/diagnostics',
            lambda m: self.statuses.extend(
                (time.time_ns(), st.name, int.from_bytes(st.level, 'little'), st.message)
                for st in m.status
            ),
            qos_profile(DIAGNOSTICS_QOS),
        )
        self.rng = np.random.default_rng(1)
        self.sent_at = 0.0
        self.resent = 0
        self.lose = len(JOINTS) if lose_first else 0  # commands to drop, as if lost
        self.started = False
        self.stop = False
        self.paused = threading.Event()
        self.node.create_timer(PERIOD_NS / 1e9 if mode == 'realtime' else 0.01, self._tick)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _publish(self) -> None:
        values = self.rng.normal(size=(3, 2 * len(JOINTS)))
        if self.nan:
            values[0, 1] = np.nan
        stamp = self.stamp if self.mode == 'lockstep' else time.time_ns()
        self.sent_at = time.monotonic()
        with self.lock:
            self.published.append((stamp, values))
        self.pub.publish(encode_joint_state(stamp, state_names(JOINTS), *values))

    def _tick(self) -> None:
        if not self.started:
            if self.pub.get_subscription_count() >= 1 and all(
                self.node.count_publishers(t) for t in self.topics
            ):
                self.started = True
                self._publish()
            return
        if self.mode == 'realtime' and self.complete < self.answers:
            if not self.paused.is_set():
                self._publish()
        elif self.mode == 'lockstep' and time.monotonic() - self.sent_at > RESEND_S:
            with self.lock:
                stamp, values = self.published[-1]
            self.resent += 1  # unanswered (a start-up race lost the answer): send it again
            self.sent_at = time.monotonic()
            self.pub.publish(encode_joint_state(stamp, state_names(JOINTS), *values))

    def _on_command(self, joint: str | None, data: bytes) -> None:
        """One joint's command, or (``joint`` None) the combined one: every joint by name."""
        msg = decode_joint_state(data)
        stamp, names, _, _, effort = msg
        if joint is None:
            self.combined.append(msg)
        else:
            assert names == [joint]
        if self.lose:
            self.lose -= 1 if joint else len(JOINTS)
            return
        with self.lock:
            got = self.commands.setdefault(stamp, {})
            got.update(zip(names, effort.tolist()))
            complete = len(got) == len(JOINTS)
            self.complete += complete
        if self.mode == 'lockstep' and complete and stamp == self.stamp:
            self.stamp += PERIOD_NS
            self._publish()

    def close(self) -> None:
        self.stop = True
        self.thread.join(10)
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def driver_factory():
    made: list[FakeDriver] = []

    def make(*args: Any, **kwargs: Any) -> FakeDriver:
        made.append(FakeDriver(*args, **kwargs))
        return made[-1]

    yield make
    for d in made:
        d.close()


@pytest.fixture
def bridges(rclpy_context):
    made: list[TopicBridge] = []

    def make(mode: str, **params: str) -> TopicBridge:
        made.append(_bridge(rclpy_context, mode, **params))
        return made[-1]

    yield make
    for hw in made:
        hw.on_cleanup()


def _sample_values(s: Any) -> np.ndarray:
    return np.stack(
        [
            np.concatenate([s.theta, s.theta_m]),
            np.concatenate([s.theta_dot, s.theta_m_dot]),
            np.concatenate([s.joint_torque, s.current]),
        ]
    )


# -- parameters (no ROS) ---------------------------------------------------------------------
def test_hardware_params_convert_and_name_the_bad_one():
    p = hardware_params(TOPIC_BRIDGE_SPECS, {'timeout_s': '2.5', 'node_name': 'b'}, PLUGIN)
    assert p['timeout_s'] == 2.5 and p['node_name'] == 'b'
    assert p['realtime.sample_timeout_s'] == 0.1  # the default
    for given, match in [
        ({'timeout': '1'}, 'unknown hardware parameter'),
        ({'timeout_s': 'soon'}, "'timeout_s': expected double"),
        ({'timeout_s': '0'}, r"'timeout_s': 0.0 outside"),
        ({'timeout_s': 'nan'}, 'not finite'),
    ]:
        with pytest.raises(ValueError, match=match):
            hardware_params(TOPIC_BRIDGE_SPECS, given, PLUGIN)


def test_bridge_checks_its_configuration_before_any_ros():
    hw = TopicBridge()
    with pytest.raises(ValueError, match='executor: must be one of events, single'):
        hw.on_init(_info('lockstep', executor='fast'))
    hw.on_init(_info('lockstep'))
    with pytest.raises(HardwareError, match='not configured'):
        hw.read(0, PERIOD_NS)


# -- against the in-test driver --------------------------------------------------------------
def test_lockstep_bridge_steps_with_the_driver(bridges, driver_factory):
    """read(t_k) returns exactly the driver's sample t_k; write answers it, bit for bit."""
    drv = driver_factory('lockstep')
    hw = bridges('lockstep')
    sent = {}
    for k in range(40):
        s = hw.read(k * PERIOD_NS, PERIOD_NS)
        assert s.stamp_ns == k * PERIOD_NS
        with drv.lock:
            stamp, values = drv.published[k]
        assert stamp == s.stamp_ns
        np.testing.assert_array_equal(_sample_values(s), values)
        v = np.array([0.1 * k, -0.2 * k, 1.0 / (k + 1)])
        hw.write(k * PERIOD_NS, PERIOD_NS, v)
        sent[s.stamp_ns] = v
    wait_for(lambda: len(drv.commands.get(39 * PERIOD_NS, {})) == 3, WAIT_S, 'the last answer')
    for stamp, v in sent.items():
        assert [drv.commands[stamp][j] for j in JOINTS] == v.tolist()
    assert hw.stats()['commands_sent'] == 3 * 40


def test_combined_commands_are_one_message_per_answer_every_joint_by_name(bridges, driver_factory):
    """``joint_commands_topic``: one JointState per answer -- name = the joints in order,
    effort = the voltages, position and velocity empty, stamped with the sample exactly --
    and no per-joint command from the bridge; a lost answer is sent again, the same."""
    drv = driver_factory('lockstep', lose_first=True, commands_topic=COMBINED)
    hw = bridges('lockstep', joint_commands_topic=COMBINED)
    assert not hw.publishes_commands
    assert [hw.node.count_publishers(command_topic(j)) for j in JOINTS] == [0, 0, 0]
    sent = {}
    for k in range(20):
        s = hw.read(k * PERIOD_NS, PERIOD_NS)
        v = np.array([0.1 * k, -0.2 * k, 1.0 / (k + 1)])
        hw.write(k * PERIOD_NS, PERIOD_NS, v)
        sent[s.stamp_ns] = v
    wait_for(lambda: len(drv.commands.get(19 * PERIOD_NS, {})) == 3, WAIT_S, 'the last answer')
    assert drv.resent >= 1 and hw.stats()['commands_resent'] >= 1
    for stamp, names, pos, vel, eff in drv.combined:
        assert names == list(JOINTS) and pos.size == 0 and vel.size == 0
        assert eff.tolist() == sent[stamp].tolist()
    assert sorted({m[0] for m in drv.combined}) == sorted(sent)
    assert hw.stats()['commands_sent'] == 20


@pytest.mark.parametrize(
    'topic, why',
    [
        ('joint_commands', 'must be absolute'),
        ('/joint commands', 'not a valid absolute topic name'),
        ('/joint_commands/', 'not a valid absolute topic name'),
        ('/joint_states', "a topic of the contract's own"),
        ('/joint2/voltage_command', "a topic of the contract's own"),
    ],
)
def test_a_bad_combined_command_topic_is_refused_at_init(topic, why):
    with pytest.raises(ValueError, match=f"'joint_commands_topic' = '{topic}': .*{why}"):
        TopicBridge().on_init(_info('lockstep', joint_commands_topic=topic))


def test_lockstep_answer_lost_is_sent_again_when_the_driver_resends(bridges, driver_factory):
    """The first answer is lost: the driver re-sends sample 0, the bridge answers it again."""
    drv = driver_factory('lockstep', lose_first=True)
    hw = bridges('lockstep')
    for k in range(5):
        s = hw.read(k * PERIOD_NS, PERIOD_NS)
        hw.write(k * PERIOD_NS, PERIOD_NS, np.full(3, float(k)))
    assert s.stamp_ns == 4 * PERIOD_NS
    assert drv.resent >= 1 and hw.stats()['commands_resent'] >= 3
    assert drv.commands[0] == {j: 0.0 for j in JOINTS}


def test_lockstep_stamps_not_starting_at_0_are_an_error(bridges, driver_factory):
    driver_factory('lockstep', first_stamp=1_700_000_000 * 10**9)  # a system-clock stamp
    hw = bridges('lockstep')
    with pytest.raises(HardwareError, match='stamps are simulated time and start at 0'):
        hw.read(0, PERIOD_NS)


def test_no_driver_is_an_error_naming_the_cause(bridges):
    hw = bridges('lockstep', startup_timeout_s='0.2')
    wait_for(
        lambda: not hw.node.count_publishers('/joint_states'),
        WAIT_S,
        "earlier tests' drivers to leave the graph",
    )
    with pytest.raises(HardwareError, match='no node publishes /joint_states'):
        hw.read(0, PERIOD_NS)


def test_a_best_effort_driver_is_named_in_lockstep(bridges, driver_factory):
    driver_factory('lockstep', reliable=False)
    hw = bridges('lockstep', startup_timeout_s='0.2')
    wait_for(lambda: hw.node.count_publishers('/joint_states'), WAIT_S, 'the driver in the graph')
    with pytest.raises(HardwareError, match='offer BEST_EFFORT'):
        hw.read(0, PERIOD_NS)


def test_a_second_publisher_of_samples_is_named(bridges, driver_factory, rclpy_context):
    import rclpy
    from sensor_msgs.msg import JointState

    other = rclpy.create_node('controller_manager', context=rclpy_context)
    try:
        other.create_publisher(JointState, '/joint_states', 10)
        hw = bridges('lockstep')
        wait_for(
            lambda: any(
                i.node_name == 'controller_manager'
                for i in hw.node.get_publishers_info_by_topic('/joint_states')
            ),
            WAIT_S,
            'the second publisher in the graph',
        )
        driver_factory('lockstep')
        with pytest.raises(
            HardwareError,
            match=r"publisher\(s\) \['controller_manager'\] "
            "besides the driver 'plant'",
        ):
            hw.read(0, PERIOD_NS)
    finally:
        other.destroy_node()


def test_a_non_finite_sample_is_a_hardware_error(bridges, driver_factory):
    driver_factory('lockstep', nan=True)
    hw = bridges('lockstep')
    with pytest.raises(HardwareError, match='malformed sample.*non-finite'):
        hw.read(0, PERIOD_NS)


def test_realtime_bridge_answers_the_newest_sample_then_names_a_silent_driver(
    bridges, driver_factory
):
    """Off-grid stamps are taken as they are; each command echoes its sample's stamp."""
    drv = driver_factory('realtime', answers=30)
    hw = bridges('realtime', **{'realtime.sample_timeout_s': '1.0'})
    stamps = []
    with pytest.raises(HardwareError, match='no new sample within realtime.sample_timeout_s'):
        while True:
            s = hw.read(time.time_ns(), PERIOD_NS)
            assert not stamps or s.stamp_ns > stamps[-1]  # never older than the previous
            stamps.append(s.stamp_ns)
            hw.write(time.time_ns(), PERIOD_NS, np.full(3, float(len(stamps))))
    with drv.lock:
        published = [st for st, _ in drv.published]
    assert set(stamps) <= set(published)
    wait_for(lambda: len(drv.commands.get(stamps[-1], {})) == 3, WAIT_S, 'the last answer')
    with drv.lock:  # every command answers a returned sample (best effort: some may be lost)
        assert set(drv.commands) <= set(stamps)
        for i, st in enumerate(stamps):
            assert drv.commands.get(st, {}) in ({}, {j: float(i + 1) for j in JOINTS})


def test_realtime_read_after_a_pause_of_the_loop_takes_what_arrived(bridges, driver_factory):
    """The sample timeout is on the driver's samples, not on the loop's own delay: a loop that
    comes back after more than ``realtime.sample_timeout_s`` (a manager starting its loop after
    its controllers) gets the samples that arrived meanwhile, not a "no new sample" fault."""
    drv = driver_factory('realtime')
    hw = bridges('realtime', **{'realtime.sample_timeout_s': '0.1'})
    first = hw.read(time.time_ns(), PERIOD_NS)
    hw.write(time.time_ns(), PERIOD_NS, np.zeros(3))
    with drv.lock:
        published = len(drv.published)
    time.sleep(0.3)  # the loop is busy elsewhere (the stimulus, not a synchronisation)
    # the driver published on meanwhile (waited for: a loaded machine may have held it)
    wait_for(lambda: len(drv.published) > published + 20, WAIT_S, 'the driver to publish on')
    again = hw.read(time.time_ns(), PERIOD_NS)
    assert again.stamp_ns > first.stamp_ns


def test_deactivate_and_error_answer_the_newest_sample_with_0_V(bridges, driver_factory):
    drv = driver_factory('lockstep')
    hw = bridges('lockstep')
    s = hw.read(0, PERIOD_NS)
    hw.write(0, PERIOD_NS, np.ones(3))
    s = hw.read(PERIOD_NS, PERIOD_NS)
    hw.on_error()  # after a read, before its write: 0 V answers that sample
    wait_for(lambda: len(drv.commands.get(s.stamp_ns, {})) == 3, WAIT_S, 'the 0 V answer')
    assert drv.commands[s.stamp_ns] == {j: 0.0 for j in JOINTS}
    assert drv.commands[0] == {j: 1.0 for j in JOINTS}


def test_realtime_deactivate_sends_0_V_answering_a_newer_sample(bridges, driver_factory):
    drv = driver_factory('realtime')
    # the 0 V must answer a sample newer than the one answered: wait for it as long as a
    # loaded machine may need (the default, 0.05 s, is for a robot's own period)
    hw = bridges('realtime', zero_wait_s=str(WAIT_S))
    s = hw.read(time.time_ns(), PERIOD_NS)
    hw.write(time.time_ns(), PERIOD_NS, np.ones(3))
    hw.on_deactivate()

    def zeros() -> list[int]:
        with drv.lock:
            return [
                st
                for st, c in drv.commands.items()
                if st > s.stamp_ns and c == {j: 0.0 for j in JOINTS}
            ]

    assert wait_for(zeros, WAIT_S, 'the 0 V commands')


def test_driver_error_on_diagnostics_is_a_hardware_fault(bridges, driver_factory):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from fjr_msgs_py.contract import DIAGNOSTICS_QOS
    from fjr_ros.ros import qos_profile

    drv = driver_factory('lockstep')
    hw = bridges('lockstep')
    hw.read(0, PERIOD_NS)
    pub = drv.node.create_publisher(DiagnosticArray, '/diagnostics', qos_profile(DIAGNOSTICS_QOS))
    wait_for(lambda: pub.get_subscription_count() >= 1, WAIT_S, 'the bridge on /diagnostics')
    pub.publish(
        DiagnosticArray(
            status=[
                DiagnosticStatus(
                    level=DiagnosticStatus.ERROR,
                    name='plant',
                    message='amplifier 2 over temperature',
                )
            ]
        )
    )
    hw.write(0, PERIOD_NS, np.zeros(3))
    with pytest.raises(HardwareError, match="driver 'plant' reports ERROR.*over temperature"):
        while True:  # the fault is raised by the first read after it arrived
            hw.read(PERIOD_NS, PERIOD_NS)


def test_on_error_from_the_watchdog_while_read_blocks_latches_0_V(bridges, driver_factory):
    """The manager's I/O watchdog calls on_error from its thread while read waits for a
    silent driver: no exception (the executor the loop spins is not spun again), and every
    sample published after on_error returned is answered with 0 V, also what the loop writes.
    """
    from fjr_manager.watchdog import IoWatchdog

    drv = driver_factory('realtime')
    hw = bridges('realtime', **{'realtime.sample_timeout_s': str(WAIT_S)})
    fired: list[int] = []
    errors: list[BaseException] = []

    def on_fired(call: str) -> None:
        try:
            hw.on_error()
        except BaseException as exc:  # noqa: BLE001 - what the watchdog path must not do
            errors.append(exc)
        fired.append(time.time_ns())  # a sample stamped later was published after the latch

    wd = IoWatchdog(2_000_000_000, on_fired)  # 2 s: the driver pauses until it fires
    stop = threading.Event()
    armed = threading.Event()  # once the driver answers (its discovery is not watched)
    watching = threading.Event()  # the loop has armed once: every read from now on is watched
    loop_errors: list[BaseException] = []

    def loop() -> None:  # the manager's loop: read (watched), write
        try:
            while not stop.is_set():
                watched = armed.is_set()
                if watched:
                    wd.arm('read')
                    watching.set()
                hw.read(time.time_ns(), PERIOD_NS)
                if watched:
                    wd.disarm()
                hw.write(time.time_ns(), PERIOD_NS, np.ones(3))
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            loop_errors.append(exc)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        wait_for(lambda: drv.complete >= 20, WAIT_S, 'answered samples')
        armed.set()
        wait_for(watching.is_set, WAIT_S, 'the loop watched')
        drv.paused.set()  # silent: the loop's next read blocks
        wait_for(lambda: fired, WAIT_S, 'the watchdog')
        drv.paused.clear()

        def zeros_after() -> list[int]:
            with drv.lock:
                return [st for st, c in drv.commands.items() if st > fired[0] and len(c) == 3]

        wait_for(lambda: len(zeros_after()) >= 5, WAIT_S, 'answers after on_error')
    finally:
        stop.set()
        wd.stop()
        thread.join(WAIT_S)
    assert errors == [] and loop_errors == []
    with drv.lock:
        after = {st: c for st, c in drv.commands.items() if st > fired[0]}
        before = [c for st, c in drv.commands.items() if st < fired[0]]
    assert all(c == {j: 0.0 for j in JOINTS} for c in after.values()), after
    assert {j: 1.0 for j in JOINTS} in before


# -- against examples/hardware_driver.py in its own process ----------------------------------
def _start_example(mode: str, duration: float, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            str(DRIVER),
            '--mode',
            mode,
            '--duration',
            str(duration),
            '--wait-for',
            'topic_bridge',
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _summary(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 0, out + err
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize('commands', ['', COMBINED], ids=['per_joint', 'combined'])
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_bridge_drives_the_example_driver(bridges, mode, commands):
    proc = _start_example(mode, 0.3, *(['--joint-commands-topic', commands] if commands else []))
    try:
        hw = bridges(mode, joint_commands_topic=commands)
        assert hw.publishes_commands == (not commands)  # combined: the manager publishes them
        writes = 0
        if mode == 'lockstep':
            # the driver's record of what its motors received (<joint>_applied), passed on
            # in JointSample.applied: the voltage written for the previous sample, and its sum
            v, volt_seconds = np.zeros(len(JOINTS)), np.zeros(len(JOINTS))
            for k in range(301):
                s = hw.read(k * PERIOD_NS, PERIOD_NS)
                assert s.applied is not None
                np.testing.assert_array_equal(s.applied.volts, v)
                np.testing.assert_allclose(s.applied.volt_seconds, volt_seconds, rtol=1e-12)
                assert np.all(s.applied.since_ns <= s.stamp_ns)
                v = -0.01 * s.theta_m_dot
                volt_seconds = volt_seconds + v * (PERIOD_NS / 1e9)
                hw.write(k * PERIOD_NS, PERIOD_NS, v)
                writes += 1
        else:
            with pytest.raises(HardwareError, match='no new sample within realtime.sample_t'):
                while True:  # until the driver is done and exits: it falls silent
                    s = hw.read(time.time_ns(), PERIOD_NS)
                    assert s.applied is not None and np.all(s.applied.since_ns <= s.stamp_ns)
                    hw.write(time.time_ns(), PERIOD_NS, -0.01 * s.theta_m_dot)
                    writes += 1
        summary = _summary(proc)
    finally:
        stop_process(proc)
    assert summary['unknown_stamps'] == 0, summary  # every command answers a sample stamp
    assert summary['commands'] == (commands or 'per joint'), summary
    # one message per answer when combined, one per joint otherwise
    assert hw.stats()['commands_sent'] == writes * (1 if commands else len(JOINTS))
    if mode == 'lockstep':
        assert summary['stamps_answered_by_all'] == 301, summary
        assert summary['received'] == {j: 301 for j in JOINTS}, summary
    else:
        # Each command the driver took answers a sample the bridge returned, once.
        assert all(0 < n <= writes for n in summary['received'].values()), (summary, writes)
        assert hw.stats()['samples_returned'] == writes


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_the_example_refuses_a_foreign_commander_on_the_combined_topic(
    bridges, rclpy_context, mode
):
    """A node other than the bridge publishes the combined command topic: the example
    driver puts 0 V on every motor and exits 6, naming it; the bridge itself is allowed."""
    import rclpy
    from sensor_msgs.msg import JointState

    intruder = rclpy.create_node('intruder', context=rclpy_context)
    try:
        intruder.create_publisher(JointState, COMBINED, 10)
        hw = bridges(mode, joint_commands_topic=COMBINED)
        wait_for(
            lambda: (
                {i.node_name for i in hw.node.get_publishers_info_by_topic(COMBINED)}
                >= {'intruder', 'topic_bridge'}
            ),
            WAIT_S,
            'both publishers of the combined topic in the graph',
        )
        proc = _start_example(mode, 0.3, '--joint-commands-topic', COMBINED)
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        intruder.destroy_node()
    assert proc.returncode == 6, out + err
    assert "foreign commander(s) ['intruder'] on /joint_commands" in err, err
    assert "'topic_bridge'" not in err.split('expected only')[0], err


def test_contract_page_lists_the_bridge_parameters():
    from fjr_params.spec import spec_table

    page = (Path(__file__).resolve().parents[1] / 'docs' / 'contract.md').read_text()
    assert spec_table(TOPIC_BRIDGE_SPECS) in page
