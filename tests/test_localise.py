"""The bag of binary words, the inverted index, and the localiser on rendered views."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from topo_nav.io.sources import ImageFolderSource, render_view
from topo_nav.mapping.localise import (
    Localiser,
    LocaliserConfig,
    PlaceIndex,
    ensure_index,
    localiser_config_of,
    vision_config_of,
)
from topo_nav.mapping.topomap import TopoMap, load_map, save_map
from topo_nav.mapping.vocabulary import InvertedIndex, Vocabulary, binary_codes, hamming, kmajority
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import VisionConfig, snapshot_from_image

DATASET = Path(__file__).resolve().parent.parent / "datasets" / "apartment_seq"


def _clustered_codes(rng, clusters=6, per=60, flips=12):
    centres = rng.integers(0, 256, (clusters, 32), dtype=np.uint8)
    bits = np.unpackbits(centres, axis=1).repeat(per, axis=0)
    noise = np.zeros_like(bits)
    for row in noise:
        row[rng.choice(256, flips, replace=False)] = 1
    return centres, np.packbits(bits ^ noise, axis=1), np.arange(clusters).repeat(per)


def test_hamming_matches_bit_count():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (5, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (7, 32), dtype=np.uint8)
    expect = np.unpackbits(a[:, None] ^ b[None], axis=2).sum(axis=2)
    assert np.array_equal(hamming(a, b), expect)


def test_kmajority_recovers_separated_clusters():
    rng = np.random.default_rng(1)
    centres, codes, truth = _clustered_codes(rng)
    found, labels = kmajority(codes, 6, np.random.default_rng(2))
    # Each true cluster maps to one found cluster, and its centre is the true centre.
    for c in range(6):
        members = labels[truth == c]
        assert np.all(members == members[0])
        assert hamming(found[[members[0]]], centres[[c]])[0, 0] <= 4


def test_vocabulary_words_and_round_trip():
    rng = np.random.default_rng(3)
    _, codes, truth = _clustered_codes(rng, clusters=8, per=40)
    vocab = Vocabulary.train(codes, np.random.default_rng(4), branching=4, depth=2)
    words = vocab.quantise(codes)
    assert words.min() >= 0 and words.max() < vocab.words == 16
    # Codes of one cluster share their word far more often than codes of two clusters.
    same = np.mean(
        [np.mean(words[truth == c] == np.bincount(words[truth == c]).argmax()) for c in range(8)]
    )
    assert same > 0.9
    back = Vocabulary.from_arrays(vocab.to_arrays())
    assert np.array_equal(back.quantise(codes), words)
    with pytest.raises(ValueError, match="vocab_centres_1"):
        Vocabulary.from_arrays(
            {k: v for k, v in vocab.to_arrays().items() if k != "vocab_centres_1"}
        )


def test_inverted_index_scores_each_place_highest_against_itself():
    rng = np.random.default_rng(5)
    places = [rng.integers(0, 500, 80) for _ in range(30)]
    index = InvertedIndex.build(places, 500)
    for p, words in enumerate(places):
        s = index.scores(words)
        assert int(np.argmax(s)) == p
        assert s[p] == pytest.approx(1.0, abs=1e-5)
        assert np.all(s >= 0) and np.all(s <= 1 + 1e-6)
    back = InvertedIndex.from_arrays(index.to_arrays())
    assert np.allclose(back.scores(places[3]), index.scores(places[3]))


def test_sift_descriptors_are_binarised():
    d = np.random.default_rng(6).normal(size=(10, 128)).astype(np.float32)
    codes = binary_codes(d)
    assert codes.shape == (10, 16) and codes.dtype == np.uint8


@pytest.fixture(scope="module")
def small_map():
    """Every fourth frame of the shipped sequence as a node (10 nodes)."""
    camera = Equirectangular(512, 256)
    vision = VisionConfig(planar=True)
    frames = list(ImageFolderSource(DATASET / "images", DATASET / "poses.csv"))
    m = TopoMap(camera=camera, features={"planar": True})
    for f in frames[::4]:
        m.add_node(m.next_node_id(), snapshot_from_image(f.image, camera, vision, 64, f.pose))
    for a, b in zip(m.nodes, m.nodes[1:], strict=False):
        m.add_edge(a, b)
    config = LocaliserConfig(branching=8, depth=3)
    ensure_index(m, config)
    return m, frames, config


def test_localiser_finds_the_node_of_an_in_between_frame(small_map):
    m, frames, config = small_map
    loc = Localiser(m, config)
    for i in (2, 9, 22, 37):
        answer = loc.localise_image(frames[i].image)
        assert answer.in_map
        assert answer.node in (str(i // 4), str(min(i // 4 + 1, 9)))
        assert answer.candidates[0].inliers >= config.min_inliers
        assert [c.inliers >= config.min_inliers for c in answer.candidates] == sorted(
            (c.inliers >= config.min_inliers for c in answer.candidates), reverse=True
        )


def test_localiser_says_not_in_the_map_for_an_unmapped_room(small_map):
    from topo_nav.sim.floorplan import make_world

    m, _, config = small_map
    world = make_world("apartment")
    loc = Localiser(m, config)
    for pose in ((9.0, 1.5, 1.0, 0.3), (10.5, 6.8, 1.0, 2.0)):  # guest room, bedroom
        answer = loc.localise_image(render_view(world, m.camera, pose, seed=3))
        assert not answer.in_map and answer.node is None
        assert answer.to_json()["node"] is None


def test_save_load_and_query_give_the_same_answers(small_map, tmp_path):
    m, frames, config = small_map
    save_map(m, tmp_path / "m")
    back = load_map(tmp_path / "m")
    assert localiser_config_of(back) == config
    assert vision_config_of(back).planar
    before = Localiser(m, config)
    after = Localiser(back)  # the saved index and settings, not a new one
    assert after.index.node_ids == before.index.node_ids
    for i in (1, 14, 30):
        a = before.localise_image(frames[i].image)
        b = after.localise_image(frames[i].image)
        assert a.to_json() == b.to_json()


def test_index_is_rebuilt_when_the_map_changed(small_map):
    m, _, config = small_map
    arrays = PlaceIndex.from_arrays(m.index_arrays).to_arrays()
    m2 = TopoMap(camera=m.camera, features=m.features, meta=m.meta)
    for n in m.nodes[:5]:
        m2.add_node(n, m.snapshot(n))
    m2.index_arrays = arrays  # stale: names ten nodes
    assert Localiser(m2, config).index.node_ids == tuple(m.nodes[:5])
    with pytest.raises(ValueError, match="index kind"):
        PlaceIndex.from_arrays({})
