"""``RouteFollower``: reach a goal node by chaining node-to-node homing legs.

Each leg homes to the next node's snapshot with :class:`~topo_nav.core.homing.HomingController`
on the bearings of verified feature matches. A node counts as reached from the images
alone: the separation-angle error falls below a threshold, or the node after it now
matches better; the follower then moves on without stopping. At the goal it converges
on the goal snapshot.

Failures, handled the way a robot in the field needs:

- too few verified matches for several cycles = lost: stop, relocalise, replan from the
  node found;
- a leg that does not arrive within its budget (or stops making progress) marks its
  edge failed, the robot heads back to the node it came from, and the planner routes
  around the edge;
- a start away from any node first localises.

Every attempt, success and failure is counted per edge. The follower drives only the
:class:`~topo_nav.navigation.robot.Robot` protocol and never touches ground truth, except through
the optional ``ground_truth`` callable it uses for the records (evaluation only).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.homing import HomingConfig, HomingController, HomingStep
from ..records import CycleRecord, EventRecord, MapRecord, Observer, ignore
from ..vision.direction import METHODS as DIRECTION_METHODS
from .perception import LegView, Perception, Relocaliser, VisionPerception, map_relocaliser
from .planner import NoRoute, Planner, PlannerConfig, Route, edge_key
from .robot import Pose, Robot

__all__ = [
    "DIRECTIONS",
    "EdgeStats",
    "FollowConfig",
    "FollowResult",
    "LegResult",
    "LegView",
    "Perception",
    "Relocaliser",
    "RouteFollower",
    "VisionPerception",
    "map_relocaliser",
]

DIRECTIONS = DIRECTION_METHODS  # "bisector", "bisector-all", "epipolar", ...
BISECTOR = ("bisector", "bisector-all")  # the paper's law, run by the HomingController


@dataclass(frozen=True)
class FollowConfig:
    """Settings of :class:`RouteFollower`.

    Attributes
    ----------
    homing
        The controller; ``max_step`` is the robot's reach per cycle in metres.
    direction
        The home-direction estimator of every leg: ``"bisector"`` (the paper's law,
        Eq. 16, run by the controller on all pairs of ``homing.pairs``) or one of
        :data:`topo_nav.vision.direction.METHODS` computed from the two views (``"epipolar"``,
        ``"five-point"``, ...; the direction is theirs, the step length the law's).
        :func:`topo_nav.vision.direction.best_method_for` picks one for a camera.
    pass_error_rad
        RMS separation-angle error at which an intermediate node counts as reached.
    goal_error_rad
        RMS error at which the goal counts as reached.
    settle_error_rad, settle_cycles
        At the goal, below ``settle_error_rad``, arrival is also declared when the
        error has not improved for ``settle_cycles`` cycles (converged).
    switch_margin
        The next node "matches better" when its inliers are at least
        ``switch_margin`` times the target's and its RMS error is smaller.
    min_inliers, lost_cycles
        Fewer verified matches than ``min_inliers`` for ``lost_cycles`` cycles in a row
        means lost.
    leg_budget_factor, leg_budget_min_cycles
        Cycles a leg may take: ``min + factor * taught length / max_step``.
    stall_cycles
        A leg whose best error has not dropped by 5% in this many cycles has failed.
    max_features
        Largest number of matched bearings handed to the controller (a spread subset).
    next_check_every
        Match the node after the target every this many cycles (matching costs time).
    max_cycles, max_replans, max_relocalisations, max_edge_failures
        Bounds on the whole run; an edge that fails ``max_edge_failures`` times is
        blocked for the rest of the run (before that it is only a last resort).
    """

    homing: HomingConfig = field(
        default_factory=lambda: HomingConfig(
            pairs="all", max_step=0.15, full_step_error_rad=0.05, arrival_error_rad=1e-9
        )
    )
    direction: str = "bisector"
    pass_error_rad: float = 0.05
    goal_error_rad: float = 0.012
    settle_error_rad: float = 0.03
    settle_cycles: int = 8
    switch_margin: float = 1.0
    min_inliers: int = 8
    lost_cycles: int = 4
    leg_budget_factor: float = 4.0
    leg_budget_min_cycles: int = 40
    stall_cycles: int = 30
    max_features: int = 120
    next_check_every: int = 2
    max_cycles: int = 3000
    max_replans: int = 12
    max_relocalisations: int = 8
    max_edge_failures: int = 2

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {self.direction!r}")
        for name in ("pass_error_rad", "goal_error_rad", "settle_error_rad", "switch_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name in (
            "settle_cycles",
            "min_inliers",
            "lost_cycles",
            "leg_budget_min_cycles",
            "stall_cycles",
            "max_features",
            "next_check_every",
            "max_cycles",
            "max_edge_failures",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)!r}")
        for name in ("max_replans", "max_relocalisations"):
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
        }


def spread_subset(n: int, k: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """At most ``k`` of ``n`` row indices, drawn without replacement, in order."""
    if n <= k:
        return np.arange(n)
    return np.sort(rng.choice(n, size=k, replace=False))


def planar_bearings(b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Horizontal parts of body-frame bearings ``(N, 3)`` as unit rows ``(M, 2)``.

    Rows that point (almost) straight up or down carry no azimuth and are dropped.
    """
    xy = b[:, :2]
    norm = np.linalg.norm(xy, axis=1)
    keep = norm > 1e-3
    return xy[keep] / norm[keep, None]


@dataclass
class _Leg:
    """The leg in progress."""

    from_node: str | None
    to_node: str
    budget: int
    cycles: int = 0
    best_rms: float = math.inf
    best_cycle: int = 0


class RouteFollower:
    """Follows routes over one map with one robot.

    Parameters
    ----------
    topomap
        The map: ``graph`` (networkx) and ``snapshot(node) -> Snapshot``.
    robot
        Anything implementing :class:`~topo_nav.navigation.robot.Robot`.
    perception
        Images to verified matches (:class:`Perception`).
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
    """

    def __init__(
        self,
        topomap: Any,
        robot: Robot,
        perception: Perception,
        relocaliser: Relocaliser,
        config: FollowConfig | None = None,
        observer: Observer = ignore,
        ground_truth: Callable[[], Pose] | None = None,
        blocked: tuple[tuple[str, str], ...] = (),
    ) -> None:
        self.map = topomap
        self.robot = robot
        self.perception = perception
        self.relocaliser = relocaliser
        self.config = config or FollowConfig()
        self.observer = observer
        self.ground_truth = ground_truth
        self.controller = HomingController(self.config.homing)
        self.planner = Planner(topomap.graph, PlannerConfig(failed_cost=1000.0), blocked={*blocked})

    # -- records --------------------------------------------------------------------

    def _event(self, stamp: float, kind: str, text: str, level: str = "info", **data: Any) -> None:
        self.observer(EventRecord(stamp, kind, text, level, dict(data)))

    def _map_record(self) -> MapRecord:
        graph = self.map.graph
        poses = {}
        for n in graph.nodes:
            pose = self._node_pose(n)
            if pose is not None:
                poses[str(n)] = tuple(float(v) for v in pose)
        kinds = dict(graph.edges.items())
        loops = tuple(
            (str(a), str(b)) for (a, b), d in kinds.items() if d.get("kind") == "loop_closure"
        )
        return MapRecord(
            tuple(str(n) for n in graph.nodes),
            poses,
            tuple((str(a), str(b)) for a, b in graph.edges),
            loops,
        )

    def _node_pose(self, node: str) -> Pose | None:
        return self.map.snapshot(node).pose

    # -- one cycle's homing -----------------------------------------------------------

    def _homing(self, view: LegView, rng: np.random.Generator) -> HomingStep | None:
        """The controller's step on a view's matches, or None if too few to home on."""
        idx = spread_subset(view.inliers, self.config.max_features, rng)
        c, h = view.current_bearings[idx], view.home_bearings[idx]
        if self.robot.dim == 2:
            keep = (np.linalg.norm(c[:, :2], axis=1) > 1e-3) & (
                np.linalg.norm(h[:, :2], axis=1) > 1e-3
            )
            c, h = planar_bearings(c[keep]), planar_bearings(h[keep])
        if c.shape[0] < max(4, self.config.min_inliers // 2):
            return None
        hs = self.controller.step(c, h)
        if self.config.direction in BISECTOR:
            return hs
        direction = self.perception.home_direction(view, self.config.direction, rng)
        length = float(np.linalg.norm(hs.step))
        if direction is None or not np.all(np.isfinite(direction)):
            return hs
        d = np.asarray(direction, dtype=np.float64)[: self.robot.dim]
        norm = float(np.linalg.norm(d))
        if norm == 0.0:
            return hs
        return HomingStep(hs.vector, d * (length / norm), hs.errors_rad, hs.rms_error_rad, False)

    def _budget(self, a: str | None, b: str) -> int:
        cfg = self.config
        length = 1.0
        if a is not None and self.map.graph.has_edge(a, b):
            length = self.planner.cost(a, b)
        return int(cfg.leg_budget_min_cycles + cfg.leg_budget_factor * length / cfg.homing.max_step)

    # -- the run ----------------------------------------------------------------------

    def run(self, goal: str, rng: np.random.Generator, start: str | None = None) -> FollowResult:
        """Drive the robot to ``goal``; ``start`` is the node it stands at, if known."""
        cfg = self.config
        goal = str(goal)
        stats: dict[str, EdgeStats] = {}
        legs: list[LegResult] = []
        reached: list[str] = []
        planned: list[str] = []
        initial: list[str] = []
        counters = {"replans": 0, "relocalisations": 0, "cycles": 0}
        self.observer(self._map_record())
        stamp = self.robot.observe().stamp

        def finish(success: bool, reason: str, rms: float | None = None) -> FollowResult:
            self.robot.stop()
            self._event(stamp, "run_end", reason, "info" if success else "error", success=success)
            return FollowResult(
                success,
                reason,
                goal,
                reached,
                planned,
                legs,
                counters["replans"],
                counters["relocalisations"],
                counters["cycles"],
                stats,
                rms,
                initial,
            )

        def relocalise(image: NDArray[np.uint8]) -> str | None:
            counters["relocalisations"] += 1
            node = self.relocaliser(image)
            if node is None:
                self._event(stamp, "relocalised", "not in the map", "warn", node=None)
            else:
                self._event(stamp, "relocalised", f"at node {node}", node=str(node))
            return None if node is None else str(node)

        def plan(node: str, include_node: bool) -> list[str] | NoRoute:
            route = self.planner.plan(node, goal)
            if isinstance(route, NoRoute):
                return route
            assert isinstance(route, Route)
            planned[:] = list(route.nodes)
            if not initial:
                initial[:] = planned
            return list(route.nodes) if include_node else list(route.nodes[1:])

        self._event(stamp, "run_start", f"goal {goal}", goal=goal, start=start)
        if goal not in self.map.graph:
            return finish(False, f"goal node {goal!r} is not in the map")
        prev: str | None
        if start is None:
            node = relocalise(self.robot.observe().image)
            if node is None:
                return finish(False, "the start view is not in the map")
            targets = plan(node, include_node=True)
            prev = None
        else:
            targets = plan(str(start), include_node=False)
            prev = str(start)
            if not isinstance(targets, NoRoute):
                reached.append(prev)
                if not targets:
                    targets = [goal]  # already there: converge on the goal snapshot
                    prev = None
                    reached.clear()
        if isinstance(targets, NoRoute):
            return finish(False, targets.reason)

        def start_leg(a: str | None, b: str) -> _Leg:
            if a is not None:
                stats.setdefault("-".join(edge_key(a, b)), EdgeStats()).attempts += 1
            self._event(stamp, "leg_start", f"{a} -> {b}", **{"from": a, "to": b})
            return _Leg(a, b, self._budget(a, b))

        def end_leg(leg: _Leg, success: bool, reason: str) -> None:
            legs.append(LegResult(leg.from_node, leg.to_node, success, leg.cycles, reason))
            if leg.from_node is None:
                return
            key = edge_key(leg.from_node, leg.to_node)
            s = stats.setdefault("-".join(key), EdgeStats())
            if success:
                s.successes += 1
                return
            s.failures += 1
            if s.failures >= cfg.max_edge_failures:
                self.planner.block(*key)
            else:
                self.planner.mark_failed(*key)
            self._event(
                stamp, "edge_failed", f"{key[0]}-{key[1]}: {reason}", "warn", edge=list(key)
            )

        leg = start_leg(prev, targets[0])
        lost = 0
        rms: float | None = None
        while True:
            if counters["cycles"] >= cfg.max_cycles:
                end_leg(leg, False, "run budget")
                return finish(False, f"no arrival within {cfg.max_cycles} cycles", rms)
            obs = self.robot.observe()
            stamp = obs.stamp
            counters["cycles"] += 1
            leg.cycles += 1
            feats = self.perception.features(obs.image)
            target = leg.to_node
            nxt = targets[1] if len(targets) > 1 else None
            view = self.perception.match(feats, self.map.snapshot(target), rng)
            hs = self._homing(view, rng) if view.inliers >= cfg.min_inliers else None
            self._cycle_record(counters["cycles"], obs, feats, target, view, hs, goal)
            replan_from: str | None = None
            failure: str | None = None

            if hs is None:
                lost += 1
                self.robot.command(np.zeros(self.robot.dim))
                if lost < cfg.lost_cycles:
                    continue
                self.robot.stop()
                self._event(stamp, "lost", f"{view.inliers} inliers on {target}", "warn")
                end_leg(leg, False, "lost")
                if counters["relocalisations"] >= cfg.max_relocalisations:
                    return finish(False, "lost, and too many relocalisations", rms)
                node = relocalise(obs.image)
                lost = 0
                if node is None:
                    leg = start_leg(None, target)  # keep trying on the same target
                    continue
                replan_from, include = node, True
            else:
                lost = 0
                rms = hs.rms_error_rad
                if rms < leg.best_rms * 0.95:
                    leg.best_rms, leg.best_cycle = rms, leg.cycles
                if nxt is None:
                    done = rms < cfg.goal_error_rad or (
                        rms < cfg.settle_error_rad
                        and leg.cycles - leg.best_cycle >= cfg.settle_cycles
                    )
                    if done:
                        end_leg(leg, True, "converged on the goal")
                        reached.append(target)
                        self._event(stamp, "arrival", f"goal {target}", node=target)
                        return finish(True, "arrived", rms)
                else:
                    switched = rms < cfg.pass_error_rad or (
                        rms < cfg.settle_error_rad
                        and leg.cycles - leg.best_cycle >= cfg.settle_cycles
                    )
                    if (
                        not switched
                        and leg.cycles % cfg.next_check_every == 1 % cfg.next_check_every
                    ):
                        nview = self.perception.match(feats, self.map.snapshot(nxt), rng)
                        nhs = self._homing(nview, rng) if nview.inliers >= cfg.min_inliers else None
                        if (
                            nhs is not None
                            and nview.inliers >= cfg.switch_margin * view.inliers
                            and nhs.rms_error_rad < rms
                        ):
                            switched, hs = True, nhs
                    if switched:
                        end_leg(leg, True, "reached")
                        reached.append(target)
                        self._event(stamp, "arrival", f"node {target}", node=target)
                        targets.pop(0)
                        leg = start_leg(target, targets[0])
                if leg.cycles > leg.budget:
                    failure = f"no arrival within {leg.budget} cycles"
                elif leg.cycles - leg.best_cycle > cfg.stall_cycles:
                    failure = f"no progress for {cfg.stall_cycles} cycles"
                if failure is None:
                    self.robot.command(hs.step)
                    continue
                self.robot.stop()
                end_leg(leg, False, failure)
                if leg.from_node is not None:
                    replan_from, include = leg.from_node, True  # head back where we came from
                else:
                    if counters["relocalisations"] >= cfg.max_relocalisations:
                        return finish(False, f"{failure}, and too many relocalisations", rms)
                    node = relocalise(obs.image)
                    if node is None:
                        return finish(False, f"{failure}, and not in the map", rms)
                    replan_from, include = node, True

            # Replan from replan_from (the leg's first target is that node itself).
            if counters["replans"] >= cfg.max_replans:
                return finish(False, "too many replans", rms)
            counters["replans"] += 1
            new = plan(replan_from, include_node=include)
            if isinstance(new, NoRoute):
                return finish(False, new.reason, rms)
            self._event(
                stamp, "replanned", " -> ".join(planned), route=list(planned), start=replan_from
            )
            targets = new
            leg = start_leg(None, targets[0])

    def _cycle_record(
        self,
        cycle: int,
        obs: Any,
        feats: Any,
        target: str,
        view: LegView,
        hs: HomingStep | None,
        goal: str,
    ) -> None:
        if self.observer is ignore:
            return
        pose = self.ground_truth() if self.ground_truth is not None else None
        home = self._node_pose(target)
        goal_pose = self._node_pose(goal)
        dist = None
        if pose is not None and goal_pose is not None:
            dist = float(math.dist(pose[:3], goal_pose[:3]))
        d = self.robot.dim
        self.observer(
            CycleRecord(
                cycle=cycle,
                stamp=obs.stamp,
                pose=pose,
                home_pose=home,
                target_node=target,
                matches=view.matches,
                inliers=view.inliers,
                errors_rad=hs.errors_rad if hs is not None else np.zeros(0),
                rms_error_rad=hs.rms_error_rad if hs is not None else float("nan"),
                homing_vector=hs.vector if hs is not None else np.zeros(d),
                step=hs.step if hs is not None else np.zeros(d),
                image_bgr=obs.image,
                keypoints_px=self.perception.keypoints_px(feats),
                matched_px=view.matched_px,
                bearings=view.current_bearings,
                distance_to_goal=dist,
            )
        )
