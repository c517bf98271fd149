"""The URDF robot description: checked with an independent URDF consumer (pinocchio)."""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
from numpy.testing import assert_allclose
import pinocchio as pin  # the independent URDF consumer (a pinned test dependency)
import pytest
from scipy.spatial.transform import Rotation

from fjr_robot.dynamics import gravity_torque, mass_matrix
from fjr_robot.kinematics import dh_transform
from fjr_robot.urdf import link_frames, to_urdf
from fjr_sim.scenario import load_scenario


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
        assert_allclose(
            pin.computeGeneralizedGravity(m, data, q), gravity_torque(params.arm, q), atol=1e-12
        )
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
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    [f] = list(Path(bag).glob('*.mcap'))
    out: dict[str, list] = {}
    with f.open('rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, msg, dec in reader.iter_decoded_messages(
            topics=['/tf', '/robot_description', '/joint_states']
        ):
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
        q = np.array(states[stamp].position[: params.n])
        frames = {t.child_frame_id: t for t in tf.transforms}
        assert list(frames) == ['link1', 'link2', 'link3', 'tool0']
        # chain the transforms: the tool's world position equals the DH chain's
        T = np.eye(4)
        for name in frames:
            tr = frames[name].transform
            R = pin.Quaternion(
                tr.rotation.w, tr.rotation.x, tr.rotation.y, tr.rotation.z
            ).toRotationMatrix()
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = R, [tr.translation.x, tr.translation.y, tr.translation.z]
            T = T @ step
        assert_allclose(T, _dh_chain(params, q), atol=1e-12)


def test_offline_and_graph_bags_carry_the_urdf_and_tf(tmp_path, ros_domain_id):
    from fjr_bringup.graph import run_graph
    from fjr_sim.simulate import simulate

    sc = load_scenario('sim1')
    params = sc.plant_params()
    _check_bag(simulate(sc, tmp_path / 'offline', 0.2).bag, params)
    res = run_graph(
        sc,
        tmp_path / 'graph',
        duration=0.2,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    _check_bag(res.bag, params)


def test_fjr_urdf_command(tmp_path, capsys):
    from fjr_bringup.cli import main

    assert main(['urdf', '--out', str(tmp_path / 'arm.urdf')]) == 0
    text = (tmp_path / 'arm.urdf').read_text()
    assert pin.buildModelFromXML(text).nq == 3
    assert main(['urdf', '--robot', str(tmp_path / 'missing.yaml')]) == 2
    assert 'no such robot file' in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# Any revolute arm from a URDF (issue 14, part 4)
# --------------------------------------------------------------------------------------------

ARM6 = Path(__file__).resolve().parents[1] / 'config' / 'arm6.urdf'


def _pin_q(m, q):
    """fjr's joint angles as pinocchio's configuration (continuous joints are cos, sin)."""
    out = np.zeros(m.nq)
    for i in range(1, m.njoints):
        j = m.joints[i]
        if j.nq == 2:
            out[j.idx_q : j.idx_q + 2] = [np.cos(q[i - 1]), np.sin(q[i - 1])]
        else:
            out[j.idx_q] = q[i - 1]
    return out


def _check_against_pinocchio(text: str, seed: int, configs: int = 30) -> None:
    """fjr's dynamics of the URDF equal pinocchio's, from the same text, to 1e-12."""
    from fjr_robot.dynamics import rnea
    from fjr_robot.urdf import arm_from_urdf, parse_urdf

    names, arm = arm_from_urdf(parse_urdf(text), 9.81)
    m = pin.buildModelFromXML(text)
    data = m.createData()
    assert list(m.names)[1:] == list(names)
    rng = np.random.default_rng(seed)
    for _ in range(configs):
        q, qd, qdd = (rng.uniform(-np.pi, np.pi, arm.n) for _ in range(3))
        qp = _pin_q(m, q)
        M = pin.crba(m, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        scale = max(1.0, float(np.max(np.abs(M))))
        assert_allclose(mass_matrix(arm, q), M, rtol=0, atol=1e-12 * scale)
        tau = pin.rnea(m, data, qp, qd, qdd)
        assert_allclose(
            rnea(arm, q, qd, qdd),
            tau,
            rtol=1e-12,
            atol=1e-12 * max(1.0, float(np.max(np.abs(tau)))),
        )
        assert_allclose(
            gravity_torque(arm, q),
            pin.computeGeneralizedGravity(m, data, qp),
            rtol=1e-12,
            atol=1e-12 * scale,
        )


def test_arm6_dynamics_equal_pinocchios():
    _check_against_pinocchio(ARM6.read_text(), seed=1)


def _nums(v) -> str:
    return ' '.join(repr(float(x)) for x in v)


def _random_urdf(rng: np.random.Generator, n: int) -> str:
    """A random serial chain: any origins and axes, full inertia tensors, fixed links between."""
    parts = ['<robot name="random">']
    links = ['base']

    def link(name: str, massless: bool = False) -> None:
        if massless:
            parts.append(f'<link name="{name}"/>')
            return
        R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        a, b, c = rng.uniform(0.1, 0.6, 3)  # a solid box: physical principal moments
        I = R @ np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) @ R.T / 12  # noqa: E741
        xyz, rpy = rng.uniform(-0.2, 0.2, 3), rng.uniform(-np.pi, np.pi, 3)
        parts.append(
            f'<link name="{name}"><inertial><origin xyz="{_nums(xyz)}" '
            f'rpy="{_nums(rpy)}"/><mass value="{float(rng.uniform(0.5, 3))!r}"/>'
            '<inertia '
            + ' '.join(
                f'{k}="{float(I[r, c])!r}"'
                for k, (r, c) in (
                    ('ixx', (0, 0)),
                    ('ixy', (0, 1)),
                    ('ixz', (0, 2)),
                    ('iyy', (1, 1)),
                    ('iyz', (1, 2)),
                    ('izz', (2, 2)),
                )
            )
            + '/></inertial></link>'
        )

    link('base')
    for k in range(n):
        if rng.random() < 0.5:  # a massive link on a fixed joint before the next joint
            link(f'fixed{k}')
            parts.append(_joint(rng, f'fix{k}', 'fixed', links[-1], f'fixed{k}', None))
            links.append(f'fixed{k}')
        link(f'l{k}')
        axis = rng.normal(size=3)
        if rng.random() < 0.3:
            axis = np.eye(3)[rng.integers(3)] * rng.choice([-1.0, 1.0])
        parts.append(
            _joint(
                rng,
                f'j{k}',
                rng.choice(['revolute', 'continuous']),
                links[-1],
                f'l{k}',
                axis / np.linalg.norm(axis),
            )
        )
        links.append(f'l{k}')
    link('tip', massless=True)
    parts.append(_joint(rng, 'tipj', 'fixed', links[-1], 'tip', None))
    return '\n'.join(parts + ['</robot>'])


def _joint(rng, name, jtype, parent, child, axis) -> str:
    xyz, rpy = rng.uniform(-0.5, 0.5, 3), rng.uniform(-np.pi, np.pi, 3)
    ax = '' if axis is None else f'<axis xyz="{_nums(axis)}"/>'
    lim = '<limit lower="-3" upper="3" effort="1" velocity="1"/>' if jtype == 'revolute' else ''
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
        f'<child link="{child}"/><origin xyz="{_nums(xyz)}" '
        f'rpy="{_nums(rpy)}"/>{ax}{lim}</joint>'
    )


@pytest.mark.parametrize('seed', range(6))
def test_random_urdf_chains_equal_pinocchio(seed):
    rng = np.random.default_rng(100 + seed)
    _check_against_pinocchio(_random_urdf(rng, int(rng.integers(1, 8))), seed, configs=10)


def test_fjr_urdf_round_trip_gives_the_dh_dynamics(model):
    """fjr's own URDF read back: the same arm (frames instead of DH), to rounding."""
    from fjr_robot.dynamics import rnea
    from fjr_robot.urdf import arm_from_urdf, parse_urdf

    params, _ = model
    names, arm = arm_from_urdf(parse_urdf(to_urdf(params)), params.arm.gravity)
    assert names == params.joint_names and not arm.is_dh
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, qd, qdd = (rng.uniform(-np.pi, np.pi, params.n) for _ in range(3))
        assert_allclose(mass_matrix(arm, q), mass_matrix(params.arm, q), atol=1e-12)
        assert_allclose(rnea(arm, q, qd, qdd), rnea(params.arm, q, qd, qdd), atol=1e-12)


def test_arm6_scenario_reads_motors_from_ros2_control():
    sc = load_scenario('arm6')
    params = sc.plant_params()
    assert params.n == 6 and params.joint_names[0] == 'shoulder_pan_joint'
    assert params.description == ARM6.read_text()
    assert_allclose(params.motor.r, 0.01, rtol=1e-15)  # 1 / mechanical_reduction 100
    assert_allclose(params.motor.k, 500.0)
    # the gripper on a fixed joint is part of wrist_3's body
    assert params.arm.mass[-1] == pytest.approx(0.1879 + 0.5)


_BASE = (
    '<robot name="r"><link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" '
    'ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
    '<link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" '
    'iyz="0" izz="1"/></inertial></link>'
)


@pytest.mark.parametrize(
    'body, message',
    [
        ('<joint', 'not valid XML'),
        (
            _BASE + '<joint name="p" type="prismatic"><parent link="a"/><child link="b"/></joint>'
            '</robot>',
            "type 'prismatic' is not supported",
        ),
        (
            _BASE + '<link name="c"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" '
            'iyy="1" iyz="0" izz="1"/></inertial></link>'
            '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/></joint>'
            '<joint name="j2" type="revolute"><parent link="a"/><child link="c"/></joint></robot>',
            'branch from one body',
        ),
        (
            '<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="continuous">'
            '<parent link="a"/><child link="b"/></joint></robot>',
            'has no mass',
        ),
        (
            _BASE + '<joint name="j" type="revolute"><parent link="a"/><child link="x"/></joint>'
            '</robot>',
            "unknown link 'x'",
        ),
        (
            _BASE + '<joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint>'
            '</robot>',
            'no revolute joint',
        ),
        (_BASE + '</robot>', 'one root link'),
    ],
)
def test_urdfs_fjr_cannot_model_are_refused(body, message):
    from fjr_robot.errors import UrdfError
    from fjr_robot.urdf import arm_from_urdf, parse_urdf

    with pytest.raises(UrdfError, match=message):
        arm_from_urdf(parse_urdf(body))


def test_ros2_control_values_missing_or_inconsistent_are_refused(tmp_path):
    from fjr_bringup.cli import main

    text = ARM6.read_text()
    missing = tmp_path / 'missing.urdf'
    missing.write_text(text.replace('<param name="inductance_h">0.00025</param>', '', 1))
    assert main(['simulate', 'arm6', '--robot', str(missing), '--out', str(tmp_path / 'a')]) == 2
    bad = tmp_path / 'bad.urdf'
    bad.write_text(
        text.replace(
            '<mechanical_reduction>100.0</mechanical_reduction>',
            '<mechanical_reduction>0.0</mechanical_reduction>',
            1,
        )
    )
    assert main(['simulate', 'arm6', '--robot', str(bad), '--out', str(tmp_path / 'b')]) == 2


def test_robot_description_and_dh_parameters_are_exclusive():
    from fjr_robot.errors import PlantParameterError
    from fjr_robot.from_ros import plant_params_from_ros

    p = dict(
        load_scenario('arm6').params['plant'],
        **{'gravity_mps2': 9.81, 'integrator.max_substep_s': 1e-4},
    )
    p['dh.d_m'] = [0.0] * 6
    with pytest.raises(PlantParameterError, match='do not also set dh.d_m'):
        plant_params_from_ros(p)
    del p['dh.d_m']
    p['joint_names'] = ['a', 'b', 'c', 'd', 'e', 'f']
    with pytest.raises(PlantParameterError, match='differ from the robot description'):
        plant_params_from_ros(p)


def test_a_params_file_with_a_urdf_robot_replaces_robot_yaml(tmp_path):
    """tuned.yaml / params.yaml of a URDF run: read again on top of robot.yaml, same robot."""
    from fjr_sim.scenario import write_params_file

    sc = load_scenario('arm6')
    path = write_params_file(sc.params, tmp_path / 'again.yaml')
    again = load_scenario(str(path))
    assert again.plant_params().description == sc.plant_params().description
    assert 'dh.d_m' not in again.params['plant']


def test_arm6_offline_and_graph_are_bit_identical(tmp_path, ros_domain_id):
    """Sim 1's controller on the six-joint URDF arm: graph = offline, /tf has the URDF's links."""
    from fjr_bag.bag import read_run
    from fjr_bringup.graph import run_graph
    from fjr_sim.simulate import simulate

    sc = load_scenario('arm6')
    offline = simulate(sc, tmp_path / 'offline', 0.2).bag
    res = run_graph(
        sc,
        tmp_path / 'graph',
        duration=0.2,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    assert all(code == 0 for code in res.returncodes.values()), res.returncodes
    a, b = read_run(offline), read_run(res.bag)
    assert a.theta.shape == (201, 6)
    for field in ('theta', 'theta_m', 'current', 'voltage'):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    topics = _topics(res.bag)
    [(_, desc)] = topics['/robot_description']
    assert desc.data == ARM6.read_text()
    m = pin.buildModelFromXML(desc.data)
    data = m.createData()
    states = {t: msg for t, msg in topics['/joint_states']}
    stamp, tf = topics['/tf'][-1]
    q = np.array(states[stamp].position[:6])
    pin.framesForwardKinematics(m, data, _pin_q(m, q))
    poses = {'base_link': np.eye(4)}
    for t in tf.transforms:  # URDF order: every parent comes before its child
        tr = t.transform
        step = np.eye(4)
        step[:3, :3] = pin.Quaternion(
            tr.rotation.w, tr.rotation.x, tr.rotation.y, tr.rotation.z
        ).toRotationMatrix()
        step[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
        poses[t.child_frame_id] = poses[t.header.frame_id] @ step
    assert set(poses) >= {'tool0', 'gripper_link', 'wrist_3_link'}
    assert_allclose(poses['tool0'], data.oMf[m.getFrameId('tool0')].homogeneous, atol=1e-12)
