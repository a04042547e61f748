"""Loop closures over built maps: search a map's again (:func:`close_loops`), or join
maps taught apart where they overlap (:func:`merge_maps`, ``topo-nav map merge`` and
``map build --extend``).

A merge copies every map's nodes and edges into one graph (the first map's node ids
kept, the others' renumbered after them) and then runs the map builder's own
loop-closure search (:meth:`~topo_nav.mapping.builder.MapBuilder.search_closures`)
between nodes of different maps: each node is localised in the place index of the
merged map with its own map's nodes left out, and each verified candidate must pass
the builder's checks (``loop_min_inliers`` verified matches, spread round both views
by :func:`~topo_nav.mapping.closure_checks.column_spread` and, on a ground robot's map,
a direction a robot could home on from both ends,
:func:`~topo_nav.mapping.closure_checks.cannot_home`). No pose is needed. Where every
map's poses are in one frame (:func:`pose_frame`: the same simulated world, or a
``meta["pose_frame"]`` the maps share), the nodes of other maps within
``pose_radius_m`` are tried as well, through the same verification.

Every node keeps where it came from: node attributes ``"source_map"`` (the label of
its map) and ``"source_node"`` (its id there). Maps with different cameras or feature
kinds do not merge; nor do maps that no closure joins, unless ``allow_disjoint``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import networkx as nx
import numpy as np

from ..errors import InputError
from ..records import Observer, ignore
from ..vision.camera import camera_to_dict
from .builder import MapBuilder, MapBuilderConfig
from .localise import Localiser, ensure_index
from .topomap import TopoMap, map_record
from .verify import as_before


@dataclass(frozen=True)
class MergeConfig:
    """Settings of :func:`merge_maps`.

    Attributes
    ----------
    builder : MapBuilderConfig or None
        The loop-closure checks (None: the builder's defaults with the first map's
        vision and place-index settings).
    pose_radius_m : float
        Where the maps' poses share a frame, nodes of another map this close (metres)
        are also tried as closures (0: poses are not used).
    pose_partners : int
        At most this many such nodes per node, nearest first.
    allow_disjoint : bool
        Merge maps that no closure joins (they stay apart in one graph).
    """

    builder: MapBuilderConfig | None = None
    pose_radius_m: float = 1.0
    pose_partners: int = 3
    allow_disjoint: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pose_radius_m) and self.pose_radius_m >= 0):
            raise ValueError(f"pose_radius_m must be a length >= 0, got {self.pose_radius_m}")
        if self.pose_partners < 0:
            raise ValueError(f"pose_partners must be >= 0, got {self.pose_partners}")


@dataclass
class MergeResult:
    """A merged map and what joined it.

    Attributes
    ----------
    map : TopoMap
        The merged map, its place index built.
    labels : list of str
        The input maps' labels, in order.
    closures : dict
        ``(i, j)`` (map indices, i < j) -> loop closures the merge found between them.
    from_poses : int
        How many of those the pose search proposed (the place index did not).
    parts : list of list of int
        The maps the closures join into one piece each (one part: all joined).
    """

    map: TopoMap
    labels: list[str]
    closures: dict[tuple[int, int], int] = field(default_factory=dict)
    from_poses: int = 0
    parts: list[list[int]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The figures of ``map merge --json``."""
        m = self.map
        return {
            "maps": self.labels,
            "nodes": len(m),
            "edges": m.graph.number_of_edges(),
            "loop_closures": len(m.loop_closures()),
            "merge_closures": [
                {"maps": [self.labels[i], self.labels[j]], "closures": n}
                for (i, j), n in sorted(self.closures.items())
            ],
            "from_poses": self.from_poses,
            "joined": len(self.parts) == 1,
        }


def pose_frame(m: TopoMap) -> str | None:
    """The frame a map's node poses are in, where that is known to be shared by other
    maps: ``meta["pose_frame"]``, or ``world:NAME`` for a simulated teach run (the
    world's ground truth)."""
    frame = m.meta.get("pose_frame")
    if isinstance(frame, str) and frame:
        return frame
    world = source_world(m.meta.get("source"))
    return None if world is None else f"world:{world}"


def source_world(source: object) -> str | None:
    """The rendered world a map's ``meta["source"]`` says it was taught in (a simulated
    teach run, ``map build --world`` or ``route_map``), or None (images, a bag, a merge)."""
    if isinstance(source, dict) and source.get("kind") in ("world", "route"):
        world = source.get("world")
        return world if isinstance(world, str) and world else None
    return None


def check_mergeable(maps: Sequence[TopoMap], labels: Sequence[str]) -> None:
    """:class:`InputError` unless the maps share one camera, one feature kind and one
    layout of feature tiles (``map build --tile-scale``: descriptors of another scale
    match worse, and the merged map detects at one)."""
    if len(maps) < 2:
        raise InputError(f"a merge needs two maps or more, got {len(maps)}")
    first = maps[0]
    for m, label in zip(maps, labels, strict=True):
        if m.camera is None:
            raise InputError(
                f"{label} is an appearance-only map (no camera, no features): it cannot merge"
            )
        if camera_to_dict(m.camera) != camera_to_dict(first.camera):
            raise InputError(
                f"{label} was taken with another camera ({_camera_text(m)}) than "
                f"{labels[0]} ({_camera_text(first)}): maps of different cameras do not merge"
            )
        kind, first_kind = m.vision.features.detector, first.vision.features.detector
        if kind != first_kind:
            raise InputError(
                f"{label} has {kind} features and {labels[0]} {first_kind}: maps of "
                "different feature kinds do not merge"
            )
        if m.vision.tiles != first.vision.tiles:
            raise InputError(
                f"{label} detects its features on {_tiles_text(m)} and {labels[0]} on "
                f"{_tiles_text(first)}: maps of different feature tiles do not merge"
            )


def _tiles_text(m: TopoMap) -> str:
    t = m.vision.tiles
    if t is None:
        return "the image itself"
    return f"{t.count} tiles of {t.fov_deg:g} deg at scale {t.scale:g}"


def _camera_text(m: TopoMap) -> str:
    d = camera_to_dict(m.camera)
    return f"{d['model']} {d.get('width')} x {d.get('height')}"


def _copy_into(
    out: TopoMap, m: TopoMap, label: str, keep_ids: bool, clashes: list[tuple[str, str, str]]
) -> list[str]:
    """Add ``m``'s nodes and edges to ``out``; returns the new ids in ``m``'s order. A
    place name already in ``out`` is left off the new node and listed in ``clashes`` as
    ``(name, node named, new node)``."""
    ids: dict[str, str] = {}
    for n, d in m.graph.nodes(data=True):
        new = n if keep_ids else out.next_node_id()
        if new in out:
            raise InputError(f"node {new!r} of {label} is already in the merged map")
        out.add_node(new, d["snapshot"], d.get("image", ""), d.get("stamp"))
        attrs = out.graph.nodes[new]
        attrs["experiences"] = list(d.get("experiences", []))
        attrs["source_map"] = d.get("source_map") or label
        attrs["source_node"] = d.get("source_node") or n
        if d.get("name"):
            owner = out.named_nodes().get(d["name"])
            if owner is None:
                attrs["name"] = d["name"]
            else:
                clashes.append((d["name"], owner, new))
        ids[n] = new
    for a, b, d in m.graph.edges(data=True):
        out.add_edge(ids[a], ids[b], d["kind"], d.get("length"), d["matches"], d["inliers"])
        if d.get("blocked"):
            out.set_blocked(ids[a], ids[b])
    return list(ids.values())


def merge_maps(
    maps: Sequence[TopoMap],
    labels: Sequence[str],
    config: MergeConfig = MergeConfig(),
    observer: Observer = ignore,
    stamp: float = 0.0,
) -> MergeResult:
    """One map from ``maps`` (labelled ``labels`` for messages and node origins), joined
    by verified loop closures between them (module docstring).

    Raises :class:`InputError` for maps that cannot merge (:func:`check_mergeable`)
    and, without ``config.allow_disjoint``, when the closures leave a map apart.
    """
    labels = [str(s) for s in labels]
    check_mergeable(maps, labels)
    first = maps[0]
    cfg = config.builder or MapBuilderConfig(vision=first.vision, localiser=first.localiser)
    frames = {pose_frame(m) for m in maps}
    shared = frames.pop() if len(frames) == 1 else None
    out = TopoMap(camera=first.camera, vision=first.vision, localiser=first.localiser)
    builder = MapBuilder(first.camera, replace(cfg, vision=first.vision), observer)
    builder.map = out
    clashes: list[tuple[str, str, str]] = []
    for k, (m, label) in enumerate(zip(maps, labels, strict=True)):
        new = _copy_into(out, m, label, keep_ids=k == 0, clashes=clashes)
        builder._order += new
        builder.runs.update(dict.fromkeys(new, k))
    out.meta = _merged_meta(maps, labels, shared)
    out.index = ensure_index(out, out.localiser)
    loc = Localiser(out, as_before(out.localiser))  # the builder's closure candidates
    members: dict[int, set[str]] = {}
    for n, k in builder.runs.items():
        members.setdefault(k, set()).add(n)
    near = lambda n: members[builder.runs[n]]  # noqa: E731
    added = builder.search_closures(loc, near, lambda *_: [], stamp)
    by_pose = _pose_partners(out, builder.runs, config) if shared else {}
    posed = [
        (n, o) for n, os in by_pose.items() for o in os if builder.try_loop_closure(n, o, stamp)
    ]
    result = MergeResult(out, labels, from_poses=len(posed))
    for a, b in added + posed:
        key = tuple(sorted((builder.runs[a], builder.runs[b])))
        result.closures[key] = result.closures.get(key, 0) + 1  # type: ignore[index]
    result.parts = _parts(len(maps), result.closures)
    observer(map_record(out))
    if len(result.parts) > 1 and not config.allow_disjoint:
        raise InputError(_disjoint_message(result))
    for name, owner, other in clashes:  # one place named in two maps: a closure joins them
        if not out.graph.has_edge(owner, other):
            raise InputError(
                f"place name {name!r} is on node {owner} of {out.graph.nodes[owner]['source_map']}"
                f" and on node {out.graph.nodes[other]['source_node']} of "
                f"{out.graph.nodes[other]['source_map']}, which no loop closure joins; "
                "rename one (topo-nav map label)"
            )
    return result


def _merged_meta(maps: Sequence[TopoMap], labels: list[str], frame: str | None) -> dict[str, Any]:
    meta: dict[str, Any] = {
        "source": {"kind": "merge", "maps": labels},
        "frames": sum(int(m.meta.get("frames", 0) or 0) for m in maps),
        "merged": [_part_meta(m, label) for m, label in zip(maps, labels, strict=True)],
    }
    if frame is not None:
        meta["pose_frame"] = frame
    return meta


def _part_meta(m: TopoMap, label: str) -> dict[str, Any]:
    """What a merged map keeps of one part: its path, size and source, and the parts of a
    part that was a merge itself (whose worlds ``follow`` checks a map against)."""
    part = {"map": label, "nodes": len(m), "source": m.meta.get("source")}
    if m.meta.get("merged"):
        part["merged"] = m.meta["merged"]
    return part


def _pose_partners(m: TopoMap, runs: dict[str, int], config: MergeConfig) -> dict[str, list[str]]:
    """Node -> nodes of other maps within ``pose_radius_m``, nearest first."""
    if config.pose_radius_m <= 0 or config.pose_partners == 0:
        return {}
    poses = m.node_poses()
    ids = list(poses)
    if not ids:
        return {}
    xyz = np.array([poses[n][:3] for n in ids], dtype=float)
    run = np.array([runs[n] for n in ids])
    out: dict[str, list[str]] = {}
    for i, n in enumerate(ids):
        d = np.linalg.norm(xyz - xyz[i], axis=1)
        d[run == run[i]] = np.inf
        order = np.argsort(d, kind="stable")[: config.pose_partners]
        out[n] = [ids[j] for j in order if d[j] <= config.pose_radius_m]
    return out


def _parts(count: int, closures: dict[tuple[int, int], int]) -> list[list[int]]:
    g = nx.Graph()
    g.add_nodes_from(range(count))
    g.add_edges_from(k for k, n in closures.items() if n > 0)
    return sorted(sorted(c) for c in nx.connected_components(g))


def _disjoint_message(result: MergeResult) -> str:
    labels = result.labels
    main, *rest = result.parts
    apart = ", ".join(labels[i] for part in rest for i in part)
    joined = ", ".join(labels[i] for i in main)
    return (
        f"no overlap: no verified loop closure joins {apart} to {joined} "
        "(nothing written; --allow-disjoint merges them apart)"
    )


def close_loops(m: TopoMap, config: MapBuilderConfig | None = None) -> TopoMap:
    """Search a built map's loop closures again, in place, and return the map.

    The map's loop-closure edges are dropped and :meth:`MapBuilder.finish`'s search
    runs over its nodes in the order they were added (the taught sequence), with
    ``config`` (None: the defaults with the map's own vision and place-index
    settings). Keyframes and sequential edges stay as they are, so a change of the
    loop-closure check can be measured on a map without teaching it again.
    """
    if config is None:
        config = MapBuilderConfig(vision=m.vision, localiser=m.localiser)
    builder = MapBuilder(m.camera, config)
    m.graph.remove_edges_from(m.loop_closures())
    builder.map, builder._order = m, list(m.nodes)
    builder.frames = int(m.meta.get("frames", 0))
    return builder.finish()
