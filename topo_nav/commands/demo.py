"""``topo-nav demo``: the whole job on the built-in world, teach and repeat in ``apartment``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._json import dumps_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demo``."""
    p = subparsers.add_parser(
        "demo",
        help="teach apartment, build (or reuse) its map, follow a route across it, log it",
        description=(
            "Teach the simulated apartment (or reuse maps/apartment), follow a route from "
            "the living room to the guest room by homing node to node, log the run to MCAP "
            "and write a replay file for rerun."
        ),
    )
    p.add_argument("--map", type=Path, default=Path("maps/apartment"), help="map directory")
    p.add_argument("--rebuild", action="store_true", help="rebuild the map even if it exists")
    p.add_argument("--close-door", action="append", default=[], metavar="NAME", help="close a door")
    p.add_argument("--seed", type=int, default=0, help="seed of the run")
    p.add_argument("--log", type=Path, default=None, help="MCAP log path (default under runs/)")
    p.add_argument(
        "--rrd",
        type=Path,
        default=None,
        help="replay file to write (default: the log's path with .rrd)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run teach and repeat; print the summary and where to open it."""
    from ..runlog import default_log_path
    from ..sim.teach_repeat import demo_text, teach_and_repeat

    log = args.log if args.log is not None else default_log_path("demo")
    rrd = args.rrd if args.rrd is not None else log.with_suffix(".rrd")
    summary = teach_and_repeat(
        args.map,
        log,
        close_doors=args.close_door,
        seed=args.seed,
        rebuild=args.rebuild,
        rrd_path=rrd,
        show_progress=not args.json,
        argv=sys.argv,
    )
    if args.json:
        print(dumps_json(summary))
    else:
        print(demo_text(summary))
    return 0 if summary["success"] else 1
