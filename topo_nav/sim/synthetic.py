"""Synthetic inputs with known answers, for tests and benchmarks of the vision parts.

- :func:`two_view_bearings`: matched bearings of random 3D points seen from two random
  poses, with noise and wrong correspondences, and the true relative pose.
- :func:`corner_image`: a corner-rich image (filled rectangles and discs) for feature
  extraction and matching.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.rotations import rotation_from_rpy


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def two_view_bearings(
    rng: np.random.Generator,
    n: int = 200,
    *,
    planar: bool = False,
    noise_deg: float = 0.0,
    outliers: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray, NDArray]:
    """Bearings of ``n`` random points 2-8 m around two random poses.

    Returns ``(current, home, truth, R, t)``: unit bearings ``(n, 3)`` in each body
    frame; ``truth`` marks the correct correspondences (a fraction ``outliers`` of home
    rows is replaced by random directions); ``R`` rotates home-frame vectors into the
    current frame and ``t`` is the unit direction to the home centre in the current
    frame. Noise is Gaussian, ``noise_deg`` per tangent axis. ``planar``: both poses on
    the ground plane, rotated about z only.
    """
    points = _unit(rng.normal(size=(n, 3))) * rng.uniform(2.0, 8.0, size=(n, 1))
    if planar:
        points[:, 2] = rng.uniform(-1.5, 1.5, n)
        centres = np.c_[rng.uniform(-1, 1, (2, 2)), np.zeros(2)]
        rots = [rotation_from_rpy(0.0, 0.0, rng.uniform(-np.pi, np.pi)) for _ in range(2)]
    else:
        centres = rng.uniform(-1, 1, (2, 3))
        rots = [rotation_from_rpy(*rng.uniform(-np.pi, np.pi, 3)) for _ in range(2)]
    views = []
    for c, r in zip(centres, rots, strict=True):
        b = _unit((points - c) @ r)
        noise = rng.normal(0.0, np.deg2rad(noise_deg), size=b.shape)
        noise -= np.sum(noise * b, axis=1, keepdims=True) * b
        views.append(_unit(b + noise))
    current, home = views
    truth = np.ones(n, dtype=bool)
    wrong = rng.choice(n, round(outliers * n), replace=False)
    truth[wrong] = False
    home[wrong] = _unit(rng.normal(size=(wrong.size, 3)))
    (rc, rh), (cc, ch) = rots, centres
    return current, home, truth, rc.T @ rh, _unit(rc.T @ (ch - cc))


def corner_image(
    seed: int,
    width: int = 512,
    height: int = 256,
    *,
    shapes: int = 300,
    noise_std: float = 0.0,
    colour: bool = True,
) -> NDArray[np.uint8]:
    """Random filled rectangles and discs on grey (BGR, or grey with ``colour=False``),
    plus Gaussian pixel noise of ``noise_std`` grey levels: many distinct corners."""
    rng = np.random.default_rng(seed)
    img = np.full((height, width, 3) if colour else (height, width), 128, np.uint8)
    for _ in range(shapes):
        shade = (
            tuple(int(c) for c in rng.integers(0, 256, 3)) if colour else int(rng.integers(0, 256))
        )
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            dx, dy = (int(v) for v in rng.integers(4, 40, 2))
            cv2.rectangle(img, (x, y), (x + dx, y + dy), shade, -1)
        else:
            cv2.circle(img, (x, y), int(rng.integers(3, 20)), shade, -1)
    if noise_std > 0:
        img = np.clip(img + rng.normal(0.0, noise_std, img.shape), 0, 255).astype(np.uint8)
    return img
