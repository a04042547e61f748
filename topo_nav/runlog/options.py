"""Command-line glue: ``--log PATH`` / ``--no-log`` and the run log a command opens.

Every command that runs the robot or builds a map does::

    from topo_nav.runlog import add_log_arguments, open_run_log

    def register(subparsers):
        p = subparsers.add_parser("follow", ...)
        ...
        add_log_arguments(p)
        p.set_defaults(func=run)

    def run(args):
        config = {...}  # everything needed to repeat the run (JSON-able)
        with open_run_log(args, "follow", config, args.seed) as observer:
            result = follow_route(..., observer=observer)

``observer`` is a :class:`LazyRunLog` (it has ``.path``; the file is created at the
first record) or, with ``--no-log``, :func:`topo_nav.records.ignore`.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from ..records import Observer, Record, ignore

RUNS_DIR = Path("runs")
log = logging.getLogger(__name__)


def default_log_path(command: str, runs_dir: Path = RUNS_DIR) -> Path:
    """``runs/<UTC time>-<command>.mcap``, e.g. ``runs/20261214T034012Z-sim-homing.mcap``.

    A name free at the time of the call; concurrent runs can still pick the same one,
    so write it with ``RunLog(path, unique=True)``, which moves on to ``-2``, ``-3``...
    """
    from ._writer import partial_path

    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    name = "-".join(command.split()) or "run"
    path = runs_dir / f"{stamp}-{name}.mcap"
    n = 1
    while path.exists() or partial_path(path).exists():  # two runs in one second
        n += 1
        path = runs_dir / f"{stamp}-{name}-{n}.mcap"
    return path


def add_log_arguments(parser: argparse.ArgumentParser, opt_in: bool = False) -> None:
    """Add ``--log PATH`` and ``--no-log`` to a command's parser.

    A run (a robot's, a map's teach run) is logged under ``runs/`` unless ``--no-log``;
    an ``opt_in`` command (one that changes a file rather than runs: ``map label``) only
    with ``--log PATH``, its ``--no-log`` the default (kept for the scripts that give it).
    """
    group = parser.add_argument_group("run log")
    ex = group.add_mutually_exclusive_group()
    ex.add_argument(
        "--log",
        metavar="PATH",
        type=log_file,
        default=None,
        help="write an MCAP log of the change here (none by default)"
        if opt_in
        else "write the run's MCAP log here (default: runs/<UTC time>-<command>.mcap)",
    )
    ex.add_argument(
        "--no-log",
        action="store_true",
        help="write no log (the default)" if opt_in else "do not write a run log",
    )
    if opt_in:
        parser.set_defaults(no_log=True)
    if "--force" not in parser._option_string_actions:  # a command's own --force covers it
        group.add_argument(
            "--force", action="store_true", help="replace the earlier topo-nav run log at --log"
        )


def log_file(text: str) -> Path:
    """``--log``'s argparse type: a file's path; one written as a directory's (ending in
    a slash, which ``Path`` would drop) is refused, not written as a file of that name."""
    if text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(
            f"{text} names a directory; give a file name such as {text.rstrip('/' + os.sep)}"
            "/run.mcap"
        )
    return Path(text)


def check_log_path(
    path: Path, force: bool = False, inputs: Iterable[Any] = (), force_hint: str | None = None
) -> Path:
    """``path`` if a log can be written there; ``InputError`` naming ``--log`` if not.

    Runs before the command does any work, under the write policy
    (:func:`topo_nav.files.atomic.check_output`): a directory, a special file, one of the
    command's ``inputs``, a file that is not a topo-nav run log, and (without
    ``force``) an earlier run log are refused up front, not after the run.
    """
    from ..errors import InputError
    from ..files.atomic import check_output
    from ._writer import RUN_LOG

    path = Path(path)
    if path.is_dir():
        raise InputError(f"--log {path} is a directory; give a file name such as {path}/run.mcap")
    hint = {} if force_hint is None else {"force_hint": force_hint}
    return check_output(path, "--log", RUN_LOG, force=force, inputs=inputs, **hint)


def command_inputs(args: argparse.Namespace) -> list[Path]:
    """The files and directories a command reads (``--map``, ``--bag``, images...)."""
    found: list[Path] = []
    for name in ("map", "bag", "images", "sequence", "camera", "log_in"):
        value = getattr(args, name, None)
        for v in value if isinstance(value, list | tuple) else [value]:
            if isinstance(v, str | Path) and Path(v).exists():
                found.append(Path(v))
    return found


class LazyRunLog:
    """An ``Observer`` that opens its :class:`~topo_nav.runlog.RunLog` at the first record.

    A command that fails on its flags before it emits anything leaves no file (and no
    ``runs/`` directory) behind. :attr:`path` is ``None`` until the log is opened.
    """

    def __init__(self, path: Path, unique: bool, **kwargs: Any) -> None:
        self._where = Path(path)
        self._unique = unique
        self._kwargs = kwargs
        self.run: Any = None

    @property
    def path(self) -> Path | None:
        return None if self.run is None else self.run.path

    def open(self) -> Any:
        """The underlying ``RunLog`` (opened now if it was not yet)."""
        if self.run is None:
            from ._writer import RunLog

            self.run = RunLog(self._where, unique=self._unique, **self._kwargs)
        return self.run

    def __call__(self, record: Record) -> None:
        (self.run or self.open())(record)

    def flush(self) -> None:
        if self.run is not None:
            self.run.flush()

    def close(self, error: BaseException | None = None) -> Path | None:
        """Finish the log. A run that failed before writing anything leaves no file;
        one that succeeded without records gets a log holding just its metadata."""
        if self.run is None:
            if error is not None:
                return None
            self.open()
        return self.run.close(error)


@contextlib.contextmanager
def open_run_log(
    args: argparse.Namespace,
    command: str,
    config: dict[str, Any],
    seed: int | None,
    setup: Any = None,
) -> Iterator[Observer]:
    """Open the run log ``args`` asks for; yield the ``Observer`` to pass to the loop.

    With ``--no-log`` (an opt-in command's default, :func:`add_log_arguments`) and no
    ``--log`` it yields :func:`topo_nav.records.ignore` and writes nothing.
    Otherwise it yields a :class:`LazyRunLog` (it has ``.path``) on ``--log`` or a
    unique default path under ``runs/``: ``--log`` is checked at once, the file is
    created at the first record and finished (renamed from ``*.partial.mcap`` into
    place) when the block exits, also on an exception, which is logged as an error
    event first. A run that fails before its first record writes no log. ``setup``
    (a :class:`~topo_nav.runlog.LogSetup`) tells the log the robot's kinematics, cycle
    time and camera.
    """
    given = getattr(args, "log", None)
    if given is None and getattr(args, "no_log", False):
        yield ignore
        return
    if given is not None:
        force = bool(getattr(args, "force", False))
        # without --force the finished log never replaces a file (a run that took the
        # name meanwhile keeps it, and this one moves on to <name>-2)
        path, unique = check_log_path(given, force, command_inputs(args)), not force
    else:
        path, unique = default_log_path(command), True
    run = LazyRunLog(
        path, unique, command=command, argv=list(sys.argv), config=config, seed=seed, setup=setup
    )
    try:
        yield run
    except BaseException as exc:
        run.close(exc)
        raise
    run.close()
    log.info("run log written to %s", run.path)
