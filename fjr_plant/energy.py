"""Mechanical energy of the flexible-joint arm (SPEC §1), for conservation checks.

``E = 1/2 theta_dot^T D(theta) theta_dot + 1/2 sum J theta_m_dot^2
+ 1/2 sum k (r theta_m - theta)^2 + sum m_i g z_ci``.  Along solutions of the model,
``dE/dt = sum theta_m_dot (km Ia - B theta_m_dot)``: with B = 0 and the motors open-circuited
the energy is conserved.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fjr_robot.dynamics import mass_matrix
from fjr_robot.errors import PlantParameterError
from fjr_robot.kinematics import com_positions
from fjr_robot.params import PlantParams


def mechanical_energy(params: PlantParams, x: ArrayLike) -> float:
    """Link and rotor kinetic energy, spring energy and gravity potential.

    Parameters
    ----------
    params : PlantParams
        n-joint plant.
    x : array_like, shape (5n,)
        State ``[theta, theta_dot, theta_m, theta_m_dot, Ia]``.

    Returns
    -------
    float
        Energy [J]; the gravity potential is zero at base height (z0 = 0).
    """
    n = params.n
    xv = np.asarray(x, dtype=float).reshape(-1)
    if xv.shape != (5 * n,):
        raise PlantParameterError(f'x: expected shape ({5 * n},), got {np.shape(x)}')
    th, thd, thm, thmd = xv[:n], xv[n : 2 * n], xv[2 * n : 3 * n], xv[3 * n : 4 * n]
    arm, mot = params.arm, params.motor
    link_kin = 0.5 * float(thd @ mass_matrix(arm, th) @ thd)
    rotor_kin = 0.5 * float(np.sum(mot.J * thmd**2))
    spring = 0.5 * float(np.sum(mot.k * (mot.r * thm - th) ** 2))
    gravity = float(arm.gravity * np.sum(arm.mass * com_positions(arm, th)[:, 2]))
    return link_kin + rotor_kin + spring + gravity
