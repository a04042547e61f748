"""``topo-nav demo``: the whole job on the built-in world, teach and repeat in ``apartment``.

:func:`teach_and_repeat` builds (or reuses) the apartment's map with the one map
builder, follows a route across the apartment in simulation
(:func:`topo_nav.sim.teach_repeat.follow_in_sim`) with a run log, and returns a
summary; :func:`demo_text` prints it.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import EXIT_NO_ANSWER, InputError
from ..records import Observer, ignore
from ._json import dumps_json

if TYPE_CHECKING:
    from ..mapping.topomap import TopoMap
    from ..sim.floorplan import World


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
    from ..runlog._cli import check_log_path
    from .map import check_map_path

    check_map_path(args.map, force=True, flag="--map")  # a map or nothing there: checked first
    if args.log is not None:
        check_log_path(args.log, force=args.force)
    if args.rrd is not None:
        from ..files.atomic import check_output
        from ..runlog.replay import RRD

        check_output(args.rrd, "--rrd", RRD, force=args.force)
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


def ensure_world_map(
    path: str | Path,
    world: str = "apartment",
    *,
    force: bool = False,
    seed: int = 0,
    observer: Observer = ignore,
    show_progress: bool = False,
) -> tuple[TopoMap, bool]:
    """The map at ``path``, built from the world's simulated teach run when missing.

    A map that is there is used as it is, never replaced without ``force``: one whose
    snapshots do not match the world's rendering (a map of another world, or the
    textures changed since it was built, see :func:`map_fits_world`) raises
    :class:`InputError`. ``force`` rebuilds and replaces it. A path holding anything
    but a map is refused and left alone. The build is the one of ``topo-nav map build
    --world WORLD --out PATH`` (equirectangular 512 x 256 camera, a frame every 0.1 m,
    planar motion). Returns the map and whether it was built now.
    """
    from ..mapping._format import load_map, save_map
    from ..mapping._mapdir import target_kind
    from ..mapping.builder import MapBuilderConfig, build_map
    from ..sim.floorplan import make_world
    from ..sim.source import SimSource
    from ..vision.camera import Equirectangular

    p = Path(path)
    kind = target_kind(p)
    w = make_world(world)
    if kind == "map" and not force:
        m = load_map(p)
        if map_fits_world(m, w):
            return m, False
        raise InputError(
            f"map {p} does not match world {world!r} (a map of another world, or built "
            "before its textures changed); --force rebuilds it"
        )
    camera = Equirectangular(512, 256)
    source = SimSource(w, camera, step=0.1, seed=seed)
    described = {"kind": "world", "world": world, "step": 0.1}
    config = MapBuilderConfig(seed=seed)
    m = build_map(source, camera, config, observer, {"source": described}, show_progress)
    save_map(m, p, overwrite=force)
    return m, True


def map_fits_world(m: TopoMap, world: World, nodes: int = 3, min_ratio: float = 0.5) -> bool:
    """Whether views rendered at a few nodes' taught poses still match their snapshots.

    A map is tied to the world's appearance; when the renderer or the textures change
    it goes stale. This renders ``nodes`` evenly spread nodes at their ground-truth
    poses and asks that the verified matches reach ``min_ratio`` of what a fresh
    snapshot of the same view gets against a second render of it (noise included).
    Maps without poses are taken as they are.
    """
    from ..sim.render import render
    from ..vision.matching import match_snapshots, snapshot_from_image

    poses = m.node_poses()
    if not poses or m.camera is None:
        return True
    vision = m.vision
    ids = list(poses)
    picks = [ids[i] for i in np.linspace(0, len(ids) - 1, min(nodes, len(ids))).astype(int)]
    rng = np.random.default_rng(0)
    got, fresh = [], []
    for n in picks:
        pose = (*poses[n], 0.0, 0.0)
        views = [render(world, pose, m.camera, noise_std=2.0, rng=rng) for _ in range(2)]
        snaps = [snapshot_from_image(v, m.camera, vision) for v in views]
        got.append(match_snapshots(snaps[0], m.snapshot(n), rng, vision).inliers)
        fresh.append(match_snapshots(snaps[0], snaps[1], rng, vision).inliers)
    return float(np.median(got)) >= min_ratio * float(np.median(fresh))


def nearest_node(m: TopoMap, xy: Sequence[float]) -> str:
    """The node whose taught position is nearest ``xy`` (ground truth; for choosing demos)."""
    poses = m.node_poses()
    if not poses:
        raise InputError("the map has no node poses to choose a node by position")
    return min(poses, key=lambda n: math.dist(poses[n][:2], xy[:2]))


def teach_and_repeat(
    map_dir: str | Path = "maps/apartment",
    log_path: str | Path | None = None,
    *,
    start_xy: Sequence[float] = (2.5, 6.25),
    goal_xy: Sequence[float] = (9.0, 1.5),
    close_doors: Sequence[str] = (),
    seed: int = 0,
    force: bool = False,
    rrd: bool = False,
    rrd_path: str | Path | None = None,
    show_progress: bool = True,
    argv: Sequence[str] = (),
) -> dict[str, Any]:
    """The demo: teach ``apartment`` (or reuse the map), follow a route across it, log it.

    The route runs from the node nearest ``start_xy`` (living room) to the node nearest
    ``goal_xy`` (guest room) across the corridor. The map is :func:`ensure_world_map`'s
    (``force`` rebuilds it). The run is logged to ``log_path`` (default a fresh
    ``runs/<UTC time>-demo.mcap``, never another run's); with ``rrd_path``, or with
    ``rrd`` beside the log (``.rrd``), it is also replayed into an ``.rrd`` for rerun.
    Returns a summary (JSON-able): the map, the route, success, goal error, the log and
    replay paths.
    """
    from ..runlog import RunLog, default_log_path
    from ..sim.teach_repeat import follow_in_sim

    t0 = time.monotonic()
    m, built = ensure_world_map(
        map_dir, "apartment", force=force, seed=seed, show_progress=show_progress
    )
    t_map = time.monotonic() - t0
    start = nearest_node(m, start_xy)
    goal = nearest_node(m, goal_xy)
    log = Path(log_path) if log_path is not None else default_log_path("demo")
    config = {
        "map": str(map_dir),
        "world": "apartment",
        "start": start,
        "goal": goal,
        "close_doors": list(close_doors),
        "map_built": built,
    }
    from ..runlog import LogSetup
    from ..sim.robot import default_config

    with RunLog(
        log,
        command="demo",
        argv=list(argv),
        config=config,
        seed=seed,
        unique=log_path is None,
        setup=LogSetup.for_sim(default_config(2), m.camera),
    ) as observer:
        outcome = follow_in_sim(
            m,
            "apartment",
            goal,
            start=start,
            close_doors=close_doors,
            seed=seed,
            observer=observer,
        )
        written = Path(getattr(observer, "path", log))
    t_follow = time.monotonic() - t0 - t_map
    summary: dict[str, Any] = {
        "map": str(map_dir),
        "map_built": built,
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "start": start,
        "goal": goal,
        **outcome.to_json(),
        "log": str(written),
        "seconds": {"map": round(t_map, 1), "follow": round(t_follow, 1)},
    }
    if rrd or rrd_path is not None:
        from ..runlog.replay import save_rrd

        rrd_file = Path(rrd_path) if rrd_path is not None else written.with_suffix(".rrd")
        save_rrd(written, rrd_file)
        summary["rrd"] = str(rrd_file)
    return summary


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
        lines.append(f"open it in rerun:  rerun {summary['rrd']}")
    else:
        lines.append(f"open it in rerun:  topo-nav replay {summary['log']}")
    return "\n".join(lines)
