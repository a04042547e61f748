"""Holistic descriptors: normalised thumbnails, their differences, panoramas."""

from __future__ import annotations

import numpy as np
import pytest
from shared import NORDLAND, needs

from topo_nav.mapping.holistic import (
    PRESETS,
    HolisticConfig,
    describe,
    difference_matrix,
    holistic_descriptors,
    mask_of,
    panorama_signature,
    patch_normalise,
    resize_area,
    thumbnail_descriptor,
    yaw_invariant_difference,
)

needs_nordland = needs(NORDLAND)


def test_resize_area_is_the_block_mean_and_keeps_the_mean() -> None:
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (32, 64))
    small = resize_area(img, 8, 16)
    np.testing.assert_allclose(small, img.reshape(8, 4, 16, 4).mean(axis=(1, 3)), atol=1e-9)
    odd = resize_area(img, 7, 13)  # non-integer factors
    assert odd.shape == (7, 13)
    assert odd.mean() == pytest.approx(img.mean(), rel=1e-9)


def test_patch_normalise_gives_zero_mean_unit_contrast_and_zeros_flat_or_masked() -> None:
    rng = np.random.default_rng(1)
    thumb = rng.uniform(0, 255, (16, 32))
    thumb[:8, :8] = 40.0  # a flat patch (a tunnel)
    keep = np.ones_like(thumb, dtype=bool)
    keep[8:, 24:] = False
    out = patch_normalise(thumb, 8, keep)
    np.testing.assert_array_equal(out[:8, :8], 0.0)
    np.testing.assert_array_equal(out[8:, 24:], 0.0)
    block = out[:8, 8:16]
    assert block.mean() == pytest.approx(0.0, abs=1e-9)
    assert block.std() == pytest.approx(1.0, abs=1e-9)


def test_descriptor_ignores_brightness_and_contrast() -> None:
    rng = np.random.default_rng(2)
    img = rng.integers(20, 120, (48, 96, 3)).astype(np.uint8)
    brighter = (img.astype(np.float64) * 1.8 + 30).astype(np.uint8)
    c = HolisticConfig(width=24, height=12, patch=6)
    a, b = thumbnail_descriptor(img, c), thumbnail_descriptor(brighter, c)
    assert a.shape == (12, 24)
    assert np.abs(a - b).mean() < 0.02  # only uint8 rounding differs
    other = thumbnail_descriptor(rng.integers(20, 120, (48, 96, 3)).astype(np.uint8), c)
    assert np.abs(a - other).mean() > 0.5


def test_rank_normalisation_ignores_any_monotone_change_of_brightness() -> None:
    """A gamma curve changes z-scored patches but not ranked ones; ties share a rank."""
    rng = np.random.default_rng(3)
    img = rng.integers(10, 250, (32, 64)).astype(np.float64)
    curved = 255.0 * (img / 255.0) ** 2.2
    z = HolisticConfig(width=64, height=32, patch=8)
    r = HolisticConfig(width=64, height=32, patch=8, normalise="rank")
    assert np.abs(thumbnail_descriptor(img, z) - thumbnail_descriptor(curved, z)).mean() > 0.05
    a, b = thumbnail_descriptor(img, r), thumbnail_descriptor(curved, r)
    assert np.abs(a - b).max() < 1e-5
    block = a[:8, :8]
    assert abs(block.mean()) < 1e-5 and block.std() == pytest.approx(1.0, abs=1e-4)
    flat = np.zeros((32, 64))
    flat[:, 32:] = 100.0  # two values: each patch across the edge has two ranks, tied
    d = thumbnail_descriptor(flat, HolisticConfig(width=64, height=32, patch=0, normalise="rank"))
    assert np.allclose(d[:, :32], -1.0) and np.allclose(d[:, 32:], 1.0)


def test_difference_matrix_sad_and_cosine() -> None:
    q = np.array([[1.0, 0.0, -1.0, 0.0]])
    r = np.array([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0], [-1.0, 0.0, 1.0, 0.0]])
    np.testing.assert_allclose(difference_matrix(q, r, "sad"), [[0.0, 1.0, 1.0]])
    np.testing.assert_allclose(difference_matrix(q, r, "cosine"), [[0.0, 1.0, 2.0]], atol=1e-6)
    keep = np.array([True, True, False, False])
    np.testing.assert_allclose(difference_matrix(q, r, "sad", keep=keep), [[0.0, 2.0, 2.0]])
    with pytest.raises(ValueError, match="descriptor lengths differ"):
        difference_matrix(q, r[:, :3])
    with pytest.raises(ValueError, match="metric must be one of"):
        difference_matrix(q, r, "l7")


def test_mask_rectangles_cover_the_right_pixels() -> None:
    keep = mask_of(HolisticConfig(width=32, height=16, mask=((0.0, 0.5, 1.0, 1.0),)))
    assert keep[:8].all() and not keep[8:].any()
    d = holistic_descriptors([np.random.default_rng(3).integers(0, 255, (32, 64, 3), np.uint8)],
                             PRESETS["skyline"])  # fmt: skip
    assert d.shape == (1, 512)
    assert np.all(d.reshape(16, 32)[8:] == 0.0)


def test_yaw_invariant_difference_finds_the_column_shift() -> None:
    rng = np.random.default_rng(4)
    refs = rng.normal(size=(5, 8, 64))
    query = np.roll(refs[3], -11, axis=1) + 0.05 * rng.normal(size=(8, 64))
    diff, shift = yaw_invariant_difference(query, refs)
    assert int(np.argmin(diff)) == 3
    assert diff[3] < 0.01 and np.delete(diff, 3).min() > 0.5
    lined_up = np.roll(refs[3], int(shift[3]), axis=1)
    np.testing.assert_allclose(lined_up, np.roll(refs[3], -11, axis=1))
    with pytest.raises(ValueError, match="references must be"):
        yaw_invariant_difference(query, refs[:, :, :32])


def test_panorama_signature_is_shift_invariant() -> None:
    t = np.random.default_rng(5).normal(size=(8, 64))
    a, b = panorama_signature(t), panorama_signature(np.roll(t, 23, axis=1))
    np.testing.assert_allclose(a, b, atol=1e-12)
    assert np.linalg.norm(a) == pytest.approx(1.0)
    c = panorama_signature(np.random.default_rng(6).normal(size=(8, 64)))
    assert float(a @ c) < 0.95


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"width": 1}, "width and height"),
        ({"patch": 1}, "patch must be 0 or at least 2"),
        ({"metric": "l1"}, "metric must be one of"),
        ({"mask": ((0.5, 0.0, 0.2, 1.0),)}, "mask rectangles"),
        ({"normalise": "minmax"}, "normalise must be one of"),
        ({"kind": "vlad"}, "kind must be one of"),
        ({"kind": "xfeat"}, "kind 'xfeat' needs metric 'cosine'"),
        ({"kind": "xfeat", "metric": "cosine", "width": 30}, "multiples of 4"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        HolisticConfig(**kwargs)


def load_nordland(first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Summer and winter frames ``first .. first + count - 1`` (route order)."""
    import cv2

    names = sorted(p.name for p in (NORDLAND / "summer").glob("images-*.png"))
    names = names[first : first + count]
    return tuple(  # type: ignore[return-value]
        np.stack([cv2.imread(str(NORDLAND / s / n), cv2.IMREAD_COLOR) for n in names])
        for s in ("summer", "winter")
    )


@needs_nordland
def test_real_nordland_single_frames_beat_chance_and_the_ground_mask_helps() -> None:
    summer, winter = load_nordland(600, 100)
    right = {}
    for preset in ("plain", "nordland-thumbnail"):
        c = PRESETS[preset]
        d = difference_matrix(holistic_descriptors(winter, c), holistic_descriptors(summer, c))
        right[preset] = float(np.mean(np.abs(d.argmin(1) - np.arange(100)) <= 1))
    assert right["plain"] > 0.1  # chance is 3 in 100
    assert right["nordland-thumbnail"] > right["plain"] + 0.1


def test_xfeat_cells_are_unit_vectors_outside_the_masks() -> None:
    c = PRESETS["nordland-xfeat"]
    img = np.random.default_rng(0).integers(0, 256, (32, 64, 3), dtype=np.uint8)
    d = describe(img, c)
    kept = int(mask_of(c).sum())
    assert kept < 32 * 16 // 2  # the ground and the logo are left out
    assert d.shape == (c.size,) == (64 * kept,)
    np.testing.assert_allclose(np.linalg.norm(d.reshape(kept, 64), axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(describe(img, c), d)  # deterministic
    assert difference_matrix(d, d, "cosine")[0, 0] == pytest.approx(0.0, abs=1e-5)


@needs_nordland
def test_real_nordland_xfeat_cells_find_the_frame_across_seasons_more_often() -> None:
    """The ``nordland`` preset's learned cells against the thumbnail under the same masks
    (``nordland-thumbnail``), single frames: 68 against 57 of 100 measured."""
    summer, winter = load_nordland(600, 100)
    right = {}
    for preset in ("nordland", "nordland-thumbnail"):
        c = PRESETS[preset]
        ds = holistic_descriptors(summer, c)
        d = difference_matrix(holistic_descriptors(winter, c), ds, c.metric)
        right[preset] = float(np.mean(np.abs(d.argmin(1) - np.arange(100)) <= 1))
        assert (difference_matrix(ds, ds, c.metric).argmin(1) == np.arange(100)).all()
    assert PRESETS["nordland"] == PRESETS["nordland-xfeat"]
    assert right["nordland"] > right["nordland-thumbnail"] + 0.05  # chance is 3 in 100


def test_dense_xfeat_needs_sides_in_multiples_of_32() -> None:
    from topo_nav.vision.xfeat import dense_xfeat

    cells = dense_xfeat(np.full((64, 96), 128, np.uint8))
    assert cells.shape == (64, 8, 12)
    with pytest.raises(ValueError, match="multiples of 32, got 96 x 40"):
        dense_xfeat(np.zeros((40, 96), np.uint8))
