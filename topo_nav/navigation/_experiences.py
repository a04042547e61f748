"""Learning: a node's experiences, the closest one to home on, and the view a run keeps
of each node it reached (``FollowConfig.learn``)."""

from __future__ import annotations

import numpy as np

from ..core.snapshot import Snapshot
from ..vision.matching import ViewMatch, thumbnail
from ._run_state import FollowerParts, MapView, RunState
from .robot import Observation


def node_experiences(m: MapView, node: str) -> list[Snapshot]:
    """The snapshots of ``node``: ``m.experiences(node)`` where the map has experiences
    (:class:`~topo_nav.mapping.topomap.TopoMap`), else its one snapshot."""
    get = getattr(m, "experiences", None)
    return list(get(node)) if get is not None else [m.snapshot(node)]


class Experiences(FollowerParts):
    """Matching against a node's closest experience, and keeping what a run saw."""

    def _match(
        self, run: RunState, view: Snapshot, node: str, rng: np.random.Generator
    ) -> ViewMatch:
        """The view matched with ``node``'s closest experience: the one chosen before
        while it keeps ``min_inliers``, else the one of all with the most inliers."""
        snaps = node_experiences(self.map, node)
        if len(snaps) == 1:
            return self.perception.match(view, snaps[0], rng)
        k = run.chosen.get(node)
        best = None
        if k is not None and k < len(snaps):
            best = self.perception.match(view, snaps[k], rng)
            if best.inliers >= self.config.min_inliers:
                return best
        for i, snap in enumerate(snaps):
            if i == k:
                continue
            m = self.perception.match(view, snap, rng)
            if best is None or m.inliers > best.inliers:
                best, run.chosen[node] = m, i
        assert best is not None
        return best

    def _learn(self, run: RunState, node: str, view: Snapshot, obs: Observation) -> None:
        """Keep ``view`` as what ``node`` looked like on this run (``config.learn``), with
        a thumbnail as wide as the node's own."""
        if not self.config.learn:
            return
        own = self.map.snapshot(node)
        thumb = None
        if own.thumbnail is not None:
            thumb = thumbnail(obs.image, own.thumbnail.shape[1])
        run.learned[node] = Snapshot(
            view.keypoints_px, view.bearings, view.descriptors, thumb, own.pose
        )
