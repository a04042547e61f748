"""``topo-nav sim homing``: the paper's Monte-Carlo homing experiment.

Landmark worlds (``paper2d``, ``paper3d``) run here; ``--vision`` and the rendered worlds
(``room``, ``apartment``) run in :mod:`topo_nav.sim.vision_homing`, imported lazily.
Both print the same summary (:func:`topo_nav.sim.trials.summarise_trials`).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from .. import records
from ..core.bearings import MIN_LANDMARKS
from ._json import dumps_json

LANDMARK_WORLDS = {"paper2d": 2, "paper3d": 3}
VISION_WORLDS = ("room", "apartment")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``sim`` and its ``homing`` subcommand."""
    sim = subparsers.add_parser("sim", help="simulations", description="Simulations.")
    sub = sim.add_subparsers(dest="sim_command", required=True, metavar="SIMULATION")
    h = sub.add_parser(
        "homing",
        help="Monte-Carlo bearing-only homing trials",
        description=(
            "Home from random starts to random home positions and report the final "
            "errors. Landmark worlds follow the paper (Fig. 7); --vision renders images."
        ),
    )
    h.add_argument("--world", choices=[*LANDMARK_WORLDS, *VISION_WORLDS], default="paper2d")
    h.add_argument("--scale", type=float, default=100.0, help="side of the room (default 100)")
    h.add_argument("--landmarks", type=int, default=800, help="landmarks on the walls (800)")
    h.add_argument(
        "--features", type=int, default=None, help="landmarks per cycle (default 3 in 2D, 4 in 3D)"
    )
    h.add_argument("--pairs", choices=["ring", "all"], default="ring")
    h.add_argument("--weighting", choices=["linear", "cosine"], default="linear")
    h.add_argument("--policy", choices=["adaptive", "fixed"], default="adaptive")
    h.add_argument("--gain", type=float, default=None, help="fixed policy: distance per radian")
    h.add_argument("--max-step", type=float, default=None, help="longest step (scale/20)")
    h.add_argument("--kinematics", choices=["holonomic", "unicycle", "flyer"], default="holonomic")
    h.add_argument("--iterations", type=int, default=None, help="cycles per trial (50)")
    h.add_argument("--trials", type=int, default=None, help="number of trials (100)")
    h.add_argument("--seed", type=int, default=0)
    h.add_argument("--noise-deg", type=float, default=0.0, help="bearing noise, degrees")
    h.add_argument("--outliers", type=float, default=0.0, help="fraction of wrong matches")
    h.add_argument("--success-radius", type=float, default=None, help="default scale/100")
    h.add_argument(
        "--tilt-deg",
        type=float,
        default=0.0,
        help="3D: pitch and roll of start and home drawn in [-T, T] degrees (0)",
    )
    h.add_argument(
        "--robust",
        type=float,
        default=None,
        metavar="C",
        help="Huber-weight pairs whose error exceeds C x the median (against outliers)",
    )
    h.add_argument("--json", action="store_true", help="print one JSON object")
    v = h.add_argument_group("vision (rendered worlds)")
    v.add_argument("--vision", action="store_true", help="render images and match features")
    v.add_argument("--camera", choices=["equirect", "fisheye150"], default="equirect")
    v.add_argument("--image-size", default="512x256", metavar="WxH")
    v.add_argument("--dim", type=int, choices=[2, 3], default=None)
    from ..runlog import add_log_arguments

    add_log_arguments(h)
    h.set_defaults(func=run)


def run(args: argparse.Namespace, observer: records.Observer = records.ignore) -> int:
    """Run the trials the flags describe and print the summary; returns the exit code.

    The run is logged (``--log`` / ``--no-log``) unless the caller passes an observer.
    """
    import contextlib

    from ..runlog import open_run_log

    config = {k: v for k, v in vars(args).items() if k != "func"}
    if observer is records.ignore:
        log = open_run_log(args, "sim homing", config, args.seed)
    else:
        log = contextlib.nullcontext(observer)
    with log as observer:
        if args.vision or args.world in VISION_WORLDS:
            summary = _run_vision(args, observer)
        else:
            summary = run_landmark_homing(args, observer)
    if args.json:
        print(dumps_json(summary))
    else:
        from ..sim.trials import format_table

        print(format_table(summary))
    return 0


def _run_vision(args: argparse.Namespace, observer: records.Observer) -> dict[str, Any]:
    if args.world not in VISION_WORLDS:
        raise ValueError(f"--vision needs --world room or apartment, got {args.world!r}")
    try:
        from ..sim import vision_homing
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.endswith("vision_homing"):
            raise ValueError(
                "vision homing is not available (topo_nav.sim.vision_homing)"
            ) from None
        raise
    return vision_homing.run_from_args(args, observer)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"--{name} must be a positive number, got {value!r}")
    return float(value)


def run_landmark_homing(
    args: argparse.Namespace, observer: records.Observer = records.ignore
) -> dict[str, Any]:
    """The landmark simulation from parsed flags; returns the JSON summary."""
    import numpy as np

    from ..core.homing import HomingConfig, HomingController
    from ..sim.kinematics import KinematicsConfig
    from ..sim.landmarks import make_world
    from ..sim.trials import LandmarkTrialConfig, run_landmark_trials, summarise_trials

    dim = LANDMARK_WORLDS[args.world]
    if args.dim is not None and args.dim != dim:
        raise ValueError(f"--world {args.world} is {dim}D, but --dim {args.dim} was given")
    scale = _positive("scale", args.scale)
    features = MIN_LANDMARKS[dim] if args.features is None else args.features
    if features < MIN_LANDMARKS[dim]:
        raise ValueError(
            f"--features must be at least {MIN_LANDMARKS[dim]} in {dim}D, got {features}"
        )
    if args.landmarks < features:
        raise ValueError(f"--landmarks ({args.landmarks}) must be at least --features ({features})")
    iterations = 50 if args.iterations is None else args.iterations
    trials = 100 if args.trials is None else args.trials
    if iterations < 1:
        raise ValueError(f"--iterations must be at least 1, got {iterations}")
    if trials < 1:
        raise ValueError(f"--trials must be at least 1, got {trials}")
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
    homing = {"pairs": args.pairs, "weighting": args.weighting, "policy": args.policy}
    if args.gain is not None:
        homing["gain"] = _positive("gain", args.gain)
    if args.robust is not None:
        homing["robust_scale"] = _positive("robust", args.robust)
    controller = HomingController(HomingConfig(max_step=max_step, **homing))
    config = LandmarkTrialConfig(
        features=features,
        iterations=iterations,
        success_radius=radius,
        noise_rad=math.radians(args.noise_deg),
        outliers=args.outliers,
        tilt_rad=math.radians(args.tilt_deg),
        kinematics=kinematics,
    )
    world = make_world(args.world, np.random.default_rng(args.seed), scale, args.landmarks)
    results = run_landmark_trials(
        world, controller, config, trials, args.seed, observer, show_progress=not args.json
    )
    return summarise_trials(
        results,
        world=args.world,
        dim=dim,
        features=features,
        iterations=iterations,
        success_radius=radius,
        seed=args.seed,
    )
