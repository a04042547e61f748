"""Matches of things fixed to the camera: the robot's own body, a tripod, a mark on the lens.

What is fixed to the camera lies at the same pixel in every view, so its matches do not
move: their two bearings agree, ``c = h``. Such a match fits the epipolar constraint
``c^T [t]x R h = 0`` of every pose without rotation (``R = I``), whatever the
translation ``t``: it says nothing of the way home and votes for "no turn". Where a view
holds enough of them, RANSAC keeps "no turn" with whichever translation the scene's
matches happen to fit best: a wrong direction (in the ``house`` stand-in a textured
chassis filling the panoramas up to 35 deg below the horizon takes the direction's mean
error from 5.7 to 67.7 deg, 21.7 with this check: ``tools/bench_camera_fixed.py``).

A static scene has still matches too: far points of views that were not turned, points
on the line of travel, every match of two views taken at one place. Those fit the
motion the moving matches show. So the still matches are dropped only where the moving
ones alone hold a fit (:data:`MIN_MOVING` inliers) that most still ones contradict: then
they cannot be a static scene seen from the two poses that fit explains. Two views
taken at one place keep their still matches: the moving ones there are a keypoint
found a pixel or two off, or false, and either fits "no turn" or nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .epipolar import angular_residuals, estimate_essential, reject_outliers

__all__ = ["MIN_MOVING", "MIN_STILL", "STILL_DEG", "fixed_to_camera", "still_matches"]

#: A match whose two bearings lie closer than this (degrees) did not move in the image:
#: a keypoint found again one or two pixels off (a 1024 x 512 panorama's tiles hold
#: 0.28 deg a pixel on average), not a scene point seen from elsewhere.
STILL_DEG = 0.5
#: Still matches needed before they are questioned: fewer cannot turn a fit.
MIN_STILL = 8
#: Inliers the moving matches' fit needs to overrule the still ones: what a panorama's
#: direction needs (``vision.direction.gate_for``).
MIN_MOVING = 15


def still_matches(
    current: NDArray[np.float64], home: NDArray[np.float64], deg: float = STILL_DEG
) -> NDArray[np.bool_]:
    """Rows ``(N,)`` of matched unit bearings ``(N, 3)`` that lie within ``deg`` of each other."""
    return np.einsum("ni,ni->n", current, home) > np.cos(np.radians(deg))


def fixed_to_camera(
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    mask: NDArray[np.bool_],
    rng: np.random.Generator,
    *,
    threshold_deg: float,
    planar: bool,
    max_iterations: int,
    cheirality: bool = True,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The matches fixed to the camera ``(N,)`` (this module's docstring), and the inlier
    mask ``(N,)`` of the others.

    ``mask`` holds the inliers of :func:`~topo_nav.core.epipolar.reject_outliers` on
    every match. With under :data:`MIN_STILL` still matches nothing is fixed, ``mask`` is
    returned as it is and ``rng`` is not drawn from. Otherwise RANSAC fits the moving
    matches alone (same settings); where that fit keeps :data:`MIN_MOVING` and most still
    matches lie over ``threshold_deg`` off it, the still matches are fixed to the camera
    and the fit's inliers are the mask; else nothing is fixed.
    """
    still = still_matches(current, home)
    none = np.zeros_like(mask)
    if np.count_nonzero(still) < MIN_STILL:
        return none, mask
    moving = ~still
    c, h = current[moving], home[moving]
    fit = reject_outliers(
        c, h, rng, threshold_deg=threshold_deg, planar=planar,
        max_iterations=max_iterations, cheirality=cheirality,
    )  # fmt: skip
    if np.count_nonzero(fit) < MIN_MOVING:
        return none, mask
    E = estimate_essential(c[fit], h[fit], planar=planar)
    off = angular_residuals(E, current[still], home[still]) > np.radians(threshold_deg)
    if 2 * np.count_nonzero(off) <= np.count_nonzero(still):
        return none, mask
    inliers = np.zeros_like(mask)
    inliers[moving] = fit
    return still, inliers
