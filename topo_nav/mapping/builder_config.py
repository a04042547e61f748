"""The map builder's settings: keyframe selection and loop closure (:mod:`.builder`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..vision.matching import VisionConfig
from .place_index import LocaliserConfig

KEYFRAME_POLICIES = ("view", "distance")


@dataclass(frozen=True)
class MapBuilderConfig:
    """Settings of keyframe selection and loop closure.

    Attributes
    ----------
    vision : VisionConfig or None
        Features, matching and outlier rejection (stored in the map). None takes the
        settings measured best for the builder's camera,
        :func:`~topo_nav.vision.matching.vision_config_for`, with ``planar`` motion.
    planar : bool
        With ``vision=None``: a ground robot's level camera (planar motion) or not.
    keyframes : {"view", "distance"}
        Keyframe policy: when the view changed (the two limits below), or every
        ``keyframe_spacing_m`` metres of odometry (every frame must carry odometry).
    keyframe_spacing_m : float
        The distance policy's spacing, metres.
    keyframe_min_inliers : int
        A frame whose verified matches with the last keyframe fall below this
        becomes a keyframe.
    keyframe_max_rms_deg : float
        ... as does one whose RMS separation-angle error exceeds this (degrees).
    keyframe_localisable : bool
        ... as does one the map's own localiser would not place at the last keyframe
        (:class:`~topo_nav.mapping.verify.Verifier`, with ``localiser``'s verification),
        so that every frame of the teach run is in the map by the map's own test. On
        the real TUM photographs set into 2048 x 1024 panoramas the two limits above
        left out frames that the stricter verification of XFeat's tiles placed nowhere
        (their best candidates had 17 and 18 verified inliers of the 20 needed).
    min_features : int
        Frames with fewer features are skipped (blank or blurred views).
    loop_min_inliers : int
        Verified matches a loop closure needs.
    loop_min_separation : int
        Keyframes closer than this in the sequence are never loop-closure partners.
    loop_spread_bands : int
        The image's width is cut into this many equal column bands (30 degrees of
        azimuth each on a 12-band panorama) to measure where a closure's inliers lie.
    loop_min_spread : int
        A loop closure needs at least ``loop_band_inliers`` inliers in this many bands,
        in both views (0 turns the check off). 8 of 12 measured best on the office
        floor (``tools/bench_building.py``): at 6, look-alike corridors closed up to
        54 m apart and the planner took them as shortcuts.
    loop_band_inliers : int
        Inliers a band needs to count as covered.
    loop_turn_deg, loop_check_min_m : float
        Where the teach run's odometry puts a closure's two keyframes at least
        ``loop_check_min_m`` apart, on a ground robot's map, the closure's matches must
        give a home direction the camera's gate passes (the camera's estimator) with no
        flag (``flags_for``: its sign or pose in doubt), within ``loop_turn_deg`` of the
        way the odometry says: look-alike places (the far end of a corridor, the same
        doors) can verify with hundreds of inliers that fit a wrong pose, or that fit
        the right line both ways, and a robot could not home along the edge. 45 degrees
        is where a direction counts as wrong (issue 19); 180 turns the check off. A
        built map keeps no odometry, so closures searched again (``close_loops``) or
        between maps (merge, ``--extend``) are checked by their direction alone: it must
        pass the gate with no flag from both ends (``closure_checks.cannot_home``).
    thumbnail_width : int
        Width of each node's thumbnail, pixels.
    localiser : LocaliserConfig
        The place index built with the map.
    seed : int
        Seeds RANSAC.
    """

    vision: VisionConfig | None = None
    planar: bool = True
    keyframes: str = "view"
    keyframe_spacing_m: float = 0.6
    keyframe_min_inliers: int = 120
    keyframe_max_rms_deg: float = 10.0
    keyframe_localisable: bool = True
    min_features: int = 50
    loop_min_inliers: int = 40
    loop_min_separation: int = 8
    loop_spread_bands: int = 12
    loop_min_spread: int = 8
    loop_band_inliers: int = 2
    loop_turn_deg: float = 45.0
    loop_check_min_m: float = 1.0
    thumbnail_width: int = 96
    localiser: LocaliserConfig = field(default_factory=LocaliserConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.keyframes not in KEYFRAME_POLICIES:
            raise ValueError(
                f"keyframes must be one of {KEYFRAME_POLICIES}, got {self.keyframes!r}"
            )
        if not (math.isfinite(self.keyframe_spacing_m) and self.keyframe_spacing_m > 0):
            raise ValueError(
                f"keyframe_spacing_m must be a positive length, got {self.keyframe_spacing_m}"
            )
        if self.vision is not None and self.keyframe_min_inliers < self.vision.min_inliers:
            raise ValueError(
                f"keyframe_min_inliers ({self.keyframe_min_inliers}) must be at least "
                f"vision.min_inliers ({self.vision.min_inliers})"
            )
        if not self.keyframe_max_rms_deg > 0:
            raise ValueError(
                f"keyframe_max_rms_deg must be positive, got {self.keyframe_max_rms_deg}"
            )
        if self.loop_min_inliers < 1 or self.loop_min_separation < 1:
            raise ValueError("loop_min_inliers and loop_min_separation must be at least 1")
        if self.loop_spread_bands < 1 or self.loop_band_inliers < 1:
            raise ValueError("loop_spread_bands and loop_band_inliers must be at least 1")
        if not 0 <= self.loop_min_spread <= self.loop_spread_bands:
            raise ValueError(
                f"loop_min_spread must be in [0, loop_spread_bands={self.loop_spread_bands}], "
                f"got {self.loop_min_spread}"
            )
        if not 0.0 <= self.loop_turn_deg <= 180.0:
            raise ValueError(f"loop_turn_deg must be in [0, 180], got {self.loop_turn_deg}")
        if not (math.isfinite(self.loop_check_min_m) and self.loop_check_min_m >= 0):
            raise ValueError(
                f"loop_check_min_m must be a finite length >= 0, got {self.loop_check_min_m}"
            )
        if self.min_features < 1 or self.thumbnail_width < 1:
            raise ValueError("min_features and thumbnail_width must be at least 1")
