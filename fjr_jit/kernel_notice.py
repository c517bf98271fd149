"""The one line that says a compilation is coming (before the first lockstep run of a process).

Kept apart from :mod:`fjr_bringup.warm` (which imports the compiled loop) so that
:mod:`fjr_sim.fastsim` can call it without an import circle.
"""

from __future__ import annotations

from pathlib import Path
import sys
from typing import TextIO

_noticed = False


def _cached(module_file: str, kernel: str) -> bool:
    """Whether Numba's cache holds an index of ``kernel`` of the module at ``module_file``."""
    src = Path(module_file)
    return any((src.parent / '__pycache__').glob(f'{src.stem}.{kernel}-*.nbi'))


def compile_notice(stream: TextIO = sys.stderr) -> None:
    """Once per process: say on ``stream`` that the lockstep loop must be compiled first."""
    global _noticed
    if _noticed:
        return
    _noticed = True
    if not _cached(str(Path(__file__).with_name('fastsim.py')), 'lockstep_loop_kernel'):
        stream.write(
            'fjr: compiling the simulation kernels (once after an install or a '
            'change of their sources; 20-30 s; `python -m fjr_bringup.warm` does it '
            'ahead)...\n'
        )
        stream.flush()


def mark_noticed() -> None:
    """Say no more (:func:`fjr_bringup.warm.warm` compiles in the open)."""
    global _noticed
    _noticed = True
