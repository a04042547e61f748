"""On a leg: one cycle's homing step, and what it decides (step on, arrive, switch to
the next node, fail); legs start and end here, with their edge statistics."""

from __future__ import annotations

import numpy as np

from ..core.bearings import planar_pair
from ..core.homing import HomingStep, agreeing_landmarks
from ..core.snapshot import Snapshot
from ..vision.confidence import NoDirection
from ..vision.matching import MIN_BISECTOR, ViewMatch
from ._follow_config import BISECTOR
from ._leg import Arrive, Continue, Fail, Leg, NextView, Switch, checks_next, leg_decision
from ._run_state import (
    BlindStep,
    EdgeStats,
    FollowerParts,
    FollowResult,
    LegResult,
    RunState,
    spread_subset,
)
from .planner import edge_key
from .robot import Observation


class OnLeg(FollowerParts):
    """Homing along a leg, and its end."""

    def _homing(self, match: ViewMatch, rng: np.random.Generator) -> HomingStep | None:
        """The controller's step on a match's inliers, or None if too few to home on.

        With a direction estimator other than the law, the step keeps the law's length
        and takes the estimator's direction; where the estimator finds no direction, or
        gives one with flags and ``on_flagged`` is ``"no-direction"``,
        ``on_no_direction`` decides.
        """
        cfg = self.config
        if match.inliers < cfg.min_inliers:
            return None
        idx = spread_subset(match.inliers, cfg.max_features, rng)
        c, h = match.current_bearings[idx], match.home_bearings[idx]
        if self.robot.dim == 2:
            c, h = planar_pair(c, h)
        if cfg.near_home_rad is not None:
            keep = agreeing_landmarks(c, h, cfg.near_home_rad)
            c, h = c[keep], h[keep]
        if c.shape[0] < max(MIN_BISECTOR, cfg.min_inliers // 2):
            return None
        hs = self.controller.step(c, h)
        if cfg.direction in BISECTOR or hs.arrived:
            return hs
        try:
            home = self.direction.estimate(match, rng)
            if home.confidence.flags and cfg.on_flagged == "no-direction":
                raise NoDirection("; ".join(home.confidence.flags), home.confidence)
        except NoDirection:
            if cfg.on_no_direction == "law":
                return hs
            return BlindStep(
                hs.vector, np.zeros_like(hs.step), hs.errors_rad, hs.rms_error_rad, False
            )
        d = home.vector[: self.robot.dim]
        norm = float(np.linalg.norm(d))
        if home.at_home or norm == 0.0:
            return hs
        length = float(np.linalg.norm(hs.step))
        return HomingStep(hs.vector, d * (length / norm), hs.errors_rad, hs.rms_error_rad, False)

    def _budget(self, a: str | None, b: str) -> int:
        cfg = self.config
        length = 1.0
        if a is not None and self.map.graph.has_edge(a, b):
            length = self.planner.cost(a, b)
        return int(cfg.leg_budget_min_cycles + cfg.leg_budget_factor * length / cfg.homing.max_step)

    def _on_step(
        self,
        run: RunState,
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
            if isinstance(hs, BlindStep):
                return self._on_blind(run, obs, view, rng)
            run.blind = 0
            self.robot.command(hs.step)
            return None
        run.blind = 0
        if isinstance(decision, (Arrive, Switch)):
            target = leg.to_node
            self._end_leg(run, True, decision.reason)
            run.reached.append(target)
            run.arrived = (target, np.array(self.robot.odometry()[:2]))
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
        self, run: RunState, obs: Observation, view: Snapshot, reason: str, rng: np.random.Generator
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

    def _start_leg(self, run: RunState, a: str | None, b: str) -> None:
        if a is not None:
            run.stats.setdefault("-".join(edge_key(a, b)), EdgeStats()).attempts += 1
        self._event(
            run, "leg_start", f"{a} -> {b}", **{"from": a, "to": b}, route=list(run.planned)
        )
        run.leg = Leg(a, b, self._budget(a, b))
        run.bridge, run.bridge_tried = None, False
        run.chosen.pop(b, None)  # choose the target's closest experience afresh

    def _end_leg(self, run: RunState, success: bool, reason: str, edge: bool = True) -> None:
        """Record the leg; with ``edge``, in its edge's statistics too (a failure marks
        the edge failed, or blocks it): False where the edge is not what failed."""
        leg = run.current
        run.legs.append(LegResult(leg.from_node, leg.to_node, success, leg.cycles, reason))
        if leg.from_node is None or not edge:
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
