"""A run log replayed into a rerun ``.rrd`` file, written whole or not at all.

:func:`save_rrd` is ``topo-nav replay --save`` and the demo's recording: the destination
checked before any work (:func:`prepare_rrd`), the recording written beside it, then the
rename, with the signals held from the rename to its report.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..files.atomic import place
from ..signals import stop_on_signals
from ._blueprint import blueprint
from .replay import log_run, recording
from .rundata import RunData, check_has_run, load_run, parse_seek


def prepare_rrd(out: str | os.PathLike[str]) -> Path:
    """Create a new, empty temporary file beside ``out`` for :func:`write_rrd`; its path.

    This checks the destination before any work: ``OSError`` naming ``out`` when the
    directory cannot be made or written, or ``out`` is a directory.
    """
    from ..files.atomic import destination, temporary_beside

    out = Path(out)
    if out.is_dir():
        raise IsADirectoryError(f"--save {out} is a directory; give a file name ending in .rrd")
    target = destination(out, f"--save {out}")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_beside(target)
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except OSError as exc:
        raise OSError(f"cannot write {out}: {exc.strerror or exc}") from exc
    return tmp


def write_rrd(path: str | os.PathLike[str], tmp: Path, out: Path, seek: str | None) -> RunData:
    """Replay the log at ``path`` into ``tmp`` (:func:`prepare_rrd`'s, for ``out``); returns
    the run. ``OSError`` naming ``out`` when rerun cannot write, ``InputError`` for no run."""
    run = check_has_run(load_run(path))
    where = parse_seek(seek, run) if seek else None
    rec = recording(run)
    try:
        rec.save(tmp, default_blueprint=blueprint(run, where))
        log_run(run, rec)
        rec.flush()
        rec.disconnect()
    except RuntimeError as exc:  # rerun's own I/O errors
        raise OSError(f"cannot write {out}: {exc}") from exc
    return run


def save_rrd(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    seek: str | None = None,
    placed: Callable[[RunData, bool], None] | None = None,
) -> RunData:
    """Replay the log at ``path`` into the ``.rrd`` file ``out`` (atomic); returns the run:
    :func:`prepare_rrd` (checks first), :func:`write_rrd`, then the rename; no temp left.

    A signal while the recording is written stops it, the old ``out`` as it was. The
    rename, and ``placed(run, caught)`` after it (a report of the file), run with SIGINT
    and SIGTERM held (:func:`~topo_nav.signals.stop_on_signals`): a signal then is only
    noted (``caught``), and the file stands written whole."""
    tmp = prepare_rrd(out)
    try:
        run = write_rrd(path, tmp, Path(out), seek)
        with stop_on_signals(lambda: None) as caught:
            place(tmp, out)
            if placed is not None:
                placed(run, bool(caught))
    finally:
        tmp.unlink(missing_ok=True)
    return run
