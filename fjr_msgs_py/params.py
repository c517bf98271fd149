"""ROS-free parameter specifications, declared by the nodes with full descriptors."""

from __future__ import annotations

from dataclasses import dataclass, KW_ONLY
from typing import Any, Mapping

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

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown parameter type {self.type!r}')


def spec_table(specs: list[ParamSpec]) -> str:
    """A Markdown table of parameters (for docs/nodes.md)."""
    lines = ['| parameter | type | default | range | live | description |',
             '|---|---|---|---|---|---|']
    for s in specs:
        rng = '' if s.min is None and s.max is None else f'[{s.min}, {s.max}]'
        dflt = (('unset' if s.optional else 'required') if s.default is None
                else f'`{s.default}`')
        desc = s.description.replace('|', '\\|')
        lines.append(f'| `{s.name}` | {s.type} | {dflt} | {rng} | '
                     f'{"no" if s.read_only else "yes"} | {desc} |')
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
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return '-h' in own or '--help' in own


def node_help(executable: str, summary: str, specs: list[ParamSpec] | None,
              extra: str = '') -> str:
    """The ``--help`` text of a node executable: usage, what it does, its parameters."""
    lines = [f'usage: {executable} --ros-args [--params-file FILE] [-p NAME:=VALUE ...] '
             '[-r __node:=NAME]', '', summary, '']
    if specs:
        lines += ['parameters:']
        for s in specs:
            default = (('unset' if s.optional else 'required') if s.default is None
                       else repr(s.default))
            lines.append(f'  {s.name} ({s.type}, {default}): {s.description}')
    if extra:
        lines += ['', extra]
    lines += ['', 'Every fjr process keeps DDS on loopback when started by fjr; set '
              'ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_DOMAIN_ID yourself when you start it by '
              'hand.']
    return '\n'.join(lines)
