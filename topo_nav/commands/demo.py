"""``topo-nav demo``: the whole job on the built-in world, teach and repeat in ``apartment``.

The job is :func:`topo_nav.sim.demo.teach_and_repeat` (teach or reuse the map, follow a
route across the apartment with a run log, replay it); :func:`demo_text` prints its
summary.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..errors import EXIT_NO_ANSWER
from ._args import seed_arg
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
    p.add_argument(
        "--force",
        action="store_true",
        help="rebuild the map and replace the one at --map (the demo builds it itself only "
        "where --map does not exist yet)",
    )
    p.add_argument("--close-door", action="append", default=[], metavar="NAME", help="close a door")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the run")
    p.add_argument("--log", type=Path, default=None, help="MCAP log path (default under runs/)")
    p.add_argument(
        "--rrd",
        type=Path,
        default=None,
        help="replay file to write (default: the log's path with .rrd)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


#: What ``--force`` means in ``demo``, said where it would replace an output.
FORCE_HINT = "give --force to replace it (it rebuilds the map at --map too)"


def run(args: argparse.Namespace) -> int:
    """Run teach and repeat; print the summary and where to open it."""
    from ..runlog.options import check_log_path
    from ._map_build import check_map_path

    check_map_path(args.map, force=True, flag="--map")  # a map or nothing there: checked first
    if args.log is not None:
        check_log_path(args.log, force=args.force, inputs=[args.map], force_hint=FORCE_HINT)
    check_rrd_path(args.rrd, args.log, args.map, args.force)
    from ..sim.demo import teach_and_repeat

    summary = teach_and_repeat(
        args.map,
        args.log,
        close_doors=args.close_door,
        seed=args.seed,
        force=args.force,
        rrd=True,
        rrd_path=args.rrd,
        show_progress=not args.json,
        argv=sys.argv,
    )
    if args.json:
        print(dumps_json(summary))
    else:
        print(demo_text(summary))
    return 0 if summary["success"] else EXIT_NO_ANSWER


def check_rrd_path(rrd: Path | None, log: Path | None, map_dir: Path, force: bool) -> None:
    """Check the replay file the demo will write, before any work: ``--rrd``, or where
    it is not given the log's path with ``.rrd`` (a default log's name is not known
    before the run: :func:`topo_nav.sim.demo.teach_and_repeat` checks that one itself)."""
    from ..errors import InputError
    from ..files.atomic import check_distinct, check_output
    from ..runlog.replay import RRD

    if rrd is None and log is None:
        return
    flag = "--rrd" if rrd is not None else "--rrd (the log's path with .rrd)"
    path = rrd if rrd is not None else Path(log).with_suffix(".rrd")  # type: ignore[arg-type]
    if path.suffix != ".rrd":
        raise InputError(f"{flag} wants a .rrd path, got {path}")
    if log is not None:
        check_distinct(path, log, f"{flag} {path}: is the run log's path (--log); give another")
    check_output(path, flag, RRD, force=force, inputs=[map_dir], force_hint=FORCE_HINT)


def demo_text(summary: dict[str, Any]) -> str:
    """The demo's short printed summary."""
    lines = [
        f"map {summary['map']}: {summary['nodes']} nodes, {summary['edges']} edges, "
        f"{summary['loop_closures']} loop closures"
        + (" (built now)" if summary["map_built"] else " (reused)"),
        f"route {summary['start']} -> {summary['goal']}: "
        + ("arrived" if summary["success"] else f"FAILED ({summary['reason']})"),
        f"  nodes reached: {' -> '.join(summary['route'])}",
        f"  {summary['cycles']} cycles, {summary['replans']} replans, "
        f"{summary['relocalisations']} relocalisations",
    ]
    if summary.get("goal_error_m") is not None:
        lines.append(f"  goal error (ground truth): {summary['goal_error_m']:.3f} m")
    lat = summary.get("lateral_error_m") or {}
    if lat:
        lines.append(f"  lateral error: median {lat['median']:.3f} m, max {lat['max']:.3f} m")
    lines.append(f"run log: {summary['log']}")
    if summary.get("rrd"):
        lines.append(f"open it in rerun:  {_rerun()} {summary['rrd']}")
    else:
        lines.append(f"open it in rerun:  topo-nav replay {summary['log']}")
    return "\n".join(lines)


def _rerun() -> str:
    """The rerun viewer to run: ``rerun`` where it is on the PATH, else the one installed
    beside this Python (a virtual environment's ``bin``, which need not be on the PATH)."""
    import shutil

    if shutil.which("rerun"):
        return "rerun"
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() else "rerun"
