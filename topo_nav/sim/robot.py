"""``SimRobot``: the :class:`~topo_nav.navigation.robot.Robot` protocol in a rendered world.

A ground robot (2D: holonomic or unicycle, the camera at a fixed height) or a flying
robot (3D: holonomic translation, yaw toward the direction of flight). Each
``observe`` renders what the camera sees (BGR, as OpenCV delivers frames; with pixel
noise and an exposure change, so no view is pixel-identical to a snapshot); each
``command`` moves the pose by the kinematics, and walls (and closed doors) stop the
motion short of them. Odometry drifts. The ground truth (``truth()``, ``path``) is
for evaluation only: it is not part of the protocol, and the route follower never
reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..navigation.robot import Observation, check_step
from ..records import PoseXYZYaw
from .floorplan import World
from .kinematics import BodyPose, KinematicsConfig, apply_step
from .render import render


@dataclass(frozen=True)
class SimRobotConfig:
    """Settings of :class:`SimRobot`.

    Attributes
    ----------
    dim
        2 (ground robot) or 3 (flying robot).
    kinematics
        How a commanded step moves the robot (``unicycle`` or ``holonomic`` in 2D,
        ``flyer`` or ``holonomic`` in 3D).
    wall_margin
        A move stops this far (metres) short of the wall it would cross.
    height_margin
        A flying robot stays this far above the floor and below the ceiling.
    dt
        Simulated seconds per cycle.
    noise_std
        Pixel noise in grey levels.
    exposure_range
        Each frame's exposure gain is drawn uniformly in ``[lo, hi]``.
    odometry_noise
        Relative standard deviation of the odometry's distance and heading per step
        (0: exact odometry, and no draws from the noise source).
    """

    dim: int = 2
    kinematics: KinematicsConfig = field(default_factory=lambda: KinematicsConfig("unicycle"))
    wall_margin: float = 0.12
    height_margin: float = 0.2
    dt: float = 0.1
    noise_std: float = 2.0
    exposure_range: tuple[float, float] = (0.9, 1.1)
    odometry_noise: float = 0.02

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {self.dim!r}")
        self.kinematics.check_dim(self.dim)
        for name in ("wall_margin", "height_margin", "noise_std", "odometry_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number, got {self.dt!r}")
        lo, hi = self.exposure_range
        if not (math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"exposure_range must be 0 < lo <= hi, got {self.exposure_range!r}")


def default_config(dim: int, wheel_slip: float = 0.0) -> SimRobotConfig:
    """A unicycle ground robot in 2D (its wheels slipping by ``wheel_slip``), a flyer in 3D."""
    kind = "unicycle" if dim == 2 else "flyer"
    return SimRobotConfig(dim=dim, kinematics=KinematicsConfig(kind, wheel_slip=wheel_slip))


class SimRobot:
    """A robot in a rendered world; implements :class:`topo_nav.navigation.robot.Robot`.

    Parameters
    ----------
    world
        The floor-plan world (doors closed as the run wants them).
    camera
        The camera model it renders with (the map's camera).
    pose
        Start ``(x, y, z, yaw)``; a ground robot keeps ``z`` (the camera height).
    config
        :class:`SimRobotConfig`.
    rng
        Source of the pixel, exposure and odometry noise.
    """

    def __init__(
        self,
        world: World,
        camera: object,
        pose: ArrayLike,
        config: SimRobotConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        p = np.asarray(pose, dtype=np.float64)
        if p.shape != (4,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pose must be finite (x, y, z, yaw), got {p.tolist()}")
        self.world = world
        self.camera = camera
        self.config = config or default_config(2)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        cfg = self.config
        self._z = float(p[2])
        position = p[:3] if cfg.dim == 3 else p[:2]
        self._pose = BodyPose(position.copy(), yaw=float(p[3]))
        self._odom = np.array(p, dtype=np.float64)
        self.t = 0.0
        self.cycles = 0
        self.collisions = 0
        self.path: list[PoseXYZYaw] = [self.truth()]

    @property
    def dim(self) -> int:
        return self.config.dim

    # -- the protocol -----------------------------------------------------------------

    def observe(self) -> Observation:
        cfg = self.config
        x, y, z, yaw = self.truth()
        exposure = float(self.rng.uniform(*cfg.exposure_range))
        image = render(
            self.world,
            (x, y, z, yaw, 0.0, 0.0),
            self.camera,  # type: ignore[arg-type]
            noise_std=cfg.noise_std,
            exposure=exposure,
            rng=self.rng,
        )
        # render gives BGR, as OpenCV gives camera frames (and as the map builder's are).
        return Observation(image, self.t)

    def command(self, step_body: NDArray[np.float64], turn_rad: float = 0.0) -> None:
        """Move by ``step_body`` (the protocol); then, beyond the protocol, turn on the
        spot by ``turn_rad`` (at most ``kinematics.max_turn_rad``): how a holonomic
        robot looks around or aligns its camera."""
        cfg = self.config
        step = check_step(step_body, cfg.dim)
        if not math.isfinite(turn_rad):
            raise ValueError(f"turn_rad must be a finite number, got {turn_rad!r}")
        old = self.truth()
        moved = apply_step(self._pose, step, cfg.kinematics, self.rng)
        # A wall stops the move short of it (a flyer's climb shortens along); then the
        # height stays between the floor and ceiling margins.
        position = self.world.clip_step(self._pose.position, moved.position, cfg.wall_margin)
        if not np.allclose(position, moved.position):
            self.collisions += 1
        if cfg.dim == 3:
            top = self.world.wall_height - cfg.height_margin
            position[2] = min(max(position[2], cfg.height_margin), top)
        limit = cfg.kinematics.max_turn_rad
        yaw = math.remainder(moved.yaw + min(max(turn_rad, -limit), limit), 2 * math.pi)
        self._pose = BodyPose(position, yaw=yaw)
        self._odometry_update(old, self.truth())
        self.t += cfg.dt
        self.cycles += 1
        self.path.append(self.truth())

    def odometry(self) -> PoseXYZYaw:
        return tuple(float(v) for v in self._odom)  # type: ignore[return-value]

    def stop(self) -> None:
        """A simulated robot moves only when commanded: nothing to halt."""

    # -- evaluation only ----------------------------------------------------------------

    def truth(self) -> PoseXYZYaw:
        """Ground-truth ``(x, y, z, yaw)`` (evaluation only; not in the protocol)."""
        p = self._pose.position
        z = float(p[2]) if self.config.dim == 3 else self._z
        return (float(p[0]), float(p[1]), z, float(self._pose.yaw))

    def set_world(self, world: World) -> None:
        """Swap the world (a door opened or closed during the run)."""
        self.world = world

    def _odometry_update(self, old: PoseXYZYaw, new: PoseXYZYaw) -> None:
        sigma = self.config.odometry_noise
        if sigma == 0:
            self._odom[:] = new
            return
        d = np.subtract(new[:3], old[:3])
        dyaw = math.remainder(new[3] - old[3], 2 * math.pi)
        # The displacement seen in the old body frame, scaled by noise, applied to the
        # odometry's own estimate.
        c, s = math.cos(old[3]), math.sin(old[3])
        body = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
        body *= 1.0 + sigma * float(self.rng.standard_normal())
        dyaw *= 1.0 + sigma * float(self.rng.standard_normal())
        oc, os_ = math.cos(self._odom[3]), math.sin(self._odom[3])
        self._odom[0] += oc * body[0] - os_ * body[1]
        self._odom[1] += os_ * body[0] + oc * body[1]
        self._odom[2] += body[2]
        self._odom[3] = math.remainder(self._odom[3] + dyaw, 2 * math.pi)
