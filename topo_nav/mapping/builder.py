"""``MapBuilder``: turn a stream of frames into a topological map.

Keyframes are chosen from the images alone: every frame is matched against the last
keyframe, and it becomes a new node when the view has changed enough, i.e. when
fewer than ``keyframe_min_inliers`` matches verify, or when the RMS separation-angle
error of the verified matches (the paper's image-only distance to home, Eq. 1-2)
exceeds ``keyframe_max_rms_deg``. Distance travelled plays no part in the decision;
odometry, where the source has it, only labels each edge with its taught length.

Consecutive keyframes are joined by ``"sequential"`` edges that carry the taught
length and the match and inlier counts. When the stream comes back to a place
already mapped, the localiser (:mod:`topo_nav.mapping.localise`) finds the earlier node and a
verified ``"loop_closure"`` edge joins the two, so the map is a graph, not a chain.
Loop closures are searched once the stream ends (:meth:`MapBuilder.finish`), when
the place index over every keyframe is built.

Each frame's decision goes to the observer as a :class:`KeyframeRecord`, loop
closures and gaps as :class:`EventRecord`, the finished graph as a :class:`MapRecord`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..core.homing import rms_angle_error
from ..core.snapshot import Snapshot
from ..io.sources import Frame
from ..records import EventRecord, KeyframeRecord, MapRecord, Observer, ignore
from ..vision.camera import Camera
from ..vision.matching import MIN_BISECTOR, VisionConfig, match_snapshots, snapshot_from_image
from .localise import Localiser, LocaliserConfig
from .topomap import TopoMap


@dataclass(frozen=True)
class MapBuilderConfig:
    """Settings of keyframe selection and loop closure.

    Attributes
    ----------
    vision : VisionConfig
        Features, matching and outlier rejection (stored in the map).
    keyframe_min_inliers : int
        A frame whose verified matches with the last keyframe fall below this
        becomes a keyframe.
    keyframe_max_rms_deg : float
        ... as does one whose RMS separation-angle error exceeds this (degrees).
    min_features : int
        Frames with fewer features are skipped (blank or blurred views).
    loop_min_inliers : int
        Verified matches a loop closure needs.
    loop_min_separation : int
        Keyframes closer than this in the sequence are never loop-closure partners.
    thumbnail_width : int
        Width of each node's thumbnail, pixels.
    localiser : LocaliserConfig
        The place index built with the map.
    seed : int
        Seeds RANSAC.
    """

    vision: VisionConfig = field(default_factory=lambda: VisionConfig(planar=True))
    keyframe_min_inliers: int = 120
    keyframe_max_rms_deg: float = 10.0
    min_features: int = 50
    loop_min_inliers: int = 40
    loop_min_separation: int = 8
    thumbnail_width: int = 96
    localiser: LocaliserConfig = field(default_factory=LocaliserConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.keyframe_min_inliers < self.vision.min_inliers:
            raise ValueError(
                f"keyframe_min_inliers ({self.keyframe_min_inliers}) must be at least "
                f"vision.min_inliers ({self.vision.min_inliers})"
            )
        if not self.keyframe_max_rms_deg > 0:
            raise ValueError(
                f"keyframe_max_rms_deg must be positive, got {self.keyframe_max_rms_deg}"
            )
        if self.loop_min_inliers < 1 or self.loop_min_separation < 1:
            raise ValueError("loop_min_inliers and loop_min_separation must be at least 1")
        if self.min_features < 1 or self.thumbnail_width < 1:
            raise ValueError("min_features and thumbnail_width must be at least 1")


class MapBuilder:
    """Consumes frames one at a time (:meth:`add`), then :meth:`finish` returns the map."""

    def __init__(
        self,
        camera: Camera,
        config: MapBuilderConfig = MapBuilderConfig(),
        observer: Observer = ignore,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.camera = camera
        self.config = config
        self.observer = observer
        self.map = TopoMap(camera=camera, features=asdict(config.vision), meta=dict(meta or {}))
        self.frames = 0
        self._last: tuple[str, Snapshot] | None = None
        self._order: list[str] = []
        self._travelled: float | None = None
        self._prev_odom: tuple[float, float, float, float] | None = None

    def _odometry(self, frame: Frame) -> None:
        """Accumulate the odometry path length since the last keyframe."""
        o = frame.odometry
        if o is None:
            self._travelled, self._prev_odom = None, None
            return
        if self._prev_odom is not None and self._travelled is not None:
            self._travelled += math.dist(o[:3], self._prev_odom[:3])
        self._prev_odom = o

    def add(self, frame: Frame) -> KeyframeRecord:
        """Decide on one frame; returns (and reports) the decision."""
        cfg = self.config
        self.frames += 1
        self._odometry(frame)
        snap = snapshot_from_image(
            frame.image, self.camera, cfg.vision, cfg.thumbnail_width, pose=frame.pose
        )
        matches, inliers, rms = 0, 0, math.inf
        node: str | None = None
        if len(snap) < cfg.min_features:
            reason = f"skipped: {len(snap)} features < {cfg.min_features}"
        elif self._last is None:
            node = self._new_node(snap, frame)
            reason = "first frame"
        else:
            last_id, last = self._last
            vm = match_snapshots(snap, last, np.random.default_rng(cfg.seed), cfg.vision)
            matches, inliers = vm.matches, vm.inliers
            if inliers >= MIN_BISECTOR:
                rms = rms_angle_error(vm.current_bearings, vm.home_bearings, cfg.vision.pairs)
            if inliers < cfg.keyframe_min_inliers:
                reason = f"view changed: {inliers} inliers < {cfg.keyframe_min_inliers}"
            elif math.degrees(rms) > cfg.keyframe_max_rms_deg:
                reason = (
                    f"view changed: rms error {math.degrees(rms):.1f} deg > "
                    f"{cfg.keyframe_max_rms_deg:g}"
                )
            else:
                reason = "view unchanged"
            if reason.startswith("view changed"):
                node = self._new_node(snap, frame)
                if inliers >= cfg.vision.min_inliers:
                    self.map.add_edge(
                        last_id, node, "sequential", self._travelled_or_none(), matches, inliers
                    )
                else:
                    self.observer(
                        EventRecord(
                            frame.stamp,
                            "info",
                            f"gap: node {node} shares {inliers} inliers with {last_id}; no edge",
                            level="warn",
                            data={"from": last_id, "to": node, "inliers": inliers},
                        )
                    )
        if node is not None:
            self._travelled = 0.0 if frame.odometry is not None else None
        record = KeyframeRecord(
            frame=frame.index,
            stamp=frame.stamp,
            pose=frame.pose,
            is_keyframe=node is not None,
            node=node,
            matches=matches,
            inliers=inliers,
            rms_error_rad=float(rms) if math.isfinite(rms) else float("nan"),
            reason=reason,
            image_bgr=frame.image,
            keypoints_px=None if self.observer is ignore else snap.keypoints_px,
        )
        self.observer(record)
        if node is not None:
            self.observer(
                EventRecord(frame.stamp, "keyframe", f"node {node}: {reason}", data={"node": node})
            )
        return record

    def _travelled_or_none(self) -> float | None:
        return None if self._travelled is None else float(self._travelled)

    def _new_node(self, snap: Snapshot, frame: Frame) -> str:
        node = self.map.add_node(self.map.next_node_id(), snap)
        self._last = (node, self.map.snapshot(node))
        self._order.append(node)
        return node

    def add_all(self, frames: Iterable[Frame]) -> TopoMap:
        """:meth:`add` every frame, then :meth:`finish`."""
        for f in frames:
            self.add(f)
        return self.finish()

    def finish(self, stamp: float = 0.0) -> TopoMap:
        """Build the place index, add verified loop closures, report the graph."""
        m = self.map
        m.meta = {**m.meta, "frames": self.frames}
        if len(m) == 0:
            raise ValueError(
                f"no keyframe in {self.frames} frames: every view had too few features"
            )
        loc = Localiser(m, self.config.localiser, self.config.vision)
        position = {n: i for i, n in enumerate(self._order)}
        sep = self.config.loop_min_separation
        for node in self._order:
            i = position[node]
            lo, hi = max(0, i - sep + 1), min(len(self._order), i + sep)
            near = {self._order[j] for j in range(lo, hi)}
            snap = m.snapshot(node)
            answer = loc.localise(snap, exclude=near)
            partners = [c.node for c in answer.candidates if c.inliers >= loc.config.min_inliers]
            for other in partners + self._turnbacks(loc, node, near):
                self._try_loop_closure(node, other, stamp)
        self.observer(map_record(m))
        return m

    def _turnbacks(self, loc: Localiser, node: str, near: set[str]) -> list[str]:
        """Nearby keyframes (in sequence) that look more alike than the chain neighbours.

        A route that turns back on itself (a dead end taught in and out) passes the
        same places twice within a few keyframes; such a pair scores higher in the
        place index than the node does with its own sequential neighbours.
        """
        m = self.map
        nbrs = set(m.graph.neighbors(node))
        if not nbrs:
            return []
        scores = loc.index.scores(m.snapshot(node).descriptors)
        pos = {n: k for k, n in enumerate(loc.index.node_ids)}
        bar = max(scores[pos[n]] for n in nbrs)
        found = [n for n in near - nbrs - {node} if scores[pos[n]] > bar]
        return sorted(found, key=self._order.index)

    def _try_loop_closure(self, node: str, other: str, stamp: float) -> None:
        """Join ``node`` and ``other`` when enough matches verify (full feature sets).

        A pair close in the sequence must also verify at least as well as ``node``
        does with its strongest sequential neighbour.
        """
        m, cfg = self.map, self.config
        if m.graph.has_edge(node, other):
            return
        vm = match_snapshots(
            m.snapshot(node), m.snapshot(other), np.random.default_rng(cfg.seed), cfg.vision
        )
        need = cfg.loop_min_inliers
        i, j = self._order.index(node), self._order.index(other)
        if abs(i - j) < cfg.loop_min_separation:
            seq = [
                d["inliers"]
                for _, _, d in m.graph.edges(node, data=True)
                if d["kind"] == "sequential"
            ]
            need = max([need, *seq])
        if vm.inliers < need:
            return
        m.add_edge(node, other, "loop_closure", None, vm.matches, vm.inliers)
        self.observer(
            EventRecord(
                stamp,
                "loop_closure",
                f"loop closure {node} - {other}: {vm.inliers} inliers",
                data={"from": node, "to": other, "inliers": vm.inliers},
            )
        )


def map_record(m: TopoMap) -> MapRecord:
    """The :class:`MapRecord` of a map's graph."""
    return MapRecord(
        node_ids=tuple(m.nodes),
        node_poses=m.node_poses(),
        edges=tuple(m.edges()),
        loop_closures=tuple(m.loop_closures()),
    )


def build_map(
    frames: Iterable[Frame],
    camera: Camera,
    config: MapBuilderConfig = MapBuilderConfig(),
    observer: Observer = ignore,
    meta: dict[str, Any] | None = None,
) -> TopoMap:
    """A map of ``frames`` (see :class:`MapBuilder`)."""
    return MapBuilder(camera, config, observer, meta).add_all(frames)
