"""Vectorised decoding of a bag's JointState topics, message for message as the old loop did.

fjr's writers give every message of one topic the same layout: same length, same names, same
array sizes; only the stamp and the float64 arrays differ. :class:`JointStateTopic` learns the
layout from a topic's first message, finds every message of a :class:`~fjr_bag.bag_index.Batch`
whose length and bytes outside the stamp and the arrays equal that first message's (one
comparison over a ``(k, size)`` array), and reads their stamps and values at fixed offsets. Any
other message (another layout, garbage, big-endian CDR) is decoded alone by
:func:`decode_one`, as before. Either way each message is usable or counted malformed by the
same rule (:func:`usable`), and :meth:`JointStateTopic.first_per_stamp` keeps, per stamp, the
first usable message in rosbags' reading order. :func:`decode_windows` does the same for the
``/reference`` windows (:func:`fjr_msgs_py.reference.decode_window`'s fast layout).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from fjr_bag.bag_index import Batch
from fjr_msgs_py.cdr import _parse_joint_state, decode_joint_state
from fjr_msgs_py.contract import JOINT_STATES
from fjr_msgs_py.convert import NS_PER_S, stamp_to_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import (
    ReferenceWindow,
    _decode_fast,
    _point_layout,
    _segments,
    _walk_names,
    decode_window,
)

Decoded = tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray]


def usable(
    topic: str, decoded: Decoded, wanted: list[str], cmd_topics: dict[str, str], fields: int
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


def decode_one(reader: Any, msgtype: str, raw: bytes) -> Decoded | None:
    """(stamp_ns, names, position, velocity, effort) of one message; None if no JointState.

    fjr's little-endian layout is parsed directly; anything else through ``reader``'s rosbags
    deserialiser.
    """
    try:
        return decode_joint_state(raw)
    except ContractError:
        try:
            msg = reader.deserialize(raw, msgtype)
        except Exception:  # noqa: BLE001 - rosbags raises several types: not a message
            return None
        return (
            stamp_to_ns(msg.header.stamp),
            list(msg.name),
            *(np.asarray(a, dtype=float) for a in (msg.position, msg.velocity, msg.effort)),
        )


#: What a topic keeps of a usable message, from its names and (position, velocity, effort)
#: arrays with a leading message axis: ``/joint_states`` the wanted entries (k, 3, m), a
#: command its effort (k,), a controller state its positions (k, F).
Pick = Callable[[list[str], np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def pick_state(wanted: list[str]) -> Pick:
    """``/joint_states``: position, velocity, effort of ``wanted``, in that order: (k, 3, m)."""

    def pick(names: list[str], pos: np.ndarray, vel: np.ndarray, eff: np.ndarray) -> np.ndarray:
        idx = [names.index(j) for j in wanted]
        return np.stack([pos[:, idx], vel[:, idx], eff[:, idx]], axis=1)

    return pick


def pick_command(
    names: list[str], pos: np.ndarray, vel: np.ndarray, eff: np.ndarray
) -> np.ndarray:
    """A command: its voltage (effort[0]), (k,)."""
    return eff[:, 0]


def pick_positions(
    names: list[str], pos: np.ndarray, vel: np.ndarray, eff: np.ndarray
) -> np.ndarray:
    """A controller state: its values (position), (k, F)."""
    return pos


def _reading_order(log_time: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Indices sorting by (log time, position); skips the sort when already in that order."""
    if np.all(position[1:] > position[:-1]) and np.all(log_time[1:] >= log_time[:-1]):
        return np.arange(len(position))
    return np.lexsort((position, log_time))


class JointStateTopic:
    """The messages of one JointState topic: sort keys, stamps, usable flags, picked values.

    Parameters
    ----------
    topic : str
    check : callable
        ``check(decoded) -> bool``: :func:`usable` for this topic.
    pick : Pick
        What is kept of a usable message.
    shape : tuple of int
        The shape of what ``pick`` keeps of one message.
    msgtype : str
        The topic's message type (for the rosbags fallback).
    reader : object
        Has ``deserialize(raw, msgtype)`` (rosbags' AnyReader or alike).
    """

    def __init__(
        self,
        topic: str,
        check: Callable[[Decoded], bool],
        pick: Pick,
        shape: tuple[int, ...],
        msgtype: str,
        reader: Any,
    ) -> None:
        self.topic = topic
        self._check = check
        self._pick = pick
        self._shape = shape
        self._msgtype = msgtype
        self._reader = reader
        self._layout: tuple[int, list[tuple[int, int]], np.ndarray, list[str], bool] | None = None
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def _learn(self, raw: bytes) -> bool:
        """Take ``raw``'s layout as the topic's; False if it is no little-endian JointState."""
        try:
            _, _, names, layout = _parse_joint_state(memoryview(raw))
        except ContractError:
            return False
        size = len(raw)
        fixed = np.ones(size, dtype=bool)  # every byte but the stamp and the float arrays
        fixed[4:12] = False
        for off, n in layout:
            fixed[off : off + 8 * n] = False
        ranges, start = [], None
        for i, f in enumerate([*fixed.tolist(), False]):
            if f and start is None:
                start = i
            elif not f and start is not None:
                ranges.append((start, i))
                start = None
        arrays = [np.zeros(n) for _, n in layout]
        ok = self._check((0, names, *arrays))
        self._layout = (size, ranges, np.frombuffer(raw, dtype=np.uint8), names, ok)
        self._offsets = layout
        return True

    def add(self, batch: Batch) -> None:
        """Decode the messages of ``batch`` (of this topic)."""
        k = len(batch.starts)
        if not k:
            return
        if self._layout is None and not self._learn(batch.payload(0)):
            self._add_one_by_one(batch, np.arange(k))
            return
        size, ranges, ref, names, ok = self._layout
        same = np.flatnonzero(batch.sizes == size)
        rows = batch.rows(size, same)
        match = np.ones(len(same), dtype=bool)
        for a, b in ranges:
            match &= np.all(rows[:, a:b] == ref[a:b], axis=1)
        fast, rows = same[match], rows[match]
        head = rows[:, 4:12].copy()
        sec = head[:, 0:4].copy().view('<i4').ravel().astype(np.int64)
        nsec = head[:, 4:8].copy().view('<u4').ravel().astype(np.int64)
        arrays = [rows[:, off : off + 8 * n].copy().view('<f8') for off, n in self._offsets]
        if ok:
            values = self._pick(names, *arrays)
        else:
            values = np.zeros((len(fast), *self._shape))
        good = (sec >= 0) & ok
        self._parts.append(
            (
                batch.log_time[fast],
                batch.position[fast],
                sec * NS_PER_S + nsec,
                good,
                np.ascontiguousarray(values),
            )
        )
        rest = np.setdiff1d(np.arange(k), fast, assume_unique=True)
        if len(rest):
            self._add_one_by_one(batch, rest)

    def _add_one_by_one(self, batch: Batch, which: np.ndarray) -> None:
        stamps, good, values = [], [], []
        for i in which.tolist():
            decoded = decode_one(self._reader, self._msgtype, batch.payload(i))
            ok = decoded is not None and self._check(decoded)
            stamps.append(decoded[0] if ok else 0)
            good.append(ok)
            if ok:
                _, names, pos, vel, eff = decoded
                values.append(self._pick(names, pos[None], vel[None], eff[None])[0])
            else:
                values.append(None)
        shape = self._shape
        filled = [np.zeros(shape) if v is None else v for v in values]
        self._parts.append(
            (
                batch.log_time[which],
                batch.position[which],
                np.asarray(stamps, dtype=np.int64),
                np.asarray(good, dtype=bool),
                np.array(filled, dtype=float).reshape(len(which), *shape),
            )
        )

    def _sorted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
        """(order, stamps, good, value parts) with ``order`` rosbags' reading order."""
        lt = np.concatenate([p[0] for p in self._parts])
        pos = np.concatenate([p[1] for p in self._parts])
        stamps = np.concatenate([p[2] for p in self._parts])
        good = np.concatenate([p[3] for p in self._parts])
        return _reading_order(lt, pos), stamps, good, [p[4] for p in self._parts]

    @property
    def count(self) -> int:
        """Messages taken."""
        return sum(len(p[0]) for p in self._parts)

    @property
    def malformed(self) -> int:
        """Messages that are not the contract's."""
        return sum(int(np.count_nonzero(~p[3])) for p in self._parts)

    def first_key(self) -> tuple[int, int]:
        """Sort key of the first message in reading order (for the topics' order)."""
        lt = np.concatenate([p[0] for p in self._parts])
        pos = np.concatenate([p[1] for p in self._parts])
        i = int(_reading_order(lt, pos)[0])
        return int(lt[i]), int(pos[i])

    def first_per_stamp(self) -> tuple[np.ndarray, np.ndarray]:
        """Sorted distinct stamps [ns] (int64) of the usable messages and their values.

        For a stamp held by several messages, the first in reading order (a retransmission is
        kept once).
        """
        if not self._parts:
            return np.zeros(0, dtype=np.int64), np.zeros((0, *self._shape))
        order, stamps, good, parts = self._sorted()
        sel = order[good[order]]
        st = stamps[sel]
        if np.all(st[1:] > st[:-1]):  # the usual case: increasing, no retransmission
            if len(sel) == len(stamps) and np.array_equal(sel, np.arange(len(sel))):
                return st, np.concatenate(parts)  # in order, every message usable
            return st, np.concatenate(parts)[sel]
        uniq, first = np.unique(st, return_index=True)  # first occurrences
        return uniq.astype(np.int64), np.concatenate(parts)[sel[first]]


# -- reference windows ----------------------------------------------------------------------


def decode_windows(datas: Sequence[bytes], batch: int = 1024) -> list[ReferenceWindow]:
    """:func:`decode_window` of each message, the same windows; fast for fjr's own layout.

    Messages of the first one's length whose bytes outside the stamp, the positions, the
    velocities and the times equal the first one's have its layout: they are read at its
    offsets, ``batch`` at a time, and validated together. Should any of them be invalid, or
    the first not be fjr's layout, every message is decoded alone (raising the error the first
    bad one raises).
    """
    if not datas:
        return []
    ref = decode_window(datas[0])
    layout = _fast_layout(memoryview(datas[0]), len(ref.joint_names), len(ref.tfs_ns))
    if layout is None:
        return [decode_window(d) for d in datas]
    fixed, segs = layout
    size, n, names = len(datas[0]), len(ref.joint_names), ref.joint_names
    ref_fixed = np.frombuffer(datas[0], dtype=np.uint8)[fixed]
    out: list[ReferenceWindow | None] = [None] * len(datas)
    for lo in range(0, len(datas), batch):
        chunk = [i for i in range(lo, min(lo + batch, len(datas))) if len(datas[i]) == size]
        if not chunk:
            continue
        rows = np.frombuffer(b''.join(datas[i] for i in chunk), dtype=np.uint8).reshape(-1, size)
        same = np.all(rows[:, fixed] == ref_fixed, axis=1)
        rows, chunk = rows[same], [i for i, ok in zip(chunk, same.tolist()) if ok]
        head = rows[:, 4:12].copy().view('<u4')
        t0 = head[:, 0].view('<i4').astype(np.int64) * NS_PER_S + head[:, 1].astype(np.int64)
        tfs, pos, vel = [], [], []
        for start, cnt, phase in segs:
            stride, o_pos, o_vel, o_tfs = _point_layout(phase, n)
            block = rows[:, start : start + cnt * stride].reshape(len(rows), cnt, stride)
            pos.append(block[:, :, o_pos : o_pos + 8 * n].copy().view('<f8'))
            vel.append(block[:, :, o_vel : o_vel + 8 * n].copy().view('<f8'))
            t = block[:, :, o_tfs : o_tfs + 8].copy().view('<u4')
            tfs.append(t[:, :, 0].view('<i4').astype(np.int64) * NS_PER_S + t[:, :, 1])
        tfs_a, pos_a, vel_a = (np.concatenate(a, axis=1) for a in (tfs, pos, vel))
        valid = (
            np.all(head[:, 0].view('<i4') >= 0)
            and np.all(tfs_a[:, 0] >= 0)
            and np.all(np.diff(tfs_a, axis=1) > 0)
            and np.all(np.isfinite(pos_a))
            and np.all(np.isfinite(vel_a))
        )
        if not valid:
            return [decode_window(d) for d in datas]
        for j, i in enumerate(chunk):
            out[i] = ReferenceWindow.trusted(int(t0[j]), names, tfs_a[j], pos_a[j], vel_a[j])
    return [w if w is not None else decode_window(d) for w, d in zip(out, datas)]


def _fast_layout(
    mv: memoryview, n: int, m: int
) -> tuple[np.ndarray, list[tuple[int, int, int]]] | None:
    """(mask of the bytes every window of this layout shares, segments) or None.

    None unless the message is fjr's uniform layout (what :func:`_decode_fast` reads).
    """
    _, _, off = _walk_names(mv)
    off += 4  # the point count
    if _decode_fast(mv, off, m, n) is None:
        return None
    fixed = np.ones(len(mv), dtype=bool)
    fixed[4:12] = False  # the stamp
    segs = _segments(off, m, n)
    for start, cnt, phase in segs:
        stride, o_pos, o_vel, o_tfs = _point_layout(phase, n)
        for a, length in ((o_pos, 8 * n), (o_vel, 8 * n), (o_tfs, 8)):
            cols = start + a + stride * np.arange(cnt)[:, None] + np.arange(length)
            fixed[cols.ravel()] = False
    return fixed, segs
