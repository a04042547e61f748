"""The in-map hold of a locked route run (``topo_nav.mapping.hold``), as
``localise_differences`` applies it by default."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.test_sequence import noisy_route
from topo_nav.mapping.hold import backed_hold, frame_backing, held
from topo_nav.mapping.holistic import difference_matrix
from topo_nav.mapping.sequence import SequenceConfig, localise_differences, node_links

UNHELD = SequenceConfig(hold_standout=None)
SPLICE = 40  # frames of elsewhere spliced into a run


def test_frame_backing_marks_what_the_frame_itself_supports() -> None:
    rng = np.random.default_rng(0)
    diff = rng.normal(10.0, 1.0, size=(5, 30))
    diff[0, 10] = 5.0  # the node stands out of its frame: backed
    diff[1, 10] = diff[1].mean()  # no better than chance: not backed
    diff[2, 10], diff[2, 14] = 7.0, 3.0  # a node 4 on matches far better: lagging
    diff[3, 29] = 5.0  # the route's last node: a run may be just past the end
    diff[4] = 0.0  # a textureless view backs nothing
    node = np.array([10, 10, 10, 29, 10])
    assert frame_backing(diff, node, 10, 0.5, 1.0).tolist() == [1, 0, 0, 0, 0]
    assert frame_backing(diff, node, 2, 0.5, 1.0).tolist() == [1, 0, 1, 0, 0]  # 14 not near
    assert frame_backing(diff, node, 10, 0.5, 5.0).tolist() == [1, 0, 1, 0, 0]  # 4 sd slack
    assert not frame_backing(diff, node, 10, 6.0, 1.0).any()  # 5 deviations is not 6
    with pytest.raises(ValueError, match=r"need one node per query, 5, got shape \(4,\)"):
        frame_backing(diff, node[:4], 10, 0.5, 1.0)


def test_held_keeps_a_locked_run_and_lets_go_of_a_jump_or_an_unbacked_frame() -> None:
    node = np.array([10, 11, 12, 14, 15, 40, 41, 42])
    score = np.array([8.0, 3.0, 2.5, 2.1, 1.0, 3.0, 8.0, 0.5])
    assert held(node, score, 7.5, 2.0).tolist() == [1, 1, 1, 1, 1, 0, 1, 1]  # not 15 -> 40
    assert held(node, score, 7.5, 2.0, level=2.0).tolist() == [1, 1, 1, 1, 0, 0, 1, 0]
    backed = np.array([1, 1, 0, 1, 1, 1, 1, 1], dtype=bool)
    assert held(node, score, 7.5, 2.0, backed=backed).tolist() == [1, 1, 0, 0, 0, 0, 1, 1]


def spliced_run(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A run along 150 nodes with :data:`SPLICE` views of elsewhere after its first 75
    frames: ``(diff, node links, truth)``, truth -1 where the place is not in the map."""
    queries, nodes, _ = noisy_route(rng, n=150, noise=1.0)
    other = rng.normal(size=(SPLICE, 64))
    run = np.concatenate([queries[:75], other, queries[75:]])
    truth = np.concatenate([np.arange(75), np.full(SPLICE, -1), np.arange(75, 150)])
    return difference_matrix(run, nodes), node_links(nodes), truth


def test_a_splice_of_elsewhere_is_let_go_within_a_few_frames() -> None:
    """Through 40 spliced frames the hold lets go as soon as the score does (the frames
    back nothing), and holds the run again once it is back on the route."""
    diff, links, truth = spliced_run(np.random.default_rng(0))
    ans = localise_differences(diff, SequenceConfig(), links)
    plain = localise_differences(diff, UNHELD, links)
    off = truth < 0
    first_refused = int(np.flatnonzero(~ans.in_map[off])[0])
    assert first_refused <= 12 and not ans.in_map[off][first_refused:].any()
    assert ans.in_map[off].sum() == plain.in_map[off].sum()  # not one spliced frame more
    back = np.flatnonzero(~off)[75:]
    assert ans.in_map[back[30:]].all()
    score_only = held(plain.node, plain.score, 7.5, 2.0)  # the lock alone keeps them all
    assert score_only[off].all()


def test_a_station_stays_in_the_map() -> None:
    """The teach run stood: 40 near-equal nodes of one view (apart by more than
    ``same_place``). The posterior spreads over them, so the score alone refuses most of
    them; each frame still backs its node, so the hold keeps all 40, none wrong."""
    rng = np.random.default_rng(0)
    nodes = rng.normal(size=(150, 64))
    nodes[60:100] = nodes[60] + 0.05 * rng.normal(size=(40, 64))
    diff = difference_matrix(nodes + rng.normal(size=nodes.shape), nodes)
    ans = localise_differences(diff, SequenceConfig(), node_links(nodes))
    plain = localise_differences(diff, UNHELD, node_links(nodes))
    ok = np.abs(ans.node - np.arange(150)) <= 1
    np.testing.assert_array_equal(ans.node, plain.node)
    np.testing.assert_array_equal(ans.score, plain.score)  # the hold moves no answer
    assert ok[60:100].all() and (plain.in_map & ok)[60:100].sum() <= 14
    assert ans.in_map[60:100].all() and not (ans.in_map & ~ok).any()


def test_a_tunnel_and_the_routes_end_back_nothing() -> None:
    """Textureless views (a tunnel: constant rows) and the route's last node are never
    held: the hold adds no frame there to what the score puts in the map."""
    rng = np.random.default_rng(1)
    queries, nodes, _ = noisy_route(rng, n=120, noise=1.0)
    diff = difference_matrix(queries, nodes)
    diff[60:80] = 0.0  # the textureless rule's constant rows
    ans = localise_differences(diff, SequenceConfig(), node_links(nodes))
    plain = localise_differences(diff, UNHELD, node_links(nodes))
    assert not (ans.in_map & ~plain.in_map)[60:80].any()
    last = ans.node == nodes.shape[0] - 1
    assert not (ans.in_map & ~plain.in_map)[last].any()


def test_the_hold_is_the_hmms_alone_and_off_without_a_standout() -> None:
    diff, links, _ = spliced_run(np.random.default_rng(2))
    seq = SequenceConfig(method="seqslam")
    a, b = (
        localise_differences(diff, seq, links),
        localise_differences(diff, replace(seq, hold_standout=None), links),
    )
    np.testing.assert_array_equal(a.in_map, b.in_map)
    np.testing.assert_array_equal(a.in_map, a.score >= seq.min_score)
    plain = localise_differences(diff, UNHELD, links)
    np.testing.assert_array_equal(plain.in_map, plain.score >= UNHELD.min_score)
    np.testing.assert_array_equal(backed_hold(diff, plain.node, plain.score, UNHELD), plain.in_map)
    assert (SequenceConfig().hold_standout, SequenceConfig().hold_near) == (1.0, 0.5)
