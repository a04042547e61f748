"""``RouteFollower``: reach a goal node by chaining node-to-node homing legs.

Each leg homes to the next node's snapshot with :class:`~topo_nav.core.homing.HomingController`
on the bearings of verified feature matches. A node counts as reached from the images
alone (:func:`topo_nav.navigation._leg.leg_decision`): the separation-angle error falls
below a threshold, or the node after it now matches better; the follower then moves on
without stopping. At the goal it converges on the goal snapshot until the controller
says arrived.

Failures, handled the way a robot in the field needs:

- too few verified matches for several cycles = lost: a ground robot first drives back
  by odometry to where its target last matched and looks again there
  (``FollowConfig.retreat``); lost there too (or unable to), it stops, relocalises and
  replans from the node found (found nowhere, it takes the leg again, from the node it
  reached last if it still stands there by odometry); a leg whose target stops
  matching while the robot still stands at the node the leg started from first
  bridges the gap
  (:mod:`topo_nav.navigation._bridge`): it drives on its odometry toward the target,
  along the direction the map's two snapshots give and as far as the edge's taught
  length, and looks for the target again on the way; a direction estimator that
  answers "no direction" (:class:`~topo_nav.vision.direction.NoDirection`, or a
  direction with flags when ``FollowConfig.on_flagged`` says so) for several cycles in
  a row is handled the same way (the robot stands still meanwhile);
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

The follower is built from its states, a module each: on a leg (:mod:`._on_leg`),
lost and relocalising (:mod:`._lost`), bridging (:mod:`._bridging`), and learning, with
the choice of a node's closest experience (:mod:`._experiences`); what a run keeps and
returns is :mod:`._run_state`, its settings :mod:`._follow_config`. This module holds
the run itself, top-down: :meth:`RouteFollower.run`, then one cycle, then the plans.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..core.homing import HomingController, HomingStep
from ..core.seeding import check_generator
from ..core.snapshot import Snapshot
from ..errors import InputError
from ..mapping.topomap import map_record
from ..records import CycleRecord, Observer, ignore
from ..records import PoseXYZYaw as Pose
from ..vision.camera_direction import CameraDirection
from ..vision.confidence import FlagChecks
from ..vision.features import check_map_kind
from ..vision.matching import ViewMatch, with_threads
from ._bridging import Bridging
from ._experiences import Experiences
from ._follow_config import FollowConfig
from ._lost import Lost
from ._on_leg import OnLeg
from ._run_state import EdgeStats, FollowResult, LegResult, MapView, RunState
from .perception import Perception, Relocaliser, VisionPerception, map_relocaliser
from .planner import NoRoute, Planner
from .robot import Observation, Robot, RobotSilent

if TYPE_CHECKING:
    from ..mapping.topomap import TopoMap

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
    "follower_for",
    "map_relocaliser",
]


#: A leg's reason when the robot's images stopped on it.
SILENT = "the robot went silent"


def _stepping(flags: FlagChecks) -> FlagChecks:
    """``flags`` for a follower that steps on a flagged answer all the same: without the
    checks that cost work per cycle (the reversed rival's search, the inliers'
    similarity), which would change no step."""
    return dataclasses.replace(flags, max_rival_share=math.inf, min_inlier_similarity=0.0)


class RouteFollower(OnLeg, Lost, Bridging, Experiences):
    """Follows routes over one map with one robot.

    Parameters
    ----------
    topomap
        The map (:class:`MapView`): ``graph`` (networkx) and ``snapshot(node)``.
    robot
        Anything implementing :class:`~topo_nav.navigation.robot.Robot`.
    perception
        Images to views and verified matches (:class:`Perception`). Its ``camera``, where
        it has one (:class:`VisionPerception`), gives the direction's confidence gate
        and flags (:meth:`~topo_nav.vision.camera_direction.CameraDirection.for_camera`, as
        ``homing-vector``'s, without the search for a reversed rival and the inliers'
        similarity where ``config.on_flagged`` steps on a flagged answer all the same:
        13 ms of a 1024 x 512 panorama's direction that would change no step,
        ``tools/bench_gate.py``); else the defaults. The estimator is
        ``config.direction``.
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
        camera = getattr(perception, "camera", None)  # stand-ins in tests have none
        method = self.config.direction
        policy = (
            CameraDirection(method)
            if camera is None
            else CameraDirection.for_camera(camera, method=method)
        )
        flags = policy.flags
        if self.config.on_flagged == "step" and flags is not None and flags != _stepping(flags):
            # a flag changes no step: spare the search for a reversed rival, the similarity
            policy = dataclasses.replace(policy, flags=_stepping(flags))
        self.direction: CameraDirection = policy
        self.planner = Planner(topomap.graph, self.config.planner, blocked={*blocked})
        built, used = getattr(topomap, "vision", None), getattr(perception, "config", None)
        if built is not None and used is not None:  # real images: one kind of features
            check_map_kind(built.features.detector, used.features.detector, "followed")

    # -- records --------------------------------------------------------------------

    def _node_pose(self, node: str) -> Pose | None:
        return self.node_poses(node) if self.node_poses is not None else None

    def _cycle_record(
        self,
        run: RunState,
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

    # -- the run: top-down ----------------------------------------------------------

    def run(self, goal: str, rng: np.random.Generator, start: str | None = None) -> FollowResult:
        """Drive the robot to ``goal``; ``start`` is the node it stands at, if known."""
        check_generator(rng)
        run = RunState(goal=str(goal))
        self.observer(map_record(self.map, self._node_pose))
        run.stamp = self.robot.observe().stamp  # RobotSilent here: no robot to drive
        self._event(
            run, "run_start", f"goal {run.goal}", goal=run.goal, start=start,
            direction=self.config.direction,  # the estimator that ran ("auto" resolved)
        )  # fmt: skip
        try:
            return self._drive(run, start, rng)
        except RobotSilent as exc:  # mid-route: a run that did not arrive, legs kept
            if run.leg is not None:  # not the edge's failure: its statistics stay
                self._end_leg(run, False, SILENT, edge=False)
            return self._finish(run, False, str(exc))

    def _drive(self, run: RunState, start: str | None, rng: np.random.Generator) -> FollowResult:
        """The run from its first frame: localise or start at ``start``, then cycle."""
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

    def _cycle(self, run: RunState, rng: np.random.Generator) -> FollowResult | None:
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
        if self._retreating(run):
            return None
        if hs is None:
            run.blind = 0
            return self._on_lost(run, obs, view, match, rng)
        run.lost = 0
        self._saw(run)
        return self._on_step(run, obs, view, match, hs, rng)

    def _plan(self, run: RunState, node: str, include_node: bool) -> list[str] | NoRoute:
        """The targets from ``node`` to the goal (``node`` itself first if ``include_node``)."""
        route = self.planner.plan(node, run.goal)
        if isinstance(route, NoRoute):
            return route
        run.planned = list(route.nodes)
        if not run.initial:
            run.initial = list(run.planned)
        return list(route.nodes) if include_node else list(route.nodes[1:])

    def _replan(self, run: RunState, node: str) -> FollowResult | None:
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

    def _finish(self, run: RunState, success: bool, reason: str) -> FollowResult:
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


def follower_for(
    m: TopoMap,
    robot: Robot,
    *,
    planar: bool,
    config: FollowConfig | None = None,
    observer: Observer = ignore,
    ground_truth: Callable[[], Pose] | None = None,
) -> RouteFollower:
    """The follower of map ``m`` for ``robot``: the map's camera and vision settings
    (``planar`` for a ground robot), its localiser to relocalise with, and ``config``
    (None: the home-direction estimator measured best for the camera and the motion,
    :func:`topo_nav.vision.direction.best_method_for`; its ``threads`` the cores the views
    may use). One way to build a follower,
    for the simulated run, the robot run and the benchmarks alike."""
    from ..vision.direction import best_method_for

    if m.camera is None:
        raise InputError("the map has no camera model to follow it with")
    vision = dataclasses.replace(m.vision, planar=planar)
    if config is None:
        config = FollowConfig(direction=best_method_for(m.camera, planar=planar))
    vision = with_threads(vision, config.threads)
    return RouteFollower(
        m,
        robot,
        VisionPerception(m.camera, vision),
        map_relocaliser(m, m.camera, vision),
        config,
        observer=observer,
        ground_truth=ground_truth,
        node_poses=m.pose,
    )
