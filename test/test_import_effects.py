"""Importing a package has no side effect on the kernel caches (issue 22: imports without
side effects); the stale-kernel purge runs before the first kernel is made."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]


def test_importing_the_kernel_packages_purges_nothing():
    code = (
        'import fjr_jit.kernel_cache as kc\n'
        'calls = []\n'
        'kc.purge_stale_kernels = lambda *a, **k: calls.append(a) or False\n'
        'import fjr_robot.dynamics, fjr_plant.core, fjr_controller.law, fjr_sim.fastsim\n'
        'assert calls == [], calls\n'
        'import numpy as np\n'
        'from fjr_jit.jit import dispatcher\n'
        'dispatcher(fjr_robot.dynamics.forward_dynamics_kernel)\n'
        'assert calls, "no purge before the first kernel"\n'
    )
    proc = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
