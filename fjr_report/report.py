"""``fjr report``: metrics and the paper's claims from bags alone."""

from __future__ import annotations

import json
from pathlib import Path
import sys
from typing import Any, Iterable

from fjr_bag.errors import BagError
from fjr_msgs_py.controller_params_gen import ControllerNodeParams
from fjr_report.md import md_cell
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_sim.claims import NOT_JUDGED, Claim, check_claims
from fjr_sim.metrics import run_metrics

METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ('max_abs_error_rad', 'max|e| [rad]', '.4f'),
    ('max_abs_error_after_5s_rad', 'max|e| t≥5s [rad]', '.4f'),
    ('rms_error_rad', 'RMS e [rad]', '.4f'),
    ('final_abs_error_rad', '|e| end [rad]', '.2e'),
    ('max_abs_voltage_v', 'max|v| [V]', '.2f'),
    ('saturated_fraction', 'sat. [%]', 'pct'),
    ('chattering_steps_per_s', 'chatter [1/s]', '.2f'),
)


def stderr_progress(line: str) -> None:
    """A progress line of ``fjr report`` on stderr, flushed at once (stdout is the report)."""
    print(f'report: {line}', file=sys.stderr, flush=True)


def _is_bag_dir(p: Path) -> bool:
    """A finalised bag (``metadata.yaml``) or an unfinalised one (a ``*.mcap`` file)."""
    return p.is_dir() and ((p / 'metadata.yaml').is_file() or any(p.glob('*.mcap')))


def find_bags(paths: Iterable[Path]) -> list[Path]:
    """The runs at or below the given paths: bag directories and bag-less records, sorted.

    A bag directory holds ``metadata.yaml`` or, when the recorder could not close it (e.g.
    SIGKILL), only a ``*.mcap`` file; :func:`~fjr_bag.bag_read.read_run` recovers those.
    A run of ``fjr simulate --no-bag`` is its ``record.npz``
    (:func:`~fjr_sim.record.read_any` reads either).
    """
    from fjr_sim.record import RECORD_FILE, is_record

    bags: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise BagError(f'{p}: no such file or directory')
        if _is_bag_dir(p):
            bags.append(p)
        elif is_record(p):
            bags.append(p if p.is_file() else p / RECORD_FILE)
        else:
            found = sorted(
                {m.parent for pattern in ('metadata.yaml', '*.mcap') for m in p.rglob(pattern)}
                | {r for r in p.rglob(RECORD_FILE) if is_record(r.parent)}
            )
            if not found:
                raise BagError(
                    f'{p}: no rosbag2 bag (metadata.yaml or *.mcap) and no '
                    '--no-bag record.npz found'
                )
            bags.extend(found)
    return bags


#: The declared defaults a label leaves unnamed: the law and ε (1 ms).
_DEFAULT_LAW = ControllerNodeParams.controller
_DEFAULT_EPS = PlantNodeParams.control_period_s


def label(metrics: dict[str, Any]) -> str:
    """Row label of a run: scenario, [controller], ε when not 1 ms, then what differs.

    What differs from the scenario's files: its ``--set`` overrides (``kp=600``; the
    controller and ε are named already) and the latency emulator (``latency 0.4+0.2 ms``,
    ``drop 1 %``).
    """
    eps = metrics.get('control_period_s')
    name = str(metrics.get('scenario'))
    ctrl = metrics.get('controller', _DEFAULT_LAW)
    if ctrl not in (None, _DEFAULT_LAW):
        name = f'{name} [{ctrl}]'
    if eps not in (None, _DEFAULT_EPS):
        name = f'{name} ε={eps:g}s'
    sets = [
        o
        for o in metrics.get('overrides', ())
        if o.partition('=')[0].rpartition(':')[2] not in ('controller', 'control_period_s')
    ]
    lat = metrics.get('latency')
    if lat:
        text = f'latency {1e3 * lat["latency_s"]:g}'
        text += f'+{1e3 * lat["jitter_s"]:g} ms' if lat.get('jitter_s') else ' ms'
        sets.append(text + (f', drop {100 * lat["drop"]:g} %' if lat.get('drop') else ''))
    return ' '.join([name, *sets])


def run_dir_name(path: Path | str) -> str:
    """The name a run goes by: its directory (the parent of ``bag/`` or ``record.npz``)."""
    path = Path(path)
    return path.parent.name if path.name in ('bag', 'record.npz') else path.name


def row_labels(rows: list[dict[str, Any]]) -> list[str]:
    """The row labels of runs: :func:`label`, made unique by the run's directory.

    Rows sharing a label get their run's directory name appended (``'sim1 (s1_5)'``), as
    :func:`fjr_report.labels.run_labels` names their figures.
    """
    labels = sweep_labels(rows)
    return [
        f'{lab} ({run_dir_name(m["bag"])})' if labels.count(lab) > 1 and 'bag' in m else lab
        for lab, m in zip(labels, rows)
    ]


def sweep_labels(rows: list[dict[str, Any]]) -> list[str]:
    """:func:`label` of each run, with ε named in every run of a scenario run at several ε.

    An ε sweep names ε in every label, 1 ms too (``'sim2 ε=0.001s'``, not ``'sim2'``).
    """
    labels = [label(m) for m in rows]
    periods = [m.get('control_period_s') for m in rows]
    scenarios = [m.get('scenario') for m in rows]
    for i, (lab, eps) in enumerate(zip(labels, periods)):
        swept = {p for p, sc in zip(periods, scenarios) if sc == scenarios[i]}
        if len(swept) > 1 and 'ε=' not in lab and isinstance(eps, (int, float)):
            labels[i] = f'{lab} ε={eps:g}s'
    return labels


def metrics_table(rows: list[dict[str, Any]]) -> str:
    """A Markdown table: one row per (run, joint), runs named by :func:`row_labels`."""
    head = '| run | joint | ' + ' | '.join(md_cell(c[1]) for c in METRIC_COLUMNS) + ' |'
    sep = '|' + '---|' * (len(METRIC_COLUMNS) + 2)
    lines = [head, sep]
    for m, run in zip(rows, row_labels(rows)):
        for joint, jm in m['joints'].items():
            cells = []
            for key, _, fmt in METRIC_COLUMNS:
                val = jm[key]
                cells.append(
                    NOT_JUDGED
                    if val != val
                    # NaN: the run is too short for it
                    else f'{100 * val:.2f}'
                    if fmt == 'pct'
                    else f'{val:{fmt}}'
                )
            lines.append(f'| {md_cell(run)} | {joint} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def claims_table(claims: list[Claim]) -> str:
    """A Markdown table of checked claims."""
    lines = ['| scenario | claim | verdict | measured |', '|---|---|---|---|']
    for c in claims:
        lines.append(
            f'| {c.scenario} | {md_cell(c.claim)} | **{c.verdict}** | {md_cell(c.measured)} |'
        )
    return '\n'.join(lines)


def collect(paths: Iterable[Path]) -> list[dict[str, Any]]:
    """Metrics of every bag found under ``paths`` (computed from the bags)."""
    from fjr_sim.record import read_any

    out = []
    for bag in find_bags(paths):
        m = run_metrics(read_any(bag))
        m['bag'] = str(bag)
        out.append(m)
    return out


def group_for_claims(rows: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[float, Any]]:
    """Split runs into per-scenario metrics (ε = 1 ms) and the Sim 2 sweep (by ε).

    Only runs of the voltage law: the claims are the paper's, about its law.
    """
    runs: dict[str, Any] = {}
    sweep: dict[float, Any] = {}
    for m in rows:
        if m.get('controller', _DEFAULT_LAW) != 'voltage':
            continue
        sid = str(m['scenario'])
        if sid == 'sim2':
            sweep[float(m['control_period_s'])] = m
        else:
            runs[sid] = m
    return runs, sweep


def report_text(paths: Iterable[Path]) -> tuple[str, list[dict[str, Any]], list[Claim]]:
    """The Markdown report (metrics, then claims) of the bags under ``paths``."""
    return rows_report(collect(paths))


def rows_report(rows: list[dict[str, Any]]) -> tuple[str, list[dict[str, Any]], list[Claim]]:
    """The Markdown report of runs given by their metrics (as :func:`collect` returns them)."""
    runs, sweep = group_for_claims(rows)
    claims = check_claims(runs, sweep)
    text = '## Metrics (SPEC §5)\n\n' + metrics_table(rows) + '\n\n'
    text += "## The paper's claims (SPEC §6)\n\n" + claims_table(claims) + '\n'
    return text, rows, claims


def write_metrics_json(rows: list[dict[str, Any]], path: Path) -> None:
    """Write the metrics of several runs as JSON."""
    Path(path).write_text(json.dumps(rows, indent=2, sort_keys=True))
