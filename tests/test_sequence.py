"""Sequence localisation: SeqSLAM lines and the route HMM on known sequences."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.test_holistic import load_nordland, needs_nordland
from topo_nav.mapping.holistic import PRESETS, difference_matrix, holistic_descriptors
from topo_nav.mapping.sequence import (
    SequenceConfig,
    answers_from_scores,
    enhance_contrast,
    hmm_scores,
    line_scores,
    localise_differences,
    localise_sequence,
    node_links,
    same_place_spans,
    standardise_over_queries,
    without_textureless,
)


def noisy_route(rng: np.random.Generator, n: int = 150, noise: float = 2.5, pace: int = 1):
    """Map descriptors ``(n, 64)`` and queries along them at ``pace`` nodes per frame,
    with enough noise that one view alone is often wrong."""
    nodes = rng.normal(size=(n, 64))
    truth = np.arange(0, n, pace)
    queries = nodes[truth] + noise * rng.normal(size=(truth.size, 64))
    return queries, nodes, truth


def right(nodes: np.ndarray, truth: np.ndarray) -> float:
    return float(np.mean(np.abs(nodes - truth) <= 1))


def test_enhance_contrast_is_a_local_z_score() -> None:
    d = np.tile(np.arange(10.0), (2, 1))
    e = enhance_contrast(d, 2)
    w = d[0, 3:8]
    assert e[0, 5] == pytest.approx((5.0 - w.mean()) / w.std())
    np.testing.assert_array_equal(enhance_contrast(d, 0), d)


def test_line_scores_follow_the_diagonal() -> None:
    d = np.ones((12, 30))
    d[np.arange(12), np.arange(5, 17)] = 0.0  # the run went along nodes 5..16
    cost = line_scores(d, SequenceConfig(method="seqslam", length=6, v_min=1, v_max=1, v_steps=1))
    assert cost[11, 16] == 0.0
    assert np.all(np.delete(cost[11], 16) >= 1 / 6 - 1e-12)


def test_line_scores_per_speed_keep_each_speed_and_their_minimum_is_the_best() -> None:
    d = np.ones((12, 40))
    d[np.arange(12), np.arange(5, 17)] = 0.0  # one node a frame
    cfg = SequenceConfig(length=6, v_min=1, v_max=2, v_steps=2)
    each = line_scores(d, cfg, per_speed=True)
    assert each.shape == (2, 12, 40)
    np.testing.assert_array_equal(each.min(axis=0), line_scores(d, cfg))
    assert each[0, 11, 16] == 0.0  # speed 1 runs along the diagonal
    assert each[1, 11, 16] == pytest.approx(5 / 6)  # speed 2 meets it at its end only


def test_an_emission_alike_for_every_speed_is_the_shared_one() -> None:
    e = np.random.default_rng(4).normal(size=(15, 30))
    cfg = SequenceConfig()
    shared = hmm_scores(e, cfg)
    np.testing.assert_allclose(hmm_scores(np.broadcast_to(e, (7, 15, 30)), cfg), shared)


@pytest.mark.parametrize("pace", [1, 2])
def test_own_line_emission_follows_a_noisy_run(pace: int) -> None:
    queries, nodes, truth = noisy_route(np.random.default_rng(5), n=200, pace=pace)
    for temperature in (1.0, 2.0):
        cfg = SequenceConfig(emission="own-line", temperature=temperature)
        ans = localise_sequence(queries, nodes, cfg)
        assert right(ans.node[10:], truth[10:]) > 0.95


@pytest.mark.parametrize("method", ["seqslam", "hmm"])
def test_sequences_recover_what_single_views_miss(method: str) -> None:
    rng = np.random.default_rng(0)
    queries, nodes, truth = noisy_route(rng)
    single = difference_matrix(queries, nodes).argmin(axis=1)
    cfg = SequenceConfig(method=method, length=10)
    ans = localise_sequence(queries, nodes, cfg)
    assert right(single, truth) < 0.6
    assert right(ans.node[10:], truth[10:]) > 0.95
    assert ans.node.shape == ans.score.shape == ans.in_map.shape == truth.shape


def test_the_hmm_follows_a_faster_run() -> None:
    rng = np.random.default_rng(1)
    queries, nodes, truth = noisy_route(rng, n=200, pace=2)
    ans = localise_sequence(queries, nodes, SequenceConfig())
    assert right(ans.node[10:], truth[10:]) > 0.95


def test_the_hmm_keeps_counting_through_identical_views() -> None:
    # A train standing at a station: twelve identical nodes, the run stands as long.
    rng = np.random.default_rng(2)
    queries, nodes, truth = noisy_route(rng, noise=1.0)
    nodes[60:72] = nodes[60]
    queries[60:72] = nodes[60] + 1.0 * rng.normal(size=(12, 64))
    ans = localise_sequence(queries, nodes, SequenceConfig())
    assert right(ans.node[60:72], truth[60:72]) > 0.9


@pytest.mark.parametrize("method", ["seqslam", "hmm"])
def test_places_not_in_the_map_score_lower(method: str) -> None:
    rng = np.random.default_rng(3)
    queries, nodes, _ = noisy_route(rng, noise=1.5)
    cfg = SequenceConfig(method=method)
    pos = localise_sequence(queries, nodes, cfg).score[10:]
    neg = localise_sequence(rng.normal(size=queries.shape), nodes, cfg).score[10:]
    assert np.median(pos) > 2 * np.median(neg)
    hmm = SequenceConfig()
    assert localise_sequence(queries, nodes, hmm).in_map[10:].mean() > 0.9
    assert localise_sequence(rng.normal(size=queries.shape), nodes, hmm).in_map.mean() < 0.05


def test_one_view_and_one_node() -> None:
    ans = localise_differences(np.array([[0.3]]), SequenceConfig())
    assert ans.node.tolist() == [0]
    with pytest.raises(ValueError, match="at least one query and one node"):
        localise_sequence(np.zeros((0, 4)), np.zeros((3, 4)))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "viterbi"}, "method must be one of"),
        ({"length": 0}, "need length >= 1"),
        ({"v_min": 2.0, "v_max": 1.0}, "need 0 <= v_min <= v_max"),
        ({"v_min": 0.0, "v_max": 0.0}, "v_max > 0"),
        ({"query_window": -1}, "need query_window >= 0"),
        ({"relocalise": 1.0}, "0 <= relocalise < 1"),
        ({"temperature": 0.0}, "temperature must be positive"),
        ({"emission": "viterbi"}, "emission must be one of"),
        ({"route_end": "wrap"}, "route_end must be one of"),
        ({"same_place": -0.1}, "need same_place >= 0"),
        ({"hold_standout": float("nan")}, "hold_standout must be None or finite, got nan"),
        ({"hold_standout": float("inf")}, "hold_standout must be None or finite"),
        ({"hold_near": -0.5}, r"need a finite hold_near >= 0, got -0.5"),
        ({"hold_near": float("nan")}, "need a finite hold_near >= 0"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SequenceConfig(**kwargs)


def test_standardise_over_queries_uses_past_queries_only() -> None:
    e = np.random.default_rng(6).normal(size=(40, 12))
    e[20] = 0.0  # a textureless view: no evidence, and left out of the statistics
    out = standardise_over_queries(e, 15)
    t, i = 30, 4
    past = np.delete(e[15:30, i], 5)  # rows 15..29 without the constant row 20
    n = past.size + 10  # ten pseudo-queries of mean 0 and variance 1
    mean = past.sum() / n
    sd = np.sqrt((np.sum(past**2) + 10) / n - mean**2)
    assert out[t, i] == pytest.approx((e[t, i] - mean) / sd)
    np.testing.assert_array_equal(out[20], 0.0)
    later = e.copy()
    later[31:] += 5.0  # what comes after a query does not change its answer
    np.testing.assert_array_equal(standardise_over_queries(later, 15)[:31], out[:31])
    np.testing.assert_array_equal(standardise_over_queries(e, 0), e)


def hub_route(rng: np.random.Generator):
    """A run a season on from its map (views correlate 0.5 with their nodes) whose node
    40 is a "hub": a faint view, nearer by SAD than the true node to a third of the
    queries; the run stands 21 frames at nodes 50 and 100 (stops the map's run did not
    make)."""
    nodes = rng.normal(size=(150, 64))
    truth = np.repeat(np.arange(150), np.where(np.isin(np.arange(150), (50, 100)), 21, 1))
    queries = 0.5 * nodes[truth] + np.sqrt(0.75) * rng.normal(size=(truth.size, 64))
    nodes[40] = 0.3 * rng.normal(size=64)
    return queries, nodes, truth


def test_a_hub_node_does_not_capture_a_run_with_a_standing_state() -> None:
    queries, nodes, truth = hub_route(np.random.default_rng(7))
    assert np.mean(difference_matrix(queries, nodes).argmin(axis=1) == 40) > 0.25
    stand = SequenceConfig(v_min=0.0, v_steps=9, query_window=0)
    plain = localise_sequence(queries, nodes, stand)
    both = localise_sequence(queries, nodes, replace(stand, query_window=50))
    default = localise_sequence(queries, nodes, SequenceConfig(query_window=0))
    assert np.mean(plain.node == 40) > 0.9  # standing on the hub: captured (99% measured)
    assert np.mean(both.node == 40) < 0.05  # standardised over queries too: 3%
    after = slice(60, None)  # past the hub's node and the first stop
    assert right(plain.node[after], truth[after]) < 0.05
    assert right(both.node[after], truth[after]) > 0.7  # 75% measured
    assert right(default.node[after], truth[after]) < 0.68  # runs ahead at stops: 65%


@needs_nordland
def test_real_nordland_winter_run_on_a_summer_map() -> None:
    summer, winter = load_nordland(600, 100)
    c = PRESETS["nordland"]
    ds, dw = holistic_descriptors(summer, c), holistic_descriptors(winter, c)
    single = difference_matrix(dw, ds).argmin(axis=1)
    ans = localise_sequence(dw, ds)
    truth = np.arange(100)
    assert right(single, truth) < 0.75
    assert right(ans.node, truth) >= 0.95
    assert ans.in_map[20:].mean() > 0.8


def test_black_nodes_do_not_attract_every_query() -> None:
    """All-zero (textureless) nodes lie nearer any view by SAD than unrelated views do;
    made neutral, they no longer win, and a black stretch of queries is crossed by
    motion alone."""
    rng = np.random.default_rng(3)
    nodes, truth = rng.normal(size=(120, 64)), np.arange(120)
    queries = 0.4 * nodes + np.sqrt(1 - 0.4**2) * rng.normal(size=nodes.shape)  # a season on
    nodes[:15] = 0.0  # a black start of the map, as Nordland's first summer frames
    d = difference_matrix(queries, nodes)
    assert np.mean(d.argmin(axis=1) < 15) > 0.8  # raw SAD: the black nodes win
    flat_q = np.zeros(len(queries), bool)
    flat_q[60:75] = True  # a tunnel in the run
    queries[flat_q] = 0.0
    d = difference_matrix(queries, nodes)
    fixed = without_textureless(d, flat_q, np.arange(120) < 15)
    assert np.mean(fixed.argmin(axis=1)[~flat_q] < 15) < 0.05
    np.testing.assert_array_equal(fixed[flat_q], 0.0)
    ans = localise_sequence(queries, nodes)
    assert right(ans.node[20:], truth[20:]) >= 0.95  # through the tunnel too
    assert right(ans.node[60:75], truth[60:75]) >= 0.9


@needs_nordland
def test_real_nordland_recovers_after_a_wrong_start() -> None:
    """Started on 30 winter views of another place, the filter is right again, and
    stays right, within 30 frames of the real run (24 measured)."""
    summer, winter = load_nordland(600, 160)
    c = PRESETS["nordland"]
    ds, dw = holistic_descriptors(summer, c), holistic_descriptors(winter, c)
    ans = localise_sequence(np.concatenate([dw[120:150], dw[:100]]), ds)
    ok = np.abs(ans.node[30:] - np.arange(100)) <= 1
    assert not ok[:10].any()  # the wrong start holds for a while
    assert ok[30:].all()


#: Sequence settings as they were before ``same_place`` and ``route_end`` (and the hold).
BEFORE_PLACES = SequenceConfig(same_place=0.0, route_end="stay", hold_standout=None)


def test_same_place_spans_join_consecutive_nodes_closer_than_the_level() -> None:
    links = np.array([0.01, 0.5, 0.0, 0.02, 0.3])  # nodes 0-1 and 2-4 are one place each
    first, last = same_place_spans(links, 6, 0.05)
    assert first.tolist() == [0, 0, 2, 2, 2, 5]
    assert last.tolist() == [1, 1, 4, 4, 4, 5]
    own = same_place_spans(links, 6, 0.0)
    assert own[0].tolist() == own[1].tolist() == list(range(6))
    assert same_place_spans(None, 3, 0.05)[1].tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="need 5 links between 6 nodes"):
        same_place_spans(links[:3], 6, 0.05)
    nodes = np.array([[0.0, 1.0], [0.0, 1.0], [2.0, 1.0]])
    np.testing.assert_allclose(node_links(nodes), [0.0, 1.0])  # mean absolute difference


def test_the_runner_up_is_sought_beyond_the_best_nodes_place() -> None:
    """A posterior spread over one place's nodes (a teach run standing) is no rival of
    itself: the runner-up is the best node beyond that place and ``exclude`` more."""
    cost = np.full((1, 60), 20.0)
    cost[0, 10:31] = 1.0  # one place: nodes 10-30
    cost[0, 20] = 0.0
    links = np.ones(59)
    links[10:30] = 0.0
    plain = answers_from_scores(cost, 5, 7.5, np.ones(1))
    place = answers_from_scores(cost, 5, 7.5, np.ones(1), same_place_spans(links, 60, 0.05))
    assert plain.score[0] == pytest.approx(1.0) and not plain.in_map[0]
    assert place.score[0] == pytest.approx(20.0) and place.in_map[0]


def test_a_run_past_the_routes_end_leaves_the_map() -> None:
    """Belief carried past the last node used to pile on it, so the run went on "in the
    map" beyond the map's end; with ``route_end="leave"`` it is refused there."""
    rng = np.random.default_rng(0)
    queries, nodes, truth = noisy_route(rng, noise=1.0)
    new = localise_sequence(queries, nodes[:100])
    old = localise_sequence(queries, nodes[:100], BEFORE_PLACES)
    assert new.in_map[101:].sum() == 0 and old.in_map[101:].sum() >= 1  # 1 measured
    assert right(new.node[:100], truth[:100]) >= 0.98
    assert new.in_map[10:100].all()


@needs_nordland
def test_real_nordland_stations_and_a_run_past_the_map() -> None:
    """Frames 101-260 hold a station where both trains stood: the stretch of near-equal
    summer nodes is one place, so more right answers are put in the map (87 against 83
    of 160; 119 with the in-map hold; on the thumbnail, ``nordland`` until 2026-12-22, 76,
    71 and, with the hold of then (0.5 / 1), 122), none wrong; a map of frames 481-570 and
    a run on to 600: 0 answers past its end in the map (3 before)."""
    c = PRESETS["nordland"]
    summer, winter = load_nordland(100, 160)
    ds, dw = holistic_descriptors(summer, c), holistic_descriptors(winter, c)
    truth = np.arange(160)
    unheld = SequenceConfig(hold_standout=None)
    for cfg, count in ((SequenceConfig(), 119), (unheld, 87), (BEFORE_PLACES, 83)):
        ans = localise_sequence(dw, ds, cfg)
        ok = np.abs(ans.node - truth) <= 1
        assert (int(np.sum(ok & ans.in_map)), int(np.sum(~ok & ans.in_map))) == (count, 0)
    summer, winter = load_nordland(480, 120)
    ds, dw = holistic_descriptors(summer[:90], c), holistic_descriptors(winter, c)
    past = np.arange(120) > 90
    assert localise_sequence(dw, ds).in_map[past].sum() == 0
    assert localise_sequence(dw, ds, unheld).in_map[past].sum() == 0
    assert localise_sequence(dw, ds, BEFORE_PLACES).in_map[past].sum() == 3
