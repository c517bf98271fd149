"""Arms of 3, 6 and 7 joints for the scaling figures (3 = the project's config/robot.yaml arm).

The 6- and 7-joint arms are UR5-like and iiwa-like standard-DH chains with made-up but
physical link inertials (CoM off every axis, distinct principal moments), built through the
project's own ``plant_params_from_ros`` with the motor parameters of config/robot.yaml
repeated per joint. They exist only to time and cross-check the kernels at larger n.
"""

from __future__ import annotations

import math
from typing import Any

from fjr_robot.from_ros import plant_params_from_ros
from fjr_robot.params import PlantParams
from fjr_sim.scenario import load_scenario, node_params

_PI2 = math.pi / 2
#: (d, a, alpha, mass) per joint.
_TABLES: dict[int, list[tuple[float, float, float, float]]] = {
    6: [
        (0.089, 0.0, _PI2, 3.7),
        (0.0, -0.425, 0.0, 8.4),
        (0.0, -0.392, 0.0, 2.3),
        (0.109, 0.0, _PI2, 1.2),
        (0.095, 0.0, -_PI2, 1.2),
        (0.082, 0.0, 0.0, 0.2),
    ],
    7: [
        (0.34, 0.0, -_PI2, 4.0),
        (0.0, 0.0, _PI2, 4.0),
        (0.40, 0.0, _PI2, 3.0),
        (0.0, 0.0, -_PI2, 2.7),
        (0.40, 0.0, -_PI2, 1.7),
        (0.0, 0.0, _PI2, 1.8),
        (0.126, 0.0, 0.0, 0.3),
    ],
}


def robot_flat_params() -> dict[str, Any]:
    """The plant node's flat parameters of scenario sim1 (config/robot.yaml + sim1.yaml)."""
    return node_params(load_scenario('sim1').params, 'plant')


def plant_params(n: int) -> PlantParams:
    """PlantParams of the n-joint arm (n in 3, 6, 7)."""
    base = robot_flat_params()
    if n == 3:
        return plant_params_from_ros(base)
    rows = _TABLES[n]
    p = dict(base)
    p['joint_names'] = [f'joint{i + 1}' for i in range(n)]
    p['dh.d_m'] = [r[0] for r in rows]
    p['dh.a_m'] = [r[1] for r in rows]
    p['dh.alpha_rad'] = [r[2] for r in rows]
    p['link.mass_kg'] = [r[3] for r in rows]
    p['link.com_x_m'] = [-0.5 * r[1] + 0.01 for r in rows]
    p['link.com_y_m'] = [0.02 * (1 + i % 3) for i in range(n)]
    p['link.com_z_m'] = [-0.5 * r[0] + 0.005 * i for i, r in enumerate(rows)]
    p['link.ixx_kgm2'] = [0.010 * r[3] for r in rows]
    p['link.iyy_kgm2'] = [0.012 * r[3] for r in rows]
    p['link.izz_kgm2'] = [0.008 * r[3] for r in rows]
    for key in (
        'motor.resistance_ohm',
        'motor.inductance_h',
        'motor.back_emf_v_s_per_rad',
        'motor.torque_constant_nm_per_a',
        'motor.rotor_inertia_kgm2',
        'motor.rotor_damping_nm_s_per_rad',
        'motor.gear_ratio',
        'joint.stiffness_nm_per_rad',
    ):
        p[key] = [base[key][0]] * n
    return plant_params_from_ros(p)
