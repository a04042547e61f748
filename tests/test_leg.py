"""The pure leg rule: when a leg arrives, switches, fails or goes on (table tests)."""

from __future__ import annotations

import math

import pytest

from topo_nav.navigation._leg import (
    Arrive,
    Continue,
    Fail,
    Leg,
    NextView,
    Switch,
    checks_next,
    leg_decision,
)
from topo_nav.navigation.follow import FollowConfig

RULES = FollowConfig()  # pass 0.05, settle 0.03 for 8 cycles, margin 1.0, stall 30


def leg(cycles: int = 10, best_cycle: int = 9, budget: int = 100) -> Leg:
    return Leg("a", "b", budget, cycles=cycles, best_rms=0.1, best_cycle=best_cycle)


# (leg, rms, arrived, is_goal, inliers, next view, expected decision)
CASES = [
    # The goal: the controller's arrival, or a settled error.
    (leg(), 0.011, True, True, 50, None, Arrive("converged on the goal")),
    (leg(), 0.04, False, True, 50, None, Continue()),
    (leg(cycles=20, best_cycle=12), 0.029, False, True, 50, None, Arrive("converged on the goal")),
    (leg(cycles=19, best_cycle=12), 0.029, False, True, 50, None, Continue()),
    (leg(cycles=20, best_cycle=12), 0.031, False, True, 50, None, Continue()),
    # The goal ignores the pass threshold and any next view.
    (leg(), 0.02, False, True, 50, NextView(90, 0.001), Continue()),
    # An intermediate node: below the pass threshold, arrived, or settled.
    (leg(), 0.049, False, False, 50, None, Switch("reached")),
    (leg(), 0.051, False, False, 50, None, Continue()),
    (leg(), 0.2, True, False, 50, None, Switch("reached")),
    (leg(cycles=20, best_cycle=12), 0.029, False, False, 50, None, Switch("reached")),
    # ... or the next node matches better: as many inliers (margin 1) and a smaller error.
    (leg(), 0.2, False, False, 50, NextView(50, 0.19), Switch("reached", by_next=True)),
    (leg(), 0.2, False, False, 50, NextView(49, 0.1), Continue()),
    (leg(), 0.2, False, False, 50, NextView(80, 0.2), Continue()),
    # Budget and stall.
    (
        leg(cycles=101, best_cycle=90),
        0.2,
        False,
        False,
        50,
        None,
        Fail("no arrival within 100 cycles"),
    ),
    (leg(cycles=101), 0.04, False, False, 50, None, Switch("reached")),  # reaching wins
    (leg(cycles=100, best_cycle=90), 0.2, False, False, 50, None, Continue()),
    (leg(cycles=50, best_cycle=19), 0.2, False, True, 50, None, Fail("no progress for 30 cycles")),
    (leg(cycles=50, best_cycle=20), 0.2, False, True, 50, None, Continue()),
]


@pytest.mark.parametrize(
    ("state", "rms", "arrived", "is_goal", "inliers", "nxt", "expected"), CASES
)
def test_leg_decision_table(state, rms, arrived, is_goal, inliers, nxt, expected) -> None:
    assert leg_decision(state, rms, arrived, is_goal, inliers, RULES, nxt) == expected


def test_switch_margin_scales_the_inliers_needed() -> None:
    rules = FollowConfig(switch_margin=1.5)
    assert leg_decision(leg(), 0.2, False, False, 40, rules, NextView(59, 0.1)) == Continue()
    assert leg_decision(leg(), 0.2, False, False, 40, rules, NextView(60, 0.1)) == Switch(
        "reached", by_next=True
    )


def test_progress_counts_only_five_percent_improvements() -> None:
    state = Leg(None, "b", 10)
    for cycle, rms in enumerate([0.2, 0.195, 0.18, 0.179, 0.1], start=1):
        state.cycles = cycle
        state.progress(rms)
    assert state.best_rms == 0.1 and state.best_cycle == 5
    state = Leg(None, "b", 10)
    state.cycles = 1
    state.progress(0.2)
    state.cycles = 2
    state.progress(0.195)  # 2.5% better: not progress
    assert (state.best_rms, state.best_cycle) == (0.2, 1)
    assert math.isinf(Leg(None, "b", 10).best_rms)


@pytest.mark.parametrize(
    ("every", "cycles"),
    [(1, [1, 2, 3, 4, 5, 6, 7]), (2, [1, 3, 5, 7]), (3, [1, 4, 7])],
)
def test_checks_next_on_the_first_cycle_and_every_nth_after(every: int, cycles) -> None:
    assert [c for c in range(1, 8) if checks_next(c, every)] == cycles
