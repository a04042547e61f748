"""``ZenohRobot``: a ROS 2 robot behind ``rmw_zenoh``, a :class:`~topo_nav.navigation.robot.Robot`.

Images come in on ``sensor_msgs/CompressedImage`` or ``sensor_msgs/Image``; commands go
out as ``geometry_msgs/Twist``. A step of the homing controller (a body-frame
displacement) becomes a velocity held until the next cycle's command: a differential
drive turns toward the step by at most ``max_turn_rad`` and drives forward
(``linear.x``, ``angular.z``, the same law as :mod:`topo_nav.sim.kinematics`'s
unicycle), a holonomic base translates (``linear.x``, ``linear.y``).

Safety, owned by a publishing thread that sends the Twist at ``rate_hz``:

- velocity and acceleration limits (:class:`DriveLimits`);
- a watchdog: no image for ``image_timeout`` seconds, or no command for
  ``cycle_budget`` seconds (a cycle over its budget), and the robot is sent a zero
  Twist until both are fresh again;
- :meth:`stop` and :meth:`close` (and leaving the ``with`` block, also on an exception
  or Ctrl-C; :func:`~topo_nav.signals.terminate_as_interrupt` turns SIGTERM into one)
  send zero at once.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..files.images import FrameSkips
from ..navigation.robot import Observation, check_step
from ..records import PoseXYZYaw
from ..ros2 import cdr
from ..ros2.zenoh_keys import Attachment
from ..signals import signals_deferred
from .rmw_zenoh import Node, QoS, open_session, session_config
from .zenoh_messages import (
    COMPRESSED,
    RAW,
    TWIST,
    BadFrame,
    RobotTimeout,
    ZenohRobotConfig,
    clip_twist,
    observation_from,
    pose_of,
    ramp,
    stoppable,
    twist_for_step,
)

#: Frames in a row of another size than the map camera's after which following stops: the
#: robot's camera is set up otherwise (one odd frame among good ones is skipped).
WRONG_SIZE_FRAMES = 5


class _WrongSize(BadFrame):
    """A frame of another size than the map camera's (counted in a row)."""


# -- the robot --------------------------------------------------------------------------


@dataclass
class _Frame:
    msg_type: str
    payload: bytes
    source_ns: int | None
    arrival_ns: int
    seq: int


class ZenohRobot:
    """A ROS 2 robot over ``rmw_zenoh``; implements :class:`~topo_nav.navigation.robot.Robot`.

    Parameters
    ----------
    config
        :class:`ZenohRobotConfig`.
    expect_size
        ``(width, height)`` the map's camera has: a frame (or ``CameraInfo``) of
        another size raises :class:`~topo_nav.errors.InputError`.
    session
        An open Zenoh session to use (the robot then does not close it).
    """

    dim = 2

    def __init__(
        self,
        config: ZenohRobotConfig | None = None,
        expect_size: tuple[int, int] | None = None,
        session: Any = None,
    ) -> None:
        self.config = cfg = config or ZenohRobotConfig()
        self.expect_size = expect_size
        self._own_session = session is None
        with signals_deferred():  # an interrupt now would leave the session open
            self.session = session or open_session(session_config(cfg.mode, cfg.connect))
            try:
                self._start(cfg)
            except BaseException:
                if self._own_session:
                    self.session.close()
                raise

    def _start(self, cfg: ZenohRobotConfig) -> None:
        """The robot's state, its node's publisher and subscriptions, and the command
        thread, on ``self.session``."""
        self._lock = threading.Condition()
        self._send_lock = threading.Lock()  # computing and sending a Twist are one step
        self._wrong_size = 0  # frames in a row not the map camera's size
        self._frame: _Frame | None = None
        self._frames = 0
        self._used_seq = 0
        self._latency_ms: list[float] = []
        self._ages_ms: list[float] = []
        #: Age (ms) of the frame :meth:`observe` returned last, from its publication.
        self.frame_age_ms: float | None = None
        self.skipped = FrameSkips("follow --robot")
        self._camera_info: dict[str, Any] | None = None
        self._odom: PoseXYZYaw | None = None
        self._truth: PoseXYZYaw | None = None
        self._dead_reckoning = [0.0, 0.0, 0.0, 0.0]
        self._target = (0.0, 0.0, 0.0)
        self._current = (0.0, 0.0, 0.0)
        self._published = (0.0, 0.0, 0.0)  # the last Twist sent: vx, vy, wz
        self._last_command: float | None = None
        self._interval = cfg.period
        self._intervals: list[float] = []
        self._halted = False
        self.watchdog_stops = 0
        self._watchdog_on = False
        self.node = Node(self.session, cfg.node_name, cfg.domain_id, distro=cfg.ros_distro)
        self._cmd = self.node.publisher(cfg.cmd_topic, TWIST, QoS(depth=10))
        self._drivers: dict[str, str] = {}  # other publishers of the command topic now
        self._drivers_seen: list[str] = []
        self.node.watch_publishers(cfg.cmd_topic, TWIST, self._on_driver)
        sensor = QoS(depth=5, reliability=2)
        for t in (COMPRESSED, RAW):
            self.node.subscribe(cfg.image_topic, t, self._on_image(t), sensor)
        if cfg.camera_info_topic:
            self.node.subscribe(cfg.camera_info_topic, "sensor_msgs/msg/CameraInfo", self._on_info)
        if cfg.odom_topic:
            self.node.subscribe(cfg.odom_topic, "nav_msgs/msg/Odometry", self._on_odom)
        if cfg.ground_truth_topic:
            self.node.subscribe(
                cfg.ground_truth_topic, "geometry_msgs/msg/PoseStamped", self._on_truth
            )
        self._running = True
        self._thread = threading.Thread(target=self._publish_loop, name="zenoh-cmd", daemon=True)
        self._thread.start()

    # -- subscriptions (zenoh threads) ------------------------------------------------

    def _on_image(self, msg_type: str) -> Any:
        def callback(payload: bytes, attachment: bytes | None) -> None:
            now = time.time_ns()
            source = None
            if attachment is not None:
                with contextlib.suppress(ValueError):
                    source = Attachment.decode(attachment).stamp_ns
            with self._lock:
                self._frames += 1
                self._frame = _Frame(msg_type, payload, source, now, self._frames)
                if source is not None:
                    self._latency_ms.append((now - source) / 1e6)
                self._lock.notify_all()

        return callback

    def _on_driver(self, key: str, node: str, alive: bool) -> None:
        """Another node publishes our command topic (or stops): its commands and ours
        would mix on the base, so say so once per node."""
        with self._lock:
            if not alive:
                self._drivers.pop(key, None)
                return
            self._drivers[key] = node
            if node in self._drivers_seen:
                return
            self._drivers_seen.append(node)
        logging.getLogger("topo_nav").warning(
            "%s also publishes %s: its commands and ours both drive the robot",
            node,
            self.config.cmd_topic,
        )

    @property
    def other_drivers(self) -> dict[str, str]:
        """The other publishers of the command topic now: liveliness key -> node."""
        with self._lock:
            return dict(self._drivers)

    def _on_info(self, payload: bytes, attachment: bytes | None) -> None:
        with contextlib.suppress(ValueError):
            self._camera_info = cdr.decode("sensor_msgs/CameraInfo", payload)

    def _on_odom(self, payload: bytes, attachment: bytes | None) -> None:
        with contextlib.suppress(ValueError):
            self._odom = pose_of(cdr.decode("nav_msgs/Odometry", payload)["pose"]["pose"])

    def _on_truth(self, payload: bytes, attachment: bytes | None) -> None:
        with contextlib.suppress(ValueError):
            self._truth = pose_of(cdr.decode("geometry_msgs/PoseStamped", payload)["pose"])

    # -- the protocol -------------------------------------------------------------------

    def observe(self) -> Observation:
        """The next camera frame (newer than the last one returned), waiting for it.

        While it waits past ``image_timeout`` the watchdog holds the robot still.
        Raises :class:`RobotTimeout` after ``wait_timeout`` seconds without a frame.
        """
        deadline = time.monotonic() + self.config.wait_timeout
        skipped: list[str] = []  # this wait's frames that could not be used
        while True:  # a frame that cannot be used stops the robot; the next one is used
            frame = self._next_frame(deadline, skipped)
            try:
                obs = observation_from(frame.msg_type, frame.payload, frame.arrival_ns)
                self._check_size(obs.image)
            except BadFrame as exc:
                self._zero_now()
                self.skipped.skip(str(exc))
                skipped.append(str(exc))
                self._wrong_size = self._wrong_size + 1 if isinstance(exc, _WrongSize) else 0
                if self._wrong_size >= WRONG_SIZE_FRAMES:  # a setting, not a glitch
                    raise InputError(f"{exc} ({self._wrong_size} frames in a row)") from None
                continue
            self._wrong_size = 0
            return obs

    def _next_frame(self, deadline: float, skipped: list[str]) -> Any:
        """The next frame newer than the last one taken; :class:`RobotTimeout` past
        ``deadline`` (saying why where this wait ``skipped`` frames)."""
        with self._lock:
            while self._frame is None or self._frame.seq <= self._used_seq:
                left = deadline - time.monotonic()
                if left <= 0:
                    self._zero_now()
                    topic, wait = self.config.image_topic, self.config.wait_timeout
                    if skipped:  # it publishes, but nothing that can be used
                        raise RobotTimeout(
                            f"no usable image on {topic} for {wait:.1f} s ({len(skipped)} "
                            f"skipped, the first: {skipped[0]})"
                        )
                    if self._used_seq:  # it published, then stopped
                        raise RobotTimeout(
                            f"no image on {topic} for {wait:.1f} s after {self._used_seq} "
                            "frames: the robot stopped publishing"
                        )
                    raise RobotTimeout(
                        f"no image on {topic} for {wait:.1f} s (is the robot at "
                        f"{', '.join(self.config.connect)} publishing it?)"
                    )
                self._lock.wait(min(left, 0.05))
            frame = self._frame
            self._used_seq = frame.seq
            if frame.source_ns is not None:
                self.frame_age_ms = (time.time_ns() - frame.source_ns) / 1e6
                self._ages_ms.append(self.frame_age_ms)
        return frame

    def command(self, step_body: NDArray[np.float64]) -> None:
        """Drive toward ``step_body`` (metres, body frame) until the next command."""
        cfg = self.config
        step = check_step(step_body, self.dim)
        now = time.monotonic()
        with self._lock:
            if self._last_command is not None:
                dt = now - self._last_command
                self._intervals.append(dt)
                self._interval = 0.7 * self._interval + 0.3 * dt
            self._last_command = now
            period = min(max((1 + cfg.delay_cycles) * self._interval, 0.05), cfg.cycle_budget)
            reach = min(cfg.max_turn_rad, cfg.limits.max_angular * period)
            twist = twist_for_step(
                step, period, cfg.holonomic, reach, reverse_within_m=cfg.reverse_within_m
            )
            distance = math.hypot(twist[0], twist[1]) * period
            twist = stoppable(
                clip_twist(twist, cfg.limits), distance, twist[2] * period, cfg.limits
            )
            self._target = twist
            self._halted = False

    def odometry(self) -> PoseXYZYaw:
        """The robot's ``/odom`` pose if subscribed, else the integrated commands."""
        if self._odom is not None:
            return self._odom
        with self._lock:
            return tuple(self._dead_reckoning)  # type: ignore[return-value]

    def published_twist(self) -> tuple[float, float, float, float, float, float]:
        """The last Twist sent on ``cmd_topic``: ``(vx, vy, vz, wx, wy, wz)``, m/s, rad/s."""
        vx, vy, wz = self._published
        return (vx, vy, 0.0, 0.0, 0.0, wz)

    def stop(self) -> None:
        """Zero Twist now; held until the next command."""
        with self._lock:
            self._halted = True
        self._zero_now()

    # -- evaluation and reporting ---------------------------------------------------------

    def ground_truth(self) -> PoseXYZYaw | None:
        """The last ground-truth pose (simulated robots only), or None."""
        return self._truth

    def stats(self) -> dict[str, Any]:
        """Frames received, transport latency (publication to arrival, ms), frame age when
        used (publication to :meth:`observe`, ms), command rate (Hz), watchdog stops."""
        with self._lock:
            lat = np.asarray(self._latency_ms, dtype=np.float64)
            age = np.asarray(self._ages_ms, dtype=np.float64)
            iv = np.asarray(self._intervals, dtype=np.float64)
        out: dict[str, Any] = {"frames": self._frames, "watchdog_stops": self.watchdog_stops}
        out["skipped_frames"] = self.skipped.count
        with self._lock:  # every other publisher of the command topic seen in the run
            out["other_drivers"] = list(self._drivers_seen)
        if lat.size:
            out["latency_ms"] = {
                "median": round(float(np.median(lat)), 2),
                "p95": round(float(np.percentile(lat, 95)), 2),
            }
        if age.size:
            out["frame_age_ms"] = {
                "median": round(float(np.median(age)), 2),
                "p95": round(float(np.percentile(age, 95)), 2),
            }
        if iv.size:
            out["cycle_hz"] = round(float(1.0 / np.median(iv)), 2)
        return out

    def intervals(self) -> list[float]:
        """Seconds between consecutive commands so far (one per cycle after the first)."""
        with self._lock:
            return list(self._intervals)

    # -- the publishing thread ----------------------------------------------------------

    def _watchdog_tripped(self, now_mono: float) -> bool:
        cfg = self.config
        frame = self._frame
        stale = frame is None or (time.time_ns() - frame.arrival_ns) / 1e9 > cfg.image_timeout
        late = self._last_command is None or now_mono - self._last_command > cfg.cycle_budget
        return stale or late

    def _publish_loop(self) -> None:
        dt = 1.0 / self.config.rate_hz
        next_t = time.monotonic()
        while self._running:
            now = time.monotonic()
            with self._send_lock:
                with self._lock:
                    tripped = self._watchdog_tripped(now)
                    if tripped and not self._watchdog_on and any(self._current):
                        self.watchdog_stops += 1
                    self._watchdog_on = tripped
                    if tripped or self._halted:
                        self._current = (0.0, 0.0, 0.0)
                    else:
                        self._current = ramp(self._current, self._target, dt, self.config.limits)
                    self._integrate(self._current, dt)
                    twist = self._current
                self._send(twist)
            next_t += dt
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _integrate(self, twist: tuple[float, float, float], dt: float) -> None:
        x, y, z, yaw = self._dead_reckoning
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy, wz = twist
        self._dead_reckoning = [
            x + (c * vx - s * vy) * dt,
            y + (s * vx + c * vy) * dt,
            z,
            math.remainder(yaw + wz * dt, 2 * math.pi),
        ]

    def _send(self, twist: tuple[float, float, float]) -> None:
        vx, vy, wz = twist
        vy = vy if self.config.holonomic else 0.0
        payload = cdr.encode(TWIST, {"linear": {"x": vx, "y": vy}, "angular": {"z": wz}})
        self._cmd.put(payload, time.time_ns())
        self._published = (vx, vy, wz)

    def _zero_now(self) -> None:
        with self._send_lock:
            with self._lock:
                self._current = self._target = (0.0, 0.0, 0.0)
            self._send((0.0, 0.0, 0.0))

    def _check_size(self, image: NDArray[np.uint8]) -> None:
        if self.expect_size is None:
            return
        w, h = self.expect_size
        got = (image.shape[1], image.shape[0])
        info = self._camera_info
        if info is not None and (info["width"], info["height"]) != (w, h):
            raise InputError(
                f"camera_info says {info['width']}x{info['height']}, the map's camera is {w}x{h}"
            )
        if got != (w, h):
            raise _WrongSize(
                f"the robot's images are {got[0]}x{got[1]}, the map's camera is {w}x{h}"
            )

    # -- lifetime -----------------------------------------------------------------------

    def close(self) -> None:
        """Zero Twist, stop the thread, withdraw the node (and close our session).

        Whole even when a second Ctrl-C or a SIGTERM comes meanwhile: it acts once the
        session is closed (:func:`~topo_nav.signals.signals_deferred`), since a session
        left open keeps Zenoh's threads alive and the process never exits.
        """
        if not self._running:
            return
        with signals_deferred():
            with self._lock:
                self._halted = True
            self._running = False
            self._thread.join(timeout=2.0)
            try:
                for _ in range(3):
                    self._zero_now()
            finally:
                self._close_session()

    def _close_session(self) -> None:
        """Withdraw the node and close the session, if it is ours."""
        try:
            self.node.close()
        finally:
            if self._own_session:
                self.session.close()

    def __enter__(self) -> ZenohRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
