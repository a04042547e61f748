"""The direction rule of verification (``LocaliserConfig.verify_direction``): a candidate
whose matches verify but give no direction a robot could home on is refused only when
the rule is on, and the setting survives a map's save and load."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.mapping.localise import Localiser, LocaliserConfig, ensure_index
from topo_nav.mapping.store import load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.mapping.verify import verified_match
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.camera_direction import homes
from topo_nav.vision.matching import VisionConfig

CAMERA = Equirectangular(256, 128)
VISION = VisionConfig(planar=True)
CONFIG = LocaliserConfig(branching=8, depth=3, verify_features=0)


def _bearings(points, position, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    d = (points - position) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _pair(distance_m: float, rng: np.random.Generator, n: int = 80):
    """A node 0.5 m from the query, both seeing ``n`` points ``distance_m`` away all round."""
    a = np.radians(rng.uniform(0, 360, n))
    points = np.c_[distance_m * np.cos(a), distance_m * np.sin(a), rng.uniform(-1.0, 1.5, n)]
    codes = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    node = Snapshot(np.zeros((n, 2)), _bearings(points, np.array([0.4, -0.3, 0.0]), 0.5), codes)
    query = Snapshot(np.zeros((n, 2)), _bearings(points, np.zeros(3), 0.0), codes)
    return node, query


@pytest.mark.parametrize(("distance_m", "home"), [(3.0, True), (30.0, False)])
def test_homes_needs_a_direction_the_gate_passes(distance_m, home):
    # Walls 3 m off give 0.5 m of baseline a clear direction; points 30 m off give the
    # same inliers (every match verifies) but a direction the gate refuses.
    node, query = _pair(distance_m, np.random.default_rng(1))
    match = verified_match(query, node, VISION, CONFIG)
    assert match.inliers == 80
    assert homes(match, CAMERA) is home


@pytest.mark.parametrize(("direction", "in_map"), [(False, True), (True, False)])
def test_a_candidate_with_no_direction_is_refused_only_by_the_rule(direction, in_map, tmp_path):
    node, query = _pair(30.0, np.random.default_rng(1))
    m = TopoMap(camera=CAMERA, vision=VISION)
    m.localiser = dataclasses.replace(CONFIG, verify_direction=direction)
    m.add_node("0", node)
    decoy = np.random.default_rng(99).integers(0, 256, (80, 32), dtype=np.uint8)
    m.add_node("1", Snapshot(node.keypoints_px, node.bearings[::-1].copy(), decoy))
    m.index = ensure_index(m)  # a second node, so that the words of the first tell
    got = Localiser(m).localise(query)
    assert got.candidates[0].inliers == 80
    assert got.in_map is in_map
    assert got.candidates[0].refused == (None if in_map else "direction")
    save_map(m, tmp_path / "m")
    assert load_map(tmp_path / "m").localiser.verify_direction is direction


def test_the_rule_needs_the_maps_camera():
    node, _ = _pair(3.0, np.random.default_rng(1))
    m = TopoMap(camera=None, vision=VISION)
    m.localiser = dataclasses.replace(CONFIG, verify_direction=True)
    m.add_node("0", node)
    m.add_node("1", Snapshot(node.keypoints_px, node.bearings[::-1].copy(), node.descriptors[::-1]))
    m.index = ensure_index(m)
    with pytest.raises(ValueError, match="verify_direction needs the map's camera model"):
        Localiser(m)
    Localiser(m, dataclasses.replace(CONFIG, verify_direction=False))  # without the rule: fine
