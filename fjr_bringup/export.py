"""``fjr export``: the topics of a bag as tidy CSV files, one per topic family.

=========================  ==========================================================
file                       columns after ``time_s`` (header stamp [s])
=========================  ==========================================================
``joint_states.csv``       ``position_<j>`` θ [rad], ``velocity_<j>`` θ̇ [rad/s],
                           ``effort_<j>`` transmitted joint torque [N m]
``motor_states.csv``       ``position_<j>`` θm [rad], ``velocity_<j>`` θ̇m [rad/s],
                           ``effort_<j>`` motor torque km Ia [N m]
``motor_currents.csv``     ``effort_<j>`` armature current Ia [A]
``reference.csv``          ``position_<j>`` θd [rad], ``velocity_<j>`` θ̇d [rad/s]
``voltage_commands.csv``   ``voltage_<j>`` [V] (all ``/<j>/voltage_command`` topics, one row
                           per stamp)
``controller_state.csv``   ``<field>_<j>`` for the fields of ``/<j>/controller_state``
                           (``u_unclipped``, ``vd_hat``, ``theta_md`` …), one row per stamp
``diagnostics.csv``        ``name``, ``level``, ``message``, ``hardware_id``, then one column per
                           value key; one row per status (only if the bag has diagnostics)
=========================  ==========================================================

Columns are ordered joint by joint (``position_joint1, velocity_joint1, …, position_joint2``);
a JointState field that is empty in every message of a topic gets no column. The single-topic
files have one row per message; rows are sorted by stamp. Values are written with Python's
shortest round-trip float representation, so reading them back gives the recorded numbers.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader

from fjr_bringup.bag import TYPESTORE
from fjr_bringup.errors import BagError
from fjr_bringup.report import find_bags
from fjr_msgs_py.contract import (
    DIAGNOSTICS,
    JOINT_STATES,
    MOTOR_CURRENTS,
    MOTOR_STATES,
    REFERENCE,
    RUN_INFO,
)
from fjr_msgs_py.convert import NS_PER_S, stamp_to_ns

#: Single-topic JointState families: topic -> file stem.
PLANT_FAMILIES: dict[str, str] = {
    JOINT_STATES: 'joint_states',
    MOTOR_STATES: 'motor_states',
    MOTOR_CURRENTS: 'motor_currents',
    REFERENCE: 'reference',
}
JOINT_STATE_FIELDS: tuple[str, ...] = ('position', 'velocity', 'effort')
COMMAND_SUFFIX = '/voltage_command'
CONTROLLER_STATE_SUFFIX = '/controller_state'


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    with path.open('w', newline='', encoding='utf-8') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def _cell(v: Any) -> Any:
    return '' if v is None else (repr(float(v)) if isinstance(v, float) else v)


def _time(stamp_ns: int) -> str:
    return repr(stamp_ns / NS_PER_S)


def _joint_of(topic: str, suffix: str) -> str | None:
    if topic.endswith(suffix) and topic.startswith('/'):
        return topic[1:-len(suffix)] or None
    return None


class _Collector:
    """Messages of one bag, grouped by family, before the columns are known."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.plant: dict[str, list[tuple[int, dict[str, dict[str, float]]]]] = {
            t: [] for t in PLANT_FAMILIES}
        self.commands: dict[int, dict[str, float]] = {}
        self.cstate: dict[int, dict[tuple[str, str], float]] = {}
        self.cfields: list[str] = []
        self.diag: list[dict[str, Any]] = []
        self.diag_keys: list[str] = []

    def see_joints(self, names: Sequence[str]) -> None:
        for n in names:
            if n not in self.names:
                self.names.append(n)

    def add(self, topic: str, msg: Any) -> None:
        if topic == DIAGNOSTICS:
            t = stamp_to_ns(msg.header.stamp)
            for st in msg.status:
                values = {kv.key: kv.value for kv in st.values}
                for k in values:
                    if k not in self.diag_keys:
                        self.diag_keys.append(k)
                self.diag.append({'stamp': t, 'name': st.name, 'level': int(st.level),
                                  'message': st.message, 'hardware_id': st.hardware_id,
                                  'values': values})
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if topic in self.plant:
            names = list(msg.name)
            self.see_joints(names)
            per: dict[str, dict[str, float]] = {}
            for field in JOINT_STATE_FIELDS:
                vals = list(getattr(msg, field))
                if vals:
                    per[field] = dict(zip(names, map(float, vals)))
            self.plant[topic].append((stamp, per))
            return
        joint = _joint_of(topic, COMMAND_SUFFIX)
        if joint is not None:
            self.see_joints([joint])
            self.commands.setdefault(stamp, {})[joint] = float(msg.effort[0])
            return
        joint = _joint_of(topic, CONTROLLER_STATE_SUFFIX)
        if joint is not None:
            self.see_joints([joint])
            row = self.cstate.setdefault(stamp, {})
            for name, val in zip(msg.name, msg.position):
                field = str(name).split('/')[-1]
                if field not in self.cfields:
                    self.cfields.append(field)
                row[(joint, field)] = float(val)


def _export_one(bag: Path, out_dir: Path) -> list[Path]:
    try:
        reader = AnyReader([bag], default_typestore=TYPESTORE)
        reader.open()
    except Exception as exc:  # rosbags raises several types
        raise BagError(f'{bag}: not a readable rosbag2 bag: {exc}') from exc
    col = _Collector()
    try:
        wanted = [c for c in reader.connections
                  if c.topic in PLANT_FAMILIES or c.topic in (DIAGNOSTICS, RUN_INFO)
                  or c.topic.endswith((COMMAND_SUFFIX, CONTROLLER_STATE_SUFFIX))]
        for conn, _, raw in reader.messages(wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == RUN_INFO:
                col.see_joints(json.loads(msg.data).get('joint_names', []))
            else:
                col.add(conn.topic, msg)
    finally:
        reader.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    joints = col.names
    written: list[Path] = []
    for topic, stem in PLANT_FAMILIES.items():
        msgs = sorted(col.plant[topic], key=lambda m: m[0])
        if not msgs:
            continue
        fields = [f for f in JOINT_STATE_FIELDS if any(f in per for _, per in msgs)]
        header = ['time_s'] + [f'{f}_{j}' for j in joints for f in fields]
        rows = [[_time(s)] + [_cell(per.get(f, {}).get(j)) for j in joints for f in fields]
                for s, per in msgs]
        written.append(_write_csv(out_dir / f'{stem}.csv', header, rows))
    if col.commands:
        cj = [j for j in joints if any(j in r for r in col.commands.values())]
        rows = [[_time(s)] + [_cell(col.commands[s].get(j)) for j in cj]
                for s in sorted(col.commands)]
        written.append(_write_csv(out_dir / 'voltage_commands.csv',
                                  ['time_s'] + [f'voltage_{j}' for j in cj], rows))
    if col.cstate:
        cj = [j for j in joints if any((j, f) in r for r in col.cstate.values()
                                       for f in col.cfields)]
        cols = [(j, f) for j in cj for f in col.cfields]
        rows = [[_time(s)] + [_cell(col.cstate[s].get(c)) for c in cols]
                for s in sorted(col.cstate)]
        written.append(_write_csv(out_dir / 'controller_state.csv',
                                  ['time_s'] + [f'{f}_{j}' for j, f in cols], rows))
    if col.diag:
        fixed = ['name', 'level', 'message', 'hardware_id']
        keys = [k for k in col.diag_keys if k not in fixed and k != 'time_s']
        rows = [[_time(d['stamp'])] + [d[k] for k in fixed] + [d['values'].get(k, '')
                                                               for k in keys]
                for d in sorted(col.diag, key=lambda d: d['stamp'])]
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
        parts = rel.parts[:-1] if rel.name == 'bag' and len(rel.parts) > 1 else rel.parts
        written += _export_one(bag, out_dir.joinpath(*parts))
    return written
