"""``RouteFollower``: reach a goal node by chaining node-to-node homing legs.

Each leg homes to the next node's snapshot with :class:`~topo_nav.core.homing.HomingController`
on the bearings of verified feature matches. A node counts as reached from the images
alone (:func:`topo_nav.navigation._leg.leg_decision`): the separation-angle error falls
below a threshold, or the node after it now matches better; the follower then moves on
without stopping. At the goal it converges on the goal snapshot until the controller
says arrived.

Failures, handled the way a robot in the field needs:

- too few verified matches for several cycles = lost: stop, relocalise, replan from the
  node found; a leg whose target stops matching while the robot still stands at the
  node the leg started from first bridges the gap
  (:mod:`topo_nav.navigation._bridge`): it drives on its odometry toward the target,
  along the direction the map's two snapshots give and as far as the edge's taught
  length, and looks for the target again on the way; a direction estimator that
  answers "no direction" (:class:`~topo_nav.vision.direction.NoDirection`) for several
  cycles in a row is handled the same way (the robot stands still meanwhile);
- a leg that does not arrive within its budget (or stops making progress) marks its
  edge failed, the robot heads back to the node it came from, and the planner routes
  around the edge;
- a start away from any node first localises.

A node with several experiences (``experiences(node)`` on the map, learned by earlier
repeats) is homed to on the closest one: each leg matches all of the target's
experiences on its first cycle, keeps the one with the most inliers, and matches all
again when that one drops below ``min_inliers``. With ``FollowConfig.learn`` the run
keeps, for every node it reached, the view it had there (features, bearings and a
thumbnail as the map's): :attr:`FollowResult.learned`, to add to the map as new
experiences (``topo-nav follow --learn``).

Every attempt, success and failure is counted per edge. The follower drives only the
:class:`~topo_nav.navigation.robot.Robot` protocol and never reads ground truth: the
robot's pose and the nodes' taught poses in its records come only from the optional
``ground_truth`` and ``node_poses`` hooks (evaluation only), and are None without them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ..core.bearings import planar_pair
from ..core.homing import HomingConfig, HomingController, HomingStep
from ..core.snapshot import Snapshot
from ..mapping.topomap import map_record
from ..records import CycleRecord, EventRecord, Observer, ignore
from ..records import PoseXYZYaw as Pose
from ..vision.direction import METHODS, NoDirection, estimate_home_direction
from ..vision.features import check_map_kind
from ..vision.matching import ViewMatch, thumbnail
from ._bridge import bridge_goal, bridge_step, target_direction
from ._leg import Arrive, Continue, Fail, Leg, NextView, Switch, checks_next, leg_decision
from .perception import Perception, Relocaliser, VisionPerception, map_relocaliser
from .planner import NoRoute, Planner, PlannerConfig, edge_key
from .robot import Observation, Robot

__all__ = [
    "EdgeStats",
    "FollowConfig",
    "FollowResult",
    "LegResult",
    "MapView",
    "Perception",
    "Relocaliser",
    "RouteFollower",
    "VisionPerception",
    "map_relocaliser",
]

BISECTOR = ("bisector", "bisector-all")  # the paper's law, run by the HomingController


class MapView(Protocol):
    """What the follower reads of a map: the graph and each node's snapshot."""

    @property
    def graph(self) -> nx.Graph: ...

    def snapshot(self, node: str) -> Snapshot: ...


def node_experiences(m: MapView, node: str) -> list[Snapshot]:
    """The snapshots of ``node``: ``m.experiences(node)`` where the map has experiences
    (:class:`~topo_nav.mapping.topomap.TopoMap`), else its one snapshot."""
    get = getattr(m, "experiences", None)
    return list(get(node)) if get is not None else [m.snapshot(node)]


@dataclass(frozen=True)
class FollowConfig:
    """Settings of :class:`RouteFollower`.

    Attributes
    ----------
    homing
        The controller; ``max_step`` is the robot's reach per cycle in metres, and
        ``arrival_error_rad`` the RMS error at which the goal counts as reached.
    direction
        The home-direction estimator of every leg, one of
        :data:`topo_nav.vision.direction.METHODS`. ``"bisector"`` and ``"bisector-all"``
        are the paper's law run by the controller, on the pairs of ``homing.pairs``
        (``"ring"``: the paper's consecutive pairs; ``"all"``: every pair, our
        extension). The others (``"epipolar"``, ``"five-point"``, ...) are computed
        from the two views and take only the step length from the law; where the views
        were taken from one place the law's step is used. Where they find no direction
        (:class:`~topo_nav.vision.direction.NoDirection`), ``on_no_direction`` decides.
        :func:`topo_nav.vision.direction.best_method_for` picks one for a camera.
    planner
        Edge costs, and what a failed edge costs later (a number keeps it as a last
        resort).
    pass_error_rad
        RMS separation-angle error at which an intermediate node counts as reached.
    settle_error_rad, settle_cycles
        Below ``settle_error_rad``, a node also counts as reached when the error has not
        improved for ``settle_cycles`` cycles (converged).
    switch_margin
        The next node "matches better" when its inliers are at least
        ``switch_margin`` times the target's and its RMS error is smaller.
    min_inliers, lost_cycles
        Fewer verified matches than ``min_inliers`` for ``lost_cycles`` cycles in a row
        means lost.
    on_no_direction : {"law", "recover"}
        When the direction estimator answers "no direction": ``"law"`` takes the
        paper's bisector-law step on the same verified matches (the controller's own
        step; fewer than ``min_inliers`` matches is lost as always); ``"recover"``
        stands still, and ``no_direction_cycles`` such answers in a row are handled as
        lost (stop, relocalise, replan). The default is the one measured better in
        ``tools/bench_conditions.py`` (night and camera-height repeats, where the
        estimator's gate refuses 8-14 verified matches the law still homes on).
    no_direction_cycles
        See ``on_no_direction``.
    near_min_inliers
        When the relocaliser finds the view nowhere in the map, the node around the leg
        in progress (its two nodes, the node reached last, their neighbours) that
        matches with the most verified matches, at least this many, is taken instead:
        the follower knows where on the route it was. 0 turns this off.
    bridge
        Bridge a gap (:mod:`topo_nav.navigation._bridge`): when a leg over an edge with
        a taught length is lost within its first ``lost_cycles`` cycles (the robot has
        not left the node it just reached) and the view still matches that node, drive
        toward the target by odometry instead of standing still (ground robots).
    learn
        Keep the view at every node reached (:attr:`FollowResult.learned`).
    leg_budget_factor, leg_budget_min_cycles
        Cycles a leg may take: ``min + factor * taught length / max_step``.
    stall_cycles
        A leg whose best error has not dropped by 5% in this many cycles has failed.
    max_features
        Largest number of matched bearings handed to the controller (a random subset).
    next_check_every
        Match the node after the target on the first cycle of a leg and every this
        many cycles after (matching costs time).
    max_cycles, max_replans, max_relocalisations, max_edge_failures
        Bounds on the whole run; an edge that fails ``max_edge_failures`` times is
        blocked for the rest of the run (before that it is only a last resort).
    """

    homing: HomingConfig = field(
        default_factory=lambda: HomingConfig(
            pairs="all", max_step=0.15, full_step_error_rad=0.05, arrival_error_rad=0.012
        )
    )
    direction: str = "bisector"
    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(failed_cost=1000.0))
    pass_error_rad: float = 0.05
    settle_error_rad: float = 0.03
    settle_cycles: int = 8
    switch_margin: float = 1.0
    min_inliers: int = 8
    lost_cycles: int = 4
    on_no_direction: str = "law"
    no_direction_cycles: int = 4
    near_min_inliers: int = 12
    bridge: bool = True
    leg_budget_factor: float = 4.0
    leg_budget_min_cycles: int = 40
    stall_cycles: int = 30
    max_features: int = 120
    next_check_every: int = 2
    max_cycles: int = 3000
    max_replans: int = 12
    max_relocalisations: int = 8
    max_edge_failures: int = 2
    learn: bool = False

    def __post_init__(self) -> None:
        if self.on_no_direction not in ("law", "recover"):
            raise ValueError(
                f"on_no_direction must be 'law' or 'recover', got {self.on_no_direction!r}"
            )
        if self.direction not in METHODS:
            raise ValueError(f"direction must be one of {METHODS}, got {self.direction!r}")
        if not isinstance(self.homing, HomingConfig):
            raise ValueError(f"homing must be a HomingConfig, got {type(self.homing).__name__}")
        if not isinstance(self.planner, PlannerConfig):
            raise ValueError(f"planner must be a PlannerConfig, got {type(self.planner).__name__}")
        for name in ("pass_error_rad", "settle_error_rad", "switch_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name in (
            "settle_cycles",
            "min_inliers",
            "lost_cycles",
            "no_direction_cycles",
            "leg_budget_min_cycles",
            "stall_cycles",
            "max_features",
            "next_check_every",
            "max_cycles",
            "max_edge_failures",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)!r}")
        for name in ("max_replans", "max_relocalisations", "near_min_inliers"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not (math.isfinite(self.leg_budget_factor) and self.leg_budget_factor > 0):
            raise ValueError(f"leg_budget_factor must be positive, got {self.leg_budget_factor}")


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


class _Blind(HomingStep):
    """A homing step whose direction estimator found no direction: a zero step."""


def spread_subset(n: int, k: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """At most ``k`` of ``n`` row indices, drawn without replacement, in order."""
    if n <= k:
        return np.arange(n)
    return np.sort(rng.choice(n, size=k, replace=False))


@dataclass
class _Run:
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

    @property
    def current(self) -> Leg:
        """The leg in progress."""
        if self.leg is None:
            raise RuntimeError("no leg in progress")
        return self.leg


class RouteFollower:
    """Follows routes over one map with one robot.

    Parameters
    ----------
    topomap
        The map (:class:`MapView`): ``graph`` (networkx) and ``snapshot(node)``.
    robot
        Anything implementing :class:`~topo_nav.navigation.robot.Robot`.
    perception
        Images to views and verified matches (:class:`Perception`).
    relocaliser
        One image to a node id or None (the localiser).
    config
        :class:`FollowConfig`.
    observer
        Receives the run's :class:`CycleRecord`, :class:`EventRecord` and
        :class:`MapRecord` values.
    ground_truth
        Optional ``() -> Pose`` of the robot, used only to fill the records' pose
        fields (simulation); navigation never reads it.
    blocked
        Edges known closed for this run.
    node_poses
        Optional ``node -> Pose | None``: the nodes' taught poses, used only for the
        records (the map record's poses, ``home_pose``, ``distance_to_goal``).
    """

    def __init__(
        self,
        topomap: MapView,
        robot: Robot,
        perception: Perception,
        relocaliser: Relocaliser,
        config: FollowConfig | None = None,
        observer: Observer = ignore,
        ground_truth: Callable[[], Pose] | None = None,
        blocked: tuple[tuple[str, str], ...] = (),
        node_poses: Callable[[str], Pose | None] | None = None,
    ) -> None:
        self.map = topomap
        self.robot = robot
        self.perception = perception
        self.relocaliser = relocaliser
        self.config = config or FollowConfig()
        self.observer = observer
        self.ground_truth = ground_truth
        self.node_poses = node_poses
        self.controller = HomingController(self.config.homing)
        self.planner = Planner(topomap.graph, self.config.planner, blocked={*blocked})
        built, used = getattr(topomap, "vision", None), getattr(perception, "config", None)
        if built is not None and used is not None:  # real images: one kind of features
            check_map_kind(built.features.detector, used.features.detector, "followed")

    # -- records --------------------------------------------------------------------

    def _event(self, run: _Run, kind: str, text: str, level: str = "info", **data: Any) -> None:
        self.observer(EventRecord(run.stamp, kind, text, level, dict(data)))

    def _node_pose(self, node: str) -> Pose | None:
        return self.node_poses(node) if self.node_poses is not None else None

    def _cycle_record(
        self,
        run: _Run,
        obs: Observation,
        view: Snapshot,
        match: ViewMatch,
        hs: HomingStep | None,
    ) -> None:
        if self.observer is ignore:
            return
        target = run.current.to_node
        pose = self.ground_truth() if self.ground_truth is not None else None
        goal_pose = self._node_pose(run.goal)
        dist = None
        if pose is not None and goal_pose is not None:
            dist = float(math.dist(pose[:3], goal_pose[:3]))
        d = self.robot.dim
        self.observer(
            CycleRecord(
                cycle=run.cycles,
                stamp=obs.stamp,
                pose=pose,
                home_pose=self._node_pose(target),
                target_node=target,
                matches=match.matches,
                inliers=match.inliers,
                errors_rad=hs.errors_rad if hs is not None else np.zeros(0),
                rms_error_rad=hs.rms_error_rad if hs is not None else float("nan"),
                homing_vector=hs.vector if hs is not None else np.zeros(d),
                step=hs.step if hs is not None else np.zeros(d),
                image_bgr=obs.image,
                keypoints_px=view.keypoints_px,
                matched_px=match.current_px,
                bearings=match.current_bearings,
                distance_to_goal=dist,
                odometry=self.robot.odometry(),
                cmd_vel=getattr(self.robot, "published_twist", lambda: None)(),
            )
        )

    # -- one cycle's homing -----------------------------------------------------------

    def _homing(self, match: ViewMatch, rng: np.random.Generator) -> HomingStep | None:
        """The controller's step on a match's inliers, or None if too few to home on.

        With a direction estimator other than the law, the step keeps the law's length
        and takes the estimator's direction; where the estimator finds no direction the
        step is zero and flagged (:meth:`_on_blind`).
        """
        cfg = self.config
        if match.inliers < cfg.min_inliers:
            return None
        idx = spread_subset(match.inliers, cfg.max_features, rng)
        c, h = match.current_bearings[idx], match.home_bearings[idx]
        if self.robot.dim == 2:
            c, h = planar_pair(c, h)
        if c.shape[0] < max(4, cfg.min_inliers // 2):
            return None
        hs = self.controller.step(c, h)
        if cfg.direction in BISECTOR or hs.arrived:
            return hs
        try:
            home = estimate_home_direction(match, cfg.direction, rng)
        except NoDirection:
            if cfg.on_no_direction == "law":
                return hs
            return _Blind(hs.vector, np.zeros_like(hs.step), hs.errors_rad, hs.rms_error_rad, False)
        d = home.vector[: self.robot.dim]
        norm = float(np.linalg.norm(d))
        if home.at_home or norm == 0.0:
            return hs
        length = float(np.linalg.norm(hs.step))
        return HomingStep(hs.vector, d * (length / norm), hs.errors_rad, hs.rms_error_rad, False)

    def _match(self, run: _Run, view: Snapshot, node: str, rng: np.random.Generator) -> ViewMatch:
        """The view matched with ``node``'s closest experience: the one chosen before
        while it keeps ``min_inliers``, else the one of all with the most inliers."""
        snaps = node_experiences(self.map, node)
        if len(snaps) == 1:
            return self.perception.match(view, snaps[0], rng)
        k = run.chosen.get(node)
        best = None
        if k is not None and k < len(snaps):
            best = self.perception.match(view, snaps[k], rng)
            if best.inliers >= self.config.min_inliers:
                return best
        for i, snap in enumerate(snaps):
            if i == k:
                continue
            m = self.perception.match(view, snap, rng)
            if best is None or m.inliers > best.inliers:
                best, run.chosen[node] = m, i
        assert best is not None
        return best

    def _learn(self, run: _Run, node: str, view: Snapshot, obs: Observation) -> None:
        """Keep ``view`` as what ``node`` looked like on this run (``config.learn``), with
        a thumbnail as wide as the node's own."""
        if not self.config.learn:
            return
        own = self.map.snapshot(node)
        thumb = None
        if own.thumbnail is not None:
            thumb = thumbnail(obs.image, own.thumbnail.shape[1])
        run.learned[node] = Snapshot(
            view.keypoints_px, view.bearings, view.descriptors, thumb, own.pose
        )

    def _budget(self, a: str | None, b: str) -> int:
        cfg = self.config
        length = 1.0
        if a is not None and self.map.graph.has_edge(a, b):
            length = self.planner.cost(a, b)
        return int(cfg.leg_budget_min_cycles + cfg.leg_budget_factor * length / cfg.homing.max_step)

    # -- the run ----------------------------------------------------------------------

    def run(self, goal: str, rng: np.random.Generator, start: str | None = None) -> FollowResult:
        """Drive the robot to ``goal``; ``start`` is the node it stands at, if known."""
        run = _Run(goal=str(goal))
        self.observer(map_record(self.map, self._node_pose))
        run.stamp = self.robot.observe().stamp
        self._event(run, "run_start", f"goal {run.goal}", goal=run.goal, start=start)
        if run.goal not in self.map.graph:
            return self._finish(run, False, f"goal node {run.goal!r} is not in the map")
        prev: str | None
        if start is None:
            node = self._relocalise(run, self.robot.observe().image, rng)
            if node is None:
                return self._finish(run, False, "the start view is not in the map")
            route = self._plan(run, node, include_node=True)
            prev = None
        else:
            prev = str(start)
            route = self._plan(run, prev, include_node=False)
            if not isinstance(route, NoRoute):
                run.reached.append(prev)
                if not route:  # already there: converge on the goal snapshot
                    route, prev = [run.goal], None
                    run.reached.clear()
        if isinstance(route, NoRoute):
            return self._finish(run, False, route.reason)
        run.targets = route
        self._start_leg(run, prev, route[0])
        result = None
        while result is None:
            result = self._cycle(run, rng)
        return result

    def _cycle(self, run: _Run, rng: np.random.Generator) -> FollowResult | None:
        """One observe-match-step cycle; the run's result if it ends here."""
        cfg = self.config
        leg = run.current
        if run.cycles >= cfg.max_cycles:
            self._end_leg(run, False, "run budget")
            return self._finish(run, False, f"no arrival within {cfg.max_cycles} cycles")
        obs = self.robot.observe()
        run.stamp = obs.stamp
        run.cycles += 1
        leg.cycles += 1
        view = self.perception.features(obs.image)
        match = self._match(run, view, leg.to_node, rng)
        if match.unlevel:
            run.unlevel += 1
            if run.unlevel == 1:  # once a run: the camera is a property of the robot
                self._event(
                    run, "unlevel", f"the camera is not level with node {leg.to_node}'s "
                    "(another height or tilt): matches verified under the general model",
                    "warn", node=leg.to_node, inliers=match.inliers, matches=match.matches,
                )  # fmt: skip
        hs = self._homing(match, rng)
        self._cycle_record(run, obs, view, match, hs)
        if hs is None:
            run.blind = 0
            return self._on_lost(run, obs, view, match, rng)
        run.lost = 0
        return self._on_step(run, obs, view, match, hs, rng)

    def _on_lost(
        self,
        run: _Run,
        obs: Observation,
        view: Snapshot,
        match: ViewMatch,
        rng: np.random.Generator,
    ) -> FollowResult | None:
        """A cycle with nothing to home on: bridge the gap if the leg can, else wait;
        after ``lost_cycles`` relocalise."""
        cfg = self.config
        if cfg.bridge and self._bridging(run, view, match, rng):
            return None
        run.lost += 1
        self.robot.command(np.zeros(self.robot.dim))
        if run.lost < cfg.lost_cycles:
            return None
        run.lost = 0
        text = f"{match.inliers} inliers on {run.current.to_node}"
        return self._recover(run, obs, view, text, "lost", rng)

    def _bridging(
        self, run: _Run, view: Snapshot, match: ViewMatch, rng: np.random.Generator
    ) -> bool:
        """Drive the leg's bridge one step; True if it did (the gap is not crossed yet)."""
        if run.bridge is None:
            if run.bridge_tried:
                return False
            run.bridge_tried = True
            run.bridge = self._start_bridge(run, view, match, rng)
            if run.bridge is None:
                return False
        max_step = self.config.homing.max_step
        step = bridge_step(self.robot.odometry(), run.bridge, max_step, 0.25 * max_step)
        if step is None:
            return False  # there, and the target still does not match: lost as before
        self.robot.command(step)
        return True

    def _start_bridge(
        self, run: _Run, view: Snapshot, match: ViewMatch, rng: np.random.Generator
    ) -> NDArray[np.float64] | None:
        """The odometry point across the gap from the leg's start node to its target, or
        None when the leg cannot bridge (no start node or taught length, the robot has
        left the start node or its view no longer matches it, no pose from the matches)."""
        leg = run.current
        a, b = leg.from_node, leg.to_node
        if a is None or self.robot.dim != 2 or not self.map.graph.has_edge(a, b):
            return None
        if leg.cycles > self.config.lost_cycles:
            return None
        length = self.map.graph.edges[a, b].get("length")
        if length is None or not math.isfinite(float(length)) or float(length) <= 0:
            return None
        at_a = self._match(run, view, a, rng)
        if at_a.inliers < self.config.min_inliers:
            return None
        snap_a = node_experiences(self.map, a)[run.chosen.get(a, 0)]
        a_to_b = self.perception.match(snap_a, self.map.snapshot(b), rng)
        direction = target_direction(at_a, a_to_b, rng)
        if direction is None:
            return None
        self._event(
            run,
            "bridge",
            f"{b}: {match.inliers} inliers; driving {float(length):.2f} m toward it from {a}",
            "warn",
            **{"from": a, "to": b},
            length=float(length),
            inliers=match.inliers,
        )
        return bridge_goal(self.robot.odometry(), direction, float(length))

    def _on_blind(
        self, run: _Run, obs: Observation, view: Snapshot, rng: np.random.Generator
    ) -> FollowResult | None:
        """A cycle whose direction estimator found no direction: stand still; after
        ``no_direction_cycles`` in a row recover as when lost."""
        run.blind += 1
        self.robot.command(np.zeros(self.robot.dim))
        if run.blind < self.config.no_direction_cycles:
            return None
        run.blind = 0
        text = f"{self.config.direction}: no direction to {run.current.to_node}"
        return self._recover(run, obs, view, text, "no direction", rng)

    def _recover(
        self,
        run: _Run,
        obs: Observation,
        view: Snapshot,
        text: str,
        reason: str,
        rng: np.random.Generator,
    ) -> FollowResult | None:
        """Stop, end the leg as failed, relocalise and replan (the same target again
        when the view is not in the map)."""
        cfg = self.config
        target = run.current.to_node
        self.robot.stop()
        self._event(run, "lost", text, "warn", reason=reason)
        self._end_leg(run, False, reason)
        if run.relocalisations >= cfg.max_relocalisations:
            return self._finish(run, False, f"{reason}, and too many relocalisations")
        node = self._relocalise(run, obs.image, rng, view)
        if node is None:
            self._start_leg(run, None, target)  # keep trying on the same target
            return None
        return self._replan(run, node)

    def _on_step(
        self,
        run: _Run,
        obs: Observation,
        view: Snapshot,
        match: ViewMatch,
        hs: HomingStep,
        rng: np.random.Generator,
    ) -> FollowResult | None:
        """A cycle with a homing step: arrive, switch to the next node, fail or step on."""
        cfg = self.config
        leg = run.current
        run.rms = hs.rms_error_rad
        leg.progress(hs.rms_error_rad)
        nxt = run.targets[1] if len(run.targets) > 1 else None
        next_view, next_step = None, None
        if nxt is not None and checks_next(leg.cycles, cfg.next_check_every):
            next_match = self._match(run, view, nxt, rng)
            next_step = self._homing(next_match, rng)
            if next_step is not None:
                next_view = NextView(next_match.inliers, next_step.rms_error_rad)
        decision = leg_decision(
            leg, hs.rms_error_rad, hs.arrived, nxt is None, match.inliers, cfg, next_view
        )
        if isinstance(decision, Continue):
            if isinstance(hs, _Blind):
                return self._on_blind(run, obs, view, rng)
            run.blind = 0
            self.robot.command(hs.step)
            return None
        run.blind = 0
        if isinstance(decision, (Arrive, Switch)):
            target = leg.to_node
            self._end_leg(run, True, decision.reason)
            run.reached.append(target)
            if not (isinstance(decision, Switch) and decision.by_next):
                self._learn(run, target, view, obs)
            if isinstance(decision, Arrive):
                self._event(run, "arrival", f"goal {target}", node=target)
                return self._finish(run, True, "arrived")
            self._event(run, "arrival", f"node {target}", node=target)
            run.targets.pop(0)
            self._start_leg(run, target, run.targets[0])
            step = next_step if decision.by_next and next_step is not None else hs
            self.robot.command(step.step)  # a blind step is zero: the next leg looks again
            return None
        assert isinstance(decision, Fail)
        return self._on_fail(run, obs, view, decision.reason, rng)

    def _on_fail(
        self, run: _Run, obs: Observation, view: Snapshot, reason: str, rng: np.random.Generator
    ) -> FollowResult | None:
        """A failed leg: back to the node it came from, or relocalise, then replan."""
        leg = run.current
        self.robot.stop()
        self._end_leg(run, False, reason)
        if leg.from_node is not None:
            return self._replan(run, leg.from_node)  # head back where we came from
        if run.relocalisations >= self.config.max_relocalisations:
            return self._finish(run, False, f"{reason}, and too many relocalisations")
        node = self._relocalise(run, obs.image, rng, view)
        if node is None:
            return self._finish(run, False, f"{reason}, and not in the map")
        return self._replan(run, node)

    # -- legs, plans, the end ---------------------------------------------------------

    def _start_leg(self, run: _Run, a: str | None, b: str) -> None:
        if a is not None:
            run.stats.setdefault("-".join(edge_key(a, b)), EdgeStats()).attempts += 1
        self._event(
            run, "leg_start", f"{a} -> {b}", **{"from": a, "to": b}, route=list(run.planned)
        )
        run.leg = Leg(a, b, self._budget(a, b))
        run.bridge, run.bridge_tried = None, False
        run.chosen.pop(b, None)  # choose the target's closest experience afresh

    def _end_leg(self, run: _Run, success: bool, reason: str) -> None:
        leg = run.current
        run.legs.append(LegResult(leg.from_node, leg.to_node, success, leg.cycles, reason))
        if leg.from_node is None:
            return
        key = edge_key(leg.from_node, leg.to_node)
        s = run.stats.setdefault("-".join(key), EdgeStats())
        if success:
            s.successes += 1
            return
        s.failures += 1
        if s.failures >= self.config.max_edge_failures:
            self.planner.block(*key)
        else:
            self.planner.mark_failed(*key)
        self._event(run, "edge_failed", f"{key[0]}-{key[1]}: {reason}", "warn", edge=list(key))

    def _relocalise(
        self,
        run: _Run,
        image: NDArray[np.uint8],
        rng: np.random.Generator,
        view: Snapshot | None = None,
    ) -> str | None:
        """The node the robot is at: the relocaliser's answer, else (``near_min_inliers``)
        the node around the leg in progress that ``view`` (this cycle's, of ``image``)
        matches best."""
        run.relocalisations += 1
        node = self.relocaliser(image)
        if node is not None:
            self._event(run, "relocalised", f"at node {node}", node=str(node))
            return str(node)
        near = self._near_route(run, view, rng) if view is not None else None
        if near is None:
            self._event(run, "relocalised", "not in the map", "warn", node=None)
            return None
        node, inliers = near
        text = f"at node {node} (near the route: {inliers} inliers)"
        self._event(run, "relocalised", text, node=node, near_route=True, inliers=inliers)
        return node

    def _near_route(
        self, run: _Run, view: Snapshot, rng: np.random.Generator
    ) -> tuple[str, int] | None:
        """The node with the most inliers, at least ``near_min_inliers``, among the leg's
        two nodes, the node reached last and their neighbours in the map; or None."""
        cfg = self.config
        if cfg.near_min_inliers == 0 or run.leg is None:
            return None
        g = self.map.graph
        around: set[str] = set()
        for n in (run.leg.from_node, run.leg.to_node, *run.reached[-1:]):
            if n is not None and n in g:
                around |= {str(n), *(str(m) for m in g.neighbors(n))}
        if not around:
            return None
        best, most = None, cfg.near_min_inliers - 1
        for n in sorted(around):
            inliers = self._match(run, view, n, rng).inliers
            if inliers > most:
                best, most = n, inliers
        return None if best is None else (best, most)

    def _plan(self, run: _Run, node: str, include_node: bool) -> list[str] | NoRoute:
        """The targets from ``node`` to the goal (``node`` itself first if ``include_node``)."""
        route = self.planner.plan(node, run.goal)
        if isinstance(route, NoRoute):
            return route
        run.planned = list(route.nodes)
        if not run.initial:
            run.initial = list(run.planned)
        return list(route.nodes) if include_node else list(route.nodes[1:])

    def _replan(self, run: _Run, node: str) -> FollowResult | None:
        """A new route from ``node``; its first leg homes to ``node`` itself."""
        if run.replans >= self.config.max_replans:
            return self._finish(run, False, "too many replans")
        run.replans += 1
        route = self._plan(run, node, include_node=True)
        if isinstance(route, NoRoute):
            return self._finish(run, False, route.reason)
        self._event(run, "replanned", " -> ".join(run.planned), route=list(run.planned), start=node)
        run.targets = route
        self._start_leg(run, None, route[0])
        return None

    def _finish(self, run: _Run, success: bool, reason: str) -> FollowResult:
        self.robot.stop()
        self._event(run, "run_end", reason, "info" if success else "error", success=success)
        return FollowResult(
            success,
            reason,
            run.goal,
            run.reached,
            run.planned,
            run.legs,
            run.replans,
            run.relocalisations,
            run.cycles,
            run.stats,
            run.rms,
            run.initial,
            dict(run.learned),
            run.unlevel,
        )
