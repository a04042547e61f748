"""``topo-nav follow``: follow a route over a map to a goal node, in a simulated world
(``--world``) or with a ROS 2 robot over Zenoh (``--robot``)."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import EXIT_NO_ANSWER, InputError
from ..progress import StatusLine
from ..records import CycleRecord, Observer, Record
from ._args import (
    DIRECTIONS,
    WORLDS,
    LibraryChoices,
    OldName,
    add_threads_argument,
    check_taught_world,
    follow_config,
    parse_pose,
    seed_arg,
)
from ._json import dumps_json
from ._robot_follow import add_robot_arguments

#: ``--condition``: the simulator's conditions (``topo_nav.sim.condition_names``, which
#: loads no OpenCV, where ``topo_nav.sim.conditions`` does).
CONDITIONS = LibraryChoices("topo_nav.sim.condition_names:NAMES", sort=False)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``follow``."""
    p = subparsers.add_parser(
        "follow",
        help="reach a goal node of a map by chaining homing legs (simulation or a robot)",
        description=(
            "Put a simulated robot in a world (--world), or drive a ROS 2 robot over Zenoh "
            "(--robot), localise or start at a node, plan a route over the map and home leg "
            "by leg to the goal node, replanning around closed doors and recovering when lost."
        ),
    )
    p.add_argument("--map", required=True, type=Path, metavar="MAP", help="map directory")
    p.add_argument(
        "--world",
        choices=WORLDS,
        metavar="WORLD",
        help="simulated world: %(choices)s (or --robot)",
    )
    p.add_argument(
        "--goal", required=True, metavar="NODE", help="goal node: its id or its place name"
    )
    start = p.add_mutually_exclusive_group()
    start.add_argument(
        "--start", metavar="NODE", help="start at this node's taught pose (id or place name)"
    )
    start.add_argument(
        "--at",
        metavar="X,Y[,Z],YAW",
        help="start at this pose (metres, radians; Z: the map's camera height) and localise",
    )
    start.add_argument(  # the old name
        "--start-pose", dest="at", action=OldName, new="--at", help=argparse.SUPPRESS
    )
    p.set_defaults(at_flag="--at")
    p.add_argument("--close-door", action="append", default=[], metavar="NAME", help="close a door")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="2 = ground, 3 = flying")
    p.add_argument(
        "--direction",
        choices=DIRECTIONS,
        default="auto",
        metavar="METHOD",
        help=(
            "home-direction estimator of each leg: %(choices)s (default auto: the one that "
            "measured best for the map's camera and motion, see "
            "topo_nav.vision.direction.best_method_for)"
        ),
    )
    p.add_argument(
        "--on-no-direction",
        choices=("law", "recover"),
        default="law",
        help="when the estimator finds no direction: step by the paper's bisector law on "
        "the same verified matches (law, the default), or stand still and after a few "
        "such cycles relocalise and replan (recover)",
    )
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the run's noise and RANSAC")
    p.add_argument(
        "--wheel-slip",
        type=float,
        default=0.0,
        metavar="FRACTION",
        help="the ground robot's wheels slip: each step's distance falls short by up to "
        "about this fraction and its turn varies by it (seeded; default 0)",
    )
    p.add_argument(
        "--learn",
        action="store_true",
        help="add the view at every node reached to the map as a new experience of that "
        "node and save the grown map back to --map (crash-safe); a simulated follow "
        "(--world) only, not --robot",
    )
    p.add_argument(
        "--max-experiences",
        type=int,
        default=None,
        metavar="K",
        help="with --learn: at most K snapshots per node, the taught one included; the "
        "oldest learned one goes first (default 4)",
    )
    add_condition_arguments(p)
    add_threads_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    from ..runlog import add_log_arguments

    add_log_arguments(p)
    add_robot_arguments(p)
    p.set_defaults(func=run)


def add_condition_arguments(p: argparse.ArgumentParser) -> None:
    """``--condition NAME`` (repeatable) and ``--condition-seed``."""
    p.add_argument(
        "--condition",
        action="append",
        default=[],
        choices=CONDITIONS,
        metavar="NAME",
        help="repeat under a change from the teach run (repeatable): %(choices)s",
    )
    p.add_argument(
        "--condition-seed",
        type=seed_arg,
        default=0,
        help="seed of the conditions' layout and motion",
    )


def run(args: argparse.Namespace) -> int:
    """Run ``topo-nav follow``."""
    if args.robot is not None:
        return _print(_run_robot(args), args.json)
    if args.world is None:
        raise InputError("follow needs --world NAME or --robot zenoh[:ENDPOINT]")
    from ..mapping.store import load_map
    from ..runlog import open_run_log
    from ..sim.teach_repeat import follow_in_sim

    start_pose = _start_pose(args.at, args.at_flag) if args.at else None
    max_experiences = _max_experiences(args)
    if not (0.0 <= args.wheel_slip <= 1.0):
        raise InputError(f"--wheel-slip must be a fraction in [0, 1], got {args.wheel_slip}")
    if args.wheel_slip and args.dim != 2:
        raise InputError("wheel slip is for a ground robot (--dim 2)")
    m = load_map(args.map)
    check_taught_world(m, args.world, args.map)
    config = {
        "map": str(args.map),
        "world": args.world,
        "goal": args.goal,
        "start": args.start,
        "start_pose": start_pose,
        "close_door": list(args.close_door),
        "dim": args.dim,
        "direction": args.direction,
        "on_no_direction": args.on_no_direction,
        "condition": list(args.condition),
        "condition_seed": args.condition_seed,
        "wheel_slip": args.wheel_slip,
        "learn": args.learn,
        "threads": args.threads,
    }
    from ..runlog import LogSetup
    from ..sim.robot import default_config

    follow = follow_config(
        args.direction, m.camera, args.dim == 2, args.on_no_direction, args.threads
    )
    if args.learn:
        follow = dataclasses.replace(follow, learn=True)
    setup = LogSetup.for_sim(default_config(args.dim, args.wheel_slip), m.camera)
    with (
        open_run_log(args, "follow", config, args.seed, setup) as observer,
        _with_progress(observer, not args.json) as shown,
    ):
        kwargs = dict(
            start=args.start,
            start_pose=start_pose,
            close_doors=tuple(args.close_door),
            dim=args.dim,
            seed=args.seed,
            config=follow,
            observer=shown,
            wheel_slip=args.wheel_slip,
        )
        if args.condition:
            from ..sim.conditioned_robot import follow_under
            from ..sim.conditions import Conditions

            conditions = Conditions(tuple(args.condition), seed=args.condition_seed)
            outcome = follow_under(m, args.world, args.goal, conditions, **kwargs)[0]
        else:
            outcome = follow_in_sim(m, args.world, args.goal, **kwargs)
    out = outcome.to_json()
    if args.learn:
        out["learned"] = learn_into_map(m, args.map, outcome.result.learned, max_experiences)
    return _print(_with_log(out, observer), args.json)


def _max_experiences(args: argparse.Namespace) -> int:
    from ..mapping.topomap import MAX_EXPERIENCES

    if args.max_experiences is None:
        return MAX_EXPERIENCES
    if not args.learn:
        raise InputError("--max-experiences needs --learn")
    if args.max_experiences < 1:
        raise InputError(f"--max-experiences must be at least 1, got {args.max_experiences}")
    return args.max_experiences


def learn_into_map(m: Any, path: Path, learned: dict[str, Any], max_experiences: int) -> dict:
    """Add ``learned`` (node -> the view a run had there) to ``m`` as new experiences,
    rebuild its place index and save it over the map directory ``path`` (crash-safe;
    keyframes kept when it had them). Returns ``{"nodes", "experiences"}``: the nodes
    that learned, and the map's snapshot count after."""
    from ..mapping.localise import ensure_index
    from ..mapping.store import data_dir, save_map

    for node, snap in learned.items():
        m.add_experience(node, snap, max_experiences)
    if learned:
        m.index = ensure_index(m)
        keyframes = (data_dir(path) / "keyframes").is_dir()
        save_map(m, path, keyframes=keyframes, overwrite=True)
    return {"nodes": sorted(learned), "experiences": sum(m.experience_counts().values())}


def _run_robot(args: argparse.Namespace) -> dict:
    """``follow --robot``: the flags that only a simulation takes are refused."""
    from ..runlog import open_run_log
    from ._robot_follow import parse_robot, run_on_robot

    sim_only = [
        flag
        for flag, given in (
            ("--world", args.world is not None),
            ("--close-door", bool(args.close_door)),
            (args.at_flag, args.at is not None),
            ("--dim 3", args.dim == 3),
            ("--condition", bool(args.condition)),
            ("--wheel-slip", args.wheel_slip != 0.0),
            ("--learn", args.learn),
        )
        if given
    ]
    if sim_only:
        flags = ", ".join(sim_only)
        raise InputError(f"follow --robot cannot take {flags}: they are for a simulated follow")
    config = {
        "map": str(args.map),
        "robot": parse_robot(args.robot),
        "goal": args.goal,
        "start": args.start,
        "direction": args.direction,
    }
    from ..runlog import LogSetup

    setup = LogSetup("holonomic" if args.holonomic else "unicycle")  # stamps: the robot's
    with open_run_log(args, "follow", config, args.seed, setup) as observer:
        with _with_progress(observer, not args.json) as shown:
            out = run_on_robot(args, shown)
    return _with_log(out, observer)


@contextlib.contextmanager
def _with_progress(observer: Observer, enabled: bool) -> Iterator[Observer]:
    """``observer`` that also shows, on a terminal, the cycles so far and the node the
    robot homes to (a follow's length is not known until it arrives); the line ends
    with the block."""
    line = StatusLine("follow", enabled)
    if not line.shown:
        yield observer
        return

    def observe(record: Record) -> None:
        observer(record)
        if isinstance(record, CycleRecord):
            line.show(f"cycle {record.cycle + 1}, homing to node {record.target_node}")

    try:
        yield observe
    finally:
        line.close()


def _with_log(out: dict, observer: object) -> dict:
    """``out`` with ``log``: the run log's path, when one was written."""
    log_path = getattr(observer, "path", None)
    if log_path is not None:
        out["log"] = str(log_path)
    return out


def _print(out: dict, as_json: bool) -> int:
    """Print a follow run (JSON or a summary); exit status 0 when it reached the goal."""
    print(dumps_json(out) if as_json else summary_text(out))
    return 0 if out["success"] else EXIT_NO_ANSWER


def _start_pose(text: str, flag: str) -> tuple[float, ...]:
    """``--at`` (given as ``flag``) as ``follow_in_sim`` takes it: without Z, the map's
    camera height."""
    pose = parse_pose(text, flag)
    return pose if text.count(",") == 3 else (pose[0], pose[1], pose[3])


def summary_text(out: dict) -> str:
    """A few readable lines about a follow run."""
    err = out["goal_error_m"]
    lines = [
        f"arrived at node {out['route'][-1]}" if out["success"] else f"FAILED: {out['reason']}",
        f"route taken: {' -> '.join(out['route']) or '(none)'}",
        f"cycles {out['cycles']}, replans {out['replans']}, "
        f"relocalisations {out['relocalisations']}",
    ]
    if err is not None:
        lines.append(f"goal error (ground truth): {err:.3f} m")
    lat = out.get("lateral_error_m") or {}
    if lat:
        lines.append(
            f"lateral error from the taught path: median {lat['median']:.3f} m, "
            f"max {lat['max']:.3f} m"
        )
    if out.get("unlevel_cycles"):
        lines.append(
            f"camera not level with the map's (another height or tilt): "
            f"{out['unlevel_cycles']} of {out['cycles']} cycles verified under the general model"
        )
    if out.get("collisions"):
        walls = out["collisions"]
        lines.append(f"collisions (ground truth): {walls} steps stopped short by a wall")
    failed = [leg for leg in out["legs"] if not leg["success"]]
    for leg in failed:
        # A leg from None began where a relocalisation placed the robot, not at a node.
        start = "where it relocalised" if leg["from"] is None else f"leg {leg['from']}"
        lines.append(f"failed {start} -> {leg['to']} after {leg['cycles']} cycles")
    learned = out.get("learned")
    if learned:
        lines.append(
            f"learned {len(learned['nodes'])} node view(s) into the map "
            f"({learned['experiences']} snapshots in all)"
        )
    if out.get("log"):
        lines.append(f"run log: {out['log']}  (topo-nav replay {out['log']})")
    return "\n".join(lines)
