"""OpenCV's pinhole lens distortion: radial (polynomial or rational), tangential,
thin prism and tilted sensor, forwards and inverted.

Coefficients follow ``cv2.projectPoints``: ``k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2,
s3, s4[, tau_x, tau_y]]]]`` (0, 4, 5, 8, 12 or 14 values). Here they are always held
as 14 values, missing ones zero. A point ``(x, y)`` on the normalised image plane
(``z = 1``), with ``r2 = x^2 + y^2``, is distorted to

``x' = x c + 2 p1 x y + p2 (r2 + 2 x^2) + s1 r2 + s2 r2^2``,
``y' = y c + p1 (r2 + 2 y^2) + 2 p2 x y + s3 r2 + s4 r2^2``,
``c = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)``,

and then, for a tilted sensor, through the homography of :func:`tilt_matrix`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

SIZES = (0, 4, 5, 8, 12, 14)
"""Numbers of coefficients OpenCV's pinhole model takes."""


def full(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 14 coefficients of ``d`` (0 to 14 values; the missing ones zero)."""
    out = np.zeros(14)
    out[: d.size] = d
    return out


def shortest(d14: NDArray[np.float64]) -> NDArray[np.float64]:
    """The fewest of 5, 8, 12 or 14 leading coefficients that hold every non-zero one."""
    for n in (5, 8, 12):
        if not np.any(d14[n:]):
            return d14[:n].copy()
    return d14.copy()


def tilt_matrix(tau_x: float, tau_y: float) -> NDArray[np.float64]:
    """The sensor-tilt homography of OpenCV's 14-coefficient model (angles in radians)."""
    cx, sx, cy, sy = math.cos(tau_x), math.sin(tau_x), math.cos(tau_y), math.sin(tau_y)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, sx], [0.0, -sx, cx]])
    rot_y = np.array([[cy, 0.0, -sy], [0.0, 1.0, 0.0], [sy, 0.0, cy]])
    rot = rot_y @ rot_x
    proj_z = np.array([[rot[2, 2], 0.0, -rot[0, 2]], [0.0, rot[2, 2], -rot[1, 2]], [0.0, 0.0, 1.0]])
    return proj_z @ rot


def _homography(h: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    w = h[2, 0] * xy[:, 0] + h[2, 1] * xy[:, 1] + h[2, 2]
    w = np.where(w != 0, w, 1.0)
    x = (h[0, 0] * xy[:, 0] + h[0, 1] * xy[:, 1] + h[0, 2]) / w
    y = (h[1, 0] * xy[:, 0] + h[1, 1] * xy[:, 1] + h[1, 2]) / w
    return np.stack([x, y], axis=1)


def _radial(r2: NDArray[np.float64], d: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """The radial factor ``c`` and its derivative ``dc / d r2`` (inf or nan where the
    rational factor's denominator is zero: such points are past the fold, not imaged)."""
    num = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]))
    den = 1.0 + r2 * (d[5] + r2 * (d[6] + r2 * d[7]))
    dnum = d[0] + r2 * (2 * d[1] + 3 * d[4] * r2)
    dden = d[5] + r2 * (2 * d[6] + 3 * d[7] * r2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return num / den, (dnum * den - num * dden) / (den * den)


def _lens(xy: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Radial, tangential and thin-prism distortion (no tilt)."""
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    c, _ = _radial(r2, d)
    xd = x * c + 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x) + r2 * (d[8] + d[9] * r2)
    yd = y * c + d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y + r2 * (d[10] + d[11] * r2)
    return np.stack([xd, yd], axis=1)


def _lens_jacobian(xy: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N, 2, 2)`` derivatives of :func:`_lens` by ``x`` and ``y``."""
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    c, dc = _radial(r2, d)
    px = d[8] + 2 * d[9] * r2  # d (prism x) / d r2
    py = d[10] + 2 * d[11] * r2
    j = np.empty((xy.shape[0], 2, 2))
    j[:, 0, 0] = c + 2 * x * x * dc + 2 * d[2] * y + 6 * d[3] * x + 2 * x * px
    j[:, 0, 1] = 2 * x * y * dc + 2 * d[2] * x + 2 * d[3] * y + 2 * y * px
    j[:, 1, 0] = 2 * x * y * dc + 2 * d[2] * x + 2 * d[3] * y + 2 * x * py
    j[:, 1, 1] = c + 2 * y * y * dc + 6 * d[2] * y + 2 * d[3] * x + 2 * y * py
    return j


def distort(xy: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distorted normalised points ``(N, 2)`` of undistorted ones (14 coefficients ``d``)."""
    out = _lens(xy, d)
    if d[12] or d[13]:
        out = _homography(tilt_matrix(d[12], d[13]), out)
    return out


def undistort(target: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Invert :func:`distort` by vectorised Newton iterations on the 2x2 system
    (solved in closed form)."""
    if d[12] or d[13]:
        target = _homography(np.linalg.inv(tilt_matrix(d[12], d[13])), target)
    xy = target.copy()
    if not np.any(d[:12]):
        return xy
    for _ in range(30):
        res = _lens(xy, d) - target
        j = _lens_jacobian(xy, d)
        det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
        det = np.where(det != 0, det, 1e-300)
        step = np.stack(
            [
                (j[:, 1, 1] * res[:, 0] - j[:, 0, 1] * res[:, 1]) / det,
                (j[:, 0, 0] * res[:, 1] - j[:, 1, 0] * res[:, 0]) / det,
            ],
            axis=1,
        )
        xy -= step
        if np.all(np.abs(step) < 1e-14):
            break
    return xy


def radial_slope(d: NDArray[np.float64]) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """``d (r c(r)) / d r`` as a function of the undistorted radius ``r``; negative
    where the rational factor's denominator is not positive (the model breaks down)."""

    def slope(r: NDArray[np.float64]) -> NDArray[np.float64]:
        r2 = r * r
        den = 1.0 + r2 * (d[5] + r2 * (d[6] + r2 * d[7]))
        c, dc = _radial(r2, d)
        return np.where(den > 0, c + 2 * r2 * dc, -1.0)

    return slope
