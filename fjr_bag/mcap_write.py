"""A chunked MCAP writer whose per-message cost is a few byte appends.

:class:`ChunkedMcapWriter` writes the very bytes the ``mcap`` library's public
:class:`mcap.writer.Writer` writes for the same calls -- uncompressed chunks, CRCs of chunks and
summary, message indexes, the summary with schemas, channels, statistics and indexes, summary
offsets, footer (``test/test_bag_write.py`` compares them) -- for the one configuration fjr
uses (``compression=CompressionType.NONE``, every index, no attachments). Every record except
Message and MessageIndex is built by ``mcap.records``' own classes. What differs is the message
path: ``mcap``'s Writer makes a Message object per message and writes its fields one by one
(about 6 µs a message here); this one packs the record header with one ``struct`` call into the
chunk's ``bytearray`` and keeps the chunk's message index as flat lists (about 1 µs), and
derives times and counts from that index when the chunk is closed. A bag of a 20 s run holds
about 90 000 messages.

The record layouts are those of the MCAP specification (https://mcap.dev/spec): a record is
``opcode (uint8), length (uint64), body``; little endian throughout.
"""

from __future__ import annotations

from collections import defaultdict
import struct
from typing import BinaryIO
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

#: The magic at both ends of an MCAP file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Message record head: opcode, length, channel id, sequence, log time, publish time.
_MESSAGE = struct.Struct('<BQHIQQ')
#: Bytes of a Message record's body before its data (channel id ... publish time).
_MESSAGE_FIELDS = 22
#: The part of the footer record the summary CRC covers: opcode, length, two offsets.
_FOOTER_HEAD = struct.Struct('<BQQQ')


class ChunkedMcapWriter:
    """Writes one MCAP file: uncompressed chunks, indexed, with a summary.

    Parameters
    ----------
    stream : binary file
        Where the file goes, from its first byte on (written sequentially, never sought).
    chunk_size : int
        A chunk is closed (written to ``stream``) once its records exceed this many bytes.

    Notes
    -----
    Schemas and channels go into the chunk being filled (so a file cut after its first chunk
    still defines its channels) and again into the summary. Nothing reaches ``stream`` between
    two chunks: a process killed before :meth:`finish` leaves the header and whole chunks.
    """

    def __init__(self, stream: BinaryIO, chunk_size: int) -> None:
        self._out = stream
        self._pos = 0
        self._chunk_size = chunk_size
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._buf = bytearray()
        self._index: defaultdict[int, list[int]] = defaultdict(list)
        self._counts: defaultdict[int, int] = defaultdict(int)
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._times: list[int] = []  # start and end [ns] of every chunk

    # -- writing records --------------------------------------------------------------------

    def _emit(self, data: bytes) -> int:
        """Write bytes to the stream; returns the offset they start at."""
        start = self._pos
        self._out.write(data)
        self._pos += len(data)
        return start

    @staticmethod
    def _bytes(*records: McapRecord) -> bytes:
        """The serialised records (``mcap.records``' own encoders)."""
        builder = RecordBuilder()
        for rec in records:
            rec.write(builder)
        return builder.end()

    def start(self, profile: str, library: str) -> None:
        """Magic and Header record: ``profile`` (e.g. ``ros2``) and the writing ``library``."""
        self._emit(MCAP_MAGIC + self._bytes(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema (e.g. ``ros2msg`` message definition text); returns its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._buf += self._bytes(schema)
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """Add a channel (a topic) with its user data; returns its id (1, 2, ...)."""
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            schema_id=schema_id,
            message_encoding=message_encoding,
            metadata=metadata,
        )
        self._channels.append(channel)
        self._buf += self._bytes(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes | memoryview) -> None:
        """Append a Message record (sequence 0, publish time = ``log_time`` [ns]) to the chunk.

        Closes the chunk once it holds more than ``chunk_size`` bytes.
        """
        buf = self._buf
        self._index[channel_id] += (log_time, len(buf))
        buf += _MESSAGE.pack(
            Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, 0, log_time, log_time
        )
        buf += data
        if len(buf) > self._chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the chunk being filled and its message indexes (nothing if it has no message).

        Its message times and per-channel counts come from the message index: entries are
        ``log time, offset`` pairs.
        """
        if not self._index:
            return
        data = bytes(self._buf)
        start = min(min(rec[0::2]) for rec in self._index.values())
        end = max(max(rec[0::2]) for rec in self._index.values())
        chunk = Chunk(
            compression='',
            data=data,
            message_start_time=start,
            message_end_time=end,
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        )
        chunk_start = self._emit(self._bytes(chunk))
        index_start = self._pos
        offsets: dict[int, int] = {}
        for cid, rec in self._index.items():  # MessageIndex records, packed whole
            n = len(rec)
            offsets[cid] = self._emit(
                struct.pack(f'<BQHI{n}Q', Opcode.MESSAGE_INDEX, 6 + 8 * n, cid, 8 * n, *rec)
            )
            self._counts[cid] += n // 2
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=index_start - chunk_start,
                message_index_offsets=offsets,
                message_index_length=self._pos - index_start,
                compression='',
                compressed_size=len(data),
                uncompressed_size=len(data),
            )
        )
        self._times += (start, end)
        self._buf = bytearray()
        self._index = defaultdict(list)

    def message_span(self) -> tuple[int, int]:
        """Log times [ns] of the earliest and the latest message in the chunks written.

        ``(0, 0)`` before any chunk with a message was written (as the Statistics record).
        """
        return min(self._times[0::2], default=0), max(self._times[1::2], default=0)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record (``name``, string map) in the data section, indexed."""
        record = self._bytes(Metadata(name=name, metadata=data))
        offset = self._emit(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    def finish(self) -> None:
        """Close the chunk, then DataEnd, the summary, the summary offsets, the footer, magic.

        The stream is left open.
        """
        self.close_chunk()
        self._emit(self._bytes(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        start, end = self.message_span()
        stats = Statistics(
            message_count=sum(self._counts.values()),
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=start,
            message_end_time=end,
            channel_message_counts=dict(self._counts),
        )
        groups = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        summary = b''
        group_offsets = []
        for opcode, records in groups:
            data = self._bytes(*records)
            group_offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + len(summary),
                    group_length=len(data),
                )
            )
            summary += data
        offsets_start = summary_start + len(summary)
        summary += self._bytes(*group_offsets)
        crc = zlib.crc32(
            _FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offsets_start), zlib.crc32(summary)
        )
        self._emit(
            summary
            + self._bytes(
                Footer(
                    summary_start=summary_start,
                    summary_offset_start=offsets_start,
                    summary_crc=crc,
                )
            )
            + MCAP_MAGIC
        )
