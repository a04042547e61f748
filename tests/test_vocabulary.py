"""The bag of binary words: Hamming distances, k-majority clustering, the vocabulary tree
and the tf-idf inverted index."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.mapping.vocabulary import InvertedIndex, Vocabulary, binary_codes, hamming, kmajority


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
