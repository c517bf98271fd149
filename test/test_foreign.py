"""Foreign publishers: the guard, the recorder's filter, and real graphs with an intruder."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import subprocess
import sys

from conftest import stop_process, wait_for
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from fjr_msgs_py.cdr import ContractEncoder
from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS, JOINT_STATES, command_topic
from fjr_msgs_py.guard import UNKNOWN_NODE_NAME, PublisherGuard
from fjr_record.record_filter import HOLD_PERIODS, StreamFilter

JOINTS = ['joint1', 'joint2', 'joint3']
PERIOD_NS = 1_000_000
INTRUDER = Path(__file__).with_name('foreign_publisher.py')


# -- the guard ------------------------------------------------------------------------------


@dataclass
class _Info:
    node_name: str
    node_namespace: str = '/'
    endpoint_gid: bytes = b''


class _FakeNode:
    def __init__(self, graph: dict[str, list[_Info]]) -> None:
        self.graph = graph

    def get_publishers_info_by_topic(self, topic: str) -> list[_Info]:
        return self.graph.get(topic, [])


class _FakeSub:
    def __init__(self, count: int) -> None:
        self.count = count

    def get_publisher_count(self) -> int:
        return self.count


def test_guard_names_foreign_publishers_seen_twice():
    graph = {'/joint_states': [_Info('plant')], '/joint2/voltage_command': [_Info('x')]}
    guard = PublisherGuard(
        _FakeNode(graph),
        {'/joint_states': ['plant'], '/joint2/voltage_command': ['joint2_controller']},
    )
    assert guard.check() == []  # first sight: could be an endpoint that is just leaving
    [found] = guard.check()
    assert (found.topic, found.node) == ('/joint2/voltage_command', '/x')
    assert 'expected joint2_controller' in str(found)
    assert guard.check() == []  # reported once
    # a second endpoint of the expected name (e.g. a killed process's, before its lease
    # ends, next to its restarted successor's) and one whose node is not discovered yet
    graph['/joint_states'] += [_Info('plant'), _Info(UNKNOWN_NODE_NAME, '')]
    assert guard.check() == [] and guard.check() == []
    graph['/joint_states'].append(_Info('intruder'))
    assert guard.check() == []
    [late] = guard.check()
    assert (late.topic, late.node) == ('/joint_states', '/intruder')


def test_guard_fully_qualified_names_and_clean():
    graph = {'/joint_states': [_Info('plant', '/robot')]}
    ok = PublisherGuard(_FakeNode(graph), {'/joint_states': ['/robot/plant']})
    wrong_ns = PublisherGuard(_FakeNode(graph), {'/joint_states': ['/other/plant']})
    for g in (ok, wrong_ns):
        g.check()
    assert ok.check() == [] and len(wrong_ns.check()) == 1
    assert ok.clean('/joint_states', _FakeSub(1))
    assert not ok.clean('/joint_states', _FakeSub(2))
    assert ok.clean('/not/guarded', _FakeSub(9))


def test_guard_a_lone_foreign_publisher_is_not_clean():
    """A flood matched before the expected publisher exists has the expected count alone."""
    graph = {'/joint_states': [_Info('flood')]}
    guard = PublisherGuard(_FakeNode(graph), {'/joint_states': ['plant']})
    assert not guard.clean('/joint_states', _FakeSub(1))
    graph['/joint_states'] = [_Info(UNKNOWN_NODE_NAME, '')]  # not discovered: by the count
    assert guard.clean('/joint_states', _FakeSub(1))
    graph['/joint_states'] = [_Info('flood')]  # ... and looked up again
    assert not guard.clean('/joint_states', _FakeSub(1))
    graph['/joint_states'] = [_Info('plant')]
    assert guard.clean('/joint_states', _FakeSub(1))
    graph['/joint_states'] = [_Info('flood')]  # the same count is not looked up again
    assert guard.clean('/joint_states', _FakeSub(1))
    assert not guard.clean('/joint_states', _FakeSub(0))  # a new count: looked up again
    assert not guard.clean('/joint_states', _FakeSub(2))


# -- the recorder's filter ------------------------------------------------------------------

ENC = ContractEncoder(JOINTS, [f for f, _ in CONTROLLER_STATE_FIELDS])
CMD = command_topic('joint2')


class _Sample:
    def __init__(self, value: float) -> None:
        z = np.full(3, value)
        self.theta = self.theta_dot = self.theta_m = self.theta_m_dot = z
        self.current = self.joint_torque = z


def _state(k: int, value: float = 0.0) -> bytes:
    return ENC.state(k * PERIOD_NS, _Sample(value + 1e-3 * k))


def test_filter_a_malformed_clean_sample_does_not_set_the_grid():
    """Garbage written as the graph's own before the topic turned dirty (its publisher's node
    not yet discovered) leaves the grid to the first well-formed sample."""
    filt = StreamFilter(JOINTS, PERIOD_NS, 'realtime')
    t0 = 1_234_567  # the run's grid, off the garbage's stamp 0
    assert filt.clean(JOINT_STATES, 0, b'\x00\x01\x00\x00garbage') == [
        (0, b'\x00\x01\x00\x00garbage')
    ]
    filt.clean(JOINT_STATES, t0, ENC.state(t0, _Sample(0.0)))
    later = t0 + 3 * PERIOD_NS
    filt.dirty(JOINT_STATES, later, ENC.state(later, _Sample(0.1)), now_ns=10**18)
    assert filt.t0_ns == t0 and not filt.report.suspect


def _run(filt: StreamFilter, events: list[tuple[str, int, bytes]]) -> dict[tuple[str, int], bytes]:
    """Feed dirty-topic messages; what would be written, by (topic, stamp)."""
    out: dict[tuple[str, int], bytes] = {}
    for topic, stamp, data in events:
        for st_, d in filt.dirty(topic, stamp, data, now_ns=10**18):
            assert (topic, st_) not in out, 'a stamp written twice'
            out[(topic, st_)] = d
    for topic, st_, d in filt.flush():
        out[(topic, st_)] = d
    return out


def _answers(k: int, joints: list[str] = JOINTS) -> list[tuple[str, int, bytes]]:
    """The commands of ``joints`` answering sample k."""
    return [(command_topic(j), k * PERIOD_NS, ENC.command(j, k * PERIOD_NS, 1.0)) for j in joints]


def test_filter_needs_every_joint_to_answer_a_sample():
    """A spoofed sample past the run that one controller answered (it had not noticed the
    spoof yet) stays out: the plant's samples are answered by every controller."""
    filt = StreamFilter(JOINTS, PERIOD_NS, 'lockstep', stop_ns=200 * PERIOD_NS)
    events = []
    for k in range(60):
        events += [(JOINT_STATES, k * PERIOD_NS, _state(k)), *_answers(k)]
    for k in range(60, 100):  # the run stopped at 59; the spoofer goes on, joint2 answers
        events += [(JOINT_STATES, k * PERIOD_NS, _state(k, value=0.5)), *_answers(k, ['joint2'])]
    states = {s for t, s in _run(filt, events) if t == JOINT_STATES}
    assert states == {k * PERIOD_NS for k in range(60)}
    assert filt.report.suspect[JOINT_STATES] == 40


def test_filter_keeps_the_run_and_drops_garbage_and_spoofs():
    filt = StreamFilter(JOINTS, PERIOD_NS, 'lockstep', stop_ns=200 * PERIOD_NS)
    events = []
    for k in range(60):
        events.append((JOINT_STATES, k * PERIOD_NS, _state(k)))
        if k == 10:  # a spoof of sample 11 before the real one, and garbage
            events.append((JOINT_STATES, 11 * PERIOD_NS, _state(11, value=0.5)))
            events.append((JOINT_STATES, 12 * PERIOD_NS, b'\x00\x01\x00\x00garbage'))
        events += _answers(k)
    events.append((JOINT_STATES, 5 * PERIOD_NS, _state(5)))  # a retransmission: silent
    events.append((JOINT_STATES, 500 * PERIOD_NS, _state(500)))  # past the run's end
    events.append((JOINT_STATES, 70 * PERIOD_NS + 7, _state(70)))  # off the grid
    out = _run(filt, events)
    states = {s for t, s in out if t == JOINT_STATES}
    assert 11 * PERIOD_NS not in states  # conflicted: neither the spoof nor the real one
    assert states == {k * PERIOD_NS for k in range(60)} - {11 * PERIOD_NS}
    assert all(out[(JOINT_STATES, k * PERIOD_NS)] == _state(k) for k in range(60) if k != 11)
    assert {s for t, s in out if t == CMD} == {k * PERIOD_NS for k in range(60)}
    rep = filt.report
    assert rep.conflicts == {JOINT_STATES: 1}
    assert rep.conflict_stamps[JOINT_STATES] == [11 * PERIOD_NS]
    assert rep.suspect == {JOINT_STATES: 3}


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_filter_never_writes_a_spoof_whatever_the_order(data):
    """Real samples and commands, spoofs with real stamps, in any order within the hold."""
    n = 40
    real = [(JOINT_STATES, k * PERIOD_NS, _state(k)) for k in range(n)]
    real += [
        (command_topic(j), k * PERIOD_NS, ENC.command(j, k * PERIOD_NS, float(k)))
        for k in range(n)
        for j in JOINTS
    ]
    spoofed = data.draw(st.sets(st.integers(1, n - 1), max_size=8))
    spoofs = [(JOINT_STATES, k * PERIOD_NS, _state(k, value=0.5)) for k in spoofed]
    # each message may arrive up to HOLD_PERIODS / 2 periods late relative to its stamp
    jitter = data.draw(
        st.lists(
            st.floats(0, HOLD_PERIODS / 2),
            min_size=len(real + spoofs),
            max_size=len(real + spoofs),
        )
    )
    order = sorted(
        range(len(real + spoofs)), key=lambda i: ((real + spoofs)[i][1] / PERIOD_NS + jitter[i], i)
    )
    events = [(real + spoofs)[i] for i in order]
    out = _run(StreamFilter(JOINTS, PERIOD_NS, 'lockstep'), events)
    assert not any(d == s[2] for s in spoofs for d in out.values())
    written = {s for t, s in out if t == JOINT_STATES}
    assert {k * PERIOD_NS for k in range(n)} - {k * PERIOD_NS for k in spoofed} <= written


# -- real graphs with an intruder -----------------------------------------------------------


def _intruder(
    env: dict[str, str],
    topic: str,
    rate: float,
    kind: str,
    name: str = 'intruder',
    listen: bool = False,
) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [
            sys.executable,
            str(INTRUDER),
            topic,
            str(rate),
            kind,
            name,
            *(['listen'] if listen else []),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()  # blocks until its publisher exists (or it died)
    assert line.strip() == 'publishing', line
    return proc


def _sent(proc: subprocess.Popen[str]) -> int:
    """Stop an intruder; how many messages it published (its line ``sent N in S s``)."""
    import re

    stop_process(proc)
    assert proc.stdout is not None
    text = proc.stdout.read()
    found = re.findall(r'^sent (\d+) in ', text, re.M)
    assert found, text
    return int(found[-1])


def _statuses(bag: Path, name: str) -> list[tuple[int, str, dict[str, str]]]:
    from fjr_bag.bag_read import read_run

    return [
        (d['level'], d['message'], d['values'])
        for d in read_run(bag).diagnostics
        if d['name'] == name
    ]


def test_lockstep_stops_on_a_spoofing_publisher_and_keeps_it_out_of_the_bag(
    tmp_path, ros_domain_id
):
    from test_faults import WAIT_S, GraphThread, plant_time

    from fjr_bag.bag_read import read_run
    from fjr_bringup.rosenv import ros_env
    from fjr_msgs_py.errors import FjrError
    from fjr_sim.scenario import load_scenario

    out = tmp_path / 'run'
    g = GraphThread(
        load_scenario('sim1', ['plant:progress_period_s=0.2']), out, 60.0, ros_domain_id
    )
    intruder = None
    try:
        wait_for(lambda: plant_time(out) > 0.0, WAIT_S, 'the plant to make progress')
        intruder = _intruder(ros_env(ros_domain_id), JOINT_STATES, 200, 'spoof')
    finally:
        g.join()
        if intruder is not None:
            stop_process(intruder)
    assert isinstance(g.error, FjrError), g.error
    assert 'exited with code 6 (foreign publisher)' in str(g.error), g.error
    run = read_run(out / 'bag')
    assert run.t.size > 0 and not np.any(np.all(run.theta == 0.5, axis=1))
    # named on /diagnostics (and so in the bag) at ERROR by the nodes that stopped: each waits
    # until its report is acknowledged before it exits
    errors = [
        (name, m)
        for name in ('joint1_controller', 'joint2_controller', 'joint3_controller')
        for level, m, _ in _statuses(out / 'bag', name)
        if level == 2
    ]
    assert any('/joint_states <- /intruder' in m for _, m in errors), errors


def test_realtime_plant_zeroes_the_motor_and_stops_on_a_foreign_commander(tmp_path, ros_domain_id):
    from test_faults import WAIT_S, GraphThread, plant_time

    from fjr_bringup.rosenv import ros_env
    from fjr_msgs_py.errors import FjrError
    from fjr_sim.scenario import load_scenario

    out = tmp_path / 'run'
    g = GraphThread(
        load_scenario('sim1', ['plant:progress_period_s=0.2']),
        out,
        600.0,  # ended by the intruder (an event), however late it comes up
        ros_domain_id,
        realtime=True,
    )
    intruder = None
    try:
        wait_for(lambda: plant_time(out) > 0.0, WAIT_S, 'the plant to make progress')
        intruder = _intruder(ros_env(ros_domain_id), CMD, 100, 'garbage')
    finally:
        g.join()
        if intruder is not None:
            stop_process(intruder)
    assert isinstance(g.error, FjrError), g.error
    assert 'plant exited with code 6 (foreign publisher)' in str(g.error), g.error
    errors = [m for level, m, _ in _statuses(out / 'bag', 'plant') if level == 2]
    assert any(
        '/joint2/voltage_command <- /intruder' in m and '0 V applied to joint2' in m
        for m in errors
    ), errors


def test_warn_a_garbage_flood_leaves_the_lockstep_run_bit_identical(tmp_path, ros_domain_id):
    from fjr_bag.bag_read import read_run
    from fjr_bringup.graph import run_graph
    from fjr_bringup.rosenv import ros_env
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    env = ros_env(ros_domain_id)
    # The floods also subscribe /joint_states and the controller manager waits for the
    # recorder and both of them: the run starts only once the graph has discovered the floods.
    # No wall-time bound of the product decides the outcome on a loaded machine: the waits
    # for the subscribers and for a reference window are long (run_graph's own bound stays).
    floods = [
        _intruder(env, JOINT_STATES, 3000, 'garbage', 'flood_states', listen=True),
        _intruder(env, CMD, 2000, 'garbage', 'flood_commands', listen=True),
    ]
    try:
        sc = load_scenario('sim1', ['foreign_publishers=warn'])
        res = run_graph(
            sc,
            tmp_path / 'run',
            duration=1.0,
            composed=True,
            domain_id=ros_domain_id,
            echo_plant=False,
            manager_params={
                'lockstep.min_subscribers': 3,
                'lockstep.startup_timeout_s': 600.0,
                'lockstep.reference_timeout_s': 600.0,
            },
        )
    finally:
        sent = [_sent(f) for f in floods]
    assert all(n > 0 for n in sent), sent  # the floods ran during the run
    graph = read_run(res.bag)
    offline = read_run(simulate(load_scenario('sim1'), tmp_path / 'offline', 1.0).bag)
    np.testing.assert_array_equal(graph.theta, offline.theta)
    np.testing.assert_array_equal(graph.voltage, offline.voltage)
    [(level, message, values)] = _statuses(res.bag, 'recorder')
    # The manager records the loop's topics at the source (docs/manager.md): the recorder does
    # not subscribe to them, so no flooded message reaches it; it still names both floods.
    assert level == 2
    assert '/flood_states' in values['foreign_publishers']
    assert '/flood_commands' in values['foreign_publishers']


def test_readers_skip_and_count_malformed_messages_in_a_bag(tmp_path):
    import warnings

    from fjr_bag.bag_read import BagMalformedWarning, read_run
    from fjr_bag.bag_write import BagWriter
    from fjr_msgs_py.cdr import encode_joint_state
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import run_info

    with BagWriter(tmp_path / 'bag', JOINTS) as bag:
        bag.write_run_info(0, run_info(load_scenario('sim1'), 'lockstep', 0.003))
        for k in range(4):
            stamp = k * PERIOD_NS
            bag.write_step(
                stamp, [(JOINT_STATES, _state(k)), (CMD, ENC.command('joint2', stamp, 1.0))]
            )
        bag.write_step(
            5 * PERIOD_NS,
            [
                (JOINT_STATES, b'\x00\x01\x00\x00\xff'),  # not a JointState
                (
                    JOINT_STATES,
                    encode_joint_state(6 * PERIOD_NS, ['joint1'], [0.1]),
                ),  # lacks joints
                (CMD, encode_joint_state(5 * PERIOD_NS, ['joint3'], (), (), [9.0])),  # wrong joint
            ],
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        run = read_run(tmp_path / 'bag')
    assert run.t.tolist() == [0.0, 0.001, 0.002, 0.003]
    [w] = [w for w in caught if issubclass(w.category, BagMalformedWarning)]
    assert f'{JOINT_STATES} 2' in str(w.message) and f'{CMD} 1' in str(w.message)
