"""Frames, poses and calibration from ROS bags, read with ``rosbags`` (no ROS install).

:class:`BagSource` reads an image topic of

- a rosbag2 directory (``metadata.yaml`` with one or more MCAP or sqlite3 files);
- a ROS 1 ``.bag`` file;
- a single ``.mcap`` (or ``.db3``) file without ``metadata.yaml``.

The image topic is ``sensor_msgs/CompressedImage`` (JPEG or PNG) or ``sensor_msgs/Image``
(:data:`topo_nav.files.images.ENCODINGS`). Poses come from a ``geometry_msgs/PoseStamped``,
``PoseWithCovarianceStamped`` or ``nav_msgs/Odometry`` topic, or from ``/tf`` and
``/tf_static`` as the transform of a named ``(parent, child)`` frame pair, chained
through the frames between them; a pose's yaw is the heading of the frame's forward
axis, z for a camera's optical frame (:mod:`._tf_chain` states the convention). They
are interpolated to each image's stamp (:func:`topo_nav.io.tum.interpolate_trajectory`:
linear in position, slerp in rotation); images more than ``tolerance_s`` outside the poses'
span are skipped and counted in :attr:`BagSource.skipped`, and a bag where no image lies
within it is refused. A frame's stamp is its header stamp (the bag's log time where the
header stamp is zero).

:func:`bag_camera` makes the camera model from a ``sensor_msgs/CameraInfo`` topic.
Every bad input raises :class:`InputError` with one line naming the bag.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.rotations import rotation_from_quaternion_xyzw
from ..errors import InputError
from ..files.inputs import check_input
from ..records import Frame
from ..records import PoseXYZYaw as Pose
from ..ros2.images import COMPRESSED_IMAGE, IMAGE, image_from_ros
from ..ros2.topics import TF_TOPICS, TOPIC_TF_STATIC
from ..vision.camera import Camera
from ._tf_chain import heading, poses_along_chain, tf_chain
from .tum import DEFAULT_MAX_GAP_S, Trajectory, interpolate_trajectory, make_trajectory

IMAGE_TYPES = (COMPRESSED_IMAGE, IMAGE)
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")  # the second: old ROS 1 bags
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"

# -- opening a bag ---------------------------------------------------------------------


def _kind(path: Path) -> str:
    if path.is_dir():
        return "rosbag2 directory"
    if path.suffix == ".bag":
        return "ROS 1 bag"
    if path.suffix == ".mcap":
        return "MCAP file"
    if path.suffix == ".db3":
        return "sqlite3 bag file"
    return "bag (a rosbag2 directory, a .bag, .mcap or .db3 file)"


@contextmanager
def open_bag(path: str | os.PathLike[str]) -> Iterator[Any]:
    """An open ``rosbags.highlevel.AnyReader`` of ``path``; ``InputError`` if it is
    missing or unreadable."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such {_kind(p)}")
    check_input(p, "bag", folder=True)  # a FIFO or a device would block or never end
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        raise InputError(f"{p}: a directory without metadata.yaml is not a rosbag2 bag")
    if p.is_file() and p.suffix not in (".bag", ".mcap", ".db3"):
        raise InputError(f"{p}: not a bag (expected a rosbag2 directory, .bag, .mcap or .db3)")
    store = Stores.ROS1_NOETIC if p.suffix == ".bag" else Stores.ROS2_HUMBLE
    try:
        reader = AnyReader([p], default_typestore=get_typestore(store))
        reader.open()
    except Exception as exc:  # rosbags and its storage libraries raise many kinds
        cut = _CUT_SHORT if "end magic" in str(exc).lower() else ""
        raise InputError(f"{p}: not a readable {_kind(p)} ({_brief(exc)}){cut}") from None
    try:
        yield reader
    finally:
        reader.close()


#: What a bag whose MCAP file ends before its closing index was left by, and its cure
#: (rosbags opens an MCAP file by that index).
_CUT_SHORT = (
    ": the MCAP file ends early, as a recording that was not closed leaves it; rebuild it "
    "first (`mcap recover IN.mcap -o OUT.mcap`, the mcap command line tool)"
)


@contextmanager
def _reading(path: Path) -> Iterator[None]:
    """Turn whatever a damaged file makes the reader raise into one ``InputError``."""
    try:
        yield
    except InputError:
        raise
    except Exception as exc:  # rosbags and its storage libraries raise many kinds
        raise InputError(f"{path}: truncated or corrupt bag ({_brief(exc)})") from None


def _brief(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _topics(reader: Any) -> dict[str, tuple[str, int]]:
    """``topic -> (message type, message count)``."""
    out: dict[str, tuple[str, int]] = {}
    for c in reader.connections:
        kind, n = out.get(c.topic, (c.msgtype, 0))
        out[c.topic] = (kind, n + int(c.msgcount))
    return out


def _check_topic(
    path: Path, topics: dict[str, tuple[str, int]], topic: str, kinds: Sequence[str], what: str
) -> None:
    if topic not in topics:
        have = ", ".join(sorted(topics)) or "none"
        raise InputError(f"{path}: no topic {topic!r} (topics: {have})")
    if topics[topic][0] not in kinds:
        raise InputError(f"{path}: topic {topic!r} is {topics[topic][0]}, not {what}")


def _messages(reader: Any, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log time ns, decoded message)`` of ``topics`` in log-time order."""
    conns = [c for c in reader.connections if c.topic in topics]
    for conn, log_ns, raw in reader.messages(connections=conns):
        yield conn.topic, int(log_ns), reader.deserialize(raw, conn.msgtype)


def _stamp(message: Any, log_ns: int) -> float:
    """The header stamp in seconds, or the log time where the header stamp is zero."""
    header = getattr(message, "header", None)
    s = getattr(header, "stamp", None)
    if s is None:
        return log_ns * 1e-9
    ns = int(s.sec) * 1_000_000_000 + int(s.nanosec)
    return ns * 1e-9 if ns else log_ns * 1e-9


# -- poses -----------------------------------------------------------------------------


def _pose_of(message: Any, msgtype: str) -> Any:
    return message.pose if msgtype == POSE_TYPES[0] else message.pose.pose


def read_pose_topic(reader: Any, path: Path, topic: str) -> Trajectory:
    """The poses of a ``PoseStamped``, ``PoseWithCovarianceStamped`` or ``Odometry``
    topic, by header stamp."""
    topics = _topics(reader)
    _check_topic(path, topics, topic, POSE_TYPES, "a pose topic (" + ", ".join(POSE_TYPES) + ")")
    msgtype = topics[topic][0]
    stamps, xyz, quats = [], [], []
    for _, log_ns, msg in _messages(reader, [topic]):
        pose = _pose_of(msg, msgtype)
        p, q = pose.position, pose.orientation
        stamps.append(_stamp(msg, log_ns))
        xyz.append((p.x, p.y, p.z))
        quats.append((q.x, q.y, q.z, q.w))
    if not stamps:
        raise InputError(f"{path}: pose topic {topic!r} holds no messages")
    try:
        return make_trajectory(stamps, xyz, quats)
    except ValueError as exc:
        raise InputError(f"{path}: pose topic {topic!r}: {exc}") from None


def _frame(name: str) -> str:
    return name.strip().lstrip("/")


def read_tf_edges(
    reader: Any, path: Path
) -> tuple[dict[tuple[str, str], Trajectory], set[tuple[str, str]]]:
    """Every ``(parent, child)`` transform of ``/tf`` and ``/tf_static`` as a trajectory
    of the child's pose in the parent, and the set of static pairs."""
    topics = _topics(reader)
    have = [t for t in TF_TOPICS if t in topics and topics[t][0] in TF_TYPES]
    if not have:
        names = ", ".join(sorted(topics)) or "none"
        raise InputError(f"{path}: no /tf or /tf_static topic of {TF_TYPES[0]} (topics: {names})")
    samples: dict[tuple[str, str], list[tuple[float, tuple[float, ...]]]] = {}
    static: set[tuple[str, str]] = set()
    for topic, log_ns, msg in _messages(reader, have):
        for tf in msg.transforms:
            pair = (_frame(tf.header.frame_id), _frame(tf.child_frame_id))
            t, r = tf.transform.translation, tf.transform.rotation
            row = (t.x, t.y, t.z, r.x, r.y, r.z, r.w)
            if topic == TOPIC_TF_STATIC:
                static.add(pair)
                samples[pair] = [(0.0, row)]  # the latest static transform holds
            else:
                samples.setdefault(pair, []).append((_stamp(tf, log_ns), row))
    edges = {}
    for pair, rows in samples.items():
        v = np.array([r for _, r in rows], dtype=np.float64)
        try:
            edges[pair] = make_trajectory([s for s, _ in rows], v[:, :3], v[:, 3:])
        except ValueError as exc:
            raise InputError(f"{path}: transform {pair[0]} -> {pair[1]}: {exc}") from None
    return edges, static


def _xyz_yaw(pos: NDArray[np.float64], rot: NDArray[np.float64]) -> list[Pose]:
    """Poses by the heading convention of :mod:`._tf_chain` (REP-103: a body frame's x,
    an optical frame's z is its forward axis)."""
    yaw = heading(rot)
    rows = np.column_stack([pos, yaw]).tolist()
    return [(x, y, z, a) for x, y, z, a in rows]


def parse_tf_frames(text: str) -> tuple[str, str]:
    """``"PARENT,CHILD"`` -> ``(parent, child)``; ``InputError`` unless two frame names."""
    parts = [_frame(p) for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise InputError(f"--tf-frames must be PARENT,CHILD (two frame names), got {text!r}")
    return parts[0], parts[1]


# -- calibration -----------------------------------------------------------------------


def camera_info_fields(message: Any) -> dict[str, Any]:
    """The fields :func:`topo_nav.io.calibration.camera_from_fields` takes, from a
    ``sensor_msgs/CameraInfo`` message (ROS 2 ``k``/``d`` or ROS 1 ``K``/``D``)."""
    k = getattr(message, "k", None)
    d = getattr(message, "d", None)
    k = getattr(message, "K", None) if k is None else k
    d = getattr(message, "D", None) if d is None else d
    out: dict[str, Any] = {
        "width": int(message.width),
        "height": int(message.height),
        "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in k]},
    }
    for name in ("binning_x", "binning_y"):  # camera_from_fields refuses binned images
        out[name] = int(getattr(message, name, 0))
    roi = getattr(message, "roi", None)
    if roi is not None:
        out["roi"] = {n: int(getattr(roi, n)) for n in ("x_offset", "y_offset", "width", "height")}
    if str(message.distortion_model):
        out["distortion_model"] = str(message.distortion_model)
    if d is not None and len(d):
        out["distortion_coefficients"] = [float(v) for v in d]
    return out


def camera_info_topics(path: str | os.PathLike[str]) -> list[str]:
    """The ``sensor_msgs/CameraInfo`` topics of a bag, sorted."""
    with open_bag(path) as reader:
        return sorted(t for t, (kind, _) in _topics(reader).items() if kind == CAMERA_INFO)


def bag_camera(path: str | os.PathLike[str], topic: str) -> Camera:
    """The camera of the first message on the ``CameraInfo`` topic ``topic``."""
    from .calibration import camera_from_fields

    p = Path(path)
    with open_bag(p) as reader:
        _check_topic(p, _topics(reader), topic, (CAMERA_INFO,), CAMERA_INFO)
        with _reading(p):
            message = next((m for _, _, m in _messages(reader, [topic])), None)
    if message is None:
        raise InputError(f"{p}: CameraInfo topic {topic!r} holds no messages")
    fields = camera_info_fields(message)
    if fields["width"] == 0 or fields["height"] == 0 or not any(fields["camera_matrix"]["data"]):
        raise InputError(f"{p}: {topic} is an uncalibrated CameraInfo (zero size or zero K)")
    try:
        return camera_from_fields(fields)
    except ValueError as exc:
        raise InputError(f"{p}: {topic}: {exc}") from None


def pick_camera_info_topic(path: str | os.PathLike[str], image_topic: str) -> str | None:
    """The bag's ``CameraInfo`` topic for ``image_topic``: the only one, or the one in the
    image topic's namespace (``/cam/image_raw`` -> ``/cam/camera_info``); None if none."""
    topics = camera_info_topics(path)
    if len(topics) <= 1:
        return topics[0] if topics else None
    ns = image_topic
    while ns not in ("", "/"):
        ns = ns.rsplit("/", 1)[0]
        near = [t for t in topics if t.rsplit("/", 1)[0] == ns]
        if len(near) == 1:
            return near[0]
    raise InputError(
        f"{path}: {len(topics)} CameraInfo topics ({', '.join(topics)}); "
        "choose one with --camera-info-topic"
    )


# -- the frame source ------------------------------------------------------------------


class BagSource:
    """Images of one topic of a ROS 1 or ROS 2 bag, with interpolated poses.

    Parameters
    ----------
    path : rosbag2 directory, ``.bag``, ``.mcap`` or ``.db3`` file.
    topic : the ``CompressedImage`` or ``Image`` topic.
    pose_topic : a ``PoseStamped``, ``PoseWithCovarianceStamped`` or ``Odometry`` topic.
    tf_frames : ``(parent, child)``: poses of ``child`` in ``parent`` from ``/tf``.
    tolerance_s : how far (s) before the first or after the last pose an image still
        takes that end pose; images further out are skipped (:attr:`skipped`).

    Recorded poses are the frames' ground truth and odometry alike.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        topic: str,
        pose_topic: str | None = None,
        tf_frames: tuple[str, str] | None = None,
        tolerance_s: float = DEFAULT_MAX_GAP_S,
    ) -> None:
        self.path = Path(path)
        self.topic = topic
        self.pose_topic = pose_topic
        self.tf_frames = tf_frames
        if pose_topic is not None and tf_frames is not None:
            raise InputError("give poses from a pose topic or from /tf frames, not both")
        if not (np.isfinite(tolerance_s) and tolerance_s >= 0):
            raise ValueError(f"tolerance_s must be a non-negative number, got {tolerance_s!r}")
        self.poses: list[Pose] | None = None
        self._keep: NDArray[np.bool_] | None = None
        self.skipped = 0
        with open_bag(self.path) as reader:
            topics = _topics(reader)
            _check_topic(self.path, topics, topic, IMAGE_TYPES, "an image topic")
            self.msgtype, self.count = topics[topic]
            self.messages = self.count  # on the image topic, as the bag's index says
            if pose_topic is None and tf_frames is None:
                return
            self._keep, self.poses = self._pose_images(reader, tolerance_s)
        self.skipped = int((~self._keep).sum())
        self.count = int(self._keep.sum())

    def _pose_images(self, reader: Any, tolerance_s: float) -> tuple[NDArray[np.bool_], list[Pose]]:
        """Which image messages have a pose, and the poses, from a pass over the images."""
        with _reading(self.path):
            stamps = np.array([_stamp(m, ns) for _, ns, m in _messages(reader, [self.topic])])
        self._check_complete(stamps.size)
        if stamps.size == 0:
            raise InputError(f"{self.path}: topic {self.topic!r} holds no messages")
        if self.pose_topic is not None:
            with _reading(self.path):
                traj = read_pose_topic(reader, self.path, self.pose_topic)
            pos, q, ok = interpolate_trajectory(traj, stamps, tolerance_s)
            rot, span = rotation_from_quaternion_xyzw(q), (traj.timestamps[0], traj.timestamps[-1])
            what = f"poses on {self.pose_topic}"
        else:
            parent, child = self.tf_frames  # type: ignore[misc]
            with _reading(self.path):
                edges, static = read_tf_edges(reader, self.path)
            hops = tf_chain(edges, parent, child, str(self.path))
            pos, rot, ok = poses_along_chain(edges, static, hops, stamps, tolerance_s)
            dyn = [edges[p].timestamps for p, _ in hops if p not in static]
            span = (max(t[0] for t in dyn), min(t[-1] for t in dyn)) if dyn else (-np.inf, np.inf)
            what = f"transforms {parent} -> {child}"
        if not ok.any():
            raise InputError(
                f"{self.path}: no image of {self.topic} lies within the {what} "
                f"(images {stamps.min():.3f}..{stamps.max():.3f} s, "
                f"poses {span[0]:.3f}..{span[1]:.3f} s)"
            )
        return ok, _xyz_yaw(pos, rot)

    def _check_complete(self, read: int) -> None:
        """``InputError`` when fewer messages were read than the bag's index holds (a
        damaged file the reader stopped in silently)."""
        if read < self.messages:
            raise InputError(
                f"{self.path}: truncated or corrupt bag (read {read} of the {self.messages} "
                f"messages on {self.topic})"
            )

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[Frame]:
        k = 0
        with open_bag(self.path) as reader:
            it = _messages(reader, [self.topic])
            i = 0
            while True:
                with _reading(self.path):
                    item = next(it, None)
                if item is None:
                    self._check_complete(i)
                    return
                _, log_ns, msg = item
                pose = None
                if self.poses is not None and self._keep is not None:
                    if not self._keep[i]:
                        i += 1
                        continue
                    pose = self.poses[i]
                where = f"{self.path}: {self.topic} message {i}"
                img = image_from_ros(msg, self.msgtype, where)
                yield Frame(k, _stamp(msg, log_ns), img, pose, pose, f"{self.topic}#{i}")
                i += 1
                k += 1
