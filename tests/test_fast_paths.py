"""The follow cycle's fast paths give what the plain definitions give, exactly."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

from topo_nav.core import epipolar, planar
from topo_nav.core.refinement import _forms, _moved, _sampson, _tangent, rotation_from_vector
from topo_nav.vision import features as feats
from topo_nav.vision import xfeat
from topo_nav.vision.camera import Camera, Equirectangular, fisheye150
from topo_nav.vision.features import FeatureConfig, Features, match_features
from topo_nav.vision.matching import PANORAMA_TILES
from topo_nav.vision.parallel import blas_threads
from topo_nav.vision.tiles import FISHEYE_FAN, make_tiles, resample_tile


def _old_nearest(a: np.ndarray, b: np.ndarray, mutual: bool, threads: int = 1):
    """Nearest rows by the largest dot product over the whole matrix (made in the same
    blocks of rows, which is how BLAS rounds them), ties to the lowest index, and which
    are mutual: what the old matcher's running column minima of minus the products gave.
    ``threads`` is taken as the matcher takes it, and changes nothing."""
    rows = max(1, feats._BLOCK_CELLS // len(b))
    d = np.concatenate([a[s : s + rows] @ b.T for s in range(0, len(a), rows)])
    best = np.argmax(d, axis=1)
    keep = np.argmax(d, axis=0)[best] == np.arange(len(a)) if mutual else np.ones(len(a), bool)
    return best, keep


def _mutual_by_definition(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with blas_threads(1):  # as match_features: BLAS rounds by its threads
        best, keep = _old_nearest(a, b, True)
    i = np.flatnonzero(keep)
    return np.stack([i, best[i]], axis=1)


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-6)).astype(np.float32)


@pytest.mark.parametrize(("cells", "threads"), [(64, 1), (4096, 1), (1 << 18, 1), (64, 3)])
def test_unit_mutual_matching_is_the_definition_with_ties(
    cells: int, threads: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Duplicated and rounded descriptors make exact ties within and across blocks (and
    across the threads' runs of blocks)."""
    monkeypatch.setattr(feats, "_BLOCK_CELLS", cells)
    rng = np.random.default_rng(7)
    cfg = FeatureConfig(detector="xfeat", threads=threads)
    found = 0
    for trial in range(24):
        n, m = (int(v) for v in rng.integers(1, 400, 2))
        a, b = rng.standard_normal((n, 64)), rng.standard_normal((m, 64))
        if trial % 2:
            a, b = np.round(a), np.round(b)
        a[rng.integers(0, n, n // 3)] = a[rng.integers(0, n, n // 3)]
        b[rng.integers(0, m, m // 3)] = b[rng.integers(0, m, m // 3)]
        if trial % 3 == 0:
            a[: n // 2] = b[rng.integers(0, m, n // 2)]
        a, b = _unit(a), _unit(b)
        got = match_features(
            Features(np.zeros((n, 2)), a, "xfeat"), Features(np.zeros((m, 2)), b, "xfeat"), cfg
        )
        assert np.array_equal(got, _mutual_by_definition(a, b))
        found += len(got)
    assert found > 1000


def test_unit_matching_without_the_mutual_check_keeps_every_row() -> None:
    rng = np.random.default_rng(3)
    a, b = _unit(rng.standard_normal((50, 64))), _unit(rng.standard_normal((70, 64)))
    cfg = FeatureConfig(detector="xfeat", mutual=False)
    got = match_features(
        Features(np.zeros((50, 2)), a, "xfeat"), Features(np.zeros((70, 2)), b, "xfeat"), cfg
    )
    assert np.array_equal(got[:, 0], np.arange(50))
    assert np.array_equal(got[:, 1], np.argmax(a @ b.T, axis=1))


def _residuals_by_definition(theta, phi, current, home):
    """``c^T E h`` over the mean of ``|E h|`` and ``|E^T c|`` with the full matrices."""
    E = planar.planar_essential(theta, phi)
    Eh, Etc = home @ np.swapaxes(E, -1, -2), current @ E
    s = np.sum(Eh * current, axis=-1)
    n1 = np.maximum(np.linalg.norm(Eh, axis=-1), 1e-12)
    n2 = np.maximum(np.linalg.norm(Etc, axis=-1), 1e-12)
    return 0.5 * s * (1.0 / n1 + 1.0 / n2)


def _bearings(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("k", [0, 1, 2, 5, 128])
def test_planar_residuals_from_the_four_entries_are_the_full_products(k: int) -> None:
    rng = np.random.default_rng(k)
    theta, phi = rng.uniform(-4.0, 4.0, k), rng.uniform(-4.0, 4.0, k)
    c, h = _bearings(rng, 301), _bearings(rng, 301)
    got = planar.signed_residuals(theta, phi, c, h)
    assert got.shape == (k, 301)
    assert np.abs(got - _residuals_by_definition(theta, phi, c, h)).max(initial=0.0) < 1e-15


def test_a_poses_residuals_are_the_same_whatever_poses_come_with_it() -> None:
    """In blocks of ``_POSES`` or one at a time (a lone pose pads BLAS's product), exactly."""
    rng = np.random.default_rng(2)
    c, h = _bearings(rng, 301), _bearings(rng, 301)
    theta, phi = rng.uniform(-4.0, 4.0, 70), rng.uniform(-4.0, 4.0, 70)
    together = planar.signed_residuals(theta, phi, c, h)
    alone = [planar.signed_residuals(theta[i : i + 1], phi[i : i + 1], c, h) for i in range(70)]
    assert np.array_equal(together, np.concatenate(alone))
    assert np.array_equal(together[3:40], planar.signed_residuals(theta[3:40], phi[3:40], c, h))


def _one_product_residuals(theta, phi, current, home):
    """The residuals as made before the blocks: one product over every pose at once."""
    tx, ty = np.cos(phi), np.sin(phi)
    cs, sn = np.cos(theta), np.sin(theta)
    e20, e21, e12 = tx * sn - ty * cs, tx * cs + ty * sn, -tx
    k = len(theta)
    pad = np.zeros((2, max(0, 2 - k)))
    h2, c2 = home[:, 2], current[:, 2]
    eh0, eh1 = np.multiply.outer(ty, h2), np.multiply.outer(e12, h2)
    eh2 = (home[:, :2] @ np.hstack([np.stack([e20, e21]), pad])).T[:k]
    s = eh0 * current[:, 0] + eh1 * current[:, 1] + eh2 * c2
    n1 = np.maximum(np.sqrt((eh0 * eh0 + eh1 * eh1) + eh2 * eh2), 1e-12)
    etc0, etc1 = np.multiply.outer(e20, c2), np.multiply.outer(e21, c2)
    etc2 = (current[:, :2] @ np.hstack([np.stack([ty, e12]), pad])).T[:k]
    n2 = np.maximum(np.sqrt((etc0 * etc0 + etc1 * etc1) + etc2 * etc2), 1e-12)
    return (0.5 * s) * (1.0 / n1 + 1.0 / n2)


@pytest.mark.parametrize("k", [1, 2, 16, 17, 64, 128])
def test_planar_residuals_in_blocks_are_those_of_one_product(k: int) -> None:
    rng = np.random.default_rng(k + 40)
    c, h = _bearings(rng, 543), _bearings(rng, 543)
    theta, phi = rng.uniform(-4.0, 4.0, k), rng.uniform(-4.0, 4.0, k)
    got = planar.signed_residuals(theta, phi, c, h)
    assert np.array_equal(got, _one_product_residuals(theta, phi, c, h))


def test_gauss_newton_hands_on_the_residuals_of_the_pose_it_returns(monkeypatch) -> None:
    """Exactly those of the pose, for local optimisation and the final polish, and the
    estimate is the one made with every residual computed afresh."""
    rng = np.random.default_rng(12)
    R, t = planar.planar_pose(-0.3, 2.2)
    points = rng.uniform(-6.0, 6.0, (300, 3))
    home = points / np.linalg.norm(points, axis=1, keepdims=True)
    cur = points @ R.T + t
    cur /= np.linalg.norm(cur, axis=1, keepdims=True)
    cur[:90] = _bearings(rng, 90)
    thr = float(np.sin(np.deg2rad(1.0)))
    for start in ((-0.25, 2.1), (-0.35, 2.3), (0.5, -1.0)):
        theta, phi, r = planar.local_optimisation(*start, cur, home, thr)
        fresh = planar.signed_residuals(np.array([theta]), np.array([phi]), cur, home)[0]
        assert np.array_equal(r, fresh)
        theta, phi, _, r = planar._gauss_newton(theta, phi, cur, home, thr, 18, r)
        fresh = planar.signed_residuals(np.array([theta]), np.array([phi]), cur, home)[0]
        assert np.array_equal(r, fresh)
    carried = planar.estimate_planar(cur, home, np.random.default_rng(3))
    real = planar._gauss_newton
    monkeypatch.setattr(planar, "_gauss_newton", lambda *a: real(*a[:6]))  # r always None
    afresh = planar.estimate_planar(cur, home, np.random.default_rng(3))
    assert carried is not None and afresh is not None and carried.inlier_count > 180
    assert (carried.theta, carried.phi) == (afresh.theta, afresh.phi)
    assert np.array_equal(carried.inliers, afresh.inliers)
    assert carried.direction_std_deg == afresh.direction_std_deg


def _distinct_by_definition(theta, phi, order):
    """Each hypothesis in ``order`` against every one kept before it, as the old loop did."""
    kept: list[int] = []
    for i in order:
        d_theta = np.abs(np.angle(np.exp(1j * (theta[kept] - theta[i]))))
        d_phi = np.abs(np.angle(np.exp(2j * (phi[kept] - phi[i])))) / 2.0
        if not np.any((d_theta < planar._SAME_POSE_RAD) & (d_phi < planar._SAME_POSE_RAD)):
            kept.append(int(i))
            if len(kept) == planar._CHEIRAL_TOP:
                break
    return np.asarray(kept, dtype=np.intp)


def test_distinct_hypotheses_are_those_of_the_plain_loop() -> None:
    """Clusters of near copies (many samples of one inlier set), headings either sign."""
    rng = np.random.default_rng(9)
    kept = 0
    for _ in range(300):
        n = int(rng.integers(0, 130))
        centres = rng.uniform(-4.0, 4.0, (int(rng.integers(1, 12)), 2))
        spread = rng.choice([0.005, 0.02, 0.05])
        pose = centres[rng.integers(0, len(centres), n)] + rng.normal(0.0, spread, (n, 2))
        theta, phi = pose[:, 0], pose[:, 1] + np.pi * rng.integers(0, 2, n)
        order = rng.permutation(n)[: int(rng.integers(0, n + 1))]
        got = planar._distinct(theta, phi, order)
        assert np.array_equal(got, _distinct_by_definition(theta, phi, order))
        kept += len(got)
    assert kept > 600


def test_planar_estimate_is_that_of_the_full_products(monkeypatch: pytest.MonkeyPatch) -> None:
    """A seeded LO-MSAC run with 30% outliers: the same inliers and pose either way."""
    rng = np.random.default_rng(11)
    R, t = planar.planar_pose(0.4, -1.1)
    points = rng.uniform(-6.0, 6.0, (400, 3))
    home = points / np.linalg.norm(points, axis=1, keepdims=True)
    cur = points @ R.T + t
    cur /= np.linalg.norm(cur, axis=1, keepdims=True)
    cur[:120] = _bearings(rng, 120)
    fast = planar.estimate_planar(cur, home, np.random.default_rng(5))
    monkeypatch.setattr(planar, "signed_residuals", _residuals_by_definition)
    plain = planar.estimate_planar(cur, home, np.random.default_rng(5))
    assert fast is not None and plain is not None
    assert np.array_equal(fast.inliers, plain.inliers) and fast.inlier_count >= 270
    assert abs(fast.theta - plain.theta) < 1e-12 and abs(fast.phi - plain.phi) < 1e-12
    assert abs(fast.phi - (-1.1)) < 0.01


def test_xfeat_grey_is_the_rounded_channel_mean_of_every_colour() -> None:
    """Every blue and green level with 18 red levels (ends and steps of 15), exactly."""
    v = np.arange(256, dtype=np.uint8)
    red = np.unique(np.r_[0:256:15, 254, 255]).astype(np.uint8)
    every = np.stack(np.meshgrid(v, v, red, indexing="ij"), axis=-1).reshape(256, -1, 3)
    expected = (every.astype(np.int64).sum(axis=2) + 1) // 3
    assert np.array_equal(feats._gray(every, channel_mean=True), expected)


def test_the_grey_of_bgra_is_that_of_bgr_for_every_colour() -> None:
    """Luminance and channel mean, every blue and green level with 18 red levels."""
    v = np.arange(256, dtype=np.uint8)
    red = np.unique(np.r_[0:256:15, 254, 255]).astype(np.uint8)
    every = np.stack(np.meshgrid(v, v, red, indexing="ij"), axis=-1).reshape(256, -1, 3)
    bgra = cv2.cvtColor(every, cv2.COLOR_BGR2BGRA)
    for mean in (True, False):
        assert np.array_equal(feats._gray(bgra, mean), feats._gray(every, mean))


@pytest.mark.parametrize("camera", [Equirectangular(1024, 512), fisheye150(640, 480)])
def test_tiles_of_bgra_are_those_of_bgr(camera: Camera) -> None:
    """cv2.remap's 4-channel path, which tiled_features takes, gives its 3-channel values."""
    image = np.random.default_rng(3).integers(0, 256, (camera.height, camera.width, 3), np.uint8)
    bgra = cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)
    for tiles in (PANORAMA_TILES, FISHEYE_FAN):
        for tile in make_tiles(camera, tiles):
            assert np.array_equal(resample_tile(bgra, tile)[..., :3], resample_tile(image, tile))


def test_descriptor_sampling_is_the_planewise_gather() -> None:
    """Bicubic and bilinear taps gathered channels-last, against the per-plane gather."""
    rng = np.random.default_rng(2)
    grid = rng.standard_normal((64, 12, 17)).astype(np.float32)
    ix, iy = rng.uniform(-1.5, 17.5, 500), rng.uniform(-1.5, 12.5, 500)
    for cubic in (True, False):
        assert np.array_equal(xfeat._sample(grid, ix, iy, cubic), _old_sample(grid, ix, iy, cubic))


# The code these fast paths replaced, kept here as the reference they must reproduce.


def _old_channel_mean(image: np.ndarray, channel_mean: bool = False) -> np.ndarray:
    img = np.asarray(image)
    if channel_mean and img.ndim == 3:
        return ((img[..., :3].sum(axis=2, dtype=np.uint16) + 1) // 3).astype(np.uint8)
    return _GRAY(image, channel_mean)


def _old_sample(grid, ix, iy, cubic):
    _, h, w = grid.shape
    x0, y0 = np.floor(ix).astype(np.int64), np.floor(iy).astype(np.int64)
    tx, ty = ix - x0, iy - y0
    if cubic:
        offs, wx, wy = np.arange(-1, 3), xfeat._cubic_weights(tx), xfeat._cubic_weights(ty)
    else:
        offs = np.arange(2)
        wx, wy = np.stack([1 - tx, tx], axis=1), np.stack([1 - ty, ty], axis=1)
    xs, ys = x0[:, None] + offs, y0[:, None] + offs
    wx, wy = wx * ((xs >= 0) & (xs < w)), wy * ((ys >= 0) & (ys < h))
    xs, ys = np.clip(xs, 0, w - 1), np.clip(ys, 0, h - 1)
    taps = grid[:, ys[:, :, None], xs[:, None, :]]
    return np.einsum("cnij,nij->nc", taps, wy[:, :, None] * wx[:, None, :], dtype=np.float64)


def _old_residuals(theta, phi, current, home):
    E = planar.planar_essential(theta, phi)
    Eh, Etc = home @ np.swapaxes(E, -1, -2), current @ E
    s = np.sum(Eh * current, axis=-1)
    n1 = np.maximum(np.sqrt(np.sum(Eh * Eh, axis=-1)), 1e-12)
    n2 = np.maximum(np.sqrt(np.sum(Etc * Etc, axis=-1)), 1e-12)
    return 0.5 * s * (1.0 / n1 + 1.0 / n2)


def _old_sine_residuals(E, current, home):
    Eh, Etc = home @ np.swapaxes(E, -1, -2), current @ E
    s = np.abs(np.sum(Eh * current, axis=-1))
    n1, n2 = np.sqrt(np.sum(Eh * Eh, axis=-1)), np.sqrt(np.sum(Etc * Etc, axis=-1))
    return 0.5 * s * (1.0 / np.maximum(n1, 1e-12) + 1.0 / np.maximum(n2, 1e-12))


@pytest.mark.parametrize("shape", [(3, 3), (1, 3, 3), (7, 3, 3)])
def test_epipolar_sine_residuals_are_the_summed_products(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(len(shape) + shape[0])
    E, c, h = rng.standard_normal(shape), _bearings(rng, 257), _bearings(rng, 257)
    assert np.array_equal(epipolar._sine_residuals(E, c, h), _old_sine_residuals(E, c, h))


def _sampson_by_definition(R, t, current, home):
    """``c^T E h / sqrt(|E h|^2 + |E^T c|^2)`` with ``E = [t]_x R``, product by product."""
    E = epipolar.skew(t) @ R
    Eh, Etc = home @ E.T, current @ E
    den = np.sqrt(np.sum(Eh * Eh, axis=1) + np.sum(Etc * Etc, axis=1))
    return np.sum(Eh * current, axis=1) / den


def test_sampson_residuals_and_jacobian_are_the_definition_and_its_differences() -> None:
    rng = np.random.default_rng(5)
    c, h = _bearings(rng, 301), _bearings(rng, 301)
    R = rotation_from_vector(rng.standard_normal(3))
    t = rng.standard_normal(3)
    t /= np.linalg.norm(t)
    basis = _tangent(t)
    forms = _forms(c, h)
    r, J = _sampson(R, t, forms, basis)
    assert np.allclose(r, _sampson_by_definition(R, t, c, h), rtol=0, atol=1e-14)
    assert np.allclose(_sampson(R, t, forms)[0], r, rtol=0, atol=1e-15)
    eps = 1e-6  # central differences along each of the five parameters of _moved
    for k, step in enumerate(np.eye(5) * eps):
        ahead = _sampson_by_definition(*_moved(R, t, basis, step), c, h)
        behind = _sampson_by_definition(*_moved(R, t, basis, -step), c, h)
        assert np.allclose(J[:, k], (ahead - behind) / (2 * eps), rtol=0, atol=1e-8)
    assert np.abs(J).max() > 0.1


_GRAY = feats._gray


@functools.lru_cache(maxsize=1)
def _rendered_pair(seed: int):
    """A rendered 832 x 416 apartment pair (current, home) and its camera."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.sim.vision_homing import VisionTrialConfig, homing_robot, sample_start_home
    from topo_nav.vision.camera import Equirectangular

    world, cam = make_world("apartment"), Equirectangular(832, 416)
    rng = np.random.default_rng(seed)
    poses = sample_start_home(world, VisionTrialConfig(robot=homing_robot(2)), rng)
    return tuple(render(world, p, cam, noise_std=2.0, rng=rng) for p in poses), cam


def _follow_cycle(seed: int):
    """Both views of the rendered pair, their match and the direction home."""
    from topo_nav.vision.direction import best_method_for, estimate_home_direction
    from topo_nav.vision.matching import match_snapshots, snapshot_from_image, vision_config_for

    images, cam = _rendered_pair(seed)
    vision = vision_config_for(cam)
    assert vision.features.detector == "xfeat"
    a, b = (snapshot_from_image(im, cam, vision, None) for im in images)
    rng = np.random.default_rng(seed)
    m = match_snapshots(a, b, rng, vision)
    return a, b, m, estimate_home_direction(m, best_method_for(cam), rng)


def test_the_follow_cycle_is_the_old_one_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Keypoints, descriptors, bearings, matches, inliers and direction of a rendered pair."""
    new = _follow_cycle(4)
    monkeypatch.setattr(feats, "_gray", _old_channel_mean)
    monkeypatch.setattr(xfeat, "_sample", _old_sample)
    monkeypatch.setattr(feats, "_nearest_by_dot", _old_nearest)
    monkeypatch.setattr(planar, "signed_residuals", _old_residuals)
    monkeypatch.setattr(epipolar, "_sine_residuals", _old_sine_residuals)
    old = _follow_cycle(4)
    for view_new, view_old in zip(new[:2], old[:2], strict=True):
        assert len(view_new) > 1000
        assert np.array_equal(view_new.keypoints_px, view_old.keypoints_px)
        assert np.array_equal(view_new.descriptors, view_old.descriptors)
        assert np.array_equal(view_new.bearings, view_old.bearings)
    assert new[2].matches > 300 and np.array_equal(new[2].pairs, old[2].pairs)
    assert np.array_equal(new[2].inlier_mask, old[2].inlier_mask)
    assert np.array_equal(new[3].vector, old[3].vector)


@pytest.mark.parametrize("cells", [4096, 1 << 18])
def test_matching_runs_blas_on_one_thread_and_threads_share_its_blocks(
    cells: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The matcher's products run on one BLAS thread, whatever the process has; its
    ``threads`` share the blocks of rows out, and the matches are those of one thread."""
    from threadpoolctl import threadpool_info

    def blas() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    outside, inside = blas(), []
    match = feats._match
    monkeypatch.setattr(feats, "_match", lambda *args: inside.extend(blas()) or match(*args))
    monkeypatch.setattr(feats, "_BLOCK_CELLS", cells)
    rng = np.random.default_rng(5)
    a, b = _unit(rng.standard_normal((300, 64))), _unit(rng.standard_normal((280, 64)))
    fa, fb = Features(np.zeros((300, 2)), a, "xfeat"), Features(np.zeros((280, 2)), b, "xfeat")
    one = match_features(fa, fb, FeatureConfig(detector="xfeat", threads=1))
    assert len(one) > 100 and np.array_equal(one, _mutual_by_definition(a, b))
    for threads in (2, 3):
        many = match_features(fa, fb, FeatureConfig(detector="xfeat", threads=threads))
        np.testing.assert_array_equal(many, one)
    int8 = [
        match_features(fa, fb, FeatureConfig(detector="xfeat", threads=t, match_precision="int8"))
        for t in (1, 2, 3)
    ]  # the integer products, made by one onnxruntime session from threads at once
    assert len(int8[0]) > 100
    for many in int8[1:]:
        np.testing.assert_array_equal(many, int8[0])
    assert set(inside) == {1} and blas() == outside


# The int8 matcher (FeatureConfig.match_precision="int8"): exact integer products, and
# mutual nearest neighbours by them as the definition gives them, ties and all.


def _quantised(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    scale = 127.0 / max(np.abs(a).max(), np.abs(b).max())
    return np.rint(a * scale).astype(np.int64), np.rint(b * scale).astype(np.int64)


def test_int8_products_are_the_exact_integer_products() -> None:
    """Every block of a seeded pair, and the extremes that saturate an u8 x s8 kernel."""
    rng = np.random.default_rng(8)
    for n, m in ((1, 1), (37, 300), (300, 41)):
        a, b = _unit(rng.standard_normal((n, 64))), _unit(rng.standard_normal((m, 64)))
        qa, qb = _quantised(a, b)
        assert max(np.abs(qa).max(), np.abs(qb).max()) == 127
        product = xfeat.int8_products(a, b)
        for s in range(0, n, 16):
            e = min(n, s + 16)
            got = product(s, e)
            assert got.dtype == np.float32 and np.array_equal(got, qa[s:e] @ qb.T)
    ends = np.zeros((3, 64), np.float32)
    ends[0], ends[1], ends[2, :32] = 1.0, -1.0, 1.0
    got = xfeat.int8_products(ends, ends)(0, 3)
    assert np.array_equal(got, _quantised(ends, ends)[0] @ _quantised(ends, ends)[0].T)
    assert got[0, 0] == 127 * 127 * 64 and got[0, 1] == -(127 * 127 * 64)


def test_int8_matching_is_mutual_nearest_by_the_integer_products() -> None:
    """Rounded to 8 bits the products tie often: the lowest index wins, as in float32."""
    rng = np.random.default_rng(9)
    cfg = FeatureConfig(detector="xfeat", match_precision="int8")
    found = ties = 0
    for trial in range(12):
        n, m = (int(v) for v in rng.integers(1, 500, 2))
        a, b = rng.standard_normal((n, 64)), rng.standard_normal((m, 64))
        a[: n // 2] = b[rng.integers(0, m, n // 2)] + 0.05 * rng.standard_normal((n // 2, 64))
        if trial % 2:
            a[rng.integers(0, n, n // 4)] = a[rng.integers(0, n, n // 4)]
            b[rng.integers(0, m, m // 4)] = b[rng.integers(0, m, m // 4)]
        a, b = _unit(a), _unit(b)
        qa, qb = _quantised(a, b)
        d = qa @ qb.T
        best = np.argmax(d, axis=1)
        i = np.flatnonzero(np.argmax(d, axis=0)[best] == np.arange(n))
        got = match_features(
            Features(np.zeros((n, 2)), a, "xfeat"), Features(np.zeros((m, 2)), b, "xfeat"), cfg
        )
        assert np.array_equal(got, np.stack([i, best[i]], axis=1))
        found += len(got)
        ties += int(np.sum(d == d.max(axis=1, keepdims=True)) - n)
        ties += int(np.sum(d == d.max(axis=0, keepdims=True)) - m)
    assert found > 1000 and ties > 10


def test_int8_matching_needs_xfeat_without_a_ratio_test() -> None:
    with pytest.raises(ValueError, match="match_precision must be 'float32' or 'int8'"):
        FeatureConfig(detector="xfeat", match_precision="int4")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs detector 'xfeat' without a ratio test"):
        FeatureConfig(detector="orb", match_precision="int8")
    with pytest.raises(ValueError, match="needs detector 'xfeat' without a ratio test"):
        FeatureConfig(detector="xfeat", ratio=0.9, match_precision="int8")


def test_int8_matching_of_a_rendered_pair_keeps_most_matches_and_the_direction() -> None:
    """The rendered 832 x 416 pair: how many matches the rounding changes, and the answer."""
    import dataclasses

    from topo_nav.vision.direction import best_method_for, estimate_home_direction
    from topo_nav.vision.matching import match_snapshots, snapshot_from_image, vision_config_for

    images, cam = _rendered_pair(4)
    vision = vision_config_for(cam)
    a, b = (snapshot_from_image(im, cam, vision, None) for im in images)
    fast = dataclasses.replace(
        vision, features=dataclasses.replace(vision.features, match_precision="int8")
    )
    out = []
    for v in (vision, fast):
        rng = np.random.default_rng(4)
        m = match_snapshots(a, b, rng, v)
        out.append((m, estimate_home_direction(m, best_method_for(cam), rng)))
    (m32, d32), (m8, d8) = out
    same = len({tuple(p) for p in m32.pairs} & {tuple(p) for p in m8.pairs})
    assert m32.matches > 300 and same >= 0.85 * m32.matches
    assert abs(m8.matches - m32.matches) <= 0.05 * m32.matches
    assert np.degrees(np.arccos(np.clip(d32.vector @ d8.vector, -1.0, 1.0))) < 1.0
