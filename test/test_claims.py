"""The paper's claims (fjr_sim/claims.py) on hand-made metrics."""

from __future__ import annotations

from typing import Any

from sim_cases import JOINTS

from fjr_sim.claims import check_claims

# -- claims on hand-made metrics ---------------------------------------------------------------


def _jm(
    max_e: float = 0.05,
    late: float = 0.01,
    rms: float = 0.5,
    final: float = 0.01,
    init: float = 0.02,
    vmax: float = 40.0,
    chat: float = 0.0,
    thm: float = 100.0,
) -> dict[str, float]:
    return {
        'max_abs_error_rad': max_e,
        'max_abs_error_after_5s_rad': late,
        'rms_error_rad': rms,
        'final_abs_error_rad': final,
        'initial_max_abs_error_rad': init,
        'max_abs_voltage_v': vmax,
        'saturated_fraction': 0.0,
        'chattering_steps_per_s': chat,
        'max_abs_motor_velocity_rad_per_s': thm,
        'max_abs_current_a': 3.0,
    }


def _metrics(
    sid: str, joints: list[dict[str, float]] | None = None, all_finite: bool = True
) -> dict[str, Any]:
    if joints is None:
        joints = [_jm(init=0.01), _jm(init=0.02), _jm(init=0.03)]
    return {
        'scenario': sid,
        'all_finite': all_finite,
        'u_max_v': dict.fromkeys(JOINTS, 50.0),
        'motor_velocity_bound_rad_per_s': dict.fromkeys(JOINTS, 196.0),
        'joints': dict(zip(JOINTS, joints)),
    }


def test_claims_hold() -> None:
    runs = {
        'sim1': _metrics('sim1'),
        'sim3': _metrics(
            'sim3', [_jm(init=0.01, rms=0.25), _jm(init=0.02, rms=0.25), _jm(init=0.03, rms=0.25)]
        ),
        'sim4': _metrics(
            'sim4', [_jm(init=0.01, rms=0.625), _jm(init=0.02, rms=0.375), _jm(init=0.03, rms=0.5)]
        ),
        'sim5': _metrics('sim5', [_jm(final=9e-4)] * 3),
        'sim6': _metrics(
            'sim6',
            [_jm(init=0.01, max_e=0.06), _jm(init=0.02, max_e=0.06), _jm(init=0.03, max_e=0.06)],
        ),
    }
    sweep = {
        eps: _metrics('sim2', [_jm(), _jm(max_e=x), _jm()])
        for eps, x in ((0.01, 0.3), (0.005, 0.1), (0.001, 0.05), (0.0005, 0.049))
    }
    claims = check_claims(runs, sweep)
    assert claims and all(c.holds is True for c in claims), [
        (c.scenario, c.claim, c.measured) for c in claims if not c.holds
    ]
    names = {(c.scenario, c.claim[:9]) for c in claims}
    assert ('sim3', 'Sim 3: hi') in names and ('sim4', 'Sim 4: k̂') in names
    assert ('sim6', 'Sim 6: la') in names
    assert sum(c.scenario == 'sim2' for c in claims) == 2
    assert any('set-point' in c.claim for c in claims if c.scenario == 'sim5')


def test_claims_do_not_hold() -> None:
    bad1 = _metrics(
        'sim1',
        [
            _jm(init=0.03, max_e=0.05, late=0.05, vmax=50.5, chat=1.0),
            _jm(init=0.02),
            _jm(init=0.01, thm=200.0),
        ],
        all_finite=False,
    )
    runs = {
        'sim1': bad1,
        'sim3': _metrics('sim3', [_jm(rms=0.26)] * 3),
        'sim4': _metrics('sim4', [_jm(rms=0.7)] * 3),
        'sim5': _metrics('sim5', [_jm(final=2e-3)] * 3),
        'sim6': _metrics('sim6', [_jm(max_e=0.06), _jm(max_e=0.05), _jm(max_e=0.06)]),
    }
    sweep = {
        eps: _metrics('sim2', [_jm(), _jm(max_e=x), _jm()])
        for eps, x in ((0.01, 0.3), (0.005, 0.1), (0.001, 0.05), (0.0005, 0.06))
    }
    claims = check_claims(runs, sweep)
    by = {}
    for c in claims:
        by.setdefault(c.scenario, []).append(c)
    s1 = {c.claim[:20]: c.holds for c in by['sim1']}
    # (a) finite, (a) eq. 30 bound, (d) within u_max, (d) chattering, (b), initial order
    assert all(v is False for v in s1.values()), s1
    assert len(s1) == 6
    assert [c.holds for c in by['sim3']][-1] is False  # not markedly lower (0.52 > 0.5)
    assert [c.holds for c in by['sim4']][-1] is False  # 40 % off
    assert any(c.holds is False and 'set-point' in c.claim for c in by['sim5'])
    assert [c.holds for c in by['sim6']][-1] is False  # joint 2 equal, not larger
    assert [c.holds for c in by['sim2']] == [False, False]  # non-monotone, +20 %
    assert all(c.verdict == 'does not hold' for c in claims if c.holds is False)


def test_claim_a_needs_finite_signals() -> None:
    [a] = [
        c
        for c in check_claims({'sim1': _metrics('sim1', all_finite=False)})
        if c.claim.startswith('(a) all signals')
    ]
    assert a.holds is False and a.verdict == 'does not hold'
    # the eq. (30) bound is a separate claim, checked against the stated bound
    over = _metrics('sim1', [_jm(thm=196.5), _jm(), _jm()])
    [b] = [c for c in check_claims({'sim1': over}) if c.claim.startswith('(a) eq. (30)')]
    assert b.holds is False
    at = _metrics('sim1', [_jm(thm=196.0), _jm(), _jm()])
    [b] = [c for c in check_claims({'sim1': at}) if c.claim.startswith('(a) eq. (30)')]
    assert b.holds is True
