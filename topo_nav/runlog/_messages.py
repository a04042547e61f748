"""Records (``topo_nav.records``) to ROS 2 messages (plain dicts), topic by topic.

Pure functions: a record and the run's clock state in, ``(topic, type, message)``
triples out. Standard messages wherever one exists; ``topo_nav_msgs`` otherwise.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.rotations import quaternion_xyzw_from_rpy
from ..records import CycleRecord, EventRecord, KeyframeRecord, MapRecord, Record, WorldRecord
from ._image import encode_jpeg

# Topics. The standard-message ones open directly in rerun, Foxglove and ros2 bag.
TOPIC_IMAGE = "/camera/image/compressed"  #: sensor_msgs/msg/CompressedImage (jpeg)
TOPIC_FEATURES = "/camera/features"  #: topo_nav_msgs/msg/ImageFeatures
TOPIC_TF = "/tf"  #: tf2_msgs/msg/TFMessage, world -> base_link (ground truth)
TOPIC_POSE = "/ground_truth/pose"  #: geometry_msgs/msg/PoseStamped
TOPIC_TARGET_POSE = "/target/pose"  #: geometry_msgs/msg/PoseStamped, home / target node
TOPIC_CMD_VEL = "/cmd_vel"  #: geometry_msgs/msg/Twist, the commanded step per cycle time
TOPIC_ROSOUT = "/rosout"  #: rcl_interfaces/msg/Log, every event as text
TOPIC_HOMING = "/homing/state"  #: topo_nav_msgs/msg/HomingState
TOPIC_EVENTS = "/nav/events"  #: topo_nav_msgs/msg/NavEvent
TOPIC_KEYFRAMES = "/map/keyframes"  #: topo_nav_msgs/msg/Keyframe
TOPIC_MAP = "/map/graph"  #: topo_nav_msgs/msg/MapGraph
TOPIC_LANDMARKS = "/world/landmarks"  #: topo_nav_msgs/msg/Landmarks
TOPIC_WALLS = "/world/walls"  #: topo_nav_msgs/msg/Walls

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
CAMERA_FRAME = "camera"
NODE_NAME = "topo_nav"

#: ``rcl_interfaces/msg/Log`` levels by ``EventRecord.level``.
LOG_LEVELS = {"debug": 10, "info": 20, "warn": 30, "warning": 30, "error": 40, "fatal": 50}

Message = tuple[str, str, dict[str, Any]]


@dataclass
class RunClock:
    """Run-time bookkeeping shared by consecutive records.

    ``run_time`` never decreases: when a loop restarts its clock (a new trial), later
    stamps are shifted to continue after the last one.
    """

    offset: float = 0.0
    last: float = 0.0
    sequence: int = 0
    trial: int = 0
    last_cycle_stamp: float | None = None
    last_target: tuple[float, ...] | None = None

    def run_time(self, stamp: float) -> float:
        t = float(stamp) + self.offset
        if t < self.last:
            self.offset += self.last - t
            t = self.last
        self.last = t
        return t


def stamp_msg(t: float) -> dict[str, int]:
    """``builtin_interfaces/Time`` of ``t`` seconds."""
    ns = max(0, round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(t: float, frame_id: str) -> dict[str, Any]:
    return {"stamp": stamp_msg(t), "frame_id": frame_id}


def quaternion_from_pose(pose: tuple[float, ...]) -> dict[str, float]:
    """``geometry_msgs/Quaternion`` of a pose ``(x, y, z, yaw[, pitch, roll])``."""
    pitch = float(pose[4]) if len(pose) > 4 else 0.0
    roll = float(pose[5]) if len(pose) > 5 else 0.0
    q = quaternion_xyzw_from_rpy(roll, pitch, float(pose[3]))
    return dict(zip("xyzw", (float(v) for v in q), strict=True))


def _vec3(v: Any) -> dict[str, float]:
    a = [float(x) for x in np.asarray(v, dtype=float).ravel()[:3]]
    a += [0.0] * (3 - len(a))
    return {"x": a[0], "y": a[1], "z": a[2]}


def pose_msg(pose: tuple[float, ...]) -> dict[str, Any]:
    return {"position": _vec3(pose[:3]), "orientation": quaternion_from_pose(pose)}


def _pose_messages(t: float, pose: tuple[float, ...]) -> list[Message]:
    tf = {
        "header": header(t, WORLD_FRAME),
        "child_frame_id": BODY_FRAME,
        "transform": {"translation": _vec3(pose[:3]), "rotation": quaternion_from_pose(pose)},
    }
    return [
        (TOPIC_TF, "tf2_msgs/msg/TFMessage", {"transforms": [tf]}),
        (
            TOPIC_POSE,
            "geometry_msgs/msg/PoseStamped",
            {"header": header(t, WORLD_FRAME), "pose": pose_msg(pose)},
        ),
    ]


def _flat(a: Any, dtype: type = float) -> np.ndarray:
    if a is None:
        return np.zeros(0, dtype=dtype)
    return np.asarray(a, dtype=dtype).ravel()


def _image_messages(
    t: float, image_bgr: np.ndarray | None, kps: Any, matched: Any
) -> list[Message]:
    out: list[Message] = []
    if image_bgr is not None:
        out.append(
            (
                TOPIC_IMAGE,
                "sensor_msgs/msg/CompressedImage",
                {
                    "header": header(t, CAMERA_FRAME),
                    "format": "jpeg",
                    "data": encode_jpeg(image_bgr),
                },
            )
        )
    if kps is not None or matched is not None:
        out.append(
            (
                TOPIC_FEATURES,
                "topo_nav_msgs/msg/ImageFeatures",
                {
                    "header": header(t, CAMERA_FRAME),
                    "keypoints_px": _flat(kps),
                    "matched_px": _flat(matched),
                },
            )
        )
    return out


def json_default(value: Any) -> Any:
    """``json.dumps`` fallback: numpy values, paths, dataclasses, sets."""
    import dataclasses
    from pathlib import PurePath

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, PurePath):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, set | frozenset):
        return sorted(value, key=str)
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    return str(value)


def _cycle(rec: CycleRecord, clock: RunClock, t: float) -> list[Message]:
    dim = int(np.asarray(rec.homing_vector).size) or 2
    bearings = np.asarray(rec.bearings, dtype=float) if rec.bearings is not None else None
    state = {
        "header": header(t, BODY_FRAME),
        "sequence": clock.sequence,
        "trial": clock.trial,
        "cycle": int(rec.cycle),
        "target_node": rec.target_node or "",
        "matches": int(rec.matches),
        "inliers": int(rec.inliers),
        "errors_rad": _flat(rec.errors_rad),
        "rms_error_rad": float(rec.rms_error_rad),
        "homing_vector": _flat(rec.homing_vector),
        "step": _flat(rec.step),
        "distance_to_goal": math.nan if rec.distance_to_goal is None else rec.distance_to_goal,
        "dim": dim,
        "bearings": np.zeros(0) if bearings is None else bearings.ravel(),
        "landmark_ids": _flat(rec.landmark_ids, int),
    }
    clock.sequence += 1
    dt = 1.0
    if clock.last_cycle_stamp is not None and rec.stamp > clock.last_cycle_stamp:
        dt = rec.stamp - clock.last_cycle_stamp
    clock.last_cycle_stamp = rec.stamp
    out: list[Message] = [(TOPIC_HOMING, "topo_nav_msgs/msg/HomingState", state)]
    out.append(
        (
            TOPIC_CMD_VEL,
            "geometry_msgs/msg/Twist",
            {"linear": _vec3(np.asarray(rec.step, dtype=float) / dt), "angular": _vec3([])},
        )
    )
    if rec.pose is not None:
        out += _pose_messages(t, rec.pose)
    if rec.home_pose is not None and tuple(rec.home_pose) != clock.last_target:
        clock.last_target = tuple(rec.home_pose)
        out.append(
            (
                TOPIC_TARGET_POSE,
                "geometry_msgs/msg/PoseStamped",
                {"header": header(t, WORLD_FRAME), "pose": pose_msg(rec.home_pose)},
            )
        )
    out += _image_messages(t, rec.image_bgr, rec.keypoints_px, rec.matched_px)
    return out


def _event(rec: EventRecord, clock: RunClock, t: float) -> list[Message]:
    if rec.kind == "trial_start":
        clock.trial = int(rec.data.get("trial", clock.trial + (clock.sequence > 0)))
        clock.last_cycle_stamp = None
        clock.last_target = None
    data = json.dumps(rec.data, default=json_default, sort_keys=True)
    log = {
        "stamp": stamp_msg(t),
        "level": LOG_LEVELS.get(rec.level, 20),
        "name": NODE_NAME,
        "msg": f"[{rec.kind}] {rec.text}",
        "file": "",
        "function": rec.kind,
        "line": 0,
    }
    nav = {
        "header": header(t, WORLD_FRAME),
        "kind": rec.kind,
        "level": rec.level,
        "text": rec.text,
        "data_json": data,
    }
    return [
        (TOPIC_ROSOUT, "rcl_interfaces/msg/Log", log),
        (TOPIC_EVENTS, "topo_nav_msgs/msg/NavEvent", nav),
    ]


def _keyframe(rec: KeyframeRecord, clock: RunClock, t: float) -> list[Message]:
    msg = {
        "header": header(t, BODY_FRAME),
        "frame": int(rec.frame),
        "is_keyframe": bool(rec.is_keyframe),
        "node": rec.node or "",
        "matches": int(rec.matches),
        "inliers": int(rec.inliers),
        "rms_error_rad": float(rec.rms_error_rad),
        "reason": rec.reason,
        "has_pose": rec.pose is not None,
        "pose": [float(v) for v in rec.pose[:4]] if rec.pose is not None else [0.0] * 4,
    }
    out: list[Message] = [(TOPIC_KEYFRAMES, "topo_nav_msgs/msg/Keyframe", msg)]
    if rec.pose is not None:
        out += _pose_messages(t, rec.pose)
    out += _image_messages(t, rec.image_bgr, rec.keypoints_px, None)
    return out


def _map(rec: MapRecord, t: float) -> list[Message]:
    posed = [n for n in rec.node_ids if n in rec.node_poses]
    msg = {
        "header": header(t, WORLD_FRAME),
        "node_ids": list(rec.node_ids),
        "posed_nodes": posed,
        "node_poses": [float(v) for n in posed for v in rec.node_poses[n][:4]],
        "edge_from": [str(a) for a, _ in rec.edges],
        "edge_to": [str(b) for _, b in rec.edges],
        "loop_closure_from": [str(a) for a, _ in rec.loop_closures],
        "loop_closure_to": [str(b) for _, b in rec.loop_closures],
    }
    return [(TOPIC_MAP, "topo_nav_msgs/msg/MapGraph", msg)]


def _world(rec: WorldRecord, t: float) -> list[Message]:
    out: list[Message] = []
    if rec.landmarks is not None:
        pts = np.asarray(rec.landmarks, dtype=float)
        msg = {
            "header": header(t, WORLD_FRAME),
            "world": rec.name,
            "dim": int(rec.dim),
            "points": [_vec3(p) for p in pts],
        }
        out.append((TOPIC_LANDMARKS, "topo_nav_msgs/msg/Landmarks", msg))
    if rec.walls_xy is not None:
        walls = np.asarray(rec.walls_xy, dtype=float).reshape(-1, 2, 2)
        msg = {
            "header": header(t, WORLD_FRAME),
            "world": rec.name,
            "dim": int(rec.dim),
            "height": float(rec.wall_height),
            "starts": [_vec3(w[0]) for w in walls],
            "ends": [_vec3(w[1]) for w in walls],
        }
        out.append((TOPIC_WALLS, "topo_nav_msgs/msg/Walls", msg))
    return out


def messages_from_record(record: Record, clock: RunClock) -> tuple[float, list[Message]]:
    """The run time of ``record`` and the messages that carry it."""
    if isinstance(record, CycleRecord):
        t = clock.run_time(record.stamp)
        return t, _cycle(record, clock, t)
    if isinstance(record, EventRecord):
        t = clock.run_time(record.stamp)
        return t, _event(record, clock, t)
    if isinstance(record, KeyframeRecord):
        t = clock.run_time(record.stamp)
        return t, _keyframe(record, clock, t)
    if isinstance(record, MapRecord):
        return clock.last, _map(record, clock.last)
    if isinstance(record, WorldRecord):
        return clock.last, _world(record, clock.last)
    raise TypeError(f"not a run record: {type(record).__name__}")
