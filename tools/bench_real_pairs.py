"""Homing direction from two real photographs against motion-capture ground truth.

For every ordered pair (i, j) of frames of a TUM RGB-D sequence whose camera centres
lie less than ``--max-distance`` apart, each method estimates the direction from
camera i toward camera j from the two images alone; the error is the angle to the
true direction ``R_i^T (C_j - C_i)`` in camera i's optical frame. A pair without an
answer counts as 90 degrees in the average angular error (AAE).

    .venv/bin/python tools/bench_real_pairs.py            # writes BENCHMARKS.md
    .venv/bin/python tools/bench_real_pairs.py --data PATH/rgbd_dataset_freiburg3_... --no-write
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from topo_nav.io.tum import DEFAULT_MAX_GAP_S, load_tum, true_direction  # noqa: E402
from topo_nav.vision.direction import METHODS, estimate_home_direction  # noqa: E402
from topo_nav.vision.features import FeatureConfig  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
)


def view_of(img, cam, config):
    return snapshot_from_image(img, cam, config, thumbnail_width=None)


def direction_of(current, home, method, rng, config):
    """``(unit vector or None, matches, inliers)`` of one pair by ``method``."""
    vm = match_snapshots(current, home, rng, config)
    try:
        est = estimate_home_direction(vm, method, rng)
    except ValueError:
        return None, vm.matches, vm.inliers
    return (None if est.at_home else est.vector), vm.matches, est.inliers


DEFAULT_DATA = REPO.parent / "shared" / "data" / "tum-fr3-long-office"
NO_ANSWER_DEG = 90.0


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two unit vectors, degrees."""
    return float(np.degrees(np.arccos(np.clip(float(a @ b), -1.0, 1.0))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--max-distance", type=float, default=1.0, help="pair distance limit, m")
    ap.add_argument("--max-gap", type=float, default=DEFAULT_MAX_GAP_S, help="frame-pose gap, s")
    ap.add_argument("--stride", type=int, default=1, help="use every n-th frame (full sequences)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--detector", choices=("orb", "sift"), default="orb")
    ap.add_argument("--features", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rendered", type=int, default=40, help="rendered pairs per camera (0: none)")
    ap.add_argument("--no-write", action="store_true", help="print only, leave BENCHMARKS.md")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            ap.error(f"unknown method {m!r}; choose from {', '.join(METHODS)}")

    seq = load_tum(args.data, max_gap=args.max_gap)
    frames = seq.frames[:: args.stride]
    cam = seq.camera
    config = VisionConfig(
        features=FeatureConfig(detector=args.detector, max_features=args.features)
    )

    t0 = time.perf_counter()
    views, extract_s = [], []
    for f in frames:
        img = cv2.imread(str(f.image_path), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"cannot read {f.image_path}")
        s = time.perf_counter()
        views.append(view_of(img, cam, config))
        extract_s.append(time.perf_counter() - s)
    centres = np.array([f.position for f in frames])
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    pairs = [
        (i, j)
        for i in range(len(frames))
        for j in range(len(frames))
        if i != j and dist[i, j] < args.max_distance
    ]
    if not pairs:
        raise SystemExit("no frame pairs closer than --max-distance")

    errors = {m: [] for m in methods}
    answered = {m: 0 for m in methods}
    times = {m: [] for m in methods}
    matches, inliers = {m: [] for m in methods}, {m: [] for m in methods}
    off_axis = []  # bisector: angle between its vector and the optical axis (+-z)
    truth_off_axis = []
    fov = []  # per pair: largest angle of a matched bearing from the optical axis
    for i, j in pairs:
        truth = true_direction(frames[i], frames[j])
        truth_off_axis.append(90.0 - abs(90.0 - angle_deg(truth, np.array([0.0, 0.0, 1.0]))))
        for m in methods:
            rng = np.random.default_rng([args.seed, i, j])
            s = time.perf_counter()
            vector, n_matches, n_inliers = direction_of(views[i], views[j], m, rng, config)
            times[m].append(time.perf_counter() - s)
            matches[m].append(n_matches)
            inliers[m].append(n_inliers)
            if vector is None:
                errors[m].append(NO_ANSWER_DEG)
                continue
            v = vector @ cam.body_from_camera  # body -> camera (optical) frame
            answered[m] += 1
            errors[m].append(angle_deg(v, truth))
            if m == "bisector":
                off_axis.append(90.0 - abs(90.0 - angle_deg(v, np.array([0.0, 0.0, 1.0]))))
        b = views[i].bearings @ cam.body_from_camera
        fov.append(float(np.degrees(np.arccos(np.clip(b[:, 2], -1, 1))).max()) if len(b) else 0.0)
    wall = time.perf_counter() - t0

    base = "bisector" if "bisector" in methods else methods[0]
    base_aae = float(np.mean(errors[base]))
    rows = [
        "| method | answered | AAE (deg) | median (deg) | < 45 deg | AAE / "
        f"{base} | matches | inliers | time per pair (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        e = np.array(errors[m])
        rows.append(
            f"| `{m}` | {answered[m]}/{len(pairs)} | {e.mean():.1f} | {np.median(e):.1f} | "
            f"{100 * np.mean(e < 45):.0f}% | {e.mean() / base_aae:.2f} | "
            f"{np.median(matches[m]):.0f} | {np.median(inliers[m]):.0f} | "
            f"{1000 * np.median(times[m]):.1f} |"
        )
    near = np.array([dist[i, j] for i, j in pairs])
    gaps = [f.gap_s for f in frames]
    lines = [
        "## Homing direction from two real photographs (TUM RGB-D)",
        "",
        f"Sequence `{seq.root.name}` ({len(frames)} frames of {cam.width} x {cam.height}, "
        f"pinhole; frame-to-pose gaps: median {1000 * np.median(gaps):.1f} ms, largest "
        f"{1000 * max(gaps):.0f} ms, {seq.unmatched} frames without a pose). Every ordered "
        f"pair closer than {args.max_distance:g} m: {len(pairs)} pairs, baselines "
        f"{near.min():.2f}-{near.max():.2f} m (median {np.median(near):.2f} m). Error: the "
        "angle between the estimated direction and the true one, `R_i^T (C_j - C_i)` in "
        f"camera i's optical frame; a pair without an answer counts as {NO_ANSWER_DEG:g} deg. "
        f"{args.detector.upper()}, {args.features} features per image "
        f"(extraction {1000 * np.median(extract_s):.1f} ms per frame); time per pair is "
        "matching plus estimation.",
        "",
        *rows,
        "",
        "Methods: `bisector` / `bisector-all` are the paper's law (Eq. 16) on the 3-D inlier "
        "bearings with ring / all pairs; `epipolar` is the linear eight-point essential "
        "matrix of the vision pipeline's inliers (cheirality picks the solution); "
        "`epipolar-refined` refines that pose by robust Levenberg-Marquardt from several "
        "starts; `five-point` is OpenCV's five-point RANSAC on all matches plus the same "
        "refinement (`topo_nav.vision.direction`).",
        "",
    ]
    if off_axis:
        lines += [
            "**Why the bisector law does badly with a narrow field of view.** The matched "
            f"features span at most {np.median(fov):.0f} deg from the optical axis (median "
            "over pairs), so every `u_a + u_b` in `V = -sum_k (beta_k - beta*_k) (u_a + u_b)` "
            "points within that cone around the optical axis, and V, a weighted sum of "
            "nearly parallel vectors, can only point roughly forward or backward: it reads "
            "whether the separation angles grew or shrank (the scene came closer or went "
            "away) and loses the sideways part of the motion. Measured: the bisector vector "
            f"lies within {np.median(off_axis):.0f} deg of the optical axis (median; 90 = "
            "perpendicular), while the true directions lie "
            f"{np.median(truth_off_axis):.0f} deg from it, since a hand-held camera mostly "
            "moves sideways to its view. The paper's convergence argument (Sec. IV) uses "
            "landmarks that surround the robot: the ring's separation angles then add up to "
            "a constant wherever the robot is, and the bisectors form a basis of every "
            "direction. "
            "A panorama sees that; a 60-degree view does not. For forward-looking cameras "
            "the follower should use "
            "`five-point` (`topo_nav.vision.direction.best_method_for`).",
            "",
        ]
    lines.append(
        f'Source: Sturm et al., "A Benchmark for the Evaluation of RGB-D SLAM Systems", '
        f"IROS 2012 (CC BY 4.0). Whole run {wall:.0f} s."
    )
    body = "\n".join(lines)
    print(body)
    rendered = rendered_section(args, methods, config) if args.rendered > 0 else ""
    print(rendered)
    if not args.no_write:
        from benchmd import write_section

        write_section("real-pairs", body)
        if rendered:
            write_section("rendered-pairs", rendered)
    return 0


def rendered_section(args: argparse.Namespace, methods: list[str], config: VisionConfig) -> str:
    """The same measure on pairs rendered in the ``room`` world, panorama and fisheye."""
    from topo_nav.core.bearings import rotation_from_rpy
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.vision.camera import Equirectangular, fisheye150

    world = make_world("room")
    x0, y0, x1, y1 = world.plan.rooms[0].bounds
    rng = np.random.default_rng(args.seed)
    poses = []
    while len(poses) < args.rendered:
        a, b = rng.uniform([x0 + 0.5, y0 + 0.5], [x1 - 0.5, y1 - 0.5], size=(2, 2))
        if 1.0 <= np.linalg.norm(a - b) <= 3.0:
            yaw = rng.uniform(-np.pi, np.pi)
            turn = rng.uniform(-np.pi / 4, np.pi / 4)
            poses.append(((*a, 1.0, yaw), (*b, 1.0, yaw + turn)))
    rows = [
        "| camera | method | answered | AAE (deg) | median (deg) | < 45 deg | AAE / bisector |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, cam in (
        ("equirect 512x256", Equirectangular(512, 256)),
        ("fisheye150 640x480", fisheye150(640, 480)),
    ):
        errors = {m: [] for m in methods}
        for k, (cur, home) in enumerate(poses):
            noise = np.random.default_rng([args.seed, k])
            img_c = render(world, cur, cam, noise_std=2.0, exposure=0.9, rng=noise)
            img_h = render(world, home, cam, noise_std=2.0, rng=noise)
            vc, vh = view_of(img_c, cam, config), view_of(img_h, cam, config)
            truth = rotation_from_rpy(0.0, 0.0, cur[3]).T @ np.subtract(home[:3], cur[:3])
            truth /= np.linalg.norm(truth)
            for m in methods:
                vector, _, _ = direction_of(
                    vc, vh, m, np.random.default_rng([args.seed, k, 1]), config
                )
                errors[m].append(NO_ANSWER_DEG if vector is None else angle_deg(vector, truth))
        base = float(np.mean(errors.get("bisector", errors[methods[0]])))
        for m in methods:
            e = np.array(errors[m])
            answered = int(np.sum([x != NO_ANSWER_DEG for x in errors[m]]))
            rows.append(
                f"| {name} | `{m}` | {answered}/{len(e)} | {e.mean():.1f} | {np.median(e):.1f} | "
                f"{100 * np.mean(e < 45):.0f}% | {e.mean() / base:.2f} |"
            )
    return "\n".join(
        [
            "## Homing direction from two rendered views (`room`)",
            "",
            f"{args.rendered} pairs in the `room` world, 1-3 m apart, a random heading at the "
            "current view and the home heading within 45 deg of it (so that a fisheye's two "
            "views overlap), camera at "
            "1 m, the current view with exposure 0.9 and both with pixel noise of 2 grey levels; "
            "error: the angle to the true direction in the current body frame (no answer = "
            f"{NO_ANSWER_DEG:g} deg). Same methods and settings as the real pairs above.",
            "",
            *rows,
            "",
            "With a panorama the bisector law points home within 45 deg in most pairs, as the "
            "paper's argument predicts, but the essential-matrix direction is more accurate "
            "still when the views match; the law's vector is a control law rather than a fit "
            "of the direction, and it shrinks to zero at home, where the essential-matrix "
            "direction is undefined. In the route follower both reached every goal and the "
            "essential-matrix direction kept closer to the taught path (`bench_follow`), so "
            "`topo_nav.vision.direction.best_method_for` picks `epipolar` for panoramas. With the "
            "150-degree fisheye the features lie ahead again and `five-point` / "
            "`epipolar-refined` win, as on the real images.",
        ]
    )


if __name__ == "__main__":
    raise SystemExit(main())
