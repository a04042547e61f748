"""Perception for route following: images in, verified matches and directions out.

:class:`Perception` is what :class:`~topo_nav.navigation.follow.RouteFollower` needs from the
vision pipeline; :class:`VisionPerception` implements it with :mod:`topo_nav.vision.matching`
and :mod:`topo_nav.vision.direction` for one camera model, and tests use stand-ins. A
:data:`Relocaliser` turns one image into the node the robot is at;
:func:`map_relocaliser` builds one on :class:`topo_nav.mapping.localise.Localiser`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..vision.direction import estimate_home_direction
from ..vision.matching import (
    ViewMatch,
    VisionConfig,
    features_and_bearings,
    features_of_snapshot,
    match_views,
    snapshot_from_image,
)


@dataclass(frozen=True, eq=False)
class LegView:
    """The current view matched against one node's snapshot.

    ``current_bearings`` and ``home_bearings`` are the verified (inlier) matches, unit
    rows ``(I, 3)`` in the body frame; ``matched_px`` their pixels in the current image.
    ``extra`` is whatever the perception needs to estimate a direction later.
    """

    matches: int
    inliers: int
    current_bearings: NDArray[np.float64]
    home_bearings: NDArray[np.float64]
    matched_px: NDArray[np.float64] | None = None
    extra: Any = None


class Perception(Protocol):
    """Images to matched bearings: the vision pipeline, or a stand-in in tests."""

    def features(self, image: NDArray[np.uint8]) -> Any:
        """Features of the current frame, computed once per cycle."""
        ...

    def match(self, features: Any, snapshot: Snapshot, rng: np.random.Generator) -> LegView:
        """Match the frame's features to a snapshot and verify them geometrically."""
        ...

    def home_direction(
        self, view: LegView, method: str, rng: np.random.Generator
    ) -> NDArray[np.float64] | None:
        """Direction ``(3,)`` toward the snapshot's place in the body frame, or None."""
        ...

    def keypoints_px(self, features: Any) -> NDArray[np.float64] | None:
        """All keypoints of the frame in pixels (for the records), or None."""
        ...


class VisionPerception:
    """:class:`Perception` on real images: :mod:`topo_nav.vision.matching` with one camera model.

    ``config.planar`` should be True for a ground robot (fixed camera height) and False
    for a flying one.
    """

    def __init__(self, camera: Any, config: VisionConfig | None = None) -> None:
        self.camera = camera
        self.config = config or VisionConfig()
        self._home: dict[int, tuple[Snapshot, Any]] = {}

    def features(self, image: NDArray[np.uint8]) -> Any:
        return features_and_bearings(image, self.camera, self.config)

    def match(self, features: Any, snapshot: Snapshot, rng: np.random.Generator) -> LegView:
        cached = self._home.get(id(snapshot))
        if cached is None or cached[0] is not snapshot:
            cached = (snapshot, features_of_snapshot(snapshot, self.config.features.detector))
            self._home[id(snapshot)] = cached
        feats, bearings = features
        vm = match_views(feats, bearings, cached[1], snapshot.bearings, rng, self.config)
        return LegView(
            vm.matches, vm.inliers, vm.current_bearings, vm.home_bearings, vm.current_px, vm
        )

    def home_direction(
        self, view: LegView, method: str, rng: np.random.Generator
    ) -> NDArray[np.float64] | None:
        vm = view.extra
        if not isinstance(vm, ViewMatch):
            return None
        try:
            return estimate_home_direction(vm, method, rng, planar=self.config.planar)  # type: ignore[arg-type]
        except ValueError:
            return None

    def keypoints_px(self, features: Any) -> NDArray[np.float64] | None:
        return features[0].keypoints_px


#: Finds the node the robot is at from one image: a node id, or None if not in the map.
Relocaliser = Callable[[NDArray[np.uint8]], "str | None"]


def map_relocaliser(topomap: Any, camera: Any, vision: VisionConfig) -> Relocaliser:
    """A :data:`Relocaliser` over ``topomap``; its place index is loaded on first use."""
    from ..mapping.localise import Localiser

    localisers: list[Localiser] = []

    def relocalise(image: NDArray[np.uint8]) -> str | None:
        if not localisers:  # a run from a known node may never need it
            localisers.append(Localiser(topomap, vision=vision))
        return localisers[0].localise(snapshot_from_image(image, camera, vision)).node

    return relocalise
