"""Standard ROS 2 messages that Foxglove, RViz and rerun show as they are.

Pure builders (plain dicts, numpy arrays where the CDR encoder takes them in one go):

- ``visualization_msgs/MarkerArray`` of the map graph, the walls and landmarks, and the
  route with its start and goal (Foxglove's and RViz's 3D panels);
- ``sensor_msgs/PointCloud2`` of the same geometry, because rerun's own MCAP loader
  turns PointCloud2 (not markers or paths) into 3-D points;
- ``nav_msgs/Path``, ``nav_msgs/Odometry``, ``sensor_msgs/CameraInfo``,
  ``foxglove_msgs/ImageAnnotations`` and the Twist of a step.

Frames: ``world`` (the map and ground truth), ``odom`` (the robot's own odometry),
``base_link`` (REP 103 body: x forward, y left, z up) and ``camera``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

# Marker types and colours (RGBA in [0, 1]; the same palette as ``topo-nav replay``).
SPHERE, LINE_STRIP, LINE_LIST, SPHERE_LIST, TEXT, TRIANGLE_LIST = 2, 4, 5, 7, 9, 11
POINTS_ANNOTATION = 1
NODE = (0.78, 0.78, 1.0, 1.0)
EDGE = (0.47, 0.47, 0.78, 1.0)
LOOP = (0.31, 0.78, 0.78, 1.0)
ROUTE = (1.0, 0.31, 0.78, 1.0)
START = (0.2, 0.85, 0.3, 1.0)
GOAL = (0.95, 0.25, 0.2, 1.0)
WALL = (0.59, 0.63, 0.71, 0.6)
LANDMARK = (0.67, 0.67, 0.67, 1.0)
KEYPOINT = (1.0, 0.9, 0.31, 1.0)
MATCHED = (0.24, 1.0, 0.47, 1.0)
#: Points per metre when geometry is sampled into a PointCloud2 (map edges, walls).
CLOUD_DENSITY = 20.0


def color(c: Sequence[float]) -> dict[str, float]:
    return dict(zip("rgba", (float(v) for v in c), strict=True))


def marker(
    head: dict[str, Any],
    ns: str,
    mid: int,
    kind: int,
    rgba: Sequence[float],
    scale: float,
    points: np.ndarray | None = None,
    *,
    at: Sequence[float] | None = None,
    text: str = "",
) -> dict[str, Any]:
    """One ``visualization_msgs/Marker`` (action ADD, lifetime 0 = forever).

    ``scale`` is the line width or sphere diameter in metres; ``points`` ``(n, 3)``;
    ``at`` the marker's position (a single sphere or a text).
    """
    pose = {"position": dict(zip("xyz", (float(v) for v in (at or (0.0, 0.0, 0.0))), strict=True))}
    return {
        "header": head,
        "ns": ns,
        "id": int(mid),
        "type": kind,
        "action": 0,
        "pose": pose,
        "scale": {"x": scale, "y": scale, "z": scale},
        "color": color(rgba),
        "points": np.zeros((0, 3)) if points is None else np.asarray(points, float).reshape(-1, 3),
        "text": text,
    }


def _xyz(p: Sequence[float]) -> list[float]:
    return [float(p[0]), float(p[1]), float(p[2]) if len(p) > 2 else 0.0]


def segments(where: dict[str, Sequence[float]], pairs: Sequence[tuple[str, str]]) -> np.ndarray:
    """``(2 E, 3)`` end points of the pairs whose both nodes have a position."""
    pts = [_xyz(where[x]) for a, b in pairs if a in where and b in where for x in (a, b)]
    return np.asarray(pts, dtype=float).reshape(-1, 3)


def map_markers(
    head: dict[str, Any],
    where: dict[str, Sequence[float]],
    edges: Sequence[tuple[str, str]],
    loops: Sequence[tuple[str, str]],
) -> list[dict[str, Any]]:
    """The map graph: ``nodes`` (SPHERE_LIST), ``edges`` and ``loop_closures``
    (LINE_LIST, two points per edge) and one ``labels`` text per posed node."""
    names = list(where)
    nodes = np.asarray([_xyz(where[n]) for n in names], dtype=float).reshape(-1, 3)
    out = [
        marker(head, "nodes", 0, SPHERE_LIST, NODE, 0.12, nodes),
        marker(head, "edges", 0, LINE_LIST, EDGE, 0.02, segments(where, edges)),
        marker(head, "loop_closures", 0, LINE_LIST, LOOP, 0.02, segments(where, loops)),
    ]
    for i, n in enumerate(names):
        p = _xyz(where[n])
        out.append(
            marker(head, "labels", i, TEXT, NODE, 0.15, at=(p[0], p[1], p[2] + 0.15), text=n)
        )
    return out


def wall_triangles(starts: np.ndarray, ends: np.ndarray, height: float) -> np.ndarray:
    """``(6 W, 3)``: each wall from the floor to ``height`` as two triangles."""
    a, b = np.asarray(starts, float).reshape(-1, 3), np.asarray(ends, float).reshape(-1, 3)
    up = np.array([0.0, 0.0, max(float(height), 0.05)])
    return np.stack([a, b, b + up, a, b + up, a + up], axis=1).reshape(-1, 3)


def world_markers(
    head: dict[str, Any],
    walls: tuple[np.ndarray, np.ndarray, float] | None,
    landmarks: np.ndarray | None,
) -> list[dict[str, Any]]:
    """Walls (``walls``, a TRIANGLE_LIST) and landmarks (``landmarks``, SPHERE_LIST)."""
    out = []
    if walls is not None:
        out.append(marker(head, "walls", 0, TRIANGLE_LIST, WALL, 1.0, wall_triangles(*walls)))
    if landmarks is not None:
        pts = np.zeros((len(landmarks), 3))
        lm = np.asarray(landmarks, float).reshape(len(landmarks), -1)
        pts[:, : min(3, lm.shape[1])] = lm[:, :3]
        out.append(marker(head, "landmarks", 0, SPHERE_LIST, LANDMARK, 0.05, pts))
    return out


def route_markers(
    head: dict[str, Any],
    route: Sequence[Sequence[float]],
    start: Sequence[float] | None,
    goal: Sequence[float] | None,
) -> list[dict[str, Any]]:
    """The planned route (``route``, LINE_STRIP through its nodes) and a ``start`` and
    a ``goal`` sphere, each with its text label."""
    pts = np.asarray([_xyz(p) for p in route], dtype=float).reshape(-1, 3)
    out = [marker(head, "route", 0, LINE_STRIP, ROUTE, 0.05, pts)]
    for mid, (name, p, rgba) in enumerate((("start", start, START), ("goal", goal, GOAL))):
        if p is None:
            continue
        q = _xyz(p)
        out.append(marker(head, name, 0, SPHERE, rgba, 0.3, at=q))
        out.append(
            marker(
                head,
                f"{name}/label",
                mid,
                TEXT,
                rgba,
                0.25,
                at=(q[0], q[1], q[2] + 0.35),
                text=name,
            )
        )
    return out


def point_cloud(head: dict[str, Any], points: np.ndarray) -> dict[str, Any]:
    """``sensor_msgs/PointCloud2`` of ``(n, 3)`` points: float32 x, y, z, unorganised."""
    pts = np.ascontiguousarray(np.asarray(points, dtype="<f4").reshape(-1, 3))
    fields = [
        {"name": name, "offset": 4 * i, "datatype": 7, "count": 1} for i, name in enumerate("xyz")
    ]
    return {
        "header": head,
        "height": 1,
        "width": len(pts),
        "fields": fields,
        "is_bigendian": False,
        "point_step": 12,
        "row_step": 12 * len(pts),
        "data": pts.tobytes(),
        "is_dense": True,
    }


def sample_segments(ends: np.ndarray, density: float = CLOUD_DENSITY) -> np.ndarray:
    """Points along each segment of ``ends`` ``(2 S, 3)``, ``density`` per metre."""
    e = np.asarray(ends, dtype=float).reshape(-1, 2, 3)
    out = []
    for a, b in e:
        n = max(2, math.ceil(float(np.linalg.norm(b - a)) * density) + 1)
        out.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return np.concatenate(out) if out else np.zeros((0, 3))


def poses_array(head_of: Any, poses: Sequence[Any]) -> list[dict[str, Any]]:
    """``geometry_msgs/PoseStamped[]`` from ``(stamp_ns, pose_msg)`` pairs."""
    return [{"header": head_of(ns), "pose": pose} for ns, pose in poses]


def twist(step: np.ndarray, dt: float, kinematics: str, max_turn_rad: float) -> dict[str, Any]:
    """The ``geometry_msgs/Twist`` (m/s, rad/s) that makes ``step`` in ``dt`` seconds.

    The same law as :mod:`topo_nav.sim.kinematics`: a ``unicycle`` turns toward the
    step by at most ``max_turn_rad`` and drives ``|step| cos(remaining error)``
    forward, so its Twist is ``linear.x`` and ``angular.z`` only; a ``flyer``
    translates by the step (``linear.x/y/z``) and yaws toward its horizontal part
    (``angular.z``); a ``holonomic`` robot translates (``linear.x/y[/z]``).
    """
    s = [float(c) for c in np.ravel(step)[:3]]
    s += [0.0] * (3 - len(s))
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    if kinematics == "holonomic":
        return {"linear": {"x": s[0] / dt, "y": s[1] / dt, "z": s[2] / dt}, "angular": zero}
    length = math.hypot(s[0], s[1])
    error = math.atan2(s[1], s[0]) if length > 0 else 0.0
    turn = min(max(error, -max_turn_rad), max_turn_rad)
    if kinematics == "unicycle":
        forward = length * max(0.0, math.cos(error - turn))
        return {
            "linear": {"x": forward / dt, "y": 0.0, "z": 0.0},
            "angular": {**zero, "z": turn / dt},
        }
    linear = {"x": s[0] / dt, "y": s[1] / dt, "z": s[2] / dt}
    return {"linear": linear, "angular": {**zero, "z": turn / dt}}


def twist_of(values: Sequence[float]) -> dict[str, Any]:
    """``geometry_msgs/Twist`` of ``(vx, vy, vz, wx, wy, wz)`` (m/s, rad/s)."""
    v = [float(x) for x in values]
    if len(v) != 6:
        raise ValueError(f"a Twist needs 6 values (vx, vy, vz, wx, wy, wz), got {len(v)}")
    return {
        "linear": {"x": v[0], "y": v[1], "z": v[2]},
        "angular": {"x": v[3], "y": v[4], "z": v[5]},
    }


def camera_info(head: dict[str, Any], width: int, height: int, camera: Any) -> dict[str, Any]:
    """``sensor_msgs/CameraInfo`` of a ``topo_nav.vision.camera`` model.

    Pinhole: ``plumb_bob`` (5 coefficients) or ``rational_polynomial`` (8, or OpenCV's
    12 and 14 with the thin-prism and tilt terms, in OpenCV's order); fisheye:
    ``equidistant`` (k1..k4); equirectangular: ``equirectangular`` with ``K`` in pixels
    per radian (``fx = width / 2 pi``, ``fy = height / pi``, centre at the image centre).
    Without a model the camera is "uncalibrated": ``K``, ``D``, ``R``, ``P`` zero, as
    the message's definition asks.
    """
    K = np.zeros((3, 3))
    D: list[float] = []
    model = ""
    name = type(camera).__name__ if camera is not None else ""
    if name == "Equirectangular":
        model = "equirectangular"
        K = np.array(
            [[width / (2 * math.pi), 0, width / 2], [0, height / math.pi, height / 2], [0, 0, 1]]
        )
    elif camera is not None and hasattr(camera, "K"):
        K = np.asarray(camera.K, dtype=float)
        D = [float(v) for v in np.asarray(getattr(camera, "D", ()), dtype=float).ravel()]
        if name == "Fisheye":
            model = "equidistant"
        else:
            model = "plumb_bob" if len(D) <= 5 else "rational_polynomial"
            D = (D + [0.0] * 5)[:5] if len(D) < 5 else D
    R = np.eye(3) if model else np.zeros((3, 3))
    P = np.hstack([K, np.zeros((3, 1))])
    return {
        "header": head,
        "height": int(height),
        "width": int(width),
        "distortion_model": model,
        "d": D,
        "k": K.ravel(),
        "r": R.ravel(),
        "p": P.ravel(),
    }


def image_annotations(
    stamp: dict[str, int], keypoints: np.ndarray | None, matched: np.ndarray | None
) -> dict[str, Any]:
    """``foxglove_msgs/ImageAnnotations``: keypoints (yellow) and inlier matches (green)
    as POINTS annotations in pixels (origin at the top-left corner of the image)."""
    points = []
    for pts, rgba, size in ((keypoints, KEYPOINT, 3.0), (matched, MATCHED, 5.0)):
        if pts is None:
            continue
        points.append(
            {
                "timestamp": stamp,
                "type": POINTS_ANNOTATION,
                "points": np.asarray(pts, dtype=float).reshape(-1, 2),
                "outline_color": color(rgba),
                "fill_color": color(rgba),
                "thickness": size,
            }
        )
    return {"circles": [], "points": points, "texts": []}


def quaternion_xyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix ``(3, 3)``."""
    m = np.asarray(R, dtype=float)
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2
    y = math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2
    z = math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2
    x = math.copysign(x, m[2, 1] - m[1, 2])
    y = math.copysign(y, m[0, 2] - m[2, 0])
    z = math.copysign(z, m[1, 0] - m[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)
