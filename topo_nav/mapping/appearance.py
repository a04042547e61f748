"""Appearance-only maps: one node per frame, a thumbnail and no features.

Without a camera model there are no bearings, so nothing to home on and nothing to
verify geometrically, but a route can still be recognised by how it looks:
:meth:`topo_nav.mapping.localise.Localiser.localise_sequence` places a run of views
among the nodes by their thumbnails. :func:`build_appearance_map` makes such a map
(``topo-nav map build --camera none``): every frame becomes a node, in the order the
source gives them, because keyframes chosen by the view (the map builder's policy)
need verified feature matches; consecutive nodes are joined by ``"sequential"`` edges
carrying the odometry path length where the source has one. The map has no camera
and no place index.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.snapshot import Snapshot
from ..progress import progress
from ..records import KeyframeRecord, Observer, PoseXYZYaw, ignore
from ..vision.matching import thumbnail
from .builder import FrameSource
from .localise import LocaliserConfig
from .topomap import TopoMap, map_record

#: Width of the node thumbnails, pixels (narrower images are not enlarged).
THUMBNAIL_WIDTH = 96
REASON = "every frame is a node (appearance only)"


def featureless(image_thumbnail: np.ndarray, pose: PoseXYZYaw | None = None) -> Snapshot:
    """A snapshot with no keypoints (ORB-shaped empty descriptors) and a thumbnail."""
    return Snapshot(
        keypoints_px=np.zeros((0, 2)),
        bearings=np.zeros((0, 3)),
        descriptors=np.zeros((0, 32), np.uint8),
        thumbnail=image_thumbnail,
        pose=pose,
    )


def build_appearance_map(
    source: FrameSource,
    thumbnail_width: int = THUMBNAIL_WIDTH,
    localiser: LocaliserConfig | None = None,
    observer: Observer = ignore,
    meta: dict[str, Any] | None = None,
    show_progress: bool = False,
) -> TopoMap:
    """The appearance-only map of every frame of ``source`` (see the module).

    Parameters
    ----------
    source : FrameSource
        Frames in route order (an image folder, a bag).
    thumbnail_width : int
        Width of each node's thumbnail, pixels; the first frame's width when that is
        smaller (every node's thumbnail has the same width).
    localiser : LocaliserConfig, optional
        Stored in the map: its ``holistic`` and ``sequence`` settings are the ones
        :meth:`~topo_nav.mapping.localise.Localiser.localise_sequence` uses.
    observer : Observer
        Gets a :class:`KeyframeRecord` per frame and the graph as a ``MapRecord``.
    meta : dict, optional
        Provenance, stored with the frame count added.
    show_progress : bool
        Draw a bar on a terminal.
    """
    if int(thumbnail_width) != thumbnail_width or thumbnail_width < 1:
        raise ValueError(f"thumbnail_width must be a positive integer, got {thumbnail_width!r}")
    m = TopoMap(camera=None, localiser=localiser or LocaliserConfig(), meta=dict(meta or {}))
    width: int | None = None
    last: tuple[str, PoseXYZYaw | None] | None = None
    frames = 0
    for frame in progress(source, total=len(source), label="map build", enabled=show_progress):
        frames += 1
        if width is None:
            width = min(int(thumbnail_width), int(frame.image_bgr.shape[1]))
        snap = featureless(thumbnail(frame.image_bgr, width), frame.pose)
        node = m.add_node(m.next_node_id(), snap, frame.name, frame.stamp)
        if last is not None:
            a, b = last[1], frame.odometry
            length = None if a is None or b is None else math.dist(a[:3], b[:3])
            m.add_edge(last[0], node, "sequential", length)
        last = (node, frame.odometry)
        observer(
            KeyframeRecord(
                frame=frame.index,
                stamp=frame.stamp,
                pose=frame.pose,
                is_keyframe=True,
                node=node,
                matches=0,
                inliers=0,
                rms_error_rad=math.nan,
                reason=REASON,
                image_bgr=frame.image_bgr,
            )
        )
    if frames == 0:
        raise ValueError("the source holds no frames")
    m.meta = {**m.meta, "frames": frames}
    observer(map_record(m))
    return m
