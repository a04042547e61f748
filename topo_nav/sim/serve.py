"""``SimServer``: a :class:`~topo_nav.sim.robot.SimRobot` on the ROS 2 Zenoh transport.

The simulated robot becomes what a real one looks like to ``topo-nav follow --robot
zenoh``: at ``rate_hz`` it renders its camera and publishes the frame as a JPEG
``sensor_msgs/CompressedImage`` (header stamp = simulated time), publishes its
ground-truth pose as ``geometry_msgs/PoseStamped`` on its own topic (for evaluation
only), and executes the last ``geometry_msgs/Twist`` it received for one tick, as a
base does; a Twist older than ``cmd_timeout`` counts as zero. Key expressions,
attachments and liveliness are those of ``rmw_zenoh`` (:mod:`topo_nav.io.rmw_zenoh`).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..io.rmw_zenoh import Node, QoS, open_session, session_config
from ..ros2 import cdr
from ..ros2.messages import stamp_of
from ..ros2.topics import TOPIC_CMD_VEL, TOPIC_IMAGE, TOPIC_POSE
from ..ros2.zenoh_keys import DEFAULT_DISTRO, ROUTER_ENDPOINT, check_distro
from ..runlog.jpeg import JPEG_QUALITY, encode_jpeg
from ..signals import signals_deferred
from .robot import SimRobot


@dataclass(frozen=True)
class ServeConfig:
    """Settings of :class:`SimServer`.

    Attributes
    ----------
    listen
        Zenoh endpoint the server listens on (a robot's peers connect to it).
    connect
        Zenoh endpoints to connect to: a router (``rmw_zenohd``) that the followers
        reach too, as ROS 2 nodes on ``rmw_zenoh`` meet.
    ros_distro
        The ROS 2 release whose ``rmw_zenoh`` keys the server writes.
    rate_hz
        Camera frames (and motion ticks) per second.
    cmd_timeout
        A Twist older than this (seconds) is taken as zero.
    duration, max_frames
        Stop after this many seconds or frames (0 = until stopped).
    """

    listen: str = ROUTER_ENDPOINT
    rate_hz: float = 10.0
    image_topic: str = TOPIC_IMAGE
    cmd_topic: str = TOPIC_CMD_VEL
    ground_truth_topic: str = TOPIC_POSE
    cmd_timeout: float = 0.5
    jpeg_quality: int = JPEG_QUALITY
    duration: float = 0.0
    max_frames: int = 0
    domain_id: int = 0
    connect: tuple[str, ...] = ()
    ros_distro: str = DEFAULT_DISTRO

    def __post_init__(self) -> None:
        check_distro(self.ros_distro)
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 100):
            raise InputError(f"rate must lie in (0, 100] Hz, got {self.rate_hz!r}")
        if not (math.isfinite(self.cmd_timeout) and self.cmd_timeout > 0):
            raise InputError(f"cmd_timeout must be a positive number, got {self.cmd_timeout!r}")
        if not (math.isfinite(self.duration) and self.duration >= 0) or self.max_frames < 0:
            raise InputError("duration and max_frames must be >= 0")
        if not 1 <= self.jpeg_quality <= 100:
            raise InputError(f"JPEG quality must lie in [1, 100], got {self.jpeg_quality!r}")


def step_for_twist(twist: dict[str, Any], dt: float, kinematics: str) -> np.ndarray:
    """The body-frame step a ``SimRobot`` takes to follow ``twist`` for ``dt`` seconds.

    Unicycle: a step at angle ``wz dt`` of length ``vx dt`` (the kinematics turn by the
    angle, then drive); a pure rotation gets a vanishing length so it still turns, and
    ``vx < 0`` gives a step behind the robot, which backs up to it when its kinematics
    reverse (``KinematicsConfig.reverse_within_m``, on in ``sim serve``).
    Holonomic: ``(vx, vy) dt`` (``wz`` is ignored: the attitude is fixed).
    """
    vx, vy = float(twist["linear"]["x"]), float(twist["linear"]["y"])
    wz = float(twist["angular"]["z"])
    if kinematics == "holonomic":
        return np.array([vx * dt, vy * dt])
    angle = wz * dt
    length = vx * dt
    if length == 0.0 and angle != 0.0:
        length = 1e-9
    return length * np.array([math.cos(angle), math.sin(angle)])


def _quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


#: Longest wait of :meth:`SimServer.run` between looks at :meth:`SimServer.request_stop`.
HALT_POLL_S = 0.05


class SimServer:
    """Serve ``robot`` over Zenoh; :meth:`run` blocks until stopped or a bound is hit.

    The robot's ``config.dt`` should be ``1 / rate_hz`` (the server steps it once a
    tick); ``robot.t`` is the simulated time in the image stamps.
    """

    def __init__(self, robot: SimRobot, config: ServeConfig | None = None) -> None:
        if robot.dim != 2:
            raise InputError("sim serve drives ground robots (dim 2) only")
        self.robot = robot
        self.config = cfg = config or ServeConfig()
        with signals_deferred():  # an interrupt now would leave the session open
            self.session = open_session(session_config("peer", cfg.connect, (cfg.listen,)))
            try:
                self._start(cfg)
            except BaseException:
                self.session.close()
                raise

    def _start(self, cfg: ServeConfig) -> None:
        """The node, its publishers and its Twist subscription, on ``self.session``."""
        self.node = Node(self.session, "topo_nav_sim", cfg.domain_id, distro=cfg.ros_distro)
        self._image = self.node.publisher(
            cfg.image_topic, "sensor_msgs/msg/CompressedImage", QoS(depth=5, reliability=2)
        )
        self._truth = self.node.publisher(cfg.ground_truth_topic, "geometry_msgs/msg/PoseStamped")
        self._lock = threading.Lock()
        self._twist: dict[str, Any] | None = None
        self._twist_at = 0.0
        self.twists = 0
        self.frames = 0
        self.render_ms: list[float] = []
        self._stop = threading.Event()
        self._halt = False  # request_stop's flag
        self._ticking = threading.Lock()  # held by a tick; close waits for it
        self._closed = False
        self._started: float | None = None
        self.node.subscribe(cfg.cmd_topic, "geometry_msgs/msg/Twist", self._on_twist)

    def _on_twist(self, payload: bytes, attachment: bytes | None) -> None:
        try:
            twist = cdr.decode("geometry_msgs/Twist", payload)
        except ValueError:
            return
        with self._lock:
            self._twist, self._twist_at = twist, time.monotonic()
            self.twists += 1

    def stop(self) -> None:
        """Ask :meth:`run` to return after the current tick."""
        self._stop.set()

    def request_stop(self) -> None:
        """:meth:`stop` for a signal handler: it takes no lock (``Event.set`` takes the
        one :meth:`run`'s wait may hold in the thread the signal interrupts); :meth:`run`
        sees it within :data:`HALT_POLL_S`."""
        self._halt = True

    def _stopping(self) -> bool:
        return self._halt or self._stop.is_set()

    def tick(self) -> None:
        """Move by the current Twist for one tick, then publish the frame and the pose;
        nothing once :meth:`close` has begun (a tick in progress finishes first)."""
        with self._ticking:
            if not self._closed:
                self._tick()

    def _tick(self) -> None:
        cfg = self.config
        dt = 1.0 / cfg.rate_hz
        with self._lock:
            twist = self._twist
            fresh = twist is not None and time.monotonic() - self._twist_at <= cfg.cmd_timeout
        if fresh:
            assert twist is not None
            step = step_for_twist(twist, dt, self.robot.config.kinematics.kind)
            self.robot.command(step)
        else:
            self.robot.command(np.zeros(2))
        t0 = time.perf_counter()
        obs = self.robot.observe()
        jpeg = encode_jpeg(obs.image, cfg.jpeg_quality)
        self.render_ms.append((time.perf_counter() - t0) * 1e3)
        header = {"stamp": stamp_of(obs.stamp), "frame_id": "camera"}
        now = time.time_ns()
        self._image.put(
            cdr.encode(
                "sensor_msgs/CompressedImage", {"header": header, "format": "jpeg", "data": jpeg}
            ),
            now,
        )
        x, y, z, yaw = self.robot.truth()
        pose = {"position": {"x": x, "y": y, "z": z}, "orientation": _quaternion(yaw)}
        truth = {"header": {"stamp": header["stamp"], "frame_id": "map"}, "pose": pose}
        self._truth.put(cdr.encode("geometry_msgs/PoseStamped", truth), now)
        self.frames += 1

    def run(self) -> dict[str, Any]:
        """Tick at ``rate_hz`` until :meth:`stop`, ``duration`` or ``max_frames``."""
        cfg = self.config
        dt = 1.0 / cfg.rate_hz
        start = self._started = time.monotonic()
        next_t = start
        while not self._stopping():
            if cfg.max_frames and self.frames >= cfg.max_frames:
                break
            if cfg.duration and time.monotonic() - start >= cfg.duration:
                break
            self.tick()
            next_t += dt
            if next_t <= time.monotonic():
                next_t = time.monotonic()  # running late: do not try to catch up
            while not self._stopping() and (left := next_t - time.monotonic()) > 0:
                self._stop.wait(min(left, HALT_POLL_S))
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """Frames, Twists received, achieved rate, render time, the final true pose."""
        seconds = time.monotonic() - self._started if self._started is not None else 0.0
        r = np.asarray(self.render_ms, dtype=np.float64)
        return {
            "frames": self.frames,
            "twists": self.twists,
            "seconds": round(seconds, 2),
            "rate_hz": round(self.frames / seconds, 2) if seconds > 0 else 0.0,
            "render_ms_median": round(float(np.median(r)), 2) if r.size else None,
            "collisions": self.robot.collisions,
            "pose": list(self.robot.truth()),
        }

    def close(self) -> None:
        """Stop ticking, then withdraw the node and close the session (a thread still in
        :meth:`run` publishes nothing after this); once, a second call does nothing."""
        self.stop()
        with self._ticking:
            if self._closed:
                return
            self._closed = True
        self.node.close()
        self.session.close()

    def __enter__(self) -> SimServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
