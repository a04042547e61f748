"""Parts of the image that show the robot itself: keypoints there are never features.

Whatever is fixed to the camera (a ground robot's chassis under a panorama on a mast, a
tripod's legs, a bumper in a fisheye's rim) lies at the same pixel in every view. Its
matches say nothing about the way home and vote for "no turn".
:func:`~topo_nav.core.camera_fixed.fixed_to_camera` drops them where the scene
contradicts them; a mask drops them everywhere, including two views 5 cm apart, where
nothing can tell them from far points of the scene.

A mask is a tuple of rectangles ``(left, top, right, bottom)`` in fractions of the
image's width and height (0 to 1, left < right, top < bottom), so one mask fits a camera
at any resolution. Detection keeps off them (:func:`keep_pixels`, the ``keep`` of
:func:`~topo_nav.vision.features.extract_features`), so a view's budget of keypoints goes
to the scene. XFeat, which normalises its whole input, sees the masked pixels filled with
the mean grey of the rest, and keeps its keypoints a few pixels off the fill's edge,
which is fixed to the camera too. A keypoint whose sub-pixel position still falls in a
rectangle is dropped (:func:`outside_mask`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable

import cv2
import numpy as np
from numpy.typing import NDArray

Rectangle = tuple[float, float, float, float]


def check_rectangles(rectangles: Iterable[Iterable[float]]) -> tuple[Rectangle, ...]:
    """``rectangles`` as a tuple of ``(left, top, right, bottom)`` floats (a saved map's
    lists of lists included); ``ValueError`` (one line) for anything else."""
    if isinstance(rectangles, str | bytes) or not isinstance(rectangles, Iterable):
        raise ValueError(f"mask_rectangles must be a list of rectangles, got {rectangles!r}")
    out = []
    for r in rectangles:
        try:
            if isinstance(r, str | bytes):
                raise TypeError
            values = tuple(float(v) for v in r)
            if len(values) != 4 or any(isinstance(v, bool | str | bytes) for v in r):
                raise TypeError
        except (TypeError, ValueError):
            raise ValueError(f"a mask rectangle must be 4 numbers, got {r!r}") from None
        left, top, right, bottom = values
        if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in values):
            raise ValueError(
                f"a mask rectangle's (left, top, right, bottom) are fractions of the image "
                f"from 0 to 1, got {values}"
            )
        if not (left < right and top < bottom):
            raise ValueError(f"a mask rectangle needs left < right and top < bottom, got {values}")
        out.append(values)
    return tuple(out)


def outside_mask(
    px: NDArray[np.float64], width: int, height: int, rectangles: tuple[Rectangle, ...]
) -> NDArray[np.bool_]:
    """``(N,)`` bool: the keypoints ``px`` ``(N, 2)`` (pixels of a ``width`` x ``height``
    image) in none of ``rectangles``."""
    p = np.asarray(px, dtype=np.float64).reshape(-1, 2)
    keep = np.ones(len(p), dtype=bool)
    if not rectangles:
        return keep
    x, y = p[:, 0] / width, p[:, 1] / height
    for left, top, right, bottom in rectangles:
        keep &= ~((x >= left) & (x <= right) & (y >= top) & (y <= bottom))
    return keep


def keep_pixels(
    px: NDArray[np.float64], width: int, height: int, rectangles: tuple[Rectangle, ...]
) -> NDArray[np.bool_] | None:
    """``px`` ``(..., 2)`` (the source pixel each pixel of a detector's image sees: the
    image's own grid, or a tile's remap table) outside the mask, shaped as ``px[..., 0]``;
    None where the mask covers none of them (detect anywhere)."""
    if not rectangles:
        return None
    p = np.asarray(px, dtype=np.float64)
    keep = outside_mask(p.reshape(-1, 2), width, height, rectangles).reshape(p.shape[:-1])
    return None if keep.all() else keep


@functools.lru_cache(maxsize=8)
def image_keep(width: int, height: int, rectangles: tuple[Rectangle, ...]) -> NDArray[np.bool_]:
    """``(height, width)`` bool: the pixels (centres at i + 0.5) outside ``rectangles``
    (read-only, cached)."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    keep = outside_mask(np.stack([u.ravel(), v.ravel()], axis=1), width, height, rectangles)
    keep = keep.reshape(height, width)
    keep.setflags(write=False)
    return keep


#: Pixels within this many of a filled mask keep no XFeat keypoint: the fill's edge is
#: fixed to the camera, and XFeat's maxima are 5 x 5 (a corner there peaks within 2).
FILL_MARGIN_PX = 4


def fill_masked(
    gray: NDArray[np.uint8], allowed: NDArray[np.uint8]
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """``gray`` with the pixels outside ``allowed`` set to the mean of those inside, and
    ``allowed`` kept :data:`FILL_MARGIN_PX` off them. XFeat normalises its whole input
    (an instance norm), so a textured body under the mask would change every score of
    the scene around it."""
    filled = np.full_like(gray, round(cv2.mean(gray, mask=allowed)[0]))
    cv2.copyTo(gray, allowed, filled)
    k = 2 * FILL_MARGIN_PX + 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    inner = cv2.erode(allowed, disk, borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return filled, inner
