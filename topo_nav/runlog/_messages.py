"""Records (``topo_nav.records``) to ROS 2 messages (plain dicts), topic by topic.

Pure functions: a record and the run's clock state in, ``(topic, type, message)``
triples out. Standard messages wherever one exists; ``topo_nav_msgs`` otherwise.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ..records import CycleRecord, EventRecord, KeyframeRecord, MapRecord, Record, WorldRecord
from ..ros2.cdr import Encoded, Packed, Stamped, encode
from ..ros2.topics import (
    TOPIC_ANNOTATIONS,
    TOPIC_CAMERA_INFO,
    TOPIC_CLOCK,
    TOPIC_CMD_VEL,
    TOPIC_EVENTS,
    TOPIC_FEATURES,
    TOPIC_HOMING,
    TOPIC_IMAGE,
    TOPIC_KEYFRAMES,
    TOPIC_LANDMARKS,
    TOPIC_MAP,
    TOPIC_MAP_MARKERS,
    TOPIC_MAP_POINTS,
    TOPIC_ODOM,
    TOPIC_PATH,
    TOPIC_PATH_POINTS,
    TOPIC_PLAN,
    TOPIC_POSE,
    TOPIC_ROSOUT,
    TOPIC_ROUTE_MARKERS,
    TOPIC_TARGET_POSE,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    TOPIC_WALLS,
    TOPIC_WORLD_MARKERS,
    TOPIC_WORLD_POINTS,
)
from . import _standard as std
from ._clock import LogSetup, RunClock, header, stamp_msg
from ._geometry import pose_msg, vec3
from .jpeg import encode_jpeg

WORLD_FRAME = "world"
ODOM_FRAME = "odom"
BODY_FRAME = "base_link"
CAMERA_FRAME = "camera"
NODE_NAME = "topo_nav"
#: Run time between two publications of the driven path (and one at the end).
PATH_PERIOD_S = 1.0

#: ``rcl_interfaces/msg/Log`` levels by ``EventRecord.level``.
LOG_LEVELS = {"debug": 10, "info": 20, "warn": 30, "warning": 30, "error": 40, "fatal": 50}

Message = tuple[str, str, dict[str, Any]]


def _pose_messages(ns: int, pose: tuple[float, ...]) -> list[Message]:
    head = header(ns, WORLD_FRAME)
    p = pose_msg(pose)
    stamped = Encoded("geometry_msgs/PoseStamped", {"header": head, "pose": p})
    tf = {
        "header": head,
        "child_frame_id": BODY_FRAME,
        "transform": {"translation": p["position"], "rotation": p["orientation"]},
    }
    return [
        (TOPIC_TF, "tf2_msgs/msg/TFMessage", {"transforms": [tf]}),
        (TOPIC_POSE, "geometry_msgs/msg/PoseStamped", stamped),
    ]


def _flat(a: Any, dtype: type = float) -> np.ndarray:
    if a is None:
        return np.zeros(0, dtype=dtype)
    return np.asarray(a, dtype=dtype).ravel()


def _image_messages(
    ns: int, clock: RunClock, image_bgr: np.ndarray | None, kps: Any, matched: Any
) -> list[Message]:
    out: list[Message] = []
    head = header(ns, CAMERA_FRAME)
    if image_bgr is not None:
        data = encode_jpeg(image_bgr)
        out.append(
            (
                TOPIC_IMAGE,
                "sensor_msgs/msg/CompressedImage",
                {"header": head, "format": "jpeg", "data": data},
            )
        )
        h, w = image_bgr.shape[:2]
        if (
            clock.camera_info is None
            or clock.camera_info["width"] != w
            or (clock.camera_info["height"] != h)
        ):
            info = std.camera_info(head, w, h, clock.setup.camera)
            clock.camera_info = Stamped(info, encode("sensor_msgs/msg/CameraInfo", info))
        info = Stamped({**clock.camera_info, "header": head}, clock.camera_info.template)
        out.append((TOPIC_CAMERA_INFO, "sensor_msgs/msg/CameraInfo", info))
    if kps is not None or matched is not None:
        out.append(
            (
                TOPIC_FEATURES,
                "topo_nav_msgs/msg/ImageFeatures",
                {"header": head, "keypoints_px": _flat(kps), "matched_px": _flat(matched)},
            )
        )
        notes = std.image_annotations(head["stamp"], kps, matched)
        out.append((TOPIC_ANNOTATIONS, "foxglove_msgs/msg/ImageAnnotations", notes))
    return out


def _static(ns: int, clock: RunClock) -> list[Message]:
    """``/tf_static`` ``base_link -> camera``, once: the camera at the body's origin
    (the simulated pose is the camera's), turned by the model's ``body_from_camera``."""
    if clock.static_sent:
        return []
    clock.static_sent = True
    q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    R = getattr(clock.setup.camera, "body_from_camera", None)
    if R is not None:
        q = dict(
            zip(
                "xyzw",
                (float(v) for v in std.quaternion_xyzw_from_matrix(np.asarray(R))),
                strict=True,
            )
        )
    tf = {
        "header": header(ns, BODY_FRAME),
        "child_frame_id": CAMERA_FRAME,
        "transform": {"translation": vec3([]), "rotation": q},
    }
    return [(TOPIC_TF_STATIC, "tf2_msgs/msg/TFMessage", {"transforms": [tf]})]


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


def _twists(rec: CycleRecord, clock: RunClock, ns: int) -> list[Message]:
    """``/cmd_vel`` of this cycle: the Twist the robot published (``rec.cmd_vel``), or
    else its step over the cycle time.

    Without a configured cycle time the first cycle's step waits for the second
    cycle's stamp (it is written then, stamped with its own log time).
    """
    setup = clock.setup
    dt = setup.cycle_time
    if dt is None and clock.last_cycle_stamp is not None and rec.stamp > clock.last_cycle_stamp:
        dt = rec.stamp - clock.last_cycle_stamp
    clock.last_cycle_stamp = rec.stamp
    step = np.asarray(rec.step, dtype=float)
    published = getattr(rec, "cmd_vel", None)
    if published is not None:
        out = _twists_held(clock, dt) if dt is not None else []
        return [*out, (TOPIC_CMD_VEL, "geometry_msgs/msg/Twist", std.twist_of(published))]
    if dt is None:
        clock.pending_twist = (ns, step)
        return []
    out = _twists_held(clock, dt)
    out.append((TOPIC_CMD_VEL, "geometry_msgs/msg/Twist", _twist(step, dt, setup)))
    return out


def _twists_held(clock: RunClock, dt: float) -> list[Message]:
    """The held first Twist, if any, now that the cycle time ``dt`` is known."""
    if clock.pending_twist is None:
        return []
    at, held = clock.pending_twist
    clock.pending_twist = None
    twist = _twist(held, dt, clock.setup)
    return [(f"{TOPIC_CMD_VEL}@{at}", "geometry_msgs/msg/Twist", twist)]


def _twist(step: np.ndarray, dt: float, setup: LogSetup) -> dict[str, Any]:
    return std.twist(step, dt, setup.kinematics, setup.max_turn_rad)


def _odometry(ns: int, odom: tuple[float, ...], twist: dict[str, Any] | None) -> Message:
    msg = {
        "header": header(ns, ODOM_FRAME),
        "child_frame_id": BODY_FRAME,
        "pose": {"pose": pose_msg(odom), "covariance": np.zeros(36)},
        "twist": {"twist": twist or {}, "covariance": np.zeros(36)},
    }
    return (TOPIC_ODOM, "nav_msgs/msg/Odometry", msg)


def _path_messages(clock: RunClock, ns: int, force: bool = False) -> list[Message]:
    """The driven path so far (``nav_msgs/Path`` and a PointCloud2 of it), every
    :data:`PATH_PERIOD_S` of run time and, with ``force``, whenever it grew."""
    n = len(clock.path)
    if n == 0 or n == clock.path_sent_n:
        return []
    due = clock.path_sent_t is None or clock.last - clock.path_sent_t >= PATH_PERIOD_S
    if not (due or force):
        return []
    clock.path_sent_t, clock.path_sent_n = clock.last, n
    head = header(ns, WORLD_FRAME)
    data = None if clock.path_cdr is None else bytes(clock.path_cdr)
    path = {"header": head, "poses": Packed(data, list(clock.path))}
    pts = np.frombuffer(clock.path_xyz, dtype="<f4").reshape(-1, 3)
    return [
        (TOPIC_PATH, "nav_msgs/msg/Path", path),
        (TOPIC_PATH_POINTS, "sensor_msgs/msg/PointCloud2", std.point_cloud(head, pts)),
    ]


def _cycle(rec: CycleRecord, clock: RunClock, t: float) -> list[Message]:
    ns = clock.ns(t)
    dim = int(np.asarray(rec.homing_vector).size) or 2
    bearings = np.asarray(rec.bearings, dtype=float) if rec.bearings is not None else None
    state = {
        "header": header(ns, BODY_FRAME),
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
    out: list[Message] = [(TOPIC_HOMING, "topo_nav_msgs/msg/HomingState", state)]
    twists = _twists(rec, clock, ns)
    out += twists
    odometry = getattr(rec, "odometry", None)
    if odometry is not None:
        out.append(_odometry(ns, odometry, twists[-1][2] if twists else None))
    if rec.pose is not None:
        poses = _pose_messages(ns, rec.pose)
        out += poses
        stamped = poses[1][2]  # the PoseStamped: one more pose of the driven path
        xyz = stamped["pose"]["position"]
        clock.add_to_path(stamped, stamped.element(), (xyz["x"], xyz["y"], xyz["z"]))
        out += _path_messages(clock, ns)
    if rec.home_pose is not None and tuple(rec.home_pose) != clock.last_target:
        clock.last_target = tuple(rec.home_pose)
        out.append(
            (
                TOPIC_TARGET_POSE,
                "geometry_msgs/msg/PoseStamped",
                {"header": header(ns, WORLD_FRAME), "pose": pose_msg(rec.home_pose)},
            )
        )
    out += _image_messages(ns, clock, rec.image_bgr, rec.keypoints_px, rec.matched_px)
    return out


def _event(rec: EventRecord, clock: RunClock, t: float) -> list[Message]:
    ns = clock.ns(t)
    out: list[Message] = []
    if rec.kind == "trial_start":
        out += _path_messages(clock, ns, force=True)
        clock.trial = int(rec.data.get("trial", clock.trial + (clock.sequence > 0)))
        clock.last_cycle_stamp = None
        clock.last_target = None
        clock.pending_twist = None
        clock.clear_path()
    if rec.kind == "run_start":
        clock.goal = None if rec.data.get("goal") is None else str(rec.data["goal"])
        clock.start_node = None if rec.data.get("start") is None else str(rec.data["start"])
    route = rec.data.get("route")
    if isinstance(route, list) and [str(n) for n in route] != clock.route:
        out += _route(clock, ns, [str(n) for n in route])
    data = json.dumps(rec.data, default=json_default, sort_keys=True)
    log = {
        "stamp": stamp_msg(ns),
        "level": LOG_LEVELS.get(rec.level, 20),
        "name": NODE_NAME,
        "msg": f"[{rec.kind}] {rec.text}",
        "file": "",
        "function": rec.kind,
        "line": 0,
    }
    nav = {
        "header": header(ns, WORLD_FRAME),
        "kind": rec.kind,
        "level": rec.level,
        "text": rec.text,
        "data_json": data,
    }
    return [
        *out,
        (TOPIC_ROSOUT, "rcl_interfaces/msg/Log", log),
        (TOPIC_EVENTS, "topo_nav_msgs/msg/NavEvent", nav),
    ]


def _route(clock: RunClock, ns: int, route: list[str]) -> list[Message]:
    """The planned route, on the first plan and on every replan: ``/plan`` (a Path
    through the nodes' taught poses) and ``/route/markers`` with start and goal."""
    first = not clock.route
    clock.route = route
    if first and clock.start_node is None and route:
        clock.start_node = route[0]
    at = clock.node_at
    poses = [(ns, pose_msg(at[n])) for n in route if n in at]
    head = header(ns, WORLD_FRAME)
    plan = {"header": head, "poses": std.poses_array(lambda k: header(k, WORLD_FRAME), poses)}
    start = at.get(clock.start_node) if clock.start_node is not None else None
    goal = at.get(clock.goal) if clock.goal is not None else None
    markers = std.route_markers(head, [at[n] for n in route if n in at], start, goal)
    return [
        (TOPIC_PLAN, "nav_msgs/msg/Path", plan),
        (TOPIC_ROUTE_MARKERS, "visualization_msgs/msg/MarkerArray", {"markers": markers}),
    ]


def _keyframe(rec: KeyframeRecord, clock: RunClock, t: float) -> list[Message]:
    ns = clock.ns(t)
    msg = {
        "header": header(ns, BODY_FRAME),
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
        out += _pose_messages(ns, rec.pose)
    out += _image_messages(ns, clock, rec.image_bgr, rec.keypoints_px, None)
    return out


def _map(rec: MapRecord, clock: RunClock, ns: int) -> list[Message]:
    posed = [n for n in rec.node_ids if n in rec.node_poses]
    msg = {
        "header": header(ns, WORLD_FRAME),
        "node_ids": list(rec.node_ids),
        "posed_nodes": posed,
        "node_poses": [float(v) for n in posed for v in rec.node_poses[n][:4]],
        "edge_from": [str(a) for a, _ in rec.edges],
        "edge_to": [str(b) for _, b in rec.edges],
        "loop_closure_from": [str(a) for a, _ in rec.loop_closures],
        "loop_closure_to": [str(b) for _, b in rec.loop_closures],
    }
    where = {str(n): tuple(float(v) for v in rec.node_poses[n]) for n in posed}
    clock.node_at = where
    head = header(ns, WORLD_FRAME)
    edges = [(str(a), str(b)) for a, b in rec.edges]
    loops = [(str(a), str(b)) for a, b in rec.loop_closures]
    markers = std.map_markers(head, where, edges, loops)
    nodes = np.array([[p[0], p[1], p[2]] for p in where.values()]).reshape(-1, 3)
    cloud = np.concatenate([nodes, std.sample_segments(std.segments(where, edges + loops))])
    return [
        (TOPIC_MAP, "topo_nav_msgs/msg/MapGraph", msg),
        (TOPIC_MAP_MARKERS, "visualization_msgs/msg/MarkerArray", {"markers": markers}),
        (TOPIC_MAP_POINTS, "sensor_msgs/msg/PointCloud2", std.point_cloud(head, cloud)),
    ]


def _world(rec: WorldRecord, ns: int) -> list[Message]:
    out: list[Message] = []
    head = header(ns, WORLD_FRAME)
    pts = None
    walls = None
    if rec.landmarks is not None:
        pts = np.asarray(rec.landmarks, dtype=float)
        msg = {
            "header": head,
            "world": rec.name,
            "dim": int(rec.dim),
            "points": [vec3(p) for p in pts],
        }
        out.append((TOPIC_LANDMARKS, "topo_nav_msgs/msg/Landmarks", msg))
    if rec.walls_xy is not None:
        w = np.asarray(rec.walls_xy, dtype=float).reshape(-1, 2, 2)
        starts = np.column_stack([w[:, 0], np.zeros(len(w))])
        ends = np.column_stack([w[:, 1], np.zeros(len(w))])
        walls = (starts, ends, float(rec.wall_height))
        msg = {
            "header": head,
            "world": rec.name,
            "dim": int(rec.dim),
            "height": float(rec.wall_height),
            "starts": [vec3(p) for p in starts],
            "ends": [vec3(p) for p in ends],
        }
        out.append((TOPIC_WALLS, "topo_nav_msgs/msg/Walls", msg))
    if not out:
        return out
    markers = std.world_markers(head, walls, pts)
    out.append((TOPIC_WORLD_MARKERS, "visualization_msgs/msg/MarkerArray", {"markers": markers}))
    cloud = [m_["points"] for m_ in markers if m_["ns"] == "landmarks"]
    if walls is not None:  # the walls' foot and top edges, sampled
        up = np.array([0.0, 0.0, walls[2]])
        ends = np.stack([walls[0], walls[1]], axis=1)
        cloud += [std.sample_segments(ends), std.sample_segments(ends + up)]
    out.append(
        (
            TOPIC_WORLD_POINTS,
            "sensor_msgs/msg/PointCloud2",
            std.point_cloud(head, np.concatenate(cloud)),
        )
    )
    return out


def messages_from_record(record: Record, clock: RunClock) -> tuple[int, list[Message]]:
    """The log time (ns) of ``record`` and the messages that carry it.

    A topic ``TOPIC@NS`` marks a message that belongs to the earlier log time ``NS``
    (a held first Twist): the writer writes it on ``TOPIC`` at that time.
    """
    if isinstance(record, CycleRecord | EventRecord | KeyframeRecord):
        t = clock.run_time(record.stamp)
        ns = clock.ns(t)
        out: list[Message] = []
        if not isinstance(record, EventRecord):  # a cycle or a frame: the robot moves
            out += _static(ns, clock)
            if clock.simulated:
                out.append((TOPIC_CLOCK, "rosgraph_msgs/msg/Clock", {"clock": stamp_msg(ns)}))
        if isinstance(record, CycleRecord):
            out += _cycle(record, clock, t)
        elif isinstance(record, EventRecord):
            out += _event(record, clock, t)
        else:
            out += _keyframe(record, clock, t)
        return ns, out
    ns = clock.ns(clock.last)
    if isinstance(record, MapRecord):
        return ns, _map(record, clock, ns)
    if isinstance(record, WorldRecord):
        return ns, _world(record, ns)
    raise TypeError(f"not a run record: {type(record).__name__}")


def finish_messages(clock: RunClock) -> tuple[int, list[Message]]:
    """What the log writes when it closes: the whole driven path, if it grew since."""
    ns = clock.ns(clock.last)
    return ns, _path_messages(clock, ns, force=True)
