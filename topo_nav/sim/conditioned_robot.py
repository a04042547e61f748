"""A simulated robot that repeats a route under :mod:`topo_nav.sim.conditions`.

:class:`ConditionedRobot` wraps a :class:`~topo_nav.sim.robot.SimRobot`: it moves the
same way (furniture blocks it too) and its camera sees the world through a
:class:`~topo_nav.sim.conditions.ConditionedView`. :func:`follow_under` runs the route
follower with it the way :func:`topo_nav.sim.teach_repeat.follow_in_sim` runs a plain
``SimRobot``, and measures the run the same way.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..mapping.topomap import TopoMap
from ..navigation.robot import Observation
from ..navigation.scoring import FollowRun
from ..records import PoseXYZYaw as Pose
from .conditions import ConditionedView, Conditions
from .floorplan import World
from .robot import SimRobot
from .teach_repeat import follow_in_sim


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
    **kwargs: Any,
) -> tuple[FollowRun, ConditionedRobot]:
    """:func:`~topo_nav.sim.teach_repeat.follow_in_sim` (``kwargs`` are its keywords)
    under ``conditions``.

    The furniture keeps clear of every map edge; the run's seed draws the noise and
    RANSAC, the conditions' own seed the changes. Returns the run and the robot (its
    ``view`` holds the furniture, people and lamps that were drawn).
    """
    made: list[ConditionedRobot] = []

    def wrap(sim: SimRobot) -> ConditionedRobot:
        made.append(ConditionedRobot(sim, conditions, keep_clear=map_paths(m)))
        return made[-1]

    run = follow_in_sim(m, world, goal, wrap_robot=wrap, **kwargs)
    return run, made[0]


def taught_length(m: TopoMap, nodes: Sequence[str]) -> float:
    """Length in metres of a route over the map's edges (odometry lengths where stored)."""
    total = 0.0
    for a, b in itertools.pairwise(nodes):
        length = m.graph.edges[a, b].get("length")
        total += float(length) if length is not None else math.dist(m.pose(a)[:3], m.pose(b)[:3])
    return total
