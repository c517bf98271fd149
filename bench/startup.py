"""Start-up figures (issue 24): ``--help`` times and what the command line costs over the API.

Side by side in one run, alternating, each the median of ``reps``:

* ``python -c pass`` (the interpreter and site-packages alone), ``fjr --help`` and every
  sub-command's ``--help``, as whole processes;
* the whole ``fjr simulate sim1 --no-bag`` command, and the same ``fjr.simulate(sc,
  out=..., bag=False)`` call made a second time inside one Python process (timed there), so
  ``overhead_s`` = command − call is what start-up and the command layer add.

``python -m bench.startup [--quick]`` prints the JSON; ``python -m bench --only startup`` makes
it a section of the benchmark document. The machine is shared: read ratios, not absolutes.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

COMMANDS = ('simulate', 'run', 'sweep', 'tune', 'report', 'compare', 'export', 'urdf', 'demo')

_IN_PROCESS = '''
import json, sys, time
from pathlib import Path
import fjr
sc = fjr.load_scenario("sim1")
out = Path(sys.argv[1])
times = []
for i in range(int(sys.argv[2]) + 1):
    t = time.perf_counter()
    fjr.simulate(sc, out=out / f"r{i}", bag=False)
    times.append(time.perf_counter() - t)
print(json.dumps(times))
'''


def _wall(argv: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def _fjr() -> str:
    return str(Path(sys.executable).with_name('fjr'))


def run(quick: bool = False) -> dict[str, Any]:
    """The start-up figures (see the module docstring)."""
    reps = 3 if quick else 7
    helps: dict[str, list[float]] = {'python -c pass': [], 'fjr --help': []}
    helps.update({f'fjr {c} --help': [] for c in COMMANDS})
    whole: list[float] = []
    calls: list[float] = []
    with tempfile.TemporaryDirectory(prefix='fjr-bench-startup-') as tmp:
        _wall([_fjr(), 'simulate', 'sim1', '--no-bag', '--quiet', '--out', f'{tmp}/warm'])
        for r in range(reps):
            helps['python -c pass'].append(_wall([sys.executable, '-c', 'pass']))
            helps['fjr --help'].append(_wall([_fjr(), '--help']))
            for c in COMMANDS:
                helps[f'fjr {c} --help'].append(_wall([_fjr(), c, '--help']))
            whole.append(_wall([_fjr(), 'simulate', 'sim1', '--no-bag', '--quiet', '--out',
                                f'{tmp}/cmd{r}']))
            done = subprocess.run([sys.executable, '-c', _IN_PROCESS, f'{tmp}/api{r}', '1'],
                                  check=True, capture_output=True, text=True)
            calls.append(json.loads(done.stdout.strip().splitlines()[-1])[1])  # the second
    med = {k: round(statistics.median(v), 3) for k, v in helps.items()}
    sub = {k: v for k, v in med.items() if k.startswith('fjr ')}
    w, c = statistics.median(whole), statistics.median(calls)
    return {
        'reps': reps,
        'help_median_s': med,
        'slowest_help_s': max(sub.values()),
        'simulate_sim1_no_bag_whole_command_s': round(w, 3),
        'fjr_simulate_second_call_in_process_s': round(c, 3),
        'overhead_s': round(w - c, 3),
        'samples': {'whole_command_s': [round(x, 3) for x in whole],
                    'second_call_s': [round(x, 3) for x in calls]},
        'commands': {'whole': 'fjr simulate sim1 --no-bag --quiet --out DIR',
                     'call': "fjr.simulate(fjr.load_scenario('sim1'), out=DIR, bag=False), "
                             'the second call in one process'},
    }


def main() -> int:
    """``python -m bench.startup [--quick]``."""
    json.dump(run('--quick' in sys.argv[1:]), sys.stdout, indent=2)
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
