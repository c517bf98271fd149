"""``python -m bench.baselines DIR``: the Markdown summary of ``make baselines`` (stdout).

Reads what ``make baselines`` wrote into DIR: ``sim{1,4,6}-<controller>/metrics.json``,
``tuned-<controller>/metrics.json``, ``tune-<controller>/tune.json`` and
``mc-<controller>/results.csv``; every figure printed is one of those measured values.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import sys
from typing import Any

import numpy as np

from fjr_report.study_report import joints_of, worst
from fjr_study.sweep import read_results

CONTROLLERS = ('voltage', 'cascade', 'composite')
NEEDS = {
    'voltage': ('θ, θ̇, θm, θ̇m (Ia only for the v̂d estimate)', 'k̂b (R̂ for v̂d only)'),
    'cascade': ('θ, θ̇, θ̇m, Ia', 'R̂, L̂, k̂b, k̂m, r̂, M̂ (link inertia, for the tuning rule)'),
    'composite': ('θ, θ̇, θ̇m, Ia', 'R̂, L̂, k̂b, k̂m, r̂, M̂, K (joint stiffness)'),
}


def _q(a: np.ndarray, p: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, p)) if a.size else math.nan


def _worst(m: dict[str, Any], key: str) -> float:
    return max(j[key] for j in m['joints'].values())


def _row(label: str, m: dict[str, Any]) -> str:
    return (
        f'| {label} | {_worst(m, "max_abs_error_rad"):.4f} | '
        f'{_worst(m, "rms_error_rad"):.4f} | {_worst(m, "chattering_steps_per_s"):.1f} | '
        f'{100 * _worst(m, "saturated_fraction"):.1f} | '
        f'{_worst(m, "max_abs_voltage_v"):.1f} |'
    )


def _heading(title: str, columns: list[str]) -> list[str]:
    """A blank line, ``### title``, a blank line and a table header of ``columns``."""
    return ['', f'### {title}', '', '| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]


def _studies(base: Path, prefix: str) -> list[tuple[str, list[dict[str, Any]], list[str]]]:
    """``(controller, results.csv rows, joints)`` of each ``<prefix>-<controller>`` study run."""
    out = []
    for c in CONTROLLERS:
        f = base / f'{prefix}-{c}' / 'results.csv'
        if f.is_file():
            rows = read_results(f)
            out.append((c, rows, joints_of(rows)))
    return out


def main(argv: list[str]) -> int:
    base = Path(argv[1] if len(argv) > 1 else 'runs/baselines')
    out = _heading(
        'Tracking, effort and chatter (worst joint; 20 s each)',
        [
            'run',
            'max \\|e\\| [rad]',
            'RMS e [rad]',
            'chatter [1/s]',
            'saturated [%]',
            'max \\|v\\| [V]',
        ],
    )[1:]
    for sim in ('sim1', 'sim4', 'sim6'):
        for c in CONTROLLERS:
            f = base / f'{sim}-{c}' / 'metrics.json'
            if f.is_file():
                gains = "paper's gains" if c == 'voltage' else 'tuning rule'
                out.append(_row(f'{sim} {c} ({gains})', json.loads(f.read_text())))
    for c in CONTROLLERS:
        f = base / f'tuned-{c}' / 'metrics.json'
        if f.is_file():
            out.append(_row(f'sim1 {c} (tuned)', json.loads(f.read_text())))
    out += _heading(
        'Tuning (`fjr tune sim1 --duration 5 --penalty chatter`, differential evolution)',
        ['controller', 'score before', 'score after', 'runs', 'wall [s]', 'tuned gains'],
    )
    for c in CONTROLLERS:
        f = base / f'tune-{c}' / 'tune.json'
        if f.is_file():
            t = json.loads(f.read_text())
            gains = ', '.join(f'{k.replace("cascade.", "")} {v:.4g}' for k, v in t['best'].items())
            out.append(
                f'| {c} | {t["start_score"]:.4f} | {t["best_score"]:.4f} | '
                f'{t["evaluations"]} | {t["wall_s"]:.0f} | {gains} |'
            )
    out += _heading(
        'Robustness: Monte-Carlo, ±20 % on R, L, kb, J, B and the link masses '
        "(40 runs of Sim 1 each, the controllers' nominal values unchanged)",
        [
            'controller',
            'failed',
            'max \\|e\\| median [rad]',
            'max \\|e\\| 90 % [rad]',
            'chatter median [1/s]',
            'chatter 90 % [1/s]',
        ],
    )
    for c, rows, js in _studies(base, 'mc'):
        ok = [r for r in rows if r['status'] == 'ok']
        e = np.array([worst(r, 'max_abs_error_rad', js) for r in ok])
        ch = np.array([worst(r, 'chattering_steps_per_s', js) for r in ok])
        out.append(
            f'| {c} | {len(rows) - len(ok)} of {len(rows)} | {_q(e, 50):.4f} | '
            f'{_q(e, 90):.4f} | {_q(ch, 50):.1f} | {_q(ch, 90):.1f} |'
        )
    out += _heading(
        'Sensors: encoder counts on θ and θm (0: exact), velocities measured or '
        'by differences, angle noise σ (Sim 1, 20 s)',
        [
            'controller',
            'counts/rev',
            'velocity',
            'σ [rad]',
            'max \\|e\\| [rad]',
            'chatter [1/s]',
            'saturated [%]',
        ],
    )
    for c, rows, js in _studies(base, 'sensors'):
        for r in rows:
            cpr = int(r['sensor.encoder_counts_per_rev'])
            if r['status'] != 'ok':
                out.append(
                    f'| {c} | {cpr} | {r["sensor.velocity"]} | '
                    f'{r["sensor.noise_rad"]:g} | failed: {r["error"][:60]} | | |'
                )
                continue
            out.append(
                f'| {c} | {cpr} | {r["sensor.velocity"]} | {r["sensor.noise_rad"]:g} | '
                f'{worst(r, "max_abs_error_rad", js):.4f} | '
                f'{worst(r, "chattering_steps_per_s", js):.1f} | '
                f'{100 * worst(r, "saturated_fraction", js):.1f} |'
            )
    out += _heading(
        'What each controller needs', ['controller', 'measured signals', 'model parameters']
    )
    out += [f'| {c} | {s} | {p} |' for c, (s, p) in NEEDS.items()]
    print('\n'.join(out))
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
