"""The code base is ruff clean and formatted (ruff.toml: line length 99, numpydoc docstrings,
sorted imports; ``make format`` fixes both, ``make lint`` checks both)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
RUFF = Path(sys.executable).with_name('ruff')


def test_ruff_clean():
    proc = subprocess.run(
        [str(RUFF), 'check', str(ROOT)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_formatted():
    proc = subprocess.run(
        [str(RUFF), 'format', '--check', str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
