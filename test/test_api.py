"""``import fjr``: the public API equals the commands, reads every run, and its notebook runs."""

from __future__ import annotations

import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

import fjr
from fjr_bag.bag_read import read_run as read_bag
from fjr_bringup.cli import main

DURATION = 0.5
ROOT = Path(__file__).resolve().parents[1]
ARRAYS = ('time', 'theta', 'theta_d', 'theta_m', 'current', 'voltage')
RAW = (
    't',
    'theta',
    'theta_dot',
    'theta_m',
    'theta_m_dot',
    'current',
    'joint_torque',
    't_ref',
    'theta_d',
    'theta_d_dot',
    't_cmd',
    'voltage',
)


def _assert_same(a, b) -> None:
    """Two runs' arrays equal bit for bit (the public ones and every raw one)."""
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in RAW:
        np.testing.assert_array_equal(getattr(a.raw, name), getattr(b.raw, name), err_msg=name)
    assert a.joint_names == b.joint_names
    assert json.dumps(a.metrics()['joints']) == json.dumps(b.metrics()['joints'])  # NaN too


@pytest.fixture(scope='module')
def cli_runs(tmp_path_factory):
    """``fjr simulate sim1`` with a bag and with --no-bag (DURATION s)."""
    base = tmp_path_factory.mktemp('api')
    for name, extra in (('bag', []), ('nobag', ['--no-bag'])):
        assert (
            main(
                [
                    'simulate',
                    'sim1',
                    '--duration',
                    str(DURATION),
                    '--quiet',
                    '--out',
                    str(base / name),
                    *extra,
                ]
            )
            == 0
        )
    return base


def test_simulate_equals_the_command_bit_for_bit(cli_runs):
    run = fjr.simulate(fjr.load_scenario('sim1'), duration=DURATION)
    assert run.path is None and run.time.shape == (501,) and run.theta.shape == (501, 3)
    _assert_same(run, fjr.read_run(cli_runs / 'bag' / 'bag'))
    assert json.dumps(run.metrics()['joints'], sort_keys=True) == json.dumps(
        json.loads((cli_runs / 'bag' / 'metrics.json').read_text())['joints'], sort_keys=True
    )


def test_read_run_reads_bags_run_directories_and_records_alike(cli_runs):
    run = fjr.read_run(cli_runs / 'bag')  # the run directory: its bag/
    _assert_same(run, fjr.read_run(cli_runs / 'nobag'))  # the --no-bag record.npz
    _assert_same(run, fjr.read_run(cli_runs / 'nobag' / 'record.npz'))
    assert fjr.read_run(cli_runs / 'nobag').info == read_bag(cli_runs / 'bag' / 'bag').info


def test_read_run_of_an_old_record_rebuilds_its_run_info(cli_runs, tmp_path):
    import shutil

    old = tmp_path / 'old'
    shutil.copytree(cli_runs / 'nobag', old)
    with np.load(old / 'record.npz') as z:
        data = {k: z[k] for k in z.files if k != 'run_info'}
    np.savez(old / 'record.npz', **data)
    _assert_same(fjr.read_run(old), fjr.read_run(cli_runs / 'bag'))


def test_simulate_with_out_controller_latency_and_sets(tmp_path):
    run = fjr.simulate('sim1', duration=0.2, out=tmp_path / 'r', bag=False, set=['kp=600'])
    assert run.path == tmp_path / 'r' / 'record.npz'
    assert run.info['params']['joint1_controller']['kp'] == 600
    _assert_same(run, fjr.read_run(tmp_path / 'r'))
    casc = fjr.simulate('sim1', duration=0.2, controller='cascade')
    assert set(casc.info['controller'].values()) == {'cascade'}
    late = fjr.simulate('sim1', duration=0.2, latency=5e-4)
    assert late.info['latency']['latency_s'] == 5e-4 and late.path is None
    assert not np.array_equal(late.voltage, fjr.simulate('sim1', duration=0.2).voltage)


def test_run_table_claims_and_plots():
    run = fjr.simulate('sim1', duration=DURATION)
    df = run.to_pandas()
    assert list(df.columns) == [
        'time_s',
        'joint',
        'theta_rad',
        'theta_d_rad',
        'error_rad',
        'theta_m_rad',
        'current_a',
        'voltage_v',
    ]
    assert len(df) == 501 * 3
    j2 = df[df.joint == 'joint2']
    np.testing.assert_array_equal(j2.error_rad.to_numpy(), run.theta_d[:, 1] - run.theta[:, 1])
    assert all(c.verdict in ('holds', 'does not hold', 'not judged') for c in run.claims())
    fig = run.plot('voltage')
    assert len(fig.axes) >= 3
    assert run.plot('timing') is None  # an offline run has no /diagnostics
    with pytest.raises(ValueError, match='kind'):
        run.plot('nonsense')


def test_sweep_and_tune_return_tables():
    df = fjr.sweep('sim1', vary=['kp=400,600'], duration=0.2, workers=1)
    assert list(df.kp) == [400, 600] and set(df.status) == {'ok'}
    assert 'joint1.max_abs_error_rad' in df.columns
    res = fjr.tune('sim1', duration=0.2, trials=4, workers=1)
    assert len(res.history) == 4 and res.best_score <= res.start_score
    assert set(res.best) == {'kp', 'kd', 'ki', 'beta'} and res.out is None


def test_import_fjr_is_lazy():
    code = (
        'import sys, fjr; print(sorted(m for m in ("numpy", "numba", "fjr_bringup", '
        '"optuna") if m in sys.modules))'
    )
    out = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == '[]'


def test_the_example_notebook_runs_and_shows_what_it_says():
    import nbclient
    import nbformat

    nb = nbformat.read(ROOT / 'docs' / 'examples' / 'api.ipynb', as_version=4)
    nbclient.NotebookClient(
        nb, timeout=600, kernel_name='python3', resources={'metadata': {'path': str(ROOT)}}
    ).execute()
    code = [c for c in nb.cells if c.cell_type == 'code']
    for c in code:
        assert not [o for o in c.outputs if o.output_type == 'error'], c.source

    def text(cell) -> str:
        return ''.join(
            o.get('text', '') + o.get('data', {}).get('text/plain', '') for o in cell.outputs
        )

    assert text(code[0]).startswith('<fjr.Run sim1: 3 joints, 2001 samples, 2 s>'), text(code[0])
    e1 = fjr.simulate('sim1', duration=2.0).metrics()['joints']['joint1']['max_abs_error_rad']
    assert f'joint1 max |e| = {e1:.6f} rad' in text(code[1])
    rms = [float(x) for x in __import__('re').findall(r'RMS error ([\d.]+) rad', text(code[2]))]
    assert len(rms) == 2 and rms[1] < rms[0]  # the higher gain tracks better
    for c in code[3:5]:  # the report's figure and the overlay: PNG images
        assert any('image/png' in o.get('data', {}) for o in c.outputs), c.source
    table = text(code[5])
    assert table.count(' ok ') == 3 and all(k in table for k in ('400', '600', '800'))
    head = text(code[6])
    assert 'joint1' in head and 'voltage_v' in head and not math.isnan(e1)


def test_report_compare_and_export_read_a_no_bag_run(cli_runs, tmp_path, capsys):
    bag, nobag = cli_runs / 'bag', cli_runs / 'nobag'
    assert main(['report', str(nobag), '--json', str(tmp_path / 'm.json')]) == 0
    assert main(['report', str(bag), '--json', str(tmp_path / 'b.json')]) == 0
    metrics = [json.loads((tmp_path / f).read_text())[0] for f in ('m.json', 'b.json')]
    assert json.dumps(metrics[0]['joints']) == json.dumps(metrics[1]['joints'])
    assert main(['compare', str(bag), str(nobag)]) == 0
    assert '(nobag)' in capsys.readouterr().out  # told apart by their directories
    for name, run in (('n', nobag), ('b', bag)):
        assert main(['export', str(run), '--csv', str(tmp_path / name)]) == 0
    for f in (
        'joint_states.csv',
        'motor_states.csv',
        'reference.csv',
        'voltage_commands.csv',
        'controller_state.csv',
    ):
        assert (tmp_path / 'n' / f).read_text() == (tmp_path / 'b' / f).read_text(), f


def test_nothing_heavy_is_imported_for_help_or_a_scenario():
    code = (
        'import sys, fjr_bringup.cli, fjr_sim.scenario; '
        'print(sorted(m for m in ("numba", "optuna", "matplotlib", "rosbags", "pandas") '
        'if m in sys.modules))'
    )
    out = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == '[]'


def test_a_run_that_must_compile_says_so_once(monkeypatch):
    import io

    from fjr_jit import kernel_notice

    monkeypatch.setattr(kernel_notice, '_noticed', False)
    monkeypatch.setattr(kernel_notice, '_cached', lambda *a: False)
    err = io.StringIO()
    kernel_notice.compile_notice(err)
    kernel_notice.compile_notice(err)
    assert err.getvalue().count('compiling the simulation kernels') == 1
    monkeypatch.setattr(kernel_notice, '_noticed', False)
    monkeypatch.setattr(kernel_notice, '_cached', lambda *a: True)
    quiet = io.StringIO()
    kernel_notice.compile_notice(quiet)
    assert quiet.getvalue() == ''


def test_labels_say_what_differs_from_the_scenario(tmp_path, capsys):
    out = tmp_path / 'r'
    assert (
        main(
            [
                'simulate',
                'sim1',
                '--duration',
                '0.2',
                '--set',
                'kp=600',
                '--latency',
                '0.4',
                '--jitter',
                '0.2',
                '--quiet',
                '--no-bag',
                '--out',
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(['report', str(out)]) == 0
    assert '| sim1 kp=600 latency 0.4+0.2 ms | joint1 |' in capsys.readouterr().out
    plain = fjr.simulate('sim1', duration=0.2)
    assert 'overrides' not in plain.info and 'overrides' not in plain.metrics()
    casc = fjr.read_run(
        fjr.simulate(
            'sim1', duration=0.2, controller='cascade', out=tmp_path / 'c', bag=False
        ).path
    )
    from fjr_report.labels import run_labels

    assert run_labels([casc.raw]) == ['sim1 [cascade]']


def test_one_rule_for_existing_output_directories(cli_runs, tmp_path, capsys):
    run = cli_runs / 'nobag'
    commands = {
        'simulate': ['simulate', 'sim1', '--duration', '0.1', '--quiet', '--no-bag', '--out'],
        'report': ['report', str(run), '--out'],
        'compare': ['compare', str(run), str(cli_runs / 'bag'), '--out'],
        'export': ['export', str(run), '--csv'],
    }
    for name, argv in commands.items():
        out = tmp_path / name
        out.mkdir()
        (out / 'old.txt').write_text('x')
        assert main([*argv, str(out)]) == 2, name
        assert 'exists and is not empty; give --force' in capsys.readouterr().err
        assert main([*argv, str(out), '--force']) == 0, name
        assert not (out / 'old.txt').exists() and any(out.iterdir())
    # --force never deletes an input of the command
    assert main(['export', str(run), '--csv', str(cli_runs), '--force']) == 2
    assert 'an input of this command' in capsys.readouterr().err and run.is_dir()
