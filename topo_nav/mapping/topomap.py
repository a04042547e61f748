"""``TopoMap``: a graph of keyframe snapshots, with the settings they were made with.

A map is a :class:`networkx.Graph` whose nodes are string ids carrying a
:class:`~topo_nav.core.snapshot.Snapshot` and where it came from (the source image's
name and time stamp), with edges of kind ``"sequential"`` (consecutive keyframes of a
teach run) or ``"loop_closure"`` (a verified return to a mapped place). Beside the
graph it holds the camera model, the vision settings the snapshots were made with, the
localiser settings and the place index built over the nodes.

A node may also hold *experiences*: further snapshots of the same place learned by a
repeat run under other conditions (VT&R's multi-experience maps; ``topo-nav follow
--learn``). :meth:`TopoMap.experiences` lists a node's taught snapshot first, then its
learned ones, oldest first; :meth:`TopoMap.add_experience` keeps at most a given number.

The map directory on disk (``map.json`` and a generation directory holding
``snapshots.npz``, ``index.npz``, ``keyframes/``) is :mod:`topo_nav.mapping.store`,
documented in ``docs/map-format.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..errors import InputError
from ..records import MapRecord
from ..records import PoseXYZYaw as Pose
from ..vision.camera import Camera
from ..vision.matching import VisionConfig
from .place_index import LocaliserConfig, PlaceIndex

EDGE_KINDS = ("sequential", "loop_closure")
#: Default bound on a node's experiences, the taught snapshot included.
MAX_EXPERIENCES = 4


class Origin(NamedTuple):
    """Where a node's snapshot came from: the frame's name (file name, or topic and
    message index) and its time stamp in seconds (None where unknown)."""

    image: str
    stamp: float | None


@dataclass
class TopoMap:
    """A topological map: snapshots on the nodes of a graph.

    Attributes
    ----------
    graph : networkx.Graph
        Node ids are strings; node attribute ``"snapshot"`` holds the
        :class:`Snapshot`. Edge attributes: ``kind`` (``"sequential"`` or
        ``"loop_closure"``), ``length`` (taught odometry path length in metres; a
        loop closure's is the straight distance between its keyframes by the teach run's
        odometry; None where unknown), ``matches`` and ``inliers`` (verified feature matches
        between the two snapshots).
        Node attributes ``"image"`` and ``"stamp"`` say where it came from
        (:meth:`origin`); ``"experiences"`` is the list of learned snapshots
        (:meth:`experiences`); ``"name"`` (str, optional) is a place name
        (:meth:`set_name`); ``"source_map"`` and ``"source_node"`` (str, optional) the
        map and node id a merged node came from. Edge attribute ``"blocked"`` (bool,
        optional) keeps the edge out of every planned route (:meth:`set_blocked`).
    camera : Camera or None
        The camera model the snapshots were taken with.
    vision : VisionConfig
        Features, matching and outlier rejection the snapshots were made with; a
        query must be made the same way.
    localiser : LocaliserConfig
        Place-index and verification settings (the index is built with them).
    index : PlaceIndex or None
        The place index over the nodes (:func:`topo_nav.mapping.localise.ensure_index`);
        None until one is attached, and reset when a node is added.
    meta : dict
        Free-form provenance (source, frame count, ...), saved in ``map.json``.
    """

    graph: nx.Graph = field(default_factory=nx.Graph)
    camera: Camera | None = None
    vision: VisionConfig = field(default_factory=VisionConfig)
    localiser: LocaliserConfig = field(default_factory=LocaliserConfig)
    index: PlaceIndex | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    # -- building -------------------------------------------------------------------

    def add_node(
        self, node: str, snapshot: Snapshot, image: str = "", stamp: float | None = None
    ) -> str:
        """Add a node holding ``snapshot``, taken from frame ``image`` at ``stamp``.

        Returns the id. The map keeps keypoints and bearings at float32 precision (the
        precision of the file), so a saved and reloaded map answers exactly as the one
        in memory. A new node makes the place index stale, so it is dropped.
        """
        if not isinstance(node, str) or not node:
            raise ValueError(f"node id must be a non-empty string, got {node!r}")
        if node in self.graph:
            raise ValueError(f"node {node!r} is already in the map")
        if stamp is not None and not (_is_real(stamp) and np.isfinite(stamp)):
            raise ValueError(f"node stamp must be a finite number or None, got {stamp!r}")
        self.graph.add_node(
            node,
            snapshot=stored_snapshot(snapshot),
            image=str(image),
            stamp=None if stamp is None else float(stamp),
            experiences=[],
        )
        self.index = None
        return node

    def add_experience(
        self, node: str, snapshot: Snapshot, max_experiences: int = MAX_EXPERIENCES
    ) -> int:
        """Add a learned snapshot of ``node`` (another view of the same place).

        A node keeps at most ``max_experiences`` snapshots, its taught one included:
        past that the oldest learned one is dropped (the taught one never is). The
        place index goes stale and is dropped. Returns the node's experience count.
        """
        if node not in self.graph:
            raise InputError(f"node {node!r} is not in the map")
        if not isinstance(max_experiences, int) or max_experiences < 1:
            raise ValueError(f"max_experiences must be an integer >= 1, got {max_experiences!r}")
        primary = self.snapshot(node)
        if snapshot.descriptors.dtype != primary.descriptors.dtype or (
            snapshot.descriptors.shape[1] != primary.descriptors.shape[1]
        ):
            raise ValueError(
                f"experience descriptors {snapshot.descriptors.dtype} x "
                f"{snapshot.descriptors.shape[1]} differ from node {node!r}'s"
            )
        learned = self.graph.nodes[node].setdefault("experiences", [])
        if max_experiences > 1:
            learned.append(stored_snapshot(snapshot))
        del learned[: max(0, len(learned) - (max_experiences - 1))]
        self.index = None
        return 1 + len(learned)

    def experiences(self, node: str) -> list[Snapshot]:
        """The snapshots of ``node``: the taught one first, then the learned ones, oldest
        first."""
        return [self.snapshot(node), *self.graph.nodes[node].get("experiences", [])]

    def experience_counts(self) -> dict[str, int]:
        """Node -> how many snapshots it holds (1: only the taught one)."""
        return {n: 1 + len(d.get("experiences", [])) for n, d in self.graph.nodes(data=True)}

    def add_edge(
        self,
        a: str,
        b: str,
        kind: str = "sequential",
        length: float | None = None,
        matches: int = 0,
        inliers: int = 0,
    ) -> None:
        """Join nodes ``a`` and ``b``; ``length`` is the taught path length where known."""
        for n in (a, b):
            if n not in self.graph:
                raise ValueError(f"edge end {n!r} is not a node of the map")
        if a == b:
            raise ValueError(f"an edge needs two different nodes, got {a!r} twice")
        if kind not in EDGE_KINDS:
            raise ValueError(f"edge kind must be one of {EDGE_KINDS}, got {kind!r}")
        if length is not None and not (_is_real(length) and np.isfinite(length) and length >= 0):
            raise ValueError(f"edge length must be a finite length >= 0 or None, got {length!r}")
        for name, count in (("matches", matches), ("inliers", inliers)):
            if not isinstance(count, int | np.integer) or isinstance(count, bool) or count < 0:
                raise ValueError(f"edge {name} must be a count >= 0, got {count!r}")
        self.graph.add_edge(
            a,
            b,
            kind=kind,
            length=None if length is None else float(length),
            matches=int(matches),
            inliers=int(inliers),
        )

    def set_name(self, node: str, name: str | None) -> None:
        """Give ``node`` the place name ``name`` (None removes its name).

        A name is a non-empty string without surrounding blanks, on one node only, and
        not the id of a node (``follow --goal`` takes either).
        """
        d = self._node(node)
        if name is None:
            d.pop("name", None)
            return
        check_place_name(name)
        if name in self.graph and name != node:
            raise InputError(f"place name {name!r} is the id of another node")
        owner = self.named_nodes().get(name)
        if owner is not None and owner != node:
            raise InputError(f"place name {name!r} already names node {owner!r}")
        d["name"] = name

    def name(self, node: str) -> str | None:
        """The place name of ``node``, or None."""
        return self._node(node).get("name")

    def named_nodes(self) -> dict[str, str]:
        """Place name -> node, in node order."""
        return {d["name"]: n for n, d in self.graph.nodes(data=True) if d.get("name")}

    def resolve_node(self, text: str, what: str = "node") -> str:
        """The node ``text`` names: a node id, else a place name. An unknown one raises
        a one-line :class:`InputError` (``what`` names the argument) listing the
        closest place names (difflib), or the closest ids when none is close."""
        import difflib

        text = str(text)
        if text in self.graph:
            return text
        names = self.named_nodes()
        if text in names:
            return names[text]
        close = difflib.get_close_matches(text, list(names), n=5, cutoff=0.5)
        kind = "names"
        if not close:
            close, kind = difflib.get_close_matches(text, [str(n) for n in self.graph], n=3), "ids"
        hint = f"; close {kind}: {', '.join(close)}" if close else ""
        raise InputError(
            f"{what} {text!r} is not in the map ({len(self)} nodes, {len(names)} place names){hint}"
        )

    def set_blocked(self, a: str, b: str, blocked: bool = True) -> None:
        """Block the edge ``a``-``b`` (kept, never planned over) or unblock it."""
        self._edge(a, b)
        if blocked:
            self.graph.edges[a, b]["blocked"] = True
        else:
            self.graph.edges[a, b].pop("blocked", None)

    def blocked_edges(self) -> list[tuple[str, str]]:
        """The edges blocked in the map."""
        return [(a, b) for a, b, v in self.graph.edges(data="blocked") if v]

    def remove_node(self, node: str) -> None:
        """Remove ``node`` and its edges; the place index goes stale and is dropped."""
        self._node(node)
        self.graph.remove_node(node)
        self.index = None

    def remove_edge(self, a: str, b: str) -> None:
        """Remove the edge ``a``-``b``."""
        self._edge(a, b)
        self.graph.remove_edge(a, b)

    def _node(self, node: str) -> dict[str, Any]:
        if node not in self.graph:
            raise InputError(f"node {node!r} is not in the map")
        return self.graph.nodes[node]

    def _edge(self, a: str, b: str) -> dict[str, Any]:
        self._node(a)
        self._node(b)
        if not self.graph.has_edge(a, b):
            raise InputError(f"the map has no edge {a}-{b}")
        return self.graph.edges[a, b]

    def next_node_id(self) -> str:
        """A fresh id: the number after the largest numeric id so far."""
        numeric = [int(n) for n in self.graph.nodes if n.isdigit()]
        return str(max(numeric) + 1 if numeric else 0)

    # -- reading --------------------------------------------------------------------

    @property
    def nodes(self) -> list[str]:
        """Node ids in insertion order."""
        return list(self.graph.nodes)

    def __len__(self) -> int:
        return self.graph.number_of_nodes()

    def __contains__(self, node: object) -> bool:
        return node in self.graph

    def __iter__(self) -> Iterator[str]:
        return iter(self.graph.nodes)

    def snapshot(self, node: str) -> Snapshot:
        """The snapshot of ``node``."""
        if node not in self.graph:
            raise InputError(f"node {node!r} is not in the map")
        return self.graph.nodes[node]["snapshot"]

    def origin(self, node: str) -> Origin:
        """The frame ``node`` was made from."""
        if node not in self.graph:
            raise InputError(f"node {node!r} is not in the map")
        d = self.graph.nodes[node]
        return Origin(d.get("image", ""), d.get("stamp"))

    def pose(self, node: str) -> Pose | None:
        """The ground-truth pose of ``node`` where the source had one (evaluation only)."""
        return self.snapshot(node).pose

    def node_poses(self) -> dict[str, Pose]:
        """Ground-truth poses of the nodes that have one."""
        return {n: p for n in self.graph.nodes if (p := self.pose(n)) is not None}

    def edges(self, kind: str | None = None) -> list[tuple[str, str]]:
        """Edges, optionally only those of one kind (one of :data:`EDGE_KINDS`)."""
        if kind is not None and kind not in EDGE_KINDS:
            raise ValueError(f"edge kind must be one of {', '.join(EDGE_KINDS)}, got {kind!r}")
        return [(a, b) for a, b, k in self.graph.edges(data="kind") if kind is None or k == kind]

    def loop_closures(self) -> list[tuple[str, str]]:
        """The verified loop-closure edges."""
        return self.edges("loop_closure")


def map_record(m: TopoMap, pose: Callable[[str], Pose | None] | None = None) -> MapRecord:
    """The :class:`~topo_nav.records.MapRecord` of a map's graph (for run logs).

    Only ``m.graph`` is read; ``pose`` gives each node's pose (None: the map's own
    ground-truth poses), nodes without one are left out.
    """
    graph = m.graph
    pose = m.pose if pose is None else pose
    poses = {}
    for n in graph.nodes:
        if (p := pose(str(n))) is not None:
            poses[str(n)] = tuple(float(v) for v in p)
    return MapRecord(
        node_ids=tuple(str(n) for n in graph.nodes),
        node_poses=poses,  # type: ignore[arg-type]
        edges=tuple((str(a), str(b)) for a, b in graph.edges),
        loop_closures=tuple(
            (str(a), str(b)) for a, b, k in graph.edges(data="kind") if k == "loop_closure"
        ),
    )


def check_place_name(name: object) -> str:
    """``name`` when it is a usable place name, else a :class:`InputError` saying why."""
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"a place name must be a non-empty string, got {name!r}")
    if name != name.strip() or any(not c.isprintable() for c in name):
        raise InputError(
            f"a place name may not have blanks round it or control characters: {name!r}"
        )
    return name


def _is_real(x: object) -> bool:
    """A real number (Python or numpy), not a bool or a string."""
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def _f32(a: NDArray[Any]) -> NDArray[np.float64]:
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def stored_snapshot(s: Snapshot) -> Snapshot:
    """``s`` with keypoints and bearings rounded to float32, as the map file holds them."""
    if s.keypoints_px.dtype == np.float64 and np.array_equal(_f32(s.keypoints_px), s.keypoints_px):
        if s.bearings.dtype == np.float64 and np.array_equal(_f32(s.bearings), s.bearings):
            return s
    return Snapshot(
        keypoints_px=_f32(s.keypoints_px),
        bearings=_f32(s.bearings),
        descriptors=s.descriptors,
        thumbnail=s.thumbnail,
        pose=s.pose,
    )
