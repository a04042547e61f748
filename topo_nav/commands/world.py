"""``topo-nav world``: describe and render the built-in floor-plan worlds."""

from __future__ import annotations

import argparse

from ._args import CAMERA_NAMES, WORLDS, parse_pose, parse_size
from ._json import dumps_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``world info`` and ``world render``."""
    parser = subparsers.add_parser("world", help="describe or render a built-in world")
    sub = parser.add_subparsers(dest="world_command", required=True, metavar="ACTION")
    info = sub.add_parser("info", help="rooms, doors and size of a world")
    info.add_argument("name", choices=WORLDS, metavar="WORLD", help="%(choices)s")
    info.add_argument("--close-door", action="append", default=[], metavar="NAME")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=run)
    ren = sub.add_parser("render", help="render one view of a world to an image file")
    ren.add_argument("name", choices=WORLDS, metavar="WORLD", help="%(choices)s")
    ren.add_argument(
        "--at", required=True, metavar="X,Y[,Z],YAW", help="position (m) and yaw (rad)"
    )
    ren.add_argument("--z", type=float, default=1.0, help="camera height without Z in --at (1.0)")
    ren.add_argument("--camera", choices=CAMERA_NAMES, default="equirect")
    ren.add_argument("--image-size", default="1024x512", metavar="WxH")
    ren.add_argument("--close-door", action="append", default=[], metavar="NAME")
    ren.add_argument("--seed", type=int, default=0, help="texture seed")
    ren.add_argument("--out", required=True, metavar="FILE.png")
    ren.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``world info`` or ``world render``."""
    from ..sim.floorplan import make_world

    world = make_world(
        args.name, closed_doors=tuple(args.close_door), seed=getattr(args, "seed", 0)
    )
    if args.world_command == "render":
        import cv2

        from ..io.calibration import load_camera
        from ..sim.render import render

        pose = parse_pose(args.at, z=args.z)
        w, h = parse_size(args.image_size)
        cam = load_camera(f"{args.camera}:{w}x{h}")
        if world.room_at(*pose[:2]) is None:
            raise ValueError(f"({pose[0]}, {pose[1]}) is not inside any room of {args.name}")
        img = render(world, pose, cam)
        if not cv2.imwrite(args.out, img):
            raise OSError(f"could not write {args.out}")
        print(args.out)
        return 0
    info = world.info()
    if args.json:
        print(dumps_json(info))
        return 0
    sx, sy, sz = info["size_m"]
    print(
        f"{info['name']}: {sx:g} x {sy:g} m, walls {sz:g} m high, {len(world.segments)} wall faces"
    )
    print("rooms:")
    for r in info["rooms"]:
        x0, y0, x1, y1 = r["bounds"]
        print(
            f"  {r['name']:<12} x {x0:g}..{x1:g}  y {y0:g}..{y1:g}  ({(x1 - x0) * (y1 - y0):g} m2)"
        )
    if info["doors"]:
        print("doors:")
    for d in info["doors"]:
        state = "closed" if d["closed"] else "open"
        print(
            f"  {d['name']:<18} {d['rooms'][0]} - {d['rooms'][1]}"
            f" at {tuple(d['position'])} ({state})"
        )
    print(f"teach route: {len(world.teach_route)} waypoints")
    return 0
