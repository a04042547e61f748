"""The a-contrario test of a geometric match: is an inlier count more than chance gives?

A RANSAC fit of ``n`` putative matches that finds ``k`` inliers verifies a place only if
``k`` is unlikely under a background model in which the matches are unrelated
(Moisan & Stival, "A probabilistic criterion to detect rigid point matches between two
images and estimate the fundamental matrix", IJCV 2004; AC-RANSAC: Moisan, Moulon &
Monasse, "Automatic homographic registration of a pair of images, with a contrario
elimination of outliers", IPOL 2012). Under that model a pair of bearings falls within
``threshold`` of a given model's epipolar great circle with probability
``p0 = sin(threshold)`` (the share of the unit sphere within that angle of a great
circle), independently of the other pairs. The number of false alarms

    NFA(n, k) = (n - s) * C(n, s) * P(Binomial(n - s, p0) >= k - s)

counts the models a RANSAC could have tried (every minimal sample of ``s`` matches: its
``s`` rows fit by construction, so the tail runs over the other ``n - s``) times the
inlier counts it could have chosen between; a match is meaningful when NFA < 1
(epsilon = 1, the standard a-contrario choice: on average less than one false detection
among all the tests). The bar thus scales with what was tried: few matches need few
inliers, many matches need more. Pure ``math`` and numpy, in log10.
"""

from __future__ import annotations

import math

import numpy as np


def inlier_chance(threshold_deg: float) -> float:
    """``p0``: the share of the unit sphere within ``threshold_deg`` of a great circle.

    A direction uniform on the sphere has a uniform z component, so its angle to the
    equator is under ``a`` with probability ``sin(a)``.
    """
    if not (math.isfinite(threshold_deg) and 0.0 < threshold_deg < 90.0):
        raise ValueError(f"threshold_deg must lie in (0, 90), got {threshold_deg!r}")
    return math.sin(math.radians(threshold_deg))


def log10_binomial_tail(n: int, k: int, p: float) -> float:
    """``log10 P(X >= k)`` for ``X ~ Binomial(n, p)``, exact, in log space (no underflow).

    0 for ``k <= 0``, ``-inf`` for ``k > n``.
    """
    if n < 0 or not 0.0 < p < 1.0:
        raise ValueError(f"need n >= 0 and p in (0, 1), got n={n!r}, p={p!r}")
    if k <= 0:
        return 0.0
    if k > n:
        return -math.inf
    j = np.arange(k, n + 1, dtype=np.float64)
    lf = _log_factorials(n)
    log_choose = lf[n] - lf[k:] - lf[n - k :: -1]
    terms = log_choose + j * math.log(p) + (n - j) * math.log1p(-p)
    top = float(terms.max())
    return (top + math.log(float(np.exp(terms - top).sum()))) / math.log(10.0)


def _log_factorials(n: int) -> np.ndarray:
    """``ln(i!)`` for ``i = 0 .. n``."""
    return np.concatenate(([0.0], np.cumsum(np.log(np.arange(1, n + 1, dtype=np.float64)))))


def log10_choose(n: int, k: int) -> float:
    """``log10 C(n, k)``; ``-inf`` outside ``0 <= k <= n``."""
    if not 0 <= k <= n:
        return -math.inf
    return (math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)) / math.log(10.0)


def log10_nfa(matches: int, inliers: int, sample: int, threshold_deg: float) -> float:
    """``log10 NFA`` of ``inliers`` of ``matches`` fitting a model drawn from minimal
    samples of ``sample`` matches, at an inlier threshold of ``threshold_deg``.

    ``+inf`` when there is nothing to test (``matches <= sample`` or ``inliers <=
    sample``: a minimal sample always fits); a negative value is a meaningful match
    (NFA < 1).
    """
    if sample < 1 or matches < 0 or inliers < 0 or inliers > matches:
        raise ValueError(
            f"need sample >= 1 and 0 <= inliers <= matches, got sample={sample!r}, "
            f"matches={matches!r}, inliers={inliers!r}"
        )
    if matches <= sample or inliers <= sample:
        return math.inf
    p0 = inlier_chance(threshold_deg)
    rest = matches - sample
    tests = math.log10(rest) + log10_choose(matches, sample)
    return tests + log10_binomial_tail(rest, inliers - sample, p0)


def min_meaningful_inliers(
    matches: int, sample: int, threshold_deg: float, max_log10_nfa: float = 0.0
) -> int | None:
    """The fewest inliers of ``matches`` with ``log10 NFA < max_log10_nfa``; None when even
    all of them are not enough."""
    if log10_nfa(matches, matches, sample, threshold_deg) >= max_log10_nfa:
        return None
    lo, hi = sample + 1, matches  # NFA falls as the inlier count grows: bisect
    while lo < hi:
        mid = (lo + hi) // 2
        if log10_nfa(matches, mid, sample, threshold_deg) < max_log10_nfa:
            hi = mid
        else:
            lo = mid + 1
    return lo
