"""The settings ``bench_place_folds.py`` tries on Nordland, how its tables name them, and
the caches of descriptors and difference matrices its tables share."""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from topo_nav.mapping.holistic import (
    LOWER_HALF,
    NORDLAND_LOGO,
    PRESETS,
    HolisticConfig,
    difference_matrix,
    holistic_descriptors,
    textureless,
)
from topo_nav.mapping.sequence import (
    SequenceConfig,
    localise_differences,
    node_links,
    without_textureless,
)

if TYPE_CHECKING:
    from place_stress import Hold

MASKS = {"skyline+logo": (LOWER_HALF, NORDLAND_LOGO), "logo": (NORDLAND_LOGO,)}
#: The filter the grid varies: ``SequenceConfig``'s defaults without the query window,
#: same-place stretches, leaving at the route's end or the in-map hold (the defaults
#: before this benchmark chose them), which rows set themselves.
PLAIN = SequenceConfig(query_window=0, same_place=0.0, route_end="stay", hold_standout=None)
#: The shipped filter before ``same_place`` and ``route_end`` were chosen.
PREVIOUS = replace(PLAIN, query_window=30)
#: The previous default: today's filter without the in-map hold (``hold_standout``
#: None, what a map written before the hold loads with); ``score >= min_score`` alone.
UNHELD = replace(SequenceConfig(), hold_standout=None)


def grid() -> list[tuple[tuple[HolisticConfig, bool], SequenceConfig]]:
    """Descriptor (with the textureless rule) and filter settings tried."""
    hcs = [
        HolisticConfig(patch=patch, mask=MASKS["skyline+logo"], normalise=norm)
        for patch, norm in itertools.product((8, 16), ("zscore", "rank"))
    ]
    out = []
    for hc in [*hcs, PRESETS["nordland"]]:
        for window, temp, reloc in itertools.product((5, 10, 20), (1.0, 2.0, 4.0), (0.01, 0.03)):
            out.append(
                (
                    (hc, True),
                    replace(PLAIN, enhance_window=window, temperature=temp, relocalise=reloc),
                )
            )
    # The HMM's evidence: each state scored by its own speed's line, or each frame once.
    key = (PRESETS["nordland-thumbnail"], True)
    for window, temp, reloc in itertools.product((5, 10), (1.0, 2.0, 4.0), (0.01, 0.03)):
        sc = replace(PLAIN, enhance_window=window, temperature=temp, relocalise=reloc)
        out.append((key, replace(sc, emission="own-line")))
        if temp > 1.0:
            out.append((key, replace(sc, length=1, temperature=2.0 * temp)))
    # Differences standardised over past queries too (a hub node loses its pull), and
    # slow or standing states (v_min 0.25 or 0) with and without it.
    for qw, temp, reloc in itertools.product((10, 20, 30), (1.0, 2.0), (0.01, 0.03)):
        sc = replace(PLAIN, query_window=qw, temperature=temp, relocalise=reloc)
        out.append((key, sc))
    for (v_min, steps), qw, temp in itertools.product(((0.25, 8), (0.0, 9)), (0, 20), (1.0, 2.0)):
        out.append(
            (key, replace(PLAIN, v_min=v_min, v_steps=steps, query_window=qw, temperature=temp))
        )
    # The in-the-map decision on the query-window filter: consecutive nodes closer than
    # ``same_place`` are one place for the score, and belief may leave at the route's end;
    # on the thumbnail and on XFeat's cells (with the query window alone too).
    cells = (PRESETS["nordland"], True)
    out.append((cells, PREVIOUS))
    for k, level, end in itertools.product((key, cells), (0.0, 0.02, 0.05, 0.1), ("stay", "leave")):
        if level or end == "leave":
            out.append((k, replace(PREVIOUS, same_place=level, route_end=end)))
    return out


def filter_text(sc: SequenceConfig) -> str:
    """The filter settings of a table row."""
    extra = "" if sc.emission == "best-line" else f", {sc.emission} emission"
    extra += "" if sc.length == 10 else f", length {sc.length}"
    extra += f", query window {sc.query_window}" if sc.query_window else ""
    extra += "" if sc.v_min == 0.5 else f", speeds {sc.v_min:g}-{sc.v_max:g} ({sc.v_steps})"
    extra += f", same place < {sc.same_place:g}" if sc.same_place else ""
    extra += ", belief leaves at the route's end" if sc.route_end == "leave" else ""
    return (
        f"window ±{sc.enhance_window}, temperature {sc.temperature:g}, relocalise "
        f"{sc.relocalise:g}{extra}"
    )


#: The settings before this benchmark: chosen on frames 1-1073 as one part, no
#: textureless rule.
BEFORE = (
    (HolisticConfig(mask=MASKS["skyline+logo"]), False),
    replace(PLAIN, enhance_window=5, temperature=1.0, relocalise=0.01, min_score=7.5),
)


def describe(key: tuple[HolisticConfig, bool]) -> str:
    hc, rule = key
    mask = next(k for k, v in MASKS.items() if v == hc.mask)
    what = (
        f"XFeat cells {hc.width}x{hc.height} (from {8 * hc.width}x{8 * hc.height}), cosine"
        if hc.kind == "xfeat"
        else f"{hc.width}x{hc.height}, patch {hc.patch}, {hc.normalise}"
    )
    return f"{what}, mask {mask}" + ("" if rule else ", no textureless rule")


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


_DIFFS: dict = {}


def diff_of(desc: tuple, qs: slice, rs: slice) -> np.ndarray:
    """The difference matrix of winter frames ``qs`` against summer frames ``rs``, made
    once (the cache holds the descriptors, so their ids stay theirs)."""
    dw, ds, metric, rule = desc
    key = (id(dw), id(ds), rule, qs.start, qs.stop, rs.start, rs.stop)
    if key not in _DIFFS:
        d = difference_matrix(dw[qs], ds[rs], metric)
        d = without_textureless(d, textureless(dw[qs]), textureless(ds[rs])) if rule else d
        _DIFFS[key] = (d, dw, ds)
    return _DIFFS[key][0]


_LINKS: dict = {}


def links_of(desc: tuple, rs: slice) -> np.ndarray:
    """The differences between consecutive summer nodes ``rs`` (``sequence.node_links``)."""
    key = (id(desc[1]), rs.start, rs.stop)
    if key not in _LINKS:
        _LINKS[key] = node_links(desc[1][rs], desc[2])
    return _LINKS[key]


def right_in_map(desc, whole: slice, parts: list[slice], sc: SequenceConfig,
                 hold: Hold | None = None) -> list[float]:  # fmt: skip
    """Per fold, the CLI's count: answers right (within one frame) *and* in the map at
    ``sc.min_score`` (with ``hold``, ``place_stress.Hold.in_map``'s), of each fold's
    winter run on the map of every summer frame of ``whole``."""
    out = []
    for s in parts:
        diff = diff_of(desc, s, whole)
        ans = localise_differences(diff, sc, links_of(desc, whole))
        ok = np.abs(ans.node - np.arange(s.start - whole.start, s.stop - whole.start)) <= 1
        kept = ans.in_map if hold is None else hold.in_map(ans, diff, sc)
        out.append(float(np.mean(ok & kept)))
    return out
