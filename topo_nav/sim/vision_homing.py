"""Homing from rendered images in the closed loop (``topo-nav sim homing --vision``).

Each trial draws a home and a start pose in one room of a floor-plan world, 1 to 3 m
apart with different headings (and heights in 3D), renders the home snapshot once,
then every cycle: renders the robot's view, extracts features and matches them
against the snapshot, rejects outliers on the epipolar constraint, runs the homing
controller on the inlier bearings and moves the robot. The snapshot and the views get
independent image noise (and, optionally, different exposure), so they are never
pixel-identical.

In 2D the robot is a ground robot with its camera at a fixed height: body bearings are
projected onto the xy plane for the 2D law, and outliers are rejected with the
planar-motion model. In 3D the robot flies (level, changing height) and uses the full
3D law with the general epipolar model. A step that would cross a wall stops short of
it (:meth:`topo_nav.sim.floorplan.World.clip_step`).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.bearings import planar_pair
from ..core.epipolar import relative_pose
from ..core.homing import HomingConfig, HomingController
from ..records import CycleRecord, EventRecord, Observer, WorldRecord, ignore
from ..vision.camera import Camera, Equirectangular, fisheye150
from ..vision.features import FeatureConfig
from ..vision.matching import VisionConfig, match_snapshots, snapshot_from_image
from .floorplan import World, make_world
from .kinematics import BodyPose as Pose
from .kinematics import KinematicsConfig, apply_step
from .render import render
from .trials import TrialResult, iterations_to_success, summarise_trials, trial_end_event

VISION_WORLDS = ("room", "apartment")
BACKOFF_GROWTH = 1.3
#: The adaptive policy's full-step error for image homing: matched features give many
#: pairs whose errors partly cancel in ``V``, so a full step is reached at a smaller mean
#: error than with the landmark simulation's few landmarks; the backoff stops overshoot.
FULL_STEP_ERROR_RAD = 0.04
#: Image size per camera when --image-size is not given (a fisheye sensor is 4:3).
DEFAULT_SIZE = {"equirect": "512x256", "fisheye150": "512x384"}


@dataclass(frozen=True)
class VisionTrialConfig:
    """Settings shared by every vision homing trial.

    Attributes
    ----------
    dim : int
        2 (ground robot, camera at ``camera_height``) or 3 (flyer).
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
    wall_margin : float
        Start and home keep this far from the walls; steps stop this far short of them.
    home_noise_std, view_noise_std : float
        Gaussian pixel noise (grey levels) of the snapshot and of each view.
    home_exposure : float
        Exposure gain of the snapshot.
    view_exposure : (float, float)
        Each view's exposure gain is drawn uniformly from this range.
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
    kinematics : KinematicsConfig
        How the robot moves.
    """

    dim: int = 2
    iterations: int = 60
    success_radius: float = 0.1
    min_distance: float = 1.0
    max_distance: float = 3.0
    camera_height: float = 0.8
    height_range: tuple[float, float] = (0.6, 1.9)
    wall_margin: float = 0.5
    home_noise_std: float = 2.0
    view_noise_std: float = 2.0
    home_exposure: float = 1.0
    view_exposure: tuple[float, float] = (1.0, 1.0)
    min_inliers: int = 8
    align_heading: bool | None = None
    search_turn_rad: float = math.pi / 4
    backoff: bool = True
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {self.dim!r}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be positive, got {self.iterations}")
        if not (math.isfinite(self.success_radius) and self.success_radius > 0):
            raise ValueError(f"success radius must be positive, got {self.success_radius!r}")
        if not 0 < self.min_distance <= self.max_distance:
            raise ValueError(
                "need 0 < min_distance <= max_distance, "
                f"got {self.min_distance}, {self.max_distance}"
            )
        if self.home_noise_std < 0 or self.view_noise_std < 0:
            raise ValueError("image noise must be >= 0")
        lo, hi = self.view_exposure
        if not 0 < lo <= hi or self.home_exposure <= 0:
            raise ValueError(f"exposure gains must be positive, got {self.view_exposure}")
        self.kinematics.check_dim(self.dim)


def sample_start_home(
    world: World, config: VisionTrialConfig, rng: np.random.Generator
) -> tuple[Pose, Pose]:
    """Home and start in one room (not the corridor when there are others), 1-3 m apart,
    headings at least 30 degrees apart; heights drawn in 3D."""
    rooms = [r for r in world.plan.rooms if r.name != "corridor"] or list(world.plan.rooms)
    m = config.wall_margin + world.plan.wall_thickness / 2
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
        return Pose(start_xy, float(yaw_s)), Pose(home_xy, float(yaw_h))
    hz = rng.uniform(*config.height_range, size=2)
    return (
        Pose(np.append(start_xy, hz[0]), float(yaw_s)),
        Pose(np.append(home_xy, hz[1]), float(yaw_h)),
    )


def camera_pose(pose: Pose, config: VisionTrialConfig) -> tuple[float, ...]:
    """The render pose (x, y, z, yaw, pitch, roll) of a robot pose."""
    p = pose.position
    z = float(p[2]) if pose.dim == 3 else config.camera_height
    return (float(p[0]), float(p[1]), z, pose.yaw, pose.pitch, pose.roll)


@dataclass
class CycleTimes:
    """Seconds spent per cycle in each stage (filled by :func:`run_vision_trial`)."""

    render: list[float] = field(default_factory=list)
    extract: list[float] = field(default_factory=list)
    match: list[float] = field(default_factory=list)  # match + outlier rejection
    control: list[float] = field(default_factory=list)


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
    """One homing run from rendered images; emits trial events and a CycleRecord per cycle."""
    start, home = sample_start_home(world, config, rng)
    home_img = render(
        world, camera_pose(home, config), camera,
        noise_std=config.home_noise_std, exposure=config.home_exposure, rng=rng,
    )  # fmt: skip
    home_view = snapshot_from_image(home_img, camera, vision, thumbnail_width=None)
    pose = start
    t0 = float(trial * config.iterations)
    distances = [float(np.linalg.norm(pose.position - home.position))]
    matches, inliers = [], []
    observer(EventRecord(t0, "trial_start", f"trial {trial}", data={"trial": trial}))
    zmin, zmax = 0.2, world.wall_height - 0.2
    need = 3 if config.dim == 2 else 4
    align = config.align_heading
    if align is None:
        align = not isinstance(camera, Equirectangular)
    align = align and config.kinematics.kind == "holonomic"
    scale, last_rms, last_step, last_yaw = 1.0, math.inf, None, 0.0
    for cycle in range(config.iterations):
        clock = time.perf_counter()
        img = render(
            world, camera_pose(pose, config), camera,
            noise_std=config.view_noise_std, exposure=rng.uniform(*config.view_exposure), rng=rng,
        )  # fmt: skip
        t1 = time.perf_counter()
        view = snapshot_from_image(img, camera, vision, thumbnail_width=None)
        t2 = time.perf_counter()
        vm = match_snapshots(view, home_view, rng, vision)
        t3 = time.perf_counter()
        cur, hom = vm.current_bearings, vm.home_bearings
        if config.dim == 2:
            cur, hom = planar_pair(cur, hom)
        lost = not (vm.inliers >= max(config.min_inliers, need) and len(cur) >= need)
        turn = config.search_turn_rad if lost else 0.0
        if not lost:
            out = controller.step(cur, hom)
            step, vector, errors, rms = out.step, out.vector, out.errors_rad, out.rms_error_rad
            if align:
                turn = _heading_error(vm, config.dim)
            if config.backoff:
                # The last step in today's body frame, from the turn the robot commanded.
                back = (
                    last_step is not None
                    and float(step @ _rotate_yaw(last_step, last_yaw - pose.yaw)) < 0
                )
                grew = rms > BACKOFF_GROWTH * last_rms
                scale = max(scale / 2, 1 / 64) if grew or back else min(1.0, scale * 1.5)
                last_rms, last_step, last_yaw = rms, step, pose.yaw
                step = step * scale
        else:
            step = vector = np.zeros(config.dim)
            errors, rms = np.zeros(0), float("nan")
        t4 = time.perf_counter()
        if times is not None:
            times.render.append(t1 - clock)
            times.extract.append(t2 - t1)
            times.match.append(t3 - t2)
            times.control.append(t4 - t3)
        matches.append(vm.matches)
        inliers.append(vm.inliers)
        if observer is not ignore:
            observer(
                CycleRecord(
                    cycle=trial * config.iterations + cycle,
                    stamp=t0 + cycle,
                    pose=pose.as_record(),
                    home_pose=home.as_record(),
                    target_node=None,
                    matches=vm.matches,
                    inliers=vm.inliers,
                    errors_rad=errors,
                    rms_error_rad=rms,
                    homing_vector=vector,
                    step=step,
                    image_bgr=img,
                    keypoints_px=view.keypoints_px,
                    matched_px=vm.current_px,
                    bearings=cur,
                    distance_to_goal=distances[-1],
                )
            )
        moved = apply_step(pose, step, config.kinematics)
        target = world.clip_step(pose.position, moved.position, margin=config.wall_margin / 2)
        if config.dim == 3:
            target[2] = min(max(target[2], zmin), zmax)
        limit = config.kinematics.max_turn_rad
        yaw = moved.yaw + min(max(turn, -limit), limit)
        pose = Pose(target, math.remainder(yaw, 2 * math.pi), moved.pitch, moved.roll)
        distances.append(float(np.linalg.norm(pose.position - home.position)))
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
    c, s = math.cos(angle), math.sin(angle)
    out = np.array(v, dtype=np.float64)
    out[0], out[1] = c * v[0] - s * v[1], s * v[0] + c * v[1]
    return out


def _heading_error(vm, dim: int) -> float:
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


def make_camera(name: str, width: int, height: int) -> Camera:
    """``"equirect"`` or ``"fisheye150"`` at ``width`` x ``height`` pixels."""
    if name == "equirect":
        return Equirectangular(width, height)
    if name == "fisheye150":
        return fisheye150(width, height)
    raise ValueError(f"camera must be 'equirect' or 'fisheye150', got {name!r}")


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


def _arg(args: argparse.Namespace, name: str, default: Any) -> Any:
    value = getattr(args, name, None)
    return default if value is None else value


def parse_image_size(text: str) -> tuple[int, int]:
    """``"512x256"`` -> (512, 256)."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"--image-size must look like WIDTHxHEIGHT, got {text!r}") from None
    if w < 16 or h < 16:
        raise ValueError(f"--image-size must be at least 16x16, got {text!r}")
    return w, h


def run_from_args(args: argparse.Namespace, observer: Observer = ignore) -> dict[str, Any]:
    """Run ``topo-nav sim homing --vision`` from parsed flags; return the JSON summary.

    Reads ``--world`` (room or apartment), ``--camera``, ``--image-size``, ``--dim``,
    ``--features`` (ORB keypoints per image; default 1000, values below 50 are taken as
    the landmark simulation's default and replaced by 1000), ``--pairs``,
    ``--weighting``, ``--policy``, ``--gain``, ``--max-step`` (default 0.25 m),
    ``--kinematics``, ``--iterations`` (60), ``--trials`` (50), ``--seed``,
    ``--success-radius`` (0.1 m).
    ``--noise-deg`` and ``--outliers`` act on bearings in the landmark simulation; here
    they are rejected when non-zero, since image noise is in the rendering.
    """
    name = _arg(args, "world", "room")
    if name not in VISION_WORLDS:
        raise ValueError(f"--vision needs --world room or apartment, got {name!r}")
    for flag in ("noise_deg", "outliers"):
        if _arg(args, flag, 0.0):
            raise ValueError(
                f"--{flag.replace('_', '-')} applies to landmark worlds only, not --vision"
            )
    dim = int(_arg(args, "dim", 2))
    cam_name = _arg(args, "camera", "equirect")
    w, h = parse_image_size(_arg(args, "image_size", DEFAULT_SIZE.get(cam_name, "512x256")))
    camera = make_camera(cam_name, w, h)
    n_feat = int(_arg(args, "features", 1000))
    n_feat = 1000 if n_feat < 50 else n_feat
    kind = _arg(args, "kinematics", "holonomic")
    config = VisionTrialConfig(
        dim=dim,
        iterations=int(_arg(args, "iterations", 60)),
        success_radius=float(_arg(args, "success_radius", 0.1)),
        kinematics=KinematicsConfig(kind=kind),
    )
    controller = HomingController(
        HomingConfig(
            pairs=_arg(args, "pairs", "ring"),
            weighting=_arg(args, "weighting", "linear"),
            policy=_arg(args, "policy", "adaptive"),
            gain=float(_arg(args, "gain", 10.0)),
            max_step=float(_arg(args, "max_step", 0.25)),
            full_step_error_rad=FULL_STEP_ERROR_RAD,
        )
    )
    world = make_world(name, seed=0)
    vision = default_vision_config(camera, dim, n_feat)
    seed = int(_arg(args, "seed", 0))
    results = run_vision_trials(
        world, camera, controller, vision, config, int(_arg(args, "trials", 50)), seed,
        observer, show_progress=not getattr(args, "json", False),
    )  # fmt: skip
    summary = summarise_trials(
        results, world=name, dim=dim, features=n_feat, iterations=config.iterations,
        success_radius=config.success_radius, seed=seed,
    )  # fmt: skip
    summary["camera"] = cam_name
    summary["image_size"] = [w, h]
    return summary
