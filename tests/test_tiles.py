"""Perspective tiles of panoramas and fisheyes (topo_nav.vision.tiles)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topo_nav.vision.camera import Equirectangular, fisheye150
from topo_nav.vision.features import FeatureConfig, match_features
from topo_nav.vision.tiles import FISHEYE_FAN, TileConfig, make_tiles, tile_size, tiled_features


def _texture(rng, h, w):
    """A BGR image with corners everywhere: blurred noise, thresholded into blobs."""
    g = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    g = (g > np.median(g)).astype(np.uint8) * 200 + 30
    g = cv2.GaussianBlur(g, (0, 0), 0.7)
    return np.repeat(g[:, :, None], 3, axis=2)


def test_config_rejects_gaps_and_bad_values():
    with pytest.raises(ValueError, match="gaps"):
        TileConfig(count=4, fov_deg=80.0)
    with pytest.raises(ValueError, match="count"):
        TileConfig(count=0)
    with pytest.raises(ValueError, match="fov_deg"):
        TileConfig(fov_deg=170.0)
    assert TileConfig().step_deg == 90.0
    assert FISHEYE_FAN.step_deg == 50.0


def test_a_tiles_size_is_known_without_its_remap_tables() -> None:
    """``tile_size`` is the side ``make_tiles`` gives; the settings of a panorama (at any
    ``--tile-scale``) are chosen without mapping a tile, which takes seconds for a large
    panorama's full-size tiles that a smaller scale then never uses."""
    from topo_nav.commands._args import with_tile_scale
    from topo_nav.vision.matching import vision_config_for

    cameras = [Equirectangular(w, w // 2) for w in (256, 512, 1030)]  # 1030: odd rounding
    for cam in [*cameras, fisheye150(640, 480)]:
        for config in (TileConfig(), FISHEYE_FAN, TileConfig(count=6, fov_deg=90.0, scale=0.37)):
            assert tile_size(cam, config) == make_tiles(cam, config)[0].size
    calls = make_tiles.cache_info()
    for width in (512, 1024, 5760):
        cam = Equirectangular(width, width // 2)
        vision = with_tile_scale(vision_config_for(cam), 0.36, cam)
        assert vision.tiles is not None and vision.tiles.scale == 0.36
    after = make_tiles.cache_info()
    assert (after.hits, after.misses) == (calls.hits, calls.misses)


def test_remap_tables_point_at_the_bearing_of_each_tile_pixel():
    cam = Equirectangular(512, 256)
    tiles = make_tiles(cam, TileConfig())
    assert len(tiles) == 4
    t = tiles[1]  # looks left (azimuth 90 deg)
    np.testing.assert_allclose(t.body_from_tile[:, 2], [0.0, 1.0, 0.0], atol=1e-12)
    # 120 deg at the panorama's horizon resolution: 2 f tan(50 deg) with f = 512 / 2 pi
    assert t.size == round(2 * 512 / (2 * np.pi) * np.tan(np.deg2rad(60)))
    rng = np.random.default_rng(0)
    px = rng.uniform(0, t.size, (50, 2))
    b = t.bearings(px)
    src = np.stack(
        [
            cv2.remap(t.map_x, np.float32(px[:, :1] - 0.5), np.float32(px[:, 1:] - 0.5), 1),
            cv2.remap(t.map_y, np.float32(px[:, :1] - 0.5), np.float32(px[:, 1:] - 0.5), 1),
        ],
        axis=1,
    ).reshape(-1, 2)
    back = cam.bearings_from_pixels(src + 0.5)
    assert np.degrees(np.arccos(np.clip(np.sum(back * b, axis=1), -1, 1))).max() < 0.5


def test_tiled_panorama_features_are_seam_free_and_follow_a_yaw():
    rng = np.random.default_rng(1)
    cam = Equirectangular(1024, 512)
    img = _texture(rng, 512, 1024)
    cfg = FeatureConfig(max_features=2000)
    feats, bearings = tiled_features(img, cam, cfg)
    assert 500 < len(feats) <= 2000
    # bearings agree with the reported source pixels
    again = cam.bearings_from_pixels(feats.keypoints_px)
    assert np.degrees(np.arccos(np.clip(np.sum(again * bearings, axis=1), -1, 1))).max() < 0.1
    # every sector contributes, and no keypoint is kept twice from two overlapping tiles
    az = np.degrees(np.arctan2(bearings[:, 1], bearings[:, 0]))
    counts = np.histogram(np.mod(az + 45.0, 360.0), bins=4, range=(0, 360))[0]
    assert counts.min() > 0.1 * len(feats)
    # within 5 deg of the sector borders: features (the overlap leaves no hole there,
    # as 100-degree tiles do) but not twice the density (each kept by one tile only)
    border = np.abs(np.mod(az, 90.0) - 45.0) < 5.0
    density_ratio = (border.sum() / 40.0) / (len(az) / 360.0)
    assert 0.2 < density_ratio < 1.5
    # a panorama shifted by 200 columns (a yaw of 70.3 deg, across tile borders and the
    # seam) yields the same features, rotated by that yaw
    shift = 200
    f2, b2 = tiled_features(np.roll(img, -shift, axis=1), cam, cfg)
    m = match_features(feats, f2, cfg)
    assert len(m) > 0.15 * len(feats)
    yaw = 2 * np.pi * shift / 1024  # content moves left, to higher azimuth: a right turn
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    err = np.degrees(
        np.arccos(np.clip(np.sum(b2[m[:, 1]] * (bearings[m[:, 0]] @ rot.T), 1), -1, 1))
    )
    assert np.median(err) < 0.5  # 0.35 deg per source pixel
    assert np.mean(err < 1.5) > 0.9


@pytest.mark.parametrize("detector", ["orb", "rootsift", "xfeat"])
def test_fisheye_features_keep_off_the_rim_of_its_image_circle(detector):
    """The edge of a fisheye's image circle is no scene: corners on it stay put as the
    camera moves. A plain disk in black with texture in its middle keeps only the middle's."""
    cam = fisheye150(640, 480)
    u, v = np.meshgrid(np.arange(640) + 0.5, np.arange(480) + 0.5)
    inside = cam.in_field(np.stack([u.ravel(), v.ravel()], axis=1)).reshape(480, 640)
    img = np.where(inside, 150, 0).astype(np.uint8)
    img[180:300, 260:380] = _texture(np.random.default_rng(3), 120, 120)[..., 0] // 2 + 60
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    config = FeatureConfig(detector=detector, max_features=2000)
    feats, bearings = tiled_features(img, cam, config, FISHEYE_FAN)
    off_axis = np.degrees(np.arccos(np.clip(bearings[:, 0], -1, 1)))
    assert len(feats) > 20  # the middle's
    assert off_axis.max() < 40.0  # none from the rim, 75 deg off the axis


def test_fisheye_fan_keeps_features_inside_the_image_circle():
    rng = np.random.default_rng(2)
    cam = fisheye150(320, 240)
    img = _texture(rng, 240, 320)
    feats, bearings = tiled_features(img, cam, FeatureConfig(max_features=600), FISHEYE_FAN)
    assert len(feats) > 100
    assert cam.in_field(feats.keypoints_px).all()
    off_axis = np.degrees(np.arccos(np.clip(bearings[:, 0], -1, 1)))
    assert off_axis.max() <= 75.0 + 1e-6
    # The camera's own check (``camera.check_image``), worded as everywhere else.
    with pytest.raises(ValueError, match=r"^a 320 x 100 image does not fit the camera's 320 x 240"):
        tiled_features(img[:100], cam)


@pytest.mark.parametrize("detector", ["orb", "xfeat"])
def test_tiles_detected_side_by_side_give_the_features_of_one_thread(detector):
    """``FeatureConfig.threads`` detects a view's tiles on threads of their own, each on
    one core: the same keypoints, descriptors and bearings, in the same order."""
    rng = np.random.default_rng(3)
    cam = Equirectangular(512, 256)
    img = _texture(rng, 256, 512)
    tiles = TileConfig(count=6, fov_deg=90.0)
    one = tiled_features(img, cam, FeatureConfig(detector=detector, max_features=600), tiles)
    for threads in (2, 3, 8):
        cfg = FeatureConfig(detector=detector, max_features=600, threads=threads)
        many = tiled_features(img, cam, cfg, tiles)
        assert len(one[0]) > 100
        np.testing.assert_array_equal(many[0].keypoints_px, one[0].keypoints_px)
        np.testing.assert_array_equal(many[0].descriptors, one[0].descriptors)
        np.testing.assert_array_equal(many[1], one[1])


def test_a_forked_child_detects_tiles_on_threads_of_its_own():
    """The tile threads do not survive a fork; the child's view makes its own."""
    import multiprocessing

    rng = np.random.default_rng(4)
    cam = Equirectangular(512, 256)
    img = _texture(rng, 256, 512)
    cfg = FeatureConfig(max_features=400, threads=2)
    here = len(tiled_features(img, cam, cfg)[0])  # the parent's pool now exists
    with multiprocessing.get_context("fork").Pool(1) as pool:
        there = pool.apply_async(_tiled_count, (img, cam, cfg)).get(timeout=60)
    assert there == here > 50


def _tiled_count(img, cam, cfg):
    return len(tiled_features(img, cam, cfg)[0])


def test_a_split_inside_the_pool_runs_in_its_thread_and_does_not_wait_for_ever():
    """Runs that split their own work again (on a pool whose threads they hold) finish."""
    from topo_nav.vision.parallel import split_map

    def outer(run):
        return [sum(split_map(lambda r: [x * x for x in r], range(k), 2)) for k in run]

    assert split_map(outer, [3, 4, 5, 6], 2) == [5, 14, 30, 55]
