"""``build_map``: turn a stream of frames into a topological map (the one map builder).

By default keyframes are chosen from the images alone (``keyframes="view"``): every
frame is matched against the last keyframe, and it becomes a new node when the view
has changed enough, i.e. when fewer than ``keyframe_min_inliers`` matches verify,
when the RMS separation-angle error of the verified matches (the paper's image-only
distance to home, Eq. 1-2) exceeds ``keyframe_max_rms_deg``, or when the map's own
localiser would not place the frame at the last keyframe (``keyframe_localisable``):
a frame left out is a place the map holds by its own test. Distance travelled plays
no part in that decision; odometry, where the source has it, only labels each edge
with its taught length. ``keyframes="distance"`` instead makes a keyframe every
``keyframe_spacing_m`` metres of odometry, for a simulated teach with fixed spacing
(a flight, a benchmark route); everything after the choice is the same.

Consecutive keyframes are joined by ``"sequential"`` edges that carry the taught
length and the match and inlier counts. When the stream comes back to a place
already mapped, the localiser (:mod:`topo_nav.mapping.localise`) finds the earlier node and a
verified ``"loop_closure"`` edge joins the two, so the map is a graph, not a chain.
Loop closures are searched once the stream ends (:meth:`MapBuilder.finish`), when
the place index over every keyframe is built. A closure's verified matches must also
spread round the view (:func:`column_spread`): two different places that share one
look-alike fixture (the same poster on another wall, a periodic tile) match on that
fixture alone, in a narrow band of azimuth, whereas a place seen again matches all
round. On a ground robot's map a robot must be able to home along the closure from both
ends (:mod:`topo_nav.mapping.closure_checks`): a direction the camera's gate passes, with
no flag on its sign, pointing where the teach run's odometry says the other keyframe is
(``MapBuilderConfig.loop_turn_deg``) when it knows both. Look-alikes that match all
round, a corridor from its other end, fit a wrong pose or the right line either way.
Where the teach run's odometry knows both keyframes, a closure's length is the straight
distance between them: the leg a robot homes along it, which the planner costs and the
follower budgets by.

The observer gets the source's scene first (a :class:`WorldRecord`, when the source
has one), then each frame's decision as a :class:`KeyframeRecord`, loop closures and
gaps as :class:`EventRecord`, and the finished graph as a :class:`MapRecord`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..core.homing import rms_angle_error
from ..core.snapshot import Snapshot
from ..progress import progress
from ..records import EventRecord, Frame, KeyframeRecord, Observer, PoseXYZYaw, WorldRecord, ignore
from ..vision.camera import Camera
from ..vision.matching import (
    MIN_BISECTOR,
    ViewMatch,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)
from .builder_config import MapBuilderConfig
from .closure_checks import against_odometry, cannot_home, column_spread, odometry_applies
from .localise import Localiser, ensure_index
from .topomap import TopoMap, map_record
from .verify import Verifier, as_before

DEFAULT_BUILDER = MapBuilderConfig()


class FrameSource(Protocol):
    """What the builder reads: frames in order, and how many there are."""

    def __iter__(self) -> Iterator[Frame]: ...

    def __len__(self) -> int: ...


@runtime_checkable
class SceneSource(Protocol):
    """A source that knows its scene (the simulator): the builder logs it first."""

    def scene(self) -> WorldRecord: ...


class Decision(enum.Enum):
    """What the builder made of one frame."""

    SKIPPED = "skipped"  # too few features to use
    FIRST = "first frame"
    VIEW_CHANGED = "view changed"
    TRAVELLED = "travelled"  # the distance policy's spacing is reached
    PATH_END = "end of the path"  # the distance policy keeps the stream's last frame
    UNCHANGED = "view unchanged"
    NOT_YET = "not far enough"  # the distance policy's spacing is not reached

    @property
    def is_keyframe(self) -> bool:
        """Whether the frame becomes a node."""
        return self in (
            Decision.FIRST,
            Decision.VIEW_CHANGED,
            Decision.TRAVELLED,
            Decision.PATH_END,
        )


class Verdict(NamedTuple):
    """A decision on one frame, why (for people), and the match against the last keyframe."""

    decision: Decision
    reason: str
    matches: int = 0
    inliers: int = 0
    rms_error_rad: float = math.inf


class MapBuilder:
    """Consumes frames one at a time (:meth:`add`), then :meth:`finish` returns the map."""

    def __init__(
        self,
        camera: Camera,
        config: MapBuilderConfig = DEFAULT_BUILDER,
        observer: Observer = ignore,
        meta: dict[str, Any] | None = None,
    ) -> None:
        if config.vision is None:
            config = replace(config, vision=vision_config_for(camera, planar=config.planar))
        self.camera = camera
        self.config = config
        self.observer = observer
        self.map = TopoMap(
            camera=camera, vision=config.vision, localiser=config.localiser, meta=dict(meta or {})
        )
        # One camera takes every view of a teach run, level with itself: its matches
        # keep the planar model, which also turns away more look-alike places.
        self._teach_vision = replace(config.vision, level_check=False)
        self.frames = 0
        self._last: tuple[str, Snapshot] | None = None
        self._order: list[str] = []
        self._travelled: float | None = None
        self._prev_odom: PoseXYZYaw | None = None
        self.runs: dict[str, int] = {}  # node -> teach run, when maps are merged
        self._odometry_at: dict[str, PoseXYZYaw] = {}  # this run's keyframes (not saved)
        self._verifier: Verifier | None = None  # the map localiser's, made on first use

    def _odometry(self, frame: Frame) -> None:
        """Accumulate the odometry path length since the last keyframe."""
        o = frame.odometry
        if o is None:
            if self.config.keyframes == "distance":
                raise ValueError(f"frame {frame.index} has no odometry; distance keyframes need it")
            self._travelled, self._prev_odom = None, None
            return
        if self._prev_odom is not None and self._travelled is not None:
            self._travelled += math.dist(o[:3], self._prev_odom[:3])
        self._prev_odom = o

    def _decide(self, snap: Snapshot | None) -> Verdict:
        """The verdict on a frame's snapshot (None when the distance policy did not make
        one: the spacing is not reached)."""
        cfg = self.config
        travelled = self._travelled or 0.0
        spacing = cfg.keyframe_spacing_m
        if snap is None:
            return Verdict(Decision.NOT_YET, f"travelled {travelled:.2f} m < {spacing:g}")
        if len(snap) < cfg.min_features:
            return Verdict(Decision.SKIPPED, f"skipped: {len(snap)} features < {cfg.min_features}")
        if self._last is None:
            return Verdict(Decision.FIRST, "first frame")
        rng = np.random.default_rng(cfg.seed)
        vm = match_snapshots(snap, self._last[1], rng, self._teach_vision)
        rms = math.inf
        if vm.inliers >= MIN_BISECTOR:
            rms = float(rms_angle_error(vm.current_bearings, vm.home_bearings, cfg.vision.pairs))
        counts = (vm.matches, vm.inliers, rms)
        if cfg.keyframes == "distance" and travelled < spacing:  # only ``final`` gets here
            reason = f"end of the path: travelled {travelled:.2f} m"
            return Verdict(Decision.PATH_END, reason, *counts)
        if cfg.keyframes == "distance":
            return Verdict(
                Decision.TRAVELLED, f"travelled {travelled:.2f} m >= {spacing:g}", *counts
            )
        if vm.inliers < cfg.keyframe_min_inliers:
            reason = f"view changed: {vm.inliers} inliers < {cfg.keyframe_min_inliers}"
            return Verdict(Decision.VIEW_CHANGED, reason, *counts)
        if math.degrees(rms) > cfg.keyframe_max_rms_deg:
            reason = (
                f"view changed: rms error {math.degrees(rms):.1f} deg > "
                f"{cfg.keyframe_max_rms_deg:g}"
            )
            return Verdict(Decision.VIEW_CHANGED, reason, *counts)
        if cfg.keyframe_localisable and not self._localisable(snap):
            reason = f"view changed: the map's localiser would not place it at {self._last[0]}"
            return Verdict(Decision.VIEW_CHANGED, reason, *counts)
        return Verdict(Decision.UNCHANGED, "view unchanged", *counts)

    def _localisable(self, snap: Snapshot) -> bool:
        """Whether the map's localiser verifies ``snap`` at the last keyframe, as it would
        a query there."""
        assert self._last is not None
        loc = self.map.localiser
        if self._verifier is None or self._verifier.config is not loc:  # a merge sets its own
            self._verifier = Verifier(loc, self.config.vision, self.camera)
        return self._verifier.verifies(snap, self._last[1])

    def add(self, frame: Frame, final: bool = False) -> KeyframeRecord:
        """Decide on one frame; returns (and reports) the decision.

        ``final`` marks the stream's last frame: the distance policy keeps it as a node
        when the robot moved since the last one (the end of a taught path is a place).
        """
        if not isinstance(frame, Frame):  # an image: a source makes Frame records of images
            raise TypeError(
                "the builder takes Frame records (topo_nav.io's sources yield them: "
                f"ImageFolderSource, BagSource), got {type(frame).__name__}"
            )
        cfg = self.config
        self.frames += 1
        self._odometry(frame)
        snap = None
        travelled = self._travelled or 0.0
        due = cfg.keyframes == "view" or self._last is None or (final and travelled > 0)
        if due or travelled >= cfg.keyframe_spacing_m:
            try:
                snap = snapshot_from_image(
                    frame.image_bgr, self.camera, cfg.vision, cfg.thumbnail_width, pose=frame.pose
                )
            except ValueError as exc:  # name the frame: which file, or which bag message
                raise type(exc)(f"{frame.name or f'frame {frame.index}'}: {exc}") from None
        verdict = self._decide(snap)
        node: str | None = None
        if verdict.decision.is_keyframe:
            assert snap is not None  # a keyframe decision is made on a snapshot
            previous, length = self._last, self._travelled
            node = self._new_node(snap, frame)
            self._travelled = 0.0 if frame.odometry is not None else None
            if previous is not None:
                self._join(previous[0], node, length, verdict.matches, verdict.inliers, frame.stamp)
        record = KeyframeRecord(
            frame=frame.index,
            stamp=frame.stamp,
            pose=frame.pose,
            is_keyframe=node is not None,
            node=node,
            matches=verdict.matches,
            inliers=verdict.inliers,
            rms_error_rad=verdict.rms_error_rad
            if math.isfinite(verdict.rms_error_rad)
            else math.nan,
            reason=verdict.reason,
            image_bgr=frame.image_bgr,
            keypoints_px=None if self.observer is ignore or snap is None else snap.keypoints_px,
        )
        self.observer(record)
        if node is not None:
            self.observer(
                EventRecord(
                    frame.stamp, "keyframe", f"node {node}: {verdict.reason}", data={"node": node}
                )
            )
        return record

    def _join(
        self,
        last_id: str,
        node: str,
        length: float | None,
        matches: int,
        inliers: int,
        stamp: float,
    ) -> None:
        """The sequential edge from the last keyframe (``length`` metres of odometry, where
        known), or a gap event when too few matches verify."""
        if inliers >= self.config.vision.min_inliers:
            self.map.add_edge(last_id, node, "sequential", length, matches, inliers)
            return
        self.observer(
            EventRecord(
                stamp,
                "info",
                f"gap: node {node} shares {inliers} inliers with {last_id}; no edge",
                level="warn",
                data={"from": last_id, "to": node, "inliers": inliers},
            )
        )

    def _new_node(self, snap: Snapshot, frame: Frame) -> str:
        node = self.map.add_node(self.map.next_node_id(), snap, frame.name, frame.stamp)
        self._last = (node, self.map.snapshot(node))
        self._order.append(node)
        if frame.odometry is not None:
            self._odometry_at[node] = frame.odometry
        return node

    def finish(self, stamp: float = 0.0) -> TopoMap:
        """Build the place index, add verified loop closures, report the graph."""
        m = self.map
        m.meta = {**m.meta, "frames": self.frames}
        if len(m) == 0:
            raise ValueError(
                f"no keyframe in {self.frames} frames: every view had too few features"
            )
        m.index = ensure_index(m, self.config.localiser)
        loc = Localiser(m, as_before(m.localiser))  # the candidates its checks were set on
        position = {n: i for i, n in enumerate(self._order)}
        sep = self.config.loop_min_separation

        def near(node: str) -> set[str]:
            i = position[node]
            lo, hi = max(0, i - sep + 1), min(len(self._order), i + sep)
            return {self._order[j] for j in range(lo, hi)}

        self.search_closures(loc, near, self._turnbacks, stamp)
        self.observer(map_record(m))
        return m

    def search_closures(
        self,
        loc: Localiser,
        near: Callable[[str], set[str]],
        extra: Callable[[Localiser, str, set[str]], list[str]],
        stamp: float,
    ) -> list[tuple[str, str]]:
        """Localise each keyframe in order without the nodes ``near(node)``, try its
        verified candidates and ``extra(loc, node, near)`` as loop closures
        (:meth:`try_loop_closure`); returns the edges added."""
        added = []
        for node in self._order:
            ns = near(node)
            answer = loc.localise(self.map.snapshot(node), exclude=ns)
            partners = [c.node for c in answer.candidates if c.verified]
            tries = partners + extra(loc, node, ns)
            added += [(node, o) for o in tries if self.try_loop_closure(node, o, stamp)]
        return added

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

    def try_loop_closure(self, node: str, other: str, stamp: float) -> bool:
        """Join ``node`` and ``other`` when enough matches verify (full feature sets)
        and the inliers spread over ``loop_min_spread`` column bands of both views;
        True when it joined them.

        A pair close in the sequence must also verify at least as well as ``node``
        does with its strongest sequential neighbour.
        """
        m, cfg = self.map, self.config
        if m.graph.has_edge(node, other):
            return False
        vm = match_snapshots(
            m.snapshot(node), m.snapshot(other), np.random.default_rng(cfg.seed), self._teach_vision
        )
        need = cfg.loop_min_inliers
        if self._sequence_gap(node, other) < cfg.loop_min_separation:
            seq = [
                d["inliers"]
                for _, _, d in m.graph.edges(node, data=True)
                if d["kind"] == "sequential"
            ]
            need = max([need, *seq])
        if vm.inliers < need:
            return False
        spread = min(
            column_spread(px[:, 0], self.camera.width, cfg.loop_spread_bands, cfg.loop_band_inliers)
            for px in (vm.current_px, vm.home_px)
        )
        if spread < cfg.loop_min_spread or self._refuses_way(node, other, vm):
            return False
        m.add_edge(node, other, "loop_closure", self._span(node, other), vm.matches, vm.inliers)
        self.observer(
            EventRecord(
                stamp,
                "loop_closure",
                f"loop closure {node} - {other}: {vm.inliers} inliers",
                data={"from": node, "to": other, "inliers": vm.inliers},
            )
        )
        return True

    def _span(self, node: str, other: str) -> float | None:
        """The straight distance between two keyframes by this teach run's odometry, the
        length of the leg a robot homes along a closure; None where either has none."""
        a, b = self._odometry_at.get(node), self._odometry_at.get(other)
        if a is None or b is None:
            return None
        return math.dist(a[:3], b[:3])

    def _refuses_way(self, node: str, other: str, vm: ViewMatch) -> bool:
        """Whether a robot could not home along the closure from either end, each with its
        own match (a closure is an edge both ways, and a look-alike's pose can point right
        from one end alone): against the teach run's odometry where it knows both
        keyframes (:func:`against_odometry`), else by the direction alone
        (:func:`cannot_home`)."""
        cfg, m = self.config, self.map

        def back() -> ViewMatch:
            rng = np.random.default_rng(cfg.seed)
            return match_snapshots(m.snapshot(other), m.snapshot(node), rng, self._teach_vision)

        a, b = self._odometry_at.get(node), self._odometry_at.get(other)
        if a is None or b is None:
            return cannot_home(vm, back, self.camera, cfg)
        if not odometry_applies(vm, a, b, cfg):
            return False
        if against_odometry(vm, a, b, self.camera, cfg):
            return True
        return against_odometry(back(), b, a, self.camera, cfg)

    def _sequence_gap(self, node: str, other: str) -> float:
        """Keyframes between two nodes in the taught order; inf across teach runs."""
        if self.runs.get(node, 0) != self.runs.get(other, 0):
            return math.inf
        return abs(self._order.index(node) - self._order.index(other))


def build_map(
    source: FrameSource,
    camera: Camera,
    config: MapBuilderConfig = DEFAULT_BUILDER,
    observer: Observer = ignore,
    meta: dict[str, Any] | None = None,
    show_progress: bool = False,
) -> TopoMap:
    """The map of every frame of ``source`` taken with ``camera`` (see :class:`MapBuilder`).

    A source with a scene (:class:`SceneSource`, the simulator) reports it to the
    observer first. The last frame is marked ``final`` (:meth:`MapBuilder.add`).
    ``meta`` is stored in the map as its provenance, with the frame count added.
    ``show_progress`` draws a bar on a terminal.
    """
    builder = MapBuilder(camera, config, observer, meta)
    if isinstance(source, SceneSource):
        observer(source.scene())
    held: Frame | None = None  # one frame behind, to know which one is the last
    for frame in progress(source, total=len(source), label="map build", enabled=show_progress):
        if held is not None:
            builder.add(held)
        held = frame
    if held is not None:
        builder.add(held, final=True)
    return builder.finish()
