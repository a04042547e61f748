"""VisionPerception and the map relocaliser: one view type, one match type, no query thumbnails."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.mapping.topomap import TopoMap
from topo_nav.navigation.perception import VisionPerception, map_relocaliser
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.render import render
from topo_nav.vision import matching
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import ViewMatch, VisionConfig, snapshot_from_image

CAMERA = Equirectangular(256, 128)
POSES = [(1.0, 1.0, 1.0, 0.0), (2.5, 1.5, 1.0, 1.0), (4.0, 3.0, 1.0, -2.0)]


@pytest.fixture(scope="module")
def world_views():
    world = make_world("room")
    images = [render(world, p, CAMERA) for p in POSES]
    return world, images


def test_features_and_match_are_a_snapshot_and_a_view_match(world_views) -> None:
    world, images = world_views
    perception = VisionPerception(CAMERA, VisionConfig(planar=True))
    here = render(world, (2.7, 1.6, 1.0, 0.4), CAMERA)
    view = perception.features(here)
    assert isinstance(view, Snapshot) and view.thumbnail is None and view.pose is None
    assert len(view) > 100 and view.bearings.shape == (len(view), 3)
    node = snapshot_from_image(images[1], CAMERA, perception.config)
    match = perception.match(view, node, np.random.default_rng(0))
    assert isinstance(match, ViewMatch) and match.current is view and match.home is node
    assert match.planar and match.inliers >= 50
    far = perception.match(view, snapshot_from_image(images[2], CAMERA), np.random.default_rng(0))
    assert far.inliers < match.inliers


def test_relocaliser_finds_the_node_without_making_thumbnails(world_views, monkeypatch) -> None:
    world, images = world_views
    vision = VisionConfig(planar=True)
    m = TopoMap(camera=CAMERA, vision=vision)
    for k, (image, pose) in enumerate(zip(images, POSES, strict=True)):
        m.add_node(str(k), snapshot_from_image(image, CAMERA, vision, pose=pose))
    relocalise = map_relocaliser(m, CAMERA, vision)

    def no_thumbnails(*args, **kwargs):
        raise AssertionError("a query view needs no thumbnail")

    monkeypatch.setattr(matching, "thumbnail", no_thumbnails)
    for k, (x, y, z, yaw) in enumerate(POSES):
        near = render(world, (x + 0.15, y - 0.1, z, yaw + 0.3), CAMERA)
        assert relocalise(near) == str(k)
