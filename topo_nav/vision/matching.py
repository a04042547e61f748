"""The vision pipeline: image -> view (features and bearings) -> verified matches.

One place joins the camera model, feature extraction and matching and epipolar
outlier rejection, so the simulator, the map builder, the localiser and the route
follower all see images the same way. A view is always a
:class:`~topo_nav.core.snapshot.Snapshot` (:func:`snapshot_from_image`; the thumbnail
and the pose are optional), a match always a :class:`ViewMatch`
(:func:`match_snapshots`). The direction home from a match is
:func:`topo_nav.vision.direction.estimate_home_direction`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.bearings import MIN_LANDMARKS
from ..core.camera_fixed import fixed_to_camera
from ..core.epipolar import reject_outliers
from ..core.seeding import check_generator
from ..core.snapshot import Snapshot
from .camera import Camera, Equirectangular, Pinhole, check_image
from .features import MIN_DETECT_SCALE, FeatureConfig, extract_features, match_features
from .mask import Rectangle, check_rectangles, image_keep, outside_mask
from .tiles import FISHEYE_FAN, TileConfig, tile_size, tiled_features

MIN_BISECTOR = MIN_LANDMARKS[3]  # the 3-D homing law needs four landmarks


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
    level_check : bool
        With ``planar``: where the planar model keeps under half of the matches, also
        verify under the general model, and keep that when it keeps at least twice as
        many (:data:`UNLEVEL_GAIN`): the two cameras are not level with each other or
        not at one height (another robot on the map, a knocked mount), which the planar
        model cannot fit. The match is then ``unlevel``. The general model draws from a
        child of the generator, so a match that stays planar leaves the caller's random
        stream, and so the whole run, as it would be without the check; it draws at
        most :data:`UNLEVEL_MAX_ITERATIONS` samples.
    drop_camera_fixed : bool
        Drop the matches of things fixed to the camera (the robot's body, a tripod),
        still in the image where the rest of the scene moved
        (:func:`~topo_nav.core.camera_fixed.fixed_to_camera`); the check draws from a
        generator of its own and runs only where 8 matches are still.
    min_inliers : int
        Fewer verified matches than this means the two views do not match.
    pairs : {"ring", "all"}
        Landmark pairs of the RMS separation-angle error that judges a match
        (:func:`topo_nav.core.homing.rms_angle_error`).
    max_iterations : int
        RANSAC's upper bound on hypotheses.
    tiles : TileConfig or None
        Detect on perspective tiles of the image (:func:`topo_nav.vision.tiles.tiled_features`,
        ``features.max_features`` shared among them) instead of on the image itself; a
        plain dict (as a saved map holds it) is read as a ``TileConfig``.
    mask_rectangles : tuple of (left, top, right, bottom)
        Where the image shows the robot itself, in fractions of its width and height
        (:mod:`topo_nav.vision.mask`): no keypoint is detected there; () masks nothing.
    """

    features: FeatureConfig = field(default_factory=FeatureConfig)
    threshold_deg: float = 1.0
    planar: bool = False
    level_check: bool = True
    drop_camera_fixed: bool = True
    min_inliers: int = 12
    pairs: str = "ring"
    max_iterations: int = 2000
    tiles: TileConfig | None = None
    mask_rectangles: tuple[Rectangle, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "mask_rectangles", check_rectangles(self.mask_rectangles))
        if isinstance(self.tiles, dict):  # from dataclasses.asdict, e.g. a saved map
            object.__setattr__(self, "tiles", TileConfig(**self.tiles))
        if self.tiles is not None and not isinstance(self.tiles, TileConfig):
            raise ValueError(f"tiles must be a TileConfig or None, got {type(self.tiles).__name__}")
        if not isinstance(self.features, FeatureConfig):
            raise ValueError(
                f"features must be a FeatureConfig, got {type(self.features).__name__}"
            )
        if not (np.isfinite(self.threshold_deg) and self.threshold_deg > 0):
            raise ValueError(f"threshold_deg must be a positive number, got {self.threshold_deg!r}")
        if int(self.min_inliers) != self.min_inliers or self.min_inliers < 1:
            raise ValueError(f"min_inliers must be a positive integer, got {self.min_inliers!r}")
        if self.pairs not in ("ring", "all"):
            raise ValueError(f"pairs must be 'ring' or 'all', got {self.pairs!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError(
                f"max_iterations must be a positive integer, got {self.max_iterations!r}"
            )


@dataclass(frozen=True)
class VerifyConfig:
    """How :func:`match_snapshots` cuts its work, for callers that only count inliers.

    Attributes
    ----------
    strongest : int
        Match only the first (strongest) this many features of each view; 0 uses all.
    max_iterations : int or None
        RANSAC hypotheses at most; None takes ``VisionConfig.max_iterations``.
    cheirality : bool
        Also drop inliers that triangulate behind a camera (needs a pose; counting
        inliers does not).
    min_matches : int
        With fewer descriptor matches than this, skip RANSAC: nothing verifies.
    """

    strongest: int = 0
    max_iterations: int | None = None
    cheirality: bool = True
    min_matches: int = 0

    def __post_init__(self) -> None:
        if int(self.strongest) != self.strongest or self.strongest < 0:
            raise ValueError(f"strongest must be a non-negative integer, got {self.strongest!r}")
        m = self.max_iterations
        if m is not None and (int(m) != m or m < 1):
            raise ValueError(f"max_iterations must be None or a positive integer, got {m!r}")
        if int(self.min_matches) != self.min_matches or self.min_matches < 0:
            raise ValueError(
                f"min_matches must be a non-negative integer, got {self.min_matches!r}"
            )


@dataclass(frozen=True, eq=False)
class ViewMatch:
    """Descriptor matches between a current view and a home view, and which verified.

    Attributes
    ----------
    current, home : Snapshot
        The two views.
    pairs : ndarray (M, 2) intp
        Descriptor matches: row ``(i, j)`` pairs current feature i with home feature j.
    inlier_mask : ndarray (M,) bool
        The matches that fit one epipolar geometry (RANSAC).
    planar : bool
        They were verified under the planar-motion model.
    unlevel : bool
        The planar model was tried and fitted too few of them
        (``VisionConfig.level_check``): they were verified under the general model, and
        the two cameras are not level with each other or not at one height.

    The remaining attributes are views of these: ``matches`` (M), ``inliers`` (I),
    ``current_idx`` / ``home_idx`` ``(I,)``, ``current_bearings`` / ``home_bearings``
    ``(I, 3)`` (unit, body frame), ``current_px`` / ``home_px`` ``(I, 2)`` for the
    inliers, and ``matched_current_bearings`` / ``matched_home_bearings`` ``(M, 3)`` for
    every match.
    """

    current: Snapshot
    home: Snapshot
    pairs: NDArray[np.intp]
    inlier_mask: NDArray[np.bool_]
    planar: bool = False
    unlevel: bool = False

    def __post_init__(self) -> None:
        m = len(self.pairs)
        if np.shape(self.pairs) != (m, 2) or np.shape(self.inlier_mask) != (m,):
            raise ValueError(
                f"pairs must have shape (M, 2) and inlier_mask (M,), got "
                f"{np.shape(self.pairs)} and {np.shape(self.inlier_mask)}"
            )

    @property
    def matches(self) -> int:
        """Descriptor matches before outlier rejection (M)."""
        return len(self.pairs)

    @cached_property
    def inliers(self) -> int:
        """Matches kept (I)."""
        return int(np.count_nonzero(self.inlier_mask))

    @cached_property
    def current_idx(self) -> NDArray[np.intp]:
        return self.pairs[self.inlier_mask, 0]

    @cached_property
    def home_idx(self) -> NDArray[np.intp]:
        return self.pairs[self.inlier_mask, 1]

    @cached_property
    def current_bearings(self) -> NDArray[np.float64]:
        return self.current.bearings[self.current_idx].reshape(-1, 3)

    @cached_property
    def home_bearings(self) -> NDArray[np.float64]:
        return self.home.bearings[self.home_idx].reshape(-1, 3)

    @property
    def current_px(self) -> NDArray[np.float64]:
        return self.current.keypoints_px[self.current_idx].reshape(-1, 2)

    @property
    def home_px(self) -> NDArray[np.float64]:
        return self.home.keypoints_px[self.home_idx].reshape(-1, 2)

    @property
    def matched_current_bearings(self) -> NDArray[np.float64]:
        return self.current.bearings[self.pairs[:, 0]].reshape(-1, 3)

    @property
    def matched_home_bearings(self) -> NDArray[np.float64]:
        return self.home.bearings[self.pairs[:, 1]].reshape(-1, 3)

    @property
    def inlier_ratio(self) -> float:
        """Inliers over matches (0 when nothing matched)."""
        return self.inliers / self.matches if self.matches else 0.0


#: How many times the planar model's inliers the general model must keep for a match to
#: count as unlevel (``VisionConfig.level_check``). Where the cameras are level the two
#: keep about as many (rendered `apartment`: 365 and 365 at a node, 96 and 97 1.2 m off);
#: a camera 15 cm higher and pitched by 1.7 degrees, 53 and 216.
UNLEVEL_GAIN = 2.0
#: General-model samples the level check draws at most. Where the general model keeps
#: ``UNLEVEL_GAIN`` times the planar model's inliers, their share is high and RANSAC's
#: adaptive count stops early; where no such consensus exists it used to draw the whole
#: ``VisionConfig.max_iterations`` (2000): 21-24 ms of a 1024 x 512 panorama's match with
#: XFeat's mutual nearest neighbours, where the planar model keeps under half of them
#: (``tools/bench_features.py --draws 5``). On the 64 real TUM pairs and 60 rendered views
#: of ``tools/bench_level_check.py`` every verdict and inlier count is the same at 850
#: samples as at 2000; at 700 one TUM pair's differs.
UNLEVEL_MAX_ITERATIONS = 1000


def match_snapshots(
    current: Snapshot,
    home: Snapshot,
    rng: np.random.Generator,
    config: VisionConfig = VisionConfig(),
    verify: VerifyConfig = VerifyConfig(),
) -> ViewMatch:
    """Match two views' descriptors and keep the matches that fit one epipolar geometry.

    Ratio-tested mutual matches (:func:`~topo_nav.vision.features.match_features`), then
    RANSAC on the bearings (:func:`~topo_nav.core.epipolar.reject_outliers`) with the
    threshold and motion model of ``config`` (and its level check, which may verify a
    ground robot's match under the general model); ``verify`` can restrict both to less
    work. Matches of things fixed to the camera (the robot's body, a tripod), still
    where the rest of the scene moved, are no matches of the scene and are dropped
    (:func:`~topo_nav.core.camera_fixed.fixed_to_camera`).
    """
    check_generator(rng)
    for name, view in (("current", current), ("home", home)):
        if not isinstance(view, Snapshot):  # an image: snapshot_from_image describes one
            raise TypeError(
                f"{name} must be a Snapshot (snapshot_from_image), got {type(view).__name__}"
            )
    a, b = current, home
    k = verify.strongest
    if k > 0:
        a, b = _first(current, k), _first(home, k)
    pairs = match_features(a, b, config.features)
    if not len(pairs) or len(pairs) < verify.min_matches:
        return ViewMatch(current, home, pairs, np.zeros(len(pairs), dtype=bool), config.planar)
    c, h = current.bearings[pairs[:, 0]], home.bearings[pairs[:, 1]]
    iterations = min(verify.max_iterations or config.max_iterations, config.max_iterations)
    settings = dict(threshold_deg=config.threshold_deg, cheirality=verify.cheirality)
    mask = reject_outliers(c, h, rng, planar=config.planar, max_iterations=iterations, **settings)
    if config.drop_camera_fixed:
        # seeded by the match itself: the caller's stream goes on as if no check were made
        own = np.random.default_rng([len(pairs), int(mask.sum())])
        fixed, mask = fixed_to_camera(
            c, h, mask, own, planar=config.planar, max_iterations=iterations, **settings
        )
        if fixed.any():  # not the scene: no match at all
            pairs, mask, c, h = pairs[~fixed], mask[~fixed], c[~fixed], h[~fixed]
    kept = int(mask.sum())
    if config.planar and config.level_check and 2 * kept < len(pairs):
        # A child generator: the caller's stream goes on as if no check had been made.
        most = min(iterations, UNLEVEL_MAX_ITERATIONS)
        general = reject_outliers(
            c, h, rng.spawn(1)[0], planar=False, max_iterations=most, **settings
        )
        if general.sum() >= UNLEVEL_GAIN * max(kept, 1):
            return ViewMatch(current, home, pairs, general, planar=False, unlevel=True)
    return ViewMatch(current, home, pairs, mask, config.planar)


def _first(s: Snapshot, k: int) -> Snapshot:
    """The first ``k`` features of a view (rows keep their indices)."""
    if len(s) <= k:
        return s
    return Snapshot(s.keypoints_px[:k], s.bearings[:k], s.descriptors[:k])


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


def with_threads(vision: VisionConfig, threads: int | None) -> VisionConfig:
    """``vision`` with its features on ``threads`` cores (``FeatureConfig.threads``;
    None: as it is). The features and matches are the same on any number."""
    if threads is None:
        return vision
    return replace(vision, features=replace(vision.features, threads=threads))


def snapshot_from_image(
    image: NDArray[np.uint8],
    camera: Camera,
    config: VisionConfig = VisionConfig(),
    thumbnail_width: int | None = 128,
    pose: tuple[float, float, float, float] | None = None,
) -> Snapshot:
    """The view of one image: features, their unit bearings ``(N, 3)`` in the body frame.

    An :class:`~topo_nav.vision.camera.Equirectangular` image is wrapped at its seam; a
    fisheye's keypoints outside its image circle are dropped; with ``config.tiles`` the
    features come from perspective tiles of the image instead. ``thumbnail_width`` None
    makes no thumbnail (a query view: the follower's frames, relocalisation).
    ``pose`` is the ground truth where the source has one (evaluation only). No keypoint
    lies in ``config.mask_rectangles`` (the robot itself): detection keeps off them.
    """
    if config.tiles is not None:  # tiled_features checks the image's size itself
        feats, bearings = tiled_features(
            image, camera, config.features, config.tiles, config.mask_rectangles
        )
        px, desc = feats.keypoints_px, feats.descriptors
    else:
        check_image(camera, image)
        keep = None
        if config.mask_rectangles:
            keep = image_keep(camera.width, camera.height, config.mask_rectangles)
        wrap = isinstance(camera, Equirectangular)
        feats = extract_features(image, config.features, wrap=wrap, keep=keep)
        px, desc = feats.keypoints_px, feats.descriptors
        in_field = getattr(camera, "in_field", None)
        if in_field is not None and len(feats):
            keep = in_field(px)
            px, desc = px[keep], desc[keep]
        if len(px):
            bearings = camera.bearings_from_pixels(px) @ camera.body_from_camera.T
        else:
            bearings = np.zeros((0, 3))
    if config.mask_rectangles:
        keep = outside_mask(px, camera.width, camera.height, config.mask_rectangles)
        px, desc, bearings = px[keep], desc[keep], bearings[keep]
    return Snapshot(
        keypoints_px=px,
        bearings=bearings,
        descriptors=desc,
        thumbnail=None if thumbnail_width is None else thumbnail(image, thumbnail_width),
        pose=None if pose is None else tuple(float(p) for p in pose),  # type: ignore[arg-type]
    )


FEATURES_PER_MEGAPIXEL = 6500  # RootSIFT on TUM: more finds no more (0.31 MP: ~2000, all it has)
DETECT_SCALE = 0.75  # TUM: AAE 1.2 deg against 1.1 at full size, two thirds of the time
#: The most RootSIFT features a pinhole or fisheye view keeps by default, and the longest
#: side it is described at (then at :data:`DETECT_SCALE`): COLMAP's SIFT defaults (8192
#: features, images of at most 3200 px). Images up to 1.26 MP keep the density chosen on
#: TUM; larger ones are bounded as a panorama's tiles are (:func:`xfeat_per_tile`). A
#: 5120 x 3840 pair of real texture took 147 s and 2.7 GB through ``homing-vector``
#: unbounded (54,692 features a view), 5.0 s and 1.2 GB bounded; upscaled TUM pairs
#: kept their AAE, 1.25 deg against 1.26 (``BENCHMARKS.md``, section ``large_pinhole``).
MAX_VIEW_FEATURES = 8192
MAX_DESCRIBED_SIDE_PX = 3200
XFEAT_PER_TILE = 2048  # real panoramas: 2048 a 652-px tile against 1024 a half-size one
XFEAT_PER_MEGAPIXEL = 5000  # of the network's input: 2048 on a 652-px tile (640 px in)
XFEAT_MIN_TILE_PX = 256  # smaller tiles leave XFeat's 1/8-size maps too coarse (see below)
PANORAMA_TILES = TileConfig(count=6, fov_deg=90.0, scale=1.0)
"""Six 90-degree tiles at the panorama's own resolution (652 px for 2048 x 1024): on real
panoramas XFeat on these answered every pair (AAE 13.1 deg, median 1.5; issue 19)."""
SMALL_PANORAMA_FEATURES = 2000  # tiled RootSIFT 2000 on rendered panoramas: 4000 was no better
SMALL_PANORAMA_DETECT_SCALE = 0.6  # rendered: AAE 0.25 deg against 0.19 at full size
SMALL_PANORAMA_TILES = TileConfig(fov_deg=100.0)  # RootSIFT needs less overlap than ORB


def xfeat_per_tile(camera: Camera, tiles: TileConfig = PANORAMA_TILES) -> int:
    """XFeat keypoints a tile of ``tiles`` on ``camera``: :data:`XFEAT_PER_MEGAPIXEL` of the
    network's input (the tile cut to multiples of 32), at most :data:`XFEAT_PER_TILE`.

    The density real panoramas chose at 2048 x 1024 (2048 a 652-px tile), carried to
    other sizes as the pinhole default carries its own; larger panoramas keep 2048 a
    tile, so that the match's cost stays bounded.
    """
    side = tile_size(camera, tiles) // 32 * 32
    return max(1, min(XFEAT_PER_TILE, round(XFEAT_PER_MEGAPIXEL * side * side / 1e6)))


def vision_config_for(camera: Camera, planar: bool = True) -> VisionConfig:
    """The vision settings measured best for this kind of camera (``BENCHMARKS.md``).

    Pinhole: RootSIFT, 6500 features per megapixel, detected at 3/4 size (real TUM
    pairs: a tenth of ORB's error; XFeat measured no better there, AAE 1.4 deg against
    1.3), at most :data:`MAX_VIEW_FEATURES`, an image over :data:`MAX_DESCRIBED_SIDE_PX`
    described as one of that size. Fisheye: the same on three perspective tiles across
    its field (:data:`~topo_nav.vision.tiles.FISHEYE_FAN`): there is no real fisheye set
    to choose by, and XFeat on those tiles did worse on the rendered pairs (AAE 9.7 deg
    against 0.8, section ``real_pairs-rendered``). Panorama: XFeat
    (:mod:`topo_nav.vision.xfeat`) on six 90-degree perspective tiles at the image's own
    resolution, mutual nearest neighbours without a ratio test (issue 19's measurement
    on the held-back real panoramas: every pair answered, where tiled RootSIFT at half
    size refused 85% of them), keypoints in proportion to a tile's pixels as a
    pinhole's are (:func:`xfeat_per_tile`: 2048 a tile at 2048 x 1024, where real
    panoramas chose it; 512 at 1024 x 512, where the follow cycle takes two thirds of
    2048's time on one core); where those tiles would be under
    :data:`XFEAT_MIN_TILE_PX` (a panorama under about 800 px wide), RootSIFT on four
    100-degree tiles, 2000 in all, at 0.6 of their size, as before: XFeat's maps are
    an eighth of the tile (512 x 256 worlds keep RootSIFT, section
    ``real_pairs-rendered``). ``planar`` (a ground robot's level camera) picks
    the motion model of outlier rejection. A map stores the settings it was built with.
    """
    if isinstance(camera, Equirectangular):
        if tile_size(camera, PANORAMA_TILES) >= XFEAT_MIN_TILE_PX:
            count = xfeat_per_tile(camera) * PANORAMA_TILES.count
            features = FeatureConfig(detector="xfeat", max_features=count)
            return VisionConfig(features=features, planar=planar, tiles=PANORAMA_TILES)
        features = FeatureConfig(
            detector="rootsift",
            max_features=SMALL_PANORAMA_FEATURES,
            detect_scale=SMALL_PANORAMA_DETECT_SCALE,
        )
        return VisionConfig(features=features, planar=planar, tiles=SMALL_PANORAMA_TILES)
    count = max(100, round(FEATURES_PER_MEGAPIXEL * camera.width * camera.height / 1e6))
    side = max(camera.width, camera.height)
    scale = max(MIN_DETECT_SCALE, DETECT_SCALE * min(1.0, MAX_DESCRIBED_SIDE_PX / side))
    features = FeatureConfig(
        detector="rootsift", max_features=min(count, MAX_VIEW_FEATURES), detect_scale=scale
    )
    tiles = None if isinstance(camera, Pinhole) else FISHEYE_FAN
    return VisionConfig(features=features, planar=planar, tiles=tiles)
