"""Frame sources: the shipped dataset in both forms, bags written here, and bad input.

Every bag format, pose kind and encoding: ``tests/test_bags.py``."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.errors import InputError
from topo_nav.io.bags import BagSource
from topo_nav.io.sources import (
    ImageFolderSource,
    decode_image,
    read_poses_csv,
    write_image_bag,
)
from topo_nav.sim.source import CAMERA_HEIGHT_M, SimSource
from topo_nav.vision.camera import Equirectangular

DATASET = Path(__file__).resolve().parent.parent / "datasets" / "apartment_seq"
TOPIC = "/camera/image/compressed"


def test_folder_and_bag_of_the_dataset_hold_the_same_frames():
    folder = list(ImageFolderSource(DATASET / "images", DATASET / "poses.csv"))
    bag = list(BagSource(DATASET / "apartment_seq.mcap", TOPIC, "/ground_truth/pose"))
    assert len(folder) == len(bag) == 40
    for a, b in zip(folder, bag, strict=True):
        assert a.image_bgr.shape == (256, 512, 3)
        assert np.array_equal(a.image_bgr, b.image_bgr)
        assert a.stamp == pytest.approx(b.stamp, abs=1e-9)
        assert np.allclose(a.pose, b.pose, atol=1e-9)
        assert a.odometry == a.pose
    # Poses move along the teach route, 0.15 m apart.
    steps = [math.dist(p.pose[:2], q.pose[:2]) for p, q in itertools.pairwise(folder)]
    assert np.median(steps) == pytest.approx(0.15, abs=0.01)


def test_raw_image_topic_and_rgb_encoding(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (16, 20, 3), dtype=np.uint8)
    write_image_bag(tmp_path / "raw.mcap", [(1.5, img, None), (1.6, img, None)], raw=True)
    frames = list(BagSource(tmp_path / "raw.mcap", TOPIC))
    assert [f.stamp for f in frames] == [1.5, 1.6]
    assert np.array_equal(frames[0].image_bgr, img)  # bgr8 is lossless
    assert frames[0].pose is None


def test_bag_without_the_topic_is_one_line_error(tmp_path):
    with pytest.raises(InputError, match=r"no topic '/nope' \(topics: .*/camera/image/compressed"):
        BagSource(DATASET / "apartment_seq.mcap", "/nope")
    with pytest.raises(InputError, match="not an image topic"):
        BagSource(DATASET / "apartment_seq.mcap", "/ground_truth/pose")
    with pytest.raises(InputError, match="no such MCAP file"):
        BagSource(tmp_path / "missing.mcap", TOPIC)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(InputError, match="not a readable MCAP file"):
        BagSource(junk, TOPIC)


def test_folder_errors(tmp_path):
    with pytest.raises(InputError, match="no such image folder"):
        ImageFolderSource(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no images"):
        ImageFolderSource(tmp_path / "empty")
    d = tmp_path / "bad"
    d.mkdir()
    (d / "a.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match=r"image .*a\.jpg is not an image this reads"):
        list(ImageFolderSource(d))
    ok = tmp_path / "ok"
    ok.mkdir()
    cv2.imwrite(str(ok / "b.png"), np.zeros((4, 4, 3), np.uint8))
    csv = tmp_path / "poses.csv"
    csv.write_text("filename,x,y\nb.png,1,2\n")
    with pytest.raises(InputError, match="missing column"):
        ImageFolderSource(ok, csv)
    csv.write_text("filename,x,y,z,yaw\nc.png,1,2,0,0\n")
    with pytest.raises(InputError, match=r"no pose for image b\.png"):
        ImageFolderSource(ok, csv)
    csv.write_text("filename,x,y,z,yaw\nb.png,1,two,0,0\n")
    with pytest.raises(InputError, match="line 2: not a number"):
        read_poses_csv(csv)


def test_sim_source_follows_the_teach_route():
    from topo_nav.sim.floorplan import make_world

    world = make_world("room")
    src = SimSource(world, Equirectangular(64, 32), step=0.5)
    frames = list(src)
    assert len(frames) == len(src)
    assert frames[0].pose[:2] == pytest.approx(world.teach_route[0][:2])
    assert frames[-1].pose[:2] == pytest.approx(world.teach_route[-1][:2])
    assert frames[0].image_bgr.shape == (32, 64, 3)
    assert not np.array_equal(frames[0].image_bgr, frames[-1].image_bgr)  # pixel noise differs
    assert all(f.pose[2] == CAMERA_HEIGHT_M and f.odometry == f.pose for f in frames)
    assert src.planar and src.scene().dim == 2


def test_sim_source_along_explicit_poses_changes_height():
    from topo_nav.sim.floorplan import make_world

    poses = [(2.0, 2.5, 0.8 + 0.1 * i, 0.0) for i in range(5)]
    src = SimSource(make_world("room"), Equirectangular(64, 32), poses=poses, seed=4)
    frames = list(src)
    assert [f.pose for f in frames] == poses and [f.name for f in frames][:2] == [
        "room#0",
        "room#1",
    ]
    assert [f.stamp for f in frames] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert not src.planar and src.scene().dim == 3
    with pytest.raises(ValueError, match="poses must be finite"):
        SimSource(make_world("room"), Equirectangular(64, 32), poses=[(1.0, 2.0, 1.0)])


def test_a_decompression_bomb_in_an_image_folder_is_refused_before_decoding(tmp_path):
    import time

    folder = tmp_path / "bomb"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.zeros((20000, 20000), np.uint8))  # 400 Mpx, ~400 KB
    started = time.perf_counter()
    with pytest.raises(InputError, match=r"a\.png is 20000x20000 .* TOPO_NAV_MAX_PIXELS"):
        list(ImageFolderSource(folder))
    with pytest.raises(InputError, match=r"topic #3 is 20000x20000"):
        decode_image((folder / "a.png").read_bytes(), "topic #3")
    assert time.perf_counter() - started < 2.0  # decoding it took 27 s
