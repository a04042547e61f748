"""Refining a relative pose from matched bearings, and the parallax left by a rotation.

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

from .epipolar import check_bearing_pair, relative_pose, skew, triangulated_depths

MIN_REFINED = 8
_SCALE = float(np.sin(np.deg2rad(0.3)))  # Cauchy scale of the residuals (sine of 0.3 deg)


#: ``[e_k]_x`` of the three axes: ``R exp([w]_x)`` moves by ``R [e_k]_x`` per unit of ``w_k``.
_GENERATORS = np.array([skew(e) for e in np.eye(3)])


def _skews(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross-product matrices ``(K, 3, 3)`` of vectors ``(K, 3)``."""
    x = np.zeros((v.shape[0], 3, 3))
    x[:, 0, 1], x[:, 0, 2], x[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    return x - np.swapaxes(x, 1, 2)


def rotation_from_vector(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation matrix of a rotation vector ``w`` ``(3,)`` (Rodrigues)."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3) + skew(w)
    k = skew(w / th)
    return np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)


def _forms(c: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """The outer products ``c h^T``, ``h h^T`` and ``c c^T`` of each match, ``(3, N, 9)``:
    contracted with ``E``, ``E^T E`` and ``E E^T`` they give ``c^T E h``, ``|E h|^2`` and
    ``|E^T c|^2``."""
    pairs = ((c, h), (h, h), (c, c))
    return np.stack([(a[:, :, None] * b[:, None, :]).reshape(len(c), 9) for a, b in pairs])


def _sampson(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    forms: NDArray[np.float64],
    basis: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sampson-normalised residuals ``(N,)`` of ``c^T [t]_x R h``, and with a tangent
    ``basis`` of ``t`` their Jacobian ``(N, 5)`` in the parameters of :func:`_moved`
    (else an empty one).

    ``c^T E h / sqrt(|E h|^2 + |E^T c|^2)``: the Sampson error (Hartley & Zisserman,
    Eq. 11.9) with the bearings' full 3-D gradients in place of the image-plane ones.
    Each term is a contraction of the matches' :func:`_forms` with a matrix of the pose,
    so the exact derivative costs the same three products, with ``dE = E [e_k]_x`` for a
    turn about axis ``k`` and ``[b]_x R`` for a move of ``t`` along ``b``.
    """
    E = skew(t) @ R
    M = E[None]
    if basis is not None:
        M = np.concatenate([M, E @ _GENERATORS, _skews(np.stack(basis)) @ R])
    pose = np.stack([M, np.swapaxes(M, 1, 2) @ E, M @ E.T]).reshape(3, -1, 9)
    s, eh, ec = forms @ np.swapaxes(pose, 1, 2)  # (N, K) each: the terms and their derivatives
    d2 = np.maximum(eh[:, 0] + ec[:, 0], 1e-24)
    den = np.sqrt(d2)
    # d(s / den) with d(d2) = 2 h^T dE^T E h + 2 c^T dE E^T c
    J = (s[:, 1:] - (s[:, :1] / d2[:, None]) * (eh[:, 1:] + ec[:, 1:])) / den[:, None]
    return s[:, 0] / den, J


def _cost(r: NDArray[np.float64]) -> float:
    return float(np.sum(np.log1p((r / _SCALE) ** 2)))


def _tangent(t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors spanning the tangent plane of the unit sphere at ``t``."""
    x, y, z = t
    e1 = np.array([0.0, z, -y]) if abs(x) < 0.9 else np.array([-z, 0.0, x])  # t x e_x, t x e_y
    e1 /= np.linalg.norm(e1)
    return e1, skew(t) @ e1


def _moved(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    basis: tuple[NDArray[np.float64], NDArray[np.float64]],
    p: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The pose moved by parameters ``p`` ``(5,)``: ``R exp([p_:3]_x)``, and ``t`` moved
    along its tangent ``basis`` by ``p_3:`` and made unit again."""
    t2 = t + p[3] * basis[0] + p[4] * basis[1]
    return R @ rotation_from_vector(p[:3]), t2 / np.linalg.norm(t2)


def refine_pose(
    R: ArrayLike,
    t: ArrayLike,
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    iterations: int = 40,
    step_tol: float = 1e-10,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Robust Levenberg-Marquardt refinement of ``(R, t)`` (``P_c = R P_h + t``, unit ``t``).

    Minimises the Cauchy loss (scale 0.3 degrees) of the Sampson-normalised epipolar
    residuals over unit bearings ``current``, ``home`` ``(N, 3)`` by iteratively
    reweighted Gauss-Newton steps with Levenberg-Marquardt damping, on a rotation
    vector and two tangent coordinates of ``t`` (:func:`_sampson` gives the exact
    Jacobian); it stops after ``iterations`` steps or a step shorter than ``step_tol``
    (radians). Returns the refined ``R``, ``t`` and the final cost. Cheirality is not
    checked here.
    """
    R, t, _, f = _refine(R, t, current, home, iterations, step_tol)
    return R, t, f


def refine_pose_gain(
    R: ArrayLike,
    t: ArrayLike,
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    iterations: int = 40,
    step_tol: float = 1e-10,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """:func:`refine_pose`, returning with the refined ``R``, ``t`` how far it lowered
    the loss below that of the starting pose."""
    R, t, start, f = _refine(R, t, current, home, iterations, step_tol)
    return R, t, start - f


def _refine(
    R: ArrayLike,
    t: ArrayLike,
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    iterations: int,
    step_tol: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """:func:`refine_pose`'s ``R``, ``t``, and the loss at the start and at the end."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64) / np.linalg.norm(t)
    forms = _forms(np.asarray(current, dtype=np.float64), np.asarray(home, dtype=np.float64))
    start = f = _cost(_sampson(R, t, forms)[0])
    lam = 1e-3
    for _ in range(iterations):
        basis = _tangent(t)
        r, J = _sampson(R, t, forms, basis)
        w = 1.0 / (1.0 + (r / _SCALE) ** 2)  # IRLS weights of the Cauchy loss
        A = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        while True:
            dp = -np.linalg.solve(A + lam * (np.diag(np.diag(A)) + 1e-12 * np.eye(5)), g)
            R2, t2 = _moved(R, t, basis, dp)
            f2 = _cost(_sampson(R2, t2, forms)[0])
            if f2 < f:
                R, t, f = R2, t2, f2
                lam = max(lam / 10.0, 1e-10)
                break
            lam *= 10.0
            if lam > 1e8:
                return R, t, start, f
        if np.linalg.norm(dp) < step_tol:
            break
    return R, t, start, f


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
