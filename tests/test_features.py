"""Feature extraction (with the equirectangular seam), matching, and the re-exports."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topo_nav.core import epipolar
from topo_nav.core.snapshot import Snapshot
from topo_nav.sim.synthetic import corner_image
from topo_nav.vision.features import (
    FeatureConfig,
    Features,
    descriptor_distances,
    descriptor_kind,
    extract_features,
    match_features,
    reject_outliers,
    relative_pose,
)

W, H = 512, 256


def textured(seed: int, width: int = W, height: int = H) -> np.ndarray:
    return corner_image(seed, width, height)


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return textured(1)


def consistent(
    a: Features, b: Features, pairs: np.ndarray, dx: float, dy: float, width: int
) -> np.ndarray:
    """Which matched pairs moved by (dx, dy) within 4 px, x taken modulo ``width``."""
    d = b.keypoints_px[pairs[:, 1]] - a.keypoints_px[pairs[:, 0]]
    ex = np.mod(d[:, 0] - dx + width / 2, width) - width / 2
    return (np.abs(ex) < 4.0) & (np.abs(d[:, 1] - dy) < 4.0)  # coarse pyramid levels


def test_extract_features_shapes_and_types(image: np.ndarray) -> None:
    orb = extract_features(image)
    assert 500 <= len(orb) <= 1000
    assert orb.keypoints_px.dtype == np.float64 and orb.descriptors.dtype == np.uint8
    assert orb.descriptors.shape == (len(orb), 32) and orb.detector == "orb"
    assert np.all((orb.keypoints_px >= 0) & (orb.keypoints_px < [W, H]))
    sift = extract_features(image, FeatureConfig(detector="sift", max_features=300))
    assert 100 <= len(sift) <= 300
    assert sift.descriptors.dtype == np.float32 and sift.descriptors.shape[1] == 128
    grey = extract_features(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    assert np.array_equal(grey.keypoints_px, orb.keypoints_px)
    few = extract_features(image, FeatureConfig(max_features=50), wrap=True)
    assert len(few) == 50


def test_blank_image_gives_no_features() -> None:
    for wrap in (False, True):
        f = extract_features(np.zeros((H, W), np.uint8), wrap=wrap)
        assert len(f) == 0 and f.keypoints_px.shape == (0, 2) and f.descriptors.shape == (0, 32)
    f = extract_features(np.zeros((H, W), np.uint8), FeatureConfig(detector="sift"))
    assert f.descriptors.shape == (0, 128) and f.descriptors.dtype == np.float32


@pytest.mark.parametrize("detector", ["orb", "sift"])
def test_match_image_against_its_shifted_copy(image: np.ndarray, detector: str) -> None:
    config = FeatureConfig(detector=detector, max_features=500)
    shifted = np.full_like(image, 128)
    shifted[12:, 20:] = image[:-12, :-20]
    a = extract_features(image, config)
    b = extract_features(shifted, config)
    pairs = match_features(a, b, config)
    assert pairs.dtype == np.intp and pairs.shape[1] == 2 and len(pairs) >= 150
    assert np.mean(consistent(a, b, pairs, 20, 12, 10**9)) > 0.9
    # Mutual: no keypoint appears twice on either side.
    assert len(np.unique(pairs[:, 0])) == len(pairs) == len(np.unique(pairs[:, 1]))


def test_ratio_and_mutual_checks_remove_matches(image: np.ndarray) -> None:
    a = extract_features(image)
    b = extract_features(textured(2))  # an unrelated image
    loose = match_features(a, b, FeatureConfig(ratio=1.0, mutual=False))
    assert len(loose) == len(a)  # every keypoint gets a nearest neighbour
    assert len(match_features(a, b, FeatureConfig(ratio=1.0))) < len(loose)
    assert len(match_features(a, b)) < 0.1 * len(a)


def test_seam_features_survive_a_half_turn(image: np.ndarray) -> None:
    """Rolling a panorama by half its width moves the seam to the middle and back."""
    a = extract_features(image, wrap=True)
    b = extract_features(np.roll(image, W // 2, axis=1), wrap=True)
    near_seam = np.minimum(a.keypoints_px[:, 0], W - a.keypoints_px[:, 0]) < 16
    assert near_seam.sum() >= 10  # wrapping finds corners on the seam itself
    pairs = match_features(a, b)
    ok = consistent(a, b, pairs, W // 2, 0, W)
    assert np.mean(ok) > 0.85
    seam_pairs = near_seam[pairs[:, 0]]
    assert seam_pairs.sum() >= 0.6 * near_seam.sum()
    assert np.mean(ok[seam_pairs]) > 0.85
    # Without wrapping ORB cannot see near the edges at all.
    plain = extract_features(image)
    assert np.min(np.minimum(plain.keypoints_px[:, 0], W - plain.keypoints_px[:, 0])) > 16


def test_wrapped_keypoints_are_not_duplicated(image: np.ndarray) -> None:
    f = extract_features(image, wrap=True)
    assert np.all((f.keypoints_px[:, 0] >= 0) & (f.keypoints_px[:, 0] < W))
    rounded = np.round(f.keypoints_px, 1)
    assert len(np.unique(rounded, axis=0)) >= 0.97 * len(f)  # pyramid levels may coincide


def test_match_empty_and_tiny_inputs(image: np.ndarray) -> None:
    a = extract_features(image)
    empty = Features(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), "orb")
    assert match_features(a, empty).shape == (0, 2)
    assert match_features(empty, a).shape == (0, 2)
    one = Features(a.keypoints_px[:1], a.descriptors[:1], "orb")
    assert match_features(one, a).tolist() == [[0, 0]]
    assert match_features(a, one).tolist() == [[0, 0]]


def test_descriptor_distances_agree_with_opencv(image: np.ndarray) -> None:
    for detector, norm in (("orb", cv2.NORM_HAMMING), ("sift", cv2.NORM_L2)):
        f = extract_features(image, FeatureConfig(detector=detector, max_features=40))
        d = descriptor_distances(f.descriptors[:20], f.descriptors[20:])
        expected = [[cv2.norm(x, y, norm) for y in f.descriptors[20:]] for x in f.descriptors[:20]]
        assert np.allclose(d, expected, rtol=1e-5, atol=1e-3)
    odd = np.random.default_rng(0).integers(0, 256, (5, 12), dtype=np.uint8)  # not 64-bit wide
    expected = [[cv2.norm(x, y, cv2.NORM_HAMMING) for y in odd] for x in odd]
    assert np.array_equal(descriptor_distances(odd, odd), expected)


def brute_force_matches(a: Features, b: Features, ratio: float) -> set[tuple[int, int]]:
    """The definition: 2-NN ratio test and mutual best match over the full distance matrix."""
    d = descriptor_distances(a.descriptors, b.descriptors).astype(np.float64)
    order = np.argsort(d, axis=1, kind="stable")
    rows = np.arange(len(a))
    best, second = order[:, 0], order[:, 1]
    keep = d[rows, best] < ratio * d[rows, second]
    keep &= np.argmin(d, axis=0)[best] == rows
    return {(int(i), int(best[i])) for i in np.flatnonzero(keep)}


@pytest.mark.parametrize("detector", ["orb", "sift", "rootsift"])
def test_match_features_is_the_brute_force_definition(detector: str) -> None:
    cfg = FeatureConfig(detector=detector, max_features=400)
    a = extract_features(corner_image(3, noise_std=3.0), cfg)
    b = extract_features(np.roll(corner_image(3, noise_std=3.0), 21, axis=1), cfg)
    got = {tuple(int(v) for v in row) for row in match_features(a, b, cfg)}
    assert len(got) > 50 and got == brute_force_matches(a, b, cfg.ratio)


@pytest.mark.parametrize("kind", ["orb", "sift"])
def test_blocked_matcher_is_exact_across_blocks(kind: str) -> None:
    """3000 x 2500 descriptors span many row blocks: the blocked matcher still gives the
    definition's matches, and OpenCV's brute-force matcher the same ones."""
    rng = np.random.default_rng(0)
    n, m = 3000, 2500
    if kind == "orb":
        a = rng.integers(0, 256, (n, 32), dtype=np.uint8)
        b = a[rng.permutation(n)[:m]].copy()
        flips = rng.random(b.shape) < 0.04  # about 10 of 256 bits changed
        b ^= (flips * rng.integers(1, 256, b.shape)).astype(np.uint8)
        norm = cv2.NORM_HAMMING
    else:
        a = rng.random((n, 128), dtype=np.float32)
        b = a[rng.permutation(n)[:m]] + rng.normal(0, 0.08, (m, 128)).astype(np.float32)
        norm = cv2.NORM_L2
    fa, fb = Features(np.zeros((n, 2)), a, kind), Features(np.zeros((m, 2)), b, kind)
    got = {tuple(int(v) for v in row) for row in match_features(fa, fb)}
    assert len(got) > 1000 and got == brute_force_matches(fa, fb, 0.8)

    bf = cv2.BFMatcher(norm)
    back = {r.queryIdx: r.trainIdx for r in bf.match(b, a)}
    expected = {
        (p[0].queryIdx, p[0].trainIdx)
        for p in bf.knnMatch(a, b, k=2)
        if p[0].distance < 0.8 * p[1].distance and back[p[0].trainIdx] == p[0].queryIdx
    }
    assert got == expected


def test_root_sift_descriptors_are_unit_hellinger_rows(image: np.ndarray) -> None:
    sift = extract_features(image, FeatureConfig(detector="sift", max_features=200))
    root = extract_features(image, FeatureConfig(detector="rootsift", max_features=200))
    assert root.detector == "rootsift" and np.array_equal(root.keypoints_px, sift.keypoints_px)
    assert np.allclose(np.linalg.norm(root.descriptors, axis=1), 1.0, atol=1e-5)
    l1 = sift.descriptors / sift.descriptors.sum(axis=1, keepdims=True)
    assert np.allclose(root.descriptors**2, l1, atol=1e-6)
    # RootSIFT and SIFT are both float: they match each other's kind, not ORB's.
    with pytest.raises(ValueError, match="cannot match rootsift features against orb"):
        match_features(root, extract_features(image, FeatureConfig(max_features=20)))


@pytest.mark.parametrize("detector", ["orb", "sift"])
def test_snapshots_match_like_their_features(detector: str) -> None:
    """A snapshot carries no detector name: its descriptors' dtype tells the kind."""
    cfg = FeatureConfig(detector=detector, max_features=300)
    a = extract_features(corner_image(4, noise_std=3.0), cfg)
    b = extract_features(np.roll(corner_image(4, noise_std=3.0), 13, axis=1), cfg)

    def snap(f: Features) -> Snapshot:
        return Snapshot(f.keypoints_px, np.tile([1.0, 0.0, 0.0], (len(f), 1)), f.descriptors)

    assert descriptor_kind(snap(a)) == detector
    expected = match_features(a, b, cfg)
    assert len(expected) > 50
    assert np.array_equal(match_features(snap(a), snap(b), cfg), expected)
    assert np.array_equal(match_features(a, snap(b), cfg), expected)


def test_reject_outliers_is_re_exported() -> None:
    assert reject_outliers is epipolar.reject_outliers
    assert relative_pose is epipolar.relative_pose


def test_bad_input_messages(image: np.ndarray) -> None:
    with pytest.raises(
        ValueError, match="must be 'orb', 'sift', 'rootsift' or 'xfeat', got 'akaze'"
    ):
        FeatureConfig(detector="akaze")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_features must be 1 to 1000000"):
        FeatureConfig(max_features=0)
    with pytest.raises(ValueError, match=r"ratio must lie in \(0, 1\]"):
        FeatureConfig(ratio=1.5)
    with pytest.raises(ValueError, match="image must be uint8, got dtype float64"):
        extract_features(image.astype(np.float64))
    with pytest.raises(
        ValueError, match=r"image must have shape \(H, W\), \(H, W, 3\) or \(H, W, 4\)"
    ):
        extract_features(np.zeros((4, 4, 2), np.uint8))
    orb = extract_features(image, FeatureConfig(max_features=20))
    sift = extract_features(image, FeatureConfig(detector="sift", max_features=20))
    with pytest.raises(ValueError, match="cannot match orb features against sift features"):
        match_features(orb, sift)
    with pytest.raises(ValueError, match=r"orb descriptors must have shape \(3, 32\)"):
        Features(np.zeros((3, 2)), np.zeros((3, 16), np.uint8), "orb")


def test_detect_scale_maps_keypoints_back_to_the_full_image() -> None:
    img = corner_image(3, 640, 480)
    full = extract_features(img, FeatureConfig(detector="rootsift", max_features=500))
    half = extract_features(
        img, FeatureConfig(detector="rootsift", max_features=500, detect_scale=0.5)
    )
    assert 200 < len(half) < len(full)
    m = match_features(half, full)
    off = np.linalg.norm(half.keypoints_px[m[:, 0]] - full.keypoints_px[m[:, 1]], axis=1)
    assert len(m) > 150 and np.median(off) < 0.6 and np.mean(off < 1.5) > 0.9
    wrapped = extract_features(img, FeatureConfig(max_features=300, detect_scale=0.5), wrap=True)
    assert len(wrapped) == 300 and np.all(
        (wrapped.keypoints_px >= 0) & (wrapped.keypoints_px < [640, 480])
    )
    with pytest.raises(ValueError, match=r"detect_scale must lie in \[0.1, 1\], got 1.5"):
        FeatureConfig(detect_scale=1.5)
