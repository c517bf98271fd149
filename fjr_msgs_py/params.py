"""ROS-free parameter specifications, declared by the nodes with full descriptors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
        Default value; None means required (the node fails at start-up, naming it).
    min, max : float or None
        Inclusive range advertised in the descriptor (validation may be stricter).
    read_only : bool
        True where a live change is unsafe.
    """

    name: str
    type: str
    description: str
    default: Any = None
    min: float | None = None
    max: float | None = None
    read_only: bool = True

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown parameter type {self.type!r}')


def spec_table(specs: list[ParamSpec]) -> str:
    """A Markdown table of parameters (for the README)."""
    lines = ['| parameter | type | default | range | live | description |',
             '|---|---|---|---|---|---|']
    for s in specs:
        rng = '' if s.min is None and s.max is None else f'[{s.min}, {s.max}]'
        dflt = 'required' if s.default is None else f'`{s.default}`'
        lines.append(f'| `{s.name}` | {s.type} | {dflt} | {rng} | '
                     f'{"no" if s.read_only else "yes"} | {s.description} |')
    return '\n'.join(lines)
