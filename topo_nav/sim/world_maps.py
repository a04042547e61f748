"""The map of a built-in world: built from its simulated teach run, or reused while it
still fits the world's rendering; and the node nearest a point (for choosing demos)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mapping.topomap import TopoMap
from ..records import Observer, ignore
from .floorplan import World


def ensure_world_map(
    path: str | Path,
    world: str = "apartment",
    *,
    force: bool = False,
    seed: int = 0,
    observer: Observer = ignore,
    show_progress: bool = False,
) -> tuple[TopoMap, bool]:
    """The map at ``path``, built from the world's simulated teach run when missing.

    A map that is there is used as it is, never replaced without ``force``: one whose
    snapshots do not match the world's rendering (a map of another world, or the
    textures changed since it was built, see :func:`map_fits_world`) raises
    :class:`InputError`. ``force`` rebuilds and replaces it. A path holding anything
    but a map is refused and left alone. The build is the one of ``topo-nav map build
    --world WORLD --out PATH`` (equirectangular 512 x 256 camera, a frame every 0.1 m,
    planar motion). Returns the map and whether it was built now.
    """
    from ..mapping.builder import MapBuilderConfig, build_map
    from ..mapping.store import load_map, save_map, target_kind
    from ..vision.camera import Equirectangular
    from .floorplan import make_world
    from .source import SimSource

    p = Path(path)
    kind = target_kind(p)
    w = make_world(world)
    if kind == "map" and not force:
        m = load_map(p)
        if map_fits_world(m, w):
            return m, False
        raise InputError(
            f"map {p} does not match world {world!r} (a map of another world, or built "
            "before its textures changed); --force rebuilds it"
        )
    camera = Equirectangular(512, 256)
    source = SimSource(w, camera, step=0.1, seed=seed)
    described = {"kind": "world", "world": world, "step": 0.1}
    config = MapBuilderConfig(seed=seed)
    m = build_map(source, camera, config, observer, {"source": described}, show_progress)
    save_map(m, p, overwrite=force)
    return m, True


def map_fits_world(m: TopoMap, world: World, nodes: int = 3, min_ratio: float = 0.5) -> bool:
    """Whether views rendered at a few nodes' taught poses still match their snapshots.

    A map is tied to the world's appearance; when the renderer or the textures change
    it goes stale. This renders ``nodes`` evenly spread nodes at their ground-truth
    poses and asks that the verified matches reach ``min_ratio`` of what a fresh
    snapshot of the same view gets against a second render of it (noise included).
    Maps without poses are taken as they are.
    """
    from ..vision.matching import match_snapshots, snapshot_from_image
    from .render import render

    poses = m.node_poses()
    if not poses or m.camera is None:
        return True
    vision = m.vision
    ids = list(poses)
    picks = [ids[i] for i in np.linspace(0, len(ids) - 1, min(nodes, len(ids))).astype(int)]
    rng = np.random.default_rng(0)
    got, fresh = [], []
    for n in picks:
        pose = (*poses[n], 0.0, 0.0)
        views = [render(world, pose, m.camera, noise_std=2.0, rng=rng) for _ in range(2)]
        snaps = [snapshot_from_image(v, m.camera, vision) for v in views]
        got.append(match_snapshots(snaps[0], m.snapshot(n), rng, vision).inliers)
        fresh.append(match_snapshots(snaps[0], snaps[1], rng, vision).inliers)
    return float(np.median(got)) >= min_ratio * float(np.median(fresh))


def nearest_node(m: TopoMap, xy: Sequence[float]) -> str:
    """The node whose taught position is nearest ``xy`` (ground truth; for choosing demos)."""
    poses = m.node_poses()
    if not poses:
        raise InputError("the map has no node poses to choose a node by position")
    return min(poses, key=lambda n: math.dist(poses[n][:2], xy[:2]))
