"""MapBuilder: keyframes from the images alone, edges, loop closures, both loaders agree."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from topo_nav.io.sources import Frame, ImageFolderSource, McapSource
from topo_nav.mapping.builder import MapBuilder, MapBuilderConfig, build_map
from topo_nav.mapping.localise import LocaliserConfig
from topo_nav.records import EventRecord, KeyframeRecord, MapRecord
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.features import FeatureConfig
from topo_nav.vision.matching import VisionConfig

DATASET = Path(__file__).resolve().parent.parent / "datasets" / "apartment_seq"
CAMERA = Equirectangular(512, 256)
CONFIG = MapBuilderConfig(
    vision=VisionConfig(planar=True, features=FeatureConfig(max_features=500)),
    keyframe_min_inliers=70,
    loop_min_separation=4,
    thumbnail_width=32,
    localiser=LocaliserConfig(branching=8, depth=3),
)


@pytest.fixture(scope="module")
def folder_frames():
    return list(ImageFolderSource(DATASET / "images", DATASET / "poses.csv"))


@pytest.fixture(scope="module")
def folder_build(folder_frames):
    records = []
    m = build_map(folder_frames, CAMERA, CONFIG, records.append)
    return m, records


def test_map_from_the_bag_equals_map_from_the_folder(folder_build):
    a, _ = folder_build
    b = build_map(
        McapSource(
            DATASET / "apartment_seq.mcap", "/camera/image/compressed", "/ground_truth/pose"
        ),
        CAMERA,
        CONFIG,
    )
    assert a.nodes == b.nodes and len(a) >= 4
    assert sorted(a.graph.edges(data=True)) == sorted(b.graph.edges(data=True))
    for n in a.nodes:
        sa, sb = a.snapshot(n), b.snapshot(n)
        assert np.array_equal(sa.keypoints_px, sb.keypoints_px)
        assert np.array_equal(sa.bearings, sb.bearings)
        assert np.array_equal(sa.descriptors, sb.descriptors)
        assert np.array_equal(sa.thumbnail, sb.thumbnail)
        assert np.allclose(sa.pose, sb.pose, atol=1e-9)
    for key in ("vocab_centres_2", "inv_weight", "node_ids"):
        assert np.array_equal(a.index_arrays[key], b.index_arrays[key])


def test_keyframes_records_and_sequential_edges(folder_build, folder_frames):
    m, records = folder_build
    decisions = [r for r in records if isinstance(r, KeyframeRecord)]
    assert [r.frame for r in decisions] == list(range(40))
    kept = [r for r in decisions if r.is_keyframe]
    assert [r.node for r in kept] == m.nodes
    assert all(r.reason.startswith("view changed") for r in kept[1:])
    assert all(r.inliers >= CONFIG.keyframe_min_inliers for r in decisions if not r.is_keyframe)
    # Each sequential edge carries the odometry length driven between its two keyframes.
    frame_of = {r.node: r.frame for r in kept}
    for a, b, d in m.graph.edges(data=True):
        if d["kind"] != "sequential":
            continue
        i, j = sorted((frame_of[a], frame_of[b]))
        driven = sum(
            math.dist(folder_frames[k].pose[:3], folder_frames[k + 1].pose[:3]) for k in range(i, j)
        )
        assert d["length"] == pytest.approx(driven, abs=1e-6)
        assert d["matches"] >= d["inliers"] >= CONFIG.vision.min_inliers
    assert sum(1 for r in records if isinstance(r, MapRecord)) == 1
    assert m.meta["frames"] == 40


def test_keyframes_come_from_the_images_not_the_distance(folder_frames):
    # The same view over and over, while odometry claims 10 m of travel: one node.
    f = folder_frames[0]
    frames = [Frame(i, 0.1 * i, f.image, (float(i), 0.0, 1.0, 0.0), None, "same") for i in range(6)]
    records = []
    m = build_map(frames, CAMERA, CONFIG, records.append)
    assert len(m) == 1
    assert [r.reason for r in records if isinstance(r, KeyframeRecord)][1:] == [
        "view unchanged"
    ] * 5
    # A stricter angle-error limit on the same moving sequence makes more nodes.
    loose = build_map(folder_frames[:16], CAMERA, CONFIG)
    tight = build_map(folder_frames[:16], CAMERA, replace(CONFIG, keyframe_max_rms_deg=3.0))
    assert len(tight) > len(loose)


def test_blank_frames_are_skipped(folder_frames):
    blank = np.full((256, 512, 3), 128, np.uint8)
    builder = MapBuilder(CAMERA, CONFIG)
    record = builder.add(Frame(0, 0.0, blank))
    assert not record.is_keyframe and record.reason.startswith("skipped")
    with pytest.raises(ValueError, match="no keyframe"):
        builder.finish()


def test_returning_to_a_mapped_place_closes_the_loop(folder_frames):
    out = folder_frames[::2]
    back = out[::-1][1:]
    frames = [
        Frame(i, 0.2 * i, f.image, f.odometry, f.pose, f.name) for i, f in enumerate(out + back)
    ]
    records = []
    m = build_map(frames, CAMERA, CONFIG, records.append)
    closures = m.loop_closures()
    assert closures, "the return leg must close loops"
    for a, b in closures:
        assert math.dist(m.pose(a)[:2], m.pose(b)[:2]) < 2.0  # same room, in view
        assert m.graph.edges[a, b]["inliers"] >= CONFIG.loop_min_inliers
        assert m.graph.edges[a, b]["length"] is None
    events = [r for r in records if isinstance(r, EventRecord) and r.kind == "loop_closure"]
    assert len(events) == len(closures)
    final = [r for r in records if isinstance(r, MapRecord)][-1]
    assert set(final.loop_closures) == set(closures)
