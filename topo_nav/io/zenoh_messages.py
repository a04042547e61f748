"""What the live robot says and hears, pure functions and settings: its settings
(:class:`ZenohRobotConfig`, :class:`DriveLimits`), a controller step to a Twist and the
limits and ramps on it, and a received image or pose message to an
:class:`~topo_nav.navigation.robot.Observation` or a pose (:class:`BadFrame` where a
frame cannot be used). :class:`~topo_nav.io.zenoh_robot.ZenohRobot` runs them on a
session."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.rotations import rotation_from_quaternion_xyzw
from ..errors import InputError
from ..navigation.robot import Observation, RobotSilent, drive_heading
from ..records import PoseXYZYaw
from ..ros2 import cdr
from ..ros2.images import image_from_ros
from ..ros2.messages import stamp_seconds
from ..ros2.topics import TOPIC_CMD_VEL, TOPIC_IMAGE
from ..ros2.zenoh_keys import DEFAULT_DISTRO, ROUTER_ENDPOINT, check_distro
from ._tf_chain import heading

COMPRESSED = "sensor_msgs/msg/CompressedImage"
RAW = "sensor_msgs/msg/Image"
TWIST = "geometry_msgs/msg/Twist"


class RobotTimeout(RobotSilent):
    """The robot sent no image for longer than the configured wait."""


@dataclass(frozen=True)
class DriveLimits:
    """Speed and acceleration limits of the base (m/s, rad/s, m/s^2, rad/s^2)."""

    max_linear: float = 0.5
    max_angular: float = 1.5
    max_linear_accel: float = 1.0
    max_angular_accel: float = 3.0

    def __post_init__(self) -> None:
        for name in ("max_linear", "max_angular", "max_linear_accel", "max_angular_accel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name.replace('_', '-')} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class ZenohRobotConfig:
    """Settings of :class:`ZenohRobot`.

    Attributes
    ----------
    connect
        Zenoh endpoints to connect to (the robot's router or peer).
    mode
        ``"peer"`` (as ``rmw_zenoh`` sessions are) or ``"client"``.
    domain_id
        ``ROS_DOMAIN_ID``.
    image_topic, cmd_topic
        Camera topic (compressed or raw images, whichever arrives) and velocity topic.
    camera_info_topic, odom_topic, ground_truth_topic
        Optional ``CameraInfo`` (its size is checked), ``nav_msgs/Odometry`` (else
        odometry integrates the commands) and ``PoseStamped`` ground truth (simulation).
    holonomic
        Command ``linear.y`` too; otherwise a differential drive (``linear.x``,
        ``angular.z``).
    max_turn_rad
        A differential drive turns at most this far toward a step per cycle.
    reverse_within_m
        A differential drive backs up to a step behind it no longer than this (metres)
        instead of turning round to it: homing overshoots a node by a few centimetres
        when commands arrive late, and turning in place by half a turn to come back
        takes a leg's whole no-progress allowance. 0 never reverses.
    period
        Seconds between commands assumed at first; then the measured interval.
    delay_cycles
        A frame shows a command's effect about one cycle late, and a full step per
        cycle through a one-cycle delay oscillates (a delayed integrator at unit
        gain); each step is spread over ``(1 + delay_cycles)`` intervals (clamped to
        ``[0.05, cycle_budget]`` s), which halves the loop gain at the default.
    image_timeout, cycle_budget
        The watchdog's limits (seconds), see the module text.
    wait_timeout
        ``observe`` raises :class:`RobotTimeout` after this long without a new frame.
    rate_hz
        Twist publishing rate.
    ros_distro
        The robot's ROS 2 release (:data:`topo_nav.ros2.zenoh_keys.DISTROS`): Humble's
        ``rmw_zenoh`` keys carry ``TypeHashNotSupported`` where later ones carry the
        RIHS01 type hash; a real rmw_zenoh subscriber matches its release's keys only
        (ours match any hash).
    """

    connect: tuple[str, ...] = (ROUTER_ENDPOINT,)
    mode: str = "peer"
    domain_id: int = 0
    image_topic: str = TOPIC_IMAGE
    cmd_topic: str = TOPIC_CMD_VEL
    camera_info_topic: str | None = None
    odom_topic: str | None = None
    ground_truth_topic: str | None = None
    holonomic: bool = False
    max_turn_rad: float = math.pi / 4
    reverse_within_m: float = 0.25
    period: float = 0.1
    delay_cycles: float = 1.0
    image_timeout: float = 0.5
    cycle_budget: float = 0.5
    wait_timeout: float = 10.0
    rate_hz: float = 20.0
    limits: DriveLimits = field(default_factory=DriveLimits)
    node_name: str = "topo_nav"
    ros_distro: str = DEFAULT_DISTRO

    def __post_init__(self) -> None:
        check_distro(self.ros_distro)
        for name in ("max_turn_rad", "period", "image_timeout", "cycle_budget", "wait_timeout"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.reverse_within_m) and self.reverse_within_m >= 0):
            raise InputError(
                f"reverse_within_m must be a number of metres >= 0, got {self.reverse_within_m!r}"
            )
        if not (math.isfinite(self.delay_cycles) and 0 <= self.delay_cycles <= 5):
            raise InputError(f"delay_cycles must lie in [0, 5], got {self.delay_cycles!r}")
        if not (math.isfinite(self.rate_hz) and 1 <= self.rate_hz <= 200):
            raise InputError(f"rate_hz must lie in [1, 200], got {self.rate_hz!r}")
        if not self.connect:
            raise InputError("a Zenoh robot needs at least one endpoint to connect to")


# -- pure functions: step -> twist, limits, ramps -------------------------------------


def twist_for_step(
    step_body: NDArray[np.float64],
    period: float,
    holonomic: bool,
    max_turn_rad: float,
    drive_gate_rad: float = math.pi / 4,
    reverse_within_m: float = 0.0,
) -> tuple[float, float, float]:
    """``(vx, vy, wz)`` that realise the body-frame ``step`` ``(dx, dy)`` in ``period`` s.

    Holonomic: ``(dx, dy) / period``, no rotation. Differential drive: turn toward the
    step by at most ``max_turn_rad`` (the turn the base can make in one period) and
    drive ``|step| cos(remaining error)`` forward, but only once the remaining error
    is within ``drive_gate_rad`` (turn in place first); never sideways. A step behind
    the base (over 90 degrees off its heading) no longer than ``reverse_within_m`` is
    driven backward the same way, the base turning its back toward it.
    """
    dx, dy = float(step_body[0]), float(step_body[1])
    if holonomic:
        return dx / period, dy / period, 0.0
    length = math.hypot(dx, dy)
    if length == 0.0:
        return 0.0, 0.0, 0.0
    sign, error = drive_heading(dx, dy, reverse_within_m)
    turn = min(max(error, -max_turn_rad), max_turn_rad)
    remaining = error - turn
    forward = length * math.cos(remaining) if abs(remaining) <= drive_gate_rad else 0.0
    return sign * forward / period, 0.0, turn / period


def clip_twist(
    twist: tuple[float, float, float], limits: DriveLimits
) -> tuple[float, float, float]:
    """Scale the linear part to ``max_linear`` and clip the rotation to ``max_angular``."""
    vx, vy, wz = twist
    speed = math.hypot(vx, vy)
    if speed > limits.max_linear:
        vx, vy = vx * limits.max_linear / speed, vy * limits.max_linear / speed
    return vx, vy, min(max(wz, -limits.max_angular), limits.max_angular)


def stoppable(
    twist: tuple[float, float, float], distance: float, angle: float, limits: DriveLimits
) -> tuple[float, float, float]:
    """Cap the speeds so the base can stop within the step: ``v <= sqrt(2 a d)``.

    ``distance`` (m) and ``angle`` (rad) are what the step asks for; with the
    acceleration limits the robot then never overshoots a short step by braking late.
    """
    vx, vy, wz = twist
    speed = math.hypot(vx, vy)
    vmax = math.sqrt(2.0 * limits.max_linear_accel * abs(distance))
    if speed > vmax:
        vx, vy = vx * vmax / speed, vy * vmax / speed
    wmax = math.sqrt(2.0 * limits.max_angular_accel * abs(angle))
    return vx, vy, min(max(wz, -wmax), wmax)


def ramp(
    current: tuple[float, float, float],
    target: tuple[float, float, float],
    dt: float,
    limits: DriveLimits,
) -> tuple[float, float, float]:
    """Move ``current`` toward ``target`` by at most the acceleration limits over ``dt``."""
    c, t = np.array(current[:2]), np.array(target[:2])
    d = t - c
    n = float(np.linalg.norm(d))
    dv = limits.max_linear_accel * dt
    lin = t if n <= dv else c + d * (dv / n)
    dw = limits.max_angular_accel * dt
    w = current[2] + min(max(target[2] - current[2], -dw), dw)
    return float(lin[0]), float(lin[1]), float(w)


class BadFrame(InputError):
    """One live frame that cannot be used (garbage, undecodable, too large, wrong size)."""


def observation_from(msg_type: str, payload: bytes, arrival_ns: int) -> Observation:
    """The :class:`Observation` of a serialized image message: its frame and its header
    stamp (seconds), or the arrival time (ns since the epoch) where the stamp is zero.
    :class:`BadFrame` when the payload or its image cannot be used."""
    try:
        return _observation(msg_type, payload, arrival_ns)
    except (ValueError, KeyError, TypeError, IndexError) as exc:  # InputError included
        raise BadFrame(" ".join(str(exc).split()) or type(exc).__name__) from None


def _observation(msg_type: str, payload: bytes, arrival_ns: int) -> Observation:
    msg = cdr.decode(msg_type, payload)
    stamp = stamp_seconds(msg["header"])
    return Observation(image_from_ros(msg, msg_type, "robot frame"), stamp or arrival_ns / 1e9)


def yaw_of(q: dict[str, float]) -> float:
    """Heading (rad) of a ``geometry_msgs/Quaternion``: its frame's forward axis (x of a
    body frame, z of an optical frame) on the ground plane, as :mod:`._tf_chain` has it."""
    xyzw = [float(q[k]) for k in ("x", "y", "z", "w")]
    return float(heading(rotation_from_quaternion_xyzw(xyzw)[None])[0])


def pose_of(msg: dict[str, Any]) -> PoseXYZYaw:
    """``(x, y, z, yaw)`` of a ``geometry_msgs/Pose``."""
    p = msg["position"]
    return (float(p["x"]), float(p["y"]), float(p["z"]), yaw_of(msg["orientation"]))
