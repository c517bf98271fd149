"""The plant's typed parameters from its flat ROS parameter values (``config/robot.yaml``).

:func:`plant_params_from_ros` stands above both the parameter classes
(:mod:`fjr_robot.params`) and the URDF reader (:mod:`fjr_robot.urdf`, which builds those
classes), so neither of them imports the other back.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any, Mapping

import numpy as np

from fjr_msgs_py.params import node_params, NodeParams, with_defaults
from fjr_robot.errors import PlantParameterError
from fjr_robot.node_params import PLANT_SPECS
from fjr_robot.params import (_vec, ArmParams, DisturbanceParams, DivergenceBounds,
                              GEOMETRY_PARAMETER_NAMES, MotorParams, PlantParams,
                              ROBOT_PARAMETER_NAMES)


def plant_params_from_ros(p: Mapping[str, Any]) -> PlantParams:
    """Build :class:`~fjr_robot.params.PlantParams` from flat ROS parameter values.

    Parameters
    ----------
    p : mapping
        Parameter name -> value, with every name of
        :data:`~fjr_robot.params.ROBOT_PARAMETER_NAMES` (a value None counts as not set); with
        a non-empty ``robot_description`` (URDF text) the arm and the joint names come from it
        and the :data:`~fjr_robot.params.GEOMETRY_PARAMETER_NAMES` must not be set. Parameters
        with a default (:data:`~fjr_robot.node_params.PLANT_DEFAULTS`) are optional.

    Raises
    ------
    PlantParameterError
        Naming the first missing or invalid parameter.
    """
    # numba-backed modules, imported when parameters are built (not to load a scenario)
    from fjr_robot.sensor import SensorParams
    from fjr_robot.urdf import arm_from_urdf, parse_urdf

    p = with_defaults(PLANT_SPECS, p)
    description = str(p.get('robot_description') or '')
    given = {k for k, val in p.items() if val is not None}
    if description:
        clash = [k for k in GEOMETRY_PARAMETER_NAMES if k in given]
        if clash:
            raise PlantParameterError(
                f'robot_description (a URDF) gives the arm: do not also set {", ".join(clash)}')
        names, arm = arm_from_urdf(parse_urdf(description), float(p['gravity_mps2']))
        if 'joint_names' in given and tuple(p['joint_names']) != names:
            raise PlantParameterError(f'joint_names {list(p["joint_names"])} differ from the '
                                      f"robot description's revolute joints {list(names)}")
        needed = [k for k in ROBOT_PARAMETER_NAMES
                  if k not in GEOMETRY_PARAMETER_NAMES and k != 'joint_names']
    else:
        needed = list(ROBOT_PARAMETER_NAMES)
    missing = [k for k in needed if k not in given]
    if missing:
        raise PlantParameterError(f'missing robot parameter(s): {", ".join(missing)}')
    if not description:
        names = tuple(p['joint_names'])
    n = len(names)

    def v(name: str) -> np.ndarray:
        return _vec(name, p[name], n)

    try:
        if not description:
            arm = ArmParams(
                d=v('dh.d_m'), a=v('dh.a_m'), alpha=v('dh.alpha_rad'), mass=v('link.mass_kg'),
                com=np.stack([v('link.com_x_m'), v('link.com_y_m'), v('link.com_z_m')], axis=1),
                inertia=np.stack([v('link.ixx_kgm2'), v('link.iyy_kgm2'), v('link.izz_kgm2')],
                                 axis=1),
                gravity=float(p['gravity_mps2']),
            )
        motor = MotorParams(
            R=v('motor.resistance_ohm'), L=v('motor.inductance_h'),
            kb=v('motor.back_emf_v_s_per_rad'), km=v('motor.torque_constant_nm_per_a'),
            J=v('motor.rotor_inertia_kgm2'), B=v('motor.rotor_damping_nm_s_per_rad'),
            r=v('motor.gear_ratio'), k=v('joint.stiffness_nm_per_rad'),
        )
        disturbance = DisturbanceParams(amplitude=float(p['disturbance.amplitude_v']),
                                        period=float(p['disturbance.period_s']),
                                        on_time=float(p['disturbance.on_time_s']))
        sensor = SensorParams(counts_per_rev=p['sensor.encoder_counts_per_rev'],
                              noise_rad=float(p['sensor.noise_rad']),
                              velocity=str(p['sensor.velocity']), seed=p['sensor.seed'])
        bounds = DivergenceBounds(**{f.name: float(p[f'limits.{f.name}'])
                                     for f in fields(DivergenceBounds)})
        return PlantParams(joint_names=names, arm=arm, motor=motor, disturbance=disturbance,
                           max_substep=float(p['integrator.max_substep_s']), sensor=sensor,
                           description=description, bounds=bounds)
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
