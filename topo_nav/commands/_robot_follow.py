"""``topo-nav follow --robot zenoh[:ENDPOINT]``: follow a route with a ROS 2 robot.

The same :class:`~topo_nav.navigation.follow.RouteFollower` as in simulation, driving a
:class:`~topo_nav.io.zenoh_robot.ZenohRobot`. :func:`add_robot_arguments` adds the
flags to a parser, :func:`run_on_robot` runs a parsed command line, and
:func:`follow_on_robot` is the library call (it returns the simulated follow's
:class:`~topo_nav.navigation.scoring.FollowRun`, so ``--json`` has the same fields;
the ground-truth fields are filled only with ``--ground-truth-topic``, a pose the
robot publishes as ``topo-nav sim serve`` publishes ``/ground_truth/pose``: without it
they are null, and ``collisions`` is null on any robot, which counts its own).
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from ..records import Observer, ignore
from ..ros2.topics import TOPIC_CMD_VEL, TOPIC_IMAGE, TOPIC_POSE
from ..ros2.zenoh_keys import DEFAULT_DISTRO, DISTROS, ROUTER_ENDPOINT
from ._args import follow_config

if TYPE_CHECKING:  # the follower and vision (OpenCV) load only when a robot is driven
    pass

DEFAULT_ENDPOINT = ROUTER_ENDPOINT
#: The topics a robot and ``sim serve`` meet on, unless flags say otherwise.
IMAGE_TOPIC, CMD_TOPIC, GROUND_TRUTH_TOPIC = TOPIC_IMAGE, TOPIC_CMD_VEL, TOPIC_POSE


def parse_robot(text: str) -> str:
    """``zenoh`` or ``zenoh:ENDPOINT`` -> the endpoint; ``InputError`` otherwise."""
    from ..io.rmw_zenoh import parse_endpoint

    kind, _, endpoint = text.partition(":")
    if kind != "zenoh":
        raise InputError(f"--robot must be zenoh or zenoh:ENDPOINT, got {text!r}")
    return parse_endpoint(endpoint) if endpoint else DEFAULT_ENDPOINT


def add_robot_arguments(p: argparse.ArgumentParser) -> None:
    """The ``--robot`` flags of ``follow``."""
    g = p.add_argument_group("a real robot (ROS 2 over rmw_zenoh)")
    g.add_argument(
        "--robot",
        metavar="zenoh[:ENDPOINT]",
        help=f"drive a ROS 2 robot through Zenoh (default endpoint {DEFAULT_ENDPOINT})",
    )
    add_topic_arguments(
        g, ground_truth=None, truth_help=f"for the report (sim serve: {GROUND_TRUTH_TOPIC})"
    )
    g.add_argument("--camera-info-topic", default=None, metavar="TOPIC")
    g.add_argument("--odom-topic", default=None, metavar="TOPIC", help="nav_msgs/Odometry")
    g.add_argument("--holonomic", action="store_true", help="the base moves sideways too")
    g.add_argument("--max-linear", type=float, default=0.5, metavar="M/S")
    g.add_argument("--max-angular", type=float, default=1.5, metavar="RAD/S")
    g.add_argument("--max-linear-accel", type=float, default=1.0, metavar="M/S2")
    g.add_argument("--max-angular-accel", type=float, default=3.0, metavar="RAD/S2")
    g.add_argument(
        "--reverse-within",
        type=float,
        default=0.25,
        metavar="M",
        help="a differential drive backs up to a step behind it up to this long instead "
        "of turning round (0.25; 0: never backward)",
    )


def add_topic_arguments(
    p: Any, ground_truth: str | None = GROUND_TRUTH_TOPIC, truth_help: str = ""
) -> None:
    """The flags a robot and ``sim serve`` share: image, command and ground-truth
    topics and the ROS domain (:func:`topic_settings` reads them)."""
    p.add_argument("--image-topic", default=IMAGE_TOPIC, metavar="TOPIC", help="camera images")
    p.add_argument("--cmd-topic", default=CMD_TOPIC, metavar="TOPIC", help="geometry_msgs/Twist")
    p.add_argument(
        "--ground-truth-topic",
        default=ground_truth,
        metavar="TOPIC",
        help=f"geometry_msgs/PoseStamped ground truth {truth_help}".rstrip(),
    )
    add_ros_arguments(p)


def add_ros_arguments(p: Any) -> None:
    """``--domain-id`` and ``--ros-distro``: which ROS 2 graph, and its release's keys."""
    p.add_argument("--domain-id", type=int, default=0, help="ROS_DOMAIN_ID (0)")
    p.add_argument(
        "--ros-distro",
        choices=tuple(DISTROS),
        default=DEFAULT_DISTRO,
        help=f"the robot's ROS 2 release, whose rmw_zenoh keys we use ({DEFAULT_DISTRO}; "
        "humble: keys without type hashes)",
    )


def topic_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The :func:`add_topic_arguments` flags as keyword arguments of
    :class:`~topo_nav.io.zenoh_messages.ZenohRobotConfig` and
    :class:`~topo_nav.sim.serve.ServeConfig` (both have these fields)."""
    return {
        "domain_id": args.domain_id,
        "ros_distro": args.ros_distro,
        "image_topic": args.image_topic,
        "cmd_topic": args.cmd_topic,
        "ground_truth_topic": args.ground_truth_topic,
    }


def robot_config(args: argparse.Namespace) -> Any:
    """The :class:`~topo_nav.io.zenoh_messages.ZenohRobotConfig` the flags describe."""
    from ..io.zenoh_messages import DriveLimits, ZenohRobotConfig

    limits = DriveLimits(
        args.max_linear, args.max_angular, args.max_linear_accel, args.max_angular_accel
    )
    return ZenohRobotConfig(
        connect=(parse_robot(args.robot),),
        **topic_settings(args),
        camera_info_topic=args.camera_info_topic,
        odom_topic=args.odom_topic,
        holonomic=args.holonomic,
        reverse_within_m=args.reverse_within,
        limits=limits,
    )


def run_on_robot(args: argparse.Namespace, observer: Observer = ignore) -> dict[str, Any]:
    """Follow ``args.goal`` over ``args.map`` with the robot ``--robot`` names; the
    ``--json`` object of ``follow`` plus ``robot`` (transport figures)."""
    from ..io.zenoh_robot import ZenohRobot
    from ..mapping.store import load_map
    from ..navigation.scoring import follow_on_robot
    from ..signals import terminate_as_interrupt

    m = load_map(args.map)
    cfg = robot_config(args)
    size = (int(m.camera.width), int(m.camera.height)) if hasattr(m.camera, "width") else None
    t0 = time.monotonic()
    with terminate_as_interrupt(), ZenohRobot(cfg, expect_size=size) as robot:
        outcome = follow_on_robot(
            m,
            robot,
            args.goal,
            start=getattr(args, "start", None),
            seed=args.seed,
            config=follow_config(
                args.direction, m.camera, True, args.on_no_direction, args.threads
            ),
            observer=observer,
        )
        stats = robot.stats()
    out = outcome.to_json()
    out["robot"] = {"endpoint": cfg.connect[0], **stats, "seconds": round(time.monotonic() - t0, 2)}
    return out
