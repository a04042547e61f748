"""A dependency-free progress bar for long work, shown only on a terminal."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar("T")


def progress(
    items: Iterable[T],
    total: int | None = None,
    label: str = "",
    enabled: bool = True,
    stream: TextIO | None = None,
) -> Iterator[T]:
    """Yield ``items`` while drawing a bar on ``stream`` (stderr) when it is a terminal.

    Quiet when ``enabled`` is false (``--json`` mode) or the stream is not a TTY, so
    logs and pipes stay clean.
    """
    out = stream if stream is not None else sys.stderr
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    show = enabled and out.isatty()
    start = time.monotonic()
    last = 0.0
    done = 0
    for item in items:
        yield item
        done += 1
        now = time.monotonic()
        if show and (now - last > 0.1 or done == total):
            last = now
            rate = done / max(now - start, 1e-9)
            if total:
                filled = int(30 * done / total)
                bar = "#" * filled + "-" * (30 - filled)
                eta = (total - done) / rate if rate > 0 else 0.0
                out.write(f"\r{label} [{bar}] {done}/{total} {rate:5.1f}/s eta {eta:4.0f}s")
            else:
                out.write(f"\r{label} {done} {rate:5.1f}/s")
            out.flush()
    if show:
        out.write("\n")
        out.flush()
