"""Write a file so that readers see the old one or the whole new one, never a part."""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def atomic_file(path: str | os.PathLike[str], mode: str = "w", **open_args: Any) -> Iterator[IO]:
    """A file opened on a temporary name beside ``path``, renamed onto it on success.

    The data is flushed and fsynced before the one ``os.replace``; on any exception
    the temporary file is removed and ``path`` is left as it was. ``mode`` is ``"w"``
    or ``"wb"``; ``open_args`` go to :func:`open` (``newline=""`` for CSV).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
    try:
        with os.fdopen(fd, mode, **open_args) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
