"""``topo-nav sim serve``: a simulated robot on the ROS 2 Zenoh transport.

:func:`register_serve` adds it to ``sim``'s actions (``commands/sim.py`` calls it, as
``map`` adds its actions). The robot then answers ``topo-nav follow --robot zenoh``
as a real one would: images out, Twist in, ground truth on its own topic.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..errors import InputError
from ..ros2.zenoh_keys import ROUTER_ENDPOINT
from ._args import WORLDS, seed_arg
from ._robot_follow import add_topic_arguments, topic_settings

DEFAULT_LISTEN = ROUTER_ENDPOINT
OWN_PORT = "tcp/127.0.0.1:0"  # behind a router: listen where the system says


def register_serve(sub: argparse._SubParsersAction) -> None:
    """Add ``serve`` to the ``sim`` command's actions ``sub``."""
    s = sub.add_parser(
        "serve",
        help="serve a simulated robot over ROS 2's Zenoh transport (rmw_zenoh)",
        description=(
            "Put a simulated ground robot in a world and present it on Zenoh with the key "
            "expressions of rmw_zenoh: JPEG CompressedImage frames out, geometry_msgs/Twist "
            "in, ground truth as PoseStamped. Drive it with topo-nav follow --robot zenoh."
        ),
    )
    s.add_argument(
        "--world",
        required=True,
        choices=WORLDS,
        metavar="WORLD",
        help="simulated world: %(choices)s",
    )
    s.add_argument(
        "--listen",
        default=None,
        metavar="ENDPOINT",
        help=f"where followers connect ({DEFAULT_LISTEN}; with --connect a port of its own)",
    )
    s.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="a Zenoh router to join (rmw_zenohd, e.g. tcp/127.0.0.1:7447), as ROS 2 nodes do",
    )
    s.add_argument("--map", type=Path, default=None, metavar="MAP", help="take the map's camera")
    start = s.add_mutually_exclusive_group()
    start.add_argument(
        "--start", metavar="NODE", help="start at this map node's taught pose (id or place name)"
    )
    start.add_argument(
        "--at", "--start-pose", dest="start_pose", metavar="X,Y[,Z],YAW", help="start pose (m, rad)"
    )
    s.add_argument("--image-size", default="512x256", metavar="WxH", help="without --map")
    s.add_argument("--rate", type=float, default=10.0, metavar="HZ", help="frames per second")
    s.add_argument("--holonomic", action="store_true", help="a holonomic base (default unicycle)")
    add_topic_arguments(s, truth_help="(evaluation only)")
    s.add_argument(
        "--duration",
        type=float,
        default=0.0,
        metavar="S",
        help="stop after S s (0, the default: until Ctrl-C or SIGTERM)",
    )
    s.add_argument("--seed", type=seed_arg, default=0, help="seed of the image and odometry noise")
    s.add_argument("--json", action="store_true", help="print one JSON object at the end")
    s.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        w = h = 0
    if w < 16 or h < 8:
        raise InputError(f"--image-size must be WxH (at least 16x8), got {text!r}")
    return w, h


#: Fastest frame rate ``sim serve`` takes (a frame is a render; more is a typo).
MAX_RATE_HZ = 1000.0


def run(args: argparse.Namespace) -> int:
    """Run ``topo-nav sim serve`` until Ctrl-C, SIGTERM or ``--duration``."""
    import numpy as np

    from ..io.rmw_zenoh import parse_endpoint
    from ..mapping.store import load_map
    from ..signals import raise_caught, stop_on_signals
    from ..sim.floorplan import make_world
    from ..sim.kinematics import KinematicsConfig
    from ..sim.robot import SimRobot, SimRobotConfig
    from ..sim.serve import ServeConfig, SimServer
    from ..sim.source import CAMERA_HEIGHT_M
    from ..vision.camera import Equirectangular
    from ._args import parse_pose

    if not (math.isfinite(args.duration) and args.duration >= 0):
        raise InputError(
            f"--duration must be a finite number of seconds >= 0 (0: until Ctrl-C), "
            f"got {args.duration}"
        )
    if not (math.isfinite(args.rate) and 0 < args.rate <= MAX_RATE_HZ):
        raise InputError(f"--rate must be above 0 and at most {MAX_RATE_HZ:g} Hz, got {args.rate}")
    world = make_world(args.world)
    m = load_map(args.map) if args.map is not None else None
    camera = m.camera if m is not None else Equirectangular(*_size(args.image_size))
    height = CAMERA_HEIGHT_M
    if m is not None and m.node_poses():
        height = float(np.median([p[2] for p in m.node_poses().values()]))
    if args.start is not None:
        if m is None:
            raise InputError(f"--start {args.start!r} needs a --map with that node and its pose")
        start = m.resolve_node(args.start, "--start node")
        if m.pose(start) is None:
            raise InputError(f"--start {args.start!r} needs a --map with that node and its pose")
        pose = tuple(m.pose(start))
    elif args.start_pose:
        pose = parse_pose(args.start_pose, "--at", z=height)
    else:
        x, y, yaw = (
            world.teach_route[0][:3]
            if len(world.teach_route[0]) >= 3
            else (*world.teach_route[0][:2], 0.0)
        )
        pose = (x, y, height, yaw)
    if not all(math.isfinite(v) for v in pose):
        raise InputError(f"start pose must be finite, got {pose}")
    kind = "holonomic" if args.holonomic else "unicycle"
    # A base executing twists backs up when told to (linear.x < 0).
    kin = KinematicsConfig(kind, reverse_within_m=math.inf)
    rcfg = SimRobotConfig(kinematics=kin, dt=1.0 / args.rate)
    robot = SimRobot(world, camera, pose, rcfg, np.random.default_rng(args.seed))
    listen = args.listen or (OWN_PORT if args.connect else DEFAULT_LISTEN)
    cfg = ServeConfig(
        listen=parse_endpoint(listen),
        connect=tuple(parse_endpoint(e) for e in args.connect),
        rate_hz=args.rate,
        **topic_settings(args),
        duration=args.duration,
    )
    where = " via ".join([listen, *cfg.connect]) if cfg.connect else listen
    with SimServer(robot, cfg) as server, stop_on_signals(server.request_stop) as caught:
        print(
            f"topo-nav sim serve: world {args.world} on {where} "
            f"({camera.width}x{camera.height}, {args.rate:g} Hz); Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )
        summary = server.run()  # a signal ends it after the tick under way
        server.close()
        _print_summary(summary, args.json)
    raise_caught(caught)  # the summary is out; the CLI exits 130 (SIGINT) or 143 (SIGTERM)
    return 0


def _print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary), flush=True)
    else:
        print(
            f"served {summary['frames']} frames ({summary['rate_hz']} Hz), "
            f"{summary['twists']} Twists received",
            flush=True,
        )
