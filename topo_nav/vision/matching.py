"""The vision pipeline: image -> features and bearings -> verified matches -> home direction.

One place joins the camera model, feature extraction and matching, epipolar outlier
rejection and the homing law, so the simulator, the map builder, the localiser and
the route follower all see images the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.epipolar import GENERAL_SAMPLE, PLANAR_SAMPLE, reject_outliers, relative_pose
from ..core.homing import homing_vector
from ..core.snapshot import Snapshot
from .camera import Camera, Equirectangular
from .features import FeatureConfig, Features, extract_features, match_features

DirectionMethod = Literal["bisector", "epipolar"]
MIN_BISECTOR = 4  # the 3-D homing law needs four landmarks


@dataclass(frozen=True)
class VisionConfig:
    """Settings of the vision pipeline.

    Attributes
    ----------
    features : FeatureConfig
        Detection and matching.
    threshold_deg : float
        Largest angular epipolar residual of an inlier (degrees).
    planar : bool
        Reject outliers with the planar-motion model (ground robot, fixed camera
        height); False for general 3-D motion (flying robot, tilted camera).
    min_inliers : int
        Fewer verified matches than this means the two views do not match
        (see :func:`views_match`).
    direction : {"bisector", "epipolar"}
        How :func:`basic_home_direction` turns matches into a direction.
    pairs, weighting : str
        Landmark pairs and weights of the bisector law (:func:`topo_nav.core.homing.homing_vector`).
    max_iterations : int
        RANSAC's upper bound on hypotheses.
    """

    features: FeatureConfig = field(default_factory=FeatureConfig)
    threshold_deg: float = 1.0
    planar: bool = False
    min_inliers: int = 12
    direction: DirectionMethod = "bisector"
    pairs: str = "ring"
    weighting: str = "linear"
    max_iterations: int = 2000

    def __post_init__(self) -> None:
        if not isinstance(self.features, FeatureConfig):
            raise ValueError(
                f"features must be a FeatureConfig, got {type(self.features).__name__}"
            )
        if not (np.isfinite(self.threshold_deg) and self.threshold_deg > 0):
            raise ValueError(f"threshold_deg must be a positive number, got {self.threshold_deg!r}")
        if int(self.min_inliers) != self.min_inliers or self.min_inliers < 1:
            raise ValueError(f"min_inliers must be a positive integer, got {self.min_inliers!r}")
        if self.direction not in ("bisector", "epipolar"):
            raise ValueError(f"direction must be 'bisector' or 'epipolar', got {self.direction!r}")
        if self.pairs not in ("ring", "all"):
            raise ValueError(f"pairs must be 'ring' or 'all', got {self.pairs!r}")
        if self.weighting not in ("linear", "cosine"):
            raise ValueError(f"weighting must be 'linear' or 'cosine', got {self.weighting!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError(
                f"max_iterations must be a positive integer, got {self.max_iterations!r}"
            )


@dataclass(frozen=True, eq=False)
class ViewMatch:
    """Verified matches between a current view and a home view.

    Attributes
    ----------
    current_idx, home_idx : ndarray (I,) intp
        Rows of the inliers in the current and the home feature sets.
    current_bearings, home_bearings : ndarray (I, 3)
        Their unit bearings in each view's body frame.
    current_px, home_px : ndarray (I, 2)
        Their pixel coordinates.
    matches : int
        Matches before outlier rejection.
    inliers : int
        Matches kept (I).
    """

    current_idx: NDArray[np.intp]
    home_idx: NDArray[np.intp]
    current_bearings: NDArray[np.float64]
    home_bearings: NDArray[np.float64]
    current_px: NDArray[np.float64]
    home_px: NDArray[np.float64]
    matches: int
    inliers: int

    @property
    def inlier_ratio(self) -> float:
        """Inliers over matches (0 when nothing matched)."""
        return self.inliers / self.matches if self.matches else 0.0


def _check_camera(camera: Camera, image: NDArray[np.uint8]) -> None:
    shape = np.shape(image)
    if len(shape) < 2 or shape[:2] != (camera.height, camera.width):
        raise ValueError(
            f"image of shape {shape} does not fit the camera's "
            f"{camera.width} x {camera.height} pixels"
        )


def features_and_bearings(
    image: NDArray[np.uint8], camera: Camera, config: VisionConfig = VisionConfig()
) -> tuple[Features, NDArray[np.float64]]:
    """Features of an image and their unit bearings ``(N, 3)`` in the body frame.

    An :class:`~topo_nav.vision.camera.Equirectangular` image is wrapped at its seam; a
    fisheye's keypoints outside its image circle are dropped.
    """
    _check_camera(camera, image)
    feats = extract_features(image, config.features, wrap=isinstance(camera, Equirectangular))
    in_field = getattr(camera, "in_field", None)
    if in_field is not None and len(feats):
        keep = in_field(feats.keypoints_px)
        if not keep.all():
            feats = Features(feats.keypoints_px[keep], feats.descriptors[keep], feats.detector)
    if len(feats) == 0:
        return feats, np.zeros((0, 3))
    bearings = camera.bearings_from_pixels(feats.keypoints_px) @ camera.body_from_camera.T
    return feats, bearings


def match_views(
    current_feats: Features,
    current_bearings: NDArray[np.float64],
    home_feats: Features,
    home_bearings: NDArray[np.float64],
    rng: np.random.Generator,
    config: VisionConfig = VisionConfig(),
) -> ViewMatch:
    """Match two views' features and keep the matches that fit one epipolar geometry."""
    for name, f, b in (
        ("current", current_feats, current_bearings),
        ("home", home_feats, home_bearings),
    ):
        if np.shape(b) != (len(f), 3):
            raise ValueError(f"{name} bearings must have shape ({len(f)}, 3), got {np.shape(b)}")
    pairs = match_features(current_feats, home_feats, config.features)
    if len(pairs):
        mask = reject_outliers(
            current_bearings[pairs[:, 0]],
            home_bearings[pairs[:, 1]],
            rng,
            threshold_deg=config.threshold_deg,
            planar=config.planar,
            max_iterations=config.max_iterations,
        )
    else:
        mask = np.zeros(0, dtype=bool)
    ci, hi = pairs[mask, 0], pairs[mask, 1]
    return ViewMatch(
        current_idx=ci,
        home_idx=hi,
        current_bearings=np.asarray(current_bearings, dtype=np.float64)[ci].reshape(-1, 3),
        home_bearings=np.asarray(home_bearings, dtype=np.float64)[hi].reshape(-1, 3),
        current_px=current_feats.keypoints_px[ci].reshape(-1, 2),
        home_px=home_feats.keypoints_px[hi].reshape(-1, 2),
        matches=len(pairs),
        inliers=int(mask.sum()),
    )


def features_of_snapshot(snapshot: Snapshot, detector: str) -> Features:
    """The :class:`Features` view of a snapshot (its keypoints and descriptors)."""
    return Features(snapshot.keypoints_px, snapshot.descriptors, detector)


def match_snapshots(
    current: Snapshot,
    home: Snapshot,
    rng: np.random.Generator,
    config: VisionConfig = VisionConfig(),
) -> ViewMatch:
    """:func:`match_views` on two snapshots made with ``config.features``."""
    d = config.features.detector
    return match_views(
        features_of_snapshot(current, d),
        current.bearings,
        features_of_snapshot(home, d),
        home.bearings,
        rng,
        config,
    )


def views_match(view_match: ViewMatch, config: VisionConfig = VisionConfig()) -> bool:
    """Whether enough matches verified (``inliers >= config.min_inliers``)."""
    return view_match.inliers >= config.min_inliers


def basic_home_direction(
    view_match: ViewMatch,
    method: DirectionMethod = "bisector",
    rng: np.random.Generator | None = None,
    *,
    planar: bool = False,
    pairs: str = "ring",
    weighting: str = "linear",
) -> NDArray[np.float64]:
    """Unit direction ``(3,)`` toward home in the current body frame.

    ``"bisector"``: the paper's homing law (Eq. 16-19) on the inlier bearings,
    normalised (zeros when the vector vanishes, at home). ``"epipolar"``: the
    direction to the home camera centre from the essential matrix refitted on the
    inliers (``planar`` for the planar-motion model); it needs no pairs but is
    undefined at home, where the baseline vanishes. ``rng`` is unused and kept for
    estimators that sample.

    Raises
    ------
    ValueError
        With fewer inliers than the method needs (4 for the bisector law, 8 for the
        general epipolar model, 3 for the planar one), or an unknown method.
    """
    del rng
    n = view_match.inliers
    if method == "bisector":
        if n < MIN_BISECTOR:
            raise ValueError(f"bisector homing needs at least {MIN_BISECTOR} inliers, got {n}")
        v = homing_vector(
            view_match.current_bearings,
            view_match.home_bearings,
            pairs,
            weighting,  # type: ignore[arg-type]
        )
    elif method == "epipolar":
        need = PLANAR_SAMPLE if planar else GENERAL_SAMPLE
        if n < need:
            raise ValueError(f"epipolar homing needs at least {need} inliers, got {n}")
        v = relative_pose(view_match.current_bearings, view_match.home_bearings, planar=planar)[1]
    else:
        raise ValueError(f"method must be 'bisector' or 'epipolar', got {method!r}")
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 0 else np.zeros(3)


def home_direction(
    view_match: ViewMatch, config: VisionConfig = VisionConfig()
) -> NDArray[np.float64]:
    """:func:`basic_home_direction` with the method and settings of ``config``."""
    return basic_home_direction(
        view_match,
        config.direction,
        planar=config.planar,
        pairs=config.pairs,
        weighting=config.weighting,
    )


def thumbnail(image: NDArray[np.uint8], width: int = 128) -> NDArray[np.uint8]:
    """A small BGR copy ``(h, width, 3)`` of an image, aspect ratio kept."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    if int(width) != width or width < 1:
        raise ValueError(f"thumbnail_width must be a positive integer, got {width!r}")
    height = max(1, round(h * width / w))
    return cv2.resize(img, (int(width), height), interpolation=cv2.INTER_AREA)


def snapshot_from_image(
    image: NDArray[np.uint8],
    camera: Camera,
    config: VisionConfig = VisionConfig(),
    thumbnail_width: int = 128,
    pose: tuple[float, float, float, float] | None = None,
) -> Snapshot:
    """A :class:`~topo_nav.core.snapshot.Snapshot` of one image: features, body bearings, thumbnail.

    ``pose`` is the ground truth where the source has one (evaluation only).
    """
    feats, bearings = features_and_bearings(image, camera, config)
    return Snapshot(
        keypoints_px=feats.keypoints_px,
        bearings=bearings,
        descriptors=feats.descriptors,
        thumbnail=thumbnail(image, thumbnail_width),
        pose=None if pose is None else tuple(float(p) for p in pose),  # type: ignore[arg-type]
    )
