"""The URDF robot description: checked with an independent URDF consumer (pinocchio)."""

from __future__ import annotations

from xml.etree import ElementTree as ET

import numpy as np
from numpy.testing import assert_allclose
import pinocchio as pin  # the independent URDF consumer (a pinned test dependency)
import pytest

from fjr_bringup.scenario import load_scenario
from fjr_plant.dynamics import gravity_torque, mass_matrix
from fjr_plant.kinematics import dh_transform
from fjr_plant.urdf import link_frames, to_urdf



@pytest.fixture(scope='module')
def model():
    params = load_scenario('sim1').plant_params()
    return params, pin.buildModelFromXML(to_urdf(params))


def _dh_chain(params, q):
    T = np.eye(4)
    for i in range(params.n):
        T = T @ dh_transform(q[i], params.arm.d[i], params.arm.a[i], params.arm.alpha[i])
    return T


def test_pinocchio_reads_the_joints_and_masses(model):
    params, m = model
    assert list(m.names)[1:] == list(params.joint_names)
    assert m.nq == params.n
    masses = [m.inertias[i].mass for i in range(1, m.njoints)]
    assert_allclose(masses, params.arm.mass, rtol=0, atol=0)


def test_kinematics_mass_matrix_and_gravity_equal_fjrs(model):
    params, m = model
    data = m.createData()
    m.gravity.linear = np.array([0.0, 0.0, -params.arm.gravity])
    tool = m.getFrameId('tool0')
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, params.n)
        pin.framesForwardKinematics(m, data, q)
        assert_allclose(data.oMf[tool].homogeneous, _dh_chain(params, q), atol=1e-12)
        assert_allclose(pin.crba(m, data, q), mass_matrix(params.arm, q), atol=1e-12)
        assert_allclose(pin.computeGeneralizedGravity(m, data, q),
                        gravity_torque(params.arm, q), atol=1e-12)
        for i, T in enumerate(link_frames(params, q)[:-1]):
            assert_allclose(data.oMi[i + 1].homogeneous, T, atol=1e-12)


def test_ros2_control_block_carries_motors_springs_and_gears(model):
    params, _ = model
    root = ET.fromstring(to_urdf(params))
    joints = root.findall('ros2_control/joint')
    assert [j.get('name') for j in joints] == list(params.joint_names)
    p = {e.get('name'): float(e.text) for e in joints[1].findall('param')}
    assert p['stiffness_nm_per_rad'] == params.motor.k[1]
    assert p['rotor_inertia_kgm2'] == params.motor.J[1]
    red = root.find('ros2_control/transmission/joint/mechanical_reduction')
    assert float(red.text) == pytest.approx(1.0 / params.motor.r[0], rel=1e-15)
    assert [c.get('name') for c in joints[0].findall('command_interface')] == ['voltage']


def _topics(bag) -> dict[str, list]:
    from pathlib import Path

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    [f] = list(Path(bag).glob('*.mcap'))
    out: dict[str, list] = {}
    with f.open('rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, msg, dec in reader.iter_decoded_messages(topics=['/tf',
                                                                    '/robot_description',
                                                                    '/joint_states']):
            out.setdefault(ch.topic, []).append((msg.log_time, dec))
    return out


def _check_bag(bag, params) -> None:
    """The bag (read with the mcap library) has the URDF and /tf matching the recorded θ."""
    topics = _topics(bag)
    [(_, desc)] = topics['/robot_description']
    assert desc.data == to_urdf(params)
    states = {t: m for t, m in topics['/joint_states']}
    tfs = topics['/tf']
    assert len(tfs) == len(range(0, len(states), 20))  # every 20 ms of 1 ms samples
    for stamp, tf in tfs:
        q = np.array(states[stamp].position[:params.n])
        frames = {t.child_frame_id: t for t in tf.transforms}
        assert list(frames) == ['link1', 'link2', 'link3', 'tool0']
        # chain the transforms: the tool's world position equals the DH chain's
        T = np.eye(4)
        for name in frames:
            tr = frames[name].transform
            R = pin.Quaternion(tr.rotation.w, tr.rotation.x, tr.rotation.y,
                               tr.rotation.z).toRotationMatrix()
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = R, [tr.translation.x, tr.translation.y,
                                            tr.translation.z]
            T = T @ step
        assert_allclose(T, _dh_chain(params, q), atol=1e-12)


def test_offline_and_graph_bags_carry_the_urdf_and_tf(tmp_path, ros_domain_id):
    from fjr_bringup.graph import run_graph
    from fjr_bringup.simulate import simulate

    sc = load_scenario('sim1')
    params = sc.plant_params()
    _check_bag(simulate(sc, tmp_path / 'offline', 0.2).bag, params)
    res = run_graph(sc, tmp_path / 'graph', duration=0.2, composed=True,
                    domain_id=ros_domain_id, echo_plant=False)
    _check_bag(res.bag, params)


def test_fjr_urdf_command(tmp_path, capsys):
    from fjr_bringup.cli import main

    assert main(['urdf', '--out', str(tmp_path / 'arm.urdf')]) == 0
    text = (tmp_path / 'arm.urdf').read_text()
    assert pin.buildModelFromXML(text).nq == 3
    assert main(['urdf', '--robot', str(tmp_path / 'missing.yaml')]) == 2
    assert 'no such robot params file' in capsys.readouterr().err
