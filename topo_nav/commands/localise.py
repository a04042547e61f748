"""``topo-nav localise``: where in a map is this view?"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..sim.floorplan import PRESETS
from ._json import dumps_json
from .follow import add_condition_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``localise``."""
    p = subparsers.add_parser(
        "localise",
        help="find the map node an image (or a simulated view) was taken at",
        description="Rank the map's nodes for each image with the place index, verify "
        "the best ones geometrically, and say 'not in the map' when none verifies. "
        "With several images, the JSON object describes the first and lists all "
        "under 'images'.",
    )
    p.add_argument("--map", required=True, type=Path, metavar="MAP", help="map directory")
    p.add_argument("images", nargs="*", type=Path, metavar="IMAGE", help="images to localise")
    p.add_argument("--world", choices=sorted(PRESETS), help="render the view in this world")
    p.add_argument("--at", metavar="X,Y,YAW", help="with --world: pose (m, rad); X,Y,Z,YAW also")
    p.add_argument("--close-door", action="append", default=[], metavar="NAME")
    p.add_argument("--seed", type=int, default=0, help="seed of the rendered view's noise")
    add_condition_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def parse_at(text: str) -> tuple[float, float, float, float]:
    """``x,y,yaw`` or ``x,y,z,yaw`` -> ``(x, y, z, yaw)`` (z defaults to the camera height)."""
    from ..sim.source import CAMERA_HEIGHT_M

    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        raise InputError(f"--at must be x,y,yaw (or x,y,z,yaw), got {text!r}") from None
    if len(v) not in (3, 4) or not all(math.isfinite(x) for x in v):
        raise InputError(f"--at must be x,y,yaw (or x,y,z,yaw), got {text!r}")
    if len(v) == 3:
        return (v[0], v[1], CAMERA_HEIGHT_M, v[2])
    return (v[0], v[1], v[2], v[3])


def read_image(path: Path) -> Any:
    """A BGR image from a file; ``InputError`` naming it when it cannot be read."""
    from ..io.sources import decode_image

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: unreadable ({exc.strerror})") from None
    return decode_image(data, str(path))


def run(args: argparse.Namespace) -> int:
    """Run ``localise``."""
    from ..mapping._format import load_map
    from ..mapping.localise import Localiser

    if bool(args.world) == bool(args.images):
        raise InputError("give either IMAGE... or --world NAME --at X,Y,YAW")
    if args.world and not args.at:
        raise InputError("--world needs --at X,Y,YAW")
    if args.condition and not args.world:
        raise InputError("--condition needs --world NAME --at X,Y,YAW")
    m = load_map(args.map)
    if m.camera is None:
        raise InputError(f"{args.map}: the map has no camera model to read images with")
    loc = Localiser(m)
    views: list[tuple[str, Any]] = []
    if args.world:
        from ..sim.floorplan import make_world
        from ..sim.source import render_view

        pose = parse_at(args.at)
        world = make_world(args.world, closed_doors=tuple(args.close_door))
        if args.condition:
            import numpy as np

            from ..sim.conditioned_robot import map_paths
            from ..sim.conditions import ConditionedView, Conditions

            conditions = Conditions(tuple(args.condition), seed=args.condition_seed)
            view = ConditionedView(world, m.camera, conditions, keep_clear=map_paths(m))
            image = view.frame(pose, 0.0, np.random.default_rng(args.seed), noise_std=2.0)
        else:
            image = render_view(world, m.camera, pose, seed=args.seed)
        views.append((args.at, image))
    else:
        views = [(str(p), read_image(p)) for p in args.images]
    results = []
    for name, image in views:
        answer = loc.localise_image(image)
        results.append({"image": name, **answer.to_json()})
    out = {k: v for k, v in results[0].items() if k != "image"}
    out["images"] = results
    if args.json:
        print(dumps_json(out))
        return 0
    for r in results:
        if r["in_map"]:
            n = r["candidates"][0]["inliers"]
            print(f"{r['image']}: node {r['node']} (score {r['score']:.3f}, {n} inliers)")
        else:
            print(f"{r['image']}: not in the map")
        for c in r["candidates"][1:]:
            print(f"    also node {c['node']} (score {c['score']:.3f}, {c['inliers']} inliers)")
    return 0
