"""Figures, HTML/Markdown report, run comparison and CSV export from short offline runs."""

from __future__ import annotations

import argparse
import csv
import dataclasses
from html.parser import HTMLParser
import json
from pathlib import Path
import re
import shutil

import matplotlib.image as mpimg
import numpy as np
from numpy.testing import assert_allclose
import pytest

from fjr_bag.bag_read import BagRecoveredWarning, Run, read_run
from fjr_bag.errors import BagError
from fjr_controller.trajectory import evaluate
from fjr_report.cli_report import add_compare_parser, add_export_parser
from fjr_report.compare import compare, compare_report
from fjr_report.export import export_csv
from fjr_report.figures import band_envelope, envelope, fig_timing
from fjr_report.labels import run_labels
from fjr_report.report import METRIC_COLUMNS, report_text
from fjr_report.report_page import markdown_page, markdown_to_html
from fjr_report.run_report import write_report
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

DURATION = 0.3
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
RUN_FIGURES = ('tracking_error', 'voltage', 'joint_torque', 'current', 'vd_hat', 'tracking')


@pytest.fixture(scope='module')
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two short Sim 1 runs: the scenario's gains and kp = 600."""
    base = tmp_path_factory.mktemp('runs')
    simulate(load_scenario('sim1'), base / 'run', duration=DURATION)
    simulate(load_scenario('sim1', ['kp=600']), base / 'run_kp600', duration=DURATION)
    return {'default': base / 'run', 'kp600': base / 'run_kp600'}


def assert_valid_png(path: Path) -> None:
    """A real, decodable, non-trivial PNG that is not a single colour."""
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_MAGIC, path
    assert path.stat().st_size > 5_000, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert np.ptp(img[..., :3]) > 0, f'{path} is a single colour'


def png_refs(html_text: str) -> set[str]:
    return {img['src'] for img in HtmlDoc(html_text).images if img['src'].endswith('.png')}


#: HTML elements without an end tag.
VOID_ELEMENTS = {'meta', 'img', 'br', 'hr', 'link', 'input', 'col', 'wbr'}


class HtmlDoc(HTMLParser):
    """An HTML document parsed: asserts that every element is closed in order, and collects
    its images' attributes and its tables (rows of ``(cell text, class)``)."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.open: list[str] = []
        self.images: list[dict[str, str | None]] = []
        self.tables: list[list[list[tuple[str, str | None]]]] = []
        self.cell: list[str] | None = None
        self.cell_class: str | None = None
        self.feed(text)
        self.close()
        assert not self.open, f'unclosed elements: {self.open}'

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == 'img':
            self.images.append(dict(attrs))
        if tag not in VOID_ELEMENTS:
            self.open.append(tag)
        if tag == 'table':
            self.tables.append([])
        elif tag == 'tr':
            self.tables[-1].append([])
        elif tag in ('td', 'th'):
            self.cell, self.cell_class = [], dict(attrs).get('class')

    def handle_endtag(self, tag: str) -> None:
        assert self.open and self.open[-1] == tag, f'</{tag}> closes {self.open}'
        self.open.pop()
        if tag in ('td', 'th') and self.cell is not None:
            self.tables[-1][-1].append((''.join(self.cell).strip(), self.cell_class))
            self.cell = None

    def handle_data(self, data: str) -> None:
        if self.cell is not None:
            self.cell.append(data)


def cell_texts(table: list[list[tuple[str, str | None]]]) -> list[list[str]]:
    return [[text for text, _ in row] for row in table]


def fmt_metric(val: float, fmt: str) -> str:
    if val != val:  # NaN: the run is too short to judge it
        return 'not judged'
    return f'{100 * val:.2f}' if fmt == 'pct' else f'{val:{fmt}}'


# --------------------------------------------------------------------------- report


def test_report_figures_html_and_numbers(runs: dict[str, Path], tmp_path: Path) -> None:
    run_dir = runs['default']
    text, rows, _ = report_text([run_dir])
    out = tmp_path / 'report'
    index = write_report(out, [run_dir], text, rows)
    assert index == out / 'index.html'

    pngs = sorted(p.name for p in out.glob('*.png'))
    assert pngs == sorted(f'sim1_{k}.png' for k in RUN_FIGURES)  # offline: no timing figure
    for name in pngs:
        assert_valid_png(out / name)

    html_text = index.read_text(encoding='utf-8')
    doc = HtmlDoc(html_text)  # well formed
    assert png_refs(html_text) == set(pngs)
    assert len(doc.tables) == 2 and '<h1>fjr report</h1>' in html_text
    assert all(img['alt'] for img in doc.images)
    report_md = (out / 'report.md').read_text(encoding='utf-8')
    assert report_md.startswith(text.rstrip('\n'))
    assert set(re.findall(r'\]\(([^)]+\.png)\)', report_md)) == set(pngs)

    # The numbers of the metrics table equal metrics.json, formatted the same way.
    saved = json.loads((run_dir / 'metrics.json').read_text())
    metrics_md = report_md.split('## Metrics', 1)[1].split('\n## ', 1)[0]
    table_rows = [ln for ln in metrics_md.splitlines() if ln.startswith('| sim1 |')]
    assert len(table_rows) == len(saved['joints']) == 3
    for line in table_rows:
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        joint, values = cells[1], cells[2:]
        expected = [fmt_metric(saved['joints'][joint][key], fmt) for key, _, fmt in METRIC_COLUMNS]
        assert values == expected, joint

    # The HTML metrics table shows the same cells, numbers right-aligned (class "num").
    head, *body = doc.tables[0]
    assert cell_texts([head])[0] == ['run', 'joint', *(name for _, name, _ in METRIC_COLUMNS)]
    assert [row[1][0] for row in body] == list(saved['joints'])
    for row in body:
        expected = [
            fmt_metric(saved['joints'][row[1][0]][key], fmt) for key, _, fmt in METRIC_COLUMNS
        ]
        assert [text for text, _ in row[2:]] == expected
        assert [cls for _, cls in row[2:]] == [
            'num' if v != 'not judged' else None for v in expected
        ]


def test_report_progress_and_no_gif(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``fjr report --out`` says on stderr what it makes, per run and artefact; ``--no-gif``
    writes no GIF and its page names no file that is missing; ``--quiet`` is silent."""
    from fjr_bringup.cli import build_parser

    dirs = [str(runs['default']), str(runs['kp600'])]
    parser = build_parser()

    def report(out: Path, *flags: str) -> tuple[str, str]:
        args = parser.parse_args(['report', *dirs, '--out', str(out), *flags])
        assert args.func(args) == 0
        captured = capsys.readouterr()
        return captured.out, captured.err

    def assert_page_complete(out: Path) -> set[str]:
        srcs = {img['src'] for img in HtmlDoc((out / 'index.html').read_text()).images}
        assert srcs and all((out / str(src)).is_file() for src in srcs), srcs
        return {str(s) for s in srcs}

    stdout, err = report(tmp_path / 'nogif', '--no-gif')
    assert not list((tmp_path / 'nogif').glob('*.gif'))
    assert not any(src.endswith('.gif') for src in assert_page_complete(tmp_path / 'nogif'))
    lines = err.splitlines()
    for lab in ('sim1', 'sim1 kp=600'):
        assert f'report: {lab}: figures…' in lines, err
    assert 'report: overlay of 2 runs…' in lines and 'GIF' not in err
    assert 'report:' not in stdout  # stdout stays the report

    page = (tmp_path / 'nogif' / 'index.html').read_text(encoding='utf-8')
    assert not re.search(r'\bnan\b', page, re.I)  # 0.3 s runs: windows "not judged"
    assert 'not judged' in page

    _, err = report(tmp_path / 'quiet', '--quiet')
    assert err == ''
    said: list[str] = []
    text, rows, _ = report_text([runs['default']])
    write_report(tmp_path / 'one', [runs['default']], text, rows, progress=said.append)
    assert said == ['sim1: figures…', 'sim1: GIF…']
    gifs = {p.name for p in (tmp_path / 'quiet').glob('*.gif')}
    assert len(gifs) == 2 and gifs <= assert_page_complete(tmp_path / 'quiet')


def test_report_escapes_run_names(runs: dict[str, Path], tmp_path: Path) -> None:
    """Two runs told apart by their directories; HTML special characters there are escaped."""
    odd = tmp_path / 'r<&>"x'
    shutil.copytree(runs['default'], odd)
    dirs = [runs['default'], odd]
    text, rows, _ = report_text(dirs)
    out = tmp_path / 'report'
    html_text = write_report(out, dirs, text, rows).read_text(encoding='utf-8')
    doc = HtmlDoc(html_text)
    # the metrics table names the runs as their figures' headings do
    assert {row[0][0] for row in doc.tables[0][1:]} == {'sim1 (run)', 'sim1 (r<&>"x)'}
    assert '<h3>sim1 (r&lt;&amp;&gt;&quot;x)</h3>' in html_text
    assert '<&>' not in html_text and '### sim1 (r<&>"x)' in (out / 'report.md').read_text()
    assert (out / 'sim1_r_x_tracking_error.png').is_file()


def test_timing_figure_for_graph_runs(runs: dict[str, Path]) -> None:
    run = read_run(runs['default'] / 'bag')
    assert fig_timing(run, 'sim1') is None  # offline
    diags = [
        {
            't': 0.1 * k,
            'name': 'joint1_controller: timing',
            'level': 0,
            'message': '',
            'values': {
                'latency_p50_ms': f'{0.2 + 0.01 * k}',
                'latency_p99_ms': '0.9',
                'real_time_factor': '0.98',
                'status': 'ok',
            },
        }
        for k in range(10)
    ]
    graph = dataclasses.replace(run, info={**run.info, 'mode': 'lockstep'}, diagnostics=diags)
    fig = fig_timing(graph, 'sim1')
    assert fig is not None and len(fig.axes) == 3
    no_numbers = [{**d, 'values': {'status': 'ok'}} for d in diags]
    assert fig_timing(dataclasses.replace(graph, diagnostics=no_numbers), 'sim1') is None


def test_envelope_keeps_extremes() -> None:
    t = np.arange(50_001) * 1e-3
    y = np.sin(t)
    y[12_345], y[40_000] = 5.0, -7.0
    tt, yy = envelope(t, y)
    assert tt.size <= 20_000
    assert yy.max() == 5.0 and yy.min() == -7.0
    assert tt[0] == t[0] and tt[-1] == t[-1] and np.all(np.diff(tt) > 0)
    short_t, _ = envelope(t[:100], y[:100])
    assert short_t.size == 100


def test_a_band_whose_edges_decimate_differently_shares_one_abscissa() -> None:
    # a chattering voltage's moving min and max (fjr compare's band): the two envelopes
    # pick different instants -- drawn together they once failed on unequal sizes
    t = np.arange(70_001) * 1e-3
    rng = np.random.default_rng(0)
    lo = -10.0 + rng.standard_normal(t.size)
    hi = 10.0 + np.where(np.arange(t.size) % 7 == 0, 3.0, 0.0) * rng.random(t.size)
    assert envelope(t, lo)[0].size != envelope(t, hi)[0].size
    tt, lo_e, hi_e = band_envelope(t, lo, hi)
    assert tt.size == lo_e.size == hi_e.size and np.all(np.diff(tt) > 0)
    assert np.all(lo_e <= hi_e) and lo_e.min() == lo.min()
    same = band_envelope(t, lo, lo + 1.0)  # edges of one shape: as drawn before, unchanged
    assert np.array_equal(same[2], envelope(t, lo + 1.0)[1])


def test_markdown_page_renders_what_the_reports_use() -> None:
    md = (
        '# T & <x>\n\n'
        '| h1 | max \\|e\\| [rad] | sat. [%] |\n|---|---|---|\n'
        '| **b** `c` | 1.5 | 12.5% |\n'
        '| sim1 <script>alert(1)</script> | nan | 1e-3 |\n\n'
        '![Tracking [rad]](sim1_tracking.png)\n\n*Figure 1. caption θd − θ*\n\n'
        '- bag: `runs/a_b/bag`\n- [compare](compare.html)\n'
    )
    page = markdown_page('t <1>', md)
    doc = HtmlDoc(page)
    assert '<title>t &lt;1&gt;</title>' in page and '<h1>T &amp; &lt;x&gt;</h1>' in page
    assert doc.tables == [
        [
            [('h1', None), ('max |e| [rad]', None), ('sat. [%]', None)],
            [('b c', None), ('1.5', 'num'), ('12.5%', 'num')],
            [('sim1 <script>alert(1)</script>', None), ('nan', None), ('1e-3', 'num')],
        ]
    ]
    assert '<td><strong>b</strong> <code>c</code></td>' in page and '<script>' not in page
    assert doc.images == [{'src': 'sim1_tracking.png', 'alt': 'Tracking [rad]'}]
    assert '<p><em>Figure 1. caption θd − θ</em></p>' in page
    assert '<li>bag: <code>runs/a_b/bag</code></li>' in page
    assert '<li><a href="compare.html">compare</a></li>' in page
    assert markdown_to_html('plain') == '<p>plain</p>\n'


# --------------------------------------------------------------------------- compare


def test_compare_two_runs(runs: dict[str, Path], tmp_path: Path) -> None:
    dirs = [runs['default'], runs['kp600']]
    out = tmp_path / 'cmp'
    table, written = compare_report(dirs, 'joint2', out)
    header, *body = cell_texts(HtmlDoc(markdown_to_html(table)).tables[0])
    assert header == ['joint', 'metric', 'sim1', 'sim1 kp=600']  # what differs from sim1
    saved = [json.loads((d / 'metrics.json').read_text()) for d in dirs]
    row = next(r for r in body if r[:2] == ['joint2', 'RMS e [rad]'])
    assert row[2:] == [f'{m["joints"]["joint2"]["rms_error_rad"]:.4f}' for m in saved]
    assert ['joint2', 'max|e| [rad]'] in [r[:2] for r in body]
    assert {p.name for p in written} == {
        'compare.md',
        'compare.html',
        'compare_tracking_error_joint2.png',
        'compare_voltage_joint2.png',
    }
    pngs = {p.name for p in out.glob('*.png')}
    for name in pngs:
        assert_valid_png(out / name)
    assert png_refs((out / 'compare.html').read_text(encoding='utf-8')) == pngs
    assert table in (out / 'compare.md').read_text(encoding='utf-8')
    # 0.3 s runs: the windowed metrics are "not judged", never nan
    assert '| joint2 | chatter [1/s] | not judged | not judged |' in table
    assert not re.search(r'\bnan\b', (out / 'compare.html').read_text(encoding='utf-8'), re.I)

    all_joints = compare(dirs, None, None)
    for joint in ('joint1', 'joint2', 'joint3'):
        assert f'| {joint} | RMS e [rad] |' in all_joints
    with pytest.raises(BagError):
        compare(dirs, 'joint9', None)


def test_moving_window_of_a_ramp() -> None:
    """Mean, min and max over samples i−2 … i+1 of y = t: the ramp half a step back inside,
    near the ends the mean of the samples there are (no end value repeated into the mean);
    a voltage switching ±50 V every step has mean 0 away from the ends."""
    from fjr_report.figures import moving_window

    t = np.arange(10) * 0.01
    mean, lo, hi = moving_window(t, t, 0.04)
    assert_allclose(mean[2:-1], t[2:-1] - 0.005, atol=1e-15)
    assert_allclose(mean[[0, 1, -1]], [0.005, 0.01, 0.08], atol=1e-15)
    assert_allclose(lo, np.maximum(t - 0.02, 0.0), atol=1e-15)
    assert_allclose(hi, np.minimum(t + 0.01, 0.09), atol=1e-15)
    mean, lo, hi = moving_window(t, np.where(np.arange(10) % 2, 50.0, -50.0), 0.04)
    assert_allclose(mean[2:-1], 0.0, atol=1e-12)
    assert_allclose(lo, -50.0)
    assert_allclose(hi, 50.0)


def test_voltage_overlay_keeps_a_smooth_run_visible_over_a_chattering_one(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    """A run chattering at ±50 V every step would cover a smooth one: it is drawn underneath
    as its moving mean and min…max band, named in the legend; the smooth run stays on top,
    as recorded, and its colour is visible in the PNG."""
    import matplotlib.colors as mcolors

    from fjr_report.figures import fig_overlay, save_figure

    base = read_run(runs['default'] / 'bag')
    t = np.arange(3000) * 1e-3  # 3 s of 1 ms steps: the chattering index is judged
    n = len(base.joint_names)
    smooth_v = np.tile(10 * np.sin(2 * np.pi * t / 3)[:, None], (1, n))
    chatter_v = np.tile(np.where(np.arange(t.size) % 2, 50.0, -50.0)[:, None], (1, n))
    smooth = dataclasses.replace(base, t_cmd=t + base.t[0], voltage=smooth_v)
    chatter = dataclasses.replace(base, t_cmd=t + base.t[0], voltage=chatter_v)
    fig = fig_overlay([smooth, chatter], ['smooth', 'chattering'], ['joint2'], 'voltage')
    ax = fig.axes[0]
    by_label = {line.get_label(): line for line in ax.lines}
    [mean_label] = [k for k in by_label if k.startswith('chattering: chatters 100')]
    assert 'mean' in mean_label and 'band' in mean_label
    assert np.max(np.abs(by_label[mean_label].get_ydata())) < 1.0  # mean of ±50 V: ≈ 0
    bands = ax.collections
    assert len(bands) == 1
    top = by_label['smooth']
    assert_allclose(top.get_ydata(), smooth_v[:, 1])  # drawn as recorded
    assert top.get_zorder() > max(by_label[mean_label].get_zorder(), bands[0].get_zorder())
    legend = [txt.get_text() for txt in ax.get_legend().get_texts()]
    assert legend[0] == 'smooth' and legend[1] == mean_label

    png = save_figure(fig, tmp_path / 'v.png')
    img = mpimg.imread(png)[..., :3]
    blue = np.array(mcolors.to_rgb(top.get_color()))
    assert np.sum(np.all(np.abs(img - blue) < 0.08, axis=-1)) > 300  # the smooth line shows


def test_metrics_table_names_the_eps_of_a_sweep(runs: dict[str, Path]) -> None:
    """An ε sweep names ε in every row, 1 ms too (as its figures do), not just 'sim2'."""
    from fjr_report.report import metrics_table

    saved = json.loads((runs['default'] / 'metrics.json').read_text())
    rows = [dict(saved, scenario='sim2', control_period_s=eps) for eps in (0.001, 0.01)]
    names = {ln.split(' | ')[0].strip('| ') for ln in metrics_table(rows).splitlines()[2:]}
    assert names == {'sim2 ε=0.001s', 'sim2 ε=0.01s'}


def test_run_labels_disambiguate(runs: dict[str, Path]) -> None:
    run = read_run(runs['default'] / 'bag')
    assert run_labels([run]) == ['sim1']
    twin = dataclasses.replace(run, path=Path('/x/other/bag'))
    assert run_labels([run, twin]) == ['sim1 (run)', 'sim1 (other)']
    fast = dataclasses.replace(run, info={**run.info, 'control_period_s': 0.005})
    assert run_labels([run, fast]) == ['sim1 ε=0.001s', 'sim1 ε=0.005s']


# --------------------------------------------------------------------------- export


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(newline='') as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_export_csv(runs: dict[str, Path], tmp_path: Path) -> None:
    bag = runs['default'] / 'bag'
    run: Run = read_run(bag)
    out = tmp_path / 'csv'
    paths = export_csv(bag, out)
    names = ['joint1', 'joint2', 'joint3']
    assert [p.name for p in paths] == [
        'joint_states.csv',
        'motor_states.csv',
        'reference.csv',
        'voltage_commands.csv',
        'controller_state.csv',
    ]
    expect_cols = {
        'joint_states.csv': ['position', 'velocity', 'effort'],
        'motor_states.csv': ['position', 'velocity', 'current'],
        'reference.csv': ['position', 'velocity'],
        'voltage_commands.csv': ['voltage'],
        'controller_state.csv': [
            'u_unclipped',
            'vd_hat',
            'theta_md',
            'theta_md_dot',
            'error',
            'integral',
            'saturated',
        ],
    }
    # Rows: one per sample (the windows sampled at each sample's stamp, the voltage in force
    # at each sample up to the last command), one per controller-state stamp.
    n = run.counts['/joint_states']
    rows = {
        'joint_states.csv': n,
        'motor_states.csv': n,
        'reference.csv': n,
        'voltage_commands.csv': n,
        'controller_state.csv': run.counts['/joint1/controller_state'],
    }
    assert n == round(DURATION / 0.001) + 1 and rows['controller_state.csv'] == (n - 1) // 10 + 1
    data = {}
    for p in paths:
        header, values = read_csv(p)
        assert header == ['time_s'] + [f'{f}_{j}' for j in names for f in expect_cols[p.name]]
        assert values.shape == (rows[p.name], len(header)), p.name
        data[p.name] = dict(zip(header, values.T))

    js, ms, cs = data['joint_states.csv'], data['motor_states.csv'], data['controller_state.csv']
    ref, volt = data['reference.csv'], data['voltage_commands.csv']
    for table in (js, ms, ref, volt):
        np.testing.assert_array_equal(table['time_s'], run.t)
    np.testing.assert_array_equal(cs['time_s'], run.controller_state['t'])
    tp = load_scenario('sim1').trajectory_params()
    theta_d = np.array([evaluate(tp, k * 0.001)[0] for k in range(n)])
    for j, name in enumerate(names):
        for table, field, arr in (
            (js, 'position', run.theta),
            (js, 'velocity', run.theta_dot),
            (js, 'effort', run.joint_torque),
            (ms, 'position', run.theta_m),
            (ms, 'velocity', run.theta_m_dot),
            (ms, 'current', run.current),
            (ref, 'position', run.theta_d),
            (ref, 'velocity', run.theta_d_dot),
            (volt, 'voltage', run.voltage),
        ):
            np.testing.assert_array_equal(
                table[f'{field}_{name}'], arr[:, j], err_msg=f'{field}_{name}'
            )
        for f in expect_cols['controller_state.csv']:
            np.testing.assert_array_equal(cs[f'{f}_{name}'], run.controller_state[f][:, j])
        np.testing.assert_array_equal(ref[f'position_{name}'], theta_d[:, j])  # independent
    assert not (out / 'diagnostics.csv').exists()

    # An unfinalised bag (no metadata.yaml) is recovered and exports the same files.
    killed = tmp_path / 'killed'
    killed.mkdir()
    shutil.copy(bag / 'bag.mcap', killed / 'killed.mcap')
    with pytest.warns(BagRecoveredWarning):
        again = export_csv(killed, tmp_path / 'csv_killed')
    assert [p.name for p in again] == [p.name for p in paths]
    for p, q in zip(paths, again):
        assert p.read_bytes() == q.read_bytes(), p.name

    # A directory of runs: one sub-directory per run.
    both = export_csv(runs['default'].parent, tmp_path / 'all')
    assert sorted({p.parent.name for p in both}) == ['run', 'run_kp600']
    assert (tmp_path / 'all' / 'run' / 'joint_states.csv').read_bytes() == (
        out / 'joint_states.csv'
    ).read_bytes()


def test_export_csv_of_a_truncated_bag(runs: dict[str, Path], tmp_path: Path) -> None:
    """A bag cut mid-file (a recorder killed while writing) exports what ``fjr report`` reads:
    the messages before the cut."""
    bag = runs['default'] / 'bag'
    export_csv(bag, tmp_path / 'full')
    cut = tmp_path / 'cut'
    cut.mkdir()
    data = (bag / 'bag.mcap').read_bytes()
    (cut / 'cut.mcap').write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(BagRecoveredWarning):
        paths = export_csv(cut, tmp_path / 'csv')
    with pytest.warns(BagRecoveredWarning):
        run = read_run(cut)
    assert run.recovered and paths[:2] == [
        tmp_path / 'csv' / 'joint_states.csv',
        tmp_path / 'csv' / 'motor_states.csv',
    ]
    for name in ('joint_states.csv', 'motor_states.csv'):
        header, values = read_csv(tmp_path / 'csv' / name)
        full_header, full = read_csv(tmp_path / 'full' / name)
        assert header == full_header and 0 < len(values) == run.t.size < len(full), name
        np.testing.assert_array_equal(values, full[: len(values)], err_msg=name)


def test_export_csv_diagnostics(tmp_path: Path) -> None:
    """A bag with /diagnostics gets diagnostics.csv: one row per status, a column per key."""
    from fjr_bag.bag_write import TYPESTORE, BagWriter
    from fjr_msgs_py.cdr import encode_joint_state
    from fjr_msgs_py.contract import state_names

    t = TYPESTORE.types
    joints = ['joint1']
    bag = tmp_path / 'bag'
    with BagWriter(bag, joints) as w:
        w.write_run_info(0, {'joint_names': joints, 'km_nm_per_a': [0.5]})
        for k in range(3):
            w.write_raw(
                '/joint_states',
                k * 1_000_000,
                encode_joint_state(
                    k * 1_000_000, state_names(joints), [k, 2.0 * k], [0.0, 0.0], [0.0, 1.0]
                ),
            )
        for k, (level, key) in enumerate(((0, 'latency_p50_ms'), (1, 'real_time_factor'))):
            status = t['diagnostic_msgs/msg/DiagnosticStatus'](
                level=level,
                name=f'node{k}: timing',
                message=f'm{k}',
                hardware_id='fjr',
                values=[t['diagnostic_msgs/msg/KeyValue'](key=key, value=f'{k}.5')],
            )
            stamp = t['builtin_interfaces/msg/Time'](sec=k, nanosec=0)
            w.write(
                '/diagnostics',
                k * 1_000_000_000,
                t['diagnostic_msgs/msg/DiagnosticArray'](
                    header=t['std_msgs/msg/Header'](stamp=stamp, frame_id=''), status=[status]
                ),
            )
    paths = export_csv(bag, tmp_path / 'csv')
    assert [p.name for p in paths] == ['joint_states.csv', 'motor_states.csv', 'diagnostics.csv']
    with (tmp_path / 'csv' / 'diagnostics.csv').open(newline='') as fh:
        rows = list(csv.reader(fh))
    assert rows == [
        [
            'time_s',
            'name',
            'level',
            'message',
            'hardware_id',
            'latency_p50_ms',
            'real_time_factor',
        ],
        ['0.0', 'node0: timing', '0', 'm0', 'fjr', '0.5', ''],
        ['1.0', 'node1: timing', '1', 'm1', 'fjr', '', '1.5'],
    ]
    header, values = read_csv(tmp_path / 'csv' / 'motor_states.csv')
    assert header == ['time_s', 'position_joint1', 'velocity_joint1', 'current_joint1']
    assert values.tolist() == [
        [0.0, 0.0, 0.0, 1.0],
        [0.001, 2.0, 0.0, 1.0],
        [0.002, 4.0, 0.0, 1.0],
    ]


def test_cli_sub_commands(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog='fjr')
    sub = parser.add_subparsers(dest='command', required=True)
    add_compare_parser(sub)
    add_export_parser(sub)
    args = parser.parse_args(['export', str(runs['default']), '--csv', str(tmp_path / 'c')])
    assert args.func(args) == 0
    assert 'joint_states.csv' in capsys.readouterr().out
    args = parser.parse_args(
        ['compare', str(runs['default']), str(runs['kp600']), '--joint', 'joint2']
    )
    assert args.func(args) == 0
    assert 'sim1 kp=600' in capsys.readouterr().out


def test_figures_stay_readable_at_seven_joints(runs: dict[str, Path], tmp_path: Path) -> None:
    """A 7-joint run (Sim 1's columns repeated) gets one labelled row per joint, each as tall
    as at 3 joints, so nothing is squeezed."""
    import dataclasses

    from fjr_report.figures import FIG_EXTRA_HEIGHT_IN, run_figures, save_figure

    run3 = read_run(runs['default'] / 'bag')
    names = [f'joint{i + 1}' for i in range(7)]
    cols = [i % 3 for i in range(7)]

    def widen(a: np.ndarray) -> np.ndarray:
        return a[:, cols] if a.ndim == 2 else a

    info = dict(run3.info, joint_names=names, u_max_v={n: 50.0 for n in names})
    cs = {k: widen(v) for k, v in run3.controller_state.items()}
    run7 = dataclasses.replace(
        run3,
        info=info,
        joint_names=names,
        **{
            f.name: widen(getattr(run3, f.name))
            for f in dataclasses.fields(run3)
            if isinstance(getattr(run3, f.name), np.ndarray)
        },
        controller_state=cs,
    )
    figs3 = {f.key: f.figure for f in run_figures(run3, 'sim1')}
    figs7 = {f.key: f.figure for f in run_figures(run7, 'arm7')}
    assert set(figs7) == set(figs3)
    for key in ('tracking_error', 'voltage', 'current', 'tracking'):
        f3, f7 = figs3[key], figs7[key]
        axes = [ax for ax in f7.axes if ax.get_ylabel()]
        assert len(axes) == 7, key
        row3 = (f3.get_figheight() - FIG_EXTRA_HEIGHT_IN) / 3
        row7 = (f7.get_figheight() - FIG_EXTRA_HEIGHT_IN) / 7
        assert row7 >= 0.9 * row3 and row7 >= 1.0, key  # rows keep a readable height [in]
        labels = {
            t.get_text()
            for ax in f7.axes
            for t in (ax.get_legend().get_texts() if ax.get_legend() else [])
        }
        assert all(any(lab.startswith(n) for lab in labels) for n in names), (key, labels)
        assert_valid_png(save_figure(f7, tmp_path / f'{key}.png'))
