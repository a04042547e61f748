"""``Snapshot``: what a robot keeps of one view to home on later.

Pure data: keypoints, their unit bearings in the body frame, descriptors, and
optionally a thumbnail and the ground-truth pose (kept for evaluation only, never
used to navigate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Features of one view.

    Attributes
    ----------
    keypoints_px : ndarray, shape (N, 2), float64
        Keypoint pixel coordinates (x right, y down; pixel centres at i + 0.5).
    bearings : ndarray, shape (N, 3), float64
        Unit bearings of the keypoints in the body frame (REP 103).
    descriptors : ndarray, shape (N, D)
        uint8 for binary descriptors (ORB, D = 32), float32 for SIFT (D = 128).
    thumbnail : ndarray (h, w, 3) uint8 or None
        A small colour image of the view, for people and the replay.
    pose : (x, y, z, yaw) or None
        Ground truth where the source had one: evaluation only.
    """

    keypoints_px: NDArray[np.float64]
    bearings: NDArray[np.float64]
    descriptors: NDArray[np.generic]
    thumbnail: NDArray[np.uint8] | None = None
    pose: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        n = self.keypoints_px.shape[0]
        if self.keypoints_px.shape != (n, 2):
            raise ValueError(f"keypoints_px must have shape (N, 2), got {self.keypoints_px.shape}")
        if self.bearings.shape != (n, 3):
            raise ValueError(f"bearings must have shape ({n}, 3), got {self.bearings.shape}")
        if self.descriptors.ndim != 2 or self.descriptors.shape[0] != n:
            raise ValueError(f"descriptors must have shape ({n}, D), got {self.descriptors.shape}")
        if self.pose is not None and len(self.pose) != 4:
            raise ValueError(f"pose must be (x, y, z, yaw), got {self.pose!r}")

    def __len__(self) -> int:
        return int(self.keypoints_px.shape[0])
