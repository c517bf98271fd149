"""Figures of recorded runs (the paper's Figs. 3–6 and 10), drawn from a :class:`Run`.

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

The report (:func:`fjr_report.run_report.write_report`) names the files
``<run-label-slug>_<suffix>.png``, with labels made unique across its runs
(:func:`fjr_report.labels.run_labels`); several runs additionally get an overlay of their
tracking errors (:func:`fig_overlay`, ``overlay_tracking_error.png``, cf. paper Fig. 6).

Long series are decimated for plotting only, when a line has more than
:data:`MAX_PLOT_POINTS` points: the series is cut into equal buckets of consecutive samples and
each bucket is replaced by its minimum and its maximum (in time order) — a min/max envelope,
so peaks such as the maximum error or a saturated voltage stay visible (a stride would drop
them). Metrics are never computed from decimated data.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from fjr_bag.bag_read import Run
from fjr_report.report_page import FigureSpec, to_float
from fjr_sim.claims import NO_CHATTER_PER_S
from fjr_sim.metrics import chattering_index, tracking_error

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
#: A chattering voltage in an overlay is drawn as its moving mean over at least this [s] ...
CHATTER_WINDOW_S = 0.1
#: ... and over at least this many control steps.
CHATTER_WINDOW_STEPS = 20


# --------------------------------------------------------------------------- decimation


def envelope(
    t: np.ndarray, y: np.ndarray, max_points: int = MAX_PLOT_POINTS
) -> tuple[np.ndarray, np.ndarray]:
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
    idx = np.unique(
        np.concatenate([[0, n - 1], np.minimum(i_min, n - 1), np.minimum(i_max, n - 1)])
    )
    return t[idx], y[idx]


def _plot(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    """``ax.plot`` of one series after :func:`envelope` decimation."""
    tt, yy = envelope(t, y)
    ax.plot(tt, yy, **kw)


# --------------------------------------------------------------------------- figure helpers


def _new_figure(
    n_rows: int, height_per_row: float = SUBPLOT_HEIGHT_IN, sharex: bool = True
) -> tuple[Figure, list[Any]]:
    """A figure with ``n_rows`` stacked subplots (constrained layout, Agg canvas)."""
    n_rows = max(1, n_rows)
    fig = Figure(
        figsize=(FIG_WIDTH_IN, FIG_EXTRA_HEIGHT_IN + height_per_row * n_rows),
        dpi=DPI,
        layout='constrained',
    )
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def _finish(
    fig: Figure,
    axes: Sequence[Any],
    title: str,
    xlabel: str = 't [s]',
    legend_on: Sequence[Any] | None = None,
) -> None:
    """Grid, legends right of the axes (of ``legend_on``, default all), x label, title."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if handles and (legend_on is None or ax in legend_on):
            ax.legend(
                loc='center left', bbox_to_anchor=(1.01, 0.5), fontsize='small', frameon=False
            )
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(title)


def _joint_series_figure(
    run: Run,
    run_label: str,
    t: np.ndarray,
    y: np.ndarray,
    ylabel: str,
    title: str,
    decorate: Callable[[Any, int, str], None] | None = None,
) -> Figure:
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
    return _joint_series_figure(
        run, run_label, t, e, r'$e$ [rad]', r'joint tracking error $e = \theta_d - \theta$'
    )


def _u_max_lines(ax: Any, u: float) -> None:
    """±u_max [V] as dashed lines (one legend entry), the y range just beyond them."""
    ax.axhline(u, color='0.35', ls='--', lw=0.9, label=rf'$\pm u_{{max}}$ = {u:g} V')
    ax.axhline(-u, color='0.35', ls='--', lw=0.9)
    ax.set_ylim(-1.15 * u, 1.15 * u)


def fig_voltage(run: Run, run_label: str) -> Figure:
    """Motor voltages [V] with ±u_max as dashed lines (paper Fig. 4)."""
    u_max = run.info.get('u_max_v', {})

    def bounds(ax: Any, j: int, name: str) -> None:
        if name in u_max:
            _u_max_lines(ax, float(u_max[name]))

    return _joint_series_figure(
        run, run_label, run.t_cmd, run.voltage, r'$v$ [V]', 'motor voltage', bounds
    )


def fig_joint_torque(run: Run, run_label: str) -> Figure:
    """Transmitted joint torques K (r θm − θ) [N m] (paper Fig. 5)."""
    return _joint_series_figure(
        run,
        run_label,
        run.t,
        run.joint_torque,
        r'$\tau$ [N m]',
        r'joint torque $K\,(r\,\theta_m - \theta)$',
    )


def fig_current(run: Run, run_label: str) -> Figure:
    """Armature currents Ia [A]."""
    return _joint_series_figure(run, run_label, run.t, run.current, r'$I_a$ [A]', 'motor current')


def fig_vd_hat(run: Run, run_label: str) -> Figure | None:
    """Lumped-uncertainty estimate v̂d [V] (paper Fig. 10); None without controller state."""
    cs = run.controller_state
    if 'vd_hat' not in cs or 't' not in cs or not cs['t'].size:
        return None
    return _joint_series_figure(
        run,
        run_label,
        cs['t'],
        cs['vd_hat'],
        r'$\hat{v}_d$ [V]',
        r'lumped-uncertainty estimate $\hat{v}_d$',
    )


def fig_tracking(run: Run, run_label: str) -> Figure:
    """Desired θd (dashed) and actual θ joint angles [rad]."""
    names = run.joint_names
    fig, axes = _new_figure(len(names))
    for j, (ax, name) in enumerate(zip(axes, names)):
        if run.theta_d.size:
            _plot(
                ax,
                run.t_ref,
                run.theta_d[:, j],
                color='k',
                ls='--',
                lw=1.0,
                label=rf'{name} $\theta_d$',
            )
        _plot(ax, run.t, run.theta[:, j], color=f'C{j % 10}', lw=1.0, label=rf'{name} $\theta$')
        ax.set_ylabel(r'$\theta$ [rad]')
    _finish(fig, axes, f'{run_label}: desired and actual joint angles')
    return fig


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
    return (
        'real_time_factor' in k
        or 'realtime_factor' in k
        or k == 'rtf'
        or k.startswith('rtf_')
        or k.endswith('_rtf')
    )


def timing_series(
    run: Run,
) -> tuple[dict[str, list[tuple[float, float]]], dict[str, list[tuple[float, float]]]]:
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
            v = to_float(raw)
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
        bins = (
            np.geomspace(lo, hi, 61) if log else np.linspace(lo, hi if hi > lo else lo + 1e-3, 61)
        )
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
            ax_r.plot(
                arr[:, 0], arr[:, 1], marker='.', ms=4, ls='none', color=f'C{i % 10}', label=key
            )
        ax_r.axhline(1.0, color='0.35', ls='--', lw=0.9, label='real time')
        ax_r.set_xlabel('t [s]')
        ax_r.set_ylabel('real-time factor [–]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(
                loc='center left', bbox_to_anchor=(1.01, 0.5), fontsize='small', frameon=False
            )
    fig.suptitle(f'{run_label}: step timing ({run.info.get("mode", "?")} mode, /diagnostics)')
    return fig


def run_figures(run: Run, run_label: str) -> list[FigureSpec]:
    """Every figure of one run, in report order (absent data skip their figure)."""
    eps = run.info.get('control_period_s')
    eps_txt = f', ε = {eps:g} s' if isinstance(eps, (int, float)) else ''
    specs: list[tuple[str, str, str, Callable[[Run, str], Figure | None]]] = [
        (
            'tracking_error',
            'Joint tracking error',
            f'{run_label}: joint tracking errors e = θd − θ [rad]{eps_txt} (paper Fig. 3).',
            fig_tracking_error,
        ),
        (
            'voltage',
            'Motor voltages',
            f'{run_label}: motor voltages v [V]; dashed: ±u_max (paper Fig. 4).',
            fig_voltage,
        ),
        (
            'joint_torque',
            'Joint torques',
            f'{run_label}: transmitted joint torques K (r θm − θ) [N m] (paper Fig. 5).',
            fig_joint_torque,
        ),
        ('current', 'Motor currents', f'{run_label}: armature currents Ia [A].', fig_current),
        (
            'vd_hat',
            'Lumped-uncertainty estimate',
            (
                f'{run_label}: lumped-uncertainty estimate v̂d = v(t−ε) − R̂ Ia − k̂b θ̇m [V] '
                '(paper Fig. 10).'
            ),
            fig_vd_hat,
        ),
        (
            'tracking',
            'Desired and actual joint angles',
            f'{run_label}: desired θd (dashed) and actual θ joint angles [rad].',
            fig_tracking,
        ),
        (
            'timing',
            'Step timing',
            (
                f'{run_label}: control-step latencies from /diagnostics over time and as a '
                'histogram, and the real-time factor (node graph).'
            ),
            fig_timing,
        ),
    ]
    out = []
    for key, title, caption, make in specs:
        fig = make(run, run_label)
        if fig is not None:
            out.append(FigureSpec(key, title, caption, fig))
    return out


# --------------------------------------------------------------------------- overlays


def moving_window(
    t: np.ndarray, y: np.ndarray, window_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centred moving mean, minimum and maximum of a uniformly sampled series.

    Parameters
    ----------
    t, y : ndarray, shape (N,)
        Sample times [s] (uniform spacing, e.g. the control steps) and values.
    window_s : float
        Window length [s]; at least one sample.

    Returns
    -------
    mean, lo, hi : ndarray, shape (N,)
        The mean, minimum and maximum of the samples ``i − h … i + h − 1`` around each
        sample ``i``: an even number 2h of samples (so a voltage switching every step averages
        to its mean, not to a ripple), at least 2; near the ends the window shrinks to the
        samples there are (no end value repeated into the mean).
    """
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    dt = float(np.median(np.diff(t))) if t.size > 1 else window_s
    half = max(1, int(round(window_s / dt / 2))) if dt > 0 else 1
    y = np.asarray(y, dtype=float)
    i = np.arange(y.size)
    start, stop = np.maximum(i - half, 0), np.minimum(i + half, y.size)
    csum = np.concatenate([[0.0], np.cumsum(y)])
    return (
        (csum[stop] - csum[start]) / (stop - start),  # scipy centres 2h on i - h … i + h - 1
        minimum_filter1d(y, 2 * half, mode='nearest'),
        maximum_filter1d(y, 2 * half, mode='nearest'),
    )


def band_envelope(
    t: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The :func:`envelope` of a band's lower and upper edge, on one abscissa (plotting only).

    Each edge keeps its own extreme samples, so the two decimations may pick different
    instants (and a different number of them); the upper edge is then interpolated onto the
    lower edge's instants.
    """
    tt, lo_e = envelope(t, lo)
    th, hi_e = envelope(t, hi)
    if th.shape != tt.shape or bool((th != tt).any()):
        hi_e = np.interp(tt, th, hi_e)
    return tt, lo_e, hi_e


def _plot_voltage(ax: Any, run: Run, j: int, style: dict[str, Any]) -> None:
    """One run's voltage in an overlay: raw, or, when it chatters, its moving mean and band.

    A voltage whose chattering index (:func:`~fjr_sim.metrics.chattering_index`) exceeds
    claim (d)'s :data:`~fjr_sim.claims.NO_CHATTER_PER_S` switches between the bounds
    faster than the eye can follow and would cover every other run: it is drawn underneath
    as its moving mean (the voltage the motor's inductance averages) over
    max(:data:`CHATTER_WINDOW_S`, :data:`CHATTER_WINDOW_STEPS` steps), with the band of its
    moving minimum…maximum shaded, and the index named in its legend entry. Other runs are
    drawn raw on top.
    """
    t = run.t_cmd - (run.t[0] if run.t.size else 0.0)
    v = run.voltage[:, j]
    index = chattering_index(t, v)
    if not index > NO_CHATTER_PER_S:  # smooth, or too short to judge: raw, on top
        _plot(ax, run.t_cmd, v, zorder=3, **style)
        return
    dt = float(np.median(np.diff(t)))
    window = max(CHATTER_WINDOW_S, CHATTER_WINDOW_STEPS * dt)
    mean, lo, hi = moving_window(t, v, window)
    tt, lo_e, hi_e = band_envelope(run.t_cmd, lo, hi)
    ax.fill_between(tt, lo_e, hi_e, color=style['color'], alpha=0.12, lw=0, zorder=1)
    _plot(
        ax,
        run.t_cmd,
        mean,
        zorder=2,
        **dict(
            style,
            alpha=0.85,
            ls='-',
            label=(
                f'{style["label"]}: chatters {index:.0f}/s,\n{1e3 * window:g} ms mean, '
                'band min…max'
            ),
        ),
    )


def fig_overlay(
    runs: Sequence[Run],
    labels: Sequence[str],
    joints: Sequence[str] | None,
    quantity: str = 'error',
    title: str | None = None,
) -> Figure:
    """One subplot per joint, one line per run (paper Fig. 6 for the ε sweep).

    Parameters
    ----------
    runs, labels : sequences of equal length
        The runs and their (unique) labels, used as legend entries.
    joints : sequence of str or None
        Joints to show (None: the first run's joints).
    quantity : {'error', 'voltage'}
        Tracking error e = θd − θ [rad] or motor voltage v [V]. A chattering voltage is
        drawn underneath as its moving mean and band (:func:`_plot_voltage`), the others raw
        on top; ±u_max dashed when every run has the same; one legend per joint (the
        chattering runs may differ per joint).
    title : str, optional
    """
    if quantity not in ('error', 'voltage'):
        raise ValueError(f'unknown quantity {quantity!r}')
    joints = list(joints) if joints is not None else list(runs[0].joint_names)
    fig, axes = _new_figure(len(joints), height_per_row=max(SUBPLOT_HEIGHT_IN, 3.2 / len(joints)))
    for i, (run, lab) in enumerate(zip(runs, labels)):
        t, y = tracking_error(run) if quantity == 'error' else (run.t_cmd, run.voltage)
        style = {
            'color': f'C{i % 10}',
            'ls': LINE_STYLES[i % len(LINE_STYLES)],
            'lw': 1.1,
            'label': lab,
        }
        for ax, name in zip(axes, joints):
            if name in run.joint_names and y.size:
                if quantity == 'voltage':
                    _plot_voltage(ax, run, run.joint_names.index(name), style)
                else:
                    _plot(ax, t, y[:, run.joint_names.index(name)], **style)
    unit = r'$e$ [rad]' if quantity == 'error' else r'$v$ [V]'
    for ax, name in zip(axes, joints):
        ax.set_ylabel(f'{name}\n{unit}')
        bounds = {r.info.get('u_max_v', {}).get(name) for r in runs}
        if quantity == 'voltage' and len(bounds) == 1 and None not in bounds:
            _u_max_lines(ax, float(bounds.pop()))
    what = 'joint tracking error' if quantity == 'error' else 'motor voltage'
    _finish(
        fig,
        axes,
        title or f'{what} per run',  # the error's lines are the same below
        legend_on=axes[:1] if quantity == 'error' else None,
    )
    return fig


def save_figure(fig: Figure, path: Path) -> Path:
    """Write a figure as PNG at :data:`DPI` and release it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format='png')
    fig.clear()
    return path
