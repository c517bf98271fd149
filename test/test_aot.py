"""The ahead-of-time compiled lockstep loop (fjr_sim.aot) against the JIT and step loops.

The module is machine code of the very function the JIT compiles
(:func:`fjr_sim.fastsim.lockstep_loop_kernel`); these tests prove it gives the same arrays
bit for bit (and the same failures), that ``fjr simulate --no-bag`` then runs without
importing Numba, and that a module built from other sources is never used.
"""

from __future__ import annotations

import filecmp
import io
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fjr_controller.errors import NonFiniteOutputError
from fjr_jit.kernel_cache import KERNEL_SOURCES
from fjr_robot.errors import PlantDivergedError
from fjr_sim import aot, aot_build
from fjr_sim.fastsim import FailedRun, run_lockstep
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate, simulate_to_bag

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    'sim1': ('sim1', [], 600),
    'eps-0.5ms': ('sim1', ['control_period_s=0.0005'], 400),
    'setpoint': ('sim5', [], 200),
    'cascade': ('sim1', ['controller=cascade'], 300),
    'composite-mixed': (
        'sim1',
        ['controller=composite', 'joint1_controller:controller=voltage'],
        300,
    ),
    'hardware-law': ('sim1_hardware', [], 300),
    'sensors': (
        'sim1',
        [
            'sensor.encoder_counts_per_rev=4096',
            'sensor.velocity=difference',
            'sensor.noise_rad=1e-4',
            'sensor.seed=3',
        ],
        300,
    ),
    'plant-bounds': ('sim1', ['u_max_v=1e12', 'kp=1e9'], 500),
    'plant-non-finite': ('sim1', ['u_max_v=1e300', 'kp=1e150'], 500),
    'law-non-finite': ('sim1', ['kp=1e308', 'kd=1e308'], 500),
}
ARRAYS = ('x', 'joint_torque', 'theta_d', 'theta_d_dot', 'law')
#: What the ``--no-bag`` simulate path must not import.
HEAVY = (
    'numba',
    'llvmlite',
    'scipy',
    'matplotlib',
    'rclpy',
    'dask',
    'optuna',
    'pandas',
    'rosbags',
)


@pytest.fixture(scope='module')
def built() -> Path:
    """The loop's module for the current sources (built here if ``fjr_bringup.warm`` was not)."""
    return aot_build.build()


@pytest.fixture
def fresh_check(monkeypatch):
    """Each test checks for the module anew (the check is once per process otherwise)."""
    monkeypatch.setattr(aot, '_state', {'checked': False, 'loop': None})
    monkeypatch.delenv(aot.ENV, raising=False)


def _run(sc, steps: int, jit: bool):
    """``run_lockstep``'s arrays, or the arrays and error of its failure."""
    try:
        return run_lockstep(sc, steps, jit=jit), None
    except FailedRun as failed:
        return failed.arrays, failed.error


@pytest.mark.parametrize('case', sorted(CASES))
def test_the_aot_loop_gives_the_jit_loops_arrays_bit_for_bit(built, fresh_check, case):
    sid, sets, steps = CASES[case]
    sc = load_scenario(sid, sets)
    assert aot.lockstep_loop() is not None  # the AOT module is what run_lockstep runs
    fast, fast_err = _run(sc, steps, jit=False)
    jit, jit_err = _run(sc, steps, jit=True)
    assert (fast.reached, type(fast_err), str(fast_err)) == (
        jit.reached,
        type(jit_err),
        str(jit_err),
    )
    assert (fast_err is None) == (
        case
        in (
            'sim1',
            'eps-0.5ms',
            'setpoint',
            'cascade',
            'composite-mixed',
            'hardware-law',
            'sensors',
        )
    )
    for name in ARRAYS:
        a, b = getattr(fast, name), getattr(jit, name)
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name  # bits: NaN, -0.0


def _error(run, *args) -> str | None:
    """Run ``run(*args)``; the message of the run's failure, or None."""
    try:
        run(*args)
    except (PlantDivergedError, NonFiniteOutputError) as exc:
        return f'{type(exc).__name__}: {exc}'
    return None


@pytest.mark.parametrize('case', ['sim1', 'sensors', 'law-non-finite'])
def test_the_aot_loop_writes_the_step_loops_bag(built, fresh_check, tmp_path, case):
    sid, sets, steps = CASES[case]
    sc = load_scenario(sid, sets)
    assert aot.lockstep_loop() is not None
    duration = steps * sc.control_period
    fast = _error(simulate, sc, tmp_path / 'fast', duration)
    slow = _error(simulate_to_bag, sc, tmp_path / 'slow' / 'bag', duration)
    assert fast == slow and (fast is None) == (case != 'law-non-finite')
    fast_bag, slow_bag = tmp_path / 'fast' / 'bag', tmp_path / 'slow' / 'bag'
    names = sorted(p.name for p in fast_bag.iterdir())
    assert names == sorted(p.name for p in slow_bag.iterdir())
    for name in names:
        assert filecmp.cmp(fast_bag / name, slow_bag / name, shallow=False), name


def test_simulate_no_bag_runs_without_numba(built, tmp_path):
    code = (
        'import sys; from fjr_bringup.cli import main; '
        f'rc = main(["simulate", "sim1", "--duration", "0.3", "--no-bag", "--quiet", '
        f'"--out", sys.argv[1]]); '
        f'print(rc, sorted(m for m in {HEAVY!r} if m in sys.modules))'
    )
    proc = subprocess.run(
        [sys.executable, '-c', code, str(tmp_path / 'run')],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == '0 []', proc.stdout + proc.stderr
    assert 'ahead-of-time' not in proc.stderr  # the module was there: nothing to say
    assert np.load(tmp_path / 'run' / 'record.npz')['theta'].shape == (301, 3)


def test_a_stale_module_is_not_used_and_the_jit_runs_instead(
    built, fresh_check, monkeypatch, capsys
):
    sc = load_scenario('sim1')
    expected = run_lockstep(sc, 200, jit=True)
    monkeypatch.setattr(aot, 'key', lambda root=aot.ROOT: '0' * 16)  # sources changed
    assert aot.find() is None
    err = io.StringIO()
    assert aot.lockstep_loop(err) is None
    assert aot.lockstep_loop(err) is None
    assert err.getvalue().count('\n') == 1, err.getvalue()  # said once
    assert 'stale' in err.getvalue() and 'JIT' in err.getvalue()
    monkeypatch.setattr(aot, '_state', {'checked': False, 'loop': None})
    got = run_lockstep(sc, 200)  # on the JIT, saying so on stderr
    assert got.x.tobytes() == expected.x.tobytes()
    assert got.law.tobytes() == expected.law.tobytes()
    assert capsys.readouterr().err.count('ahead-of-time compiled simulation loop is stale') == 1


def test_a_missing_module_is_said_once_too(fresh_check, tmp_path, monkeypatch):
    monkeypatch.setattr(aot, 'cache_dirs', lambda root=aot.ROOT: [tmp_path / 'a'])
    err = io.StringIO()
    assert aot.lockstep_loop(err) is None and aot.lockstep_loop(err) is None
    assert err.getvalue().count('not built') == 1


def test_fjr_aot_0_selects_the_jit_silently(built, fresh_check, monkeypatch):
    monkeypatch.setenv(aot.ENV, '0')
    err = io.StringIO()
    assert aot.lockstep_loop(err) is None and err.getvalue() == ''


def test_the_key_follows_every_kernel_source(tmp_path):
    for rel in (*KERNEL_SOURCES, 'fjr_sim/aot.py', 'fjr_sim/aot_build.py'):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    same = aot.key(tmp_path)
    assert same == aot.key(ROOT)
    assert aot.find(tmp_path) is None  # nothing built in that tree
    seen = {same}
    for rel in (*KERNEL_SOURCES, 'fjr_sim/aot.py', 'fjr_sim/aot_build.py'):
        with open(tmp_path / rel, 'a') as f:
            f.write('\n# changed\n')
        seen.add(aot.key(tmp_path))
    assert len(seen) == len(KERNEL_SOURCES) + 3  # every change gave a new key


def test_build_is_kept_until_the_sources_change(built):
    stamp = built.stat().st_mtime_ns
    assert aot_build.build() == built and built.stat().st_mtime_ns == stamp  # no rebuild


def test_the_command_line_itself_imports_no_numpy():
    # `fjr --help` and every `--help`: the parser of every command, nothing it does not use
    code = (
        'import sys, fjr_bringup.cli; '
        f'print(sorted(m for m in ("numpy", *{HEAVY!r}) if m in sys.modules))'
    )
    out = subprocess.run(
        [sys.executable, '-c', code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    assert out.strip() == '[]'
