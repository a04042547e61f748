"""A map is of one feature kind: localising or following it with another is refused."""

from __future__ import annotations

import json

import pytest
from seq_map import sequence_map

from topo_nav.cli import main
from topo_nav.mapping.localise import Localiser, LocaliserConfig
from topo_nav.mapping.store import save_map
from topo_nav.navigation.follow import RouteFollower
from topo_nav.navigation.perception import VisionPerception
from topo_nav.vision.features import FeatureConfig
from topo_nav.vision.matching import VisionConfig, snapshot_from_image


@pytest.fixture(scope="module")
def orb_map():
    """Every eighth frame of the shipped sequence, ORB features (5 nodes)."""
    return sequence_map(8, LocaliserConfig(branching=4, depth=2))


XFEAT = VisionConfig(features=FeatureConfig(detector="xfeat", max_features=300), planar=True)


def test_localising_an_orb_map_with_xfeat_is_refused(orb_map) -> None:
    m, frames = orb_map
    with pytest.raises(ValueError, match="built with orb features and cannot be localised"):
        Localiser(m, vision=XFEAT)
    loc = Localiser(m)
    loc.localise_image(frames[8].image_bgr)  # its own kind is no error
    query = snapshot_from_image(frames[8].image_bgr, m.camera, XFEAT, None)
    with pytest.raises(ValueError, match="with xfeat features: build the map again"):
        loc.localise(query)


def test_following_an_orb_map_with_xfeat_is_refused(orb_map) -> None:
    m, _ = orb_map
    with pytest.raises(ValueError, match="built with orb features and cannot be followed"):
        RouteFollower(m, None, VisionPerception(m.camera, XFEAT), lambda _: None)  # type: ignore[arg-type]
    # RootSIFT against a SIFT map is one family, so it is allowed.
    sift = VisionConfig(features=FeatureConfig(detector="sift"))
    m2 = type(m)(camera=m.camera, vision=sift, localiser=m.localiser)
    rs = VisionConfig(features=FeatureConfig(detector="rootsift"))
    RouteFollower(m2, None, VisionPerception(m.camera, rs), lambda _: None)  # type: ignore[arg-type]


def test_a_map_json_that_names_another_kind_is_one_line_exit_2(orb_map, tmp_path, capsys):
    m, frames = orb_map
    save_map(m, tmp_path / "m")
    path = tmp_path / "m" / "map.json"
    doc = json.loads(path.read_text())
    doc["vision"]["features"]["detector"] = "xfeat"
    path.write_text(json.dumps(doc))
    image = tmp_path / "q.png"
    import cv2

    cv2.imwrite(str(image), frames[3].image_bgr)
    code = main(["localise", "--map", str(tmp_path / "m"), str(image)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "the snapshots hold orb features but map.json says the map was built with xfeat" in err
