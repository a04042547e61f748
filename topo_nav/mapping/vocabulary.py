"""A bag of binary words: a hierarchical k-majority vocabulary and a tf-idf inverted index.

Binary descriptors (ORB: 32 bytes = 256 bits) are clustered into a tree of
``branching ** depth`` leaves ("words") by k-majority: k-medoids-style seeding by
Hamming distance, then alternating assignment to the nearest centre and a bitwise
majority vote for each centre. A descriptor is quantised by descending the tree, which
costs ``branching * depth`` distance computations instead of one per word.

Each place (map node) becomes a tf-idf weighted, L1-normalised word histogram; an
inverted index (word -> the places holding it, with their weights) scores a query
against every place in time proportional to the postings it touches, not to the
number of places. The score is the L1 similarity ``sum_w min(q_w, d_w)`` in [0, 1].
Float descriptors (SIFT) are binarised first (each dimension against its median).

Everything here is arrays in, arrays out; ``to_arrays`` / ``from_arrays`` give the
form saved beside a map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def _words64(codes: NDArray[np.uint8]) -> NDArray[np.uint64]:
    """Packed codes ``(N, B)`` viewed as ``(N, ceil(B / 8))`` uint64 words (zero-padded)."""
    n, b = codes.shape
    pad = (-b) % 8
    if pad:
        codes = np.concatenate([codes, np.zeros((n, pad), np.uint8)], axis=1)
    return np.ascontiguousarray(codes).view(np.uint64)


def binary_codes(descriptors: NDArray[np.generic]) -> NDArray[np.uint8]:
    """Descriptors as packed binary codes ``(N, B)`` uint8.

    uint8 descriptors are taken as they are (ORB); float descriptors (SIFT) become one
    bit per dimension, set where the value exceeds the row's median.
    """
    d = np.asarray(descriptors)
    if d.ndim != 2:
        raise ValueError(f"descriptors must have shape (N, D), got {d.shape}")
    if d.dtype == np.uint8:
        return np.ascontiguousarray(d)
    f = d.astype(np.float32)
    bits = f > np.median(f, axis=1, keepdims=True) if f.shape[0] else f > 0
    return np.packbits(bits, axis=1)


def hamming(a: NDArray[np.uint8], b: NDArray[np.uint8]) -> NDArray[np.int32]:
    """Hamming distances ``(N, M)`` between packed codes ``a (N, B)`` and ``b (M, B)``."""
    x = np.bitwise_xor(_words64(a)[:, None, :], _words64(b)[None, :, :])
    return np.bitwise_count(x).sum(axis=2, dtype=np.int32)


def _bits(codes: NDArray[np.uint8]) -> NDArray[np.float32]:
    return np.unpackbits(codes, axis=1).astype(np.float32)


def _dist_bits(
    xb: NDArray[np.float32], xc: NDArray[np.float32], cb: NDArray[np.float32]
) -> NDArray[np.float32]:
    """Hamming distances from unpacked bits: |x| + |c| - 2 x.c (exact in float32)."""
    return xc[:, None] + cb.sum(axis=1)[None, :] - 2.0 * (xb @ cb.T)


def kmajority(
    codes: NDArray[np.uint8], k: int, rng: np.random.Generator, iterations: int = 8
) -> tuple[NDArray[np.uint8], NDArray[np.intp]]:
    """Cluster packed binary codes into at most ``k`` centres by k-majority.

    Returns ``(centres (k', B), labels (N,))`` with ``k' = min(k, distinct codes)``.
    Seeding is k-means++ (squared Hamming distance); each iteration assigns every code to its
    nearest centre and sets each centre to the bitwise majority of its members.
    """
    n = codes.shape[0]
    if n == 0:
        return codes[:0], np.zeros(0, dtype=np.intp)
    xb = _bits(codes)
    xc = xb.sum(axis=1)
    first = int(rng.integers(n))
    chosen = [first]
    d = _dist_bits(xb, xc, xb[[first]])[:, 0]
    while len(chosen) < k:
        w = d.astype(np.float64) ** 2
        total = float(w.sum())
        if total <= 0:
            break  # every code equals a chosen centre
        j = int(rng.choice(n, p=w / total))
        chosen.append(j)
        d = np.minimum(d, _dist_bits(xb, xc, xb[[j]])[:, 0])
    cb = xb[chosen]
    labels = np.argmin(_dist_bits(xb, xc, cb), axis=1)
    for _ in range(iterations):
        counts = np.bincount(labels, minlength=len(chosen)).astype(np.float32)
        onehot = np.zeros((len(chosen), n), np.float32)
        onehot[labels, np.arange(n)] = 1.0
        sums = onehot @ xb
        keep = counts > 0
        new = cb.copy()
        new[keep] = (sums[keep] * 2 > counts[keep, None]).astype(np.float32)
        new_labels = np.argmin(_dist_bits(xb, xc, new), axis=1)
        cb = new
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
    return np.packbits(cb.astype(np.uint8), axis=1), labels


@dataclass(frozen=True)
class Vocabulary:
    """A complete ``branching``-ary tree of binary centres, ``depth`` levels deep.

    ``centres[l]`` holds level ``l + 1``'s ``branching ** (l + 1)`` centres (packed
    codes) and ``valid[l]`` which of them exist; the children of node ``j`` at one
    level are ``j * branching ... j * branching + branching - 1`` at the next. Leaves
    are the words, numbered ``0 .. branching ** depth - 1``.
    """

    branching: int
    depth: int
    centres: tuple[NDArray[np.uint8], ...]
    valid: tuple[NDArray[np.bool_], ...]

    @property
    def _centres64(self) -> tuple[NDArray[np.uint64], ...]:
        cached = self.__dict__.get("_c64")
        if cached is None:
            cached = tuple(_words64(c) for c in self.centres)
            object.__setattr__(self, "_c64", cached)
        return cached

    @property
    def words(self) -> int:
        """Number of word slots (some may be unused)."""
        return self.branching**self.depth

    @classmethod
    def train(
        cls,
        codes: NDArray[np.uint8],
        rng: np.random.Generator,
        branching: int = 10,
        depth: int = 4,
        iterations: int = 8,
    ) -> Vocabulary:
        """Train on packed codes ``(N, B)``, splitting each cell by k-majority."""
        if branching < 2 or depth < 1:
            raise ValueError(f"need branching >= 2 and depth >= 1, got {branching}, {depth}")
        if codes.ndim != 2 or codes.shape[0] == 0 or codes.dtype != np.uint8:
            raise ValueError(f"codes must be a non-empty (N, B) uint8 array, got {codes.shape}")
        nbytes = codes.shape[1]
        centres, valid = [], []
        groups = [np.arange(codes.shape[0])]  # members of each node of the level above
        for level in range(depth):
            size = branching ** (level + 1)
            c = np.zeros((size, nbytes), np.uint8)
            v = np.zeros(size, bool)
            next_groups: list[NDArray[np.intp]] = [np.zeros(0, np.intp)] * size
            for parent, members in enumerate(groups):
                if members.size == 0:
                    continue
                cent, labels = kmajority(codes[members], branching, rng, iterations)
                base = parent * branching
                c[base : base + len(cent)] = cent
                v[base : base + len(cent)] = True
                for j in range(len(cent)):
                    next_groups[base + j] = members[labels == j]
            centres.append(c)
            valid.append(v)
            groups = next_groups
        return cls(branching, depth, tuple(centres), tuple(valid))

    def quantise(self, descriptors: NDArray[np.generic]) -> NDArray[np.int64]:
        """The word ``(N,)`` of each descriptor, by descent through the tree."""
        codes = _words64(binary_codes(descriptors))
        n = codes.shape[0]
        node = np.zeros(n, dtype=np.int64)
        k = self.branching
        for c, v in zip(self._centres64, self.valid, strict=True):
            child = node[:, None] * k + np.arange(k)[None, :]  # (n, k)
            x = np.bitwise_xor(codes[:, None, :], c[child])
            d = np.bitwise_count(x).sum(axis=2, dtype=np.int32)
            d[~v[child]] = np.iinfo(np.int32).max
            node = child[np.arange(n), np.argmin(d, axis=1)]
        return node

    def to_arrays(self, prefix: str = "vocab_") -> dict[str, NDArray[np.generic]]:
        """Plain arrays for an ``.npz`` (no pickle)."""
        out: dict[str, NDArray[np.generic]] = {
            f"{prefix}shape": np.array([self.branching, self.depth], dtype=np.int64)
        }
        for i, (c, v) in enumerate(zip(self.centres, self.valid, strict=True)):
            out[f"{prefix}centres_{i}"] = c
            out[f"{prefix}valid_{i}"] = v
        return out

    @classmethod
    def from_arrays(cls, a: dict[str, NDArray[np.generic]], prefix: str = "vocab_") -> Vocabulary:
        """Inverse of :meth:`to_arrays`; ``ValueError`` naming a missing or bad array."""
        shape = a.get(f"{prefix}shape")
        if shape is None or shape.shape != (2,):
            raise ValueError(f"array {prefix}shape is missing or not (2,)")
        k, depth = (int(x) for x in shape)
        centres, valid = [], []
        for i in range(depth):
            c, v = a.get(f"{prefix}centres_{i}"), a.get(f"{prefix}valid_{i}")
            size = k ** (i + 1)
            if c is None or c.ndim != 2 or c.shape[0] != size or c.dtype != np.uint8:
                raise ValueError(f"array {prefix}centres_{i} is missing or not ({size}, B) uint8")
            if v is None or v.shape != (size,):
                raise ValueError(f"array {prefix}valid_{i} is missing or not ({size},)")
            centres.append(c)
            valid.append(v.astype(bool))
        return cls(k, depth, tuple(centres), tuple(valid))


@dataclass(frozen=True)
class InvertedIndex:
    """tf-idf weighted word histograms of places, stored word by word (CSR).

    ``word_ptr (W + 1,)``: postings of word ``w`` are ``word_ptr[w]:word_ptr[w + 1]``
    of ``place (P,)`` and ``weight (P,)``; ``idf (W,)``; ``places`` is the count.
    """

    idf: NDArray[np.float64]
    word_ptr: NDArray[np.int64]
    place: NDArray[np.int32]
    weight: NDArray[np.float32]
    places: int

    @classmethod
    def build(cls, words_per_place: list[NDArray[np.int64]], n_words: int) -> InvertedIndex:
        """Index places given the word of each of their descriptors."""
        n = len(words_per_place)
        df = np.zeros(n_words, dtype=np.int64)
        for w in words_per_place:
            df[np.unique(w)] += 1
        idf = np.where(df > 0, np.log(max(n, 1) / np.maximum(df, 1)), 0.0)
        rows_w, rows_p, rows_v = [], [], []
        for p, w in enumerate(words_per_place):
            u, vec = _histogram(w, idf)
            rows_w.append(u)
            rows_p.append(np.full(u.size, p, np.int32))
            rows_v.append(vec.astype(np.float32))
        ws = np.concatenate(rows_w) if rows_w else np.zeros(0, np.int64)
        ps = np.concatenate(rows_p) if rows_p else np.zeros(0, np.int32)
        vs = np.concatenate(rows_v) if rows_v else np.zeros(0, np.float32)
        order = np.argsort(ws, kind="stable")
        ptr = np.concatenate([[0], np.cumsum(np.bincount(ws, minlength=n_words))])
        return cls(idf, ptr.astype(np.int64), ps[order], vs[order], n)

    def scores(self, words: NDArray[np.int64]) -> NDArray[np.float64]:
        """L1 similarity ``(places,)`` of a query's words against every place."""
        u, q = _histogram(words, self.idf)
        if u.size == 0 or self.places == 0:
            return np.zeros(self.places)
        starts, ends = self.word_ptr[u], self.word_ptr[u + 1]
        lengths = ends - starts
        total = int(lengths.sum())
        if total == 0:
            return np.zeros(self.places)
        # Gather every posting of the query's words in one vectorised step.
        first = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
        idx = first + np.arange(total)
        w = np.minimum(np.repeat(q, lengths), self.weight[idx])
        return np.bincount(self.place[idx], weights=w, minlength=self.places)

    def to_arrays(self, prefix: str = "inv_") -> dict[str, NDArray[np.generic]]:
        """Plain arrays for an ``.npz`` (no pickle)."""
        return {
            f"{prefix}idf": self.idf,
            f"{prefix}word_ptr": self.word_ptr,
            f"{prefix}place": self.place,
            f"{prefix}weight": self.weight,
            f"{prefix}places": np.array([self.places], dtype=np.int64),
        }

    @classmethod
    def from_arrays(cls, a: dict[str, NDArray[np.generic]], prefix: str = "inv_") -> InvertedIndex:
        """Inverse of :meth:`to_arrays`; ``ValueError`` naming a missing or bad array."""
        for k in ("idf", "word_ptr", "place", "weight", "places"):
            if f"{prefix}{k}" not in a:
                raise ValueError(f"array {prefix}{k} is missing")
        idf, ptr = a[f"{prefix}idf"], a[f"{prefix}word_ptr"]
        place, weight = a[f"{prefix}place"], a[f"{prefix}weight"]
        if idf.ndim != 1 or ptr.shape != (idf.size + 1,):
            raise ValueError(f"{prefix}word_ptr must be ({idf.size + 1},), got {ptr.shape}")
        if place.shape != weight.shape or place.shape != (int(ptr[-1]),):
            raise ValueError(f"{prefix}place and {prefix}weight must be ({int(ptr[-1])},)")
        return cls(idf, ptr, place, weight, int(a[f"{prefix}places"][0]))


def _histogram(
    words: NDArray[np.int64], idf: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Distinct words and their L1-normalised tf-idf weights."""
    u, counts = np.unique(np.asarray(words, dtype=np.int64), return_counts=True)
    v = counts * idf[u]
    keep = v > 0
    u, v = u[keep], v[keep]
    s = v.sum()
    return u, (v / s if s > 0 else v)
