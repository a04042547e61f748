"""Homing from rendered images in the closed loop: success rates and cycle time.

Runs :func:`topo_nav.sim.vision_homing.run_vision_trials` for the configurations of
issue 3 section 6 and writes the ``bench_vision_homing`` section of BENCHMARKS.md. Each
configuration's summary is appended to a JSON-lines file as soon as it is done
(``--results``), so a long run can be resumed with ``--resume`` and the table rebuilt.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import Benchmark
from topo_nav.core.homing import HomingConfig, HomingController
from topo_nav.io.calibration import load_camera
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.render import render
from topo_nav.sim.trials import summarise_trials
from topo_nav.sim.vision_homing import (
    FULL_STEP_ERROR_RAD,
    CycleTimes,
    VisionTrialConfig,
    default_vision_config,
    homing_robot,
    run_vision_trials,
    sample_start_home,
)

# (key, world, dim, camera, size, trials, radius, home noise, view noise, view exposure)
CONFIGS = [
    ("room-2d-eq", "room", 2, "equirect", (512, 256), 50, 0.10, 2.0, 2.0, (1.0, 1.0)),
    ("room-3d-eq", "room", 3, "equirect", (512, 256), 50, 0.15, 2.0, 2.0, (1.0, 1.0)),
    ("room-2d-fe", "room", 2, "fisheye150", (512, 384), 20, 0.10, 2.0, 2.0, (1.0, 1.0)),
    ("apt-2d-eq", "apartment", 2, "equirect", (512, 256), 20, 0.10, 2.0, 2.0, (1.0, 1.0)),
    ("apt-3d-eq", "apartment", 3, "equirect", (512, 256), 20, 0.15, 2.0, 2.0, (1.0, 1.0)),
    ("room-2d-eq-exp", "room", 2, "equirect", (512, 256), 20, 0.10, 2.0, 2.0, (0.6, 1.6)),
    ("room-2d-eq-noise", "room", 2, "equirect", (512, 256), 20, 0.10, 2.0, 10.0, (1.0, 1.0)),
    ("room-2d-eq-both", "room", 2, "equirect", (512, 256), 20, 0.10, 8.0, 12.0, (0.5, 2.0)),
    ("room-2d-eq-harsh", "room", 2, "equirect", (512, 256), 20, 0.10, 8.0, 25.0, (0.35, 2.5)),
    ("room-3d-fe", "room", 3, "fisheye150", (512, 384), 20, 0.15, 2.0, 2.0, (1.0, 1.0)),
    ("apt-2d-fe", "apartment", 2, "fisheye150", (512, 384), 20, 0.10, 2.0, 2.0, (1.0, 1.0)),
]
#: Configurations run with fewer ORB features per image (key -> features).
FEATURES = {"room-2d-eq-500": 500, "room-3d-eq-500": 500}
CONFIGS += [
    ("room-2d-eq-500", "room", 2, "equirect", (512, 256), 20, 0.10, 2.0, 2.0, (1.0, 1.0)),
    ("room-3d-eq-500", "room", 3, "equirect", (512, 256), 20, 0.15, 2.0, 2.0, (1.0, 1.0)),
]


def run_config(cfg, seed: int, iterations: int, trials_scale: float) -> dict:
    key, world_name, dim, cam_name, (w, h), trials, radius, hn, vn, exp = cfg
    trials = max(2, round(trials * trials_scale))
    world = make_world(world_name)
    camera = load_camera(f"{cam_name}:{w}x{h}")
    config = VisionTrialConfig(
        robot=homing_robot(dim, noise_std=vn, exposure_range=exp),
        iterations=iterations,
        success_radius=radius,
        home_noise_std=hn,
    )
    controller = HomingController(
        HomingConfig(max_step=0.25, full_step_error_rad=FULL_STEP_ERROR_RAD)
    )
    vision = default_vision_config(camera, dim, FEATURES.get(key, 1000))
    times = CycleTimes()
    t0 = time.perf_counter()
    results = run_vision_trials(
        world, camera, controller, vision, config, trials, seed, times=times, show_progress=True
    )
    summary = summarise_trials(
        results, world=world_name, dim=dim, features=vision.features.max_features,
        features_counted="max_keypoints_per_image",
        iterations=iterations, success_radius=radius, seed=seed,
    )  # fmt: skip
    summary.update(
        key=key, camera=cam_name, image_size=[w, h], home_noise=hn, view_noise=vn,
        view_exposure=list(exp), wall_s=time.perf_counter() - t0,
        times_ms={k: 1e3 * float(np.median(v)) for k, v in vars(times).items()},
    )  # fmt: skip
    return summary


def orb_alone_ms(max_features: int, repeat: int = 40) -> dict:
    """ORB on its own (no seam padding) against our extraction and a whole cycle,
    interleaved in one loop on the same images so that load affects them alike."""
    from topo_nav.vision.matching import match_snapshots, snapshot_from_image

    world = make_world("room")
    camera = load_camera("equirect:512x256")
    vision = default_vision_config(camera, 2, max_features)
    config = VisionTrialConfig()
    controller = HomingController(
        HomingConfig(max_step=0.25, full_step_error_rad=FULL_STEP_ERROR_RAD)
    )
    rng = np.random.default_rng(1)
    orb = cv2.ORB_create(nfeatures=vision.features.max_features)
    raw, ours, cycle = [], [], []
    for i in range(repeat):
        start, home = sample_start_home(world, config, rng)
        img_h = render(world, home, camera, noise_std=2.0, rng=rng)
        img = render(world, start, camera, noise_std=2.0, rng=rng)
        home_view = snapshot_from_image(img_h, camera, vision, thumbnail_width=None)
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        t0 = time.perf_counter()
        orb.detectAndCompute(gray, None)
        t1 = time.perf_counter()
        view = snapshot_from_image(img, camera, vision, thumbnail_width=None)
        t2 = time.perf_counter()
        vm = match_snapshots(view, home_view, rng, vision)
        if vm.inliers >= 3:
            c, hm = vm.current_bearings[:, :2], vm.home_bearings[:, :2]
            ok = (np.linalg.norm(c, axis=1) > 0.3) & (np.linalg.norm(hm, axis=1) > 0.3)
            controller.step(c[ok], hm[ok])
        t3 = time.perf_counter()
        raw.append(t1 - t0)
        ours.append(t2 - t1)
        cycle.append(t3 - t1)
        del i
    med = lambda v: 1e3 * float(np.median(v))  # noqa: E731
    c = np.array(cycle)
    return {
        "features": max_features,
        "orb_raw_ms": med(raw),
        "extract_ms": med(ours),
        "cycle_ms": med(cycle),
        "ratio_raw": float(np.median(c / np.array(raw))),
        "ratio_extract": float(np.median(c / np.array(ours))),
    }


NOTES = [
    "### What limits them",
    "",
    "- **Panoramas** (aims: 2D >= 95% within 0.1 m, 3D >= 90% within 0.15 m in `room`):",
    "  every trial converges, in about 8 cycles, to a few millimetres. The apartment's",
    "  failures (one in 20 in 2D and in 3D) are start and home in opposite corners of the",
    "  3.5 m kitchen: each wall is seen at very different scales and angles, ORB finds",
    "  about 20 matches of which 2 verify, and the robot stays lost (it turns on the spot",
    "  looking for the snapshot) for the whole run. Wide-baseline matching is the limit.",
    "- **fisheye150**: two limits. (1) Overlap: start and home headings differ by 30-180",
    "  degrees, so the first view often shares nothing with the snapshot; the robot turns",
    "  45 degrees per cycle until it matches, then keeps turning toward the home heading",
    "  with a visual compass (the rotation of the relative pose fitted to the inliers,",
    "  `align_heading`). Without these two behaviours 2D `room` reached 1 of 6 trials in",
    "  a first check. (2) Matching far from home: the failed trials are those whose views",
    "  share least with the snapshot (median 50-250 matches against 500-600 in the",
    "  others); with few, unevenly spread inliers the bisector law (every feature ahead,",
    "  so `u_a + u_b` points forward for every pair) moves the robot the wrong way and",
    "  the backoff then stalls it. Swapping in the epipolar home direction (from the",
    "  relative pose of the inliers) in a check on the same 20 3D seeds reached the same",
    "  14 trials and ended less precisely (0.02-0.09 m instead of 0.002-0.03 m), so the",
    "  limit is the matching, not the law. A flyer that yaws toward its motion (`flyer`",
    "  kinematics) instead of aligning with the snapshot did much worse in 3D (2 of 20",
    "  in a check with the same seeds): the view turns away from what the snapshot saw.",
    "- **Noise and exposure** between snapshot and views do not change the success rate",
    "  in this range (up to 25 grey levels of noise on the views, 8 on the snapshot, and a",
    "  view gain of 0.35-2.5 drawn every cycle); they cost matches (about 680 down to",
    "  180 median) and final precision (p90 from 3 mm to 11 mm).",
    "- **Cycle time**: the aim (< 2x ORB alone) is missed with 1000 features: matching",
    "  (brute force: one 1000 x 1000 Hamming distance matrix by numpy popcounts, read for",
    "  the ratio test and the mutual check, about 9 ms of CPU) costs more than ORB",
    "  itself, and ORB on the seam-padded panorama costs about 1.7x ORB on the image.",
    "  With 500 features the cycle is about 3x ORB alone and under 2x our extraction,",
    "  and homing still succeeds in every `room` trial. OpenCV's `batchDistance` gives",
    "  the same matches in about 0.7x the wall time, but only by using both cores: one",
    "  thread takes 14.7 ms against numpy's 11.4 ms, so the CPU cost is higher and it",
    "  was not kept; blocked popcounts and `BFMatcher` were no faster. A narrower seam",
    "  margin or an approximate matcher (LSH) are the next steps.",
]


def pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def markdown(rows: list[dict], timings: list[dict]) -> str:
    out = [
        "## Homing from rendered images (`tools/bench_vision_homing.py`)",
        "",
        "Closed loop: every cycle renders the view, extracts ORB features (1000 per image unless said),",  # noqa: E501
        "matches them to the home snapshot (ratio test + mutual check), rejects outliers",
        "(RANSAC on the epipolar constraint: planar model in 2D, general in 3D), runs the",
        "homing controller (ring pairs, linear weights, adaptive steps with",
        f"`full_step_error_rad` = {FULL_STEP_ERROR_RAD}, `max_step` 0.25 m, plus the step",
        "backoff of `VisionTrialConfig`) and moves a holonomic robot. Start and home in one",
        "room, 1-3 m apart, headings 30-180 degrees apart; 3D: heights 0.6-1.9 m (level",
        "flyer). 60 iterations; a trial succeeds within the success radius after the last.",
        "Snapshot and views get independent pixel noise (std in grey levels); exposure is",
        "the view's brightness gain, drawn per cycle. Rows accumulate in",
        "`runs/bench_vision_homing.jsonl` (a first run, then `--resume` for rows added later).",
        "",
        "| configuration | camera | trials | success radius | success | final error median / p90 (m) | iterations to success (median) | matches / inliers (median) |",  # noqa: E501
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        label = f"{r['world']} {r['dim']}D"
        if r["features"] != 1000:
            label += f", {r['features']} ORB features"
        if r["view_exposure"] != [1.0, 1.0] or r["view_noise"] != 2.0 or r["home_noise"] != 2.0:
            lo, hi = r["view_exposure"]
            label += f", noise {r['home_noise']:g}/{r['view_noise']:g}, exposure {lo:g}-{hi:g}"
        fe = r["final_error"]
        its = r["iterations_to_success"]["median"]
        out.append(
            f"| {label} | {r['camera']} {r['image_size'][0]}x{r['image_size'][1]} | {r['trials']}"
            f" | {r['success_radius']:g} m | {pct(r['success_rate'])} | {fe['median']:.3f} /"
            f" {fe['p90']:.3f} | {'-' if its is None else f'{its:g}'} |"
            f" {r['matches']['median']:g} / {r['inliers']['median']:g} |"
        )
    if timings:
        out += [
            "",
            "### Cycle time, render excluded",
            "",
            "Interleaved in one loop on the same 512 x 256 panoramas of `room` (the machine's",
            "two cores were shared with other jobs, so the ratios are the figure to read).",
            "ORB alone is `cv2.ORB.detectAndCompute` on the image; our extraction pads the",
            "panorama at its seam (so features there match) and computes bearings; the cycle",
            "is extract + match (brute force, ratio test, mutual check) + RANSAC + control.",
            "",
            "| ORB features | ORB alone ms | our extraction ms | cycle ms | cycle / ORB alone | cycle / our extraction |",  # noqa: E501
            "|---|---|---|---|---|---|",
        ]  # fmt: skip
        for t in timings:
            out.append(
                f"| {t['features']} | {t['orb_raw_ms']:.1f} | {t['extract_ms']:.1f} |"
                f" {t['cycle_ms']:.1f} | {t['ratio_raw']:.2f}x | {t['ratio_extract']:.2f}x |"
            )
    out += ["", *NOTES]
    return "\n".join(out)


def main() -> int:
    bench = Benchmark(__doc__, __file__)
    parser = bench.parser
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=60)
    parser.add_argument("--trials-scale", type=float, default=1.0, help="scale every trial count")
    parser.add_argument("--only", nargs="*", default=None, help="configuration keys to run")
    parser.add_argument("--results", default="runs/bench_vision_homing.jsonl")
    parser.add_argument("--resume", action="store_true", help="skip keys already in --results")
    parser.add_argument("--timing-only", action="store_true")
    args = bench.parse()
    path = Path(args.results)
    path.parent.mkdir(parents=True, exist_ok=True)
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[r["key"]] = r
    if not args.resume and not args.timing_only:
        done = {k: v for k, v in done.items() if k.startswith("timing")}
        path.write_text("".join(json.dumps(v) + "\n" for v in done.values()))
    if not args.timing_only:
        for cfg in CONFIGS:
            if (args.only and cfg[0] not in args.only) or cfg[0] in done:
                continue
            r = run_config(cfg, args.seed, args.iterations, args.trials_scale)
            done[cfg[0]] = r
            with path.open("a") as f:
                f.write(json.dumps(r) + "\n")
            print(cfg[0], pct(r["success_rate"]), r["final_error"], r["times_ms"], flush=True)
    for n in (1000, 500):
        key = f"timing-{n}"
        if key not in done or args.timing_only:
            done[key] = {"key": key, **orb_alone_ms(n)}
            with path.open("a") as f:
                f.write(json.dumps(done[key]) + "\n")
            print(done[key], flush=True)
    rows = [done[c[0]] for c in CONFIGS if c[0] in done]
    body = markdown(rows, [done[k] for k in ("timing-1000", "timing-500") if k in done])
    bench.publish(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
