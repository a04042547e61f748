"""Verification's budget and inlier threshold (``LocaliserConfig.verify_features``,
``verify_threshold_deg``): XFeat's tiled views verify 200 features a tile within 2 of
their pixels, any other view 300 within the vision's threshold; a loose match counts
fewer inliers at the tighter threshold; maps keep the settings, and maps written
before the threshold existed verify as they did."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.mapping.localise import LocaliserConfig
from topo_nav.mapping.store import load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.mapping.verify import as_before, verify, verify_budget, verify_threshold
from topo_nav.vision.camera import Equirectangular, Pinhole
from topo_nav.vision.matching import vision_config_for


@pytest.mark.parametrize(
    ("width", "threshold"), [(1024, 0.703), (2048, 0.352), (4096, 0.176), (512, 1.0)]
)
def test_xfeat_tiles_verify_200_a_tile_within_two_of_their_pixels(width, threshold):
    cam = Equirectangular(width, width // 2)
    vision = vision_config_for(cam)
    config = LocaliserConfig()
    if vision.features.detector != "xfeat":  # 512 x 256 keeps RootSIFT: as before
        assert verify_budget(config, vision) == 300
        assert verify_threshold(config, vision, cam) == vision.threshold_deg == threshold
        return
    assert verify_budget(config, vision) == 200 * vision.tiles.count == 1200
    assert verify_threshold(config, vision, cam) == pytest.approx(threshold, abs=1e-3)


def test_other_views_and_named_settings_verify_as_before():
    pinhole = Pinhole(640, 480, np.array([[535.0, 0, 319.5], [0, 535.0, 239.5], [0, 0, 1]]))
    vision = vision_config_for(pinhole)
    assert vision.tiles is None
    assert verify_budget(LocaliserConfig(), vision) == 300
    assert verify_threshold(LocaliserConfig(), vision, pinhole) == vision.threshold_deg
    pano = Equirectangular(2048, 1024)
    tiled = vision_config_for(pano)
    before = LocaliserConfig(verify_features=300, verify_threshold_deg="vision")
    assert verify_budget(before, tiled) == 300
    assert verify_threshold(before, tiled, pano) == tiled.threshold_deg == 1.0
    assert verify_threshold(LocaliserConfig(), tiled, None) == 1.0  # no pixels to measure
    assert verify_threshold(LocaliserConfig(verify_threshold_deg=0.5), tiled, pano) == 0.5
    assert verify_budget(LocaliserConfig(verify_features=0), tiled) == 0  # all of them


def _pair(rng: np.random.Generator, n: int, loose_deg: float) -> tuple[Snapshot, Snapshot]:
    """A query and a node 1 m apart matching ``n`` features of a room, the second half of
    the node's bearings turned ``loose_deg`` out of their epipolar planes."""
    az, el = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.5, 0.5, n)
    r = rng.uniform(2.0, 5.0, n)
    points = np.c_[r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)]
    query = points / np.linalg.norm(points, axis=1, keepdims=True)
    home = points - np.array([1.0, 0.0, 0.0])
    home /= np.linalg.norm(home, axis=1, keepdims=True)
    out = np.cross([1.0, 0.0, 0.0], home)  # normal to each epipolar plane
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    turn = math.radians(loose_deg)
    off = home * math.cos(turn) + out * math.sin(turn)
    home[n // 2 :] = off[n // 2 :]
    desc = rng.normal(size=(n, 64)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    px = np.zeros((n, 2))
    return Snapshot(px, query, desc), Snapshot(px.copy(), home, desc.copy())


def test_a_match_loose_by_a_few_pixels_keeps_fewer_inliers():
    """Half the matches 0.6 deg off the true geometry: inliers within the vision's 1 deg,
    not within 2 pixels of a 2048 x 1024 panorama's tiles (0.35 deg)."""
    cam = Equirectangular(2048, 1024)
    vision = vision_config_for(cam)
    query, node = _pair(np.random.default_rng(4), 200, 0.6)
    _, loose, _ = verify(query, node, vision, LocaliserConfig(verify_threshold_deg="vision"), cam)
    _, tight, _ = verify(query, node, vision, LocaliserConfig(), cam)
    assert loose >= 190
    assert 95 <= tight <= 110


def test_the_settings_are_saved_and_a_map_without_the_threshold_verifies_as_before(tmp_path):
    cam = Equirectangular(2048, 1024)
    query, _ = _pair(np.random.default_rng(5), 60, 0.0)
    m = TopoMap(camera=cam, vision=vision_config_for(cam))
    m.localiser = LocaliserConfig(branching=8, depth=3, verify_threshold_deg=0.5)
    m.add_node("0", query)
    save_map(m, tmp_path / "m")
    assert load_map(tmp_path / "m").localiser == m.localiser
    doc_path = tmp_path / "m" / "map.json"
    doc = json.loads(doc_path.read_text())
    del doc["localiser"]["verify_threshold_deg"]  # as maps were before it
    doc_path.write_text(json.dumps(doc))
    before = dataclasses.replace(m.localiser, verify_threshold_deg="vision")
    assert load_map(tmp_path / "m").localiser == before
    doc["localiser"]["verify_threshold_deg"] = "pixels"
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="verify_threshold_deg"):
        load_map(tmp_path / "m")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("verify_threshold_deg", -1.0),
        ("verify_threshold_deg", 0.0),
        ("verify_threshold_deg", math.inf),
        ("verify_threshold_deg", "pixels"),
        ("verify_threshold_deg", True),
        ("verify_features", -1),
        ("verify_features", "all"),
        ("verify_features", 2.5),
    ],
)
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        LocaliserConfig(**{field: value})


def test_loop_closure_candidates_are_found_as_before():
    """The builder's closure search reads ``"features"`` as verification was before it
    (its checks were chosen on those candidates); explicit settings stay as given."""
    cam = Equirectangular(2048, 1024)
    tiled = vision_config_for(cam)
    before = as_before(LocaliserConfig())
    assert (before.verify_features, before.verify_threshold_deg) == (300, "vision")
    assert verify_budget(before, tiled) == 300
    assert verify_threshold(before, tiled, cam) == 1.0
    given = LocaliserConfig(verify_features=600, verify_threshold_deg=0.5)
    assert as_before(given) == given
