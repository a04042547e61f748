"""Panorama place recognition on the plain-walled ``house`` stand-in (issue 19 item 4).

The ``house`` world (:mod:`topo_nav.sim.house`: plain painted walls and ceilings, a few
pictures, furniture and windows) rendered at 2048 x 1024, as the real house panoramas
were taken. A map holds ``--per-room`` panoramas of each room but one, at seeded random
poses (as ``topo-nav map build`` stores them: one node a view, the settings' own place
index); the held-out queries are panoramas at other poses and headings in the same
rooms, and the negatives are panoramas of the room left out (``--left-out``): places the
map does not hold. Per query: is the top answer a node of the right room, did the
localiser refuse ("not in the map"), or did it verify a node of another room? Per row the
settings differ (features, verification); rendering is done once and cached in a
temporary directory (``--cache``). Two checks beside them: the "in the map" threshold
chosen on half of the queries and negatives and reported on the other half, and the
yaw-invariant holistic comparison of whole panoramas (:mod:`topo_nav.mapping.holistic`)
as a re-ranker of the index's candidates.

This is a stand-in: drawn, not photographed. It checks a change, it never chooses a
default (those are chosen on real TUM frames, ``tools/bench_place_features.py``).

    .venv/bin/python tools/bench_place_house.py            # writes BENCHMARKS.md
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tools._house_views import (  # noqa: E402
    View,
    densest_share,
    draw_views,
    holistic_rows,
    render_cached,
    signatures,
    true_essential,
)
from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.core.epipolar import angular_residuals  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.mapping.builder import MapBuilderConfig  # noqa: E402
from topo_nav.mapping.localise import Localisation, Localiser, LocaliserConfig  # noqa: E402
from topo_nav.mapping.topomap import TopoMap  # noqa: E402
from topo_nav.mapping.verify import verified_bearings, verify_threshold  # noqa: E402
from topo_nav.progress import progress  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402
from topo_nav.vision.features import FeatureConfig  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    VisionConfig,
    snapshot_from_image,
    vision_config_for,
)
from topo_nav.vision.tiles import TileConfig  # noqa: E402

cv2.setNumThreads(1)
SIZE = (2048, 1024)
MIN_APART_M = 0.6  # map nodes of one room stand at least this far apart
TRUE_RAD = np.radians(2.0)  # an inlier within 2 deg of the true epipolar geometry
CROWD_DEG = 30.0  # azimuth window of the inliers' crowding (a band of loop closure's spread)


@dataclass(frozen=True)
class Row:
    """A row's settings: how views are described and how the localiser answers;
    ``threshold``: also choose the "in the map" threshold on one half and report it on
    the other."""

    name: str
    vision: VisionConfig
    config: LocaliserConfig
    threshold: bool = False
    pick: tuple[str, float] | None = None  # a rule over the localiser's answer: PICKS


def rows(cam: Equirectangular) -> list[Row]:
    """Today's defaults, the old default (``vision_config_for`` before XFeat: RootSIFT
    2000 detected at 0.6 size on 4 x 100 deg tiles at half the panorama's resolution)
    and the variants measured beside them."""
    today = vision_config_for(cam)
    old = VisionConfig(
        FeatureConfig(detector="rootsift", max_features=2000, detect_scale=0.6),
        planar=True,
        tiles=TileConfig(count=4, fov_deg=100.0, scale=0.5),
    )
    # verification as maps written before 2026-12-24 do it: the variants below it
    # were measured against it
    config = LocaliserConfig(verify_features=300, verify_threshold_deg="vision")
    more = dataclasses.replace
    acontrario = more(config, verify_rule="a-contrario")
    glue = more(config, verify_matcher="lighterglue")
    tight = verify_threshold(LocaliserConfig(), today, cam)
    return [
        Row(
            "**today's defaults** (XFeat 6 x 90 deg, full size; 1200 features verified "
            f"within 2 px, {tight:.2f} deg)",
            today,
            LocaliserConfig(),
            True,
        ),
        Row("before: 300 verified within 1 deg (as maps written before)", today, config, True),
        Row("300 verified within 2 px", today, more(config, verify_threshold_deg="features")),
        Row("1800 verified within 2 px", today, LocaliserConfig(verify_features=1800)),
        Row("all features verified within 2 px", today, LocaliserConfig(verify_features=0)),
        Row("XFeat, every node verified (candidates 12)", today, more(config, candidates=12)),
        Row(
            "XFeat, verify 600 features (100 a tile)",
            today,
            more(config, verify_features=600),
            True,
        ),
        Row("XFeat, verify 1200 (200 a tile)", today, more(config, verify_features=1200), True),
        Row("XFeat, verify all features", today, more(config, verify_features=0)),
        Row("XFeat, verify 1800 (300 a tile)", today, more(config, verify_features=1800), True),
        Row(
            "XFeat, a direction to home on (`verify_direction`)",
            today,
            more(config, verify_direction=True),
        ),
        Row(
            "XFeat, verify 1800, a direction to home on",
            today,
            more(config, verify_features=1800, verify_direction=True),
        ),
        Row("a-contrario (NFA < 1), verify 300", today, acontrario),
        Row(
            "a-contrario, verify 1800 (300 a tile)",
            today,
            more(acontrario, verify_features=1800),
        ),
        Row(
            "a-contrario + cheirality, verify 1800",
            today,
            more(acontrario, verify_features=1800, verify_cheirality=True),
        ),
        Row("a-contrario, verify all features", today, more(acontrario, verify_features=0)),
        Row("old default (RootSIFT 2000, 4 x 100 deg, tile scale 0.5)", old, config),
        Row("LighterGlue, verify 300", today, glue, True),
        Row("LighterGlue, verify 600 (100 a tile)", today, more(glue, verify_features=600), True),
        Row("LighterGlue, verify 1200 (200 a tile)", today, more(glue, verify_features=1200), True),
        Row(
            "verify 600, inliers in >= 2 of 12 sectors (chosen on seed 0)",
            today,
            more(config, verify_features=600, min_inlier_sectors=2),
        ),
        Row(
            "verify 1800, inliers in >= 6 of 12 sectors (chosen on seed 0)",
            today,
            more(config, verify_features=1800, min_inlier_sectors=6),
        ),
        Row(
            "verify 1200, answer the signature's nearest node (chosen on seed 0)",
            today,
            more(config, verify_features=1200),
            pick=("holistic", 1),
        ),
        Row(
            "verify 300, 2.5 x the inliers of other rooms (chosen on seed 0)",
            today,
            config,
            pick=("far-ratio", 2.5),
        ),
    ]


def pick_node(
    pick: tuple[str, float], ans: Localisation, room_of: dict[str, str], ranked: list[str]
) -> str | None:
    """The answer of a rule over the localiser's: ``("holistic", k)``, the first verified
    candidate among the ``k`` map nodes whose `panorama_signature` is nearest the
    query's (``ranked``, nearest first); ``("far-ratio", r)``, the localiser's answer when
    its inliers are at least ``r`` times those of every candidate of another room (the
    nodes of a room stand for a map's neighbours: this map has no edges)."""
    kind, level = pick
    verified = [c for c in ans.candidates if c.verified]
    if kind == "holistic":
        near = set(ranked[: int(level)])
        return next((c.node for c in verified if c.node in near), None)
    if not verified:
        return None
    top = verified[0]
    far = [c.inliers for c in ans.candidates if room_of[c.node] != room_of[top.node]]
    return top.node if top.inliers >= level * max(far, default=0) else None


@dataclass(frozen=True)
class Answer:
    """One query's answer: the room of the top node (None: refused), its inliers, whether
    the index's best-scoring node is of the right room, and the time taken."""

    room: str | None
    inliers: int
    index_right: bool
    ms: float
    log10_nfa: float = float("inf")
    crowd: float = float("nan")
    true_share: float = float("nan")


def _map(cam, vision, config, views, snaps) -> TopoMap:  # type: ignore[no-untyped-def]
    """A map of one node a view (ids 0, 1, ...), as ``topo-nav map build`` stores them."""
    m = TopoMap(camera=cam, vision=vision, localiser=config)
    for k, s in enumerate(snaps):
        m.add_node(str(k), s)
    return m


def run_row(
    row: Row,
    cam: Equirectangular,
    mapped: list[tuple[View, Snapshot]],
    queries: list[tuple[View, Snapshot]],
    ranked: list[list[str]] | None = None,
) -> list[Answer]:
    """Build the row's map over ``mapped`` and localise every query (``ranked``: per
    query, the map's nodes by `panorama_signature`, nearest first, for ``row.pick``)."""
    m = _map(cam, row.vision, row.config, [v for v, _ in mapped], [s for _, s in mapped])
    room_of = {str(k): v.room for k, (v, _) in enumerate(mapped)}
    loc = Localiser(m)
    out = []
    for q, (v, s) in enumerate(queries):
        t = time.perf_counter()
        ans = loc.localise(s)
        node = ans.node
        if row.pick is not None:
            node = pick_node(row.pick, ans, room_of, ranked[q] if ranked else [])
        ms = 1e3 * (time.perf_counter() - t)
        top = next((c for c in ans.candidates if c.node == node), None) or (
            ans.candidates[0] if ans.candidates else None
        )
        best = max(ans.candidates, key=lambda c: c.score) if ans.candidates else None
        cand = best is not None and room_of[best.node] == v.room
        room = room_of[node] if node else None
        nfa = top.log10_nfa if top else float("inf")
        crowd = true_share = float("nan")
        if node is not None:
            c, h, mask = verified_bearings(s, m.snapshot(node), m.vision, m.localiser, cam)
            crowd = densest_share(c[mask], CROWD_DEG)
            E = true_essential(v.pose, mapped[int(node)][0].pose)
            true_share = float(np.mean(angular_residuals(E, c[mask], h[mask]) < TRUE_RAD))
        out.append(Answer(room, top.inliers if top else 0, cand, ms, nfa, crowd, true_share))
    return out


def threshold_row(row: Row, pos: list[tuple[View, Answer]], neg: list[Answer]) -> list[object]:
    """The "in the map" threshold (top inliers) chosen on the even queries and the first
    half of the negatives, the smallest that accepts none of them, and what it does on
    the other queries and negatives (``pos``, ``neg``: answers at ``min_inliers`` 1)."""
    half = len(neg) // 2
    t = max([a.inliers for a in neg[:half]], default=0) + 1
    test, test_neg = pos[1::2], neg[half:]
    kept = [(v, a) for v, a in test if a.inliers >= t]
    right = sum(a.room == v.room for v, a in kept)
    return [
        row.name,
        t,
        f"{right} of {len(test)}",
        len(test) - len(kept),
        len(kept) - right,
        f"{sum(a.inliers >= t for a in test_neg)} of {len(test_neg)}",
    ]


def describe(images: list[np.ndarray], cam, vision: VisionConfig) -> list[Snapshot]:  # type: ignore[no-untyped-def]
    return [
        snapshot_from_image(im, cam, vision, None)
        for im in progress(images, label=f"{vision.features.detector} features")
    ]


def _pct(x: float) -> str:
    return "-" if np.isnan(x) else f"{100 * x:.0f}%"


def summary(row: Row, pos: list[tuple[View, Answer]], neg: list[Answer]) -> list[object]:
    right = sum(a.room == v.room for v, a in pos)
    refused = sum(a.room is None for _, a in pos)
    wrong = sum(a.room is not None and a.room != v.room for v, a in pos)
    cand = sum(a.index_right for _, a in pos)
    fp = sum(a.room is not None for a in neg)
    n = len(pos)
    inl_pos = np.median([a.inliers for _, a in pos])
    inl_neg = max([a.inliers for a in neg], default=0)
    ms = np.median([a.ms for _, a in pos] + [a.ms for a in neg])
    crowd_pos = np.median([a.crowd for v, a in pos if a.room == v.room] or [np.nan])
    crowd_neg = np.median([a.crowd for a in neg if a.room is not None] or [np.nan])
    true_pos = np.median([a.true_share for v, a in pos if a.room == v.room] or [np.nan])
    false_ones = [a.true_share for v, a in pos if a.room not in (None, v.room)]
    true_neg = np.median(false_ones + [a.true_share for a in neg if a.room is not None] or [np.nan])
    nfa_pos = np.median([a.log10_nfa for _, a in pos])
    nfa_neg = min([a.log10_nfa for a in neg], default=np.inf)
    return [
        row.name,
        f"{right} of {n} ({100 * right / n:.0f}%)",
        refused,
        wrong,
        f"{fp} of {len(neg)}",
        f"{cand} of {n}",
        f"{inl_pos:.0f} / {inl_neg}",
        f"{nfa_pos:.1f} / {nfa_neg:.1f}",
        f"{_pct(crowd_pos)} / {_pct(crowd_neg)}",
        f"{_pct(true_pos)} / {_pct(true_neg)}",
        f"{ms:.0f}",
    ]


def section(args, chosen: Callable[[Equirectangular], list[Row]] = rows) -> str:  # type: ignore[no-untyped-def]
    world = make_world("house")
    cam = Equirectangular(*SIZE)
    rooms = [r.name for r in world.plan.rooms if r.name != args.left_out]
    rng = np.random.default_rng(args.seed)
    map_views = draw_views(world, rooms, args.per_room, rng, MIN_APART_M)
    query_views = draw_views(world, rooms, args.queries_per_room, rng)
    neg_views = draw_views(world, [args.left_out], args.negatives, rng)
    views = map_views + query_views + neg_views
    images = render_cached(world, views, cam, args.cache, args.seed)
    lines, thresholds = [], []
    described: dict[VisionConfig, list[Snapshot]] = {}
    n_map, n_q = len(map_views), len(query_views)
    sig = signatures(images)
    ranked = [
        [str(int(j)) for j in np.argsort(1.0 - sig[:n_map] @ sig[q], kind="stable")]
        for q in range(n_map, len(images))
    ]
    for row in chosen(cam):
        if row.vision not in described:
            described[row.vision] = describe(images, cam, row.vision)
        snaps = described[row.vision]
        mapped = list(zip(map_views, snaps[:n_map], strict=True))
        queries = list(zip(query_views, snaps[n_map : n_map + n_q], strict=True))
        negs = list(zip(neg_views, snaps[n_map + n_q :], strict=True))
        got = run_row(row, cam, mapped, queries + negs, ranked)
        lines.append(summary(row, list(zip(query_views, got[:n_q], strict=True)), got[n_q:]))
        print(" | ".join(map(str, lines[-1])), file=sys.stderr)
        if row.threshold:
            loose = dataclasses.replace(row, config=dataclasses.replace(row.config, min_inliers=1))
            got = run_row(loose, cam, mapped, queries + negs)
            pos = list(zip(query_views, got[:n_q], strict=True))
            thresholds.append(threshold_row(row, pos, got[n_q:]))
    index_top5 = []
    for vision, snaps in described.items():
        loc = Localiser(_map(cam, vision, LocaliserConfig(), map_views, snaps[:n_map]))
        hits = 0
        for v, s in zip(query_views, snaps[n_map : n_map + n_q], strict=True):
            sc = loc.index.scores(s.descriptors)  # type: ignore[union-attr]
            hits += v.room in [map_views[int(j)].room for j in np.argsort(-sc)[:5]]
        index_top5.append((vision.features.detector, hits))
    holistic = holistic_rows(images, [v.room for v in views], n_map, n_q)
    counts = (n_map, n_q, len(neg_views))
    return _text(args, rooms, counts, lines, thresholds, index_top5, holistic)


def _text(  # type: ignore[no-untyped-def]
    args,
    rooms: list[str],
    counts: tuple[int, int, int],
    lines: list[list[object]],
    thresholds: list[list[object]],
    index_top5: list[tuple[str, int]],
    holistic: list[list[object]],
) -> str:
    """The section: its tables (``lines``, ``thresholds``, ``holistic``) and the text that
    explains them, for ``counts`` = (map nodes, queries, negatives)."""
    n_map, n_q, n_neg = counts
    body = [
        "## Panorama place recognition on the house stand-in (issue 19 item 4)"
        + ("" if args.seed == 0 else f", seed {args.seed}")
        + ("" if args.per_room == 3 else f", {args.per_room} a room"),
        "",
        f"The `house` world at {SIZE[0]} x {SIZE[1]}, seed {args.seed}: a map of "
        f"{args.per_room} panorama{'s' if args.per_room != 1 else ''} in each of "
        f"{', '.join(rooms)} ({n_map} nodes, "
        f"random poses at least {MIN_APART_M:g} m apart, random headings), "
        f"{n_q} held-out queries at other random poses and headings in "
        f"those rooms, and {n_neg} negatives in the {args.left_out}, which the map "
        "leaves out. *Right* = the top answer is a node of the query's room; *verified "
        "wrong* = a node of another room passed verification; *index right room* = the "
        "index's best-scoring node (before verification of its "
        f"{LocaliserConfig().candidates} best) is of the query's room. The living room "
        "and kitchen open onto each other and every room onto the hall, so a node of "
        "another room can be a true view through a doorway. Rendered, not "
        "photographed: a check of a change, never a choice of default.",
        "",
        table(
            [
                "settings",
                "right room first",
                "refused",
                "verified wrong",
                "negatives accepted",
                "index right room",
                "top inliers: queries (median) / negatives (max)",
                "top log10 NFA: queries (median) / negatives (min)",
                f"inliers in the densest {CROWD_DEG:g} deg: right (median) / accepted "
                "negatives (median)",
                "inliers on the true geometry: right (median) / wrong and negatives (median)",
                "ms per query",
            ],
            lines,
        ),
        "",
        "Since 2026-12-24 XFeat's tiles verify 200 features a tile within 2 pixels at the "
        "tiles' centre (`verify.VERIFY_PER_TILE`, `verify.VERIFY_PIXELS`; chosen on the real "
        "TUM frames of `tools/bench_place_features.py`, not here); *before* is verification "
        "as maps written before it do it, 300 features within the vision's 1 deg, and the "
        "rows after the *within 2 px* ones are its variants, measured against it: within "
        "1 deg unless they say otherwise.",
        "",
        '*a-contrario* rows: `LocaliserConfig(verify_rule="a-contrario")`, a candidate '
        "verified when its inliers are more than chance among the matches tried "
        "(`core.acontrario.log10_nfa` < 0; 3-point planar samples, p0 = sin 1 deg); "
        "*+ cheirality*: verification's RANSAC also drops inliers behind a view. *Densest "
        f"{CROWD_DEG:g} deg*: the share of the top answer's inliers (in the query view) "
        f"within its densest {CROWD_DEG:g} degrees of azimuth (a band of the map builder's "
        "loop-closure spread): near 100% when they all lie on one thing. *On the true "
        "geometry*: the share of those inliers within 2 deg of the epipolar geometry of "
        "the two views' true poses (100%: true correspondences; near 0: false matches "
        "that fit a wrong model). *A direction to home on*: "
        "`LocaliserConfig(verify_direction=True)`, a candidate verified only when the "
        "planar two-point estimator also gives a direction the panorama's gate "
        "(`gate_for`, chosen on real TUM pairs: 15 inliers, 5 deg, a second solver "
        "within 60 deg, forward-backward within 45) passes: a place a robot could home to. "
        '*LighterGlue* rows: `LocaliserConfig(verify_matcher="lighterglue")`, the '
        "candidates matched by XFeat's learned matcher (`vision.lighterglue`, the panorama's "
        "keypoints laid out by azimuth and elevation) instead of mutual nearest neighbours "
        "and the ratio test.",
        "",
        "*Chosen on seed 0* rows, rules that should refuse a look-alike: each level was "
        "chosen on seed 0 (300 to 2400 features verified) as the one with the most right "
        "answers at 0 verified wrong and 0 negatives accepted (ties: fewer features "
        "verified, then the stricter level), and seed 1 (`--seed 1`, another draw of "
        "poses) reports it. *Sectors*: `LocaliserConfig.min_inlier_sectors`, a "
        "candidate's inliers must occupy that many of the 12 azimuth sectors of 30 deg "
        "(in the query view; only a view whose features reach every sector is judged). "
        "*Signature's nearest node*: the verified candidate answers only if it is the map "
        "node whose `panorama_signature` is nearest the query's. *2.5 x the inliers of "
        "other rooms*: the answer stands only when its inliers are at least 2.5 times "
        "those of every candidate of another room (a room's nodes stand for a map's "
        "neighbours: this map has no edges). A rule becomes a default only if on seed 1 "
        "it has 0 verified wrong, accepts no more negatives than today's defaults and "
        "answers strictly more queries right.",
        "",
    ]
    if args.seed == 0:
        body += [
            "With the default arguments (seed 0), the defaults, before verification "
            "shared its features among the tiles (`verify.strongest`; the first 300 of a "
            "panorama all lay in its first tile): 1 of 20 right, 19 refused, 0 verified "
            "wrong, 0 of 6 negatives accepted, index right room 16 of 20 (this tool, commit "
            "07f98be's parent).",
            "",
        ]
    body += [
        '### The "in the map" threshold chosen on half of the house',
        "",
        "The top candidate's inliers needed to answer (the localiser run with "
        "`min_inliers` 1), chosen on the even queries and the first half of the negatives "
        "as the smallest that accepts none of those negatives, reported on the odd queries "
        f"and the other negatives; the default `min_inliers` is {LocaliserConfig().min_inliers}. "
        "A check of what the threshold does here, not a choice: the default is set on real "
        "frames.",
        "",
        table(
            [
                "settings",
                "threshold",
                "right room first",
                "refused",
                "verified wrong",
                "negatives accepted",
            ],
            thresholds,
        ),
        "",
        "### The yaw-invariant holistic comparison as a candidate re-ranker",
        "",
        "Whole panoramas compared by `mapping.holistic` (`thumbnail_descriptor` of the "
        f"{MapBuilderConfig().thumbnail_width}-px thumbnail a map stores, then "
        "`yaw_invariant_difference` or `panorama_signature`), against the map's nodes. "
        "The index of local features beside it: the right room among its first five "
        "(the candidates verified) for "
        + ", ".join(f"{k} {h} of {n_q}" for k, h in index_top5)
        + ". *Apart* = the largest best difference of a query / the smallest of a "
        'negative: a threshold can say "not in the map" only when the first is smaller.',
        "",
        table(
            [
                "ranking",
                "right room first",
                "right room among the first five",
                "apart: queries (max) / negatives (min)",
            ],
            holistic,
        ),
    ]
    return "\n".join(body)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--per-room", type=int, default=3, help="map panoramas per room")
    ap.add_argument("--queries-per-room", type=int, default=5, help="held-out queries per room")
    ap.add_argument("--negatives", type=int, default=6, help="queries in the left-out room")
    ap.add_argument("--left-out", default="study", help="the room the map leaves out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--cache",
        type=Path,
        default=Path(tempfile.gettempdir()) / "topo_nav_bench_place_house",
        help="where rendered panoramas are kept between runs",
    )
    args = bench.parse(argv)
    if args.left_out not in [r.name for r in make_world("house").plan.rooms]:
        ap.error(f"--left-out {args.left_out!r} is not a room of the house")
    part = [f"seed{args.seed}"] if args.seed else []
    part += [f"per-room{args.per_room}"] if args.per_room != 3 else []
    bench.publish(section(args), part="-".join(part))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
