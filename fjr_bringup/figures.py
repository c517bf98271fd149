"""Figures of recorded runs (the paper's Figs. 3–6 and 10) and the HTML/Markdown report.

Everything is drawn with matplotlib's Agg backend (set explicitly, no display needed) on
:class:`matplotlib.figure.Figure` objects, so nothing depends on pyplot's global state.

Per run (:func:`run_figures`):

=====================  ============================================================
file stem suffix       content
=====================  ============================================================
``tracking_error``     joint tracking errors e = θd − θ [rad] (paper Fig. 3)
``voltage``            motor voltages v [V] with ±u_max dashed (paper Fig. 4)
``joint_torque``       transmitted joint torques K (r θm − θ) [N m] (paper Fig. 5)
``current``            armature currents Ia [A]
``vd_hat``             lumped-uncertainty estimate v̂d [V] (paper Fig. 10)
``tracking``           desired θd and actual θ joint angles [rad]
``timing``             node-graph runs only, when ``/diagnostics`` carries timing values:
                       step latencies over time, their histogram, real-time factor
=====================  ============================================================

Files are named ``<run-label-slug>_<suffix>.png``; labels are made unique across the runs of
one report (:func:`run_labels`). Several runs additionally get an overlay of their tracking
errors (``overlay_tracking_error.png``, cf. paper Fig. 6).

Long series are decimated for plotting only, when a line has more than
:data:`MAX_PLOT_POINTS` points: the series is cut into equal buckets of consecutive samples and
each bucket is replaced by its minimum and its maximum (in time order) — a min/max envelope,
so peaks such as the maximum error or a saturated voltage stay visible (a stride would drop
them). Metrics are never computed from decimated data.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fjr_bringup.animation import write_arm_gif
from fjr_bringup.bag_read import Run, read_run
from fjr_bringup.metrics import tracking_error
from fjr_bringup.report import find_bags, label

#: Resolution of every PNG [dots per inch].
DPI = 110
#: A plotted line with more points than this is decimated to a min/max envelope.
MAX_PLOT_POINTS = 20_000
#: Figure width [in]; height grows with the number of joints.
FIG_WIDTH_IN = 9.0
#: Height of one joint's subplot [in], and the extra height for title and axis label [in].
SUBPLOT_HEIGHT_IN = 1.55
FIG_EXTRA_HEIGHT_IN = 1.0
#: Latency axes become logarithmic when max/min of the plotted latencies exceeds this.
LOG_SPAN = 20.0
#: Line styles cycled through (with the colour cycle) when several runs share one axes.
LINE_STYLES: tuple[str, ...] = ('-', '--', '-.', ':')


@dataclass(frozen=True)
class FigureSpec:
    """One figure of a report.

    Attributes
    ----------
    key : str
        File stem suffix (``tracking_error`` …).
    title : str
        Short title (used as image alt text).
    caption : str
        Caption shown under the image in ``report.md`` and ``index.html``.
    figure : Figure
        The matplotlib figure (Agg canvas attached).
    """

    key: str
    title: str
    caption: str
    figure: Figure


# --------------------------------------------------------------------------- decimation


def envelope(t: np.ndarray, y: np.ndarray,
             max_points: int = MAX_PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Min/max-envelope decimation of one series, for plotting only.

    Parameters
    ----------
    t, y : ndarray, shape (N,)
        Abscissa and values.
    max_points : int, optional
        Series with at most this many points are returned unchanged.

    Returns
    -------
    t, y : ndarray
        At most about ``max_points`` points: per bucket of consecutive samples the sample with
        the minimum and the one with the maximum value, in time order, plus the first and last
        sample. NaN samples are never chosen unless a whole bucket is NaN.
    """
    t = np.asarray(t)
    y = np.asarray(y, dtype=float)
    n = y.size
    if n <= max_points or max_points < 4:
        return t, y
    n_buckets = max(1, (max_points - 2) // 2)
    size = math.ceil(n / n_buckets)
    pad = (-n) % size
    lo = np.concatenate([np.where(np.isnan(y), np.inf, y), np.full(pad, np.inf)])
    hi = np.concatenate([np.where(np.isnan(y), -np.inf, y), np.full(pad, -np.inf)])
    offs = np.arange(0, n + pad, size)
    i_min = offs + np.argmin(lo.reshape(-1, size), axis=1)
    i_max = offs + np.argmax(hi.reshape(-1, size), axis=1)
    idx = np.unique(np.concatenate([[0, n - 1], np.minimum(i_min, n - 1),
                                    np.minimum(i_max, n - 1)]))
    return t[idx], y[idx]


def _plot(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    """``ax.plot`` of one series after :func:`envelope` decimation."""
    tt, yy = envelope(t, y)
    ax.plot(tt, yy, **kw)


# --------------------------------------------------------------------------- labels


def slug(text: str) -> str:
    """A file-name-safe form of a run label (``'sim2 ε=0.01s'`` -> ``'sim2_eps_0.01s'``)."""
    s = text.replace('ε', 'eps').replace('β', 'beta')
    s = re.sub(r'[^A-Za-z0-9.+-]+', '_', s).strip('_.')
    return s or 'run'


def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:g}'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_fmt_value(x) for x in v) + ']'
    return str(v)


def _param_differences(infos: Sequence[dict[str, Any]], limit: int = 3) -> list[str]:
    """Per run, a short description of the parameters in which the runs differ."""
    flat: list[dict[str, dict[str, Any]]] = []  # per run: {param: {node: value}}
    for info in infos:
        per: dict[str, dict[str, Any]] = {}
        for node, params in (info.get('params') or {}).items():
            if isinstance(params, dict):
                for key, val in params.items():
                    per.setdefault(key, {})[node] = val
        flat.append(per)
    keys = sorted({k for per in flat for k in per})
    differing = [k for k in keys
                 if len({repr(sorted(per.get(k, {}).items())) for per in flat}) > 1]
    out = []
    for per in flat:
        parts = []
        for key in differing:
            nodes = per.get(key, {})
            values = {repr(v) for v in nodes.values()}
            if not nodes:
                parts.append(f'{key}=–')
            elif len(values) == 1:
                parts.append(f'{key}={_fmt_value(next(iter(nodes.values())))}')
            else:
                parts.extend(f'{node}:{key}={_fmt_value(v)}' for node, v in sorted(nodes.items()))
        if len(parts) > limit:
            parts = parts[:limit] + ['…']
        out.append(' '.join(parts))
    return out


def _run_dir_name(run: Run) -> str:
    path = Path(run.path)
    return path.parent.name if path.name == 'bag' else path.name


def run_labels(runs: Sequence[Run], metrics: Sequence[dict[str, Any]] | None = None
               ) -> list[str]:
    """Unique, human-readable labels of several runs.

    The base label is :func:`fjr_bringup.report.label` (scenario, plus ε when not 1 ms, or
    always when runs of the same scenario differ in ε).
    Runs sharing a base label get the parameters in which they differ appended
    (``'sim1 kp=600'``); if that does not tell them apart, their directory name, then a
    counter.

    Parameters
    ----------
    runs : sequence of Run
    metrics : sequence of dict, optional
        Their :func:`~fjr_bringup.metrics.run_metrics` (only scenario and ε are used); taken
        from ``run.info`` when omitted.
    """
    if metrics is None:
        metrics = [{'scenario': r.info.get('scenario'),
                    'control_period_s': r.info.get('control_period_s')} for r in runs]
    labels = [label(m) for m in metrics]
    periods = [m.get('control_period_s') for m in metrics]
    scenarios = [m.get('scenario') for m in metrics]
    for i, (lab, eps) in enumerate(zip(labels, periods)):
        swept = {p for p, sc in zip(periods, scenarios) if sc == scenarios[i]}
        if len(swept) > 1 and 'ε=' not in lab and isinstance(eps, (int, float)):
            labels[i] = f'{lab} ε={eps:g}s'  # an ε sweep: name ε in every label, also 1 ms
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        groups.setdefault(lab, []).append(i)
    for lab, idx in groups.items():
        if len(idx) < 2:
            continue
        diffs = _param_differences([runs[i].info for i in idx])
        for i, d in zip(idx, diffs):
            if d:
                labels[i] = f'{lab} {d}'
    dup = [labels.count(lab) > 1 for lab in labels]
    labels = [f'{lab} ({_run_dir_name(r)})' if d else lab
              for lab, r, d in zip(labels, runs, dup)]
    dup = [labels.count(lab) > 1 for lab in labels]
    seen: dict[str, int] = {}
    for i, lab in enumerate(labels):
        if dup[i]:
            seen[lab] = seen.get(lab, 0) + 1
            labels[i] = f'{lab} #{seen[lab]}'
    return labels


# --------------------------------------------------------------------------- figure helpers


def _new_figure(n_rows: int, height_per_row: float = SUBPLOT_HEIGHT_IN,
                sharex: bool = True) -> tuple[Figure, list[Any]]:
    """A figure with ``n_rows`` stacked subplots (constrained layout, Agg canvas)."""
    n_rows = max(1, n_rows)
    fig = Figure(figsize=(FIG_WIDTH_IN, FIG_EXTRA_HEIGHT_IN + height_per_row * n_rows),
                 dpi=DPI, layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def _finish(fig: Figure, axes: Sequence[Any], title: str, xlabel: str = 't [s]',
            legend_on: Sequence[Any] | None = None) -> None:
    """Grid, legends right of the axes (of ``legend_on``, default all), x label, title."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if handles and (legend_on is None or ax in legend_on):
            ax.legend(loc='center left', bbox_to_anchor=(1.01, 0.5), fontsize='small',
                      frameon=False)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(title)


def _joint_series_figure(run: Run, run_label: str, t: np.ndarray, y: np.ndarray,
                         ylabel: str, title: str,
                         decorate: Callable[[Any, int, str], None] | None = None) -> Figure:
    """One subplot per joint of ``y`` (N, n) over ``t`` (N,), legend = joint name."""
    names = run.joint_names
    fig, axes = _new_figure(len(names))
    for j, (ax, name) in enumerate(zip(axes, names)):
        if y.size:
            _plot(ax, t, y[:, j], color=f'C{j % 10}', lw=1.0, label=name)
        ax.set_ylabel(ylabel)
        if decorate is not None:
            decorate(ax, j, name)
    _finish(fig, axes, f'{run_label}: {title}')
    return fig


# --------------------------------------------------------------------------- per-run figures


def fig_tracking_error(run: Run, run_label: str) -> Figure:
    """Joint tracking errors e = θd − θ [rad], one subplot per joint (paper Fig. 3)."""
    t, e = tracking_error(run)
    return _joint_series_figure(run, run_label, t, e, r'$e$ [rad]',
                                r'joint tracking error $e = \theta_d - \theta$')


def fig_voltage(run: Run, run_label: str) -> Figure:
    """Motor voltages [V] with ±u_max as dashed lines (paper Fig. 4)."""
    u_max = run.info.get('u_max_v', {})

    def bounds(ax: Any, j: int, name: str) -> None:
        if name in u_max:
            u = float(u_max[name])
            ax.axhline(u, color='0.35', ls='--', lw=0.9, label=rf'$\pm u_{{max}}$ = {u:g} V')
            ax.axhline(-u, color='0.35', ls='--', lw=0.9)
            ax.set_ylim(-1.15 * u, 1.15 * u)

    return _joint_series_figure(run, run_label, run.t_cmd, run.voltage, r'$v$ [V]',
                                'motor voltage', bounds)


def fig_joint_torque(run: Run, run_label: str) -> Figure:
    """Transmitted joint torques K (r θm − θ) [N m] (paper Fig. 5)."""
    return _joint_series_figure(run, run_label, run.t, run.joint_torque, r'$\tau$ [N m]',
                                r'joint torque $K\,(r\,\theta_m - \theta)$')


def fig_current(run: Run, run_label: str) -> Figure:
    """Armature currents Ia [A]."""
    return _joint_series_figure(run, run_label, run.t, run.current, r'$I_a$ [A]',
                                'motor current')


def fig_vd_hat(run: Run, run_label: str) -> Figure | None:
    """Lumped-uncertainty estimate v̂d [V] (paper Fig. 10); None without controller state."""
    cs = run.controller_state
    if 'vd_hat' not in cs or 't' not in cs or not cs['t'].size:
        return None
    return _joint_series_figure(run, run_label, cs['t'], cs['vd_hat'], r'$\hat{v}_d$ [V]',
                                r'lumped-uncertainty estimate $\hat{v}_d$')


def fig_tracking(run: Run, run_label: str) -> Figure:
    """Desired θd (dashed) and actual θ joint angles [rad]."""
    names = run.joint_names
    fig, axes = _new_figure(len(names))
    for j, (ax, name) in enumerate(zip(axes, names)):
        if run.theta_d.size:
            _plot(ax, run.t_ref, run.theta_d[:, j], color='k', ls='--', lw=1.0,
                  label=rf'{name} $\theta_d$')
        _plot(ax, run.t, run.theta[:, j], color=f'C{j % 10}', lw=1.0,
              label=rf'{name} $\theta$')
        ax.set_ylabel(r'$\theta$ [rad]')
    _finish(fig, axes, f'{run_label}: desired and actual joint angles')
    return fig


def _to_float(text: Any) -> float | None:
    try:
        v = float(str(text).strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _latency_scale_ms(key: str) -> float:
    """Factor turning a latency value into milliseconds, from the key's unit suffix."""
    k = key.lower()
    if k.endswith('_us'):
        return 1e-3
    if k.endswith('_ns'):
        return 1e-6
    if k.endswith('_s') and not k.endswith('_ms'):
        return 1e3
    return 1.0


def _is_latency_key(key: str) -> bool:
    k = key.lower()
    return 'latency' in k or 'jitter' in k or 'round_trip' in k


def _is_rtf_key(key: str) -> bool:
    k = key.lower()
    return 'real_time_factor' in k or 'realtime_factor' in k or k == 'rtf' \
        or k.startswith('rtf_') or k.endswith('_rtf')


def timing_series(run: Run) -> tuple[dict[str, list[tuple[float, float]]],
                                     dict[str, list[tuple[float, float]]]]:
    """Numeric timing values of ``/diagnostics``.

    Returns
    -------
    latency : dict
        ``key -> [(t [s], value [ms]), ...]`` for every key containing ``latency``,
        ``jitter`` or ``round_trip`` (units from the suffix ``_ms``, ``_us``, ``_ns``, ``_s``;
        ms if none).
    rtf : dict
        ``key -> [(t, value), ...]`` for real-time-factor keys.
    """
    latency: dict[str, list[tuple[float, float]]] = {}
    rtf: dict[str, list[tuple[float, float]]] = {}
    for entry in run.diagnostics:
        t = float(entry.get('t', float('nan')))
        for key, raw in (entry.get('values') or {}).items():
            key = str(key)
            v = _to_float(raw)
            if v is None:
                continue
            if _is_latency_key(key):
                latency.setdefault(key, []).append((t, v * _latency_scale_ms(key)))
            elif _is_rtf_key(key):
                rtf.setdefault(key, []).append((t, v))
    return latency, rtf


def fig_timing(run: Run, run_label: str) -> Figure | None:
    """Step latencies (over time and histogram) and real-time factor of a node-graph run.

    One marker per diagnostics report and key; latency axes are logarithmic when the values
    span more than :data:`LOG_SPAN`. Returns None for offline runs and when ``/diagnostics``
    holds no numeric timing value.
    """
    if run.info.get('mode') == 'offline':
        return None
    latency, rtf = timing_series(run)
    if not latency and not rtf:
        return None
    n_rows = (2 if latency else 0) + (1 if rtf else 0)
    fig, axes = _new_figure(n_rows, height_per_row=2.2, sharex=False)
    row = 0
    if latency:
        ax_t, ax_h = axes[0], axes[1]
        row = 2
        all_vals = np.concatenate([np.array([v for _, v in s]) for s in latency.values()])
        lo, hi = float(np.min(all_vals)), float(np.max(all_vals))
        log = lo > 0 and hi / lo > LOG_SPAN  # outliers would squash the bulk to one bin
        bins = (np.geomspace(lo, hi, 61) if log
                else np.linspace(lo, hi if hi > lo else lo + 1e-3, 61))
        if log:
            ax_t.set_yscale('log')
            ax_h.set_xscale('log')
        for i, (key, series) in enumerate(sorted(latency.items())):
            arr = np.array(series)
            style = {'color': f'C{i % 10}', 'label': key}
            ax_t.plot(arr[:, 0], arr[:, 1], marker='.', ms=4, ls='none', **style)
            ax_h.hist(arr[:, 1], bins=bins, histtype='step', lw=1.2, **style)
        ax_t.set_xlabel('t [s]')
        ax_t.set_ylabel('latency [ms]')
        ax_h.set_xlabel('latency [ms]')
        ax_h.set_ylabel('count')
    if rtf:
        ax_r = axes[row]
        for i, (key, series) in enumerate(sorted(rtf.items())):
            arr = np.array(series)
            ax_r.plot(arr[:, 0], arr[:, 1], marker='.', ms=4, ls='none', color=f'C{i % 10}',
                      label=key)
        ax_r.axhline(1.0, color='0.35', ls='--', lw=0.9, label='real time')
        ax_r.set_xlabel('t [s]')
        ax_r.set_ylabel('real-time factor [–]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc='center left', bbox_to_anchor=(1.01, 0.5), fontsize='small',
                      frameon=False)
    fig.suptitle(f'{run_label}: step timing ({run.info.get("mode", "?")} mode, /diagnostics)')
    return fig


def run_figures(run: Run, run_label: str) -> list[FigureSpec]:
    """Every figure of one run, in report order (absent data skip their figure)."""
    eps = run.info.get('control_period_s')
    eps_txt = f', ε = {eps:g} s' if isinstance(eps, (int, float)) else ''
    specs: list[tuple[str, str, str, Callable[[Run, str], Figure | None]]] = [
        ('tracking_error', 'Joint tracking error',
         f'{run_label}: joint tracking errors e = θd − θ [rad]{eps_txt} (paper Fig. 3).',
         fig_tracking_error),
        ('voltage', 'Motor voltages',
         f'{run_label}: motor voltages v [V]; dashed: ±u_max (paper Fig. 4).', fig_voltage),
        ('joint_torque', 'Joint torques',
         f'{run_label}: transmitted joint torques K (r θm − θ) [N m] (paper Fig. 5).',
         fig_joint_torque),
        ('current', 'Motor currents', f'{run_label}: armature currents Ia [A].', fig_current),
        ('vd_hat', 'Lumped-uncertainty estimate',
         (f'{run_label}: lumped-uncertainty estimate v̂d = v(t−ε) − R̂ Ia − k̂b θ̇m [V] '
          '(paper Fig. 10).'), fig_vd_hat),
        ('tracking', 'Desired and actual joint angles',
         f'{run_label}: desired θd (dashed) and actual θ joint angles [rad].', fig_tracking),
        ('timing', 'Step timing',
         (f'{run_label}: control-step latencies from /diagnostics over time and as a '
          'histogram, and the real-time factor (node graph).'), fig_timing),
    ]
    out = []
    for key, title, caption, make in specs:
        fig = make(run, run_label)
        if fig is not None:
            out.append(FigureSpec(key, title, caption, fig))
    return out


# --------------------------------------------------------------------------- overlays


def fig_overlay(runs: Sequence[Run], labels: Sequence[str], joints: Sequence[str] | None,
                quantity: str = 'error', title: str | None = None) -> Figure:
    """One subplot per joint, one line per run (paper Fig. 6 for the ε sweep).

    Parameters
    ----------
    runs, labels : sequences of equal length
        The runs and their (unique) labels, used as legend entries.
    joints : sequence of str or None
        Joints to show (None: the first run's joints).
    quantity : {'error', 'voltage'}
        Tracking error e = θd − θ [rad] or motor voltage v [V].
    title : str, optional
    """
    joints = list(joints) if joints is not None else list(runs[0].joint_names)
    fig, axes = _new_figure(len(joints), height_per_row=max(SUBPLOT_HEIGHT_IN,
                                                            3.2 / len(joints)))
    for i, (run, lab) in enumerate(zip(runs, labels)):
        if quantity == 'error':
            t, y = tracking_error(run)
        elif quantity == 'voltage':
            t, y = run.t_cmd, run.voltage
        else:
            raise ValueError(f'unknown quantity {quantity!r}')
        style = {'color': f'C{i % 10}', 'ls': LINE_STYLES[i % len(LINE_STYLES)],
                 'lw': 1.1, 'label': lab}
        for ax, name in zip(axes, joints):
            if name in run.joint_names and y.size:
                _plot(ax, t, y[:, run.joint_names.index(name)], **style)
    unit = r'$e$ [rad]' if quantity == 'error' else r'$v$ [V]'
    for ax, name in zip(axes, joints):
        ax.set_ylabel(f'{name}\n{unit}')
    what = 'joint tracking error' if quantity == 'error' else 'motor voltage'
    _finish(fig, axes, title or f'{what} per run', legend_on=axes[:1])  # same lines below
    return fig


def save_figure(fig: Figure, path: Path) -> Path:
    """Write a figure as PNG at :data:`DPI` and release it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format='png')
    fig.clear()
    return path


# --------------------------------------------------------------------------- markdown -> HTML

_SEP_CELL = re.compile(r'^\s*:?-{3,}:?\s*$')
_IMAGE = re.compile(r'^!\[([^\]]*)\]\(([^)\s]+)\)$')


def split_table_row(line: str, n_cols: int | None = None) -> list[str]:
    r"""Cells of one Markdown table row.

    A cell boundary is a ``|`` with white space on both sides (or at the line ends); a ``|``
    touching text (``max|e|``) or escaped (``\\|``) belongs to the cell. When that does not
    give ``n_cols`` cells but a plain split on every ``|`` does, the plain split wins.
    """
    s = line.strip()
    s = s.removeprefix('|')
    s = s[:-1] if s.endswith('|') and not s.endswith('\\|') else s
    s = s.replace('\\|', '\x00')
    cells = [c.strip().replace('\x00', '|') for c in re.split(r'(?<=\s)\|(?=\s)', f' {s} ')]
    if n_cols is not None and len(cells) != n_cols:
        plain = [c.strip().replace('\x00', '|') for c in s.split('|')]
        if len(plain) == n_cols:
            return plain
        if len(cells) > n_cols:
            cells = cells[:n_cols - 1] + [' | '.join(cells[n_cols - 1:])]
        cells += [''] * (n_cols - len(cells))
    return cells


def _inline(text: str) -> str:
    """Escape HTML, then render ``**bold**``, ``*em*`` and ```code```."""
    out = html.escape(text, quote=False)
    out = re.sub(r'`([^`]+)`', r'<code>\1</code>', out)
    out = re.sub(r'\*\*(.+?)\*\*', r'<strong>\1</strong>', out)
    out = re.sub(r'(?<![\w*])\*(?!\s)([^*]+?)\*(?![\w*])', r'<em>\1</em>', out)
    return out


def _is_table_start(lines: list[str], i: int) -> bool:
    if i + 1 >= len(lines) or not lines[i].lstrip().startswith('|'):
        return False
    sep = lines[i + 1].strip()
    if not sep.startswith('|'):
        return False
    return all(_SEP_CELL.match(c) for c in sep.strip('|').split('|'))


def _num_class(cell: str) -> str:
    return ' class="num"' if _to_float(cell.replace('%', '')) is not None else ''


def markdown_to_html(md: str) -> str:
    """HTML body of the Markdown subset the reports use.

    Handles ATX headings, pipe tables, images on their own line (``![alt](src)``),
    paragraphs, ``- `` lists and the inline ``**bold**``, ``*em*`` and ```code```.
    """
    lines = md.splitlines()
    out: list[str] = []
    para: list[str] = []

    def flush() -> None:
        if para:
            out.append('<p>' + _inline(' '.join(para)) + '</p>')
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if not stripped:
            flush()
            i += 1
            continue
        m = re.match(r'^(#{1,6})\s+(.*)$', stripped)
        if m:
            flush()
            level = len(m.group(1))
            out.append(f'<h{level}>{_inline(m.group(2))}</h{level}>')
            i += 1
            continue
        if _is_table_start(lines, i):
            flush()
            n_cols = len(lines[i + 1].strip().strip('|').split('|'))
            head = split_table_row(lines[i], n_cols)
            rows = []
            i += 2
            while i < len(lines) and lines[i].lstrip().startswith('|'):
                rows.append(split_table_row(lines[i], n_cols))
                i += 1
            out.append('<table>')
            out.append('<thead><tr>' + ''.join(f'<th>{_inline(c)}</th>' for c in head)
                       + '</tr></thead>')
            out.append('<tbody>')
            for r in rows:
                out.append('<tr>' + ''.join(f'<td{_num_class(c)}>{_inline(c)}</td>'
                                            for c in r) + '</tr>')
            out.append('</tbody></table>')
            continue
        m = _IMAGE.match(stripped)
        if m:
            flush()
            alt, src = m.group(1), m.group(2)
            out.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(alt)}">'
                       '</figure>')
            i += 1
            continue
        if stripped.startswith('- '):
            flush()
            out.append('<ul>')
            while i < len(lines) and lines[i].strip().startswith('- '):
                out.append(f'<li>{_inline(lines[i].strip()[2:])}</li>')
                i += 1
            out.append('</ul>')
            continue
        para.append(stripped)
        i += 1
    flush()
    return '\n'.join(out) + '\n'


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left;
         vertical-align: top; }
th { background: #eee; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tbody tr:nth-child(even) { background: #f8f8f8; }
figure { margin: 1.5em 0 0.3em 0; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; }
p em { color: #444; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""


def html_page(title: str, body: str) -> str:
    """A self-contained HTML document (inline CSS) around ``body``."""
    return ('<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n'
            f'{body}</body>\n</html>\n')


def figure_markdown(files: Iterable[tuple[str, FigureSpec | tuple[str, str]]],
                    start: int = 1) -> str:
    """Markdown embedding figures: ``![title](file)`` then ``*Figure k. caption*``."""
    parts = []
    for k, (name, spec) in enumerate(files, start):
        title, caption = ((spec.title, spec.caption) if isinstance(spec, FigureSpec)
                          else spec)
        parts.append(f'![{title}]({name})\n\n*Figure {k}. {caption}*\n')
    return '\n'.join(parts)


# --------------------------------------------------------------------------- the report


def _runs_for(dirs: Sequence[Path], rows: Sequence[dict[str, Any]]) -> list[Run]:
    """The runs behind ``rows`` (their ``bag`` keys), else every bag under ``dirs``."""
    bags = [Path(r['bag']) for r in rows if 'bag' in r]
    if len(bags) != len(rows) or not bags:
        bags = find_bags(dirs)
    return [read_run(b) for b in bags]


def write_report(out_dir: Path, dirs: list[Path], text: str, rows: list[dict]) -> Path:
    """Write ``report.md``, one PNG per figure and ``index.html`` into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Report directory (created if needed; existing files of the same name are replaced).
    dirs : list of Path
        The bag directories the report covers (used when ``rows`` lack ``bag`` keys).
    text : str
        The Markdown of :func:`fjr_bringup.report.report_text` (metrics and claims); it
        opens ``report.md`` unchanged.
    rows : list of dict
        The runs' metrics from :func:`fjr_bringup.report.collect` (one per bag).

    Returns
    -------
    Path
        The ``index.html`` written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = _runs_for(dirs, rows)
    labels = run_labels(runs, rows if len(rows) == len(runs) else None)
    md = [text.rstrip('\n'), '', '## Figures', '']
    k = 1
    if len(runs) > 1:
        fig = fig_overlay(runs, labels, None, 'error',
                          'joint tracking error e = θd − θ, all runs')
        name = 'overlay_tracking_error.png'
        save_figure(fig, out_dir / name)
        caption = ('Joint tracking errors e = θd − θ [rad] of all runs overlaid, one line per '
                   'run (cf. paper Fig. 6).')
        md += ['### All runs', '',
               figure_markdown([(name, ('Tracking error, all runs', caption))], k)]
        k += 1
    for run, lab in zip(runs, labels):
        stem = slug(lab)
        specs = run_figures(run, lab)
        files = []
        for spec in specs:
            name = f'{stem}_{spec.key}.png'
            save_figure(spec.figure, out_dir / name)
            files.append((name, spec))
        gif = write_arm_gif(run, out_dir / f'{stem}_arm.gif', lab)
        if gif is not None:
            files.append((gif.name, ('The arm', 'The arm following its reference: θ solid, '
                                     'θd ghosted (link frames of the URDF, as /tf has them).')))
        where = (f'Bag: `{run.path}` ({run.info.get("mode", "?")} mode, '
                 f'{len(run.joint_names)} joints, {run.t.size} samples).')
        md += [f'### {lab}', '', where, '', figure_markdown(files, k)]
        k += len(files)
    report_md = '\n'.join(md).rstrip('\n') + '\n'
    (out_dir / 'report.md').write_text(report_md, encoding='utf-8')
    body = '<h1>fjr report</h1>\n' + markdown_to_html(report_md)
    index = out_dir / 'index.html'
    index.write_text(html_page('fjr report', body), encoding='utf-8')
    return index
