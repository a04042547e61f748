"""The direction home from two matched views: one registry of estimators.

Every estimator (:data:`ESTIMATORS`) takes a :class:`~topo_nav.vision.matching.ViewMatch`
and gives a relative pose with its confidence; :func:`estimate_home_direction`, the one
entry point, turns it into a :class:`HomeDirection`, and :func:`best_method_for` is the
one default per camera. The methods (:data:`METHODS`):

- ``"bisector"``, ``"bisector-all"``: the paper's homing law (Eq. 16-19) on the inlier
  bearings, with consecutive (ring) pairs as in the paper, or with all pairs (our
  extension); the law's vector, normalised.
- ``"epipolar"``: the translation of the linear essential matrix refitted on the
  inliers (eight-point on bearings, Hartley, "In defense of the eight-point
  algorithm", PAMI 1997; the inliers come from MSAC, Torr & Zisserman, CVIU 2000), or
  of the planar-motion model when the match was verified under it.
- ``"epipolar-refined"``: robust Levenberg-Marquardt on the relative pose from several
  starts (:func:`topo_nav.core.refinement.refined_pose`, Sampson residuals).
- ``"planar-2pt"``: the upright planar 2-point LO-MSAC on every descriptor match
  (:func:`topo_nav.core.planar.estimate_planar`): yaw about the vertical and a
  horizontal translation, for a ground robot's level camera; bearings anywhere on the
  sphere. It answers no direction when the inliers leave it poorly conditioned. On an
  ``unlevel`` match (the two cameras are not level with each other,
  ``VisionConfig.level_check``) it is ``"epipolar"``.
- ``"planar-2pt-refined"``, the default of panoramas and fisheyes on the ground:
  ``"planar-2pt"``'s pose, refined with all five degrees of freedom where that earns
  its three extra parameters (the Bayesian information criterion), then the views
  levelled by the refined pose and solved upright again, which finds the matches the
  tilt hid from the first consensus (:func:`topo_nav.core.unlevel.unlevel_refinement`,
  ``DirectionConfig.relevel_rounds``): a camera that is not quite level (a tripod
  levelled by eye, a hand-held 360-degree camera), or two taken at different heights.
  Level views keep ``"planar-2pt"``'s answer. An ``unlevel`` match takes the same
  path, which frees the tilt and height the level check saw. Measured in
  ``tools/bench_tilt.py``: on rendered 1024 x 512 panoramas tilted by up to 0 / 1 /
  2 / 4 degrees AAE 0.4 / 0.5 / 0.7 / 6.7 degrees against the upright pose's 0.3 /
  2.1 / 8.3 / 16.7; on real TUM pairs levelled by the motion capture and tilted by up
  to 1 / 2 / 4 degrees AAE 5.3 / 5.1 / 8.8 against 30.2 / 43.0 / 59.4 (at no added
  tilt 1.3 against 9.3: a real camera is never quite level); 1.1 times the upright
  pose's time on level pairs, 1.6-1.8 times on tilted ones, the gate's checks included.
- ``"five-point"``: PoseLib's LO-RANSAC with the five-point solver (Nistér, "An
  efficient solution to the five-point relative pose problem", PAMI 2004) and its
  bundle refinement, on every descriptor match ahead of the camera
  (:func:`topo_nav.vision.five_point.five_point_pose`). Needs features in front of the
  forward axis (pinhole, fisheye); on a panorama only its front half is used.

Every answer carries a :class:`Confidence` (inliers, inlier ratio, the first-order
standard deviation of the direction); below a :class:`ConfidenceGate` (one per kind of
camera, :func:`gate_for`) there is no direction: :class:`NoDirection` is raised, as
when an estimator finds no answer at all, and the caller falls back on its recovery.
An answer the gate passes may still be flagged (:class:`FlagChecks`, by default the
sign test of the cheirality votes and their front share, and an upright answer's
reversed rival, :mod:`topo_nav.core.rival`; one per kind of camera, :func:`flags_for`):
it is given, with its reasons in ``Confidence.flags``.

Two views taken from one place (the same photograph twice, a noisy copy of it) leave no
parallax once their rotation is taken out, and the translation, hence the direction,
is undefined there. Every method then answers ``at_home=True`` with a zero vector
instead of an arbitrary direction.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..core.bearings import MIN_LANDMARKS
from ..core.epipolar import (
    GENERAL_SAMPLE,
    PLANAR_SAMPLE,
    angular_residuals,
    cheirality_votes,
    direction_std_deg,
    essential_from_pose,
    relative_pose,
)
from ..core.homing import homing_vector
from ..core.planar import PlanarEstimate, estimate_planar
from ..core.refinement import (
    MIN_REFINED,
    derotated_parallax_rad,
    refined_pose,
    rotation_between,
)
from ..core.unlevel import RELEVEL_ROUNDS, levelled_upright, unlevel_refinement
from .camera import Camera
from .confidence import DEFAULT_FLAGS as DEFAULT_FLAGS
from .confidence import DEFAULT_GATE as DEFAULT_GATE
from .confidence import GATES as GATES
from .confidence import SIGN_PARALLAX_DEG, with_checks, with_rival_share
from .confidence import Confidence as Confidence
from .confidence import ConfidenceGate as ConfidenceGate
from .confidence import FlagChecks as FlagChecks
from .confidence import NoDirection as NoDirection
from .confidence import camera_kind as camera_kind
from .confidence import flags_for as flags_for
from .confidence import gate_for as gate_for
from .five_point import MIN_FIVE_POINT, five_point_pose
from .matching import ViewMatch, VisionConfig
from .methods import METHODS as METHODS
from .methods import UPRIGHT_METHODS as UPRIGHT_METHODS
from .similarity import inlier_similarity
from .tiles import central_pixel_rad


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
        (:func:`topo_nav.core.refinement.derotated_parallax_rad`), is below this
        (degrees): above what pixel noise does to the features of one image, below
        the parallax of a step of a few centimetres in a room.
    five_point_threshold_deg : float
        Five-point RANSAC's threshold on the normalised image plane (0.1 degrees is
        about one pixel at a focal length of 550 pixels).
    threshold_deg : float
        The upright solvers' inlier threshold on the angular epipolar residual
        (degrees): ``"planar-2pt"``'s LO-MSAC, ``"planar-2pt-refined"``'s levelling
        and its backward search, and the reversed rival the flags look for; the 1 deg
        that views' matches are verified within (``VisionConfig.threshold_deg``).
    relevel_rounds : int
        ``"planar-2pt-refined"``'s rounds of levelling the views by the refined pose and
        solving upright again (:func:`topo_nav.core.unlevel.unlevel_refinement`); 0
        keeps the refined pose as it is, at a little over half the time on a tilted pair
        and with the errors of ``tools/bench_tilt.py``'s "no levelling" rows.
    """

    weighting: str = "linear"
    at_home_deg: float = 0.1
    five_point_threshold_deg: float = 0.1
    threshold_deg: float = 1.0
    relevel_rounds: int = RELEVEL_ROUNDS

    def __post_init__(self) -> None:
        if self.weighting not in ("linear", "cosine"):
            raise ValueError(f"weighting must be 'linear' or 'cosine', got {self.weighting!r}")
        for name in ("at_home_deg", "five_point_threshold_deg", "threshold_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        rounds = self.relevel_rounds
        if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
            raise ValueError(f"relevel_rounds must be an integer >= 0, got {rounds!r}")


#: XFeat finds its keypoints on whole pixels (its heatmap's maxima), so two views from one
#: place differ by about a pixel: in the rendered ``house`` at one pose and heading the
#: median derotated parallax of the inliers was 0.03-0.29 deg on 1024 x 512 panoramas,
#: whose tiles' central pixel spans 0.35 deg, and 0.15-0.17 at 2048 x 1024 (0.18 deg), over
#: the default 0.1. The nearest pairs of real pixels, the TUM photographs set into
#: panoramas 9 cm apart (narrow views of a forward move), have 0.47 at 1024 x 512, 0.36 at
#: 2048 x 1024 and 0.29 at 4096 x 2048 (0.09 deg): 1.4 to 3.3 pixels. Two views with
#: XFeat's features count as taken at one place below this many central pixels, and
#: never above :data:`AT_HOME_MAX_DEG`.
AT_HOME_PIXELS = 1.2
#: Parallax that is never "at home", whatever the pixel: the TUM pairs 9 cm apart show
#: 0.47 deg at 1024 x 512, and with half-size tiles there (0.70 deg a central pixel) 1.2
#: pixels called pairs up to 0.32 m apart one place.
AT_HOME_MAX_DEG = 0.4


def direction_config_for(camera: Camera, vision: VisionConfig) -> DirectionConfig:
    """:class:`DirectionConfig` for the features ``vision`` takes from ``camera``'s images.

    XFeat's call two views "at home" below :data:`AT_HOME_PIXELS` pixels of parallax (the
    central pixel of the tiles, or of the image) up to :data:`AT_HOME_MAX_DEG`, where the
    default 0.1 deg lies under their own noise: 0.4 deg at 1024 x 512, 0.21 at
    2048 x 1024. Sub-pixel features keep the default.
    """
    config = DirectionConfig()
    if vision.features.detector != "xfeat":
        return config
    pixel = central_pixel_rad(camera, vision.tiles)
    at_home = min(AT_HOME_MAX_DEG, max(config.at_home_deg, AT_HOME_PIXELS * math.degrees(pixel)))
    return replace(config, at_home_deg=at_home)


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
        Correspondences the estimator kept: the match's inliers (the bisector law), or
        the estimator's own consensus (five-point's, and the planar solvers' over all
        the matches).
    parallax_deg : float
        Median angle between the matched inlier bearings once the best rotation is
        taken out (degrees): how far the views are from being taken from one place.
    confidence : Confidence
        How far to trust the direction (at home: the match's inliers and ratio, no spread).
    rotation : ndarray (3, 3) or None
        The estimator's rotation of the pose, current_from_home (the bisector law's: the
        best rotation between the inlier bearings); None at home.
    """

    vector: NDArray[np.float64]
    at_home: bool
    method: str
    inliers: int
    parallax_deg: float
    confidence: Confidence
    rotation: NDArray[np.float64] | None = None


#: An estimator's answer: ``(R, t, confidence)``, ``R`` current_from_home and ``t`` the
#: direction home. An estimator raises :class:`NoDirection` when it finds no answer.
_Pose = tuple[NDArray[np.float64], NDArray[np.float64], Confidence]
Estimator = Callable[[ViewMatch, np.random.Generator, DirectionConfig], _Pose]


def _need(match: ViewMatch, n: int, what: str) -> None:
    if match.inliers < n:
        raise NoDirection(f"{what} homing needs at least {n} inliers, got {match.inliers}")


def _of_match(match: ViewMatch, spread: float) -> Confidence:
    return Confidence(match.inliers, match.inlier_ratio, spread)


def _bisector(pairs: str) -> Callable[[ViewMatch, np.random.Generator, DirectionConfig], _Pose]:
    def estimate(match: ViewMatch, rng: np.random.Generator, config: DirectionConfig) -> _Pose:
        del rng  # the law is deterministic
        _need(match, MIN_LANDMARKS[3], "bisector")
        v = homing_vector(
            match.current_bearings,
            match.home_bearings,
            pairs,
            config.weighting,  # type: ignore[arg-type]
        )
        R = rotation_between(match.current_bearings, match.home_bearings)
        return R, v, _of_match(match, float("nan"))

    return estimate


def _epipolar(match: ViewMatch, rng: np.random.Generator, config: DirectionConfig) -> _Pose:
    del rng, config  # a least-squares refit on the inliers
    _need(match, PLANAR_SAMPLE if match.planar else GENERAL_SAMPLE, "epipolar")
    c, h = match.current_bearings, match.home_bearings
    R, t = relative_pose(c, h, planar=match.planar)
    conf = _of_match(match, direction_std_deg(R, t, c, h, planar=match.planar))
    return R, t, with_checks(conf, R, t, c, h, second_solver=match.planar)


def _refined(match: ViewMatch, rng: np.random.Generator, config: DirectionConfig) -> _Pose:
    del rng, config
    _need(match, MIN_REFINED, "refined epipolar")
    c, h = match.current_bearings, match.home_bearings
    R, t = refined_pose(c, h)
    return R, t, with_checks(_of_match(match, direction_std_deg(R, t, c, h)), R, t, c, h, False)


def _five_point(match: ViewMatch, rng: np.random.Generator, config: DirectionConfig) -> _Pose:
    c, h = match.matched_current_bearings, match.matched_home_bearings
    if len(c) < MIN_FIVE_POINT:
        raise NoDirection(
            f"five-point homing needs at least {MIN_FIVE_POINT} matches, got {len(c)}"
        )
    R, t, mask = five_point_pose(c, h, rng, config.five_point_threshold_deg)
    spread = direction_std_deg(R, t, c[mask], h[mask])
    conf = Confidence(int(mask.sum()), float(mask.mean()), spread)
    fit = angular_residuals(essential_from_pose(R, t), c, h) < math.radians(SIGN_PARALLAX_DEG)
    _, ahead, behind = cheirality_votes(R, t, c[fit], h[fit], SIGN_PARALLAX_DEG)
    return R, t, with_checks(conf, R, t, c[mask], h[mask], True, (ahead, behind))


def _upright(
    match: ViewMatch, rng: np.random.Generator, method: str, threshold_deg: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], PlanarEstimate]:
    """Every descriptor match's bearings and their upright planar pose (``NoDirection``
    if none)."""
    c, h = match.matched_current_bearings, match.matched_home_bearings
    e = estimate_planar(c, h, rng, threshold_deg=threshold_deg) if len(c) >= 3 else None
    if e is None:
        raise NoDirection(f"{method} homing found no pose in {len(c)} matches")
    return c, h, e


def _upright_answer(c: NDArray[np.float64], h: NDArray[np.float64], e: PlanarEstimate) -> _Pose:
    """The upright pose ``e`` of matches ``c``, ``h`` with its confidence and checks."""
    conf = Confidence(e.inlier_count, e.inlier_ratio, e.direction_std_deg)
    ahead = round(e.front_share * e.sign_votes)
    votes = (ahead, e.sign_votes - ahead)
    return e.R, e.t, with_checks(conf, e.R, e.t, c[e.inliers], h[e.inliers], True, votes)


def _planar_two_point(match: ViewMatch, rng: np.random.Generator, config: DirectionConfig) -> _Pose:
    if match.unlevel:  # the views are not level with each other: no upright model fits
        return _epipolar(match, rng, config)
    return _upright_answer(*_upright(match, rng, "planar-2pt", config.threshold_deg))


def _planar_refined(match: ViewMatch, rng: np.random.Generator, config: DirectionConfig) -> _Pose:
    # An unlevel match too: the refinement frees the tilt and height the level check saw.
    c, h, e = _upright(match, rng, "planar-2pt-refined", config.threshold_deg)
    refined = unlevel_refinement(
        e, c, h, rng, threshold_deg=config.threshold_deg, rounds=config.relevel_rounds
    )
    if refined is None:  # the upright pose stands: planar-2pt's answer
        return _upright_answer(c, h, e)
    R, t, fit = refined
    conf = Confidence(int(fit.sum()), float(fit.mean()), direction_std_deg(R, t, c[fit], h[fit]))
    return R, t, with_checks(conf, R, t, c[fit], h[fit], True)  # the refined pose's sign votes


#: The estimators by name, each giving its pose: ``(R, t, confidence)``, ``R``
#: current_from_home (the best rotation between the inlier bearings for the bisector
#: law, which has none); one for each of :data:`METHODS` (:mod:`.methods`), in its order.
ESTIMATORS: dict[str, Estimator] = {
    "bisector": _bisector("ring"),
    "bisector-all": _bisector("all"),
    "epipolar": _epipolar,
    "epipolar-refined": _refined,
    "five-point": _five_point,
    "planar-2pt": _planar_two_point,
    "planar-2pt-refined": _planar_refined,
}


def best_method_for(camera: Camera, planar: bool = True) -> str:
    """The direction estimator that measured best for this kind of camera and motion.

    ``planar``: a ground robot's camera (the motion stays in a horizontal plane).
    Panoramas and fisheyes then take ``"planar-2pt-refined"``: the upright model, which
    gave the lowest errors and the widest coverage of every solver on rendered
    `apartment` pairs, freed of the level assumption where the matches say the camera
    is not level, as a real one never quite is (real TUM pairs, ``bench_tilt``). A
    pinhole, whose narrow field is what real hand-held photographs were measured with,
    takes ``"five-point"`` (TUM pairs). Off the plane a panorama takes ``"epipolar"``, a
    fisheye ``"five-point"``. The measurements are in ``BENCHMARKS.md``
    (``bench_real_pairs``, ``bench_tilt``, ``bench_follow``).
    """
    kind = camera_kind(camera)
    if kind == "pinhole":
        return "five-point"
    if planar:
        return "planar-2pt-refined"
    return "epipolar" if kind == "equirectangular" else "five-point"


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
    gate: ConfidenceGate | None = DEFAULT_GATE,
    flag: FlagChecks | None = DEFAULT_FLAGS,
) -> HomeDirection:
    """The direction toward home from ``match`` by ``method`` (one of :data:`METHODS`).

    When the inliers show no parallax beyond ``config.at_home_deg`` the views were
    taken from one place: the answer is ``at_home`` with a zero vector, whatever the
    method. ``rng`` seeds the methods that sample. An answer whose confidence ``gate``
    refuses (:func:`gate_for` gives the camera's; None accepts every answer) is no
    direction. An answer given is checked by ``flag`` (None: not checked): the reasons
    to doubt it are in ``confidence.flags``, empty when clean.

    Raises
    ------
    NoDirection
        Too few inliers for the method, no solution, or a confidence below ``gate``.
    ValueError
        An unknown method.
    """
    estimator = ESTIMATORS.get(method)
    if estimator is None:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    parallax = parallax_deg(match)
    if parallax < config.at_home_deg:
        conf = _of_match(match, float("nan"))
        return HomeDirection(np.zeros(3), True, method, match.inliers, parallax, conf)
    R, v, conf = estimator(match, rng, config)
    norm = float(np.linalg.norm(v))
    if not (np.isfinite(norm) and norm > 0.0):
        raise NoDirection(f"{method} homing found no direction: the vector vanished", conf)
    if gate is not None and math.isfinite(gate.max_backward_deg):
        back = backward_deg(match, method, None, config, v, rotation=R)
        conf = replace(conf, backward_deg=back)
    refusal = None if gate is None else gate.refusal(conf)
    if refusal is not None:
        raise NoDirection(f"{method} homing is not confident enough: {refusal}", conf)
    if flag is not None:
        if method in UPRIGHT_METHODS and not (match.unlevel and method == "planar-2pt"):
            # the upright answers' flags, measured on them: the reversed rival, the similarity
            seed = zlib.crc32(np.ascontiguousarray(match.pairs).tobytes())  # one verdict a match
            c, h = match.matched_current_bearings, match.matched_home_bearings
            conf = with_rival_share(conf, c, h, R, np.asarray(v), seed, flag, config.threshold_deg)
            if flag.min_inlier_similarity > 0.0:
                sim = inlier_similarity(match, R, np.asarray(v), config.threshold_deg, (c, h))
                conf = replace(conf, inlier_similarity=sim)
        conf = replace(conf, flags=flag.flags(conf))
    vector = np.asarray(v, dtype=np.float64) / norm
    return HomeDirection(vector, False, method, conf.inliers, parallax, conf, R)


def swapped(match: ViewMatch) -> ViewMatch:
    """``match`` seen the other way: home as the current view and the current as home."""
    return ViewMatch(
        match.home,
        match.current,
        match.pairs[:, ::-1].copy(),
        match.inlier_mask,
        match.planar,
        match.unlevel,
    )


def backward_deg(
    match: ViewMatch,
    method: str,
    rng: np.random.Generator | None,
    config: DirectionConfig,
    vector: NDArray[np.float64],
    rotation: NDArray[np.float64] | None = None,
) -> float:
    """Forward-backward consistency of a direction ``vector`` (current frame), degrees.

    The same ``method`` on the views swapped gives the pose of the current view seen
    from home, ``P_h = R_b P_c + t_b``: ``t_b`` is the way from home to the current view
    in the home frame, so ``-R_b^T t_b`` is the way home in the current frame, made
    from the other view's estimate alone. Returns its angle to ``vector``; 180 when the
    swapped views give no answer. ``rng`` None seeds a generator from the match itself
    (the gate's way: the caller's stream goes on as if no check had been made, and one
    match always gets one verdict).

    Given the forward pose's ``rotation``, ``"planar-2pt-refined"`` searches the swapped
    views afresh in the frames that level that pose
    (:func:`~topo_nav.core.unlevel.levelled_upright`, one upright LO-MSAC) instead of
    running its whole refinement again. Measured (``tools/bench_gate.py``,
    ``tools/bench_tilt.py``): the same wrong answers refused on every panorama set, one
    right answer fewer refused on the real TUM photographs set into panoramas and one
    on real TUM pairs tilted by up to 4 deg, and a gated direction 1.3-1.7 times an
    unchecked one's time instead of 1.9-2.0. Where the pose cannot be levelled, or
    the levelled search finds nothing, the method runs on the swapped views whole.
    """
    if rng is None:
        rng = np.random.default_rng(zlib.crc32(np.ascontiguousarray(match.pairs).tobytes()))
    back = swapped(match)
    levelled = None
    if rotation is not None and method == "planar-2pt-refined":
        R, t = np.asarray(rotation, dtype=np.float64), np.asarray(vector, dtype=np.float64)
        levelled = levelled_upright(
            R.T, -(R.T @ t) / np.linalg.norm(t),
            back.matched_current_bearings, back.matched_home_bearings, rng,
            threshold_deg=config.threshold_deg,
        )  # fmt: skip
    if levelled is not None:
        R_b, t_b = levelled
    else:
        try:
            R_b, t_b, _ = ESTIMATORS[method](back, rng, config)
        except NoDirection:
            return 180.0
    a, b = -(R_b.T @ np.asarray(t_b, dtype=np.float64)), np.asarray(vector, dtype=np.float64)
    cos = float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))
