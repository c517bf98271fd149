"""The plant's typed parameters from its flat ROS parameter values (``config/robot.yaml``).

:func:`plant_params_from_ros` stands above both the parameter classes
(:mod:`fjr_robot.params`) and the URDF reader (:mod:`fjr_robot.urdf`, which builds those
classes), so neither of them imports the other back.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from fjr_params.spec import NodeParams, node_params
from fjr_robot.errors import PlantParameterError
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_robot.params import (
    GEOMETRY_PARAMETER_NAMES,
    ArmParams,
    DisturbanceParams,
    DivergenceBounds,
    MotorParams,
    PlantParams,
    _vec,
    motor_fields,
)

_N = PlantNodeParams.names()


def plant_node_params(
    p: Mapping[str, Any] | PlantNodeParams, *, ranges: bool = True
) -> PlantNodeParams:
    """The plant node's typed parameters of ``p``.

    ``p``: the struct itself, or flat ROS values (names the plant does not declare are left
    alone, as a ``/**`` block holds them). ``ranges``: check the declared ranges too (the
    node; False for the offline simulator, where the model's own checks apply).

    Raises
    ------
    PlantParameterError
        Naming the first missing parameter, or one of the wrong type or out of range.
    """
    return PlantNodeParams.of(p, ranges=ranges, error=PlantParameterError)


def plant_params_from_ros(p: Mapping[str, Any] | PlantNodeParams) -> PlantParams:
    """Build :class:`~fjr_robot.params.PlantParams` from the plant node's parameters.

    Parameters
    ----------
    p : PlantNodeParams or mapping
        The node's struct, or flat ROS name -> value (a value None counts as not set; what
        is not set takes its declared default; types are checked, ranges left to the model's
        classes). With a non-empty ``robot_description`` (URDF
        text) the arm and the joint names come from it and the
        :data:`~fjr_robot.params.GEOMETRY_PARAMETER_NAMES` must not be set; without one they
        and ``joint_names`` are required.

    Raises
    ------
    PlantParameterError
        Naming the first missing or invalid parameter.
    """
    # numba-backed modules, imported when parameters are built (not to load a scenario)
    from fjr_robot.sensor import SensorParams
    from fjr_robot.urdf import arm_from_urdf, parse_urdf

    p = plant_node_params(p, ranges=False)
    description = p.robot_description
    given = {k for k in GEOMETRY_PARAMETER_NAMES if p.get(k) is not None}
    if description:
        if given:
            raise PlantParameterError(
                f'{_N.robot_description} (a URDF) gives the arm: do not '
                f'also set {", ".join(sorted(given, key=_order))}'
            )
        names, arm = arm_from_urdf(parse_urdf(description), p.gravity_mps2)
        if p.joint_names is not None and p.joint_names != names:
            raise PlantParameterError(
                f'{_N.joint_names} {list(p.joint_names)} differ from the '
                f"robot description's revolute joints {list(names)}"
            )
    else:
        missing = [k for k in (str(_N.joint_names), *GEOMETRY_PARAMETER_NAMES) if p.get(k) is None]
        if missing:
            raise PlantParameterError(f'missing robot parameter(s): {", ".join(missing)}')
        assert p.joint_names is not None
        names = p.joint_names
    n = len(names)

    def v(path: Callable[[PlantNodeParams], Any]) -> np.ndarray:
        """The array of parameter ``path`` (named by it in an error)."""
        return _vec(str(path(_N)), path(p), n)

    try:
        if not description:
            arm = ArmParams(
                d=v(lambda q: q.dh.d_m),
                a=v(lambda q: q.dh.a_m),
                alpha=v(lambda q: q.dh.alpha_rad),
                mass=v(lambda q: q.link.mass_kg),
                com=np.stack(
                    [
                        v(lambda q: q.link.com_x_m),
                        v(lambda q: q.link.com_y_m),
                        v(lambda q: q.link.com_z_m),
                    ],
                    axis=1,
                ),
                inertia=np.stack(
                    [
                        v(lambda q: q.link.ixx_kgm2),
                        v(lambda q: q.link.iyy_kgm2),
                        v(lambda q: q.link.izz_kgm2),
                    ],
                    axis=1,
                ),
                gravity=p.gravity_mps2,
            )
        values, pnames = motor_fields(p.motor, p.joint), motor_fields(_N.motor, _N.joint)
        motor = MotorParams(**{f: _vec(str(pnames[f]), values[f], n) for f in values})
        d = p.disturbance
        disturbance = DisturbanceParams(
            amplitude=d.amplitude_v, period=d.period_s, on_time=d.on_time_s
        )
        s = p.sensor
        sensor = SensorParams(
            counts_per_rev=s.encoder_counts_per_rev,
            noise_rad=s.noise_rad,
            velocity=s.velocity,
            seed=s.seed,
        )
        lim = p.limits
        bounds = DivergenceBounds(
            theta_rad=lim.theta_rad,
            theta_dot_rad_per_s=lim.theta_dot_rad_per_s,
            theta_m_rad=lim.theta_m_rad,
            theta_m_dot_rad_per_s=lim.theta_m_dot_rad_per_s,
            current_a=lim.current_a,
        )
        return PlantParams(
            joint_names=names,
            arm=arm,
            motor=motor,
            disturbance=disturbance,
            max_substep=p.integrator.max_substep_s,
            sensor=sensor,
            description=description,
            bounds=bounds,
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, PlantParameterError):
            raise
        raise PlantParameterError(str(exc)) from exc


def plant_params_of(params: NodeParams) -> PlantParams:
    """The plant's parameters in a graph's ``params`` (the plant's defaults where unset).

    Raises
    ------
    PlantParameterError
        Naming the first missing or invalid parameter.
    """
    return plant_params_from_ros(node_params(params, 'plant'))


def _order(name: str) -> int:
    return GEOMETRY_PARAMETER_NAMES.index(name)
