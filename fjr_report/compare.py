"""``fjr compare``: several runs side by side (e.g. the ε sweep of Sim 2, paper Fig. 6).

The metrics table has one column per run and one row per metric of the chosen joint (or of
every joint); the figures overlay the runs' tracking errors and voltages, one line per run,
labelled by run label (:func:`fjr_report.labels.run_labels`).
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from pathlib import Path
from typing import Any

from fjr_bag.bag_read import Run
from fjr_bag.errors import BagError
from fjr_report.figures import fig_overlay, save_figure
from fjr_report.labels import run_labels, slug
from fjr_report.md import md_cell
from fjr_report.report import METRIC_COLUMNS, find_bags
from fjr_report.report_page import figure_markdown, markdown_page
from fjr_sim.claims import NOT_JUDGED
from fjr_sim.metrics import run_metrics
from fjr_sim.record import read_any

#: Row label and format of every per-joint metric, in table order.
COMPARE_ROWS: tuple[tuple[str, str, str], ...] = (
    *METRIC_COLUMNS,
    ('initial_max_abs_error_rad', 'max|e| t<1s [rad]', '.4f'),
    ('max_abs_joint_torque_nm', 'max|τ| [N m]', '.2f'),
    ('max_abs_current_a', 'max|Ia| [A]', '.2f'),
    ('max_abs_motor_velocity_rad_per_s', 'max|θ̇m| [rad/s]', '.1f'),
)


def _fmt(val: Any, fmt: str) -> str:
    if val is None:
        return '–'
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        return str(val)
    if val != val:  # NaN: a window the run is too short for
        return NOT_JUDGED
    if fmt == 'pct':
        return f'{100 * val:.2f}' if math.isfinite(val) else f'{val}'
    return f'{val:{fmt}}'


def comparison_table(
    metrics: Sequence[dict[str, Any]], labels: Sequence[str], joint: str | None
) -> str:
    """Markdown table: one column per run, rows = metrics of ``joint`` (or of every joint).

    Parameters
    ----------
    metrics : sequence of dict
        :func:`~fjr_sim.metrics.run_metrics` of each run.
    labels : sequence of str
        Column headers (unique run labels).
    joint : str or None
        Joint whose metrics to list; None lists every joint of the first run.
    """
    joints = [joint] if joint is not None else list(metrics[0]['joints'])
    head = '| joint | metric | ' + ' | '.join(md_cell(lab) for lab in labels) + ' |'
    lines = [head, '|' + '---|' * (len(labels) + 2)]
    run_rows = (
        ('control_period_s', 'ε [s]', 'g'),
        ('duration_s', 'duration [s]', 'g'),
        ('mode', 'mode', ''),
    )
    for key, name, fmt in run_rows:
        cells = [_fmt(m.get(key), fmt) for m in metrics]
        lines.append(f'| all | {name} | ' + ' | '.join(cells) + ' |')
    for j in joints:
        for key, name, fmt in COMPARE_ROWS:
            cells = [_fmt(m['joints'].get(j, {}).get(key), fmt) for m in metrics]
            lines.append(f'| {j} | {md_cell(name)} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _load(dirs: Sequence[Path], joint: str | None) -> tuple[list[Run], list[dict[str, Any]]]:
    runs = [read_any(b) for b in find_bags(dirs)]
    if joint is not None:
        for r in runs:
            if joint not in r.joint_names:
                raise BagError(
                    f'{r.path}: no joint {joint!r} (joints: {", ".join(r.joint_names)})'
                )
    return runs, [run_metrics(r) for r in runs]


def compare_report(
    dirs: Sequence[Path], joint: str | None = None, out_dir: Path | None = None
) -> tuple[str, list[Path]]:
    """Compare the runs under ``dirs``; also write the comparison report when asked.

    Parameters
    ----------
    dirs : sequence of Path
        Bag directories or directories containing bags (each bag is one run).
    joint : str or None
        Joint to compare; None compares every joint.
    out_dir : Path or None
        When given, ``compare.md``, ``compare.html`` and the PNGs are written there.

    Returns
    -------
    table : str
        The Markdown metrics table (one column per run).
    written : list of Path
        Files written (empty without ``out_dir``).

    Raises
    ------
    BagError
        If a directory holds no bag or a run lacks ``joint``.
    """
    runs, metrics = _load([Path(d) for d in dirs], joint)
    labels = run_labels(runs, metrics)
    table = comparison_table(metrics, labels, joint)
    if out_dir is None:
        return table, []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    which = joint if joint is not None else 'all joints'
    joints = [joint] if joint is not None else None
    tag = slug(joint) if joint is not None else 'all'
    figs = [
        (
            f'compare_tracking_error_{tag}.png',
            'error',
            f'{which}: tracking error e = θd − θ per run',
            'Tracking error per run',
            f'Tracking error e = θd − θ [rad] of {which}, one line per run (cf. paper Fig. 6).',
        ),
        (
            f'compare_voltage_{tag}.png',
            'voltage',
            f'{which}: motor voltage per run',
            'Motor voltage per run',
            f'Motor voltage v [V] of {which}, one line per run; dashed: ±u_max. A run whose '
            "voltage chatters (chattering index above claim (d)'s 1 jump > 2 V per s) is drawn "
            "underneath as its moving mean, the voltage its motor's inductance averages, with "
            'the band it switches within shaded; its legend entry names the index and the '
            'window. The runs that do not chatter are drawn as recorded, on top.',
        ),
    ]
    written: list[Path] = []
    entries = []
    for name, quantity, title, alt, caption in figs:
        written.append(
            save_figure(fig_overlay(runs, labels, joints, quantity, title), out_dir / name)
        )
        entries.append((name, (alt, caption)))
    runs_md = '\n'.join(f'- {lab}: `{r.path}`' for lab, r in zip(labels, runs))
    md = (
        f'# Comparison of {len(runs)} runs ({which})\n\n{runs_md}\n\n## Metrics\n\n'
        f'{table}\n\n## Figures\n\n{figure_markdown(entries)}'
    )
    (out_dir / 'compare.md').write_text(md, encoding='utf-8')
    (out_dir / 'compare.html').write_text(markdown_page('fjr compare', md), encoding='utf-8')
    return table, [out_dir / 'compare.md', out_dir / 'compare.html', *written]


def compare(dirs: list[Path], joint: str | None, out_dir: Path | None) -> str:
    """Overlay several runs and return their metrics side by side as a Markdown table.

    See :func:`compare_report` (which also returns the paths it wrote).
    """
    return compare_report(dirs, joint, out_dir)[0]
