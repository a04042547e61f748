"""A panorama's home direction when the camera is not quite level: each solver against
the tilt.

The upright solver (``planar-2pt``, the panorama default until 2026-12-23) assumes two
upright cameras, as a levelled tripod or a ground robot's mast gives. A
tripod levelled by eye, a hand-held 360-degree camera or a robot on an uneven floor
tilts the camera by a degree or more. Rendered ``apartment`` pairs (1024 x 512, the
panorama defaults of ``topo-nav homing-vector --camera equirect``: the match verified
under the general model, the camera's gate and flags) with each camera's pitch and roll
drawn uniformly in [-T, T] (seeded), and every solver on the same matches. Error = the
angle between the answered direction and the true one in the current camera's body
frame, as the held-back panoramas measure it (an upright solver's answer is horizontal,
so it is off by up to the tilt itself); a refusal counts 90 degrees.

Rendered, not photographed: a check of how the solvers behave, never a choice of
default. Beside it (section ``tilt-real``), real TUM pairs that the motion capture levels
with each other and that are then tilted alike: the upright solvers on real matches,
noise and outliers, beside the pinhole's own default. The panorama default now
(``planar-2pt-refined``, :func:`topo_nav.vision.direction.best_method_for`) is the
upright pose, refined as a full one where the matches say the cameras are not level.

    python tools/bench_tilt.py [--pairs 30] [--no-real] [--no-write]
    python tools/bench_tilt.py --tile-scale 0.5 --features 6144   # section tilt-fast

``--tile-scale`` and ``--features`` measure the panorama's faster feature settings (those
of ``map build --tile-scale S --features N``) under the same tilts: the rendered section
only, written as ``tilt-fast``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_real_pairs import (  # noqa: E402
    DEFAULT_DATA,
    FeatureSpec,
    bearing_match,
    near_pairs,
    render_views,
    tilted,
)

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.commands._args import tile_scale, with_tile_scale  # noqa: E402
from topo_nav.core.rotations import rotation_from_rpy  # noqa: E402
from topo_nav.io.tum import DEFAULT_MAX_GAP_S, load_tum  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.sim.vision_homing import VisionTrialConfig, homing_robot, sample_start_home  # noqa: E402
from topo_nav.vision.camera import BODY_FROM_OPTICAL, Camera, Equirectangular  # noqa: E402
from topo_nav.vision.direction import (  # noqa: E402
    DirectionConfig,
    NoDirection,
    best_method_for,
    estimate_home_direction,
    flags_for,
    gate_for,
)
from topo_nav.vision.features import match_features  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    ViewMatch,
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)

cv2.setNumThreads(1)
TILTS_DEG = (0.0, 0.5, 1.0, 2.0, 4.0)
#: The default, the upright pose refined as a full one, ``--free-motion``'s, the refined
#: general pose, and PoseLib's five-point.
#: A row that is a method with other settings: its name, the method and the settings.
NO_LEVELLING = "planar-2pt-refined, no levelling"
VARIANTS = {NO_LEVELLING: ("planar-2pt-refined", DirectionConfig(relevel_rounds=0))}
METHODS = (
    "planar-2pt",
    "planar-2pt-refined",
    NO_LEVELLING,
    "epipolar",
    "epipolar-refined",
    "five-point",
)
NO_ANSWER = 90.0
#: Real photographs: the upright solvers against the pinhole default, on pairs whose
#: move leaves the first camera's horizontal plane by less than MAX_ELEVATION_DEG.
REAL_METHODS = ("planar-2pt", "planar-2pt-refined", NO_LEVELLING, "five-point")
REAL_TILTS_DEG = (0.0, 1.0, 2.0, 4.0)
MAX_ELEVATION_DEG = 2.0


Errors = dict[str, list[float | None]]  # per method, degrees; None: refused
Times = dict[str, list[float]]  # per method, ms


def solve_all(
    match: ViewMatch,
    truth: np.ndarray,
    camera: Camera,
    rng_seed: list[int],
    out: Errors,
    cpu: Times,
) -> None:
    """Each method of ``out`` on ``match`` under the camera's gate and flags: its error
    against the unit ``truth`` (None: refused) and its CPU time, appended."""
    gate, flag = gate_for(camera), flags_for(camera)
    for name in out:
        method, config = VARIANTS.get(name, (name, DirectionConfig()))
        start = time.process_time()
        try:
            est = estimate_home_direction(match, method, np.random.default_rng(rng_seed),
                                          config, gate=gate, flag=flag)  # fmt: skip
        except NoDirection:
            est = None
        cpu[name].append(1e3 * (time.process_time() - start))
        cos = None if est is None else float(np.clip(est.vector @ truth, -1.0, 1.0))
        out[name].append(None if cos is None else float(np.degrees(np.arccos(cos))))


def errors(
    pairs: int, tilt_deg: float, seed: int, vision: VisionConfig | None = None
) -> tuple[Errors, Times]:
    """Each method's error on ``pairs`` rendered pairs with cameras tilted up to
    ``tilt_deg`` (None: refused), and its CPU time per pair in ms (the gate's checks
    included). ``vision``: the features and tiles (None: the camera's defaults)."""
    world = make_world("apartment")
    cam = Equirectangular(1024, 512)
    rng = np.random.default_rng(seed)
    trial = VisionTrialConfig(robot=homing_robot(2))
    poses = [sample_start_home(world, trial, rng) for _ in range(pairs)]
    vision = dataclasses.replace(vision or vision_config_for(cam, planar=True), planar=False)
    out: Errors = {m: [] for m in METHODS}
    cpu: Times = {m: [] for m in METHODS}
    render_poses = tilted(poses, tilt_deg, seed)  # (x, y, z, yaw, pitch, roll) each
    images = render_views(world, render_poses, cam, seed)
    for k, ((cur, home), (seen, _)) in enumerate(zip(poses, render_poses, strict=True)):
        views = [
            snapshot_from_image(im, cam, vision, thumbnail_width=None)
            for im in images[2 * k : 2 * k + 2]
        ]
        match = match_snapshots(*views, np.random.default_rng([seed, k]), vision)
        body = rotation_from_rpy(seen[5], seen[4], cur[3])  # roll, pitch, yaw
        truth = body.T @ np.subtract(home[:3], cur[:3])
        solve_all(match, truth / np.linalg.norm(truth), cam, [seed, k], out, cpu)
    return out, cpu


def level_pairs(data: Path) -> tuple[Camera, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """The TUM camera and its real pairs under 1 m apart whose move is within
    :data:`MAX_ELEVATION_DEG` of the first camera's horizontal: the matched body bearings
    (the pinhole default's features), the second view's turned by the motion capture's
    rotation to be level with the first, and the true unit direction home in the first
    camera's body frame."""
    seq = load_tum(data, max_gap=DEFAULT_MAX_GAP_S)
    cam, frames = seq.camera, seq.frames
    spec = FeatureSpec("default")
    features = spec.vision(cam).features
    views = [spec.extract(cv2.imread(str(f.image_path), cv2.IMREAD_COLOR), cam) for f in frames]
    body = [f.world_from_camera @ BODY_FROM_OPTICAL.T for f in frames]  # world_from_body
    out = []
    for i, j in near_pairs(frames, 1.0)[0]:
        d = body[i].T @ (frames[j].position - frames[i].position)
        if abs(d[2]) >= np.linalg.norm(d) * np.sin(np.radians(MAX_ELEVATION_DEG)):
            continue
        m = match_features(views[i][0], views[j][0], features)
        if len(m) < 8:
            continue
        R = body[i].T @ body[j]  # i_from_j; its yaw stays, its tilt is taken out
        yaw = np.arctan2(R[1, 0], R[0, 0])
        level = rotation_from_rpy(0.0, 0.0, yaw).T @ R
        out.append((views[i][1][m[:, 0]], views[j][1][m[:, 1]] @ level.T, d / np.linalg.norm(d)))
    return cam, out


def real_errors(
    cam: Camera,
    pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    tilt_deg: float,
    seed: int,
) -> tuple[Errors, Times]:
    """:func:`errors` on levelled real pairs, each camera then pitched and rolled by up to
    ``tilt_deg`` (seeded), under the pinhole's gate and flags."""
    out: Errors = {m: [] for m in REAL_METHODS}
    cpu: Times = {m: [] for m in REAL_METHODS}
    for k, (c, h, d) in enumerate(pairs):
        a = np.radians(np.random.default_rng([seed, 2, k]).uniform(-tilt_deg, tilt_deg, 4))
        tc, th = rotation_from_rpy(a[0], a[1], 0.0), rotation_from_rpy(a[2], a[3], 0.0)
        solve_all(bearing_match(c @ tc, h @ th), tc.T @ d, cam, [seed, k], out, cpu)
    return out, cpu


#: The panoramas' default solver (a ground robot's), marked in the rendered rows.
PANORAMA_DEFAULT = best_method_for(Equirectangular(1024, 512))


def row(
    tilt: float, method: str, errs: list[float | None], ms: list[float], default: str
) -> list[str]:
    got = np.array([e for e in errs if e is not None])
    aae = (got.sum() + NO_ANSWER * (len(errs) - len(got))) / len(errs)
    med = f"{np.median(got):.2f}" if len(got) else "-"
    name = f"**{method}** (default)" if method == default else method
    return [f"{tilt:g}", name, f"{100 * len(got) / len(errs):.0f}%", f"{aae:.1f}", med,
            str(int((got > 45).sum())), f"{np.median(ms):.1f}"]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--pairs", type=int, default=30)
    bench.parser.add_argument("--seed", type=int, default=0)
    bench.parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence")
    bench.parser.add_argument("--no-real", action="store_true", help="skip the real pairs")
    bench.parser.add_argument(
        "--tile-scale",
        type=tile_scale,
        default=None,
        help="the panorama's tiles at this scale (section tilt-fast)",
    )
    bench.parser.add_argument(
        "--features", type=int, default=None, help="features per panorama (section tilt-fast)"
    )
    args = bench.parse(argv)
    vision, settings = faster_features(args)
    rows = []
    for tilt in TILTS_DEG:
        errs, cpu = errors(args.pairs, tilt, args.seed, vision)
        rows += [row(tilt, m, errs[m], cpu[m], PANORAMA_DEFAULT) for m in METHODS]
        print(f"tilt {tilt:g} done", file=sys.stderr)
    header = ["tilt up to (deg)", "solver", "answered", "AAE (no answer = 90)",
              "median answered", "> 45 deg", "ms a pair (median, one core)"]  # fmt: skip
    title = "## A panorama's direction under camera tilt (rendered, issue 19)"
    if vision is not None:
        title = title.replace("(rendered,", f"with {settings} (rendered,")
    bench.publish([
        title,
        "",
        __doc__.split("\n\n")[1].replace("\n", " "),
        "",
        f"{args.pairs} pairs a row, seed {args.seed}; the same poses and tilt draws for "
        "every solver (`epipolar` is `homing-vector --free-motion`'s; `planar-2pt-refined` the "
        "upright pose refined with all five degrees of freedom where that earns its three "
        "extra parameters by the Bayesian information criterion, then the pair levelled by "
        "that pose and solved upright again, `core.unlevel.unlevel_refinement`; "
        f"*{NO_LEVELLING}*: `DirectionConfig(relevel_rounds=0)`, the refined pose as it "
        "is). Times are CPU time a pair, one "
        "core: the estimate and the gate's checks (the forward-backward one solves twice).",
        *([] if vision is None else [
            "",
            f"The features here: {settings} (`map build --tile-scale "
            f"{vision.tiles.scale:g} --features {vision.features.max_features}`), in place of "
            "the panorama defaults, whose rows on the same pairs are in section `tilt`.",
        ]),
        "",
        table(header, rows),
    ], part="" if vision is None else "fast")  # fmt: skip
    if not args.no_real and vision is None:
        bench.publish(real_section(args, header), part="real")
    return 0


def faster_features(args: argparse.Namespace) -> tuple[VisionConfig | None, str]:
    """The panorama's features with ``--tile-scale`` and ``--features`` (None where
    neither is given) and a phrase naming them."""
    if args.tile_scale is None and args.features is None:
        return None, ""
    cam = Equirectangular(1024, 512)
    vision = vision_config_for(cam, planar=True)
    if args.features is not None:
        vision = dataclasses.replace(
            vision, features=dataclasses.replace(vision.features, max_features=args.features)
        )
    vision = with_tile_scale(vision, args.tile_scale, cam)  # as map build applies it
    assert vision.tiles is not None  # a 1024 x 512 panorama's features come from tiles
    count = vision.features.max_features
    return vision, f"tiles at scale {vision.tiles.scale:g} and {count} features"


def real_section(args: argparse.Namespace, header: list[str]) -> list[str]:
    cam, pairs = level_pairs(args.data)
    rows = []
    for tilt in REAL_TILTS_DEG:
        errs, cpu = real_errors(cam, pairs, tilt, args.seed)
        rows += [row(tilt, m, errs[m], cpu[m], "five-point") for m in REAL_METHODS]
    return [
        "## The upright solvers under tilt on real photographs (TUM, issue 19)",
        "",
        f"The real TUM pairs under 1 m apart (`{args.data.name}`, 640 x 480 pinhole, "
        f"hand-held) whose move stays within {MAX_ELEVATION_DEG:g} deg of the first "
        f"camera's horizontal: {len(pairs)} pairs. The pinhole default's matches; the second "
        "view's bearings turned by the motion capture's rotation so that the two cameras are "
        "level with each other, then each camera pitched and rolled by up to T (seeded), "
        "under the pinhole's gate and flags. Error against the true direction in the first "
        "camera's tilted body frame; a refusal counts 90 deg. A 60-degree pinhole is a "
        "narrow view for an upright model (its default is five-point, shown beside): these "
        "rows say how the upright pose and its refinement bear a tilt on real matches, "
        "real noise and real outliers, not which solver a panorama should take.",
        "",
        table(header, rows),
    ]


if __name__ == "__main__":
    raise SystemExit(main())
