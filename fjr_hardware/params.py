"""Hardware parameters: ``<hardware><param>`` strings checked against :class:`ParamSpec` s.

ROS-free. ros2_control hands a hardware class its parameters as strings; a class declares
what it takes as a list of :class:`~fjr_params.spec.ParamSpec` (type, default, range,
description) and :func:`hardware_params` turns the strings into typed values, naming the
parameter in every error. ``spec_table(specs)`` gives the docs table.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from fjr_params.spec import ParamSpec


def _convert(spec: ParamSpec, text: str) -> Any:
    if spec.type == 'string':
        return text
    if spec.type == 'bool':
        low = text.strip().lower()
        if low not in ('true', 'false'):
            raise ValueError(
                f'hardware parameter {spec.name!r}: expected true or false, got {text!r}'
            )
        return low == 'true'
    try:
        value: float = int(text) if spec.type == 'int' else float(text)
    except ValueError as exc:
        raise ValueError(
            f'hardware parameter {spec.name!r}: expected {spec.type}, got {text!r}'
        ) from exc
    if not math.isfinite(value):
        raise ValueError(f'hardware parameter {spec.name!r}: {text!r} is not finite')
    if (spec.min is not None and value < spec.min) or (spec.max is not None and value > spec.max):
        raise ValueError(
            f'hardware parameter {spec.name!r}: {value} outside [{spec.min}, {spec.max}]'
        )
    return value


def hardware_params(
    specs: list[ParamSpec], given: Mapping[str, str], owner: str
) -> dict[str, Any]:
    """The typed parameters: defaults overlaid by ``given`` (strings).

    Parameters
    ----------
    specs : list of ParamSpec
        Types ``string``, ``bool``, ``int`` or ``double``.
    given : mapping of str to str
        ``HardwareInfo.parameters``.
    owner : str
        The plugin, named in the error for an unknown parameter.

    Raises
    ------
    ValueError
        An unknown parameter, a required one missing, a value of the wrong type or out of
        range; the message names it.
    """
    known = {s.name: s for s in specs}
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ValueError(
            f'{owner}: unknown hardware parameter(s) {unknown}; it takes {sorted(known)}'
        )
    out: dict[str, Any] = {}
    for s in specs:
        if s.name in given:
            out[s.name] = _convert(s, str(given[s.name]))
        elif s.default is None:
            raise ValueError(f'{owner}: hardware parameter {s.name!r} is required')
        else:
            out[s.name] = s.default
    return out
