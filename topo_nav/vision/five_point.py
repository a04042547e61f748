"""Relative pose by PoseLib's five-point LO-RANSAC on the bearings ahead of a camera:
the ``"five-point"`` estimator of :mod:`topo_nav.vision.direction`, the pinhole's default."""

from __future__ import annotations

import math

import numpy as np
import poselib
from numpy.typing import ArrayLike, NDArray

from ..core.epipolar import check_bearing_pair
from .camera import BODY_FROM_OPTICAL
from .confidence import NoDirection

MIN_FIVE_POINT = 6
VIRTUAL_FOCAL_PX = 550.0  # PoseLib's pinhole stand-in for bearings ahead (TUM's focal length)


def five_point_pose(
    current: ArrayLike,
    home: ArrayLike,
    rng: np.random.Generator,
    threshold_deg: float = 0.1,
    min_cos: float = float(np.cos(np.deg2rad(80.0))),
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Relative pose by PoseLib's five-point LO-RANSAC and bundle refinement; ``(R, t, mask)``.

    ``current``, ``home`` are body-frame bearings ``(N, 3)`` (x forward); rows whose
    bearings lie more than ``arccos(min_cos)`` off the forward axis in either view are
    not used. PoseLib takes pixels of a pinhole camera, so the bearings ahead are
    projected into a virtual one of focal length 550 px; ``threshold_deg`` is RANSAC's
    threshold, turned into its pixels. PoseLib's generator is seeded from ``rng``.
    PoseLib (Larsson and contributors, BSD-3) measured more accurate and faster than
    OpenCV's five-point RANSAC with our refinement (``BENCHMARKS.md``, real pairs).

    Raises
    ------
    NoDirection
        Fewer than 6 matches ahead of the camera, or fewer than 6 inliers.
    """
    c, h = check_bearing_pair(current, home)
    front = (c[:, 0] > min_cos) & (h[:, 0] > min_cos)
    mask = np.zeros(len(c), dtype=bool)
    if front.sum() < MIN_FIVE_POINT:
        raise NoDirection(
            f"five-point homing needs at least {MIN_FIVE_POINT} matches ahead of the camera, "
            f"got {int(front.sum())}"
        )
    co, ho = c[front] @ BODY_FROM_OPTICAL, h[front] @ BODY_FROM_OPTICAL  # optical frame
    f = VIRTUAL_FOCAL_PX
    camera = {"model": "SIMPLE_PINHOLE", "width": 0, "height": 0, "params": [f, 0.0, 0.0]}
    options = {
        "max_epipolar_error": f * math.tan(math.radians(threshold_deg)),
        "min_iterations": 50,  # PoseLib's 1000 cost time for nothing on these matches
        "seed": int(rng.integers(0, 2**31 - 1)),
    }
    pose, info = poselib.estimate_relative_pose(
        f * ho[:, :2] / ho[:, 2:], f * co[:, :2] / co[:, 2:], camera, camera, options, {}
    )
    inl = np.asarray(info.get("inliers", []), dtype=bool)
    t_opt = np.asarray(pose.t, dtype=np.float64)
    norm = float(np.linalg.norm(t_opt))
    if len(inl) != len(co) or inl.sum() < MIN_FIVE_POINT or not norm > 0.0:
        raise NoDirection(
            f"five-point RANSAC found no pose with {MIN_FIVE_POINT} inliers "
            f"({int(inl.sum())} of {len(co)})"
        )
    # PoseLib: x_2 = R x_1 + t with x_1 home, x_2 current: P_current = R P_home + t
    R_opt = np.asarray(pose.R, dtype=np.float64)
    mask[np.flatnonzero(front)[inl]] = True
    body = BODY_FROM_OPTICAL
    return body @ R_opt @ body.T, body @ (t_opt / norm), mask
