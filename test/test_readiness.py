"""``fjr ready`` (fjr_study/readiness.py): its plan, its suggestion, a yes and a no case."""

from __future__ import annotations

import json
from pathlib import Path

from numpy.testing import assert_allclose
import pytest

from fjr_bringup.cli import main
from fjr_sim.scenario import load_scenario
from fjr_study.readiness import (
    MARGIN_REASON,
    Case,
    Facts,
    Outcome,
    Verdict,
    hardware_settings,
    plan,
    smallest_inertias,
)


def test_suggested_settings_use_the_smallest_link_inertia() -> None:
    """Joint 3 of the arm moves a constant inertia (D_33 = 0.25 kg m²): K̂/M̂ = 500/0.25."""
    sc = load_scenario('sim1')
    d = smallest_inertias(sc)
    assert_allclose(d[2], 0.25, rtol=1e-12)
    assert d[0] < d[1]  # joint 1 nearly folds onto its axis
    sets = dict(s.split('=') for s in hardware_settings(sc))
    assert_allclose(
        float(sets['joint3_controller:hw.observer_spring_rate_per_s2']), 2000.0, rtol=1e-5
    )
    # a scenario with its own hardware settings keeps them
    assert hardware_settings(load_scenario('sim1_hardware')) == ()


def test_plan_improves_each_fact_alone() -> None:
    f = Facts(counts=4096, noise_rad=1e-4, velocity='difference', latency_s=5e-4)
    study, fixes = plan(load_scenario('sim1_hardware'), f)
    assert [c.role for c in study] == [
        'reference',
        'candidate',
        'candidate',
        'edge',
        'edge',
        'edge',
        'tuning',
        'tuning',
    ]
    assert study[0].facts == Facts()
    got = {c.name.split(':')[0]: c.facts for c in fixes}
    assert got['encoder counts'].counts == 16384
    assert got['angle noise'].noise_rad == 2.5e-5
    assert got['velocity source'].velocity == 'measured'
    assert got['latency'].latency_s == 0.0
    assert got['control period'].period_s == 5e-4
    assert all(c.facts == f for c in study[1:3])


def test_a_pass_without_margin_is_a_no_that_states_its_margin() -> None:
    """Case F of docs/hardware_law.md (2 048 counts): the hardware settings pass at the facts,
    no harsher fact does. The verdict is no, and says so as a safety margin: the figure at
    the facts, the closest harsher fact, and why (a full run there may pass narrowly)."""
    f = Facts(counts=2048, noise_rad=1e-4, velocity='difference')
    out = [
        Outcome(Case('reference', 'ideal', Facts()), 0.18, 0.0, 0.0, passed=True),
        Outcome(Case('candidate', "paper's law", f), 0.84, 592.5, 0.9),
        Outcome(Case('candidate', 'hardware settings', f), 0.18, 0.5, 0.0, passed=True),
        Outcome(Case('edge', 'noise × 2', f), 0.18, 1.1, 0.0),
        Outcome(Case('edge', 'latency + ε/2', f), 0.18, 4.5, 0.0),
    ]
    v = Verdict(
        ready=False, facts=f, settings='', outcomes=out, fixes=['encoder counts: 8192'], edge=True
    )
    text = v.summary()
    assert text.startswith(
        'NOT READY: safety margin: the hardware settings pass at the facts '
        '(0.5 jumps/s) but no harsher fact passes; closest harsher fact: '
        'noise × 2, 1.1 jumps/s; a full run at exactly these facts may pass '
        'narrowly'
    )
    assert MARGIN_REASON in text and text.endswith('it would with encoder counts: 8192.')
    plain = Verdict(ready=False, facts=f, settings='', outcomes=out[:2], fixes=['x'])
    assert 'safety margin' not in plain.summary()


def test_ready_yes_for_sim1_hardwares_sensors(tmp_path: Path, capsys) -> None:
    # 4 s (the default): in the first 1.5 s the filtered law's start-up error is 2× the
    # ideal run's, which has not reached its own maximum yet
    code = main(
        [
            'ready',
            '--counts',
            '16384',
            '--noise',
            '1e-4',
            '--velocity',
            'difference',
            '--duration',
            '4',
            '--out',
            str(tmp_path),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert 'READY: ' in out and 'hw.md_filter_s=0.01' in out
    data = json.loads((tmp_path / 'ready.json').read_text())
    assert data['ready'] and not data['fixes']
    hw = next(c for c in data['cases'] if c['name'] == 'hardware settings')
    assert hw['passed'] and hw['chattering_steps_per_s'] <= 1.0
    assert (tmp_path / 'ready.png').stat().st_size > 0


def test_ready_no_names_the_fact_to_change(tmp_path: Path, capsys) -> None:
    code = main(
        [
            'ready',
            '--counts',
            '256',
            '--noise',
            '1e-3',
            '--velocity',
            'difference',
            '--duration',
            '1.5',
            '--out',
            str(tmp_path),
        ]
    )
    out = capsys.readouterr().out
    assert code == 1, out
    assert 'NOT READY' in out
    data = json.loads((tmp_path / 'ready.json').read_text())
    assert not data['ready']
    assert any(c['role'] == 'fix' for c in data['cases'])
    assert ('it would with' in data['summary']) or ('closest: ' in data['summary'])


@pytest.mark.parametrize(
    'args',
    [['--counts', '-1'], ['--counts', '0', '--latency', '-2'], ['--counts', '0', '--period', '0']],
)
def test_ready_refuses_bad_facts(tmp_path: Path, capsys, args) -> None:
    assert main(['ready', *args, '--out', str(tmp_path)]) == 2
    assert 'must be' in capsys.readouterr().err
