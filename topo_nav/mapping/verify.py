"""Geometric verification of a place candidate: the localiser's second step.

Two views are verified against each other (:func:`verify`, :func:`verified_match`) by
matching the strongest features of each (:func:`strongest`; a tiled view's from every
tile), by the features' own matching or by LighterGlue
(``LocaliserConfig.verify_matcher``), and keeping the matches RANSAC fits with one
epipolar geometry; :func:`verdict` says whether the inliers verify the candidate under
``LocaliserConfig.verify_rule``, and :func:`crowded` whether they crowd on one thing;
:func:`refusal` is the whole judgement on one candidate view (the check that refuses it,
or None), which :class:`Verifier` makes for the localiser and for the map builder's
keyframe rule.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from ..core.acontrario import log10_nfa
from ..core.bearings import azimuth_sectors
from ..core.camera_fixed import fixed_to_camera
from ..core.epipolar import GENERAL_SAMPLE, PLANAR_SAMPLE
from ..core.homing import rms_angle_error
from ..core.snapshot import Snapshot
from ..vision.camera import Camera
from ..vision.camera_direction import homes
from ..vision.features import match_features, reject_outliers
from ..vision.lighterglue import lighterglue_matches, view_positions
from ..vision.matching import MIN_BISECTOR, ViewMatch, VisionConfig
from ..vision.tiles import TileConfig, central_pixel_rad, tile_of_bearings
from .place_index import SECTORS, LocaliserConfig

DEFAULT_LOCALISER = LocaliserConfig()

#: Features verification matches of a view that is not XFeat's tiles (``"features"``).
VERIFY_FEATURES = 300
#: Features verification matches per tile of XFeat's tiled views (``"features"``). On the
#: real TUM photographs set into 2048 x 1024 panoramas (``tools/bench_place_features.py``)
#: 200 a tile with the threshold below gave the places the map holds 1.9-2.1 times the
#: median inliers of 50 a tile (300 a view) within 1 deg, 1.1 times at 1024 x 512, and
#: places it does not hold none; the two nearest frames were answered as before, the
#: nearest one for 6 of 8 queries at 2048 x 1024 against 7.
VERIFY_PER_TILE = 200
#: Pixels at the centre of XFeat's tiles within which a verification inlier lies
#: (``"features"``). False matches fit a model about in proportion to the threshold, and
#: XFeat's true ones, found on whole pixels, mostly within two. With the matches left
#: unfiltered by a ratio test on the real TUM panoramas at 2048 x 1024, places the map
#: does not hold kept 0.53-0.62 times their inliers within 1 deg, the places it holds
#: 0.70-0.97 times, and the "in the map" threshold chosen on one part of the route
#: accepted none of the other part's 5 negatives, against 1 within 1 deg.
VERIFY_PIXELS = 2.0


def as_before(config: LocaliserConfig) -> LocaliserConfig:
    """``config`` with ``"features"`` read as verification was before it: 300 features
    within the vision's threshold (:data:`VERIFY_FEATURES`, ``"vision"``).

    The map builder's loop-closure search finds its candidates so: its checks
    (``MapBuilder.try_loop_closure``) were chosen on the candidates that verification
    gave, and the more a tiled view's 1200 features let through let look-alikes pass
    them (the ``house`` stand-in at 1024 x 512, ``tools/bench_house_follow.py``: 17
    unchecked closures, 4 false, against 12 and 3; closures searched again without
    odometry, 3 of 8 routes against 8 of 8).
    """
    k, t = config.verify_features, config.verify_threshold_deg
    return dataclasses.replace(
        config,
        verify_features=VERIFY_FEATURES if k == "features" else k,
        verify_threshold_deg="vision" if t == "features" else t,
    )


def verify_budget(config: LocaliserConfig, vision: VisionConfig) -> int:
    """The features of each view verification matches (``config.verify_features``;
    0: all): for ``"features"``, :data:`VERIFY_PER_TILE` a tile of XFeat's tiled
    views, else :data:`VERIFY_FEATURES`."""
    k = config.verify_features
    if k != "features":
        return int(k)
    if vision.features.detector == "xfeat" and vision.tiles is not None:
        return VERIFY_PER_TILE * vision.tiles.count
    return VERIFY_FEATURES


def verify_threshold(config: LocaliserConfig, vision: VisionConfig, camera: Camera | None) -> float:
    """The largest residual, degrees, of a verification inlier
    (``config.verify_threshold_deg``): for ``"features"``, :data:`VERIFY_PIXELS` at the
    centre of XFeat's tiles of ``camera`` (never above the vision's threshold, nor
    without a camera to measure them on), else the vision's ``threshold_deg``."""
    t = config.verify_threshold_deg
    if not isinstance(t, str):
        return float(t)
    tiled = vision.features.detector == "xfeat" and vision.tiles is not None
    if t == "vision" or not tiled or camera is None:
        return vision.threshold_deg
    pixel_deg = math.degrees(central_pixel_rad(camera, vision.tiles))
    return min(vision.threshold_deg, VERIFY_PIXELS * pixel_deg)


def verify(
    query: Snapshot,
    target: Snapshot,
    vision: VisionConfig | None = None,
    config: LocaliserConfig = DEFAULT_LOCALISER,
    camera: Camera | None = None,
) -> tuple[int, int, float]:
    """``(matches, inliers, rms_error_rad)`` between two snapshots.

    Matches are ratio-tested (with ``config.verify_ratio`` where the features' own
    matching has no ratio test) or LighterGlue's (``config.verify_matcher``; ``camera``
    gives an untiled view's image size), inliers survive RANSAC; ``rms_error_rad`` is the RMS
    separation-angle error of the inliers (paper Eq. 1-2; ``inf`` with fewer than
    four). RANSAC's generator is seeded with ``config.seed`` on every call, so the
    answer depends on the two snapshots only.
    """
    match, rms, _ = verify_spread(query, target, vision, config, camera)
    return match.matches, match.inliers, rms


def verify_spread(
    query: Snapshot,
    target: Snapshot,
    vision: VisionConfig | None = None,
    config: LocaliserConfig = DEFAULT_LOCALISER,
    camera: Camera | None = None,
) -> tuple[ViewMatch, float, int]:
    """:func:`verify`'s match (:func:`verified_match`), its inliers' RMS error in radians
    and the azimuth sectors they occupy in the query view
    (:func:`~topo_nav.core.bearings.azimuth_sectors`; 0 uncounted where
    ``config.min_inlier_sectors`` is off, the only rule that reads it)."""
    match = verified_match(query, target, vision, config, camera)
    c, h = match.current_bearings, match.home_bearings
    rms = rms_angle_error(c, h) if match.inliers >= MIN_BISECTOR else math.inf
    sectors = azimuth_sectors(c, SECTORS) if config.min_inlier_sectors else 0
    return match, rms, sectors


def verified_bearings(
    query: Snapshot,
    target: Snapshot,
    vision: VisionConfig | None = None,
    config: LocaliserConfig = DEFAULT_LOCALISER,
    camera: Camera | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The matched bearings ``(M, 3)`` of the query and the target that :func:`verify`
    tries, and its inlier mask ``(M,)`` (all False where too few matches to verify)."""
    match = verified_match(query, target, vision, config, camera)
    return match.matched_current_bearings, match.matched_home_bearings, match.inlier_mask


def verified_match(
    query: Snapshot,
    target: Snapshot,
    vision: VisionConfig | None = None,
    config: LocaliserConfig = DEFAULT_LOCALISER,
    camera: Camera | None = None,
) -> ViewMatch:
    """The match :func:`verify` makes: the strongest :func:`verify_budget` features of
    each view, matched (``config.verify_matcher``: ratio-tested, or by LighterGlue, which
    needs the ``camera`` of a view that is not tiled), and the RANSAC inliers among
    them within :func:`verify_threshold` (none where too few matches to verify)."""
    vision = vision or VisionConfig()
    k = verify_budget(config, vision)
    if k > 0:
        query, target = (strongest(v, k, vision.tiles) for v in (query, target))
    if config.verify_matcher == LIGHTERGLUE:
        pairs = _glued(query, target, vision, camera)
    else:
        features = vision.features
        if features.ratio >= 1.0 and config.verify_ratio < 1.0:
            features = dataclasses.replace(features, ratio=config.verify_ratio)
        pairs = match_features(query, target, features)
    threshold = verify_threshold(config, vision, camera)
    if not verdict(len(pairs), len(pairs), vision, config, threshold)[0]:  # spare RANSAC
        return ViewMatch(query, target, pairs, np.zeros(len(pairs), dtype=bool), vision.planar)
    c, h = query.bearings[pairs[:, 0]], target.bearings[pairs[:, 1]]
    rng = np.random.default_rng(config.seed)
    settings = dict(
        threshold_deg=threshold,
        planar=vision.planar,
        # A 3-point planar sample needs few draws: 256 miss a 30% inlier set with
        # probability 1e-3, and the refits recover a near miss.
        max_iterations=min(vision.max_iterations, 256) if vision.planar else vision.max_iterations,
        cheirality=config.verify_cheirality,
    )
    mask = reject_outliers(c, h, rng, **settings)
    if vision.drop_camera_fixed:  # it matches in every pair of views: no sign of a place
        fixed, mask = fixed_to_camera(c, h, mask, rng, **settings)
        pairs, mask = pairs[~fixed], mask[~fixed]
    return ViewMatch(query, target, pairs, mask, vision.planar)


LIGHTERGLUE = "lighterglue"


def check_matcher(matcher: str, vision: VisionConfig) -> None:
    """``ValueError`` where ``config.verify_matcher`` ``matcher`` cannot match the
    features of ``vision`` (LighterGlue was trained on XFeat's descriptors alone)."""
    if matcher == LIGHTERGLUE and vision.features.detector != "xfeat":
        raise ValueError(
            f"verify_matcher {LIGHTERGLUE!r} matches XFeat features; "
            f"this map's are {vision.features.detector}"
        )


def _glued(
    query: Snapshot, target: Snapshot, vision: VisionConfig, camera: Camera | None
) -> NDArray[np.intp]:
    """LighterGlue's matches ``(K, 2)`` of two views (``verify_matcher="lighterglue"``)."""
    check_matcher(LIGHTERGLUE, vision)
    size = None if camera is None else (camera.width, camera.height)
    tiled = vision.tiles is not None
    pos = [view_positions(v.bearings, v.keypoints_px, tiled, size) for v in (query, target)]
    pairs, _ = lighterglue_matches(pos[0], query.descriptors, pos[1], target.descriptors)
    return pairs


def verdict(
    matches: int,
    inliers: int,
    vision: VisionConfig,
    config: LocaliserConfig = DEFAULT_LOCALISER,
    threshold_deg: float | None = None,
) -> tuple[bool, float]:
    """``(verified, log10_nfa)`` of ``inliers`` found among ``matches`` tried.

    ``log10_nfa`` is the a-contrario number of false alarms of a RANSAC over minimal
    samples of the solver :func:`verify` uses (3 matches planar, 8 general) at
    verification's threshold ``threshold_deg`` (:func:`verify_threshold`; None: the
    vision's) (:func:`~topo_nav.core.acontrario.log10_nfa`); ``verified``
    follows ``config.verify_rule``: ``log10_nfa < config.max_log10_nfa``, or at least
    ``config.min_inliers`` inliers.
    """
    sample = PLANAR_SAMPLE if vision.planar else GENERAL_SAMPLE
    thr = vision.threshold_deg if threshold_deg is None else threshold_deg
    nfa = log10_nfa(matches, inliers, sample, thr)
    if config.verify_rule == "min-inliers":
        return inliers >= config.min_inliers, nfa
    return nfa < config.max_log10_nfa, nfa


def crowded(inlier_sectors: int, view_sectors: int, config: LocaliserConfig) -> bool:
    """Whether ``config.min_inlier_sectors`` refuses a candidate whose inliers occupy
    ``inlier_sectors`` of the 12 azimuth sectors of 30 degrees, in a query view whose
    features occupy ``view_sectors`` of them.

    The rule judges only a view that reaches every sector (a panorama): a narrower
    view (a pinhole's 60 degrees reaches at most 4) is never refused by it.
    """
    return view_sectors >= SECTORS and inlier_sectors < config.min_inlier_sectors


def view_sectors(query: Snapshot, config: LocaliserConfig) -> int:
    """The azimuth sectors ``query``'s features occupy, as :func:`crowded` reads them (0,
    uncounted, where ``config.min_inlier_sectors`` is off)."""
    return azimuth_sectors(query.bearings, SECTORS) if config.min_inlier_sectors else 0


#: Why a candidate view is refused (:func:`refusal`): too few inliers (``min-inliers``),
#: no more than chance gives (``a-contrario``), crowded on one side of the view, no
#: direction to home on.
REFUSALS = ("inliers", "chance", "spread", "direction")


def refusal(
    match: ViewMatch,
    inlier_sectors: int,
    query_sectors: int,
    vision: VisionConfig,
    config: LocaliserConfig,
    threshold_deg: float,
    homing_camera: Camera | None = None,
) -> tuple[str | None, float]:
    """``(refused, log10_nfa)`` of one candidate view: the first check of
    :data:`REFUSALS` it fails, None when it verifies. The checks: :func:`verdict` on the
    inliers of ``match`` (:func:`verify_spread`, at :func:`verify_threshold`
    ``threshold_deg``), not :func:`crowded` (``inlier_sectors`` of the
    ``query_sectors``, :func:`view_sectors`), and, with a ``homing_camera``
    (``config.verify_direction``), a direction to home on."""
    ok, nfa = verdict(match.matches, match.inliers, vision, config, threshold_deg)
    if not ok:
        return ("inliers" if config.verify_rule == "min-inliers" else "chance"), nfa
    if crowded(inlier_sectors, query_sectors, config):
        return "spread", nfa
    if homing_camera is not None and not homes(match, homing_camera, config.seed):
        return "direction", nfa
    return None, nfa


class Verifier:
    """A candidate view judged as the localiser judges it, set up once for a map: the
    match (:func:`verify_spread`) and its verdict (:func:`refusal`) at the map's
    threshold (:func:`verify_threshold`), with a direction to home on where
    ``config.verify_direction`` asks for one (``camera``'s gate). The localiser and the
    map builder's keyframe rule both judge with it."""

    def __init__(
        self, config: LocaliserConfig, vision: VisionConfig, camera: Camera | None
    ) -> None:
        self.config, self.vision, self.camera = config, vision, camera
        self.threshold = verify_threshold(config, vision, camera)
        self.homing_camera = camera if config.verify_direction else None

    def match(self, query: Snapshot, target: Snapshot) -> tuple[ViewMatch, float, int]:
        """The match, its inliers' RMS error and their sectors (:func:`verify_spread`)."""
        return verify_spread(query, target, self.vision, self.config, self.camera)

    def judge(
        self, match: ViewMatch, inlier_sectors: int, query_sectors: int
    ) -> tuple[str | None, float]:
        """``(refused, log10_nfa)`` of a :meth:`match` (:func:`refusal`: None verifies)."""
        return refusal(
            match, inlier_sectors, query_sectors, self.vision, self.config, self.threshold,
            self.homing_camera,
        )  # fmt: skip

    def verifies(self, query: Snapshot, target: Snapshot) -> bool:
        """Whether ``target`` verifies as ``query``'s place."""
        match, _, sectors = self.match(query, target)
        return self.judge(match, sectors, view_sectors(query, self.config))[0] is None


def strongest(s: Snapshot, k: int, tiles: TileConfig | None = None) -> Snapshot:
    """The strongest ``k`` features of a view (stored strongest first), in stored order.

    A tiled view (``tiles``, the settings it was described with) holds its features tile
    by tile, strongest first in each, and its budget was shared equally among the tiles:
    so are these ``k``, the first of every tile, then every tile's second, and so on (the
    first ``k`` of the whole would all come from the first tile, one direction of a
    panorama). A tile with fewer than its share leaves the rest to the others, so a
    panorama that sees texture in one direction only still verifies ``k`` features.
    """
    if len(s) <= k:
        return s
    if tiles is None:
        keep = np.arange(k)
    else:
        tile = tile_of_bearings(s.bearings, tiles)
        rank = np.empty(len(s), dtype=np.intp)
        for t in range(tiles.count):
            own = np.flatnonzero(tile == t)
            rank[own] = np.arange(own.size)
        keep = np.sort(np.lexsort((tile, rank))[:k])  # by rank in its tile, then by tile
    return Snapshot(s.keypoints_px[keep], s.bearings[keep], s.descriptors[keep])
