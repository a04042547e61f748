"""The camera: ``camera-height`` (another height and pitch), ``blur`` (motion blur over
the exposure) and the auto-exposure lag of ``night``."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...core.rotations import rotation_from_rpy
from .spec import Conditions

AE_TAU_S = 0.5
AE_MAX_GAIN = 8.0
BLUR_EXPOSURE_S = 0.04


def camera_offset(conditions: Conditions) -> tuple[float, float]:
    """``(dz metres, pitch rad)`` of the camera against the teach run's."""
    if "camera-height" not in conditions:
        return 0.0, 0.0
    rng = conditions.rng("camera-height")
    dz = float(rng.uniform(0.08, 0.15) * rng.choice([-1.0, 1.0]))
    pitch = float(np.radians(rng.uniform(1.5, 3.0)) * rng.choice([-1.0, 1.0]))
    return dz, pitch


def project(camera: Any, points: NDArray, pose6: ArrayLike) -> tuple[NDArray, NDArray]:
    """Pixels ``(..., 2)`` of world points ``(..., 3)`` seen from ``pose6``, and a mask."""
    p = np.asarray(pose6, dtype=np.float64)
    # camera_from_world = body_from_camera^T world_from_body^T, applied per component
    # (a (3, 3) product over many rows is slow through BLAS).
    m = (
        np.asarray(camera.body_from_camera, dtype=np.float64).T
        @ rotation_from_rpy(p[5], p[4], p[3]).T
    )
    q = [points[..., i].reshape(-1) - np.float32(p[i]) for i in range(3)]
    cam = np.stack([m[i, 0] * q[0] + m[i, 1] * q[1] + m[i, 2] * q[2] for i in range(3)], axis=1)
    ok = np.all(np.isfinite(cam), axis=1)
    px, vis = camera.pixels_from_bearings(np.where(ok[:, None], cam, 1.0))
    return px.reshape(*points.shape[:-1], 2), (vis & ok).reshape(points.shape[:-1])


def motion_blur(
    image: NDArray[np.float32],
    points: NDArray[np.float32],
    camera: Any,
    pose_end: ArrayLike,
    pose_start: ArrayLike,
    max_samples: int = 16,
) -> NDArray[np.float32]:
    """``image`` integrated over the camera's motion from ``pose_start`` to ``pose_end``.

    Each pixel averages the frame along the image motion of the point it shows
    (computed from ``points``, so near walls streak more than far ones under
    translation), sampled about a pixel apart.
    """
    end, ok_e = project(camera, points, pose_end)
    start, ok_s = project(camera, points, pose_start)
    flow = np.where((ok_e & ok_s)[..., None], start - end, 0.0)
    wrap = type(camera).__name__ == "Equirectangular"
    if wrap:
        w = camera.width
        flow[..., 0] = np.mod(flow[..., 0] + w / 2, w) - w / 2
    n = int(min(max_samples, math.ceil(float(np.abs(flow).max(initial=0.0))) + 1))
    if n < 2:
        return image
    h, w = image.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    acc = np.zeros_like(image)
    for k in range(n):
        f = np.float32(k / (n - 1))
        mx = gx + f * flow[..., 0].astype(np.float32)
        my = gy + f * flow[..., 1].astype(np.float32)
        acc += cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=border)
    return acc / np.float32(n)


def exposure_lag(level: float, wanted: float, dt: float, tau: float = AE_TAU_S) -> float:
    """One step of a first-order auto-exposure: the gain moves toward ``wanted``."""
    return level + (dt / (tau + dt)) * (wanted - level)
