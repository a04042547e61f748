"""The place index of a map and the localiser's settings, which the map keeps
(:class:`~topo_nav.mapping.topomap.TopoMap` holds both); the localiser that queries
them is :mod:`.localise`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .holistic import HolisticConfig
from .sequence_config import SequenceConfig
from .vocabulary import InvertedIndex, Vocabulary, binary_codes

INDEX_KIND = "bow-kmajority-tfidf"
VERIFY_RULES = ("min-inliers", "a-contrario")
VERIFY_MATCHERS = ("features", "lighterglue")
SECTORS = 12  # the 30-degree azimuth sectors LocaliserConfig.min_inlier_sectors counts


@dataclass(frozen=True)
class LocaliserConfig:
    """Settings of the place index and of verification.

    Attributes
    ----------
    branching, depth : int
        Vocabulary tree shape: ``branching ** depth`` words. ``depth=None`` chooses
        it from the map's size (:meth:`tree_depth`): about one word per 100
        descriptors, at least 10^4 and at most 2 x 10^5 words.
    train_descriptors : int
        At least this many descriptors (all, in a smaller map), drawn at random from
        the map, train the vocabulary; twice the word count when that is more, up
        to 300,000.
    iterations : int
        k-majority iterations per tree node.
    candidates : int
        Best-scoring nodes verified geometrically.
    rank : {"rms", "inliers"}
        Order of the verified candidates: by the RMS separation-angle error of their
        inliers (the paper's image-only distance, Eq. 1-2; smallest first, among
        those with at least half the best inlier count) or by their inlier count
        (largest first).
    verify_features : int or "features"
        Verification matches only the strongest this many features of each view
        (features are stored strongest first; a tiled view's, an equal share from
        each tile: ``verify.strongest``), which keeps a query's cost low; 0 uses all
        of them. ``"features"`` (the default): the budget the map's features measured
        best (``verify.verify_budget``): 200 a tile for XFeat's tiled views
        (panoramas, fisheyes), 300 for any other.
    verify_rule : {"min-inliers", "a-contrario"}
        When a candidate counts as verified. ``"min-inliers"``: at least
        ``min_inliers`` inliers. ``"a-contrario"``: when its inliers are more than
        chance gives, ``log10 NFA < max_log10_nfa`` with NFA the number of false alarms
        of ``k`` inliers among the ``n`` matches tried
        (:func:`topo_nav.core.acontrario.log10_nfa`, Moisan & Stival 2004), a bar that
        grows with the matches tried. Not the default: on real TUM frames it answers as
        the fixed count does, but on the ``house`` stand-in it accepted 6 of 6 panoramas
        of a room the map leaves out. Their inliers are false matches of look-alike
        things (next to none lies on the two views' true geometry) that fit a wrong
        planar model far more often than the test's background of independent matches
        allows (``tools/bench_place_house.py``).
    max_log10_nfa : float
        The a-contrario bar: 0 is NFA < 1 (epsilon = 1, the standard choice, not
        fitted); lower is stricter.
    min_inliers : int
        Inliers a candidate needs to count as verified under ``"min-inliers"``.
    verify_threshold_deg : float, "features" or "vision"
        Largest angular residual, degrees, of a verification inlier. ``"vision"``: the
        vision's ``threshold_deg`` (what maps written before this field verified with).
        ``"features"`` (the default): what the map's features measured best
        (``verify.verify_threshold``): 2 pixels at the centre of XFeat's tiles, never
        more than the vision's threshold (0.35 deg at 2048 x 1024), where false matches
        fit a model about in proportion to the threshold and XFeat's true ones, found on
        whole pixels, mostly lie within it; the vision's threshold for any other. The
        map builder's loop-closure search reads ``"features"`` in both as they were
        before (``verify.as_before``): its checks were chosen on those candidates.
    verify_cheirality : bool
        Verification's RANSAC also drops inliers that triangulate behind either view
        (:func:`topo_nav.core.epipolar.reject_outliers`); off by default (counting
        inliers needs no pose, and on the ``house`` stand-in it kept the negatives' counts).
    min_inlier_sectors : int
        A candidate of a query view that reaches every direction (its features occupy
        all 12 sectors of 30 degrees of azimuth: a panorama) counts as verified only
        when its inliers occupy at least this many of those sectors
        (``verify.crowded``); a narrower view (a pinhole's 60 degrees reaches at most
        4) is never judged by it. 0 (the default, and the value of maps written
        before it) turns it off. Look-alike things give inliers crowded on one object,
        but not always: on the ``house`` stand-in the level chosen on seed 0 (2, with
        600 features verified: 13 of 20 right, 0 wrong, 0 of 6 negatives against 11, 0,
        0 for 300 verified within 1 deg) verified a wrong room on seed 1 (18 of 20, 1
        wrong, 1 of 6 against 16, 0, 1), so it is not on; today's defaults give 14, 0, 0
        and 18, 0, 0 there (``tools/bench_place_house.py``).
    verify_ratio : float
        Lowe's ratio of verification's matches where the features' own matching has
        none (XFeat's mutual nearest neighbours): on real TUM frames, without it
        places the map does not hold verified with up to 22 inliers, with 0.8 with none
        (``tools/bench_place_features.py``). 1 turns it off.
    verify_direction : bool
        A candidate counts as verified only when a robot could also home on its match
        (``vision.camera_direction.homes``: the camera's direction estimator gives a direction its
        gate, chosen on real TUM pairs, passes). Not the default: on real TUM frames it
        refused the nearest frame 9 and 14 cm away, where the eight-point solver pointed
        61 and 80 degrees from the five-point one (a short baseline, not a wrong place),
        so XFeat's tuning part answered the nearest frame for 1 of 4 queries instead of
        3 (``tools/bench_place_features.py``); a place recognised is not always one
        with a direction to it yet.
    verify_matcher : {"features", "lighterglue"}
        How verification matches a query with a candidate. ``"features"``: the
        features' own matching (with ``verify_ratio``). ``"lighterglue"``: LighterGlue,
        the learned matcher XFeat's authors trained on real photographs
        (:mod:`topo_nav.vision.lighterglue`; XFeat features only), which sees every
        keypoint's neighbours and position and leaves features of things the other
        view does not show unmatched; the inliers it gives are counted as before.
    seed : int
        Seeds vocabulary training and each verification's RANSAC.
    holistic : HolisticConfig
        How the localiser's ``localise_sequence`` turns thumbnails into holistic
        descriptors (a preset of :data:`topo_nav.mapping.holistic.PRESETS`, say).
    sequence : SequenceConfig
        The route localiser of ``Localiser.localise_sequence``.
    """

    branching: int = 10
    depth: int | None = None
    train_descriptors: int = 100_000
    iterations: int = 8
    candidates: int = 5
    rank: str = "rms"
    verify_features: int | Literal["features"] = "features"
    verify_rule: str = "min-inliers"
    max_log10_nfa: float = 0.0
    min_inliers: int = 20
    verify_threshold_deg: float | Literal["features", "vision"] = field(
        default="features", metadata={"absent": "vision"}
    )
    verify_cheirality: bool = False
    min_inlier_sectors: int = field(default=0, metadata={"absent": 0})
    verify_ratio: float = 0.8
    verify_direction: bool = False
    verify_matcher: str = field(default="features", metadata={"absent": "features"})
    seed: int = 0
    holistic: HolisticConfig = field(default_factory=HolisticConfig)
    sequence: SequenceConfig = field(default_factory=SequenceConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.holistic, HolisticConfig):
            raise ValueError(
                f"holistic must be a HolisticConfig, got {type(self.holistic).__name__}"
            )
        if not isinstance(self.sequence, SequenceConfig):
            raise ValueError(
                f"sequence must be a SequenceConfig, got {type(self.sequence).__name__}"
            )
        if self.branching < 2 or (self.depth is not None and self.depth < 1):
            raise ValueError(
                f"need branching >= 2 and depth >= 1, got {self.branching}, {self.depth}"
            )
        if self.depth is not None and self.branching**self.depth > 2_000_000:
            raise ValueError(
                f"branching ** depth must be at most 2e6, got {self.branching**self.depth}"
            )
        if self.train_descriptors < self.branching:
            raise ValueError(
                f"train_descriptors must be >= branching, got {self.train_descriptors}"
            )
        if self.rank not in ("rms", "inliers"):
            raise ValueError(f"rank must be 'rms' or 'inliers', got {self.rank!r}")
        if self.candidates < 1:
            raise ValueError(f"candidates must be at least 1, got {self.candidates}")
        if self.verify_rule not in VERIFY_RULES:
            raise ValueError(
                f"verify_rule must be one of {', '.join(map(repr, VERIFY_RULES))}, "
                f"got {self.verify_rule!r}"
            )
        if not (isinstance(self.max_log10_nfa, (int, float)) and math.isfinite(self.max_log10_nfa)):
            raise ValueError(f"max_log10_nfa must be a finite number, got {self.max_log10_nfa!r}")
        if self.min_inliers < 1:
            raise ValueError(f"min_inliers must be at least 1, got {self.min_inliers}")
        if not 0 <= self.min_inlier_sectors <= SECTORS:
            raise ValueError(
                f"min_inlier_sectors must lie in 0 .. {SECTORS}, got {self.min_inlier_sectors!r}"
            )
        if self.verify_matcher not in VERIFY_MATCHERS:
            raise ValueError(
                f"verify_matcher must be one of {', '.join(map(repr, VERIFY_MATCHERS))}, "
                f"got {self.verify_matcher!r}"
            )
        if not 0.0 < self.verify_ratio <= 1.0:
            raise ValueError(f"verify_ratio must lie in (0, 1], got {self.verify_ratio!r}")
        k = self.verify_features
        if k != "features" and (isinstance(k, bool) or not isinstance(k, int) or k < 0):
            raise ValueError(f"verify_features must be a count >= 0 or 'features', got {k!r}")
        t = self.verify_threshold_deg
        named = isinstance(t, str) and t in ("features", "vision")
        number = isinstance(t, int | float) and not isinstance(t, bool)
        if not named and not (number and math.isfinite(t) and t > 0):
            raise ValueError(
                "verify_threshold_deg must be a positive number of degrees, 'features' or "
                f"'vision', got {t!r}"
            )

    def tree_depth(self, descriptors: int) -> int:
        """The vocabulary depth for a map of ``descriptors`` descriptors."""
        if self.depth is not None:
            return self.depth
        b = self.branching
        target = min(max(descriptors / 100.0, 1e4), 2e5)
        depth = max(1, math.ceil(math.log(target) / math.log(b) - 1e-9))
        while depth > 1 and b**depth > 2e5:
            depth -= 1
        return depth

    def training_size(self, words: int) -> int:
        """How many descriptors train a vocabulary of ``words`` words."""
        return max(self.train_descriptors, min(2 * words, 300_000))


@dataclass(frozen=True)
class PlaceIndex:
    """The vocabulary and inverted index over a list of nodes."""

    node_ids: tuple[str, ...]
    vocabulary: Vocabulary
    inverted: InvertedIndex

    @classmethod
    def build(
        cls, descriptors: dict[str, NDArray[np.generic]], config: LocaliserConfig
    ) -> PlaceIndex:
        """Train a vocabulary on (a sample of) ``descriptors`` and index every node."""
        ids = tuple(descriptors)
        rng = np.random.default_rng(config.seed)
        codes = [binary_codes(descriptors[n]) for n in ids]
        nonempty = [c for c in codes if c.shape[0]]
        if not nonempty:
            raise ValueError("cannot build a place index: the map holds no descriptors")
        pool = np.concatenate(nonempty)
        depth = config.tree_depth(pool.shape[0])
        size = config.training_size(config.branching**depth)
        if pool.shape[0] > size:
            pool = pool[rng.choice(pool.shape[0], size, replace=False)]
        vocab = Vocabulary.train(pool, rng, config.branching, depth, config.iterations)
        words = [vocab.quantise(c) for c in codes]
        return cls(ids, vocab, InvertedIndex.build(words, vocab.words))

    def scores(self, descriptors: NDArray[np.generic]) -> NDArray[np.float64]:
        """Index score ``(nodes,)`` of a query against every node."""
        return self.inverted.scores(self.vocabulary.quantise(descriptors))

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Plain arrays for ``index.npz``."""
        return {
            "index_kind": np.array(INDEX_KIND),
            "node_ids": np.array(self.node_ids, dtype=np.str_),
            **self.vocabulary.to_arrays(),
            **self.inverted.to_arrays(),
        }

    @classmethod
    def from_arrays(cls, a: dict[str, NDArray[Any]]) -> PlaceIndex:
        """Inverse of :meth:`to_arrays`; ``ValueError`` when an array is missing or bad."""
        if "index_kind" not in a or str(a["index_kind"]) != INDEX_KIND:
            raise ValueError(f"index kind is not {INDEX_KIND!r}")
        if "node_ids" not in a or a["node_ids"].ndim != 1:
            raise ValueError("index array node_ids is missing or not (N,)")
        inv = InvertedIndex.from_arrays(a)
        ids = tuple(str(s) for s in a["node_ids"].tolist())
        if inv.places != len(ids):
            raise ValueError(f"index covers {inv.places} places but names {len(ids)} nodes")
        vocab = Vocabulary.from_arrays(a)
        if inv.idf.size != vocab.words:
            raise ValueError(f"index has {inv.idf.size} word weights for {vocab.words} words")
        return cls(ids, vocab, inv)
