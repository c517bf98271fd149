"""ROS-free parameter specifications, declared by the nodes with full descriptors.

A node declares its parameters once, as a list of :class:`ParamSpec`; the ROS descriptors,
``--help``, the docs tables (:func:`spec_table`) and a typed, frozen struct
(:class:`ParamStruct`, one generated class per list: :mod:`fjr_params.gen`) come
from it.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, fields
from typing import Any, Callable, ClassVar, Mapping, Self

import numpy as np

#: Parameter types understood by :class:`ParamSpec`.
TYPES = ('bool', 'int', 'double', 'string', 'double_array', 'string_array')


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Attributes
    ----------
    name : str
        Dotted parameter name (units in the name or the description).
    type : str
        One of :data:`TYPES`.
    description : str
        What it is, with its unit.
    default : object or None
        Default value (this and the following are keyword-only); None means required (the
        node fails at start-up, naming it), unless ``optional``.
    min, max : float or None
        Inclusive range advertised in the descriptor (validation may be stricter).
    read_only : bool
        True where a live change is unsafe.
    optional : bool
        With no default: the parameter may stay unset (its value is then None).
    choices : tuple of str or None
        The values a ``string`` parameter may take (checked by :func:`check_value`).
    """

    name: str
    type: str
    description: str
    _: KW_ONLY
    default: Any = None
    min: float | None = None
    max: float | None = None
    read_only: bool = True
    optional: bool = False
    choices: tuple[str, ...] | None = None

    @property
    def default_value(self) -> Any:
        """The default as :func:`check_value` gives values (a tuple for an array)."""
        return check_value(self, self.default)

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown parameter type {self.type!r}')
        if self.choices is not None and (
            self.type != 'string'
            or (self.default is not None and self.default not in self.choices)
        ):
            raise ValueError(
                f'{self.name}: choices need a string parameter whose default is one of them'
            )


def spec_table(specs: list[ParamSpec]) -> str:
    """A Markdown table of parameters (for docs/nodes.md)."""
    lines = [
        '| parameter | type | default | range | live | description |',
        '|---|---|---|---|---|---|',
    ]
    for s in specs:
        rng = '' if s.min is None and s.max is None else f'[{s.min}, {s.max}]'
        dflt = ('unset' if s.optional else 'required') if s.default is None else f'`{s.default}`'
        desc = s.description.replace('|', '\\|')
        lines.append(
            f'| `{s.name}` | {s.type} | {dflt} | {rng} | '
            f'{"no" if s.read_only else "yes"} | {desc} |'
        )
    return '\n'.join(lines)


def with_defaults(specs: list[ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """The parameters a node declaring ``specs`` would hold: defaults overlaid by ``values``."""
    return {**{s.name: s.default for s in specs if s.default is not None}, **values}


#: The block of a params file that every node reads.
WILDCARD = '/**'

#: A graph's parameters: node name -> flat (dotted) parameter name -> value.
NodeParams = dict[str, dict[str, Any]]


def node_params(params: NodeParams, node: str) -> dict[str, Any]:
    """Effective parameters of one node: ``/**`` overlaid by the node's own block."""
    return {**params.get(WILDCARD, {}), **params.get(node, {})}


def wants_help(argv: list[str]) -> bool:
    """Whether a node's command line asks for help (``-h``/``--help`` before ``--ros-args``)."""
    own = argv[1 : argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return '-h' in own or '--help' in own


def node_help(
    executable: str,
    summary: str,
    specs: list[ParamSpec] | None,
    extra: str = '',
    *,
    node_name: str | None = None,
) -> str:
    """The ``--help`` text of a node executable: usage, what it does, its parameters.

    ``node_name``: the node's default name (default: the executable's name).
    """
    lines = [
        f'usage: {executable} --ros-args [--params-file FILE] [-p NAME:=VALUE ...] '
        '[-r __node:=NAME]',
        '',
        summary,
        '',
        f'Default node name: {node_name or executable} (-r __node:=NAME renames it).',
        '',
    ]
    if specs:
        lines += ['parameters:']
        for s in specs:
            default = (
                ('unset' if s.optional else 'required') if s.default is None else repr(s.default)
            )
            lines.append(f'  {s.name} ({s.type}, {default}): {s.description}')
    if extra:
        lines += ['', extra]
    lines += [
        '',
        'Every fjr process keeps DDS on loopback when started by fjr; set '
        'ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_DOMAIN_ID yourself when you start it by '
        'hand.',
    ]
    return '\n'.join(lines)


# -- typed, frozen parameter structs (what generate_parameter_library gives C++ nodes) ------


class ParamError(ValueError):
    """A parameter value its declaration does not allow; the message starts with its name."""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _in_range(spec: ParamSpec, value: float) -> None:
    if spec.min is not None and value < spec.min:
        raise ParamError(f'{spec.name}: must be >= {spec.min}, got {value!r}')
    if spec.max is not None and value > spec.max:
        raise ParamError(f'{spec.name}: must be <= {spec.max}, got {value!r}')


def _sequence(spec: ParamSpec, value: Any) -> tuple[Any, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)):
        raise ParamError(f'{spec.name}: expected a list ({spec.type}), got {value!r}')
    return tuple(value.tolist() if isinstance(value, np.ndarray) else value)


def check_value(spec: ParamSpec, value: Any, *, ranges: bool = True) -> Any:
    """The value of ``spec`` that ``value`` gives, checked against its type and range.

    Parameters
    ----------
    spec : ParamSpec
    value : object
        As a params file or rclpy gives it; None means not set (the default, None for an
        optional parameter without one).
    ranges : bool
        Check ``min`` / ``max`` (False: type, choices and presence only -- what the offline
        simulator checks, leaving the range to the cores, as before the structs).

    Returns
    -------
    object
        bool, int, float or str; a tuple of float or of str for the array types.

    Raises
    ------
    ParamError
        ``'<name>: <reason>'``: required but not set, the wrong type, out of range.
    """
    if value is None:
        if spec.default is None and not spec.optional:
            raise ParamError(f'{spec.name}: missing parameter (required: {spec.description})')
        return None if spec.default is None else spec.default_value
    kind = spec.type
    if kind == 'bool':
        if not isinstance(value, (bool, np.bool_)):
            raise ParamError(f'{spec.name}: expected true or false, got {value!r}')
        return bool(value)
    if kind == 'string':
        if not isinstance(value, str):
            raise ParamError(f'{spec.name}: expected a string, got {value!r}')
        if spec.choices is not None and value not in spec.choices:
            raise ParamError(
                f'{spec.name}: must be one of {", ".join(spec.choices)}, got {value!r}'
            )
        return value
    if kind == 'string_array':
        items = _sequence(spec, value)
        if not all(isinstance(v, str) for v in items):
            raise ParamError(f'{spec.name}: expected a list of strings, got {value!r}')
        return items
    if kind == 'int':
        if not _is_number(value) or isinstance(value, (float, np.floating)):
            raise ParamError(f'{spec.name}: expected an integer, got {value!r}')
        if ranges:
            _in_range(spec, int(value))
        return int(value)
    if kind == 'double':
        if not _is_number(value):
            raise ParamError(f'{spec.name}: expected a number, got {value!r}')
        if ranges:
            _in_range(spec, float(value))
        return float(value)
    items = _sequence(spec, value)  # double_array
    if not all(_is_number(v) for v in items):
        raise ParamError(f'{spec.name}: expected a list of numbers, got {value!r}')
    out = tuple(float(v) for v in items)
    for v in out if ranges else ():
        _in_range(spec, v)
    return out


@dataclass(frozen=True, kw_only=True)
class ParamGroup:
    """The parameters under one dotted prefix (``lockstep.*``), as attributes.

    Generated subclasses (:mod:`fjr_params.gen`) have one field per parameter (the
    last part of its name) and one per nested group (listed in ``_GROUPS``).
    """

    _GROUPS: ClassVar[dict[str, type[ParamGroup]]] = {}

    @classmethod
    def _build(cls, flat: Mapping[str, Any], prefix: str) -> Any:
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            group = cls._GROUPS.get(f.name)
            kwargs[f.name] = (
                group._build(flat, f'{prefix}{f.name}.')
                if group is not None
                else flat[prefix + f.name]
            )
        return cls(**kwargs)


#: :meth:`ParamStruct.names` of each struct class (built once).
_NAMES: dict[type, Any] = {}


@dataclass(frozen=True, kw_only=True)
class ParamStruct(ParamGroup):
    """A node's parameters: typed, frozen, nested by the dotted names, built from its specs.

    A generated subclass per spec list (``python -m fjr_params.gen``) names the
    fields and their types; build one with :meth:`from_values`, never field by field (that
    skips the validation). ``p.lockstep.command_timeout_s`` is ``lockstep.command_timeout_s``;
    an array parameter is a tuple.
    """

    SPECS: ClassVar[tuple[ParamSpec, ...]] = ()

    @classmethod
    def from_values(
        cls, values: Mapping[str, Any], *, strict: bool = True, ranges: bool = True
    ) -> Self:
        """The struct of ``values`` (ROS name -> value), the declared defaults for the rest.

        Parameters
        ----------
        values : mapping
            As :func:`fjr_ros.ros_params.declare_specs` or a params file's node block
            gives them; a value None counts as not set.
        strict : bool
            A name that is not declared is an error (False: ignored).
        ranges : bool
            Check the declared ranges (False: see :func:`check_value`).

        Raises
        ------
        ParamError
            Naming the first parameter that is missing, of the wrong type, out of range, or
            (strict) unknown.
        """
        if strict:
            unknown = sorted(set(values) - {s.name for s in cls.SPECS})
            if unknown:
                raise ParamError(
                    f'{unknown[0]}: unknown parameter (declared: '
                    f'{", ".join(s.name for s in cls.SPECS)})'
                )
        flat = {s.name: check_value(s, values.get(s.name), ranges=ranges) for s in cls.SPECS}
        built: Self = cls._build(flat, '')
        return built

    @classmethod
    def of(
        cls,
        p: Mapping[str, Any] | Self,
        *,
        ranges: bool = True,
        error: type[Exception] = ParamError,
    ) -> Self:
        """``p`` if it is one, else :meth:`from_values` of it (names not declared ignored).

        ``error``: the exception a :class:`ParamError` is raised as (its message kept).
        """
        if isinstance(p, cls):
            return p
        try:
            return cls.from_values(p, strict=False, ranges=ranges)  # type: ignore[arg-type]
        except ParamError as exc:
            if error is ParamError:
                raise
            raise error(str(exc)) from exc

    def get(self, name: str) -> Any:
        """The value of parameter ``name`` (a dotted ROS name; for generic code)."""
        node: Any = self
        for part in name.split('.'):
            node = getattr(node, part)
        return node

    def to_dict(self) -> dict[str, Any]:
        """``{ROS name: value}`` of every declared parameter (arrays as lists, unset: None)."""
        out: dict[str, Any] = {}
        for s in self.SPECS:
            value = self.get(s.name)
            out[s.name] = list(value) if isinstance(value, tuple) else value
        return out

    def replace(self, **changes: Any) -> Self:
        """A new struct with ``changes`` (ROS names, ``**{'a.b': v}``), validated as a whole.

        What a node's on-set callback calls for a live change: the struct it holds is only
        replaced if every new value is valid.

        Raises
        ------
        ParamError
            Naming the parameter: unknown, of the wrong type or out of range.
        """
        return self.from_values({**self.to_dict(), **changes})

    @classmethod
    def names(cls) -> Self:
        """The struct whose every parameter holds its own ROS name (a ``str``, whatever the type).

        For code that needs a parameter's name as text (an error message, a params-file key):
        ``PlantNodeParams.names().motor.resistance_ohm == 'motor.resistance_ohm'``, checked by
        mypy as an attribute path instead of a string literal. See also :meth:`name`.
        """
        cached = _NAMES.get(cls)
        if cached is None:
            cached = _NAMES[cls] = cls._build({s.name: s.name for s in cls.SPECS}, '')
        return cached

    @classmethod
    def name(cls, path: Callable[[Self], object]) -> str:
        """The ROS name of the parameter ``path`` reads: ``name(lambda p: p.lockstep.x)``."""
        return str(path(cls.names()))

    @classmethod
    def group_names(cls, group: ParamGroup) -> tuple[str, ...]:
        """The ROS names of every parameter in ``group`` (a group of :meth:`names`)."""
        out: list[str] = []
        for f in fields(group):
            value = getattr(group, f.name)
            out += cls.group_names(value) if isinstance(value, ParamGroup) else [str(value)]
        return tuple(out)

    @classmethod
    def spec(cls, name: str) -> ParamSpec:
        """The declaration of parameter ``name``."""
        for s in cls.SPECS:
            if s.name == name:
                return s
        raise KeyError(name)
