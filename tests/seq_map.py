"""Small maps of the shipped sequence ``datasets/apartment_seq`` (tests of the localiser)."""

from __future__ import annotations

from pathlib import Path

from topo_nav.io.sources import ImageFolderSource
from topo_nav.mapping.localise import LocaliserConfig, ensure_index
from topo_nav.mapping.topomap import TopoMap
from topo_nav.records import Frame
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import VisionConfig, snapshot_from_image

DATASET = Path(__file__).resolve().parent.parent / "datasets" / "apartment_seq"


def sequence_map(step: int, config: LocaliserConfig) -> tuple[TopoMap, list[Frame]]:
    """Every ``step``-th frame of the sequence as a node (64 features each), chained by
    edges in order; returns the map (no index yet) and all the sequence's frames."""
    camera = Equirectangular(512, 256)
    vision = VisionConfig(planar=True)
    frames = list(ImageFolderSource(DATASET / "images", DATASET / "poses.csv"))
    m = TopoMap(camera=camera, vision=vision, localiser=config)
    for f in frames[::step]:
        m.add_node(m.next_node_id(), snapshot_from_image(f.image_bgr, camera, vision, 64, f.pose))
    for a, b in zip(m.nodes, m.nodes[1:], strict=False):
        m.add_edge(a, b)
    return m, frames


def indexed_sequence_map(step: int = 4) -> tuple[TopoMap, list[Frame], LocaliserConfig]:
    """:func:`sequence_map` with a small vocabulary (branching 8, depth 3) and its place
    index built; returns the map, the frames and the localiser settings."""
    config = LocaliserConfig(branching=8, depth=3)
    m, frames = sequence_map(step, config)
    m.index = ensure_index(m)
    return m, frames, config
