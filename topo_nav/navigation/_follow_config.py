"""The settings of a route-following run (:class:`FollowConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.homing import HomingConfig
from ..vision.features import MAX_THREADS
from ..vision.methods import METHODS
from .planner import PlannerConfig

BISECTOR = ("bisector", "bisector-all")  # the paper's law, run by the HomingController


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
        :data:`topo_nav.vision.methods.METHODS`. ``"bisector"`` and ``"bisector-all"``
        are the paper's law run by the controller, on the pairs of ``homing.pairs``
        (``"ring"``: the paper's consecutive pairs; ``"all"``: every pair, our
        extension). The others (``"epipolar"``, ``"five-point"``, ...) are computed
        from the two views and take only the step length from the law; where the views
        were taken from one place the law's step is used. Their answers pass the
        camera's confidence gate (:func:`topo_nav.vision.confidence.gate_for`, as in
        ``homing-vector``). Where they find no direction
        (:class:`~topo_nav.vision.direction.NoDirection`), ``on_no_direction`` decides.
        :func:`topo_nav.vision.direction.best_method_for` picks one for a camera: the
        default here is the paper's law, which the landmark worlds run, while
        :func:`~topo_nav.navigation.follow.follower_for` (``config`` None) and
        ``topo-nav follow`` take the camera's measured estimator; a ``FollowConfig`` made
        for images should name it (``direction=best_method_for(camera, planar=True)``).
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
        ``tools/bench_conditions.py``: with ``"recover"`` 25% of the night routes
        arrive against 95% with the law, where the estimator's gate refuses verified
        matches the law still homes on (``BENCHMARKS.md``, summary row 12 §1).
    no_direction_cycles
        See ``on_no_direction``.
    on_flagged : {"step", "no-direction"}
        A direction the estimator gives with flags (``Confidence.flags``):
        ``"no-direction"`` treats it as "no direction" (``on_no_direction`` decides);
        ``"step"`` steps on it. The default is the one that measured better on night
        routes of ``tools/bench_conditions.py`` when the flags were added, in a run whose
        figures ``BENCHMARKS.md`` does not keep: taken as no direction, flags there cost
        cycles, replans and relocalisations (few cheirality votes at night: a sign test
        cannot reject a fair coin on fewer than 7), and no flagged wrong answer was seen
        in the rendered worlds the follower was measured in.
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
    retreat
        A ground robot lost on a leg (``lost_cycles`` cycles without a homing step)
        first drives back by odometry to where its target last matched well enough to
        home on, and looks again there; only if it is lost there too does it relocalise.
        Near a node one step on wrong matches can carry it out of the target's view (at
        night a few wrong verified matches put the law's error near a node at its
        full-step size), and standing still there only asks the relocaliser the same
        question again.
    learn
        Keep the view at every node reached (:attr:`FollowResult.learned`).
    leg_budget_factor, leg_budget_min_cycles
        Cycles a leg may take: ``min + factor * taught length / max_step``.
    stall_cycles
        A leg whose best error has not dropped by 5% in this many cycles has failed.
    max_features
        Largest number of matched bearings handed to the controller (a random subset).
    near_home_rad
        Near the target, where the median separation-angle error is below this, a
        landmark whose separation angles disagree grossly with the others' is a wrong
        correspondence and the step leaves it out
        (:func:`~topo_nav.core.homing.agreeing_landmarks`): one such match near home
        makes the law's RMS error and step large, and the robot overshoots a node it
        stands on. ``None`` (default) keeps every landmark. Measured at 0.03 on the
        night routes of ``tools/bench_conditions.py`` (``--near-home-rad``): goal
        errors and cycles fall (seed 0: median 0.010 m against 0.029, 62 cycles
        against 93), but over five draws 95 of 100 routes arrive against 98, so it is
        not the default.
    threads
        Cores the follower's views and matches may use (``FeatureConfig.threads``: a
        panorama's tiles detected, and its match's blocks of rows made, side by side);
        the steps are the same on any number. ``None`` (default) keeps the map's
        setting: 1 for a map loaded from disk, which keeps no thread count.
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
    on_flagged: str = "step"
    near_min_inliers: int = 12
    bridge: bool = True
    retreat: bool = True
    leg_budget_factor: float = 4.0
    leg_budget_min_cycles: int = 40
    stall_cycles: int = 30
    max_features: int = 120
    near_home_rad: float | None = None
    threads: int | None = None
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
        if self.on_flagged not in ("step", "no-direction"):
            raise ValueError(
                f"on_flagged must be 'step' or 'no-direction', got {self.on_flagged!r}"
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
        n = self.threads
        if n is not None and (int(n) != n or not 1 <= n <= MAX_THREADS):
            raise ValueError(f"threads must be None or an integer in [1, {MAX_THREADS}], got {n!r}")
        r = self.near_home_rad
        if r is not None and not (math.isfinite(r) and r > 0):
            raise ValueError(f"near_home_rad must be None or a positive number, got {r!r}")
        if not (math.isfinite(self.leg_budget_factor) and self.leg_budget_factor > 0):
            raise ValueError(f"leg_budget_factor must be positive, got {self.leg_budget_factor}")
