"""Bridging a gap: a leg whose target stops matching while the robot still stands at
the node it started from drives on its odometry toward the target
(:mod:`topo_nav.navigation._bridge` has the geometry)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..vision.matching import ViewMatch
from ._bridge import bridge_goal, bridge_step, reached_within, target_direction
from ._experiences import node_experiences
from ._run_state import FollowerParts, RunState


class Bridging(FollowerParts):
    """Driving a leg's bridge."""

    def _bridging(
        self, run: RunState, view: Snapshot, match: ViewMatch, rng: np.random.Generator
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
        step = bridge_step(self.robot.odometry(), run.bridge, max_step, reached_within(max_step))
        if step is None:
            return False  # there, and the target still does not match: lost as before
        self.robot.command(step)
        return True

    def _start_bridge(
        self, run: RunState, view: Snapshot, match: ViewMatch, rng: np.random.Generator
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
