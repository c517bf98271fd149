"""The ``fjr`` command line (fjr_bringup/cli.py): sub-commands, help, usage errors."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from sim_cases import JOINTS

from fjr_bag.bag_read import read_run
from fjr_bringup.cli import build_parser, main

# -- the CLI -----------------------------------------------------------------------------------


def test_cli_simulate_and_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'cli'
    assert main(['simulate', 'sim1', '--duration', '0.05', '--out', str(out), '--quiet']) == 0
    text = capsys.readouterr().out
    assert 'sim1: 0.05 s simulated' in text
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert json.loads((out / 'metrics.json').read_text())['samples'] == 51
    assert main(['report', str(out)]) == 0
    rep = capsys.readouterr().out
    assert '## Metrics (SPEC §5)' in rep and "## The paper's claims (SPEC §6)" in rep
    assert '| run | joint | max' in rep and 'RMS e [rad]' in rep
    assert '| scenario | claim | verdict | measured |' in rep
    for j in JOINTS:
        assert f'| sim1 | {j} |' in rep
    assert '**holds**' in rep or '**does not hold**' in rep
    # the stored metrics and the report agree on joint 2's max error
    m = json.loads((out / 'metrics.json').read_text())['joints']['joint2']
    assert f'{m["max_abs_error_rad"]:.4f}' in rep.split('| sim1 | joint2 |')[1].split('\n')[0]
    json_out = tmp_path / 'm.json'
    assert main(['report', str(out), '--json', str(json_out)]) == 0
    rows = json.loads(json_out.read_text())
    assert len(rows) == 1 and rows[0]['scenario'] == 'sim1'


def test_cli_simulate_sim2_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'sweep'
    assert main(['simulate', 'sim2', '--duration', '0.02', '--out', str(out), '--quiet']) == 0
    capsys.readouterr()
    subs = sorted(p.name for p in out.iterdir())
    assert subs == sorted(f'control_period_s_{e}' for e in (0.01, 0.005, 0.001, 0.0005))
    for eps in (0.01, 0.005, 0.001, 0.0005):
        r = read_run(out / f'control_period_s_{eps}' / 'bag')
        assert r.info['control_period_s'] == eps
        n = round(0.02 / eps)
        stamps = np.round(r.t * 1e9).astype(np.int64)
        assert_array_equal(stamps, np.arange(n + 1) * round(eps * 1e9))


def _subcommands() -> list[str]:
    [sub] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(sub.choices)


def test_cli_has_the_documented_subcommands() -> None:
    assert {'simulate', 'run', 'report', 'demo'} <= set(_subcommands())


@pytest.mark.parametrize('cmd', [[]] + [[c] for c in _subcommands()])
def test_cli_help(cmd: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*cmd, '--help'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith('usage: fjr' + (f' {cmd[0]}' if cmd else ''))


def test_cli_without_command_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2
    assert 'usage: fjr' in capsys.readouterr().err


def test_cli_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'x'
    assert main(['simulate', 'sim9', '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err
    assert err.startswith('fjr: error:') and "'sim9'" in err
    assert not out.exists()


def test_cli_bad_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'x'
    assert main(['simulate', 'sim1', '--set', 'nonsense=1', '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err
    assert err.startswith('fjr: error:') and "'nonsense'" in err
    assert main(['simulate', 'sim1', '--set', 'kp600', '--out', str(out), '--quiet']) == 2
    assert 'kp600' in capsys.readouterr().err


def test_cli_bad_trajectory_value_is_a_clean_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'x'
    assert (
        main(
            [
                'simulate',
                'sim1',
                '--set',
                'omega_rad_per_s=fast',
                '--duration',
                '0.01',
                '--out',
                str(out),
                '--quiet',
            ]
        )
        == 2
    )
    assert 'omega_rad_per_s' in capsys.readouterr().err


def test_cli_refuses_non_empty_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'busy'
    out.mkdir()
    (out / 'file').write_text('x')
    assert main(['simulate', 'sim1', '--out', str(out), '--quiet']) == 2
    assert 'not empty' in capsys.readouterr().err


def test_cli_report_missing_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['report', str(tmp_path / 'nothing')]) == 2
    assert 'no such file' in capsys.readouterr().err
    assert main(['report', str(tmp_path)]) == 2
    assert 'no rosbag2 bag' in capsys.readouterr().err
