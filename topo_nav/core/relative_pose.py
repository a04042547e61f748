"""Relative pose from matched bearings: robust refinement, and the parallax left by a rotation.

Pure numpy. Conventions as in :mod:`topo_nav.core.epipolar`: ``P_c = R P_h + t`` with
``R`` = current_from_home and ``t`` the unit direction from the current camera centre
to the home one, in the current body frame.

:func:`refine_pose` is Levenberg-Marquardt on the five degrees of freedom of a
relative pose (rotation, unit translation) minimising a Cauchy loss of Sampson
residuals: the first-order geometric error of the epipolar constraint (Hartley &
Zisserman, *Multiple View Geometry*, 2nd ed., Sec. 11.4.3), here normalised for unit
bearings. :func:`refined_pose` runs it from several starts. :func:`rotation_between`
and :func:`derotated_parallax_rad` say how far two views are from differing by a pure
rotation: with no parallax left the translation, hence the direction home, is
undefined.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epipolar import check_bearing_pair, relative_pose, triangulated_depths

MIN_REFINED = 8
_SCALE = float(np.sin(np.deg2rad(0.3)))  # Cauchy scale of the residuals (sine of 0.3 deg)


def _expm(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices ``(K, 3, 3)`` of rotation vectors ``(K, 3)`` (Rodrigues)."""
    th = np.linalg.norm(w, axis=1)
    safe = np.where(th > 1e-12, th, 1.0)
    k = w / safe[:, None]
    kx = np.zeros((w.shape[0], 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx -= np.swapaxes(kx, 1, 2)
    s = np.where(th > 1e-12, np.sin(th), th)[:, None, None]
    c = np.where(th > 1e-12, 1 - np.cos(th), 0.5 * th * th)[:, None, None]
    return np.eye(3) + s * kx + c * (kx @ kx)


def _residuals(
    R: NDArray[np.float64], t: NDArray[np.float64], c: NDArray[np.float64], h: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Sampson-normalised residuals ``(K, N)`` of ``c^T [t]_x R h`` for poses ``(K, ...)``.

    ``c^T E h / sqrt(|E h|^2 + |E^T c|^2)``: the Sampson error (Hartley & Zisserman,
    Eq. 11.9) with the bearings' full 3-D gradients in place of the image-plane ones.
    """
    tx = np.zeros((t.shape[0], 3, 3))
    tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    tx -= np.swapaxes(tx, 1, 2)
    E = tx @ R
    Eh = h @ np.swapaxes(E, 1, 2)  # (K, N, 3); matmul is several times einsum's speed
    Etc = c @ E
    s = np.sum(Eh * c, axis=2)
    den = np.sqrt(np.maximum(np.sum(Eh * Eh, axis=2) + np.sum(Etc * Etc, axis=2), 1e-24))
    return s / den


def _cost(r: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.sum(np.log1p((r / _SCALE) ** 2), axis=-1)


def _tangent(t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors spanning the tangent plane of the unit sphere at ``t``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(t, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(t, e1)


def _moved(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    basis: tuple[NDArray[np.float64], NDArray[np.float64]],
    p: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Poses ``(K, 3, 3)``, ``(K, 3)`` moved by parameter rows ``p`` ``(K, 5)``."""
    Rs = R[None] @ _expm(p[:, :3])
    ts = t[None] + p[:, 3:4] * basis[0] + p[:, 4:5] * basis[1]
    return Rs, ts / np.linalg.norm(ts, axis=1, keepdims=True)


def refine_pose(
    R: ArrayLike,
    t: ArrayLike,
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    iterations: int = 40,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Robust Levenberg-Marquardt refinement of ``(R, t)`` (``P_c = R P_h + t``, unit ``t``).

    Minimises the Cauchy loss (scale 0.3 degrees) of the Sampson-normalised epipolar
    residuals over unit bearings ``current``, ``home`` ``(N, 3)`` by iteratively
    reweighted Gauss-Newton steps with Levenberg-Marquardt damping, on a rotation
    vector and two tangent coordinates of ``t``; returns the refined ``R``, ``t`` and
    the final cost. Cheirality is not checked here.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64) / np.linalg.norm(t)
    r = _residuals(R[None], t[None], current, home)[0]
    f = float(_cost(r))
    lam, eps = 1e-3, 1e-7
    for _ in range(iterations):
        basis = _tangent(t)
        J = (
            _residuals(*_moved(R, t, basis, np.eye(5) * eps), current, home) - r[None]
        ).T / eps  # (N, 5)
        w = 1.0 / (1.0 + (r / _SCALE) ** 2)  # IRLS weights of the Cauchy loss
        A = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        while True:
            dp = -np.linalg.solve(A + lam * (np.diag(np.diag(A)) + 1e-12 * np.eye(5)), g)
            R2, t2 = _moved(R, t, basis, dp[None])
            r2 = _residuals(R2, t2, current, home)[0]
            f2 = float(_cost(r2))
            if f2 < f:
                R, t, r, f = R2[0], t2[0], r2, f2
                lam = max(lam / 10.0, 1e-10)
                break
            lam *= 10.0
            if lam > 1e8:
                return R, t, f
        if np.linalg.norm(dp) < 1e-10:
            break
    return R, t, f


def front_pose(
    R: NDArray[np.float64], t: NDArray[np.float64], c: NDArray[np.float64], h: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Of the four poses with the essential matrix of ``(R, t)`` (``+-t`` and the twisted
    pair, ``R`` turned half a revolution about ``t``), the one that puts the most
    triangulated points in front of both views (cheirality)."""
    twisted = (2.0 * np.outer(t, t) - np.eye(3)) @ R
    best, score = (R, t), -1
    for Rc in (R, twisted):
        for tc in (t, -t):
            dc, dh = triangulated_depths(Rc, tc, c, h)
            n = int(np.sum((dc > 0) & (dh > 0)))
            if n > score:
                best, score = (Rc, tc), n
    return best


def refined_pose(
    current: ArrayLike, home: ArrayLike, start: tuple[ArrayLike, ArrayLike] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Relative pose ``(R, t)`` from inlier bearings by multi-start robust refinement.

    Starts: ``start`` if given, else the linear essential-matrix pose; plus the identity
    rotation with ``t`` along each of +-x, +-y, +-z. Keeps the lowest cost; the sign
    of ``t`` and the twisted pair are chosen by cheirality (:func:`front_pose`). ``t``
    is the unit direction to home.

    Raises
    ------
    ValueError
        With fewer than 8 correspondences.
    """
    c, h = check_bearing_pair(current, home)
    if c.shape[0] < MIN_REFINED:
        raise ValueError(
            f"refined epipolar homing needs at least {MIN_REFINED} inliers, got {len(c)}"
        )
    first = start if start is not None else relative_pose(c, h)
    starts = [first, *((np.eye(3), a) for a in np.vstack([np.eye(3), -np.eye(3)]))]
    best = min((refine_pose(R0, t0, c, h) for R0, t0 in starts), key=lambda x: x[2])
    R, t, _ = best
    return front_pose(R, t, c, h)


def rotation_between(current: ArrayLike, home: ArrayLike) -> NDArray[np.float64]:
    """The rotation ``R`` ``(3, 3)`` minimising ``sum |c_i - R h_i|^2`` (current_from_home).

    Wahba's problem, solved by the SVD of ``sum c_i h_i^T`` (Kabsch; Markley 1988),
    with the sign fix that keeps ``det R = +1``.
    """
    c, h = check_bearing_pair(current, home)
    U, _, Vt = np.linalg.svd(c.T @ h)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def derotated_parallax_rad(current: ArrayLike, home: ArrayLike) -> NDArray[np.float64]:
    """Angles ``(N,)`` in radians between each ``c_i`` and ``R h_i``, ``R`` from
    :func:`rotation_between`: the parallax no rotation explains.

    Zero for two views from one place (any heading); a translation ``d`` adds about
    ``d sin(angle to the motion) / depth`` per point.
    """
    c, h = check_bearing_pair(current, home)
    R = rotation_between(c, h)
    cos = np.einsum("ni,ni->n", c, h @ R.T)
    # arctan2 of |cross| and dot stays accurate near zero, where arccos does not.
    sin = np.linalg.norm(np.cross(c, h @ R.T), axis=1)
    return np.arctan2(sin, cos)
