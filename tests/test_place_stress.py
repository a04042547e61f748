"""tools/place_stress.py: the stressed Nordland runs bench_place_folds.py checks with."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.test_sequence import noisy_route, right
from tools.place_stress import (
    SPLICE_FRAMES,
    STOP_FRAMES,
    TUNNEL_FRAMES,
    Hold,
    course,
    held,
    leaving_counts,
    leaving_rows,
    lost_stretches,
    mass_scores,
    standout_evidence,
    standout_nodes,
    stops_sentence,
    weather,
)
from topo_nav.mapping.holistic import difference_matrix
from topo_nav.mapping.sequence import SequenceConfig, localise_differences, node_links


def test_course_stands_tunnels_and_skips() -> None:
    rows, dark = course(200, "stops")
    assert rows.size == 200 + 3 * (STOP_FRAMES - 1) and not dark.any()
    assert np.all(np.diff(rows) >= 0) and np.count_nonzero(rows == 100) == STOP_FRAMES
    rows, dark = course(200, "tunnels")
    assert rows.tolist() == list(range(200)) and dark.sum() == 2 * TUNNEL_FRAMES
    assert dark[66] and dark[66 + TUNNEL_FRAMES - 1] and not dark[66 + TUNNEL_FRAMES]
    rows, _ = course(9, "faster")
    assert rows.tolist() == [0, 2, 4, 6, 8]
    with pytest.raises(ValueError, match="course must be one of"):
        course(10, "reverse")


def test_weather_keeps_shape_and_range_and_is_seeded() -> None:
    frames = np.random.default_rng(0).integers(0, 256, (3, 8, 16, 3), dtype=np.uint8)
    for kind in ("dark", "low contrast", "noisy", "fog", "snow"):
        a = weather(frames, kind, np.random.default_rng(1))
        b = weather(frames, kind, np.random.default_rng(1))
        assert a.dtype == np.uint8 and a.shape == frames.shape
        np.testing.assert_array_equal(a, b)
    snow = weather(frames, "snow", np.random.default_rng(1)).astype(float)
    assert snow.mean() > frames.mean() + 50 and snow.std() < 0.5 * frames.std()
    fog = weather(frames, "fog", np.random.default_rng(1)).astype(float)
    assert abs(fog.mean() - frames.mean()) < 2 and fog.std() < 0.3 * frames.std()
    with pytest.raises(ValueError, match="weather must be one of"):
        weather(frames, "hail", np.random.default_rng(1))


def test_standout_evidence_is_flat_for_a_frame_of_chance_matches() -> None:
    rng = np.random.default_rng(0)
    cost = rng.normal(size=(2, 1000))
    cost[1, 7] = -10.0  # one node stands far out of the rest
    ev = standout_evidence(cost, 4.0)
    assert np.count_nonzero(ev[0]) <= 2  # chance alone rarely passes 4 deviations
    assert np.argmin(ev[1]) == 7 and ev[1, 7] < -5 and np.count_nonzero(ev[1]) == 1


def test_standout_nodes_follow_a_noisy_route_as_the_default_does() -> None:
    queries, nodes, truth = noisy_route(np.random.default_rng(0))
    diff = difference_matrix(queries, nodes)
    sc = SequenceConfig()
    ours = standout_nodes(diff, sc, 3.5)
    assert right(ours[10:], truth[10:]) > 0.95
    assert right(localise_differences(diff, sc).node[10:], truth[10:]) > 0.95


def test_a_stop_the_map_never_made_leaves_the_belief_running_ahead() -> None:
    queries, nodes, truth = noisy_route(np.random.default_rng(6), n=150, noise=1.0)
    rows, _ = course(150, "stops")
    diff = difference_matrix(queries[rows], nodes)
    longest, ahead, in_map, kept = lost_stretches(diff, truth[rows], SequenceConfig())
    assert STOP_FRAMES // 2 <= longest <= 2 * STOP_FRAMES
    assert ahead > 0.9 and 0.0 <= in_map <= 1.0 and (kept > 0) == (in_map > 0)
    still = lost_stretches(difference_matrix(queries, nodes), truth, SequenceConfig())
    assert still[0] <= 3
    text = stops_sentence([(diff, truth[rows])], SequenceConfig())
    assert f"{longest}-{longest} frames for a stop of {STOP_FRAMES}" in text
    assert "With stops (the shipped setting)" in text and "min_score 7.5, or held;" in text
    unheld = stops_sentence([(diff, truth[rows])], SequenceConfig(hold_standout=None))
    assert "(score >= min_score 7.5; " in unheld
    other = SequenceConfig(query_window=20)
    assert "With stops (window 20)" in stops_sentence([(diff, truth[rows])], other, "window 20")


def test_leaving_rows_mark_what_the_map_does_not_hold() -> None:
    nodes, rows, truth = leaving_rows(90, "past the end")
    assert nodes == 60 and rows.tolist() == list(range(90))
    assert (truth < 0).sum() == 29 and truth[60] == 60  # one frame on still counts
    nodes, rows, truth = leaving_rows(90, "spliced in")
    assert nodes == 90 and rows.size == 90 + SPLICE_FRAMES
    assert np.flatnonzero(truth < 0).tolist() == list(range(45, 45 + SPLICE_FRAMES))
    assert rows[45] == 90 and truth[45 + SPLICE_FRAMES] == 45
    with pytest.raises(ValueError, match="leaving must be one of"):
        leaving_rows(90, "sideways")


def test_a_run_that_leaves_the_map_is_refused_within_a_few_frames() -> None:
    """Off the map's end the shipped filter refuses at once; the filter whose belief
    stays on the last node goes on "in the map" a while (2 frames measured). Views of
    elsewhere spliced in are refused once they fill the 10-frame line (10 measured)."""
    rng = np.random.default_rng(0)
    queries, nodes, _ = noisy_route(rng, n=150, noise=1.0)
    n, rows, truth = leaving_rows(150, "past the end")
    diff, links = difference_matrix(queries[rows], nodes[:n]), node_links(nodes[:n])
    assert leaving_counts(diff, links, truth, SequenceConfig()) == (0, 0)
    stay = SequenceConfig(route_end="stay")
    delay, wrong = leaving_counts(diff, links, truth, stay)
    assert 1 <= delay <= 10 and wrong == delay
    n, rows, truth = leaving_rows(150, "spliced in")
    other = rng.normal(size=(SPLICE_FRAMES, 64))  # views of elsewhere
    diff = difference_matrix(np.concatenate([queries, other])[rows], nodes)
    delay, wrong = leaving_counts(diff, node_links(nodes), truth, SequenceConfig())
    assert 5 <= delay <= 15 and wrong == delay


def test_hysteresis_holds_a_locked_run_and_lets_go_of_a_jump() -> None:
    sc = SequenceConfig()  # min_score 7.5, speeds up to 2: a step of -1 .. 3 nodes
    node = np.array([10, 11, 12, 14, 15, 40, 41, 42])
    score = np.array([8.0, 3.0, 2.5, 2.1, 1.0, 3.0, 8.0, 0.5])
    assert held(node, score, sc, 2.0).tolist() == [1, 1, 1, 1, 0, 0, 1, 0]
    assert held(node, score, sc, 0.0).tolist() == [1, 1, 1, 1, 1, 0, 1, 1]  # not 15 -> 40
    assert held(node, score, sc, 10.0).tolist() == (score >= 7.5).tolist()


def test_posterior_mass_scores_are_high_on_the_route_and_low_off_it() -> None:
    rng = np.random.default_rng(3)
    queries, nodes, truth = noisy_route(rng, noise=1.5)
    node, on = mass_scores(difference_matrix(queries, nodes), SequenceConfig(), 1)
    assert right(node[10:], truth[10:]) > 0.95
    _, off = mass_scores(
        difference_matrix(rng.normal(size=queries.shape), nodes), SequenceConfig(), 1
    )
    assert np.median(on[10:]) > 0.0 > np.median(off[10:])  # more / less than even odds


def test_a_hold_without_backing_is_the_score_hysteresis() -> None:
    queries, nodes, _ = noisy_route(np.random.default_rng(1), noise=2.0)
    diff = difference_matrix(queries, nodes)
    sc = SequenceConfig()
    ans = localise_differences(diff, sc)
    np.testing.assert_array_equal(
        Hold(2.0).in_map(ans, diff, sc), held(ans.node, ans.score, sc, 2.0)
    )
    assert Hold(2.0).label() == "held down to 2 (hysteresis)"
    assert "stands out >= 0.5 sd, within 1 sd" in Hold(standout=0.5, near=1.0).label()


def test_the_backed_hold_lets_go_of_a_splice_when_the_score_does() -> None:
    """40 views of elsewhere spliced into a run: the score's hysteresis keeps them all in
    the map (40 frames), the hold backed by each frame lets go with the score (10)."""
    rng = np.random.default_rng(0)
    queries, nodes, _ = noisy_route(rng, n=150, noise=1.0)
    _, rows, truth = leaving_rows(150, "spliced in")
    other = rng.normal(size=(SPLICE_FRAMES, 64))
    diff = difference_matrix(np.concatenate([queries, other])[rows], nodes)
    sc, links = SequenceConfig(hold_standout=None), node_links(nodes)
    shipped = leaving_counts(diff, links, truth, sc)  # the score alone
    assert leaving_counts(diff, links, truth, sc, Hold(standout=0.5, near=1.0)) == shipped
    assert shipped[0] <= 12 and leaving_counts(diff, links, truth, sc, Hold(0.0))[0] == 40


def test_the_backed_hold_is_the_librarys_shipped_one() -> None:
    """``Hold(standout, near)`` computes the flags the library's default filter gives
    (``mapping.hold``, no second copy), whatever hold the config passed carries."""
    rng = np.random.default_rng(0)
    nodes = rng.normal(size=(150, 64))
    nodes[60:100] = nodes[60] + 0.05 * rng.normal(size=(40, 64))  # a station
    diff = difference_matrix(nodes + rng.normal(size=nodes.shape), nodes)
    sc, links = SequenceConfig(), node_links(nodes)
    ans = localise_differences(diff, sc, links)
    unheld = localise_differences(diff, SequenceConfig(hold_standout=None), links)
    kept = Hold(standout=0.5, near=1.0).in_map(unheld, diff, sc)
    np.testing.assert_array_equal(kept, ans.in_map)
    assert kept.sum() > unheld.in_map.sum()  # the station's frames are held
