"""The upright planar 2-point solver and its LO-MSAC (topo_nav.core.planar), and its
refinement for cameras that are not quite level (topo_nav.core.unlevel)."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.core.planar import (
    estimate_planar,
    planar_essential,
    planar_pose,
    signed_residuals,
    solve_two_point,
)
from topo_nav.core.unlevel import levelled_upright, levelling, unlevel_refinement


def _scene(rng, n, theta, phi, *, noise_deg=0.0, outliers=0.0, baseline=1.0, spread=4.0):
    """Matched unit bearings (current, home) of random points around the robot."""
    P_h = rng.normal(size=(n, 3)) * np.array([spread, spread, 1.0])
    R, t = planar_pose(theta, phi)
    P_c = P_h @ R.T + baseline * t
    h = P_h / np.linalg.norm(P_h, axis=1, keepdims=True)
    c = P_c / np.linalg.norm(P_c, axis=1, keepdims=True)
    c = c + rng.normal(size=c.shape) * np.deg2rad(noise_deg)
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    k = int(outliers * n)
    bad = rng.permutation(n)[:k]
    c[bad] = rng.normal(size=(k, 3))
    c[bad] /= np.linalg.norm(c[bad], axis=1, keepdims=True)
    inlier = np.ones(n, dtype=bool)
    inlier[bad] = False
    return c, h, t, inlier


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def test_planar_essential_holds_on_exact_correspondences():
    rng = np.random.default_rng(0)
    c, h, _, _ = _scene(rng, 50, 0.7, -2.1)
    E = planar_essential(0.7, -2.1)[0]
    assert np.max(np.abs(np.einsum("ni,ij,nj->n", c, E, h))) < 1e-12
    assert np.max(np.abs(signed_residuals(np.array([0.7]), np.array([-2.1]), c, h))) < 1e-12


def test_two_point_solver_recovers_the_pose_even_from_backward_bearings():
    rng = np.random.default_rng(1)
    for _ in range(20):
        theta, phi = rng.uniform(-np.pi, np.pi, 2)
        P_h = rng.normal(size=(2, 3)) * 3.0
        P_h[:, 0] = -np.abs(P_h[:, 0]) - 1.0  # both points behind the home view
        R, t = planar_pose(theta, phi)
        h = P_h / np.linalg.norm(P_h, axis=1, keepdims=True)
        c = P_h @ R.T + 0.5 * t
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        th, ph = solve_two_point(c[None], h[None])
        ok = np.isfinite(th)
        assert ok.any()
        # one of the (up to two) solutions is the pose; phi is defined up to pi
        dth = np.abs(np.angle(np.exp(1j * (th[ok] - theta))))
        dph = np.abs(np.angle(np.exp(2j * (ph[ok] - phi)))) / 2
        assert np.min(np.maximum(dth, dph)) < 1e-8


@pytest.mark.parametrize("outliers", [0.3, 0.7])
def test_lo_msac_finds_direction_and_inliers_under_outliers(outliers):
    rng = np.random.default_rng(2)
    errs = []
    for _ in range(8):
        theta, phi = rng.uniform(-np.pi, np.pi, 2)
        c, h, t, inlier = _scene(rng, 300, theta, phi, noise_deg=0.2, outliers=outliers)
        e = estimate_planar(c, h, rng, threshold_deg=1.0)
        assert e is not None
        errs.append(_angle_deg(e.t, t))  # the sign of t is chosen by cheirality
        assert abs(np.angle(np.exp(1j * (e.theta - theta)))) < np.deg2rad(1.0)
        recall = (e.inliers & inlier).sum() / inlier.sum()
        precision = (e.inliers & inlier).sum() / e.inliers.sum()
        assert recall > 0.9 and precision > 0.9
        assert e.front_share > 0.9
        np.testing.assert_allclose(e.R @ e.R.T, np.eye(3), atol=1e-12)
    assert np.median(errs) < 0.5 and max(errs) < 3.0


def test_direction_std_grows_as_the_geometry_weakens():
    rng = np.random.default_rng(3)
    c, h, _, _ = _scene(rng, 400, 0.3, 1.0, noise_deg=0.2)
    strong = estimate_planar(c, h, rng)
    c, h, _, _ = _scene(rng, 20, 0.3, 1.0, noise_deg=0.2, baseline=0.05, spread=20.0)
    weak = estimate_planar(c, h, rng)
    assert strong is not None and weak is not None
    assert strong.direction_std_deg < 1.0
    assert weak.direction_std_deg > 5 * strong.direction_std_deg


def test_too_few_rows_and_bad_arguments():
    rng = np.random.default_rng(4)
    c, h, _, _ = _scene(rng, 2, 0.1, 0.2)
    assert estimate_planar(c, h, rng) is None
    c, h, _, _ = _scene(rng, 10, 0.1, 0.2)
    with pytest.raises(ValueError, match="threshold_deg"):
        estimate_planar(c, h, rng, threshold_deg=0.0)
    with pytest.raises(ValueError, match="confidence"):
        estimate_planar(c, h, rng, confidence=1.0)
    with pytest.raises(ValueError, match="shape"):
        estimate_planar(c, h[:5], rng)


def test_cheirality_chooses_the_model_over_more_epipolar_inliers_behind_the_cameras():
    """A wrong model with more epipolar inliers than the true one, 45 of its 130 seen
    through the centre (behind both cameras for either sign): plain MSAC prefers it,
    cheirality in the model choice does not (seeded trials)."""
    from topo_nav.core.planar import _cost

    for seed in range(5):
        rng = np.random.default_rng(seed)
        c1, h1, t1, _ = _scene(rng, 100, 0.4, 1.0, noise_deg=0.05)
        c2, h2, _, _ = _scene(rng, 130, -1.2, -2.0, noise_deg=0.05)
        flip = np.arange(130) < 45
        c2[flip], h2[flip] = -c2[flip], -h2[flip]
        c, h = np.vstack([c1, c2]), np.vstack([h1, h2])
        thr = np.sin(np.deg2rad(1.0))
        plain = _cost(np.array([0.4, -1.2]), np.array([1.0, -2.0]), c, h, thr)[0]
        assert plain[1] < plain[0]  # the wrong model is cheaper without cheirality
        e = estimate_planar(c, h, np.random.default_rng(seed))
        assert _angle_deg(e.t, t1) < 1.0 and abs(e.theta - 0.4) < 0.01, seed
        assert e.front_share > 0.9 and 95 <= e.inlier_count <= 115, (seed, e.inlier_count)


def _tilted(rng, n, tilt_deg, noise_deg=0.1, outliers=0.2):
    """A panorama pair whose current camera is pitched and rolled by ``tilt_deg``: the
    bearings and the true unit direction home in that camera's frame."""
    from topo_nav.core.rotations import rotation_from_rpy

    c, h, t, inlier = _scene(rng, n, 0.7, 2.0, noise_deg=noise_deg, outliers=outliers)
    tilt = rotation_from_rpy(np.deg2rad(tilt_deg), -np.deg2rad(tilt_deg), 0.0).T
    return c @ tilt.T, h, tilt @ t, inlier


@pytest.mark.parametrize("tilt_deg", [0.5, 3.0])
def test_unlevel_refinement_frees_the_upright_pose_of_a_tilt(tilt_deg):
    """At 3 degrees of roll and pitch the upright model's direction is off by degrees;
    refined with all five degrees of freedom it is within a fraction of one, on the
    upright pose's side, with the true matches as inliers. Half a degree of tilt is
    already worth the three extra parameters."""
    errors = {"upright": [], "refined": []}
    for seed in range(5):
        rng = np.random.default_rng(seed)
        c, h, t_true, inlier = _tilted(rng, 300, tilt_deg)
        e = estimate_planar(c, h, np.random.default_rng(seed))
        R, t, fit = unlevel_refinement(e, c, h, np.random.default_rng(seed))
        assert np.linalg.det(R) == pytest.approx(1.0) and np.linalg.norm(t) == pytest.approx(1.0)
        assert t @ e.t > 0
        assert fit[inlier].mean() > 0.95 and fit[~inlier].mean() < 0.1
        errors["upright"].append(_angle_deg(e.t, t_true))
        errors["refined"].append(_angle_deg(t, t_true))
    upright, refined = (float(np.median(v)) for v in errors.values())
    # measured (medians of 5): 0.05 against 0.35 at half a degree, 0.05 against 7.3 at 3
    assert refined < 0.1 and refined < upright / 4


def test_unlevel_refinement_leaves_level_cameras_upright():
    """Level cameras: the full pose does not lower the loss by the 3/2 ln n that three
    more parameters must earn, so the upright pose stands."""
    kept = 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        c, h, _, _ = _tilted(rng, 300, 0.0)
        e = estimate_planar(c, h, np.random.default_rng(seed))
        kept += unlevel_refinement(e, c, h, np.random.default_rng(seed)) is None
    assert kept >= 9


def test_unlevel_refinement_keeps_the_upright_pose_with_too_few_matches():
    rng = np.random.default_rng(1)
    c, h, _, _ = _tilted(rng, 6, 3.0, outliers=0.0)
    e = estimate_planar(c, h, np.random.default_rng(1))
    assert unlevel_refinement(e, c, h, np.random.default_rng(1)) is None


def test_levelling_turns_a_tilted_pose_upright():
    from topo_nav.core.rotations import rotation_from_rpy

    rng = np.random.default_rng(3)
    for _ in range(20):
        roll, pitch = np.deg2rad(rng.uniform(-6.0, 6.0, 2))
        R = rotation_from_rpy(roll, pitch, rng.uniform(-np.pi, np.pi))
        t = rng.normal(size=3) * np.array([1.0, 1.0, 0.2])
        t /= np.linalg.norm(t)
        A, B = levelling(R, t)
        for M in (A, B):
            assert M.T @ M == pytest.approx(np.eye(3), abs=1e-12) and np.linalg.det(M) > 0
        upright = A @ R @ B.T
        assert upright[2] == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
        assert (A @ t)[2] == pytest.approx(0.0, abs=1e-12)
    assert levelling(np.eye(3), np.array([0.0, 0.05, 1.0]) / np.hypot(0.05, 1.0)) is None


def test_levelled_upright_search_finds_a_tilted_pair_from_its_pose():
    """Given the true pose of a pair tilted by 3 degrees, a fresh upright LO-MSAC in the
    frames that level it gives the direction within a fraction of a degree, where the
    upright search in the views' own frames is off by degrees; a move near the vertical
    cannot be levelled."""
    from topo_nav.core.rotations import rotation_from_rpy

    upright, levelled = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        c, h, t_true, _ = _tilted(rng, 300, 3.0)
        tilt = rotation_from_rpy(np.deg2rad(3.0), -np.deg2rad(3.0), 0.0).T
        R_true = tilt @ rotation_from_rpy(0.0, 0.0, 0.7)  # _tilted's yaw, then the tilt
        got = levelled_upright(R_true, t_true, c, h, np.random.default_rng(seed))
        assert got is not None and np.linalg.det(got[0]) == pytest.approx(1.0)
        levelled.append(_angle_deg(got[1], t_true))
        upright.append(_angle_deg(estimate_planar(c, h, np.random.default_rng(seed)).t, t_true))
    # measured: levelled 0.02-0.24 deg, upright 4.2-15.3
    assert max(levelled) < 0.5 and min(upright) > 2.0
    c, h, _, _ = _tilted(np.random.default_rng(0), 50, 0.0)
    up = np.array([0.0, 0.05, 1.0]) / np.hypot(0.05, 1.0)
    assert levelled_upright(np.eye(3), up, c, h, np.random.default_rng(0)) is None


def test_relevelling_finds_the_consensus_a_large_tilt_hides():
    """At 5 degrees of roll and pitch the upright LO-MSAC can settle on a wrong pose whose
    refinement stays wrong; levelling the pair by it and solving upright again finds the
    true matches, so every direction comes out within half a degree."""
    plain, relevelled = [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        c, h, t_true, inlier = _tilted(rng, 300, 5.0, noise_deg=0.3)
        e = estimate_planar(c, h, np.random.default_rng(seed))
        _, t0, _ = unlevel_refinement(e, c, h, np.random.default_rng(seed), rounds=0)
        _, t, fit = unlevel_refinement(e, c, h, np.random.default_rng(seed))
        plain.append(_angle_deg(t0, t_true))
        relevelled.append(_angle_deg(t, t_true))
        assert fit[inlier].mean() > 0.95 and fit[~inlier].mean() < 0.1
    # measured: without levelling 2 of 8 off by 18 and 51 degrees; with it at most 0.33
    assert max(plain) > 10.0 and max(relevelled) < 0.5


def test_a_levelling_round_that_finds_the_same_consensus_again_is_not_kept(monkeypatch):
    """At 1 degree of tilt the refined pose already holds every true match: a fresh upright
    search of the levelled pair finds that consensus again, a fraction of a percent
    cheaper at most, and the floor on a round's gain keeps the refined pose itself. Without
    the floor such rounds replace it (measured: 5 of 10); on the house stand-in two of them
    once turned a refused wrong answer into an unflagged one."""
    import topo_nav.core.unlevel as unlevel

    poses = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        c, h, _, _ = _tilted(rng, 300, 1.0)
        e = estimate_planar(c, h, np.random.default_rng(seed))
        pose = unlevel_refinement(e, c, h, np.random.default_rng(seed), rounds=0)
        assert pose is not None
        poses.append((pose, c, h, seed))

    def kept_as_is() -> int:
        return sum(
            unlevel._relevelled(pose, c, h, np.random.default_rng(seed), 1.0, 2) is pose
            for pose, c, h, seed in poses
        )

    assert kept_as_is() == 10
    monkeypatch.setattr(unlevel, "_MIN_GAIN", 0.0)
    assert kept_as_is() <= 7
