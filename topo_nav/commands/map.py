"""``topo-nav map build|info|export|record``: make a topological map, describe it, export
it to other tools, or teach one live from a robot."""

from __future__ import annotations

import argparse
import collections
import math
import statistics
import sys
from dataclasses import asdict, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._args import WORLDS, LibraryChoices, feature_count
from ._json import dumps_json

#: ``--camera none``: an appearance-only map (thumbnails, no features, no camera model).
NO_CAMERA = "none"
#: Most frames a ``--world`` teach run may render (route length over ``--step``).
MAX_FRAMES = 100_000
#: ``--holistic``: the presets of ``topo_nav.mapping.holistic.PRESETS``.
HOLISTIC = LibraryChoices("topo_nav.mapping.holistic:PRESETS", sort=False)
#: ``map export --format``: :mod:`topo_nav.mapping.export` and, for rrd,
#: :mod:`topo_nav.runlog.map_rrd`.
EXPORT_FORMATS = ("graphml", "tmap2", "nav2", "geojson", "rrd")
#: ``map export --ros-distro``: the ROS 2 releases (tmap2 edges ``NavigateToPose``) and
#: ROS 1's last (``noetic``: ``move_base`` edges).
EXPORT_DISTROS = {"jazzy": 2, "rolling": 2, "humble": 2, "noetic": 1}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``map build``, ``map info``, ``map export`` and ``map record``."""
    from ..runlog import add_log_arguments
    from ._map_edit import add_extend_arguments

    parser = subparsers.add_parser("map", help="build, record, describe or export a map")
    sub = parser.add_subparsers(dest="map_command", required=True, metavar="ACTION")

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
        help="calibration file or name (equirect[:WxH], fisheye150[:WxH]), or 'none' for "
        "an appearance-only map (a node per image, thumbnails only: sequence localisation "
        "works, homing does not); required with --images, with --bag unless the bag has a "
        "CameraInfo topic, default equirect:512x256 with --world",
    )
    b.add_argument(
        "--holistic",
        choices=HOLISTIC,
        default="plain",
        metavar="PRESET",
        help="holistic descriptor of sequence localisation, stored in the map: plain (the "
        "whole view), skyline (no lower half: a forward camera across seasons), nordland "
        "(also no Nordland logo); default plain",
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
    b.add_argument(
        "--features", type=feature_count, default=None, metavar="N", help="features per image"
    )
    b.add_argument("--keyframes", action="store_true", help="also write keyframes/<id>.jpg")
    b.add_argument("--seed", type=int, default=0, help="seed of image noise and RANSAC")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_arguments(b)
    b.set_defaults(func=run_build)

    i = sub.add_parser("info", help="nodes, edges, loop closures, camera and size of a map")
    i.add_argument("map", type=Path, metavar="MAP", help="map directory")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=run_info)

    register_export(sub)
    from ._map_edit import register_edits
    from ._map_record import register_record

    register_record(sub)
    register_edits(sub)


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
        camera = default if not args.camera else None
        if args.camera and args.camera != NO_CAMERA:
            camera = load_camera(args.camera)
        source = ImageFolderSource(args.images, args.poses)
        return source, camera, {"kind": "images", "images": str(args.images)}
    return _bag_source(args, default)


def _bag_source(args: argparse.Namespace, default: Any = None) -> tuple[Any, Any, dict[str, Any]]:
    """The source, camera and description of ``--bag``."""
    from ..io.bags import BagSource, bag_camera, parse_tf_frames, pick_camera_info_topic
    from ..io.calibration import load_camera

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
        camera = None if args.camera == NO_CAMERA else load_camera(args.camera)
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
    if args.features is None:  # the camera's measured defaults
        return MapBuilderConfig(seed=args.seed, planar=planar)
    if args.features < 1:
        raise InputError(f"--features must be a positive count, got {args.features}")
    vision = vision_config_for(camera, planar=planar)
    vision = replace(vision, features=replace(vision.features, max_features=args.features))
    return MapBuilderConfig(seed=args.seed, vision=vision)


def check_map_path(path: Path, force: bool, flag: str = "--out") -> str:
    """What is at ``path`` (``"absent"``, ``"free"`` or ``"map"``), checked before any work.

    Raises :class:`InputError` naming ``flag`` when a map cannot be written there: a
    file, a directory holding anything but a topo_nav map, an unwritable place, or a
    map without ``force``.
    """
    from ..mapping._mapdir import target_kind

    try:
        kind = target_kind(path)
    except InputError as exc:
        raise InputError(f"{flag} {exc}") from None
    if kind == "map" and not force:
        raise InputError(f"{flag} {path} holds a map already; give --force to replace it")
    return kind


def run_build(args: argparse.Namespace) -> int:
    """Run ``map build``."""
    from ..mapping._format import save_map
    from ..mapping.builder import build_map
    from ..runlog import open_run_log

    if args.extend is not None:
        from ._map_edit import run_extend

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
            m = build_map(
                source, camera, config, observer, {"source": described}, show_progress=not args.json
            )
    save_map(m, args.out, keyframes=args.keyframes, overwrite=args.force)
    return print_build(args, m, source)


def print_build(args: argparse.Namespace, m: Any, source: Any, **extra: Any) -> int:
    """Print what ``map build`` made (JSON or a line); exit status 0."""
    result = {
        "map": str(args.out),
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "frames": m.meta["frames"],
        "skipped_without_pose": getattr(source, "skipped", 0),
        **extra,
    }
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

    for flag, value in (("--motion", args.motion), ("--features", args.features)):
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


def node_sources(m: Any) -> dict[str, Any]:
    """Node -> where it came from: the image file name, the message stamp (seconds) for
    a map from a bag, or ``WORLD#INDEX`` for a rendered teach run. ``meta`` is free
    metadata: a ``source`` that is not an object says nothing of the kind."""
    source = m.meta.get("source")
    from_bag = isinstance(source, dict) and source.get("kind") in ("bag", "mcap")
    out: dict[str, Any] = {}
    for n in m.nodes:
        image, stamp = m.origin(n)
        out[n] = stamp if from_bag or not image else image
    return out


def map_info(path: Path) -> dict[str, Any]:
    """The ``map info --json`` object of the map directory ``path``."""
    from ..mapping._format import bytes_on_disk, load_map
    from ..vision.camera import camera_to_dict

    m = load_map(path)
    feats = [len(m.snapshot(n)) for n in m.nodes]
    experiences = m.experience_counts()
    return {
        "map": str(path),
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "camera": {} if m.camera is None else camera_to_dict(m.camera),
        "bytes": bytes_on_disk(path),
        "features_per_node": {
            "median": statistics.median(feats) if feats else 0,
            "min": min(feats, default=0),
            "max": max(feats, default=0),
        },
        "edge_list": [[a, b] for a, b in m.edges()],
        "node_poses": {n: [float(v) for v in p] for n, p in m.node_poses().items()},
        "node_sources": node_sources(m),
        "experiences": experiences,
        "place_names": {n: name for name, n in m.named_nodes().items()},
        "node_maps": {n: v for n, v in m.graph.nodes(data="source_map") if v},
        "blocked_edges": [[a, b] for a, b in m.blocked_edges()],
    }


def _experience_line(counts: dict[str, int]) -> str:
    """How many snapshots the nodes hold: ``1 per node`` or a histogram."""
    if not counts or set(counts.values()) == {1}:
        return "1 per node (taught only)"
    hist = collections.Counter(counts.values())
    parts = [f"{hist[k]} node(s) with {k}" for k in sorted(hist)]
    return f"{sum(counts.values())} snapshots: " + ", ".join(parts)


def run_info(args: argparse.Namespace) -> int:
    """Run ``map info``."""
    from ._map_edit import label_lines

    info = map_info(args.map)
    if args.json:
        print(dumps_json(info))
        return 0
    cam = info["camera"]
    f = info["features_per_node"]
    lines = [
        f"map          {info['map']}",
        f"nodes        {info['nodes']}",
        f"edges        {info['edges']} ({info['loop_closures']} loop closures)",
        f"features     median {f['median']:g} per node (min {f['min']}, max {f['max']})",
        f"camera       {cam['model']} {cam['width']} x {cam['height']}"
        if cam
        else "camera       none (appearance only: sequence localisation, no homing)",
        f"ground truth {len(info['node_poses'])} of {info['nodes']} nodes have a pose",
        f"experiences  {_experience_line(info['experiences'])}",
        *label_lines(info),
        f"size         {info['bytes'] / 1e6:.2f} MB",
    ]
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


# -- map export ---------------------------------------------------------------------


def register_export(sub: argparse._SubParsersAction) -> None:
    """Add ``map export``."""
    e = sub.add_parser(
        "export",
        help="write a map as GraphML, LCAS tmap2 YAML, a Nav2 route graph or a rerun .rrd",
        description="Export a map's graph and node poses for other tools: graphml (networkx, "
        "Gephi), tmap2 (LCAS topological_navigation, ROS 2 NavigateToPose edges; ROS 1 "
        "move_base with --ros-distro noetic), nav2 (the GeoJSON route graph the Nav2 Route "
        "Server loads; geojson is the same file) or rrd (rerun: graph, nodes, edges and "
        "keyframe thumbnails).",
    )
    e.add_argument("map", type=Path, metavar="MAP", help="map directory")
    e.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="%(choices)s")
    e.add_argument(
        "--out", type=Path, metavar="FILE", help="file to write (default MAP.<format> beside MAP)"
    )
    e.add_argument("--name", default=None, help="tmap2 map and pointset name (the map's name)")
    e.add_argument("--force", action="store_true", help="replace an earlier export at --out")
    e.add_argument("--frame", default="map", help="the map's TF frame (map)")
    e.add_argument(
        "--ros-distro",
        choices=tuple(EXPORT_DISTROS),
        default="jazzy",
        help="whose tmap2 edges: a ROS 2 release's NavigateToPose (jazzy) or noetic's move_base",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=run_export)


def export_bytes(
    m: Any, fmt: str, name: str, frame: str = "map", ros_distro: str = "jazzy"
) -> bytes:
    """The file ``map export --format fmt`` writes for the map ``m``."""
    from ..mapping import export

    if fmt == "rrd":
        from ..runlog.map_rrd import map_rrd_bytes

        return map_rrd_bytes(m, name)
    if fmt == "graphml":
        return export.to_graphml(m).encode()
    if fmt == "tmap2":
        return export.to_tmap2(m, name, frame, ros=EXPORT_DISTROS[ros_distro]).encode()
    if fmt in ("nav2", "geojson"):
        return export.to_nav2(m, frame, name).encode()
    raise InputError(f"--format must be one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")


def export_kind(fmt: str) -> Any:
    """The :class:`~topo_nav.files.atomic.OutputKind` of ``map export --format fmt``: what
    ``--force`` may replace (an earlier export of that format, told by its first bytes)."""
    from ..files.atomic import OutputKind

    tests = {
        "rrd": lambda h: h.startswith(b"RRF"),
        "graphml": lambda h: b"<graphml" in h[:4096],
        "tmap2": lambda h: h.startswith(b"meta:") and b"\nnodes:" in h and b"\nmetric_map:" in h,
        "geojson": lambda h: h.lstrip().startswith(b"{") and b'"FeatureCollection"' in h[:4096],
    }
    tests["nav2"] = tests["geojson"]
    sniff = tests.get(fmt, lambda h: False)
    return OutputKind(f"{fmt} export", sniff)


def write_atomic(path: Path, data: bytes, flag: str = "--out") -> None:
    """Write ``data`` to ``path`` through a temporary file beside it and one rename."""
    from ..files.atomic import atomic_file

    if path.is_dir():
        raise InputError(f"{flag} {path} is a directory; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(path, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise InputError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None


def run_export(args: argparse.Namespace) -> int:
    """Run ``map export``."""
    import re

    from ..files.atomic import check_output
    from ..mapping._format import load_map

    m = load_map(args.map)
    name = args.name or re.sub(r"\W+", "_", args.map.resolve().name).strip("_") or "topo_nav"
    out = args.out or args.map.resolve().with_name(f"{args.map.resolve().name}.{args.format}")
    check_output(out, "--out", export_kind(args.format), force=args.force, inputs=[args.map])
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_/]*", args.frame):
        raise InputError(f"--frame must be a TF frame name, got {args.frame!r}")
    data = export_bytes(m, args.format, name, args.frame, args.ros_distro)
    write_atomic(out, data)
    result = {
        "map": str(args.map),
        "format": args.format,
        "out": str(out),
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "bytes": len(data),
    }
    if args.json:
        print(dumps_json(result))
    else:
        print(
            f"map {result['map']}: {result['nodes']} nodes, {result['edges']} edges -> "
            f"{result['out']} ({args.format}, {len(data) / 1e3:.1f} kB)"
        )
    return 0
