"""Declaring :class:`~fjr_msgs_py.params.ParamSpec` lists on an rclpy node."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from fjr_msgs_py.params import ParamSpec

_RCL_TYPES = {
    'bool': Parameter.Type.BOOL, 'int': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
    'double_array': Parameter.Type.DOUBLE_ARRAY, 'string_array': Parameter.Type.STRING_ARRAY,
}


class ParameterStartupError(RuntimeError):
    """A node cannot start because a parameter is missing, unknown or invalid."""


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of a spec (description, type, range, read_only)."""
    d = ParameterDescriptor(name=spec.name, type=int(_RCL_TYPES[spec.type].value),
                            description=spec.description, read_only=spec.read_only,
                            dynamic_typing=False)
    if spec.min is not None or spec.max is not None:
        lo = -1e300 if spec.min is None else spec.min
        hi = 1e300 if spec.max is None else spec.max
        if spec.type == 'double':
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
        elif spec.type == 'int':
            d.integer_range = [IntegerRange(from_value=int(max(lo, -2**62)),
                                            to_value=int(min(hi, 2**62)), step=0)]
    return d


def _coerce(spec: ParamSpec, value: Any) -> Any:
    # YAML writes 1 for 1.0; accept integers where doubles are declared.
    if spec.type == 'double' and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if spec.type == 'double_array' and isinstance(value, (list, tuple)):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                for v in value]
    return value


def declare_specs(node: Node, specs: list[ParamSpec], *, strict: bool = True) -> dict[str, Any]:
    """Declare every spec and return ``{name: value}``.

    ``strict``: a parameter the params file sets that is not in ``specs`` is an error (False:
    ignored, for a node that shares the graph's params file without owning its ``/**`` block).

    Raises
    ------
    ParameterStartupError
        Naming the parameter: a required one is not set, a value has the wrong type or is
        out of range, or the params file sets a parameter this node does not have.
    """
    values: dict[str, Any] = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in specs:
        desc = descriptor(spec)
        try:
            if spec.name in overrides:
                # Coerce YAML integers where doubles are declared, then let rclpy apply
                # the (coerced) override with its type and range checks.
                value = _coerce(spec, overrides[spec.name].value)
                overrides[spec.name] = Parameter(spec.name, value=value)
            elif spec.default is None and not spec.optional:
                raise ParameterStartupError(
                    f'parameter {spec.name!r} is required ({spec.description})')
            else:
                # an optional parameter without default is declared unset (value None)
                value = _RCL_TYPES[spec.type] if spec.default is None else spec.default
            p = node.declare_parameter(spec.name, value, desc)
        except ParameterStartupError:
            raise
        except Exception as exc:  # noqa: BLE001 - rclpy raises several exception types
            raise ParameterStartupError(f'parameter {spec.name!r}: {exc}') from exc
        values[spec.name] = p.value
    known = {s.name for s in specs} | {'use_sim_time', 'start_type_description_service'}
    unknown = sorted(set(overrides) - known)
    if unknown and strict:
        raise ParameterStartupError(
            f'unknown parameter(s) for node {node.get_name()!r}: {", ".join(unknown)}')
    return values
