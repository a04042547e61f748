"""Essential matrix on unit bearings, RANSAC outlier rejection, relative pose."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.core.epipolar import (
    angular_residuals,
    decompose_essential,
    essential_from_pose,
    estimate_essential,
    reject_outliers,
    relative_pose,
)
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.sim.synthetic import two_view_bearings as two_views


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of ``a^T b`` from its skew part (accurate near zero, unlike arccos)."""
    w = a.T @ b - b.T @ a
    return float(np.degrees(np.arcsin(min(1.0, np.linalg.norm([w[2, 1], w[0, 2], w[1, 0]]) / 2))))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(unit(a) @ unit(b), -1, 1))))


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_solver_recovers_known_motion_from_exact_bearings(planar: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    current, home, _, R, t = two_views(rng, 40, planar=planar)
    # Bearings all around the sphere: plenty point backwards (x < 0, and z < 0).
    assert np.mean(current[:, 0] < 0) > 0.2
    E = estimate_essential(current, home, planar=planar)
    assert np.max(angular_residuals(E, current, home)) < 1e-9
    R_est, t_est = relative_pose(current, home, planar=planar)
    assert rotation_error_deg(R_est, R) < 1e-6
    assert angle_deg(t_est, t) < 1e-6


def test_planar_solver_needs_only_three_points() -> None:
    rng = np.random.default_rng(3)
    current, home, _, R, t = two_views(rng, 3, planar=True)
    R_est, t_est = relative_pose(current, home, planar=True)
    assert rotation_error_deg(R_est, R) < 1e-6
    assert angle_deg(t_est, t) < 1e-6
    assert abs(t_est[2]) < 1e-12


def test_pose_from_bearings_that_all_point_backwards() -> None:
    rng = np.random.default_rng(11)
    current, home, _, R, t = two_views(rng, 400)
    behind = (current[:, 0] < 0) & (home[:, 0] < 0)
    assert behind.sum() >= 20
    R_est, t_est = relative_pose(current[behind], home[behind])
    assert rotation_error_deg(R_est, R) < 1e-6
    assert angle_deg(t_est, t) < 1e-6


def test_decomposition_gives_four_proper_candidates() -> None:
    R = rotation_from_rpy(0.1, -0.2, 0.7)
    E = essential_from_pose(R, np.array([0.3, -0.4, 0.5]))
    candidates = decompose_essential(E)
    assert len(candidates) == 4
    for R_i, t_i in candidates:
        assert np.allclose(R_i @ R_i.T, np.eye(3))
        assert np.isclose(np.linalg.det(R_i), 1.0)
        assert np.isclose(np.linalg.norm(t_i), 1.0)
    assert min(rotation_error_deg(R_i, R) for R_i, _ in candidates) < 1e-9


def test_home_direction_is_the_home_camera_centre_in_the_current_frame() -> None:
    # Current at the origin facing +x; home 2 m to its left and turned around.
    points = unit(np.random.default_rng(0).normal(size=(30, 3))) * 5.0
    home_centre = np.array([0.0, 2.0, 0.0])
    r_home = rotation_from_rpy(0.0, 0.0, np.pi)
    current = unit(points)
    home = unit((points - home_centre) @ r_home)
    assert angle_deg(relative_pose(current, home)[1], [0.0, 1.0, 0.0]) < 1e-6
    assert angle_deg(relative_pose(current, home, planar=True)[1], [0.0, 1.0, 0.0]) < 1e-6


# Bounds a little below what tools/bench_outliers.py measures (median of 20 trials).
@pytest.mark.parametrize(
    ("planar", "noise_deg", "outliers", "min_precision", "min_recall"),
    [
        (False, 0.0, 0.5, 0.97, 0.99),
        (False, 0.5, 0.3, 0.95, 0.80),
        (True, 0.0, 0.5, 0.95, 0.99),
        (True, 0.5, 0.3, 0.95, 0.75),
    ],
)
def test_reject_outliers_precision_and_recall(
    planar: bool, noise_deg: float, outliers: float, min_precision: float, min_recall: float
) -> None:
    precisions, recalls = [], []
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        current, home, truth, _, _ = two_views(
            rng, planar=planar, noise_deg=noise_deg, outliers=outliers
        )
        mask = reject_outliers(current, home, rng, planar=planar)
        precisions.append((mask & truth).sum() / max(mask.sum(), 1))
        recalls.append((mask & truth).sum() / truth.sum())
    assert np.median(precisions) >= min_precision
    assert np.median(recalls) >= min_recall


@pytest.mark.parametrize("planar", [False, True])
def test_zero_baseline_keeps_every_true_match(planar: bool) -> None:
    """At home (pure rotation, no translation) every true correspondence fits."""
    rng = np.random.default_rng(8)
    home = unit(rng.normal(size=(100, 3)))
    rot = rotation_from_rpy(0.0, 0.0, 1.0) if planar else rotation_from_rpy(0.3, -0.2, 1.0)
    current = home @ rot.T
    wrong = np.arange(70, 100)
    current[wrong] = unit(rng.normal(size=(30, 3)))
    mask = reject_outliers(current, home, rng, planar=planar)
    assert mask[:70].all()
    assert mask[wrong].sum() <= 3
    assert reject_outliers(home, home, rng, planar=planar).all()
    # The rotation is still recovered, although the direction home is undefined.
    R_est, _ = relative_pose(current[:70], home[:70], planar=planar)
    assert rotation_error_deg(R_est, rot) < 1e-6


def test_cheirality_removes_matches_behind_the_cameras() -> None:
    rng = np.random.default_rng(4)
    current, home, truth, *_ = two_views(rng, 200)
    # Wrong matches exactly on their epipolar plane, but pointing the opposite way.
    wrong = np.flatnonzero(truth)[:30]
    mirrored = -current[wrong]
    current[wrong] = mirrored
    truth[wrong] = False
    with_check = reject_outliers(current, home, np.random.default_rng(0))
    without = reject_outliers(current, home, np.random.default_rng(0), cheirality=False)
    assert without[wrong].sum() >= 25  # the epipolar constraint alone cannot see them
    assert with_check[wrong].sum() <= 3
    assert with_check[truth].mean() > 0.97


def test_reject_outliers_is_reproducible_with_a_seed() -> None:
    current, home, *_ = two_views(np.random.default_rng(5), noise_deg=0.5, outliers=0.3)
    a = reject_outliers(current, home, np.random.default_rng(1))
    b = reject_outliers(current, home, np.random.default_rng(1))
    assert np.array_equal(a, b)


def test_too_few_rows_give_an_empty_mask() -> None:
    current, home, *_ = two_views(np.random.default_rng(0), 5, planar=True)
    assert not reject_outliers(current, home, np.random.default_rng(0)).any()
    assert reject_outliers(current, home, np.random.default_rng(0), planar=True).sum() == 5


def test_bad_input_messages() -> None:
    rng = np.random.default_rng(0)
    b = unit(rng.normal(size=(10, 3)))
    with pytest.raises(
        ValueError, match=r"current has shape \(10, 3\) but home has shape \(9, 3\)"
    ):
        reject_outliers(b, b[:9], rng)
    with pytest.raises(ValueError, match=r"needs 3-D bearings"):
        reject_outliers(b[:, :2], b[:, :2], rng)
    with pytest.raises(ValueError, match="threshold_deg must be a positive number"):
        reject_outliers(b, b, rng, threshold_deg=0.0)
    with pytest.raises(ValueError, match=r"confidence must lie in \(0, 1\)"):
        reject_outliers(b, b, rng, confidence=1.0)
    with pytest.raises(ValueError, match="non-finite"):
        reject_outliers(np.full((10, 3), np.nan), b, rng)
    with pytest.raises(
        ValueError, match="general essential matrix needs at least 8 bearings, got 5"
    ):
        estimate_essential(b[:5], b[:5])
    with pytest.raises(ValueError, match=r"mask must have shape \(10,\)"):
        relative_pose(b, b, np.ones(3, dtype=bool))


@pytest.mark.parametrize("planar", [False, True])
def test_direction_std_matches_the_scatter_of_refitted_directions(planar: bool) -> None:
    """The first-order standard deviation of ``t`` against the spread of the directions
    refitted on 40 noisy copies of one scene (0.2 degrees of bearing noise)."""
    from topo_nav.core.epipolar import direction_std_deg

    rng = np.random.default_rng(3)
    c0, h0, R, _, t = two_views(rng, 120, planar=planar)
    errors, predicted = [], []
    for _ in range(40):
        c = unit(c0 + rng.normal(0, np.deg2rad(0.2), c0.shape))
        h = unit(h0 + rng.normal(0, np.deg2rad(0.2), h0.shape))
        R1, t1 = relative_pose(c, h, planar=planar)
        errors.append(angle_deg(t1, t))
        predicted.append(direction_std_deg(R1, t1, c, h, planar=planar))
    rms = float(np.sqrt(np.mean(np.square(errors))))
    # The linear refit is not the least-squares optimum the figure is the spread of, so
    # it scatters somewhat more (1.5-1.7x here); the same order of magnitude is the point.
    ratio = rms / np.median(predicted)
    assert 0.8 < ratio < 2.2
    # Five rows in general motion leave the direction undetermined.
    assert direction_std_deg(R, t, c0[:5], h0[:5]) == np.inf


def test_cheirality_votes_count_the_sides_and_flip_with_the_translation() -> None:
    from topo_nav.core.epipolar import cheirality_votes
    from topo_nav.sim.synthetic import two_view_bearings

    c, h, _, R, t = two_view_bearings(np.random.default_rng(2), 200)
    wide, ahead, behind = cheirality_votes(R, t, c, h, 1.0)
    assert wide.sum() > 150 and ahead == wide.sum() and behind == 0
    _, ahead2, behind2 = cheirality_votes(R, -t, c, h, 1.0)
    assert (ahead2, behind2) == (0, ahead)
    # No parallax, no votes: the same bearings rotated.
    _, a3, b3 = cheirality_votes(R, t, h @ R.T, h, 1.0)
    assert a3 == b3 == 0
