"""Reading a run without a bag (``fjr simulate --no-bag``): ``record.npz`` into a :class:`Run`.

:func:`~fjr_sim.fastsim.save_record` writes the record; :func:`load_record` reads it back
into the :class:`~fjr_bag.bag_read.Run` that reading the run's bag would have given (the
same arrays; no diagnostics, counts or /tf). A record written before it carried the run
description (``run_info``) gets it from the run's ``params.yaml`` and ``metrics.json``.
:func:`read_any` reads either kind: a bag directory, a run directory holding ``bag/`` or a
``record.npz``, or the record file itself.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from fjr_bag.bag_read import Run, read_run
from fjr_bag.errors import BagError

RECORD_FILE = 'record.npz'
_ARRAYS = (
    'theta',
    'theta_dot',
    'theta_m',
    'theta_m_dot',
    'current',
    'joint_torque',
    'theta_d',
    'theta_d_dot',
    'voltage',
)


def _info_from_run_dir(run_dir: Path) -> dict[str, Any]:
    """The run description of an older record: its run directory's params and metrics."""
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import run_info

    params, metrics = run_dir / 'params.yaml', run_dir / 'metrics.json'
    if not params.is_file() or not metrics.is_file():
        raise BagError(f'{run_dir}: record.npz without run_info, params.yaml or metrics.json')
    m = json.loads(metrics.read_text())
    info = run_info(load_scenario(str(params)), 'offline', float(m['duration_s']))
    info['scenario'] = m.get('scenario', info['scenario'])
    return info


def load_record(path: Path) -> Run:
    """Read ``record.npz`` (or the run directory holding it) into a :class:`Run`.

    Raises
    ------
    BagError
        If the file is missing or not an fjr record.
    """
    path = Path(path)
    file = path / RECORD_FILE if path.is_dir() else path
    try:
        with np.load(file, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise BagError(f'{file}: not an fjr record ({exc})') from exc
    missing = [k for k in ('joint_names', 't_s', 't_cmd_s', *_ARRAYS) if k not in data]
    if missing:
        raise BagError(f'{file}: not an fjr record (no {", ".join(missing)})')
    info = (
        json.loads(str(data['run_info']))
        if 'run_info' in data
        else _info_from_run_dir(file.parent)
    )
    n = len(data['joint_names'])
    km = np.asarray(info.get('km_nm_per_a', [np.nan] * n), dtype=float)
    cs = {
        k.removeprefix('controller_state_'): v
        for k, v in data.items()
        if k.startswith('controller_state_')
    }
    if 't_s' in cs:
        cs['t'] = cs.pop('t_s')
    return Run(
        path=file,
        info=info,
        joint_names=[str(j) for j in data['joint_names']],
        t=data['t_s'],
        theta=data['theta'],
        theta_dot=data['theta_dot'],
        joint_torque=data['joint_torque'],
        theta_m=data['theta_m'],
        theta_m_dot=data['theta_m_dot'],
        motor_torque=km * data['current'],
        current=data['current'],
        t_ref=data['t_s'].copy(),
        theta_d=data['theta_d'],
        theta_d_dot=data['theta_d_dot'],
        t_cmd=data['t_cmd_s'],
        voltage=data['voltage'],
        controller_state=cs,
    )


def is_record(path: Path) -> bool:
    """A ``record.npz`` file or a directory holding one (and no bag)."""
    path = Path(path)
    return (path.is_file() and path.name.endswith('.npz')) or (
        path.is_dir() and (path / RECORD_FILE).is_file() and not (path / 'bag').is_dir()
    )


def read_any(path: Path) -> Run:
    """A run from a bag directory, a run directory (``bag/`` or ``record.npz``) or a record.

    Raises
    ------
    BagError
        If ``path`` holds neither.
    """
    path = Path(path)
    if is_record(path):
        return load_record(path)
    if path.is_dir() and (path / 'bag').is_dir():
        return read_run(path / 'bag')
    return read_run(path)
