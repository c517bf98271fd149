"""The typed, frozen parameter structs generated from the ParamSpec lists."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from fjr_params.gen import ROOT, TARGETS, _load, outputs
from fjr_params.spec import ParamError, ParamSpec, ParamStruct, check_value


def _structs() -> list[type[ParamStruct]]:
    import importlib

    return [
        getattr(importlib.import_module(t.path.removesuffix('.py').replace('/', '.')), t.name)
        for t in TARGETS
    ]


STRUCTS = _structs()


def _value(spec: ParamSpec) -> st.SearchStrategy[Any]:
    lo = -1e12 if spec.min is None else spec.min
    hi = 1e12 if spec.max is None else spec.max
    floats = st.floats(lo, hi, allow_nan=False)
    strategies: dict[str, st.SearchStrategy[Any]] = {
        'bool': st.booleans(),
        'string': st.text(max_size=8),
        'int': st.integers(int(math.ceil(lo)), int(math.floor(hi))),
        'double': floats | st.integers(int(math.ceil(lo)), int(math.floor(min(hi, 1e6)))),
        'double_array': st.lists(floats, max_size=4),
        'string_array': st.lists(st.text(max_size=5), max_size=4),
    }
    value = strategies[spec.type] if spec.choices is None else st.sampled_from(spec.choices)
    if spec.default is not None or spec.optional:
        return st.none() | value
    return value


@st.composite
def _values(draw: Any, cls: type[ParamStruct]) -> dict[str, Any]:
    out = {}
    for s in cls.SPECS:
        v = draw(_value(s))
        if v is not None or draw(st.booleans()):
            out[s.name] = v
    return out


def test_generated_files_are_current() -> None:
    stale = [p for p, text in outputs().items() if (ROOT / p).read_text() != text]
    assert not stale, f'run python -m fjr_params.gen: {stale} are stale'


@pytest.mark.parametrize('cls', STRUCTS, ids=lambda c: c.__name__)
def test_struct_has_every_spec(cls: type[ParamStruct]) -> None:
    t = next(t for t in TARGETS if t.name == cls.__name__)
    assert [s.name for s in cls.SPECS] == [s.name for s in _load(t.specs)]
    defaults = {s.name: s.default for s in cls.SPECS}
    required = {
        n: [0.0] if cls.spec(n).type == 'double_array' else None
        for n, d in defaults.items()
        if d is None and not cls.spec(n).optional
    }
    p = cls.from_values(
        {n: v if v is not None else _example(cls.spec(n)) for n, v in required.items()}
    )
    for s in cls.SPECS:
        if s.default is not None:
            got = p.get(s.name)
            assert (list(got) if isinstance(got, tuple) else got) == s.default, s.name
            assert (
                type(got)
                is {
                    'bool': bool,
                    'int': int,
                    'double': float,
                    'string': str,
                    'double_array': tuple,
                    'string_array': tuple,
                }[s.type]
            )


def _example(spec: ParamSpec) -> Any:
    return {
        'bool': True,
        'int': 0,
        'double': 0.0,
        'string': 'x',
        'double_array': [0.0],
        'string_array': ['a'],
    }[spec.type]


@pytest.mark.parametrize('cls', STRUCTS, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip(cls: type[ParamStruct], data: st.DataObject) -> None:
    values = data.draw(_values(cls))
    p = cls.from_values(values)
    d = p.to_dict()
    assert list(d) == [s.name for s in cls.SPECS]
    assert cls.from_values(d) == p
    for name, v in values.items():
        if v is not None:
            assert d[name] == (float(v) if cls.spec(name).type == 'double' else v)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.SPECS = ()  # type: ignore[misc]


def test_attribute_access_and_replace() -> None:
    from fjr_msgs_py.guard_gen import GuardParams
    from fjr_robot.node_params_gen import PlantNodeParams

    req = {
        s.name: [1.0, 2.0] for s in PlantNodeParams.SPECS if s.default is None and not s.optional
    }
    p = PlantNodeParams.from_values({**req, 'lockstep.command_timeout_s': 3})
    assert p.lockstep.command_timeout_s == 3.0 and isinstance(p.lockstep.command_timeout_s, float)
    assert p.motor.resistance_ohm == (1.0, 2.0)
    assert p.joint_names is None and p.dh.d_m is None
    assert isinstance(p, GuardParams) and p.expected_publishers.states == 'plant'
    q = p.replace(**{'lockstep.command_timeout_s': 4.5})
    assert q.lockstep.command_timeout_s == 4.5 and p.lockstep.command_timeout_s == 3.0
    assert q.replace(**{'lockstep.command_timeout_s': 3.0}) == p
    with pytest.raises(ParamError, match=r'^lockstep.command_timeout_s: must be >= 0.001'):
        p.replace(**{'lockstep.command_timeout_s': 0.0})
    with pytest.raises(ParamError, match=r'^lockstep.nonsense: unknown parameter'):
        p.replace(**{'lockstep.nonsense': 1.0})
    assert p.get('motor.gear_ratio') == (1.0, 2.0)


@pytest.mark.parametrize(
    'spec, value, reason',
    [
        (ParamSpec('a.b', 'double', 'x', min=0.0, max=1.0), 2.0, 'must be <='),
        (ParamSpec('a.b', 'double', 'x', min=0.0, max=1.0), -1, 'must be >='),
        (ParamSpec('a.b', 'double', 'x'), True, 'expected a number'),
        (ParamSpec('a.b', 'double', 'x'), '1.0', 'expected a number'),
        (ParamSpec('a.b', 'int', 'x'), 1.0, 'expected an integer'),
        (ParamSpec('a.b', 'int', 'x', default=1, max=3), 4, 'must be <='),
        (ParamSpec('a.b', 'bool', 'x'), 1, 'expected true or false'),
        (ParamSpec('a.b', 'string', 'x'), 3, 'expected a string'),
        (
            ParamSpec('a.b', 'string', 'x', default='u', choices=('u', 'v')),
            'w',
            "must be one of u, v, got 'w'",
        ),
        (ParamSpec('a.b', 'double_array', 'x'), 'abc', 'expected a list'),
        (ParamSpec('a.b', 'double_array', 'x'), [1.0, 'a'], 'expected a list of numbers'),
        (ParamSpec('a.b', 'double_array', 'x', min=0.0), [1.0, -1.0], 'must be >='),
        (ParamSpec('a.b', 'string_array', 'x'), ['a', 1], 'expected a list of strings'),
        (
            ParamSpec('a.b', 'string', 'the thing'),
            None,
            r'missing parameter \(required: the thing',
        ),
    ],
)
def test_bad_values_name_the_parameter(spec: ParamSpec, value: Any, reason: str) -> None:
    with pytest.raises(ParamError, match=rf'^a\.b: .*{reason}'):
        check_value(spec, value)


def test_check_value_normalises() -> None:
    assert check_value(ParamSpec('a', 'double_array', 'x'), np.array([1, 2])) == (1.0, 2.0)
    assert check_value(ParamSpec('a', 'double', 'x'), np.int64(2)) == 2.0
    assert check_value(ParamSpec('a', 'double', 'x', default=0.5), None) == 0.5
    assert check_value(ParamSpec('a', 'string', 'x', optional=True), None) is None


def test_ranges_can_be_left_to_the_cores() -> None:
    """The offline simulator checks types and presence; the ranges stay the cores' (as the
    failing-run tests of test_fastsim need out-of-range gains)."""
    spec = ParamSpec('kp', 'double', 'x', min=0.0, max=1e7)
    assert check_value(spec, 1e9, ranges=False) == 1e9
    with pytest.raises(ParamError, match='^kp: must be <= 10000000.0'):
        check_value(spec, 1e9)
    with pytest.raises(ParamError, match='^kp: expected a number'):
        check_value(spec, 'a', ranges=False)
