"""``fjr ready``'s verdicts against full runs, and its wall time (docs/hardware_law.md).

``python -m bench.ready_check [--cases A B …] [--code DIR] [--no-full] [--out DIR]`` prints
one JSON document: for each documented case (:data:`CASES`, the table "Its verdicts against
full 20-s runs"), the whole ``fjr ready`` command's wall time (a subprocess, ``--workers 2``),
its verdict and the settings it chose, and — unless ``--no-full`` — 20-s offline runs of
every candidate setting it tried on the facts (the hardware settings, and any shorter TDE
filter τd), judged with the same limits against a 20-s reference run
(:func:`fjr_study.readiness.judge`): the verdict agrees when "ready" comes with a chosen
setting that passes over 20 s, and "not ready" with none of the tried settings passing
(a no by the safety margin, whose settings do pass narrowly, is marked so).

``--code DIR``: run ``fjr ready`` from another source tree (``PYTHONPATH=DIR``, e.g. an
exported earlier commit) for a before/after timing of the same cases; the 20-s runs use this
tree's simulator either way. The verdicts and figures are simulated (seeded: any machine
gives the same); the wall times depend on the machine's load, stated with them.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

#: case -> ``fjr ready`` facts (docs/hardware_law.md, "Its verdicts against full 20-s runs").
CASES: dict[str, list[str]] = {
    'A': ['--counts', '16384', '--noise', '1e-4', '--velocity', 'difference'],
    'B': ['--counts', '4096', '--noise', '1e-4', '--velocity', 'difference', '--latency', '1'],
    'C': ['--counts', '1024', '--noise', '1e-3', '--velocity', 'difference', '--latency', '0.5'],
    'D': ['--counts', '1048576', '--velocity', 'measured', '--latency', '0.5', '--jitter', '0.5'],
    'E': ['--counts', '16384', '--noise', '1e-4', '--velocity', 'difference', '--latency', '2'],
    'F': ['--counts', '2048', '--noise', '1e-4', '--velocity', 'difference'],
    'G': ['--counts', '16384', '--noise', '1e-4', '--velocity', 'difference', '--latency', '4'],
}
FULL_S = 20.0


def ready(case: str, out: Path, code: Path | None) -> dict[str, Any]:
    """``fjr ready`` on ``case`` into ``out``: its wall time, exit code and ``ready.json``."""
    env = dict(os.environ)
    if code is not None:
        env['PYTHONPATH'] = str(code)
    argv = [sys.executable, '-m', 'fjr_bringup.cli', 'ready', *CASES[case], '--out', str(out)]
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    # ``-m`` puts the working directory first on sys.path: run from the tree to be timed
    cwd = code if code is not None else Path(__file__).resolve().parents[1]
    proc = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True, timeout=3600)
    wall = time.monotonic() - t0
    if proc.returncode not in (0, 1):
        raise RuntimeError(f'fjr ready {case}: exit {proc.returncode}: {proc.stderr[-2000:]}')
    return {
        'wall_s': round(wall, 1),
        'load_average_1min_at_start': round(load, 2),
        'exit_code': proc.returncode,
        'report': json.loads((out / 'ready.json').read_text()),
    }


def full_runs(report: dict[str, Any], out: Path) -> dict[str, Any]:
    """20-s runs of the reference and every candidate the check tried on the facts."""
    from fjr_study.readiness import Case, Criteria, Facts, judge, run_case

    def case(c: dict[str, Any]) -> Case:
        return Case(c['role'], c['name'], Facts(**c['facts']), tuple(c['settings']))

    tried = [c for c in report['cases'] if c['role'] in ('reference', 'candidate')]
    jobs = [
        ('sim1_hardware', None, (), case(c), FULL_S, str(out / f'f{i}'))
        for i, c in enumerate(tried)
    ]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2) as pool:
        got = list(pool.map(run_case, jobs))
    ref, *cands = got
    judge(cands, ref.max_error_rad, Criteria(**report['criteria']))
    rows = {
        o.case.name: {
            'max_abs_error_rad': round(o.max_error_rad, 4),
            'chattering_steps_per_s': round(o.chatter_per_s, 2),
            'saturated_fraction': round(o.saturated, 4),
            'passes': o.passed,
        }
        for o in cands
    }
    chosen = report.get('chosen') or None
    if report['ready']:
        agree = 'yes' if chosen in rows and rows[chosen]['passes'] else 'no'
    elif not any(r['passes'] for r in rows.values()):
        agree = 'yes'
    else:  # a no by the safety margin says its settings may pass a full run narrowly
        agree = 'by the stated margin' if 'safety margin' in report['summary'] else 'no'
    return {
        'reference_max_abs_error_rad': round(ref.max_error_rad, 4),
        'runs': rows,
        'chosen': chosen,
        'agrees': agree,
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point (module docstring)."""
    p = argparse.ArgumentParser(
        prog='python -m bench.ready_check',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument('--cases', nargs='+', choices=list(CASES), default=list(CASES))
    p.add_argument('--code', type=Path, default=None, help='source tree of the fjr ready run')
    p.add_argument('--no-full', action='store_true', help='no 20-s runs (timing only)')
    p.add_argument('--out', type=Path, default=None, help='keep the runs here (default: temp)')
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base = a.out or Path(tmp)
        doc: dict[str, Any] = {'code': str(a.code or 'this tree'), 'cases': {}}
        for name in a.cases:
            print(f'case {name} ...', file=sys.stderr, flush=True)
            row = ready(name, base / f'ready-{name}', a.code)
            if not a.no_full:
                row['full'] = full_runs(row['report'], base / f'full-{name}')
            row['report'] = {k: row['report'][k] for k in ('ready', 'summary', 'fixes')} | {
                'runs': len(row['report']['cases'])
            }
            doc['cases'][name] = row
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
