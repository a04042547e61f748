"""The settings ``bench_place_folds.py`` tries on Nordland, and how its tables name them."""

from __future__ import annotations

import itertools
from dataclasses import replace

from topo_nav.mapping.holistic import (
    LOWER_HALF,
    NORDLAND_LOGO,
    PRESETS,
    HolisticConfig,
    holistic_descriptors,
)
from topo_nav.mapping.sequence import SequenceConfig

MASKS = {"skyline+logo": (LOWER_HALF, NORDLAND_LOGO), "logo": (NORDLAND_LOGO,)}
#: The filter the grid varies: ``SequenceConfig``'s defaults without the query window,
#: same-place stretches or leaving at the route's end (the defaults before this benchmark
#: chose them), which rows set themselves.
PLAIN = SequenceConfig(query_window=0, same_place=0.0, route_end="stay")
#: The shipped filter before ``same_place`` and ``route_end`` were chosen.
PREVIOUS = replace(PLAIN, query_window=30)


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
                    replace(PLAIN, enhance_window=window, temperature=temp, relocalise=reloc),
                )
            )
    # The HMM's evidence: each state scored by its own speed's line, or each frame once.
    key = (PRESETS["nordland"], True)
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
    # ``same_place`` are one place for the score, and belief may leave at the route's end.
    for level, end in itertools.product((0.0, 0.02, 0.05, 0.1), ("stay", "leave")):
        if level or end == "leave":
            out.append((key, replace(PREVIOUS, same_place=level, route_end=end)))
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
