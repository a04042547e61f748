"""The localiser on the shipped sequence and on rendered views: candidates, "not in the
map", the saved index, and a map that is only read."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from seq_map import indexed_sequence_map

from topo_nav.mapping.localise import Localiser, LocaliserConfig, PlaceIndex, ensure_index
from topo_nav.mapping.store import load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.sim.source import render_view


@pytest.fixture(scope="module")
def small_map():
    """Every fourth frame of the shipped sequence as a node (10 nodes)."""
    return indexed_sequence_map(4)


def test_localiser_finds_the_node_of_an_in_between_frame(small_map):
    """Every frame of the sequence, nodes every fourth frame: the answer is one of the two
    nodes around the frame, or (through the kitchen door, frames 14 and 22 of the
    true-BGR sequence) the node just beyond them."""
    m, frames, config = small_map
    loc = Localiser(m, config)
    bracketed = 0
    for i, frame in enumerate(frames):
        answer = loc.localise_image(frame.image_bgr)
        assert answer.in_map
        around = (i // 4, min(i // 4 + 1, 9))
        assert around[0] - 1 <= int(answer.node) <= around[1] + 1, i
        bracketed += int(answer.node) in around
        assert answer.candidates[0].inliers >= config.min_inliers
        assert [c.inliers >= config.min_inliers for c in answer.candidates] == sorted(
            (c.inliers >= config.min_inliers for c in answer.candidates), reverse=True
        )
    assert bracketed >= 38  # of 40


def test_localiser_says_not_in_the_map_for_an_unmapped_room(small_map):
    from topo_nav.sim.floorplan import make_world

    m, _, config = small_map
    world = make_world("apartment")
    loc = Localiser(m, config)
    for pose in ((9.0, 1.5, 1.0, 0.3), (10.5, 6.8, 1.0, 2.0)):  # guest room, bedroom
        answer = loc.localise_image(render_view(world, m.camera, pose, seed=3))
        assert not answer.in_map and answer.node is None
        assert answer.to_json()["node"] is None


def test_save_load_and_query_give_the_same_answers(small_map, tmp_path):
    m, frames, config = small_map
    save_map(m, tmp_path / "m")
    back = load_map(tmp_path / "m")
    assert back.localiser == config and back.vision == m.vision
    before = Localiser(m, config)
    after = Localiser(back)  # the saved index and settings, not a new one
    assert after.config == config and after.index is back.index
    assert after.index.node_ids == before.index.node_ids
    for i in (1, 14, 30):
        a = before.localise_image(frames[i].image_bgr)
        b = after.localise_image(frames[i].image_bgr)
        assert a.to_json() == b.to_json()


def test_index_is_rebuilt_when_the_map_changed_and_the_map_is_left_alone(small_map):
    m, _, config = small_map
    m2 = TopoMap(camera=m.camera, vision=m.vision, localiser=config, meta={"source": "test"})
    for n in m.nodes[:5]:
        m2.add_node(n, m.snapshot(n))
    m2.index = m.index  # stale: names ten nodes
    assert Localiser(m2).index.node_ids == tuple(m.nodes[:5])
    assert m2.index is m.index and m2.meta == {"source": "test"}  # only read
    # Another vocabulary shape than the saved index's: a fresh index, the map untouched.
    other = LocaliserConfig(branching=4, depth=2)
    assert ensure_index(m, other).vocabulary.words == 16
    assert m.index.vocabulary.words == 8**3
    with pytest.raises(ValueError, match="index kind"):
        PlaceIndex.from_arrays({})


def _tiled_view(yaw: float, tiles, per_tile: int, scene):
    """A panorama view of ``scene`` (body bearings ``(N, 3)``, descriptors, strengths)
    turned by ``yaw``, stored as a tiled view is: tile by tile, strongest first in each
    (the strongest ``per_tile``)."""
    from topo_nav.core.snapshot import Snapshot
    from topo_nav.vision.tiles import tile_of_bearings

    bearings, desc, strength = scene
    c, s = np.cos(-yaw), np.sin(-yaw)
    b = bearings @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    tile = tile_of_bearings(b, tiles)
    order = np.concatenate(
        [
            own[np.argsort(-strength[own])][:per_tile]
            for own in (np.flatnonzero(tile == t) for t in range(tiles.count))
        ]
    )
    return Snapshot(np.zeros((order.size, 2)), b[order], desc[order])


def test_verification_takes_the_strongest_features_of_every_tile():
    """Verification's feature budget is shared among a panorama's tiles: a view turned
    half round still verifies (the first 300 features alone all lie in one tile, which
    the other view sees in another)."""
    from topo_nav.mapping.verify import strongest, verify
    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.matching import vision_config_for
    from topo_nav.vision.tiles import tile_of_bearings

    rng = np.random.default_rng(3)
    vision = vision_config_for(Equirectangular(2048, 1024))
    tiles = vision.tiles
    n = 3000
    az, el = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.6, 0.6, n)
    bearings = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    desc = rng.normal(size=(n, 64)).astype(np.float32)
    scene = (bearings, desc / np.linalg.norm(desc, axis=1, keepdims=True), rng.random(n))
    a = _tiled_view(0.0, tiles, 400, scene)
    b = _tiled_view(np.pi, tiles, 400, scene)
    config = LocaliserConfig(verify_features=300)
    picked = strongest(a, config.verify_features, tiles)
    counts = np.bincount(tile_of_bearings(picked.bearings, tiles), minlength=tiles.count)
    assert counts.tolist() == [50] * 6  # 300 shared by six tiles
    assert np.array_equal(strongest(a, 300).bearings, a.bearings[:300])  # untiled: the first
    matches, inliers, rms = verify(a, b, vision, config)
    assert matches == inliers == 300 and rms < 1e-6
    untiled = dataclasses.replace(vision, tiles=None)
    assert verify(a, b, untiled, config)[1] == 0  # the first 300 of each: no view in common


def test_a_tile_short_of_its_share_leaves_it_to_the_others():
    """A panorama textured in a few directions only (a desk, one picture) verifies its whole
    budget: the first of every tile, then every tile's second, and so on."""
    from topo_nav.mapping.verify import strongest
    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.matching import vision_config_for
    from topo_nav.vision.tiles import tile_of_bearings

    rng = np.random.default_rng(4)
    tiles = vision_config_for(Equirectangular(2048, 1024)).tiles
    centre = {0: 400, 2: 400, 4: 10}  # tile -> features there (tiles 60 deg apart)
    az = np.concatenate([np.radians(60.0 * t + rng.uniform(-25, 25, n)) for t, n in centre.items()])
    el = rng.uniform(-0.5, 0.5, az.size)
    bearings = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    desc = rng.normal(size=(az.size, 64)).astype(np.float32)
    scene = (bearings, desc, rng.random(az.size))
    view = _tiled_view(0.0, tiles, 1000, scene)
    picked = strongest(view, 300, tiles)
    tile, got = tile_of_bearings(view.bearings, tiles), tile_of_bearings(picked.bearings, tiles)
    assert np.bincount(got, minlength=6).tolist() == [145, 0, 145, 0, 10, 0]
    for t in (0, 2, 4):  # each tile's strongest, in stored order
        first = view.bearings[tile == t][: int((got == t).sum())]
        assert np.array_equal(picked.bearings[got == t], first)


def test_tile_of_bearings_follows_the_sector_rule():
    from topo_nav.vision.tiles import TileConfig, tile_of_bearings

    az = np.radians([0.0, 44.0, 46.0, 180.0, -46.0, -136.0])
    b = np.stack([np.cos(az), np.sin(az), np.zeros(6)], axis=1)
    assert tile_of_bearings(b, TileConfig(count=4, fov_deg=100.0)).tolist() == [0, 0, 1, 2, 3, 2]
    with pytest.raises(ValueError, match=r"\(N, 3\), got \(6, 2\)"):
        tile_of_bearings(b[:, :2], TileConfig())
