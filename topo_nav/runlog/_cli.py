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

``observer`` is a :class:`~topo_nav.runlog.RunLog` (it has ``.path``) or, with
``--no-log``, :func:`topo_nav.records.ignore`.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..records import Observer, ignore

RUNS_DIR = Path("runs")
log = logging.getLogger(__name__)


def default_log_path(command: str, runs_dir: Path = RUNS_DIR) -> Path:
    """``runs/<UTC time>-<command>.mcap``, e.g. ``runs/20261214T034012Z-sim-homing.mcap``."""
    from ._writer import partial_path

    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    name = "-".join(command.split()) or "run"
    path = runs_dir / f"{stamp}-{name}.mcap"
    n = 1
    while path.exists() or partial_path(path).exists():  # two runs in one second
        n += 1
        path = runs_dir / f"{stamp}-{name}-{n}.mcap"
    return path


def add_log_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--log PATH`` and ``--no-log`` to a command's parser."""
    group = parser.add_argument_group("run log")
    ex = group.add_mutually_exclusive_group()
    ex.add_argument(
        "--log",
        metavar="PATH",
        type=Path,
        default=None,
        help="write the run's MCAP log here (default: runs/<UTC time>-<command>.mcap)",
    )
    ex.add_argument("--no-log", action="store_true", help="do not write a run log")


@contextlib.contextmanager
def open_run_log(
    args: argparse.Namespace,
    command: str,
    config: dict[str, Any],
    seed: int | None,
) -> Iterator[Observer]:
    """Open the run log ``args`` asks for; yield the ``Observer`` to pass to the loop.

    With ``--no-log`` it yields :func:`topo_nav.records.ignore` and writes nothing.
    Otherwise it yields a :class:`~topo_nav.runlog.RunLog` on ``--log`` or the default
    path; the file is finished (and renamed from ``*.partial.mcap`` into place) when
    the block exits, also on an exception, which is logged as an error event first.
    """
    if getattr(args, "no_log", False):
        yield ignore
        return
    from ._writer import RunLog

    path = getattr(args, "log", None) or default_log_path(command)
    with RunLog(path, command=command, argv=list(sys.argv), config=config, seed=seed) as run:
        yield run
    log.info("run log written to %s", run.path)
