"""Opening an input file: a regular file (or a directory where one is expected), bounded.

Before anything is read, :func:`check_input` looks at what is at the path with one
``stat`` (which never blocks): a FIFO, a device node (``/dev/zero``) or a socket is
refused with one line, so no read can wait for a writer for ever or run until memory
is gone; a file larger than the reader's bound is refused before it is read.
:func:`read_input` reads such a file, at most ``max_bytes`` of it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import InputError
from .atomic import special_kind

#: Largest text input (a calibration, a trajectory, a metadata.yaml): 64 MB.
MAX_TEXT_BYTES = 64 * 1024 * 1024


def check_input(
    path: str | os.PathLike[str], what: str, max_bytes: int | None = None, *, folder: bool = False
) -> os.stat_result:
    """The ``stat`` of the input ``path`` (``what`` leads errors); :class:`InputError`
    unless it is a regular file of at most ``max_bytes`` bytes (or, with ``folder``, a
    directory too). ``FileNotFoundError`` when nothing is there, for the caller's own
    message."""
    p = Path(path)
    st = p.stat()  # follows links; FileNotFoundError passes through
    if folder and stat.S_ISDIR(st.st_mode):
        return st
    kind = special_kind(st.st_mode)
    if kind is not None:
        raise InputError(f"{what} {p} is {kind}, not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputError(f"{what} {p} is {st.st_size} bytes, more than the {max_bytes} this reads")
    return st


def read_input(path: str | os.PathLike[str], what: str, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path`` (:func:`check_input`), at most ``max_bytes``
    even if it grows while being read; ``FileNotFoundError`` passes through."""
    size = check_input(path, what, max_bytes).st_size
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(path, flags)  # non-blocking: a FIFO swapped in meanwhile cannot hang
    chunks, total = [], 0
    with os.fdopen(fd, "rb") as f:  # reads what stat said (a read(n) allocates n bytes)
        while total <= max_bytes:
            chunk = f.read(min(max(size + 1 - total, 1 << 16), max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise InputError(f"{what} {path} is more than the {max_bytes} bytes this reads")
    return data


def read_text_input(
    path: str | os.PathLike[str], what: str, max_bytes: int = MAX_TEXT_BYTES
) -> str:
    """:func:`read_input` decoded as UTF-8 (``UnicodeDecodeError`` passes through)."""
    return read_input(path, what, max_bytes).decode("utf-8")
