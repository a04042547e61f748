"""The vision pipeline on images of a small textured box room rendered here by ray casting."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topo_nav.core.epipolar import angular_residuals, essential_from_pose
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.core.snapshot import Snapshot
from topo_nav.vision.camera import Equirectangular, bearing_grid, fisheye150
from topo_nav.vision.direction import DirectionConfig, NoDirection, estimate_home_direction
from topo_nav.vision.features import FeatureConfig
from topo_nav.vision.matching import (
    VerifyConfig,
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
)

ROOM = np.array([[-3.0, -2.5, 0.0], [3.0, 2.5, 2.5]])  # box corners, metres
PX_PER_M = 60


def texture(seed: int, width: int, height: int) -> np.ndarray:
    """Grey texture of random filled rectangles and discs."""
    rng = np.random.default_rng(seed)
    img = np.full((height, width), 128, np.uint8)
    for _ in range(width * height // 600):
        shade = int(rng.integers(0, 256))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            dx, dy = (int(v) for v in rng.integers(6, 40, 2))
            cv2.rectangle(img, (x, y), (x + dx, y + dy), shade, -1)
        else:
            cv2.circle(img, (x, y), int(rng.integers(4, 20)), shade, -1)
    return img


# Each face of the box: (axis fixed, side 0/1, the two in-face axes), one texture each.
FACES = [(a, s, [i for i in range(3) if i != a]) for a in range(3) for s in range(2)]
SIZE = ROOM[1] - ROOM[0]
TEXTURES = [
    texture(10 + k, int(SIZE[uv[0]] * PX_PER_M), int(SIZE[uv[1]] * PX_PER_M))
    for k, (_, _, uv) in enumerate(FACES)
]


def render(camera, position: np.ndarray, yaw: float, pitch: float = 0.0) -> np.ndarray:
    """What ``camera`` sees from inside the box at ``position`` and heading ``yaw``."""
    rays = bearing_grid(camera).reshape(-1, 3) @ camera.body_from_camera.T
    world = rays @ rotation_from_rpy(0.0, pitch, yaw).T
    with np.errstate(divide="ignore", invalid="ignore"):
        far = np.where(world > 0, ROOM[1], ROOM[0])
        dist = (far - position) / world
    dist[~np.isfinite(dist)] = np.inf
    axis = np.argmin(dist, axis=1)
    hit = position + world * dist[np.arange(len(world)), axis][:, None]
    side = (world[np.arange(len(world)), axis] > 0).astype(int)
    out = np.zeros(len(world), np.uint8)
    for k, (a, s, (u, v)) in enumerate(FACES):
        sel = (axis == a) & (side == s)
        tex = TEXTURES[k]
        col = np.clip(((hit[sel, u] - ROOM[0, u]) * PX_PER_M).astype(int), 0, tex.shape[1] - 1)
        row = np.clip(((hit[sel, v] - ROOM[0, v]) * PX_PER_M).astype(int), 0, tex.shape[0] - 1)
        out[sel] = tex[row, col]
    return out.reshape(camera.height, camera.width)


CAMERA = Equirectangular(512, 256)
HOME = np.array([0.8, 0.5, 1.2])
CURRENT = np.array([-0.7, -0.6, 1.2])
HOME_YAW, CURRENT_YAW = 0.3, 2.0


def true_direction(current=CURRENT, home=HOME, yaw=CURRENT_YAW) -> np.ndarray:
    d = rotation_from_rpy(0.0, 0.0, yaw).T @ (home - current)
    return d / np.linalg.norm(d)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


@pytest.fixture(scope="module")
def views():
    config = VisionConfig(planar=True)
    home = snapshot_from_image(render(CAMERA, HOME, HOME_YAW), CAMERA, config, None)
    current = snapshot_from_image(render(CAMERA, CURRENT, CURRENT_YAW), CAMERA, config, None)
    return current, home


def test_bearings_are_unit_body_vectors_of_the_keypoints(views) -> None:
    view, _ = views
    assert view.thumbnail is None and view.pose is None
    assert view.bearings.shape == (len(view), 3) and len(view) > 300
    assert np.allclose(np.linalg.norm(view.bearings, axis=1), 1.0)
    px, _ = CAMERA.pixels_from_bearings(view.bearings)
    assert np.allclose(px, view.keypoints_px, atol=1e-6)
    # The panorama wraps: keypoints are found on the seam (directly behind the robot).
    assert np.any(np.minimum(view.keypoints_px[:, 0], 512 - view.keypoints_px[:, 0]) < 16)


@pytest.mark.parametrize("planar", [True, False])
def test_match_keeps_matches_that_fit_the_true_geometry(views, planar: bool) -> None:
    current, home = views
    config = VisionConfig(planar=planar)
    vm = match_snapshots(current, home, np.random.default_rng(0), config)
    assert vm.matches >= vm.inliers >= 25 and vm.planar == planar
    assert vm.current_bearings.shape == (vm.inliers, 3) == vm.home_bearings.shape
    assert np.array_equal(vm.current_px, current.keypoints_px[vm.current_idx])
    assert np.array_equal(vm.home_bearings, home.bearings[vm.home_idx])
    assert vm.matched_current_bearings.shape == (vm.matches, 3)
    # Judge the kept matches by the true motion (R = current_from_home, t = home centre).
    r_cur = rotation_from_rpy(0.0, 0.0, CURRENT_YAW)
    R = r_cur.T @ rotation_from_rpy(0.0, 0.0, HOME_YAW)
    E = essential_from_pose(R, r_cur.T @ (HOME - CURRENT))
    residual = np.degrees(
        angular_residuals(E / np.linalg.norm(E) * np.sqrt(2), vm.current_bearings, vm.home_bearings)
    )
    assert np.mean(residual < 1.5) > 0.95


def test_verify_settings_cut_the_work(views) -> None:
    current, home = views
    config = VisionConfig(planar=True)
    full = match_snapshots(current, home, np.random.default_rng(0), config)
    quick = VerifyConfig(strongest=150, max_iterations=64, cheirality=False)
    vm = match_snapshots(current, home, np.random.default_rng(0), config, quick)
    assert 0 < vm.matches < full.matches
    assert vm.pairs.max() < 150  # only the strongest 150 features of each view
    assert vm.inliers >= 0.8 * vm.matches
    skipped = match_snapshots(
        current, home, np.random.default_rng(0), config, VerifyConfig(min_matches=10_000)
    )
    assert skipped.matches == full.matches and skipped.inliers == 0
    with pytest.raises(ValueError, match="strongest must be a non-negative integer"):
        VerifyConfig(strongest=-1)


@pytest.mark.parametrize("planar", [True, False])
def test_epipolar_direction_points_home(views, planar: bool) -> None:
    current, home = views
    vm = match_snapshots(current, home, np.random.default_rng(1), VisionConfig(planar=planar))
    d = estimate_home_direction(vm, "epipolar", np.random.default_rng(1))
    assert not d.at_home and np.isclose(np.linalg.norm(d.vector), 1.0)
    assert angle_deg(d.vector, true_direction()) < 5.0


def test_bisector_direction_is_a_descent_direction(views) -> None:
    # Descent needs < 90 degrees; the law's vector on 1.5 m of baseline is within 60.
    current, home = views
    vm = match_snapshots(current, home, np.random.default_rng(2), VisionConfig(planar=True))
    rng = np.random.default_rng(2)
    d = estimate_home_direction(vm, "bisector", rng).vector
    assert np.isclose(np.linalg.norm(d), 1.0)
    assert angle_deg(d, true_direction()) < 60.0
    d_all = estimate_home_direction(vm, "bisector-all", rng, DirectionConfig(weighting="cosine"))
    assert angle_deg(d_all.vector, true_direction()) < 60.0


def test_snapshots_keep_thumbnail_and_pose(views) -> None:
    image = render(CAMERA, HOME, HOME_YAW)
    snap = snapshot_from_image(image, CAMERA, VisionConfig(), pose=(0.8, 0.5, 1.2, 0.3))
    assert isinstance(snap, Snapshot)
    assert snap.thumbnail is not None and snap.thumbnail.shape == (64, 128, 3)
    assert snap.pose == (0.8, 0.5, 1.2, 0.3)
    _, home = views
    assert np.array_equal(snap.keypoints_px, home.keypoints_px)
    assert np.array_equal(snap.bearings, home.bearings)
    current = snapshot_from_image(render(CAMERA, CURRENT, CURRENT_YAW), CAMERA, thumbnail_width=32)
    assert current.thumbnail.shape == (16, 32, 3)
    vm = match_snapshots(current, snap, np.random.default_rng(0), VisionConfig(planar=True))
    assert vm.inliers >= 25


def test_fisheye_keypoints_stay_in_the_image_circle() -> None:
    camera = fisheye150(256, 256)
    image = render(camera, CURRENT, CURRENT_YAW)
    view = snapshot_from_image(image, camera, VisionConfig(), None)
    assert len(view) > 50
    assert np.all(camera.in_field(view.keypoints_px))
    # Body frame: the forward-looking lens sees +x, at most 75 degrees off axis.
    assert np.min(view.bearings[:, 0]) > np.cos(np.radians(75.5))


def test_unrelated_views_do_not_match() -> None:
    far_wall = render(CAMERA, np.array([0.0, 0.0, 1.2]), 0.0)
    other = np.random.default_rng(3).integers(0, 256, (256, 512), dtype=np.uint8)
    other = cv2.GaussianBlur(other, (5, 5), 1.5)
    config = VisionConfig()
    a = snapshot_from_image(far_wall, CAMERA, config, None)
    b = snapshot_from_image(other, CAMERA, config, None)
    vm = match_snapshots(a, b, np.random.default_rng(0), config)
    assert vm.inliers < config.min_inliers


def test_bad_input_messages(views) -> None:
    with pytest.raises(
        ValueError, match=r"^a 10 x 10 image does not fit the camera's 512 x 256 pixels$"
    ):
        snapshot_from_image(np.zeros((10, 10), np.uint8), CAMERA)
    with pytest.raises(ValueError, match="pairs must be 'ring' or 'all'"):
        VisionConfig(pairs="some")
    with pytest.raises(ValueError, match="threshold_deg must be a positive number"):
        VisionConfig(threshold_deg=-1.0)
    with pytest.raises(ValueError, match="min_inliers must be a positive integer"):
        VisionConfig(min_inliers=0)
    with pytest.raises(ValueError, match="features must be a FeatureConfig"):
        VisionConfig(features="orb")  # type: ignore[arg-type]
    current, home = views
    vm = match_snapshots(
        current, home, np.random.default_rng(0), VisionConfig(features=FeatureConfig(ratio=0.01))
    )
    assert vm.inliers == 0 and vm.inlier_ratio == 0.0
    rng = np.random.default_rng(0)
    with pytest.raises(NoDirection, match="bisector homing needs at least 4 inliers, got 0"):
        estimate_home_direction(vm, "bisector", rng)
    with pytest.raises(NoDirection, match="epipolar homing needs at least 8 inliers, got 0"):
        estimate_home_direction(vm, "epipolar", rng)  # general motion: 8


def test_defaults_per_camera_and_tiled_snapshots(views) -> None:
    from topo_nav.vision.camera import Pinhole
    from topo_nav.vision.matching import vision_config_for
    from topo_nav.vision.tiles import FISHEYE_FAN, TileConfig, tile_size

    pinhole = vision_config_for(Pinhole(640, 480, [[550, 0, 320], [0, 550, 240], [0, 0, 1]]))
    assert pinhole.features.detector == "rootsift" and pinhole.features.max_features == 1997
    assert pinhole.tiles is None and pinhole.planar
    pano = vision_config_for(Equirectangular(1024, 512), planar=False)
    assert pano.tiles == TileConfig(count=6, fov_deg=90.0) and pano.features.detector == "xfeat"
    assert pano.features.ratio == 1.0
    # keypoints in proportion to a tile's pixels: 5000 per megapixel of the network's
    # input (320 px at 1024 x 512, 640 at 2048 x 1024), at most 2048 a tile
    for width, per_tile in ((1024, 512), (1536, 1152), (2048, 2048), (4096, 2048)):
        cfg = vision_config_for(Equirectangular(width, width // 2))
        assert cfg.features.max_features == 6 * per_tile, width
    assert not pano.planar
    small = vision_config_for(CAMERA)  # 512 x 256: 163-px tiles, under XFEAT_MIN_TILE_PX
    assert small.tiles == TileConfig(fov_deg=100.0) and small.features.detector == "rootsift"
    assert small.features.detect_scale == 0.6 and small.features.ratio == 0.8
    assert pinhole.features.detect_scale == 0.75
    # larger photographs keep the density to 8192 features, and over 3200 px are
    # described as one of 3200 px (COLMAP's SIFT defaults)
    for (w, h), count, scale in (
        ((1280, 960), 7987, 0.75),
        ((1920, 1080), 8192, 0.75),
        ((3200, 2400), 8192, 0.75),
        ((6000, 4000), 8192, 0.4),
        ((40000, 1000), 8192, 0.1),  # no finer than FeatureConfig allows
    ):
        k = w / 640
        cam = Pinhole(w, h, [[550 * k, 0, w / 2], [0, 550 * k, h / 2], [0, 0, 1]])
        f = vision_config_for(cam).features
        assert (f.max_features, f.detect_scale) == (count, pytest.approx(scale)), (w, h)
    fish = vision_config_for(fisheye150(640, 480))
    assert fish.features.detector == "rootsift" and fish.tiles == FISHEYE_FAN
    # the image's own resolution: 652-px tiles for a 2048 x 1024 panorama
    big = vision_config_for(Equirectangular(2048, 1024))
    assert big.tiles == TileConfig(count=6, fov_deg=90.0, scale=1.0)
    assert tile_size(Equirectangular(2048, 1024), big.tiles) == 652
    # Tiled RootSIFT views of the two rendered panoramas still point home.
    cfg = VisionConfig(
        features=FeatureConfig(detector="rootsift", max_features=1200),
        planar=True,
        tiles=TileConfig(),
    )
    imgs = [render(CAMERA, p, y) for p, y in ((CURRENT, CURRENT_YAW), (HOME, HOME_YAW))]
    current, home = (snapshot_from_image(im, CAMERA, cfg, None) for im in imgs)
    assert current.descriptors.dtype == np.float32 and len(current) > 300
    assert np.allclose(np.linalg.norm(current.bearings, axis=1), 1.0)
    m = match_snapshots(current, home, np.random.default_rng(0), cfg)
    assert m.inliers > 50
    d = estimate_home_direction(m, "planar-2pt", np.random.default_rng(0))
    assert angle_deg(d.vector, true_direction()) < 3.0


def test_a_map_keeps_its_own_feature_settings(tmp_path) -> None:
    """A map's ``map.json`` holds ``dataclasses.asdict(VisionConfig)``: a new one (tiles,
    RootSIFT, detect_scale) reads back equal, an old map's settings (ORB, without the
    fields added since) read back as the ORB settings it was built with."""
    import dataclasses
    import json

    from topo_nav.mapping._load import plain_json, vision_from_json
    from topo_nav.vision.matching import vision_config_for

    path = tmp_path / "map.json"
    new = vision_config_for(Equirectangular(1024, 512))
    written = json.loads(json.dumps(plain_json(dataclasses.asdict(new))))
    assert written["tiles"]["fov_deg"] == 90.0 and written["features"]["detector"] == "xfeat"
    assert written["features"]["ratio"] == 1.0  # stored as the number it resolved to
    assert vision_from_json(written, path) == new
    old = {
        "features": {"detector": "orb", "max_features": 1000, "ratio": 0.8, "mutual": True},
        "threshold_deg": 1.0,
        "planar": True,
        "min_inliers": 12,
    }
    got = vision_from_json(old, path)
    assert got == VisionConfig(planar=True) and got.tiles is None
    assert got.features.detector == "orb" and got.features.detect_scale == 1.0
