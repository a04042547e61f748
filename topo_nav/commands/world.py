"""``topo-nav world``: describe and render the built-in floor-plan worlds."""

from __future__ import annotations

import argparse
import math
import os
from typing import Any

from ..errors import InputError
from ..records import PoseXYZYaw
from ._args import CAMERA_NAMES, WORLDS, parse_pose, parse_size, seed_arg
from ._json import dumps_json

#: ``world render``'s image size for each camera: a panorama twice as wide as high, a
#: fisheye 4:3 (twice the simulator's sizes, ``sim``'s ``DEFAULT_IMAGE_SIZE``).
RENDER_SIZE = {"equirect": "1024x512", "fisheye150": "1024x768"}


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
    ren.add_argument(
        "--image-size",
        default=None,
        metavar="WxH",
        help=", ".join(f"{size} ({name})" for name, size in RENDER_SIZE.items()),
    )
    ren.add_argument("--close-door", action="append", default=[], metavar="NAME")
    ren.add_argument("--seed", type=seed_arg, default=0, help="texture seed")
    ren.add_argument("--out", required=True, metavar="FILE.png")
    ren.add_argument("--force", action="store_true", help="replace the image file at --out")
    ren.add_argument("--json", action="store_true", help="print one JSON object")
    ren.set_defaults(func=run)


def check_pose_in_world(
    world: Any, pose: PoseXYZYaw, flag: str = "--at", z_flag: str | None = None
) -> None:
    """``InputError`` naming ``flag`` unless ``pose`` ``(x, y, z, yaw)`` (metres, radians)
    is inside a room of ``world`` (a :class:`topo_nav.sim.floorplan.World`), between its
    floor and ceiling; ``z_flag`` names the flag the height came from (default ``flag``)."""
    x, y, z, yaw = pose
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise InputError(f"{flag}: x, y and yaw must be finite, got ({x}, {y}, {yaw})")
    if world.room_at(x, y) is None:
        raise InputError(f"{flag}: ({x:g}, {y:g}) is not inside any room of {world.name}")
    if not 0.0 < z < world.wall_height:
        raise InputError(
            f"{z_flag or flag}: camera height {z:g} m is not between the floor (0) and the ceiling "
            f"({world.wall_height:g} m) of {world.name}"
        )


def run(args: argparse.Namespace) -> int:
    """Run ``world info`` or ``world render``."""
    if args.world_command == "render":
        return run_render(args)
    from ..sim.floorplan import make_world

    world = make_world(args.name, closed_doors=tuple(args.close_door))
    info = world.info()
    if args.json:
        print(dumps_json(info))
        return 0
    sx, sy, sz = info["size_m"]
    print(
        f"{info['name']}: {sx:g} x {sy:g} m, walls {sz:g} m high, {info['wall_faces']} wall faces"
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
    print(f"teach route: {len(info['teach_route'])} waypoints")
    return 0


def run_render(args: argparse.Namespace) -> int:
    """Run ``world render``: every flag is checked before anything is rendered."""
    import cv2

    from ..files.atomic import atomic_file, check_output
    from ..files.images import IMAGE_FILE, check_size
    from ..io.calibration import load_camera
    from ..sim.floorplan import make_world
    from ..sim.render import render

    pose = parse_pose(args.at, z=args.z)
    w, h = parse_size(args.image_size or RENDER_SIZE[args.camera])
    check_size(w, h, "--image-size")
    if not cv2.haveImageWriter(args.out):
        raise InputError(f"--out {args.out}: OpenCV cannot write images of that type")
    cam = load_camera(f"{args.camera}:{w}x{h}")
    world = make_world(args.name, closed_doors=tuple(args.close_door), seed=args.seed)
    check_pose_in_world(world, pose, "--at", None if args.at.count(",") == 3 else "--z")
    check_output(args.out, "--out", IMAGE_FILE, force=args.force)
    img = render(world, pose, cam)
    ok, buf = cv2.imencode(os.path.splitext(args.out)[1], img)
    if not ok:
        raise InputError(f"could not write {args.out}")
    with atomic_file(args.out, "wb") as f:
        f.write(buf.tobytes())
    if not args.json:
        print(args.out)
        return 0
    out = {
        "output": str(args.out),
        "world": world.name,
        "size_px": [w, h],
        "camera": args.camera,
        "pose": {"x_m": pose[0], "y_m": pose[1], "z_m": pose[2], "yaw_rad": pose[3]},
        "closed_doors": list(args.close_door),
        "seed": args.seed,
    }
    print(dumps_json(out))
    return 0
