"""Monte-Carlo homing trials: the landmark loop of the paper's simulation, and the summary
that ``topo-nav sim homing`` prints (also used for ``--vision`` runs).

A trial succeeds when its distance to home after the last iteration is below the success
radius. ``iterations_to_success`` is the number of iterations after which the robot was
within the radius and stayed there until the end (``None`` for a failed trial).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..core.homing import ALVController, HomingController, HomingStep
from ..records import CycleRecord, EventRecord, Observer, PoseXYZYaw, WorldRecord, ignore
from .kinematics import KinematicsConfig, apply_step
from .landmarks import (
    LandmarkWorld,
    add_bearing_noise,
    body_bearings,
    pick_features,
    sample_pose,
    wrong_correspondences,
)


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one homing trial.

    Attributes
    ----------
    final_error : float
        Distance to home after the last iteration, world units.
    iterations_to_success : int or None
        Iterations after which the robot stayed within the success radius; None if the
        trial failed.
    matches, inliers : int or None
        Median feature matches and outlier-rejection inliers per cycle (vision runs);
        None in the landmark simulation.
    """

    final_error: float
    iterations_to_success: int | None
    matches: int | None = None
    inliers: int | None = None


def iterations_to_success(distances: Sequence[float], radius: float) -> int | None:
    """Given the distance to home before the first step and after each step
    (``iterations + 1`` values), the number of steps after which every later distance is
    below ``radius``; ``None`` if the last one is not."""
    d = np.asarray(distances, dtype=np.float64)
    if d.size == 0 or not d[-1] < radius:
        return None
    outside = np.flatnonzero(d >= radius)
    return 0 if outside.size == 0 else int(outside[-1]) + 1


#: What a summary's ``features`` counts (its ``features_counted``): in the landmark
#: simulation the landmarks picked each cycle, with ``--vision`` the most keypoints
#: detected in each image.
FEATURES_COUNTED = ("landmarks_per_cycle", "max_keypoints_per_image")


def _median(values: Iterable[float]) -> float:
    return float(np.median(np.asarray(list(values), dtype=np.float64)))


def summarise_trials(
    results: Sequence[TrialResult],
    *,
    world: str,
    dim: int,
    features: int,
    features_counted: str,
    iterations: int,
    success_radius: float,
    seed: int,
) -> dict[str, Any]:
    """The JSON object of ``topo-nav sim homing --json`` for a list of trials.

    ``features_counted`` (one of :data:`FEATURES_COUNTED`) says what ``features`` counts.
    ``matches`` and ``inliers`` (``{"median"}``) appear only when the trials have them.
    """
    if not results:
        raise ValueError("no trials to summarise")
    if features_counted not in FEATURES_COUNTED:
        raise ValueError(
            f"features_counted must be one of {FEATURES_COUNTED}, got {features_counted!r}"
        )
    errors = np.array([r.final_error for r in results], dtype=np.float64)
    ok = [r.iterations_to_success for r in results if r.final_error < success_radius]
    its = [i for i in ok if i is not None]
    summary: dict[str, Any] = {
        "world": world,
        "dim": int(dim),
        "trials": len(results),
        "features": int(features),
        "features_counted": features_counted,
        "iterations": int(iterations),
        "success_radius": float(success_radius),
        "seed": int(seed),
        "success_rate": float(np.mean(errors < success_radius)),
        "final_error": {
            "median": float(np.median(errors)),
            "p90": float(np.percentile(errors, 90)),
            "max": float(np.max(errors)),
        },
        "iterations_to_success": {
            "median": _median(its) if its else None,
            "max": int(max(its)) if its else None,
        },
    }
    for name in ("matches", "inliers"):
        values = [getattr(r, name) for r in results if getattr(r, name) is not None]
        if values:
            summary[name] = {"median": _median(values)}
    return summary


def format_table(summary: dict[str, Any]) -> str:
    """A readable two-column table of a :func:`summarise_trials` summary."""

    def num(x: Any) -> str:
        if x is None:
            return "-"
        if isinstance(x, float) and not x.is_integer():
            return f"{x:.4g}"
        return str(int(x)) if isinstance(x, float) else str(x)

    fe, its = summary["final_error"], summary["iterations_to_success"]
    rows = [
        ("world", f"{summary['world']} ({summary['dim']}D)"),
        ("trials", num(summary["trials"])),
        (summary["features_counted"].replace("_", " "), num(summary["features"])),
        ("iterations", num(summary["iterations"])),
        ("seed", num(summary["seed"])),
        ("success radius", num(summary["success_radius"])),
        ("success rate", f"{100.0 * summary['success_rate']:.1f}%"),
        ("final error median", num(fe["median"])),
        ("final error p90", num(fe["p90"])),
        ("final error max", num(fe["max"])),
        ("iterations to success median", num(its["median"])),
        ("iterations to success max", num(its["max"])),
    ]
    for name in ("matches", "inliers"):
        if name in summary:
            rows.append((f"{name} median", num(summary[name]["median"])))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


@dataclass(frozen=True)
class LandmarkTrialConfig:
    """Settings of the landmark simulation shared by every trial.

    Attributes
    ----------
    features : int
        Landmarks picked afresh at random in each cycle.
    iterations : int
        Control cycles per trial.
    success_radius : float or None
        World units; None (default): a hundredth of the world's size (the paper's 1 unit
        in its 100-unit room).
    noise_rad : float
        Standard deviation of the Gaussian bearing noise, on home and current views.
    outliers : float
        Probability that a row of the current view is a wrong correspondence.
    tilt_rad : float
        3D only: pitch and roll of start and home drawn in ``[-tilt_rad, tilt_rad]``.
    kinematics : KinematicsConfig
        How the robot moves.
    """

    features: int
    iterations: int = 50
    success_radius: float | None = None
    noise_rad: float = 0.0
    outliers: float = 0.0
    tilt_rad: float = 0.0
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)

    def __post_init__(self) -> None:
        if self.features < 1:
            raise ValueError(f"features must be positive, got {self.features}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be positive, got {self.iterations}")
        r = self.success_radius
        if r is not None and not (math.isfinite(r) and r > 0):
            raise ValueError(f"success radius must be positive, got {r!r}")
        if not (math.isfinite(self.noise_rad) and self.noise_rad >= 0):
            raise ValueError(f"bearing noise must be >= 0, got {self.noise_rad!r}")
        if not (0.0 <= self.outliers < 1.0):
            raise ValueError(f"outlier fraction must be in [0, 1), got {self.outliers!r}")
        if not (0.0 <= self.tilt_rad < math.pi / 2):
            raise ValueError(f"tilt must be in [0, pi/2) radians, got {self.tilt_rad!r}")

    def radius_in(self, world: LandmarkWorld) -> float:
        """The success radius in ``world``'s units."""
        return self.success_radius if self.success_radius is not None else world.scale / 100


def trial_cycle_record(
    trial: int,
    cycle: int,
    iterations: int,
    pose: PoseXYZYaw,
    home_pose: PoseXYZYaw,
    out: HomingStep,
    *,
    matches: int,
    inliers: int,
    distance: float,
    **extra: Any,
) -> CycleRecord:
    """The :class:`CycleRecord` of cycle ``cycle`` of trial ``trial``: cycles are
    numbered on across trials, one second apart (``trial * iterations + cycle``).
    ``extra`` fills the optional fields (bearings, images, landmark ids)."""
    n = trial * iterations + cycle
    return CycleRecord(
        cycle=n,
        stamp=float(n),
        pose=pose,
        home_pose=home_pose,
        target_node=None,
        matches=matches,
        inliers=inliers,
        errors_rad=out.errors_rad,
        rms_error_rad=out.rms_error_rad,
        homing_vector=out.vector,
        step=out.step,
        distance_to_goal=distance,
        **extra,
    )


def trial_end_event(stamp: float, trial: int, result: TrialResult, unit: str = "") -> EventRecord:
    """The ``trial_end`` event that closes one trial of a homing experiment."""
    text = f"trial {trial}: final error {result.final_error:.4g}" + (f" {unit}" if unit else "")
    return EventRecord(
        stamp, "trial_end", text, data={"trial": trial, "final_error": result.final_error}
    )


def run_landmark_trial(
    world: LandmarkWorld,
    controller: HomingController | ALVController,
    config: LandmarkTrialConfig,
    rng: np.random.Generator,
    observer: Observer = ignore,
    trial: int = 0,
) -> TrialResult:
    """One homing run from a random start to a random home in ``world``.

    ``controller`` is the paper's law or the ALV baseline, which also gets
    ``current_from_home=`` the true rotation (ALV needs a compass). A controller whose
    ``max_step`` is unset takes a twentieth of the world's size
    (:meth:`~topo_nav.core.homing.HomingController.for_world`). Emits ``trial_start``, one
    :class:`CycleRecord` per cycle and ``trial_end``; cycle stamps are
    ``trial * iterations + cycle`` seconds. In a record, ``landmark_ids`` are the
    landmarks the current bearings really point at (a wrong correspondence shows as an
    id that differs from the home row's), ``matches`` the features per cycle and
    ``inliers`` the rows that are right.
    """
    controller = controller.for_world(world.scale)
    radius = config.radius_in(world)
    n_landmarks = world.landmarks.shape[0]
    if config.features > n_landmarks:
        raise ValueError(f"features ({config.features}) exceed landmarks ({n_landmarks})")
    home = sample_pose(world, rng, config.tilt_rad)
    pose = sample_pose(world, rng, config.tilt_rad, avoid_yaw=home.yaw)
    all_ids = np.arange(n_landmarks)
    # The home snapshot is taken once: its noise is fixed for the whole trial.
    home_view = add_bearing_noise(body_bearings(world, home, all_ids), config.noise_rad, rng)
    t0 = float(trial * config.iterations)
    distances = [float(np.linalg.norm(pose.position - home.position))]
    observer(EventRecord(t0, "trial_start", f"trial {trial}", data={"trial": trial}))
    for cycle in range(config.iterations):
        ids = pick_features(n_landmarks, config.features, rng)
        seen = wrong_correspondences(ids, config.outliers, n_landmarks, rng)
        current = add_bearing_noise(body_bearings(world, pose, seen), config.noise_rad, rng)
        if isinstance(controller, ALVController):
            compass = pose.world_from_body().T @ home.world_from_body()
            out = controller.step(current, home_view[ids], current_from_home=compass)
        else:
            out = controller.step(current, home_view[ids])
        record = trial_cycle_record(
            trial, cycle, config.iterations, pose.as_record(), home.as_record(), out,
            matches=config.features, inliers=int(np.count_nonzero(seen == ids)),
            distance=distances[-1], bearings=current, landmark_ids=seen.astype(np.int64),
        )  # fmt: skip
        observer(record)
        pose = apply_step(pose, out.step, config.kinematics)
        pose = replace(pose, position=world.keep_inside(pose.position))
        distances.append(float(np.linalg.norm(pose.position - home.position)))
    result = TrialResult(distances[-1], iterations_to_success(distances, radius))
    observer(trial_end_event(t0 + config.iterations, trial, result))
    return result


def run_landmark_trials(
    world: LandmarkWorld,
    controller: HomingController | ALVController,
    config: LandmarkTrialConfig,
    trials: int,
    seed: int,
    observer: Observer = ignore,
    show_progress: bool = False,
) -> list[TrialResult]:
    """``trials`` seeded trials; trial i uses the i-th child of ``SeedSequence(seed)``
    (independent of the others, so a single trial can be rerun alone)."""
    from ..progress import progress

    if trials < 1:
        raise ValueError(f"trials must be positive, got {trials}")
    observer(WorldRecord(name=world.name, dim=world.dim, landmarks=world.landmarks))
    children = np.random.SeedSequence(seed).spawn(trials)
    return [
        run_landmark_trial(world, controller, config, np.random.default_rng(s), observer, i)
        for i, s in progress(
            list(enumerate(children)), trials, "homing trials", enabled=show_progress
        )
    ]
