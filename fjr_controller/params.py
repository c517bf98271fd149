"""ROS parameter names of the controller side and their conversion to core parameters.

ROS-free: the controller node declares these names (with descriptors) and the offline
simulator reads the same names from the same params files, so both build identical
:class:`~fjr_controller.law.VoltageLawParams` and
:class:`~fjr_controller.trajectory.TrajectoryParams`.
"""

from __future__ import annotations

from typing import Any, Mapping

from fjr_controller.baselines import CascadeParams, CONTROLLERS
from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import VoltageLawParams
from fjr_controller.trajectory import TrajectoryParams

#: Voltage-law parameter name -> VoltageLawParams field.
LAW_PARAMETER_FIELDS: dict[str, str] = {
    'kp': 'kp',
    'kd': 'kd',
    'ki': 'ki',
    'beta': 'beta',
    'kb_hat_v_s_per_rad': 'kb_hat',
    'u_max_v': 'u_max',
    'r_hat_ohm': 'r_hat',
    'hw.observer_bandwidth_rad_per_s': 'observer_bandwidth',
    'hw.observer_spring_rate_per_s2': 'spring_rate',
    'hw.observer_gear_ratio': 'gear_ratio',
    'hw.md_filter_s': 'md_filter_tau',
    'hw.md_filter_order': 'md_filter_order',
    'hw.latency_s': 'latency',
    'hw.gap_aware': 'gap_aware',
    'hw.tde_filter_s': 'tde_filter_tau',
    'control_period_s': 'period',
}
#: Voltage-law parameters that may be absent (their declared defaults apply): the opt-in
#: hardware settings and the period (used only by ``hw.gap_aware``).
LAW_OPTIONAL = frozenset(('hw.observer_bandwidth_rad_per_s', 'hw.observer_spring_rate_per_s2',
                          'hw.observer_gear_ratio', 'hw.md_filter_s',
                          'hw.md_filter_order', 'hw.latency_s', 'hw.gap_aware',
                          'hw.tde_filter_s', 'control_period_s'))


def _get(p: Mapping[str, Any], name: str) -> Any:
    if name not in p:
        raise ControllerParameterError(f'{name}: missing parameter')
    return p[name]


def _build(cls: Any, fields: dict[str, str], p: Mapping[str, Any]) -> Any:
    """``cls(**fields from p)``; an error names the ROS parameter, not the field."""
    try:
        return cls(**{f: _get(p, name) for name, f in fields.items()})
    except ControllerParameterError as exc:
        field, sep, reason = str(exc).partition(':')
        ros_name = {f: n for n, f in fields.items()}.get(field)
        if ros_name is None or not sep:
            raise
        raise ControllerParameterError(f'{ros_name}:{reason}') from exc


def law_params_from_ros(p: Mapping[str, Any]) -> VoltageLawParams:
    """Build :class:`VoltageLawParams` from ROS parameter values (names as in the scenarios).

    Raises
    ------
    ControllerParameterError
        Whose message starts with the ROS parameter name (e.g. ``u_max_v: must be > 0``).
    """
    from fjr_controller.node_params import CONTROLLER_DEFAULTS

    full = {**{n: CONTROLLER_DEFAULTS[n] for n in LAW_OPTIONAL}, **p}
    return _build(VoltageLawParams, LAW_PARAMETER_FIELDS, full)


def control_period_from_ros(p: Mapping[str, Any]) -> float:
    """The control period ε [s] (``control_period_s``), validated > 0 and finite."""
    eps = _get(p, 'control_period_s')
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0.0 < eps < 1e3:
        raise ControllerParameterError(f'control_period_s: must be in (0, 1000) s, got {eps!r}')
    return float(eps)


def trajectory_params_from_ros(p: Mapping[str, Any]) -> TrajectoryParams:
    """Build :class:`TrajectoryParams` from ``shape``, ``amplitude_rad``, ``omega_rad_per_s``."""
    amp = _get(p, 'amplitude_rad')
    names = list(_get(p, 'joint_names'))
    if not isinstance(amp, (list, tuple)):
        raise ControllerParameterError(f'amplitude_rad: expected a list, got {amp!r}')
    if len(amp) != len(names):
        raise ControllerParameterError(
            f'amplitude_rad: {len(amp)} values for {len(names)} joints {names}')
    return TrajectoryParams(shape=str(_get(p, 'shape')), amplitude=tuple(amp),
                            omega=_get(p, 'omega_rad_per_s'))


#: Cascade / composite parameter name -> CascadeParams field (k̂b and u_max are shared with
#: the voltage law's ``kb_hat_v_s_per_rad`` and ``u_max_v``).
CASCADE_PARAMETER_FIELDS: dict[str, str] = {
    'cascade.kp_a_per_rad': 'kp',
    'cascade.kd_a_s_per_rad': 'kd',
    'cascade.ki_a_per_rad_s': 'ki',
    'cascade.kf_a_s_per_rad': 'kf',
    'cascade.gear_ratio': 'r_hat',
    'cascade.kpi_v_per_a': 'kpi',
    'cascade.kii_v_per_a_s': 'kii',
    'cascade.i_max_a': 'i_max',
    'kb_hat_v_s_per_rad': 'kb_hat',
    'u_max_v': 'u_max',
}


def controller_from_ros(p: Mapping[str, Any]) -> str:
    """The ``controller`` parameter, checked against :data:`CONTROLLERS`."""
    name = p.get('controller', 'voltage')
    if name not in CONTROLLERS:
        raise ControllerParameterError(
            f"controller: must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    return str(name)


def cascade_params_from_ros(p: Mapping[str, Any]) -> CascadeParams:
    """Build :class:`CascadeParams` from the ``cascade.*`` ROS parameters.

    Raises
    ------
    ControllerParameterError
        Whose message starts with the ROS parameter name.
    """
    return _build(CascadeParams, CASCADE_PARAMETER_FIELDS, p)


def make_law(p: Mapping[str, Any]) -> Any:
    """The law a controller's parameters select: VoltageLaw or CascadeLaw."""
    from fjr_controller.baselines import CascadeLaw
    from fjr_controller.law import VoltageLaw

    if controller_from_ros(p) == 'voltage':
        return VoltageLaw(law_params_from_ros(p))
    return CascadeLaw(cascade_params_from_ros(p))
