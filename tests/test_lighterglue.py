"""LighterGlue by onnxruntime: agreement with kornia's reference, and its inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from topo_nav.vision.lighterglue import lighterglue_matches, log_assignment, normalised

REFERENCE = Path(__file__).parent / "data" / "lighterglue_reference.npz"


def test_onnxruntime_agrees_with_kornias_reference() -> None:
    """The matches and probabilities tools/export_lighterglue_onnx.py's kornia run gave."""
    ref = np.load(REFERENCE)
    size = tuple(ref["size"])
    pairs, prob = lighterglue_matches(
        normalised(ref["pos0"], size), ref["desc0"], normalised(ref["pos1"], size), ref["desc1"]
    )
    order = np.argsort(ref["matches"][:, 0])
    assert len(ref["matches"]) >= 20
    assert np.array_equal(pairs, ref["matches"][order])
    assert np.abs(prob - ref["scores"][order]).max() < 1e-4


def test_matches_are_the_shared_features() -> None:
    """Every match the reference views give pairs a feature with its moved copy."""
    ref = np.load(REFERENCE)
    size = tuple(ref["size"])
    pairs, _ = lighterglue_matches(
        normalised(ref["pos0"], size), ref["desc0"], normalised(ref["pos1"], size), ref["desc1"]
    )
    # view 1's first 120 rows are view 0's features in a seeded order: the right partner
    # of row i of view 1 is the view-0 row whose moved position lies nearest it.
    d = np.linalg.norm(ref["pos1"][pairs[:, 1]] - ref["pos0"][pairs[:, 0]] - [12, -6], axis=1)
    assert np.median(d) < 5.0


def test_log_assignment_is_a_double_softmax() -> None:
    """Rows and columns of exp(log assignment) without matchability sum to at most 1."""
    rng = np.random.default_rng(0)
    sim = rng.normal(size=(7, 5))
    big = np.full((7, 1), 50.0), np.full((5, 1), 50.0)  # matchability ~1: no change
    a = np.exp(log_assignment(sim, *big))
    assert np.all(a.sum(axis=1) <= 1 + 1e-9) and np.all(a.sum(axis=0) <= 1 + 1e-9)
    low = log_assignment(sim, np.full((7, 1), -50.0), big[1])
    assert np.exp(low).max() < 1e-20


def test_empty_views_and_mismatched_rows() -> None:
    desc = np.eye(64, dtype=np.float32)[:3]
    pos = np.zeros((3, 2), np.float32)
    pairs, prob = lighterglue_matches(pos, desc, np.zeros((0, 2)), np.zeros((0, 64)))
    assert pairs.shape == (0, 2) and prob.shape == (0,)
    with pytest.raises(ValueError, match="one position per descriptor"):
        lighterglue_matches(pos[:2], desc, pos, desc)
    with pytest.raises(ValueError, match="image size must be positive"):
        normalised(pos, (0, 10))


def test_normalised_centres_on_the_longer_side() -> None:
    n = normalised([[0, 0], [320, 240], [160, 120]], (320, 240))
    assert np.allclose(n, [[-1, -0.75], [1, 0.75], [0, 0]])


@pytest.fixture(scope="module")
def apartment_views():
    """XFeat views of four rendered 1024 x 512 `apartment` panoramas: nodes in two rooms
    and a query 0.4 m from the first node, turned by 2 rad."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.matching import snapshot_from_image, vision_config_for

    world, cam = make_world("apartment"), Equirectangular(1024, 512)
    vision = vision_config_for(cam)
    poses = [(1.5, 1.5, 1.0, 0.0), (3.5, 2.0, 1.0, 1.0), (10.0, 6.2, 1.0, -2.0)]
    query = (1.8, 1.75, 1.0, 2.0)
    snaps = [snapshot_from_image(render(world, p, cam), cam, vision, None) for p in poses]
    return cam, vision, snaps, snapshot_from_image(render(world, query, cam), cam, vision, None)


def test_localiser_verifies_with_lighterglue_and_keeps_the_setting(apartment_views, tmp_path):
    from topo_nav.mapping.localise import Localiser, LocaliserConfig, ensure_index
    from topo_nav.mapping.store import load_map, save_map
    from topo_nav.mapping.topomap import TopoMap

    cam, vision, snaps, query = apartment_views
    m = TopoMap(camera=cam, vision=vision)
    m.localiser = LocaliserConfig(branching=8, depth=3, verify_matcher="lighterglue")
    for k, s in enumerate(snaps):
        m.add_node(str(k), s)
    m.index = ensure_index(m)
    save_map(m, tmp_path / "m")
    loaded = load_map(tmp_path / "m")
    assert loaded.localiser.verify_matcher == "lighterglue"
    ans = Localiser(loaded).localise(query)
    assert ans.node == "0"
    glued = {c.node: c.inliers for c in ans.candidates}
    plain = Localiser(loaded, LocaliserConfig(branching=8, depth=3)).localise(query)
    # The learned matcher keeps more of the same 300 features' true matches.
    assert glued["0"] > next(c.inliers for c in plain.candidates if c.node == "0")
    assert glued.get("2", 0) < loaded.localiser.min_inliers


def test_lighterglue_verification_needs_xfeat_features():
    from topo_nav.mapping.localise import Localiser, LocaliserConfig
    from topo_nav.mapping.topomap import TopoMap
    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.matching import VisionConfig

    m = TopoMap(camera=Equirectangular(1024, 512), vision=VisionConfig(planar=True))
    with pytest.raises(ValueError, match="verify_matcher 'lighterglue' matches XFeat features"):
        Localiser(m, LocaliserConfig(verify_matcher="lighterglue"))
    with pytest.raises(ValueError, match="verify_matcher must be one of"):
        LocaliserConfig(verify_matcher="superglue")


def test_a_map_written_before_the_setting_verifies_by_its_features(tmp_path):
    import json
    import shutil

    from topo_nav.mapping.store import load_map

    shipped = Path(__file__).resolve().parent.parent / "maps" / "apartment"
    old = tmp_path / "apartment"
    shutil.copytree(shipped, old)
    doc = json.loads((old / "map.json").read_text())
    del doc["localiser"]["verify_matcher"]  # as a map written before the setting
    (old / "map.json").write_text(json.dumps(doc))
    assert load_map(old).localiser.verify_matcher == "features"
