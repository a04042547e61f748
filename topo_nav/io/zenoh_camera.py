"""``ZenohCamera``: a ROS 2 robot's camera (and pose) over ``rmw_zenoh``, listened to only.

For teaching a map while someone else drives (``topo-nav map record``): it subscribes
to the image topic (``CompressedImage`` or raw ``Image``, whichever arrives) and,
if asked, a pose topic (``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry``), and
publishes nothing, so it never competes with the driver's ``/cmd_vel``.
:meth:`frames` yields :class:`~topo_nav.records.Frame` objects, the map builder's
input, the newest frame each time (frames that arrive while the builder is busy are
dropped, as a live camera's are).
"""

from __future__ import annotations

import bisect
import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

from ..errors import InputError
from ..files.images import FrameSkips
from ..records import Frame, PoseXYZYaw
from ..ros2 import cdr
from ..ros2.messages import stamp_seconds
from ..ros2.zenoh_keys import DEFAULT_DISTRO
from .rmw_zenoh import Node, QoS, open_session, session_config
from .zenoh_messages import COMPRESSED, RAW, BadFrame, observation_from, pose_of

POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": lambda m: m["pose"],
    "nav_msgs/msg/Odometry": lambda m: m["pose"]["pose"],
}
#: A pose belongs to a frame when their stamps differ by less than this (seconds).
POSE_MATCH_S = 0.05
#: Poses kept to match frames against.
POSE_HISTORY = 200
POSE_WAIT_S = 0.5  # the longest a frame waits for the pose stamped with it


class ZenohCamera:
    """Frames (and poses) from ``image_topic`` (and ``pose_topic``) on a Zenoh session.

    Parameters
    ----------
    connect
        Zenoh endpoints to connect to.
    image_topic, pose_topic
        The camera topic; the pose topic (None: frames carry no pose).
    domain_id, mode
        ``ROS_DOMAIN_ID``; ``"peer"`` or ``"client"``.
    session
        An open Zenoh session to use (then not closed here).
    """

    def __init__(
        self,
        connect: tuple[str, ...],
        image_topic: str,
        pose_topic: str | None = None,
        domain_id: int = 0,
        mode: str = "peer",
        session: Any = None,
        ros_distro: str = DEFAULT_DISTRO,
    ) -> None:
        if not connect:
            raise InputError("a Zenoh camera needs at least one endpoint to connect to")
        self.connect = connect
        self.image_topic = image_topic
        self.pose_topic = pose_topic
        self._own_session = session is None
        self.session = session or open_session(session_config(mode, connect))
        self._cv = threading.Condition()
        self._latest: tuple[str, bytes, int, int] | None = None  # type, payload, ns, seq
        self._received = 0
        self.skipped = FrameSkips(f"frames on {image_topic}")
        self._poses: deque[tuple[float, PoseXYZYaw]] = deque(maxlen=POSE_HISTORY)
        #: Pose messages decoded so far; and why :meth:`frames` ended (``"stall"``: no
        #: new image for its ``stall`` seconds; ``"duration"``; ``"stop"``), None before.
        self.poses_received = 0
        self.ended: str | None = None
        self.node = Node(self.session, "topo_nav_record", domain_id, distro=ros_distro)
        sensor = QoS(depth=5, reliability=2)
        for t in (COMPRESSED, RAW):
            self.node.subscribe(image_topic, t, self._on_image(t), sensor)
        if pose_topic:
            for t, pose in POSE_TYPES.items():
                self.node.subscribe(pose_topic, t, self._on_pose(t, pose))

    def _on_image(self, msg_type: str) -> Callable[[bytes, bytes | None], None]:
        def callback(payload: bytes, attachment: bytes | None) -> None:
            with self._cv:
                self._received += 1
                self._latest = (msg_type, payload, time.time_ns(), self._received)
                self._cv.notify_all()

        return callback

    def _on_pose(self, msg_type: str, pose: Callable[[dict[str, Any]], Any]) -> Any:
        def callback(payload: bytes, attachment: bytes | None) -> None:
            with contextlib.suppress(ValueError, KeyError):
                msg = cdr.decode(msg_type, payload)
                stamp = stamp_seconds(msg["header"]) or time.time()
                with self._cv:
                    self._poses.append((stamp, pose_of(pose(msg))))
                    self.poses_received += 1
                    self._cv.notify_all()

        return callback

    @property
    def received(self) -> int:
        """Image messages received so far."""
        return self._received

    def pose_at(self, stamp: float) -> PoseXYZYaw | None:
        """The received pose whose stamp is nearest ``stamp`` within :data:`POSE_MATCH_S`."""
        with self._cv:
            history = sorted(self._poses)
        times = [t for t, _ in history]
        i = bisect.bisect_left(times, stamp)
        near = [j for j in (i - 1, i) if 0 <= j < len(history)]
        if not near:
            return None
        j = min(near, key=lambda k: abs(times[k] - stamp))
        return history[j][1] if abs(times[j] - stamp) < POSE_MATCH_S else None

    def _pose_for(self, stamp: float, wait: float) -> PoseXYZYaw | None:
        """:meth:`pose_at`, waiting up to ``wait`` s for a pose stamped at or after it."""
        deadline = time.monotonic() + wait
        with self._cv:
            while not any(t >= stamp for t, _ in self._poses):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
        return self.pose_at(stamp)

    def frames(
        self,
        stop: threading.Event,
        duration: float = 0.0,
        stall: float = 10.0,
        size: tuple[int, int] | None = None,
    ) -> Iterator[Frame]:
        """Frames, the newest each time, until ``stop`` is set, ``duration`` s have passed
        (0: no limit) or no new image came for ``stall`` s.

        With a pose topic each frame's ``pose`` and ``odometry`` are the pose stamped
        with it (None where none is within :data:`POSE_MATCH_S`); a frame waits up to
        :data:`POSE_WAIT_S` for it, once a pose has come or in the first
        :data:`POSE_WAIT_S` x 4 seconds (a topic nobody publishes does not slow every
        frame). A frame that cannot be decoded, or is not ``size`` ``(width, height)``
        pixels when given, is skipped and counted in :attr:`skipped` (the first logged as
        a warning). :attr:`ended` says why the frames ended.
        """
        start = time.monotonic()
        used = 0
        index = 0
        self.ended = None
        while not stop.is_set():
            if duration and time.monotonic() - start >= duration:
                self.ended = "duration"
                return
            waited = time.monotonic()
            with self._cv:
                while not stop.is_set() and (self._latest is None or self._latest[3] <= used):
                    if time.monotonic() - waited > stall:
                        self.ended = "stall"
                        return
                    if duration and time.monotonic() - start >= duration:
                        self.ended = "duration"
                        return
                    self._cv.wait(0.05)
                if stop.is_set():
                    break
                assert self._latest is not None
                msg_type, payload, arrival_ns, used = self._latest
            try:
                obs = observation_from(msg_type, payload, arrival_ns)
            except BadFrame as exc:
                self.skipped.skip(str(exc))
                continue
            got = (obs.image.shape[1], obs.image.shape[0])
            if size is not None and got != tuple(size):
                self.skipped.skip(
                    f"a {got[0]}x{got[1]} image does not fit the camera's {size[0]}x{size[1]}"
                )
                continue
            pose = None
            if self.pose_topic:
                early = time.monotonic() - start < 4 * POSE_WAIT_S
                pose = self._pose_for(obs.stamp, POSE_WAIT_S if self.poses_received or early else 0)
            yield Frame(index, obs.stamp, obs.image, pose, pose, f"{self.image_topic}#{used}")
            index += 1
        self.ended = "stop"

    def close(self) -> None:
        """Withdraw the node (and close our session)."""
        self.node.close()
        if self._own_session:
            self.session.close()

    def __enter__(self) -> ZenohCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
