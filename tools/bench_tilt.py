"""A panorama's home direction when the camera is not quite level: each solver against
the tilt.

The panorama default (``planar-2pt``, :func:`topo_nav.vision.direction.best_method_for`)
assumes two upright cameras, as a levelled tripod or a ground robot's mast gives. A
tripod levelled by eye, a hand-held 360-degree camera or a robot on an uneven floor
tilts the camera by a degree or more. Rendered ``apartment`` pairs (1024 x 512, the
panorama defaults of ``topo-nav homing-vector --camera equirect``: the match verified
under the general model, the camera's gate and flags) with each camera's pitch and roll
drawn uniformly in [-T, T] (seeded), and every solver on the same matches. Error = the
angle between the answered direction and the true one in the current camera's body
frame, as the held-back panoramas measure it (an upright solver's answer is horizontal,
so it is off by up to the tilt itself); a refusal counts 90 degrees.

Rendered, not photographed: a check of how the solvers behave, never a choice of
default.

    python tools/bench_tilt.py [--pairs 30] [--no-write]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_real_pairs import render_views  # noqa: E402

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.core.rotations import rotation_from_rpy  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.sim.vision_homing import VisionTrialConfig, homing_robot, sample_start_home  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402
from topo_nav.vision.direction import (  # noqa: E402
    NoDirection,
    estimate_home_direction,
    flags_for,
    gate_for,
)
from topo_nav.vision.matching import match_snapshots, snapshot_from_image, vision_config_for  # noqa: E402

cv2.setNumThreads(1)
TILTS_DEG = (0.0, 0.5, 1.0, 2.0, 4.0)
#: The default, the upright pose refined as a full one, ``--free-motion``'s, the refined
#: general pose, and PoseLib's five-point.
METHODS = ("planar-2pt", "planar-2pt-refined", "epipolar", "epipolar-refined", "five-point")
NO_ANSWER = 90.0


def errors(
    pairs: int, tilt_deg: float, seed: int
) -> tuple[dict[str, list[float | None]], dict[str, list[float]]]:
    """Each method's error on ``pairs`` rendered pairs with cameras tilted up to
    ``tilt_deg`` (None: refused), and its CPU time per pair in ms (the gate's checks
    included)."""
    world = make_world("apartment")
    cam = Equirectangular(1024, 512)
    rng = np.random.default_rng(seed)
    trial = VisionTrialConfig(robot=homing_robot(2))
    poses = [sample_start_home(world, trial, rng) for _ in range(pairs)]
    vision = dataclasses.replace(vision_config_for(cam, planar=True), planar=False)
    out: dict[str, list[float | None]] = {m: [] for m in METHODS}
    cpu: dict[str, list[float]] = {m: [] for m in METHODS}
    tilts = [
        np.radians(np.random.default_rng([seed, 1, k]).uniform(-tilt_deg, tilt_deg, 4))
        for k in range(pairs)
    ]
    tilted = [((*c[:4], *t[:2]), (*h[:4], *t[2:])) for (c, h), t in zip(poses, tilts, strict=True)]
    images = render_views(world, tilted, cam, seed)  # (x, y, z, yaw, pitch, roll) each
    for k, ((cur, home), tilt) in enumerate(zip(poses, tilts, strict=True)):
        views = [
            snapshot_from_image(im, cam, vision, thumbnail_width=None)
            for im in images[2 * k : 2 * k + 2]
        ]
        match = match_snapshots(*views, np.random.default_rng([seed, k]), vision)
        body = rotation_from_rpy(tilt[1], tilt[0], cur[3])
        truth = body.T @ np.subtract(home[:3], cur[:3])
        truth /= np.linalg.norm(truth)
        for method in METHODS:
            start = time.process_time()
            try:
                est = estimate_home_direction(match, method, np.random.default_rng([seed, k]),
                                              gate=gate_for(cam), flag=flags_for(cam))  # fmt: skip
            except NoDirection:
                est = None
            cpu[method].append(1e3 * (time.process_time() - start))
            if est is None:
                out[method].append(None)
                continue
            cos = float(np.clip(est.vector @ truth, -1.0, 1.0))
            out[method].append(float(np.degrees(np.arccos(cos))))
    return out, cpu


def row(tilt: float, method: str, errs: list[float | None], ms: list[float]) -> list[str]:
    got = np.array([e for e in errs if e is not None])
    aae = (got.sum() + NO_ANSWER * (len(errs) - len(got))) / len(errs)
    med = f"{np.median(got):.2f}" if len(got) else "-"
    name = f"**{method}** (default)" if method == METHODS[0] else method
    return [f"{tilt:g}", name, f"{100 * len(got) / len(errs):.0f}%", f"{aae:.1f}", med,
            str(int((got > 45).sum())), f"{np.median(ms):.1f}"]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--pairs", type=int, default=30)
    bench.parser.add_argument("--seed", type=int, default=0)
    args = bench.parse(argv)
    rows = []
    for tilt in TILTS_DEG:
        errs, cpu = errors(args.pairs, tilt, args.seed)
        rows += [row(tilt, m, errs[m], cpu[m]) for m in METHODS]
        print(f"tilt {tilt:g} done", file=sys.stderr)
    header = ["tilt up to (deg)", "solver", "answered", "AAE (no answer = 90)",
              "median answered", "> 45 deg", "ms a pair (median, one core)"]  # fmt: skip
    bench.publish([
        "## A panorama's direction under camera tilt (rendered, issue 19)",
        "",
        __doc__.split("\n\n")[1].replace("\n", " "),
        "",
        f"{args.pairs} pairs a row, seed {args.seed}; the same poses and tilt draws for "
        "every solver (`epipolar` is `homing-vector --free-motion`'s; `planar-2pt-refined` the "
        "upright pose refined with all five degrees of freedom, "
        "`core.planar.unlevel_refinement`, not the default). Times are CPU time a pair, one "
        "core: the estimate and the gate's checks (the forward-backward one solves twice).",
        "",
        table(header, rows),
    ])  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
