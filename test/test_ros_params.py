"""``declare_specs``: what a params file (or ``parameter_overrides``) sets, checked and typed.

The nodes are made as fjr's nodes make them (``automatically_declare_parameters_from_overrides
=True``); nothing spins, nothing is published but parameter events.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from fjr_params.spec import ParamSpec
from fjr_ros.ros_params import ParameterStartupError, declare_specs

SPECS = [
    ParamSpec('gain', 'double', 'a gain [1/s]', default=1.5, min=0.0, max=10.0),
    ParamSpec('count', 'int', 'a count', default=3),
    ParamSpec('names', 'string_array', 'names (required)'),
    ParamSpec('weights', 'double_array', 'weights [-]', default=[1.0, 2.0], read_only=False),
    ParamSpec('mode', 'string', 'a mode', default='a'),
]


@pytest.fixture(scope='module')
def context(rclpy_context: Context) -> Context:
    """The module's rclpy context (test/conftest.py)."""
    return rclpy_context


@contextmanager
def node(
    context: Context, overrides: dict[str, Any] | None = None, params_file: Path | None = None
) -> Iterator[Node]:
    args = ['--ros-args', '--params-file', str(params_file)] if params_file else None
    n = Node(
        'params_test',
        context=context,
        cli_args=args,
        use_global_arguments=False,
        parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()],
        automatically_declare_parameters_from_overrides=True,
    )
    try:
        yield n
    finally:
        n.destroy_node()


def test_defaults_and_set_values(context: Context) -> None:
    with node(context, {'names': ['x', 'y'], 'count': 7}) as n:
        values = declare_specs(n, SPECS)
        assert values == {
            'gain': 1.5,
            'count': 7,
            'names': ['x', 'y'],
            'weights': [1.0, 2.0],
            'mode': 'a',
        }
        assert n.get_parameter('count').value == 7
        assert n.describe_parameter('gain').read_only
        assert not n.describe_parameter('weights').read_only
        assert n.describe_parameter('gain').floating_point_range[0].to_value == 10.0


def test_params_file_integers_become_doubles(context: Context, tmp_path: Path) -> None:
    f = tmp_path / 'p.yaml'
    f.write_text(
        yaml.safe_dump(
            {
                'params_test': {
                    'ros__parameters': {
                        'gain': 2,
                        'weights': [1, 2, 3],
                        'names': ['a'],
                        'use_sim_time': True,
                    }
                }
            }
        )
    )
    with node(context, params_file=f) as n:
        values = declare_specs(n, SPECS)
        assert values['gain'] == 2.0 and isinstance(values['gain'], float)
        assert values['weights'] == [1.0, 2.0, 3.0]
        assert all(isinstance(v, float) for v in values['weights'])
        assert n.get_parameter('gain').type_ == Parameter.Type.DOUBLE
        assert n.get_parameter('use_sim_time').value is True


@pytest.mark.parametrize(
    'overrides, match',
    [
        ({}, "parameter 'names' is required"),
        ({'names': ['a'], 'gain': 'fast'}, "parameter 'gain'"),
        ({'names': ['a'], 'gain': 11.0}, "parameter 'gain'"),
        ({'names': ['a'], 'count': 1.5}, "parameter 'count'"),
        ({'names': ['a'], 'gian': 1.0, 'zz': 1}, 'unknown parameter.*: gian, zz'),
    ],
)
def test_bad_parameters_are_named(context: Context, overrides: dict[str, Any], match: str) -> None:
    with node(context, overrides) as n, pytest.raises(ParameterStartupError, match=match):
        declare_specs(n, SPECS)
