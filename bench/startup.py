"""Start-up figures (issue 24): ``--help`` times and what the command line costs over the API.

Side by side in one run, alternating, each the median of ``reps``:

* ``python -c pass`` (the interpreter and site-packages alone), ``fjr --help`` and every
  sub-command's ``--help``, as whole processes;
* the whole ``fjr simulate sim1 --no-bag`` command, and the same ``fjr.simulate(sc,
  out=..., bag=False)`` call made a second time inside one Python process (timed there), so
  ``overhead_s`` = command − call is what start-up and the command layer add; the same
  command on Numba's JIT (``FJR_AOT=0``) alongside, and ``python -c "import numpy"`` (the
  floor of any process that simulates); the compiled loop alone (``run_lockstep``, 20 s of
  Sim 1, best of 3) ahead of time and on the JIT in one process;
* unless ``--quick``: a fresh clone of the repository's HEAD, ``python -m fjr_bringup.warm`` in
  it (what ``make venv`` runs after the install; timed), then its first and second
  ``fjr simulate sim1 --no-bag`` (``first_after_warm_ratio`` = first / second).

``python -m bench.startup [--quick]`` prints the JSON; ``python -m bench --only startup`` makes
it a section of the benchmark document. The machine is shared: read ratios, not absolutes;
``cpu_s`` has the same comparisons in CPU time (user + system), which a loaded machine
inflates far less than wall time, ``best_s`` the fastest of each (the least disturbed).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

COMMANDS = ('simulate', 'run', 'sweep', 'tune', 'report', 'compare', 'export', 'urdf', 'demo')

_IN_PROCESS = """
import json, sys, time
from pathlib import Path
import fjr
sc = fjr.load_scenario("sim1")
out = Path(sys.argv[1])
times = []
for i in range(int(sys.argv[2]) + 1):
    t, c = time.perf_counter(), time.process_time()
    fjr.simulate(sc, out=out / f"r{i}", bag=False)
    times.append([time.perf_counter() - t, time.process_time() - c])
print(json.dumps(times + [sorted(m for m in ("numba", "scipy") if m in sys.modules)]))
"""
_LOOPS = """
import json, time
from fjr_sim.fastsim import run_lockstep
from fjr_sim.scenario import load_scenario
sc = load_scenario("sim1")
best = {False: [], True: []}
for jit in (False, True) * 3:
    t = time.perf_counter()
    run_lockstep(sc, 20000, jit=jit)
    best[jit].append(time.perf_counter() - t)
print(json.dumps([min(best[False]), min(best[True])]))
"""
ROOT = Path(__file__).resolve().parents[1]


def _timed(
    argv: list[str], env: dict[str, str] | None = None, cwd: Path | None = None
) -> tuple[float, float]:
    """Wall time and CPU time (user + system, of the process and its children) [s]."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(
        argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=cwd
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _wall(argv: list[str], env: dict[str, str] | None = None, cwd: Path | None = None) -> float:
    return _timed(argv, env, cwd)[0]


def _simulate(out: str) -> list[str]:
    return [_fjr(), 'simulate', 'sim1', '--no-bag', '--quiet', '--out', out]


def fresh_clone(tmp: Path) -> dict[str, Any]:
    """Clone HEAD, warm it as ``make venv`` does, then its first and second simulate."""
    clone = tmp / 'clone'
    subprocess.run(['git', 'clone', '-q', '--no-hardlinks', str(ROOT), str(clone)], check=True)
    env = {**os.environ, 'PYTHONPATH': str(clone)}
    warm = _wall([sys.executable, '-m', 'fjr_bringup.warm'], env=env, cwd=clone)
    first, first_cpu = _timed(_simulate(str(tmp / 'first')), env=env, cwd=clone)
    second, second_cpu = _timed(_simulate(str(tmp / 'second')), env=env, cwd=clone)
    return {
        'commit': subprocess.run(
            ['git', 'rev-parse', 'HEAD'], cwd=clone, check=True, capture_output=True, text=True
        ).stdout.strip(),
        'warm_s': round(warm, 3),
        'first_s': round(first, 3),
        'second_s': round(second, 3),
        'first_cpu_s': round(first_cpu, 3),
        'second_cpu_s': round(second_cpu, 3),
        'first_after_warm_ratio': round(first / second, 3),
        'first_after_warm_cpu_ratio': round(first_cpu / second_cpu, 3),
        'command': 'git clone; python -m fjr_bringup.warm; fjr simulate sim1 --no-bag '
        '(twice), PYTHONPATH=clone',
    }


def _fjr() -> str:
    return str(Path(sys.executable).with_name('fjr'))


def run(quick: bool = False) -> dict[str, Any]:
    """The start-up figures (see the module docstring)."""
    reps = 3 if quick else 7
    helps: dict[str, list[tuple[float, float]]] = {'python -c pass': [], 'fjr --help': []}
    helps.update({f'fjr {c} --help': [] for c in COMMANDS})
    whole: list[tuple[float, float]] = []  # (wall, CPU) [s]
    jit: list[tuple[float, float]] = []
    calls: list[tuple[float, float]] = []
    numpy: list[float] = []
    jit_env = {**os.environ, 'FJR_AOT': '0'}
    from fjr_sim import aot

    module = aot.find()
    with tempfile.TemporaryDirectory(prefix='fjr-bench-startup-') as tmp:
        _wall(_simulate(f'{tmp}/warm'))
        _wall(_simulate(f'{tmp}/warm-jit'), env=jit_env)
        for r in range(reps):
            helps['python -c pass'].append(_timed([sys.executable, '-c', 'pass']))
            helps['fjr --help'].append(_timed([_fjr(), '--help']))
            for c in COMMANDS:
                helps[f'fjr {c} --help'].append(_timed([_fjr(), c, '--help']))
            numpy.append(_wall([sys.executable, '-c', 'import numpy']))
            whole.append(_timed(_simulate(f'{tmp}/cmd{r}')))
            done = subprocess.run(
                [sys.executable, '-c', _IN_PROCESS, f'{tmp}/api{r}', '1'],
                check=True,
                capture_output=True,
                text=True,
            )
            *times, loaded = json.loads(done.stdout.strip().splitlines()[-1])
            calls.append(tuple(times[1]))  # the second
            jit.append(_timed(_simulate(f'{tmp}/jit{r}'), env=jit_env))
        loops = json.loads(
            subprocess.run(
                [sys.executable, '-c', _LOOPS], check=True, capture_output=True, text=True
            ).stdout.splitlines()[-1]
        )
        clone = None if quick else fresh_clone(Path(tmp))
    med = {k: round(statistics.median([x[0] for x in v]), 3) for k, v in helps.items()}
    med_cpu = {k: round(statistics.median([x[1] for x in v]), 3) for k, v in helps.items()}
    sub = {k: v for k, v in med.items() if k.startswith('fjr ')}
    w, call, j = (statistics.median([x[0] for x in xs]) for xs in (whole, calls, jit))
    wc, cc, jc = (statistics.median([x[1] for x in xs]) for xs in (whole, calls, jit))
    return {
        'reps': reps,
        'help_median_s': med,
        'slowest_help_s': max(sub.values()),
        'simulate_sim1_no_bag_whole_command_s': round(w, 3),
        'fjr_simulate_second_call_in_process_s': round(call, 3),
        'overhead_s': round(w - call, 3),
        'best_s': {
            'whole_command': round(min(x[0] for x in whole), 3),
            'second_call': round(min(x[0] for x in calls), 3),
            'overhead': round(min(x[0] for x in whole) - min(x[0] for x in calls), 3),
        },
        'cpu_s': {
            'help_median': med_cpu,
            'slowest_help': max(v for k, v in med_cpu.items() if k.startswith('fjr ')),
            'whole_command': round(wc, 3),
            'second_call': round(cc, 3),
            'overhead': round(wc - cc, 3),
            'whole_command_jit': round(jc, 3),
            'overhead_jit': round(jc - cc, 3),
        },
        'loop': 'ahead of time' if module is not None else 'JIT (no AOT module)',
        'aot_module': str(module) if module is not None else None,
        'modules_loaded_in_process': loaded,
        'whole_command_jit_s': round(j, 3),
        'overhead_jit_s': round(j - call, 3),
        'python_import_numpy_s': round(statistics.median(numpy), 3),
        'loop_20s_sim1_aot_s': round(loops[0], 3),
        'loop_20s_sim1_jit_s': round(loops[1], 3),
        'loop_aot_over_jit': round(loops[0] / loops[1], 3),
        'fresh_clone': clone,
        'first_after_warm_ratio': None if clone is None else clone['first_after_warm_ratio'],
        'samples': {
            'whole_command_s': [round(x[0], 3) for x in whole],
            'second_call_s': [round(x[0], 3) for x in calls],
            'whole_command_jit_s': [round(x[0], 3) for x in jit],
        },
        'commands': {
            'whole': 'fjr simulate sim1 --no-bag --quiet --out DIR',
            'jit': 'FJR_AOT=0 fjr simulate sim1 --no-bag --quiet --out DIR',
            'call': "fjr.simulate(fjr.load_scenario('sim1'), out=DIR, bag=False), "
            'the second call in one process',
        },
    }


def main() -> int:
    """``python -m bench.startup [--quick]``."""
    json.dump(run('--quick' in sys.argv[1:]), sys.stdout, indent=2)
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
