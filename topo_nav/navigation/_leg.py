"""One leg of a route: its progress and the pure rule that ends it.

A leg homes from one node toward the next. Each cycle with a homing step,
:func:`leg_decision` reads the leg's progress, the step's RMS separation-angle error
(the RMS of the paper's Eq. 1-2 errors) and, on the cycles that match it
(:func:`checks_next`), how the node after the target matches, and says what happens:
:class:`Arrive` (at the goal), :class:`Switch` (an intermediate node is reached: home
on the next one), :class:`Fail` or :class:`Continue`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class LegRules(Protocol):
    """The settings :func:`leg_decision` reads (a
    :class:`~topo_nav.navigation.follow.FollowConfig`)."""

    @property
    def pass_error_rad(self) -> float: ...
    @property
    def settle_error_rad(self) -> float: ...
    @property
    def settle_cycles(self) -> int: ...
    @property
    def switch_margin(self) -> float: ...
    @property
    def stall_cycles(self) -> int: ...


@dataclass
class Leg:
    """The leg in progress: from a node (None after a relocalisation) to a node.

    ``best_rms`` is the lowest RMS error so far that improved on the one before by at
    least 5%; ``best_cycle`` the leg cycle it came on.
    """

    from_node: str | None
    to_node: str
    budget: int
    cycles: int = 0
    best_rms: float = math.inf
    best_cycle: int = 0

    def progress(self, rms: float) -> None:
        """Note this cycle's RMS error."""
        if rms < self.best_rms * 0.95:
            self.best_rms, self.best_cycle = rms, self.cycles

    def settled(self, rms: float, rules: LegRules) -> bool:
        """Close (below ``settle_error_rad``) and no better for ``settle_cycles`` cycles."""
        return rms < rules.settle_error_rad and self.cycles - self.best_cycle >= rules.settle_cycles


@dataclass(frozen=True)
class NextView:
    """How the node after the target matches this cycle: inliers and RMS error."""

    inliers: int
    rms_error_rad: float


@dataclass(frozen=True)
class Arrive:
    """The goal is reached."""

    reason: str


@dataclass(frozen=True)
class Switch:
    """The target (not the goal) is reached; ``by_next``: because the next node matched better."""

    reason: str
    by_next: bool = False


@dataclass(frozen=True)
class Continue:
    """Keep homing on the target."""


@dataclass(frozen=True)
class Fail:
    """The leg failed."""

    reason: str


LegDecision = Arrive | Switch | Continue | Fail


def checks_next(cycles: int, every: int) -> bool:
    """Whether leg cycle ``cycles`` (from 1) matches the next node: the first, then every
    ``every``-th (1, 1 + every, 1 + 2 every, ...)."""
    return (cycles - 1) % every == 0


def leg_decision(
    leg: Leg,
    rms: float,
    arrived: bool,
    is_goal: bool,
    inliers: int,
    rules: LegRules,
    next_view: NextView | None = None,
) -> LegDecision:
    """What a cycle with a homing step does to the leg (pure).

    Parameters
    ----------
    leg
        The leg, with this cycle counted and its progress noted.
    rms, arrived
        The step's RMS error (radians) and the controller's arrival flag (its
        ``arrival_error_rad``, the one arrival threshold).
    is_goal
        The target is the route's goal.
    inliers
        Verified matches on the target this cycle.
    rules
        The follower's settings.
    next_view
        The next node's match this cycle, if it was matched.

    Returns
    -------
    At the goal: :class:`Arrive` when the controller says arrived or the error has
    settled. Elsewhere: :class:`Switch` when arrived, below ``pass_error_rad`` or settled,
    or when the next node has at least ``switch_margin`` times the inliers and a smaller
    error. Otherwise :class:`Fail` past the budget or with no 5% progress in
    ``stall_cycles`` cycles, else :class:`Continue`.
    """
    settled = leg.settled(rms, rules)
    if is_goal:
        if arrived or settled:
            return Arrive("converged on the goal")
    elif arrived or rms < rules.pass_error_rad or settled:
        return Switch("reached")
    elif (
        next_view is not None
        and next_view.inliers >= rules.switch_margin * inliers
        and next_view.rms_error_rad < rms
    ):
        return Switch("reached", by_next=True)
    if leg.cycles > leg.budget:
        return Fail(f"no arrival within {leg.budget} cycles")
    if leg.cycles - leg.best_cycle > rules.stall_cycles:
        return Fail(f"no progress for {rules.stall_cycles} cycles")
    return Continue()
