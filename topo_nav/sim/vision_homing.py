"""Homing from rendered images in the closed loop (``topo-nav sim homing --vision``).

Each trial draws a home and a start pose in one room of a floor-plan world, 1 to 3 m
apart with different headings (and heights in 3D), renders the home snapshot once,
then every cycle: a :class:`~topo_nav.sim.robot.SimRobot` renders its view, features
are extracted and matched against the snapshot, outliers are rejected on the epipolar
constraint, the homing controller runs on the inlier bearings and the robot moves. The
snapshot and the views get independent image noise (and, optionally, different
exposure), so they are never pixel-identical.

In 2D the robot is a ground robot with its camera at a fixed height: body bearings are
projected onto the xy plane for the 2D law, and outliers are rejected with the
planar-motion model. In 3D the robot flies (level, changing height) and uses the full
3D law with the general epipolar model. A step that would cross a wall stops short of
it (the robot's ``wall_margin``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.bearings import MIN_LANDMARKS, planar_pair
from ..core.epipolar import relative_pose
from ..core.homing import HomingController, HomingStep
from ..core.rotations import rotation_2d
from ..records import EventRecord, Observer, PoseXYZYaw, WorldRecord, ignore
from ..vision.camera import Camera, Equirectangular
from ..vision.features import FeatureConfig
from ..vision.matching import ViewMatch, VisionConfig, match_snapshots, snapshot_from_image
from .floorplan import World
from .kinematics import KinematicsConfig
from .render import render
from .robot import SimRobot, SimRobotConfig
from .trials import (
    TrialResult,
    iterations_to_success,
    trial_cycle_record,
    trial_end_event,
)

BACKOFF_GROWTH = 1.3
#: The adaptive policy's full-step error for image homing: matched features give many
#: pairs whose errors partly cancel in ``V``, so a full step is reached at a smaller mean
#: error than with the landmark simulation's few landmarks; the backoff stops overshoot.
FULL_STEP_ERROR_RAD = 0.04


def homing_robot(dim: int = 2, kinematics: str = "holonomic", **changes: Any) -> SimRobotConfig:
    """The robot of the homing trials: ``kinematics`` (holonomic by default), steps stop
    0.25 m short of walls, every view at exposure 1 with 2 grey levels of noise, exact
    odometry (the loop does not use it). ``changes`` replace any other field."""
    base = SimRobotConfig(
        dim=dim,
        kinematics=KinematicsConfig(kinematics),  # type: ignore[arg-type]
        wall_margin=0.25,
        noise_std=2.0,
        exposure_range=(1.0, 1.0),
        odometry_noise=0.0,
    )
    return replace(base, **changes)


@dataclass(frozen=True)
class VisionTrialConfig:
    """Settings shared by every vision homing trial.

    Attributes
    ----------
    robot : SimRobotConfig
        The robot: dimension (2, a ground robot with its camera at ``camera_height``; 3,
        a flyer), kinematics, wall margin, and each view's noise and exposure
        (:func:`homing_robot`).
    iterations : int
        Control cycles per trial.
    success_radius : float
        Metres.
    min_distance, max_distance : float
        Start-to-home distance range, metres.
    camera_height : float
        Camera height of the 2D robot, metres.
    height_range : (float, float)
        3D: heights of start and home drawn in this range, metres.
    start_margin : float
        Start and home keep this far (metres) from the walls.
    home_noise_std : float
        Gaussian pixel noise (grey levels) of the snapshot.
    home_exposure : float
        Exposure gain of the snapshot.
    min_inliers : int
        With fewer verified matches the robot is lost: it does not translate that cycle,
        and turns on the spot by ``search_turn_rad`` to look for the home view.
    align_heading : bool or None
        Holonomic robots only: after each step also turn toward the home heading, by the
        rotation of the relative pose fitted to the inliers (a visual compass), at most
        ``kinematics.max_turn_rad`` per cycle. Keeps a narrow camera's view overlapping
        the snapshot. None: on for cameras that are not panoramic.
    search_turn_rad : float
        Turn per cycle while lost (0 disables searching).
    backoff : bool
        Step length backoff near home: when the robot overshot (the new homing direction
        points back against the last step, or the RMS separation-angle error grew by more
        than ``BACKOFF_GROWTH``; smaller rises are matching noise), halve the steps from
        then on; otherwise let them grow back by 1.5x per cycle, up to the controller's
        own length. The last step is carried into the current frame by the turns the
        robot commanded itself (no external reference).
    """

    robot: SimRobotConfig = field(default_factory=homing_robot)
    iterations: int = 60
    success_radius: float = 0.1
    min_distance: float = 1.0
    max_distance: float = 3.0
    camera_height: float = 0.8
    height_range: tuple[float, float] = (0.6, 1.9)
    start_margin: float = 0.5
    home_noise_std: float = 2.0
    home_exposure: float = 1.0
    min_inliers: int = 8
    align_heading: bool | None = None
    search_turn_rad: float = math.pi / 4
    backoff: bool = True

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be positive, got {self.iterations}")
        if not (math.isfinite(self.success_radius) and self.success_radius > 0):
            raise ValueError(f"success radius must be positive, got {self.success_radius!r}")
        if not 0 < self.min_distance <= self.max_distance:
            raise ValueError(
                "need 0 < min_distance <= max_distance, "
                f"got {self.min_distance}, {self.max_distance}"
            )
        if not self.home_noise_std >= 0:
            raise ValueError(f"image noise must be >= 0, got {self.home_noise_std!r}")
        if not (math.isfinite(self.home_exposure) and self.home_exposure > 0):
            raise ValueError(f"exposure gains must be positive, got {self.home_exposure!r}")
        if not (math.isfinite(self.start_margin) and self.start_margin >= 0):
            raise ValueError(f"start_margin must be a number >= 0, got {self.start_margin!r}")

    @property
    def dim(self) -> int:
        """2 (ground robot) or 3 (flyer): the robot's."""
        return self.robot.dim


def sample_start_home(
    world: World, config: VisionTrialConfig, rng: np.random.Generator
) -> tuple[PoseXYZYaw, PoseXYZYaw]:
    """Start and home ``(x, y, z, yaw)`` in one room (not the corridor when there are
    others), 1-3 m apart, headings at least 30 degrees apart; heights drawn in 3D, the
    camera height in 2D."""
    rooms = [r for r in world.plan.rooms if r.name != "corridor"] or list(world.plan.rooms)
    m = config.start_margin + world.plan.wall_thickness / 2
    for _ in range(1000):
        room = rooms[int(rng.integers(len(rooms)))]
        x0, y0, x1, y1 = room.bounds
        home_xy = rng.uniform([x0 + m, y0 + m], [x1 - m, y1 - m])
        d = rng.uniform(config.min_distance, config.max_distance)
        a = rng.uniform(-math.pi, math.pi)
        start_xy = home_xy + d * np.array([math.cos(a), math.sin(a)])
        if room.contains(*start_xy, margin=m):
            break
    else:
        raise ValueError(
            f"could not place start and home {config.min_distance} m apart in {world.name}"
        )
    yaw_h = rng.uniform(-math.pi, math.pi)
    yaw_s = yaw_h + rng.choice([-1, 1]) * rng.uniform(math.pi / 6, math.pi)
    if config.dim == 2:
        hz = (config.camera_height, config.camera_height)
    else:
        hz = rng.uniform(*config.height_range, size=2)
    return (
        (float(start_xy[0]), float(start_xy[1]), float(hz[0]), float(yaw_s)),
        (float(home_xy[0]), float(home_xy[1]), float(hz[1]), float(yaw_h)),
    )


@dataclass
class CycleTimes:
    """Seconds spent per cycle in each stage (filled by :func:`run_vision_trial`)."""

    render: list[float] = field(default_factory=list)
    extract: list[float] = field(default_factory=list)
    match: list[float] = field(default_factory=list)  # match + outlier rejection
    control: list[float] = field(default_factory=list)


def _distance(a: PoseXYZYaw, b: PoseXYZYaw, dim: int) -> float:
    return float(np.linalg.norm(np.subtract(a[:dim], b[:dim])))


def run_vision_trial(
    world: World,
    camera: Camera,
    controller: HomingController,
    vision: VisionConfig,
    config: VisionTrialConfig,
    rng: np.random.Generator,
    observer: Observer = ignore,
    trial: int = 0,
    times: CycleTimes | None = None,
) -> TrialResult:
    """One homing run from rendered images; emits trial events and a CycleRecord per cycle.

    ``controller`` must have its ``max_step`` set (metres). The robot, its views and
    the RANSAC samples all draw from ``rng``.
    """
    dim = config.dim
    start, home = sample_start_home(world, config, rng)
    home_img = render(
        world, home, camera,
        noise_std=config.home_noise_std, exposure=config.home_exposure, rng=rng,
    )  # fmt: skip
    home_view = snapshot_from_image(home_img, camera, vision, thumbnail_width=None)
    robot = SimRobot(world, camera, start, config.robot, rng)
    t0 = float(trial * config.iterations)
    distances = [_distance(start, home, dim)]
    matches, inliers = [], []
    observer(EventRecord(t0, "trial_start", f"trial {trial}", data={"trial": trial}))
    need = MIN_LANDMARKS[dim]
    align = config.align_heading
    if align is None:
        align = not isinstance(camera, Equirectangular)
    align = align and config.robot.kinematics.kind == "holonomic"
    scale, last_rms, last_step, last_yaw = 1.0, math.inf, None, 0.0
    for cycle in range(config.iterations):
        clock = time.perf_counter()
        pose = robot.truth()
        img = robot.observe().image
        t1 = time.perf_counter()
        view = snapshot_from_image(img, camera, vision, thumbnail_width=None)
        t2 = time.perf_counter()
        vm = match_snapshots(view, home_view, rng, vision)
        t3 = time.perf_counter()
        cur, hom = vm.current_bearings, vm.home_bearings
        if dim == 2:
            cur, hom = planar_pair(cur, hom)
        lost = not (vm.inliers >= max(config.min_inliers, need) and len(cur) >= need)
        turn = config.search_turn_rad if lost else 0.0
        if not lost:
            out = controller.step(cur, hom)
            if align:
                turn = _heading_error(vm, dim)
            if config.backoff:
                # The last step in today's body frame, from the turn the robot commanded.
                back = (
                    last_step is not None
                    and float(out.step @ _rotate_yaw(last_step, last_yaw - pose[3])) < 0
                )
                grew = out.rms_error_rad > BACKOFF_GROWTH * last_rms
                scale = max(scale / 2, 1 / 64) if grew or back else min(1.0, scale * 1.5)
                last_rms, last_step, last_yaw = out.rms_error_rad, out.step, pose[3]
                out = replace(out, step=out.step * scale)
        else:
            out = HomingStep(np.zeros(dim), np.zeros(dim), np.zeros(0), float("nan"), False)
        t4 = time.perf_counter()
        if times is not None:
            times.render.append(t1 - clock)
            times.extract.append(t2 - t1)
            times.match.append(t3 - t2)
            times.control.append(t4 - t3)
        matches.append(vm.matches)
        inliers.append(vm.inliers)
        if observer is not ignore:
            record = trial_cycle_record(
                trial, cycle, config.iterations, pose, home, out,
                matches=vm.matches, inliers=vm.inliers, distance=distances[-1],
                image_bgr=img, keypoints_px=view.keypoints_px, matched_px=vm.current_px,
                bearings=cur,
            )  # fmt: skip
            observer(record)
        robot.command(out.step, turn)
        distances.append(_distance(robot.truth(), home, dim))
    result = TrialResult(
        distances[-1],
        iterations_to_success(distances, config.success_radius),
        matches=int(np.median(matches)),
        inliers=int(np.median(inliers)),
    )
    observer(trial_end_event(t0 + config.iterations, trial, result, "m"))
    return result


def _rotate_yaw(v: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """``v`` (2 or 3 components) turned about z by ``angle``."""
    out = np.array(v, dtype=np.float64)
    out[:2] = rotation_2d(angle) @ out[:2]
    return out


def _heading_error(vm: ViewMatch, dim: int) -> float:
    """Yaw from the current heading to the home heading, from the relative pose of the
    inlier bearings (``R`` = current_from_home, so its yaw is home's minus ours)."""
    try:
        r, _ = relative_pose(vm.current_bearings, vm.home_bearings, planar=dim == 2)
    except (ValueError, np.linalg.LinAlgError):
        return 0.0
    return float(math.atan2(r[1, 0], r[0, 0]))


def world_record(world: World, dim: int) -> WorldRecord:
    """The :class:`WorldRecord` of a floor-plan world."""
    return WorldRecord(
        name=world.name, dim=dim, walls_xy=world.walls_xy, wall_height=world.wall_height
    )


def run_vision_trials(
    world: World,
    camera: Camera,
    controller: HomingController,
    vision: VisionConfig,
    config: VisionTrialConfig,
    trials: int,
    seed: int,
    observer: Observer = ignore,
    show_progress: bool = False,
    times: CycleTimes | None = None,
) -> list[TrialResult]:
    """``trials`` seeded trials; trial i uses the i-th child of ``SeedSequence(seed)``."""
    from ..progress import progress

    if trials < 1:
        raise ValueError(f"trials must be positive, got {trials}")
    observer(world_record(world, config.dim))
    children = np.random.SeedSequence(seed).spawn(trials)
    return [
        run_vision_trial(
            world, camera, controller, vision, config, np.random.default_rng(s), observer, i, times
        )
        for i, s in progress(
            list(enumerate(children)), trials, "vision homing", enabled=show_progress
        )
    ]


def default_vision_config(camera: Camera, dim: int, max_features: int = 1000) -> VisionConfig:
    """Feature and outlier settings for homing with ``camera``: the epipolar threshold is
    1.5 pixels' worth of angle (at least 1 degree), planar model in 2D."""
    pixel_deg = (
        360.0 / camera.width if isinstance(camera, Equirectangular) else 150.0 / camera.width
    )
    return VisionConfig(
        features=FeatureConfig(max_features=max_features),
        threshold_deg=max(1.0, 1.5 * pixel_deg),
        planar=dim == 2,
        min_inliers=8,
    )
