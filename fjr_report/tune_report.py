"""``convergence.png`` of ``fjr tune``: every trial's score and the best so far.

Drawn from what a tuning writes (``history.csv`` and ``tune.json``, :mod:`fjr_study.tune`), by
the ``fjr tune`` command and :func:`fjr.tune` once the tuning returns (also when interrupted).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path


def write_convergence_figure(out_dir: Path) -> Path | None:
    """Draw ``out_dir/convergence.png`` from ``out_dir/history.csv`` and ``tune.json``.

    Parameters
    ----------
    out_dir : Path
        A tuning's output directory.

    Returns
    -------
    Path or None
        The figure, or None when the directory holds no finished trial (nothing is drawn).
    """
    out_dir = Path(out_dir)
    history, summary_file = out_dir / 'history.csv', out_dir / 'tune.json'
    if not (history.is_file() and summary_file.is_file()):
        return None
    with history.open(newline='') as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    summary = json.loads(summary_file.read_text())
    return _convergence_figure(
        [float(r['score']) for r in rows],
        [r['state'] == 'complete' for r in rows],
        summary,
        out_dir / 'convergence.png',
    )


def _convergence_figure(
    trial_scores: list[float], trial_complete: list[bool], summary: dict, path: Path
) -> Path:
    from matplotlib.figure import Figure
    import numpy as np

    from fjr_report.figures import save_figure

    fig = Figure(figsize=(6.5, 3.4), layout='constrained')
    ax = fig.add_subplot()
    scores = np.array(trial_scores)
    complete = np.array(trial_complete)
    idx = np.arange(len(scores))
    best = np.minimum.accumulate(np.where(complete, scores, np.inf))
    ax.semilogy(idx[complete], scores[complete], '.', ms=4, alpha=0.5, label='trial')
    if (~complete).any():
        ax.semilogy(
            idx[~complete],
            scores[~complete],
            'x',
            ms=4,
            alpha=0.5,
            label='pruned / failed (score when stopped)',
        )
    ax.semilogy(idx, best, lw=1.5, label='best so far')
    if summary['start_score'] is not None:
        ax.axhline(
            summary['start_score'], color='k', ls='--', lw=1, label="the scenario's own gains"
        )
    ax.set_xlabel('trial')
    ax.set_ylabel(
        f'worst-joint {summary["objective"]}' + (' + penalty' if summary['penalty_weight'] else '')
    )
    ax.set_title(
        f'fjr tune {summary["scenario"]} --controller {summary["controller"]} '
        f'--sampler {summary["sampler"]}',
        fontsize=9,
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)
