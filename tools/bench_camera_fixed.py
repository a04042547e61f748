"""Structure fixed to the camera (a robot's body, a tripod) in its panoramas: the direction
home with and without the check that drops its matches (``core.camera_fixed``).

Rendered ``house`` pairs (the plain-walled stand-in of a real home) at 1024 x 512, drawn
as ``bench_vision_homing`` draws a start and a home (`homing_robot(2)`), and into the bottom
of both panoramas the same *body*: a grey plate with coloured bolts, stripes and a label,
up to 20 or 35 deg below the horizon (a camera on a mast above a wide chassis sees it
there; the default tiles of 90 deg see from 45 deg below the horizon up, more in their
corners), darkened and noised with each view (exposure 0.9 and 2 grey levels of noise on
the current view, as the scene). Each pair goes through ``homing-vector``'s path (the match
verified under the general model, `planar-2pt-refined`, the panorama's gate and flags) and
the follower's (the match verified under the planar model and its level check), with the
check and without, and with the body's rows masked (``--mask``, ``vision.mask``: the
rectangle from the body's top edge, less 1% of the height, to the bottom). Two views
taken at one pose and heading, and 5 cm apart, check that the still matches of a static
scene are kept: *at home* must stay an answer (``homing-vector`` calls it below 1.2 of
the tiles' central pixels of parallax, ``direction_config_for``; the follower, which
steps by the homing law there, at 0.1 deg). A refusal counts 90 deg; at one pose,
anything but "at home" counts 90, and 5 cm apart "at home" counts 90. Rendered: a
check of a mechanism, not a choice of default.

    .venv/bin/python tools/bench_camera_fixed.py            # writes BENCHMARKS.md
    .venv/bin/python tools/bench_camera_fixed.py --pairs 8 --no-write
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import Benchmark, table
from topo_nav.core.camera_fixed import MIN_STILL, still_matches
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.progress import progress
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.render import render
from topo_nav.sim.vision_homing import VisionTrialConfig, homing_robot, sample_start_home
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.camera_direction import CameraDirection
from topo_nav.vision.direction import NoDirection
from topo_nav.vision.matching import match_snapshots, snapshot_from_image, vision_config_for

SIZE = (1024, 512)
BODIES_DEG = (0.0, 20.0, 35.0)  # how far below the horizon the body reaches (0: none)
NO_ANSWER = 90.0
HEADER = ("path", "pairs", "body", "check", "AAE (deg)", "median", "under 10 deg",
          "> 45 unflagged", "still matches (median)")  # fmt: skip


def body_image(width: int, rows: int, rng: np.random.Generator) -> np.ndarray:
    """The body's rows ``(rows, width, 3)``: a grey plate, bolts, stripes and a label."""
    plate = np.full((rows, width, 3), 90, np.uint8)

    def colour():
        return tuple(int(v) for v in rng.integers(0, 255, 3))

    for _ in range(60):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, rows)))
        cv2.circle(plate, centre, int(rng.integers(2, 6)), colour(), -1)
    for _ in range(25):
        x, y = int(rng.integers(0, width)), int(rng.integers(0, rows))
        size = (int(rng.integers(5, 40)), int(rng.integers(3, 15)))
        cv2.rectangle(plate, (x, y), (x + size[0], y + size[1]), colour(), -1)
    cv2.putText(plate, "ROBOT-01", (width // 3, rows // 2), cv2.FONT_HERSHEY_SIMPLEX,
                width / 1024, (250, 250, 250), 2)  # fmt: skip
    return plate


def poses_of(kind: str, n: int, seed: int) -> list[tuple]:
    """``n`` (current, home) poses: a start and a home, one pose twice, or 5 cm apart."""
    world = make_world("house")
    rng = np.random.default_rng(seed)
    config = VisionTrialConfig(robot=homing_robot(2))
    pairs = [sample_start_home(world, config, rng) for _ in range(n)]
    if kind == "home":
        return [(h, h) for _, h in pairs]
    if kind == "near":
        return [((h[0] + 0.05, *h[1:]), h) for _, h in pairs]
    return pairs


def views(kind: str, n: int, seed: int, below_deg: float) -> list[tuple[np.ndarray, ...]]:
    """Each pair's (current, home) panoramas, the body pasted into both."""
    world = make_world("house")
    cam = Equirectangular(*SIZE)
    w, h = SIZE
    rows = round(h * (90.0 - below_deg) / 180.0) if below_deg else 0
    plate = body_image(w, rows, np.random.default_rng(7)) if rows else None
    out = []
    for k, (cur, home) in enumerate(poses_of(kind, n, seed)):
        noise = np.random.default_rng([seed, k])
        pair = []
        for pose, exposure in ((cur, 0.9), (home, 1.0)):
            im = render(world, pose, cam, noise_std=2.0, exposure=exposure, rng=noise)
            if plate is not None:
                seen = plate * exposure + noise.normal(0.0, 2.0, plate.shape)
                im[h - rows :] = np.clip(seen, 0, 255).astype(np.uint8)
            pair.append(im)
        out.append(tuple(pair))
    return out


def truth(cur, home) -> np.ndarray:
    v = rotation_from_rpy(0.0, 0.0, cur[3]).T @ np.subtract(home[:3], cur[:3])
    v[2] = 0.0
    return v / max(np.linalg.norm(v), 1e-12)


def body_mask(below_deg: float) -> tuple[tuple[float, float, float, float], ...]:
    """The ``--mask`` of a body up to ``below_deg`` below the horizon, 1% of the height
    to spare."""
    return ((0.0, (90.0 + below_deg) / 180.0 - 0.01, 1.0, 1.0),)


def run(
    kind: str, n: int, seed: int, below_deg: float, path: str, check: bool, mask: bool = False
) -> list:
    """Each pair's row: error (deg), flagged, still matches, matches dropped as fixed."""
    cam = Equirectangular(*SIZE)
    vision = vision_config_for(cam)
    direction = CameraDirection.for_camera(cam)  # the follower's
    if path == "homing-vector":
        vision = dataclasses.replace(vision, planar=False)
        direction = CameraDirection.for_camera(cam, vision)
    vision = dataclasses.replace(vision, drop_camera_fixed=check)
    if mask:
        vision = dataclasses.replace(vision, mask_rectangles=body_mask(below_deg))
    poses = poses_of(kind, n, seed)
    out = []
    for k, (a, b) in enumerate(views(kind, n, seed, below_deg)):
        current = snapshot_from_image(a, cam, vision, None)
        home = snapshot_from_image(b, cam, vision, None)
        rng = np.random.default_rng([seed, k])
        m = match_snapshots(current, home, rng, vision)
        c = current.bearings[m.pairs[:, 0]]
        still = int(still_matches(c, home.bearings[m.pairs[:, 1]]).sum())
        try:
            est = direction.estimate(m, rng)
        except NoDirection:
            out.append((NO_ANSWER, False, still))
            continue
        if kind == "home":
            out.append((0.0 if est.at_home else NO_ANSWER, False, still))
            continue
        if est.at_home:
            out.append((NO_ANSWER, False, still))
            continue
        v = est.vector[:2] / max(np.linalg.norm(est.vector[:2]), 1e-12)
        err = float(np.degrees(np.arccos(np.clip(v @ truth(*poses[k])[:2], -1.0, 1.0))))
        out.append((err, bool(est.confidence.flags), still))
    return out


def cells(rows: list) -> list[str]:
    e = np.array([r[0] for r in rows])
    wrong = sum(1 for r in rows if r[0] > 45.0 and r[0] < NO_ANSWER and not r[1])
    return [
        f"{e.mean():.1f}",
        f"{np.median(e):.2f}",
        f"{int((e < 10.0).sum())} of {len(e)}",
        str(wrong),
        f"{np.median([r[2] for r in rows]):.0f}",
    ]


def section(args) -> str:
    rows = []
    sets = [("pair", b) for b in BODIES_DEG]
    sets += [(kind, b) for kind in ("home", "near") for b in (0.0, 35.0)]
    for path in progress(("homing-vector", "follower"), label="paths"):
        for kind, below in sets:
            body = f"to {below:.0f} deg below the horizon" if below else "none"
            name = {"pair": "start, home", "home": "one pose twice", "near": "5 cm apart"}[kind]
            for check, mask in ((False, False), (True, False), (True, True)):
                if mask and not below:
                    continue
                r = run(kind, args.pairs, args.seed, below, path, check, mask)
                mark = ("**on**" if check else "off") + (", body masked" if mask else "")
                rows.append([path, name, body, mark, *cells(r)])
    return "\n".join(
        [
            "## Structure fixed to the camera: a robot's body in its panoramas "
            "(`house`, 1024 x 512)",
            "",
            (__doc__ or "").split("\n\n")[0].replace("\n", " ")
            + " "
            + (__doc__ or "").split("\n\n")[1].replace("\n", " "),
            "",
            f"{args.pairs} pairs a row, seed {args.seed}. *Still* = descriptor matches whose "
            "two bearings lie within 0.5 deg (`core.camera_fixed.STILL_DEG`), counted after "
            "the check; *> 45 unflagged* = answers over 45 deg off with no flag.",
            "",
            table(HEADER, rows),
            "",
            "The check's cost: the follower's match (`match_snapshots`, planar, level check) "
            "of each pair's views with the check and without, CPU time on one core, the "
            "median over the pairs of the median of 5 repeats taken in turn, first "
            f"{args.pairs // 2 or 1} pairs of each set. It runs only where 8 matches are still.",
            "",
            table(COST_HEADER, costs(args)),
            "",
            "The mask's cost: a view (`snapshot_from_image`, the default XFeat tiles) of the "
            "home panoramas with the body to 35 deg below the horizon, with the body's rows "
            "masked and without, CPU time on one core, the median over the pairs of the "
            f"median of 5 repeats taken in turn, first {args.pairs // 2 or 1} pairs; "
            "keypoints a view (median).",
            "",
            table(MASK_COST_HEADER, [mask_costs(args)]),
        ]
    )


MASK_COST_HEADER = ("views", "masked (ms)", "not masked (ms)", "ratio", "keypoints masked",
                    "keypoints not masked")  # fmt: skip


def mask_costs(args) -> list[str]:
    """The row of the mask's cost table: a view's time with and without the body's mask."""
    cam = Equirectangular(*SIZE)
    plain = vision_config_for(cam)
    masked = dataclasses.replace(plain, mask_rectangles=body_mask(35.0))
    n = args.pairs // 2 or 1
    times, kept = {True: [], False: []}, {True: [], False: []}
    for _, home in views("pair", n, args.seed, 35.0):
        t = {True: [], False: []}
        for _ in range(5):
            for cfg, key in ((masked, True), (plain, False)):
                t0 = time.process_time()
                view = snapshot_from_image(home, cam, cfg, None)
                t[key].append(time.process_time() - t0)
                kept[key].append(len(view))
        for key in (True, False):
            times[key].append(np.median(t[key]))
    ratio = np.median(np.divide(times[True], times[False]))
    ms = [f"{1e3 * np.median(times[k]):.1f}" for k in (True, False)]
    count = [f"{np.median(kept[k]):.0f}" for k in (True, False)]
    return [str(n), *ms, f"{ratio:.2f}x", *count]


COST_HEADER = ("pairs", "body", "still matches checked", "with the check (ms)", "without (ms)",
               "ratio")  # fmt: skip


def costs(args) -> list[list[str]]:
    """Rows of the cost table: the follower's match timed with and without the check."""
    cam = Equirectangular(*SIZE)
    on = vision_config_for(cam)
    off = dataclasses.replace(on, drop_camera_fixed=False)
    n = args.pairs // 2 or 1
    out = []
    for kind, below in (("pair", 0.0), ("near", 0.0), ("pair", 35.0), ("near", 35.0)):
        ratios, with_, without, checked = [], [], [], 0
        for k, (a, b) in enumerate(views(kind, n, args.seed, below)):
            cur, home = (snapshot_from_image(x, cam, on, None) for x in (a, b))
            m = match_snapshots(cur, home, np.random.default_rng(k), off)
            c, h = m.matched_current_bearings, m.matched_home_bearings
            checked += int(still_matches(c, h).sum() >= MIN_STILL)
            t = {True: [], False: []}
            for _ in range(5):
                for cfg, key in ((on, True), (off, False)):
                    t0 = time.process_time()
                    match_snapshots(cur, home, np.random.default_rng(k), cfg)
                    t[key].append(time.process_time() - t0)
            with_.append(np.median(t[True]))
            without.append(np.median(t[False]))
            ratios.append(with_[-1] / without[-1])
        name = {"pair": "start, home", "near": "5 cm apart"}[kind]
        body = f"to {below:.0f} deg below the horizon" if below else "none"
        out.append([name, body, f"{checked} of {n}", f"{1e3 * np.median(with_):.1f}",
                    f"{1e3 * np.median(without):.1f}", f"{np.median(ratios):.2f}x"])  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--pairs", type=int, default=20, help="pairs a row")
    bench.parser.add_argument("--seed", type=int, default=0, help="the poses' seed")
    args = bench.parse(argv)
    if args.pairs < 1:
        bench.parser.error(f"--pairs must be at least 1, got {args.pairs}")
    bench.publish(section(args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
