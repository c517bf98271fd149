"""``python -m bench.samplers DIR [PNG]``: which sampler tunes Sim 1 best (docs/results.md).

Runs (resumable: a tuning whose ``tune.json`` exists is kept) ``fjr tune sim1 --duration 5
--penalty chatter --trials 120 --popsize 10 --sampler S --seed K --workers 2`` for S in
:data:`SAMPLERS` and K in :data:`SEEDS` into ``DIR/S-K``, prints the Markdown table of
docs/results.md from their ``tune.json`` and ``history.csv`` and, with ``PNG``, draws the best
score so far per trial (the median over the seeds) there. ``make samplers`` runs it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
import subprocess
import sys

import numpy as np

#: The samplers compared, and how the table names them.
SAMPLERS = {
    'tpe': 'tpe (Optuna, default)',
    'de': 'de (SciPy, 3 generations of 40)',
    'cmaes': 'cmaes (Optuna)',
    'random': 'random (Optuna)',
}
SEEDS = (0, 1, 2)
TRIALS = 120
DURATION_S = 5.0
#: The ``fjr`` command of this interpreter's environment.
FJR = str(Path(sys.executable).parent / 'fjr')
#: Statuses of a trial stopped before its end (its simulated time: its last report [s]).
STOPPED = ('pruned', 'chatter')


def tune_args(sampler: str, seed: int, out: Path) -> list[str]:
    """The ``fjr tune`` command line of one tuning."""
    return [
        *('tune', 'sim1', '--duration', f'{DURATION_S:g}', '--penalty', 'chatter'),
        *('--trials', str(TRIALS), '--popsize', '10', '--sampler', sampler),
        *('--seed', str(seed), '--workers', '2', '--quiet', '--out', str(out)),
    ]


def history(path: Path) -> tuple[np.ndarray, float]:
    """Best score so far per trial, and the simulated seconds the tuning spent."""
    best, simulated = [], 0.0
    with path.open(newline='') as fh:
        for row in csv.DictReader(fh):
            best.append(float(row['best_so_far']) if row['best_so_far'] else np.nan)
            stopped = row['status'] in STOPPED and row['last_step']
            simulated += float(row['last_step']) if stopped else DURATION_S
    return np.array(best), simulated


def main(argv: list[str]) -> int:
    """Run what is missing, print the table, draw the figure (module docstring)."""
    if len(argv) < 2 or argv[1] in ('-h', '--help'):
        print(__doc__)
        return 0 if len(argv) >= 2 else 2
    base = Path(argv[1])
    for s in SAMPLERS:
        for k in SEEDS:
            out = base / f'{s}-{k}'
            if not (out / 'tune.json').is_file():
                subprocess.run([FJR, *tune_args(s, k, out)], check=True)
    lines = [
        '| sampler | best score, seeds 0 / 1 / 2 | mean | simulated seconds spent (of '
        f'{TRIALS * DURATION_S:.0f}) | wall [s], mean (noisy) |',
        '|---|---|---|---|---|',
    ]
    curves = {}
    for s, label in SAMPLERS.items():
        runs = [json.loads((base / f'{s}-{k}' / 'tune.json').read_text()) for k in SEEDS]
        hist = [history(base / f'{s}-{k}' / 'history.csv') for k in SEEDS]
        scores = [r['best_score'] for r in runs]
        curves[s] = np.nanmedian(np.array([h[0][:TRIALS] for h in hist]), axis=0)
        lines.append(
            f'| {label} | {" / ".join(f"{x:.5f}" for x in scores)} | {np.mean(scores):.5f} | '
            f'{np.mean([h[1] for h in hist]):.0f} | {np.mean([r["wall_s"] for r in runs]):.0f} |'
        )
    print('\n'.join(lines))
    if len(argv) > 2:
        from matplotlib.figure import Figure

        from fjr_report.figures import save_figure

        fig = Figure(figsize=(7.2, 3.7), layout='constrained')
        ax = fig.add_subplot()
        for s, y in curves.items():
            ax.plot(np.arange(1, y.size + 1), y, label=s)
        ax.set_title(
            f'fjr tune sim1 --duration {DURATION_S:g} --penalty chatter --trials {TRIALS} '
            f'(seeds {", ".join(map(str, SEEDS))})',
            fontsize='medium',
        )
        ax.set_xlabel('trial')
        ax.set_ylabel(f'best score so far (median of {len(SEEDS)} seeds)')
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize='small')
        save_figure(fig, Path(argv[2]))
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
