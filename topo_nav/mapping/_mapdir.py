"""A map directory's crash-safe replacement: data generations and one atomic switch.

From format 3 a map directory holds ``map.json`` and one *generation* directory
``data-<pid>-<token>/`` with the arrays; ``map.json`` names it (``"data"``) and is the
only pointer. A save (:func:`begin`, then :func:`commit`):

1. creates the map directory if needed and a new generation beside the live one,
   writes every file there and fsyncs each file, the generation and the map directory;
2. writes ``.map.json.tmp-<pid>-<token>``, fsyncs it and ``os.replace``-s it onto
   ``map.json``, the one atomic switch, then fsyncs the directory;
3. removes what ``map.json`` no longer names: the generation it replaced, the files
   of a format 1 or 2 map it upgraded, and the debris of dead writers.

A process killed at any point leaves ``map.json`` naming a complete generation (the
old one or the new one). Debris carries its writer's process id; a later save removes
the debris of processes that are gone and leaves that of live ones alone (a PID
reused by another process keeps its debris until that process ends).

:func:`target_kind` says what is at a path before anything is written, so a command
can refuse to write over a directory that is not a map.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import BinaryIO, Literal

from ..errors import InputError

#: Names of save debris (and of generations): ``data-<pid>-<token>``, ``.map.json.tmp-...``.
GENERATION = re.compile(r"data-(?P<pid>\d+)-(?P<token>[0-9a-f]+)")
DEBRIS = re.compile(r"(?:data|\.map\.json\.tmp)-(?P<pid>\d+)-(?P<token>[0-9a-f]+)")
#: The steps of a save, in order; :func:`reached` is called after each.
SAVE_STEPS = (
    "generation-created",
    "snapshots-written",
    "index-written",
    "keyframes-written",
    "generation-synced",
    "pointer-written",
    "switched",
    "switch-synced",
    "old-removed",
    "debris-removed",
)
_MARKER = re.compile(rb'"format"\s*:\s*"topo_nav\.map"')
#: Generations this process is writing now (its other debris is removable).
_IN_FLIGHT: set[str] = set()
_IN_FLIGHT_LOCK = threading.Lock()


def reached(step: str) -> None:
    """Called after each step of :data:`SAVE_STEPS` (crash tests kill the process here)."""


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (True where it cannot be told)."""
    if pid == os.getpid() or os.name == "nt":  # os.kill(pid, 0) terminates on Windows
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: it exists under another user
        return True
    return True


def check_creatable(path: Path, what: str) -> None:
    """Raise :class:`~topo_nav.errors.InputError` (its message led by ``what``) unless
    the nearest existing ancestor of ``path`` is a directory this process can write in."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{what}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{what}: cannot write in {parent} (permission denied)")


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


def write_synced(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Create the new file ``path``, fill it with ``write(file)`` and fsync it."""
    with open(path, "xb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def looks_like_map(root: Path) -> bool:
    """Whether ``root/map.json`` says it is a topo_nav map (its first 4 KB name the format)."""
    try:
        with open(root / "map.json", "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return bool(_MARKER.search(head))


def target_kind(path: Path) -> Literal["absent", "free", "map"]:
    """What is at ``path``, where a map is to be written.

    ``"absent"`` (nothing yet; the nearest existing parent is a writable directory),
    ``"free"`` (an empty directory, or one holding only save debris), ``"map"`` (a
    topo_nav map). Anything else raises :class:`InputError` and nothing is written.
    """
    path = Path(path)
    if path.is_symlink() and not path.exists():
        raise InputError(f"{path}: is a dangling symbolic link")
    if not path.exists():
        check_creatable(path, str(path))
        return "absent"
    if not path.is_dir():
        raise InputError(f"{path}: exists and is not a directory")
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write in it (permission denied)")
    if looks_like_map(path):
        return "map"
    others = sorted(p.name for p in path.iterdir() if not DEBRIS.fullmatch(p.name))
    if others:
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        raise InputError(
            f"{path}: holds files that are not a topo_nav map ({shown}); "
            "refusing to write a map there"
        )
    return "free"


def new_generation() -> str:
    """A fresh generation name, ``data-<this process's id>-<random hex>``."""
    return f"data-{os.getpid()}-{secrets.token_hex(4)}"


def begin(root: Path, name: str) -> Path:
    """Create ``root`` if needed and the new, empty generation ``name`` in it; its path."""
    if not root.exists():
        root.mkdir(parents=True, exist_ok=True)
        fsync_dir(root.parent)
    gen = root / name
    with _IN_FLIGHT_LOCK:
        _IN_FLIGHT.add(gen.name)
    gen.mkdir()
    return gen


def finish(gen: Path) -> None:
    """The save that :func:`begin` started with ``gen`` is over (committed or not)."""
    with _IN_FLIGHT_LOCK:
        _IN_FLIGHT.discard(gen.name)


def sync_tree(top: Path) -> None:
    """fsync every directory under ``top`` (files were synced when written) and ``top``."""
    for d in sorted((p for p in top.rglob("*") if p.is_dir()), reverse=True):
        fsync_dir(d)
    fsync_dir(top)


def commit(root: Path, document: bytes) -> None:
    """Make ``document`` the map's ``map.json`` in one atomic switch (steps 2 of a save)."""
    tmp = root / f".map.json.tmp-{os.getpid()}-{secrets.token_hex(4)}"
    write_synced(tmp, lambda f: f.write(document))
    reached("pointer-written")
    try:
        os.replace(tmp, root / "map.json")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    reached("switched")
    fsync_dir(root)
    reached("switch-synced")


def remove(path: Path) -> None:
    """Delete the file or directory tree ``path`` (gone already is fine)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def remove_debris(root: Path, live: str | None, mine: Iterable[str]) -> list[str]:
    """Remove the generations and temporary files in ``root`` that no save needs.

    ``live`` is the generation ``map.json`` names now (kept); ``mine`` are names this
    process may remove whoever wrote them (the generation a save replaced, its own
    superseded one). This process's other debris goes unless one of its saves is
    writing it now; another process's when that process is gone. Returns the names
    removed.
    """
    mine = set(mine)
    with _IN_FLIGHT_LOCK:
        busy = set(_IN_FLIGHT)
    removed = []
    for p in root.iterdir():
        m = DEBRIS.fullmatch(p.name)
        if m is None or p.name == live:
            continue
        pid = int(m["pid"])
        ours = pid == os.getpid() and p.name not in busy
        if p.name in mine or ours or not alive(pid):
            remove(p)
            removed.append(p.name)
    if removed:
        fsync_dir(root)
    return removed
