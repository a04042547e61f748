"""The confidence gate against confident wrong answers: a risk-coverage table per set.

Every answer a direction estimator gives (ungated) is scored by the figures the gate
can look at (``vision.direction.Confidence``: inliers, the direction's standard
deviation, the cheirality sign votes, a second solver's angle, the inliers' spread over
the sphere, forward-backward consistency) and by its true error.

The sets:

- ``tum``: every ordered pair of the 17 TUM fr3 long-office frames (real, hand-held
  pinhole, motion-capture truth), any distance apart, the camera's defaults;
- ``tum-30``: the same pairs with only 30 of their descriptor matches, drawn at random
  (seeded), where wrong answers are common;
- ``tum-xfeat``: the same pairs with XFeat (6500 a megapixel, mutual nearest neighbours
  without a ratio test: the panoramas' features and matching) in place of the pinhole
  default, real matches that answer pairs which share no view;
- ``tum-xfeat-cos``: the same, keeping only matches whose descriptors' cosine similarity
  reaches :data:`XFEAT_MIN_COSINE`, the floor XFeat's authors give their own mutual
  nearest-neighbour matcher by default (the panorama default has none);
- ``tum-xfeat-ratio``: the same, matched with Lowe's ratio test at :data:`XFEAT_RATIO`
  (``FeatureConfig.ratio``) after the mutual check, the classic remedy for look-alike
  structure (not in the default ``--sets``; section ``gate-tum-xfeat-ratio``);
- ``house``: the plain-walled ``house`` world at 2048 x 1024 (``--features``; today's
  equirectangular defaults refuse most pairs there), pairs 1-3 m apart in one room;
- ``apartment``: the textured rendered world at 1024 x 512, the defaults (the
  rendered results the gate must keep);
- ``tum-pano``: the real TUM photographs set into level 2048 x 1024 panoramas
  (``tools/_tum_panoramas.py``: 62 x 48 deg of real pixels in each, black elsewhere),
  the 58 ordered pairs under 1 m apart that move within 5 deg of the horizontal, the
  panorama defaults: real pixels through the panorama's features and estimator;
- ``tum-pano-far``: the same panoramas' level pairs 1-3 m apart, the distances of the
  held-back panoramas' pairs (not in the default ``--sets``; section
  ``gate-tum-pano-far``). Each answer also gets the share of its matches that lie within
  1 deg of the two views' true epipolar geometry (motion capture): how much of the scene
  the views share. This set's run also chooses the reversed-rival flag
  (``FlagChecks.max_rival_share``) on the odd frames' pairs of both real panorama sets
  and reports it on the even frames' and on the pairs between (:func:`flag_split`), as
  the inlier-similarity flag is.

Each rendered set pools ``--draws`` draws of ``--pairs`` pairs (seeds ``--seed`` on), so
that a rare wrong answer of one draw of poses is seen.

A refusal counts 90 degrees in the AAE. Flags (``vision.confidence.FlagChecks``) keep
the answer but mark it; a caller with a next try may take a flagged answer as no
direction (``FollowConfig.on_flagged``), which the last column counts as a refusal.
The risk-coverage rows sort the answers today's gate passes by one figure (most trusted
first) and report, at each share kept, the AAE of those kept and how many of them are
more than 45 degrees off.

    .venv/bin/python tools/bench_gate.py                       # writes BENCHMARKS.md
    .venv/bin/python tools/bench_gate.py --sets house --features tiles-rootsift:8000
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

import _tum_panoramas  # noqa: E402
from bench_real_pairs import DEFAULT_DATA, FeatureSpec, angle_deg, render_views  # noqa: E402

from tools.kit import Benchmark  # noqa: E402
from topo_nav.core.epipolar import angular_residuals  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.io.tum import load_tum, true_direction  # noqa: E402
from topo_nav.vision.camera import Camera, Equirectangular  # noqa: E402
from topo_nav.vision.confidence import (  # noqa: E402
    DEFAULT_FLAGS,
    PINHOLE_MIN_INLIER_RATIO,
    UPRIGHT_MAX_RIVAL_SHARE,
    UPRIGHT_RIVAL_MIN_PARALLAX_DEG,
    WRONG_ANSWER_CHECKS,
    FlagChecks,
    flags_for,
    sign_p_value,
    with_rival_share,
)
from topo_nav.vision.direction import (  # noqa: E402
    UPRIGHT_METHODS,
    Confidence,
    ConfidenceGate,
    DirectionConfig,
    NoDirection,
    backward_deg,
    best_method_for,
    estimate_home_direction,
    gate_for,
)
from topo_nav.vision.features import Features, match_features  # noqa: E402
from topo_nav.vision.matching import ViewMatch  # noqa: E402
from topo_nav.vision.similarity import inlier_similarity  # noqa: E402

cv2.setNumThreads(1)
ON_TRUTH_DEG = 1.0  # a match this close to the true epipolar geometry counts as on it
NO_ANSWER = 90.0
WRONG = 45.0
COVERAGE = (1.0, 0.95, 0.9, 0.8, 0.7, 0.6, 0.5)
#: Today's gate: the inliers and the standard deviation of the direction only.
TODAY = ConfidenceGate(min_inliers=15, max_spread_deg=5.0)
TUM_XFEAT = "xfeat:6500/mp"
NO_FLAGS = FlagChecks(max_sign_p=1.0)
#: The cosine-similarity floor of XFeat's own matcher by default (``tum-xfeat-cos``).
XFEAT_MIN_COSINE = 0.82
#: Lowe's ratio for ``tum-xfeat-ratio``: the ratio of the best tiled RootSIFT the real
#: panoramas found (issue 19's table).
XFEAT_RATIO = 0.9
#: The rival share every upright answer is searched to (``at_least``): below it the
#: figure is a lower bound, so flags at this share or above can be judged on it.
RIVAL_FLOOR = 0.6
#: The rival's search of every upright answer: the shipped flag's, to RIVAL_FLOOR.
RIVAL_SEARCH = FlagChecks(
    max_rival_share=RIVAL_FLOOR, rival_min_parallax_deg=UPRIGHT_RIVAL_MIN_PARALLAX_DEG
)
#: The share of right answers of the choosing part the reversed-rival flag may flag.
RIVAL_BUDGET = 0.05


@dataclass
class Outcome:
    """One pair ``(i, j)`` of views: the error of the ungated answer (None: no answer)
    and its figures."""

    pair: tuple[int, int]
    err: float | None
    conf: Confidence | None
    matches: int
    # today's gate, shipped without backward, shipped, shipped with its flags
    ms: tuple[float, ...] = (math.nan,) * 4
    on_truth: float = math.nan  # share of the matches on the true epipolar geometry


def matched(c, h, dc=None, dh=None) -> ViewMatch:
    """A match of bearings ``c``, ``h`` row for row, with their descriptors (placeholders
    where None: then no figure reads them)."""
    n = len(c)
    blank = np.zeros((n, 32), np.uint8)
    snaps = [
        Snapshot(np.zeros((n, 2)), b, blank if d is None else d) for b, d in ((c, dc), (h, dh))
    ]
    ids = np.arange(n)
    return ViewMatch(*snaps, np.stack([ids, ids], axis=1), np.ones(n, bool))


def solve(
    c, h, method: str, rng: np.random.Generator, dc=None, dh=None
) -> tuple[np.ndarray | None, Confidence]:
    """The library's ``method`` on matched bearings (and their descriptors ``dc``, ``dh``),
    ungated, with the backward figure, and for an upright answer the reversed rival and
    the inliers' similarity the shipped flags read."""
    n = len(c)
    vm = matched(c, h, dc, dh)
    d = estimate_home_direction(vm, method, rng, gate=None)
    if d.at_home:
        raise NoDirection("at home")
    # As the gate does it, with the answer's rotation (the levelled check of a refined pose).
    back = backward_deg(vm, method, None, DirectionConfig(), d.vector, d.rotation)
    conf = replace(d.confidence, backward_deg=back)
    if method in UPRIGHT_METHODS:  # as the shipped flag, searched to RIVAL_FLOOR
        conf = with_rival_share(conf, c, h, d.rotation, d.vector, [n, conf.inliers], RIVAL_SEARCH)
        conf = replace(conf, inlier_similarity=inlier_similarity(vm, d.rotation, d.vector))
    return d.vector, conf


def gate_times(c, h, method: str, seed, camera: Camera, dc=None, dh=None) -> tuple[float, ...]:
    """CPU ms of one gated direction with today's gate, the shipped one without its
    forward-backward check, the shipped one, and the shipped one with the shipped flags
    (the reversed rival's search and the inliers' similarity where they ask for them),
    each the best of two interleaved runs (the machine is shared)."""
    vm = matched(c, h, dc, dh)
    best = [np.inf] * 4
    shipped, flags = gate_for(camera), flags_for(camera)
    runs = ((TODAY, DEFAULT_FLAGS), (replace(shipped, max_backward_deg=math.inf), DEFAULT_FLAGS),
            (shipped, DEFAULT_FLAGS), (shipped, flags))  # fmt: skip
    for _ in range(2):
        for k, (gate, flag) in enumerate(runs):
            t = time.process_time()
            try:
                estimate_home_direction(
                    vm, method, np.random.default_rng(seed), gate=gate, flag=flag
                )
            except NoDirection:
                pass
            best[k] = min(best[k], 1e3 * (time.process_time() - t))
    return tuple(best)


def run_set(views, pairs, truth, to_truth, camera: Camera, spec: FeatureSpec, seed: int,
            keep: int | None = None, timed: bool = True,
            min_cosine: float | None = None,
            ratio: float | None = None,
            essential=None) -> list[Outcome]:  # fmt: skip
    """Match, solve and score every pair (``keep``: that many random matches only;
    ``timed``: also time the gates, :func:`gate_times`; ``min_cosine``: only matches of
    unit descriptors at least that similar; ``ratio``: Lowe's ratio test at that ratio;
    ``essential(i, j)``: the pair's true essential matrix, for :attr:`Outcome.on_truth`)."""
    cfg = spec.vision(camera).features
    if ratio is not None:
        cfg = replace(cfg, ratio=ratio)
    method = best_method_for(camera)
    out = []
    for i, j in pairs:
        (fi, bi), (fj, bj) = views[i], views[j]
        rng = np.random.default_rng([seed, i, j])
        m = match_features(fi, fj, cfg)
        if min_cosine is not None:
            a, b = fi.descriptors[m[:, 0]], fj.descriptors[m[:, 1]]
            m = m[np.einsum("ij,ij->i", a, b, dtype=np.float64) >= min_cosine]
        if keep is not None and len(m) > keep:
            m = m[np.sort(rng.choice(len(m), keep, replace=False))]
        if len(m) < 8:
            out.append(Outcome((i, j), None, None, len(m)))
            continue
        ms = (math.nan,) * 4
        dc, dh = fi.descriptors[m[:, 0]], fj.descriptors[m[:, 1]]
        if timed:
            ms = gate_times(bi[m[:, 0]], bj[m[:, 1]], method, [seed, i, j], camera, dc, dh)
        try:
            v, conf = solve(bi[m[:, 0]], bj[m[:, 1]], method, rng, dc, dh)
        except NoDirection as exc:
            out.append(Outcome((i, j), None, exc.confidence, len(m), ms))
            continue
        share = math.nan
        if essential is not None:
            res = angular_residuals(essential(i, j), bi[m[:, 0]], bj[m[:, 1]])
            share = float(np.mean(res < math.radians(ON_TRUTH_DEG)))
        err = angle_deg(v @ to_truth, truth(i, j))
        out.append(Outcome((i, j), err, conf, len(m), ms, share))
    return out


# The figures, each as a score where higher is more trusted.
SCORES = {
    "inliers": lambda k: k.inliers,
    "inlier ratio": lambda k: k.inlier_ratio,
    "direction std (spread)": lambda k: -k.spread_deg,
    "cheirality front share": lambda k: k.front_share + 1e-6 * k.sign_votes,
    "cheirality margin (ahead - behind)": lambda k: k.sign_votes * (2 * k.front_share - 1),
    "second solver agreement": lambda k: -_nan(k.agreement_deg, 0.0),
    "sphere spread": lambda k: _nan(k.sphere_spread, 1.0),
    "forward-backward": lambda k: -_nan(k.backward_deg, 0.0),
    "sign test p-value": lambda k: _sign_score(k),
    "reversed rival share": lambda k: -_nan(k.rival_share, 0.0),
    "inlier similarity": lambda k: _nan(k.inlier_similarity, 1.0),
}
#: figures only upright answers have (the similarity: only XFeat's descriptors)
UPRIGHT_ONLY = {"reversed rival share", "inlier similarity"}


def _sign_p(k: Confidence) -> float:
    ahead = round(k.front_share * k.sign_votes)
    return sign_p_value(ahead, k.sign_votes - ahead) if k.sign_votes >= 0 else math.nan


def _sign_score(k: Confidence) -> float:
    """``-log p`` of the sign test of ``k``'s votes (the margin breaks ties at underflow)."""
    margin = k.sign_votes * (2 * k.front_share - 1)
    return -math.log(max(_nan(_sign_p(k), 1.0), 1e-300)) + 1e-6 * margin


def _nan(v: float, fill: float) -> float:
    return fill if math.isnan(v) else v


def risk_coverage(outs: list[Outcome], base: ConfidenceGate) -> list[str]:
    """Rows: a figure; cells: AAE of the kept / kept more than 45 deg off, per share kept."""
    ok = [o for o in outs if o.err is not None and base.refusal(o.conf) is None]
    head = " | ".join(f"{100 * c:.0f}%" for c in COVERAGE)
    lines = [f"| sorted by | {head} |", "|---|" + "---|" * len(COVERAGE)]
    if not ok:
        return [*lines, "| (nothing answered) |" + " |" * len(COVERAGE)]
    for name, score in SCORES.items():
        if name in UPRIGHT_ONLY and all(math.isnan(o.conf.rival_share) for o in ok):
            continue  # no answer has the figure (not an upright estimator's)
        order = sorted(ok, key=lambda o, s=score: -s(o.conf))
        cells = []
        for c in COVERAGE:
            kept = order[: max(1, round(c * len(order)))]
            e = np.array([o.err for o in kept])
            cells.append(f"{e.mean():.1f} / {int(np.sum(e > WRONG))}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


Row = tuple[ConfidenceGate, FlagChecks]


def gate_rows(name: str, outs: list[Outcome], gates: dict[str, Row]) -> list[str]:
    """One row per gate and flags: answered, flagged, > 45 deg answered and unflagged,
    AAE (no answer 90), AAE answered, median answered, AAE with a flag as no answer."""
    rows = []
    for gname, (g, f) in gates.items():
        ans = [o for o in outs if o.err is not None and g.refusal(o.conf) is None]
        got = np.array([o.err for o in ans])
        flagged = np.array([bool(f.flags(o.conf)) for o in ans], dtype=bool)
        aae = (got.sum() + NO_ANSWER * (len(outs) - len(got))) / len(outs)
        clean = np.where(flagged, NO_ANSWER, got) if len(got) else got
        aae_f = (clean.sum() + NO_ANSWER * (len(outs) - len(got))) / len(outs)
        wrong = got > WRONG if len(got) else np.zeros(0, bool)
        med = f"{np.median(got):.1f}" if len(got) else "-"
        rows.append(
            f"| {name} | {gname} | {len(outs)} | {100 * len(got) / len(outs):.0f}% | "
            f"{int(flagged.sum())} | {int(wrong.sum())} | {int((wrong & ~flagged).sum())} | "
            f"{aae:.1f} | {got.mean() if len(got) else float('nan'):.1f} | {med} | {aae_f:.1f} |"
        )
    return rows


def tum_views(args, features: str = "default"):
    seq = load_tum(args.data)
    frames = seq.frames
    images = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in frames]
    spec = FeatureSpec(features)
    views = [spec.extract(im, seq.camera) for im in images]
    pairs = [(i, j) for i in range(len(frames)) for j in range(len(frames)) if i != j]

    def truth(i, j):
        return true_direction(frames[i], frames[j])

    return views, pairs, truth, seq.camera.body_from_camera, seq.camera, spec


def tum_pano_views(args, far: bool = False):
    """The ``tum-pano`` set: the TUM frames as level 2048 x 1024 panoramas, their
    default features inside the photograph, and their level pairs under 1 m (``far``:
    1-3 m apart), with the pairs' true essential matrices."""
    cam = Equirectangular(2048, 1024)
    lo, hi = (1.0, 3.0) if far else (0.0, 1.0)  # metres apart
    pano = _tum_panoramas.load(args.data, cam, args.seed, min_distance_m=lo, max_distance_m=hi)
    spec = FeatureSpec("default")
    views = []
    for k, im in enumerate(pano.images):
        f, b = spec.extract(im, cam)
        s = pano.inside(k, Snapshot(f.keypoints_px, b, f.descriptors))
        views.append((Features(s.keypoints_px, s.descriptors, f.detector), s.bearings))
    return views, list(pano.pairs), pano.truth, np.eye(3), cam, spec, pano.essential


def world_views(name: str, size: tuple[int, int], feat: str, n: int, seed: int):
    from topo_nav.core.rotations import rotation_from_rpy
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.vision_homing import VisionTrialConfig, homing_robot, sample_start_home

    world = make_world(name)
    config = VisionTrialConfig(robot=homing_robot(2))
    rng = np.random.default_rng(seed)
    poses = [sample_start_home(world, config, rng) for _ in range(n)]
    cam = Equirectangular(*size)
    images = render_views(world, poses, cam, seed)
    spec = FeatureSpec(feat)
    views = [spec.extract(im, cam) for im in images]

    def truth(i, j):
        cur, home = poses[i // 2]
        v = rotation_from_rpy(0.0, 0.0, cur[3]).T @ np.subtract(home[:3], cur[:3])
        return v / np.linalg.norm(v)

    return views, [(2 * k, 2 * k + 1) for k in range(n)], truth, np.eye(3), cam, spec


def world_draws(name: str, size: tuple[int, int], feat: str, n: int, seed: int, draws: int):
    """:func:`world_views` of ``draws`` seeds from ``seed`` on, pooled into one set."""
    views, pairs, truths = [], [], []
    for d in range(draws):
        v, p, truth, to_truth, cam, spec = world_views(name, size, feat, n, seed + d)
        pairs += [(i + len(views), j + len(views)) for i, j in p]
        truths += [truth(i, j) for i, j in p]
        views += v
    truth_of = {p: t for p, t in zip(pairs, truths, strict=True)}
    return views, pairs, lambda i, j: truth_of[(i, j)], to_truth, cam, spec


def candidate_gates(camera: Camera) -> dict[str, Row]:
    """Today's gate, it with each check alone, the camera's gate (``gate_for``) alone,
    with the shipped flags and with others, and it without the forward-backward check."""
    shipped = gate_for(camera)
    no_back = replace(shipped, max_backward_deg=math.inf)
    return {
        "today (15 inliers, 5 deg)": (TODAY, NO_FLAGS),
        "+ front share >= 0.8": (replace(TODAY, min_front_share=0.8), NO_FLAGS),
        "+ agreement <= 45 deg": (replace(TODAY, max_disagreement_deg=45.0), NO_FLAGS),
        "+ sphere spread >= 0.05": (replace(TODAY, min_sphere_spread=0.05), NO_FLAGS),
        "+ forward-backward <= 45 deg": (replace(TODAY, max_backward_deg=45.0), NO_FLAGS),
        "`gate_for`, no flags": (shipped, NO_FLAGS),
        "`gate_for`, flags: sign test p <= 0.01": (shipped, FlagChecks(max_sign_p=0.01)),
        "`gate_for`, flags: sign test p <= 0.05": (shipped, FlagChecks(max_sign_p=0.05)),
        "`gate_for`, flags: front share >= 0.8": (
            shipped, FlagChecks(max_sign_p=1.0, min_front_share=0.8),
        ),
        "`gate_for`, flags: both (`DEFAULT_FLAGS`)": (shipped, DEFAULT_FLAGS),
        "**`gate_for`, flags: `flags_for` (shipped)**": (shipped, flags_for(camera)),
        **({} if not math.isfinite(flags_for(camera).max_rival_share) else {
            "`gate_for`, flags: `flags_for` without the reversed rival": (
                shipped, replace(flags_for(camera), max_rival_share=math.inf),
            ),
        }),
        **({} if not flags_for(camera).min_inlier_similarity else {
            "`gate_for`, flags: `flags_for` without the inlier similarity (before)": (
                shipped, replace(flags_for(camera), min_inlier_similarity=0.0),
            ),
        }),
        "`gate_for` without forward-backward, flags: both": (no_back, DEFAULT_FLAGS),
        f"`gate_for` + inlier ratio >= {PINHOLE_MIN_INLIER_RATIO:g}, flags: both": (
            replace(shipped, min_inlier_ratio=PINHOLE_MIN_INLIER_RATIO), DEFAULT_FLAGS,
        ),
        **({} if math.isfinite(shipped.max_disagreement_deg) else {
            "`gate_for` + a second solver within 60 deg (the gate before), flags: `flags_for`": (
                replace(shipped, max_disagreement_deg=60.0), flags_for(camera),
            ),
        }),
    }  # fmt: skip


def collect(args) -> dict[str, tuple[list[Outcome], Camera, str]]:
    sets = {}
    names = args.sets.split(",")
    if "tum" in names or "tum-30" in names:
        views, pairs, truth, to_truth, cam, spec = tum_views(args)
        if "tum" in names:
            sets["tum"] = (run_set(views, pairs, truth, to_truth, cam, spec, args.seed), cam,
                           "TUM fr3 long office, all 272 ordered pairs, defaults")  # fmt: skip
        if "tum-30" in names:
            outs = run_set(views, pairs, truth, to_truth, cam, spec, args.seed, keep=30)
            sets["tum-30"] = (outs, cam, "TUM, 30 random matches a pair")
    if {"tum-xfeat", "tum-xfeat-cos", "tum-xfeat-ratio"} & set(names):
        views, pairs, truth, to_truth, cam, spec = tum_views(args, TUM_XFEAT)
        if "tum-xfeat" in names:
            outs = run_set(views, pairs, truth, to_truth, cam, spec, args.seed, timed=False)
            sets["tum-xfeat"] = (outs, cam, f"TUM, all 272 ordered pairs, `{TUM_XFEAT}`")
        if "tum-xfeat-cos" in names:
            outs = run_set(views, pairs, truth, to_truth, cam, spec, args.seed, timed=False,
                           min_cosine=XFEAT_MIN_COSINE)  # fmt: skip
            sets["tum-xfeat-cos"] = (outs, cam, f"TUM, `{TUM_XFEAT}`, cosine >= "
                                     f"{XFEAT_MIN_COSINE:g}")  # fmt: skip
        if "tum-xfeat-ratio" in names:
            outs = run_set(views, pairs, truth, to_truth, cam, spec, args.seed, timed=False,
                           ratio=XFEAT_RATIO)  # fmt: skip
            sets["tum-xfeat-ratio"] = (outs, cam, f"TUM, `{TUM_XFEAT}`, Lowe's ratio "
                                       f"{XFEAT_RATIO:g}")  # fmt: skip
    for name, size, feat in (
        ("house", (2048, 1024), args.features),
        ("apartment", (1024, 512), "default"),
    ):
        if name in names:
            t = time.perf_counter()
            views, pairs, truth, to_truth, cam, spec = world_draws(
                name, size, feat, args.pairs, args.seed, args.draws
            )
            outs = run_set(views, pairs, truth, to_truth, cam, spec, args.seed)
            last = args.seed + args.draws - 1
            seeds = f"seeds {args.seed}-{last}" if args.draws > 1 else f"seed {args.seed}"
            sets[name] = (
                outs, cam, f"`{name}` {size[0]} x {size[1]}, features `{feat}`, {seeds}",
            )  # fmt: skip
            print(f"{name}: {time.perf_counter() - t:.0f} s", file=sys.stderr)
    for name, far, apart in (("tum-pano", False, "under 1 m"), ("tum-pano-far", True, "1-3 m")):
        if name in names or (name == "tum-pano" and "tum-pano-far" in names):
            views, pairs, truth, to_truth, cam, spec, essential = tum_pano_views(args, far)
            outs = run_set(views, pairs, truth, to_truth, cam, spec, args.seed, essential=essential)
            sets[name] = (outs, cam, "TUM photographs set into level 2048 x 1024 panoramas, "
                          f"{len(pairs)} level pairs {apart} apart, defaults")  # fmt: skip
    if "tum-pano-far" in names and "tum-pano" not in names:  # only for the rival's split
        sets["rival-split-near"] = sets.pop("tum-pano")
    return sets


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--sets",
                    default="tum,tum-30,tum-xfeat,tum-xfeat-cos,house,apartment,tum-pano",
                    help="comma-separated")  # fmt: skip
    ap.add_argument("--features", default="default",
                    help="feature spec on the house (bench_real_pairs.FeatureSpec)")  # fmt: skip
    ap.add_argument("--pairs", type=int, default=30, help="rendered pairs per world and draw")
    ap.add_argument("--draws", type=int, default=3, help="draws of poses per rendered world")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dump", action="store_true", help="print every answer's figures")
    args = bench.parse(argv)
    sets = collect(args)
    if args.dump:
        for name, (outs, _, _) in sets.items():
            for o in outs:
                if o.conf is not None:
                    k = o.conf
                    print(f"{name} err={o.err} inl={k.inliers} sd={k.spread_deg:.2f} "
                          f"fs={k.front_share:.2f}/{k.sign_votes} p={_sign_p(k):.2g} "
                          f"ag={k.agreement_deg:.1f} "
                          f"sp={k.sphere_spread:.3f} fb={k.backward_deg:.1f}")  # fmt: skip
    bench.publish(section(sets), part="" if "tum" in sets else "-".join(sets))
    return 0


def ratio_split(outs: list[Outcome], camera: Camera) -> list[str]:
    """The pinhole's inlier-share flag chosen on the pairs among the odd frames and
    reported on those among the even ones, and the other way round: per choice, the share
    just above (to 0.01) the largest of the wrong answers the gate passes there, then the
    wrong and the right answers it flags on the other part and on the pairs between."""
    gate = gate_for(camera)
    passed = [(o.pair, o) for o in outs if o.err is not None and gate.refusal(o.conf) is None]
    lines = []
    for choose, other in (("odd", "even"), ("even", "odd")):
        odd = choose == "odd"
        part = {
            "choosing": [o for (i, j), o in passed if i % 2 == odd and j % 2 == odd],
            "report": [o for (i, j), o in passed if i % 2 != odd and j % 2 != odd],
            "between": [o for (i, j), o in passed if i % 2 != j % 2],
        }
        wrong = [o.conf.inlier_ratio for o in part["choosing"] if o.err > WRONG]
        level = math.ceil(100 * max(wrong) + 1e-9) / 100 if wrong else 0.0
        cells = []
        for kept in part.values():
            w = [o for o in kept if o.err > WRONG]
            r = [o for o in kept if o.err <= WRONG]
            lw = sum(o.conf.inlier_ratio < level for o in w)
            lr = sum(o.conf.inlier_ratio < level for o in r)
            cells.append(f"{lw} of {len(w)} wrong, {lr} of {len(r)} right")
        lines.append(f"| {choose} | {other} | {level:.2f} | " + " | ".join(cells) + " |")
    return [
        "The pinhole's inlier-share flag, chosen on the ordered pairs among one half of the "
        "TUM frames (odd or even) and reported on the other's and on the pairs between them "
        "(`tum-xfeat`, the answers the shipped gate passes; flagged = share below the level):",
        "",
        "| chosen on | reported on | level | flagged, choosing part | flagged, report part | "
        "flagged, pairs between |",
        "|---|---|---|---|---|---|",
        *lines,
        "",
    ]


@dataclass(frozen=True)
class SplitFlag:
    """A flag on one figure, chosen on one half of the real panoramas' frames: answers
    whose ``figure`` (nan: never flagged) lies above the level are flagged, or below it
    with ``below``; the level is rounded to 0.01 and kept beyond ``bound``."""

    figure: Callable[[Confidence], float]
    below: bool
    bound: float
    words: str

    def value(self, c: Confidence) -> float:
        """The figure, turned so that a flag is always "above the level"."""
        v = self.figure(c)
        return -math.inf if math.isnan(v) else (-v if self.below else v)


SPLIT_FLAGS = {
    "reversed rival": SplitFlag(
        lambda k: k.rival_share, False, RIVAL_FLOOR,
        "The reversed-rival flag (`FlagChecks.max_rival_share`: an upright pose whose way "
        "home points more than 90 deg from the answer's fits more than that share of its "
        "inliers)",
    ),
    "inlier similarity": SplitFlag(
        lambda k: k.inlier_similarity, True, 1.0,
        "The inlier-similarity flag (`FlagChecks.min_inlier_similarity`: the median cosine "
        "similarity of the XFeat descriptors of the answer's inliers is below the level)",
    ),
}  # fmt: skip


def flag_split(
    near: list[Outcome], far: list[Outcome], camera: Camera, flag: SplitFlag
) -> list[str]:
    """``flag`` chosen on the real panoramas' pairs among the odd frames (under 1 m and
    1-3 m apart together) and reported on the even frames' and on the pairs between, and
    the other way round: per choice, the tightest level (to 0.01) that flags at most
    :data:`RIVAL_BUDGET` of the choosing part's right answers the gate passes, then the
    wrong and right answers it flags in each part."""
    gate = gate_for(camera)
    passed = [o for o in near + far if o.err is not None and gate.refusal(o.conf) is None]
    sign = -1.0 if flag.below else 1.0
    lines = []
    for choose, other in (("odd", "even"), ("even", "odd")):
        odd = choose == "odd"
        part = {
            "choosing": [o for o in passed if o.pair[0] % 2 == odd and o.pair[1] % 2 == odd],
            "report": [o for o in passed if o.pair[0] % 2 != odd and o.pair[1] % 2 != odd],
            "between": [o for o in passed if o.pair[0] % 2 != o.pair[1] % 2],
        }
        right = sorted(flag.value(o.conf) for o in part["choosing"] if o.err <= WRONG)
        spare = math.floor(RIVAL_BUDGET * len(right))  # right answers the flag may take
        x = right[-spare - 1] if right else math.inf  # -inf: too few have the figure
        level = max(sign * flag.bound, math.ceil(100 * x) / 100 if math.isfinite(x) else x)
        cells = []
        for kept in part.values():
            w = [o for o in kept if o.err > WRONG]
            r = [o for o in kept if o.err <= WRONG]
            fw = sum(flag.value(o.conf) > level for o in w)
            fr = sum(flag.value(o.conf) > level for o in r)
            cells.append(f"{fw} of {len(w)} wrong, {fr} of {len(r)} right")
        lines.append(f"| {choose} | {other} | {sign * level:.2f} | " + " | ".join(cells) + " |")
    where = "below" if flag.below else "above"
    return [
        f"{flag.words}, chosen on the ordered pairs among one half of the TUM frames (odd or "
        "even) of `tum-pano` and `tum-pano-far` together, as the tightest level (to 0.01) "
        f"that flags at most {RIVAL_BUDGET:.0%} of that part's right answers, and reported "
        "on the other half's pairs and on the pairs between them (the answers the shipped "
        f"gate passes; flagged = figure {where} the level):",
        "",
        "| chosen on | reported on | level | flagged, choosing part | flagged, report part | "
        "flagged, pairs between |",
        "|---|---|---|---|---|---|",
        *lines,
        "",
    ]


def shared_scene(name: str, outs: list[Outcome], gate: ConfidenceGate) -> list[str]:
    """A line on how much of the scene the answers the shipped ``gate`` passes share: the
    median share of their matches on the true geometry, wrong answers against right ones
    (nothing where the set has no truth to score the matches on)."""
    passed = [o for o in outs if o.err is not None and gate.refusal(o.conf) is None]
    scored = [o for o in passed if math.isfinite(o.on_truth)]
    if not scored:
        return []
    cells = []
    for what, keep in (("wrong (> 45 deg)", lambda o: o.err > WRONG),
                       ("right", lambda o: o.err <= WRONG)):  # fmt: skip
        share = [o.on_truth for o in scored if keep(o)]
        cells.append(
            f"{len(share)} {what}, median {100 * np.median(share):.0f}% "
            f"({100 * min(share):.0f}-{100 * max(share):.0f}%)"
            if share
            else f"no {what}"
        )
    return [
        f"`{name}`, the answers the shipped gate passes: share of their matches within "
        f"{ON_TRUTH_DEG:g} deg of the true epipolar geometry, " + "; ".join(cells) + ".",
        "",
    ]


def section(sets) -> str:
    gates, curves, costs, shared = [], [], [], []
    split = ratio_split(*sets["tum-xfeat"][:2]) if "tum-xfeat" in sets else []
    near = sets.pop("rival-split-near", sets.get("tum-pano"))
    if "tum-pano-far" in sets and near is not None:
        for flag in SPLIT_FLAGS.values():
            split += flag_split(near[0], *sets["tum-pano-far"][:2], flag)
    for name, (outs, cam, what) in sets.items():
        gates += gate_rows(name, outs, candidate_gates(cam))
        t = np.array([o.ms for o in outs])
        ok = np.isfinite(t).all(axis=1)
        if ok.any():
            a, nb, b, bf = np.median(t[ok], axis=0)
            costs.append(
                f"`{name}` {a:.1f} ms with today's gate, {nb:.1f} ms shipped without "
                f"forward-backward ({nb / a:.2f}x), {b:.1f} ms shipped ({b / a:.2f}x), "
                f"{bf:.1f} ms shipped with its flags ({bf / a:.2f}x)"
            )
        curves += [f"`{name}`: {what}.", "", *risk_coverage(outs, TODAY), ""]
        shared.extend(shared_scene(name, outs, gate_for(cam)))
    cost = []  # a line only where sets were timed
    if costs:
        cost = [
            "What the shipped checks cost: the median CPU time of one gated direction (the "
            "estimate, and the views swapped for the forward-backward check; with its flags, "
            "also the search for a reversed rival where `flags_for` asks for it), per pair, "
            "one core: " + "; ".join(costs) + ".",
            "",
        ]
    title = "The gate against confident wrong answers (issue 19 item 3)"
    if "tum" not in sets:
        title += ": " + ", ".join(f"{v[2]}" for v in sets.values())
    return "\n".join(
        [
            f"## {title}",
            "",
            __doc__.split("\n\n")[1].replace("\n", " "),
            "",
            "The sets: `tum` every ordered pair of the 17 real TUM frames (any distance); "
            "`tum-30` the same with 30 random matches each; `tum-xfeat` the same with XFeat "
            "matched by mutual nearest neighbours (the panoramas' features; not timed); "
            "`tum-xfeat-cos` those matches whose descriptors' cosine similarity reaches "
            f"{XFEAT_MIN_COSINE:g}, XFeat's own matcher's default floor (not timed); "
            f"`tum-xfeat-ratio` them with Lowe's ratio test at {XFEAT_RATIO:g} (not timed); "
            "`house` the plain-walled stand-in world; `apartment` the textured rendered "
            "world; `tum-pano` the real TUM photographs set into level 2048 x 1024 "
            "panoramas (62 x 48 deg of real pixels each), their level pairs under 1 m; "
            "`tum-pano-far` their level pairs 1-3 m apart. Error > 45 deg = wrong.",
            "",
            f"*Inlier ratio >= {PINHOLE_MIN_INLIER_RATIO:g}*: the inliers over the matches "
            "the solver was given (`ConfidenceGate.min_inlier_ratio`) as a refusal; not "
            "shipped. The same share flags a pinhole's answer (`PINHOLE_MIN_INLIER_RATIO` "
            "in the pinhole's `flags_for`; the other cameras' flags are `DEFAULT_FLAGS`), "
            "chosen on one part of `tum-xfeat` and reported on the other (below).",
            "",
            "The shipped gate (`gate_for`, and the follower's `DEFAULT_GATE`) is today's with "
            f"`WRONG_ANSWER_CHECKS` = `{WRONG_ANSWER_CHECKS}` (a panorama's and a fisheye's "
            "`gate_for` without the second solver since 2026-12-23, "
            "`UPRIGHT_WRONG_ANSWER_CHECKS`); the cheirality share and the "
            "sphere spread stay off (0). The flags (`DEFAULT_FLAGS`): a one-sided sign "
            "test of the cheirality votes (`sign_p_value`), flagged above p = "
            f"{DEFAULT_FLAGS.max_sign_p:g}, and a front share below "
            f"{DEFAULT_FLAGS.min_front_share:g}; the shipped flags (`flags_for`) add an inlier "
            f"share below {PINHOLE_MIN_INLIER_RATIO:g} on a pinhole, and on a panorama or a "
            "fisheye a *reversed rival* (`core.rival`: the best upright pose whose way home "
            "points more than 90 deg from the answer's) that fits more than "
            f"{UPRIGHT_MAX_RIVAL_SHARE:g} of the answer's inliers, looked for where they show "
            f"{UPRIGHT_RIVAL_MIN_PARALLAX_DEG:g} deg or more of parallax that no turn explains "
            "(the level chosen in the section `gate-tum-pano-far`). Here every upright answer's "
            f"rival is searched to {RIVAL_FLOOR:g} of its inliers where they show that parallax "
            "(the shipped flag searches to its own level), which the risk-coverage row "
            "*reversed rival share* sorts by. "
            "`house` rows with `--features` other than `default` are in the section "
            "`gate-house` when measured.",
            "",
            "| set | gate, flags | pairs | answered | flagged | answered > 45 deg | "
            "> 45 deg unflagged | AAE (no answer = 90) | AAE answered | median answered | "
            "AAE (no answer or flagged = 90) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
            *gates,
            "",
            *split,
            *cost,
            *shared,
            "### Risk-coverage: AAE of the answers kept / how many of them are > 45 deg off",
            "",
            "Of the answers today's gate passes, the share kept when the threshold on one "
            "figure is tightened (most trusted first).",
            "",
            *curves,
        ]
    )


if __name__ == "__main__":
    raise SystemExit(main())
