"""An MCAP file that is a finished, indexed file after every flush (no rclpy needed).

The usual MCAP writer puts the summary and footer at the end only when it finishes, so a
writer killed before that leaves a file that indexed readers (``rosbags``, ``mcap``'s
``make_reader``, Foxglove) refuse. Here every flush writes the new chunk *and* a complete end
(data end, summary with every schema, channel, chunk index and the statistics, footer, magic)
over the previous end, in one ``pwrite``. A process killed between two flushes thus leaves a
finished file holding everything up to the last flush. Only a power loss in the middle of
that one write can leave a cut file, which ``vibsep bag repair`` recovers.

Records are serialized with the ``mcap`` package's own record classes (mcap 1.6).
"""

import os
import struct
import zlib
from typing import Any

import zstandard
from mcap._chunk_builder import ChunkBuilder
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

# Recordings are readable by everyone and writable by their owner only, whatever the umask.
FILE_MODE = 0o644

MAGIC = struct.pack('<8B', 137, 77, 67, 65, 80, 48, 13, 10)
# A Message record before its data: opcode, record length, channel id, sequence, log time,
# publish time (what mcap's ``Message.write`` writes in six calls).
_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
_MESSAGE_FIELDS_LENGTH = _MESSAGE_HEAD.size - 9  # the record length counts from the channel id


def _serialize(*records: Any) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


class McapFile:
    """Write one MCAP file (chunked, zstd, indexed) that is complete after every flush.

    Parameters
    ----------
    path : str or Path
        File to create (truncated if it exists).
    profile, library : str
        MCAP header fields.

    Raises
    ------
    OSError
        If the file cannot be created or written.
    """

    def __init__(self, path: str | os.PathLike[str], profile: str, library: str) -> None:
        self._path = path
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE)
        os.fchmod(self._fd, FILE_MODE)
        self._data_end = 0
        self._size = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        # Serialized chunk indexes, appended as chunks are written: the end of file is
        # rewritten at every flush, and re-serializing thousands of indexes each time would
        # cost more than the data.
        self._chunk_indexes = bytearray()
        self._metadata_indexes: list[MetadataIndex] = []
        self._statistics = Statistics(
            attachment_count=0, channel_count=0, channel_message_counts={}, chunk_count=0,
            message_count=0, message_end_time=0, message_start_time=0, metadata_count=0,
            schema_count=0)
        self._chunk = ChunkBuilder()
        self._compressor = zstandard.ZstdCompressor()
        self._commit(MAGIC + _serialize(Header(profile=profile, library=library)))

    @property
    def size(self) -> int:
        """Bytes in the file now (data, summary and footer)."""
        return self._size

    @property
    def pending_bytes(self) -> int:
        """Uncompressed bytes waiting for the next flush."""
        return self._chunk.count

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema; returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._statistics.schema_count += 1
        self._chunk.add_schema(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict) -> int:
        """Add a channel; returns its id."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, schema_id=schema_id,
                          message_encoding=message_encoding, metadata=dict(metadata))
        self._channels[channel.id] = channel
        self._statistics.channel_count += 1
        self._chunk.add_channel(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """Add a message to the open chunk (written at the next flush)."""
        statistics = self._statistics
        # Comparisons rather than min() and max(): this runs for every message.
        if statistics.message_count == 0 or log_time < statistics.message_start_time:
            statistics.message_start_time = log_time
        if log_time > statistics.message_end_time:
            statistics.message_end_time = log_time
        statistics.message_count += 1
        counts = statistics.channel_message_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        # mcap's ChunkBuilder.add_message, with the record packed at once: the same bytes and
        # index, a third of the Python calls per message (the logger writes ~3000 a second).
        chunk = self._chunk
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel_id)
        if not index:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id,
                                                                     records=[])
        writer = chunk.record_writer
        index.records.append((log_time, writer.count))
        chunk.num_messages += 1
        writer.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS_LENGTH + len(data),
                                        channel_id, sequence, log_time, publish_time) + data)

    def flush(self) -> None:
        """Write the open chunk and a new end of file (summary, footer)."""
        if self._chunk.count == 0:
            return
        self._commit(self._chunk_bytes())

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (after flushing the open chunk)."""
        self.flush()
        record = _serialize(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(
            MetadataIndex(offset=self._data_end, length=len(record), name=name))
        self._statistics.metadata_count += 1
        self._commit(record)

    def fsync(self) -> None:
        """Make the written data durable (power loss)."""
        os.fsync(self._open_fd())

    def close(self) -> None:
        """Flush and close the file."""
        try:
            self.flush()
        finally:
            self.abandon()

    def abandon(self) -> None:
        """Close without writing anything more (after a write error); idempotent."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    # -- internals ---------------------------------------------------------------------------

    def _open_fd(self) -> int:
        """The file's descriptor; ValueError once it is closed or abandoned."""
        if self._fd is None:
            raise ValueError(f'{self._path}: already closed')
        return self._fd

    def _chunk_bytes(self) -> bytes:
        builder = self._chunk
        uncompressed = builder.end()
        compressed = self._compressor.compress(uncompressed)
        chunk = _serialize(Chunk(
            compression='zstd', data=compressed, message_start_time=builder.message_start_time,
            message_end_time=builder.message_end_time,
            uncompressed_crc=zlib.crc32(uncompressed), uncompressed_size=len(uncompressed)))
        index_offsets, message_indexes = {}, b''
        for channel_id, index in builder.message_indices.items():
            index_offsets[channel_id] = self._data_end + len(chunk) + len(message_indexes)
            message_indexes += _serialize(index)
        self._chunk_indexes += _serialize(ChunkIndex(
            message_start_time=builder.message_start_time,
            message_end_time=builder.message_end_time, chunk_start_offset=self._data_end,
            chunk_length=len(chunk), message_index_offsets=index_offsets,
            message_index_length=len(message_indexes), compression='zstd',
            compressed_size=len(compressed), uncompressed_size=len(uncompressed)))
        self._statistics.chunk_count += 1
        builder.reset()
        return chunk + message_indexes

    def _end_bytes(self, data_end: int) -> bytes:
        """Data end, summary, summary offsets, footer and magic for data ending at ``data_end``."""
        data_end_record = _serialize(DataEnd(data_section_crc=0))
        summary_start = data_end + len(data_end_record)
        summary, offsets = b'', []
        groups = ((Opcode.SCHEMA, _serialize(*self._schemas.values())),
                  (Opcode.CHANNEL, _serialize(*self._channels.values())),
                  (Opcode.STATISTICS, _serialize(self._statistics)),
                  (Opcode.CHUNK_INDEX, bytes(self._chunk_indexes)),
                  (Opcode.METADATA_INDEX, _serialize(*self._metadata_indexes)))
        for opcode, group in groups:
            if group:
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + len(summary),
                                             group_length=len(group)))
                summary += group
        summary_offset_start = summary_start + len(summary)
        summary += _serialize(*offsets)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), zlib.crc32(summary))
        footer = _serialize(Footer(summary_start=summary_start,
                                   summary_offset_start=summary_offset_start, summary_crc=crc))
        return data_end_record + summary + footer + MAGIC

    def _commit(self, data: bytes) -> None:
        """Write ``data`` at the end of the data section followed by a new end, in one write."""
        new_data_end = self._data_end + len(data)
        end = self._end_bytes(new_data_end)
        remaining, offset = memoryview(data + end), self._data_end
        while remaining:
            # One call normally; a short write (disk full, file size limit) is retried so that
            # the second call raises the operating system's error.
            written = os.pwrite(self._open_fd(), remaining, offset)
            if written == 0:
                raise OSError(f'cannot write at byte {offset}: no progress')
            remaining, offset = remaining[written:], offset + written
        self._data_end = new_data_end
        new_size = new_data_end + len(end)
        if new_size < self._size:
            os.ftruncate(self._open_fd(), new_size)
        self._size = new_size
