"""``topo-nav map build``: a map from a simulated teach run, a folder of images or a ROS
bag, and the pieces ``map record`` and ``map build --extend`` share with it."""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._args import (
    WORLDS,
    LibraryChoices,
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

#: ``--camera none``: an appearance-only map (thumbnails, no features, no camera model).
NO_CAMERA = "none"
#: Most frames a ``--world`` teach run may render (route length over ``--step``).
MAX_FRAMES = 100_000
#: ``--holistic``: the presets' names (``topo_nav.mapping.holistic_names``, which loads
#: no OpenCV, where ``holistic.PRESETS`` does).
HOLISTIC = LibraryChoices("topo_nav.mapping.holistic_names:PRESET_NAMES", sort=False)


def register_build(sub: argparse._SubParsersAction) -> None:
    """Add ``map build``."""

    b = sub.add_parser(
        "build",
        help="build a map from a simulated teach run, a folder of images or a ROS bag",
        description="Build a topological map: keyframes chosen from the images, "
        "sequential edges, verified loop closures, and the place index.",
    )
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--world", choices=WORLDS, metavar="WORLD", help="teach run through a rendered world"
    )
    src.add_argument("--images", type=Path, metavar="DIR", help="a folder of images (name order)")
    src.add_argument(
        "--bag",
        "--mcap",
        dest="bag",
        type=Path,
        metavar="PATH",
        help="a ROS bag: a rosbag2 directory (MCAP or sqlite3, split files), a ROS 1 .bag "
        "or a single .mcap file (--mcap is the same flag)",
    )
    b.add_argument(
        "--poses",
        type=Path,
        metavar="FILE",
        help="poses of --images: poses.csv (filename,stamp,x,y,z,yaw) or a TUM "
        "groundtruth.txt interpolated to the stamps the file names give",
    )
    b.add_argument("--topic", metavar="NAME", help="image topic of --bag (Image, CompressedImage)")
    b.add_argument(
        "--pose-topic",
        metavar="NAME",
        help="poses of --bag: a PoseStamped, PoseWithCovarianceStamped or Odometry topic, "
        "interpolated to the image stamps (images over 0.1 s outside the poses are skipped "
        "and counted)",
    )
    b.add_argument(
        "--tf-frames",
        metavar="PARENT,CHILD",
        help="poses of --bag from /tf and /tf_static: CHILD in PARENT, chained through the "
        "frames between them",
    )
    b.add_argument(
        "--camera-info-topic",
        metavar="NAME",
        help="sensor_msgs/CameraInfo topic of --bag giving the camera when --camera is not "
        "given (default: the bag's CameraInfo topic, if it has one)",
    )
    b.add_argument(
        "--camera",
        metavar="CALIB",
        help="calibration file or name (equirect[:WxH], fisheye150[:WxH]; without a size, "
        "the first image's), or 'none' for an appearance-only map (a node per image, "
        "thumbnails only: sequence localisation works, homing does not); required with "
        "--images, with --bag unless the bag has a CameraInfo topic, default "
        "equirect:512x256 with --world",
    )
    b.add_argument(
        "--holistic",
        choices=HOLISTIC,
        default="plain",
        metavar="PRESET",
        help="holistic descriptor of sequence localisation, stored in the map: plain (the "
        "whole view), skyline (no lower half: a forward camera across seasons), nordland "
        "(also no Nordland logo, on XFeat's learned cells; nordland-xfeat is the same), "
        "nordland-thumbnail (the same masks on the SeqSLAM thumbnail, no network); default "
        "plain",
    )
    b.add_argument("--out", type=Path, metavar="DIR", help="map directory to write")
    b.add_argument("--force", action="store_true", help="replace the map at --out if there is one")
    add_extend_arguments(b)
    b.add_argument("--step", type=float, default=0.1, help="--world: metres between frames (0.1)")
    b.add_argument(
        "--motion",
        choices=("planar", "general"),
        default=None,
        help="outlier model: planar (ground robot; default with --world) or general 3-D "
        "motion (default with --images/--bag)",
    )
    add_teach_arguments(b, seed_help="seed of image noise and RANSAC")
    b.set_defaults(func=run_build)


def add_teach_arguments(p: argparse.ArgumentParser, seed_help: str) -> None:
    """The flags every command that teaches a map shares (``map build``, ``map record``):
    features, keyframes, seed, ``--json`` and the run log's."""
    from ..runlog import add_log_arguments

    p.add_argument(
        "--features", type=feature_count, default=None, metavar="N", help="features per image"
    )
    add_tile_scale_argument(p)
    add_mask_argument(p)
    add_threads_argument(p)
    p.add_argument("--keyframes", action="store_true", help="also write keyframes/<id>.jpg")
    p.add_argument("--seed", type=seed_arg, default=0, help=seed_help)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_arguments(p)


def _source(args: argparse.Namespace, default: Any = None) -> tuple[Any, Any, dict[str, Any]]:
    """The frame source, the camera (``default`` where no flag gives one) and a
    description of the source."""
    from ..io.calibration import load_camera
    from ..io.sources import ImageFolderSource

    if args.world:
        from ..sim.floorplan import make_world
        from ..sim.source import SimSource

        if args.camera == NO_CAMERA:
            raise InputError("--camera none goes with --images or --bag, not --world")
        world = make_world(args.world)
        check_step(args.step, world.teach_route)
        camera = load_camera(args.camera) if args.camera else default
        camera = camera or load_camera("equirect:512x256")
        source = SimSource(world, camera, step=args.step, seed=args.seed)
        return source, camera, {"kind": "world", "world": args.world, "step": args.step}
    if args.images:
        bag_flags = ("topic", "pose_topic", "tf_frames", "camera_info_topic")
        if any(getattr(args, f) for f in bag_flags):
            raise InputError(
                "--topic, --pose-topic, --tf-frames and --camera-info-topic go with --bag, "
                "not --images"
            )
        if not args.camera and default is None:
            raise InputError("--camera CALIB is required with --images")
        source = ImageFolderSource(args.images, args.poses)
        camera = default if not args.camera else None
        if args.camera and args.camera != NO_CAMERA:
            camera = camera_of(args.camera, source)
        return source, camera, {"kind": "images", "images": str(args.images)}
    return _bag_source(args, default)


def _bag_source(args: argparse.Namespace, default: Any = None) -> tuple[Any, Any, dict[str, Any]]:
    """The source, camera and description of ``--bag``."""
    from ..io.bags import BagSource, bag_camera, parse_tf_frames, pick_camera_info_topic

    if not args.topic:
        raise InputError("--topic NAME is required with --bag")
    if args.poses:
        raise InputError("--poses goes with --images; use --pose-topic or --tf-frames with --bag")
    frames = parse_tf_frames(args.tf_frames) if args.tf_frames else None
    if args.pose_topic and frames:
        raise InputError("--pose-topic and --tf-frames are two sources of poses: give one")
    source = BagSource(args.bag, args.topic, args.pose_topic, frames)
    described: dict[str, Any] = {"kind": "bag", "bag": str(args.bag), "topic": args.topic}
    if args.pose_topic:
        described["pose_topic"] = args.pose_topic
    if frames:
        described["tf_frames"] = list(frames)
    if args.camera:
        if args.camera_info_topic:
            raise InputError("--camera-info-topic goes without --camera (which replaces it)")
        camera = None if args.camera == NO_CAMERA else camera_of(args.camera, source)
        return source, camera, described
    if default is not None and not args.camera_info_topic:
        return source, default, described
    info = args.camera_info_topic or pick_camera_info_topic(args.bag, args.topic)
    if info is None:
        raise InputError(
            f"--camera CALIB is required with --bag: {args.bag} has no sensor_msgs/CameraInfo topic"
        )
    described["camera_info_topic"] = info
    return source, bag_camera(args.bag, info), described


def camera_origin(args: argparse.Namespace, described: dict[str, Any]) -> str:
    """Where ``map build``'s camera came from: the map extended, ``--camera`` or a bag's
    CameraInfo topic."""
    if args.extend is not None:
        return f"the camera of the map {args.extend}, which --extend keeps"
    if args.camera:
        return f"--camera {args.camera}"
    topic = described.get("camera_info_topic")
    return f"the bag's CameraInfo on {topic}" if topic else "the camera"


@contextmanager
def naming_camera(origin: str) -> Iterator[None]:
    """An image that does not fit the camera (:class:`~topo_nav.vision.camera.ImageSizeError`)
    becomes one ``InputError`` that says where the camera came from."""
    from ..vision.camera import ImageSizeError

    try:
        yield
    except ImageSizeError as exc:
        raise InputError(f"{exc} ({origin})") from None


def camera_of(spec: str, source: Any) -> Any:
    """The camera ``--camera spec`` names, a name without a size (``equirect``) taking the
    size of ``source``'s first image (none: the name's default size)."""
    from ..io.calibration import bare_camera_name, load_camera

    if not bare_camera_name(spec):
        return load_camera(spec)
    frames = iter(source)
    try:
        first = next(frames, None)
    finally:
        getattr(frames, "close", lambda: None)()  # a bag's reader closes
    size = None if first is None else (first.image_bgr.shape[1], first.image_bgr.shape[0])
    return load_camera(spec, image_size=size)


def check_step(step: float, route: Any) -> None:
    """``InputError`` unless ``--step`` is a finite positive length that makes at most
    :data:`MAX_FRAMES` frames along ``route`` (waypoints ``(x, y, yaw)``)."""
    if not (math.isfinite(step) and step > 0):
        raise InputError(f"--step must be a finite positive length in metres, got {step}")
    frames = 1.0 + sum(max(1.0, math.dist(a[:2], b[:2]) / step) for a, b in pairwise(route))
    if frames > MAX_FRAMES:
        raise InputError(
            f"--step {step:g} makes {frames:.3g} frames along the teach route, more than "
            f"{MAX_FRAMES:,}"
        )


def builder_config(args: argparse.Namespace, camera: Any) -> Any:
    """The :class:`MapBuilderConfig` the flags ask for."""
    from ..mapping.builder import MapBuilderConfig
    from ..vision.matching import vision_config_for

    planar = (args.motion or ("planar" if args.world else "general")) == "planar"
    threads = getattr(args, "threads", None)
    if args.features is None and args.tile_scale is None and threads is None and not args.mask:
        return MapBuilderConfig(seed=args.seed, planar=planar)  # the camera's measured defaults
    vision = vision_config_for(camera, planar=planar)
    if args.features is not None:
        if args.features < 1:
            raise InputError(f"--features must be a positive count, got {args.features}")
        vision = replace(vision, features=replace(vision.features, max_features=args.features))
    vision = with_mask(with_tile_scale(vision, args.tile_scale, camera), args.mask)
    return MapBuilderConfig(seed=args.seed, vision=with_threads(vision, threads))


def check_map_path(
    path: Path, force: bool, flag: str = "--out", inputs: Sequence[Path] = ()
) -> str:
    """What is at ``path`` (``"absent"``, ``"free"`` or ``"map"``), checked before any work.

    Raises :class:`InputError` naming ``flag`` when a map cannot be written there: one
    of the command's ``inputs``, a file, a directory holding anything but a topo_nav
    map, an unwritable place, or a map without ``force``.
    """
    from ..files.atomic import check_not_input
    from ..mapping.store import target_kind

    check_not_input(path, f"{flag} {path}", inputs)
    try:
        kind = target_kind(path)
    except InputError as exc:
        raise InputError(f"{flag} {exc}") from None
    if kind == "map" and not force:
        raise InputError(f"{flag} {path} holds a map already; give --force to replace it")
    return kind


def run_build(args: argparse.Namespace) -> int:
    """Run ``map build``."""
    from ..mapping.builder import build_map
    from ..mapping.store import save_map
    from ..runlog import open_run_log

    if args.extend is not None:
        return run_extend(args, _source)
    if args.out is None:
        raise InputError("map build needs --out DIR (or --extend MAP)")
    if args.allow_disjoint:
        raise InputError("--allow-disjoint goes with --extend")
    check_map_path(args.out, args.force)  # before a bag's first pass over its images
    source, camera, described = _source(args)
    if camera is None:
        m = build_appearance(args, source, described)
    else:
        config = builder_config(args, camera)
        config = replace(config, localiser=holistic_localiser(config.localiser, args))
        run_config = {"source": described, "out": str(args.out), "builder": asdict(config)}
        from ..runlog import LogSetup

        setup = LogSetup(camera=camera)  # CameraInfo and /tf_static of the frames
        with open_run_log(args, "map build", run_config, args.seed, setup) as observer:
            with naming_camera(camera_origin(args, described)):
                m = build_map(
                    source, camera, config, observer, {"source": described},
                    show_progress=not args.json,
                )  # fmt: skip
    save_map(m, args.out, keyframes=args.keyframes, overwrite=args.force)
    return print_build(args, m, source)


def built(out: Path, m: Any) -> dict[str, Any]:
    """What a command that teaches a map reports of it: where, its nodes, edges, loop
    closures and the frames it saw."""
    return {
        "map": str(out),
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "frames": m.meta["frames"],
    }


def print_build(args: argparse.Namespace, m: Any, source: Any, **extra: Any) -> int:
    """Print what ``map build`` made (JSON or a line); exit status 0."""
    result = {**built(args.out, m), "skipped_without_pose": getattr(source, "skipped", 0), **extra}
    if args.json:
        print(dumps_json(result))
    else:
        skipped = result["skipped_without_pose"]
        print(
            f"map {result['map']}: {result['nodes']} nodes, {result['edges']} edges "
            f"({result['loop_closures']} loop closures) from {result['frames']} frames"
            + (f" ({skipped} frames outside the poses' span skipped)" if skipped else "")
        )
    return 0


def holistic_localiser(localiser: Any, args: argparse.Namespace) -> Any:
    """``localiser`` with the ``--holistic`` preset."""
    from ..mapping.holistic import PRESETS

    return replace(localiser, holistic=PRESETS[args.holistic])


def build_appearance(args: argparse.Namespace, source: Any, described: dict[str, Any]) -> Any:
    """The ``--camera none`` map: a featureless node per frame."""
    from ..mapping.appearance import THUMBNAIL_WIDTH, build_appearance_map
    from ..mapping.localise import LocaliserConfig
    from ..runlog import open_run_log

    for flag, value in (
        ("--motion", args.motion),
        ("--features", args.features),
        ("--tile-scale", args.tile_scale),
        ("--mask", args.mask),
    ):
        if value is not None:
            raise InputError(f"{flag} needs a camera; --camera none makes no features")
    localiser = holistic_localiser(LocaliserConfig(seed=args.seed), args)
    run_config = {
        "source": described,
        "out": str(args.out),
        "appearance": {"thumbnail_width": THUMBNAIL_WIDTH, "localiser": asdict(localiser)},
    }
    with open_run_log(args, "map build", run_config, args.seed) as observer:
        return build_appearance_map(
            source,
            THUMBNAIL_WIDTH,
            localiser,
            observer,
            {"source": described},
            show_progress=not args.json,
        )


# -- map build --extend ----------------------------------------------------------------


def add_extend_arguments(b: argparse.ArgumentParser) -> None:
    """``map build --extend MAP`` and ``--allow-disjoint``."""
    b.add_argument(
        "--extend",
        type=Path,
        metavar="MAP",
        help="add this teach run to the map MAP, joined by verified loop closures as map "
        "merge joins maps, in place (crash-safe) unless --out names another directory; the "
        "map's camera (default) and feature settings are used",
    )
    b.add_argument(
        "--allow-disjoint",
        action="store_true",
        help="with --extend: add the run even when no loop closure joins it to the map",
    )


def _run_label(m: Any, described: dict[str, Any]) -> str:
    """A label for a new teach run's nodes (``source_map``): its kind and source, with
    ``#k`` added when the map already holds a run of that label."""
    kind = described.get("kind", "run")
    what = described.get("world") or described.get("images") or described.get("bag") or ""
    base = f"{kind}:{what}" if what else str(kind)
    used = {d.get("source_map") for _, d in m.graph.nodes(data=True)}
    label, k = base, 1
    while label in used:
        k += 1
        label = f"{base}#{k}"
    return label


def run_extend(args: argparse.Namespace, source_of: Any) -> int:
    """Run ``map build --extend MAP``: teach the run into a map of its own, merge it into
    MAP (:func:`~topo_nav.mapping.merge.merge_maps`) and save over MAP (or to ``--out``)."""
    from dataclasses import asdict

    from ..mapping.builder import MapBuilderConfig, build_map
    from ..mapping.merge import MergeConfig, merge_maps
    from ..mapping.store import data_dir, load_map, save_map
    from ..runlog import LogSetup, open_run_log

    base = load_map(args.extend)
    out = args.out or args.extend
    in_place = out.resolve() == args.extend.resolve()
    if not in_place:
        check_map_path(out, args.force)
    for flag, value in (
        ("--features", args.features),
        ("--tile-scale", args.tile_scale),
        ("--motion", args.motion),
        ("--mask", args.mask),
    ):
        if value is not None:
            raise InputError(f"{flag} goes without --extend, which uses the map's own settings")
    if base.camera is None:
        raise InputError(f"--extend {args.extend}: an appearance-only map cannot be extended")
    source, camera, described = source_of(args, base.camera)
    if camera is None:
        raise InputError("--camera none makes an appearance-only run; --extend needs features")
    from ..vision.camera import camera_to_dict

    if camera_to_dict(camera) != camera_to_dict(base.camera):  # before the run is taught
        raise InputError(
            f"--extend {args.extend}: the run's camera ({camera_to_dict(camera)}) is not the "
            f"map's ({camera_to_dict(base.camera)}); maps of different cameras do not merge"
        )
    vision = with_threads(base.vision, args.threads)  # the run's cores, the map's settings
    config = MapBuilderConfig(seed=args.seed, vision=vision, localiser=base.localiser)
    label = _run_label(base, described)
    run_config = {"source": described, "extend": str(args.extend), "out": str(out)}
    run_config["builder"] = asdict(config)
    merge = MergeConfig(builder=config, allow_disjoint=args.allow_disjoint)
    with open_run_log(args, "map build", run_config, args.seed, LogSetup(camera=camera)) as obs:
        with naming_camera(camera_origin(args, described)):
            new = build_map(
                source, camera, config, obs, {"source": described}, show_progress=not args.json
            )
        result = merge_maps([base, new], [str(args.extend), label], merge, obs)
    keyframes = args.keyframes or (in_place and (data_dir(args.extend) / "keyframes").is_dir())
    save_map(result.map, out, keyframes=keyframes, overwrite=in_place or args.force)
    args.out = out
    extended = {
        "map": str(args.extend),
        "run": label,
        "new_nodes": len(new),
        "closures_to_map": sum(result.closures.values()),
    }
    print_build(args, result.map, source, extended=extended)
    if not args.json:
        print(
            f"extended: {len(new)} nodes from {label}, joined to {args.extend} by "
            f"{extended['closures_to_map']} loop closures"
        )
    return 0
