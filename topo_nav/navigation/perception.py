"""Perception for route following: images in, views and verified matches out.

:class:`Perception` is what :class:`~topo_nav.navigation.follow.RouteFollower` needs from the
vision pipeline; :class:`VisionPerception` implements it with :mod:`topo_nav.vision.matching`
for one camera model, and tests use stand-ins. A view is a
:class:`~topo_nav.core.snapshot.Snapshot` (a frame's has no thumbnail and no pose), a match a
:class:`~topo_nav.vision.matching.ViewMatch`; the direction home from a match is
:meth:`topo_nav.vision.camera_direction.CameraDirection.estimate`, which the follower calls itself.
A :data:`Relocaliser` turns one image into the node the robot is at;
:func:`map_relocaliser` builds one on :class:`topo_nav.mapping.localise.Localiser`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..vision.camera import Camera
from ..vision.matching import ViewMatch, VisionConfig, match_snapshots, snapshot_from_image

if TYPE_CHECKING:
    from ..mapping.topomap import TopoMap


class Perception(Protocol):
    """Images to views and verified matches: the vision pipeline, or a stand-in in tests."""

    def features(self, image: NDArray[np.uint8]) -> Snapshot:
        """The view of the current frame, computed once per cycle."""
        ...

    def match(self, view: Snapshot, node: Snapshot, rng: np.random.Generator) -> ViewMatch:
        """Match the frame's view to a node's snapshot and verify the matches geometrically."""
        ...


class VisionPerception:
    """:class:`Perception` on real images: :mod:`topo_nav.vision.matching` with one camera model.

    ``config.planar`` should be True for a ground robot (fixed camera height) and False
    for a flying one.
    """

    def __init__(self, camera: Camera, config: VisionConfig | None = None) -> None:
        self.camera = camera
        self.config = config or VisionConfig()

    def features(self, image: NDArray[np.uint8]) -> Snapshot:
        return snapshot_from_image(image, self.camera, self.config, thumbnail_width=None)

    def match(self, view: Snapshot, node: Snapshot, rng: np.random.Generator) -> ViewMatch:
        return match_snapshots(view, node, rng, self.config)


#: Finds the node the robot is at from one image: a node id, or None if not in the map.
Relocaliser = Callable[[NDArray[np.uint8]], "str | None"]


def map_relocaliser(topomap: TopoMap, camera: Camera, vision: VisionConfig) -> Relocaliser:
    """A :data:`Relocaliser` over ``topomap``; its place index is loaded on first use."""
    from ..mapping.localise import Localiser

    localisers: list[Localiser] = []

    def relocalise(image: NDArray[np.uint8]) -> str | None:
        if not localisers:  # a run from a known node may never need it
            localisers.append(Localiser(topomap, vision=vision))
        query = snapshot_from_image(image, camera, vision, thumbnail_width=None)
        return localisers[0].localise(query).node

    return relocalise
