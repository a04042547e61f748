"""How a route-following run went, scored against ground truth (evaluation only: the
follower never reads it): the goal error, the lateral error from the taught path, the
lengths driven. Used for simulated runs, and by :func:`follow_on_robot` for a robot that
reports its true pose (a simulator behind a transport)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..mapping.topomap import TopoMap
from ..records import Observer, PoseXYZYaw, ignore
from ._follow_config import FollowConfig
from ._run_state import FollowResult
from .robot import Observation


@dataclass
class FollowRun:
    """One route-following run: the follower's result and the ground truth. A figure the
    ground truth could not give is None: a robot that reports no true pose has no path,
    and one that reports no collisions (a robot behind a transport) none of those."""

    result: FollowResult
    goal_error_m: float | None
    path: list[tuple[float, float, float, float]]
    start_pose: tuple[float, float, float, float]
    lateral_error_m: dict[str, float] = field(default_factory=dict)
    path_length_m: float | None = None
    straight_line_m: float | None = None
    collisions: int | None = None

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
    collisions: int | None = None,
) -> FollowRun:
    """A :class:`FollowRun` of ``result`` scored against the ground-truth ``path``
    ``(P, 4)`` the robot drove from ``start_pose``: the goal error, the lateral error
    from the taught segments (:func:`taught_segments`), the path and straight-line
    lengths in metres (None without a path); ``collisions`` as the robot counted them
    (None: it does not say)."""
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
    length = float(np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1).sum()) if len(p) else None
    straight = None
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


class _Tracked:
    """The robot, recording its ground truth (when it has one) at every frame."""

    def __init__(self, robot: Any) -> None:
        self.robot = robot
        self.path: list[PoseXYZYaw] = []
        self.dim = robot.dim

    def observe(self) -> Observation:
        obs = self.robot.observe()
        truth = self.robot.ground_truth()
        if truth is not None:
            self.path.append(truth)
        return obs

    def command(self, step: Any) -> None:
        self.robot.command(step)

    def odometry(self) -> PoseXYZYaw:
        return self.robot.odometry()

    def stop(self) -> None:
        self.robot.stop()


def _truth_or_none(robot: Any) -> Any:
    """A ground-truth callable for the records, if the robot is subscribed to one."""
    cfg = getattr(robot, "config", None)
    if cfg is not None and not getattr(cfg, "ground_truth_topic", None):
        return None
    return robot.ground_truth


def follow_on_robot(
    m: TopoMap,
    robot: Any,
    goal: str,
    *,
    start: str | None = None,
    seed: int = 0,
    config: FollowConfig | None = None,
    observer: Observer = ignore,
) -> Any:
    """Run the route follower on ``robot`` (anything with the Robot protocol and
    ``ground_truth() -> PoseXYZYaw | None``) to ``goal``; the robot localises first unless
    ``start`` names the node it stands at."""
    from .follow import follower_for

    goal = m.resolve_node(goal, "goal node")
    if start is not None:
        start = m.resolve_node(start, "start node")
    tracked = _Tracked(robot)
    follower = follower_for(
        m, tracked, planar=True, config=config, observer=observer,
        ground_truth=_truth_or_none(robot),
    )  # fmt: skip
    result = follower.run(goal, np.random.default_rng(seed), start=start)
    path = tracked.path
    start_pose = path[0] if path else (math.nan,) * 4
    return measured_run(m, result, path, start_pose)
