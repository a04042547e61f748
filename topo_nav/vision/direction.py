"""The direction home from two matched views: one registry of estimators.

Every estimator takes a :class:`~topo_nav.vision.matching.ViewMatch` and returns a
:class:`HomeDirection`; :func:`estimate_home_direction` is the one entry point and
:func:`best_method_for` the one default per camera. The methods (:data:`METHODS`):

- ``"bisector"``, ``"bisector-all"``: the paper's homing law (Eq. 16-19) on the inlier
  bearings, with consecutive (ring) pairs as in the paper, or with all pairs (our
  extension); the law's vector, normalised.
- ``"epipolar"``: the translation of the linear essential matrix refitted on the
  inliers (eight-point on bearings, Hartley, "In defense of the eight-point
  algorithm", PAMI 1997; the inliers come from MSAC, Torr & Zisserman, CVIU 2000), or
  of the planar-motion model when the match was verified under it.
- ``"epipolar-refined"``: robust Levenberg-Marquardt on the relative pose from several
  starts (:func:`topo_nav.core.relative_pose.refined_pose`, Sampson residuals).
- ``"planar-2pt"``: the upright planar 2-point LO-MSAC on every descriptor match
  (:func:`topo_nav.core.planar.estimate_planar`): yaw about the vertical and a
  horizontal translation, for a ground robot's level camera; bearings anywhere on the
  sphere. It answers no direction when the inliers leave it poorly conditioned.
- ``"five-point"``: OpenCV's five-point RANSAC (Nistér, "An efficient solution to the
  five-point relative pose problem", PAMI 2004) on every descriptor match ahead of the
  camera, then the same refinement on its inliers. Needs features in front of the
  forward axis (pinhole, fisheye); on a panorama only its front half is used.

Two views taken from one place (the same photograph twice, a noisy copy of it) leave no
parallax once their rotation is taken out, and the translation, hence the direction,
is undefined there. Every method then answers ``at_home=True`` with a zero vector
instead of an arbitrary direction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.bearings import MIN_LANDMARKS
from ..core.epipolar import GENERAL_SAMPLE, PLANAR_SAMPLE, check_bearing_pair, relative_pose
from ..core.homing import homing_vector
from ..core.planar import estimate_planar
from ..core.relative_pose import (
    MIN_REFINED,
    derotated_parallax_rad,
    front_pose,
    refine_pose,
    refined_pose,
)
from .camera import BODY_FROM_OPTICAL, Camera, Equirectangular
from .matching import ViewMatch

MIN_FIVE_POINT = 6
MIN_PLANAR = 15  # planar-2pt: fewer inliers is no answer (bench_real_pairs' gate)
MAX_PLANAR_STD_DEG = 5.0  # planar-2pt: a less certain direction is no answer


@dataclass(frozen=True)
class DirectionConfig:
    """Settings shared by the estimators.

    Attributes
    ----------
    weighting : {"linear", "cosine"}
        Pair weights of the bisector law (:func:`topo_nav.core.homing.homing_vector`).
    at_home_deg : float
        Two views count as taken from one place when the median angle between matched
        bearings, once the best rotation between the views is taken out
        (:func:`topo_nav.core.relative_pose.derotated_parallax_rad`), is below this
        (degrees): above what pixel noise does to the features of one image, below
        the parallax of a step of a few centimetres in a room.
    five_point_threshold_deg : float
        Five-point RANSAC's threshold on the normalised image plane (0.1 degrees is
        about one pixel at a focal length of 550 pixels).
    """

    weighting: str = "linear"
    at_home_deg: float = 0.1
    five_point_threshold_deg: float = 0.1

    def __post_init__(self) -> None:
        if self.weighting not in ("linear", "cosine"):
            raise ValueError(f"weighting must be 'linear' or 'cosine', got {self.weighting!r}")
        for name in ("at_home_deg", "five_point_threshold_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class HomeDirection:
    """The direction home from one match.

    Attributes
    ----------
    vector : ndarray (3,)
        Unit direction toward home in the current body frame; zeros when ``at_home``.
    at_home : bool
        The two views were taken from one place: no direction is defined.
    method : str
        The estimator.
    inliers : int
        Correspondences the estimator kept (the match's inliers, or five-point's own).
    parallax_deg : float
        Median angle between the matched inlier bearings once the best rotation is
        taken out (degrees): how far the views are from being taken from one place.
    """

    vector: NDArray[np.float64]
    at_home: bool
    method: str
    inliers: int
    parallax_deg: float


#: An estimator: a match, a generator and the settings to a direction and the count of
#: correspondences it kept. It raises ``ValueError`` when it finds no answer.
Estimator = Callable[
    [ViewMatch, np.random.Generator, DirectionConfig], tuple[NDArray[np.float64], int]
]


def _need(match: ViewMatch, n: int, what: str) -> None:
    if match.inliers < n:
        raise ValueError(f"{what} homing needs at least {n} inliers, got {match.inliers}")


def _bisector(pairs: str) -> Estimator:
    def estimate(
        match: ViewMatch, rng: np.random.Generator, config: DirectionConfig
    ) -> tuple[NDArray[np.float64], int]:
        del rng  # the law is deterministic
        _need(match, MIN_LANDMARKS[3], "bisector")
        v = homing_vector(
            match.current_bearings,
            match.home_bearings,
            pairs,
            config.weighting,  # type: ignore[arg-type]
        )
        return v, match.inliers

    return estimate


def _epipolar(
    match: ViewMatch, rng: np.random.Generator, config: DirectionConfig
) -> tuple[NDArray[np.float64], int]:
    del rng, config  # a least-squares refit on the inliers
    _need(match, PLANAR_SAMPLE if match.planar else GENERAL_SAMPLE, "epipolar")
    t = relative_pose(match.current_bearings, match.home_bearings, planar=match.planar)[1]
    return t, match.inliers


def _refined(
    match: ViewMatch, rng: np.random.Generator, config: DirectionConfig
) -> tuple[NDArray[np.float64], int]:
    del rng, config
    _need(match, MIN_REFINED, "refined epipolar")
    return refined_pose(match.current_bearings, match.home_bearings)[1], match.inliers


def _five_point(
    match: ViewMatch, rng: np.random.Generator, config: DirectionConfig
) -> tuple[NDArray[np.float64], int]:
    c, h = match.matched_current_bearings, match.matched_home_bearings
    if len(c) < MIN_FIVE_POINT:
        raise ValueError(f"five-point homing needs at least {MIN_FIVE_POINT} matches, got {len(c)}")
    _, t, mask = five_point_pose(c, h, rng, config.five_point_threshold_deg)
    return t, int(mask.sum())


def _planar_two_point(
    match: ViewMatch, rng: np.random.Generator, config: DirectionConfig
) -> tuple[NDArray[np.float64], int]:
    del config
    c, h = match.matched_current_bearings, match.matched_home_bearings
    e = estimate_planar(c, h, rng) if len(c) >= MIN_PLANAR else None
    if e is None or e.inlier_count < MIN_PLANAR:
        kept = 0 if e is None else e.inlier_count
        raise ValueError(f"planar-2pt homing needs at least {MIN_PLANAR} inliers, got {kept}")
    if not e.direction_std_deg <= MAX_PLANAR_STD_DEG:
        raise ValueError(
            f"planar-2pt direction too uncertain: {e.direction_std_deg:.1f} deg standard "
            f"deviation (limit {MAX_PLANAR_STD_DEG:g})"
        )
    return e.t, e.inlier_count


#: The estimators by name; :data:`METHODS` lists the names.
ESTIMATORS: dict[str, Estimator] = {
    "bisector": _bisector("ring"),
    "bisector-all": _bisector("all"),
    "epipolar": _epipolar,
    "epipolar-refined": _refined,
    "five-point": _five_point,
    "planar-2pt": _planar_two_point,
}
METHODS = tuple(ESTIMATORS)


def best_method_for(camera: Camera) -> str:
    """The direction estimator that measured best for this kind of camera.

    Narrow, forward-looking cameras (pinhole, fisheye): ``"five-point"``. Panoramas:
    ``"epipolar"``. The measurements are in ``BENCHMARKS.md`` (``bench_real_pairs``,
    ``bench_follow``).
    """
    return "epipolar" if isinstance(camera, Equirectangular) else "five-point"


def parallax_deg(match: ViewMatch) -> float:
    """Median derotated parallax of the match's inliers in degrees (nan with fewer than 3)."""
    if match.inliers < 3:
        return float("nan")
    p = derotated_parallax_rad(match.current_bearings, match.home_bearings)
    return float(np.degrees(np.median(p)))


def estimate_home_direction(
    match: ViewMatch,
    method: str,
    rng: np.random.Generator,
    config: DirectionConfig = DirectionConfig(),
) -> HomeDirection:
    """The direction toward home from ``match`` by ``method`` (one of :data:`METHODS`).

    When the inliers show no parallax beyond ``config.at_home_deg`` the views were
    taken from one place: the answer is ``at_home`` with a zero vector, whatever the
    method. ``rng`` seeds the methods that sample (five-point).

    Raises
    ------
    ValueError
        An unknown method, too few inliers for it, or no solution.
    """
    estimator = ESTIMATORS.get(method)
    if estimator is None:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    parallax = parallax_deg(match)
    if parallax < config.at_home_deg:
        return HomeDirection(np.zeros(3), True, method, match.inliers, parallax)
    v, kept = estimator(match, rng, config)
    norm = float(np.linalg.norm(v))
    if not (np.isfinite(norm) and norm > 0.0):
        raise ValueError(f"{method} homing found no direction: the vector vanished")
    return HomeDirection(np.asarray(v, dtype=np.float64) / norm, False, method, kept, parallax)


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
    not used. ``threshold_deg`` is RANSAC's threshold on the normalised image plane.
    OpenCV's RNG is seeded from ``rng``. The five-point solver (Nistér 2004) finds the
    essential matrix; :func:`topo_nav.core.relative_pose.refine_pose` refines it on the
    inliers and cheirality picks the pose (:func:`~topo_nav.core.relative_pose.front_pose`).

    Raises
    ------
    ValueError
        Fewer than 6 matches ahead of the camera, or no essential matrix.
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
    try:
        E, m = cv2.findEssentialMat(
            a, b, np.eye(3), method=cv2.RANSAC, prob=0.999,
            threshold=np.tan(np.deg2rad(threshold_deg)),
        )  # fmt: skip
        ok = E is not None and E.shape[0] >= 3 and m is not None
        ok = ok and int(m.sum()) >= MIN_FIVE_POINT
        if ok:
            _, Rc, tc, _ = cv2.recoverPose(E[:3], a, b, np.eye(3), mask=m.copy())
    except cv2.error as exc:  # degenerate input (e.g. no parallax) in OpenCV's solver
        raise ValueError(f"five-point RANSAC failed: {str(exc).strip().splitlines()[-1]}") from exc
    if not ok:
        raise ValueError("five-point RANSAC found no essential matrix")
    inl = m.ravel() > 0
    # OpenCV: P_home = Rc P_current + tc; ours: P_current = R P_home + t (optical frame)
    R_opt = Rc.T
    t_opt = -(Rc.T @ tc).ravel()
    R_opt, t_opt, _ = refine_pose(R_opt, t_opt, co[inl], ho[inl])
    R_opt, t_opt = front_pose(R_opt, t_opt, co[inl], ho[inl])
    mask[np.flatnonzero(front)[inl]] = True
    body = BODY_FROM_OPTICAL
    return body @ R_opt @ body.T, body @ t_opt, mask
