"""Run labels: unique, human-readable names of runs for tables, legends and file names.

The base label of a run is :func:`fjr_report.report.label` (scenario, controller, ε);
:func:`run_labels` makes the labels of several runs unique (ε of an ε sweep, then the
parameters in which runs differ, their directory name, a counter) and :func:`slug` turns a
label into a file-name stem.
"""

from __future__ import annotations

from collections.abc import Sequence
import re
from typing import Any

from fjr_bag.bag import Run
from fjr_report.report import run_dir_name, sweep_labels


def slug(text: str) -> str:
    """A file-name-safe form of a run label (``'sim2 ε=0.01s'`` -> ``'sim2_eps_0.01s'``).

    Parameters
    ----------
    text : str
        A run label (or joint name).

    Returns
    -------
    str
        Letters, digits and ``.+-`` joined by ``_``; ``'run'`` if nothing is left.
    """
    s = text.replace('ε', 'eps').replace('β', 'beta')
    s = re.sub(r'[^A-Za-z0-9.+-]+', '_', s).strip('_.')
    return s or 'run'


def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:g}'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_fmt_value(x) for x in v) + ']'
    return str(v)


def param_differences(infos: Sequence[dict[str, Any]], limit: int = 3) -> list[str]:
    """Per run, a short description of the node parameters in which the runs differ.

    Parameters
    ----------
    infos : sequence of dict
        The runs' :attr:`Run.info <fjr_bag.bag.Run.info>` (their ``params``:
        ``{node: {param: value}}``).
    limit : int, optional
        At most this many differences per run; more are shown as ``…``.

    Returns
    -------
    list of str
        One entry per run, e.g. ``'kp=600'``; a parameter set differently on several nodes
        of one run is named per node (``'joint1_controller:kp=600 …'``), one a run lacks is
        ``'kp=–'``.
    """
    flat: list[dict[str, dict[str, Any]]] = []  # per run: {param: {node: value}}
    for info in infos:
        per: dict[str, dict[str, Any]] = {}
        for node, params in (info.get('params') or {}).items():
            if isinstance(params, dict):
                for key, val in params.items():
                    per.setdefault(key, {})[node] = val
        flat.append(per)
    keys = sorted({k for per in flat for k in per})
    differing = [
        k for k in keys if len({repr(sorted(per.get(k, {}).items())) for per in flat}) > 1
    ]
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


def run_labels(runs: Sequence[Run], metrics: Sequence[dict[str, Any]] | None = None) -> list[str]:
    """Unique, human-readable labels of several runs.

    The base label is :func:`fjr_report.report.label` (scenario, plus ε when not 1 ms, or
    always when runs of the same scenario differ in ε).
    Runs sharing a base label get the parameters in which they differ appended
    (``'sim1 kp=600'``); if that does not tell them apart, their directory name, then a
    counter.

    Parameters
    ----------
    runs : sequence of Run
        The runs to label.
    metrics : sequence of dict, optional
        Their :func:`~fjr_sim.metrics.run_metrics` (only scenario and ε are used); taken
        from ``run.info`` when omitted.

    Returns
    -------
    list of str
        One unique label per run, in the order of ``runs``.
    """
    if metrics is None:
        from fjr_sim.metrics import controller_of

        metrics = [
            {
                'scenario': r.info.get('scenario'),
                'control_period_s': r.info.get('control_period_s'),
                'controller': controller_of(r.info),
                'overrides': r.info.get('overrides', []),
                'latency': r.info.get('latency'),
            }
            for r in runs
        ]
    labels = sweep_labels(list(metrics))  # an ε sweep names ε in every label, also 1 ms
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        groups.setdefault(lab, []).append(i)
    for lab, idx in groups.items():
        if len(idx) < 2:
            continue
        diffs = param_differences([runs[i].info for i in idx])
        for i, d in zip(idx, diffs):
            if d:
                labels[i] = f'{lab} {d}'
    dup = [labels.count(lab) > 1 for lab in labels]
    labels = [
        f'{lab} ({run_dir_name(r.path)})' if d else lab for lab, r, d in zip(labels, runs, dup)
    ]
    dup = [labels.count(lab) > 1 for lab in labels]
    seen: dict[str, int] = {}
    for i, lab in enumerate(labels):
        if dup[i]:
            seen[lab] = seen.get(lab, 0) + 1
            labels[i] = f'{lab} #{seen[lab]}'
    return labels
