"""Home-direction estimators: refined and five-point poses on synthetic two-view scenes."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.core.bearings import rotation_from_rpy
from topo_nav.vision.camera import Equirectangular, Pinhole, fisheye150
from topo_nav.vision.direction import (
    METHODS,
    best_method_for,
    estimate_home_direction,
    five_point_pose,
    refine_pose,
    refined_pose,
)
from topo_nav.vision.matching import ViewMatch


def scene(rng: np.random.Generator, n: int = 150, noise_deg: float = 0.05, sideways: bool = True):
    """Body-frame bearings of points ahead (a 60-degree cone), current and home views.

    Returns current, home, the true unit direction to home (current body frame), R.
    """
    pts = np.c_[rng.uniform(3, 6, n), rng.uniform(-1.7, 1.7, n), rng.uniform(-1.2, 1.2, n)]
    R = rotation_from_rpy(*rng.normal(0, 0.08, 3))  # current_from_home
    t = np.array([0.1, 0.5, 0.05]) if sideways else np.array([0.5, 0.1, 0.0])
    cur = pts @ R.T + t
    home = pts

    def unit(v):
        v = v + rng.normal(0, np.deg2rad(noise_deg), v.shape) * np.linalg.norm(
            v, axis=1, keepdims=True
        )
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    return unit(cur), unit(home), t / np.linalg.norm(t), R


def angle_deg(a, b) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def test_refined_pose_recovers_a_sideways_motion() -> None:
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(5):
        c, h, truth, _ = scene(rng)
        _, t = refined_pose(c, h)
        errors.append(angle_deg(t, truth))
    assert np.median(errors) < 3.0


def test_refine_pose_lowers_the_cost_and_keeps_a_good_pose() -> None:
    rng = np.random.default_rng(1)
    c, h, truth, R = scene(rng)
    start = (R @ rotation_from_rpy(0.02, -0.02, 0.03), truth + np.array([0.1, -0.1, 0.1]))
    *_, f0 = refine_pose(*start, c, h, iterations=0)
    R1, t1, f1 = refine_pose(*start, c, h)
    assert f1 < f0
    assert min(angle_deg(t1, truth), angle_deg(-t1, truth)) < 2.0
    assert np.degrees(np.arccos((np.trace(R1.T @ R) - 1) / 2)) < 0.5


def test_five_point_with_outliers() -> None:
    rng = np.random.default_rng(2)
    c, h, truth, _ = scene(rng, n=200)
    bad = rng.random(len(c)) < 0.3
    h = h.copy()
    h[bad] = h[rng.permutation(np.flatnonzero(bad))]  # 30% wrong correspondences
    _, t, mask = five_point_pose(c, h, np.random.default_rng(0))
    assert angle_deg(t, truth) < 3.0
    assert np.mean(mask[~bad]) > 0.8 and np.mean(mask[bad]) < 0.1
    with pytest.raises(ValueError, match="at least 6 matches ahead"):
        five_point_pose(-c[:10], -h[:10], rng)  # everything behind the camera


def view_match(c, h) -> ViewMatch:
    n = len(c)
    idx = np.arange(n)
    return ViewMatch(idx, idx, c, h, np.zeros((n, 2)), np.zeros((n, 2)), n, n)


def test_estimate_home_direction_dispatches_every_method() -> None:
    rng = np.random.default_rng(3)
    c, h, truth, _ = scene(rng, sideways=False)
    vm = view_match(c, h)
    for m in METHODS:
        v = estimate_home_direction(vm, m, np.random.default_rng(0))
        assert v.shape == (3,) and np.linalg.norm(v) == pytest.approx(1.0)
        if m in ("epipolar-refined", "five-point"):
            assert angle_deg(v, truth) < 3.0
    with pytest.raises(ValueError, match="method must be one of"):
        estimate_home_direction(vm, "compass")
    with pytest.raises(ValueError, match="at least 8 inliers"):
        estimate_home_direction(view_match(c[:5], h[:5]), "epipolar-refined")


def test_best_method_for_each_camera() -> None:
    assert best_method_for(Equirectangular(64, 32)) == "epipolar"
    assert best_method_for(fisheye150(64, 48)) == "five-point"
    assert best_method_for(Pinhole(64, 48, [[50, 0, 32], [0, 50, 24], [0, 0, 1]])) == "five-point"
