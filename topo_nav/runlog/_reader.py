"""Read a run log back, complete or torn (a crash leaves no summary or footer).

The file is read as a stream, record by record, so a log cut off mid-chunk yields
every complete chunk before the cut and then stops, with :attr:`RunLogReader.truncated`
set. A chunk whose bytes were damaged (its CRC fails, or it does not decompress) is
skipped and the chunks after it read on, with ``truncated`` set and a warning. No
index is needed, so a file without a summary reads like any other. A file
whose first record after the magic bytes is not a valid MCAP header is not a torn
log but not MCAP at all: ``InputError``.
"""

from __future__ import annotations

import glob
import json
import os
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..files.inputs import check_input
from ._writer import END_METADATA, RUN_METADATA

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Opcode of the MCAP Header record, the first record of every MCAP file.
OP_HEADER = 0x01
#: Longest plausible Header record (two short strings: profile and library).
HEADER_MAX = 1 << 16


def check_mcap(path: str | os.PathLike[str]) -> Path:
    """``path`` if it is an existing MCAP file; ``InputError`` naming the problem if not."""
    p = Path(path)
    if not p.exists():
        hint = ""
        left = sorted(p.parent.glob(f"{glob.escape(p.stem)}.partial*{glob.escape(p.suffix)}"))
        if left:
            hint = f" (a crashed run left {left[0]})"
        raise InputError(f"{p}: no such file{hint}")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, not an MCAP file")
    check_input(p, "run log")  # a FIFO would block the open, /dev/zero never end
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC) + 9)
    if len(head) == 0:
        raise InputError(f"{p}: empty file, not an MCAP log")
    if head[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise InputError(f"{p}: not an MCAP file (bad magic bytes)")
    rest = head[len(MCAP_MAGIC) :]  # a log cut inside its header is torn, not junk
    if rest and rest[0] != OP_HEADER:
        raise InputError(f"{p}: not a readable MCAP file (no header record after the magic)")
    if len(rest) == 9 and int.from_bytes(rest[1:], "little") > HEADER_MAX:
        raise InputError(f"{p}: not a readable MCAP file (its header record is corrupt)")
    return p


def _summary_definitions(f: Any) -> tuple[dict[int, Any], dict[int, Any]]:
    """The schemas and channels of a complete file's summary, by id (none for a torn
    file, which has no summary): a chunk skipped as damaged may have held the only
    definition of a channel whose messages the chunks after it carry. ``f`` is left at
    its start."""
    from mcap.reader import make_reader

    try:
        summary = make_reader(f).get_summary()
    except Exception:  # no summary (a cut file), or a damaged one: stream as it is
        summary = None
    finally:
        f.seek(0)
    if summary is None:
        return {}, {}
    return dict(summary.schemas), dict(summary.channels)


class RunLogReader:
    """Iterate ``(topic, log_time_ns, message)`` over a run log, in file order.

    ``message`` is the decoded ROS 2 message (attributes named like the fields).
    After the iteration, :attr:`truncated` says whether the file ended early and
    :attr:`warning` says so in one line; :attr:`metadata` holds the MCAP metadata
    records by name (``"topo_nav.run"``: command, argv, config JSON, seed, version).
    Iterating again reads the file again.
    """

    def __init__(self, path: str | os.PathLike[str], topics: Collection[str] | None = None) -> None:
        self.path = check_mcap(path)
        self.topics = None if topics is None else frozenset(topics)
        self.truncated = False
        self.warning: str | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.profile: str | None = None
        self.messages = 0  # yielded (of ``topics``)
        self.read = 0  # message records read whose channel is known, of every topic
        self.damaged = 0  # chunks skipped: their bytes do not match their CRC

    def __iter__(self) -> Iterator[tuple[str, int, Any]]:
        from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
        decoders: dict[int, Any] = {}
        self.truncated = False
        self.warning = None
        self.metadata = {}
        self.messages = 0
        self.read = 0
        self.damaged = 0
        complete = False
        with open(self.path, "rb") as f:
            schemas, channels = _summary_definitions(f)  # in case a damaged chunk held some
            for record in self._records(f):
                if isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:  # defined in no record read: of no use
                        continue
                    self.read += 1
                    if self.topics is not None and channel.topic not in self.topics:
                        continue
                    decode = decoders.get(channel.id)
                    if decode is None:
                        decode = factory.decoder_for(
                            channel.message_encoding, schemas.get(channel.schema_id)
                        )
                        if decode is None:
                            continue
                        decoders[channel.id] = decode
                    try:
                        msg = decode(record.data)
                    except Exception as exc:  # a damaged record: stop, like a cut
                        self._torn(exc, f"a damaged {channel.topic} message")
                        return
                    self.messages += 1
                    yield channel.topic, record.log_time, msg
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Header):
                    self.profile = record.profile
                elif isinstance(record, Footer):
                    complete = True
        if self.truncated:
            return
        if not complete:
            self._torn(None)
        elif self.damaged:
            self.truncated = True  # not the whole run: JSON and replay say so
            self.warning = (
                f"{self.path}: log is damaged: skipped {self.damaged} chunk(s) whose bytes "
                f"fail their CRC or do not decompress. Read the {self.read} messages of "
                "the others."
            )

    def _records(self, f: Any) -> Iterator[Any]:
        """The file's records in order, chunks opened; a damaged chunk (its CRC does not
        match, or it does not decompress) is skipped and counted in :attr:`damaged`, the
        file's other chunks read on; a cut or other damage ends it (:meth:`_torn`)."""
        from mcap.exceptions import EndOfFile, UnsupportedCompressionError
        from mcap.records import Chunk, Header
        from mcap.stream_reader import StreamReader, breakup_chunk

        records = StreamReader(f, emit_chunks=True, record_size_limit=1 << 30).records
        first = True
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except EndOfFile as exc:  # the torn end of a crashed run
                self._torn(exc)
                return
            except Exception as exc:  # a record cut short (or damaged) outside a chunk
                if first:
                    raise InputError(
                        f"{self.path}: not a readable MCAP file: its header record is "
                        f"corrupt ({type(exc).__name__})"
                    ) from exc
                self._torn(exc)
                return
            if first and not isinstance(record, Header):
                raise InputError(
                    f"{self.path}: not a readable MCAP file: it starts with a "
                    f"{type(record).__name__} record, not a header"
                )
            first = False
            if not isinstance(record, Chunk):
                yield record
                continue
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except UnsupportedCompressionError as exc:  # not damage: a missing package
                raise InputError(f"{self.path}: cannot read its chunks: {exc}") from exc
            except Exception:  # zstd, lz4 or CRC errors: this chunk's bytes are damaged
                self.damaged += 1
                continue
            yield from inner

    def _torn(self, exc: BaseException | None, what: str = "") -> None:
        self.truncated = True
        why = f" ({type(exc).__name__})" if exc is not None else ""
        if self.damaged:
            why += f", after {self.damaged} damaged chunk(s) skipped"
        if what:
            self.warning = (
                f"{self.path}: log is damaged at {what}{why}. "
                f"Read the {self.read} messages before it."
            )
            return
        self.warning = (
            f"{self.path}: log is truncated{why}, a crashed run? "
            f"Read the {self.read} messages before the cut."
        )

    @property
    def run_info(self) -> dict[str, Any]:
        """The run's metadata with JSON fields decoded (after an iteration)."""
        meta = dict(self.metadata.get(RUN_METADATA, {}))
        for key in ("argv", "config"):
            if key in meta:
                try:
                    meta[key] = json.loads(meta[key])
                except ValueError:
                    pass
        meta["seed"] = int(meta["seed"]) if meta.get("seed") else None
        meta["complete"] = END_METADATA in self.metadata and not self.truncated
        return meta


def read_run_log(
    path: str | os.PathLike[str], topics: Collection[str] | None = None
) -> RunLogReader:
    """A reader over a run log: iterate it for ``(topic, log_time_ns, message)``.

    ``topics`` restricts the messages to those topics (the others are not decoded).
    Works on complete and on truncated files; ``InputError`` (one line) for a missing
    file or one that is not MCAP. See :class:`RunLogReader`.
    """
    return RunLogReader(path, topics)
