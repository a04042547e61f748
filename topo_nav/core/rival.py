"""A rival to an upright answer: the best pose whose way home points the other way.

Two views can fit two upright poses almost equally well whose ways home point apart:
a narrow field of little depth (one desk seen from 1-3 m, where a pose and its depth
reversal explain the same image motion), or a room's repeated structure. Cheirality
picks a sign of ``t`` for each, and the views swapped agree with a self-consistent wrong
answer, so neither the gate nor the forward-backward check sees it (issue 19: two views
of one real pair 169-179 deg off). :func:`reversed_rival_share` looks for the best upright
pose whose way home points more than 90 deg from the answer's, and gives its inliers
over the answer's: near 1 where the matches give no reason to prefer the answer's way
home to the opposite one.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epipolar import (
    angular_residuals,
    check_bearing_pair,
    check_ransac_settings,
    essential_from_pose,
    ransac_iterations,
    sample_indices,
)
from .planar import (
    MIN_SAMPLE,
    SAMPLE_BATCH,
    local_optimisation,
    sign_flips,
    signed_residuals,
    solve_two_point,
)
from .refinement import derotated_parallax_rad

__all__ = ["inlier_parallax_deg", "reversed_rival_share"]


def inlier_parallax_deg(
    R: ArrayLike, t: ArrayLike, current: ArrayLike, home: ArrayLike, threshold_deg: float = 1.0
) -> float:
    """Median parallax in degrees that no turn explains
    (:func:`~topo_nav.core.refinement.derotated_parallax_rad`) over the rows within
    ``threshold_deg`` of the pose ``(R, t)``'s epipolar geometry (nan with fewer than
    three): small where a turn alone nearly explains how its inliers moved."""
    c, h = check_bearing_pair(current, home)
    E = essential_from_pose(np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64))
    near = angular_residuals(E, c, h) < math.radians(threshold_deg)
    if near.sum() < MIN_SAMPLE + 1:
        return math.nan
    return float(np.degrees(np.median(derotated_parallax_rad(c[near], h[near]))))


def reversed_rival_share(
    current: ArrayLike,
    home: ArrayLike,
    heading: float,
    inliers: int,
    rng: np.random.Generator,
    *,
    at_least: float,
    threshold_deg: float = 1.0,
    max_iterations: int = 1000,
    confidence: float = 0.999,
) -> float:
    """Inliers of the best upright pose whose way home points more than 90 deg from
    ``heading`` (radians, in the current frame), over ``inliers`` (the answer's).

    Poses come from 2-point samples (:func:`~topo_nav.core.planar.solve_two_point`), as
    many as find, at ``confidence``, one with ``at_least`` times ``inliers`` inliers
    (at most ``max_iterations``). A pose's sign of ``t`` and its inliers are the
    estimator's: rows within ``threshold_deg`` that cheirality does not rule out, the
    sign the one most of them with parallax put in front of both views. The best is
    polished by the estimator's local optimisation. Below ``at_least`` the share is a
    lower bound; 0 where no pose points the other way.
    """
    check_ransac_settings(threshold_deg, confidence, max_iterations)
    c, h = check_bearing_pair(current, home)
    n = c.shape[0]
    if inliers < 1 or n <= MIN_SAMPLE:
        return 0.0
    thr = math.sin(math.radians(threshold_deg))
    min_cos = math.cos(math.radians(threshold_deg))
    away = np.array([math.cos(heading), math.sin(heading)])
    share = min(1.0, at_least * inliers / n)
    needed = min(int(max_iterations), ransac_iterations(share, MIN_SAMPLE, confidence))
    best, pose, done = 0, None, 0
    while done < needed:
        k = min(SAMPLE_BATCH, needed - done)
        done += k
        idx = sample_indices(rng, n, k, MIN_SAMPLE)
        theta, phi = solve_two_point(c[idx], h[idx])
        live = np.isfinite(theta)
        theta, phi = theta[live], phi[live]
        r = np.abs(signed_residuals(theta, phi, c, h))
        # cheirality only takes inliers away: a pose with no more than the best can't win
        top = (r < thr).sum(axis=1) > best
        theta, phi, r = theta[top], phi[top], r[top]
        count, ways = _counted(theta, phi, c, h, r, thr, min_cos)
        count = np.where(ways @ away < 0.0, count, 0)  # only a pose pointing the other way
        if len(count) and count.max() > best:
            j = int(np.argmax(count))
            best, pose = int(count[j]), (float(theta[j]), float(phi[j]))
    if pose is not None:
        theta_lo, phi_lo, signed = local_optimisation(*pose, c, h, thr)
        th, ph = np.array([theta_lo]), np.array([phi_lo])
        count, ways = _counted(th, ph, c, h, np.abs(signed)[None], thr, min_cos)
        if ways[0] @ away < 0.0:
            best = max(best, int(count[0]))
    return best / inliers


def _counted(
    theta: NDArray[np.float64],
    phi: NDArray[np.float64],
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    r: NDArray[np.float64],
    thr: float,
    min_cos: float,
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Inliers ``(K,)`` of poses ``(K,)`` and their ways home ``(K, 2)``, each with the sign
    of ``t`` its inliers with parallax choose (:func:`~topo_nav.core.planar.sign_flips`)."""
    flip, ruled_out = sign_flips(theta, phi, c, h, r, thr, min_cos)
    way = np.where(flip, phi + math.pi, phi)
    count = ((r < thr) & ~ruled_out).sum(axis=1)
    return count, np.stack([np.cos(way), np.sin(way)], axis=1)
