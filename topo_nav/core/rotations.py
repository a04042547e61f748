"""Rotation matrices and quaternions: the package's one set of conversions.

Angles are radians. Roll, pitch and yaw follow REP 103 (Z-Y-X: ``R = Rz(yaw) Ry(pitch)
Rx(roll)``, ``world_from_body``). Quaternions are arrays whose last axis is ``x y z w``
(ROS ``geometry_msgs/Quaternion`` and TUM's order); the names say the layout.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def rotation_2d(angle_rad: float) -> NDArray[np.float64]:
    """The 2x2 matrix rotating vectors counter-clockwise by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """``world_from_body`` rotation ``(3, 3)`` for REP 103 roll, pitch, yaw (Z-Y-X)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def quaternion_xyzw_from_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """Unit quaternion ``(4,)``, ``x y z w``, of the rotation :func:`rotation_from_rpy` gives."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def _unit_quaternions(q_xyzw: ArrayLike) -> NDArray[np.float64]:
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ValueError(f"quaternions must have shape (..., 4), got {q.shape}")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n == 0):
        raise ValueError("quaternions must be finite and non-zero")
    return q / n


def rotation_from_quaternion_xyzw(q_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` in ``x y z w`` order.

    The quaternions are normalised first; ``q`` and ``-q`` give the same matrix.

    Raises
    ------
    ValueError
        If the last axis is not 4 long, or a quaternion is zero or not finite.
    """
    x, y, z, w = np.moveaxis(_unit_quaternions(q_xyzw), -1, 0)
    r = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    return r.reshape(*np.shape(q_xyzw)[:-1], 3, 3)


def yaw_from_quaternion_xyzw(q_xyzw: ArrayLike) -> float | NDArray[np.float64]:
    """Yaw in ``[-pi, pi]`` (the Z-Y-X yaw, ``atan2(R[1, 0], R[0, 0])``) of quaternions
    ``(..., 4)`` in ``x y z w`` order: a float for one quaternion, else an array ``(...)``.

    The quaternions are normalised first; at a pitch of +-90 degrees the yaw is not
    defined (any value may come back). Raises ``ValueError`` as
    :func:`rotation_from_quaternion_xyzw` does.
    """
    x, y, z, w = np.moveaxis(_unit_quaternions(q_xyzw), -1, 0)
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return float(yaw) if yaw.ndim == 0 else yaw
