"""``geometry_msgs`` fields from poses and vectors, in plain ``math`` (a few calls a
cycle, where numpy's scalar functions cost more than the formulas)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def quaternion_from_pose(pose: tuple[float, ...]) -> dict[str, float]:
    """``geometry_msgs/Quaternion`` of a pose ``(x, y, z, yaw[, pitch, roll])``."""
    pitch = float(pose[4]) if len(pose) > 4 else 0.0
    roll = float(pose[5]) if len(pose) > 5 else 0.0
    x, y, z, w = xyzw_from_rpy(roll, pitch, float(pose[3]))
    return {"x": x, "y": y, "z": z, "w": w}


def xyzw_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """:func:`~topo_nav.core.rotations.quaternion_xyzw_from_rpy` in ``math`` (once or
    twice a cycle: numpy's scalar functions cost more than the formula)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def vec3(v: Any) -> dict[str, float]:
    if isinstance(v, tuple | list) and len(v) == 3:
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}
    a = [float(x) for x in np.asarray(v, dtype=float).ravel()[:3]]
    a += [0.0] * (3 - len(a))
    return {"x": a[0], "y": a[1], "z": a[2]}


def pose_msg(pose: tuple[float, ...]) -> dict[str, Any]:
    return {"position": vec3(pose[:3]), "orientation": quaternion_from_pose(pose)}
