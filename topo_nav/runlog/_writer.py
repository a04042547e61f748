"""``RunLog``: an ``Observer`` that writes a run's records to one MCAP file.

ROS 2 profile, ``ros2msg`` schemas, CDR messages in zstd chunks (the file, profile and
schemas through ``mcap_ros2.writer.Writer``; the CDR bytes from :mod:`._cdr`, which
writes numeric arrays in one go and gives the same bytes as ``mcap_ros2``).
Crash safety: the current chunk is closed and the file flushed to the OS at least
every ``flush_interval`` seconds (a background thread
does it when records stop coming), so a process killed mid-run leaves a file from
which everything but the last fraction of a second reads back. Atomicity: the log is
written as ``<name>.partial.mcap`` beside the final path and renamed to it once the
summary and footer are written, so the final name only ever holds a complete file.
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

from ..records import EventRecord, Record
from ._cdr import encode
from ._messages import RunClock, json_default, messages_from_record
from ._schemas import schema_text

#: Name of the MCAP metadata record that describes the run.
RUN_METADATA = "topo_nav.run"
#: Name of the metadata record written when the log is closed cleanly.
END_METADATA = "topo_nav.end"


def package_version() -> str:
    """The installed ``topo-nav`` version, or "unknown"."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("topo-nav")
    except PackageNotFoundError:
        return "unknown"


def partial_path(path: Path) -> Path:
    """Where the log of ``path`` lives until it is complete: ``<stem>.partial.mcap``."""
    return path.with_name(f"{path.stem}.partial{path.suffix or '.mcap'}")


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
    ) -> None:
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer

        if flush_interval <= 0:
            raise ValueError(f"flush_interval must be > 0 s, got {flush_interval}")
        self.path = Path(path)
        self.partial_path = partial_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.partial_path, "wb")  # closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap = self._writer._writer  # the underlying mcap.writer.Writer
        self._finalize_chunk = getattr(self._mcap, "_Writer__finalize_chunk", None)
        self._schemas: dict[str, Any] = {}
        self._channels: dict[str, int] = {}
        self._clock = RunClock()
        self._t0_ns = time.time_ns()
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
        self._thread.start()

    # -- Observer -----------------------------------------------------------------
    def __call__(self, record: Record) -> None:
        """Write one record (its messages, all stamped with the record's run time)."""
        with self._lock:
            if self._closed:
                raise ValueError(f"run log {self.path} is closed")
            t, messages = messages_from_record(record, self._clock)
            log_time = self._t0_ns + round(t * 1e9)
            for topic, datatype, msg in messages:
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
                self._mcap.add_message(
                    channel_id=channel,
                    log_time=log_time,
                    data=encode(datatype, msg),
                    publish_time=log_time,
                )
            self.messages += len(messages)
            self._dirty = True
            if time.monotonic() - self._last_flush >= self._flush_interval:
                self._flush_locked()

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
        failed run is still complete.
        """
        if self._closed:
            return self.path
        if error is not None:
            text = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
            stamp = max(self._clock.last - self._clock.offset, 0.0)
            self(EventRecord(stamp=stamp, kind="run_end", text=text, level="error"))
        self._stop.set()
        self._thread.join()
        with self._lock:
            self._closed = True
            self._writer.add_metadata(
                END_METADATA,
                {
                    "messages": str(self.messages),
                    "end_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    "status": "error" if error is not None else "ok",
                },
            )
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self.partial_path, self.path)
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
