"""Frame sources for map building from files: a folder of images, an MCAP (ROS 2) bag.

Every source is an iterable of :class:`~topo_nav.records.Frame` (a BGR image, a time
stamp, and the odometry and ground-truth poses where the source has them) with
``len()``; the simulator's source is :class:`topo_nav.sim.source.SimSource`.

- :class:`ImageFolderSource` reads ``*.jpg`` / ``*.png`` files in name order, with an
  optional ``poses.csv`` (``filename,stamp,x,y,z,yaw``; ``stamp`` may be omitted);
- :class:`McapSource` reads a ``sensor_msgs/msg/CompressedImage`` or
  ``sensor_msgs/msg/Image`` topic of an MCAP file with mcap-ros2-support (no ROS
  install), with poses from an optional ``geometry_msgs/msg/PoseStamped`` topic.

Recorded poses (``poses.csv``, a pose topic) are the sequence's ground truth and also
serve as its odometry (the edge lengths the planner uses). Bad input raises
:class:`InputError` with one line naming the file.
"""

from __future__ import annotations

import csv
import math
import os
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.rotations import quaternion_xyzw_from_rpy, yaw_from_quaternion_xyzw
from ..errors import InputError
from ..records import Frame
from ..records import PoseXYZYaw as Pose
from . import images

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
IMAGE_SCHEMAS = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
POSE_SCHEMA = "geometry_msgs/msg/PoseStamped"


def decode_image(data: bytes, where: str) -> NDArray[np.uint8]:
    """A BGR image from encoded bytes (JPEG, PNG, ...); ``InputError`` naming ``where``.

    :func:`topo_nav.io.images.decode_image`: the size is read from the header and
    checked before anything is decoded (a small file can hold a huge image).
    """
    return images.decode_image(data, where)


# -- image folder --------------------------------------------------------------------


def read_poses_csv(path: str | os.PathLike[str]) -> dict[str, tuple[float | None, Pose]]:
    """``filename -> (stamp or None, (x, y, z, yaw))`` from a poses CSV with a header."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such poses file")
    try:
        with open(p, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{p}: unreadable ({exc})") from None
    need = ("filename", "x", "y", "z", "yaw")
    if not rows:
        raise InputError(f"{p}: holds no rows (expected a header {','.join(need)})")
    missing = [c for c in need if c not in rows[0]]
    if missing:
        raise InputError(f"{p}: missing column(s) {', '.join(missing)}")
    out: dict[str, tuple[float | None, Pose]] = {}
    for line, r in enumerate(rows, start=2):
        try:
            pose = tuple(float(r[c]) for c in ("x", "y", "z", "yaw"))
            stamp = float(r["stamp"]) if r.get("stamp") not in (None, "") else None
        except (TypeError, ValueError):
            raise InputError(f"{p}: line {line}: not a number in {r}") from None
        if not all(math.isfinite(v) for v in pose):
            raise InputError(f"{p}: line {line}: pose is not finite")
        out[r["filename"]] = (stamp, pose)  # type: ignore[assignment]
    return out


def write_poses_csv(path: str | os.PathLike[str], rows: Sequence[tuple[str, float, Pose]]) -> Path:
    """Write ``(filename, stamp, pose)`` rows as a poses CSV, atomically."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["filename", "stamp", "x", "y", "z", "yaw"])
        for name, stamp, pose in rows:
            w.writerow([name, f"{stamp:.9f}", *(f"{v:.6f}" for v in pose)])
    os.replace(tmp, p)
    return p


class ImageFolderSource:
    """Images of a folder in name order, with poses from an optional ``poses.csv``."""

    def __init__(
        self, folder: str | os.PathLike[str], poses: str | os.PathLike[str] | None = None
    ) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputError(f"{self.folder}: no such image folder")
        self.files = sorted(
            f for f in self.folder.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES
        )
        if not self.files:
            raise InputError(f"{self.folder}: holds no images ({', '.join(IMAGE_SUFFIXES)})")
        self.poses = read_poses_csv(poses) if poses is not None else {}
        if self.poses:
            absent = [f.name for f in self.files if f.name not in self.poses]
            if absent:
                raise InputError(f"{poses}: no pose for image {absent[0]}")

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[Frame]:
        for i, f in enumerate(self.files):
            img = images.read_image(f)
            stamp, pose = self.poses.get(f.name, (None, None))
            yield Frame(
                index=i,
                stamp=float(i) if stamp is None else stamp,
                image_bgr=img,
                odometry=pose,
                pose=pose,
                name=f.name,
            )


# -- MCAP / ROS 2 bag ---------------------------------------------------------------


def _stamp(header: Any, log_time_ns: int) -> float:
    try:
        return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)
    except AttributeError:
        return log_time_ns * 1e-9


def image_from_ros(message: Any, schema: str, where: str) -> NDArray[np.uint8]:
    """A BGR image from a decoded ``CompressedImage`` or ``Image`` message."""
    if schema == "sensor_msgs/msg/CompressedImage":
        return decode_image(bytes(message.data), where)
    h, w, enc = int(message.height), int(message.width), str(message.encoding).lower()
    channels = {"mono8": 1, "8uc1": 1, "bgr8": 3, "rgb8": 3, "8uc3": 3, "bgra8": 4, "rgba8": 4}
    if enc not in channels:
        raise InputError(f"{where}: image encoding {message.encoding!r} is not supported")
    c = channels[enc]
    buf = np.frombuffer(bytes(message.data), np.uint8)
    step = int(message.step) or w * c
    if buf.size < h * step or step < w * c:
        raise InputError(f"{where}: image data holds {buf.size} bytes, expected {h * step}")
    img = buf[: h * step].reshape(h, step)[:, : w * c].reshape(h, w, c)
    if c == 1:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if enc.startswith("rgb"):
        img = img[..., [2, 1, 0]]
    return np.ascontiguousarray(img[..., :3])


class McapSource:
    """Images of one topic of an MCAP file (ROS 2 profile), decoded without ROS."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        topic: str,
        pose_topic: str | None = None,
    ) -> None:
        from mcap.exceptions import McapError

        self.path = Path(path)
        self.topic = topic
        self.pose_topic = pose_topic
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such MCAP file")
        try:
            channels = self._channels()
        except (McapError, OSError, ValueError, EOFError, KeyError) as exc:
            raise InputError(f"{self.path}: not a readable MCAP file ({exc})") from None
        if topic not in channels:
            have = ", ".join(sorted(channels)) or "none"
            raise InputError(f"{self.path}: no topic {topic!r} (topics: {have})")
        if channels[topic][0] not in IMAGE_SCHEMAS:
            raise InputError(
                f"{self.path}: topic {topic!r} is {channels[topic][0]}, not an image topic"
            )
        if pose_topic is not None:
            if pose_topic not in channels:
                raise InputError(f"{self.path}: no pose topic {pose_topic!r}")
            if channels[pose_topic][0] != POSE_SCHEMA:
                raise InputError(f"{self.path}: topic {pose_topic!r} is not {POSE_SCHEMA}")
        self.count = channels[topic][1]

    def _channels(self) -> dict[str, tuple[str, int]]:
        """``topic -> (schema name, message count)``."""
        from mcap.reader import make_reader

        with open(self.path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise ValueError("no summary section (a truncated recording?)")
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            out = {}
            for cid, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                out[ch.topic] = (schema.name if schema else "", int(counts.get(cid, 0)))
            return out

    def __len__(self) -> int:
        return self.count

    def _poses(self) -> list[tuple[float, Pose]]:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        out = []
        with open(self.path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, _, msg, ros in reader.iter_decoded_messages(
                topics=[self.pose_topic], log_time_order=True
            ):
                p, q = ros.pose.position, ros.pose.orientation
                yaw = yaw_from_quaternion_xyzw((q.x, q.y, q.z, q.w))
                out.append((_stamp(ros.header, msg.log_time), (p.x, p.y, p.z, yaw)))
        return out

    def __iter__(self) -> Iterator[Frame]:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        poses = self._poses() if self.pose_topic else []
        times = np.array([t for t, _ in poses])
        try:
            with open(self.path, "rb") as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                it = reader.iter_decoded_messages(topics=[self.topic], log_time_order=True)
                for i, (schema, _, msg, ros) in enumerate(it):
                    where = f"{self.path}: {self.topic} message {i}"
                    img = image_from_ros(ros, schema.name, where)
                    stamp = _stamp(ros.header, msg.log_time)
                    pose = None
                    if poses:
                        j = int(np.argmin(np.abs(times - stamp)))
                        pose = poses[j][1] if abs(times[j] - stamp) < 0.05 else None
                    yield Frame(i, stamp, img, pose, pose, f"{self.topic}#{i}")
        except (McapError, EOFError, ValueError, struct.error) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"{self.path}: truncated or corrupt MCAP ({exc})") from None


COMPRESSED_IMAGE_MSG = "std_msgs/Header header\nstring format\nuint8[] data\n"
IMAGE_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
)
POSE_STAMPED_MSG = "std_msgs/Header header\nPose pose\n"
_DEPS = {
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
}


def _definition(text: str, deps: Sequence[str]) -> str:
    sep = "=" * 80
    return text + "".join(f"\n{sep}\nMSG: {d}\n{_DEPS[d]}" for d in deps)


def write_image_bag(
    path: str | os.PathLike[str],
    frames: Sequence[tuple[float, bytes | NDArray[np.uint8], Pose | None]],
    topic: str = "/camera/image/compressed",
    pose_topic: str = "/ground_truth/pose",
    frame_id: str = "camera",
    raw: bool = False,
) -> Path:
    """Write ``(stamp, image, pose)`` frames as a ROS 2 MCAP bag, atomically.

    Images (JPEG/PNG bytes, or BGR arrays, encoded as JPEG) go out as
    ``sensor_msgs/msg/CompressedImage``, or with ``raw=True`` decoded as
    ``sensor_msgs/msg/Image`` (``bgr8``); poses, where given, as
    ``geometry_msgs/msg/PoseStamped`` on ``pose_topic`` with the same stamp.
    """
    from mcap_ros2.writer import Writer

    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp")
    deps_time = ["std_msgs/Header", "builtin_interfaces/Time"]
    with open(tmp, "wb") as f:
        w = Writer(f)
        compressed = w.register_msgdef(
            "sensor_msgs/msg/CompressedImage", _definition(COMPRESSED_IMAGE_MSG, deps_time)
        )
        raw_def = w.register_msgdef("sensor_msgs/msg/Image", _definition(IMAGE_MSG, deps_time))
        pose_def = w.register_msgdef(
            POSE_SCHEMA,
            _definition(
                POSE_STAMPED_MSG,
                [
                    *deps_time,
                    "geometry_msgs/Pose",
                    "geometry_msgs/Point",
                    "geometry_msgs/Quaternion",
                ],
            ),
        )
        for stamp, image, pose in frames:
            ns = round(stamp * 1e9)
            header = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame_id}
            if not raw and not isinstance(image, bytes | bytearray):
                image = cv2.imencode(".jpg", np.asarray(image, np.uint8))[1].tobytes()
            if raw and isinstance(image, bytes | bytearray):
                image = decode_image(bytes(image), "frame")
            if isinstance(image, bytes | bytearray):
                fmt = "png" if bytes(image[:4]) == b"\x89PNG" else "jpeg"
                msg = {"header": header, "format": fmt, "data": bytes(image)}
                w.write_message(topic, compressed, msg, log_time=ns, publish_time=ns)
            else:
                img = np.ascontiguousarray(image, dtype=np.uint8)
                h, wd = img.shape[:2]
                msg = {
                    "header": header,
                    "height": h,
                    "width": wd,
                    "encoding": "bgr8",
                    "is_bigendian": 0,
                    "step": wd * 3,
                    "data": img.tobytes(),
                }
                w.write_message(topic, raw_def, msg, log_time=ns, publish_time=ns)
            if pose is not None:
                x, y, z, yaw = pose
                q = dict(zip("xyzw", quaternion_xyzw_from_rpy(0.0, 0.0, yaw).tolist(), strict=True))
                pmsg = {
                    "header": {**header, "frame_id": "world"},
                    "pose": {"position": {"x": x, "y": y, "z": z}, "orientation": q},
                }
                w.write_message(pose_topic, pose_def, pmsg, log_time=ns, publish_time=ns)
        w.finish()
    os.replace(tmp, p)
    return p
