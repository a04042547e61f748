"""Place recognition on real images: Nordland across a season, TUM indoors.

1. Nordland (``shared/data/nordland-64x32``): a map of the summer frames in route
   order, the winter frames as queries in the order taken; the right answer is the
   frame of the same name, counted right within one frame. The frames are split in
   two by position along the route: every setting was chosen on the first
   ``--tune`` fraction (tuning part) and the figures that count are those of the
   rest (test part), which no choice looked at. Rows: single-frame matching (no
   contrast enhancement), SeqSLAM lines and the route HMM at lengths 1, 5, 10, 20
   on the thumbnail (``nordland-thumbnail``) and the HMM on XFeat's learned cells
   (``nordland``), the defaults at other paces (every second winter frame: 2 map
   nodes per frame; every second summer frame as the map: 0.5), and the shipped
   path: the map made by ``topo-nav map build --images DIR --camera none --holistic
   nordland``, the winter frames placed by ``Localiser.localise_sequence`` (and the
   same with ``--holistic nordland-thumbnail``, the preset until 2026-12-22).
2. "Not in the map": in each part, a map of the summer frames of its first half,
   winter queries of both halves. The second half's winter frames are real
   negatives. The in-map threshold is the largest score a negative reached in the
   tuning part; the test part reports how it fares.
3. TUM fr3/long_office_household (17 frames with motion capture): maps of the even
   frames and of the odd ones, the other frames as queries; right = the map frame
   nearest by ground truth. Holistic (plain preset), the bag-of-words localiser
   (index + verification), and the two combined: the index's candidates re-ranked
   by holistic difference, and the holistic best accepted only when verified.

Usage: ``python tools/bench_place.py [--tune 0.6] [--no-write]``.
"""

from __future__ import annotations

import contextlib
import io
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import SHARED_DATA, Benchmark, table  # noqa: E402

sys.path.insert(0, str(ROOT / "tools"))

from place_folds_grid import PREVIOUS, UNHELD  # noqa: E402
from place_stress import WEATHER, mass_scores, weather  # noqa: E402

from topo_nav.cli import main as topo_nav_main  # noqa: E402
from topo_nav.files.images import read_image  # noqa: E402
from topo_nav.io.tum import load_tum  # noqa: E402
from topo_nav.mapping.holistic import (  # noqa: E402
    PRESETS,
    difference_matrix,
    holistic_descriptors,
)
from topo_nav.mapping.localise import Localiser  # noqa: E402
from topo_nav.mapping.sequence import (  # noqa: E402
    SequenceConfig,
    localise_differences,
    node_links,
)
from topo_nav.mapping.store import load_map  # noqa: E402
from topo_nav.mapping.topomap import TopoMap  # noqa: E402
from topo_nav.mapping.verify import verify  # noqa: E402
from topo_nav.vision.matching import VisionConfig, snapshot_from_image  # noqa: E402

DATA = SHARED_DATA
LENGTHS = (1, 5, 10, 20)


def load_nordland(root: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """File names and the summer and winter frames ``(N, 32, 64, 3)`` BGR, route order."""
    names = sorted(p.name for p in (root / "summer").glob("images-*.png"))
    if not names:
        raise SystemExit(f"no Nordland frames under {root}")

    def read(season: str) -> np.ndarray:
        return np.stack([cv2.imread(str(root / season / n), cv2.IMREAD_COLOR) for n in names])

    return names, read("summer"), read("winter")


def top1(nodes: np.ndarray, truth: np.ndarray) -> float:
    """Fraction of answers within one map node of the truth."""
    return float(np.mean(np.abs(nodes - truth) <= 1))


def run(diff: np.ndarray, cfg: SequenceConfig) -> tuple[object, float]:
    """Answers and time per query (ms) of the sequence localiser on a difference matrix."""
    t = time.perf_counter()
    ans = localise_differences(diff, cfg)
    return ans, 1e3 * (time.perf_counter() - t) / diff.shape[0]


#: The holistic presets the Nordland rows compare.
NORDLAND_PRESETS = ("plain", "nordland-thumbnail", "nordland")


def summer_descriptors(summer: np.ndarray) -> dict[str, np.ndarray]:
    """The map side of one part, each of :data:`NORDLAND_PRESETS`, made once."""
    return {p: holistic_descriptors(summer, PRESETS[p]) for p in NORDLAND_PRESETS}


def nordland_rows(
    summer: dict[str, np.ndarray], winter: np.ndarray
) -> list[tuple[str, float, float]]:
    """(row name, top-1, ms per query) on one part (``summer``: :func:`summer_descriptors`)."""
    rows = []
    n = len(winter)
    truth = np.arange(n)
    diffs, query_ms = {}, {}
    for preset in NORDLAND_PRESETS:
        c, ds = PRESETS[preset], summer[preset]
        t = time.perf_counter()
        dw = holistic_descriptors(winter, c)
        query_ms[preset] = 1e3 * (time.perf_counter() - t) / n
        t = time.perf_counter()
        diffs[preset] = d = difference_matrix(dw, ds, c.metric)
        ms = query_ms[preset] + 1e3 * (time.perf_counter() - t) / n
        what = "XFeat cells + cosine" if c.kind == "xfeat" else "thumbnail + SAD"
        rows.append((f"single frame, `{preset}` preset ({what})", top1(d.argmin(1), truth), ms))
    for preset, methods in (("nordland-thumbnail", ("seqslam", "hmm")), ("nordland", ("hmm",))):
        for method in methods:
            for length in LENGTHS:
                if method == "seqslam" and length == 1:
                    continue
                ans, ms = run(diffs[preset], SequenceConfig(method=method, length=length))
                name = f"{method}, length {length}, `{preset}`"
                rows.append((name, top1(ans.node, truth), ms + query_ms[preset]))
    d, q_ms = diffs["nordland"], query_ms["nordland"]
    ans, ms = run(d[::2], SequenceConfig())
    rows.append(
        ("defaults, pace 2 (every 2nd winter frame)", top1(ans.node, truth[::2]), ms + q_ms)
    )
    ans, ms = run(d[:, ::2], SequenceConfig())
    rows.append(
        ("defaults, pace 0.5 (every 2nd summer frame)", top1(ans.node, truth / 2), ms + q_ms)
    )
    return rows


def weather_rows(
    summer: dict[str, np.ndarray], winter: np.ndarray
) -> list[tuple[str, float, float]]:
    """Single frames of the Nordland thumbnail and of XFeat's cells against winter frames
    made harder (``place_stress.weather``, seed 0): (row name, top-1, ms per query)."""
    rows = []
    truth = np.arange(len(winter))
    for preset in ("nordland-thumbnail", "nordland"):
        c, ds = PRESETS[preset], summer[preset]
        for kind in WEATHER:
            hard = weather(winter, kind, np.random.default_rng(0))
            t = time.perf_counter()
            d = difference_matrix(holistic_descriptors(hard, c), ds, c.metric)
            ms = 1e3 * (time.perf_counter() - t) / len(winter)
            rows.append((f"single frame, `{preset}`, winter {kind}", top1(d.argmin(1), truth), ms))
    return rows


def cli_run(root: Path, names: list[str], configs: dict, preset: str = "nordland") -> dict:
    """The shipped path on frames ``names``: a ``--camera none --holistic preset`` map of
    their summer frames made by the CLI, the winter frames read from their files and
    placed along it by ``Localiser.localise_sequence`` with each of ``configs`` (None: the
    map's own). Per config: (node index per query, in the map per query, ms per query)."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "summer"
        folder.mkdir()
        for n in names:
            (folder / n).symlink_to((root / "summer" / n).resolve())
        argv = ["map", "build", "--images", str(folder), "--camera", "none"]
        argv += ["--holistic", preset, "--out", str(Path(tmp) / "map"), "--no-log", "--json"]
        with contextlib.redirect_stdout(io.StringIO()):
            if topo_nav_main(argv) != 0:
                raise SystemExit("map build --camera none failed")
        m = load_map(Path(tmp) / "map")
    index = {m.origin(n).image: i for i, n in enumerate(m.nodes)}
    out = {}
    for label, cfg in configs.items():
        t = time.perf_counter()
        places = Localiser(m).localise_sequence(
            (read_image(root / "winter" / n) for n in names), config=cfg
        )
        ms = 1e3 * (time.perf_counter() - t) / len(names)
        nodes = np.array([index[m.origin(p.node).image] for p in places])
        out[label] = (nodes, np.array([p.in_map for p in places]), ms)
    return out


SHIPPED = "**shipped**: `map build --camera none --holistic nordland`, `localise_sequence`"


def refused_stretches(nodes: np.ndarray, in_map: np.ndarray) -> list[tuple[int, int]]:
    """The stretches ``[a, b)`` of queries where the answer is right (within one frame)
    but the filter calls it "not in the map"."""
    ref = (np.abs(nodes - np.arange(nodes.size)) <= 1) & ~in_map
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ref.astype(int), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def stretch_text(stretches: list[tuple[int, int]], start: int = 0) -> str:
    return ", ".join(f"{start + a + 1}-{start + b}" for a, b in stretches)


def what_the_frames_are(summer: np.ndarray, winter: np.ndarray, res: dict) -> str:
    """Where the settings before ``same_place`` refuse right answers on the whole half: how
    many of those frames the summer run and the winter run stood still at (a frame's
    descriptor closer to the next one's than ``SequenceConfig().same_place``)."""
    level, c = SequenceConfig().same_place, PRESETS["nordland"]
    stood = [node_links(holistic_descriptors(x, c), c.metric) < level for x in (summer, winter)]
    nodes, in_map, _ = res["before"]
    frames = np.concatenate([np.arange(a, b) for a, b in refused_stretches(nodes, in_map)])
    frames = frames[frames < len(summer) - 1]
    both = np.mean(stood[0][frames] & stood[1][frames])
    return (
        f"Of the {frames.size} right answers refused on the whole half before, the summer "
        f"run stood still at {np.mean(stood[0][frames]):.0%} (its frame within "
        f"{level:g} of the next), the winter run at {np.mean(stood[1][frames]):.0%}, both "
        f"at {both:.0%} (over the whole half: {np.mean(stood[0]):.0%} / "
        f"{np.mean(stood[1]):.0%}): stations, where many summer nodes hold one view and the "
        "filter's runner-up, just past `exclude`, is the same place."
    )


NOW = "**now** (in-map hold)"
#: The map the `nordland` preset made until 2026-12-22, with today's filter and with the
#: filter shipped then (the in-map hold at standout 0.5, near 1).
THUMBNAIL = "`--holistic nordland-thumbnail` map (the descriptor until 2026-12-22)"
SHIPPED_BEFORE = "the same, hold 0.5 / 1 (what was shipped until 2026-12-22)"


def cli_runs(root: Path, names: list[str], parts: dict) -> dict:
    """:func:`cli_run` on the whole half in one run and on each part, each with the map's
    own settings (:data:`NOW`, the in-map hold), the previous default (no hold) and the
    settings before ``same_place`` / ``route_end``, and a ``nordland-thumbnail`` map with
    its own (:data:`THUMBNAIL`) and with the hold of before (:data:`SHIPPED_BEFORE`):
    ``{run: (first frame, results)}``."""
    configs = {NOW: None, "previous (no hold)": UNHELD, "before": PREVIOUS}

    def both(frames: list[str]) -> dict:
        old = replace(SequenceConfig(), hold_standout=0.5, hold_near=1.0)
        thumb = cli_run(root, frames, {THUMBNAIL: None, SHIPPED_BEFORE: old}, "nordland-thumbnail")
        return {**cli_run(root, frames, configs), **thumb}

    runs = {"whole half, one run": (0, both(names))}
    for k, s in parts.items():
        runs[f"{k} part"] = (s.start, both(names[s]))
    return runs


def cli_lines(runs: dict, summer, winter) -> list[str]:
    """The CLI's own count (right *and* in the map) of :func:`cli_runs`' runs, and what
    the frames refused before are."""
    lines = [
        "| run | setting | top-1 | right and in the map (the CLI's count) | "
        "in the map and wrong | refused and right: stretches (frames) |",
        "|---|---|---|---|---|---|",
    ]
    for run_name, (start, res) in runs.items():
        for label, (nodes, in_map, _) in res.items():
            ok = np.abs(nodes - np.arange(nodes.size)) <= 1
            lines.append(
                f"| {run_name} | {label} | {ok.mean():.1%} | **{np.mean(ok & in_map):.1%}** | "
                f"{int(np.sum(~ok & in_map))} | "
                f"{stretch_text(refused_stretches(nodes, in_map), start)} |"
            )
    return [*lines, "", what_the_frames_are(summer, winter, runs["whole half, one run"][1])]


def negatives(summer: dict[str, np.ndarray], winter: np.ndarray, cfg: SequenceConfig) -> dict:
    """Scores of winter queries on a map of the first half's summer frames (``summer``:
    :func:`summer_descriptors`)."""
    c = PRESETS["nordland"]
    h = len(winter) // 2
    ds, dw = summer["nordland"][:h], holistic_descriptors(winter, c)
    links = node_links(ds, c.metric)
    d_pos, d_neg = difference_matrix(dw[:h], ds, c.metric), difference_matrix(dw[h:], ds, c.metric)
    pos = localise_differences(d_pos, cfg, links)
    neg = localise_differences(d_neg, cfg, links)
    right = np.abs(pos.node - np.arange(h)) <= 1
    out = {"pos": pos.score, "right": right, "neg": neg.score}
    for k in (1, cfg.exclude):  # the candidate: posterior mass near the best node
        node, score = mass_scores(d_pos, cfg, k)
        neg_k = mass_scores(d_neg, cfg, k)[1]
        right_k = np.abs(node - np.arange(h)) <= 1
        out[f"mass {k}"] = {"pos": score, "right": right_k, "neg": neg_k}
    return out


def mass_rows(neg: dict, cfg: SequenceConfig) -> list[str]:
    """Rejection rows of the candidate score (``place_stress.mass_scores``), each
    threshold the largest negative score of the tuning part."""
    rows = []
    for k in (1, cfg.exclude):
        thr = float(np.max(neg["tuning"][f"mass {k}"]["neg"]))
        for part in ("tuning", "test"):
            label = f"{part}, posterior mass within ±{k} as the score, log-odds ({thr:.2f})"
            rows.append(rejection_row(label, neg[part][f"mass {k}"], thr))
    return rows


def rejection_row(name: str, s: dict, threshold: float) -> str:
    acc = s["pos"] >= threshold
    wrong = int(np.sum(acc & ~s["right"]))
    return (
        f"| {name} | {len(s['pos'])} / {len(s['neg'])} | {np.mean(s['neg'] >= threshold):.1%} | "
        f"{np.mean(acc & s['right']) / max(np.mean(s['right']), 1e-9):.1%} | {wrong} | "
        f"{np.median(s['neg']):.2f} / {np.median(s['pos'][s['right']]):.2f} |"
    )


def tum_section(root: Path) -> str:
    seq = load_tum(root)
    images = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames]
    pos = np.array([f.position for f in seq.frames])
    vision = VisionConfig()
    snaps = [snapshot_from_image(im, seq.camera, vision) for im in images]
    c = PRESETS["plain"]
    desc = holistic_descriptors(images, c)
    counts = {k: [0, 0, 0, 0, 0] for k in ("holistic", "bow", "bow+holistic", "holistic+verify")}
    times: dict[str, list[float]] = {k: [] for k in counts}
    total = 0
    for parity in (0, 1):
        mapped = [i for i in range(len(images)) if i % 2 == parity]
        queries = [i for i in range(len(images)) if i % 2 != parity]
        m = TopoMap(camera=seq.camera)
        for i in mapped:
            m.add_node(str(i), snaps[i])
        loc = Localiser(m, vision=vision)
        for q in queries:
            total += 1
            order = np.argsort(np.linalg.norm(pos[mapped] - pos[q], axis=1))
            truth = (mapped[int(order[0])], mapped[int(order[1])])
            t = time.perf_counter()
            d = difference_matrix(desc[q], desc[mapped])[0]
            h_best = mapped[int(np.argmin(d))]
            times["holistic"].append(time.perf_counter() - t)
            _score(counts["holistic"], h_best, True, truth)
            t = time.perf_counter()
            ans = loc.localise(snaps[q])
            times["bow"].append(time.perf_counter() - t)
            b_best = int(ans.candidates[0].node) if ans.candidates else None
            _score(counts["bow"], b_best, ans.in_map, truth)
            cands = [int(cd.node) for cd in ans.candidates]
            if cands:
                dd = difference_matrix(desc[q], desc[cands])[0]
                rer = cands[int(np.argmin(dd))]
                ok = any(
                    int(cd.node) == rer and cd.inliers >= loc.config.min_inliers
                    for cd in ans.candidates
                )
            else:
                rer, ok = None, False
            times["bow+holistic"].append(times["bow"][-1])
            _score(counts["bow+holistic"], rer, ok, truth)
            t = time.perf_counter()
            _, inl, _ = verify(snaps[q], m.snapshot(str(h_best)), vision, loc.config)
            times["holistic+verify"].append(times["holistic"][-1] + time.perf_counter() - t)
            _score(counts["holistic+verify"], h_best, inl >= loc.config.min_inliers, truth)
    lines = [
        "### TUM fr3/long_office_household: indoor, 17 real frames",
        "",
        f"Maps of the even and of the odd frames, the others as queries ({total} queries in all);",
        "right = the map frame nearest the query by motion capture (frames lie about 0.3 m apart",
        "along the path, so a query's two neighbours are nearly as near: the second figure counts",
        "either of the two nearest as right). *Accepted* = verified",
        "(at least `min_inliers` RANSAC inliers) where the method verifies; holistic alone",
        "accepts all.",
        "",
        "| method | top-1 right: nearest / two nearest | accepted | "
        "accepted and wrong: nearest / two nearest | median ms per query |",
        "|---|---|---|---|---|",
    ]
    for k, (right, near, accepted, wrong, far) in counts.items():
        ms = 1e3 * statistics.median(times[k])
        lines.append(
            f"| {k} | {right} / {near} of {total} | {accepted} / {total} | {wrong} / {far} | "
            f"{ms:.1f} |"
        )
    return "\n".join(lines)


def _score(c: list[int], answer: int | None, accepted: bool, truth: tuple[int, int]) -> None:
    """Count right (nearest), right (one of the two nearest), accepted, accepted-wrong (both)."""
    c[0] += answer == truth[0]
    c[1] += answer in truth
    c[2] += bool(accepted)
    c[3] += bool(accepted) and answer != truth[0]
    c[4] += bool(accepted) and answer not in truth


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data directory")
    ap.add_argument("--tune", type=float, default=0.6, help="route fraction settings were tuned on")
    args = bench.parse(argv)
    names, summer, winter = load_nordland(args.data / "nordland-64x32")
    cut = round(args.tune * len(names))
    parts = {"tuning": slice(0, cut), "test": slice(cut, len(names))}
    maps = {k: summer_descriptors(summer[s]) for k, s in parts.items()}
    rows = {k: nordland_rows(maps[k], winter[s]) for k, s in parts.items()}
    runs = cli_runs(args.data / "nordland-64x32", names, parts)
    for k in parts:
        nodes, _, ms = runs[f"{k} part"][1][NOW]
        rows[k].append((SHIPPED, top1(nodes, np.arange(len(nodes))), ms))
        rows[k] += weather_rows(maps[k], winter[parts[k]])
    cfg = SequenceConfig()
    neg = {k: negatives(maps[k], winter[s], cfg) for k, s in parts.items()}
    threshold = float(np.max(neg["tuning"]["neg"]))
    body = [
        "## Place recognition on real images (issue 12 §2, issue 11 item 4)",
        "",
        "### Nordland: summer map, winter queries",
        "",
        f"{len(names)} frames per season (first half of the route), 64 x 32. Parts by position",
        f"along the route: tuning = frames 1-{cut} ({names[0]} .. {names[cut - 1]}), on which",
        f"every setting was chosen; test = frames {cut + 1}-{len(names)}, looked at",
        "only for this table.",
        "Right = within one frame of the true one. Sequence methods are causal (a query's",
        "answer uses it and earlier ones only). Descriptors: `plain`, the 32 x 16",
        "patch-normalised (8 x 8) thumbnail, SAD; `nordland-thumbnail` the same without the",
        "lower half (the ground) and the logo (the `nordland` preset until 2026-12-22);",
        "`nordland` (the preset since) XFeat's learned 64-d cells under the same masks (32 x 16",
        "from the frame at 256 x 128, cosine; its times include the network pass of each",
        "query). The paces use `nordland`. *Winter dark, fog, ...*: the winter frames made",
        "harder as `tools/place_stress.py` makes them for its checks (seed 0).",
        "Time: the whole run's localisation over the number of queries, on a",
        f"map of {cut} (tuning) or {len(names) - cut} (test) nodes (the shipped row's",
        "includes reading and decoding each winter file).",
        "",
        table(
            ("method", "top-1 tuning", "top-1 **test**", "ms per query (test)"),
            [
                (name, f"{a:.1%}", f"**{b:.1%}**", f"{ms:.2f}")
                for (name, a, _), (_, b, ms) in zip(rows["tuning"], rows["test"], strict=True)
            ],
        ),
        "",
        f"Defaults (`SequenceConfig()`): {cfg.method}, length {cfg.length}, enhancement window",
        f"±{cfg.enhance_window}, speeds {cfg.v_min}-{cfg.v_max} nodes per frame ({cfg.v_steps}),",
        f"pace change {cfg.pace_change}, relocalise {cfg.relocalise},",
        f"temperature {cfg.temperature}, query window {cfg.query_window}, same place below",
        f"{cfg.same_place}, route end `{cfg.route_end}`.",
        "",
        "### The shipped path's own count: right *and* in the map",
        "",
        'What `topo-nav localise --sequence` reports: an answer the filter calls "not in',
        'the map" has `node: null`, so it counts as wrong however near its best node was.',
        "Map = `map build --camera none --holistic nordland` (XFeat's cells) of the run's "
        "summer frames,",
        "the winter frames placed by `Localiser.localise_sequence`; the whole half is one",
        f"run on a map of all {len(names)} frames, each part a run on its own map. *now* =",
        "the map's own settings, `SequenceConfig()`: an answer is held in the map below",
        "`min_score` while the run stays locked and each frame backs the held node",
        f"(`hold_standout` {cfg.hold_standout:g}, `hold_near` {cfg.hold_near:g}: see the "
        "section on the Nordland settings",
        "chosen for the worst fold); *previous* = the same without the hold",
        "(`hold_standout=None`, what a map written before the hold loads with); *before* =",
        "the settings before `same_place` and `route_end` too (`same_place=0`,",
        '`route_end="stay"`); the thumbnail map (`--holistic nordland-thumbnail`, the',
        "descriptor until 2026-12-22) with its own settings, `SequenceConfig()`, and with",
        "the in-map hold of then (`hold_standout` 0.5, `hold_near` 1): what was shipped.",
        "",
        *cli_lines(runs, summer, winter),
        "",
        "### Not in the map (real negatives)",
        "",
        "Each part: a map of the summer frames of its first half; its first half's winter",
        "frames are positives, its second half's are negatives (places the map does not",
        f"hold). Threshold = the largest negative score of the tuning part: {threshold:.2f}",
        f"(`SequenceConfig.min_score` default {cfg.min_score}). The last rows try a",
        "candidate score, a probability: the log-odds of the filter's posterior mass within",
        "±k nodes of its best (`place_stress.mass_scores`), thresholds chosen the same way.",
        "",
        "| part | positives / negatives | negatives accepted | right answers accepted | "
        "accepted and wrong | median score negative / right |",
        "|---|---|---|---|---|---|",
        rejection_row("tuning", neg["tuning"], threshold),
        rejection_row("**test**", neg["test"], threshold),
        rejection_row("test, default min_score", neg["test"], cfg.min_score),
        *mass_rows(neg, cfg),
        "",
        tum_section(args.data / "tum-fr3-long-office"),
    ]
    bench.publish(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
