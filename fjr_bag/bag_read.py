"""Reading fjr bags into arrays: :func:`read_run` and the :class:`Run` it returns.

A finalised bag is read with rosbags' :class:`~rosbags.highlevel.AnyReader`; one that was
never finalised (its recorder was killed) with :mod:`fjr_bag.bag_recover`. Messages whose
layout is not the contract's are skipped and counted (:class:`BagMalformedWarning`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path
from typing import Any, Iterator
import warnings

import numpy as np

from fjr_bag.errors import BagError
from fjr_msgs_py.cdr import decode_joint_state, decode_joint_states
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    REFERENCE,
    RUN_INFO,
    command_topic,
    controller_state_topic,
    motor_name,
)
from fjr_msgs_py.convert import NS_PER_S, stamp_to_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import T0_NOT_STARTED_NS, ReferenceTrack, decode_window


@dataclass
class Run:
    """Arrays of one recorded run, indexed by control step. Shapes: (N,) or (N, n).

    ``t`` holds the stamps [s] of the plant samples; command arrays hold one entry per
    recorded command (their own stamps in ``t_cmd``).

    ``recovered`` is True when the bag was not finalised (no ``metadata.yaml`` or no MCAP
    summary, e.g. the recorder was SIGKILLed) and was read by :func:`recover_mcap`;
    ``recovery`` then describes what was salvaged. ``messages_read`` counts the messages
    read from the bag, either way.
    """

    path: Path
    info: dict[str, Any]
    joint_names: list[str]
    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    joint_torque: np.ndarray
    theta_m: np.ndarray
    theta_m_dot: np.ndarray
    motor_torque: np.ndarray
    current: np.ndarray
    t_ref: np.ndarray
    theta_d: np.ndarray
    theta_d_dot: np.ndarray
    t_cmd: np.ndarray
    voltage: np.ndarray
    controller_state: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    recovered: bool = False
    messages_read: int = 0
    recovery: dict[str, Any] = field(default_factory=dict)


def read_run(path: Path) -> Run:
    """Read a bag written by the simulator or the recorder into a :class:`Run`.

    Messages are keyed by their header stamp; a message repeated with the same stamp (a
    retransmission) is kept once.

    A bag that was never finalised -- a directory with a ``*.mcap`` file but no
    ``metadata.yaml``, or whose MCAP file has no summary (the recorder was SIGKILLed) -- is
    recovered with :func:`recover_mcap`: every complete message of the file is read up to the
    truncation. The run is then flagged (``run.recovered``, ``run.recovery``) and a
    :class:`BagRecoveredWarning` is issued. ``path`` may also be such a ``.mcap`` file.

    Raises
    ------
    BagError
        If the bag cannot be opened or recovered, or lacks ``/fjr/run_info`` or
        ``/joint_states``.
    """
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return _read_recovered(path, [path], f'{path.name} read without its bag directory')
    mcaps = sorted(path.glob('*.mcap')) if path.is_dir() else []
    if not (path / 'metadata.yaml').is_file():
        if mcaps:
            return _read_recovered(path, mcaps, 'no metadata.yaml: the bag was not closed')
        raise BagError(f'{path}: not a rosbag2 bag: neither metadata.yaml nor a *.mcap file')
    try:
        from rosbags.highlevel import AnyReader  # here: importing Run costs no rosbags

        from fjr_bag.bag_write import TYPESTORE

        reader = AnyReader([path], default_typestore=TYPESTORE)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types
        if mcaps:
            return _read_recovered(
                path, mcaps, f'metadata.yaml present but rosbags cannot open the bag ({exc})'
            )
        raise BagError(f'{path}: not a readable rosbag2 bag: {exc}') from exc
    try:
        run = _read(reader, path)
    finally:
        reader.close()
    run.messages_read = sum(run.counts.values())
    return run


def _usable(
    topic: str,
    decoded: tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray],
    wanted: list[str],
    cmd_topics: dict[str, str],
    fields: int,
) -> bool:
    """Whether a decoded JointState has the contract's layout for its topic."""
    stamp, mnames, mpos, mvel, meff = decoded
    if stamp < 0 or len(set(mnames)) != len(mnames):
        return False
    if topic == JOINT_STATES:
        n = len(mnames)
        return all(j in mnames for j in wanted) and len(mpos) == len(mvel) == len(meff) == n
    if topic in cmd_topics:
        return list(mnames) == [cmd_topics[topic]] and len(meff) == 1
    return len(mpos) == fields == len(mnames)


class BagMalformedWarning(UserWarning):
    """:func:`read_run` skipped messages whose layout is not the contract's (counted)."""


class BagRecoveredWarning(UserWarning):
    """:func:`read_run` read an unfinalised bag; messages after the truncation are lost."""


def _read_recovered(path: Path, mcaps: list[Path], reason: str) -> Run:
    from fjr_bag.bag_recover import RecoveredReader, recover_mcap

    recs = [recover_mcap(m) for m in mcaps]
    n = sum(len(r.messages) for r in recs)
    summary = '; '.join(
        f'{r.path.name}: {len(r.messages)} messages from {r.chunks} complete chunk(s)'
        + (
            f' + {r.partial_chunk_messages} from a truncated chunk'
            if r.partial_chunk_messages
            else ''
        )
        + (f', {r.orphans} without channel' if r.orphans else '')
        + f', {r.valid_bytes} of {r.size} bytes usable ({r.note})'
        for r in recs
    )
    if n == 0:
        raise BagError(
            f'{path}: {reason}, and recovery found no complete message ({summary})'
            '; a SIGKILL before the first chunk is written loses everything'
        )
    try:
        run = _read(RecoveredReader(recs), path)
    except BagError as exc:
        raise BagError(f'{exc} ({reason}; recovered {n} messages: {summary})') from exc
    except Exception as exc:  # noqa: BLE001 - a message that does not deserialise
        raise BagError(f'{path}: recovered {n} messages but cannot decode them: {exc}') from exc
    run.recovered = True
    run.messages_read = n
    run.recovery = {
        'reason': reason,
        'messages': n,
        'complete': all(r.complete for r in recs),
        'files': [
            {
                'file': str(r.path),
                'size': r.size,
                'valid_bytes': r.valid_bytes,
                'complete': r.complete,
                'chunks': r.chunks,
                'partial_chunk_messages': r.partial_chunk_messages,
                'orphans': r.orphans,
                'note': r.note,
            }
            for r in recs
        ],
    }
    warnings.warn(
        f'{path}: recovered an unfinalised bag ({reason}): {summary}',
        BagRecoveredWarning,
        stacklevel=3,
    )
    return run


def _joint_states(
    reader: Any, msgtype: str, datas: list[bytes]
) -> Iterator[tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray] | None]:
    """(stamp_ns, names, position, velocity, effort) of each JointState message in ``datas``.

    fjr's own messages (one layout per topic) are parsed in one vectorised pass; anything else
    (other layouts, big-endian CDR) message by message; None for bytes that are no JointState.
    """
    try:
        batch = decode_joint_states(datas)
    except ContractError:
        batch = None
    if batch is not None:
        stamps, names, pos, vel, eff = batch
        for i, stamp in enumerate(stamps.tolist()):
            yield stamp, names, pos[i], vel[i], eff[i]
        return
    for raw in datas:
        try:
            yield decode_joint_state(raw)
        except ContractError:
            try:
                msg = reader.deserialize(raw, msgtype)
            except Exception:  # noqa: BLE001 - rosbags raises several types: not a message
                yield None
                continue
            yield (
                stamp_to_ns(msg.header.stamp),
                list(msg.name),
                *(np.asarray(a, dtype=float) for a in (msg.position, msg.velocity, msg.effort)),
            )


def _read(reader: Any, path: Path) -> Run:
    info: dict[str, Any] = {}
    for conn, _, raw in reader.messages([c for c in reader.connections if c.topic == RUN_INFO]):
        info = json.loads(reader.deserialize(raw, conn.msgtype).data)
    if not info:
        raise BagError(f'{path}: no {RUN_INFO} message; not an fjr run')
    names = list(info['joint_names'])
    n = len(names)
    samples: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    cmds: dict[str, dict[int, float]] = {j: {} for j in names}
    cstate: dict[str, dict[int, Any]] = {j: {} for j in names}
    cmd_topics = {command_topic(j): j for j in names}
    cs_topics = {controller_state_topic(j): j for j in names}
    diags: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    raws: dict[str, list[bytes]] = {}
    windows = []
    msgtypes = {c.topic: c.msgtype for c in reader.connections}
    for conn, _, raw in reader.messages():
        topic = conn.topic
        counts[topic] = counts.get(topic, 0) + 1
        if topic == REFERENCE:
            windows.append(decode_window(raw))
        elif topic == '/diagnostics':
            msg = reader.deserialize(raw, conn.msgtype)
            for st in msg.status:
                diags.append(
                    {
                        't': stamp_to_ns(msg.header.stamp) / NS_PER_S,
                        'name': st.name,
                        'level': int(st.level),
                        'message': st.message,
                        'hardware_id': st.hardware_id,
                        'values': {kv.key: kv.value for kv in st.values},
                    }
                )
        elif topic == JOINT_STATES or topic in cmd_topics or topic in cs_topics:
            raws.setdefault(topic, []).append(raw)  # decoded below, a topic at a time
    wanted = [*names, *(motor_name(j) for j in names)]
    fields = len(CONTROLLER_STATE_FIELDS)
    malformed: dict[str, int] = {}
    for topic, datas in raws.items():
        for decoded in _joint_states(reader, msgtypes[topic], datas):
            if decoded is None or not _usable(topic, decoded, wanted, cmd_topics, fields):
                malformed[topic] = malformed.get(topic, 0) + 1
                continue
            stamp, mnames, mpos, mvel, meff = decoded
            if topic == JOINT_STATES:
                idx = [mnames.index(j) for j in wanted]
                samples.setdefault(stamp, (mpos[idx], mvel[idx], meff[idx]))
            elif topic in cmd_topics:
                cmds[cmd_topics[topic]].setdefault(stamp, float(meff[0]))
            else:
                cstate[cs_topics[topic]].setdefault(stamp, mpos)
    if malformed:
        warnings.warn(
            BagMalformedWarning(
                f"{path}: skipped messages that are not the contract's: "
                + ', '.join(f'{t} {k}' for t, k in sorted(malformed.items()))
            ),
            stacklevel=3,
        )
    if not samples:
        raise BagError(
            f'{path}: no usable {JOINT_STATES} messages'
            + (
                f' ({malformed[JOINT_STATES]} skipped: an fjr bag has the joints, '
                'then <joint>_motor entries; bags recorded before that contract are '
                'not readable)'
                if malformed.get(JOINT_STATES)
                else ''
            )
        )
    stamps = sorted(samples)
    arr = np.array([samples[s] for s in stamps])  # (N, 3, 2n)
    t = np.array(stamps) / NS_PER_S
    th, thm = arr[:, 0, :n], arr[:, 0, n:]
    thd, thmd = arr[:, 1, :n], arr[:, 1, n:]
    tau, cur = arr[:, 2, :n], arr[:, 2, n:]
    km = np.asarray(info.get('km_nm_per_a', [np.nan] * n), dtype=float)
    # The reference the controllers used: the windows sampled at each sample's stamp.
    # (real time: the windows held at the first point before the first sample give way to
    # the trajectory's t_0, whatever order they were recorded in)
    windows = [w for w in windows if w.t0_ns != T0_NOT_STARTED_NS] or windows
    track = ReferenceTrack(names, keep=max(1, len(windows)))
    for win in windows:
        track.add(win)
    refs = [(s, track.sample(s)) for s in stamps]
    refs = [(s, r) for s, r in refs if r is not None]
    t_ref = np.array([s for s, _ in refs], dtype=float) / NS_PER_S
    thr = np.array([r[0] for _, r in refs]).reshape(len(refs), n)
    thrd = np.array([r[1] for _, r in refs]).reshape(len(refs), n)
    # Voltages in force at each sample: each joint's newest command stamped at or before it
    # (zero-order hold; 0 V before a joint's first command).
    volt = np.zeros((len(stamps), n))
    st_arr = np.array(stamps, dtype=np.int64)
    for i, j in enumerate(names):
        if cmds[j]:
            cs_st = np.array(sorted(cmds[j]), dtype=np.int64)
            vals = np.array([cmds[j][s] for s in cs_st])
            pos = np.searchsorted(cs_st, st_arr, side='right') - 1
            volt[:, i] = np.where(pos >= 0, vals[np.maximum(pos, 0)], 0.0)
    last_cmd = max((max(c) for c in cmds.values() if c), default=-1)
    keep = st_arr <= last_cmd
    cs: dict[str, np.ndarray] = {}
    cs_common = sorted(set.intersection(*(set(c) for c in cstate.values()))) if names else []
    if cs_common:
        carr = np.array([[cstate[j][s] for j in names] for s in cs_common])  # (N, n, F)
        for i, (f, _) in enumerate(CONTROLLER_STATE_FIELDS):
            cs[f] = carr[:, :, i]
        cs['t'] = np.array(cs_common, dtype=float) / NS_PER_S
    return Run(
        path=path,
        info=info,
        joint_names=names,
        t=t,
        theta=th,
        theta_dot=thd,
        joint_torque=tau,
        theta_m=thm,
        theta_m_dot=thmd,
        motor_torque=km * cur,
        current=cur,
        t_ref=t_ref,
        theta_d=thr,
        theta_d_dot=thrd,
        t_cmd=t[keep],
        voltage=volt[keep],
        controller_state=cs,
        diagnostics=diags,
        counts=counts,
    )


def raw_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Topic -> [(log time [ns], CDR bytes)] of every message of a bag, in the file's order.

    For comparing bags byte for byte (e.g. the loop's topics of a manager run and of
    ``fjr simulate``); ``path`` is the bag directory.
    """
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with next(Path(path).glob('*.mcap')).open('rb') as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((m.log_time, bytes(m.data)))
    return out
