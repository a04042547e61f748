"""Home-direction estimators beyond the bisector law, for cameras with a narrow view.

:func:`topo_nav.vision.matching.basic_home_direction` offers the paper's bisector law and
the direction from a linear (eight-point) essential matrix. On real pinhole images
(TUM RGB-D, see ``BENCHMARKS.md``) the linear fit often lands in the wrong basin:
with every feature ahead of the camera a rotation and a sideways translation explain
the matches almost equally well. Two estimators here do better:

- ``"epipolar-refined"``: robust Levenberg-Marquardt on the relative pose (rotation
  plus a unit translation, 5 degrees of freedom) minimising a Cauchy loss of the
  Sampson-normalised epipolar residuals, started from the linear solution and from
  the identity rotation with each of the six axis directions; the lowest cost wins
  and cheirality picks the sign of the translation. Works on bearings anywhere on
  the sphere.
- ``"five-point"``: OpenCV's five-point RANSAC (``cv2.findEssentialMat`` on
  normalised coordinates, then ``cv2.recoverPose``) on the bearings ahead of the
  camera, then the same refinement on its inliers. Needs features in front of the
  forward axis (pinhole, fisheye); on a panorama only its front half is used.

:func:`estimate_home_direction` is the one entry point for every method: it takes the
arguments of the vision module's basic estimator, so a caller (the route follower,
``topo-nav homing-vector``) picks any method by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.epipolar import check_bearing_pair, relative_pose, triangulated_depths
from .camera import BODY_FROM_OPTICAL, Camera, Equirectangular

if TYPE_CHECKING:
    from .features import Features
    from .matching import ViewMatch, VisionConfig

METHODS = ("bisector", "bisector-all", "epipolar", "epipolar-refined", "five-point")
MIN_FIVE_POINT = 6
MIN_REFINED = 8
_SCALE = float(np.sin(np.deg2rad(0.3)))  # Cauchy scale of the residuals (sine of 0.3 deg)


def best_method_for(camera: Camera) -> str:
    """The direction estimator that measured best for this kind of camera.

    Narrow, forward-looking cameras (pinhole, fisheye): ``"five-point"`` (TUM RGB-D
    pairs in ``BENCHMARKS.md``). Panoramas: ``"epipolar"``, which measured better than
    the paper's bisector law on rendered panorama pairs (average angular error 10 against
    19 degrees) and, at the same success, kept the route follower closer to the taught
    path (``bench_follow`` in ``BENCHMARKS.md``); the bisector law stays one flag away.
    """
    return "epipolar" if isinstance(camera, Equirectangular) else "five-point"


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
    """Sampson-normalised residuals ``(K, N)`` of ``c^T [t]_x R h`` for poses ``(K, ...)``."""
    tx = np.zeros((t.shape[0], 3, 3))
    tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    tx -= np.swapaxes(tx, 1, 2)
    E = tx @ R
    Eh = np.einsum("kij,nj->kni", E, h)
    Etc = np.einsum("kji,nj->kni", E, c)
    s = np.einsum("kni,ni->kn", Eh, c)
    den = np.sqrt(np.maximum(np.sum(Eh * Eh, axis=2) + np.sum(Etc * Etc, axis=2), 1e-24))
    return s / den


def _cost(r: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.sum(np.log1p((r / _SCALE) ** 2), axis=-1)


def _tangent(t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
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
    residuals over unit bearings ``current``, ``home`` ``(N, 3)``; returns the refined
    ``R``, ``t`` and the final cost. Cheirality is not checked here.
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


def _front_sign(
    R: NDArray[np.float64], t: NDArray[np.float64], c: NDArray[np.float64], h: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``t`` or ``-t``: whichever puts more triangulated points in front of both views."""
    dc, dh = triangulated_depths(R, t, c, h)
    ahead = np.sum((dc > 0) & (dh > 0))
    behind = np.sum((dc < 0) & (dh < 0))
    return t if ahead >= behind else -t


def refined_pose(
    current: ArrayLike, home: ArrayLike, start: tuple[ArrayLike, ArrayLike] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Relative pose ``(R, t)`` from inlier bearings by multi-start robust refinement.

    Starts: ``start`` if given, else the linear essential-matrix pose; plus the identity
    rotation with ``t`` along each of +-x, +-y, +-z. Keeps the lowest cost; the sign
    of ``t`` is chosen by cheirality. ``t`` is the unit direction to home.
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
    return R, _front_sign(R, t, c, h)


def five_point_pose(
    current: ArrayLike,
    home: ArrayLike,
    rng: np.random.Generator,
    threshold_deg: float = 0.1,
    min_cos: float = float(np.cos(np.deg2rad(80.0))),
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Relative pose by OpenCV's five-point RANSAC, refined; ``(R, t, inlier mask)``.

    ``current``, ``home`` are body-frame bearings ``(N, 3)`` (x forward); rows whose
    bearings lie more than ``arccos(min_cos)`` off the forward axis in either view are
    not used. ``threshold_deg`` is RANSAC's threshold on the normalised image plane
    (0.1 degrees is about one pixel at a focal length of 550 pixels). OpenCV's RNG is
    seeded from ``rng``.
    """
    c, h = check_bearing_pair(current, home)
    front = (c[:, 0] > min_cos) & (h[:, 0] > min_cos)
    mask = np.zeros(len(c), dtype=bool)
    if front.sum() < MIN_FIVE_POINT:
        raise ValueError(
            f"five-point homing needs at least {MIN_FIVE_POINT} matches ahead of the camera, "
            f"got {int(front.sum())}"
        )
    co, ho = c[front] @ BODY_FROM_OPTICAL, h[front] @ BODY_FROM_OPTICAL  # optical frame
    a = np.ascontiguousarray(co[:, :2] / co[:, 2:])
    b = np.ascontiguousarray(ho[:, :2] / ho[:, 2:])
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    E, m = cv2.findEssentialMat(
        a, b, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=np.tan(np.deg2rad(threshold_deg))
    )
    if E is None or E.shape[0] < 3 or m is None or int(m.sum()) < MIN_FIVE_POINT:
        raise ValueError("five-point RANSAC found no essential matrix")
    _, Rc, tc, _ = cv2.recoverPose(E[:3], a, b, np.eye(3), mask=m.copy())
    inl = m.ravel() > 0
    # OpenCV: P_home = Rc P_current + tc; ours: P_current = R P_home + t (optical frame)
    R_opt = Rc.T
    t_opt = -(Rc.T @ tc).ravel()
    R_opt, t_opt, _ = refine_pose(R_opt, t_opt, co[inl], ho[inl])
    t_opt = _front_sign(R_opt, t_opt, co[inl], ho[inl])
    mask[np.flatnonzero(front)[inl]] = True
    body = BODY_FROM_OPTICAL
    return body @ R_opt @ body.T, body @ t_opt, mask


def estimate_home_direction(
    view_match: ViewMatch,
    method: str = "bisector",
    rng: np.random.Generator | None = None,
    *,
    planar: bool = False,
    pairs: str = "ring",
    weighting: str = "linear",
) -> NDArray[np.float64]:
    """Unit direction ``(3,)`` toward home in the current body frame, by ``method``.

    ``"bisector"`` / ``"bisector-all"`` (the paper's law with ring / all pairs) and
    ``"epipolar"`` are :func:`topo_nav.vision.matching.basic_home_direction`;
    ``"epipolar-refined"`` and ``"five-point"`` are this module's (see its docstring).
    ``rng`` seeds the five-point RANSAC (default: a fixed seed).

    Raises
    ------
    ValueError
        An unknown method, or too few inliers for it.
    """
    from . import matching as vision

    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method in ("bisector", "bisector-all", "epipolar"):
        base = "epipolar" if method == "epipolar" else "bisector"
        p = "all" if method == "bisector-all" else pairs
        return vision.basic_home_direction(
            view_match, base, rng, planar=planar, pairs=p, weighting=weighting
        )
    c, h = view_match.current_bearings, view_match.home_bearings
    if method == "epipolar-refined":
        if len(c) < MIN_REFINED:
            raise ValueError(
                f"refined epipolar homing needs at least {MIN_REFINED} inliers, got {len(c)}"
            )
        t = refined_pose(c, h)[1]
    else:
        t = five_point_pose(c, h, rng if rng is not None else np.random.default_rng(0))[1]
    return t / np.linalg.norm(t)


@dataclass(frozen=True)
class DirectionEstimate:
    """A home direction from two views.

    ``vector`` is the unit direction ``(3,)`` in the current body frame, or None when
    the method found no answer (``reason`` says why); ``matches`` counts descriptor
    matches, ``inliers`` the matches the method kept.
    """

    vector: NDArray[np.float64] | None
    matches: int
    inliers: int
    method: str
    reason: str = ""


def direction_from_views(
    current_feats: Features,
    current_bearings: NDArray[np.float64],
    home_feats: Features,
    home_bearings: NDArray[np.float64],
    method: str,
    rng: np.random.Generator,
    config: VisionConfig | None = None,
) -> DirectionEstimate:
    """Match two views and estimate the home direction by ``method``.

    ``"five-point"`` runs its own RANSAC on every descriptor match (it measured better
    that way than on the inliers of the linear RANSAC); the other methods use
    :func:`topo_nav.vision.matching.match_views` and :func:`estimate_home_direction`.
    """
    from . import matching as vision
    from .features import match_features

    cfg = config if config is not None else vision.VisionConfig()
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "five-point":
        pairs = match_features(current_feats, home_feats, cfg.features)
        if len(pairs) < MIN_FIVE_POINT:
            return DirectionEstimate(None, len(pairs), 0, method, f"only {len(pairs)} matches")
        c, h = current_bearings[pairs[:, 0]], home_bearings[pairs[:, 1]]
        try:
            _, t, mask = five_point_pose(c, h, rng)
        except ValueError as exc:
            return DirectionEstimate(None, len(pairs), 0, method, str(exc))
        return DirectionEstimate(t / np.linalg.norm(t), len(pairs), int(mask.sum()), method)
    vm = vision.match_views(current_feats, current_bearings, home_feats, home_bearings, rng, cfg)
    try:
        v = estimate_home_direction(vm, method, rng, planar=cfg.planar, weighting=cfg.weighting)
    except ValueError as exc:
        return DirectionEstimate(None, vm.matches, vm.inliers, method, str(exc))
    if not np.all(np.isfinite(v)) or float(np.linalg.norm(v)) == 0.0:
        return DirectionEstimate(None, vm.matches, vm.inliers, method, "the vector vanished")
    return DirectionEstimate(np.asarray(v, dtype=np.float64), vm.matches, vm.inliers, method)
