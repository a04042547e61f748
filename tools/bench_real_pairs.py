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

from tools.kit import SHARED_DATA, Benchmark  # noqa: E402
from topo_nav.core.epipolar import reject_outliers, relative_pose  # noqa: E402
from topo_nav.core.planar import estimate_planar  # noqa: E402
from topo_nav.core.refinement import front_pose, refine_pose, refined_pose  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.io.tum import DEFAULT_MAX_GAP_S, load_tum, true_direction  # noqa: E402
from topo_nav.vision.camera import BODY_FROM_OPTICAL, Camera, Equirectangular  # noqa: E402
from topo_nav.vision.direction import (  # noqa: E402
    Confidence,
    NoDirection,
    best_method_for,
    estimate_home_direction,
    gate_for,
)
from topo_nav.vision.features import FeatureConfig, Features, match_features  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    ViewMatch,
    VisionConfig,
    snapshot_from_image,
    vision_config_for,
)
from topo_nav.vision.tiles import FISHEYE_FAN, TileConfig  # noqa: E402

cv2.setNumThreads(1)
DEFAULT_DATA = SHARED_DATA / "tum-fr3-long-office"
NO_ANSWER_DEG = 90.0


# ---------------------------------------------------------------------------- features


@dataclass(frozen=True)
class FeatureSpec:
    """``detector[:count[/mp]][@scale]`` with an optional ``tiles-`` prefix, e.g.
    ``tiles-orb:6000/mp`` or ``rootsift:2000@0.75``, or ``default``: the camera's
    :func:`~topo_nav.vision.matching.vision_config_for`.

    A count with ``/mp`` is per megapixel of the source; ``@scale`` is
    ``FeatureConfig.detect_scale``.
    """

    text: str

    @property
    def scale(self) -> float:
        return float(self.text.partition("@")[2] or 1.0)

    def parse(self) -> tuple[str, bool, float, bool]:
        s = self.text.partition("@")[0]
        tiles = s.startswith("tiles-")
        s = s.removeprefix("tiles-")
        det, _, count = s.partition(":")
        per_mp = count.endswith("/mp")
        n = float(count.removesuffix("/mp") or 1000)
        if det not in ("orb", "sift", "rootsift", "xfeat", "default"):
            raise SystemExit(f"unknown detector in feature spec {self.text!r}")
        return det, tiles, n, per_mp

    def count(self, camera: Camera) -> int:
        _, _, n, per_mp = self.parse()
        return max(50, round(n * camera.width * camera.height / 1e6)) if per_mp else int(n)

    def vision(self, camera: Camera) -> VisionConfig:
        det, tiled, _, _ = self.parse()
        if det == "default":
            return vision_config_for(camera)
        tiles = None
        if tiled:
            tiles = TileConfig() if isinstance(camera, Equirectangular) else FISHEYE_FAN
        features = FeatureConfig(
            detector=det,  # type: ignore[arg-type]
            max_features=self.count(camera),
            detect_scale=self.scale,
        )
        return VisionConfig(features=features, tiles=tiles)

    def extract(
        self, image: NDArray[np.uint8], camera: Camera
    ) -> tuple[Features, NDArray[np.float64]]:
        cfg = self.vision(camera)
        snap = snapshot_from_image(image, camera, cfg, None)
        return Features(snap.keypoints_px, snap.descriptors, cfg.features.detector), snap.bearings


# ----------------------------------------------------------------------------- solvers


@dataclass
class Answer:
    """A solver's home direction (body frame, unit) or None, and its confidence figures."""

    t: NDArray[np.float64] | None
    inliers: int = 0
    ratio: float = 0.0
    std_deg: float = float("nan")


def solve_opencv(c, h, rng) -> Answer:
    """OpenCV's five-point RANSAC on the bearings ahead with the project's refinement: the
    library's five-point before PoseLib, kept here as the baseline."""
    keep = (c[:, 0] > 0.17) & (h[:, 0] > 0.17)
    if keep.sum() < 6:
        return Answer(None)
    co, ho = c[keep] @ BODY_FROM_OPTICAL, h[keep] @ BODY_FROM_OPTICAL
    a = np.ascontiguousarray(co[:, :2] / co[:, 2:])
    b = np.ascontiguousarray(ho[:, :2] / ho[:, 2:])
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    try:
        E, m = cv2.findEssentialMat(
            a, b, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=np.tan(np.deg2rad(0.1))
        )
        if E is None or E.shape[0] < 3 or m is None or int(m.sum()) < 6:
            return Answer(None)
        _, Rc, tc, _ = cv2.recoverPose(E[:3], a, b, np.eye(3), mask=m.copy())
    except cv2.error:
        return Answer(None)
    inl = m.ravel() > 0
    R, t, _ = refine_pose(Rc.T, -(Rc.T @ tc).ravel(), co[inl], ho[inl])
    R, t = front_pose(R, t, co[inl], ho[inl])
    return Answer(BODY_FROM_OPTICAL @ t, int(inl.sum()), float(inl.sum() / len(c)))


def bearing_match(c: NDArray[np.float64], h: NDArray[np.float64]) -> ViewMatch:
    """A match of bearing rows ``c[i]`` and ``h[i]`` ``(N, 3)``, every row verified: what
    an estimator sees of matches made outside the library's own matching."""
    n = len(c)
    snap = (Snapshot(np.zeros((n, 2)), b, np.zeros((n, 32), np.uint8)) for b in (c, h))
    ids = np.arange(n)
    return ViewMatch(*snap, np.stack([ids, ids], axis=1), np.ones(n, bool))


def solve_library(method: str) -> Callable[..., Answer]:
    """The library's estimator ``method`` on every match, ungated (the gate is applied after)."""

    def solve(c, h, rng) -> Answer:
        try:
            d = estimate_home_direction(bearing_match(c, h), method, rng, gate=None)
        except NoDirection:
            return Answer(None)
        k = d.confidence
        return Answer(d.vector, k.inliers, k.inlier_ratio, k.spread_deg)

    return solve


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
    "opencv-5pt": solve_opencv,
    "five-point": solve_library("five-point"),
    "general-8pt": solve_general,
    "general-refined": lambda c, h, rng: solve_general(c, h, rng, refine=True),
    "planar-3pt": solve_planar3,
    "planar-2pt": solve_library("planar-2pt"),
    "planar-2pt-refined": solve_library("planar-2pt-refined"),
}


def gated(a: Answer, camera: Camera) -> bool:
    """The camera's confidence gate (:func:`topo_nav.vision.direction.gate_for`)."""
    if a.t is None:
        return False
    return gate_for(camera).refusal(Confidence(a.inliers, a.ratio, a.std_deg)) is None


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
    camera: Camera,
    configs: dict[str, FeatureConfig] | None = None,
) -> list[tuple[str, str, Tally]]:
    """Match and solve every pair for every (features, solver) combination.

    The solver ``default`` is the camera's :func:`~topo_nav.vision.direction.best_method_for`;
    a feature name in ``configs`` is matched with that configuration instead of its spec's
    (views made elsewhere, such as by another library's detector).
    """
    rows = []
    for feat, solver in combos:
        tally = Tally.new()
        cfg = (
            configs[feat]
            if configs and feat in configs
            else FeatureSpec(feat).vision(camera).features
        )
        solve = SOLVERS[best_method_for(camera) if solver == "default" else solver]
        for i, j in pairs:
            (fi, bi), (fj, bj) = views[feat][i], views[feat][j]
            rng = np.random.default_rng([seed, i, j])
            s = time.perf_counter()
            m = match_features(fi, fj, cfg)
            a = solve(bi[m[:, 0]], bj[m[:, 1]], rng) if len(m) >= 8 else Answer(None)
            dt = time.perf_counter() - s
            err = None if a.t is None else angle_deg(a.t @ to_truth_frame, truth(i, j))
            tally.add(err, gated(a, camera), dt, a, len(m))
        rows.append((feat, solver, tally))
    return rows


def gate_sweep(tally: Tally, answers: list[Answer]) -> list[str]:
    """Coverage and errors of the answered pairs under a few gates (the gate's choice)."""
    out = [
        "| min inliers | max spread (deg) | coverage | AAE answered | median answered | "
        "worst answered | AAE (no answer = 90) |",
        "|---|---|---|---|---|---|---|",
    ]
    raw = np.array(tally.raw)
    for n_min, spread in ((0, np.inf), (10, np.inf), (15, np.inf), (15, 5.0), (15, 2.0),
                          (30, 5.0), (15, 1.0)):  # fmt: skip
        ok = np.array(
            [
                a.t is not None
                and a.inliers >= n_min
                and not (a.std_deg > spread or a.std_deg == np.inf)
                for a in answers
            ]
        )
        g = np.where(ok, raw, NO_ANSWER_DEG)
        ans = raw[ok]
        out.append(
            f"| {n_min} | {spread:g} | {100 * ok.mean():.0f}% | "
            f"{ans.mean() if len(ans) else float('nan'):.2f} | "
            f"{np.median(ans) if len(ans) else float('nan'):.2f} | "
            f"{ans.max() if len(ans) else float('nan'):.1f} | {g.mean():.2f} |"
        )
    return out


# --------------------------------------------------------------------------------- sets


TUM_COMBOS = [
    ("orb:1000", "opencv-5pt"),  # the defaults before this benchmark: the baseline
    ("orb:1000", "five-point"),
    ("orb:2000", "five-point"),
    ("sift:6500/mp", "opencv-5pt"),
    ("sift:6500/mp", "five-point"),
    ("rootsift:6500/mp", "opencv-5pt"),
    ("rootsift:6500/mp", "five-point"),
    ("rootsift:6500/mp@0.5", "five-point"),
    ("rootsift:6500/mp", "general-refined"),
    ("rootsift:6500/mp", "planar-2pt"),
    ("rootsift:6500/mp", "planar-2pt-refined"),  # the upright pose freed of the level
    ("xfeat:6500/mp", "five-point"),  # learned, mutual NN: the pinhole comparison of issue 19
    ("xfeat:6500/mp", "planar-2pt"),
    ("xfeat:6500/mp", "planar-2pt-refined"),
    # The panoramas' faster settings on real photographs (a 62-degree frame, about a
    # tile's worth): half and a quarter of the features at full size, half at half size.
    ("xfeat:3250/mp", "five-point"),
    ("xfeat:1625/mp", "five-point"),
    ("xfeat:3250/mp@0.5", "five-point"),
    # At half size (320 x 240, about a 1024 x 512 panorama's 320-px tile): every keypoint
    # XFeat finds, and the panorama default's density (5000 per megapixel detected).
    ("xfeat:6500/mp@0.5", "five-point"),
    ("xfeat:1250/mp@0.5", "five-point"),
    ("default", "default"),
]

PANO_COMBOS = [
    ("orb:1000", "general-8pt"),  # the defaults before: ORB 1000, essential matrix
    ("orb:1000", "planar-2pt"),
    ("orb:2000", "planar-2pt"),
    ("tiles-orb:2000", "planar-2pt"),
    ("tiles-orb:4000", "planar-2pt"),
    ("rootsift:2000", "planar-2pt"),
    ("tiles-rootsift:2000", "planar-2pt"),
    ("tiles-rootsift:2000", "general-8pt"),
    ("default", "default"),
]

FISHEYE_COMBOS = [
    ("orb:1000", "opencv-5pt"),  # the defaults before
    ("orb:1000", "planar-2pt"),
    ("rootsift:6500/mp", "five-point"),
    ("rootsift:6500/mp", "planar-2pt"),
    ("tiles-orb:2000", "planar-2pt"),
    ("tiles-rootsift:2000", "planar-2pt"),
    ("tiles-xfeat:6144", "planar-2pt"),  # XFeat 2048 a tile: measured, not the default
    ("default", "default"),
]


def _extract_all(combos, images, cam) -> tuple[dict, dict]:
    views, extract_ms = {}, {}
    for feat, _ in combos:
        if feat not in views:
            spec = FeatureSpec(feat)
            s = time.process_time()
            views[feat] = [spec.extract(img, cam) for img in images]
            extract_ms[feat] = 1000 * (time.process_time() - s) / len(images)
    return views, extract_ms


def _answers(views, feat, solver, pairs, seed, camera) -> list[Answer]:
    cfg = FeatureSpec(feat).vision(camera).features
    solve = SOLVERS[best_method_for(camera) if solver == "default" else solver]
    out = []
    for i, j in pairs:
        (fi, bi), (fj, bj) = views[feat][i], views[feat][j]
        m = match_features(fi, fj, cfg)
        rng = np.random.default_rng([seed, i, j])
        out.append(solve(bi[m[:, 0]], bj[m[:, 1]], rng) if len(m) >= 8 else Answer(None))
    return out


def defaults_line(camera: Camera) -> str:
    cfg = vision_config_for(camera)
    g = gate_for(camera)
    tiles = "" if cfg.tiles is None else f" on {cfg.tiles.count} tiles of {cfg.tiles.fov_deg:g} deg"
    if cfg.features.detect_scale < 1.0:
        tiles += f", detected at {cfg.features.detect_scale:g} of the size"
    return (
        f"`default` = `vision_config_for`: {cfg.features.detector} {cfg.features.max_features}"
        f"{tiles}, `best_method_for`: `{best_method_for(camera)}`, gate `gate_for`: at least "
        f"{g.min_inliers} inliers, direction standard deviation at most {g.max_spread_deg:g} deg."
    )


def near_pairs(frames, max_distance: float = 1.0) -> tuple[list[tuple[int, int]], np.ndarray]:  # type: ignore[no-untyped-def]
    """Every ordered pair ``(i, j)``, ``i != j``, of ``frames`` (with ``position``) whose
    camera centres lie under ``max_distance`` apart, and the distances ``(n, n)``."""
    centres = np.array([f.position for f in frames])
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    n = len(frames)
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j and dist[i, j] < max_distance]
    return pairs, dist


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
    pairs, dist = near_pairs(frames, args.max_distance)
    if not pairs:
        raise SystemExit("no frame pairs closer than --max-distance")
    views, extract_ms = _extract_all(TUM_COMBOS, images, cam)

    def truth(i: int, j: int) -> NDArray[np.float64]:
        return true_direction(frames[i], frames[j])

    rows = run_pairs(views, TUM_COMBOS, pairs, truth, cam.body_from_camera, args.seed, cam)
    sweeps = []
    for feat, solver in (("default", "default"), ("orb:1000", "five-point")):
        tally = next(t for f, s, t in rows if (f, s) == (feat, solver))
        answers = _answers(views, feat, solver, pairs, args.seed, cam)
        sweeps += [f"`{feat}`, `{solver}`:", "", *gate_sweep(tally, answers), ""]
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
            f"{NO_ANSWER_DEG:g} deg. `coverage` is the share answered after the camera's "
            "confidence gate, `AAE gated` counts the refused as no answer. "
            f"{defaults_line(cam)} Feature counts `N/mp` are per megapixel (0.31 MP here); "
            "`@s` detects at s of the size. The `xfeat` rows at half and a quarter of "
            "6500/mp, and at half the count and half the size, are the panoramas' faster "
            "settings (`tools/bench_features.py`) on real photographs: a 62-degree frame is "
            "about one 90-degree tile's worth. At half size (320 x 240, about the 320 px a "
            "1024 x 512 panorama's tile gives the network), `xfeat:6500/mp@0.5` keeps every "
            "keypoint XFeat finds (as 2048 a tile did there) and `xfeat:1250/mp@0.5` the "
            "panorama default's density, 5000 per megapixel detected (`xfeat_per_tile`). "
            f"Extraction per frame (CPU time): {extraction}. One core.",
            "",
            *table(rows),
            "",
            "Solvers: `five-point` is the library's (`vision.five_point.five_point_pose`: "
            "PoseLib's LO-RANSAC five-point with its bundle refinement, on a virtual pinhole of "
            "550 px, threshold 0.1 deg); `opencv-5pt` is OpenCV's five-point RANSAC plus the "
            "project's robust refinement, the library's before; `general-refined` the "
            "project's eight-point RANSAC on bearings, refined (`core.refinement`); "
            "`planar-2pt` the upright 2-point LO-MSAC (`core.planar`), and "
            "`planar-2pt-refined` its pose refined with all five degrees of freedom "
            "where the matches say the camera is not quite level, then levelled by that "
            "pose and solved upright again (`core.unlevel.unlevel_refinement`; the "
            "panoramas' default, not the pinhole's). A "
            "hand-held camera is not a ground robot: the planar rows are here to show what "
            "the upright model costs when the motion leaves the plane, and how much of it "
            "the refinement wins back on real photographs.",
            "",
            "The gate: what each threshold keeps (spread = the direction's first-order "
            "standard deviation, `Confidence.spread_deg`) on the `default` row and on ORB, "
            "where there is something to refuse.",
            "",
            *sweeps,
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
    from topo_nav.sim.vision_homing import VisionTrialConfig, homing_robot, sample_start_home

    world = make_world("apartment")
    config = VisionTrialConfig(robot=homing_robot(2))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        start, home = sample_start_home(world, config, rng)
        cur, hom = start, list(home)  # (x, y, z, yaw): the render poses
        if max_turn_deg is not None:
            hom[3] = cur[3] + np.deg2rad(rng.uniform(-max_turn_deg, max_turn_deg))
        out.append((cur, tuple(hom)))
    return world, out


def tilted(poses: list, tilt_deg: float, seed: int) -> list:
    """``poses`` ``(x, y, z, yaw)`` pairs as render poses ``(x, y, z, yaw, pitch, roll)``,
    each camera's pitch and roll drawn uniformly in ``[-tilt_deg, tilt_deg]`` (seeded by
    ``seed`` and the pair's index)."""
    out = []
    for k, (cur, home) in enumerate(poses):
        a = np.radians(np.random.default_rng([seed, 1, k]).uniform(-tilt_deg, tilt_deg, 4))
        out.append(((*cur[:4], *a[:2]), (*home[:4], *a[2:])))
    return out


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
        views, extract_ms = _extract_all(combos, images, cam)
        rows = run_pairs(views, combos, pairs, truth, np.eye(3), args.seed, cam)
        default = next(t for f, s, t in rows if (f, s) == ("default", "default"))
        answers = _answers(views, "default", "default", pairs, args.seed, cam)
        extraction = ", ".join(f"`{k}` {v:.0f} ms" for k, v in extract_ms.items())
        blocks += [
            f"### {name}",
            "",
            f"{defaults_line(cam)} Extraction per image (CPU time): {extraction}.",
            "",
            *table(rows),
            "",
            "The gate on the `default` row:",
            "",
            *gate_sweep(default, answers),
            "",
        ]
    return "\n".join(
        [
            "## Homing direction from two rendered views (`apartment`, ground robot)",
            "",
            f"{args.rendered} pose pairs of a level camera at a fixed height, 1-3 m apart in "
            "one room, headings 30-180 deg apart (`sim.vision_homing.sample_start_home`) for "
            "the panorama and within 45 deg of each other for the fisheye, so that its views "
            "overlap; "
            "the current view with exposure 0.9, both with pixel noise of 2 grey levels; "
            "error against the true direction in the current body frame. Same columns as the "
            "real pairs, each camera's own gate. `tiles-` features are detected on perspective "
            "tiles "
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
    for size, combos in (
        ((1024, 512), PANO_SPEED),
        ((2048, 1024), [("tiles-orb:2000", "planar-2pt"), ("default", "default")]),
    ):
        cam = Equirectangular(*size)
        imgs = render_views(world, poses, cam, args.seed)
        for feat, solver in combos:
            cases.append((f"equirect {size[0]} x {size[1]}", cam, imgs, feat, solver))
    for feat, solver in PINHOLE_SPEED:
        cases.append(("pinhole 640 x 480", seq.camera, tum_imgs, feat, solver))
    rows = [
        "| camera | features | solver | resample | detect | match | solve | cycle (ms) | "
        "cycle wall (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, cam, imgs, feat, solver in cases:
        spec = FeatureSpec(feat)
        vision = spec.vision(cam)
        fh, bh = spec.extract(imgs[1], cam)
        solve = SOLVERS[best_method_for(cam) if solver == "default" else solver]
        t: dict[str, list[float]] = {k: [] for k in ("resample", "detect", "match", "solve")}
        wall = []
        for r in range(args.repeat):
            w0 = time.perf_counter()
            s0 = time.process_time()
            if vision.tiles is not None:
                resample_tiles(imgs[0], make_tiles(cam, vision.tiles))
            s1 = time.process_time()
            fc, bc = spec.extract(imgs[0], cam)  # includes its own resampling
            s2 = time.process_time()
            m = match_features(fc, fh, vision.features)
            s3 = time.process_time()
            solve(bc[m[:, 0]], bh[m[:, 1]], np.random.default_rng(r))
            s4 = time.process_time()
            wall.append(time.perf_counter() - w0 - (s1 - s0))
            t["resample"].append(s1 - s0)
            t["detect"].append((s2 - s1) - (s1 - s0))
            t["match"].append(s3 - s2)
            t["solve"].append(s4 - s3)
        med = {k: 1000 * float(np.median(v)) for k, v in t.items()}
        rows.append(
            f"| {name} | `{feat}` | `{solver}` | {med['resample']:.1f} | {med['detect']:.1f} | "
            f"{med['match']:.1f} | {med['solve']:.1f} | {sum(med.values()):.1f} | "
            f"{1000 * float(np.median(wall)):.1f} |"
        )
    return "\n".join(
        [
            "## Cycle time per stage (one core)",
            "",
            "One homing cycle with the home view's features cached: resample the current image "
            "into tiles (tiled features only), detect and describe, match (the library's "
            "blocked brute-force ratio + mutual matcher), solve. Medians of "
            f"{args.repeat} repeats of the process's CPU time in milliseconds (the machine is "
            "shared: wall time, in the last column, waits for a core), `OMP_NUM_THREADS=1`, "
            "`cv2.setNumThreads(1)`. `default` rows are the camera's defaults "
            "(`vision_config_for`, `best_method_for`).",
            "",
            *rows,
            "",
            minimal_solver_timing(),
        ]
    )


PANO_SPEED = [
    ("orb:1000", "general-8pt"),  # the defaults before
    ("tiles-orb:2000", "planar-2pt"),
    ("tiles-rootsift:2000", "planar-2pt"),
    ("default", "default"),
]
PINHOLE_SPEED = [
    ("orb:1000", "opencv-5pt"),  # the defaults before
    ("rootsift:6500/mp", "five-point"),
    ("default", "default"),
]


def _full_matrix_match(a: Features, b: Features, ratio: float = 0.8) -> NDArray[np.intp]:
    """The library's matcher before: one whole distance matrix, then argmins over it."""
    from topo_nav.vision.features import descriptor_distances

    d = descriptor_distances(a.descriptors, b.descriptors)
    rows = np.arange(len(d))
    best = np.argmin(d, axis=1)
    d1 = d[rows, best]
    d[rows, best] = np.inf if d.dtype.kind == "f" else np.iinfo(d.dtype).max
    d2 = d.min(axis=1)
    d[rows, best] = d1
    keep = (d1 < ratio * d2.astype(np.float64)) & (np.argmin(d, axis=0)[best] == rows)
    i = np.flatnonzero(keep)
    return np.stack([i, best[i]], axis=1)


def _cv_match(matcher: cv2.DescriptorMatcher, a: Features, b: Features, ratio: float = 0.8):
    """Ratio + mutual with an OpenCV matcher: 2-NN from a to b, 1-NN from b to a."""
    back = {
        r[0].queryIdx: r[0].trainIdx for r in matcher.knnMatch(b.descriptors, a.descriptors, 1) if r
    }
    return np.array(
        [
            (p[0].queryIdx, p[0].trainIdx)
            for p in matcher.knnMatch(a.descriptors, b.descriptors, 2)
            if len(p) == 2
            and p[0].distance < ratio * p[1].distance
            and back.get(p[0].trainIdx) == p[0].queryIdx
        ],
        dtype=np.intp,
    ).reshape(-1, 2)


def matcher_section(args: argparse.Namespace) -> str:
    """Ratio + mutual matching four ways on TUM descriptors: time and recall."""
    seq = load_tum(args.data, max_gap=args.max_gap)
    cam = seq.camera
    idx = list(range(0, min(len(seq.frames), 12), 2))
    imgs = [cv2.imread(str(seq.frames[k].image_path), cv2.IMREAD_COLOR) for k in idx]
    pairs = list(zip(range(len(imgs) - 1), range(1, len(imgs)), strict=True))
    rows = [
        "| features | keypoints | matcher | CPU (ms) | ratio to ours | matches | recall | extra |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for feat in ("orb:1000", "orb:2000", "orb:4000", "rootsift:6500/mp"):
        spec = FeatureSpec(feat)
        views = [spec.extract(im, cam)[0] for im in imgs]
        binary = views[0].descriptors.dtype == np.uint8
        index = (
            {"algorithm": 6, "table_number": 6, "key_size": 12, "multi_probe_level": 1}
            if binary
            else {"algorithm": 1, "trees": 4}
        )
        norm = cv2.NORM_HAMMING if binary else cv2.NORM_L2
        matchers = {
            "ours (blocked, exact)": lambda a, b: match_features(a, b),
            "one full matrix (before)": _full_matrix_match,
            "OpenCV BFMatcher": lambda a, b, n=norm: _cv_match(cv2.BFMatcher(n), a, b),
            "FLANN " + ("LSH" if binary else "KD-trees (4, 32 checks)"): (
                lambda a, b, i=index: _cv_match(cv2.FlannBasedMatcher(i, {"checks": 32}), a, b)
            ),
        }
        exact = [{tuple(r) for r in match_features(views[i], views[j]).tolist()} for i, j in pairs]
        base = None
        for name, fn in matchers.items():
            times, found, hit, extra = [], 0, 0, 0
            for (i, j), ref in zip(pairs, exact, strict=True):
                s = time.process_time()
                got = fn(views[i], views[j])
                times.append(time.process_time() - s)
                g = {tuple(r) for r in np.asarray(got).tolist()}
                found, hit, extra = found + len(g), hit + len(g & ref), extra + len(g - ref)
            ms = 1000 * float(np.median(times))
            base = base or ms
            total = sum(len(r) for r in exact)
            rows.append(
                f"| `{feat}` | {np.median([len(v) for v in views]):.0f} | {name} | {ms:.1f} | "
                f"{ms / base:.2f} | {found / len(pairs):.0f} | {hit / total:.3f} | "
                f"{extra / len(pairs):.1f} |"
            )
    return "\n".join(
        [
            "## Descriptor matchers: time and recall (TUM, one core)",
            "",
            f"{len(pairs)} pairs of TUM frames two apart; Lowe's ratio 0.8 and the mutual check "
            "in every matcher; CPU time per pair (median), matches per pair (mean). *recall*: "
            "share of the exact matches (the brute-force definition, which the library's "
            "blocked matcher gives) found; *extra*: matches per pair the exact definition does "
            "not make. The library's matcher works through the distance matrix in blocks of "
            "rows that stay in the cache (`vision.features.match_features`).",
            "",
            *rows,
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
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--max-distance", type=float, default=1.0, help="pair distance limit, m")
    ap.add_argument("--max-gap", type=float, default=DEFAULT_MAX_GAP_S, help="frame-pose gap, s")
    ap.add_argument("--stride", type=int, default=1, help="use every n-th frame (full sequences)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rendered", type=int, default=30, help="rendered pairs per camera (0: none)")
    ap.add_argument("--repeat", type=int, default=7, help="repeats of the speed section (0: none)")
    ap.add_argument("--no-real", action="store_true", help="skip the real pairs (iterating)")
    args = bench.parse(argv)
    t0 = time.perf_counter()
    parts: list[tuple[str, Callable[[argparse.Namespace], str]]] = []
    if not args.no_real:
        parts.append(("", tum_section))
    if args.rendered > 0:
        parts.append(("rendered", rendered_section))
    if args.repeat > 0:
        parts += [("cycle-stages", speed_section), ("matchers", matcher_section)]
    for part, make in parts:  # each section written as soon as it is measured
        bench.publish(make(args), part=part)
        sys.stdout.flush()
    print(f"whole run {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
