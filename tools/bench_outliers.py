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

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmd import write_section

from topo_nav.bearings import rotation_from_rpy
from topo_nav.epipolar import reject_outliers, relative_pose
from topo_nav.features import FeatureConfig, extract_features, match_features

OUTLIERS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
NOISE_DEG = (0.0, 0.5, 1.0, 2.0)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def two_views(rng: np.random.Generator, n: int, planar: bool, noise_deg: float, outliers: float):
    """(current, home, truth, t): bearings, true-correspondence mask, true home direction."""
    points = unit(rng.normal(size=(n, 3))) * rng.uniform(2.0, 8.0, size=(n, 1))
    if planar:
        points[:, 2] = rng.uniform(-1.5, 1.5, n)
        centres = np.c_[rng.uniform(-1, 1, (2, 2)), np.zeros(2)]
        rots = [rotation_from_rpy(0.0, 0.0, rng.uniform(-np.pi, np.pi)) for _ in range(2)]
    else:
        centres = rng.uniform(-1, 1, (2, 3))
        rots = [rotation_from_rpy(*rng.uniform(-np.pi, np.pi, 3)) for _ in range(2)]
    views = []
    for c, r in zip(centres, rots, strict=True):
        b = unit((points - c) @ r)
        noise = rng.normal(0.0, np.deg2rad(noise_deg), size=b.shape)
        noise -= np.sum(noise * b, axis=1, keepdims=True) * b
        views.append(unit(b + noise))
    current, home = views
    truth = np.ones(n, dtype=bool)
    wrong = rng.choice(n, round(outliers * n), replace=False)
    truth[wrong] = False
    home[wrong] = unit(rng.normal(size=(wrong.size, 3)))
    t = unit(rots[0].T @ (centres[1] - centres[0]))
    return current, home, truth, t


def run_cell(rng, trials, n, planar, noise_deg, outliers, threshold_deg):
    prec, rec, ms, cpu, err = [], [], [], [], []
    for _ in range(trials):
        current, home, truth, t = two_views(rng, n, planar, noise_deg, outliers)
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


def textured_image(seed: int, width: int = 512, height: int = 256) -> np.ndarray:
    """Random filled rectangles and discs plus pixel noise: a corner-rich BGR image."""
    rng = np.random.default_rng(seed)
    img = np.full((height, width, 3), 128, np.uint8)
    for _ in range(300):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            dx, dy = (int(v) for v in rng.integers(4, 40, 2))
            cv2.rectangle(img, (x, y), (x + dx, y + dy), colour, -1)
        else:
            cv2.circle(img, (x, y), int(rng.integers(3, 20)), colour, -1)
    noise = rng.normal(0.0, 4.0, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def feature_table(seed: int, repeats: int) -> str:
    a = textured_image(seed)
    b = np.roll(a, 37, axis=1)
    lines = [
        "### Feature extraction and matching on a 512 x 256 image",
        "",
        "Synthetic corner-rich image (random shapes and pixel noise); matching against the",
        f"same image rolled by 37 columns; median of {repeats} runs.",
        "",
        "| step | keypoints | matches | time (ms) | ratio |",
        "|---|---|---|---|---|",
    ]
    orb = FeatureConfig()
    base = timed(lambda: extract_features(a, orb), repeats)
    fa, fb = extract_features(a, orb), extract_features(b, orb)
    lines.append(f"| ORB extract (baseline) | {len(fa)} | | {base:.1f} | 1.00 |")
    wrapped = timed(lambda: extract_features(a, orb, wrap=True), repeats)
    wa, wb = extract_features(a, orb, wrap=True), extract_features(b, orb, wrap=True)
    lines.append(
        f"| ORB extract, wrapped seam | {len(wa)} | | {wrapped:.1f} | {wrapped / base:.2f} |"
    )
    m = timed(lambda: match_features(wa, wb, orb), repeats)
    n_orb = len(match_features(wa, wb, orb))
    lines.append(
        f"| ORB match (ratio + mutual) | {len(wa)} x {len(wb)} | {n_orb} "
        f"| {m:.1f} | {m / base:.2f} |"
    )
    sift = FeatureConfig(detector="sift")
    s = timed(lambda: extract_features(a, sift, wrap=True), max(3, repeats // 4))
    sa, sb = extract_features(a, sift, wrap=True), extract_features(b, sift, wrap=True)
    lines.append(f"| SIFT extract, wrapped seam | {len(sa)} | | {s:.1f} | {s / base:.2f} |")
    sm = timed(lambda: match_features(sa, sb, sift), max(3, repeats // 4))
    n_sift = len(match_features(sa, sb, sift))
    lines.append(
        f"| SIFT match (ratio + mutual) | {len(sa)} x {len(sb)} | {n_sift} "
        f"| {sm:.1f} | {sm / base:.2f} |"
    )
    del fa, fb
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--correspondences", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument(
        "--no-write", action="store_true", help="print instead of writing BENCHMARKS.md"
    )
    args = parser.parse_args(argv)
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
    if args.no_write:
        print(body)
    else:
        write_section("outliers", body)
        print("wrote the 'outliers' section of BENCHMARKS.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
