"""The a-contrario test of core/acontrario.py: the binomial tail against exact sums, the
chance of a random bearing near a great circle, and the number of false alarms."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from topo_nav.core.acontrario import (
    inlier_chance,
    log10_binomial_tail,
    log10_choose,
    log10_nfa,
    min_meaningful_inliers,
)


def _exact_tail(n: int, k: int, p: float) -> float:
    return sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k, n + 1))


@pytest.mark.parametrize(
    ("n", "k", "p"), [(10, 3, 0.2), (40, 1, 0.0175), (60, 25, 0.05), (7, 7, 0.5)]
)
def test_binomial_tail_equals_the_exact_sum(n, k, p):
    assert log10_binomial_tail(n, k, p) == pytest.approx(math.log10(_exact_tail(n, k, p)), abs=1e-9)


def test_binomial_tail_edges_and_no_underflow():
    assert log10_binomial_tail(50, 0, 0.1) == 0.0
    assert log10_binomial_tail(50, 51, 0.1) == -math.inf
    deep = log10_binomial_tail(5000, 2000, 0.0175)  # far below the smallest double
    assert math.isfinite(deep) and deep < -2000
    assert log10_choose(300, 3) == pytest.approx(math.log10(math.comb(300, 3)))
    assert log10_choose(3, 4) == -math.inf


def test_inlier_chance_is_the_share_of_the_sphere_near_a_great_circle():
    rng = np.random.default_rng(4)
    v = rng.normal(size=(400_000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for deg in (0.5, 1.0, 5.0):
        share = float(np.mean(np.abs(v[:, 2]) < math.sin(math.radians(deg))))
        assert share == pytest.approx(inlier_chance(deg), rel=0.03)


def test_nfa_falls_with_inliers_and_rises_with_matches_tried():
    nfa = [log10_nfa(300, k, 3, 1.0) for k in range(4, 301)]
    assert all(b < a for a, b in itertools.pairwise(nfa))
    assert log10_nfa(600, 30, 3, 1.0) > log10_nfa(300, 30, 3, 1.0) > log10_nfa(100, 30, 3, 1.0)
    assert log10_nfa(300, 3, 3, 1.0) == math.inf  # a minimal sample always fits
    assert log10_nfa(3, 3, 3, 1.0) == math.inf


def test_min_meaningful_inliers_is_where_nfa_drops_below_one():
    for n, s in ((30, 3), (300, 3), (300, 8), (2000, 3)):
        k = min_meaningful_inliers(n, s, 1.0)
        assert k is not None
        assert log10_nfa(n, k, s, 1.0) < 0.0 <= log10_nfa(n, k - 1, s, 1.0)
    # The bar grows with what was tried: 300 matches need more inliers than 30.
    assert min_meaningful_inliers(300, 3, 1.0) > min_meaningful_inliers(30, 3, 1.0)
    assert min_meaningful_inliers(3, 3, 1.0) is None  # a minimal sample proves nothing


def test_bad_input_names_the_value():
    with pytest.raises(ValueError, match="threshold_deg must lie in"):
        inlier_chance(0.0)
    with pytest.raises(ValueError, match="inliers <= matches"):
        log10_nfa(10, 11, 3, 1.0)
    with pytest.raises(ValueError, match="p in"):
        log10_binomial_tail(10, 2, 1.5)
