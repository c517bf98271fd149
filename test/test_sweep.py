"""``fjr sweep``: rows equal single runs, resume, error rows, Dask = local, study reports."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
import re
import subprocess
import sys

import pytest

from fjr_bringup.cli import main
from fjr_msgs_py.errors import FjrError
from fjr_sim.errors import ScenarioError
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate
from fjr_study.sweep import make_study, parse_sample, parse_vary, read_results, run_study

DURATION = 0.2


def _grid_study(**kw):
    return make_study('sim1', duration=DURATION, vary=['kp=400,600', 'beta=1,2'], bag=False, **kw)


def _strip(rows):
    """Rows without wall times, as text (NaN equal to NaN)."""
    return json.dumps(
        [{k: v for k, v in r.items() if k != 'wall_s'} for r in rows], sort_keys=True
    )


def test_rows_equal_single_simulate_runs(tmp_path):
    rows = run_study(_grid_study(), tmp_path / 'study', workers=2)
    assert [(r['kp'], r['beta']) for r in rows] == [(400, 1), (400, 2), (600, 1), (600, 2)]
    for r in rows:
        assert r['status'] == 'ok', r['error']
        single = simulate(
            load_scenario('sim1', [f'kp={r["kp"]}', f'beta={r["beta"]}']),
            tmp_path / f'single-{r["run"]}',
            DURATION,
            bag=False,
        )
        for joint, jm in single.metrics['joints'].items():
            for key, value in jm.items():
                got = r[f'{joint}.{key}']
                assert got == value or (math.isnan(got) and math.isnan(value)), (joint, key)
    # results.csv holds the same rows, floats exactly
    back = read_results(tmp_path / 'study' / 'results.csv')
    assert [b['joint2.rms_error_rad'] for b in back] == [r['joint2.rms_error_rad'] for r in rows]


def test_resume_runs_only_what_is_missing(tmp_path):
    study = _grid_study()
    out = tmp_path / 'study'
    first = run_study(study, out, workers=1)
    victim = out / 'runs' / first[2]['run_id']
    (victim / 'row.json').unlink()
    (out / 'results.csv').unlink()
    kept = {
        r['run_id']: (out / 'runs' / r['run_id'] / 'row.json').stat().st_mtime_ns
        for r in first
        if r['run'] != 2
    }
    seen = []
    again = run_study(study, out, workers=1, progress=lambda d, f, t, w: seen.append(d))
    assert seen[0] == 3 and seen[-1] == 4  # three resumed, one run
    assert {r: (out / 'runs' / r / 'row.json').stat().st_mtime_ns for r in kept} == kept
    assert _strip(again) == _strip(first)
    assert (out / 'results.csv').is_file()


def test_another_study_in_the_same_directory_is_refused(tmp_path):
    run_study(_grid_study(), tmp_path / 'study', workers=1)
    other = make_study('sim1', duration=DURATION, vary=['kp=400,700'], bag=False)
    with pytest.raises(FjrError, match='holds another study'):
        run_study(other, tmp_path / 'study', workers=1)


def test_a_failing_run_is_an_error_row(tmp_path):
    study = make_study(
        'sim1', duration=DURATION, sets=['kp=1e9'], vary=['u_max_v=50,1e12'], bag=False
    )
    rows = run_study(study, tmp_path / 'study', workers=2)
    assert [r['status'] for r in rows] == ['ok', 'error']
    assert rows[1]['error'].startswith('PlantDivergedError: plant state diverged')
    csv_rows = read_results(tmp_path / 'study' / 'results.csv')
    assert csv_rows[1]['status'] == 'error' and 'diverged' in csv_rows[1]['error']


def test_monte_carlo_draws_are_seeded_and_broadcast(tmp_path):
    study = make_study(
        'sim1',
        duration=DURATION,
        sample=['motor.rotor_inertia_kgm2=uniform:1e-5:4e-5'],
        samples=3,
        seed=7,
        bag=False,
    )
    again = make_study(
        'sim1',
        duration=DURATION,
        sample=['motor.rotor_inertia_kgm2=uniform:1e-5:4e-5'],
        samples=3,
        seed=7,
        bag=False,
    )
    runs = study.runs()
    assert [r.values for r in runs] == [r.values for r in again.runs()]
    assert [r.values['sample'] for r in runs] == [0, 1, 2]
    values = [r.values['motor.rotor_inertia_kgm2'] for r in runs]
    assert all(1e-5 <= v <= 4e-5 for v in values) and len(set(values)) == 3
    rows = run_study(study, tmp_path / 'mc', workers=1)
    params = json.loads(
        (tmp_path / 'mc' / 'runs' / rows[0]['run_id'] / 'metrics.json').read_text()
    )
    assert params['samples'] == 201
    sc = load_scenario('sim1', runs[0].sets)
    assert sc.plant_params().motor.J.tolist() == [values[0]] * 3


def test_the_scenarios_own_sweep_is_a_grid_parameter():
    study = make_study('sim2', duration=DURATION)
    assert study.vary[0] == ('control_period_s', (0.01, 0.005, 0.001, 0.0005))


@pytest.mark.parametrize(
    'item,match',
    [
        ('kp', 'expected NAME=V1,V2'),
        ('kp=', 'expected NAME=V1,V2'),
        ('kp=1,,2', 'empty value'),
        ('kp=1,1', 'repeated'),
    ],
)
def test_bad_vary_items(item, match):
    with pytest.raises(ScenarioError, match=match):
        parse_vary(item)


@pytest.mark.parametrize(
    'item,match',
    [
        ('kp=uniform:1', 'expected NAME=uniform'),
        ('kp=beta:1:2', 'expected NAME=uniform'),
        ('kp=uniform:2:1', 'LO < HI'),
        ('kp=normal:1:0', 'SIGMA > 0'),
        ('kp=uniform:a:2', 'numbers'),
        ('kp=normal:nan:1', 'finite'),
    ],
)
def test_bad_sample_items(item, match):
    with pytest.raises(ScenarioError, match=match):
        parse_sample(item)


@pytest.mark.parametrize(
    'argv,match',
    [
        (['--vary', 'nonsense=1,2'], "unknown parameter 'nonsense'"),
        (['--vary', 'kp=1,2', '--vary', 'kp=3,4'], 'varied twice'),
        (['--sample', 'kp=uniform:1:2'], 'needs --samples'),
        (['--samples', '3'], 'needs at least one --sample'),
        ([], 'nothing to sweep'),
    ],
)
def test_bad_studies_are_one_line_errors(tmp_path, capsys, argv, match):
    assert main(['sweep', 'sim1', '--out', str(tmp_path / 's'), *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count('\n') == 1 and 'Traceback' not in err


def test_sweep_cli_and_study_report(tmp_path, capsys):
    out = tmp_path / 'study'
    assert (
        main(
            [
                'sweep',
                'sim1',
                '--duration',
                str(DURATION),
                '--vary',
                'kp=400,600',
                '--vary',
                'beta=1,2',
                '--no-bag',
                '--quiet',
                '--out',
                str(out),
            ]
        )
        == 0
    )
    assert '4 runs, 0 failed' in capsys.readouterr().out
    assert main(['report', str(out), '--out', str(tmp_path / 'rep')]) == 0
    text = capsys.readouterr().out
    assert 'Study of sim1 (4 runs, 0 failed)' in text
    assert (tmp_path / 'rep' / 'heatmap_max_abs_error_rad.png').stat().st_size > 1000
    html_text = (tmp_path / 'rep' / 'index.html').read_text()
    # Every figure is shown, also those whose alt text has brackets ('max |e| [rad] over ...'),
    # and 'max |e|' stays one cell of the runs table.
    pngs = {p.name for p in (tmp_path / 'rep').glob('*.png')}
    assert 'heatmap_max_abs_error_rad.png' in pngs
    assert set(re.findall(r'<img src="([^"]+)"', html_text)) == pngs
    assert '<th>worst max |e| [rad]</th>' in html_text


def test_study_report_lines_and_histograms(tmp_path):
    from fjr_report.study_report import write_study_report

    run_study(
        make_study('sim1', duration=DURATION, vary=['kp=400,600'], bag=False),
        tmp_path / 'one',
        workers=1,
    )
    write_study_report(tmp_path / 'one', tmp_path / 'r1')
    assert (tmp_path / 'r1' / 'lines_rms_error_rad.png').is_file()
    run_study(
        make_study('sim1', duration=DURATION, sample=['beta=uniform:0.5:2'], samples=4, bag=False),
        tmp_path / 'mc',
        workers=1,
    )
    write_study_report(tmp_path / 'mc', tmp_path / 'r2')
    assert (tmp_path / 'r2' / 'histogram_max_abs_error_rad.png').is_file()


def _address(scheduler_file: Path) -> str | None:
    try:
        return json.loads(scheduler_file.read_text())['address']
    except (OSError, ValueError, KeyError):
        return None


@pytest.fixture
def dask_cluster(tmp_path):
    """A Dask scheduler and one worker process on 127.0.0.1 (started with the dask CLI)."""
    pytest.importorskip('dask.distributed')
    from conftest import stop_process, wait_for

    dask = str(Path(sys.executable).with_name('dask'))
    sched_file = tmp_path / 'scheduler.json'
    common = ['--no-dashboard']
    procs = [
        subprocess.Popen(
            [
                dask,
                'scheduler',
                '--host',
                '127.0.0.1',
                '--port',
                '0',
                '--scheduler-file',
                str(sched_file),
                *common,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        address = wait_for(
            lambda: _address(sched_file), 120, 'the Dask scheduler to write its address'
        )
        procs.append(
            subprocess.Popen(
                [
                    dask,
                    'worker',
                    '--scheduler-file',
                    str(sched_file),
                    '--nworkers',
                    '1',
                    '--nthreads',
                    '1',
                    '--local-directory',
                    str(tmp_path / 'dask-worker'),
                    *common,
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        from dask.distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=180)
        yield address
    finally:
        for p in reversed(procs):
            stop_process(p)


def test_dask_gives_the_local_pools_rows(tmp_path, dask_cluster):
    study = _grid_study()
    local = run_study(study, tmp_path / 'local', workers=2)
    remote = run_study(study, tmp_path / 'dask', scheduler=dask_cluster)
    assert _strip(remote) == _strip(local)
    a, b = (list(csv.reader((tmp_path / d / 'results.csv').open())) for d in ('local', 'dask'))
    wall = a[0].index('wall_s')
    assert [r[:wall] for r in a] == [r[:wall] for r in b]
