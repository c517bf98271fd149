"""Recovery of unfinalised MCAP files: every complete message of a bag whose writer was killed.

A bag whose writer never reached :meth:`~fjr_bag.bag_write.BagWriter.close` (SIGKILL)
has an MCAP file without summary or footer, possibly cut inside a record, and no
``metadata.yaml``. :func:`recover_mcap` reads such a file front to back by the MCAP record
framing; :class:`RecoveredReader` presents what it found as rosbags'
:class:`~rosbags.highlevel.AnyReader` presents a finalised bag, for
:func:`fjr_bag.bag_read.read_run`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
import struct
from typing import Any, Iterable, Iterator, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel as McapChannel
from mcap.records import Chunk as McapChunk
from mcap.records import Schema as McapSchema
from mcap.stream_reader import get_chunk_data_stream
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from fjr_bag.bag_index import Connection
from fjr_bag.bag_write import TYPESTORE
from fjr_bag.errors import BagError
from fjr_bag.mcap_write import MCAP_MAGIC

_RECORD_HEAD = struct.Struct('<BQ')  # opcode, record length (MCAP record framing)
_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQII')  # start, end, uncompressed size, crc, len(compression)


class McapMessage(NamedTuple):
    """One recovered message record: channel id, log time [ns], serialised data."""

    channel_id: int
    log_time: int
    data: bytes


@dataclass
class RecoveredMcap:
    """What :func:`recover_mcap` read from one (possibly truncated) MCAP file.

    Attributes
    ----------
    path : Path
    size : int
        File size [bytes] when it was read.
    valid_bytes : int
        Offset just after the last record that was read completely (in a truncated last
        chunk: after its last complete message); the bytes after it were unusable. For a
        complete file, the end of its data section.
    complete : bool
        True when the data section ended properly (a DataEnd or Footer record was reached):
        nothing was lost.
    chunks : int
        Complete chunk records read.
    partial_chunk_messages : int
        Messages salvaged from a truncated last chunk (uncompressed chunks only).
    schemas, channels : dict
        Schema and Channel records by id (mcap's record classes).
    messages : list of McapMessage
        Every complete message, in file order.
    orphans : int
        Messages whose channel record was not found (not included in ``messages``).
    note : str
        Why the scan stopped.
    """

    path: Path
    size: int
    valid_bytes: int = 0
    complete: bool = False
    chunks: int = 0
    partial_chunk_messages: int = 0
    schemas: dict[int, McapSchema] = field(default_factory=dict)
    channels: dict[int, McapChannel] = field(default_factory=dict)
    messages: list[McapMessage] = field(default_factory=list)
    orphans: int = 0
    note: str = ''


def _framed(buf: bytes | memoryview, pos: int = 0) -> Iterator[tuple[int, memoryview, int]]:
    """``(opcode, body, end offset)`` of each complete record in ``buf`` from ``pos`` on."""
    view = memoryview(buf)
    size = len(view)
    while pos + _RECORD_HEAD.size <= size:
        op, length = _RECORD_HEAD.unpack_from(view, pos)
        body_start = pos + _RECORD_HEAD.size
        if length > size - body_start:
            return  # a truncated record: stop cleanly before it
        pos = body_start + length
        yield op, view[body_start:pos], pos


def _stream(body: memoryview) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


class _Scan:
    """Collects the records of one MCAP file into a :class:`RecoveredMcap`."""

    def __init__(self, out: RecoveredMcap) -> None:
        self.out = out
        self.pending: list[tuple[int, int, bytes]] = []  # before their channel is known

    def record(self, op: int, body: memoryview) -> int:
        """Take one complete record; returns the number of messages it held."""
        if op == Opcode.MESSAGE:
            if len(body) < _MESSAGE_HEAD.size:
                raise McapError(f'message record of {len(body)} bytes')
            cid, _, log_time, _ = _MESSAGE_HEAD.unpack_from(body)
            self.pending.append((cid, log_time, bytes(body[_MESSAGE_HEAD.size :])))
            return 1
        if op == Opcode.SCHEMA:
            schema = McapSchema.read(_stream(body))
            self.out.schemas[schema.id] = schema
        elif op == Opcode.CHANNEL:
            channel = McapChannel.read(_stream(body))
            self.out.channels[channel.id] = channel
        return 0

    def records(self, buf: bytes | memoryview) -> tuple[int, int]:
        """Take every complete record of a chunk's records; ``(messages, bytes used)``."""
        n = used = 0
        for op, body, end in _framed(buf):
            n += self.record(op, body)
            used = end
        return n, used

    def finish(self) -> RecoveredMcap:
        for cid, log_time, data in self.pending:
            if cid in self.out.channels:
                self.out.messages.append(McapMessage(cid, log_time, data))
            else:
                self.out.orphans += 1
        self.pending.clear()
        return self.out


def _chunk_records(body: memoryview) -> bytes:
    """The (decompressed) records of a complete Chunk record body."""
    chunk = McapChunk.read(_stream(body))
    if not chunk.compression:
        return chunk.data
    stream, _ = get_chunk_data_stream(chunk)  # zstd / lz4; raises if unsupported
    return stream.read(chunk.uncompressed_size)


def _partial_chunk(scan: _Scan, body: memoryview) -> tuple[int, int, str]:
    """Salvage the complete records at the start of a truncated chunk record's body.

    Returns ``(messages, bytes of the body used, note)``.
    """
    if len(body) < _CHUNK_HEAD.size:
        return 0, 0, 'truncated inside a chunk header'
    *_, comp_len = _CHUNK_HEAD.unpack_from(body)
    data_start = _CHUNK_HEAD.size + comp_len + 8
    if len(body) < data_start:
        return 0, 0, 'truncated inside a chunk header'
    compression = bytes(body[_CHUNK_HEAD.size : _CHUNK_HEAD.size + comp_len]).decode()
    if compression:
        return 0, 0, f'truncated inside a {compression}-compressed chunk (not salvaged)'
    n, used = scan.records(body[data_start:])
    return (
        n,
        data_start + used if used else 0,
        f'truncated inside a chunk; {n} complete message(s) salvaged from it',
    )


def recover_mcap(path: Path) -> RecoveredMcap:
    """Read every complete record of an MCAP file that may lack its summary or be truncated.

    The file is read front to back (streaming; neither the summary nor the footer is
    needed); Schema, Channel and Message records are taken from the data section and from
    inside each Chunk record. The scan stops cleanly at the first record the file does not
    hold completely. From a truncated *uncompressed* last chunk the complete messages at its
    start are kept as well.

    Parameters
    ----------
    path : Path
        The ``.mcap`` file.

    Returns
    -------
    RecoveredMcap

    Raises
    ------
    BagError
        If the file cannot be read or does not start with the MCAP magic.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {exc}') from exc
    out = RecoveredMcap(path=path, size=len(data))
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC[: len(data)]:
        raise BagError(f'{path}: not an MCAP file (bad magic)')
    if len(data) < len(MCAP_MAGIC):
        out.note = f'only {len(data)} bytes: nothing was ever flushed to the file'
        return out
    scan = _Scan(out)
    out.valid_bytes = len(MCAP_MAGIC)
    out.note = 'truncated at a record boundary'
    try:
        for op, body, end in _framed(data, len(MCAP_MAGIC)):
            if op == Opcode.CHUNK:
                scan.records(_chunk_records(body))
                out.chunks += 1
            elif op in (Opcode.DATA_END, Opcode.FOOTER):
                out.complete = True
                out.note = 'complete data section'
                out.valid_bytes = end
                break
            else:
                scan.record(op, body)
            out.valid_bytes = end
        else:
            head = data[out.valid_bytes : out.valid_bytes + _RECORD_HEAD.size]
            if len(head) == _RECORD_HEAD.size and head[0] == Opcode.CHUNK:
                body_start = out.valid_bytes + _RECORD_HEAD.size
                out.partial_chunk_messages, used, out.note = _partial_chunk(
                    scan, memoryview(data)[body_start:]
                )
                if used:
                    out.valid_bytes = body_start + used
            elif len(head):
                out.note = f'truncated inside a record (opcode {head[0]:#04x})'
    except (McapError, ValueError, struct.error, UnicodeDecodeError) as exc:
        out.note = f'corrupt record after byte {out.valid_bytes}: {exc}'
    return scan.finish()


#: The parts of a rosbags Connection that :func:`fjr_bag.bag_read.read_run` uses.
RecoveredConnection = Connection


class RecoveredReader:
    """Presents recovered MCAP messages like :class:`~rosbags.highlevel.AnyReader`.

    Parameters
    ----------
    recs : list of RecoveredMcap
        The recovered files of one bag; a (topic, type) pair is one connection across files.

    Attributes
    ----------
    connections : list of RecoveredConnection
        One per (topic, message type), ids 1, 2, ... in order of first appearance.
    """

    def __init__(self, recs: list[RecoveredMcap]) -> None:
        self.connections: list[RecoveredConnection] = []
        self._messages: list[tuple[int, RecoveredConnection, bytes]] = []
        self._store = get_typestore(Stores.EMPTY)
        by_key: dict[tuple[str, str], RecoveredConnection] = {}
        for rec in recs:
            local: dict[int, RecoveredConnection] = {}
            for cid, ch in rec.channels.items():
                schema = rec.schemas.get(ch.schema_id)
                msgtype = schema.name if schema is not None else ''
                if schema is not None:
                    self._register(schema)
                key = (ch.topic, msgtype)
                if key not in by_key:
                    by_key[key] = RecoveredConnection(len(by_key) + 1, ch.topic, msgtype)
                    self.connections.append(by_key[key])
                local[cid] = by_key[key]
            self._messages.extend((m.log_time, local[m.channel_id], m.data) for m in rec.messages)
        self._messages.sort(key=lambda m: m[0])  # stable: file order within a stamp

    def _register(self, schema: McapSchema) -> None:
        """Add the message definition stored in the file (falls back to TYPESTORE)."""
        if schema.name in self._store.fielddefs:
            return
        try:
            text = schema.data.decode()
            types = (
                get_types_from_msg(text, schema.name)
                if schema.encoding == 'ros2msg'
                else get_types_from_idl(text)
            )
            self._store.register(types)
        except Exception:  # noqa: BLE001 - a bad stored definition: use the Jazzy store
            pass

    def messages(
        self, connections: Iterable[RecoveredConnection] | None = None
    ) -> Iterator[tuple[RecoveredConnection, int, bytes]]:
        """``(connection, log time [ns], CDR)`` of each message of ``connections`` (all).

        In log-time order; messages of one log time in file order.
        """
        wanted = None if connections is None else set(connections)
        for log_time, conn, data in self._messages:
            if wanted is None or conn in wanted:
                yield conn, log_time, data

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """A rosbags message from CDR: the file's definition of ``msgtype``, else Jazzy's."""
        store = self._store if msgtype in self._store.fielddefs else TYPESTORE
        return store.deserialize_cdr(raw, msgtype)
