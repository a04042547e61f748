"""``topo-nav sim homing``: the paper's Monte-Carlo homing experiment.

Landmark worlds (``paper2d``, ``paper3d``) run :mod:`topo_nav.sim.trials`; ``--vision``
and the floor-plan worlds (``room``, ``apartment``) run
:mod:`topo_nav.sim.vision_homing`. This module turns the flags into their configs; both
print the same summary (:func:`topo_nav.sim.trials.summarise_trials`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from .. import records
from ..core.bearings import MIN_LANDMARKS
from ._args import CAMERA_NAMES, HOMING_WORLDS, LANDMARK_WORLDS, feature_count, parse_size, seed_arg
from ._json import dumps_json

#: ``--image-size`` per camera when it is not given (a fisheye sensor is 4:3).
DEFAULT_IMAGE_SIZE = {"equirect": "512x256", "fisheye150": "512x384"}
#: Defaults that differ between landmark worlds and ``--vision``.
LANDMARK_DEFAULTS = {"iterations": 50, "trials": 100, "scale": 100.0, "landmarks": 800}
VISION_DEFAULTS = {"iterations": 60, "trials": 50, "max_step": 0.25, "success_radius": 0.1}
VISION_FEATURES = 1000
#: Sides of a landmark room ``--scale`` takes, metres: far outside, squared distances
#: overflow or underflow in float64.
SCALE_RANGE = (1e-6, 1e6)
#: Most ``--trials`` a run takes (each trial gets its own seed, spawned up front).
MAX_TRIALS = 1_000_000
#: Flags of the landmark simulation only, with the value that means "not given".
LANDMARK_ONLY = {
    "scale": None, "landmarks": None, "per_cycle": None, "noise_deg": 0.0, "outliers": 0.0,
    "tilt_deg": 0.0,
}  # fmt: skip


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``sim`` and its ``homing`` and ``serve`` subcommands."""
    from ._sim_serve import register_serve

    sim = subparsers.add_parser("sim", help="simulations", description="Simulations.")
    sub = sim.add_subparsers(dest="sim_command", required=True, metavar="SIMULATION")
    register_homing(sub)
    register_serve(sub)


def register_homing(sub: argparse._SubParsersAction) -> None:
    """Add ``sim homing``."""
    h = sub.add_parser(
        "homing",
        help="Monte-Carlo bearing-only homing trials",
        description=(
            "Home from random starts to random home positions and report the final "
            "errors. Landmark worlds follow the paper (Fig. 7); --vision renders images."
        ),
    )
    h.add_argument(
        "--world", choices=HOMING_WORLDS, default="paper2d", metavar="WORLD", help="%(choices)s"
    )
    h.add_argument("--pairs", choices=["ring", "all"], default="ring")
    h.add_argument("--weighting", choices=["linear", "cosine"], default="linear")
    h.add_argument("--policy", choices=["adaptive", "fixed"], default="adaptive")
    h.add_argument("--gain", type=float, default=None, help="fixed policy: distance per radian")
    h.add_argument(
        "--max-step", type=float, default=None, help="longest step (scale/20; --vision 0.25 m)"
    )
    h.add_argument("--kinematics", choices=["holonomic", "unicycle", "flyer"], default="holonomic")
    h.add_argument(
        "--iterations", type=int, default=None, help="cycles per trial (50; --vision 60)"
    )
    h.add_argument("--trials", type=int, default=None, help="number of trials (100; --vision 50)")
    h.add_argument("--seed", type=seed_arg, default=0)
    h.add_argument(
        "--success-radius", type=float, default=None, help="default scale/100; --vision 0.1 m"
    )
    h.add_argument(
        "--robust",
        type=float,
        default=None,
        metavar="C",
        help="Huber-weight pairs whose error exceeds C x the median (against outliers)",
    )
    h.add_argument("--dim", type=int, choices=[2, 3], default=None)
    h.add_argument("--json", action="store_true", help="print one JSON object")
    sw = h.add_argument_group("sweep (where the trials run)")
    sw.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="1 (default): serial; N > 1: a local Dask cluster of N processes (topo-nav[sweep])",
    )
    sw.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the trials on an existing Dask cluster, e.g. tcp://HOST:8786",
    )
    sw.add_argument(
        "--trials-csv",
        type=Path,
        default=None,
        metavar="FILE",
        help="write one row per trial (seed, start, home, result) to this CSV file",
    )
    lm = h.add_argument_group("landmark worlds")
    lm.add_argument("--scale", type=float, default=None, help="side of the room (default 100)")
    lm.add_argument("--landmarks", type=int, default=None, help="landmarks on the walls (800)")
    # --features once meant this here; it is still read so for landmark worlds.
    lm.add_argument(
        "--landmarks-per-cycle",
        dest="per_cycle",
        type=int,
        default=None,
        metavar="N",
        help="landmarks picked per cycle (default 3 in 2D, 4 in 3D; the JSON's features, "
        "with features_counted: landmarks_per_cycle)",
    )
    lm.add_argument("--noise-deg", type=float, default=0.0, help="bearing noise, degrees")
    lm.add_argument("--outliers", type=float, default=0.0, help="fraction of wrong matches")
    lm.add_argument(
        "--tilt-deg",
        type=float,
        default=0.0,
        help="3D: pitch and roll of start and home drawn in [-T, T] degrees (0)",
    )
    v = h.add_argument_group("vision (rendered worlds)")
    v.add_argument("--vision", action="store_true", help="render images and match features")
    v.add_argument("--camera", choices=CAMERA_NAMES, default="equirect")
    v.add_argument(
        "--image-size", default=None, metavar="WxH", help="512x256 (equirect), 512x384 (fisheye)"
    )
    v.add_argument(
        "--features",
        type=feature_count,
        default=None,
        metavar="N",
        help=f"most keypoints detected per image ({VISION_FEATURES}; the JSON's features, "
        "with features_counted: max_keypoints_per_image)",
    )
    from ..runlog import add_log_arguments

    add_log_arguments(h)
    h.set_defaults(func=run)


def run(args: argparse.Namespace, observer: records.Observer = records.ignore) -> int:
    """Run the trials the flags describe and print the summary; returns the exit code.

    The run is logged (``--log`` / ``--no-log``) unless the caller passes an observer.
    """
    import contextlib

    from ..runlog import open_run_log

    vision = args.vision or args.world not in LANDMARK_WORLDS
    # Check every flag before a log is opened.
    plan = vision_plan(args) if vision else landmark_plan(args)
    plan.update(sweep_plan(args))
    config = {k: v for k, v in vars(args).items() if k != "func"}
    if observer is records.ignore:
        from ..runlog import LogSetup

        setup = LogSetup(args.kinematics, cycle_time=1.0)  # the trials' cycles are 1 s apart
        log = open_run_log(args, "sim homing", config, args.seed, setup)
    else:
        log = contextlib.nullcontext(observer)
    with log as observer:
        summary = (
            run_vision_homing(plan, observer) if vision else run_landmark_homing(plan, observer)
        )
    written = getattr(observer, "path", None)  # where the log went (a taken name moves it)
    if args.json:
        print(dumps_json({**summary, "log": None if written is None else str(written)}))
    else:
        from ..sim.trials import format_table

        print(format_table(summary))
        if written is not None:
            print(f"run log: {written}")
    return 0


def sweep_plan(args: argparse.Namespace) -> dict[str, Any]:
    """Check ``--workers``, ``--scheduler`` and ``--trials-csv``; the plan's sweep keys."""
    from ..errors import InputError
    from ..sim.sweep import check_engine

    workers, scheduler = args.workers, args.scheduler
    check_engine(workers, scheduler)
    csv = args.trials_csv
    if csv is not None and Path(csv).is_dir():
        raise InputError(f"--trials-csv {csv} is a directory; give a file name")
    log = getattr(args, "log", None)
    if csv is not None and log is not None:
        from ..files.atomic import check_distinct

        check_distinct(csv, log, f"--trials-csv {csv}: is the run log's path (--log); give another")
    if csv is not None:  # an earlier trials CSV (its header starts "trial,seed,") only
        from ..files.atomic import OutputKind, check_output

        kind = OutputKind("trials CSV of sim homing", lambda h: h.startswith(b"trial,seed,"))
        check_output(csv, "--trials-csv", kind, force=bool(getattr(args, "force", False)))
    return {"workers": workers, "scheduler": scheduler, "trials_csv": csv}


def _sweep_trials(
    kind: str, plan: dict[str, Any], common: tuple[Any, ...], observer: records.Observer
) -> list[Any]:
    """The outcomes of the plan's trials, on the engine ``--workers`` / ``--scheduler``
    name (serial by default: no Dask)."""
    from ..sim.homing_sweep import sweep_trials
    from ..sim.sweep import Sweep

    sweep = Sweep(plan.get("workers", 1), plan.get("scheduler"), plan["progress"])
    with sweep:
        return sweep_trials(kind, common, plan["trials"], plan["seed"], sweep, observer)


def _write_trials(
    plan: dict[str, Any], outcomes: list[Any], radius: float, inputs: dict[str, Any]
) -> None:
    """``--trials-csv``: one row per trial."""
    if plan.get("trials_csv") is None:
        return
    from ..sim.homing_sweep import trial_rows
    from ..sim.sweep import write_trials_csv

    write_trials_csv(plan["trials_csv"], trial_rows(outcomes, plan["seed"], radius, inputs))


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"--{name} must be a positive number, got {value!r}")
    return float(value)


def _count(
    name: str, value: int | None, default: int, least: int = 1, most: int | None = None
) -> int:
    n = default if value is None else value
    if n < least:
        raise ValueError(f"--{name} must be at least {least}, got {n}")
    if most is not None and n > most:
        raise ValueError(f"--{name} must be at most {most:,}, got {n:,}")
    return n


def _homing_config(args: argparse.Namespace, max_step: float | None, **fixed: Any) -> Any:
    from ..core.homing import HomingConfig

    homing: dict[str, Any] = {"pairs": args.pairs, "weighting": args.weighting}
    homing["policy"] = args.policy
    if args.gain is not None:
        homing["gain"] = _positive("gain", args.gain)
    if args.robust is not None:
        homing["robust_scale"] = _positive("robust", args.robust)
    return HomingConfig(max_step=max_step, **homing, **fixed)


def landmark_plan(args: argparse.Namespace) -> dict[str, Any]:
    """Check the flags of a landmark-world run; the pieces it needs."""
    from ..sim.kinematics import KinematicsConfig
    from ..sim.trials import LandmarkTrialConfig

    dim = _landmark_dims()[args.world]
    if args.dim is not None and args.dim != dim:
        raise ValueError(f"--world {args.world} is {dim}D, but --dim {args.dim} was given")
    if args.image_size is not None:
        raise ValueError("--image-size applies to --vision only")
    scale = _positive("scale", LANDMARK_DEFAULTS["scale"] if args.scale is None else args.scale)
    if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        raise ValueError(
            f"--scale must be between {SCALE_RANGE[0]:g} and {SCALE_RANGE[1]:g} m, got {scale:g}"
        )
    per_cycle, flag = args.per_cycle, "--landmarks-per-cycle"
    if per_cycle is None and args.features is not None:  # the old name
        per_cycle, flag = args.features, "--features (now --landmarks-per-cycle)"
    per_cycle = MIN_LANDMARKS[dim] if per_cycle is None else per_cycle
    if per_cycle < MIN_LANDMARKS[dim]:
        raise ValueError(f"{flag} must be at least {MIN_LANDMARKS[dim]} in {dim}D, got {per_cycle}")
    landmarks = LANDMARK_DEFAULTS["landmarks"] if args.landmarks is None else args.landmarks
    if landmarks < per_cycle:
        raise ValueError(f"--landmarks ({landmarks}) must be at least {flag} ({per_cycle})")
    iterations = _count("iterations", args.iterations, LANDMARK_DEFAULTS["iterations"])
    trials = _count("trials", args.trials, LANDMARK_DEFAULTS["trials"], most=MAX_TRIALS)
    max_step = None if args.max_step is None else _positive("max-step", args.max_step)
    radius = scale / 100 if args.success_radius is None else args.success_radius
    radius = _positive("success-radius", radius)
    if not (math.isfinite(args.noise_deg) and args.noise_deg >= 0):
        raise ValueError(f"--noise-deg must be >= 0, got {args.noise_deg!r}")
    if not (0.0 <= args.outliers < 1.0):
        raise ValueError(f"--outliers must be a fraction in [0, 1), got {args.outliers!r}")
    if not (0.0 <= args.tilt_deg < 90.0):
        raise ValueError(f"--tilt-deg must be in [0, 90), got {args.tilt_deg!r}")
    if args.tilt_deg and dim == 2:
        raise ValueError("--tilt-deg applies to 3D worlds only")
    kinematics = KinematicsConfig(kind=args.kinematics)
    kinematics.check_dim(dim)
    config = LandmarkTrialConfig(
        features=per_cycle,
        iterations=iterations,
        success_radius=radius,
        noise_rad=math.radians(args.noise_deg),
        outliers=args.outliers,
        tilt_rad=math.radians(args.tilt_deg),
        kinematics=kinematics,
    )
    return {
        "world": args.world, "dim": dim, "scale": scale, "landmarks": landmarks,
        "homing": _homing_config(args, max_step), "config": config, "trials": trials,
        "seed": args.seed, "progress": not args.json,
    }  # fmt: skip


def _landmark_dims() -> dict[str, int]:
    from ..sim.landmarks import LANDMARK_WORLDS as dims

    return dims


def run_landmark_homing(
    plan: dict[str, Any], observer: records.Observer = records.ignore
) -> dict[str, Any]:
    """The landmark simulation of a :func:`landmark_plan`; returns the JSON summary."""
    import numpy as np

    from ..core.homing import HomingController
    from ..sim.landmarks import make_world
    from ..sim.trials import summarise_trials

    config = plan["config"]
    rng = np.random.default_rng(plan["seed"])
    world = make_world(plan["world"], rng, plan["scale"], plan["landmarks"])
    common = (world, HomingController(plan["homing"]), config)
    outcomes = _sweep_trials("landmark", plan, common, observer)
    results = [o.result for o in outcomes]
    _write_trials(plan, outcomes, config.radius_in(world), {
        "world": plan["world"], "dim": plan["dim"], "scale": plan["scale"],
        "landmarks": plan["landmarks"], "features": config.features,
        "iterations": config.iterations, "noise_rad": config.noise_rad,
        "outliers": config.outliers, "tilt_rad": config.tilt_rad,
        "kinematics": config.kinematics.kind, **_homing_inputs(plan["homing"]),
    })  # fmt: skip
    return summarise_trials(
        results, world=plan["world"], dim=plan["dim"], features=config.features,
        features_counted="landmarks_per_cycle", iterations=config.iterations,
        success_radius=config.success_radius, seed=plan["seed"],
    )  # fmt: skip


def _homing_inputs(homing: Any) -> dict[str, Any]:
    """The homing law's settings, as CSV columns."""
    return {
        "pairs": homing.pairs, "weighting": homing.weighting, "policy": homing.policy,
        "max_step": homing.max_step, "robust_scale": homing.robust_scale,
    }  # fmt: skip


def vision_plan(args: argparse.Namespace) -> dict[str, Any]:
    """Check the flags of a ``--vision`` run; the pieces it needs."""
    from ..files.images import check_size
    from ..io.calibration import load_camera
    from ..sim.vision_homing import (
        FULL_STEP_ERROR_RAD,
        VisionTrialConfig,
        default_vision_config,
        homing_robot,
    )

    if args.world in LANDMARK_WORLDS:
        rendered = ", ".join(w for w in HOMING_WORLDS if w not in LANDMARK_WORLDS)
        raise ValueError(f"--vision needs a rendered --world ({rendered}), got {args.world!r}")
    for name, unset in LANDMARK_ONLY.items():
        if getattr(args, name) != unset:
            flag = "--landmarks-per-cycle" if name == "per_cycle" else f"--{name.replace('_', '-')}"
            raise ValueError(f"{flag} applies to landmark worlds only, not --vision")
    dim = 2 if args.dim is None else args.dim
    features = _count("features", args.features, VISION_FEATURES, least=8)
    w, h = parse_size(args.image_size or DEFAULT_IMAGE_SIZE[args.camera], minimum=16)
    check_size(w, h, "--image-size")
    camera = load_camera(f"{args.camera}:{w}x{h}")
    max_step = VISION_DEFAULTS["max_step"] if args.max_step is None else args.max_step
    radius = VISION_DEFAULTS["success_radius"]
    radius = radius if args.success_radius is None else args.success_radius
    config = VisionTrialConfig(
        robot=homing_robot(dim, args.kinematics),
        iterations=_count("iterations", args.iterations, VISION_DEFAULTS["iterations"]),
        success_radius=_positive("success-radius", radius),
    )
    homing = _homing_config(
        args, _positive("max-step", max_step), full_step_error_rad=FULL_STEP_ERROR_RAD
    )
    return {
        "world": args.world, "camera_name": args.camera, "camera": camera, "size": [w, h],
        "vision": default_vision_config(camera, dim, features), "config": config,
        "homing": homing, "features": features,
        "trials": _count("trials", args.trials, VISION_DEFAULTS["trials"], most=MAX_TRIALS),
        "seed": args.seed, "progress": not args.json,
    }  # fmt: skip


def run_vision_homing(
    plan: dict[str, Any], observer: records.Observer = records.ignore
) -> dict[str, Any]:
    """The rendered-image trials of a :func:`vision_plan`; returns the JSON summary."""
    from ..core.homing import HomingController
    from ..sim.floorplan import make_world
    from ..sim.trials import summarise_trials

    config = plan["config"]
    common = (
        make_world(plan["world"], seed=0), plan["camera"], HomingController(plan["homing"]),
        plan["vision"], config,
    )  # fmt: skip
    outcomes = _sweep_trials("vision", plan, common, observer)
    results = [o.result for o in outcomes]
    _write_trials(plan, outcomes, config.success_radius, {
        "world": plan["world"], "dim": config.dim, "camera": plan["camera_name"],
        "image_size": "x".join(map(str, plan["size"])), "features": plan["features"],
        "iterations": config.iterations, "kinematics": config.robot.kinematics.kind,
        **_homing_inputs(plan["homing"]),
    })  # fmt: skip
    summary = summarise_trials(
        results, world=plan["world"], dim=config.dim, features=plan["features"],
        features_counted="max_keypoints_per_image", iterations=config.iterations,
        success_radius=config.success_radius, seed=plan["seed"],
    )  # fmt: skip
    summary["camera"] = plan["camera_name"]
    summary["image_size"] = plan["size"]
    return summary
