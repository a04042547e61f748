"""Homing direction from two views: features, motion models and when not to answer.

Real pairs: every ordered pair (i, j) of frames of a TUM RGB-D sequence whose camera
centres lie less than ``--max-distance`` apart; the error is the angle to the true
direction ``R_i^T (C_j - C_i)`` in camera i's optical frame. Rendered pairs: the
``apartment`` world seen by a level equirectangular panorama and a 150-degree fisheye
on a ground robot, 1-3 m apart. A pair without an answer counts as 90 degrees in the
average angular error (AAE). Each row is one feature setting (detector, count, tiles)
with one solver; ``coverage`` is the share of pairs answered after the confidence
gate, and ratios are against the first row of the block, measured in the same run.

    .venv/bin/python tools/bench_real_pairs.py            # writes BENCHMARKS.md
    .venv/bin/python tools/bench_real_pairs.py --rendered 0 --no-write
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: before numpy loads its BLAS

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from topo_nav.core.epipolar import reject_outliers, relative_pose  # noqa: E402
from topo_nav.core.planar import estimate_planar  # noqa: E402
from topo_nav.core.relative_pose import refined_pose  # noqa: E402
from topo_nav.io.tum import DEFAULT_MAX_GAP_S, load_tum, true_direction  # noqa: E402
from topo_nav.vision.camera import BODY_FROM_OPTICAL, Camera, Equirectangular  # noqa: E402
from topo_nav.vision.direction import five_point_pose  # noqa: E402
from topo_nav.vision.features import (  # noqa: E402
    FeatureConfig,
    Features,
    match_features,
)
from topo_nav.vision.matching import VisionConfig, snapshot_from_image  # noqa: E402
from topo_nav.vision.tiles import FISHEYE_FAN, TileConfig, tiled_features  # noqa: E402

cv2.setNumThreads(1)
DEFAULT_DATA = next(
    (
        p / "shared" / "data" / "tum-fr3-long-office"
        for p in REPO.parents
        if (p / "shared").is_dir()
    ),
    REPO.parent / "shared" / "data" / "tum-fr3-long-office",
)  # a worktree may sit deeper than the main checkout
NO_ANSWER_DEG = 90.0
MIN_INLIERS = 15  # confidence gate: fewer verified matches is no answer
MAX_STD_DEG = 5.0  # confidence gate of the planar solver: direction standard deviation
VIRTUAL_FOCAL = 550.0  # px: PoseLib's pinhole stand-in for bearings ahead of the camera


# ---------------------------------------------------------------------------- features


@dataclass(frozen=True)
class FeatureSpec:
    """``detector[:count[/mp]]`` with an optional ``tiles-`` prefix, e.g. ``tiles-orb:6000/mp``.

    ``rootsift`` is SIFT with L1-normalised square-rooted descriptors (Hellinger
    distance under L2 matching). A count with ``/mp`` is per megapixel of the source.
    """

    text: str

    def parse(self) -> tuple[str, bool, float, bool]:
        s = self.text
        tiles = s.startswith("tiles-")
        s = s.removeprefix("tiles-")
        det, _, count = s.partition(":")
        per_mp = count.endswith("/mp")
        n = float(count.removesuffix("/mp") or 1000)
        if det not in ("orb", "sift", "rootsift"):
            raise SystemExit(f"unknown detector in feature spec {self.text!r}")
        return det, tiles, n, per_mp

    def count(self, camera: Camera) -> int:
        _, _, n, per_mp = self.parse()
        return max(50, round(n * camera.width * camera.height / 1e6)) if per_mp else int(n)

    def config(self, camera: Camera) -> FeatureConfig:
        det = self.parse()[0]
        return FeatureConfig(
            detector="orb" if det == "orb" else "sift", max_features=self.count(camera)
        )

    def extract(
        self, image: NDArray[np.uint8], camera: Camera, tiles: TileConfig | None = None
    ) -> tuple[Features, NDArray[np.float64]]:
        det, tiled, _, _ = self.parse()
        cfg = self.config(camera)
        if tiled:
            if tiles is None:
                tiles = TileConfig() if isinstance(camera, Equirectangular) else FISHEYE_FAN
            f, b = tiled_features(image, camera, cfg, tiles)
        else:
            snap = snapshot_from_image(image, camera, VisionConfig(features=cfg), None)
            f, b = Features(snap.keypoints_px, snap.descriptors, cfg.detector), snap.bearings
        if det == "rootsift" and len(f):
            d = f.descriptors / np.maximum(np.abs(f.descriptors).sum(1, keepdims=True), 1e-12)
            f = Features(f.keypoints_px, np.sqrt(d).astype(np.float32), "sift")
        return f, b


# ----------------------------------------------------------------------------- solvers


@dataclass
class Answer:
    """A solver's home direction (body frame, unit) or None, and its confidence figures."""

    t: NDArray[np.float64] | None
    inliers: int = 0
    ratio: float = 0.0
    std_deg: float = float("nan")


def _front(c: NDArray[np.float64], h: NDArray[np.float64], cos_min: float = 0.17):
    keep = (c[:, 0] > cos_min) & (h[:, 0] > cos_min)
    return keep


def solve_five_point(c, h, rng) -> Answer:
    """OpenCV five-point RANSAC on the bearings ahead, refined (``vision.direction``)."""
    try:
        _, t, m = five_point_pose(c, h, rng)
    except ValueError:
        return Answer(None)
    return Answer(t, int(m.sum()), float(m.mean()))


def solve_poselib(c, h, rng) -> Answer:
    """PoseLib's LO-RANSAC five-point with bundle refinement on the bearings ahead."""
    import poselib

    keep = _front(c, h)
    if keep.sum() < 6:
        return Answer(None)
    co, ho = c[keep] @ BODY_FROM_OPTICAL, h[keep] @ BODY_FROM_OPTICAL  # optical frame
    cam = poselib.Camera("SIMPLE_PINHOLE", [VIRTUAL_FOCAL, 0.0, 0.0], 2000, 2000)
    xc = VIRTUAL_FOCAL * co[:, :2] / co[:, 2:]
    xh = VIRTUAL_FOCAL * ho[:, :2] / ho[:, 2:]
    opt = {
        "max_epipolar_error": 1.0,
        "min_iterations": 50,  # PoseLib's default of 1000 costs 50 ms for nothing here
        "seed": int(rng.integers(0, 2**31 - 1)),
    }
    pose, info = poselib.estimate_relative_pose(xh, xc, cam, cam, opt, {})
    # PoseLib: x_2 = R x_1 + t with x_1 = home, x_2 = current: our convention exactly
    t = np.asarray(pose.t, dtype=np.float64)
    n = float(np.linalg.norm(t))
    m = np.asarray(info.get("inliers", []), dtype=bool)
    if n == 0 or m.sum() < 6:
        return Answer(None)
    return Answer(BODY_FROM_OPTICAL @ (t / n), int(m.sum()), float(m.sum() / len(c)))


def solve_general(c, h, rng, refine: bool = False) -> Answer:
    """The project's eight-point RANSAC on bearings (``core.epipolar``), optionally refined."""
    m = reject_outliers(c, h, rng, threshold_deg=1.0)
    if m.sum() < 8:
        return Answer(None, int(m.sum()))
    t = refined_pose(c[m], h[m])[1] if refine else relative_pose(c, h, m)[1]
    return Answer(t, int(m.sum()), float(m.mean()))


def solve_planar3(c, h, rng) -> Answer:
    """The project's linear three-point planar RANSAC (``core.epipolar``)."""
    m = reject_outliers(c, h, rng, threshold_deg=1.0, planar=True)
    if m.sum() < 3:
        return Answer(None, int(m.sum()))
    return Answer(relative_pose(c, h, m, planar=True)[1], int(m.sum()), float(m.mean()))


def solve_planar2(c, h, rng) -> Answer:
    """The upright 2-point LO-MSAC of ``core.planar``."""
    e = estimate_planar(c, h, rng, threshold_deg=1.0)
    if e is None:
        return Answer(None)
    return Answer(e.t, e.inlier_count, e.inlier_ratio, e.direction_std_deg)


SOLVERS: dict[str, Callable[..., Answer]] = {
    "five-point": solve_five_point,
    "poselib-5pt": solve_poselib,
    "general-8pt": solve_general,
    "general-refined": lambda c, h, rng: solve_general(c, h, rng, refine=True),
    "planar-3pt": solve_planar3,
    "planar-2pt": solve_planar2,
}


def gated(a: Answer) -> bool:
    """The confidence gate: enough inliers and, where known, a well-conditioned direction."""
    if a.t is None or a.inliers < MIN_INLIERS:
        return False
    return not (np.isfinite(a.std_deg) and a.std_deg > MAX_STD_DEG)


# ------------------------------------------------------------------------------ scoring


def angle_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Angle between two unit vectors, degrees."""
    return float(np.degrees(np.arccos(np.clip(float(a @ b), -1.0, 1.0))))


@dataclass
class Tally:
    """Errors (gate ignored and gate applied), times and inliers of one row."""

    raw: list[float]
    gated: list[float]
    times: list[float]
    inliers: list[int]
    matches: list[int]

    @classmethod
    def new(cls) -> Tally:
        return cls([], [], [], [], [])

    def add(self, err: float | None, ok: bool, seconds: float, a: Answer, matches: int) -> None:
        self.raw.append(NO_ANSWER_DEG if err is None else err)
        self.gated.append(err if (ok and err is not None) else NO_ANSWER_DEG)
        self.times.append(seconds)
        self.inliers.append(a.inliers)
        self.matches.append(matches)


def table(rows: list[tuple[str, str, Tally]]) -> list[str]:
    out = [
        "| features | solver | AAE (deg) | median | < 30 deg | coverage | AAE gated | "
        "median gated | AAE answered | AAE / first | matches | inliers | match+solve (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    base = float(np.mean(rows[0][2].raw))
    for feat, solver, t in rows:
        raw, g = np.array(t.raw), np.array(t.gated)
        answered = g < NO_ANSWER_DEG
        aae_ans = f"{g[answered].mean():.1f}" if answered.any() else "-"
        out.append(
            f"| `{feat}` | `{solver}` | {raw.mean():.1f} | {np.median(raw):.1f} | "
            f"{100 * np.mean(raw < 30):.0f}% | {100 * answered.mean():.0f}% | {g.mean():.1f} | "
            f"{np.median(g):.1f} | {aae_ans} | {raw.mean() / base:.2f} | "
            f"{np.median(t.matches):.0f} | {np.median(t.inliers):.0f} | "
            f"{1000 * np.median(t.times):.1f} |"
        )
    return out


def run_pairs(
    views: dict[str, list[tuple[Features, NDArray[np.float64]]]],
    combos: list[tuple[str, str]],
    pairs: list[tuple[int, int]],
    truth: Callable[[int, int], NDArray[np.float64]],
    to_truth_frame: NDArray[np.float64],
    seed: int,
) -> list[tuple[str, str, Tally]]:
    """Match and solve every pair for every (features, solver) combination."""
    rows = []
    for feat, solver in combos:
        tally = Tally.new()
        cfg = FeatureConfig(detector=views[feat][0][0].detector)
        for i, j in pairs:
            (fi, bi), (fj, bj) = views[feat][i], views[feat][j]
            rng = np.random.default_rng([seed, i, j])
            s = time.perf_counter()
            m = match_features(fi, fj, cfg)
            a = SOLVERS[solver](bi[m[:, 0]], bj[m[:, 1]], rng) if len(m) >= 8 else Answer(None)
            dt = time.perf_counter() - s
            err = None if a.t is None else angle_deg(a.t @ to_truth_frame, truth(i, j))
            tally.add(err, gated(a), dt, a, len(m))
        rows.append((feat, solver, tally))
    return rows


# --------------------------------------------------------------------------------- sets


TUM_COMBOS = [
    ("orb:1000", "five-point"),
    ("orb:1000", "poselib-5pt"),
    ("orb:6500/mp", "five-point"),
    ("sift:1000", "five-point"),
    ("sift:2000", "five-point"),
    ("sift:6500/mp", "five-point"),
    ("sift:13000/mp", "five-point"),
    ("rootsift:6500/mp", "five-point"),
    ("rootsift:6500/mp", "poselib-5pt"),
    ("rootsift:6500/mp", "general-8pt"),
    ("rootsift:6500/mp", "general-refined"),
    ("rootsift:6500/mp", "planar-3pt"),
    ("rootsift:6500/mp", "planar-2pt"),
]

PANO_COMBOS = [
    ("orb:1000", "general-8pt"),
    ("orb:1000", "planar-3pt"),
    ("orb:1000", "planar-2pt"),
    ("orb:4000", "planar-2pt"),
    ("tiles-orb:4000", "planar-3pt"),
    ("tiles-orb:4000", "planar-2pt"),
    ("tiles-orb:4000", "general-8pt"),
    ("tiles-orb:4000", "five-point"),
    ("tiles-orb:4000", "poselib-5pt"),
    ("tiles-orb:2000", "planar-2pt"),
    ("tiles-sift:4000", "planar-2pt"),
    ("tiles-rootsift:4000", "planar-2pt"),
    ("tiles-rootsift:2000", "planar-2pt"),
]

FISHEYE_COMBOS = [
    ("orb:1000", "five-point"),
    ("orb:1000", "planar-2pt"),
    ("rootsift:6500/mp", "five-point"),
    ("rootsift:6500/mp", "poselib-5pt"),
    ("rootsift:6500/mp", "planar-2pt"),
    ("tiles-orb:2000", "planar-2pt"),
    ("tiles-rootsift:2000", "planar-2pt"),
]


def tum_section(args: argparse.Namespace) -> str:
    seq = load_tum(args.data, max_gap=args.max_gap)
    frames = seq.frames[:: args.stride]
    cam = seq.camera
    images = []
    for f in frames:
        img = cv2.imread(str(f.image_path), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"cannot read {f.image_path}")
        images.append(img)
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
    views, extract_ms = {}, {}
    for feat, _ in TUM_COMBOS:
        if feat not in views:
            spec = FeatureSpec(feat)
            s = time.perf_counter()
            views[feat] = [spec.extract(img, cam) for img in images]
            extract_ms[feat] = 1000 * (time.perf_counter() - s) / len(images)
    rows = run_pairs(
        views,
        TUM_COMBOS,
        pairs,
        lambda i, j: true_direction(frames[i], frames[j]),
        cam.body_from_camera,
        args.seed,
    )
    near = np.array([dist[i, j] for i, j in pairs])
    extraction = ", ".join(f"`{k}` {v:.0f} ms" for k, v in extract_ms.items())
    return "\n".join(
        [
            "## Homing direction from two real photographs (TUM RGB-D)",
            "",
            f"Sequence `{seq.root.name}` ({len(frames)} frames of {cam.width} x {cam.height}, "
            f"pinhole, hand-held). Every ordered pair closer than {args.max_distance:g} m: "
            f"{len(pairs)} pairs, baselines {near.min():.2f}-{near.max():.2f} m (median "
            f"{np.median(near):.2f} m). Error: the angle between the estimated direction and "
            "`R_i^T (C_j - C_i)` in camera i's optical frame; no answer = "
            f"{NO_ANSWER_DEG:g} deg. Gate: at least {MIN_INLIERS} inliers and, for "
            f"`planar-2pt`, a direction standard deviation under {MAX_STD_DEG:g} deg; "
            "`coverage` is the share answered after it. Feature counts `N/mp` are per "
            "megapixel (0.31 MP here); extraction per frame: "
            f"{extraction}. One core.",
            "",
            *table(rows),
            "",
            "Solvers: `five-point` is OpenCV's five-point RANSAC plus the project's robust "
            "refinement (`vision.direction.five_point_pose`); `poselib-5pt` is PoseLib's "
            "LO-RANSAC five-point with its bundle refinement (a pinhole of focal "
            f"{VIRTUAL_FOCAL:g} px stands in for the bearings ahead; threshold 1 px); "
            "`general-8pt` / `general-refined` are the project's eight-point RANSAC on bearings "
            "and that pose refined (`core.epipolar`, `vision.direction.refined_pose`); "
            "`planar-3pt` the project's linear planar RANSAC, `planar-2pt` the upright "
            "2-point LO-MSAC (`core.planar`). A hand-held camera is not a ground robot: the "
            "planar models are here to show what they cost when the motion leaves the plane.",
            "",
            'Source: Sturm et al., "A Benchmark for the Evaluation of RGB-D SLAM Systems", '
            "IROS 2012 (CC BY 4.0).",
        ]
    )


def rendered_pairs(n: int, seed: int, max_turn_deg: float | None = None):
    """``n`` (current, home) ground-robot pose pairs in the apartment, 1-3 m apart.

    With ``max_turn_deg`` the home heading is redrawn within that angle of the current
    one, so that two forward views overlap.
    """
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.vision_homing import VisionTrialConfig, camera_pose, sample_start_home

    world = make_world("apartment")
    config = VisionTrialConfig(dim=2)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        start, home = sample_start_home(world, config, rng)
        cur, hom = camera_pose(start, config), list(camera_pose(home, config))
        if max_turn_deg is not None:
            hom[3] = cur[3] + np.deg2rad(rng.uniform(-max_turn_deg, max_turn_deg))
        out.append((cur, tuple(hom)))
    return world, out


def render_views(world, poses, cam, seed):
    """Rendered (current, home) images: current at exposure 0.9, both with 2 grey levels noise."""
    from topo_nav.sim.render import render

    images = []
    for k, (cur, home) in enumerate(poses):
        noise = np.random.default_rng([seed, k])
        images.append(render(world, cur, cam, noise_std=2.0, exposure=0.9, rng=noise))
        images.append(render(world, home, cam, noise_std=2.0, rng=noise))
    return images


def rendered_section(args: argparse.Namespace) -> str:
    from topo_nav.core.rotations import rotation_from_rpy
    from topo_nav.vision.camera import fisheye150

    pairs = [(2 * k, 2 * k + 1) for k in range(args.rendered)]
    blocks = []
    for name, cam, combos, turn in (
        ("equirectangular 1024 x 512", Equirectangular(1024, 512), PANO_COMBOS, None),
        ("fisheye150 640 x 480", fisheye150(640, 480), FISHEYE_COMBOS, 45.0),
    ):
        world, poses = rendered_pairs(args.rendered, args.seed, turn)

        def truth(i: int, j: int, poses=poses) -> NDArray[np.float64]:
            cur, home = poses[i // 2]
            v = rotation_from_rpy(0.0, 0.0, cur[3]).T @ np.subtract(home[:3], cur[:3])
            return v / np.linalg.norm(v)

        images = render_views(world, poses, cam, args.seed)
        views = {}
        for feat, _ in combos:
            if feat not in views:
                views[feat] = [FeatureSpec(feat).extract(img, cam) for img in images]
        rows = run_pairs(views, combos, pairs, truth, np.eye(3), args.seed)
        blocks += [f"### {name}", "", *table(rows), ""]
    return "\n".join(
        [
            "## Homing direction from two rendered views (`apartment`, ground robot)",
            "",
            f"{args.rendered} pose pairs of a level camera at a fixed height, 1-3 m apart in "
            "one room, headings 30-180 deg apart (`sim.vision_homing.sample_start_home`) for "
            "the panorama and within 45 deg of each other for the fisheye, so that its views "
            "overlap; "
            "the current view with exposure 0.9, both with pixel noise of 2 grey levels; "
            "error against the true direction in the current body frame. Same columns and "
            "gate as the real pairs. `tiles-` features are detected on perspective tiles "
            "(`vision.tiles`: four 120-degree faces around a panorama, three 80-degree faces "
            "50 deg apart across the fisheye), the count shared among them.",
            "",
            *blocks,
        ]
    )


# -------------------------------------------------------------------------------- speed


def speed_section(args: argparse.Namespace) -> str:
    """One homing cycle per stage: resample, detect, match, solve (home features cached)."""
    from topo_nav.vision.tiles import make_tiles, resample_tiles

    seq = load_tum(args.data, max_gap=args.max_gap)
    tum_imgs = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames[:2]]
    world, poses = rendered_pairs(1, args.seed + 7)
    cases = []
    for size in ((2048, 1024), (1024, 512)):
        cam = Equirectangular(*size)
        imgs = render_views(world, poses, cam, args.seed)
        for feat, solver in (
            ("orb:1000", "planar-2pt"),
            ("tiles-orb:4000", "planar-2pt"),
            ("tiles-orb:2000", "planar-2pt"),
            ("tiles-rootsift:2000", "planar-2pt"),
        ):
            cases.append((f"equirect {size[0]} x {size[1]}", cam, imgs, feat, solver))
    for feat, solver in (
        ("orb:1000", "five-point"),
        ("rootsift:6500/mp", "five-point"),
        ("rootsift:6500/mp", "poselib-5pt"),
    ):
        cases.append(("pinhole 640 x 480", seq.camera, tum_imgs, feat, solver))
    rows = [
        "| camera | features | solver | resample | detect | match | solve | cycle (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, cam, imgs, feat, solver in cases:
        spec = FeatureSpec(feat)
        fh, bh = spec.extract(imgs[1], cam)
        cfg = FeatureConfig(detector=fh.detector)
        t = {"resample": [], "detect": [], "match": [], "solve": []}
        for r in range(args.repeat):
            s0 = time.perf_counter()
            if spec.parse()[1]:
                tiles = TileConfig() if isinstance(cam, Equirectangular) else FISHEYE_FAN
                resample_tiles(imgs[0], make_tiles(cam, tiles))
            s1 = time.perf_counter()
            fc, bc = spec.extract(imgs[0], cam)  # includes its own resampling
            s2 = time.perf_counter()
            m = match_features(fc, fh, cfg)
            s3 = time.perf_counter()
            SOLVERS[solver](bc[m[:, 0]], bh[m[:, 1]], np.random.default_rng(r))
            s4 = time.perf_counter()
            t["resample"].append(s1 - s0)
            t["detect"].append((s2 - s1) - (s1 - s0))
            t["match"].append(s3 - s2)
            t["solve"].append(s4 - s3)
        med = {k: 1000 * float(np.median(v)) for k, v in t.items()}
        rows.append(
            f"| {name} | `{feat}` | `{solver}` | {med['resample']:.1f} | {med['detect']:.1f} | "
            f"{med['match']:.1f} | {med['solve']:.1f} | {sum(med.values()):.1f} |"
        )
    return "\n".join(
        [
            "## Cycle time per stage (one core)",
            "",
            "One homing cycle with the home view's features cached: resample the current image "
            "into tiles (tiled features only), detect and describe, match (the project's "
            "brute-force ratio + mutual matcher), solve. Medians of "
            f"{args.repeat} repeats, milliseconds, `OMP_NUM_THREADS=1`, `cv2.setNumThreads(1)`.",
            "",
            *rows,
            "",
            minimal_solver_timing(),
        ]
    )


def minimal_solver_timing(n: int = 2000) -> str:
    """The 2-point planar minimal solver: ``core.planar`` (vectorised) against PoseLib's."""
    import poselib

    from topo_nav.core.planar import planar_pose, solve_two_point

    rng = np.random.default_rng(0)
    R, t = planar_pose(0.4, 1.1)
    P = rng.normal(size=(2 * n, 3)) * [3.0, 3.0, 1.0]
    h = P / np.linalg.norm(P, axis=1, keepdims=True)
    c = P @ R.T + t
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    s = time.perf_counter()
    solve_two_point(c.reshape(n, 2, 3), h.reshape(n, 2, 3))
    ours = (time.perf_counter() - s) / n
    co, ho = c @ BODY_FROM_OPTICAL, h @ BODY_FROM_OPTICAL  # PoseLib's upright axis is y
    s = time.perf_counter()
    for k in range(n):
        poselib.relpose_upright_planar_2pt(ho[2 * k : 2 * k + 2], co[2 * k : 2 * k + 2])
    theirs = (time.perf_counter() - s) / n
    return (
        f"Minimal 2-point planar solver, per sample: `core.planar.solve_two_point` "
        f"{1e6 * ours:.1f} us (a batch of {n}), PoseLib's `relpose_upright_planar_2pt` "
        f"{1e6 * theirs:.1f} us (one Python call per sample); ratio {theirs / ours:.1f}."
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--max-distance", type=float, default=1.0, help="pair distance limit, m")
    ap.add_argument("--max-gap", type=float, default=DEFAULT_MAX_GAP_S, help="frame-pose gap, s")
    ap.add_argument("--stride", type=int, default=1, help="use every n-th frame (full sequences)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rendered", type=int, default=30, help="rendered pairs per camera (0: none)")
    ap.add_argument("--repeat", type=int, default=7, help="repeats of the speed section (0: none)")
    ap.add_argument("--no-real", action="store_true", help="skip the real pairs (iterating)")
    ap.add_argument("--no-write", action="store_true", help="print only, leave BENCHMARKS.md")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    sections = {}
    if not args.no_real:
        sections["real-pairs"] = tum_section(args)
        print(sections["real-pairs"], flush=True)
    if args.rendered > 0:
        sections["rendered-pairs"] = rendered_section(args)
        print(sections["rendered-pairs"], flush=True)
    if args.repeat > 0:
        sections["cycle-stages"] = speed_section(args)
        print(sections["cycle-stages"], flush=True)
    print(f"whole run {time.perf_counter() - t0:.0f} s")
    if not args.no_write:
        from benchmd import write_section

        for name, body in sections.items():
            write_section(name, body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
