"""The paper's landmark worlds (Fig. 7) and what a robot sees in them.

``paper2d`` is a square room of side ``scale`` centred on the origin with landmark
points spread uniformly along its 4 walls; ``paper3d`` is a cube of side ``scale`` with
landmarks spread uniformly over its 6 faces. Start and home positions are drawn
uniformly in the inner 80% of the room. The robot's camera is omnidirectional and the
room is convex, so every landmark is always visible. Bearings are unit vectors in the
robot's body frame: the controller never sees the world frame.

Pure numpy; randomness is a passed ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .kinematics import BodyPose

LANDMARK_WORLDS: dict[str, int] = {"paper2d": 2, "paper3d": 3}
#: Fraction of the side, centred, where start and home are drawn.
INNER_FRACTION = 0.8
#: How close (fraction of the side) the robot's centre can come to a wall.
WALL_MARGIN = 0.01


@dataclass(frozen=True)
class LandmarkWorld:
    """A box-shaped room with landmark points on its walls.

    Attributes
    ----------
    name : str
        ``"paper2d"`` or ``"paper3d"``.
    scale : float
        Side of the square / cube, world units; the room spans ``[-scale/2, scale/2]``.
    landmarks : ndarray, shape (L, d)
        World positions of the landmarks.
    """

    name: str
    scale: float
    landmarks: NDArray[np.float64]

    @property
    def dim(self) -> int:
        return int(self.landmarks.shape[1])

    def contains(self, position: NDArray[np.float64]) -> bool:
        """Whether ``position`` is inside the room."""
        return bool(np.all(np.abs(position) <= 0.5 * self.scale))

    def keep_inside(self, position: NDArray[np.float64]) -> NDArray[np.float64]:
        """``position`` clipped to the room less a margin of ``WALL_MARGIN * scale``.

        The walls are solid: a step that would cross one ends at the wall (the robot
        slides along it), as it would in a real room.
        """
        limit = (0.5 - WALL_MARGIN) * self.scale
        return np.clip(position, -limit, limit)


def make_world(
    name: str, rng: np.random.Generator, scale: float = 100.0, n_landmarks: int = 800
) -> LandmarkWorld:
    """Build ``paper2d`` or ``paper3d`` with ``n_landmarks`` points on the walls / faces."""
    if name not in LANDMARK_WORLDS:
        raise ValueError(f"landmark world must be one of {sorted(LANDMARK_WORLDS)}, got {name!r}")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    dim = LANDMARK_WORLDS[name]
    if n_landmarks < 2 * dim:
        raise ValueError(f"{name} needs at least {2 * dim} landmarks, got {n_landmarks}")
    half = 0.5 * scale
    # A wall / face is the set where one coordinate is +-half: choose it uniformly
    # (all have the same size), then spread the point uniformly over it.
    points = rng.uniform(-half, half, size=(n_landmarks, dim))
    axis = rng.integers(0, dim, size=n_landmarks)
    side = rng.choice(np.array([-half, half]), size=n_landmarks)
    points[np.arange(n_landmarks), axis] = side
    return LandmarkWorld(name=name, scale=float(scale), landmarks=points)


def sample_position(world: LandmarkWorld, rng: np.random.Generator) -> NDArray[np.float64]:
    """A position drawn uniformly in the inner 80% of the room."""
    half = 0.5 * INNER_FRACTION * world.scale
    return rng.uniform(-half, half, size=world.dim)


def sample_pose(
    world: LandmarkWorld,
    rng: np.random.Generator,
    tilt_rad: float = 0.0,
    avoid_yaw: float | None = None,
    min_yaw_gap_rad: float = math.radians(10.0),
) -> BodyPose:
    """A random pose: position in the inner 80%, uniform yaw, in 3D pitch and roll
    uniform in ``[-tilt_rad, tilt_rad]``.

    With ``avoid_yaw`` the yaw differs from it by at least ``min_yaw_gap_rad`` (so a
    start heading differs from home's).
    """
    position = sample_position(world, rng)
    if avoid_yaw is None:
        yaw = float(rng.uniform(-math.pi, math.pi))
    else:
        gap = float(rng.uniform(min_yaw_gap_rad, 2.0 * math.pi - min_yaw_gap_rad))
        yaw = (avoid_yaw + gap + math.pi) % (2.0 * math.pi) - math.pi
    pitch = roll = 0.0
    if world.dim == 3 and tilt_rad > 0:
        pitch, roll = (float(a) for a in rng.uniform(-tilt_rad, tilt_rad, size=2))
    return BodyPose(position=position, yaw=yaw, pitch=pitch, roll=roll)


def body_bearings(
    world: LandmarkWorld, pose: BodyPose, ids: NDArray[np.intp]
) -> NDArray[np.float64]:
    """Unit bearings ``(len(ids), d)`` to landmarks ``ids`` in the body frame of ``pose``."""
    rel = world.landmarks[ids] - pose.position
    body = rel @ pose.world_from_body()  # row-wise body_from_world @ rel
    return body / np.linalg.norm(body, axis=1, keepdims=True)


def add_bearing_noise(
    bearings: NDArray[np.float64], sigma_rad: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Perturb unit bearings by Gaussian angular noise of ``sigma_rad`` per axis.

    2D: each bearing turns by an angle drawn from N(0, sigma^2). 3D: each bearing moves
    by a tangent vector with N(0, sigma^2) components in the two tangent directions.
    """
    if sigma_rad <= 0:
        return bearings
    if bearings.shape[1] == 2:
        a = rng.normal(0.0, sigma_rad, size=bearings.shape[0])
        c, s = np.cos(a), np.sin(a)
        x, y = bearings[:, 0], bearings[:, 1]
        return np.stack([c * x - s * y, s * x + c * y], axis=1)
    n = rng.normal(0.0, sigma_rad, size=bearings.shape)
    n -= np.sum(n * bearings, axis=1, keepdims=True) * bearings  # tangent part only
    out = bearings + n
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def pick_features(n_landmarks: int, features: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """``features`` distinct landmark ids drawn afresh (no tracking), as in the paper."""
    return rng.choice(n_landmarks, size=features, replace=False).astype(np.intp)


def wrong_correspondences(
    ids: NDArray[np.intp], fraction: float, n_landmarks: int, rng: np.random.Generator
) -> NDArray[np.intp]:
    """Ids that the current view *believes* it sees: each row, with probability
    ``fraction``, is replaced by another random landmark (a wrong match)."""
    if fraction <= 0:
        return ids
    wrong = rng.random(ids.shape[0]) < fraction
    if not np.any(wrong):
        return ids
    other = rng.integers(0, n_landmarks - 1, size=int(wrong.sum()))
    other = other + (other >= ids[wrong])  # never the right landmark
    out = ids.copy()
    out[wrong] = other
    return out
