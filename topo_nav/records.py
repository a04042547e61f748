"""Plain records that loops (homing, map building, route following) report each cycle.

Loops hand these to an ``Observer`` the caller passes in; ``topo_nav.runlog`` turns
them into MCAP messages. No navigation module imports ``runlog``: this module is the
whole contract between them. Times are seconds on the run's clock (simulated time in
simulation); poses are world-frame ``(x, y, z, yaw)`` in world units, known only where
the source has ground truth. :class:`Frame`, what a frame source hands the map
builder, lives here too, so that map building needs no source module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: A world-frame pose ``(x, y, z, yaw)``: metres (world units) and radians, world_from_body.
PoseXYZYaw = tuple[float, float, float, float]


@dataclass(frozen=True)
class WorldRecord:
    """The static scene, once per run: wall segments and/or landmark points.

    ``walls_xy`` is ``(W, 2, 2)`` segment end points in the plane with ``wall_height``;
    ``landmarks`` is ``(L, d)`` world points (landmark simulation).
    """

    name: str
    dim: int
    walls_xy: NDArray[np.float64] | None = None
    wall_height: float = 0.0
    landmarks: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera frame of a sequence, as frame sources yield it to the map builder.

    Attributes
    ----------
    index : int
        Position in the sequence.
    stamp : float
        Time in seconds (the bag's header stamp, the CSV's stamp, or the frame rate's).
    image_bgr : ndarray (H, W, 3) uint8
        The image in OpenCV's BGR order.
    odometry : (x, y, z, yaw) or None
        The robot's odometry pose, where known.
    pose : (x, y, z, yaw) or None
        Ground truth, where known (evaluation only).
    name : str
        Where it came from: the file name, or the topic and message index.
    """

    index: int
    stamp: float
    image_bgr: NDArray[np.uint8]
    odometry: PoseXYZYaw | None = None
    pose: PoseXYZYaw | None = None
    name: str = ""


@dataclass(frozen=True)
class MapRecord:
    """A topological map's graph: node ids, their taught poses where known, edges."""

    node_ids: tuple[str, ...]
    node_poses: dict[str, PoseXYZYaw]
    edges: tuple[tuple[str, str], ...]
    loop_closures: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class CycleRecord:
    """One control cycle of homing or route following.

    Attributes
    ----------
    cycle : int
        Cycle index within the run.
    stamp : float
        Run time in seconds.
    pose : (x, y, z, yaw) or None
        Ground-truth robot pose (simulation only).
    home_pose : (x, y, z, yaw) or None
        Ground-truth pose of the current target (simulation only).
    target_node : str or None
        The map node being homed to (route following); None in plain homing.
    matches, inliers : int
        Feature matches against the target snapshot, and those kept by outlier
        rejection (both equal the feature count in the landmark simulation).
    errors_rad : ndarray, shape (K,)
        Separation-angle errors ``beta_k - beta*_k``.
    rms_error_rad : float
        RMS of ``errors_rad``.
    homing_vector : ndarray, shape (d,)
        ``V`` in the robot frame.
    step : ndarray, shape (d,)
        The commanded displacement in the robot frame.
    image_bgr : ndarray (H, W, 3) uint8 or None
        The camera frame in OpenCV's BGR order (vision runs only). Records hold the
        array itself; an observer that logs it encodes it (the run log does, as JPEG).
    keypoints_px : ndarray (M, 2) or None
        All keypoints detected in the frame, pixel coordinates.
    matched_px : ndarray (I, 2) or None
        Current-image pixels of the inlier matches.
    bearings : ndarray (I, d) or None
        Current bearings used by the controller (robot frame).
    landmark_ids : ndarray (I,) or None
        Which world landmarks were picked this cycle (landmark simulation).
    distance_to_goal : float or None
        Ground-truth distance to the goal (simulation only).
    odometry : (x, y, z, yaw) or None
        The robot's own pose estimate (``Robot.odometry()``), where it has one.
    cmd_vel : (vx, vy, vz, wx, wy, wz) or None
        The Twist the robot is publishing as the cycle's frame is used (m/s, rad/s;
        ``published_twist()`` of a robot that drives by velocity, e.g. ``ZenohRobot``),
        limits applied; None: the log derives it from ``step``.
    """

    cycle: int
    stamp: float
    pose: PoseXYZYaw | None
    home_pose: PoseXYZYaw | None
    target_node: str | None
    matches: int
    inliers: int
    errors_rad: NDArray[np.float64]
    rms_error_rad: float
    homing_vector: NDArray[np.float64]
    step: NDArray[np.float64]
    image_bgr: NDArray[np.uint8] | None = None
    keypoints_px: NDArray[np.float64] | None = None
    matched_px: NDArray[np.float64] | None = None
    bearings: NDArray[np.float64] | None = None
    landmark_ids: NDArray[np.int64] | None = None
    distance_to_goal: float | None = None
    odometry: PoseXYZYaw | None = None
    cmd_vel: tuple[float, float, float, float, float, float] | None = None


#: Kinds of :class:`EventRecord`.
EVENT_KINDS = (
    "run_start",
    "run_end",
    "trial_start",
    "trial_end",
    "leg_start",
    "arrival",
    "lost",
    "bridge",
    "relocalised",
    "replanned",
    "edge_failed",
    "keyframe",
    "loop_closure",
    "unlevel",
    "info",
)


@dataclass(frozen=True)
class EventRecord:
    """Something that happened: a leg started, a node was reached, the robot got lost.

    ``level`` follows ``rcl_interfaces/msg/Log`` names: "debug", "info", "warn",
    "error". ``data`` holds small JSON-able extras (node ids, counts).
    """

    stamp: float
    kind: str
    text: str
    level: str = "info"
    data: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"event kind must be one of {EVENT_KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class KeyframeRecord:
    """One map-building decision on a frame: kept as a node or not, and why.

    ``image_bgr`` is the frame in OpenCV's BGR order, as in :class:`CycleRecord`.
    """

    frame: int
    stamp: float
    pose: PoseXYZYaw | None
    is_keyframe: bool
    node: str | None
    matches: int
    inliers: int
    rms_error_rad: float
    reason: str
    image_bgr: NDArray[np.uint8] | None = None
    keypoints_px: NDArray[np.float64] | None = None


Record = WorldRecord | MapRecord | CycleRecord | EventRecord | KeyframeRecord
Observer = Callable[[Record], None]


def ignore(record: Record) -> None:
    """The observer that drops every record (no log)."""
