"""Render speed of the floor-plan worlds: median time per frame, written to BENCHMARKS.md.

Frames are rendered at poses along the teach route of each world (camera 1 m high, a
different yaw each frame); the first frame of each world builds its texture atlas and is
timed separately.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import Benchmark, table
from topo_nav.sim.floorplan import densify_route, make_world
from topo_nav.sim.render import render, scene
from topo_nav.vision.camera import Equirectangular, fisheye150


def time_frames(world, camera, poses, repeat: int) -> list[float]:
    out = []
    for i in range(repeat):
        x, y, yaw, pitch, roll = poses[i % len(poses)]
        t = time.perf_counter()
        render(world, (x, y, 1.0, yaw, pitch, roll), camera)
        out.append(time.perf_counter() - t)
    return out


def main() -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--frames", type=int, default=100)
    args = bench.parse()
    rows = []
    for name in ("apartment", "room"):
        t = time.perf_counter()
        world = make_world(name)
        scene(world)
        build = time.perf_counter() - t
        route = densify_route(world.teach_route, 0.2)
        rng = np.random.default_rng(0)
        level = [(x, y, rng.uniform(-np.pi, np.pi), 0.0, 0.0) for x, y, _ in route]
        tilt = [
            (x, y, a, rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)) for x, y, a, _, _ in level
        ]
        cases = [
            ("equirect 512x256, level (column rays)", Equirectangular(512, 256), level),
            ("equirect 1024x512, level", Equirectangular(1024, 512), level),
            ("equirect 512x256, pitch and roll (per-pixel rays)", Equirectangular(512, 256), tilt),
            ("fisheye150 512x512", fisheye150(512, 512), level),
            ("fisheye150 256x256", fisheye150(256, 256), level),
        ]
        for label, cam, poses in cases:
            render(world, (*poses[0][:2], 1.0, *poses[0][2:]), cam)  # ray tables
            ts = np.array(time_frames(world, cam, poses, args.frames)) * 1e3
            rows.append((name, label, np.median(ts), np.percentile(ts, 90)))
            print(f"{name:<10} {label:<50} median {rows[-1][2]:6.1f} ms  p90 {rows[-1][3]:6.1f} ms")
        rows.append((name, "scene build (textures, mip pyramid), once", build * 1e3, build * 1e3))
        print(f"{name:<10} scene build {build * 1e3:.0f} ms")
    body = [
        "## Rendering (`tools/bench_render.py`)",
        "",
        f"Median time per frame over {args.frames} frames at poses along each world's teach",
        "route, camera 1 m high, random yaw (tilted rows: pitch and roll up to 0.3 rad).",
        "Aim: a 512 x 256 equirectangular frame of `apartment` under 30 ms median.",
        "",
        table(
            ("world", "camera", "median ms", "p90 ms"),
            [(w, label, f"{m:.1f}", f"{p:.1f}") for w, label, m, p in rows],
        ),
        "",
        "A level equirectangular camera casts one horizontal ray per column and fills each",
        "pixel from column and row terms; other cameras and attitudes cast per pixel through",
        "a table of horizontal rays a quarter pixel apart, then intersect the chosen wall",
        "exactly. The machine's 2 cores were shared with other jobs: p90 is noisier.",
    ]
    bench.publish(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
