"""End-to-end tests of the offline simulator, its bag, metrics, claims and the ``fjr`` CLI."""

from __future__ import annotations

import argparse
import json
import math
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from numpy.testing import assert_allclose, assert_array_equal
from rosbags.highlevel import AnyReader

from fjr_bag.bag_read import Run, read_run
from fjr_bag.bag_write import TYPESTORE
from fjr_sim.claims import check_claims
from fjr_bringup.cli import build_parser, main
from fjr_bag.errors import BagError
from fjr_sim.errors import ScenarioError
from fjr_sim.metrics import joint_metrics, motor_velocity_bound, run_metrics
from fjr_sim.scenario import load_params_file, load_scenario
from fjr_sim.simulate import LatencyModel, SimResult, simulate
from fjr_controller.law import VoltageLaw
from fjr_controller.trajectory import evaluate
from fjr_msgs_py.contract import (CONTROLLER_STATE_FIELDS, JOINT_STATES, REFERENCE, RUN_INFO,
                                  command_topic, contract_topics, controller_state_topic,
                                  state_names)
from fjr_msgs_py.convert import stamp_to_ns
from fjr_msgs_py.reference import decode_window
from fjr_plant.core import PlantCore

DURATION = 0.2
N_STEPS = 200  # 0.2 s at eps = 1 ms
JOINTS = ['joint1', 'joint2', 'joint3']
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
#: Fields of a Run that hold recorded data.
RUN_ARRAYS = ('t', 'theta', 'theta_dot', 'joint_torque', 'theta_m', 'theta_m_dot',
              'motor_torque', 'current', 't_ref', 'theta_d', 'theta_d_dot', 't_cmd', 'voltage')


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
    return {t['topic_metadata']['name']: t['message_count']
            for t in metadata['topics_with_message_count']}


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
    assert counts == {**dict.fromkeys(PER_STEP, N_STEPS + 1),
                      **dict.fromkeys(CS_TOPICS, N_STEPS // CS_EVERY + 1),
                      REFERENCE: N_WINDOWS, '/diagnostics': 0, RUN_INFO: 1,
                      '/robot_description': 1, '/tf': N_STEPS // 20 + 1}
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
                assert [stamp_to_ns(p.time_from_start) for p in msg.points] == \
                    win.tfs_ns.tolist()
                assert_array_equal([p.positions for p in msg.points], win.positions)
                assert_array_equal([p.velocities for p in msg.points], win.velocities)
    assert {t: counts.get(t, 0) for t in types} == _meta_counts(metadata)
    for topic in PER_STEP:
        assert stamps[topic] == [k * 1_000_000 for k in range(N_STEPS + 1)], topic
    for topic in CS_TOPICS:
        assert stamps[topic] == [k * 1_000_000 for k in range(0, N_STEPS + 1, CS_EVERY)]
    assert stamps[REFERENCE] == [0] * N_WINDOWS  # header stamp t_0 = 0


def test_bag_opens_with_mcap_reader(sim: SimResult, metadata: dict[str, Any],
                                    run: Run) -> None:
    [rel] = metadata['relative_file_paths']
    path = sim.bag / rel
    meta_types = {t['topic_metadata']['name']: t['topic_metadata']['type']
                  for t in metadata['topics_with_message_count']}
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
            for line in ('std_msgs/Header header', 'string[] name', 'float64[] position',
                         'float64[] velocity', 'float64[] effort', 'MSG: std_msgs/Header',
                         'MSG: builtin_interfaces/Time', 'uint32 nanosec'):
                assert line in text, line
        if schema.name == 'diagnostic_msgs/msg/DiagnosticArray':
            assert 'MSG: diagnostic_msgs/DiagnosticStatus' in text
            assert 'MSG: diagnostic_msgs/KeyValue' in text
        assert ch.metadata.get('offered_qos_profiles'), topic
    stat_counts = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
                   for cid, ch in summary.channels.items()}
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
            assert m.ros_msg.header.stamp.sec * 10**9 + m.ros_msg.header.stamp.nanosec == \
                m.log_time_ns
            states.append([list(m.ros_msg.position), list(m.ros_msg.velocity),
                           list(m.ros_msg.effort)])
        elif m.channel.topic == REFERENCE:
            msg = m.ros_msg
            assert list(msg.joint_names) == JOINTS
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
            j = counts[REFERENCE] - 1  # window j: points j W ... (j + 1) W
            assert len(msg.points) == WINDOW + 1
            for i in (0, 1, WINDOW):
                p, k = msg.points[i], j * WINDOW + i
                assert (p.time_from_start.sec, p.time_from_start.nanosec) == divmod(
                    k * 1_000_000, 10**9)
                th, thd = evaluate(tp, k * 0.001)
                assert list(p.positions) == th.tolist()
                assert list(p.velocities) == thd.tolist()
                assert list(p.accelerations) == [] and list(p.effort) == []
        elif m.channel.topic == RUN_INFO:
            assert json.loads(m.ros_msg.data)['scenario'] == 'sim1'
    assert {t: counts.get(t, 0) for t in meta_types} == _meta_counts(metadata)
    # The independent decoder agrees: joints first, then their motors.
    st = np.array(states)  # (N, 3 fields, 2n)
    for got, want in ((st[:, 0, :3], run.theta), (st[:, 0, 3:], run.theta_m),
                      (st[:, 1, :3], run.theta_dot), (st[:, 1, 3:], run.theta_m_dot),
                      (st[:, 2, :3], run.joint_torque), (st[:, 2, 3:], run.current)):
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
    for arr in (run.theta, run.theta_dot, run.theta_m, run.theta_m_dot, run.current,
                run.joint_torque, run.motor_torque, run.theta_d, run.theta_d_dot,
                run.voltage):
        assert arr.shape == (n, 3)
    assert_array_equal(run.t_ref, run.t)
    assert_array_equal(run.t_cmd, run.t)
    assert_array_equal(run.controller_state['t'], run.t[::CS_EVERY])
    for f, _ in CONTROLLER_STATE_FIELDS:
        assert run.controller_state[f].shape == (N_STEPS // CS_EVERY + 1, 3), f
    assert run.counts[JOINT_STATES] == N_STEPS + 1 and run.messages_read == sum(
        run.counts.values())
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
    assert_allclose(run.joint_torque, plant.motor.k * (plant.motor.r * run.theta_m - run.theta),
                    rtol=1e-12, atol=1e-12)
    # joint 2 carries gravity: the sim1 start saturates it (the metric sees it)
    assert np.any(np.abs(run.voltage[:, 1]) == 50.0)
    assert np.any(cs['saturated'][:, 1] == 1.0)


def test_replaying_the_law_on_recorded_measurements_reproduces_the_voltages(run: Run) -> None:
    """The recorded v_k is the law applied to the recorded samples at t_k (bit-exact)."""
    s = load_scenario('sim1')
    for j, name in enumerate(JOINTS):
        law = VoltageLaw(s.law_params(name))
        v = [law.step(theta_d=run.theta_d[k, j], theta_d_dot=run.theta_d_dot[k, j],
                      theta=run.theta[k, j], theta_dot=run.theta_dot[k, j],
                      theta_m=run.theta_m[k, j], theta_m_dot=run.theta_m_dot[k, j],
                      i_a=run.current[k, j], dt=0.001).v for k in range(N_STEPS + 1)]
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
        r = read_run(simulate(load_scenario('sim1', sets), tmp_path / f'every{every}',
                              0.05).bag)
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
                assert_array_equal(r.controller_state[f][::CS_EVERY],
                                   run.controller_state[f][:len(ks[::CS_EVERY])], err_msg=f)


def test_reference_window_length_changes_nothing_but_the_windows(tmp_path: Path,
                                                                 run: Run) -> None:
    """Shorter windows: more /reference messages, each of W + 1 grid points; the same θd at
    every sample, so the same run."""
    n, w = 51, 20
    r = read_run(simulate(load_scenario('sim1', ['trajectory:window_s=0.02']), tmp_path / 'w',
                          0.05).bag)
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
    return read_run(simulate(load_scenario('sim1'), tmp_path / name, DURATION,
                             latency=latency).bag)


def _same_data(a: Run, b: Run) -> bool:
    """Bit for bit the same recorded data (run_info aside)."""
    return (all(getattr(a, f).tobytes() == getattr(b, f).tobytes() for f in RUN_ARRAYS)
            and a.controller_state.keys() == b.controller_state.keys()
            and all(a.controller_state[k].tobytes() == b.controller_state[k].tobytes()
                    for k in a.controller_state)
            and a.counts == b.counts)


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
        for k, stamp in enumerate(stamps[:len(run.t_cmd)]):
            if stamp in answered:
                dt = 0.001 if prev is None or stamp - prev == 1_000_000 else (
                    stamp - prev) / 1e9
                held = law.step(theta_d=run.theta_d[k, j], theta_d_dot=run.theta_d_dot[k, j],
                                theta=run.theta[k, j], theta_dot=run.theta_dot[k, j],
                                theta_m=run.theta_m[k, j], theta_m_dot=run.theta_m_dot[k, j],
                                i_a=run.current[k, j], dt=dt).v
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
    c = _latency_run(tmp_path, 'c', LatencyModel(latency_s=0.4e-3, jitter_s=0.2e-3, drop=0.1,
                                                 seed=4))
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
        assert r.counts[CS_TOPICS[j]] == sum(1 for s in cmd[JOINTS[j]]
                                             if s % (CS_EVERY * 1_000_000) == 0)
    assert len({tuple(c) for c in cmd.values()}) == 3  # each joint skips its own samples
    last = max(max(c) for c in cmd.values())
    assert_array_equal(r.t_cmd, r.t[r.t <= last / 1e9])
    _replay_law(r)


@pytest.mark.parametrize('kwargs', [
    {'latency_s': -1e-3}, {'latency_s': math.nan}, {'latency_s': math.inf},
    {'jitter_s': -1e-6}, {'jitter_s': math.inf}, {'drop': 1.0}, {'drop': -0.1},
    {'drop': 1.5}, {'drop': math.nan}])
def test_bad_latency_model_raises_scenario_error(kwargs: dict[str, float]) -> None:
    name = next(iter(kwargs)).removesuffix('_s')
    with pytest.raises(ScenarioError, match=name):
        LatencyModel(**kwargs)


def test_cli_simulate_with_latency(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'lat'
    assert main(['simulate', 'sim1', '--duration', '0.2', '--latency', '0.4', '--jitter', '0.2',
                 '--drop', '0.1', '--seed', '3', '--out', str(out)]) == 0
    assert 'sim1: 0.2 s simulated' in capsys.readouterr().out
    r = read_run(out / 'bag')
    model = LatencyModel(latency_s=0.4 / 1e3, jitter_s=0.2 / 1e3, drop=0.1, seed=3)
    assert r.info['latency'] == model.as_dict()
    assert _same_data(r, _latency_run(tmp_path, 'api', model))  # the CLI is the API


@pytest.mark.parametrize('args, what', [(['--latency', '-1'], '--latency'),
                                        (['--drop', '1.5'], '--drop'),
                                        (['--jitter', 'x'], '--jitter')])
def test_cli_bad_latency_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          args: list[str], what: str) -> None:
    out = tmp_path / 'x'
    with pytest.raises(SystemExit) as exc:
        main(['simulate', 'sim1', *args, '--out', str(out), '--quiet'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    [line] = [ln for ln in err.splitlines() if 'error' in ln]
    assert line.startswith(f'fjr simulate: error: argument {what}: ') and args[1] in line
    assert not out.exists()


def test_plant_advance_switch_limits() -> None:
    """A switch at offset 0 is the new voltage held over the period, one at offset ε the old
    one (bit for bit); offsets outside [0, ε] are clipped to it."""
    s = load_scenario('sim1')
    params, eps = s.plant_params(), s.control_period
    warm = PlantCore(params, eps)
    for _ in range(30):
        warm.advance(np.array([5.0, -3.0, 2.0]))
    v_old, v_new = np.array([5.0, -3.0, 2.0]), np.array([-4.0, 6.0, 1.5])

    def step(v: np.ndarray, switches: list[tuple[float, int, float]] = ()) -> tuple[
            bytes, np.ndarray]:
        core = PlantCore(params, eps, x0=warm.x)
        v_end = core.advance(v, switches)
        assert core.k == 1
        return core.x.tobytes(), v_end

    def all_at(offset: float) -> list[tuple[float, int, float]]:
        return [(offset, j, float(v_new[j])) for j in range(3)]

    held_new, v = step(v_new)
    assert_array_equal(v, v_new)
    held_old, v = step(v_old)
    assert_array_equal(v, v_old)
    assert held_new != held_old
    for offset in (0.0, -1e-3, -1.0):  # at the start, or clipped to it
        x, v = step(v_old, all_at(offset))
        assert x == held_new, offset
        assert_array_equal(v, v_new)
    for offset in (eps, 1.5 * eps, 1.0):  # at the end, or clipped to it
        x, v = step(v_old, all_at(offset))
        assert x == held_old, offset
        assert_array_equal(v, v_new)  # in force from t_{k+1} on
    mid, v = step(v_old, all_at(0.5 * eps))
    assert mid not in (held_new, held_old)
    assert_array_equal(v, v_new)
    # One joint's switch at 0 is that joint's new voltage held; a later switch at the same
    # instant overrides an earlier one.
    v_one = v_old.copy()
    v_one[1] = v_new[1]
    assert step(v_old, [(0.0, 1, 99.0), (0.0, 1, float(v_new[1]))])[0] == step(v_one)[0]


def test_simulate_refuses_existing_bag(tmp_path: Path) -> None:
    (tmp_path / 'o' / 'bag').mkdir(parents=True)
    with pytest.raises(BagError, match='exists already'):
        simulate(load_scenario('sim1'), tmp_path / 'o', duration=0.01)


def test_read_run_rejects_non_bags(tmp_path: Path) -> None:
    with pytest.raises(BagError):
        read_run(tmp_path)


# -- the CLI -----------------------------------------------------------------------------------

def test_cli_simulate_and_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'cli'
    assert main(['simulate', 'sim1', '--duration', '0.05', '--out', str(out), '--quiet']) == 0
    text = capsys.readouterr().out
    assert 'sim1: 0.05 s simulated' in text
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert json.loads((out / 'metrics.json').read_text())['samples'] == 51
    assert main(['report', str(out)]) == 0
    rep = capsys.readouterr().out
    assert '## Metrics (SPEC §5)' in rep and "## The paper's claims (SPEC §6)" in rep
    assert '| run | joint | max' in rep and 'RMS e [rad]' in rep
    assert '| scenario | claim | verdict | measured |' in rep
    for j in JOINTS:
        assert f'| sim1 | {j} |' in rep
    assert '**holds**' in rep or '**does not hold**' in rep
    # the stored metrics and the report agree on joint 2's max error
    m = json.loads((out / 'metrics.json').read_text())['joints']['joint2']
    assert f"{m['max_abs_error_rad']:.4f}" in rep.split('| sim1 | joint2 |')[1].split('\n')[0]
    json_out = tmp_path / 'm.json'
    assert main(['report', str(out), '--json', str(json_out)]) == 0
    rows = json.loads(json_out.read_text())
    assert len(rows) == 1 and rows[0]['scenario'] == 'sim1'


def test_cli_simulate_sim2_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'sweep'
    assert main(['simulate', 'sim2', '--duration', '0.02', '--out', str(out), '--quiet']) == 0
    capsys.readouterr()
    subs = sorted(p.name for p in out.iterdir())
    assert subs == sorted(f'control_period_s_{e}' for e in (0.01, 0.005, 0.001, 0.0005))
    for eps in (0.01, 0.005, 0.001, 0.0005):
        r = read_run(out / f'control_period_s_{eps}' / 'bag')
        assert r.info['control_period_s'] == eps
        n = round(0.02 / eps)
        stamps = np.round(r.t * 1e9).astype(np.int64)
        assert_array_equal(stamps, np.arange(n + 1) * round(eps * 1e9))


def _subcommands() -> list[str]:
    [sub] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(sub.choices)


def test_cli_has_the_documented_subcommands() -> None:
    assert {'simulate', 'run', 'report', 'demo'} <= set(_subcommands())


@pytest.mark.parametrize('cmd', [[]] + [[c] for c in _subcommands()])
def test_cli_help(cmd: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*cmd, '--help'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith('usage: fjr' + (f' {cmd[0]}' if cmd else ''))


def test_cli_without_command_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2
    assert 'usage: fjr' in capsys.readouterr().err


def test_cli_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'x'
    assert main(['simulate', 'sim9', '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err
    assert err.startswith('fjr: error:') and "'sim9'" in err
    assert not out.exists()


def test_cli_bad_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'x'
    assert main(['simulate', 'sim1', '--set', 'nonsense=1', '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err
    assert err.startswith('fjr: error:') and "'nonsense'" in err
    assert main(['simulate', 'sim1', '--set', 'kp600', '--out', str(out), '--quiet']) == 2
    assert 'kp600' in capsys.readouterr().err


def test_cli_bad_trajectory_value_is_a_clean_error(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'x'
    assert main(['simulate', 'sim1', '--set', 'omega_rad_per_s=fast', '--duration', '0.01',
                 '--out', str(out), '--quiet']) == 2
    assert 'omega_rad_per_s' in capsys.readouterr().err


def test_cli_refuses_non_empty_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'busy'
    out.mkdir()
    (out / 'file').write_text('x')
    assert main(['simulate', 'sim1', '--out', str(out), '--quiet']) == 2
    assert 'not empty' in capsys.readouterr().err


def test_cli_report_missing_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['report', str(tmp_path / 'nothing')]) == 2
    assert 'no such file' in capsys.readouterr().err
    assert main(['report', str(tmp_path)]) == 2
    assert 'no rosbag2 bag' in capsys.readouterr().err


# -- metrics on a hand-made run ----------------------------------------------------------------

def _synthetic_run() -> Run:
    t = np.arange(13) * 0.5  # 0, 0.5, ..., 6.0 s
    e_a = np.array([0.5, -0.3, 0.2, 0.1, 0.0, -0.1, 0.1, 0.05, 0.02, -0.01, 0.03, -0.04, 0.02])
    e_b = np.array([-0.1, 0.2, -0.6, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3])
    theta_d = np.column_stack([np.linspace(0, 1, 13), np.full(13, 2.0)])
    theta = theta_d - np.column_stack([e_a, e_b])
    v_a = np.array([0, 10, -10, 9, 9, 6, 6.5, 3, 1, 1, -10, -10, 0], dtype=float)
    v_b = np.full(13, -5.0)
    z = np.zeros((13, 2))
    return Run(path=Path('synthetic'), info={'u_max_v': {'a': 10.0, 'b': 5.0}},
               joint_names=['a', 'b'], t=t, theta=theta, theta_dot=z,
               joint_torque=np.column_stack([np.linspace(-3, 2, 13), np.full(13, 0.5)]),
               theta_m=z, theta_m_dot=np.column_stack([np.full(13, 7.0), -np.arange(13.0)]),
               motor_torque=z,
               current=np.column_stack([[np.nan, 0.5, -2.5] + [0.0] * 10,
                                       np.linspace(0, 1.2, 13)]),
               t_ref=t, theta_d=theta_d, theta_d_dot=z, t_cmd=t,
               voltage=np.column_stack([v_a, v_b]))


def test_joint_metrics_by_hand() -> None:
    """Joint a:
    max|e| = 0.5; t >= 5 s: samples 10..12 (0.03, -0.04, 0.02) -> 0.04; final 0.02;
    t < 1 s: (0.5, -0.3) -> 0.5; RMS = sqrt(sum e^2 / 13) = sqrt(0.4159 / 13).
    v: max 10, |v| = 10 at 4 of 13 steps; jumps |dv| > 2 V stamped t >= 1 s:
    t=1 (20), 1.5 (19), 2.5 (3), 3.5 (3.5), 5 (11), 6 (10) = 6 (t=4: exactly 2, not counted;
    t=0.5: 10, before the window) over 6 - 1 = 5 s -> 1.2 /s.
    Joint b: max|e| 0.6 (t=1), t >= 5 s: 0.3, final 0.3, initial 0.2; RMS sqrt(0.51/13);
    saturated all the time at -5 V (fraction 1), no jumps (0 /s).
    """
    m = joint_metrics(_synthetic_run())
    a, b = m['a'], m['b']
    assert_allclose([a['max_abs_error_rad'], a['max_abs_error_after_5s_rad'],
                     a['final_abs_error_rad'], a['initial_max_abs_error_rad'],
                     a['rms_error_rad']],
                    [0.5, 0.04, 0.02, 0.5, math.sqrt(0.4159 / 13)], rtol=1e-12)
    assert_allclose([a['max_abs_voltage_v'], a['saturated_fraction'],
                     a['chattering_steps_per_s']], [10.0, 4 / 13, 1.2], rtol=1e-12)
    assert_allclose([b['max_abs_error_rad'], b['max_abs_error_after_5s_rad'],
                     b['final_abs_error_rad'], b['initial_max_abs_error_rad'],
                     b['rms_error_rad']],
                    [0.6, 0.3, 0.3, 0.2, math.sqrt(0.51 / 13)], rtol=1e-12)
    assert_allclose([b['max_abs_voltage_v'], b['saturated_fraction'],
                     b['chattering_steps_per_s']], [5.0, 1.0, 0.0], rtol=0, atol=0)
    assert_allclose([a['max_abs_joint_torque_nm'], b['max_abs_joint_torque_nm']], [3.0, 0.5])
    assert_allclose([a['max_abs_motor_velocity_rad_per_s'],
                     b['max_abs_motor_velocity_rad_per_s']], [7.0, 12.0])
    assert_allclose([a['max_abs_current_a'], b['max_abs_current_a']], [2.5, 1.2])  # NaN-safe


def test_run_metrics_on_synthetic_run() -> None:
    r = _synthetic_run()
    m = run_metrics(r)
    assert m['samples'] == 13 and m['duration_s'] == 6.0 and m['all_finite'] is False  # NaN Ia
    r.current = np.zeros((13, 2))
    assert run_metrics(r)['all_finite'] is True


def test_metrics_use_only_matching_reference_stamps() -> None:
    r = _synthetic_run()
    r.t_ref, r.theta_d = r.t[::2], r.theta_d[::2]  # reference only at t = 0, 1, ..., 6
    m = joint_metrics(r)
    assert_allclose(m['a']['max_abs_error_rad'], 0.5)
    assert_allclose(m['a']['rms_error_rad'],
                    math.sqrt(np.mean(np.array([0.5, 0.2, 0.0, 0.1, 0.02, 0.03, 0.02]) ** 2)))
    r.t_ref = r.t_ref + 0.25
    with pytest.raises(BagError, match='no reference stamp'):
        joint_metrics(r)


def test_motor_velocity_bound() -> None:
    info = {'u_max_v': {'a': 50.0}, 'kb_v_s_per_rad': {'a': 0.26},
            'disturbance_amplitude_v': -1.0}
    assert_allclose(motor_velocity_bound(info)['a'], 51.0 / 0.26, rtol=1e-15)


# -- claims on hand-made metrics ---------------------------------------------------------------

def _jm(max_e: float = 0.05, late: float = 0.01, rms: float = 0.5, final: float = 0.01,
        init: float = 0.02, vmax: float = 40.0, chat: float = 0.0,
        thm: float = 100.0) -> dict[str, float]:
    return {'max_abs_error_rad': max_e, 'max_abs_error_after_5s_rad': late,
            'rms_error_rad': rms, 'final_abs_error_rad': final,
            'initial_max_abs_error_rad': init, 'max_abs_voltage_v': vmax,
            'saturated_fraction': 0.0, 'chattering_steps_per_s': chat,
            'max_abs_motor_velocity_rad_per_s': thm, 'max_abs_current_a': 3.0}


def _metrics(sid: str, joints: list[dict[str, float]] | None = None,
             all_finite: bool = True) -> dict[str, Any]:
    if joints is None:
        joints = [_jm(init=0.01), _jm(init=0.02), _jm(init=0.03)]
    return {'scenario': sid, 'all_finite': all_finite,
            'u_max_v': dict.fromkeys(JOINTS, 50.0),
            'motor_velocity_bound_rad_per_s': dict.fromkeys(JOINTS, 196.0),
            'joints': dict(zip(JOINTS, joints))}


def test_claims_hold() -> None:
    runs = {'sim1': _metrics('sim1'),
            'sim3': _metrics('sim3', [_jm(init=0.01, rms=0.25), _jm(init=0.02, rms=0.25),
                                      _jm(init=0.03, rms=0.25)]),
            'sim4': _metrics('sim4', [_jm(init=0.01, rms=0.625), _jm(init=0.02, rms=0.375),
                                      _jm(init=0.03, rms=0.5)]),
            'sim5': _metrics('sim5', [_jm(final=9e-4)] * 3),
            'sim6': _metrics('sim6', [_jm(init=0.01, max_e=0.06), _jm(init=0.02, max_e=0.06),
                                      _jm(init=0.03, max_e=0.06)])}
    sweep = {eps: _metrics('sim2', [_jm(), _jm(max_e=x), _jm()])
             for eps, x in ((0.01, 0.3), (0.005, 0.1), (0.001, 0.05), (0.0005, 0.049))}
    claims = check_claims(runs, sweep)
    assert claims and all(c.holds is True for c in claims), [
        (c.scenario, c.claim, c.measured) for c in claims if not c.holds]
    names = {(c.scenario, c.claim[:9]) for c in claims}
    assert ('sim3', 'Sim 3: hi') in names and ('sim4', 'Sim 4: k̂') in names
    assert ('sim6', 'Sim 6: la') in names
    assert sum(c.scenario == 'sim2' for c in claims) == 2
    assert any('set-point' in c.claim for c in claims if c.scenario == 'sim5')


def test_claims_do_not_hold() -> None:
    bad1 = _metrics('sim1', [_jm(init=0.03, max_e=0.05, late=0.05, vmax=50.5, chat=1.0),
                             _jm(init=0.02), _jm(init=0.01, thm=200.0)], all_finite=False)
    runs = {'sim1': bad1,
            'sim3': _metrics('sim3', [_jm(rms=0.26)] * 3),
            'sim4': _metrics('sim4', [_jm(rms=0.7)] * 3),
            'sim5': _metrics('sim5', [_jm(final=2e-3)] * 3),
            'sim6': _metrics('sim6', [_jm(max_e=0.06), _jm(max_e=0.05), _jm(max_e=0.06)])}
    sweep = {eps: _metrics('sim2', [_jm(), _jm(max_e=x), _jm()])
             for eps, x in ((0.01, 0.3), (0.005, 0.1), (0.001, 0.05), (0.0005, 0.06))}
    claims = check_claims(runs, sweep)
    by = {}
    for c in claims:
        by.setdefault(c.scenario, []).append(c)
    s1 = {c.claim[:20]: c.holds for c in by['sim1']}
    # (a) finite, (a) eq. 30 bound, (d) within u_max, (d) chattering, (b), initial order
    assert all(v is False for v in s1.values()), s1
    assert len(s1) == 6
    assert [c.holds for c in by['sim3']][-1] is False  # not markedly lower (0.52 > 0.5)
    assert [c.holds for c in by['sim4']][-1] is False  # 40 % off
    assert any(c.holds is False and 'set-point' in c.claim for c in by['sim5'])
    assert [c.holds for c in by['sim6']][-1] is False  # joint 2 equal, not larger
    assert [c.holds for c in by['sim2']] == [False, False]  # non-monotone, +20 %
    assert all(c.verdict == 'does not hold' for c in claims if c.holds is False)


def test_claim_a_needs_finite_signals() -> None:
    [a] = [c for c in check_claims({'sim1': _metrics('sim1', all_finite=False)})
           if c.claim.startswith('(a) all signals')]
    assert a.holds is False and a.verdict == 'does not hold'
    # the eq. (30) bound is a separate claim, checked against the stated bound
    over = _metrics('sim1', [_jm(thm=196.5), _jm(), _jm()])
    [b] = [c for c in check_claims({'sim1': over}) if c.claim.startswith('(a) eq. (30)')]
    assert b.holds is False
    at = _metrics('sim1', [_jm(thm=196.0), _jm(), _jm()])
    [b] = [c for c in check_claims({'sim1': at}) if c.claim.startswith('(a) eq. (30)')]
    assert b.holds is True


def test_offline_run_honours_the_limits_and_exits_3_keeping_the_bag(tmp_path, capsys):
    """``limits.*`` bound the offline run as they bound the plant node (one PlantParams)."""
    from fjr_bringup.cli import main

    out = tmp_path / 'diverged'
    assert main(['simulate', 'sim1', '--set', 'limits.theta_rad=0.01', '--duration', '1',
                 '--out', str(out), '--quiet']) == 3
    err = capsys.readouterr().err
    assert 'theta_rad of joint' in err and '(bound 0.01)' in err and 'Traceback' not in err
    run = read_run(out / 'bag')
    assert 0 < run.t.size < 1001
    assert np.max(np.abs(run.theta)) <= 0.01
