"""A simulated robot that repeats a route under :mod:`topo_nav.sim.conditions`.

:class:`ConditionedRobot` wraps a :class:`~topo_nav.sim.robot.SimRobot`: it moves the
same way (furniture blocks it too) and its camera sees the world through a
:class:`~topo_nav.sim.conditions.ConditionedView`. :func:`follow_under` runs the route
follower with it the way :func:`topo_nav.sim.teach_repeat.follow_in_sim` runs a plain
``SimRobot``, and measures the run the same way.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mapping.topomap import TopoMap
from ..navigation.follow import FollowConfig, RouteFollower, VisionPerception, map_relocaliser
from ..navigation.robot import Observation
from ..records import Observer, WorldRecord, ignore
from ..records import PoseXYZYaw as Pose
from ..vision.direction import best_method_for
from .conditions import ConditionedView, Conditions
from .floorplan import World, make_world
from .robot import SimRobot, default_config
from .source import CAMERA_HEIGHT_M
from .teach_repeat import FollowRun, lateral_errors, taught_segments


class ConditionedRobot:
    """The :class:`~topo_nav.navigation.robot.Robot` protocol over a ``SimRobot`` whose
    frames are rendered under ``conditions`` (its noise, exposure jitter, clock and
    kinematics unchanged). ``truth()`` and ``path`` are the wrapped robot's."""

    def __init__(
        self, robot: SimRobot, conditions: Conditions, keep_clear: ArrayLike | None = None
    ) -> None:
        self.robot = robot
        self.view = ConditionedView(robot.world, robot.camera, conditions, keep_clear)
        robot.set_world(self.view.world)
        self._previous: Pose | None = None

    @property
    def dim(self) -> int:
        return self.robot.dim

    @property
    def path(self) -> list[Pose]:
        return self.robot.path

    def observe(self) -> Observation:
        r, cfg = self.robot, self.robot.config
        image = self.view.frame(
            r.truth(), r.t, r.rng, cfg.noise_std, cfg.exposure_range, self._previous, cfg.dt
        )
        self._previous = None  # a second frame without a move is not blurred
        return Observation(image, r.t)

    def command(self, step_body: NDArray[np.float64]) -> None:
        self._previous = self.robot.truth()
        self.robot.command(step_body)

    def odometry(self) -> Pose:
        return self.robot.odometry()

    def stop(self) -> None:
        self.robot.stop()

    def truth(self) -> Pose:
        """Ground truth (evaluation only)."""
        return self.robot.truth()


def map_paths(m: TopoMap, step: float = 0.1) -> NDArray[np.float64]:
    """Points ``(N, 2)`` every ``step`` metres along the straight edges between the taught
    positions of the map's nodes: where furniture must not stand."""
    out = []
    for a, b in m.graph.edges:
        pa, pb = m.pose(a), m.pose(b)
        if pa is None or pb is None:
            continue
        n = max(1, math.ceil(math.dist(pa[:2], pb[:2]) / step))
        f = np.linspace(0.0, 1.0, n + 1)[:, None]
        out.append(np.asarray(pa[:2]) + f * (np.asarray(pb[:2]) - np.asarray(pa[:2])))
    return np.concatenate(out) if out else np.zeros((0, 2))


def follow_under(
    m: TopoMap,
    world: World | str,
    goal: str,
    conditions: Conditions,
    *,
    start: str | None = None,
    start_pose: Sequence[float] | None = None,
    close_doors: Sequence[str] = (),
    dim: int = 2,
    seed: int = 0,
    direction: str | None = "auto",
    config: FollowConfig | None = None,
    observer: Observer = ignore,
) -> tuple[FollowRun, ConditionedRobot]:
    """:func:`~topo_nav.sim.teach_repeat.follow_in_sim` under ``conditions``.

    The furniture keeps clear of every map edge; the run's seed draws the noise and
    RANSAC, the conditions' own seed the changes. Returns the run and the robot (its
    ``view`` holds the furniture, people and lamps that were drawn).
    """
    if isinstance(world, str):
        world = make_world(world)
    for name in close_doors:
        try:
            world.plan.door(name)
        except ValueError as exc:
            raise InputError(f"unknown door {name!r} in world {world.name!r}") from exc
    if close_doors:
        world = world.close_doors(*close_doors)
    if dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {dim}")
    goal = str(goal)
    if goal not in m:
        raise InputError(f"goal node {goal!r} is not in the map ({len(m)} nodes)")
    heights = [p[2] for p in m.node_poses().values()]
    height = float(np.median(heights)) if heights else CAMERA_HEIGHT_M
    if start_pose is not None:
        sp = [float(v) for v in start_pose]
        if len(sp) == 3:
            sp = [sp[0], sp[1], height, sp[2]]
        if len(sp) != 4:
            raise InputError(f"start pose must be x,y,yaw or x,y,z,yaw, got {start_pose}")
        pose0, start = tuple(sp), None
    else:
        start = str(start) if start is not None else m.nodes[0]
        if start not in m or m.pose(start) is None:
            raise InputError(f"start node {start!r} is not in the map or has no pose")
        pose0 = tuple(float(v) for v in m.pose(start))
    sim = SimRobot(world, m.camera, pose0, default_config(dim), np.random.default_rng(seed + 1))
    robot = ConditionedRobot(sim, conditions, keep_clear=map_paths(m))
    vision = dataclasses.replace(m.vision, planar=dim == 2)
    config = config or FollowConfig()
    if direction == "auto":
        direction = best_method_for(m.camera)
    if direction is not None:
        config = dataclasses.replace(config, direction=direction)
    moved = robot.view.world
    observer(WorldRecord(world.name, dim, moved.walls_xy, moved.wall_height))
    follower = RouteFollower(
        m,
        robot,
        VisionPerception(m.camera, vision),
        map_relocaliser(m, m.camera, vision),
        config,
        observer=observer,
        ground_truth=robot.truth,
        node_poses=m.pose,
    )
    result = follower.run(goal, np.random.default_rng(seed), start=start)
    goal_pose = m.pose(goal)
    final = robot.truth()
    err = None if goal_pose is None else float(math.dist(final[:3], goal_pose[:3]))
    path = np.array(robot.path)
    taught = taught_segments(m, result)
    lateral: dict[str, Any] = {}
    if len(taught):
        lat = lateral_errors(path, taught)
        lateral = {"median": float(np.median(lat)), "max": float(lat.max())}
    length = float(np.linalg.norm(np.diff(path[:, :3], axis=0), axis=1).sum())
    straight = float(math.dist(pose0[:3], goal_pose[:3])) if goal_pose is not None else 0.0
    run = FollowRun(
        result,
        err,
        [tuple(p) for p in robot.path],
        pose0,  # type: ignore[arg-type]
        lateral,
        length,
        straight,
        sim.collisions,
    )
    return run, robot


def taught_length(m: TopoMap, nodes: Sequence[str]) -> float:
    """Length in metres of a route over the map's edges (odometry lengths where stored)."""
    total = 0.0
    for a, b in itertools.pairwise(nodes):
        length = m.graph.edges[a, b].get("length")
        total += float(length) if length is not None else math.dist(m.pose(a)[:3], m.pose(b)[:3])
    return total
