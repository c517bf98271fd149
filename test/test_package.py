"""colcon build of the checkout installs what `ros2 run fjr <exe>` needs."""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('fjr', 'plant', 'voltage_controller', 'trajectory', 'recorder', 'bringup')


def test_colcon_build_installs_executables_and_ament_index(tmp_path):
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        colcon = shutil.which('colcon')
    assert colcon, 'colcon is a test dependency (requirements.txt)'
    src = tmp_path / 'src' / 'fjr'
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            '.venv',
            '.git',
            'build',
            'install',
            'log',
            'runs',
            '*.egg-info',
            '__pycache__',
            '.pytest_cache',
            '.hypothesis',
            '.ruff_cache',
        ),
    )
    env = {**os.environ, 'PATH': f'{Path(sys.executable).parent}:{os.environ["PATH"]}'}
    proc = subprocess.run(
        [str(colcon), 'build', '--base-paths', 'src'],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    install = tmp_path / 'install'
    for exe in EXECUTABLES:
        path = install / 'fjr' / 'lib' / 'fjr' / exe
        assert path.is_file() and os.access(path, os.X_OK), f'missing executable {path}'
    assert (
        install / 'fjr' / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'fjr'
    ).is_file()
    assert (install / 'fjr' / 'share' / 'fjr' / 'package.xml').is_file()
    for name in ('robot.yaml', 'scenarios/sim1.yaml', 'scenarios/sim6.yaml'):
        assert (install / 'fjr' / 'share' / 'fjr' / 'config' / name).is_file()


@pytest.mark.parametrize('exe', EXECUTABLES)
def test_every_executable_has_help_or_starts(exe):
    """Every console script resolves to an importable entry point."""
    from importlib.metadata import entry_points

    eps = {
        e.name: e
        for e in entry_points(group='console_scripts')
        if e.name == exe and e.value.split(':')[0].split('.')[0].startswith('fjr')
    }
    assert exe in eps
    assert callable(eps[exe].load())
