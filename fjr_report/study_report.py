"""``fjr report DIR`` of a study (``fjr sweep``): summary tables and figures from results.csv.

Figures (per metric, the worst joint of each run):

- two or more grid parameters: a heatmap over the first two (y: the first, x: the second),
  one panel per value of a third; a cell holds the worst value over any further grid
  parameters and the samples;
- one grid parameter: the metric over it, one line per joint (median and range of the
  samples when there are samples);
- Monte-Carlo samples: a histogram per metric, with the paper's gains' run marked if known.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fjr_report.md import md_cell
from fjr_study.sweep import RESULTS_FILE, STUDY_FILE, read_results

#: Metrics drawn by default: (key in SPEC §5 metrics, label, log colour scale).
STUDY_METRICS: tuple[tuple[str, str, bool], ...] = (
    ('max_abs_error_rad', 'max |e| [rad]', True),
    ('rms_error_rad', 'RMS e [rad]', True),
    ('chattering_steps_per_s', 'chatter [jumps > 2 V per s]', False),
    ('saturated_fraction', 'saturated fraction of steps', False),
)


def is_study(path: Path) -> bool:
    """Whether ``path`` is a study directory of ``fjr sweep``."""
    return (Path(path) / STUDY_FILE).is_file() and (Path(path) / RESULTS_FILE).is_file()


def load_study(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The study definition and its rows."""
    path = Path(path)
    return json.loads((path / STUDY_FILE).read_text()), read_results(path / RESULTS_FILE)


def joints_of(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Joint names present in the metric columns (``<joint>.max_abs_error_rad``)."""
    keys = {k for r in rows for k in r}
    return sorted(k.split('.', 1)[0] for k in keys if k.endswith('.max_abs_error_rad'))


def worst(row: dict[str, Any], metric: str, joints: Sequence[str]) -> float:
    """The metric's largest value over the joints of one row (nan for a failed run)."""
    vals = [row.get(f'{j}.{metric}') for j in joints]
    vals = [float(v) for v in vals if isinstance(v, float)]
    return max(vals) if vals else math.nan


def _fmt(v: Any) -> str:
    return f'{v:.4g}' if isinstance(v, float) else str(v)


def study_text(path: Path, max_rows: int = 40) -> str:
    """Markdown: the study, then one line per run (or the best and worst runs)."""
    study, rows = load_study(path)
    joints = joints_of(rows)
    grid = [n for n, _ in study['vary']]
    sampled = [s[0] for s in study['sample']]
    varied = grid + sampled
    ok = [r for r in rows if r.get('status') == 'ok']
    failed = [r for r in rows if r.get('status') != 'ok']
    lines = [f'## Study of {study["scenario"]} ({len(rows)} runs, {len(failed)} failed)', '']
    for n, values in study['vary']:
        lines.append(f'- grid: `{n}` = {", ".join(map(str, values))}')
    for name, kind, a, b in study['sample']:
        lines.append(
            f'- sampled: `{name}` ~ {kind}({a:g}, {b:g}), {study["samples"]} draws, '
            f'seed {study["seed"]}'
        )
    if study.get('sets'):
        lines.append('- fixed: ' + ', '.join(f'`{s}`' for s in study['sets']))
    dur = study.get('duration_s')
    lines.append(f'- duration: {dur:g} s' if dur else "- duration: the scenario's")
    lines.append('')
    cols = [m for m, _, _ in STUDY_METRICS]
    head = (
        '| run | '
        + ' | '.join(map(md_cell, varied))
        + ' | '
        + ' | '.join(md_cell(f'worst {lab}') for _, lab, _ in STUDY_METRICS)
        + ' | status |'
    )
    sep = '|' + '---|' * (len(varied) + len(cols) + 2)

    def line(r: dict[str, Any]) -> str:
        return (
            f'| {r["run_id"]} | '
            + ' | '.join(_fmt(r.get(v)) for v in varied)
            + ' | '
            + ' | '.join(_fmt(worst(r, m, joints)) for m in cols)
            + ' | '
            + md_cell(r['status'] if r['status'] == 'ok' else f'error: {r["error"]}')
            + ' |'
        )

    if len(rows) <= max_rows:
        lines += [head, sep, *(line(r) for r in rows)]
    else:
        ranked = sorted(ok, key=lambda r: worst(r, 'max_abs_error_rad', joints))
        k = max_rows // 4
        lines += [
            '### Best runs (smallest worst-joint max |e|)',
            '',
            head,
            sep,
            *(line(r) for r in ranked[:k]),
            '',
            '### Worst runs',
            '',
            head,
            sep,
            *(line(r) for r in ranked[-k:]),
        ]
        if failed:
            lines += ['', '### Failed runs', '', head, sep, *(line(r) for r in failed[:k])]
        lines += [
            '',
            '### Distribution over the runs',
            '',
            '| metric | min | median | max |',
            '|---|---|---|---|',
        ]
        for m, lab, _ in STUDY_METRICS:
            v = np.array([worst(r, m, joints) for r in ok])
            v = v[np.isfinite(v)]
            if v.size:
                lines.append(
                    f'| {md_cell(f"worst {lab}")} | {v.min():.4g} | '
                    f'{np.median(v):.4g} | {v.max():.4g} |'
                )
    return '\n'.join(lines) + '\n'


def _values(rows: Sequence[dict[str, Any]], name: str) -> list[Any]:
    seen: list[Any] = []
    for r in rows:
        if r.get(name) not in seen:
            seen.append(r.get(name))
    return seen


def _sortable(values: list[Any]) -> list[Any]:
    try:
        return sorted(values)
    except TypeError:
        return values


def _cells(
    rows: Sequence[dict[str, Any]],
    x: str,
    y: str,
    xs: list[Any],
    ys: list[Any],
    metric: str,
    joints: Sequence[str],
) -> tuple[np.ndarray, np.ndarray]:
    """Worst value per (y, x) cell, and where every run of a cell failed."""
    grid = np.full((len(ys), len(xs)), np.nan)
    bad = np.zeros_like(grid, dtype=bool)
    good = np.zeros_like(grid, dtype=bool)
    for r in rows:
        i, j = ys.index(r.get(y)), xs.index(r.get(x))
        v = worst(r, metric, joints)
        if r.get('status') != 'ok' or not math.isfinite(v):
            bad[i, j] = True
            continue
        good[i, j] = True
        grid[i, j] = v if math.isnan(grid[i, j]) else max(grid[i, j], v)
    return grid, bad & ~good


def fig_heatmap(
    rows: Sequence[dict[str, Any]],
    x: str,
    y: str,
    metric: str,
    label: str,
    log: bool,
    joints: Sequence[str],
    title: str,
    facet: str | None = None,
) -> Any:
    """Heatmap of the worst-joint ``metric`` over grid parameters x and y.

    With ``facet``, one panel per value of that parameter, on one colour scale.
    """
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.figure import Figure

    xs, ys = _sortable(_values(rows, x)), _sortable(_values(rows, y))
    panels = _sortable(_values(rows, facet)) if facet else [None]
    cells = [
        _cells(
            [r for r in rows if facet is None or r.get(facet) == f], x, y, xs, ys, metric, joints
        )
        for f in panels
    ]
    finite = np.concatenate([g[np.isfinite(g)] for g, _ in cells])
    if log and finite.size and finite.min() > 0:
        norm: Any = LogNorm(vmin=finite.min(), vmax=max(finite.max(), finite.min() * 1.001))
    else:
        norm = Normalize(
            vmin=finite.min() if finite.size else 0.0, vmax=finite.max() if finite.size else 1.0
        )
    width = 1.2 + (0.75 * len(xs) + 0.6) * len(panels)
    fig = Figure(figsize=(max(4.5, width), 1.6 + 0.5 * len(ys)), layout='constrained')
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    im = None
    for ax, f, (grid, failed) in zip(axes, panels, cells):
        im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis', norm=norm)
        if failed.any():
            ax.imshow(
                np.where(failed, 1.0, np.nan),
                origin='lower',
                aspect='auto',
                cmap='Reds',
                vmin=0,
                vmax=1.2,
            )
        for i in range(len(ys)):
            for j in range(len(xs)):
                if failed[i, j]:
                    ax.text(j, i, 'failed', ha='center', va='center', fontsize=6, color='white')
                elif math.isfinite(grid[i, j]):
                    v = grid[i, j]
                    ax.text(
                        j,
                        i,
                        f'{v:.0f}' if v >= 10 else f'{v:.2g}',
                        ha='center',
                        va='center',
                        fontsize=6,
                        bbox=dict(boxstyle='round,pad=0.1', fc='white', alpha=0.6, lw=0),
                    )
        ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=45, ha='right', fontsize=7)
        ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys], fontsize=7)
        ax.set_xlabel(x, fontsize=8)
        if f is not None:
            ax.set_title(f'{facet} = {_fmt(f)}', fontsize=8)
    axes[0].set_ylabel(y, fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.colorbar(im, ax=list(axes), label=f'worst joint {label}')
    return fig


def fig_lines(
    rows: Sequence[dict[str, Any]],
    x: str,
    metric: str,
    label: str,
    log: bool,
    joints: Sequence[str],
) -> Any:
    """The metric over one grid parameter, per joint (median and range over samples)."""
    from matplotlib.figure import Figure

    xs = _sortable(_values(rows, x))
    fig = Figure(figsize=(7.0, 3.6), layout='constrained')
    ax = fig.add_subplot()
    numeric = all(isinstance(v, float) for v in xs)
    pos = xs if numeric else list(range(len(xs)))
    for jn in joints:
        med, lo, hi = [], [], []
        for v in xs:
            vals = np.array(
                [
                    float(r[f'{jn}.{metric}'])
                    for r in rows
                    if r.get(x) == v
                    and r.get('status') == 'ok'
                    and isinstance(r.get(f'{jn}.{metric}'), float)
                ]
            )
            vals = vals[np.isfinite(vals)]
            med.append(np.median(vals) if vals.size else np.nan)
            lo.append(vals.min() if vals.size else np.nan)
            hi.append(vals.max() if vals.size else np.nan)
        (line,) = ax.plot(pos, med, marker='o', label=jn)
        if any(a != b for a, b in zip(lo, hi) if math.isfinite(a)):
            ax.fill_between(pos, lo, hi, color=line.get_color(), alpha=0.2)
    if numeric and min(xs) > 0 and max(xs) / min(xs) > 20:
        ax.set_xscale('log')
    if not numeric:
        ax.set_xticks(pos, [_fmt(v) for v in xs])
    if log:
        ax.set_yscale('log')
    ax.set_xlabel(x)
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def fig_histogram(
    rows: Sequence[dict[str, Any]], metric: str, label: str, joints: Sequence[str]
) -> Any:
    """Histogram of the metric over the Monte-Carlo runs, per joint."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 3.4), layout='constrained')
    ax = fig.add_subplot()
    for jn in joints:
        vals = np.array(
            [
                float(r[f'{jn}.{metric}'])
                for r in rows
                if r.get('status') == 'ok' and isinstance(r.get(f'{jn}.{metric}'), float)
            ]
        )
        vals = vals[np.isfinite(vals)]
        if vals.size:
            ax.hist(
                vals,
                bins=min(30, max(5, vals.size // 4)),
                histtype='step',
                lw=1.5,
                label=f'{jn} (median {np.median(vals):.3g})',
            )
    ax.set_xlabel(label)
    ax.set_ylabel('runs')
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(
            0.5,
            0.5,
            'no finite values (e.g. a run too short for this metric)',
            transform=ax.transAxes,
            ha='center',
            va='center',
        )
    ax.grid(True, alpha=0.3)
    return fig


def write_study_report(path: Path, out_dir: Path, metrics: Sequence[str] | None = None) -> Path:
    """``report.md``, the figures and ``index.html`` of a study into ``out_dir``."""
    from fjr_report.figures import save_figure
    from fjr_report.report_page import figure_markdown, markdown_page

    study, rows = load_study(path)
    joints = joints_of(rows)
    grid = [n for n, values in study['vary'] if len(values) > 1]
    chosen = [m for m in STUDY_METRICS if metrics is None or m[0] in metrics]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = [study_text(path).rstrip('\n'), '', '## Figures', '']
    figs: list[tuple[str, tuple[str, str]]] = []
    for metric, label, log in chosen:
        if len(grid) >= 2:
            x, y = grid[1], grid[0]
            facet = grid[2] if len(grid) >= 3 else None
            others = grid[3:] + (['the samples'] if study['sample'] else [])
            note = f'; each cell the worst over {", ".join(others)}' if others else ''
            note += f'; one panel per {facet}' if facet else ''
            fig = fig_heatmap(
                rows,
                x,
                y,
                metric,
                label,
                log,
                joints,
                f'{study["scenario"]}: worst-joint {label}',
                facet,
            )
            name = f'heatmap_{metric}.png'
            figs.append(
                (
                    name,
                    (
                        f'{label} over {y} × {x}',
                        f'Worst joint {label} over {y} × {x}{note}; red: the run '
                        'failed (diverged).',
                    ),
                )
            )
        elif len(grid) == 1:
            fig = fig_lines(rows, grid[0], metric, label, log, joints)
            name = f'lines_{metric}.png'
            band = ' (line: median, band: range over the samples)' if study['sample'] else ''
            figs.append(
                (name, (f'{label} over {grid[0]}', f'{label} per joint over {grid[0]}{band}.'))
            )
        else:
            fig = fig_histogram(rows, metric, label, joints)
            name = f'histogram_{metric}.png'
            figs.append(
                (
                    name,
                    (
                        f'{label}, distribution',
                        f'{label} per joint over the {len(rows)} Monte-Carlo runs.',
                    ),
                )
            )
        save_figure(fig, out_dir / name)
        if len(grid) >= 1 and study['sample']:
            hist = fig_histogram(rows, metric, label, joints)
            hname = f'histogram_{metric}.png'
            save_figure(hist, out_dir / hname)
            figs.append(
                (
                    hname,
                    (f'{label}, distribution', f'{label} per joint over all {len(rows)} runs.'),
                )
            )
    md.append(figure_markdown(figs))
    text = '\n'.join(md) + '\n'
    (out_dir / 'report.md').write_text(text)
    index = out_dir / 'index.html'
    index.write_text(markdown_page(f'fjr study: {study["scenario"]}', text))
    return index
