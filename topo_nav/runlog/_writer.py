"""``RunLog``: an ``Observer`` that writes a run's records to one MCAP file.

ROS 2 profile, ``ros2msg`` schemas, CDR messages in zstd chunks (the file, profile and
schemas through ``mcap_ros2.writer.Writer``; the CDR bytes from :mod:`topo_nav.ros2.cdr`, which
writes numeric arrays in one go and gives the same bytes as ``mcap_ros2``).
Crash safety: the current chunk is closed and the file flushed to the OS at least
every ``flush_interval`` seconds (a background thread
does it when records stop coming), so a process killed mid-run leaves a file from
which everything but the last fraction of a second reads back. Atomicity: the log is
written as ``<name>.partial.mcap`` beside the final path and renamed to it once the
summary and footer are written, so the final name only ever holds a complete file.
Concurrency: the partial file is created exclusively (``O_EXCL``; another run's partial
file is never opened), and a ``unique`` log (the default names under ``runs/``) is
moved into place with a hard link that fails rather than replace another run's log,
taking the next free name ``<stem>-2.mcap``, ``-3`` ... instead. Signals: SIGINT and
SIGTERM are held back while a record or the summary is being written, so an interrupt
never leaves a half-written record behind.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from ..files.atomic import OutputKind, fsync_dir, place
from ..records import EventRecord, Record
from ..ros2.cdr import cdr
from ..ros2.messages import schema_text
from ..signals import install_deferral, remove_deferral, signals_held
from ..version import package_version
from ._append import appender
from ._clock import LogSetup, RunClock
from ._messages import Message, finish_messages, json_default, messages_from_record

#: Name of the MCAP metadata record that describes the run.
RUN_METADATA = "topo_nav.run"
#: Name of the metadata record written when the log is closed cleanly.
END_METADATA = "topo_nav.end"
#: The first bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: A run log of topo_nav: an MCAP file whose first record after the header is the
#: :data:`RUN_METADATA` record (so its name lies within the file's first bytes).
RUN_LOG = OutputKind(
    "topo-nav run log", lambda head: head.startswith(MCAP_MAGIC) and RUN_METADATA.encode() in head
)


def partial_path(path: Path, n: int = 1) -> Path:
    """Where the log of ``path`` lives until it is complete: ``<stem>.partial.mcap``.

    ``n > 1`` gives the names used when that one is taken: ``<stem>.partial-<n>.mcap``.
    """
    tag = "partial" if n == 1 else f"partial-{n}"
    return path.with_name(f"{path.stem}.{tag}{path.suffix or '.mcap'}")


def numbered_path(path: Path, n: int) -> Path:
    """``path`` for ``n == 1``, else ``<stem>-<n><suffix>`` beside it."""
    return path if n == 1 else path.with_name(f"{path.stem}-{n}{path.suffix}")


def _create_exclusive(path: Path) -> Any:
    """Open a new file at ``path`` for writing; ``FileExistsError`` if one is there."""
    return open(path, "xb")  # O_CREAT | O_EXCL


def _link_into_place(src: Path, dst: Path) -> None:
    """Give ``src``'s file the name ``dst`` without ever replacing a file at ``dst``.

    ``FileExistsError`` when ``dst`` exists. Filesystems without hard links fall back
    to a rename after an existence check.
    """
    try:
        os.link(src, dst)
    except FileExistsError:
        raise
    except OSError:
        if dst.exists():
            raise FileExistsError(dst) from None
        place(src, dst)
        return
    src.unlink()


_STATUS = {True: "interrupted", False: "error"}  # a run's end status, stopped by its user or not


class RunLog:
    """Write a run to ``path`` (MCAP); a context manager and an ``Observer``.

    Parameters
    ----------
    path : path-like
        The final file. Parent directories are created.
    command : str
        The command's name, e.g. ``"sim homing"``.
    argv : list of str
        The command line (``sys.argv``), kept so the run can be repeated.
    config : dict
        The whole configuration, stored as JSON (numpy values and paths converted).
    seed : int or None
        The run's random seed.
    flush_interval : float
        Longest time in seconds a written record stays buffered in memory.
    chunk_size : int
        MCAP chunk size in bytes (a chunk is also closed at every flush).
    unique : bool
        ``path`` is a name to start from, not a promise: when it (or its partial
        file) is taken by another run, the log goes to ``<stem>-2.mcap``, ``-3`` ...,
        and it never replaces an existing file (:attr:`path` says where it went).
        Without it, the finished log replaces a file at ``path``.
    setup : LogSetup or None
        The robot's kinematics, cycle time and camera (for ``/cmd_vel``,
        ``CameraInfo`` and ``/tf_static``); defaults: holonomic, the stamps' gaps, an
        uncalibrated camera.

    Examples
    --------
    >>> with RunLog("runs/x.mcap", command="sim homing", argv=[], config={}, seed=1) as log:
    ...     loop(observer=log)  # doctest: +SKIP
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        command: str,
        argv: Sequence[str],
        config: dict[str, Any],
        seed: int | None,
        flush_interval: float = 0.5,
        chunk_size: int = 4 * 1024 * 1024,
        unique: bool = False,
        setup: LogSetup | None = None,
    ) -> None:
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer

        if flush_interval <= 0:
            raise ValueError(f"flush_interval must be > 0 s, got {flush_interval}")
        self._unique = bool(unique)
        self._requested = Path(path)
        self._requested.parent.mkdir(parents=True, exist_ok=True)
        self._n = 1
        self.path, self.partial_path, self._file = self._claim()  # closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap = self._writer._writer  # the underlying mcap.writer.Writer
        self._finalize_chunk = getattr(self._mcap, "_Writer__finalize_chunk", None)
        self._append = appender(self._mcap, self._finalize_chunk)
        self._schemas: dict[str, Any] = {}
        self._channels: dict[str, int] = {}
        self._t0_ns = time.time_ns()
        self._clock = RunClock(setup=setup or LogSetup(), start_ns=self._t0_ns)
        self._lock = threading.Lock()
        self._dirty = False
        self._closed = False
        self._last_flush = time.monotonic()
        self._flush_interval = float(flush_interval)
        self.messages = 0
        config_json = json.dumps(config, default=json_default, sort_keys=True)
        self._writer.add_metadata(
            RUN_METADATA,
            {
                "command": command,
                "argv": json.dumps(list(argv)),
                "command_line": shlex.join(argv),
                "config": config_json,
                "seed": "" if seed is None else str(int(seed)),
                "version": package_version(),
                "start_time_ns": str(self._t0_ns),
                "start_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "python": platform.python_version(),
                "host": platform.node(),
            },
        )
        self._file.flush()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._flush_loop, name="runlog-flush", daemon=True)
        install_deferral()
        self._thread.start()

    def _claim(self) -> tuple[Path, Path, Any]:
        """Create this run's partial file exclusively; ``(final, partial, file)``."""
        while True:
            if self._unique:
                final = numbered_path(self._requested, self._n)
                partial = partial_path(final)
            else:
                final, partial = self._requested, partial_path(self._requested, self._n)
            try:
                file = _create_exclusive(partial)
            except FileExistsError:
                self._n += 1
                continue
            if self._unique and final.exists():  # a finished run has the name
                file.close()
                partial.unlink()
                self._n += 1
                continue
            return final, partial, file

    def _move_into_place(self) -> None:
        if not self._unique:
            place(self.partial_path, self.path)
            return
        while True:
            try:
                _link_into_place(self.partial_path, self.path)
                return
            except FileExistsError:  # taken meanwhile (another run's --log)
                self._n += 1
                self.path = numbered_path(self._requested, self._n)

    # -- Observer -----------------------------------------------------------------
    def __call__(self, record: Record) -> None:
        """Write one record (its messages, all stamped with the record's run time)."""
        with signals_held(), self._lock:
            if self._closed:
                raise ValueError(f"run log {self.path} is closed")
            log_time, messages = messages_from_record(record, self._clock)
            self._write_locked(log_time, messages)
            self._dirty = True
            if time.monotonic() - self._last_flush >= self._flush_interval:
                self._flush_locked()

    def _write_locked(self, log_time: int, messages: list[Message]) -> None:
        for topic, datatype, msg in messages:
            at = log_time
            if "@" in topic:  # a message that belongs to an earlier log time
                topic, _, earlier = topic.partition("@")
                at = int(earlier)
            channel = self._channels.get(topic)
            if channel is None:
                schema = self._schemas.get(datatype)
                if schema is None:
                    schema = self._writer.register_msgdef(datatype, schema_text(datatype))
                    self._schemas[datatype] = schema
                channel = self._mcap.register_channel(
                    topic=topic, message_encoding="cdr", schema_id=schema.id
                )
                self._channels[topic] = channel
            if self._append is not None:
                self._append(channel, at, cdr(datatype, msg))
            else:
                self._mcap.add_message(
                    channel_id=channel, log_time=at, data=cdr(datatype, msg), publish_time=at
                )
        self.messages += len(messages)

    # -- flushing -----------------------------------------------------------------
    def flush(self) -> None:
        """Close the current chunk and hand the file's bytes to the OS."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        if self._dirty and self._finalize_chunk is not None:
            self._finalize_chunk()
        self._file.flush()
        self._dirty = False
        self._last_flush = time.monotonic()

    def _flush_loop(self) -> None:
        while not self._stop.wait(self._flush_interval / 2):
            with self._lock:
                if self._closed:
                    return
                if self._dirty and time.monotonic() - self._last_flush >= self._flush_interval:
                    self._flush_locked()

    # -- closing ------------------------------------------------------------------
    def close(self, error: BaseException | None = None) -> Path:
        """Finish the file (summary, footer), rename it into place; returns the path.

        With ``error`` (the run failed), an error event is logged first: the log of a
        failed run is still complete. A run stopped by its user (Ctrl-C, SIGTERM) ends
        with the status ``interrupted`` and a warning, not an error.
        """
        if self._closed:
            return self.path
        stopped = isinstance(error, KeyboardInterrupt)
        if error is not None:
            text = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
            text = (str(error) or "interrupted (SIGINT, Ctrl-C)") if stopped else text
            stamp = max(self._clock.last - self._clock.offset, 0.0)
            level = "warn" if stopped else "error"
            self(EventRecord(stamp=stamp, kind="run_end", text=text, level=level))
        self._stop.set()
        self._thread.join()
        try:
            with signals_held(), self._lock:
                self._write_locked(*finish_messages(self._clock))
                self._closed = True
                self._writer.add_metadata(
                    END_METADATA,
                    {
                        "messages": str(self.messages),
                        "end_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                        "status": _STATUS[stopped] if error is not None else "ok",
                    },
                )
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
                self._file.close()
                self._move_into_place()
                fsync_dir(self.path.parent)
        finally:
            remove_deferral()
        return self.path

    def __enter__(self) -> RunLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(exc)
