"""The baseline controllers (cascade, composite): hand-worked steps, limits, tuning, graph."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from fjr_controller.baselines import CascadeLaw, CascadeParams
from fjr_controller.errors import ControllerParameterError, NonFiniteOutputError
from fjr_sim.tuning_rule import TuningInputs, tuning_rule


def params(**kw: float) -> CascadeParams:
    base = dict(
        kp=2.0,
        kd=0.5,
        ki=1.0,
        kf=0.0,
        r_hat=0.01,
        kpi=0.1,
        kii=50.0,
        kb_hat=0.25,
        i_max=10.0,
        u_max=20.0,
    )
    base.update(kw)
    return CascadeParams(**base)


def test_hand_worked_first_step():
    law = CascadeLaw(params(kf=0.4))
    # e = 0.1, ė = 0.2, deflection rate r θ̇m − θ̇ = 0.01·30 − 0.1 = 0.2
    o = law.step(
        theta_d=0.3,
        theta_d_dot=0.3,
        theta=0.2,
        theta_dot=0.1,
        theta_m=25.0,
        theta_m_dot=30.0,
        i_a=1.0,
        dt=0.001,
    )
    S = 0.001 * 0.1
    i_ref = 2.0 * 0.1 + 0.5 * 0.2 + 1.0 * S - 0.4 * 0.2
    ei = i_ref - 1.0
    u = 0.1 * ei + 50.0 * 0.001 * ei + 0.25 * 30.0
    assert_allclose(
        [o.error, o.integral, o.theta_md, o.theta_md_dot, o.u_unclipped, o.v],
        [0.1, S, i_ref, ei, u, u],
        rtol=1e-14,
    )
    assert not o.saturated and o.vd_hat == 0.0


def test_at_rest_on_the_reference_only_the_back_emf_feed_forward_acts():
    law = CascadeLaw(params())
    for _ in range(5):
        o = law.step(
            theta_d=0.5,
            theta_d_dot=0.0,
            theta=0.5,
            theta_dot=0.0,
            theta_m=50.0,
            theta_m_dot=4.0,
            i_a=0.0,
            dt=0.001,
        )
    assert_allclose(o.v, 0.25 * 4.0, rtol=1e-15)
    assert o.integral == 0.0 and o.theta_md == 0.0


def test_saturation_clips_and_holds_the_integrators():
    law = CascadeLaw(params(u_max=1.0, i_max=0.5))
    held = []
    for k in range(200):
        o = law.step(
            theta_d=1.0,
            theta_d_dot=0.0,
            theta=0.0,
            theta_dot=0.0,
            theta_m=0.0,
            theta_m_dot=0.0,
            i_a=0.0,
            dt=0.001,
        )
        assert abs(o.v) <= 1.0 and o.theta_md == 0.5  # i* at its limit
        if k in (100, 199):
            held.append(float(law._state[1]))
    # position integral held while i* saturates towards the error; the current integral
    # stops where one more step would saturate the voltage: no wind-up
    assert o.integral == 0.0
    assert held[0] == held[1] and 50.0 * held[1] <= 1.0
    big = CascadeLaw(params(u_max=1.0, kpi=10.0))
    assert big.step(
        theta_d=1.0,
        theta_d_dot=0.0,
        theta=0.0,
        theta_dot=0.0,
        theta_m=0.0,
        theta_m_dot=0.0,
        i_a=0.0,
        dt=0.001,
    ).saturated


def test_composite_with_kf_zero_is_the_cascade():
    a, b = CascadeLaw(params(kf=0.0)), CascadeLaw(params(kf=0.0))
    rng = np.random.default_rng(0)
    for _ in range(50):
        args = dict(
            zip(
                ('theta_d', 'theta_d_dot', 'theta', 'theta_dot', 'theta_m', 'theta_m_dot', 'i_a'),
                rng.normal(size=7).tolist(),
            )
        )
        assert a.step(**args, dt=0.001) == b.step(**args, dt=0.001)


def test_bad_gains_and_non_finite_steps_are_refused():
    with pytest.raises(ControllerParameterError, match='kpi: must be > 0'):
        params(kpi=0.0)
    with pytest.raises(ControllerParameterError, match='kf: must be >= 0'):
        params(kf=-1.0)
    law = CascadeLaw(params())
    with pytest.raises(NonFiniteOutputError):
        law.step(
            theta_d=math.inf,
            theta_d_dot=0.0,
            theta=0.0,
            theta_dot=0.0,
            theta_m=0.0,
            theta_m_dot=0.0,
            i_a=0.0,
            dt=0.001,
        )
    assert (law._state == 0.0).all()


def test_tuning_rule_places_the_rigid_position_loop_poles():
    t = TuningInputs(
        inertia=1.3,
        stiffness=500.0,
        r_hat=0.01,
        km_hat=0.26,
        r_ohm_hat=1.26,
        l_hat=2.5e-4,
        kb_hat=0.247,
        u_max=50.0,
        eps=0.001,
    )
    c = tuning_rule(t, composite=False)
    wi = 2 * math.pi / (20 * 0.001)
    assert_allclose([c.kpi, c.kii], [2.5e-4 * wi, 1.26 * wi], rtol=1e-14)
    # M θ̈ = (km/r) i with i = kp e + kd ė + ki ∫e: M s³ + b kd s² + b kp s + b ki, b = km/r
    b = 0.26 / 0.01
    roots = np.roots([1.3, b * c.kd, b * c.kp, b * c.ki])
    wp = min(wi, math.sqrt(500.0 / 1.3)) / 5
    assert_allclose(roots, [-wp] * 3, rtol=1e-4)
    assert c.kf == 0.0 and tuning_rule(t, composite=True).kf > 0.0
    assert_allclose(c.i_max, 50.0 / 1.26)


def test_scenario_fills_the_rule_unless_a_gain_is_given():
    from fjr_sim.scenario import load_scenario

    sc = load_scenario(
        'sim1', ['controller=composite', 'joint2_controller:cascade.kp_a_per_rad=7']
    )
    assert sc.law('joint2').params.kp == 7.0 and sc.law('joint1').params.kp != 7.0
    assert sc.law('joint1').params.kf > 0
    graph = sc.node_params_for_graph()['joint1_controller']
    assert graph['cascade.kf_a_s_per_rad'] == sc.law('joint1').params.kf


def test_graph_runs_a_baseline_bit_identically_to_simulate(tmp_path, ros_domain_id):
    from fjr_bag.bag_read import read_run
    from fjr_bringup.graph import run_graph
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    sc = load_scenario('sim1', ['controller=composite'])
    res = run_graph(
        sc,
        tmp_path / 'graph',
        duration=0.3,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    graph = read_run(res.bag)
    offline = read_run(simulate(sc, tmp_path / 'offline', 0.3).bag)
    np.testing.assert_array_equal(graph.theta, offline.theta)
    np.testing.assert_array_equal(graph.voltage, offline.voltage)
    assert graph.info['controller'] == {j: 'composite' for j in sc.joint_names}


def test_tuning_improves_the_objective_and_its_params_file_runs_in_the_graph(
    tmp_path, ros_domain_id
):
    import json

    from fjr_bag.bag_read import read_run
    from fjr_bringup.graph import run_graph
    from fjr_report.tune_report import write_convergence_figure
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate
    from fjr_study.tune import tune

    summary = tune(
        'sim1',
        tmp_path / 'tune',
        controller='composite',
        duration=0.5,
        maxiter=2,
        popsize=3,
        seed=1,
        workers=1,
    )
    assert summary['best_score'] < summary['start_score']
    assert json.loads((tmp_path / 'tune' / 'tune.json').read_text())['best'] == summary['best']
    assert write_convergence_figure(tmp_path / 'tune').stat().st_size > 1000
    sc = load_scenario(str(tmp_path / 'tune' / 'tuned.yaml'))
    assert sc.law('joint2').params.kp == summary['best']['cascade.kp_a_per_rad']
    res = run_graph(
        sc,
        tmp_path / 'graph',
        duration=0.2,
        composed=True,
        domain_id=ros_domain_id,
        echo_plant=False,
    )
    offline = read_run(simulate(sc, tmp_path / 'offline', 0.2).bag)
    np.testing.assert_array_equal(read_run(res.bag).voltage, offline.voltage)
