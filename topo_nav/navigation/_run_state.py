"""What a route-following run keeps while it runs (:class:`RunState`) and what it hands
back (:class:`FollowResult`, its :class:`LegResult` legs, :class:`EdgeStats` per edge);
:class:`FollowerParts`, what every part of the follower reads of it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ..core.homing import HomingController, HomingStep
from ..core.snapshot import Snapshot
from ..records import EventRecord, Observer
from ..records import PoseXYZYaw as Pose
from ..vision.camera_direction import CameraDirection
from ._follow_config import FollowConfig
from ._leg import Leg
from .perception import Perception, Relocaliser
from .planner import Planner
from .robot import Robot


class MapView(Protocol):
    """What the follower reads of a map: the graph and each node's snapshot."""

    @property
    def graph(self) -> nx.Graph: ...

    def snapshot(self, node: str) -> Snapshot: ...


@dataclass
class EdgeStats:
    """Attempts, successes and failures of legs over one edge."""

    attempts: int = 0
    successes: int = 0
    failures: int = 0


@dataclass
class LegResult:
    """One leg: from a node (None after a relocalisation) to a node."""

    from_node: str | None
    to_node: str
    success: bool
    cycles: int
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "from": self.from_node,
            "to": self.to_node,
            "success": self.success,
            "cycles": self.cycles,
            "reason": self.reason,
        }


@dataclass
class FollowResult:
    """What a run did: whether it arrived, the nodes it reached, every leg."""

    success: bool
    reason: str
    goal: str
    route: list[str]
    planned_route: list[str]
    legs: list[LegResult]
    replans: int
    relocalisations: int
    cycles: int
    edge_stats: dict[str, EdgeStats]
    final_rms_error_rad: float | None = None
    initial_route: list[str] = field(default_factory=list)
    learned: dict[str, Snapshot] = field(default_factory=dict)
    unlevel_cycles: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "reason": self.reason,
            "goal": self.goal,
            "route": list(self.route),
            "planned_route": list(self.planned_route),
            "replans": self.replans,
            "relocalisations": self.relocalisations,
            "legs": [leg.as_dict() for leg in self.legs],
            "cycles": self.cycles,
            "edge_stats": {k: vars(v) for k, v in self.edge_stats.items()},
            "final_rms_error_rad": self.final_rms_error_rad,
            "initial_route": list(self.initial_route),
            "unlevel_cycles": self.unlevel_cycles,
        }


class BlindStep(HomingStep):
    """A homing step whose direction estimator found no direction: a zero step."""


def spread_subset(n: int, k: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """At most ``k`` of ``n`` row indices, drawn without replacement, in order."""
    if n <= k:
        return np.arange(n)
    return np.sort(rng.choice(n, size=k, replace=False))


@dataclass
class RunState:
    """The state of one :meth:`RouteFollower.run`: its counters, its legs, its route."""

    goal: str
    stamp: float = 0.0
    stats: dict[str, EdgeStats] = field(default_factory=dict)
    legs: list[LegResult] = field(default_factory=list)
    reached: list[str] = field(default_factory=list)
    planned: list[str] = field(default_factory=list)
    initial: list[str] = field(default_factory=list)
    targets: list[str] = field(default_factory=list)
    leg: Leg | None = None
    replans: int = 0
    relocalisations: int = 0
    cycles: int = 0
    lost: int = 0
    blind: int = 0
    unlevel: int = 0  # cycles whose match was verified unlevel
    rms: float | None = None
    chosen: dict[str, int] = field(default_factory=dict)
    learned: dict[str, Snapshot] = field(default_factory=dict)
    bridge: NDArray[np.float64] | None = None  # the odometry point a bridge drives to
    bridge_tried: bool = False  # on this leg
    seen: tuple[str, NDArray[np.float64]] | None = None  # a target and the odometry (x, y)
    # of the last cycle that homed on it
    retreat: NDArray[np.float64] | None = None  # the odometry point a retreat drives to
    arrived: tuple[str, NDArray[np.float64]] | None = None  # the node reached last, odometry

    @property
    def current(self) -> Leg:
        """The leg in progress."""
        if self.leg is None:
            raise RuntimeError("no leg in progress")
        return self.leg


class FollowerParts:
    """The follower's parts and settings, which each of its states reads
    (:class:`~topo_nav.navigation.follow.RouteFollower` sets them)."""

    map: MapView
    robot: Robot
    perception: Perception
    relocaliser: Relocaliser
    config: FollowConfig
    observer: Observer
    ground_truth: Callable[[], Pose] | None
    node_poses: Callable[[str], Pose | None] | None
    controller: HomingController
    direction: CameraDirection
    planner: Planner

    def _event(self, run: RunState, kind: str, text: str, level: str = "info", **data: Any) -> None:
        self.observer(EventRecord(run.stamp, kind, text, level, dict(data)))
