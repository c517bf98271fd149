"""``fjr export``: the topics of a bag as tidy CSV files, one per topic family.

=========================  ==========================================================
file                       columns after ``time_s`` (sample stamp [s])
=========================  ==========================================================
``joint_states.csv``       ``position_<j>`` θ [rad], ``velocity_<j>`` θ̇ [rad/s],
                           ``effort_<j>`` transmitted joint torque [N m]
``motor_states.csv``       ``position_<j>`` θm [rad], ``velocity_<j>`` θ̇m [rad/s],
                           ``current_<j>`` armature current Ia [A] (the ``<j>_motor``
                           entries of ``/joint_states``)
``reference.csv``          ``position_<j>`` θd [rad], ``velocity_<j>`` θ̇d [rad/s]: the
                           ``/reference`` windows sampled at each sample's stamp
``voltage_commands.csv``   ``voltage_<j>`` [V]: per sample, the newest command stamped at
                           or before it (0 V before a joint's first command)
``controller_state.csv``   ``<field>_<j>`` for the fields of ``/<j>/controller_state``
                           (``u_unclipped``, ``vd_hat``, ``theta_md`` …), one row per stamp
``diagnostics.csv``        ``name``, ``level``, ``message``, ``hardware_id``, then one column per
                           value key; one row per status (only if the bag has diagnostics)
=========================  ==========================================================

Columns are ordered joint by joint (``position_joint1, velocity_joint1, …, position_joint2``).
Every file comes from :func:`fjr_bag.bag_read.read_run`, the reader behind ``fjr report`` and
``fjr compare``, so an unfinalised bag is recovered here too. Values are written with
Python's shortest round-trip float representation, so reading them back gives the recorded
numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
import csv
from pathlib import Path
from typing import Any

import numpy as np

from fjr_bag.bag_read import Run
from fjr_report.report import find_bags
from fjr_sim.record import read_any


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    with path.open('w', newline='', encoding='utf-8') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def _cell(v: Any) -> Any:
    return '' if v is None else (repr(float(v)) if isinstance(v, (float, np.floating)) else v)


def _table(path: Path, t: np.ndarray, columns: list[tuple[str, np.ndarray]]) -> Path:
    header = ['time_s'] + [name for name, _ in columns]
    rows = [[repr(float(t[i]))] + [_cell(col[i]) for _, col in columns] for i in range(t.size)]
    return _write_csv(path, header, rows)


def _per_joint(run: Run, fields: list[tuple[str, np.ndarray]]) -> list[tuple[str, np.ndarray]]:
    return [(f'{f}_{j}', a[:, i]) for i, j in enumerate(run.joint_names) for f, a in fields]


def _export_one(bag: Path, out_dir: Path) -> list[Path]:
    run = read_any(bag)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [
        _table(
            out_dir / 'joint_states.csv',
            run.t,
            _per_joint(
                run,
                [
                    ('position', run.theta),
                    ('velocity', run.theta_dot),
                    ('effort', run.joint_torque),
                ],
            ),
        ),
        _table(
            out_dir / 'motor_states.csv',
            run.t,
            _per_joint(
                run,
                [
                    ('position', run.theta_m),
                    ('velocity', run.theta_m_dot),
                    ('current', run.current),
                ],
            ),
        ),
    ]
    if run.t_ref.size:
        written.append(
            _table(
                out_dir / 'reference.csv',
                run.t_ref,
                _per_joint(run, [('position', run.theta_d), ('velocity', run.theta_d_dot)]),
            )
        )
    if run.t_cmd.size:
        written.append(
            _table(
                out_dir / 'voltage_commands.csv',
                run.t_cmd,
                _per_joint(run, [('voltage', run.voltage)]),
            )
        )
    cs = run.controller_state
    if cs:
        fields = [f for f in cs if f != 't']
        written.append(
            _table(
                out_dir / 'controller_state.csv',
                cs['t'],
                _per_joint(run, [(f, cs[f]) for f in fields]),
            )
        )
    if run.diagnostics:
        fixed = ['name', 'level', 'message', 'hardware_id']
        keys: list[str] = []
        for d in run.diagnostics:
            keys += [k for k in d['values'] if k not in keys and k not in fixed]
        rows = [
            [repr(float(d['t']))]
            + [d.get(k, '') for k in fixed]
            + [d['values'].get(k, '') for k in keys]
            for d in sorted(run.diagnostics, key=lambda d: d['t'])
        ]
        written.append(_write_csv(out_dir / 'diagnostics.csv', ['time_s', *fixed, *keys], rows))
    return written


def export_csv(bag_dir: Path, out_dir: Path) -> list[Path]:
    """Write the topics of a run as tidy CSV files.

    Parameters
    ----------
    bag_dir : Path
        A bag directory, or a directory containing bags (a run or sweep directory). With
        several bags, each one's files go to a sub-directory of ``out_dir`` named after the
        bag's path relative to ``bag_dir``.
    out_dir : Path
        Output directory (created; existing files of the same name are replaced).

    Returns
    -------
    list of Path
        The CSV files written.

    Raises
    ------
    BagError
        If no readable bag is found.
    """
    bag_dir, out_dir = Path(bag_dir), Path(out_dir)
    bags = find_bags([bag_dir])
    if len(bags) == 1:
        return _export_one(bags[0], out_dir)
    written: list[Path] = []
    for bag in bags:
        rel = bag.relative_to(bag_dir)
        parts = (
            rel.parts[:-1]
            if rel.name in ('bag', 'record.npz') and len(rel.parts) > 1
            else rel.parts
        )
        written += _export_one(bag, out_dir.joinpath(*parts))
    return written
