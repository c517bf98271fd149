"""Compile every Numba kernel ahead of use: ``python -m fjr_bringup.warm`` (``make venv`` runs it).

Numba compiles a kernel on its first call and caches the machine code next to the sources
(``__pycache__/*.nbi``, ``*.nbc``); after an install, or a change of a kernel's source, the
first ``fjr simulate`` would otherwise spend some 20-30 s compiling, silently. This module
makes that cost visible and movable: :func:`warm` calls each kernel once (the plant and sensor
of a plant node, each law of a controller node, the compiled lockstep loop of
``fjr simulate``/``sweep``/``tune``), printing one line per group, then builds the
ahead-of-time compiled loop (:mod:`fjr_sim.aot`: the same loop as an extension module that
a process loads without importing Numba) and byte-compiles the packages;
:func:`compile_notice` says on stderr, before the first JIT lockstep run of a process, that a
compilation is coming when the loop's cache is missing.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

from fjr_jit import kernel_notice
from fjr_jit.kernel_notice import compile_notice

__all__ = ['compile_notice', 'warm']


def warm(stream: TextIO = sys.stderr) -> float:
    """Call every kernel once (compiling what the cache lacks); the wall time [s]."""
    from fjr_plant.core import PlantCore
    from fjr_sim.fastsim import run_lockstep
    from fjr_sim.scenario import load_scenario

    kernel_notice.mark_noticed()
    t0 = time.perf_counter()
    sim1 = load_scenario('sim1')

    def step(what: str, work: Callable[[], object]) -> None:
        t = time.perf_counter()
        stream.write(f'fjr warm: {what}...')
        stream.flush()
        work()
        stream.write(f' {time.perf_counter() - t:.1f} s\n')
        stream.flush()

    noisy = sim1.with_sets(['sensor.encoder_counts_per_rev=4096'])
    step(
        'plant and sensor (plant node)',
        lambda: PlantCore(noisy.plant_params(), noisy.control_period),
    )
    for name in ('voltage', 'cascade'):
        law = sim1.with_sets([f'controller={name}']).law('joint1')
        step(
            f'{name} law (controller node)',
            lambda law=law: law.step(
                theta_d=0.0,
                theta_d_dot=0.0,
                theta=0.0,
                theta_dot=0.0,
                theta_m=0.0,
                theta_m_dot=0.0,
                i_a=0.0,
                dt=sim1.control_period,
            ),
        )
    step('lockstep loop, JIT (fjr simulate, sweep, tune)', lambda: run_lockstep(sim1, 2, jit=True))
    step('lockstep loop, ahead of time (without Numba at run time)', _build_aot)
    step('byte-code of the packages', _compile_packages)
    wall = time.perf_counter() - t0
    stream.write(f'fjr warm: every kernel ready in {wall:.1f} s\n')
    return wall


def _compile_packages() -> None:
    """Byte-compile every fjr package (a first command then writes no ``.pyc`` files)."""
    import compileall
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for package in sorted(root.glob('fjr*/__init__.py')):
        compileall.compile_dir(package.parent, quiet=1)


def _build_aot() -> None:
    """Build the ahead-of-time loop; a failure (no C compiler, ...) leaves the JIT in charge."""
    from fjr_sim.aot_build import build

    try:
        build()
    except Exception as exc:  # noqa: BLE001 - any build failure: the JIT path still works
        sys.stderr.write(
            f" failed ({type(exc).__name__}: {exc}); fjr simulate will run on Numba's JIT"
        )


def main() -> int:
    """Entry point of ``python -m fjr_bringup.warm``."""
    warm()
    return 0


if __name__ == '__main__':  # the importable module, not __main__: one notice flag
    from fjr_bringup import warm as _module

    sys.exit(_module.main())
