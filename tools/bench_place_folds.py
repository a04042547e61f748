"""Nordland settings that carry over: chosen on folds for the worst fold, reported apart.

Settings chosen on frames 1-1073 of the half of the route we have reached 99.6% on the
rest of it but 85.0% on the held-back second half: they did not carry over. Here a
setting (holistic descriptor and sequence filter) is chosen by its *worst* fold: the
choosing part (frames 1 .. ``--tune`` of the route) is cut into ``--folds`` contiguous
stretches, each its own summer map with its own winter queries, and the setting with
the best worst-fold top-1 wins (ties: the best mean). It is then reported on the report
part (the rest of the route), cut into folds the same way, which no choice looked at.
The "not in the map" threshold is calibrated the same way: on each choosing fold a map
of its first half, the winter views of its second half as real negatives; the
threshold is the largest negative score over the choosing folds.

The settings include XFeat's learned cells (the ``nordland-xfeat`` preset) beside the
SeqSLAM thumbnails, all with the textureless rule of ``sequence.without_textureless``.
Checks that never choose: recovery after a wrong start, the same settings on stressed
(darker, lower-contrast, noisier) winter frames, and the HMM's emission (the 10-frame
line score against each frame counted once).

    .venv/bin/python tools/bench_place_folds.py            # writes BENCHMARKS.md
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_place import DATA, load_nordland, top1  # noqa: E402

from tools.kit import Benchmark  # noqa: E402
from topo_nav.mapping.holistic import (  # noqa: E402
    LOWER_HALF,
    NORDLAND_LOGO,
    PRESETS,
    HolisticConfig,
    difference_matrix,
    holistic_descriptors,
    textureless,
)
from topo_nav.mapping.sequence import (  # noqa: E402
    SequenceConfig,
    localise_differences,
    without_textureless,
)
from topo_nav.progress import progress  # noqa: E402

MASKS = {"skyline+logo": (LOWER_HALF, NORDLAND_LOGO), "logo": (NORDLAND_LOGO,)}
TIE = 0.005  # worst-fold top-1 this close to the best counts as a tie (about one frame)


def grid() -> list[tuple[tuple[HolisticConfig, bool], SequenceConfig]]:
    """Descriptor (with the textureless rule) and filter settings tried."""
    hcs = [
        HolisticConfig(patch=patch, mask=MASKS["skyline+logo"], normalise=norm)
        for patch, norm in itertools.product((8, 16), ("zscore", "rank"))
    ]
    out = []
    for hc in [*hcs, PRESETS["nordland-xfeat"]]:
        for window, temp, reloc in itertools.product((5, 10, 20), (1.0, 2.0, 4.0), (0.01, 0.03)):
            out.append(
                (
                    (hc, True),
                    SequenceConfig(enhance_window=window, temperature=temp, relocalise=reloc),
                )
            )
    return out


#: The settings before this benchmark: chosen on frames 1-1073 as one part, no
#: textureless rule.
BEFORE = (
    (HolisticConfig(mask=MASKS["skyline+logo"]), False),
    SequenceConfig(enhance_window=5, temperature=1.0, relocalise=0.01, min_score=7.5),
)


def desc_of(cache: dict, key: tuple[HolisticConfig, bool], summer, winter) -> tuple:
    """Winter and summer descriptors of ``key = (config, textureless rule)``, made once:
    ``(winter, summer, metric, rule)``."""
    if key not in cache:
        hc, rule = key
        base = next((v for k, v in cache.items() if k[0] == hc), None)
        dw, ds = (
            base[:2]
            if base
            else (holistic_descriptors(winter, hc), holistic_descriptors(summer, hc))
        )
        cache[key] = (dw, ds, hc.metric, rule)
    return cache[key]


def diff_of(desc: tuple, qs: slice, rs: slice) -> np.ndarray:
    """The difference matrix of winter frames ``qs`` against summer frames ``rs``."""
    dw, ds, metric, rule = desc
    d = difference_matrix(dw[qs], ds[rs], metric)
    return without_textureless(d, textureless(dw[qs]), textureless(ds[rs])) if rule else d


def folds(lo: int, hi: int, k: int) -> list[slice]:
    """``k`` contiguous stretches of frames ``lo .. hi - 1``."""
    edges = np.linspace(lo, hi, k + 1).round().astype(int)
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def describe(key: tuple[HolisticConfig, bool]) -> str:
    hc, rule = key
    mask = next(k for k, v in MASKS.items() if v == hc.mask)
    what = (
        f"XFeat cells {hc.width}x{hc.height} (from {8 * hc.width}x{8 * hc.height}), cosine"
        if hc.kind == "xfeat"
        else f"{hc.width}x{hc.height}, patch {hc.patch}, {hc.normalise}"
    )
    return f"{what}, mask {mask}" + ("" if rule else ", no textureless rule")


def fold_scores(desc, whole: slice, parts: list[slice], sc: SequenceConfig, diffs: dict):
    """Top-1 within one frame of each fold's winter run, from a cold start, on the map of
    every summer frame of ``whole`` (``diffs`` caches the difference matrices)."""
    out = []
    for s in parts:
        key = (id(desc[0]), desc[3], s.start, s.stop, whole.start, whole.stop)
        if key not in diffs:
            diffs[key] = diff_of(desc, s, whole)
        ans = localise_differences(diffs[key], sc)
        out.append(top1(ans.node, np.arange(s.start, s.stop) - whole.start))
    return out


def negatives(desc, parts: list[slice], sc: SequenceConfig) -> tuple[list, list, list]:
    """Per fold: scores of positives (first half's winter views on a map of its summer
    views), whether each is right, and scores of negatives (the second half's)."""
    pos, right, neg = [], [], []
    for s in parts:
        mid = (s.start + s.stop) // 2
        p = localise_differences(diff_of(desc, slice(s.start, mid), slice(s.start, mid)), sc)
        n = localise_differences(diff_of(desc, slice(mid, s.stop), slice(s.start, mid)), sc)
        pos.append(p.score)
        right.append(np.abs(p.node - np.arange(mid - s.start)) <= 1)
        neg.append(n.score)
    return pos, right, neg


def calibrate(desc, parts: list[slice], sc: SequenceConfig) -> tuple[float, bool]:
    """The "not in the map" threshold on ``parts`` (each fold, and the whole choosing
    part): just above the largest score of a real negative or of a wrong answer; and
    whether it is safe there, every wrong answer scoring below some negative."""
    pos, right, neg = (np.concatenate(v) for v in negatives(desc, parts, sc))
    wrong = float(pos[~right].max(initial=-np.inf))
    return float(np.nextafter(max(float(neg.max()), wrong), np.inf)), wrong < float(neg.max())


def threshold(desc, choose: list[slice], whole: slice, sc: SequenceConfig) -> tuple[float, bool]:
    """The calibrated threshold over the choosing folds and the whole choosing part, and
    whether the whole part is safe."""
    a, _ = calibrate(desc, choose, sc)
    b, safe = calibrate(desc, [whole], sc)
    return max(a, b), safe


def accepted(desc, parts: list[slice], sc: SequenceConfig, thr: float) -> float:
    """Share of the right answers put "in the map" at ``thr`` on the folds' positives."""
    pos, right, _ = (np.concatenate(v) for v in negatives(desc, parts, sc))
    return float(np.mean((pos >= thr) & right) / max(np.mean(right), 1e-9))


def fold_table(rows, cache: dict, diffs: dict, parts) -> list[str]:
    """The settings table: choosing folds, right answers in the map, report folds."""
    choose, whole_c, report, whole_r = parts
    table = [
        "| setting | descriptor | filter | choosing folds: worst / mean | right in the map "
        "(choosing folds, own threshold) | report folds | report part, one run |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, hc, sc, f in rows:
        rep = fold_scores(cache[hc], whole_r, report, sc, diffs)
        whole = fold_scores(cache[hc], whole_r, [whole_r], sc, diffs)[0]
        thr = threshold(cache[hc], choose, whole_c, sc)[0]
        table.append(
            f"| {label} | {describe(hc)} | window ±{sc.enhance_window}, temperature "
            f"{sc.temperature:g}, relocalise {sc.relocalise:g} | {min(f):.1%} / {np.mean(f):.1%} | "
            f"{accepted(cache[hc], choose, sc, thr):.1%} at {thr:.2f} | "
            + ", ".join(f"{v:.1%}" for v in rep)
            + f" (worst **{min(rep):.1%}**) | {whole:.1%} |"
        )
    return table


def rejection_lines(configs, cache: dict, parts) -> list[str]:
    """The "not in the map" rows: calibrated threshold, negatives and answers accepted."""
    choose, whole_c, report, whole_r = parts
    neg_lines = []
    for label, hc, sc in configs:
        d = cache[hc]
        thr = threshold(d, choose, whole_c, sc)[0]
        rows_n = []
        for part in (choose, [whole_c], report, [whole_r]):
            p, r, n = (np.concatenate(v) for v in negatives(d, part, sc))
            acc = p >= thr
            rows_n.append((np.mean(n >= thr), np.mean(acc & r) / max(np.mean(r), 1e-9),
                           int(np.sum(acc & ~r))))  # fmt: skip
        cells = [" / ".join(fmt(v[k]) for v in rows_n) for k, fmt in
                 enumerate((lambda x: f"{x:.1%}", lambda x: f"{x:.1%}", str))]  # fmt: skip
        neg_lines.append(f"| {label} | {thr:.2f} | " + " | ".join(cells) + " |")
    return neg_lines


def stress(winter: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    """A harder copy of the winter frames (a check of how a setting degrades, never used
    to choose): ``dark`` (gamma 2.2, half the light), ``low contrast`` (35% of it) or
    ``noisy`` (Gaussian, 8 grey levels)."""
    x = winter.astype(np.float64)
    if kind == "dark":
        x = 255.0 * (x / 255.0) ** 2.2 * 0.5
    elif kind == "low contrast":
        m = x.mean(axis=(1, 2, 3), keepdims=True)
        x = m + 0.35 * (x - m)
    else:
        x = x + rng.normal(0.0, 8.0, x.shape)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def recovery(desc, parts: list[slice], whole: slice, sc: SequenceConfig, wrong: int = 30) -> list:
    """Per fold: frames until the answer is right for 10 frames in a row, after the run
    starts with ``wrong`` winter frames of another place (half a fold further on)."""
    out = []
    for s in parts:
        n = s.stop - s.start
        first = [s.start + (n // 2 + i) % n for i in range(wrong)]
        d = diff_of(desc, slice(whole.start, whole.stop), whole)
        d = np.concatenate(
            [d[np.array(first) - whole.start], d[s.start - whole.start : s.stop - whole.start]]
        )
        ok = (
            np.abs(
                localise_differences(d, sc).node[wrong:] - np.arange(s.start, s.stop) + whole.start
            )
            <= 1
        )
        runs = np.flatnonzero(np.convolve(ok, np.ones(10), "valid") == 10)
        out.append(int(runs[0]) if runs.size else n)
    return out


def check_lines(configs, cache: dict, summer, winter, parts, seed: int) -> list[str]:
    """Recovery after a wrong start and the stressed-winter check, one line a setting."""
    choose, whole_c, report, whole_r = parts
    lines = []
    for label, key, sc in configs:
        rec = recovery(cache[key], choose, whole_c, sc)
        cells = [f"{max(rec)} ({', '.join(map(str, rec))})"]
        for kind in ("dark", "low contrast", "noisy"):
            hc, rule = key
            rng = np.random.default_rng(seed)  # the same noise for every setting
            dw = holistic_descriptors(stress(winter, kind, rng), hc)
            d = (dw, cache[key][1], hc.metric, rule)
            f = fold_scores(d, whole_c, choose, sc, {})
            r = fold_scores(d, whole_r, report, sc, {})
            cells.append(f"{min(f):.1%} / {min(r):.1%}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def section(args, cut, choose, report, n, unsafe, table, neg_lines, checks) -> list[str]:
    """The BENCHMARKS.md section."""
    return [
        "## Nordland settings chosen for the worst fold (issue 19 item 4)",
        "",
        f"Choosing part: frames 1-{cut} in {args.folds} folds "
        f"({', '.join(f'{s.start + 1}-{s.stop}' for s in choose)}); report part: frames "
        f"{cut + 1}-{report[-1].stop} in {args.report_folds} folds "
        f"({', '.join(f'{s.start + 1}-{s.stop}' for s in report)}), which the choice did "
        "not look at (the earlier `place` table did show this part's figures for today's "
        "defaults). Each fold's winter frames are one run from a cold start (no belief "
        "carried in) on a map of every summer frame of its part (1073 or 715 nodes), "
        "so a fold pays for locking on and for any stretch where it loses track; right "
        f"= within one frame. {n} settings: 32 x 16 thumbnail without the ground and logo, "
        "patch 8/16, z-score or rank normalisation, or XFeat's dense 64-d cells (32 x 16 "
        "from the frame at 256 x 128, the same masks, cosine: the `nordland-xfeat` "
        "preset); HMM contrast window ±5/10/20, temperature 1/2/4, relocalise 0.01/0.03, "
        "length 10; all with the textureless rule (an all-zero descriptor gives no "
        "evidence: `sequence.without_textureless`; the summer frames 1-17 are black). "
        "Chosen = safe (on a map of the first half of the whole choosing part, no wrong "
        f"answer scores above every real negative: {unsafe} settings were not), then the "
        f"best worst fold (within {TIE:.1%} is a tie, won by the setting that accepts "
        "most right answers as in the map at its own calibrated threshold), then best mean.",
        "",
        *table,
        "",
        "Not in the map, calibrated the same way: on each fold, and on the whole part, a "
        "map of its first half's summer views, its first half's winter views as "
        "positives and its second half's as real negatives; threshold = just above the "
        "largest score of a negative or of a wrong answer over the choosing folds and the "
        "whole choosing part (an answer in the map must be right). Figures: choosing "
        "folds / whole choosing part / report folds / whole report part.",
        "",
        "| setting | threshold | negatives accepted | right answers accepted | "
        "accepted and wrong |",
        "|---|---|---|---|---|",
        *neg_lines,
        "",
        "Checks, never used to choose. Recovery: each choosing fold's run starts with 30 "
        "winter frames of another place (half a fold on), then its own; frames until the "
        "answer is right 10 frames in a row (worst, then per fold; a cold start on fold 1 "
        "includes the 17 black map frames). Stressed winter: the winter frames made darker "
        "(gamma 2.2, half the light), of lower contrast (35%) or noisier (Gaussian, 8 grey "
        "levels, seed 0) against the same summer map: worst choosing fold / worst report fold.",
        "",
        "| setting | recovery after a wrong start, frames | dark | low contrast | noisy |",
        "|---|---|---|---|---|",
        *checks,
    ]


#: Emissions of the route HMM tried beside the default's 10-frame line score: one frame
#: alone (each frame's evidence counted once) at several temperatures, and shorter lines.
EMISSIONS = ((10, 1.0), (1, 1.0), (1, 2.0), (1, 4.0), (1, 8.0), (3, 2.0), (5, 2.0))


def emission_lines(desc, parts) -> list[str]:
    """The emission table: folds and recovery for each (length, temperature)."""
    choose, whole_c, report, whole_r = parts
    lines = [
        "",
        "### The HMM's emission: a 10-frame line score, or each frame once",
        "",
        "The default emission is the SeqSLAM score of a 10-frame line ending at the node, "
        "so consecutive frames share 9 of their 10 terms and the filter counts each frame's "
        "evidence about ten times; length 1 counts it once (the textbook HMM), the "
        "temperature then sets how sharp one frame's evidence is. `nordland` preset, "
        "textureless rule, every other setting the default; recovery as above.",
        "",
        "| emission | choosing folds: worst / mean | report folds: worst / mean | "
        "recovery after a wrong start, frames |",
        "|---|---|---|---|",
    ]
    for length, temp in EMISSIONS:
        sc = SequenceConfig(length=length, temperature=temp)
        f = fold_scores(desc, whole_c, choose, sc, {})
        r = fold_scores(desc, whole_r, report, sc, {})
        rec = recovery(desc, choose, whole_c, sc)
        lines.append(
            f"| length {length}, temperature {temp:g}"
            + (" (default)" if sc == SequenceConfig() else "")
            + f" | {min(f):.1%} / {np.mean(f):.1%} | {min(r):.1%} / {np.mean(r):.1%} | "
            f"{max(rec)} ({', '.join(map(str, rec))}) |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data directory")
    ap.add_argument("--tune", type=float, default=0.6, help="route fraction chosen on")
    ap.add_argument("--folds", type=int, default=4, help="folds of the choosing part")
    ap.add_argument("--report-folds", type=int, default=3, help="folds of the report part")
    args = bench.parse(argv)
    t0 = time.perf_counter()
    names, summer, winter = load_nordland(args.data / "nordland-64x32")
    cut = round(args.tune * len(names))
    choose, report = folds(0, cut, args.folds), folds(cut, len(names), args.report_folds)
    cache: dict[tuple[HolisticConfig, bool], tuple] = {}
    diffs: dict = {}
    whole_c, whole_r = slice(0, cut), slice(cut, len(names))
    results = []
    for key, sc in progress(grid(), label="settings"):
        d = desc_of(cache, key, summer, winter)
        f = fold_scores(d, whole_c, choose, sc, diffs)
        thr, safe = threshold(d, choose, whole_c, sc)
        results.append((min(f), float(np.mean(f)), key, sc, f, safe, accepted(d, choose, sc, thr)))
    # Safe first (on the whole choosing part no wrong answer outscores every negative),
    # then the best worst fold, where settings within TIE of the best tie and the one
    # that puts most right answers "in the map" at its own threshold wins.
    top = max(r[0] for r in results if r[5])
    results.sort(key=lambda r: (not r[5], r[0] < top - TIE, -r[6], -r[0], -r[1]))
    unsafe = sum(not r[5] for r in results)
    shipped = ((PRESETS["nordland"], True), SequenceConfig())
    xfeat = ((PRESETS["nordland-xfeat"], True), SequenceConfig())
    named = (("before", *BEFORE), ("shipped", *shipped), ("learned (XFeat cells)", *xfeat))
    fixed = {
        label: fold_scores(desc_of(cache, key, summer, winter), whole_c, choose, sc, diffs)
        for label, key, sc in named
    }
    rows = [
        ("before (no textureless rule, window ±5, temperature 1, min_score 7.5)", *BEFORE,
         fixed["before"]),
        ("**shipped** (`nordland` preset, `SequenceConfig()`)", *shipped, fixed["shipped"]),
        ("`nordland-xfeat` preset, `SequenceConfig()`", *xfeat, fixed["learned (XFeat cells)"]),
    ]  # fmt: skip
    rows += [(f"chosen #{k + 1}", r[2], r[3], r[4]) for k, r in enumerate(results[:3])]
    best_xf = next(r for r in results if r[2][0].kind == "xfeat")
    rows.append(("best XFeat setting (not chosen)", best_xf[2], best_xf[3], best_xf[4]))
    by_mean = max(results, key=lambda r: r[1])
    rows.append(("best mean over the folds (not chosen)", by_mean[2], by_mean[3], by_mean[4]))
    rows = [
        (label + ("" if calibrate(cache[key], [whole_c], sc)[1] else " (unsafe)"), key, sc, f)
        for label, key, sc, f in rows
    ]
    parts = (choose, whole_c, report, whole_r)
    table = fold_table(rows, cache, diffs, parts)
    neg_lines = rejection_lines(named, cache, parts)
    checks = check_lines(named, cache, summer, winter, parts, 0)
    emission = emission_lines(cache[shipped[0]], parts)
    print(f"{len(results)} settings in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    bench.publish(
        section(args, cut, choose, report, len(results), unsafe, table, neg_lines, checks)
        + emission
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
