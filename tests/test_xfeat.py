"""XFeat by onnxruntime: agreement with torch's reference, the feature kind, and matching."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.sim.synthetic import corner_image
from topo_nav.vision.features import (
    FeatureConfig,
    Features,
    descriptor_distances,
    descriptor_kind,
    extract_features,
    match_features,
)
from topo_nav.vision.xfeat import _heatmap, detect_xfeat

REFERENCE = Path(__file__).parent / "data" / "xfeat_reference.npz"


def test_onnxruntime_agrees_with_the_torch_reference() -> None:
    """Keypoints, scores and descriptors of tools/export_xfeat_onnx.py's torch run."""
    ref = np.load(REFERENCE)
    image, top_k = ref["image"], int(ref["top_k"])
    h, w = image.shape
    px, scores, desc = detect_xfeat(image, top_k)
    assert len(px) == len(ref["keypoints"]) == top_k
    # XFeat gives the integer pixel of the 32-multiple image times the resize ratio;
    # ours is that pixel's centre in the original image.
    ratio = np.array([w / (w // 32 * 32), h / (h // 32 * 32)])
    torch_px = (px / ratio - 0.5) * ratio
    assert np.abs(torch_px - ref["keypoints"]).max() < 1e-4
    assert np.abs(scores - ref["scores"]).max() < 1e-5
    assert np.abs(desc - ref["descriptors"]).max() < 1e-4
    assert np.allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-5)
    assert np.all(np.diff(scores) <= 0.0)


def test_the_heatmap_is_the_cells_shuffled_and_its_maxima_stay_in_the_image() -> None:
    """Cell (r, c)'s channel 8 i + j is pixel (8 r + i, 8 c + j); 5 x 5 maxima, padded by -inf."""
    cells = np.random.default_rng(3).random((2, 3, 65)).astype(np.float32)
    heat, local_max = _heatmap(cells)
    assert heat.shape == local_max.shape == (16, 24)
    for r, c, i, j in [(0, 0, 0, 0), (1, 2, 7, 7), (1, 0, 3, 5), (0, 2, 6, 1)]:
        assert heat[8 * r + i, 8 * c + j] == cells[r, c, 8 * i + j]
    padded = np.pad(heat, 2, constant_values=-np.inf)
    windows = np.lib.stride_tricks.sliding_window_view(padded, (5, 5))
    assert np.array_equal(local_max, windows.max(axis=(2, 3)))


def test_threads_do_not_change_the_features() -> None:
    image = np.load(REFERENCE)["image"]
    one, two = detect_xfeat(image, 128, threads=1), detect_xfeat(image, 128, threads=2)
    assert np.array_equal(one[0], two[0])
    assert np.abs(one[2] - two[2]).max() < 1e-5


def test_xfeat_is_a_feature_kind() -> None:
    cfg = FeatureConfig(detector="xfeat", max_features=300)
    assert cfg.ratio == 1.0 and FeatureConfig().ratio == 0.8  # mutual NN, no ratio
    assert FeatureConfig(detector="xfeat", ratio=0.9).ratio == 0.9
    img = corner_image(5, 320, 240)
    f = extract_features(img, cfg)
    assert f.detector == "xfeat" and 100 < len(f) <= 300
    assert f.descriptors.dtype == np.float32 and f.descriptors.shape[1] == 64
    assert np.all((f.keypoints_px >= 0) & (f.keypoints_px < [320, 240]))
    grey = ((img.sum(axis=2, dtype=np.uint16) + 1) // 3).astype(np.uint8)  # XFeat's grey
    assert np.array_equal(extract_features(grey, cfg).keypoints_px, f.keypoints_px)
    snap = Snapshot(f.keypoints_px, np.tile([1.0, 0.0, 0.0], (len(f), 1)), f.descriptors)
    assert descriptor_kind(snap) == "xfeat"


def test_a_shifted_image_matches_by_the_shift() -> None:
    """Most mutual nearest neighbours of a 24 x 16 px shifted crop move by that shift."""
    big = corner_image(6, 400, 300, noise_std=2.0)
    a, b = big[:240, :320], big[16:256, 24:344]
    cfg = FeatureConfig(detector="xfeat", max_features=400)
    fa, fb = extract_features(a, cfg), extract_features(b, cfg)
    pairs = match_features(fa, fb, cfg)
    d = fa.keypoints_px[pairs[:, 0]] - fb.keypoints_px[pairs[:, 1]]
    right = np.all(np.abs(d - [24.0, 16.0]) < 2.0, axis=1)
    assert right.sum() > 150 and right.mean() > 0.7  # no ratio test: repeated corners mislead
    # the dot-product ranking gives the mutual nearest neighbours of the L2 distances
    d = descriptor_distances(fa.descriptors, fb.descriptors)
    j, i = np.argmin(d, axis=1), np.argmin(d, axis=0)
    mutual = np.flatnonzero(i[j] == np.arange(len(j)))
    assert np.array_equal(pairs, np.stack([mutual, j[mutual]], axis=1))


def test_a_wrapped_panorama_finds_the_seam_once() -> None:
    img = corner_image(7, 512, 256)
    cfg = FeatureConfig(detector="xfeat", max_features=500)
    f = extract_features(img, cfg, wrap=True)
    rolled = extract_features(np.roll(img, 256, axis=1), cfg, wrap=True)
    assert len(f) == 500 and np.all((f.keypoints_px[:, 0] >= 0) & (f.keypoints_px[:, 0] < 512))
    back = np.mod(rolled.keypoints_px[:, 0] - 256, 512)
    shared = np.isin(np.round(f.keypoints_px[:, 0], 3), np.round(back, 3)).mean()
    assert shared > 0.8


def test_mixed_kinds_refuse_to_match() -> None:
    img = corner_image(8, 320, 240)
    x = extract_features(img, FeatureConfig(detector="xfeat", max_features=50))
    s = extract_features(img, FeatureConfig(detector="rootsift", max_features=50))
    with pytest.raises(ValueError, match="cannot match xfeat features against rootsift"):
        match_features(x, s)
    snap = Snapshot(s.keypoints_px, np.tile([1.0, 0.0, 0.0], (len(s), 1)), s.descriptors)
    with pytest.raises(ValueError, match="cannot match xfeat features against sift"):
        match_features(x, snap)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="non-empty image, got 40 x 0 pixels"):
        detect_xfeat(np.zeros((0, 40), np.uint8), 10)
    small = corner_image(9, 48, 24)  # stretched to 32 x 32, keypoints mapped back
    px, _, _ = detect_xfeat(small, 50)
    assert len(px) > 0 and np.all((px >= 0) & (px < [48, 24]))
    with pytest.raises(ValueError, match="threads must be an integer in"):
        FeatureConfig(detector="xfeat", threads=0)
    with pytest.raises(ValueError, match=r"xfeat descriptors must have shape \(2, 64\)"):
        Features(np.zeros((2, 2)), np.zeros((2, 128), np.float32), "xfeat")


def test_an_image_whose_only_maxima_score_zero_has_no_keypoints() -> None:
    """A dark view with a few lit pixels at its far edges: the heatmap's maxima lie where
    XFeat's grid places no keypoint (score 0), so the answer is no keypoint, not a crash
    (a nearly black tile of a panorama did that)."""
    img = np.zeros((64, 64), np.uint8)
    img[[62, 58, 8], [60, 62, 61]] = [44, 16, 101]
    px, scores, desc = detect_xfeat(img, 100)
    assert px.shape == (0, 2) and scores.shape == (0,) and desc.shape == (0, 64)
    feats = extract_features(img, FeatureConfig(detector="xfeat", max_features=100))
    assert len(feats) == 0 and feats.descriptors.dtype == np.float32


def test_place_verification_ratio_tests_xfeat_matches() -> None:
    """Verification adds ``LocaliserConfig.verify_ratio`` to XFeat's ratio-free matching."""
    from topo_nav.mapping.localise import LocaliserConfig
    from topo_nav.mapping.verify import verify
    from topo_nav.vision.matching import VisionConfig

    cfg = FeatureConfig(detector="xfeat", max_features=300)
    big = corner_image(6, 400, 300, noise_std=2.0)
    fa, fb = extract_features(big[:240, :320], cfg), extract_features(big[16:256, 24:344], cfg)

    def snap(f: Features) -> Snapshot:
        rays = np.column_stack([np.ones(len(f)), (160.0 - f.keypoints_px) / 300.0])
        return Snapshot(
            f.keypoints_px, rays / np.linalg.norm(rays, axis=1, keepdims=True), f.descriptors
        )

    vision = VisionConfig(features=cfg)
    loose = LocaliserConfig(verify_ratio=1.0, verify_features=0)
    tight = LocaliserConfig(verify_features=0)
    ratio = FeatureConfig(detector="xfeat", max_features=300, ratio=0.8)
    assert verify(snap(fa), snap(fb), vision, loose)[0] == len(match_features(fa, fb, cfg))
    assert verify(snap(fa), snap(fb), vision, tight)[0] == len(match_features(fa, fb, ratio))
    assert len(match_features(fa, fb, ratio)) < len(match_features(fa, fb, cfg))
    with pytest.raises(ValueError, match=r"verify_ratio must lie in \(0, 1\]"):
        LocaliserConfig(verify_ratio=0.0)
