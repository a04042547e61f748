"""``topo-nav localise``: where in a map is this view, or this run of views?"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from ..errors import EXIT_NO_ANSWER, InputError
from ._args import WORLDS, add_threads_argument, parse_pose, seed_arg, with_threads
from ._json import dumps_json
from .follow import add_condition_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``localise``."""
    p = subparsers.add_parser(
        "localise",
        help="find the map node an image (or a simulated view, or a run of images) was taken at",
        description="Rank the map's nodes for each image with the place index, verify "
        "the best ones geometrically, and say 'not in the map' when none verifies. "
        "With several images, the JSON object describes the first and lists all "
        "under 'images'. With --sequence, the images are a run taken in that order "
        "along the map's route: each is placed among the nodes in teach order by its "
        "appearance and those before it (works on maps built with --camera none); on a "
        "map with features a view that verifies, as a single image would, is placed "
        "where it verifies.",
    )
    p.add_argument("--map", required=True, type=Path, metavar="MAP", help="map directory")
    p.add_argument("images", nargs="*", type=Path, metavar="IMAGE", help="images to localise")
    p.add_argument(
        "--sequence",
        nargs="+",
        type=Path,
        metavar="IMAGE",
        help="images taken in this order along the route; JSON: {'images': [{'image', "
        "'node', 'name', 'score', 'in_map', 'verified', 'inliers'}, ...]} ('verified' null "
        "on a map without features)",
    )
    p.add_argument("--world", choices=WORLDS, metavar="WORLD", help="render the view in this world")
    p.add_argument("--at", metavar="X,Y,YAW", help="with --world: pose (m, rad); X,Y,Z,YAW also")
    p.add_argument("--close-door", action="append", default=[], metavar="NAME")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the rendered view's noise")
    add_condition_arguments(p)
    add_threads_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _read(paths: list[Path], camera: Any = None) -> Iterator[Any]:
    """The images of ``paths``, one at a time (size-checked before decoding); with a
    ``camera``, each must have its size."""
    from ..files.images import image_file_size, read_image
    from ..vision.camera import check_image

    for p in paths:  # every file's size from its header first: no work lost to the last
        w, h = image_file_size(p)
        fits = {(camera.width, camera.height), (camera.height, camera.width)} if camera else ()
        if camera is not None and (w, h) not in fits:  # turned: EXIF may turn it back
            raise InputError(
                f"{p}: a {w} x {h} image does not fit the camera's {camera.width} x "
                f"{camera.height} pixels"
            )
    for p in paths:
        image = read_image(p)
        try:
            if camera is not None:
                check_image(camera, image)
        except ValueError as exc:
            raise InputError(f"{p}: {exc}") from None
        yield image


def run(args: argparse.Namespace) -> int:
    """Run ``localise``."""
    from ..mapping.localise import Localiser
    from ..mapping.store import load_map

    given = [bool(args.images), bool(args.sequence), bool(args.world)]
    if sum(given) != 1:
        raise InputError("give one of IMAGE..., --sequence IMAGE... or --world NAME --at X,Y,YAW")
    if args.world and not args.at:
        raise InputError("--world needs --at X,Y,YAW")
    if args.at and not args.world:
        raise InputError("--at goes with --world NAME")
    if args.condition and not args.world:
        raise InputError("--condition needs --world NAME --at X,Y,YAW")
    m = load_map(args.map)
    for p in [*args.images, *(args.sequence or [])]:
        if not p.exists():  # before any image is read; read_image names the other faults
            raise InputError(f"image {p} not found")
    if args.sequence:
        return run_sequence(args, Localiser(m, vision=with_threads(m.vision, args.threads)))
    if m.camera is None:
        raise InputError(
            f"{args.map}: the map has no camera model to read single images with "
            "(it was built with --camera none); localise a run of images with --sequence"
        )
    loc = Localiser(m, vision=with_threads(m.vision, args.threads))
    views: Iterable[tuple[str, Any]] = []  # images read one at a time as they are localised
    if args.world:
        from ..sim.floorplan import make_world
        from ..sim.source import CAMERA_HEIGHT_M, render_view
        from .world import check_pose_in_world

        pose = parse_pose(args.at, z=CAMERA_HEIGHT_M)
        world = make_world(args.world, closed_doors=tuple(args.close_door))
        check_pose_in_world(world, pose)
        if args.condition:
            import numpy as np

            from ..sim.conditioned_robot import map_paths
            from ..sim.conditions import ConditionedView, Conditions

            conditions = Conditions(tuple(args.condition), seed=args.condition_seed)
            view = ConditionedView(world, m.camera, conditions, keep_clear=map_paths(m))
            image = view.frame(pose, 0.0, np.random.default_rng(args.seed), noise_std=2.0)
        else:
            image = render_view(world, m.camera, pose, seed=args.seed)
        views = [(args.at, image)]
    else:
        views = zip(map(str, args.images), _read(args.images, m.camera), strict=True)
    results = []
    for name, image in views:
        query = loc.snapshot(image)
        answer = loc.localise(query)
        results.append({"image": name, **answer.to_json(m.name), "features": len(query)})
    out = {k: v for k, v in results[0].items() if k != "image"}
    out["images"] = results
    code = 0 if any(r["in_map"] for r in results) else EXIT_NO_ANSWER
    if args.json:
        print(dumps_json(out))
        return code
    for r in results:
        cands, label = r["candidates"], "also"
        if r["in_map"]:
            print(f"{r['image']}: {_node(r)} ({_figures(cands[0])})")
            cands = cands[1:]
        else:
            print(f"{r['image']}: not in the map{_short_of(r, m.localiser)}")
            label = "candidate"
        for c in cands:
            print(f"    {label} {_node(c)} ({_figures(c)})")
    verified = (sum(c["verified"] for c in r["candidates"]) for r in results)
    if m.localiser.rank == "rms" and max(verified, default=0) > 1:
        print("(verified candidates with at least half the most inliers rank by rms error)")
    return code


def _figures(c: dict[str, Any]) -> str:
    """A candidate's index score, inliers and, where they give one, their RMS error."""
    rms = "" if c["rms_deg"] is None else f", rms {c['rms_deg']:.2f} deg"
    return f"score {c['score']:.3f}, {c['inliers']} inliers{rms}"


def _short_of(r: dict[str, Any], config: Any) -> str:
    """Why the view is not in the map, for a user choosing ``map edit --min-inliers``."""
    candidates = r["candidates"]
    if r["features"] == 0:
        return " (no features found in the image)"
    if not candidates:
        return " (no node of the map shares its visual words)"
    why = {c.get("refused") for c in candidates}
    other = [
        text
        for check, text in (
            ("spread", "inliers spread round the view"),
            ("direction", "a direction to home on"),
        )
        if check in why
    ]
    if other:  # candidates with the inliers the map asks for, refused by its other checks
        return f" (candidates with enough inliers were refused for {' or '.join(other)})"
    if config.verify_rule != "min-inliers":
        return " (no candidate's inliers are more than chance)"
    return f" (no candidate has the {config.min_inliers} verified inliers the map needs)"


def _node(r: dict[str, Any]) -> str:
    """``node ID`` and, where the node has one, its place name: ``node 3 'kitchen'``."""
    return f"node {r['node']}" + ("" if r["name"] is None else f" {r['name']!r}")


def run_sequence(args: argparse.Namespace, loc: Any) -> int:
    """``localise --sequence``: the run of images placed along the map's route."""
    try:
        loc.thumbnail_width  # noqa: B018 (checks the map before any image is read)
    except ValueError as exc:
        raise InputError(f"{args.map}: cannot localise a sequence in this map ({exc})") from None
    places = loc.localise_sequence(_read(args.sequence))
    results = [
        {"image": str(p), **place.to_json(loc.map.name)}
        for p, place in zip(args.sequence, places, strict=True)
    ]
    code = 0 if any(r["in_map"] for r in results) else EXIT_NO_ANSWER
    if args.json:
        print(dumps_json({"images": results}))
        return code
    for r in results:
        # No other place on the route to compare with: the score is infinite (the
        # largest float in JSON, which has no infinity).
        score = "inf" if r["score"] >= sys.float_info.max else f"{r['score']:.2f}"
        where = _node(r) if r["in_map"] else "not in the map"
        print(f"{r['image']}: {where} (score {score}{_verdict(r)})")
    return code


def _verdict(r: dict[str, Any]) -> str:
    """How a view of ``--sequence`` stands with the map's verification, if it has one."""
    if r["verified"] is None:
        return ""
    if r["verified"]:
        return f", verified: {r['inliers']} inliers"
    return ", not verified"
