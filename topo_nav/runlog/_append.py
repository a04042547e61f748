"""Append a message to ``mcap.writer.Writer``'s open chunk in one step.

``Writer.add_message`` builds a ``Message`` record and writes it field by field
(about 5 us a message, a dozen messages a cycle). :class:`ChunkAppender` does the
same bookkeeping (file statistics, the chunk's time range and message index) and
writes the record with one ``struct.pack``: the same bytes. It works on the writer's
private state, so it is used only when that state has the expected shape (``mcap``
1.x, chunked); otherwise :func:`appender` returns None and the log calls
``add_message``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

#: MCAP Message record: opcode, record length, channel id, sequence, log and publish time.
_MESSAGE = struct.Struct("<BQHIQQ")
_OPCODE_MESSAGE = 0x05
_FIELDS = 2 + 4 + 8 + 8  # the record's fields before its data


class ChunkAppender:
    """``add_message(channel, log_time, data)`` for a chunked ``mcap.writer.Writer``."""

    def __init__(self, writer: Any, finalize: Callable[[], None]) -> None:
        from mcap.records import MessageIndex

        self._stats = writer._Writer__statistics
        self._chunk = writer._Writer__chunk_builder
        self._size = int(writer._Writer__chunk_size)
        self._finalize = finalize
        self._index = MessageIndex

    def __call__(self, channel: int, log_time: int, data: bytes) -> None:
        stats, chunk = self._stats, self._chunk
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel] += 1
        stats.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel)
        if index is None:
            index = chunk.message_indices[channel] = self._index(channel_id=channel, records=[])
        buf = chunk.record_writer._buffer  # replaced by a new one at every chunk's end
        index.records.append((log_time, buf.tell()))
        chunk.num_messages += 1
        buf.write(
            _MESSAGE.pack(_OPCODE_MESSAGE, _FIELDS + len(data), channel, 0, log_time, log_time)
        )
        buf.write(data)
        if buf.tell() > self._size:
            self._finalize()


def appender(writer: Any, finalize: Callable[[], None] | None) -> ChunkAppender | None:
    """A :class:`ChunkAppender` for ``writer``, or None if its state is not as expected."""
    names = ("_Writer__statistics", "_Writer__chunk_builder", "_Writer__chunk_size")
    if finalize is None or not all(hasattr(writer, n) for n in names):
        return None
    chunk = writer._Writer__chunk_builder
    stats = writer._Writer__statistics
    need_chunk = ("num_messages", "message_start_time", "message_end_time", "message_indices")
    if chunk is None or not all(hasattr(chunk, n) for n in need_chunk):
        return None
    if not hasattr(getattr(chunk, "record_writer", None), "_buffer"):
        return None
    if not all(hasattr(stats, n) for n in ("message_count", "channel_message_counts")):
        return None
    return ChunkAppender(writer, finalize)
