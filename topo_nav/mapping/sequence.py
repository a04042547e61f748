"""Sequence localisation along a route: where a run of recent views lies among the nodes.

A single view across a season change is ambiguous; a run of views taken in order is
not, because the route is. Two methods, both causal (the answer for query ``t`` uses
queries ``<= t`` only, as a robot following a route needs):

``"seqslam"``
    SeqSLAM (Milford & Wyeth, ICRA 2012, §III-B/C): the difference matrix is
    contrast-enhanced along the map axis (each difference minus the mean, over the
    standard deviation, of a window of neighbouring nodes for the same query), then
    for every node a straight line of slope ``v`` (map nodes per query frame) over
    the last ``length`` queries is scored by the mean enhanced difference it crosses;
    the best line over the velocity range wins.
``"hmm"``
    A hidden Markov model over (node, speed), filtered forward (the default): each
    frame the state moves ahead by its speed (map nodes per frame, over the same
    velocity range), the speed drifts to a neighbouring one with probability
    ``pace_change``, and with probability ``relocalise`` the state jumps anywhere.
    A view's likelihood is ``exp(-cost / temperature)`` with ``cost`` the SeqSLAM line
    score above (``length=1``: the enhanced difference alone), so the filter carries
    the evidence of the whole run, not only of the last ``length`` frames, and keeps
    counting nodes where the views alone cannot tell them apart (a train standing at
    a station). Forward filtering, not Viterbi, keeps it causal. With
    ``emission="own-line"`` a state's evidence is the line of its own speed, not the
    best line of any speed.

With ``query_window`` the differences are standardised over queries as well: each
node's enhanced difference minus the mean, over the standard deviation, of that node's
enhanced differences to the last ``query_window`` queries (past ones only, so it stays
causal). A "hub" node, close to every view, has a low running mean, so it no longer
pulls every run towards it, nor captures a standing state (``v_min = 0``) that sits on
it. The default, 30, was chosen on Nordland by the worst choosing fold of
``tools/bench_place_folds.py`` (89.9% against 88.8% without it) and ties on the report
part; of its stress checks it gains in long tunnels, stops, the dark and a faster run
and loses in fog. A standing state stays unsafe with it (the belief still runs ahead at
a stop, then sits on far nodes).

A view without texture (an all-zero descriptor: a black tunnel frame) carries no
evidence either way (:func:`without_textureless`): its differences are made neutral, so
the filter carries its belief through a tunnel by motion alone and black map nodes do
not attract every query.

The *score* of an answer is how far it stands out of the others: for ``"seqslam"``
the margin, in standard errors of a line's mean, between the best line and the best
line ending more than ``exclude`` nodes away (SeqSLAM's uniqueness test as a
difference, since a ratio means nothing for enhanced values near zero); for ``"hmm"``
the log ratio of the posterior of the best node to that of the best node more than
``exclude`` away. An answer is *in the map* when its score reaches ``min_score``; the
default suits ``"hmm"`` with the default settings and was set from real negatives
(winter views of places the summer map does not hold, ``tools/bench_place.py``); it
stays above the threshold calibrated over four folds of the route, where no wrong
answer may score above it either, and the filter's defaults are the ones chosen there
for the best worst fold (``tools/bench_place_folds.py``).

Where a right answer is refused on Nordland it is often at a station both trains stood
at (44% of the refused frames of our half, against 13% of all frames): the summer run
left many nodes of one view, the posterior spreads over them, and the "runner-up" just
past ``exclude`` is the same place, or the mass the route's end had piled up (stretches
of up to 43 frames at scores 1-6). So consecutive nodes whose descriptors differ by less
than ``same_place`` count as one place, and the runner-up is sought beyond the best
node's place (:func:`same_place_spans`); and with ``route_end="leave"`` belief carried
past the last node leaves the route instead of piling on it, so a run that goes on
beyond the map is refused at once (it stayed "in the map" up to 6 frames). On our half
neither moved an answer of the default filter, only scores; both were chosen by
``tools/bench_place_folds.py`` (a tie on top-1, won on right answers in the map).
Through ``Localiser.localise_sequence`` on our whole half the answers both right and in
the map go from 90.8% to 92.0%, none wrong (the SeqSLAM thumbnail, on which the filter
was chosen; Nordland's preset is XFeat's cells since 2026-12-22: ``holistic.PRESETS``).
A hold on the score alone (hysteresis) is not adopted: through 40 spliced frames of
elsewhere it stays "in the map" too. The HMM's answer is held below ``min_score`` only
while the run stays locked and each frame backs the held node (``hold_standout``,
:mod:`topo_nav.mapping.hold`, which gives how it was chosen and what it costs): on our
whole half through ``Localiser.localise_sequence``, 93.8% -> 97.4%, none wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .hold import backed_hold
from .holistic import difference_matrix, textureless
from .sequence_config import SequenceConfig

DEFAULT_SEQUENCE = SequenceConfig()


@dataclass(frozen=True)
class SequenceMatch:
    """Per-query answers of :func:`localise_sequence`.

    Attributes
    ----------
    node : ndarray, shape (Q,), int
        Index of the best node in the route order given, for each query.
    score : ndarray, shape (Q,), float
        Margin of the best answer over the runner-up (see the module); larger is surer.
    in_map : ndarray, shape (Q,), bool
        ``score >= min_score``, or held there (``"hmm"``, ``hold_standout``: ``hold``).
    """

    node: NDArray[np.int64]
    score: NDArray[np.float64]
    in_map: NDArray[np.bool_]


def enhance_contrast(diff: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """SeqSLAM's local contrast enhancement of a difference matrix ``(Q, N)``.

    Each ``diff[t, i]`` becomes ``(diff[t, i] - mean) / std`` over ``diff[t, i-window :
    i+window+1]`` (clipped at the route's ends), Milford & Wyeth 2012, Eq. 1.
    """
    d = np.asarray(diff, dtype=np.float64)
    if window == 0:
        return d.copy()
    n = d.shape[1]
    c1 = np.concatenate([np.zeros((d.shape[0], 1)), np.cumsum(d, axis=1)], axis=1)
    c2 = np.concatenate([np.zeros((d.shape[0], 1)), np.cumsum(d * d, axis=1)], axis=1)
    lo = np.clip(np.arange(n) - window, 0, n)
    hi = np.clip(np.arange(n) + window + 1, 0, n)
    cnt = (hi - lo).astype(np.float64)
    mean = (c1[:, hi] - c1[:, lo]) / cnt
    var = np.maximum((c2[:, hi] - c2[:, lo]) / cnt - mean * mean, 0.0)
    return (d - mean) / np.maximum(np.sqrt(var), 1e-9)


#: Pseudo-queries of mean 0 and variance 1 (what the node-enhanced differences have)
#: that :func:`standardise_over_queries` starts each node's statistics with, so the
#: first frames of a run are not divided by the spread of one or two values.
QUERY_PRIOR = 10


def standardise_over_queries(enhanced: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Node-enhanced differences ``(Q, N)`` standardised over past queries as well.

    ``out[t, i] = (enhanced[t, i] - m) / s`` with ``m, s`` the mean and standard
    deviation of ``enhanced[t - window : t, i]`` (queries before ``t`` only: causal),
    pooled with :data:`QUERY_PRIOR` pseudo-values of mean 0 and variance 1: Eq. 1 of
    Milford & Wyeth 2012 applied along the query axis. A constant row (a textureless
    view, no evidence) stays as it is and is left out of the statistics. ``window = 0``
    returns a copy.
    """
    e = np.asarray(enhanced, dtype=np.float64)
    if window == 0:
        return e.copy()
    live = e.std(axis=1) > 0.0
    x = np.where(live[:, None], e, 0.0)
    zero = np.zeros((1, e.shape[1]))
    c1 = np.concatenate([zero, np.cumsum(x, axis=0)])
    c2 = np.concatenate([zero, np.cumsum(x * x, axis=0)])
    cn = np.concatenate([[0.0], np.cumsum(live)])
    hi = np.arange(e.shape[0])
    lo = np.maximum(hi - window, 0)
    cnt = (cn[hi] - cn[lo])[:, None] + QUERY_PRIOR
    mean = (c1[hi] - c1[lo]) / cnt
    var = np.maximum((c2[hi] - c2[lo] + QUERY_PRIOR) / cnt - mean * mean, 1e-12)
    return np.where(live[:, None], (e - mean) / np.sqrt(var), e)


def line_scores(
    enhanced: NDArray[np.float64], config: SequenceConfig, per_speed: bool = False
) -> NDArray[np.float64]:
    """Best (lowest) mean enhanced difference of a line ending at each (query, node).

    ``out[t, i]`` minimises, over the speeds ``v``, the mean of
    ``enhanced[t - k, i - round(v k)]`` over ``k = 0 .. min(length, t + 1) - 1``,
    ``(Q, N)``; with ``per_speed`` every speed's mean is kept, ``(v_steps, Q, N)``.
    A term whose node would lie before the route's first counts as the mean of its
    query's row (no evidence either way), so a short line at the start of the route
    does not beat a full one by having fewer terms.
    """
    q, n = enhanced.shape
    fill = enhanced.mean(axis=1)
    terms = np.minimum(np.arange(1, q + 1), config.length)[:, None].astype(np.float64)
    speeds = config.velocities()
    out = np.empty((speeds.size, q, n)) if per_speed else np.full((q, n), np.inf)
    for j, v in enumerate(speeds):
        total = np.zeros((q, n))
        for k in range(min(config.length, q)):
            off = min(round(float(v) * k), n)
            total[k:, off:] += enhanced[: q - k, : n - off]
            total[k:, :off] += fill[: q - k, None]
        if per_speed:
            out[j] = total / terms
        else:
            np.minimum(out, total / terms, out=out)
    return out


def _advance(belief: NDArray[np.float64], v: float, stay: bool = True) -> NDArray[np.float64]:
    """``belief`` ``(N,)`` moved ``v`` nodes ahead (split between the two nearest
    whole steps); mass that would pass the route's end stays at its end, or with
    ``stay=False`` leaves the route."""
    n = belief.size
    lo, frac = int(np.floor(v)), v - np.floor(v)
    out = np.zeros(n)
    for d, w in ((lo, 1.0 - frac), (lo + 1, frac)):
        if w <= 0.0 or (d >= n and not stay):
            continue
        d = min(d, n - 1)
        out[d:] += w * belief[: n - d]
        if d and stay:
            out[n - 1] += w * belief[n - d :].sum()
    return out


def hmm_scores(emission: NDArray[np.float64], config: SequenceConfig) -> NDArray[np.float64]:
    """Negative log forward posterior ``(Q, N)`` of the route HMM; lower is likelier.

    The hidden state is (node, speed) with the speeds of :meth:`SequenceConfig.velocities`:
    each frame the node moves ahead by the speed, the speed changes to a neighbouring
    one with probability ``pace_change``, and with probability ``relocalise`` the
    state jumps anywhere. ``emission[t, i]`` (lower is better) gives the likelihood
    ``exp(-(emission[t, i] - min_i emission[t]) / temperature)`` of every speed at node
    ``i``; an emission ``(v_steps, Q, N)`` gives each speed its own. The posterior over
    nodes is summed over speeds; forward filtering keeps it causal. With ``route_end``
    ``"leave"`` belief carried past the last node is dropped, so a run that goes on
    beyond the map is left with the relocalisation floor, not piled on the last node.
    """
    q, n = emission.shape[-2:]
    speeds = config.velocities()
    k = speeds.size
    belief = np.full((k, n), 1.0 / (k * n))
    out = np.empty((q, n))
    stay = config.route_end == "stay"
    for t in range(q):
        if t > 0:
            moved = np.stack([_advance(belief[j], speeds[j], stay) for j in range(k)])
            if k > 1:
                up, down = np.roll(moved, 1, axis=0), np.roll(moved, -1, axis=0)
                up[0], down[-1] = moved[0], moved[-1]
                c = config.pace_change
                moved = (1.0 - c) * moved + 0.5 * c * (up + down)
            belief = (1.0 - config.relocalise) * moved + config.relocalise / (k * n)
        e = emission[..., t, :]
        e = np.where(np.isfinite(e), e, np.inf)
        like = np.exp(-(e - np.min(e)) / config.temperature)
        belief = belief * like  # (N,) or, one per speed, (v_steps, N)
        belief /= max(float(belief.sum()), 1e-300)
        out[t] = -np.log(np.maximum(belief.sum(axis=0), 1e-300))
    return out


def same_place_spans(
    links: NDArray[np.float64] | None, n: int, level: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """First and last node ``(N,)`` each of the stretch of nodes that are one place.

    ``links[i]`` is the difference between nodes ``i`` and ``i + 1`` (``(N - 1,)``,
    :func:`node_links`); consecutive nodes closer than ``level`` are one place (a teach
    run standing at a station gives many nodes of one view). None, or ``level`` 0:
    every node is its own stretch.
    """
    own = np.arange(n)
    if links is None or level <= 0.0 or n < 2:
        return own, own
    links = np.asarray(links, dtype=np.float64)
    if links.shape != (n - 1,):
        raise ValueError(f"need {n - 1} links between {n} nodes, got shape {links.shape}")
    starts = np.concatenate([[True], links >= level])
    first = np.flatnonzero(starts)
    last = np.concatenate([first[1:] - 1, [n - 1]])
    run = np.cumsum(starts) - 1
    return first[run], last[run]


def node_links(nodes: NDArray[np.floating], metric: str = "sad") -> NDArray[np.float64]:
    """Differences ``(N - 1,)`` between each node's descriptor and the next's."""
    r = np.atleast_2d(nodes)
    return np.array(
        [difference_matrix(r[i], r[i + 1], metric)[0, 0] for i in range(r.shape[0] - 1)]
    )


def answers_from_scores(
    cost: NDArray[np.float64],
    exclude: int,
    min_score: float,
    spread: NDArray[np.float64],
    spans: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> SequenceMatch:
    """Best node per query of a cost matrix ``(Q, N)``, its margin and in-map flag.

    The margin is ``(runner-up - best) / spread`` with the runner-up the lowest cost
    more than ``exclude`` nodes from the best, or with ``spans`` (first and last node
    of each node's place, :func:`same_place_spans`) from the best node's place.
    """
    q, n = cost.shape
    node = np.argmin(cost, axis=1)
    first, last = spans if spans is not None else (np.arange(n), np.arange(n))
    j = np.arange(n)[None, :]
    far = (j < first[node][:, None] - exclude) | (j > last[node][:, None] + exclude)
    runner = np.where(far, cost, np.inf).min(axis=1)
    best = cost[np.arange(q), node]
    with np.errstate(invalid="ignore"):
        score = np.where(np.isfinite(runner), (runner - best) / spread, np.inf)
    score = np.nan_to_num(score, nan=0.0, posinf=np.finfo(np.float64).max)
    return SequenceMatch(node.astype(np.int64), score, score >= min_score)


def localise_sequence(
    queries: NDArray[np.floating],
    nodes: NDArray[np.floating],
    config: SequenceConfig = DEFAULT_SEQUENCE,
    metric: str = "sad",
) -> SequenceMatch:
    """Localise each of a run of views, taken in order, among nodes in route order.

    Parameters
    ----------
    queries : ndarray, shape (Q, D)
        Holistic descriptors of the views, oldest first
        (:func:`topo_nav.mapping.holistic.holistic_descriptors`).
    nodes : ndarray, shape (N, D)
        Descriptors of the map's nodes in the order the route passes them.
    config : SequenceConfig
        Method and its settings.
    metric : {"sad", "cosine"}
        How two descriptors differ (:func:`topo_nav.mapping.holistic.difference_matrix`).

    Returns
    -------
    SequenceMatch
        Node index (into ``nodes``), score and in-map flag for every query.
    """
    q, r = np.atleast_2d(queries), np.atleast_2d(nodes)
    if q.shape[0] == 0 or r.shape[0] == 0:
        raise ValueError(f"need at least one query and one node, got {q.shape[0]} and {r.shape[0]}")
    diff = without_textureless(difference_matrix(q, r, metric), textureless(q), textureless(r))
    return localise_differences(diff, config, node_links(r, metric))


def without_textureless(
    diff: NDArray[np.float64], query_flat: NDArray[np.bool_], node_flat: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """A difference matrix ``(Q, N)`` with no evidence from views without texture.

    A textureless descriptor is all zero, so by SAD it lies nearer every view than two
    unrelated textured ones do (a mean ``|x|`` of about 0.8 against about 1.13 for
    unit-variance values): black map nodes would attract every query. A difference to
    a textureless node (``node_flat``) becomes the median of the query's differences to
    the textured nodes, and a textureless query's row (``query_flat``: a tunnel) a
    constant, so the filter carries its belief through it by motion alone.
    """
    d = np.array(diff, dtype=np.float64)
    if node_flat.any() and not node_flat.all():
        d[:, node_flat] = np.median(d[:, ~node_flat], axis=1, keepdims=True)
    d[query_flat] = 0.0
    return d


def enhanced_differences(diff: NDArray[np.float64], config: SequenceConfig) -> NDArray[np.float64]:
    """A difference matrix ``(Q, N)`` contrast-enhanced along the map
    (:func:`enhance_contrast`) and standardised over past queries
    (:func:`standardise_over_queries`), as the filters score it."""
    return standardise_over_queries(
        enhance_contrast(diff, config.enhance_window), config.query_window
    )


def localise_differences(
    diff: NDArray[np.float64],
    config: SequenceConfig,
    links: NDArray[np.float64] | None = None,
) -> SequenceMatch:
    """:func:`localise_sequence` on a difference matrix ``(Q, N)`` already computed;
    ``links`` ``(N - 1,)`` the nodes' differences to the next (:func:`node_links`),
    which ``config.same_place`` needs (None: every node is its own place). ``"hmm"``'s
    in-map flags carry ``config``'s hold (:func:`topo_nav.mapping.hold.backed_hold`)."""
    spans = same_place_spans(links, diff.shape[1], config.same_place)
    enhanced = enhanced_differences(diff, config)
    if config.method == "hmm":
        own = config.emission == "own-line"
        cost = hmm_scores(line_scores(enhanced, config, per_speed=own), config)
        ans = answers_from_scores(cost, config.exclude, config.min_score, np.ones(1), spans)
        if config.hold_standout is None:
            return ans
        return SequenceMatch(ans.node, ans.score, backed_hold(diff, ans.node, ans.score, config))
    cost = line_scores(enhanced, config)
    # A mean of k roughly independent unit-variance terms has spread 1 / sqrt(k).
    k = np.minimum(np.arange(1, cost.shape[0] + 1), config.length)
    return answers_from_scores(cost, config.exclude, config.min_score, 1.0 / np.sqrt(k), spans)
