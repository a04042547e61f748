"""Robot kinematics for the simulators: how a commanded body-frame step moves a pose.

Pure functions on frozen values. A command is the controller's step, a displacement in
the robot's body frame (REP 103: x forward, y left, z up) in world units.

- ``holonomic`` (2D and 3D): the robot translates by the step and keeps its attitude.
- ``unicycle`` (2D, differential drive): it turns toward the commanded direction by at
  most ``max_turn_rad`` per cycle, then drives forward by
  ``|step| * max(0, cos(remaining heading error))``; a step behind it no longer than
  ``reverse_within_m`` is driven backward the same way (off by default; ``sim serve``
  turns it on, since the twists it executes may ask to back up).
- ``flyer`` (3D): holonomic translation, and the yaw turns toward the horizontal part of
  the commanded direction by at most ``max_turn_rad`` per cycle (a multirotor that
  faces where it flies). Pitch and roll stay as they are.

Wheel slip (``KinematicsConfig.wheel_slip``, a fraction ``f``) perturbs the executed
step of a ground robot, drawn from a passed generator: the distance driven is the
commanded one times ``1 - f |n1|`` (wheels slip, the robot falls short) and the turn
is the commanded one times ``1 + f n2``, with ``n1, n2`` standard normal. ``f = 0``
draws nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.rotations import rotation_2d, rotation_from_rpy
from ..navigation.robot import drive_heading
from ..records import PoseXYZYaw

Kinematics = Literal["holonomic", "unicycle", "flyer"]
KINEMATICS: tuple[str, ...] = ("holonomic", "unicycle", "flyer")
#: Which kinematics suit which dimension.
KINEMATICS_DIMS: dict[str, tuple[int, ...]] = {
    "holonomic": (2, 3),
    "unicycle": (2,),
    "flyer": (3,),
}


@dataclass(frozen=True)
class BodyPose:
    """A simulated robot's full pose, ``world_from_body``: position and attitude.

    Records and the :class:`~topo_nav.navigation.robot.Robot` protocol use the flat
    :data:`topo_nav.records.PoseXYZYaw`; :meth:`as_record` gives it.

    Attributes
    ----------
    position : ndarray, shape (d,)
        World position, world units; d in {2, 3}.
    yaw, pitch, roll : float
        Attitude in radians (REP 103, Z-Y-X); pitch and roll are used in 3D only.
    """

    position: NDArray[np.float64]
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    @property
    def dim(self) -> int:
        return int(self.position.shape[0])

    def world_from_body(self) -> NDArray[np.float64]:
        """Rotation ``(d, d)`` taking body-frame vectors to the world frame."""
        if self.dim == 2:
            return rotation_2d(self.yaw)
        return rotation_from_rpy(self.roll, self.pitch, self.yaw)

    def as_record(self) -> PoseXYZYaw:
        """``(x, y, z, yaw)`` as :class:`topo_nav.records.CycleRecord` wants it (z = 0 in 2D)."""
        p = self.position
        z = float(p[2]) if self.dim == 3 else 0.0
        return (float(p[0]), float(p[1]), z, float(self.yaw))


@dataclass(frozen=True)
class KinematicsConfig:
    """Which robot moves, how fast it can turn (radians per cycle), how much its
    wheels slip (a fraction of the step, 0 to 1; ground robots only), and up to which
    length a unicycle backs up to a step behind it (metres; 0 never, ``inf`` always)."""

    kind: Kinematics = "holonomic"
    max_turn_rad: float = math.pi / 4
    wheel_slip: float = 0.0
    reverse_within_m: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, got {self.kind!r}")
        if not (math.isfinite(self.max_turn_rad) and self.max_turn_rad > 0):
            raise ValueError(f"max_turn_rad must be a positive number, got {self.max_turn_rad!r}")
        if not (math.isfinite(self.wheel_slip) and 0.0 <= self.wheel_slip <= 1.0):
            raise ValueError(f"wheel_slip must be a fraction in [0, 1], got {self.wheel_slip!r}")
        if not self.reverse_within_m >= 0.0:  # inf allowed, NaN not
            raise ValueError(
                f"reverse_within_m must be a length >= 0, got {self.reverse_within_m!r}"
            )
        if self.wheel_slip > 0 and self.kind == "flyer":
            raise ValueError("wheel_slip is for ground robots; a flyer has no wheels")

    def check_dim(self, dim: int) -> None:
        """Raise ``ValueError`` if this robot cannot move in ``dim`` dimensions."""
        if dim not in KINEMATICS_DIMS[self.kind]:
            allowed = " or ".join(f"{d}D" for d in KINEMATICS_DIMS[self.kind])
            raise ValueError(f"{self.kind} kinematics work in {allowed} only, not {dim}D")


def wrap_angle(angle_rad: float) -> float:
    """The same angle in ``[-pi, pi)``."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def holonomic_step(pose: BodyPose, step_body: ArrayLike) -> BodyPose:
    """Translate by the body-frame step; the attitude does not change."""
    s = np.asarray(step_body, dtype=np.float64)
    return replace(pose, position=pose.position + pose.world_from_body() @ s)


def unicycle_step(
    pose: BodyPose, step_body: ArrayLike, max_turn_rad: float, reverse_within_m: float = 0.0
) -> BodyPose:
    """Turn toward the step by at most ``max_turn_rad``, then drive forward (2D); a step
    behind the robot no longer than ``reverse_within_m``: turn its back toward the
    step, then drive backward."""
    s = np.asarray(step_body, dtype=np.float64)
    length = float(np.hypot(s[0], s[1]))
    if length == 0.0:
        return pose
    sign, error = drive_heading(float(s[0]), float(s[1]), reverse_within_m)
    turn = min(max(error, -max_turn_rad), max_turn_rad)
    yaw = wrap_angle(pose.yaw + turn)
    forward = sign * length * max(0.0, math.cos(error - turn))
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    return replace(pose, position=pose.position + forward * heading, yaw=yaw)


def flyer_step(pose: BodyPose, step_body: ArrayLike, max_turn_rad: float) -> BodyPose:
    """Translate holonomically (3D) and yaw toward the step's horizontal direction."""
    s = np.asarray(step_body, dtype=np.float64)
    moved = holonomic_step(pose, s)
    world = pose.world_from_body() @ s
    if math.hypot(world[0], world[1]) < 1e-12 * max(1.0, float(np.linalg.norm(world))):
        return moved
    error = wrap_angle(math.atan2(world[1], world[0]) - pose.yaw)
    turn = min(max(error, -max_turn_rad), max_turn_rad)
    return replace(moved, yaw=wrap_angle(pose.yaw + turn))


def slipped(pose: BodyPose, moved: BodyPose, fraction: float, rng: np.random.Generator) -> BodyPose:
    """``moved`` (the pose a step from ``pose`` reached) with wheel slip: the distance
    driven shortened by ``fraction |n1|`` of itself (at most all of it), the turn
    scaled by ``1 + fraction n2`` (``n1, n2`` standard normal from ``rng``)."""
    n1, n2 = rng.standard_normal(2)
    short = max(0.0, 1.0 - fraction * abs(float(n1)))
    turn = wrap_angle(moved.yaw - pose.yaw) * (1.0 + fraction * float(n2))
    position = pose.position + short * (moved.position - pose.position)
    return replace(moved, position=position, yaw=wrap_angle(pose.yaw + turn))


def apply_step(
    pose: BodyPose,
    step_body: ArrayLike,
    config: KinematicsConfig,
    rng: np.random.Generator | None = None,
) -> BodyPose:
    """Move ``pose`` by the commanded body-frame step under ``config``'s kinematics;
    with ``config.wheel_slip`` the step slips by draws from ``rng`` (then required)."""
    if config.kind == "holonomic":
        moved = holonomic_step(pose, step_body)
    elif config.kind == "unicycle":
        moved = unicycle_step(pose, step_body, config.max_turn_rad, config.reverse_within_m)
    else:
        moved = flyer_step(pose, step_body, config.max_turn_rad)
    if config.wheel_slip == 0.0:
        return moved
    if rng is None:
        raise ValueError("wheel slip needs a random generator to draw the slip from")
    return slipped(pose, moved, config.wheel_slip, rng)
