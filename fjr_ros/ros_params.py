"""Declaring :class:`~fjr_params.spec.ParamSpec` lists on an rclpy node."""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.srv import ListParameters
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter

from fjr_msgs_py.contract import MODES
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import check_policy
from fjr_params.spec import ParamSpec

_RCL_TYPES = {
    'bool': Parameter.Type.BOOL,
    'int': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE,
    'string': Parameter.Type.STRING,
    'double_array': Parameter.Type.DOUBLE_ARRAY,
    'string_array': Parameter.Type.STRING_ARRAY,
}

#: Parameters rclpy declares on every node itself (allowed in a params file).
_RCLPY_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


class ParameterStartupError(RuntimeError):
    """A node cannot start because a parameter is missing, unknown or invalid."""


def startup_mode(mode: str) -> str:
    """The ``mode`` value (``lockstep`` or ``realtime``), else ParameterStartupError."""
    if mode not in MODES:
        raise ParameterStartupError(f"parameter 'mode': must be one of {MODES}")
    return str(mode)


def startup_policy(policy: str) -> str:
    """The ``foreign_publishers`` parameter's value (a policy), else ParameterStartupError."""
    try:
        return check_policy(policy)
    except ValueError as exc:
        raise ParameterStartupError(str(exc)) from exc


def report_startup_error(executable: str, exc: Exception) -> int:
    """Print ``<executable>: error: <exc>`` on stderr; return ``ExitCode.USAGE``."""
    print(f'{executable}: error: {exc}', file=sys.stderr)
    return ExitCode.USAGE


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of a spec (description, type, range, read_only)."""
    d = ParameterDescriptor(
        name=spec.name,
        type=int(_RCL_TYPES[spec.type].value),
        description=spec.description,
        read_only=spec.read_only,
        dynamic_typing=False,
    )
    if spec.min is not None or spec.max is not None:
        lo = -1e300 if spec.min is None else spec.min
        hi = 1e300 if spec.max is None else spec.max
        if spec.type == 'double':
            d.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        elif spec.type == 'int':
            d.integer_range = [
                IntegerRange(
                    from_value=int(max(lo, -(2**62))), to_value=int(min(hi, 2**62)), step=0
                )
            ]
    return d


def _coerce(spec: ParamSpec, value: Any) -> Any:
    # YAML writes 1 for 1.0; accept integers where doubles are declared.
    if spec.type == 'double' and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if spec.type == 'double_array' and isinstance(value, (list, tuple)):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def _check_type(spec: ParamSpec, value: Any) -> None:
    """Raise rclpy's type error unless ``value`` has the spec's parameter type.

    ``declare_parameter`` takes the type from the value it is given, so a value that is set
    (not the spec's default) is checked here, as rclpy checks an override against the
    declared type.
    """
    expected = _RCL_TYPES[spec.type]
    param = Parameter(spec.name, value=value)  # TypeError: no parameter type at all
    if param.type_ != expected:
        raise InvalidParameterTypeException(param, expected.name)


def declare_specs(node: Node, specs: list[ParamSpec], *, strict: bool = True) -> dict[str, Any]:
    """Declare every spec and return ``{name: value}``.

    The node must have been created with ``automatically_declare_parameters_from_overrides=
    True``: rclpy then declares every parameter the params file (or ``parameter_overrides``)
    sets, with the type of its value, and its public API (``list_parameters``,
    ``has_parameter``, ``get_parameter``) tells which were set and to what. Each spec's
    parameter is then declared again with the spec's descriptor (type, range, read-only) and
    the value set -- YAML integers coerced to doubles where doubles are declared, then checked
    for the spec's type -- or the spec's default; rclpy checks the range. A parameter set but
    not among the specs is an error, not silently ignored.

    Parameters
    ----------
    node : rclpy.node.Node
        Created with ``automatically_declare_parameters_from_overrides=True``.
    specs : list of ParamSpec
    strict : bool
        A parameter set but not among the specs is an error (False: left alone, for a node
        that reads the graph's params file without owning its ``/**`` block: the recorder).

    Returns
    -------
    dict
        The declared value of every spec, by name.

    Raises
    ------
    ParameterStartupError
        Naming the parameter: a required one is not set, a value has the wrong type or is
        out of range, or the params file sets a parameter this node does not have.
    """
    given = set(node.list_parameters([], ListParameters.Request.DEPTH_RECURSIVE).names)
    values: dict[str, Any] = {}
    for spec in specs:
        try:
            if spec.name in given:
                # rclpy declared the override with the type of its YAML value: re-declare it
                # with the spec's descriptor and the coerced value.
                value = _coerce(spec, node.get_parameter(spec.name).value)
                _check_type(spec, value)
                node.undeclare_parameter(spec.name)
            elif spec.default is None and not spec.optional:
                raise ParameterStartupError(
                    f'parameter {spec.name!r} is required ({spec.description})'
                )
            else:
                value = spec.default
            # an optional parameter without default is declared unset (value None)
            p = node.declare_parameter(
                spec.name,
                _RCL_TYPES[spec.type] if value is None else value,
                descriptor(spec),
                ignore_override=True,
            )
        except ParameterStartupError:
            raise
        except Exception as exc:  # noqa: BLE001 - rclpy raises several exception types
            raise ParameterStartupError(f'parameter {spec.name!r}: {exc}') from exc
        values[spec.name] = p.value
    known = {s.name for s in specs} | _RCLPY_PARAMETERS
    unknown = sorted(given - known)
    if unknown and strict:
        raise ParameterStartupError(
            f'unknown parameter(s) for node {node.get_name()!r}: {", ".join(unknown)}'
        )
    return values
