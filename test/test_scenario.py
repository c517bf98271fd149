"""Tests of scenario loading, ``--set`` overrides and the disturbance schedule (SPEC §1, §4)."""

from __future__ import annotations

import copy
from dataclasses import replace
import math
from pathlib import Path
import re

from numpy.testing import assert_allclose
import pytest
import yaml

from fjr_plant.disturbance import disturbance, disturbance_at_step
from fjr_robot.params import DisturbanceParams
from fjr_sim.errors import ScenarioError
from fjr_sim.scenario import (
    SCENARIO_NAMES,
    Scenario,
    apply_sets,
    config_dir,
    load_params_file,
    load_scenario,
    merge,
    node_params,
    parse_set,
    write_params_file,
)
from fjr_sim.simulate import sweep_runs

KB = 0.26
JOINTS = ('joint1', 'joint2', 'joint3')
COSINE = ('cosine', math.pi / 5)

# SPEC §4: (kp, kd, ki, beta, kb_hat / kb, u_max, (shape, omega), disturbance amplitude)
SPEC_TABLE = {
    'sim1': (500.0, 12.0, 200.0, 1.0, 0.95, 50.0, COSINE, 1.0),
    'sim2': (500.0, 12.0, 200.0, 1.0, 0.95, 50.0, COSINE, 1.0),
    'sim3': (4000.0, 100.0, 10000.0, 0.1, 0.95, 50.0, COSINE, 1.0),
    'sim4': (500.0, 12.0, 200.0, 1.0, 0.8, 50.0, COSINE, 1.0),
    'sim5': (100.0, 10.0, 65.0, 1.0, 0.8, 50.0, ('setpoint', None), 0.0),
    'sim6': (500.0, 12.0, 200.0, 1.0, 0.95, 50.0, ('cosine', 2 * math.pi / 5), 1.0),
}


def test_every_scenario_is_listed() -> None:
    assert SCENARIO_NAMES == ('sim1', 'sim2', 'sim3', 'sim4', 'sim5', 'sim6')
    for sid in SCENARIO_NAMES:
        assert (config_dir() / 'scenarios' / f'{sid}.yaml').is_file()


@pytest.mark.parametrize('sid', SCENARIO_NAMES)
def test_scenario_views_match_spec_table(sid: str) -> None:
    kp, kd, ki, beta, kb_ratio, u_max, (shape, omega), phi = SPEC_TABLE[sid]
    s = load_scenario(sid)
    assert s.name == sid
    assert [f.name for f in s.files] == ['robot.yaml', f'{sid}.yaml']
    assert s.joint_names == JOINTS
    assert s.control_period == 0.001
    assert s.duration == 20.0
    plant = s.plant_params()
    assert plant.joint_names == JOINTS
    assert_allclose(plant.motor.kb, [KB] * 3, rtol=0)
    assert_allclose(plant.motor.R, [1.26] * 3, rtol=0)
    assert_allclose(plant.motor.r, [0.01] * 3, rtol=0)
    assert_allclose(plant.motor.k, [500.0] * 3, rtol=0)
    d = plant.disturbance
    assert (d.amplitude, d.period, d.on_time) == (phi, 10.0, 5.0)
    for i, j in enumerate(JOINTS):
        lp = s.law_params(j)
        assert_allclose(
            [lp.kp, lp.kd, lp.ki, lp.beta, lp.u_max], [kp, kd, ki, beta, u_max], rtol=0
        )
        assert_allclose(lp.kb_hat / plant.motor.kb[i], kb_ratio, rtol=1e-12)
        assert_allclose(lp.r_hat, plant.motor.R[i], rtol=0)  # R_hat = R (SPEC §2)
    tp = s.trajectory_params()
    assert tp.shape == shape
    assert tp.amplitude == (1.0, 1.0, 1.0)
    if omega is not None:
        assert_allclose(tp.omega, omega, rtol=1e-15)
    assert (s.sweep() is not None) == (sid == 'sim2')


def test_sim2_sweep_and_sweep_runs() -> None:
    s = load_scenario('sim2')
    assert s.sweep() == ('control_period_s', [0.01, 0.005, 0.001, 0.0005])
    runs = sweep_runs(s)
    assert [sub for sub, _ in runs] == [
        'control_period_s_0.01',
        'control_period_s_0.005',
        'control_period_s_0.001',
        'control_period_s_0.0005',
    ]
    assert [sc.control_period for _, sc in runs] == [0.01, 0.005, 0.001, 0.0005]
    for _, sc in runs:
        # every controller sees the same eps (controller_params checks it against the plant)
        for j in JOINTS:
            assert (
                node_params(sc.params, f'{j}_controller')['control_period_s'] == sc.control_period
            )
            # the gains are the scenario's; the law's period (hw.gap_aware) is the run's ε
            assert sc.law_params(j) == replace(s.law_params(j), period=sc.control_period)
        assert 'fjr_sweep' not in sc.node_params_for_graph()
    # the original scenario is untouched
    assert s.control_period == 0.001


def test_sweep_runs_without_sweep_is_one_run() -> None:
    s = load_scenario('sim1')
    [(sub, sc)] = sweep_runs(s)
    assert sub == '' and sc is s


# -- --set semantics ---------------------------------------------------------------------------


def test_set_applies_to_every_node_with_the_parameter() -> None:
    s = load_scenario('sim1', ['kp=600'])
    assert [s.law_params(j).kp for j in JOINTS] == [600.0, 600.0, 600.0]
    assert [s.law_params(j).kd for j in JOINTS] == [12.0, 12.0, 12.0]


def test_set_with_node_applies_only_there() -> None:
    s = load_scenario('sim1', ['joint2_controller:kd=15'])
    assert [s.law_params(j).kd for j in JOINTS] == [12.0, 15.0, 12.0]
    assert [s.law_params(j).kp for j in JOINTS] == [500.0, 500.0, 500.0]


def test_sets_apply_in_order_and_compose() -> None:
    s = load_scenario(
        'sim1',
        [
            'kp=600',
            'joint3_controller:kp=700',
            'control_period_s=0.002',
            'omega_rad_per_s=1.0',
            'disturbance.amplitude_v=0.5',
        ],
    )
    assert [s.law_params(j).kp for j in JOINTS] == [600.0, 600.0, 700.0]
    assert s.control_period == 0.002
    assert s.trajectory_params().omega == 1.0
    assert s.plant_params().disturbance.amplitude == 0.5
    # with_sets returns a copy
    base = load_scenario('sim1')
    changed = base.with_sets(['kp=1'])
    assert base.law_params('joint1').kp == 500.0 and changed.law_params('joint1').kp == 1.0


@pytest.mark.parametrize(
    'item,match',
    [
        ('nonsense=1', "unknown parameter 'nonsense'"),
        ('joint2_controller:nonsense=1', "unknown parameter 'nonsense'"),
        ('joint9_controller:kp=1', "no node 'joint9_controller'"),
        ('plant:kp=1', "unknown parameter 'kp'"),
        ('kp600', 'expected \\[node:\\]name=value'),
        ('', 'expected \\[node:\\]name=value'),
        ('=5', 'empty parameter name'),
        ('joint2_controller:=5', 'empty parameter name'),
        ('kp=[1, 2', 'cannot parse value'),
    ],
)
def test_bad_set_items_raise(item: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        load_scenario('sim1', [item])


def test_parse_set() -> None:
    assert parse_set('kp=600') == (None, 'kp', 600)
    assert parse_set('joint2_controller:kd=15.5') == ('joint2_controller', 'kd', 15.5)
    assert parse_set('shape=setpoint') == (None, 'shape', 'setpoint')
    assert parse_set('amplitude_rad=[1, 0.5, 2]') == (None, 'amplitude_rad', [1, 0.5, 2])
    assert parse_set('/**:control_period_s=0.005') == ('/**', 'control_period_s', 0.005)
    assert parse_set('a=b=c') == (None, 'a', 'b=c')


def test_set_reads_exponents_without_a_dot_as_numbers() -> None:
    # YAML 1.1 (PyYAML) reads 1e9 as a string; --set takes it as the number meant.
    assert parse_set('kp=1e9') == (None, 'kp', 1e9)
    assert parse_set('amplitude_rad=[1e-1, 2E0]') == (None, 'amplitude_rad', [0.1, 2.0])
    assert parse_set('shape=inf') == (None, 'shape', 'inf')
    assert load_scenario('sim1', ['kp=2e3']).law_params('joint1').kp == 2000.0


def test_a_single_value_sets_every_joint_of_an_array_parameter() -> None:
    s = load_scenario('sim1', ['motor.rotor_inertia_kgm2=2e-4', 'amplitude_rad=0.5'])
    assert s.plant_params().motor.J.tolist() == [2e-4, 2e-4, 2e-4]
    assert list(s.trajectory_params().amplitude) == [0.5, 0.5, 0.5]
    # a list still has to have one value per joint
    with pytest.raises(ScenarioError, match='expected 3 values'):
        load_scenario('sim1', ['motor.rotor_inertia_kgm2=[1e-5, 2e-5]']).plant_params()


def test_set_value_validated_by_views() -> None:
    s = load_scenario('sim1', ['joint1_controller:kp=-5'])
    with pytest.raises(ScenarioError, match='sim1: kp: must be > 0'):
        s.law_params('joint1')
    # errors name the ROS parameter, as written in the params file
    s = load_scenario('sim1', ['joint3_controller:kb_hat_v_s_per_rad=0'])
    with pytest.raises(ScenarioError, match='sim1: kb_hat_v_s_per_rad: must be > 0'):
        s.law_params('joint3')
    s = load_scenario('sim1', ['u_max_v=-1'])
    with pytest.raises(ScenarioError, match='u_max_v: must be > 0'):
        s.law_params('joint1')
    s = load_scenario('sim1', ['kd=abc'])
    with pytest.raises(ScenarioError, match='kd: expected a number'):
        s.law_params('joint2')
    # a controller whose eps differs from the plant's is refused
    base = load_scenario('sim1')
    params = copy.deepcopy(base.params)
    params['joint2_controller']['control_period_s'] = 0.002
    with pytest.raises(ScenarioError, match='control_period_s = 0.002 differs'):
        Scenario(base.name, base.files, params).law_params('joint2')


@pytest.mark.parametrize(
    'item',
    [
        'omega_rad_per_s=fast',
        'amplitude_rad=abc',
        'amplitude_rad=[[1], [2], [3]]',
        'amplitude_rad=[5]',
    ],
)
def test_bad_trajectory_set_raises_scenario_error(item: str) -> None:
    s = load_scenario('sim1', [item])
    with pytest.raises(ScenarioError, match='amplitude_rad|omega_rad_per_s'):
        s.trajectory_params()


def test_apply_sets_does_not_mutate_input() -> None:
    params = {'a': {'x': 1}, 'b': {'x': 2, 'y': 3}}
    out = apply_sets(params, ['x=10', 'b:y=4'])
    assert out == {'a': {'x': 10}, 'b': {'x': 10, 'y': 4}}
    assert params == {'a': {'x': 1}, 'b': {'x': 2, 'y': 3}}


# -- params files ------------------------------------------------------------------------------


def _write(tmp_path: Path, text: str, name: str = 'bad.yaml') -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_params_file_not_a_mapping(tmp_path: Path) -> None:
    for i, text in enumerate(['- a\n- b\n', '42\n', '']):
        p = _write(tmp_path, text, f'list{i}.yaml')
        with pytest.raises(ScenarioError, match=re.escape(f'{p}: expected a mapping')):
            load_params_file(p)


def test_params_file_node_without_ros_parameters(tmp_path: Path) -> None:
    p = _write(tmp_path, 'plant:\n  kp: 1\n')
    with pytest.raises(ScenarioError) as exc:
        load_params_file(p)
    msg = str(exc.value)
    assert str(p) in msg and "'plant'" in msg and 'ros__parameters' in msg
    p = _write(tmp_path, 'plant: 3\n', 'scalar.yaml')
    with pytest.raises(ScenarioError, match=re.escape(f"{p}: node 'plant'")):
        load_params_file(p)
    p = _write(tmp_path, 'plant:\n  ros__parameters: {}\n  extra: 1\n', 'extra.yaml')
    with pytest.raises(ScenarioError, match=re.escape(f"{p}: node 'plant'")):
        load_params_file(p)
    p = _write(tmp_path, 'joint1_controller:\n  ros__parameters: [1, 2]\n', 'list.yaml')
    msg = re.escape(f"{p}: 'joint1_controller.ros__parameters'")
    with pytest.raises(ScenarioError, match=msg):
        load_params_file(p)


def test_params_file_invalid_yaml(tmp_path: Path) -> None:
    p = _write(tmp_path, 'plant:\n  ros__parameters:\n    kp: [1, 2\n')
    with pytest.raises(ScenarioError, match=re.escape(f'{p}: not valid YAML')):
        load_params_file(p)


def test_params_file_missing(tmp_path: Path) -> None:
    p = tmp_path / 'nope.yaml'
    with pytest.raises(ScenarioError, match=re.escape(f'{p}: cannot read')):
        load_params_file(p)


def test_unknown_scenario_name() -> None:
    with pytest.raises(ScenarioError, match="'sim9' is neither a scenario"):
        load_scenario('sim9')


def test_params_file_layout_flattened(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        '/**:\n  ros__parameters:\n    control_period_s: 0.002\n'
        '/plant:\n  ros__parameters:\n    disturbance:\n      amplitude_v: 0.5\n',
        'ok.yaml',
    )
    assert load_params_file(p) == {
        '/**': {'control_period_s': 0.002},
        'plant': {'disturbance.amplitude_v': 0.5},
    }


def test_custom_scenario_file_overrides_robot(tmp_path: Path) -> None:
    doc = yaml.safe_load((config_dir() / 'scenarios' / 'sim1.yaml').read_text())
    doc['joint2_controller']['ros__parameters']['kp'] = 123.0
    doc['plant']['ros__parameters']['motor'] = {'resistance_ohm': [1.0, 2.0, 3.0]}
    p = _write(tmp_path, yaml.safe_dump(doc), 'mine.yaml')
    s = load_scenario(str(p))
    assert s.name == 'mine' and s.files[-1] == p
    assert [s.law_params(j).kp for j in JOINTS] == [500.0, 123.0, 500.0]
    assert_allclose(s.plant_params().motor.R, [1.0, 2.0, 3.0])
    assert_allclose(s.plant_params().motor.kb, [KB] * 3)  # the rest of robot.yaml stays
    doc['joint3_controller']['ros__parameters']['beta'] = 0.0
    p2 = _write(tmp_path, yaml.safe_dump(doc), 'bad_beta.yaml')
    with pytest.raises(ScenarioError, match='bad_beta: beta: must be > 0'):
        load_scenario(str(p2)).law_params('joint3')


def test_write_params_file_round_trip(tmp_path: Path) -> None:
    s = load_scenario('sim2', ['joint2_controller:kd=15'])
    params = s.node_params_for_graph()
    back = load_params_file(write_params_file(params, tmp_path / 'p.yaml'))
    assert back == params
    assert merge([back]) == params


# -- disturbance schedule (SPEC §1) ------------------------------------------------------------


def test_disturbance_pulse_train() -> None:
    d = DisturbanceParams(1.0, 10.0, 5.0)
    assert [disturbance(d, t) for t in (0.0, 4.999, 5.0, 9.999, 10.0, 14.9, 15.1)] == [
        1.0,
        1.0,
        0.0,
        0.0,
        1.0,
        1.0,
        0.0,
    ]


@pytest.mark.parametrize(
    'eps,k,phi',
    [
        (0.001, 0, 1.0),
        (0.001, 4999, 1.0),
        (0.001, 5000, 0.0),
        (0.001, 9999, 0.0),
        (0.001, 10000, 1.0),
        (0.001, 14999, 1.0),
        (0.001, 15000, 0.0),
        (0.001, 19999, 0.0),
        (0.01, 499, 1.0),
        (0.01, 500, 0.0),
        (0.01, 999, 0.0),
        (0.01, 1000, 1.0),
        (0.01, 1499, 1.0),
        (0.01, 1500, 0.0),
    ],
)
def test_disturbance_at_step_switches_at_the_right_step(eps: float, k: int, phi: float) -> None:
    d = load_scenario('sim1').plant_params().disturbance
    assert disturbance_at_step(d, k, eps) == phi


@pytest.mark.parametrize('eps', [0.01, 0.005, 0.001, 0.0005])
def test_disturbance_at_step_whole_run(eps: float) -> None:
    """phi_k = 1 V exactly for (k mod steps-per-10-s) < steps-per-5-s, over a 20 s run."""
    d = load_scenario('sim2').plant_params().disturbance
    per = round(10.0 / eps)
    got = [disturbance_at_step(d, k, eps) for k in range(2 * per)]
    want = [1.0 if k % per < per // 2 else 0.0 for k in range(2 * per)]
    assert got == want


def test_sim5_has_no_disturbance() -> None:
    d = load_scenario('sim5').plant_params().disturbance
    assert {disturbance_at_step(d, k, 0.001) for k in range(0, 20000, 7)} == {0.0}


def test_disturbance_sampled_at_period_midpoint() -> None:
    """phi_k = phi(t_k + eps/2): an edge inside period k decides by the midpoint."""
    eps = 0.001
    early = DisturbanceParams(1.0, 10.0, 5.0004)  # edge before the midpoint 5.0005 of k=5000
    late = DisturbanceParams(1.0, 10.0, 5.0006)  # edge after it
    assert disturbance_at_step(early, 5000, eps) == 0.0
    assert disturbance_at_step(late, 5000, eps) == 1.0
    assert disturbance_at_step(early, 4999, eps) == 1.0
    # t_k = k * eps may round just below an edge (0.0003 * 50000 = 14.999999999999998);
    # the midpoint rule still switches at the exact step
    assert 50000 * 0.0003 < 15.0
    d = DisturbanceParams(1.0, 10.0, 5.0)
    assert disturbance_at_step(d, 49999, 0.0003) == 1.0
    assert disturbance_at_step(d, 50000, 0.0003) == 0.0


@pytest.mark.parametrize(
    'node, key, match',
    [
        (
            'plant',
            'motor.resistence_ohm',
            "typo.yaml: unknown parameter 'plant.motor.resistence_ohm'",
        ),
        ('joint2_controller', 'kq', "typo.yaml: unknown parameter 'joint2_controller.kq'"),
        ('joint9_controller', 'kp', "typo.yaml: node 'joint9_controller' controls no joint"),
    ],
)
def test_params_file_unknown_key_names_file_and_key(
    tmp_path: Path, node: str, key: str, match: str
) -> None:
    doc = yaml.safe_load((config_dir() / 'scenarios' / 'sim1.yaml').read_text())
    doc.setdefault(node, {'ros__parameters': {}})['ros__parameters'][key] = 1.0
    p = _write(tmp_path, yaml.safe_dump(doc), 'typo.yaml')
    with pytest.raises(ScenarioError, match=re.escape(match)):
        load_scenario(str(p))


def test_params_file_missing_key_names_node_key_and_files(tmp_path: Path) -> None:
    doc = yaml.safe_load((config_dir() / 'scenarios' / 'sim1.yaml').read_text())
    del doc['joint2_controller']['ros__parameters']['kp']
    p = _write(tmp_path, yaml.safe_dump(doc), 'nokp.yaml')
    with pytest.raises(
        ScenarioError,
        match=r"missing parameter 'joint2_controller\.kp' "
        r'\(searched: .*robot\.yaml.*nokp\.yaml\)',
    ):
        load_scenario(str(p))


def test_set_parameters_of_the_new_contract() -> None:
    """Decimation of the controller states and the reference window length are node
    parameters like any other: settable per node, refused where the node lacks them."""
    sets = [f'{j}_controller:controller_state_every_n={i + 1}' for i, j in enumerate(JOINTS)]
    s = load_scenario(
        'sim1',
        [
            *sets,
            'trajectory:window_s=0.25',
            'joint2_controller:realtime.max_sample_age_periods=2.5',
        ],
    )
    assert [s.controller_params(j)['controller_state_every_n'] for j in JOINTS] == [1, 2, 3]
    assert s.controller_params('joint2')['realtime.max_sample_age_periods'] == 2.5
    assert node_params(s.params, 'trajectory')['window_s'] == 0.25
    graph = s.node_params_for_graph()
    assert graph['trajectory']['window_s'] == 0.25
    assert graph['joint3_controller']['controller_state_every_n'] == 3
    for item in (
        'plant:window_s=1',
        'joint1_controller:window_s=1',
        'trajectory:controller_state_every_n=1',
        'plant:controller_state_every_n=1',
        'trajectory:min_subscribers=1',
    ):  # the trajectory node no longer waits
        with pytest.raises(ScenarioError, match='unknown parameter'):
            load_scenario('sim1', [item])
