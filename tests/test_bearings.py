"""Bearings: validation, pair selection, separation angles."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.core.bearings import (
    check_bearings,
    check_pair_bearings,
    pair_indices,
    separation_angles,
)


def test_check_bearings_normalises_rows():
    b = check_bearings([[3.0, 4.0], [0.0, -2.0]])
    np.testing.assert_allclose(b, [[0.6, 0.8], [0.0, -1.0]])


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (np.ones((3, 4)), r"must have shape \(N, 2\) or \(N, 3\), got \(3, 4\)"),
        (np.ones(3), r"got \(3,\)"),
        ([[1.0, np.nan]], "holds non-finite values"),
        ([[1.0, 0.0], [0.0, 0.0]], "row 1 has zero length"),
    ],
)
def test_check_bearings_errors(value, match):
    with pytest.raises(ValueError, match=match):
        check_bearings(value)


def test_check_pair_bearings_minimum_counts():
    with pytest.raises(ValueError, match="2D homing needs at least 3 landmarks, got 2"):
        check_pair_bearings(np.eye(2), np.eye(2))
    with pytest.raises(ValueError, match="3D homing needs at least 4 landmarks, got 3"):
        check_pair_bearings(np.eye(3), np.eye(3))
    c, _ = check_pair_bearings(2 * np.ones((4, 3)), np.ones((4, 3)))
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0)


@pytest.mark.parametrize("n", [3, 4, 7])
def test_pair_indices_ring_and_all(n):
    ring = pair_indices(n, "ring")
    assert ring.shape == (n, 2)
    np.testing.assert_array_equal(ring[:, 1], (ring[:, 0] + 1) % n)
    every = pair_indices(n, "all")
    assert every.shape == (n * (n - 1) // 2, 2)
    assert np.all(every[:, 0] < every[:, 1])
    assert len({tuple(p) for p in every}) == len(every)


def test_separation_angles_known_values():
    unit = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    got = separation_angles(unit, pair_indices(3, "ring"))
    np.testing.assert_allclose(got, [np.pi / 2, np.pi / 2, np.pi])


def test_sphere_spread_tells_a_patch_from_a_ring_and_the_sphere() -> None:
    from topo_nav.core.bearings import sphere_spread

    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(4000, 3))
    assert sphere_spread(sphere) == pytest.approx(2 / 3, abs=0.03)
    a = rng.uniform(-np.pi, np.pi, 2000)
    ring = np.c_[np.cos(a), np.sin(a), np.zeros_like(a)]
    assert sphere_spread(ring) == pytest.approx(1, abs=0.05)
    patch = np.c_[np.ones(500), rng.normal(0, 0.02, (500, 2))]
    assert sphere_spread(patch) < 0.002
    assert np.isnan(sphere_spread(patch[:2]))


def test_azimuth_sectors_counts_the_30_degree_sectors_reached() -> None:
    from topo_nav.core.bearings import azimuth_sectors

    def at(deg):
        a = np.radians(np.asarray(deg, dtype=float))
        return np.c_[np.cos(a), np.sin(a), 0.3 * np.ones_like(a)]

    assert azimuth_sectors(at(np.arange(0, 360, 7))) == 12  # a panorama's ring
    assert azimuth_sectors(at(np.linspace(-31, 31, 200))) == 4  # a pinhole's 62 degrees
    assert azimuth_sectors(at([1, 29, 359, 331])) == 2  # either side of azimuth 0
    assert azimuth_sectors(at([10, 100]), sectors=4) == 2
    assert azimuth_sectors(np.zeros((0, 3))) == 0
    assert azimuth_sectors(np.array([[1.0, 0.0], [-1.0, 0.0]])) == 2  # (N, 2) rows too
    with pytest.raises(ValueError, match="sectors must be at least 1, got 0"):
        azimuth_sectors(at([0]), sectors=0)
