"""The controller side's typed node parameters and their conversion to core parameters.

ROS-free: the controller node declares :data:`~fjr_msgs_py.controller_params.CONTROLLER_SPECS`
(with descriptors) and the offline simulator reads the same names from the same params files;
both go through :class:`~fjr_msgs_py.controller_params_gen.ControllerNodeParams` (and
:class:`~fjr_msgs_py.controller_params_gen.TrajectoryNodeParams`) to identical
:class:`~fjr_controller.law.VoltageLawParams`, :class:`~fjr_controller.baselines.CascadeParams`
and :class:`~fjr_controller.trajectory.TrajectoryParams`. :func:`law_fields` and
:func:`cascade_fields` are the one map from a node parameter to a core field.
"""

from __future__ import annotations

from typing import Any, Mapping

from fjr_controller.baselines import CascadeParams
from fjr_controller.controllers import CONTROLLERS
from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import VoltageLawParams
from fjr_controller.trajectory import TrajectoryParams
from fjr_msgs_py.controller_params_gen import ControllerNodeParams, TrajectoryNodeParams
from fjr_params.spec import ParamError, ParamStruct, check_value

_N = ControllerNodeParams.names()
_T = TrajectoryNodeParams.names()


def law_fields(p: ControllerNodeParams) -> dict[str, Any]:
    """``{VoltageLawParams field: value}`` of a controller's parameters.

    Of :meth:`~ControllerNodeParams.names`: each field's parameter name.
    """
    hw = p.hw
    return {
        'kp': p.kp,
        'kd': p.kd,
        'ki': p.ki,
        'beta': p.beta,
        'kb_hat': p.kb_hat_v_s_per_rad,
        'u_max': p.u_max_v,
        'r_hat': p.r_hat_ohm,
        'observer_bandwidth': hw.observer_bandwidth_rad_per_s,
        'spring_rate': hw.observer_spring_rate_per_s2,
        'gear_ratio': hw.observer_gear_ratio,
        'md_filter_tau': hw.md_filter_s,
        'md_filter_order': hw.md_filter_order,
        'latency': hw.latency_s,
        'gap_aware': hw.gap_aware,
        'tde_filter_tau': hw.tde_filter_s,
        'received_voltage': hw.received_voltage,
        'period': p.control_period_s,
    }


def cascade_fields(p: ControllerNodeParams) -> dict[str, Any]:
    """``{CascadeParams field: value}`` (k̂b and u_max are shared with the voltage law)."""
    c = p.cascade
    return {
        'kp': c.kp_a_per_rad,
        'kd': c.kd_a_s_per_rad,
        'ki': c.ki_a_per_rad_s,
        'kf': c.kf_a_s_per_rad,
        'r_hat': c.gear_ratio,
        'kpi': c.kpi_v_per_a,
        'kii': c.kii_v_per_a_s,
        'kb_hat': p.kb_hat_v_s_per_rad,
        'i_max': c.i_max_a,
        'u_max': p.u_max_v,
    }


#: Voltage-law parameter name -> VoltageLawParams field.
LAW_PARAMETER_FIELDS: dict[str, str] = {str(n): f for f, n in law_fields(_N).items()}
#: Cascade / composite parameter name -> CascadeParams field.
CASCADE_PARAMETER_FIELDS: dict[str, str] = {str(n): f for f, n in cascade_fields(_N).items()}


def _values(
    cls: type[ParamStruct], fields: Mapping[str, str], p: Mapping[str, Any]
) -> dict[str, Any]:
    """``{field: checked value}`` of the parameters ``fields`` names, from flat ROS values.

    The other parameters need not be there; the ranges are left to the laws' own checks.
    """
    try:
        return {
            f: check_value(cls.spec(name), p.get(name), ranges=False) for name, f in fields.items()
        }
    except ParamError as exc:
        raise ControllerParameterError(str(exc)) from exc


def _build(cls: Any, fields: dict[str, str], values: Mapping[str, Any]) -> Any:
    """``cls(**values)``; an error names the ROS parameter, not the field."""
    try:
        return cls(**values)
    except ControllerParameterError as exc:
        field, sep, reason = str(exc).partition(':')
        ros_name = {f: n for n, f in fields.items()}.get(field)
        if ros_name is None or not sep:
            raise
        raise ControllerParameterError(f'{ros_name}:{reason}') from exc


def controller_node_params(
    p: Mapping[str, Any] | ControllerNodeParams, *, ranges: bool = True
) -> ControllerNodeParams:
    """The controller node's typed parameters.

    ``p``: the struct itself, or flat ROS values (names the node does not declare are left
    alone, as a ``/**`` block holds them). ``ranges``: check the declared ranges too (the
    node; False for the offline simulator, where the laws' own checks apply).

    Raises
    ------
    ControllerParameterError
        Naming the first missing parameter, or one of the wrong type or out of range.
    """
    return ControllerNodeParams.of(p, ranges=ranges, error=ControllerParameterError)


def law_params_from_ros(p: Mapping[str, Any] | ControllerNodeParams) -> VoltageLawParams:
    """Build :class:`VoltageLawParams` from a controller's parameters.

    ``p``: the struct, or flat ROS values of which only the law's are needed (absent
    hardware settings are off: their declared defaults).

    Raises
    ------
    ControllerParameterError
        Whose message starts with the ROS parameter name (e.g. ``u_max_v: must be > 0``).
    """
    values = (
        law_fields(p)
        if isinstance(p, ControllerNodeParams)
        else _values(ControllerNodeParams, LAW_PARAMETER_FIELDS, p)
    )
    built: VoltageLawParams = _build(VoltageLawParams, LAW_PARAMETER_FIELDS, values)
    return built


def trajectory_params_from_ros(p: Mapping[str, Any] | TrajectoryNodeParams) -> TrajectoryParams:
    """Build :class:`TrajectoryParams` from the trajectory node's parameters.

    Raises
    ------
    ControllerParameterError
        Whose message starts with the ROS parameter name.
    """
    p = TrajectoryNodeParams.of(p, ranges=False, error=ControllerParameterError)
    if len(p.amplitude_rad) != len(p.joint_names):
        raise ControllerParameterError(
            f'{_T.amplitude_rad}: {len(p.amplitude_rad)} values for {len(p.joint_names)} '
            f'joints {list(p.joint_names)}'
        )
    return TrajectoryParams(shape=p.shape, amplitude=p.amplitude_rad, omega=p.omega_rad_per_s)


def controller_from_ros(p: Mapping[str, Any] | ControllerNodeParams) -> str:
    """The ``controller`` parameter (its declared default if unset), one of CONTROLLERS."""
    spec = ControllerNodeParams.spec(str(_N.controller))
    name = p.controller if isinstance(p, ControllerNodeParams) else p.get(spec.name)
    if name is None:
        name = spec.default
    if name not in CONTROLLERS:
        raise ControllerParameterError(
            f'{spec.name}: must be one of {", ".join(CONTROLLERS)}, got {name!r}'
        )
    return str(name)


def cascade_params_from_ros(p: Mapping[str, Any] | ControllerNodeParams) -> CascadeParams:
    """Build :class:`CascadeParams` from the ``cascade.*`` ROS parameters.

    Raises
    ------
    ControllerParameterError
        Whose message starts with the ROS parameter name.
    """
    values = (
        cascade_fields(p)
        if isinstance(p, ControllerNodeParams)
        else _values(ControllerNodeParams, CASCADE_PARAMETER_FIELDS, p)
    )
    built: CascadeParams = _build(CascadeParams, CASCADE_PARAMETER_FIELDS, values)
    return built


def make_law(p: Mapping[str, Any] | ControllerNodeParams) -> Any:
    """The law a controller's parameters select: VoltageLaw or CascadeLaw."""
    from fjr_controller.baselines import CascadeLaw
    from fjr_controller.law import VoltageLaw

    if controller_from_ros(p) == 'voltage':
        return VoltageLaw(law_params_from_ros(p))
    return CascadeLaw(cascade_params_from_ros(p))
