"""A params file of overrides layered on a scenario (``fjr_scenario.base``, docs/scenarios.md)."""

from __future__ import annotations

from pathlib import Path
import re

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml

from fjr_sim.errors import ScenarioError
from fjr_sim.scenario import load_scenario

JOINTS = ('joint1', 'joint2', 'joint3')


def _file(path: Path, doc: dict, base: str | None = None) -> Path:
    """A ROS 2 params file of ``{node: {param: value}}`` (and a base scenario)."""
    body = {node: {'ros__parameters': params} for node, params in doc.items()}
    if base is not None:
        body['fjr_scenario'] = {'ros__parameters': {'base': base}}
    path.write_text(yaml.safe_dump(body))
    return path


def test_overrides_file_equals_the_same_sets(tmp_path: Path) -> None:
    p = _file(
        tmp_path / 'my.yaml',
        {
            'joint1_controller': {'kp': 600},
            'plant': {'motor': {'resistance_ohm': [1.0, 2.0, 3.0]}, 'duration_s': 5.0},
            '/**': {'control_period_s': 0.002},
        },
        base='sim1',
    )
    layered = load_scenario(str(p))
    sets = load_scenario(
        'sim1',
        [
            'joint1_controller:kp=600',
            'plant:motor.resistance_ohm=[1.0, 2.0, 3.0]',
            'plant:duration_s=5.0',
            '/**:control_period_s=0.002',
        ],
    )
    assert layered.params == sets.params
    assert layered.name == 'my'
    assert [f.name for f in layered.files] == ['robot.yaml', 'sim1.yaml', 'my.yaml']
    assert layered.plant_params().motor.R.tolist() == [1.0, 2.0, 3.0]
    assert [layered.law_params(j).kp for j in JOINTS] == [600, 500.0, 500.0]
    assert layered.control_period == 0.002
    assert 'fjr_scenario' not in layered.node_params_for_graph()


@settings(max_examples=25, deadline=None)
@given(
    gains=st.dictionaries(
        st.tuples(st.sampled_from(JOINTS), st.sampled_from(('kp', 'kd', 'ki', 'beta'))),
        st.floats(0.5, 5000.0),
        max_size=6,
    )
)
def test_any_gain_overrides_file_equals_sets(
    tmp_path_factory: pytest.TempPathFactory, gains: dict
) -> None:
    doc: dict = {}
    for (joint, name), value in gains.items():
        doc.setdefault(f'{joint}_controller', {})[name] = value
    p = _file(tmp_path_factory.mktemp('g') / 'gains.yaml', doc, base='sim4')
    sets = [f'{j}_controller:{n}={v!r}' for (j, n), v in gains.items()]
    assert load_scenario(str(p)).params == load_scenario('sim4', sets).params


def test_later_layers_win(tmp_path: Path) -> None:
    (tmp_path / 'sub').mkdir()
    _file(
        tmp_path / 'a.yaml',
        {
            'joint1_controller': {'kp': 600.0, 'kd': 15.0},
            'trajectory': {'amplitude_rad': [0.5, 0.5, 0.5]},
        },
        base='sim1',
    )
    # a relative base is found next to the file that names it, wherever fjr runs
    b = _file(tmp_path / 'sub' / 'b.yaml', {'joint1_controller': {'kp': 700.0}}, base='../a.yaml')
    s = load_scenario(str(b))
    assert [f.name for f in s.files] == ['robot.yaml', 'sim1.yaml', 'a.yaml', 'b.yaml']
    p = s.law_params('joint1')
    assert (p.kp, p.kd, p.ki) == (700.0, 15.0, 200.0)  # b over a over sim1
    assert s.trajectory_params().amplitude == (0.5, 0.5, 0.5)
    assert load_scenario(str(b), ['joint1_controller:kp=800']).law_params('joint1').kp == 800.0


def test_base_of_an_example_scenario_runs_on_its_robot(tmp_path: Path) -> None:
    p = _file(tmp_path / 'arm.yaml', {'plant': {'duration_s': 2.0}}, base='arm6')
    s = load_scenario(str(p))
    assert [f.name for f in s.files] == ['arm6.urdf', 'arm6.yaml', 'arm.yaml']
    assert s.params == load_scenario('arm6', ['plant:duration_s=2.0']).params


@pytest.mark.parametrize(
    'doc, base, match',
    [
        (
            {'joint1_controller': {'kpp': 600}},
            'sim1',
            "my.yaml: unknown parameter 'joint1_controller.kpp'",
        ),
        (
            {'plant': {'motor': {'resistence_ohm': [1.0, 1.0, 1.0]}}},
            'sim1',
            "my.yaml: unknown parameter 'plant.motor.resistence_ohm'",
        ),
        ({'joint1_controler': {'kp': 600}}, 'sim1', "my.yaml: unknown node 'joint1_controler'"),
        (
            {'joint4_controller': {'kp': 600}},
            'sim1',
            "my.yaml: node 'joint4_controller' controls no joint",
        ),
        ({}, 'sim9', "my.yaml: fjr_scenario.base 'sim9' is neither a scenario"),
        ({}, 'other.yaml', "my.yaml: fjr_scenario.base 'other.yaml' is neither a scenario"),
    ],
)
def test_typo_refused_naming_file_and_key(
    tmp_path: Path, doc: dict, base: str, match: str
) -> None:
    p = _file(tmp_path / 'my.yaml', doc, base=base)
    with pytest.raises(ScenarioError, match=re.escape(match)):
        load_scenario(str(p))


def test_bad_scenario_block_refused(tmp_path: Path) -> None:
    p = tmp_path / 'my.yaml'
    p.write_text(yaml.safe_dump({'fjr_scenario': {'ros__parameters': {'bsae': 'sim1'}}}))
    with pytest.raises(
        ScenarioError, match=re.escape("my.yaml: unknown parameter 'fjr_scenario.bsae'")
    ):
        load_scenario(str(p))
    p.write_text(yaml.safe_dump({'fjr_scenario': {'ros__parameters': {'base': 1}}}))
    with pytest.raises(ScenarioError, match='my.yaml: fjr_scenario.base must name a scenario'):
        load_scenario(str(p))


def test_bases_that_loop_refused(tmp_path: Path) -> None:
    _file(tmp_path / 'a.yaml', {}, base='b.yaml')
    _file(tmp_path / 'b.yaml', {}, base='a.yaml')
    with pytest.raises(
        ScenarioError, match=r'b\.yaml: fjr_scenario\.base leads back to .*a\.yaml'
    ):
        load_scenario(str(tmp_path / 'a.yaml'))


def test_overrides_without_base_refused_with_a_hint(tmp_path: Path) -> None:
    p = _file(tmp_path / 'my.yaml', {'joint1_controller': {'kp': 600}})
    with pytest.raises(
        ScenarioError, match=re.escape("missing parameter 'trajectory.joint_names'")
    ) as err:
        load_scenario(str(p))
    assert 'fjr_scenario: {ros__parameters: {base: sim1}}' in str(err.value)


def test_overrides_file_is_a_ros_params_file(tmp_path: Path) -> None:
    """rclpy reads the file as it is (the fjr_scenario block is a node no process has)."""
    from rclpy.parameter import parameter_dict_from_yaml_file

    p = _file(tmp_path / 'my.yaml', {'joint1_controller': {'kp': 600.0}}, base='sim1')
    params = parameter_dict_from_yaml_file(str(p))  # every node block of the file
    assert params['kp'].value.double_value == 600.0
    assert params['base'].value.string_value == 'sim1'
