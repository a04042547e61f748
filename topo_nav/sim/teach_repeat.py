"""Teach and repeat in simulation: the library functions behind ``topo-nav follow`` and
the demo.

- :func:`route_map`: a map of keyframes every ``spacing`` metres along a taught path of
  poses (2D or 3D, with height changes), for tests, benchmarks and flights that the
  floor-plan teach route does not cover. The full map builder with image-only keyframe
  selection and loop closures is :mod:`topo_nav.mapping.builder`.
- :func:`follow_in_sim`: put a :class:`~topo_nav.sim.robot.SimRobot` in a world, run
  the :class:`~topo_nav.navigation.follow.RouteFollower` to a goal node, and measure the run
  against ground truth (goal error, lateral error from the taught path).
- :func:`teach_and_repeat`: the demo: build (or reuse) the apartment map, follow a
  route across the apartment with logging, return a summary.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mapping.localise import vision_config_of
from ..mapping.topomap import TopoMap
from ..navigation.follow import (
    FollowConfig,
    FollowResult,
    RouteFollower,
    VisionPerception,
    map_relocaliser,
)
from ..records import Observer, WorldRecord, ignore
from ..vision.direction import best_method_for
from ..vision.matching import VisionConfig, snapshot_from_image
from .floorplan import World, make_world
from .render import render
from .robot import SimRobot, default_config

DEFAULT_HEIGHT = 1.0  # camera height of the ground robot, metres
log = logging.getLogger(__name__)


def route_map(
    world: World,
    camera: Any,
    poses: ArrayLike,
    spacing: float = 0.6,
    vision: VisionConfig | None = None,
    close_loop: bool = True,
) -> TopoMap:
    """A chain map of keyframes every ``spacing`` metres along ``poses`` ``(M, 4)``.

    ``poses`` are ``(x, y, z, yaw)`` along the taught path, dense enough (say every
    0.1 m) that the path length between keyframes is measured by summing them; the
    edges carry it as ``length``. When the path ends within ``spacing`` of its start
    and ``close_loop`` is set, the last and first keyframes are joined too.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 4 or len(p) < 2:
        raise ValueError(f"poses must have shape (M >= 2, 4), got {p.shape}")
    cfg = vision or VisionConfig(planar=bool(np.ptp(p[:, 2]) == 0.0))
    m = TopoMap(camera=camera, features=dataclasses.asdict(cfg), meta={"source": "route_map"})
    travelled, since, last = 0.0, math.inf, None
    lengths: list[float] = []
    keep: list[int] = []
    for i in range(len(p)):
        if i:
            step = float(np.linalg.norm(p[i, :3] - p[i - 1, :3]))
            travelled += step
            since += step
        if since >= spacing or i == len(p) - 1:
            keep.append(i)
            lengths.append(travelled)
            since = 0.0
    for k, i in enumerate(keep):
        image = render(world, (*p[i], 0.0, 0.0), camera)
        node = m.add_node(str(k), snapshot_from_image(image, camera, cfg, pose=tuple(p[i])))
        if last is not None:
            m.add_edge(last, node, "sequential", length=lengths[k] - lengths[k - 1])
        last = node
    gap = float(np.linalg.norm(p[keep[-1], :3] - p[keep[0], :3]))
    if close_loop and len(keep) > 2 and gap < spacing:
        m.graph.remove_node(last)  # the end is the start again
        m.add_edge(str(len(keep) - 2), "0", "loop_closure", length=lengths[-1] - lengths[-2])
    return m


def teach_poses(world: World, step: float = 0.1, height: float = DEFAULT_HEIGHT) -> NDArray:
    """The world's teach route as dense ``(x, y, z, yaw)`` poses every ``step`` metres."""
    from .floorplan import densify_route

    xy_yaw = densify_route(world.teach_route, step)
    z = np.full((len(xy_yaw), 1), height)
    return np.column_stack([xy_yaw[:, :2], z, xy_yaw[:, 2:]])


@dataclass
class FollowRun:
    """One simulated route-following run: the follower's result and the ground truth."""

    result: FollowResult
    goal_error_m: float | None
    path: list[tuple[float, float, float, float]]
    start_pose: tuple[float, float, float, float]
    lateral_error_m: dict[str, float] = field(default_factory=dict)
    path_length_m: float = 0.0
    straight_line_m: float = 0.0
    collisions: int = 0

    def to_json(self) -> dict[str, Any]:
        """The ``topo-nav follow --json`` object (plus a few extras)."""
        r = self.result
        return {
            "success": r.success,
            "goal_error_m": self.goal_error_m,
            "route": list(r.route),
            "replans": r.replans,
            "relocalisations": r.relocalisations,
            "legs": [
                {
                    "from": leg.from_node,
                    "to": leg.to_node,
                    "success": leg.success,
                    "cycles": leg.cycles,
                }
                for leg in r.legs
            ],
            "cycles": r.cycles,
            "reason": r.reason,
            "planned_route": list(r.planned_route),
            "initial_route": list(r.initial_route),
            "edge_stats": {k: dataclasses.asdict(v) for k, v in r.edge_stats.items()},
            "lateral_error_m": self.lateral_error_m,
            "path_length_m": self.path_length_m,
            "straight_line_m": self.straight_line_m,
        }


def lateral_errors(path: ArrayLike, taught: ArrayLike) -> NDArray[np.float64]:
    """Distance of each path point ``(P, >=3)`` to the taught path.

    ``taught`` is a polyline ``(T, >=3)`` of positions, or a set of segments
    ``(S, 2, >=3)``; distances are measured in 3D on columns 0..2.
    """
    a = np.asarray(path, dtype=np.float64)[:, :3]
    t = np.asarray(taught, dtype=np.float64)
    if t.ndim == 2:
        t = t[:, :3]
        if len(t) == 1:
            return np.linalg.norm(a - t[0], axis=1)
        s0, s1 = t[:-1], t[1:]
    else:
        s0, s1 = t[:, 0, :3], t[:, 1, :3]
    e = s1 - s0
    ee = np.maximum((e * e).sum(1), 1e-12)
    u = np.clip(np.einsum("psd,sd->ps", a[:, None] - s0[None], e) / ee, 0.0, 1.0)
    closest = s0[None] + u[..., None] * e[None]
    return np.linalg.norm(a[:, None] - closest, axis=2).min(axis=1)


def taught_segments(m: TopoMap, result: FollowResult) -> NDArray[np.float64]:
    """Segments ``(S, 2, 3)`` between the taught positions of every leg the run tried,
    and of its final route: what "the taught path" is for a run that replanned."""
    pairs = {(leg.from_node, leg.to_node) for leg in result.legs if leg.from_node is not None}
    route = result.planned_route or result.route
    pairs |= set(itertools.pairwise(route))
    segs = []
    for a, b in sorted(pairs):
        pa, pb = m.pose(a), m.pose(b)
        if pa is not None and pb is not None:
            segs.append([pa[:3], pb[:3]])
    if not segs and route and m.pose(route[0]) is not None:
        p = m.pose(route[0])[:3]
        segs.append([p, p])
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 3)


def follow_in_sim(
    m: TopoMap,
    world: World | str,
    goal: str,
    *,
    start: str | None = None,
    start_pose: Sequence[float] | None = None,
    close_doors: Sequence[str] = (),
    dim: int = 2,
    seed: int = 0,
    direction: str | None = "auto",
    config: FollowConfig | None = None,
    observer: Observer = ignore,
) -> FollowRun:
    """Run the route follower in simulation from a node or a pose to ``goal``.

    ``start_pose`` is ``(x, y, yaw)`` or ``(x, y, z, yaw)``; a 2D robot takes the
    camera height of the map's nodes. With neither ``start`` nor ``start_pose`` the
    robot starts at the first node of the map. ``direction`` overrides the config's
    home-direction estimator; ``"auto"`` takes the one that measured best for the map's
    camera (:func:`topo_nav.vision.direction.best_method_for`), None keeps the config's. Bad
    node names and door names raise :class:`~topo_nav.errors.InputError`.
    """
    if isinstance(world, str):
        world = make_world(world)
    for name in close_doors:
        try:
            world.plan.door(name)
        except (KeyError, ValueError) as exc:
            raise InputError(f"unknown door {name!r} in world {world.name!r}") from exc
    if close_doors:
        world = world.close_doors(*close_doors)
    goal = str(goal)
    if goal not in m:
        raise InputError(f"goal node {goal!r} is not in the map ({len(m)} nodes)")
    if dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {dim}")
    poses = m.node_poses()
    heights = [p[2] for p in poses.values()]
    height = float(np.median(heights)) if heights else DEFAULT_HEIGHT
    if start_pose is not None:
        sp = [float(v) for v in start_pose]
        if len(sp) == 3:
            sp = [sp[0], sp[1], height, sp[2]]
        if len(sp) != 4:
            raise InputError(f"start pose must be x,y,yaw or x,y,z,yaw, got {start_pose}")
        pose0 = tuple(sp)
        start = None
    else:
        start = str(start) if start is not None else m.nodes[0]
        if start not in m:
            raise InputError(f"start node {start!r} is not in the map ({len(m)} nodes)")
        node_pose = m.pose(start)
        if node_pose is None:
            raise InputError(f"start node {start!r} has no ground-truth pose to start from")
        pose0 = tuple(float(v) for v in node_pose)
    rng = np.random.default_rng(seed)
    robot = SimRobot(world, m.camera, pose0, default_config(dim), np.random.default_rng(seed + 1))
    vision = dataclasses.replace(vision_config_of(m), planar=dim == 2)
    perception = VisionPerception(m.camera, vision)
    relocalise = map_relocaliser(m, m.camera, vision)

    config = config or FollowConfig()
    if direction == "auto":
        direction = best_method_for(m.camera)
    if direction is not None:
        config = dataclasses.replace(config, direction=direction)
    observer(WorldRecord(world.name, dim, world.walls_xy, world.wall_height))
    follower = RouteFollower(
        m,
        robot,
        perception,
        relocalise,
        config,
        observer=observer,
        ground_truth=robot.truth,
        node_poses=m.pose,
    )
    result = follower.run(goal, rng, start=start)
    goal_pose = m.pose(goal)
    final = robot.truth()
    err = None if goal_pose is None else float(math.dist(final[:3], goal_pose[:3]))
    path = np.array(robot.path)
    taught = taught_segments(m, result)
    lateral: dict[str, float] = {}
    if len(taught):
        lat = lateral_errors(path, taught)
        lateral = {"median": float(np.median(lat)), "max": float(lat.max())}
    length = float(np.linalg.norm(np.diff(path[:, :3], axis=0), axis=1).sum())
    straight = float(math.dist(pose0[:3], goal_pose[:3])) if goal_pose is not None else 0.0
    return FollowRun(
        result,
        err,
        [tuple(p) for p in robot.path],
        pose0,  # type: ignore[arg-type]
        lateral,
        length,
        straight,
        robot.collisions,
    )


def load_map_dir(path: str | Path) -> TopoMap:
    """The map at ``path`` (:func:`topo_nav.mapping.topomap.load_map`, one-line errors)."""
    from ..mapping.topomap import load_map

    return load_map(path)


def ensure_world_map(
    path: str | Path,
    world: str = "apartment",
    *,
    rebuild: bool = False,
    seed: int = 0,
    observer: Observer = ignore,
    show_progress: bool = False,
) -> tuple[TopoMap, bool]:
    """The map at ``path``, built from the world's simulated teach run when missing.

    A saved map whose snapshots no longer match the world's rendering (the textures
    changed since it was built, see :func:`map_fits_world`) is rebuilt too. The build
    is the one of ``topo-nav map build --world WORLD --out PATH`` (equirectangular
    512 x 256 camera, a frame every 0.1 m, planar motion). Returns the map and whether
    it was built now.
    """
    from ..io.sources import SimSource
    from ..mapping.builder import MapBuilder, MapBuilderConfig
    from ..mapping.topomap import save_map
    from ..progress import progress
    from ..vision.camera import Equirectangular

    p = Path(path)
    w = make_world(world)
    if (p / "map.json").exists() and not rebuild:
        m = load_map_dir(p)
        if map_fits_world(m, w):
            return m, False
        log.warning("map %s no longer matches world %r (rebuilt textures?): rebuilding", p, world)
    camera = Equirectangular(512, 256)
    source = SimSource(w, camera, step=0.1, seed=seed)
    described = {"kind": "world", "world": world, "step": 0.1}
    observer(WorldRecord(w.name, 2, walls_xy=w.walls_xy, wall_height=w.wall_height))
    builder = MapBuilder(camera, MapBuilderConfig(seed=seed), observer, meta={"source": described})
    for frame in progress(source, total=len(source), label="teach", enabled=show_progress):
        builder.add(frame)
    m = builder.finish()
    save_map(m, p)
    return m, True


def map_fits_world(m: TopoMap, world: World, nodes: int = 3, min_ratio: float = 0.5) -> bool:
    """Whether views rendered at a few nodes' taught poses still match their snapshots.

    A map is tied to the world's appearance; when the renderer or the textures change
    it goes stale. This renders ``nodes`` evenly spread nodes at their ground-truth
    poses and asks that the verified matches reach ``min_ratio`` of what a fresh
    snapshot of the same view gets against a second render of it (noise included).
    Maps without poses are taken as they are.
    """
    poses = m.node_poses()
    if not poses or m.camera is None or isinstance(m.camera, dict):
        return True
    from ..vision.matching import match_snapshots

    vision = vision_config_of(m)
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
    rebuild: bool = False,
    rrd_path: str | Path | None = None,
    show_progress: bool = True,
    argv: Sequence[str] = (),
) -> dict[str, Any]:
    """The demo: teach ``apartment`` (or reuse the map), follow a route across it, log it.

    The route runs from the node nearest ``start_xy`` (living room) to the node nearest
    ``goal_xy`` (guest room) across the corridor. The run is logged to ``log_path``
    (default ``runs/<UTC time>-demo.mcap``); with ``rrd_path`` it is also replayed into
    an ``.rrd`` for rerun. Returns a summary (JSON-able): the map, the route, success,
    goal error, the log and replay paths.
    """
    import time

    from ..runlog import RunLog, default_log_path

    t0 = time.monotonic()
    m, built = ensure_world_map(
        map_dir, "apartment", rebuild=rebuild, seed=seed, show_progress=show_progress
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
    with RunLog(log, command="demo", argv=list(argv), config=config, seed=seed) as observer:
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
    if rrd_path is not None:
        from ..runlog.replay import save_rrd

        save_rrd(written, rrd_path)
        summary["rrd"] = str(rrd_path)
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
