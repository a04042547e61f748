"""Bridging a gap on a leg: drive by odometry toward a target that stopped matching.

Under light that changed since the teach run, the node a leg homes to can fail to match
from the node before it (a doorway whose far room is dark) although the two taught
snapshots match each other well. The map then still says where the target lies: the
upright planar pose between the two snapshots gives the direction of the target in
the start node's frame, and the match of the current view with the start node gives
the rotation between that frame and the robot's. While the robot is still at the start
node (its view matches it closely), their product is the direction of the target in
the robot's body frame; the edge's taught (odometry) length says how far. The robot
drives there on its odometry and looks again every cycle.

Pure numpy on matches and poses; :class:`~topo_nav.navigation.follow.RouteFollower`
decides when to bridge.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..core.planar import estimate_planar
from ..records import PoseXYZYaw as Pose
from ..vision.matching import ViewMatch


def target_direction(
    at_start: ViewMatch, start_to_target: ViewMatch, rng: np.random.Generator
) -> NDArray[np.float64] | None:
    """Unit direction ``(2,)`` of the target in the current body frame, or None.

    ``at_start`` matches the current view (current) with the start node (home);
    ``start_to_target`` the start node's snapshot (current) with the target's (home).
    With ``P_c = R P_h + t`` for both (:mod:`topo_nav.core.planar`), the target lies
    along ``R_cs t_st`` from a robot standing at the start node. None when either pose
    cannot be estimated from the verified matches.
    """
    poses = []
    for m in (at_start, start_to_target):
        e = estimate_planar(m.current_bearings, m.home_bearings, rng) if m.inliers >= 3 else None
        if e is None:
            return None
        poses.append(e)
    d = (poses[0].R @ poses[1].t)[:2]
    norm = float(np.linalg.norm(d))
    return d / norm if norm > 0 else None


def bridge_goal(
    odometry: Pose, direction_body: NDArray[np.float64], length: float
) -> NDArray[np.float64]:
    """The point ``(x, y)`` in the odometry frame ``length`` along ``direction_body``."""
    x, y, _, yaw = odometry
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = length * direction_body[0], length * direction_body[1]
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy])


#: A point driven to by odometry (a bridge's, a retreat's) counts as reached within this
#: share of the largest step: one cycle's step cannot overshoot it by more.
REACHED_SHARE = 0.25


def reached_within(max_step: float) -> float:
    """How close to a point driven to by odometry counts as there (metres)."""
    return REACHED_SHARE * max_step


def bridge_step(
    odometry: Pose, goal: NDArray[np.float64], max_step: float, tolerance: float
) -> NDArray[np.float64] | None:
    """The body-frame step ``(2,)`` toward ``goal`` (at most ``max_step`` long), or None
    when the odometry is within ``tolerance`` of it."""
    x, y, _, yaw = odometry
    gx, gy = float(goal[0]) - x, float(goal[1]) - y
    dist = math.hypot(gx, gy)
    if dist <= tolerance:
        return None
    c, s = math.cos(yaw), math.sin(yaw)
    body = np.array([c * gx + s * gy, -s * gx + c * gy])
    return body * (min(dist, max_step) / dist)
