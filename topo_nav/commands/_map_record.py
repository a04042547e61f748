"""``topo-nav map record``: teach a map live from a ROS 2 robot's camera while someone
drives it, with the keyframes, loop closures and index ``map build`` makes."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._json import dumps_json
from ._map_build import (
    HOLISTIC,
    NO_CAMERA,
    add_teach_arguments,
    build_appearance,
    builder_config,
    built,
    check_map_path,
    holistic_localiser,
)


def register_record(sub: argparse._SubParsersAction) -> None:
    """Add ``map record``."""
    from ._robot_follow import IMAGE_TOPIC, add_ros_arguments

    r = sub.add_parser(
        "record",
        help="teach a map live from a ROS 2 robot's camera (over rmw_zenoh) while it is driven",
        description="Listen to a robot's camera (and pose) over Zenoh while someone drives "
        "it, choose keyframes exactly as map build does, and save the map when Ctrl-C, "
        "SIGTERM or --duration ends the recording. Nothing is published to the robot.",
    )
    r.add_argument("--robot", required=True, metavar="zenoh[:ENDPOINT]", help="the robot")
    r.add_argument("--image-topic", default=IMAGE_TOPIC, metavar="TOPIC", help="camera images")
    r.add_argument(
        "--pose-topic",
        default=None,
        metavar="TOPIC",
        help="geometry_msgs/PoseStamped or nav_msgs/Odometry: node poses and edge lengths",
    )
    add_ros_arguments(r)
    r.add_argument(
        "--camera",
        required=True,
        metavar="CALIB",
        help="calibration file or name (equirect[:WxH], fisheye150[:WxH]; without a size "
        "512x256: frames of another size are skipped), or 'none'",
    )
    r.add_argument("--out", required=True, type=Path, metavar="DIR", help="map directory to write")
    r.add_argument("--force", action="store_true", help="replace the map at --out if there is one")
    r.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s")
    r.add_argument(
        "--stall",
        type=float,
        default=10.0,
        metavar="S",
        help="stop when no image came for S s (10; 0: wait for ever)",
    )
    r.add_argument(
        "--motion",
        choices=("planar", "general"),
        default="planar",
        help="outlier model: planar (a ground robot, default) or general 3-D motion",
    )
    r.add_argument("--holistic", choices=HOLISTIC, default="plain", metavar="PRESET")
    add_teach_arguments(r, seed_help="seed of RANSAC")
    r.set_defaults(func=run_record, world=None)


class LiveSource:
    """A robot's frames as the map builder's source: they end when the recording does.

    Its length is the number of frames taken so far (a live stream has no total). Frames
    that cannot be decoded or are not ``size`` ``(width, height)`` are skipped and
    counted by the camera (``camera.skipped``), so one bad frame never ends a recording.
    """

    def __init__(
        self,
        camera: Any,
        stop: Any,
        duration: float,
        stall: float,
        size: tuple[int, int] | None = None,
    ) -> None:
        self.camera, self.stop, self.duration, self.stall = camera, stop, duration, stall
        self.size = size
        self.taken = 0

    def __iter__(self) -> Any:
        for frame in self.camera.frames(self.stop, self.duration, self.stall, self.size):
            self.taken += 1
            yield frame

    def __len__(self) -> int:
        return self.taken


def _record_warnings(args: argparse.Namespace, cam: Any) -> list[str]:
    """What a user should know of a recording that was saved: it ended because the
    images stopped, or its pose topic gave nothing."""
    out = []
    if cam.ended == "stall":
        out.append(
            f"no image came on {args.image_topic} for {args.stall:g} s (--stall): "
            "the recording stopped there"
        )
    if args.pose_topic and cam.poses_received == 0:
        out.append(f"no pose came on {args.pose_topic}: the map's nodes have none")
    return out


def _nothing_came(topic: str, endpoint: str, skipped: Any) -> str:
    """Why a recording has nothing to save: no image came, or none could be used (a
    camera named without a size, ``equirect``, is its default 512 x 256 here: a live
    stream's first frame is no safer a size than any other)."""
    if skipped.count:
        return (
            f"none of the {skipped.count} images on {topic} from {endpoint} could be used "
            f"({skipped.first}); nothing to save"
        )
    return f"no image came on {topic} from {endpoint}; nothing to save (is the robot publishing?)"


def _build(args: argparse.Namespace, source: Any, camera: Any, described: dict) -> Any:
    """The map of the recording: of appearance alone without a camera, else of features
    (with its run log)."""
    from ..mapping.builder import build_map
    from ..runlog import open_run_log

    if camera is None:
        return build_appearance(args, source, described)
    config = builder_config(args, camera)
    config = replace(config, localiser=holistic_localiser(config.localiser, args))
    run_config = {"source": described, "out": str(args.out), "builder": asdict(config)}
    with open_run_log(args, "map record", run_config, args.seed) as observer:
        return build_map(source, camera, config, observer, {"source": described})


def run_record(args: argparse.Namespace) -> int:
    """Run ``map record``."""
    import threading

    from ..io.calibration import load_camera
    from ..io.zenoh_camera import ZenohCamera
    from ..mapping.store import save_map
    from ..ros2.zenoh_keys import check_topic
    from ..signals import raise_caught, stop_on_signals
    from ._robot_follow import parse_robot

    endpoint = parse_robot(args.robot)
    for flag, value in (("--duration", args.duration), ("--stall", args.stall)):
        if not (math.isfinite(value) and value >= 0):
            raise InputError(f"{flag} must be a finite number of seconds >= 0, got {value}")
    check_topic(args.image_topic)
    if args.pose_topic:
        check_topic(args.pose_topic)
    camera = None if args.camera == NO_CAMERA else load_camera(args.camera)
    check_map_path(args.out, args.force)
    described = {
        "kind": "zenoh",
        "endpoint": endpoint,
        "topic": args.image_topic,
        "pose_topic": args.pose_topic,
    }
    stop = threading.Event()
    topics = (args.image_topic, args.pose_topic, args.domain_id)
    # A signal ends the recording and the map is saved; another one meanwhile waits.
    with stop_on_signals(stop.set) as caught:
        with ZenohCamera((endpoint,), *topics, ros_distro=args.ros_distro) as cam:
            size = None if camera is None else (camera.width, camera.height)
            source = LiveSource(cam, stop, args.duration, args.stall or math.inf, size)
            if not args.json:
                print(
                    f"topo-nav map record: listening to {args.image_topic} at {endpoint}; "
                    "Ctrl-C stops and saves",
                    file=sys.stderr,
                    flush=True,
                )
            try:
                m = _build(args, source, camera, described)
            except ValueError:
                if source.taken == 0:
                    raise_caught(caught)  # stopped before a frame: nothing to save
                    raise InputError(
                        _nothing_came(args.image_topic, endpoint, cam.skipped)
                    ) from None
                raise
        save_map(m, args.out, keyframes=args.keyframes, overwrite=args.force)
        result = {
            **built(args.out, m),
            "received": cam.received,
            "skipped": cam.skipped.count,
            "poses_received": cam.poses_received if args.pose_topic else None,
            "ended": cam.ended,
            "node_poses": {n: [float(v) for v in p] for n, p in m.node_poses().items()},
        }
        for warning in _record_warnings(args, cam):
            print(f"topo-nav: warning: {warning}", file=sys.stderr)
        if args.json:
            print(dumps_json(result))
        else:
            print(
                f"map {result['map']}: {result['nodes']} nodes, {result['edges']} edges "
                f"({result['loop_closures']} loop closures) from {result['frames']} of "
                f"{result['received']} frames received ({result['skipped']} skipped)"
            )
    raise_caught(caught)  # saved and said; the CLI exits 130 (SIGINT) or 143 (SIGTERM)
    return 0
