"""The bag reader's decoding before it was vectorised: the reference ``read_run`` must equal.

This is ``fjr_bag/bag_read.py``'s ``_read`` (and its helpers) as they were before the
vectorised decode (commit c42656e), kept verbatim: one message at a time through a rosbags
reader (``AnyReader`` or ``RecoveredReader``). ``test_bag_read.py`` proves the new reader gives
the same :class:`~fjr_bag.bag_read.Run`, array for array and bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterator
import warnings

import numpy as np

from fjr_bag.bag_decode import usable as _usable  # unchanged: one definition
from fjr_bag.bag_read import BagError, BagMalformedWarning, Run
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


def reference_read(path: Path) -> Run:
    """``read_run`` as it was: the same opening and recovery, this module's ``_read``."""
    from unittest import mock

    from fjr_bag import bag_read

    read_run = getattr(bag_read.read_run, '__wrapped__', bag_read.read_run)
    with (
        mock.patch.object(bag_read, '_read_indexed', lambda path: None),
        mock.patch.object(bag_read, '_read', lambda reader, source, path: _read(reader, path)),
    ):
        return read_run(path)


def same(a: Any, b: Any, where: str = 'run') -> None:
    """``a`` and ``b`` equal: arrays in dtype, shape and bytes; dicts in keys' order too."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert (a.dtype, a.shape) == (b.dtype, b.shape), where
        assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            same(a[k], b[k], f'{where}.{k}')
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f'{where}[{i}]')
    else:
        assert a == b, where


def check_every_read_run() -> None:
    """Make ``fjr_bag.bag_read.read_run`` compare each run it reads with :func:`reference_read`.

    For a test session (``FJR_READ_RUN_CHECK=1``, test/conftest.py): every bag any test reads
    in-process is then read both ways, and a difference fails the test that read it.
    """
    import functools

    from fjr_bag import bag_read

    fast = bag_read.read_run

    @functools.wraps(fast)
    def checked(path: Path) -> Run:
        run = fast(path)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            old = reference_read(path)
        for f in Run.__dataclass_fields__:
            same(getattr(run, f), getattr(old, f), f'{path}: {f}')
        return run

    bag_read.read_run = checked
