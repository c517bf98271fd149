"""``fjr ready`` (fjr_study/readiness.py): its plan, its suggestion, a yes and a no case."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose
import pytest

from fjr_bringup.cli import main
from fjr_sim.scenario import load_scenario
from fjr_study.readiness import (
    HARDWARE,
    MARGIN_REASON,
    TDE_LADDER_PERIODS,
    Case,
    Facts,
    Outcome,
    Verdict,
    edges,
    hardware_settings,
    inertia_range,
    plan,
    tde_ladder,
    verdict_of,
)


def test_suggested_settings_use_the_geometric_mean_of_the_link_inertia_range() -> None:
    """Joint 3 of the arm moves a constant inertia (D_33 = 0.25 kg m²): K̂/M̂ = 500/0.25;
    joint 1's D_11 spans 0.0666-2.2175 kg m²: K̂/M̂ = 500/√(0.0666 · 2.2175) (sim1_hardware's)."""
    sc = load_scenario('sim1')
    lo, hi = inertia_range(sc)
    assert_allclose([lo[2], hi[2]], [0.25, 0.25], rtol=1e-12)
    assert lo[0] < lo[1] and np.all(lo <= hi)  # joint 1 nearly folds onto its axis
    sets = dict(s.split('=') for s in hardware_settings(sc))
    rates = [float(sets[f'joint{i}_controller:hw.observer_spring_rate_per_s2']) for i in (1, 2, 3)]
    assert_allclose(rates, 500.0 / np.sqrt(lo * hi), rtol=1e-5)
    assert_allclose(rates[2], 2000.0, rtol=1e-5)
    shipped = load_scenario('sim1_hardware')
    assert_allclose(
        [shipped.law_params(f'joint{i}').spring_rate for i in (1, 2, 3)], rates, rtol=2e-3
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


def test_the_tde_ladder_halves_to_off_in_periods_below_the_own_tau() -> None:
    """sim1_hardware's τd = 1 ms = ε: the ladder is ε/2, ε/4 and 0, largest first, each the
    hardware candidate with one more (global) ``--set`` that wins over its per-joint value;
    at ε = 0.5 ms it scales with the period; a τd of 0 already has nothing below it."""
    sc = load_scenario('sim1_hardware')
    f = Facts(latency_s=5e-4, jitter_s=5e-4)
    hw = Case('candidate', HARDWARE, f, hardware_settings(sc))
    assert TDE_LADDER_PERIODS == (0.5, 0.25, 0.0)
    ladder = tde_ladder(sc, hw, 1e-3)
    got = [
        {sc.with_sets(c.settings).law_params(j).tde_filter_tau for j in sc.joint_names}
        for c in ladder
    ]
    assert got == [{5e-4}, {2.5e-4}, {0.0}]
    assert [c.name for c in ladder] == [f'{HARDWARE}, τd = {t} ms' for t in ('0.5', '0.25', '0')]
    assert all(c.role == 'candidate' and c.facts == f for c in ladder)
    assert [c.name for c in tde_ladder(sc, hw, 5e-4)][:2] == [
        f'{HARDWARE}, τd = 0.25 ms',
        f'{HARDWARE}, τd = 0.125 ms',
    ]
    off = Case('candidate', HARDWARE, f, ('hw.tde_filter_s=0',))
    assert tde_ladder(sc, off, 1e-3) == []
    # each ladder candidate gets harsher facts of its own, named after its τd
    e = edges(ladder[2], 1e-3)
    assert [c.name for c in e] == [
        'τd = 0 ms: encoder 1048576 counts',
        'τd = 0 ms: noise × 2',
        'τd = 0 ms: latency + ε/2',
    ]
    assert {c.of for c in e} == {ladder[2].name} and e[2].facts.latency_s == 1e-3


def test_a_candidate_is_ready_only_with_a_margin_of_its_own() -> None:
    """A τd candidate passing at the facts is not made ready by the other candidate's edges."""
    sc = load_scenario('sim1_hardware')
    f = Facts(latency_s=5e-4)
    short = f'{HARDWARE}, τd = 0 ms'
    out = [
        Outcome(Case('reference', 'ideal', Facts()), 0.18, 0.0, 0.0, passed=True),
        Outcome(Case('candidate', HARDWARE, f), 0.23, 459.0, 0.5),
        Outcome(Case('edge', 'noise × 2', f, of=HARDWARE), 0.18, 0.0, 0.0, passed=True),
        Outcome(Case('candidate', short, f, ('hw.tde_filter_s=0',)), 0.18, 0.0, 0.0, passed=True),
        Outcome(Case('edge', 'τd = 0 ms: noise × 2', f, of=short), 0.18, 3.0, 0.0),
    ]
    v = verdict_of(sc, f, out)
    assert not v.ready and v.edge and 'safety margin' in v.summary()
    out[-1].passed = True
    v = verdict_of(sc, f, out)
    assert v.ready and v.chosen == short and 'hw.tde_filter_s=0,' in v.settings
    assert 'margin: 1 of 1 harsher facts' in v.summary()


def test_a_pass_without_margin_is_a_no_that_states_its_margin() -> None:
    """Case F of docs/hardware_law.md (2 048 counts): the hardware settings pass at the facts,
    no harsher fact does. The verdict is no, and says so as a safety margin: the figure at
    the facts, the closest harsher fact, and why (a full run there may pass narrowly)."""
    f = Facts(counts=2048, noise_rad=1e-4, velocity='difference')
    out = [
        Outcome(Case('reference', 'ideal', Facts()), 0.18, 0.0, 0.0, passed=True),
        Outcome(Case('candidate', "paper's law", f), 0.84, 592.5, 0.9),
        Outcome(Case('candidate', 'hardware settings', f), 0.18, 0.5, 0.0, passed=True),
        Outcome(Case('edge', 'noise × 2', f, of=HARDWARE), 0.18, 1.1, 0.0),
        Outcome(Case('edge', 'latency + ε/2', f, of=HARDWARE), 0.18, 4.5, 0.0),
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


def test_ready_finds_a_shorter_tde_filter_for_case_d(tmp_path: Path, capsys) -> None:
    """Case D of docs/hardware_law.md: exact angles, measured velocities, 0.5–1.0 ms jittered
    latency, on the settings sim1_hardware had before (joint 1's K̂/M̂ = K / smallest D_11 =
    7 500 1/s², τd = 1 ms), which chatter there; the check tries the shorter τd and says yes
    with one that passes at the facts and at a harsher fact of its own (simulated, seeded:
    the same on any machine)."""
    args = ['--counts', '1048576', '--velocity', 'measured', '--latency', '0.5']
    args += ['--set', 'joint1_controller:hw.observer_spring_rate_per_s2=7500']
    args += ['--set', 'hw.tde_filter_s=0.001']
    code = main(['ready', *args, '--jitter', '0.5', '--duration', '4', '--out', str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    data = json.loads((tmp_path / 'ready.json').read_text())
    cases = {c['name']: c for c in data['cases']}
    assert not cases[HARDWARE]['passed']  # τd = 1 ms chatters
    assert cases[HARDWARE]['chattering_steps_per_s'] > 100
    chosen = next(
        c
        for c in data['cases']
        if c['role'] == 'candidate' and c['passed'] and c['name'].startswith(f'{HARDWARE}, τd')
    )
    assert chosen['name'] in data['summary'] and data['ready'] and not data['fixes']
    name, value = chosen['settings'][-1].split('=')
    assert name == 'hw.tde_filter_s' and float(value) < 1e-3
    assert f'hw.tde_filter_s={float(value):g},' in data['summary']  # the settings to use
    own = [c for c in data['cases'] if c['margin_of'] == chosen['name']]
    assert own and any(c['passed'] for c in own if c['role'] == 'edge')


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
