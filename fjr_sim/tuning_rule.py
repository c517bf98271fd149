"""The baselines' documented tuning rule: their gains from the nominal plant of one joint.

The offline side's design step (:mod:`fjr_sim.scenario` derives a baseline controller's
gains from the robot's parameters with it); the controllers themselves,
:class:`~fjr_controller.baselines.CascadeParams` and the laws, are fjr_controller's.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from fjr_controller.baselines import CascadeParams


@dataclass(frozen=True)
class TuningInputs:
    """What the tuning rule needs of one joint (nominal values).

    Attributes
    ----------
    inertia : float
        Link-side inertia M̂ the joint moves [kg m^2] (D_ii of the arm at θ = 0 plus the
        rotor reflected through the gear, J / r²).
    stiffness : float
        Joint stiffness K [N m/rad].
    r_hat, km_hat, r_ohm_hat, l_hat, kb_hat : float
        Gear ratio, torque constant [N m/A], resistance [ohm], inductance [H], back-emf
        constant [V s/rad].
    u_max : float
        Voltage limit [V].
    eps : float
        Control period [s].
    """

    inertia: float
    stiffness: float
    r_hat: float
    km_hat: float
    r_ohm_hat: float
    l_hat: float
    kb_hat: float
    u_max: float
    eps: float


#: Current-loop bandwidth as a fraction of the sampling rate: ωi = 2π / (CURRENT_PERIODS ε).
CURRENT_PERIODS = 20.0
#: Position-loop poles: ωp = min(ωi / SEPARATION, ω_joint / SEPARATION).
SEPARATION = 5.0
#: Damping ratio the composite controller's fast control aims at for the joint's spring.
FAST_DAMPING = 0.7


def tuning_rule(t: TuningInputs, composite: bool) -> CascadeParams:
    """The documented tuning of the baselines.

    - Current loop by pole-zero cancellation (the "technical optimum" of drives practice):
      ``kpi = L̂ ωi``, ``kii = R̂ ωi``, ``ωi = 2π / (20 ε)`` (50 Hz at ε = 1 ms): the closed
      current loop is first order with bandwidth ωi.
    - Position loop by pole placement on the rigid joint ``M̂ θ̈ = (k̂m / r̂) i``: a triple
      pole at ``ωp = min(ωi, ω_joint) / 5`` with ``ω_joint = sqrt(K / M̂)`` (the joint's own
      resonance, which a rigid-model design must stay below): ``kp = 3 M̂ ωp² g``,
      ``kd = 3 M̂ ωp g``, ``ki = M̂ ωp³ g`` with ``g = r̂ / k̂m`` [A per N m of joint torque].
    - Composite: ``kf = 2 ζ sqrt(K M̂) g`` with ζ = 0.7 (the joint spring's critical damping
      times ζ); cascade: ``kf = 0``.
    - ``i_max = u_max / R̂`` (the stall current), ``k̂b`` as given.
    """
    wi = 2.0 * math.pi / (CURRENT_PERIODS * t.eps)
    w_joint = math.sqrt(t.stiffness / t.inertia)
    wp = min(wi, w_joint) / SEPARATION
    g = t.r_hat / t.km_hat
    kf = 2.0 * FAST_DAMPING * math.sqrt(t.stiffness * t.inertia) * g if composite else 0.0
    return CascadeParams(
        kp=3.0 * t.inertia * wp**2 * g,
        kd=3.0 * t.inertia * wp * g,
        ki=t.inertia * wp**3 * g,
        kf=kf,
        r_hat=t.r_hat,
        kpi=t.l_hat * wi,
        kii=t.r_ohm_hat * wi,
        kb_hat=t.kb_hat,
        i_max=t.u_max / t.r_ohm_hat,
        u_max=t.u_max,
    )
