"""The spread rule of verification (``LocaliserConfig.min_inlier_sectors``): a panorama's
candidate whose inliers crowd on one object is refused, a spread one is kept, a narrow
view is never judged by it, and maps saved before it load with it off."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.mapping.localise import Localiser, LocaliserConfig, ensure_index
from topo_nav.mapping.store import load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.mapping.verify import crowded
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import VisionConfig

CONFIG = LocaliserConfig(branching=8, depth=3, verify_features=0)


def _bearings(points, position, yaw):
    """Unit bearings ``(N, 3)`` of world ``points`` from a level view at ``position``."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = (points - position) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _views(matched_deg, view_deg, rng):
    """A node and a query seeing walls 3 m off: 60 matched points at azimuths
    ``matched_deg`` (low, high) and 240 unmatched features at ``view_deg`` in the query."""

    def wall(lo, hi, n):
        a = np.radians(rng.uniform(lo, hi, n))
        return np.c_[3 * np.cos(a), 3 * np.sin(a), rng.uniform(-1.0, 1.5, n)]

    shared, own = wall(*matched_deg, 60), wall(*view_deg, 240)
    codes = rng.integers(0, 256, (60 + 2 * 240, 32), dtype=np.uint8)
    node_xyz, node_yaw = np.array([0.4, -0.3, 0.0]), 0.5
    node_pts = np.r_[shared, wall(0, 360, 240)]
    node = Snapshot(np.zeros((300, 2)), _bearings(node_pts, node_xyz, node_yaw), codes[:300])
    query_pts = np.r_[shared, own]
    query = Snapshot(
        np.zeros((300, 2)),
        _bearings(query_pts, np.zeros(3), 0.0),
        np.r_[codes[:60], codes[300:]],
    )
    return node, query


def _localise(node, query, sectors):
    m = TopoMap(camera=Equirectangular(256, 128), vision=VisionConfig(planar=True))
    m.localiser = dataclasses.replace(CONFIG, min_inlier_sectors=sectors)
    m.add_node("0", node)
    decoy = np.random.default_rng(99).integers(0, 256, (300, 32), dtype=np.uint8)
    m.add_node("1", Snapshot(node.keypoints_px, node.bearings[::-1].copy(), decoy))
    m.index = ensure_index(m)
    return Localiser(m).localise(query)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crowded_inliers_refused_spread_ones_accepted(seed):
    rng = np.random.default_rng(seed)
    crowded_views = _views((40, 60), (0, 360), rng)  # inliers in 20 degrees: 1 or 2 sectors
    spread_views = _views((0, 360), (0, 360), rng)
    for node, query in (crowded_views, spread_views):
        off = _localise(node, query, 0)
        assert off.in_map and off.candidates[0].inliers >= 50  # true matches: all inliers
    assert not _localise(*crowded_views, 3).in_map
    assert not _localise(*crowded_views, 3).candidates[0].verified
    assert _localise(*crowded_views, 3).candidates[0].refused == "spread"
    assert _localise(*spread_views, 3).candidates[0].refused is None
    assert _localise(*spread_views, 3).in_map
    assert _localise(*spread_views, 8).in_map  # 60 inliers round a panorama


def test_a_narrow_view_is_never_judged_by_the_spread():
    rng = np.random.default_rng(4)
    node, query = _views((0, 20), (-30, 30), rng)  # a pinhole's 60 degrees
    assert _localise(node, query, 12).in_map
    assert crowded(1, 12, LocaliserConfig(min_inlier_sectors=2))
    assert not crowded(1, 4, LocaliserConfig(min_inlier_sectors=12))
    assert not crowded(1, 12, LocaliserConfig())  # 0: off


def test_the_level_is_saved_and_a_map_without_it_loads_with_it_off(tmp_path):
    node, _ = _views((0, 360), (0, 360), np.random.default_rng(5))
    m = TopoMap(camera=Equirectangular(256, 128), vision=VisionConfig(planar=True))
    m.localiser = dataclasses.replace(CONFIG, min_inlier_sectors=4)
    m.add_node("0", node)
    save_map(m, tmp_path / "m")
    assert load_map(tmp_path / "m").localiser.min_inlier_sectors == 4
    doc_path = tmp_path / "m" / "map.json"
    doc = json.loads(doc_path.read_text())
    del doc["localiser"]["min_inlier_sectors"]  # as maps were before it
    doc_path.write_text(json.dumps(doc))
    assert load_map(tmp_path / "m").localiser == dataclasses.replace(CONFIG, min_inlier_sectors=0)
    doc["localiser"]["min_inlier_sectors"] = 13
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"min_inlier_sectors must lie in 0 \.\. 12, got 13"):
        load_map(tmp_path / "m")
