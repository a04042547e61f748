"""Benchmark the epipolar outlier rejection and ORB extraction; writes BENCHMARKS.md.

Synthetic two-view data: random 3-D points 2-8 m around two random poses (general:
any position in a 2 m cube and any orientation; planar: same height, yaw only, points
within 1.5 m of the camera height), 200 correspondences, a fraction of them wrong
(the home bearing replaced by a random direction), Gaussian tangent noise of
``sigma`` per axis on every bearing. Precision and recall of the inlier mask against
the true correspondences, median over trials; runtime of ``reject_outliers``; the
error of the home direction from ``relative_pose`` on the kept rows.

Run: ``.venv/bin/python tools/bench_outliers.py [--trials N] [--seed S] [--no-write]``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import Benchmark
from topo_nav.core.epipolar import reject_outliers, relative_pose
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.sim.synthetic import corner_image, two_view_bearings
from topo_nav.vision.features import FeatureConfig, extract_features, match_features

OUTLIERS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
NOISE_DEG = (0.0, 0.5, 1.0, 2.0)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def run_cell(rng, trials, n, planar, noise_deg, outliers, threshold_deg):
    prec, rec, ms, cpu, err = [], [], [], [], []
    for _ in range(trials):
        current, home, truth, _, t = two_view_bearings(
            rng, n, planar=planar, noise_deg=noise_deg, outliers=outliers
        )
        t0, c0 = time.perf_counter(), time.process_time()
        mask = reject_outliers(current, home, rng, planar=planar, threshold_deg=threshold_deg)
        ms.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
        tp = int((mask & truth).sum())
        prec.append(tp / max(int(mask.sum()), 1))
        rec.append(tp / int(truth.sum()))
        if mask.sum() >= 8:
            t_est = relative_pose(current, home, mask, planar=planar)[1]
            err.append(np.degrees(np.arccos(np.clip(t_est @ t, -1, 1))))
        else:
            err.append(180.0)
    return np.median(prec), np.median(rec), np.median(err), np.median(ms), np.median(cpu)


def outlier_tables(trials: int, seed: int, n: int) -> str:
    lines = []
    for label, scaled in (
        ("threshold 1 degree (the default)", False),
        ("threshold max(1, 3 sigma) degrees", True),
    ):
        lines += [
            f"### `reject_outliers`, {label}",
            "",
            "| model | wrong | noise (deg) | precision | recall | direction error (deg) "
            "| time (ms) | CPU (ms) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for planar in (False, True):
            for noise in NOISE_DEG:
                if scaled and noise == 0.0:
                    continue
                thr = max(1.0, 3.0 * noise) if scaled else 1.0
                for out in OUTLIERS:
                    rng = np.random.default_rng(
                        [seed, int(planar), int(noise * 10), int(out * 100)]
                    )
                    p, r, e, ms, cpu = run_cell(rng, trials, n, planar, noise, out, thr)
                    model = "planar" if planar else "general"
                    lines.append(
                        f"| {model} | {out:.0%} | {noise:g} | {p:.3f} | {r:.3f} | {e:.2f} "
                        f"| {ms:.1f} | {cpu:.1f} |"
                    )
                print(f"done {label} planar={planar} noise={noise}", file=sys.stderr)
        lines.append("")
    return "\n".join(lines)


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and CPU milliseconds of ``fn()``."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def feature_table(seed: int, repeats: int) -> str:
    a = corner_image(seed, noise_std=4.0)
    b = np.roll(a, 37, axis=1)
    lines = [
        "### Feature extraction and matching on a 512 x 256 image",
        "",
        "Synthetic corner-rich image (random shapes and pixel noise); matching against the",
        f"same image rolled by 37 columns; median of {repeats} runs (SIFT: of "
        f"{max(3, repeats // 4)}). *ratio*: CPU time over ORB extraction's.",
        "",
        "| step | keypoints | matches | time (ms) | CPU (ms) | ratio |",
        "|---|---|---|---|---|---|",
    ]
    orb, sift = FeatureConfig(), FeatureConfig(detector="sift")
    few = max(3, repeats // 4)
    rows = []
    base_wall, base = timed(lambda: extract_features(a, orb), repeats)
    rows.append(("ORB extract (baseline)", len(extract_features(a, orb)), "", base_wall, base))
    wa, wb = extract_features(a, orb, wrap=True), extract_features(b, orb, wrap=True)
    w, c = timed(lambda: extract_features(a, orb, wrap=True), repeats)
    rows.append(("ORB extract, wrapped seam", len(wa), "", w, c))
    w, c = timed(lambda: match_features(wa, wb, orb), repeats)
    rows.append(
        (
            "ORB match (ratio + mutual)",
            f"{len(wa)} x {len(wb)}",
            len(match_features(wa, wb, orb)),
            w,
            c,
        )
    )
    sa, sb = extract_features(a, sift, wrap=True), extract_features(b, sift, wrap=True)
    w, c = timed(lambda: extract_features(a, sift, wrap=True), few)
    rows.append(("SIFT extract, wrapped seam", len(sa), "", w, c))
    w, c = timed(lambda: match_features(sa, sb, sift), few)
    rows.append(
        (
            "SIFT match (ratio + mutual)",
            f"{len(sa)} x {len(sb)}",
            len(match_features(sa, sb, sift)),
            w,
            c,
        )
    )
    for name, kp, m, w, c in rows:
        lines.append(f"| {name} | {kp} | {m} | {w:.1f} | {c:.1f} | {c / base:.2f} |")
    return "\n".join(lines) + "\n"


def rendered_table(n_pairs: int, seed: int) -> str:
    """The vision pipeline on pairs of views rendered in the ``room`` world."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.direction import NoDirection, estimate_home_direction
    from topo_nav.vision.matching import VisionConfig, match_snapshots, snapshot_from_image

    world, cam = make_world("room"), Equirectangular(512, 256)
    rng = np.random.default_rng(seed)
    pairs = []
    while len(pairs) < n_pairs:  # home and start 1-3 m apart, 0.5 m from the walls
        home = rng.uniform([0.5, 0.5], [5.5, 4.5])
        a, d = rng.uniform(-np.pi, np.pi), rng.uniform(1.0, 3.0)
        start = home + d * np.array([np.cos(a), np.sin(a)])
        if not (0.5 < start[0] < 5.5 and 0.5 < start[1] < 4.5):
            continue
        yaw_h, yaw_s = rng.uniform(-np.pi, np.pi, 2)
        img_h = render(world, [*home, 1.2, yaw_h], cam, noise_std=2.0, rng=rng)
        img_s = render(
            world,
            [*start, 1.2, yaw_s],
            cam,
            noise_std=2.0,
            exposure=rng.uniform(0.85, 1.15),
            rng=rng,
        )
        true = rotation_from_rpy(0.0, 0.0, yaw_s).T @ np.r_[home - start, 0.0]
        pairs.append((img_h, img_s, true / np.linalg.norm(true)))
    variants = [
        ("ORB, ratio 0.8 (default)", FeatureConfig()),
        ("ORB, ratio 0.9", FeatureConfig(ratio=0.9)),
        ("ORB 2000, ratio 0.9", FeatureConfig(max_features=2000, ratio=0.9)),
        ("SIFT, ratio 0.8", FeatureConfig(detector="sift")),
    ]
    lines = [
        "### The pipeline on rendered views (`room`, planar model)",
        "",
        f"{n_pairs} pairs of 512 x 256 equirectangular views rendered in `room`: home and "
        "start 1-3 m apart at random headings, camera 1.2 m high, pixel noise 2 grey levels, "
        "exposure of the start view 0.85-1.15. `VisionConfig(planar=True)` with the "
        "feature settings of each row. *epipolar* and *bisector*: angle between "
        "`estimate_home_direction` and the true direction home (median / 90th percentile, "
        "degrees; a pair with too few inliers counts as 180). Times: CPU ms per image for "
        "extraction, per pair for matching + rejection.",
        "",
        "| features | matches | inliers | min inliers | epipolar (deg) | bisector (deg) "
        "| extract (ms) | match + reject (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, feats in variants:
        cfg = VisionConfig(features=feats, planar=True)
        rows = []
        for img_h, img_s, true in pairs:
            c0 = time.process_time()
            vh = snapshot_from_image(img_h, cam, cfg, thumbnail_width=None)
            vs = snapshot_from_image(img_s, cam, cfg, thumbnail_width=None)
            c1 = time.process_time()
            vm = match_snapshots(vs, vh, rng, cfg)
            c2 = time.process_time()
            errs = []
            for method in ("epipolar", "bisector"):
                try:
                    v = estimate_home_direction(vm, method, rng).vector
                    errs.append(float(np.degrees(np.arccos(np.clip(v @ true, -1.0, 1.0)))))
                except NoDirection:
                    errs.append(180.0)
            rows.append((vm.matches, vm.inliers, *errs, 1e3 * (c1 - c0) / 2, 1e3 * (c2 - c1)))
        r = np.array(rows)
        med, p90 = np.median(r, axis=0), np.percentile(r, 90, axis=0)
        lines.append(
            f"| {name} | {med[0]:.0f} | {med[1]:.0f} | {r[:, 1].min():.0f} "
            f"| {med[2]:.1f} / {p90[2]:.1f} | {med[3]:.1f} / {p90[3]:.1f} "
            f"| {med[4]:.1f} | {med[5]:.1f} |"
        )
        print(f"done rendered {name}", file=sys.stderr)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    parser = bench.parser
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--correspondences", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--rendered", type=int, default=20, help="rendered view pairs (0: skip)")
    args = bench.parse(argv)
    intro = (
        "## Outlier rejection and features\n\n"
        f"Synthetic two-view bearings (see `tools/bench_outliers.py`): {args.correspondences} "
        f"correspondences, median over {args.trials} seeded trials per row. *wrong*: fraction of "
        "correspondences whose home bearing is a random direction; *noise*: Gaussian tangent "
        "noise per axis on every bearing; *precision* and *recall* of the inlier mask; "
        "*direction error*: angle between the true home direction and `relative_pose`'s `t` "
        "refitted on the mask; *time*: `reject_outliers` alone (default `confidence=0.999`, "
        "`max_iterations=2000`). Without rejection precision would be 1 - wrong.\n\n"
        "Residuals are angles, so noise of sigma per axis gives epipolar residuals of about "
        "sigma; a 1-degree threshold keeps few matches at 2 degrees of noise. Real ORB "
        "matches on 512-pixel panoramas have sub-pixel to one-pixel error (0.7 degrees per "
        "pixel), i.e. about 0.3-0.7 degrees.\n\n"
        "*time* is wall-clock, *CPU* the process's CPU time; the machine is shared (2 cores, "
        f"load average {os.getloadavg()[0]:.1f} when this ran), so wall-clock figures are "
        "upper bounds.\n"
    )
    body = intro + "\n" + outlier_tables(args.trials, args.seed, args.correspondences)
    body += "\n" + feature_table(args.seed, args.repeats)
    if args.rendered > 0:
        body += "\n" + rendered_table(args.rendered, args.seed)
    bench.publish(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
