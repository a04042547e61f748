"""Teach and repeat in simulation: a route map taught in a world, and a run over it
scored against ground truth.

- :func:`route_map`: a map with a keyframe every ``spacing`` metres along a taught path
  (2D, or 3D with height changes), built by the one map builder
  (:func:`topo_nav.mapping.builder.build_map` with its distance keyframe policy), for
  tests, benchmarks and flights that the image-driven teach does not cover.
- :func:`follow_in_sim`: put a :class:`~topo_nav.sim.robot.SimRobot` in a world, run
  the :class:`~topo_nav.navigation.follow.RouteFollower` to a goal node, and measure the run
  against ground truth (goal error, lateral error from the taught path).

The demo that strings these together with a run log is ``topo_nav.commands.demo``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mapping.builder import MapBuilderConfig, build_map
from ..mapping.topomap import TopoMap
from ..navigation.follow import (
    FollowConfig,
    FollowResult,
    RouteFollower,
    VisionPerception,
    map_relocaliser,
)
from ..navigation.robot import Robot
from ..records import Observer, WorldRecord, ignore
from ..vision.camera import Camera
from ..vision.direction import best_method_for
from ..vision.matching import VisionConfig
from .floorplan import World, make_world
from .robot import SimRobot, default_config
from .source import CAMERA_HEIGHT_M, SimSource


def route_map(
    world: World,
    camera: Camera,
    poses: ArrayLike | None = None,
    spacing: float = 0.6,
    vision: VisionConfig | None = None,
    seed: int = 0,
    observer: Observer = ignore,
) -> TopoMap:
    """A map of ``world`` with a keyframe every ``spacing`` metres along ``poses``.

    ``poses`` ``(M, 4)`` are ``(x, y, z, yaw)`` along the taught path, dense enough
    (say every 0.1 m) that the spacing is kept; None takes the world's teach route at
    camera height. Edges carry the path length between keyframes and their verified
    matches; a path that comes back to a mapped place gets a verified loop closure.
    ``vision`` defaults to planar motion when the path keeps one height.
    """
    source = SimSource(world, camera, seed=seed, poses=poses)
    config = MapBuilderConfig(
        vision=vision,
        planar=source.planar,
        keyframes="distance",
        keyframe_spacing_m=spacing,
        seed=seed,
    )
    described = {"kind": "route", "world": world.name, "spacing": spacing}
    return build_map(source, camera, config, observer, meta={"source": described})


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
        """The ``topo-nav follow --json`` object: the follower's result
        (:meth:`~topo_nav.navigation.follow.FollowResult.as_dict`) and the ground truth."""
        return {
            **self.result.as_dict(),
            "goal_error_m": self.goal_error_m,
            "lateral_error_m": self.lateral_error_m,
            "path_length_m": self.path_length_m,
            "straight_line_m": self.straight_line_m,
            "collisions": self.collisions,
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


def measured_run(
    m: TopoMap,
    result: FollowResult,
    path: Sequence[Sequence[float]],
    start_pose: Sequence[float],
    collisions: int = 0,
) -> FollowRun:
    """A :class:`FollowRun` of ``result`` scored against the ground-truth ``path``
    ``(P, 4)`` the robot drove from ``start_pose``: the goal error, the lateral error
    from the taught segments (:func:`taught_segments`), the path and straight-line
    lengths in metres."""
    goal_pose = m.pose(result.goal)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 4)
    err = None
    if goal_pose is not None and len(p):
        err = float(math.dist(p[-1, :3], goal_pose[:3]))
    lateral: dict[str, float] = {}
    taught = taught_segments(m, result)
    if len(taught) and len(p):
        lat = lateral_errors(p, taught)
        lateral = {"median": float(np.median(lat)), "max": float(lat.max())}
    length = float(np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1).sum())
    straight = 0.0
    if goal_pose is not None and len(p):
        straight = float(math.dist(start_pose[:3], goal_pose[:3]))
    return FollowRun(
        result,
        err,
        [tuple(float(v) for v in q) for q in path],  # type: ignore[misc]
        tuple(float(v) for v in start_pose),  # type: ignore[arg-type]
        lateral,
        length,
        straight,
        collisions,
    )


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
    config: FollowConfig | None = None,
    observer: Observer = ignore,
    wrap_robot: Callable[[SimRobot], Robot] | None = None,
    wheel_slip: float = 0.0,
) -> FollowRun:
    """Run the route follower in simulation from a node or a pose to ``goal``.

    ``start_pose`` is ``(x, y, yaw)`` or ``(x, y, z, yaw)``; a 2D robot takes the
    camera height of the map's nodes. With neither ``start`` nor ``start_pose`` the
    robot starts at the first node of the map. ``config`` None takes the home-direction
    estimator that measured best for the map's camera and the motion
    (:func:`topo_nav.vision.direction.best_method_for`). ``wrap_robot`` turns the
    :class:`~topo_nav.sim.robot.SimRobot` into the robot the follower drives (say a
    :class:`~topo_nav.sim.conditioned_robot.ConditionedRobot`); the wrapper may change
    the robot's world, and the run is measured on the robot's ground truth.
    ``wheel_slip`` (a fraction, ground robots only) makes the unicycle's executed steps
    slip (:func:`topo_nav.sim.kinematics.slipped`), drawn from the run's seed. Bad node
    names and door names raise :class:`~topo_nav.errors.InputError`.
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
    goal = m.resolve_node(goal, "goal node")
    if dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {dim}")
    if m.camera is None:
        raise InputError("the map has no camera model to follow it with")
    poses = m.node_poses()
    heights = [p[2] for p in poses.values()]
    height = float(np.median(heights)) if heights else CAMERA_HEIGHT_M
    if start_pose is not None:
        sp = [float(v) for v in start_pose]
        if len(sp) == 3:
            sp = [sp[0], sp[1], height, sp[2]]
        if len(sp) != 4:
            raise InputError(f"start pose must be x,y,yaw or x,y,z,yaw, got {start_pose}")
        pose0 = tuple(sp)
        start = None
    else:
        start = m.resolve_node(start, "start node") if start is not None else m.nodes[0]
        node_pose = m.pose(start)
        if node_pose is None:
            raise InputError(f"start node {start!r} has no ground-truth pose to start from")
        pose0 = tuple(float(v) for v in node_pose)
    rng = np.random.default_rng(seed)
    if wheel_slip and dim != 2:
        raise InputError("wheel slip is for a ground robot (--dim 2)")
    robot_config = default_config(dim, wheel_slip)
    sim = SimRobot(world, m.camera, pose0, robot_config, np.random.default_rng(seed + 1))
    robot: Robot = wrap_robot(sim) if wrap_robot is not None else sim
    vision = dataclasses.replace(m.vision, planar=dim == 2)
    perception = VisionPerception(m.camera, vision)
    relocalise = map_relocaliser(m, m.camera, vision)
    if config is None:
        config = FollowConfig(direction=best_method_for(m.camera, planar=dim == 2))
    seen = sim.world
    observer(WorldRecord(world.name, dim, seen.walls_xy, seen.wall_height))
    follower = RouteFollower(
        m,
        robot,
        perception,
        relocalise,
        config,
        observer=observer,
        ground_truth=sim.truth,
        node_poses=m.pose,
    )
    result = follower.run(goal, rng, start=start)
    return measured_run(m, result, sim.path, pose0, sim.collisions)
