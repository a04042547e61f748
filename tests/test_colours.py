"""A pure red wall stays red on every path an image takes: BGR ``(0, 0, 255)`` everywhere.

The renderer returns OpenCV's BGR order; every consumer (the sim source, the simulated
robot, the map's thumbnails and keyframe JPEGs, the run log's ``CompressedImage``, the
rerun replay) must keep it, so a channel swap anywhere turns the wall blue here.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topo_nav.mapping.builder import MapBuilderConfig, build_map
from topo_nav.mapping.localise import LocaliserConfig
from topo_nav.mapping.store import data_dir, load_map, save_map
from topo_nav.runlog import RunLog, read_run_log
from topo_nav.runlog.rrd_file import save_rrd
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.render import render, texture_key
from topo_nav.sim.robot import SimRobot, default_config
from topo_nav.sim.source import SimSource
from topo_nav.sim.teach_repeat import follow_in_sim
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import VisionConfig

RED_BGR = (0, 0, 255)
BLUE_BGR = (255, 0, 0)
TOLERANCE = 40  # grey levels per channel: render noise plus JPEG (quality 75-95)
CAMERA = Equirectangular(256, 128)
POSE = (2.0, 1.0, 1.0, 0.0)  # facing the east wall


def _share(image: np.ndarray, bgr: tuple[int, int, int]) -> float:
    """Fraction of the pixels of ``image`` within ``TOLERANCE`` of the colour ``bgr``."""
    close = np.abs(image.astype(np.int32) - np.array(bgr)) <= TOLERANCE
    return float(np.all(close, axis=2).mean())


def _red_wall_room():
    """The ``room`` world with its east wall (x = 5.95) painted pure red.

    Texels are stored RGB, as the texture generator makes them; the renderer turns the
    scene into BGR once, when it builds it.
    """
    world = make_world("room")
    (east,) = [s for s in world.segments if s.a[0] == s.b[0] == 5.95]
    h, w = round(world.wall_height * 100), max(2, round(east.length * 100))
    world.cache[texture_key(east)] = np.full((h, w, 3), (255, 0, 0), np.uint8)
    return world


def _jpeg_rrd_blobs(rrd):
    """The JPEG payloads of ``/camera/image`` in a ``.rrd``, read with rerun's own reader."""
    # rerun's own .rrd reader (rerun.chunk) is newer than the rerun-sdk floor
    chunks = pytest.importorskip("rerun.chunk", reason="rerun.chunk needs a newer rerun-sdk")
    RrdReader = chunks.RrdReader

    blobs = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/camera/image":
            batch = chunk.to_record_batch()
            kinds = batch.column("EncodedImage:media_type").to_pylist()
            assert all(k == ["image/jpeg"] for k in kinds)
            blobs += [bytes(row[0]) for row in batch.column("EncodedImage:blob").to_pylist()]
    return blobs


def test_a_red_wall_stays_red_on_every_path(tmp_path):
    world = _red_wall_room()
    images: dict[str, list[np.ndarray]] = {}
    images["sim.render"] = [render(world, POSE, CAMERA)]

    poses = [(1.0 + 0.1 * i, 1.0, 1.0, 0.0) for i in range(21)]  # 2 m toward the red wall
    source = SimSource(world, CAMERA, poses=poses, seed=1)
    images["sim source"] = [f.image_bgr for f in source]
    robot = SimRobot(world, CAMERA, POSE, default_config(2), np.random.default_rng(2))
    images["SimRobot.observe"] = [robot.observe().image]

    config = MapBuilderConfig(
        vision=VisionConfig(planar=True),
        keyframes="distance",
        keyframe_spacing_m=0.9,
        thumbnail_width=128,
        localiser=LocaliserConfig(branching=4, depth=2),
    )
    m = build_map(source, CAMERA, config)
    save_map(m, tmp_path / "map", keyframes=True)
    back = load_map(tmp_path / "map")
    images["map thumbnail, loaded"] = [back.snapshot(n).thumbnail for n in back.nodes]
    images["map keyframes/*.jpg"] = [
        cv2.imread(str(data_dir(tmp_path / "map") / "keyframes" / f"{n}.jpg")) for n in back.nodes
    ]

    log = tmp_path / "follow.mcap"
    with RunLog(log, command="test", argv=[], config={}, seed=0) as observer:
        run = follow_in_sim(back, world, back.nodes[-1], start="0", seed=0, observer=observer)
    assert run.result.success, run.result.reason
    topic = "/camera/image/compressed"
    payloads = [bytes(msg.data) for _, _, msg in read_run_log(log, topics=[topic])]
    assert len(payloads) == run.result.cycles
    images["follow log CompressedImage"] = [
        cv2.imdecode(np.frombuffer(p, np.uint8), cv2.IMREAD_COLOR) for p in payloads
    ]

    rrd = tmp_path / "follow.rrd"
    save_rrd(log, rrd)
    blobs = _jpeg_rrd_blobs(rrd)
    assert len(blobs) == len(payloads)
    images["rrd replay EncodedImage"] = [
        cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR) for b in blobs
    ]

    for path, frames in images.items():
        assert frames, path
        for image in frames:
            assert image is not None and image.dtype == np.uint8 and image.shape[2] == 3, path
            # The wall fills about 3 % of a panorama 1 m from it and 1.5 % 4 m away.
            assert _share(image, RED_BGR) > 0.01, f"{path}: the red wall is not red"
            assert _share(image, BLUE_BGR) == pytest.approx(0.0, abs=1e-3), f"{path}: blue"
