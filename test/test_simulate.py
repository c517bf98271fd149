"""End-to-end tests of the offline simulator (fjr_sim/simulate.py): its outputs, its bag (read
with rosbags, the independent mcap reader and read_run), determinism and the latency emulator.
"""

from __future__ import annotations

from collections import Counter
import json
import math
from pathlib import Path
from typing import Any
import warnings

from conftest import RUN_ARRAYS
from mcap.reader import make_reader
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
from rosbags.highlevel import AnyReader
from sim_cases import JOINTS
import yaml

from fjr_bag.bag_read import Run, read_run
from fjr_bag.bag_write import TYPESTORE
from fjr_bag.errors import BagError
from fjr_bringup.cli import main
from fjr_controller.law import VoltageLaw
from fjr_controller.trajectory import evaluate
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    REFERENCE,
    RUN_INFO,
    command_topic,
    contract_topics,
    controller_state_topic,
    state_names,
)
from fjr_msgs_py.convert import stamp_to_ns
from fjr_msgs_py.reference import decode_window
from fjr_sim.errors import ScenarioError
from fjr_sim.latency import LatencyModel
from fjr_sim.metrics import run_metrics
from fjr_sim.scenario import load_params_file, load_scenario
from fjr_sim.simulate import SimResult, simulate

DURATION = 0.2
N_STEPS = 200  # 0.2 s at eps = 1 ms
CMD_TOPICS = [command_topic(j) for j in JOINTS]
CS_TOPICS = [controller_state_topic(j) for j in JOINTS]
#: Topics with one message per control step, stamped t_k.
PER_STEP = [JOINT_STATES, *CMD_TOPICS]
#: The controllers' default controller_state_every_n (Sim 1 keeps it).
CS_EVERY = 10
#: Steps per reference window: the trajectory's default window_s = 0.5 s at 1 ms.
WINDOW = 500
#: Windows 0 and 1 at the start, then one each time the run enters a window.
N_WINDOWS = N_STEPS // WINDOW + 2


@pytest.fixture(scope='module')
def sim(tmp_path_factory: pytest.TempPathFactory) -> SimResult:
    out = tmp_path_factory.mktemp('sim1') / 'r'
    return simulate(load_scenario('sim1'), out, duration=DURATION)


@pytest.fixture(scope='module')
def run(sim: SimResult) -> Run:
    return read_run(sim.bag)


@pytest.fixture(scope='module')
def metadata(sim: SimResult) -> dict[str, Any]:
    return yaml.safe_load((sim.bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _meta_counts(metadata: dict[str, Any]) -> dict[str, int]:
    return {
        t['topic_metadata']['name']: t['message_count']
        for t in metadata['topics_with_message_count']
    }


def _nan_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_nan_equal(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


# -- the output directory ----------------------------------------------------------------------


def test_outputs_written(sim: SimResult) -> None:
    assert sim.bag == sim.out_dir / 'bag'
    assert (sim.bag / 'metadata.yaml').is_file()
    assert list(sim.bag.glob('*.mcap'))
    assert (sim.out_dir / 'metrics.json').is_file()
    assert (sim.out_dir / 'params.yaml').is_file()
    assert sim.wall_s > 0


def test_params_yaml_is_the_scenario(sim: SimResult) -> None:
    back = load_params_file(sim.out_dir / 'params.yaml')
    assert back == load_scenario('sim1').node_params_for_graph()


def test_metrics_json_equals_recomputed(sim: SimResult, run: Run) -> None:
    stored = json.loads((sim.out_dir / 'metrics.json').read_text())
    assert stored.pop('wall_s') == pytest.approx(sim.wall_s)
    again = json.loads(json.dumps(run_metrics(run)))  # same JSON normalisation
    assert _nan_equal(stored, again), (stored, again)
    assert stored['samples'] == N_STEPS + 1
    assert stored['duration_s'] == pytest.approx(DURATION, abs=1e-12)
    assert set(stored['joints']) == set(JOINTS)


# -- the bag, through rosbags and through the independent mcap reader ------------------------


def test_metadata_counts(metadata: dict[str, Any]) -> None:
    counts = _meta_counts(metadata)
    assert counts == {
        **dict.fromkeys(PER_STEP, N_STEPS + 1),
        **dict.fromkeys(CS_TOPICS, N_STEPS // CS_EVERY + 1),
        REFERENCE: N_WINDOWS,
        '/diagnostics': 0,
        RUN_INFO: 1,
        '/robot_description': 1,
        '/tf': N_STEPS // 20 + 1,
    }
    assert set(counts) == {t.name for t in contract_topics(JOINTS)}  # no /clock
    assert metadata['message_count'] == sum(counts.values())
    assert metadata['storage_identifier'] == 'mcap'


def test_bag_opens_with_rosbags_anyreader(sim: SimResult, metadata: dict[str, Any]) -> None:
    counts: Counter[str] = Counter()
    stamps: dict[str, list[int]] = {}
    with AnyReader([sim.bag], default_typestore=TYPESTORE) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn in reader.connections:
            assert conn.ext.offered_qos_profiles, conn.topic
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            if conn.topic == '/tf':  # stamped in each transform, every 20 ms of samples
                assert {stamp_to_ns(t.header.stamp) for t in msg.transforms} == {log_ns}
                assert log_ns % 20_000_000 == 0
                continue
            if not hasattr(msg, 'header'):
                assert conn.topic in (RUN_INFO, '/robot_description') and log_ns == 0
                continue
            stamp = stamp_to_ns(msg.header.stamp)
            assert stamp == log_ns, conn.topic  # log time = header stamp
            stamps.setdefault(conn.topic, []).append(stamp)
            if conn.topic == REFERENCE:  # rosbags' decoder agrees with fjr's
                win = decode_window(raw)
                assert list(msg.joint_names) == JOINTS == list(win.joint_names)
                assert [stamp_to_ns(p.time_from_start) for p in msg.points] == win.tfs_ns.tolist()
                assert_array_equal([p.positions for p in msg.points], win.positions)
                assert_array_equal([p.velocities for p in msg.points], win.velocities)
    assert {t: counts.get(t, 0) for t in types} == _meta_counts(metadata)
    for topic in PER_STEP:
        assert stamps[topic] == [k * 1_000_000 for k in range(N_STEPS + 1)], topic
    for topic in CS_TOPICS:
        assert stamps[topic] == [k * 1_000_000 for k in range(0, N_STEPS + 1, CS_EVERY)]
    assert stamps[REFERENCE] == [0] * N_WINDOWS  # header stamp t_0 = 0


def test_bag_opens_with_mcap_reader(sim: SimResult, metadata: dict[str, Any], run: Run) -> None:
    [rel] = metadata['relative_file_paths']
    path = sim.bag / rel
    meta_types = {
        t['topic_metadata']['name']: t['topic_metadata']['type']
        for t in metadata['topics_with_message_count']
    }
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    channel_topics = {ch.topic: ch for ch in summary.channels.values()}
    assert set(channel_topics) == set(meta_types)
    for topic, ch in channel_topics.items():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == 'cdr'
        assert schema.name == meta_types[topic]
        assert schema.encoding == 'ros2msg'
        text = schema.data.decode()
        assert text == TYPESTORE.generate_msgdef(schema.name, ros_version=2)[0]
        if schema.name == 'sensor_msgs/msg/JointState':
            for line in (
                'std_msgs/Header header',
                'string[] name',
                'float64[] position',
                'float64[] velocity',
                'float64[] effort',
                'MSG: std_msgs/Header',
                'MSG: builtin_interfaces/Time',
                'uint32 nanosec',
            ):
                assert line in text, line
        if schema.name == 'diagnostic_msgs/msg/DiagnosticArray':
            assert 'MSG: diagnostic_msgs/DiagnosticStatus' in text
            assert 'MSG: diagnostic_msgs/KeyValue' in text
        assert ch.metadata.get('offered_qos_profiles'), topic
    stat_counts = {
        ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
        for cid, ch in summary.channels.items()
    }
    assert stat_counts == _meta_counts(metadata)

    with warnings.catch_warnings():  # mcap_ros2.reader imports the deprecated mcap_ros1.reader
        warnings.simplefilter('ignore', DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages
    counts: Counter[str] = Counter()
    states = []
    tp = load_scenario('sim1').trajectory_params()
    for m in read_ros2_messages(str(path)):  # decodes every message
        counts[m.channel.topic] += 1
        assert m.schema.name == meta_types[m.channel.topic]
        if m.channel.topic == JOINT_STATES:
            assert list(m.ros_msg.name) == state_names(JOINTS)
            assert (
                m.ros_msg.header.stamp.sec * 10**9 + m.ros_msg.header.stamp.nanosec
                == m.log_time_ns
            )
            states.append(
                [list(m.ros_msg.position), list(m.ros_msg.velocity), list(m.ros_msg.effort)]
            )
        elif m.channel.topic == REFERENCE:
            msg = m.ros_msg
            assert list(msg.joint_names) == JOINTS
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
            j = counts[REFERENCE] - 1  # window j: points j W ... (j + 1) W
            assert len(msg.points) == WINDOW + 1
            for i in (0, 1, WINDOW):
                p, k = msg.points[i], j * WINDOW + i
                assert (p.time_from_start.sec, p.time_from_start.nanosec) == divmod(
                    k * 1_000_000, 10**9
                )
                th, thd = evaluate(tp, k * 0.001)
                assert list(p.positions) == th.tolist()
                assert list(p.velocities) == thd.tolist()
                assert list(p.accelerations) == [] and list(p.effort) == []
        elif m.channel.topic == RUN_INFO:
            assert json.loads(m.ros_msg.data)['scenario'] == 'sim1'
    assert {t: counts.get(t, 0) for t in meta_types} == _meta_counts(metadata)
    # The independent decoder agrees: joints first, then their motors.
    st = np.array(states)  # (N, 3 fields, 2n)
    for got, want in (
        (st[:, 0, :3], run.theta),
        (st[:, 0, 3:], run.theta_m),
        (st[:, 1, :3], run.theta_dot),
        (st[:, 1, 3:], run.theta_m_dot),
        (st[:, 2, :3], run.joint_torque),
        (st[:, 2, 3:], run.current),
    ):
        assert_array_equal(got, want)


def test_stored_qos_profiles(metadata: dict[str, Any]) -> None:
    for entry in metadata['topics_with_message_count']:
        tm = entry['topic_metadata']
        profiles = tm['offered_qos_profiles']
        if isinstance(profiles, str):  # older metadata versions store a YAML string
            profiles = yaml.safe_load(profiles)
        assert isinstance(profiles, list) and profiles, tm['name']
        p = profiles[0]
        assert p['reliability'] == 'reliable'
        assert p['history'] == 'keep_last'
        spec = {t.name: t.qos for t in contract_topics(['joint1', 'joint2', 'joint3'])}
        qos = spec[tm['name']]
        if tm['name'] in (RUN_INFO, '/robot_description'):
            assert (p['durability'], p['depth']) == ('transient_local', 1)
        elif tm['name'] == REFERENCE:  # latched windows, for late-joining controllers
            assert (p['durability'], p['depth']) == ('transient_local', qos.depth)
            assert qos.depth >= 2  # the current window and the next
        else:
            assert (p['durability'], p['depth']) == ('volatile', qos.depth), tm['name']
            assert qos.depth >= 100
        assert tm['serialization_format'] == 'cdr'


# -- read_run ----------------------------------------------------------------------------------


def test_read_run_samples_and_stamps(run: Run) -> None:
    n = N_STEPS + 1
    assert run.joint_names == JOINTS
    stamps = np.round(run.t * 1e9).astype(np.int64)
    assert_array_equal(stamps, np.arange(n, dtype=np.int64) * 1_000_000)
    for arr in (
        run.theta,
        run.theta_dot,
        run.theta_m,
        run.theta_m_dot,
        run.current,
        run.joint_torque,
        run.motor_torque,
        run.theta_d,
        run.theta_d_dot,
        run.voltage,
    ):
        assert arr.shape == (n, 3)
    assert_array_equal(run.t_ref, run.t)
    assert_array_equal(run.t_cmd, run.t)
    assert_array_equal(run.controller_state['t'], run.t[::CS_EVERY])
    for f, _ in CONTROLLER_STATE_FIELDS:
        assert run.controller_state[f].shape == (N_STEPS // CS_EVERY + 1, 3), f
    assert run.counts[JOINT_STATES] == N_STEPS + 1 and run.messages_read == sum(
        run.counts.values()
    )
    assert run.info['scenario'] == 'sim1' and run.info['mode'] == 'offline'
    assert run.info['control_period_s'] == 0.001 and run.info['duration_s'] == DURATION
    # SPEC §1: initial state all zero
    assert_array_equal(run.theta[0], 0.0)
    assert_array_equal(run.current[0], 0.0)


def test_recorded_data_is_consistent(run: Run) -> None:
    s = load_scenario('sim1')
    tp = s.trajectory_params()
    ref = [evaluate(tp, k * 0.001) for k in range(N_STEPS + 1)]
    assert_array_equal(run.theta_d, np.array([r[0] for r in ref]))  # windows sampled on grid
    assert_array_equal(run.theta_d_dot, np.array([r[1] for r in ref]))
    cs = run.controller_state
    assert_array_equal(np.abs(run.voltage) <= 50.0, True)
    # Controller states every CS_EVERY-th step, consistent with that step's sample/command.
    every = slice(None, None, CS_EVERY)
    assert_array_equal(run.voltage[every], np.clip(cs['u_unclipped'], -50.0, 50.0))
    assert_array_equal(cs['saturated'], (np.abs(cs['u_unclipped']) > 50.0).astype(float))
    assert_array_equal(cs['error'], run.theta_d[every] - run.theta[every])
    plant = s.plant_params()
    km = plant.motor.km
    assert run.info['km_nm_per_a'] == km.tolist()
    assert_array_equal(run.motor_torque, km * run.current)  # km Ia, km from run_info
    assert_allclose(
        run.joint_torque,
        plant.motor.k * (plant.motor.r * run.theta_m - run.theta),
        rtol=1e-12,
        atol=1e-12,
    )
    # joint 2 carries gravity: the sim1 start saturates it (the metric sees it)
    assert np.any(np.abs(run.voltage[:, 1]) == 50.0)
    assert np.any(cs['saturated'][:, 1] == 1.0)


def test_replaying_the_law_on_recorded_measurements_reproduces_the_voltages(run: Run) -> None:
    """The recorded v_k is the law applied to the recorded samples at t_k (bit-exact)."""
    s = load_scenario('sim1')
    for j, name in enumerate(JOINTS):
        law = VoltageLaw(s.law_params(name))
        v = [
            law.step(
                theta_d=run.theta_d[k, j],
                theta_d_dot=run.theta_d_dot[k, j],
                theta=run.theta[k, j],
                theta_dot=run.theta_dot[k, j],
                theta_m=run.theta_m[k, j],
                theta_m_dot=run.theta_m_dot[k, j],
                i_a=run.current[k, j],
                dt=0.001,
            ).v
            for k in range(N_STEPS + 1)
        ]
        assert_array_equal(np.array(v), run.voltage[:, j])


def test_simulation_is_deterministic(tmp_path: Path, run: Run) -> None:
    again = read_run(simulate(load_scenario('sim1'), tmp_path / 'again', DURATION).bag)
    assert run.theta.tobytes() == again.theta.tobytes()
    assert run.voltage.tobytes() == again.voltage.tobytes()
    assert run.current.tobytes() == again.current.tobytes()


def test_controller_state_decimation_changes_nothing_else(tmp_path: Path, run: Run) -> None:
    """controller_state_every_n sets how often /<joint>/controller_state goes out (steps k
    with k mod n = 0; 0 = never), and nothing else: the run is the default run's prefix."""
    n = 51  # t_0 ... t_50
    for every in (1, 7, 0):
        sets = [f'{j}_controller:controller_state_every_n={every}' for j in JOINTS]
        r = read_run(simulate(load_scenario('sim1', sets), tmp_path / f'every{every}', 0.05).bag)
        ks = list(range(0, n, every)) if every else []
        assert {t: r.counts.get(t, 0) for t in CS_TOPICS} == dict.fromkeys(CS_TOPICS, len(ks))
        for name in RUN_ARRAYS:
            assert_array_equal(getattr(r, name), getattr(run, name)[:n], err_msg=name)
        if not every:
            assert r.controller_state == {}
            continue
        assert_array_equal(r.controller_state['t'], run.t[ks])
        if every == 1:  # the default run's states are every CS_EVERY-th of these
            for f, _ in CONTROLLER_STATE_FIELDS:
                assert_array_equal(
                    r.controller_state[f][::CS_EVERY],
                    run.controller_state[f][: len(ks[::CS_EVERY])],
                    err_msg=f,
                )


def test_reference_window_length_changes_nothing_but_the_windows(tmp_path: Path, run: Run) -> None:
    """Shorter windows: more /reference messages, each of W + 1 grid points; the same θd at
    every sample, so the same run."""
    n, w = 51, 20
    r = read_run(
        simulate(load_scenario('sim1', ['trajectory:window_s=0.02']), tmp_path / 'w', 0.05).bag
    )
    assert r.counts[REFERENCE] == (n - 1) // w + 2
    for name in RUN_ARRAYS:
        assert_array_equal(getattr(r, name), getattr(run, name)[:n], err_msg=name)
    with AnyReader([r.path], default_typestore=TYPESTORE) as reader:
        conns = [c for c in reader.connections if c.topic == REFERENCE]
        wins = [decode_window(raw) for _, _, raw in reader.messages(conns)]
    for j, win in enumerate(wins):
        assert win.t0_ns == 0 and win.joint_names == tuple(JOINTS)
        assert win.tfs_ns.tolist() == [k * 1_000_000 for k in range(j * w, (j + 1) * w + 1)]


# -- the latency emulator ----------------------------------------------------------------------


def _latency_run(tmp_path: Path, name: str, latency: LatencyModel | None) -> Run:
    return read_run(
        simulate(load_scenario('sim1'), tmp_path / name, DURATION, latency=latency).bag
    )


def _same_data(a: Run, b: Run) -> bool:
    """Bit for bit the same recorded data (run_info aside)."""
    return (
        all(getattr(a, f).tobytes() == getattr(b, f).tobytes() for f in RUN_ARRAYS)
        and a.controller_state.keys() == b.controller_state.keys()
        and all(
            a.controller_state[k].tobytes() == b.controller_state[k].tobytes()
            for k in a.controller_state
        )
        and a.counts == b.counts
    )


def _command_stamps(run: Run) -> dict[str, list[int]]:
    """Per joint, the stamps [ns] of its recorded commands, in bag order."""
    from fjr_msgs_py.cdr import decode_joint_state

    out: dict[str, list[int]] = {j: [] for j in JOINTS}
    with AnyReader([run.path], default_typestore=TYPESTORE) as reader:
        conns = [c for c in reader.connections if c.topic in CMD_TOPICS]
        for conn, _, raw in reader.messages(conns):
            out[conn.topic.split('/')[1]].append(decode_joint_state(raw)[0])
    return out


def _replay_law(run: Run) -> None:
    """Each recorded command is the law applied to the sample it answers, ε being the time
    since the joint's previous answered sample; the voltage in force at a skipped sample is
    the joint's previous command (zero-order hold, 0 V before the first)."""
    s = load_scenario('sim1')
    stamps = np.round(run.t * 1e9).astype(np.int64).tolist()
    cmd = _command_stamps(run)
    for j, name in enumerate(JOINTS):
        law = VoltageLaw(s.law_params(name))
        answered = set(cmd[name])
        assert answered <= set(stamps)
        prev, held = None, 0.0
        for k, stamp in enumerate(stamps[: len(run.t_cmd)]):
            if stamp in answered:
                dt = 0.001 if prev is None or stamp - prev == 1_000_000 else (stamp - prev) / 1e9
                held = law.step(
                    theta_d=run.theta_d[k, j],
                    theta_d_dot=run.theta_d_dot[k, j],
                    theta=run.theta[k, j],
                    theta_dot=run.theta_dot[k, j],
                    theta_m=run.theta_m[k, j],
                    theta_m_dot=run.theta_m_dot[k, j],
                    i_a=run.current[k, j],
                    dt=dt,
                ).v
                prev = stamp
            assert run.voltage[k, j] == held, (name, k)


def test_zero_latency_model_is_lockstep(tmp_path: Path, run: Run) -> None:
    """LatencyModel() applies every command at its sample: bit for bit the lockstep run."""
    r = _latency_run(tmp_path, 'zero', LatencyModel())
    assert _same_data(r, run)
    assert r.info['latency'] == {'latency_s': 0.0, 'jitter_s': 0.0, 'drop': 0.0, 'seed': 0}
    assert {k: v for k, v in r.info.items() if k != 'latency'} == run.info


def test_latency_changes_the_run_within_bounds(tmp_path: Path, run: Run) -> None:
    """Commands 0.4 ms late: the same law on every sample, a different but close run."""
    r = _latency_run(tmp_path, 'late', LatencyModel(latency_s=0.4e-3))
    assert r.info['latency']['latency_s'] == 0.4e-3
    assert r.counts == run.counts  # no sample skipped
    assert_array_equal(r.t, run.t)
    assert_array_equal(r.theta[0], run.theta[0])  # the initial state, and its answer
    assert_array_equal(r.voltage[0], run.voltage[0])
    assert not np.array_equal(r.theta, run.theta)
    assert not np.array_equal(r.voltage, run.voltage)
    _replay_law(r)
    assert np.all(np.isfinite(r.theta)) and np.all(np.abs(r.voltage) <= 50.0)
    # 0.4 ms of the previous voltage per 1 ms period moves the arm by far less than the
    # motion itself (about 0.015 rad at the joints, 6 rad at the rotors in these 0.2 s).
    assert np.abs(r.theta - run.theta).max() < 2e-3
    assert np.abs(r.theta_m - run.theta_m).max() < 1.0
    m, m0 = run_metrics(r)['joints'], run_metrics(run)['joints']
    for j in JOINTS:
        assert m[j]['max_abs_error_rad'] == pytest.approx(m0[j]['max_abs_error_rad'], rel=0.1)


def test_latency_seed_reproduces_the_run(tmp_path: Path) -> None:
    """Jitter and drops come from the seed: the same seed gives the same bits, another
    seed another run."""
    model = LatencyModel(latency_s=0.4e-3, jitter_s=0.2e-3, drop=0.1, seed=3)
    a = _latency_run(tmp_path, 'a', model)
    b = _latency_run(tmp_path, 'b', model)
    assert _same_data(a, b) and a.info == b.info
    assert a.info['latency'] == model.as_dict()
    c = _latency_run(
        tmp_path, 'c', LatencyModel(latency_s=0.4e-3, jitter_s=0.2e-3, drop=0.1, seed=4)
    )
    assert not np.array_equal(a.theta, c.theta)
    # Jitter alone (no drop) depends on the seed too.
    d = _latency_run(tmp_path, 'd', LatencyModel(latency_s=0.4e-3, jitter_s=0.2e-3, seed=3))
    e = _latency_run(tmp_path, 'e', LatencyModel(latency_s=0.4e-3, jitter_s=0.2e-3, seed=4))
    assert d.counts == e.counts and not np.array_equal(d.theta, e.theta)


def test_dropped_samples_are_skipped_not_answered(tmp_path: Path, run: Run) -> None:
    """drop > 0: a controller skips some samples (no command, no law step, voltage held);
    the plant still samples every period."""
    r = _latency_run(tmp_path, 'drop', LatencyModel(latency_s=0.4e-3, drop=0.1, seed=1))
    assert r.counts[JOINT_STATES] == N_STEPS + 1 and r.counts[REFERENCE] == N_WINDOWS
    cmd = _command_stamps(r)
    for j, topic in enumerate(CMD_TOPICS):
        assert 0 < r.counts[topic] < N_STEPS + 1, topic
        assert len(cmd[JOINTS[j]]) == r.counts[topic]
        assert cmd[JOINTS[j]] == sorted(set(cmd[JOINTS[j]]))  # each sample at most once
        # controller states only for answered samples k with k mod n = 0
        assert r.counts[CS_TOPICS[j]] == sum(
            1 for s in cmd[JOINTS[j]] if s % (CS_EVERY * 1_000_000) == 0
        )
    assert len({tuple(c) for c in cmd.values()}) == 3  # each joint skips its own samples
    last = max(max(c) for c in cmd.values())
    assert_array_equal(r.t_cmd, r.t[r.t <= last / 1e9])
    _replay_law(r)


@pytest.mark.parametrize(
    'kwargs',
    [
        {'latency_s': -1e-3},
        {'latency_s': math.nan},
        {'latency_s': math.inf},
        {'jitter_s': -1e-6},
        {'jitter_s': math.inf},
        {'drop': 1.0},
        {'drop': -0.1},
        {'drop': 1.5},
        {'drop': math.nan},
    ],
)
def test_bad_latency_model_raises_scenario_error(kwargs: dict[str, float]) -> None:
    name = next(iter(kwargs)).removesuffix('_s')
    with pytest.raises(ScenarioError, match=name):
        LatencyModel(**kwargs)


def test_cli_simulate_with_latency(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'lat'
    assert (
        main(
            [
                'simulate',
                'sim1',
                '--duration',
                '0.2',
                '--latency',
                '0.4',
                '--jitter',
                '0.2',
                '--drop',
                '0.1',
                '--seed',
                '3',
                '--out',
                str(out),
            ]
        )
        == 0
    )
    assert 'sim1: 0.2 s simulated' in capsys.readouterr().out
    r = read_run(out / 'bag')
    model = LatencyModel(latency_s=0.4 / 1e3, jitter_s=0.2 / 1e3, drop=0.1, seed=3)
    assert r.info['latency'] == model.as_dict()
    assert _same_data(r, _latency_run(tmp_path, 'api', model))  # the CLI is the API


@pytest.mark.parametrize(
    'args, what',
    [
        (['--latency', '-1'], '--latency'),
        (['--drop', '1.5'], '--drop'),
        (['--jitter', 'x'], '--jitter'),
    ],
)
def test_cli_bad_latency_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], what: str
) -> None:
    out = tmp_path / 'x'
    with pytest.raises(SystemExit) as exc:
        main(['simulate', 'sim1', *args, '--out', str(out), '--quiet'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    [line] = [ln for ln in err.splitlines() if 'error' in ln]
    assert line.startswith(f'fjr simulate: error: argument {what}: ') and args[1] in line
    assert not out.exists()


def test_simulate_refuses_existing_bag(tmp_path: Path) -> None:
    (tmp_path / 'o' / 'bag').mkdir(parents=True)
    with pytest.raises(BagError, match='exists already'):
        simulate(load_scenario('sim1'), tmp_path / 'o', duration=0.01)


def test_offline_run_honours_the_limits_and_exits_3_keeping_the_bag(tmp_path, capsys):
    """``limits.*`` bound the offline run as they bound the plant node (one PlantParams)."""
    from fjr_bringup.cli import main

    out = tmp_path / 'diverged'
    assert (
        main(
            [
                'simulate',
                'sim1',
                '--set',
                'limits.theta_rad=0.01',
                '--duration',
                '1',
                '--out',
                str(out),
                '--quiet',
            ]
        )
        == 3
    )
    err = capsys.readouterr().err
    assert 'theta_rad of joint' in err and '(bound 0.01)' in err and 'Traceback' not in err
    run = read_run(out / 'bag')
    assert 0 < run.t.size < 1001
    assert np.max(np.abs(run.theta)) <= 0.01
