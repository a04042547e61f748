"""Checks of what a camera model is given: its size, calibration, pixels and rays
(one-line ``ValueError`` messages that name the field)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Largest camera side, in pixels; larger is a typo (or a hostile file), not a camera.
MAX_CAMERA_SIDE = 100_000
#: Focal lengths and principal points beyond this many pixels (or focal lengths under
#: :data:`MIN_FOCAL`) overflow the projection arithmetic; no real camera has them.
MAX_INTRINSIC = 1e7
MIN_FOCAL = 1e-3


def check_size(width: Any, height: Any) -> None:
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0:
            raise ValueError(f"camera {name} must be a positive integer, got {short(v)}")
        if v > MAX_CAMERA_SIDE:
            raise ValueError(f"camera {name} must be at most {MAX_CAMERA_SIDE}, got {short(v)}")


def short(v: Any) -> str:
    """``repr(v)``, cut to 40 characters (a 400-digit number stays one short line)."""
    text = repr(v)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def check_pixels(px: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(px, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"pixels must have shape (N, 2), got {p.shape}")
    return p


def check_rays(b: ArrayLike) -> NDArray[np.float64]:
    r = np.asarray(b, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3:
        raise ValueError(f"bearings must have shape (N, 3), got {r.shape}")
    return r


def check_matrix(K: ArrayLike) -> NDArray[np.float64]:
    try:
        k = np.array(K, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"camera_matrix must be a 3x3 array of numbers ({exc})") from None
    if k.shape != (3, 3):
        raise ValueError(f"camera_matrix must be 3x3, got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise ValueError("camera_matrix holds non-finite values")
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f"camera_matrix focal lengths must be positive, got {k[0, 0]}, {k[1, 1]}")
    if not (MIN_FOCAL <= k[0, 0] <= MAX_INTRINSIC and MIN_FOCAL <= k[1, 1] <= MAX_INTRINSIC):
        raise ValueError(
            f"camera_matrix focal lengths must be {MIN_FOCAL:g} to {MAX_INTRINSIC:g} pixels, "
            f"got {k[0, 0]:g}, {k[1, 1]:g}"
        )
    if np.abs(k[:2, :]).max() > MAX_INTRINSIC:
        raise ValueError(
            f"camera_matrix skew and principal point must be within {MAX_INTRINSIC:g} pixels"
        )
    if k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
        raise ValueError("camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    k.setflags(write=False)
    return k


def check_distortion(D: ArrayLike, sizes: tuple[int, ...], model: str) -> NDArray[np.float64]:
    try:
        d = np.array(D, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"distortion_coefficients must be numbers ({exc})") from None
    if d.size not in sizes:
        counts = ", ".join(map(str, sizes[:-1])) + " or " if len(sizes) > 1 else ""
        raise ValueError(
            f"distortion_coefficients of a {model} camera must hold "
            f"{counts}{sizes[-1]} values, got {d.size}"
        )
    if not np.all(np.isfinite(d)):
        raise ValueError("distortion_coefficients hold non-finite values")
    d.setflags(write=False)
    return d
