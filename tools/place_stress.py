"""Stressed Nordland runs for ``bench_place_folds.py``: checks of how a setting degrades.

What the held-back half of the route may hold and ours holds little of, made from our
frames: weather on the winter frames (darker, lower contrast, noisier, fog, more snow),
the run's course (the winter train standing at a station, long tunnels, a faster run)
and a run that leaves the map (past the map's last node, or frames of another place
spliced in mid-run). They check settings; nothing here chooses one. Beside them, the
in-map rules they check: hysteresis held by the score alone (:func:`held`) or by each
frame's own evidence as well (:class:`Hold`, ``topo_nav.mapping.hold``: the shipped one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from topo_nav.mapping.hold import frame_backing
from topo_nav.mapping.hold import held as hold_flags
from topo_nav.mapping.sequence import (
    SequenceConfig,
    SequenceMatch,
    enhance_contrast,
    enhanced_differences,
    hmm_scores,
    line_scores,
    localise_differences,
)

#: Weather on the winter frames, the names :func:`weather` takes.
WEATHER = ("dark", "low contrast", "noisy", "fog", "snow")
#: Changes of the run's course, the names :func:`course` takes.
COURSE = ("stops", "tunnels", "faster")
STOP_FRAMES = 20  # frames the winter train stands at each of three places of a fold
TUNNEL_FRAMES = 40  # black frames of each of two tunnels of a fold, in both seasons


def weather(winter: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    """A harder copy of the winter frames ``(N, h, w, 3)`` uint8: ``dark`` (gamma 2.2,
    half the light), ``low contrast`` (35% of it), ``noisy`` (Gaussian, 8 grey levels),
    ``fog`` (20% of the contrast and noise of 3 grey levels) or ``snow`` (60% of the way
    to white, noise of 3 grey levels)."""
    if kind not in WEATHER:
        raise ValueError(f"weather must be one of {WEATHER}, got {kind!r}")
    x = winter.astype(np.float64)
    mean = x.mean(axis=(1, 2, 3), keepdims=True)
    if kind == "dark":
        x = 255.0 * (x / 255.0) ** 2.2 * 0.5
    elif kind == "low contrast":
        x = mean + 0.35 * (x - mean)
    elif kind == "noisy":
        x = x + rng.normal(0.0, 8.0, x.shape)
    elif kind == "fog":
        x = mean + 0.2 * (x - mean) + rng.normal(0.0, 3.0, x.shape)
    else:
        x = 255.0 - 0.4 * (255.0 - x) + rng.normal(0.0, 3.0, x.shape)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def course(n: int, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """A changed course over a fold of ``n`` frames: ``(rows, dark)``, the winter frame
    (index into the fold) the run sees at each step, and the fold's frames that are
    black in both seasons (a tunnel).

    ``stops``: the run stands ``STOP_FRAMES`` frames at 1/4, 1/2 and 3/4 of the fold
    (the summer run did not); ``tunnels``: ``TUNNEL_FRAMES`` black frames from 1/3 and
    2/3; ``faster``: every second frame (twice the summer run's speed).
    """
    if kind not in COURSE:
        raise ValueError(f"course must be one of {COURSE}, got {kind!r}")
    frames = np.arange(n)
    dark = np.zeros(n, dtype=bool)
    if kind == "stops":
        reps = np.where(np.isin(frames, (n // 4, n // 2, 3 * n // 4)), STOP_FRAMES, 1)
        return np.repeat(frames, reps), dark
    if kind == "faster":
        return frames[::2], dark
    for start in (n // 3, 2 * n // 3):
        dark[start : start + TUNNEL_FRAMES] = True
    return frames, dark


def standout_evidence(cost: np.ndarray, level: float) -> np.ndarray:
    """An HMM emission ``(Q, N)`` (lower is likelier) that gives a node evidence only as
    far as its line score stands out of its frame's others: ``-max(0, z - level)`` with
    ``z`` the node's score below the frame's mean in the frame's standard deviations,
    so a frame whose best match is no better than chance leaves the belief as it is."""
    mean, sd = cost.mean(axis=1, keepdims=True), cost.std(axis=1, keepdims=True)
    return -np.maximum(0.0, (mean - cost) / np.maximum(sd, 1e-12) - level)


def standout_nodes(diff: np.ndarray, sc: SequenceConfig, level: float) -> np.ndarray:
    """Best node per query ``(Q,)`` of the route HMM with :func:`standout_evidence`
    in place of the line score (the candidate measured in ``bench_place_folds.py``)."""
    cost = line_scores(enhance_contrast(diff, sc.enhance_window), sc)
    return np.argmin(hmm_scores(standout_evidence(cost, level), sc), axis=1)


def mass_scores(diff: np.ndarray, sc: SequenceConfig, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The candidate score as a probability: best node per query ``(Q,)`` of the route HMM
    and the log-odds of the posterior mass within ``k`` nodes of it (``log(m / (1 - m))``;
    the relocalisation floor spread over the other nodes keeps ``1 - m`` above zero)."""
    post = np.exp(-hmm_scores(line_scores(enhanced_differences(diff, sc), sc), sc))
    node = post.argmax(axis=1)
    cum = np.concatenate([np.zeros((post.shape[0], 1)), np.cumsum(post, axis=1)], axis=1)
    rows = np.arange(post.shape[0])
    lo, hi = np.maximum(node - k, 0), np.minimum(node + k + 1, post.shape[1])
    m = np.clip((cum[rows, hi] - cum[rows, lo]) / cum[:, -1], 1e-300, 1.0 - 1e-16)
    return node, np.log(m) - np.log1p(-m)


def lost_stretches(
    diff: np.ndarray,
    truth: np.ndarray,
    sc: SequenceConfig,
    links: np.ndarray | None = None,
    hold: Hold | None = None,
) -> tuple[int, float, float, int]:
    """How a run on the difference matrix ``diff`` ``(Q, N)`` goes wrong: its longest
    stretch of answers more than one node from ``truth`` ``(Q,)``, the share of its
    wrong answers ahead of the truth, the share of them put "in the map" (with ``hold``,
    :meth:`Hold.in_map`'s) and their number (``links``: the nodes'
    ``sequence.node_links``, for ``sc.same_place``)."""
    ans = localise_differences(diff, sc, links)
    in_map = ans.in_map if hold is None else hold.in_map(ans, diff, sc)
    wrong = np.abs(ans.node - truth) > 1
    edges = np.flatnonzero(np.diff(np.concatenate([[0], wrong.astype(int), [0]])))
    longest = int(np.max(edges[1::2] - edges[::2], initial=0))
    n = max(int(wrong.sum()), 1)
    ahead = np.sum(wrong & (ans.node > truth)) / n
    kept = int(np.sum(wrong & in_map))
    return longest, float(ahead), kept / n, kept


def stops_sentence(
    runs: list[tuple[np.ndarray, ...]],
    sc: SequenceConfig,
    label: str = "the shipped setting",
    hold: Hold | None = None,
) -> str:
    """What :func:`lost_stretches` finds over the ``stops`` runs ``(diff, truth)`` or
    ``(diff, truth, links)`` of every fold with the filter ``sc`` (named ``label``; with
    ``hold``, its in-map answer), as a sentence for the benchmark's section."""
    longest, ahead, in_map, count = np.array(
        [lost_stretches(r[0], r[1], sc, r[2] if len(r) > 2 else None, hold) for r in runs]
    ).T
    holds = hold is not None or (sc.method == "hmm" and sc.hold_standout is not None)
    return (
        f"With stops ({label}), per fold: the longest wrong stretch is "
        f"{longest.min():.0f}-{longest.max():.0f} frames for a stop of {STOP_FRAMES} "
        f"(the speeds start at v_min {sc.v_min:g}, so the belief runs on ahead); "
        f"{ahead.min():.0%}-{ahead.max():.0%} of the wrong answers lie ahead of the truth "
        f"and {in_map.min():.0%}-{in_map.max():.0%} of them are put in the map "
        f"(score >= min_score {sc.min_score:g}{', or held' if holds else ''}; "
        f"{count.sum():.0f} over the folds): "
        "confidently wrong."
    )


#: Ways a run leaves the map, the names :func:`leaving_rows` takes.
LEAVE = ("past the end", "spliced in")
SPLICE_FRAMES = 40  # frames of another place spliced into the middle of a fold's run


def leaving_rows(n: int, kind: str) -> tuple[int, np.ndarray, np.ndarray]:
    """A run over a fold of ``n`` frames that leaves the map: ``(nodes, rows, truth)``.

    ``past the end``: the map holds the fold's first two thirds (``nodes`` of them), the
    run goes on to the fold's end; ``spliced in``: the map holds the whole fold and
    :data:`SPLICE_FRAMES` frames of another place come after its first half. ``rows``
    indexes the run's frames, the fold's ``0 .. n - 1`` then, for a splice, ``n ..``
    (the other place's, in order); ``truth`` is the right node, or -1 where the place is
    not in the map (more than one frame past its last node, or spliced in).
    """
    if kind not in LEAVE:
        raise ValueError(f"leaving must be one of {LEAVE}, got {kind!r}")
    if kind == "past the end":
        nodes, rows = 2 * n // 3, np.arange(n)
        return nodes, rows, np.where(rows > nodes, -1, rows)
    h = n // 2
    rows = np.concatenate([np.arange(h), n + np.arange(SPLICE_FRAMES), np.arange(h, n)])
    return n, rows, np.where(rows >= n, -1, rows)


def held(
    node: np.ndarray,
    score: np.ndarray,
    sc: SequenceConfig,
    hold: float,
    backed: np.ndarray | None = None,
) -> np.ndarray:
    """The hysteresis candidates (``topo_nav.mapping.hold.held`` at ``sc``'s ``min_score``
    and ``v_max``): in the map at ``sc.min_score``, kept there while the run stays locked
    and the score stays at ``hold`` or above; with ``backed`` ``(Q,)`` bool, only through
    frames it marks (``hold.frame_backing``, the shipped hold's test)."""
    return hold_flags(node, score, sc.min_score, sc.v_max, hold, backed)


@dataclass(frozen=True)
class Hold:
    """An in-map hysteresis candidate (:func:`held`): an answer in the map stays there
    while the run stays locked and its score at ``level`` or above; with ``standout``
    (not None) only through frames that back its node (``hold.frame_backing`` with
    ``standout`` and ``near``: ``SequenceConfig``'s ``hold_standout`` / ``hold_near``
    are the shipped one). Its flags are computed from the answers' scores, whatever
    hold ``sc`` itself carries."""

    level: float = -np.inf
    standout: float | None = None
    near: float = 1.0

    def in_map(self, ans: SequenceMatch, diff: np.ndarray, sc: SequenceConfig) -> np.ndarray:
        """The in-map flags ``(Q,)`` of the filter's answers ``ans`` on ``diff``."""
        backed = None
        if self.standout is not None:
            backed = frame_backing(diff, ans.node, sc.exclude, self.standout, self.near)
        return held(ans.node, ans.score, sc, self.level, backed)

    def label(self) -> str:
        """How a table names the candidate."""
        if self.standout is None:
            return f"held down to {self.level:g} (hysteresis)"
        floor = "" if self.level == -np.inf else f", score >= {self.level:g}"
        return (
            f"held while the frame backs it (stands out >= {self.standout:g} sd, within "
            f"{self.near:g} sd of the best near{floor})"
        )


def leaving_counts(
    diff: np.ndarray,
    links: np.ndarray,
    truth: np.ndarray,
    sc: SequenceConfig,
    hold: Hold | None = None,
) -> tuple[int, int]:
    """How a run that leaves the map goes (``diff`` ``(Q, N)``, ``truth`` from
    :func:`leaving_rows`): frames from its first frame off the map until the first
    "not in the map", and the wrong answers it puts in the map (off the map, or more than
    one node from the truth); with ``hold`` the in-map answer is :meth:`Hold.in_map`'s."""
    ans = localise_differences(diff, sc, links)
    in_map = ans.in_map if hold is None else hold.in_map(ans, diff, sc)
    off = truth < 0
    refused = np.flatnonzero(~in_map[off])
    delay = int(refused[0]) if refused.size else int(off.sum())
    wrong = in_map & (off | (np.abs(ans.node - truth) > 1))
    return delay, int(wrong.sum())


def leaving_figures(d, sc: SequenceConfig, hold: Hold | None, parts, diff_of, links_of) -> dict:
    """Per way of leaving (:data:`LEAVE`), the frames until "not in the map" and the wrong
    answers put in the map (:func:`leaving_counts`), ``(2, folds)``, over the choosing then
    the report folds of ``parts`` (the choosing folds, the choosing part, the report folds
    and the report part); a splice takes frames of the other part. ``d`` is a cached
    descriptor, ``diff_of(d, queries, nodes)`` and ``links_of(d, nodes)`` give a
    difference matrix and node links (``bench_place_folds``' caches)."""
    choose, _, report, whole_r = parts
    others = [(s, slice(whole_r.start + 200, whole_r.start + 200 + SPLICE_FRAMES))
              for s in choose]  # fmt: skip
    others += [(s, slice(600, 600 + SPLICE_FRAMES)) for s in report]
    out = {}
    for kind in LEAVE:
        counts = []
        for s, other in others:
            nodes, rows, truth = leaving_rows(s.stop - s.start, kind)
            m = slice(s.start, s.start + nodes)
            full = np.concatenate([diff_of(d, s, m), diff_of(d, other, m)])[rows]
            counts.append(leaving_counts(full, links_of(d, m), truth, sc, hold))
        out[kind] = np.array(counts).T
    return out


def leaving_lines(configs, cache: dict, parts, diff_of, links_of, extra: list[str]) -> list[str]:
    """A run that leaves the map (:func:`leaving_figures`), per setting ``(label,
    descriptor key, filter, Hold or None)``: over every fold, the most frames until "not
    in the map" and the wrong answers put in the map (their sum, then per fold); each
    line ends with its cell of ``extra``."""
    lines = []
    for (label, key, sc, hold), last in zip(configs, extra, strict=True):
        figures = leaving_figures(cache[key], sc, hold, parts, diff_of, links_of)
        cells = [
            f"{delay.max()} | {wrong.sum()} ({', '.join(map(str, wrong))})"
            for delay, wrong in (figures[kind] for kind in LEAVE)
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {last} |")
    return lines


def leaving_table(lines: list[str]) -> list[str]:
    """The "run that leaves the map" table of the section."""
    return [
        "A run that leaves the map (`place_stress.leaving_rows`, never used to choose), on "
        "every fold, choosing and report: *past the end*: the map holds the fold's first two "
        "thirds, the run goes on to the fold's end; *spliced in*: the map holds the whole "
        f"fold and {SPLICE_FRAMES} winter frames of the other part come after the "
        "fold's first half. Figures: the most frames, over the folds, from the first frame "
        'off the map until the first "not in the map"; wrong answers put in the map (off '
        "the map, or more than one frame from the truth), all folds, then per fold. The "
        "hysteresis candidate (`place_stress.held`) keeps an answer in the map while the "
        "run stays locked: its score stays at the level or above and its node moves on as "
        "the filter's speeds allow; the shipped rule holds it only while the frame backs it "
        "(`SequenceConfig.hold_standout` / `hold_near`, `mapping.hold.frame_backing`): "
        "locked, and each frame's own differences back the node (see the next section).",
        "",
        "| setting | past the end: frames until refused | past the end: wrong in the map | "
        "spliced in: frames until refused | spliced in: wrong in the map | right and in "
        "the map: choosing folds / report folds / whole half, one run |",
        "|---|---|---|---|---|---|",
        *lines,
    ]
