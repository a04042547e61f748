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
)
from topo_nav.mapping.sequence import SequenceConfig, localise_differences  # noqa: E402

MASKS = {"skyline+logo": (LOWER_HALF, NORDLAND_LOGO), "logo": (NORDLAND_LOGO,)}
TIE = 0.005  # worst-fold top-1 this close to the best counts as a tie (about one frame)


def grid() -> list[tuple[HolisticConfig, SequenceConfig]]:
    """Descriptor and filter settings tried."""
    out = []
    for patch, norm in itertools.product((8, 16), ("zscore", "rank")):
        hc = HolisticConfig(patch=patch, mask=MASKS["skyline+logo"], normalise=norm)
        for window, temp, reloc in itertools.product((5, 10, 20), (1.0, 2.0, 4.0), (0.01, 0.03)):
            out.append(
                (hc, SequenceConfig(enhance_window=window, temperature=temp, relocalise=reloc))
            )
    return out


#: The settings before this benchmark: chosen on frames 1-1073 as one part.
BEFORE = (
    HolisticConfig(mask=MASKS["skyline+logo"]),
    SequenceConfig(enhance_window=5, temperature=1.0, relocalise=0.01, min_score=7.5),
)


def desc_of(cache: dict, hc: HolisticConfig, summer, winter) -> tuple:
    """Winter and summer descriptors of ``hc``, computed once."""
    if hc not in cache:
        cache[hc] = (holistic_descriptors(winter, hc), holistic_descriptors(summer, hc))
    return cache[hc]


def folds(lo: int, hi: int, k: int) -> list[slice]:
    """``k`` contiguous stretches of frames ``lo .. hi - 1``."""
    edges = np.linspace(lo, hi, k + 1).round().astype(int)
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def describe(hc: HolisticConfig) -> str:
    mask = next(k for k, v in MASKS.items() if v == hc.mask)
    return f"{hc.width}x{hc.height}, patch {hc.patch}, {hc.normalise}, mask {mask}"


def fold_scores(desc, whole: slice, parts: list[slice], sc: SequenceConfig, diffs: dict):
    """Top-1 within one frame of each fold's winter run, from a cold start, on the map of
    every summer frame of ``whole`` (``diffs`` caches the difference matrices)."""
    dw, ds = desc
    out = []
    for s in parts:
        key = (id(dw), s.start, s.stop, whole.start, whole.stop)
        if key not in diffs:
            diffs[key] = difference_matrix(dw[s], ds[whole])
        ans = localise_differences(diffs[key], sc)
        out.append(top1(ans.node, np.arange(s.start, s.stop) - whole.start))
    return out


def negatives(desc, parts: list[slice], sc: SequenceConfig) -> tuple[list, list, list]:
    """Per fold: scores of positives (first half's winter views on a map of its summer
    views), whether each is right, and scores of negatives (the second half's)."""
    dw, ds = desc
    pos, right, neg = [], [], []
    for s in parts:
        mid = (s.start + s.stop) // 2
        p = localise_differences(difference_matrix(dw[s.start : mid], ds[s.start : mid]), sc)
        n = localise_differences(difference_matrix(dw[mid : s.stop], ds[s.start : mid]), sc)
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
    cache: dict[HolisticConfig, tuple] = {}
    diffs: dict = {}
    whole_c, whole_r = slice(0, cut), slice(cut, len(names))
    results = []
    for hc, sc in grid():
        d = desc_of(cache, hc, summer, winter)
        f = fold_scores(d, whole_c, choose, sc, diffs)
        thr, safe = threshold(d, choose, whole_c, sc)
        results.append((min(f), float(np.mean(f)), hc, sc, f, safe, accepted(d, choose, sc, thr)))
    # Safe first (on the whole choosing part no wrong answer outscores every negative),
    # then the best worst fold, where settings within TIE of the best tie and the one
    # that puts most right answers "in the map" at its own threshold wins.
    top = max(r[0] for r in results if r[5])
    results.sort(key=lambda r: (not r[5], r[0] < top - TIE, -r[6], -r[0], -r[1]))
    unsafe = sum(not r[5] for r in results)
    shipped_h, shipped_s = PRESETS["nordland"], SequenceConfig()
    before = {
        label: fold_scores(desc_of(cache, hc, summer, winter), whole_c, choose, sc, diffs)
        for label, hc, sc in (("before", *BEFORE), ("shipped", shipped_h, shipped_s))
    }
    rows = [
        ("before (window ±5, temperature 1, min_score 7.5)", *BEFORE, before["before"]),
        ("**shipped** (`nordland` preset, `SequenceConfig()`)", shipped_h, shipped_s,
         before["shipped"]),
    ]  # fmt: skip
    rows += [(f"chosen #{k + 1}", r[2], r[3], r[4]) for k, r in enumerate(results[:3])]
    by_mean = max(results, key=lambda r: r[1])
    rows.append(("best mean over the folds (not chosen)", by_mean[2], by_mean[3], by_mean[4]))
    rows = [
        (label + ("" if calibrate(cache[hc], [whole_c], sc)[1] else " (unsafe)"), hc, sc, f)
        for label, hc, sc, f in rows
    ]
    parts = (choose, whole_c, report, whole_r)
    table = fold_table(rows, cache, diffs, parts)
    configs = (("before", *BEFORE), ("shipped", shipped_h, shipped_s))
    neg_lines = rejection_lines(configs, cache, parts)
    print(f"{len(results)} settings in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    bench.publish(
        [
            "## Nordland settings chosen for the worst fold (issue 19 item 4)",
            "",
            f"Choosing part: frames 1-{cut} in {args.folds} folds "
            f"({', '.join(f'{s.start + 1}-{s.stop}' for s in choose)}); report part: frames "
            f"{cut + 1}-{len(names)} in {args.report_folds} folds "
            f"({', '.join(f'{s.start + 1}-{s.stop}' for s in report)}), which the choice did "
            "not look at (the earlier `place` table did show this part's figures for today's "
            "defaults). Each fold's winter frames are one run from a cold start (no belief "
            "carried in) on a map of every summer frame of its part (1073 or 715 nodes), "
            "so a fold pays for locking on and for any stretch where it loses track; right "
            f"= within one frame. {len(results)} settings: 32 x 16 thumbnail without the "
            "ground and logo, patch 8/16, z-score or rank normalisation; HMM contrast "
            "window ±5/10/20, temperature 1/2/4, relocalise 0.01/0.03, length 10. Chosen = "
            "safe (on a map of the first half of the whole choosing part, no wrong answer "
            f"scores above every real negative: {unsafe} settings were not), then the "
            f"best worst fold (within {TIE:.1%} is a tie, won by the setting that accepts "
            "most right answers as in the map at its own calibrated threshold), "
            "then best mean.",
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
        ]
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
