"""Raw messages of a bag, a topic's batch at a time, as byte arrays (no object per message).

:func:`read_run <fjr_bag.bag_read.read_run>` decodes fjr's own topics vectorised; it needs, per
topic, the raw CDR payloads and the order in which rosbags'
:class:`~rosbags.highlevel.AnyReader` would yield them: by log time, messages of one log time
in file order. A :class:`Batch` holds some messages of one topic as offsets into one byte
buffer, with that order's sort keys.

Two sources give batches:

* :func:`indexed_batches` reads a finalised MCAP file by its summary: the chunk indexes, and
  each chunk's message indexes (``log time, offset`` pairs, read with ``np.frombuffer``), so a
  message costs no Python work at all. A group of chunks is read into memory at a time
  (:data:`SEGMENT_BYTES`) and each chunk's CRC is checked, as rosbags does.
* :func:`reader_batches` takes any reader with rosbags' ``messages()`` interface (rosbags'
  :class:`~rosbags.highlevel.AnyReader`, :class:`~fjr_bag.bag_recover.RecoveredReader`) and
  packs its messages, in the order it yields them, into batches.

The MCAP record layouts are those of the specification (https://mcap.dev/spec).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import struct
from typing import Any, Iterator, NamedTuple
import zlib

from mcap.opcode import Opcode
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from fjr_bag.errors import BagError

#: Chunks are read into memory in groups of about this many bytes.
SEGMENT_BYTES = 32 * 2**20
#: Messages per batch from :func:`reader_batches`.
READER_BATCH = 65_536
#: Message record head: opcode (1), length (8), channel id (2), sequence (4), log time (8),
#: publish time (8); the data follows.
_MESSAGE_HEAD = 31
#: Message index record head: opcode (1), length (8), channel id (2), entries' bytes (4).
_INDEX_HEAD = struct.Struct('<BQHI')
#: Chunk record body: start, end, uncompressed size (uint64 each), CRC (uint32), then the
#: compression string (uint32 length + bytes) and the records' length (uint64).
_CHUNK_FIXED = 9 + 8 + 8 + 8 + 4


class Connection(NamedTuple):
    """The parts of a rosbags Connection that :func:`fjr_bag.bag_read.read_run` uses."""

    id: int
    topic: str
    msgtype: str


@dataclass
class Batch:
    """Some messages of one topic: their payloads as offsets into ``buf``, and sort keys.

    Attributes
    ----------
    topic : str
    buf : ndarray of uint8
        The bytes the payloads are in.
    starts, sizes : ndarray of int64, shape (k,)
        Payload offset into ``buf`` and length [bytes] of each message.
    log_time, position : ndarray, shape (k,)
        Sort keys (uint64, int64): rosbags' order is by ``log_time``, then ``position``.
    """

    topic: str
    buf: np.ndarray
    starts: np.ndarray
    sizes: np.ndarray
    log_time: np.ndarray
    position: np.ndarray

    def payload(self, i: int) -> bytes:
        """The CDR bytes of message ``i``."""
        s = int(self.starts[i])
        return self.buf[s : s + int(self.sizes[i])].tobytes()

    def rows(self, size: int, which: np.ndarray) -> np.ndarray:
        """The payloads of messages ``which`` (each ``size`` bytes) as rows, (k, size) uint8."""
        if not len(which) or not size:
            return np.zeros((0, size), dtype=np.uint8)
        return sliding_window_view(self.buf, size)[self.starts[which]]


class NotIndexed(Exception):
    """The MCAP file cannot be read by its indexes (read it message by message instead)."""


def indexed_topics(path: Path) -> tuple[Any, dict[int, str]]:
    """The summary of a finalised MCAP file and its channels' topics by channel id.

    Raises
    ------
    NotIndexed
        No summary, no chunk index, compressed chunks, or message indexes that do not account
        for every message of the statistics.
    """
    from mcap.reader import make_reader

    try:
        with path.open('rb') as f:
            summary = make_reader(f).get_summary()
    except Exception as exc:  # noqa: BLE001 - mcap raises several types
        raise NotIndexed(f'no readable summary ({exc})') from exc
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        raise NotIndexed('no summary, statistics or chunk index')
    if any(ci.compression for ci in summary.chunk_indexes):
        raise NotIndexed('compressed chunks')
    return summary, {cid: ch.topic for cid, ch in summary.channels.items()}


def _index_entries(buf: np.ndarray, rel: int, cid: int) -> np.ndarray:
    """The (log time, offset) pairs of a message index record at ``buf[rel:]``, (k, 2) uint64."""
    op, length, got, nbytes = _INDEX_HEAD.unpack_from(buf, rel)
    if op != Opcode.MESSAGE_INDEX or got != cid or nbytes % 16 or nbytes + 6 != length:
        raise NotIndexed(f'bad message index record for channel {cid}')
    return np.frombuffer(
        buf, dtype='<u8', count=nbytes // 8, offset=rel + _INDEX_HEAD.size
    ).reshape(-1, 2)


def _segments(chunk_indexes: list[Any]) -> Iterator[list[Any]]:
    """Consecutive chunks (by file offset) in groups of about :data:`SEGMENT_BYTES`."""
    group: list[Any] = []
    size = 0
    for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        group.append(ci)
        size += ci.chunk_length + ci.message_index_length
        if size >= SEGMENT_BYTES:
            yield group
            group, size = [], 0
    if group:
        yield group


def indexed_batches(
    path: Path, summary: Any, topics: dict[int, str], only: set[int] | None = None
) -> Iterator[Batch]:
    """The messages of a finalised MCAP file, a batch per topic and group of chunks.

    The batches of a group share one buffer, overwritten by the next group's: a batch must be
    consumed (its data copied out) before the next one is asked for.

    Parameters
    ----------
    path : Path
        The ``.mcap`` file.
    summary, topics
        From :func:`indexed_topics`.
    only : set of int, optional
        Channel ids wanted (default all); chunks without any of them are not read.

    Raises
    ------
    NotIndexed
        If the message indexes do not agree with the records they point at (before any batch
        is yielded only for the first group of chunks: the caller restarts on another reader).
    BagError
        A chunk whose CRC does not match its records.
    """
    total = 0
    chunks = [
        ci
        for ci in summary.chunk_indexes
        if only is None or any(cid in only for cid in ci.message_index_offsets)
    ]
    store = np.empty(0, dtype=np.uint8)  # reused: each batch is consumed before the next read
    with path.open('rb') as f:
        for group in _segments(chunks):
            base = group[0].chunk_start_offset
            last = group[-1]
            end = last.chunk_start_offset + last.chunk_length + last.message_index_length
            if len(store) < end - base:
                store = np.empty(end - base, dtype=np.uint8)
            f.seek(base)
            buf = store[: end - base]
            if f.readinto(memoryview(buf)) != end - base:
                raise NotIndexed('file shorter than its chunk index')
            keys: dict[int, list[np.ndarray]] = {}
            for ci in group:
                rel = ci.chunk_start_offset - base
                records = rel + _CHUNK_FIXED + 4 + 8  # no compression string
                (crc,) = struct.unpack_from('<I', buf, rel + 9 + 24)
                data = buf[records : records + ci.uncompressed_size]
                if crc and zlib.crc32(data) != crc:
                    raise BagError(
                        f'{path}: chunk at byte {ci.chunk_start_offset}: CRC mismatch (corrupt)'
                    )
                for cid, off in ci.message_index_offsets.items():
                    if only is not None and cid not in only:
                        continue
                    entries = _index_entries(buf, off - base, cid)
                    lt = entries[:, 0]
                    if len(lt) and (
                        lt.min() < ci.message_start_time or lt.max() > ci.message_end_time
                    ):
                        raise NotIndexed("message log time outside its chunk's range")
                    keys.setdefault(cid, []).append(
                        np.stack(
                            [entries[:, 0], entries[:, 1] + np.uint64(records)], axis=1
                        ).astype(np.uint64)
                    )
            for cid, parts in keys.items():
                entries = np.concatenate(parts)
                total += len(entries)
                if cid not in topics:
                    raise NotIndexed(f'message index of unknown channel {cid}')
                yield _records(topics[cid], cid, buf, entries, base)
    if only is None and total != summary.statistics.message_count:
        raise NotIndexed(
            f'message indexes hold {total} of {summary.statistics.message_count} messages'
        )


def _records(topic: str, cid: int, buf: np.ndarray, entries: np.ndarray, base: int) -> Batch:
    """A batch from (log time, record offset in ``buf``) pairs; the records are checked."""
    rel = entries[:, 1].astype(np.int64)
    if len(rel) and (rel.min() < 0 or rel.max() + _MESSAGE_HEAD > len(buf)):
        raise NotIndexed(f'message index of channel {cid} points outside its chunk')
    head = sliding_window_view(buf, 23)[rel] if len(rel) else np.zeros((0, 23), np.uint8)
    length = head[:, 1:9].copy().view('<u8').ravel()
    channel = head[:, 9:11].copy().view('<u2').ravel()
    log_time = head[:, 15:23].copy().view('<u8').ravel()
    if (
        np.any(head[:, 0] != Opcode.MESSAGE)
        or np.any(channel != cid)
        or np.any(length < 22)
        or np.any(log_time != entries[:, 0])
    ):
        raise NotIndexed(f'message index of channel {cid} does not point at its messages')
    sizes = (length - 22).astype(np.int64)
    starts = rel + _MESSAGE_HEAD
    if len(rel) and np.max(starts + sizes) > len(buf):
        raise NotIndexed(f'a message of channel {cid} runs past its chunk')
    return Batch(topic, buf, starts, sizes, entries[:, 0].copy(), rel + base)


def reader_batches(reader: Any, connections: list[Any] | None = None) -> Iterator[Batch]:
    """The messages of a rosbags-like reader, in its order, in batches per topic.

    ``reader.messages(connections)`` yields ``(connection, log time, bytes)`` (all messages
    without ``connections``); the batches' keys keep that order (log time 0, position the
    running count).
    """
    pending: dict[str, list[bytes]] = {}
    places: dict[str, list[int]] = {}
    messages = reader.messages() if connections is None else reader.messages(connections)
    for i, (conn, _, raw) in enumerate(messages):
        datas = pending.setdefault(conn.topic, [])
        datas.append(raw)
        places.setdefault(conn.topic, []).append(i)
        if len(datas) >= READER_BATCH:
            yield _pack(conn.topic, pending.pop(conn.topic), places.pop(conn.topic))
    for topic, datas in pending.items():
        yield _pack(topic, datas, places[topic])


def _pack(topic: str, datas: list[bytes], places: list[int]) -> Batch:
    sizes = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    buf = np.frombuffer(b''.join(datas), dtype=np.uint8)
    return Batch(
        topic,
        buf,
        starts,
        sizes,
        np.zeros(len(datas), dtype=np.uint64),
        np.asarray(places, dtype=np.int64),
    )
