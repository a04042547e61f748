"""The homing experiments of ``topo-nav sim homing`` as sweeps, one task per trial.

Trial ``i`` of a run seeded ``seed`` draws from :func:`~topo_nav.sim.sweep.trial_rng`
``(seed, i)``, the same generator as :func:`~topo_nav.sim.trials.run_landmark_trials`
and :func:`~topo_nav.sim.vision_homing.run_vision_trials` give it, so a run on a Dask
cluster gives exactly the serial results. A trial's records are kept by the task and
handed to the observer in trial order, so the run log is the same too.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..core.homing import ALVController, HomingController
from ..records import CycleRecord, Observer, PoseXYZYaw, Record, ignore
from .landmarks import LandmarkWorld
from .sweep import Sweep, trial_rng
from .trials import LandmarkTrialConfig, TrialResult, run_landmark_trial


@dataclass(frozen=True)
class TrialTask:
    """One trial of a sweep: its index (the seed's child) and whether to keep records."""

    seed: int
    index: int
    record: bool = False


@dataclass(frozen=True)
class TrialOutcome:
    """What a trial task returns: the result, where it started and its home (from the
    first cycle), and its records when the task kept them."""

    result: TrialResult
    start: PoseXYZYaw | None
    home: PoseXYZYaw | None
    start_distance: float | None
    records: tuple[Record, ...] = ()


class _Capture:
    """An observer that notes the first cycle's poses and, if asked, keeps every record."""

    def __init__(self, keep: bool, forward: Observer = ignore) -> None:
        self.keep = keep
        self.forward = forward
        self.records: list[Record] = []
        self.first: CycleRecord | None = None

    def __call__(self, record: Record) -> None:
        if self.first is None and isinstance(record, CycleRecord):
            self.first = record
        if self.keep:
            self.records.append(record)
        self.forward(record)

    def outcome(self, result: TrialResult) -> TrialOutcome:
        f = self.first
        return TrialOutcome(
            result,
            None if f is None else tuple(float(v) for v in f.pose),  # type: ignore[arg-type]
            None if f is None or f.home_pose is None else tuple(float(v) for v in f.home_pose),  # type: ignore[arg-type]
            None if f is None else float(f.distance_to_goal),
            tuple(self.records),
        )


def landmark_trial(
    common: tuple[LandmarkWorld, HomingController | ALVController, LandmarkTrialConfig],
    task: TrialTask,
    observer: Observer = ignore,
) -> TrialOutcome:
    """One landmark trial (:func:`~topo_nav.sim.trials.run_landmark_trial`) of a sweep;
    its records go to ``observer`` as they come (in this process) and are kept in the
    outcome when ``task.record`` (for a worker process)."""
    world, controller, config = common
    capture = _Capture(task.record, observer)
    rng = trial_rng(task.seed, task.index)
    result = run_landmark_trial(world, controller, config, rng, capture, task.index)
    return capture.outcome(result)


def vision_trial(
    common: tuple[Any, ...], task: TrialTask, observer: Observer = ignore
) -> TrialOutcome:
    """One rendered-image trial (:func:`~topo_nav.sim.vision_homing.run_vision_trial`);
    ``common`` is ``(world, camera, controller, vision config, trial config)``, the
    records as in :func:`landmark_trial`."""
    from .vision_homing import run_vision_trial

    world, camera, controller, vision, config = common
    capture = _Capture(task.record, observer)
    rng = trial_rng(task.seed, task.index)
    result = run_vision_trial(world, camera, controller, vision, config, rng, capture, task.index)
    return capture.outcome(result)


def sweep_trials(
    kind: str,
    common: tuple[Any, ...],
    trials: int,
    seed: int,
    sweep: Sweep,
    observer: Observer = ignore,
) -> list[TrialOutcome]:
    """``trials`` trials of ``kind`` (``"landmark"`` or ``"vision"``) on ``sweep``, in
    trial order. ``observer`` gets the world record, then each trial's records: as they
    come when serial, or once the trial and those before it are done on a cluster. The
    outcomes hold no records."""
    from dataclasses import replace

    if trials < 1:
        raise ValueError(f"trials must be positive, got {trials}")
    if kind == "landmark":
        fn, world = landmark_trial, common[0]
        observer(_landmark_world_record(world))
        label = "homing trials"
    elif kind == "vision":
        from .vision_homing import world_record

        fn, world = vision_trial, common[0]
        observer(world_record(world, common[4].dim))
        label = "vision homing"
    else:
        raise ValueError(f"kind must be 'landmark' or 'vision', got {kind!r}")
    if sweep.serial:  # in this process: records go to the observer as they come
        fn, record = functools.partial(fn, observer=observer), False
    else:  # a worker keeps a trial's records; they are handed on here in trial order
        record = observer is not ignore
    tasks = [TrialTask(seed, i, record) for i in range(trials)]

    def keep(_: int, out: TrialOutcome) -> TrialOutcome:
        for r in out.records:
            observer(r)
        return replace(out, records=())

    # A landmark trial takes milliseconds: batches, or Dask's overhead would dominate.
    batch = "auto" if kind == "landmark" else 1
    return sweep.run(fn, tasks, common=common, label=label, keep=keep, batch=batch)


def _landmark_world_record(world: LandmarkWorld) -> Record:
    from ..records import WorldRecord

    return WorldRecord(name=world.name, dim=world.dim, landmarks=world.landmarks)


def trial_rows(
    outcomes: Sequence[TrialOutcome],
    seed: int,
    success_radius: float,
    inputs: dict[str, Any],
) -> list[dict[str, Any]]:
    """One row per trial for :func:`~topo_nav.sim.sweep.write_trials_csv`: the trial,
    its seed (``SeedSequence(seed)``'s child ``trial``), the run's ``inputs``, the
    trial's start and home poses and its result."""
    rows = []
    for i, out in enumerate(outcomes):
        r = out.result
        row: dict[str, Any] = {"trial": i, "seed": seed, **inputs}
        for name, pose in (("start", out.start), ("home", out.home)):
            for axis, v in zip(("x", "y", "z", "yaw"), pose or (None,) * 4, strict=True):
                row[f"{name}_{axis}"] = v
        row["start_distance"] = out.start_distance
        row["final_error"] = r.final_error
        row["success"] = r.final_error < success_radius
        row["iterations_to_success"] = r.iterations_to_success
        row["matches"] = r.matches
        row["inliers"] = r.inliers
        rows.append(row)
    return rows
