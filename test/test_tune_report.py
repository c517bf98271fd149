"""The tuning's convergence figure (fjr_report/tune_report.py), from history.csv and tune.json."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from fjr_report.tune_report import write_convergence_figure

SUMMARY = {
    'start_score': 0.02,
    'objective': 'rms_error',
    'penalty_weight': 0.0,
    'scenario': 'sim1',
    'controller': 'voltage',
    'sampler': 'tpe',
}


def _tuning(out: Path, rows: list[tuple[str, float]]) -> Path:
    out.mkdir()
    with (out / 'history.csv').open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['trial', 'batch', 'slot', 'state', 'status', 'score'])
        for i, (state, score) in enumerate(rows):
            w.writerow([i, 0, i, state, 'ok', repr(score)])
    (out / 'tune.json').write_text(json.dumps(SUMMARY))
    return out


def test_the_figure_is_drawn_from_the_history(tmp_path):
    out = _tuning(
        tmp_path / 't', [('complete', 0.03), ('pruned', 1.0), ('complete', 0.01), ('fail', 1000.0)]
    )
    path = write_convergence_figure(out)
    assert path == out / 'convergence.png'
    assert path.read_bytes().startswith(b'\x89PNG') and path.stat().st_size > 1000


def test_nothing_is_drawn_without_a_finished_trial(tmp_path):
    assert write_convergence_figure(tmp_path) is None  # no tuning here
    out = _tuning(tmp_path / 'empty', [])
    assert write_convergence_figure(out) is None
    assert not (out / 'convergence.png').exists()
    (tmp_path / 'half').mkdir()
    (tmp_path / 'half' / 'history.csv').write_text('trial,state,score\n0,complete,0.1\n')
    assert write_convergence_figure(tmp_path / 'half') is None  # no tune.json
