"""The write policy: every file a command writes goes through this module.

A command writes only paths it created or files it can prove are its own:

- :func:`check_output` runs before any work, on each ``--out``, ``--log`` or ``--save``
  path. Nothing there: the nearest existing parent must be a writable directory. A
  directory, a device node, a FIFO or a socket is refused; so is the command's own
  input (the same file, or a file inside an input directory). An existing regular file
  is replaced only when its first bytes show it is the command's :class:`OutputKind`
  and ``force`` is given; anything else is refused with one line.
- :func:`place` is the one write: a complete, fsynced temporary file renamed onto its
  destination in one ``os.replace``, so readers see the old file or the whole new one.
  A symbolic link is written through (its target is replaced; the link stays), a
  special file is refused at that moment too.
- :func:`atomic_file` is :func:`place` as a context manager for code that writes a
  file in one go.
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ..errors import InputError

#: How many leading bytes of an existing file :class:`OutputKind` looks at.
HEAD_BYTES = 65536


@dataclass(frozen=True)
class OutputKind:
    """A kind of file a command writes: its name (for messages) and a test of its head.

    ``sniff(head)`` gets the first :data:`HEAD_BYTES` bytes of an existing file and
    says whether this command (or one like it) wrote it.
    """

    name: str
    sniff: Callable[[bytes], bool]

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("OutputKind.name must not be empty")


def special_kind(mode: int) -> str | None:
    """``"a directory"``, ``"a FIFO"``, ... for a non-regular ``st_mode``; None for a file."""
    if stat.S_ISREG(mode):
        return None
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def fsync_dir(path: Path) -> None:
    """Flush directory ``path``'s entries to disk (a no-op where directories cannot be)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_creatable(path: Path, what: str) -> None:
    """Raise :class:`InputError` (led by ``what``) unless the nearest existing ancestor
    of ``path`` is a directory this process can write in."""
    parent = Path(path).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{what}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{what}: cannot write in {parent} (permission denied)")


def destination(path: str | os.PathLike[str], what: str) -> Path:
    """The file a write to ``path`` lands on: ``path``, or a symbolic link's target.

    :class:`InputError` (led by ``what``) for a dangling link or a special file.
    """
    p = Path(path)
    if p.is_symlink():
        target = Path(os.path.realpath(p))
        if not target.exists():
            raise InputError(f"{what}: is a symbolic link to {target}, which does not exist")
        p = target
    try:
        mode = p.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        return p
    except OSError as exc:
        raise InputError(f"{what}: cannot inspect it ({exc.strerror or exc})") from None
    kind = special_kind(mode)
    if kind is not None:
        raise InputError(f"{what}: is {kind}; refusing to write there")
    return p


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(HEAD_BYTES)
    except OSError:
        return b""


def _inside(path: Path, folder: Path) -> bool:
    return folder.is_dir() and (path == folder or folder in path.parents)


def check_not_input(
    path: str | os.PathLike[str], what: str, inputs: Iterable[str | os.PathLike[str]]
) -> None:
    """:class:`InputError` (``what``: is the command's own input) where ``path`` is one of
    ``inputs``, or lies inside an input directory, links followed."""
    real = Path(os.path.realpath(path))
    for source in inputs:
        src = Path(os.path.realpath(source))
        if real == src or _inside(real, src):
            raise InputError(f"{what}: is the command's own input; refusing to write over it")


def check_distinct(path: str | os.PathLike[str], other: str | os.PathLike[str], what: str) -> None:
    """:class:`InputError` (``what``: is ``other``'s path too) where two outputs of one
    command are one file, links followed."""
    if os.path.realpath(path) == os.path.realpath(other):
        raise InputError(what)


def check_output(
    path: str | os.PathLike[str],
    flag: str,
    kind: OutputKind,
    *,
    force: bool = False,
    inputs: Iterable[str | os.PathLike[str]] = (),
    force_hint: str = "give --force to replace it",
) -> Path:
    """Check that ``flag path`` may be written; returns ``path``.

    Refused (:class:`InputError`, one line naming ``flag``, before any work): a
    directory or special file, a dangling link, one of ``inputs`` (or a file inside an
    input directory), an existing file that is not of ``kind``, and one of ``kind``
    unless ``force`` (the message then ends with ``force_hint``).
    """
    p = Path(path)
    what = f"{flag} {p}"
    target = destination(p, what)
    check_not_input(target, what, inputs)
    if not target.exists():
        check_creatable(target, what)
        return p
    if not os.access(target, os.W_OK) or not os.access(target.parent, os.W_OK | os.X_OK):
        raise InputError(f"{what}: cannot replace it (permission denied)")
    named = f"{'an' if kind.name[0].lower() in 'aeio' else 'a'} {kind.name}"
    if not kind.sniff(_head(target)):
        raise InputError(f"{what}: exists and is not {named}; refusing to replace it")
    if not force:
        raise InputError(f"{what}: exists ({named}); {force_hint}")
    return p


def temporary_beside(path: Path) -> Path:
    """A fresh hidden name in ``path``'s directory for the file that will replace it."""
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")


def place(tmp: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """Make the complete file ``tmp`` the file at ``path`` in one rename; the path written.

    ``tmp`` is fsynced, renamed onto :func:`destination` (a link's target) and the
    directory fsynced. A special file at ``path`` is refused and ``tmp`` removed.
    """
    tmp = Path(tmp)
    try:
        target = destination(path, str(path))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(target.parent)
    return target


@contextmanager
def atomic_file(path: str | os.PathLike[str], mode: str = "w", **open_args: Any) -> Iterator[IO]:
    """A file opened on a temporary name beside ``path``'s destination, :func:`place`-d
    onto it on success; on any exception the temporary file is removed and ``path`` is
    left as it was. ``mode`` is ``"w"`` or ``"wb"``; ``open_args`` go to :func:`open`.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    target = destination(path, str(path))
    tmp = temporary_beside(target)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
    try:
        with os.fdopen(fd, mode, **open_args) as f:
            yield f
            f.flush()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    place(tmp, target)
