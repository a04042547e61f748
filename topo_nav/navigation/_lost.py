"""Lost and relocalising: a cycle with nothing to home on, or no direction; after a
few such cycles drive back by odometry to where the target last matched and look again
(a ground robot), and when lost there too stop, relocalise (the localiser, else the
node around the leg that matches best) and replan."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..vision.matching import ViewMatch
from ._bridge import bridge_step, reached_within
from ._run_state import FollowerParts, FollowResult, RunState
from .planner import NoRoute, edge_key
from .robot import Observation


class Lost(FollowerParts):
    """Waiting, recovering and relocalising."""

    def _on_lost(
        self,
        run: RunState,
        obs: Observation,
        view: Snapshot,
        match: ViewMatch,
        rng: np.random.Generator,
    ) -> FollowResult | None:
        """A cycle with nothing to home on: bridge the gap if the leg can, else wait;
        after ``lost_cycles`` retreat to where the target last matched if the robot can
        (``FollowConfig.retreat``), else relocalise."""
        cfg = self.config
        if cfg.bridge and self._bridging(run, view, match, rng):
            return None
        run.lost += 1
        self.robot.command(np.zeros(self.robot.dim))
        if run.lost < cfg.lost_cycles:
            return None
        run.lost = 0
        text = f"{match.inliers} inliers on {run.current.to_node}"
        if cfg.retreat and self._start_retreat(run, text):
            return None
        return self._recover(run, obs, view, text, "lost", rng)

    def _saw(self, run: RunState) -> None:
        """This cycle homes on its target: remember where (odometry)."""
        x, y = self.robot.odometry()[:2]
        run.seen = (run.current.to_node, np.array([x, y]))

    def _start_retreat(self, run: RunState, text: str) -> bool:
        """Head back to where the leg's target last matched (once a sighting); False when
        the robot cannot (no sighting of this target, not a ground robot, already there)."""
        seen, run.seen = run.seen, None
        if seen is None or seen[0] != run.current.to_node or self.robot.dim != 2:
            return False
        if math.dist(self.robot.odometry()[:2], seen[1]) <= self._retreat_tolerance():
            return False
        run.retreat = seen[1]
        self._event(
            run, "lost", f"{text}: back by odometry to where it last matched", "warn",
            reason="retreat", node=run.current.to_node,
        )  # fmt: skip
        return self._retreating(run)

    def _retreating(self, run: RunState) -> bool:
        """Drive the retreat one step; False when there is none or it is over (a retreat
        goes on to its end whatever the cycle matches: the view there decides)."""
        if run.retreat is None:
            return False
        max_step = self.config.homing.max_step
        step = bridge_step(self.robot.odometry(), run.retreat, max_step, self._retreat_tolerance())
        if step is None:
            run.retreat = None  # there, and the target still does not match: lost again
            return False
        self.robot.command(step)
        return True

    def _retreat_tolerance(self) -> float:
        """How close to its point a retreat counts as there (a bridge's tolerance)."""
        return reached_within(self.config.homing.max_step)

    def _on_blind(
        self, run: RunState, obs: Observation, view: Snapshot, rng: np.random.Generator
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
        run: RunState,
        obs: Observation,
        view: Snapshot,
        text: str,
        reason: str,
        rng: np.random.Generator,
    ) -> FollowResult | None:
        """Stop, end the leg as failed, relocalise and replan. When the view is not in
        the map the leg starts again on the same target: from the node reached last if
        odometry says the robot still stands where it reached it (:meth:`_still_at`: so
        the leg can bridge the gap), else from nowhere; once the edge from that node
        has failed often enough to be blocked, the route is planned again from it, round
        the edge, where the map has a way (:meth:`_routed_around`)."""
        cfg = self.config
        target = run.current.to_node
        self.robot.stop()
        self._event(run, "lost", text, "warn", reason=reason)
        self._end_leg(run, False, reason)
        if run.relocalisations >= cfg.max_relocalisations:
            return self._finish(run, False, f"{reason}, and too many relocalisations")
        node = self._relocalise(run, obs.image, rng, view)
        if node is None:
            start = self._still_at(run, target)
            if start is not None and self._routed_around(run, start, target):
                return self._replan(run, start)
            self._start_leg(run, start, target)  # the same target
            return None
        return self._replan(run, node)

    def _routed_around(self, run: RunState, start: str, target: str) -> bool:
        """Whether the edge from ``start`` to ``target`` has failed often enough to be
        blocked (``FollowConfig.max_edge_failures``) and the planner has a way around it."""
        if edge_key(start, target) not in self.planner.blocked:
            return False
        return not isinstance(self.planner.plan(start, run.goal), NoRoute)

    def _still_at(self, run: RunState, target: str) -> str | None:
        """The node reached last, where odometry says the robot still stands there and the
        map joins it to ``target`` (a leg from it can bridge); else None."""
        if run.arrived is None or self.robot.dim != 2:
            return None
        node, xy = run.arrived
        if node == target or not self.map.graph.has_edge(node, target):
            return None
        if math.dist(self.robot.odometry()[:2], xy) > self.config.homing.max_step:
            return None
        return node

    def _relocalise(
        self,
        run: RunState,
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
        self, run: RunState, view: Snapshot, rng: np.random.Generator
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
