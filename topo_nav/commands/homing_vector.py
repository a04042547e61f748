"""``topo-nav homing-vector``: the direction to home from two photographs."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import TYPE_CHECKING

import numpy as np

from ..errors import EXIT_NO_ANSWER, InputError
from ._args import (
    DIRECTIONS,
    add_mask_argument,
    add_threads_argument,
    add_tile_scale_argument,
    feature_count,
    seed_arg,
    with_mask,
    with_threads,
    with_tile_scale,
)
from ._json import dumps_json

if TYPE_CHECKING:  # the command imports OpenCV only when it runs
    from ..vision.camera import Camera
    from ..vision.direction import Confidence
    from ..vision.matching import ViewMatch


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``homing-vector``."""
    p = subparsers.add_parser(
        "homing-vector",
        help="direction to home from a current and a home image",
        description=(
            "Match the two images and print the direction from the current camera toward "
            "the home camera, as a unit vector in the current camera's frame (OpenCV's "
            "optical frame for pinhole and fisheye cameras, REP 103 body frame for "
            "equirectangular panoramas). Two views taken from one place print "
            "at home (a zero vector, JSON at_home: true). A direction given but in doubt "
            "(the cheirality votes do not significantly support its sign) is printed with "
            "a 'flagged:' line per reason (JSON flags; empty when clean), exit code 0."
        ),
    )
    p.add_argument("current", metavar="CURRENT_IMAGE")
    p.add_argument("home", metavar="HOME_IMAGE")
    p.add_argument(
        "--camera",
        required=True,
        metavar="CALIB_FILE|equirect",
        help="calibration file (OpenCV, ROS camera_info, Kalibr FILE[#camN], ours), "
        "or equirect / fisheye150[:WxH]",
    )
    p.add_argument(
        "--method",
        choices=DIRECTIONS,
        default="auto",
        help="bisector: the paper's law; epipolar: from the essential matrix; "
        "epipolar-refined / five-point / planar-2pt (a level camera) / planar-2pt-refined "
        "(planar-2pt, freed of the level assumption where the matches say the camera is "
        "not quite level): see topo_nav.vision.direction; auto (default): the method that "
        "measured best for this kind of camera (five-point for pinhole; "
        "planar-2pt-refined for panoramas and fisheyes, epipolar / five-point with "
        "--free-motion)",
    )
    p.add_argument(
        "--free-motion",
        action="store_true",
        help="the camera did not stay level at one height (hand-held, flying): no planar "
        "motion model",
    )
    p.add_argument(
        "--detector",
        choices=("auto", "orb", "sift", "rootsift", "xfeat"),
        default="auto",
        help="auto (default): what measured best for this kind of camera (XFeat on "
        "perspective tiles of a panorama from about 800 px wide, RootSIFT otherwise)",
    )
    p.add_argument(
        "--features", type=feature_count, default=None, help="keypoints per image (auto: by camera)"
    )
    add_tile_scale_argument(p)
    add_mask_argument(p)
    add_threads_argument(p)
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the RANSAC samples")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def read_image(path: str) -> np.ndarray:
    """A colour image (BGR uint8); ``InputError`` naming the file when it cannot be read."""
    from ..files.images import read_image as read_checked

    return read_checked(path)


def run(args: argparse.Namespace) -> int:
    """Run ``homing-vector``; exit code 3 when no direction could be estimated.

    A direction with flags (``Confidence.flags``) is still an answer (exit code 0); its
    reasons are printed after it, and in the JSON's ``flags`` list.

    Two views taken from one place (the same photograph, a noisy copy) have no
    direction home: the answer is then ``at_home`` with a zero vector, exit code 0.
    """
    from ..io.calibration import load_camera
    from ..vision.camera_direction import camera_answer
    from ..vision.direction import NoDirection, best_method_for
    from ..vision.features import FeatureConfig
    from ..vision.matching import (
        VisionConfig,
        match_snapshots,
        snapshot_from_image,
        vision_config_for,
    )

    current = read_image(args.current)
    home = read_image(args.home)
    if current.shape != home.shape:
        raise InputError(
            f"the images differ in size: {args.current} is {current.shape[1]}x{current.shape[0]}, "
            f"{args.home} is {home.shape[1]}x{home.shape[0]}"
        )
    h, w = current.shape[:2]
    camera = load_camera(args.camera, image_size=(w, h))
    if (camera.width, camera.height) != (w, h):
        raise InputError(
            f"camera {args.camera} is for {camera.width}x{camera.height} images, "
            f"the images are {w}x{h}"
        )
    if args.features is not None and args.features < 8:
        raise InputError(f"--features must be at least 8, got {args.features}")
    planar = not args.free_motion
    # The match is verified under the general model whatever the motion: the auto methods
    # fit every match themselves, and the inliers only tell the at-home test.
    config = dataclasses.replace(vision_config_for(camera, planar=planar), planar=False)
    if args.detector != "auto":
        count = 1000 if args.features is None else args.features
        config = VisionConfig(FeatureConfig(detector=args.detector, max_features=count))
    elif args.features is not None:
        feats = dataclasses.replace(config.features, max_features=args.features)
        config = dataclasses.replace(config, features=feats)
    config = with_mask(with_tile_scale(config, args.tile_scale, camera), args.mask)
    config = with_threads(config, args.threads)
    method = best_method_for(camera, planar=planar) if args.method == "auto" else args.method
    rng = np.random.default_rng(args.seed)
    match = match_snapshots(
        snapshot_from_image(current, camera, config, thumbnail_width=None),
        snapshot_from_image(home, camera, config, thumbnail_width=None),
        rng,
        config,
    )
    vector, inliers, at_home, reason, confidence = None, match.inliers, False, "", None
    try:
        est = camera_answer(match, camera, config, rng, method)
    except NoDirection as exc:
        reason = str(exc)
        confidence = getattr(exc, "confidence", None)
    else:
        vector = (est.vector @ camera.body_from_camera).tolist()
        inliers, at_home, confidence = est.inliers, est.at_home, est.confidence
    return _report(args, camera, match, method, vector, inliers, at_home, reason, confidence)


def _report(
    args: argparse.Namespace, camera: Camera, match: ViewMatch, method: str,
    vector: list[float] | None, inliers: int, at_home: bool, reason: str,
    confidence: Confidence | None,
) -> int:  # fmt: skip
    """Print the answer of :func:`run` (JSON or text) and give its exit code."""
    flags = [] if vector is None or confidence is None else list(confidence.flags)
    if args.json:
        print(
            dumps_json(
                {
                    "vector": vector,
                    "at_home": at_home,
                    "matches": match.matches,
                    "inliers": inliers,
                    "method": method,
                    "flags": flags,
                    "confidence": None if confidence is None else dataclasses.asdict(confidence),
                }
            )
        )
    elif at_home:
        print("at home: the two views were taken from one place (no direction is defined)")
        print(f"method {method}, matches {match.matches}, inliers {inliers}")
    elif vector is not None:
        frame = (
            "body (x forward, y left, z up)"
            if np.allclose(camera.body_from_camera, np.eye(3))
            else ("optical (x right, y down, z forward)")
        )
        print(f"home direction  [{vector[0]:+.4f}, {vector[1]:+.4f}, {vector[2]:+.4f}]  ({frame})")
        spread = "" if confidence is None else f", direction std {confidence.spread_deg:.2f} deg"
        print(f"method {method}, matches {match.matches}, inliers {inliers}{spread}")
        for why in flags:
            print(f"flagged: {why}")
    if vector is None:
        print(f"topo-nav: no home direction: {reason}", file=sys.stderr)
        return EXIT_NO_ANSWER
    return 0
