"""Nordland settings that carry over: chosen on folds for the worst fold, reported apart.

A setting (holistic descriptor and sequence filter) is chosen by its *worst* fold: the
choosing part (frames 1 .. ``--tune`` of the route) is cut into ``--folds`` contiguous
stretches, each its own summer map with its own winter queries, and the setting with
the best worst-fold top-1 wins (ties: most right answers in the map). It is then
reported on the report part (the rest), cut into folds the same way. The "not in the
map" threshold is calibrated the same way (real negatives: each fold's second half
on a map of its first). Settings include XFeat's learned cells and the HMM's emissions.
Checks that never choose (``tools/place_stress.py``): recovery after a wrong start,
stressed winter frames (darker, lower contrast, noisier, fog, snow), a changed course
(stops, tunnels, a faster run), runs that leave the map, and candidates (evidence only
where a match stands out of its frame; hysteresis of the in-map answer by its score
alone); the shipped in-map hold, backed by each frame's own evidence, is chosen and
judged by ``tools/place_hold.py``, against the previous default without it.

    .venv/bin/python tools/bench_place_folds.py            # writes BENCHMARKS.md
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import place_hold  # noqa: E402
import place_stress as stress  # noqa: E402
from bench_place import DATA, load_nordland, top1  # noqa: E402
from place_folds_grid import (  # noqa: E402
    BEFORE,
    PLAIN,
    PREVIOUS,
    UNHELD,
    desc_of,
    describe,
    diff_of,
    filter_text,
    grid,
    links_of,
    right_in_map,
)

from tools.kit import Benchmark  # noqa: E402
from topo_nav.mapping.holistic import (  # noqa: E402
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

#: The hysteresis candidate (``place_stress.held``) at three score levels.
HOLDS = (stress.Hold(0.0), stress.Hold(2.0), stress.Hold(4.0))
TIE = 0.005  # worst-fold top-1 this close to the best counts as a tie (about one frame)


def folds(lo: int, hi: int, k: int) -> list[slice]:
    """``k`` contiguous stretches of frames ``lo .. hi - 1``."""
    edges = np.linspace(lo, hi, k + 1).round().astype(int)
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def locate(diff: np.ndarray, sc: SequenceConfig, level: float | None = None) -> np.ndarray:
    """Best node per query: the shipped filter, or with ``level`` the standout candidate."""
    if level is None:
        return localise_differences(diff, sc).node
    return stress.standout_nodes(diff, sc, level)


def fold_scores(desc, whole: slice, parts: list[slice], sc: SequenceConfig,
                level: float | None = None) -> list[float]:  # fmt: skip
    """Top-1 within one frame of each fold's winter run, from a cold start, on the map of
    every summer frame of ``whole``."""
    out = []
    for s in parts:
        diff = diff_of(desc, s, whole)
        out.append(top1(locate(diff, sc, level), np.arange(s.start, s.stop) - whole.start))
    return out


_NEGATIVES: dict = {}


def negatives(desc, parts: list[slice], sc: SequenceConfig) -> tuple[list, list, list]:
    """Per fold: scores of positives (first half's winter views on a map of its summer
    views), whether each is right, and scores of negatives (the second half's); made
    once for a descriptor, parts and filter."""
    key = (id(desc[0]), id(desc[1]), desc[3], tuple((s.start, s.stop) for s in parts), sc)
    if key not in _NEGATIVES:
        _NEGATIVES[key] = _negatives(desc, parts, sc)
    return _NEGATIVES[key]


def _negatives(desc, parts: list[slice], sc: SequenceConfig) -> tuple[list, list, list]:
    pos, right, neg = [], [], []
    for s in parts:
        mid = (s.start + s.stop) // 2
        m, links = slice(s.start, mid), links_of(desc, slice(s.start, mid))
        p = localise_differences(diff_of(desc, m, m), sc, links)
        n = localise_differences(diff_of(desc, slice(mid, s.stop), m), sc, links)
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


def fold_table(rows, cache: dict, parts) -> list[str]:
    """The settings table: choosing folds, right answers in the map, report folds."""
    choose, whole_c, report, whole_r = parts
    table = [
        "| setting | descriptor | filter | choosing folds: worst / mean | right in the map "
        "(choosing folds, own threshold) | report folds | report part, one run | right "
        "and in the map (`in_map`: min_score, and the hold where set): choosing folds / report "
        "folds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, hc, sc, f in rows:
        rep = fold_scores(cache[hc], whole_r, report, sc)
        whole = fold_scores(cache[hc], whole_r, [whole_r], sc)[0]
        thr = threshold(cache[hc], choose, whole_c, sc)[0]
        rim = (
            right_in_map(cache[hc], whole_c, choose, sc),
            right_in_map(cache[hc], whole_r, report, sc),
        )
        table.append(
            f"| {label} | {describe(hc)} | {filter_text(sc)} | {min(f):.1%} / {np.mean(f):.1%} | "
            f"{accepted(cache[hc], choose, sc, thr):.1%} at {thr:.2f} | "
            + ", ".join(f"{v:.1%}" for v in rep)
            + f" (worst **{min(rep):.1%}**) | {whole:.1%} | "
            + " / ".join(", ".join(f"{v:.1%}" for v in r) for r in rim)
            + f" ({sc.min_score:g}) |"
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


def recovery(desc, parts: list[slice], whole: slice, sc: SequenceConfig, wrong: int = 30,
             level: float | None = None) -> list:  # fmt: skip
    """Per fold: frames until the answer is right for 10 frames in a row, after the run
    starts with ``wrong`` winter frames of another place (half a fold further on)."""
    out = []
    d = diff_of(desc, whole, whole)
    for s in parts:
        n, lo = s.stop - s.start, s.start - whole.start
        first = np.array([lo + (n // 2 + i) % n for i in range(wrong)])
        nodes = locate(np.concatenate([d[first], d[lo : lo + n]]), sc, level)[wrong:]
        ok = np.abs(nodes - np.arange(lo, lo + n)) <= 1
        runs = np.flatnonzero(np.convolve(ok, np.ones(10), "valid") == 10)
        out.append(int(runs[0]) if runs.size else n)
    return out


def course_scores(desc, whole: slice, parts: list[slice], sc: SequenceConfig, kind: str,
                  level: float | None = None) -> list[float]:  # fmt: skip
    """Top-1 of each fold's winter run on a changed course (``place_stress.course``),
    on the map of every summer frame of ``whole``; a tunnel is black in both seasons."""
    out = []
    for s in parts:
        rows, dark = stress.course(s.stop - s.start, kind)
        diff = diff_of(desc, s, whole)
        if dark.any():  # black frames in both seasons, the textureless rule if the setting's
            dw, ds, metric, rule = desc
            dw, ds = dw[s].copy(), ds[whole].copy()
            dw[dark], ds[s.start - whole.start + np.flatnonzero(dark)] = 0.0, 0.0
            diff = difference_matrix(dw, ds, metric)
            diff = without_textureless(diff, textureless(dw), textureless(ds)) if rule else diff
        diff = diff[rows]
        out.append(top1(locate(diff, sc, level), rows + s.start - whole.start))
    return out


CHECKS = ("recovery", *stress.WEATHER, *stress.COURSE)


def check_lines(configs, cache: dict, winter, parts, seed: int) -> list[str]:
    """Recovery after a wrong start, stressed weather and a changed course, one line a
    setting ``(label, descriptor key, filter, standout level or None)``."""
    choose, whole_c, report, whole_r = parts
    lines, weathered = [], {}
    for label, key, sc, level in configs:
        rec = recovery(cache[key], choose, whole_c, sc, level=level)
        cells = [f"{max(rec)} ({', '.join(map(str, rec))})"]
        hc, rule = key
        for kind in (*stress.WEATHER, *stress.COURSE):
            if kind in stress.WEATHER:
                if (hc, kind) not in weathered:
                    rng = np.random.default_rng(seed)  # the same noise for every setting
                    hard = stress.weather(winter, kind, rng)
                    weathered[hc, kind] = holistic_descriptors(hard, hc)
                d = (weathered[hc, kind], cache[key][1], hc.metric, rule)
                f = fold_scores(d, whole_c, choose, sc, level=level)
                r = fold_scores(d, whole_r, report, sc, level=level)
            else:
                f = course_scores(cache[key], whole_c, choose, sc, kind, level)
                r = course_scores(cache[key], whole_r, report, sc, kind, level)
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
        "from the frame at 256 x 128, the same masks, cosine: the `nordland` preset since "
        "2026-12-22); HMM contrast window ±5/10/20, temperature 1/2/4, relocalise 0.01/0.03, "
        "length 10, the best line of any speed as a state's evidence; besides, on the "
        "`nordland-thumbnail` thumbnail (the `nordland` preset until 2026-12-22), window "
        "±5/10, temperature 1/2/4 and relocalise 0.01/0.03 "
        'with each state scored by its own speed\'s line (`emission="own-line"`) and, '
        "temperature 4/8, with each frame counted once (length 1); on it too, each node's "
        "enhanced differences standardised over its last 10/20/30 past queries as well "
        "(`query_window`: a hub node near every view loses its pull), temperature 1/2, "
        "relocalise 0.01/0.03, and slow (speeds 0.25-2, 8 of them) or standing (0-2, 9) "
        "states with query window 0/20, temperature 1/2; on the thumbnail and on XFeat's "
        "cells, query window 30 with consecutive nodes closer than 0/0.02/0.05/0.1 one place "
        "(`same_place`) and belief staying at or leaving the route's end; all with the "
        "textureless rule (an all-zero descriptor gives no "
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
        "Checks, never used to choose (`tools/place_stress.py`). Recovery: each choosing "
        "fold's run starts with 30 winter frames of another place (half a fold on), then its "
        "own; frames until the answer is right 10 frames in a row (worst, then per fold; a "
        "cold start on fold 1 includes the 17 black map frames). Weather on the winter "
        "frames against the same summer map: darker (gamma 2.2, half the light), lower "
        "contrast (35%), noisier (Gaussian, 8 grey levels), fog (20% of the contrast, noise "
        "3), snow (60% of the way to white, noise 3); seed 0. The run's course: the winter "
        f"train stands {stress.STOP_FRAMES} frames at 1/4, 1/2 and 3/4 of each fold (stops), "
        f"two tunnels of {stress.TUNNEL_FRAMES} frames black in both seasons from 1/3 and 2/3 "
        "(tunnels), "
        "every second winter frame (faster). Figures: worst choosing fold / worst report fold.",
        "",
        "| setting | recovery after a wrong start, frames | " + " | ".join(CHECKS[1:]) + " |",
        "|---|" + "---|" * len(CHECKS),
        *checks,
    ]


#: The standout candidate's settings tried: (level, temperature), window ±5.
STANDOUT = tuple(itertools.product((3.0, 3.5, 4.0, 5.0), (0.5, 1.0, 2.0)))


def standout_lines(desc, parts) -> tuple[list[str], tuple[SequenceConfig, float]]:
    """The candidate table (``place_stress.standout_evidence`` in the HMM) and the
    candidate chosen by its worst choosing fold (ties within TIE: the best mean)."""
    choose, whole_c, report, whole_r = parts
    found = []
    for level, temp in STANDOUT:
        sc = replace(PLAIN, temperature=temp)
        f = fold_scores(desc, whole_c, choose, sc, level=level)
        found.append((min(f), float(np.mean(f)), level, sc))
    top = max(r[0] for r in found)
    found.sort(key=lambda r: (r[0] < top - TIE, -r[1], -r[0]))
    lines = [
        "",
        "### A candidate: evidence only where a match stands out of its frame",
        "",
        "Each frame's line scores as a z-score against the frame's own (the mean and "
        "standard deviation over every node), and a node's evidence only what exceeds "
        "`level`: a frame whose best match is no better than chance leaves the belief as it "
        "is (`place_stress.standout_evidence`, the HMM otherwise the default). Chosen by "
        "the worst choosing fold among these, then reported; its checks are the last row "
        "above. It has no calibrated 'not in the map' threshold.",
        "",
        "| level, temperature | choosing folds: worst / mean | report folds | report part, "
        "one run |",
        "|---|---|---|---|",
    ]
    for k, (worst, mean, level, sc) in enumerate(found):
        rep = fold_scores(desc, whole_r, report, sc, level=level)
        one = fold_scores(desc, whole_r, [whole_r], sc, level=level)[0]
        lines.append(
            f"| {level:g}, {sc.temperature:g}" + (" (**chosen**)" if k == 0 else "")
            + f" | {worst:.1%} / {mean:.1%} | " + ", ".join(f"{v:.1%}" for v in rep)
            + f" (worst **{min(rep):.1%}**) | {one:.1%} |"
        )  # fmt: skip
    return lines, (found[0][3], found[0][2])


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
    whole_c, whole_r = slice(0, cut), slice(cut, len(names))
    results = []
    for key, sc in progress(grid(), label="settings"):
        d = desc_of(cache, key, summer, winter)
        f = fold_scores(d, whole_c, choose, sc)
        thr, safe = threshold(d, choose, whole_c, sc)
        results.append((min(f), float(np.mean(f)), key, sc, f, safe, accepted(d, choose, sc, thr)))
    # Safe first (on the whole choosing part no wrong answer outscores every negative),
    # then the best worst fold, where settings within TIE of the best tie and the one
    # that puts most right answers "in the map" at its own threshold wins; outside the
    # tie, the worst fold orders them.
    top = max(r[0] for r in results if r[5])
    results.sort(
        key=lambda r: (not r[5], r[0] < top - TIE, -r[6] * (r[0] >= top - TIE), -r[0], -r[1])
    )
    unsafe = sum(not r[5] for r in results)
    shipped = ((PRESETS["nordland"], True), SequenceConfig())  # XFeat's cells
    thumb = ((PRESETS["nordland-thumbnail"], True), SequenceConfig())  # until 2026-12-22
    # What was shipped until 2026-12-22: the thumbnail, the in-map hold at 0.5 / 1.
    old = (thumb[0], replace(SequenceConfig(), hold_standout=0.5, hold_near=1.0))
    previous = (thumb[0], PREVIOUS)
    prior = (thumb[0], UNHELD)  # the default before the in-map hold
    named = (("before", *BEFORE), ("earlier (no same place, belief stays at the end)",
             *previous), ("previous default (no in-map hold)", *prior), ("shipped", *shipped),
             ("thumbnail (the descriptor until 2026-12-22)", *thumb))  # fmt: skip
    fixed = {
        label: fold_scores(desc_of(cache, key, summer, winter), whole_c, choose, sc)
        for label, key, sc in named
    }
    rows = [
        ("before (no textureless rule, window ±5, temperature 1, min_score 7.5)", *BEFORE,
         fixed["before"]),
        ("earlier shipped (query window 30 alone)", *previous,
         fixed["earlier (no same place, belief stays at the end)"]),
        ("previous default (no in-map hold)", *prior,
         fixed["previous default (no in-map hold)"]),
        ("**shipped** (`nordland` preset: XFeat's cells, `SequenceConfig()`)", *shipped,
         fixed["shipped"]),
        ("`nordland-thumbnail` preset, `SequenceConfig()` (the descriptor until 2026-12-22)",
         *thumb, fixed["thumbnail (the descriptor until 2026-12-22)"]),
        ("shipped until 2026-12-22 (`nordland-thumbnail`, in-map hold 0.5 / 1)", *old,
         fixed["thumbnail (the descriptor until 2026-12-22)"]),  # the hold moves no node
    ]  # fmt: skip
    rows += [(f"chosen #{k + 1}", r[2], r[3], r[4]) for k, r in enumerate(results[:3])]
    checked_too = []
    for what, pick in (
        ("XFeat setting", lambda sc, hc: hc.kind == "xfeat"),
        ("own-line emission", lambda sc, hc: sc.emission == "own-line"),
        ("length-1 emission (each frame once)", lambda sc, hc: sc.length == 1),
        ("query window, speeds from 0.5", lambda sc, hc: sc.query_window and sc.v_min == 0.5),
        ("slow state (v_min 0.25)", lambda sc, hc: sc.v_min == 0.25),
        ("standing state (v_min 0)", lambda sc, hc: sc.v_min == 0.0),
    ):
        r = next(r for r in results if pick(r[3], r[2][0]))
        rows.append((f"best {what}" + (" (chosen #1)" if r is results[0] else " (not chosen)"),
                     r[2], r[3], r[4]))  # fmt: skip
        checked_too += [len(rows) - 1] if what != "XFeat setting" else []
    by_mean = max(results, key=lambda r: r[1])
    rows.append(("best mean over the folds (not chosen)", by_mean[2], by_mean[3], by_mean[4]))
    rows = [
        (label + ("" if calibrate(cache[key], [whole_c], sc)[1] else " (unsafe)"), key, sc, f)
        for label, key, sc, f in rows
    ]
    parts = (choose, whole_c, report, whole_r)
    table = fold_table(rows, cache, parts)
    first = ("chosen #1", *results[0][2:4])
    # The hold moves no score: a setting calibrates the same with and without it.
    scored = [n for n in named if n[2] != UNHELD]
    same_scores = (prior, (shipped[0], UNHELD))  # as a line of `scored`
    neg_lines = rejection_lines([*scored, *([first] if first[1:] not in same_scores else [])],
                                cache, parts)  # fmt: skip
    calibrated = replace(UNHELD, min_score=threshold(cache[prior[0]], choose, whole_c,
                                                     UNHELD)[0])  # fmt: skip
    leaving = [(*n, None) for n in named] + [("shipped until 2026-12-22", *old, None)] + [
        (f"previous default at its calibrated {calibrated.min_score:.2f}", prior[0],
         calibrated, None)
    ]  # fmt: skip
    every = slice(0, len(names))
    hold_lines, backed = place_hold.section(
        cache[shipped[0]], UNHELD, parts, every, f"the shipped one, {describe(shipped[0])}"
    )
    if backed != place_hold.CANDIDATE:
        print(f"the grid chose {backed.label()}, not the shipped hold", file=sys.stderr)
    leaving += [(f"previous default, {h.label()}", *prior, h) for h in HOLDS]
    rims = [" / ".join(", ".join(f"{v:.1%}" for v in right_in_map(cache[k], w, p, sc, h))
                       for p, w in ((choose, whole_c), (report, whole_r), ([every], every)))
            for _, k, sc, h in leaving]  # fmt: skip
    leave_lines = stress.leaving_lines(leaving, cache, parts, diff_of, links_of, rims)
    candidate, (sc_c, level) = standout_lines(cache[shipped[0]], parts)
    checked = [(label, key, sc, None) for label, key, sc in scored]  # the hold moves no node
    checked += [  # rows[6] is chosen #1
        (label, key, sc, None) for label, key, sc, _ in [rows[i] for i in (6, *checked_too)]
    ]
    label_c = f"standout candidate (level {level:g}, temperature {sc_c.temperature:g})"
    checks = check_lines([*checked, (label_c, shipped[0], sc_c, level)], cache, winter, parts, 0)
    courses = [(stress.course(s.stop - s.start, "stops")[0], s, w) for s, w in
               [(s, whole_c) for s in choose] + [(s, whole_r) for s in report]]  # fmt: skip

    def stop_runs(d: tuple) -> list:
        return [(diff_of(d, s, w)[r], r + s.start - w.start, links_of(d, w))
                for r, s, w in courses]  # fmt: skip

    runs, thumb_runs = stop_runs(cache[shipped[0]]), stop_runs(cache[thumb[0]])
    checks += ["", stress.stops_sentence(runs, shipped[1], "the shipped setting (XFeat's cells), "
                                         "in-map hold"),
               "", stress.stops_sentence(thumb_runs, thumb[1], "the thumbnail (the descriptor "
                                         "until 2026-12-22), in-map hold"),
               "", stress.stops_sentence(thumb_runs, old[1], "what was shipped until "
                                         "2026-12-22, the thumbnail with the in-map hold at "
                                         "0.5 / 1"),
               "", stress.stops_sentence(thumb_runs, UNHELD, "the previous default (thumbnail), "
                                         "no in-map hold"),
               "", stress.stops_sentence(thumb_runs, PREVIOUS, "the earlier setting (thumbnail), "
                                         "before same_place and route_end"), "",
               *stress.leaving_table(leave_lines)]  # fmt: skip
    if first[1] == shipped[0] and first[2] != UNHELD:
        checks += ["", stress.stops_sentence(runs, first[2], f"chosen #1, {filter_text(first[2])}")]
    print(f"{len(results)} settings in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    bench.publish(
        section(args, cut, choose, report, len(results), unsafe, table, neg_lines, checks)
        + candidate
        + hold_lines
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
