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

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ..mapping.builder import MapBuilderConfig, build_map
from ..mapping.topomap import TopoMap
from ..navigation.follow import FollowConfig, follower_for
from ..navigation.robot import Robot
from ..navigation.scoring import FollowRun, measured_run
from ..records import Observer, WorldRecord, ignore
from ..vision.camera import Camera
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
        if world.room_at(sp[0], sp[1]) is None:  # as localise --at checks it
            x0, y0, x1, y1 = (round(float(v), 2) for v in world.plan.bounds)
            raise InputError(
                f"start pose ({sp[0]:g}, {sp[1]:g}) is in no room of world {world.name!r} "
                f"(its rooms span x {x0} to {x1}, y {y0} to {y1} m)"
            )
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
    seen = sim.world
    observer(WorldRecord(world.name, dim, seen.walls_xy, seen.wall_height))
    follower = follower_for(
        m, robot, planar=dim == 2, config=config, observer=observer, ground_truth=sim.truth
    )
    result = follower.run(goal, rng, start=start)
    return measured_run(m, result, sim.path, pose0, sim.collisions)
