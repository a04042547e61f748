"""Place recognition over a map: a global bag-of-words index, then geometric verification.

``Localiser.localise(snapshot)`` scores every node with the tf-idf inverted index of
:mod:`topo_nav.mapping.vocabulary` (a hierarchical k-majority vocabulary trained on the map's
own descriptors), takes the best ``candidates`` nodes, matches the query's features
against each of them (:mod:`topo_nav.mapping.verify`; by the features' own matching, or
by LighterGlue with ``LocaliserConfig.verify_matcher``) and keeps the matches that
survive RANSAC on the epipolar
constraint for bearings (:func:`topo_nav.vision.features.reject_outliers`, with the
localiser's own settings, :mod:`~topo_nav.mapping.verify`'s: the strongest features of
each view, Lowe's ratio ``verify_ratio``, a threshold of pixels at the tiles' centre,
and the map's planar or general motion). A node is
*verified* when at least ``min_inliers`` matches survive (or, with
``LocaliserConfig.verify_rule`` ``"a-contrario"``, when its inliers are more than chance
gives among the matches tried: :mod:`topo_nav.core.acontrario`); verified candidates
rank first, by the RMS separation-angle error of their inliers (the paper's image-only
distance), and when none verifies the answer is "not in the map". Each candidate carries
its ``log10 NFA`` whichever rule decides. With ``LocaliserConfig.min_inlier_sectors``, a
panorama's candidate also needs its inliers spread over that many 30-degree sectors of
azimuth (:func:`~topo_nav.mapping.verify.crowded`): look-alike things give inliers
crowded on one object.

A node with several experiences (:meth:`TopoMap.experiences`, learned by repeat runs
under other conditions) is indexed by the descriptors of all of them, and a candidate
is verified against each: the closest experience (most inliers) answers for the node.

The index is built with the map and saved with it (``TopoMap.index``, written to
``index.npz``); a localiser over a map whose saved index no longer fits (other nodes,
another vocabulary shape) builds a fresh one for itself. The localiser only reads the
map: it never writes the index or the settings back. Verification draws from a
generator seeded afresh for each pair, so the same map and query give the same answer
in every process.

A run of views taken in order along the map's route is localised by appearance
(:meth:`Localiser.localise_sequence`): each node's thumbnail and each view, resized
alike, become holistic descriptors (:mod:`topo_nav.mapping.holistic`) and the route
HMM of :mod:`topo_nav.mapping.sequence` places every view among the nodes in teach
order. That needs no features, so it works on a map without a camera model (built
with ``topo-nav map build --camera none``), which has no place index. On a map with
one, each view is also localised as :meth:`Localiser.localise` does it, and a view
that verifies is placed where it verifies: the HMM's threshold was chosen on Nordland's
routes of a thousand frames and more, and on a map of keyframes it places few views.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..vision.features import check_map_kind, descriptor_kind
from ..vision.matching import ViewMatch, VisionConfig, snapshot_from_image, thumbnail
from .holistic import describe
from .place_index import LocaliserConfig, PlaceIndex
from .sequence import SequenceConfig, localise_sequence
from .verify import Verifier, check_matcher, view_sectors

if TYPE_CHECKING:
    from .topomap import TopoMap


class Candidate(NamedTuple):
    """One ranked answer: a node, its index score in [0, 1], its inliers, ``refused``,
    the check of :data:`~.verify.REFUSALS` that refused it (None: it verifies, see
    :attr:`verified`), their ``log10 NFA`` (the a-contrario number of false alarms,
    :func:`~topo_nav.core.acontrario.log10_nfa`; ``inf`` when nothing could be tested)
    and their RMS separation-angle error in degrees (paper Eq. 1-2; ``inf`` with too
    few), by which ``rank="rms"`` orders verified ones."""

    node: str
    score: float
    inliers: int
    refused: str | None = "inliers"
    log10_nfa: float = math.inf
    rms_deg: float = math.inf

    @property
    def verified(self) -> bool:
        """Whether the inliers verify the node (``LocaliserConfig.verify_rule`` and the
        map's other checks): no check refused it."""
        return self.refused is None


@dataclass(frozen=True)
class Localisation:
    """The localiser's answer.

    ``candidates`` are ranked: verified ones first (smallest RMS separation-angle
    error first, or most inliers first, as configured), then the rest by score.
    ``in_map`` is False ("not in the map") when none verified; ``matches`` holds the
    ratio-tested matches each candidate had before outlier rejection.
    """

    candidates: tuple[Candidate, ...]
    in_map: bool
    matches: dict[str, int]

    @property
    def node(self) -> str | None:
        """The node the robot is at, or None when not in the map."""
        return self.candidates[0].node if self.in_map else None

    @property
    def score(self) -> float:
        """The index score of the best candidate (0 with no candidate)."""
        return self.candidates[0].score if self.candidates else 0.0

    def to_json(self, name: Callable[[str], str | None] | None = None) -> dict[str, Any]:
        """The ``topo-nav localise --json`` object; ``name`` gives a node's place name
        (``TopoMap.name``) for the fields ``name`` (null when none or not in the map)."""
        name = name or _no_name
        return {
            "node": self.node,
            "name": None if self.node is None else name(self.node),
            "score": float(self.score),
            "candidates": [
                {
                    "node": c.node,
                    "name": name(c.node),
                    "score": float(c.score),
                    "inliers": int(c.inliers),
                    "verified": bool(c.verified),
                    "log10_nfa": float(c.log10_nfa) if math.isfinite(c.log10_nfa) else None,
                    "rms_deg": float(c.rms_deg) if math.isfinite(c.rms_deg) else None,
                    "refused": c.refused,
                }
                for c in self.candidates
            ],
            "in_map": bool(self.in_map),
        }


class RoutePlace(NamedTuple):
    """One view's answer of :meth:`Localiser.localise_sequence`.

    ``node`` is the node the view verifies at, else the sequence's best node of the
    route (a guess when not ``in_map``); ``score`` how far the sequence's best node
    stands out of the rest (:mod:`topo_nav.mapping.sequence`); ``in_map`` whether the
    view verifies, or the score reaches ``SequenceConfig.min_score``, or the hold keeps
    it there (:mod:`topo_nav.mapping.hold`). ``verified`` is None where the map has no
    features to verify with, and ``inliers`` the verified node's inliers (None unless
    ``verified``).
    """

    node: str
    score: float
    in_map: bool
    verified: bool | None = None
    inliers: int | None = None

    def to_json(self, name: Callable[[str], str | None] | None = None) -> dict[str, Any]:
        """``{"node", "name", "score", "in_map", "verified", "inliers"}``; ``node`` and
        ``name`` are null when not in the map, as in :meth:`Localisation.to_json`."""
        node = self.node if self.in_map else None
        return {
            "node": node,
            "name": None if node is None else (name or _no_name)(node),
            "score": float(self.score),
            "in_map": bool(self.in_map),
            "verified": self.verified,
            "inliers": self.inliers,
        }


def _no_name(node: str) -> None:
    return None


class Localiser:
    """Finds where a view is in a map: index scores, then verified candidates.

    ``config`` and ``vision`` default to the settings the map was built with
    (``TopoMap.localiser``, ``TopoMap.vision``). The map is only read. A map whose
    nodes hold no features (appearance only) has no index: :meth:`localise` answers
    "not in the map", and :meth:`localise_sequence` is the way to place views in it.
    """

    def __init__(
        self,
        topomap: TopoMap,
        config: LocaliserConfig | None = None,
        vision: VisionConfig | None = None,
    ) -> None:
        from .topomap import TopoMap

        if not isinstance(topomap, TopoMap):  # a path: load_map reads the map there
            raise TypeError(
                f"Localiser needs a TopoMap (load_map(path)), got {type(topomap).__name__}"
            )
        self.map = topomap
        self.config = config or topomap.localiser
        self.vision = vision or topomap.vision
        check_map_kind(
            topomap.vision.features.detector, self.vision.features.detector, "localised against"
        )
        check_matcher(self.config.verify_matcher, self.vision)
        self.index = ensure_index(topomap, self.config)
        self._verifier = Verifier(self.config, self.vision, topomap.camera)
        if self.config.verify_direction and topomap.camera is None and self.index is not None:
            raise ValueError("verify_direction needs the map's camera model; this map has none")
        ids = self.index.node_ids if self.index is not None else ()
        self._pos = {n: i for i, n in enumerate(ids)}
        self._holistic: dict[str, NDArray[np.float32]] = {}
        self._thumbnail_width: int | None = None

    def localise(
        self, query: Snapshot, exclude: frozenset[str] | set[str] = frozenset()
    ) -> Localisation:
        """Rank the map's nodes for ``query``; nodes in ``exclude`` are never returned.

        ``query`` must be made with the map's camera and vision settings
        (:meth:`snapshot`).
        """
        if len(query):
            check_map_kind(
                self.vision.features.detector, descriptor_kind(query), "localised against"
            )
        if len(query) == 0 or self.index is None or len(self.index.node_ids) == 0:
            return Localisation((), False, {})
        scores = self.index.scores(query.descriptors)
        if exclude:
            drop = [self._pos[n] for n in exclude if n in self._pos]
            scores[drop] = -1.0
        k = min(self.config.candidates, scores.size)
        top = np.argpartition(-scores, k - 1)[:k]
        top = top[np.argsort(-scores[top], kind="stable")]
        top = top[scores[top] > 0]
        found: list[Candidate] = []
        matches: dict[str, int] = {}
        view = view_sectors(query, self.config)
        for i in top:
            node = self.index.node_ids[int(i)]
            match, rms, spread = self._verify_node(query, node)
            matches[node] = match.matches
            refused, nfa = self._verifier.judge(match, spread, view)
            rms_deg = math.degrees(rms)
            found.append(Candidate(node, float(scores[i]), match.inliers, refused, nfa, rms_deg))
        ok = [c for c in found if c.verified]
        rest = [c for c in found if not c.verified]
        ok.sort(key=lambda c: (-c.inliers, -c.score))
        if self.config.rank == "rms" and ok:
            # Among candidates with at least half the best inlier count, the smallest
            # angle error wins; a weakly verified one stays behind (its error is noisy).
            strong = [c for c in ok if 2 * c.inliers >= ok[0].inliers]
            weak = [c for c in ok if 2 * c.inliers < ok[0].inliers]
            ok = sorted(strong, key=lambda c: (c.rms_deg, -c.inliers)) + weak
        return Localisation(tuple(ok + rest), bool(ok), matches)

    def _verify_node(self, query: Snapshot, node: str) -> tuple[ViewMatch, float, int]:
        """:meth:`~.verify.Verifier.match` against the closest of ``node``'s experiences (the
        one with the most inliers, the smaller RMS error on a tie)."""
        taught, *learned = self.map.experiences(node)
        best = self._verifier.match(query, taught)
        for snap in learned:
            got = self._verifier.match(query, snap)
            if (got[0].inliers, -got[1]) > (best[0].inliers, -best[1]):
                best = got
        return best

    def snapshot(self, image: NDArray[np.uint8]) -> Snapshot:
        """A query snapshot of a BGR image taken with the map's camera."""
        if self.map.camera is None:
            raise ValueError("the map has no camera model to read images with")
        return snapshot_from_image(image, self.map.camera, self.vision, thumbnail_width=None)

    def localise_image(self, image: NDArray[np.uint8]) -> Localisation:
        """:meth:`localise` a BGR image taken with the map's camera."""
        return self.localise(self.snapshot(image))

    @property
    def thumbnail_width(self) -> int:
        """Width in pixels of the map's node thumbnails (queries are resized to it)."""
        if self._thumbnail_width is None:
            widths = {self._thumbnail(n).shape[1] for n in self.map.nodes}
            if len(widths) != 1:
                raise ValueError(
                    f"the map's thumbnails differ in width ({sorted(widths)}) or there are none"
                )
            self._thumbnail_width = widths.pop()
        return self._thumbnail_width

    def _thumbnail(self, node: str) -> NDArray[np.uint8]:
        t = self.map.snapshot(node).thumbnail
        if t is None:
            raise ValueError(f"node {node!r} has no thumbnail to localise a sequence against")
        return t

    def node_descriptor(self, node: str) -> NDArray[np.float32]:
        """The holistic descriptor ``(config.size,)`` of ``node``'s thumbnail (cached)."""
        d = self._holistic.get(node)
        if d is None:
            d = describe(self._thumbnail(node), self.config.holistic)
            self._holistic[node] = d
        return d

    def query_descriptor(self, image: NDArray[np.uint8]) -> NDArray[np.float32]:
        """The holistic descriptor of a BGR image (or thumbnail), made as the nodes' are:
        resized to the map's thumbnail width first."""
        small = thumbnail(image, self.thumbnail_width)
        return describe(small, self.config.holistic)

    def localise_sequence(
        self,
        images: Iterable[NDArray[np.uint8]],
        route: Sequence[str] | None = None,
        config: SequenceConfig | None = None,
        verify: bool = True,
    ) -> list[RoutePlace]:
        """Place each of a run of views, taken in this order, along ``route``.

        Parameters
        ----------
        images : iterable of ndarray (h, w, 3) uint8
            BGR images or thumbnails, oldest first; any size (each is resized to the
            map's thumbnail width, as the nodes' images were), read one at a time.
        route : sequence of str, optional
            Node ids in the order the route passes them; default the map's nodes in
            teach order. A node may appear more than once.
        config : SequenceConfig, optional
            Default ``self.config.sequence`` (the map's). Its speeds and ``exclude``
            count teach frames, which the map's keyframes (its nodes of
            ``meta["frames"]``) turn into the route's nodes
            (:meth:`SequenceConfig.in_nodes`).
        verify : bool
            On a map with a place index, localise each view as :meth:`localise` does
            too, among the route's nodes (its camera, features and verification): a
            view that verifies is placed at that node, in the map whatever its score.

        Returns
        -------
        list of RoutePlace
            One per image: the node, the score, whether it is in the map and whether
            it verifies. The sequence's answer for a view uses it and the views before
            it only (causal); a verified one uses it alone.
        """
        nodes = tuple(self.map.nodes if route is None else route)
        if not nodes:
            raise ValueError("the route holds no nodes")
        for n in nodes:
            if n not in self.map:
                raise ValueError(f"route node {n!r} is not in the map")
        refs = np.stack([self.node_descriptor(n) for n in nodes])
        off_route = frozenset(self.map.nodes) - frozenset(nodes)
        queries: list[NDArray[np.float32]] = []
        seen: list[Localisation | None] = []
        for img in images:  # each image read once: its descriptor and its verification
            queries.append(self.query_descriptor(img))
            seen.append(self._verified(img, off_route) if verify else None)
        if not queries:
            raise ValueError("need at least one image to localise")
        frames = int(self.map.meta.get("frames", 0) or 0)
        kept = len(self.map) / frames if frames >= len(self.map) else 1.0
        cfg = (config or self.config.sequence).in_nodes(kept, len(nodes))
        ans = localise_sequence(np.stack(queries), refs, cfg, self.config.holistic.metric)
        places = []
        for i, sc, ok, v in zip(ans.node, ans.score, ans.in_map, seen, strict=True):
            if v is None:  # nothing to verify with: the sequence's answer
                places.append(RoutePlace(nodes[int(i)], float(sc), bool(ok)))
            elif v.node is None:  # verifies nowhere: the sequence's answer stands
                places.append(RoutePlace(nodes[int(i)], float(sc), bool(ok), False))
            else:
                places.append(RoutePlace(v.node, float(sc), True, True, v.candidates[0].inliers))
        return places

    def _verified(self, image: NDArray[np.uint8], exclude: frozenset[str]) -> Localisation | None:
        """:meth:`localise` of a BGR image taken with the map's camera; None where the map
        has no place index or ``image`` is not the camera's size (a thumbnail)."""
        cam = self.map.camera
        if self.index is None or cam is None or np.shape(image)[:2] != (cam.height, cam.width):
            return None
        return self.localise(self.snapshot(image), exclude=exclude)


def ensure_index(m: TopoMap, config: LocaliserConfig | None = None) -> PlaceIndex | None:
    """The map's place index when it still fits ``m`` and ``config``, else a new one;
    None for a map whose nodes hold no descriptors (appearance only: nothing to index).

    ``config`` defaults to ``m.localiser``. The map is left as it is: the map builder
    attaches the index it builds (``m.index = ensure_index(m, config)``).
    """
    config = config or m.localiser
    index = m.index
    if (
        index is not None
        and index.node_ids == tuple(m.nodes)
        and index.vocabulary.branching == config.branching
        and config.depth in (None, index.vocabulary.depth)
    ):
        return index
    descriptors = {n: _node_descriptors(m, n) for n in m.nodes}
    if not any(len(d) for d in descriptors.values()):
        return None
    return PlaceIndex.build(descriptors, config)


def _node_descriptors(m: TopoMap, node: str) -> NDArray[np.generic]:
    """The descriptors a node is indexed by: those of all its experiences together."""
    snaps = m.experiences(node)
    if len(snaps) == 1:
        return snaps[0].descriptors
    return np.concatenate([s.descriptors for s in snaps])
