"""A map directory's crash-safe replacement: data generations and one atomic switch.

From format 3 a map directory holds ``map.json`` and one *generation* directory
``data-<pid>-<token>/`` with the arrays; ``map.json`` names it (``"data"``) and is the
only pointer. A save (:func:`begin`, then :func:`commit`):

1. creates the map directory if needed and a new generation beside the live one,
   writes every file there and fsyncs each file, the generation and the map directory;
2. writes ``.map.json.tmp-<pid>-<token>``, fsyncs it and ``os.replace``-s it onto
   ``map.json``, the one atomic switch, then fsyncs the directory;
3. removes what ``map.json`` no longer names: the generation it replaced, the files
   the old ``map.json`` named of a format 1 or 2 map it upgraded, and the debris of
   dead writers.

A process killed at any point leaves ``map.json`` naming a complete generation (the
old one or the new one). A save writes only inside generations it creates and onto
``map.json``, and removes only what it can prove is a map's own: a generation the
old ``map.json`` named, or a directory holding the marker file :data:`MARKER` (written
first into every new generation, naming it; the temporary ``map.json`` is written
inside the generation too). A user's own entry, even one named like a generation
(``data-2024-05``), is never touched. Debris carries its writer's process id; a later
save removes the debris of processes that are gone and leaves that of live ones
alone (a PID reused by another process keeps its debris until that process ends).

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
from ..files.atomic import check_creatable, fsync_dir, place

__all__ = ["check_creatable", "fsync_dir"]  # re-exported for the map's writers

#: Names of generations: ``data-<pid>-<token>``.
GENERATION = re.compile(r"data-(?P<pid>\d+)-(?P<token>[0-9a-f]+)")
#: The file every generation holds from its first moment: its own name, in ASCII.
MARKER = ".topo_nav-generation"
#: The temporary ``map.json`` of a save, inside its generation.
POINTER_TMP = ".map.json.tmp"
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
    ``"free"`` (an empty directory, or one holding only marked save debris,
    :func:`is_debris`), ``"map"`` (a topo_nav map). Anything else raises
    :class:`InputError` and nothing is written.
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
    others = sorted(p.name for p in path.iterdir() if not is_debris(p))
    if others:
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        raise InputError(
            f"{path}: holds files that are not a topo_nav map ({shown}); "
            "refusing to write a map there"
        )
    return "free"


def is_debris(path: Path) -> bool:
    """Whether ``path`` is a generation some save created: a real directory named like
    one that holds :data:`MARKER` naming it (a name alone proves nothing)."""
    if path.is_symlink() or not path.is_dir() or not GENERATION.fullmatch(path.name):
        return False
    try:
        with open(path / MARKER, "rb") as f:
            return f.read(256) == path.name.encode("ascii")
    except OSError:
        return False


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
    write_synced(gen / MARKER, lambda f: f.write(name.encode("ascii")))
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


def commit(root: Path, gen: Path, document: bytes) -> None:
    """Make ``document`` the map's ``map.json`` in one atomic switch (step 2 of a save);
    the temporary file is written inside the new generation ``gen``."""
    tmp = gen / POINTER_TMP
    write_synced(tmp, lambda f: f.write(document))
    reached("pointer-written")
    place(tmp, root / "map.json")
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

    ``live`` is the generation ``map.json`` names now (kept); ``mine`` are generations
    this process may remove whoever wrote them (the one the old ``map.json`` named, its
    own superseded one). Other entries go only when :func:`is_debris` proves them a
    save's: this process's unless one of its saves is writing it now, another
    process's when that process is gone. Returns the names removed.
    """
    mine = set(mine)
    with _IN_FLIGHT_LOCK:
        busy = set(_IN_FLIGHT)
    removed = []
    for p in root.iterdir():
        m = GENERATION.fullmatch(p.name)
        if m is None or p.name == live or p.is_symlink() or not p.is_dir():
            continue
        if p.name not in mine and not is_debris(p):
            continue
        pid = int(m["pid"])
        ours = pid == os.getpid() and p.name not in busy
        if p.name in mine or ours or not alive(pid):
            remove(p)
            removed.append(p.name)
    if removed:
        fsync_dir(root)
    return removed
