"""The paper's landmark worlds, kinematics, and the trial loop and its summary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topo_nav.core.homing import ALVController, HomingConfig, HomingController
from topo_nav.records import CycleRecord, EventRecord, WorldRecord
from topo_nav.sim.kinematics import BodyPose, KinematicsConfig, apply_step
from topo_nav.sim.landmarks import (
    add_bearing_noise,
    body_bearings,
    make_world,
    sample_pose,
    wrong_correspondences,
)
from topo_nav.sim.trials import (
    LandmarkTrialConfig,
    TrialResult,
    format_table,
    iterations_to_success,
    run_landmark_trials,
    summarise_trials,
)


@pytest.mark.parametrize(("name", "dim"), [("paper2d", 2), ("paper3d", 3)])
def test_landmarks_lie_on_the_walls_and_poses_inside(name, dim):
    rng = np.random.default_rng(0)
    w = make_world(name, rng, scale=10.0, n_landmarks=800)
    assert w.landmarks.shape == (800, dim) and w.dim == dim
    on_wall = np.isclose(np.abs(w.landmarks), 5.0).sum(axis=1)
    assert np.all(on_wall >= 1) and np.all(np.abs(w.landmarks) <= 5.0)
    counts = np.bincount(np.argmax(np.abs(w.landmarks), axis=1), minlength=dim)
    assert counts.min() > 800 / dim * 0.8  # walls / faces equally covered
    for _ in range(50):
        home = sample_pose(w, rng, tilt_rad=0.1)
        start = sample_pose(w, rng, avoid_yaw=home.yaw)
        assert np.all(np.abs(home.position) <= 4.0)
        gap = abs((start.yaw - home.yaw + math.pi) % (2 * math.pi) - math.pi)
        assert gap >= math.radians(10) - 1e-12


def test_make_world_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="landmark world must be one of"):
        make_world("paper4d", rng)
    with pytest.raises(ValueError, match="scale must be a positive number"):
        make_world("paper2d", rng, scale=-1.0)


def test_body_bearings_are_in_the_robot_frame():
    w = make_world("paper3d", np.random.default_rng(1), scale=2.0, n_landmarks=50)
    pose = BodyPose(np.array([0.1, -0.2, 0.3]), yaw=0.7, pitch=0.1, roll=-0.2)
    b = body_bearings(w, pose, np.arange(50))
    world = b @ pose.world_from_body().T
    rel = w.landmarks - pose.position
    np.testing.assert_allclose(world, rel / np.linalg.norm(rel, axis=1, keepdims=True))


@pytest.mark.parametrize("dim", [2, 3])
def test_bearing_noise_has_the_requested_spread(dim):
    rng = np.random.default_rng(2)
    b = rng.normal(size=(20000, dim))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    noisy = add_bearing_noise(b, math.radians(1.0), rng)
    angle = np.arccos(np.clip(np.sum(b * noisy, axis=1), -1, 1))
    # RMS angle is sigma * sqrt(d - 1) (one or two tangent directions).
    assert np.sqrt(np.mean(angle**2)) == pytest.approx(
        math.radians(1.0) * math.sqrt(dim - 1), rel=0.03
    )


def test_wrong_correspondences_are_never_right():
    rng = np.random.default_rng(3)
    ids = rng.choice(100, size=5000)
    out = wrong_correspondences(ids, 0.3, 100, rng)
    wrong = out != ids
    assert wrong.mean() == pytest.approx(0.3, abs=0.02)
    assert out.min() >= 0 and out.max() < 100


def test_holonomic_and_unicycle_kinematics():
    pose = BodyPose(np.zeros(2), yaw=math.pi / 2)
    moved = apply_step(pose, [1.0, 0.0], KinematicsConfig("holonomic"))
    np.testing.assert_allclose(moved.position, [0.0, 1.0], atol=1e-12)
    assert moved.yaw == pose.yaw
    uni = KinematicsConfig("unicycle", max_turn_rad=math.pi / 4)
    # Straight ahead: drives the full length.
    np.testing.assert_allclose(apply_step(pose, [2.0, 0.0], uni).position, [0.0, 2.0], atol=1e-12)
    # Straight behind: turns 45 degrees and does not move (cos of 135 degrees < 0).
    back = apply_step(pose, [-1.0, 0.0], uni)
    assert back.yaw == pytest.approx(math.pi / 2 + math.pi / 4)
    np.testing.assert_allclose(back.position, 0.0, atol=1e-12)
    # 60 degrees left: turns 45, drives cos(15 deg).
    side = apply_step(BodyPose(np.zeros(2)), [math.cos(math.pi / 3), math.sin(math.pi / 3)], uni)
    assert np.linalg.norm(side.position) == pytest.approx(math.cos(math.pi / 12))
    with pytest.raises(ValueError, match="unicycle kinematics work in 2D only"):
        uni.check_dim(3)


def test_flyer_translates_holonomically_and_yaws_toward_motion():
    fly = KinematicsConfig("flyer", max_turn_rad=0.5)
    pose = BodyPose(np.zeros(3), yaw=0.0)
    moved = apply_step(pose, [0.0, 1.0, 1.0], fly)
    np.testing.assert_allclose(moved.position, [0.0, 1.0, 1.0], atol=1e-12)
    assert moved.yaw == pytest.approx(0.5)


def test_iterations_to_success():
    assert iterations_to_success([5, 3, 0.5, 2, 0.4, 0.3], 1.0) == 4
    assert iterations_to_success([0.5, 0.4], 1.0) == 0
    assert iterations_to_success([5, 0.5, 2], 1.0) is None


def test_summary_fields_and_table():
    results = [TrialResult(0.5, 10), TrialResult(0.2, 20), TrialResult(3.0, None)]
    s = summarise_trials(
        results, world="paper2d", dim=2, features=3, features_counted="landmarks_per_cycle",
        iterations=50, success_radius=1.0, seed=7,
    )  # fmt: skip
    assert s["success_rate"] == pytest.approx(2 / 3)
    assert s["final_error"]["median"] == 0.5 and s["final_error"]["max"] == 3.0
    assert s["iterations_to_success"] == {"median": 15.0, "max": 20}
    assert "matches" not in s
    vision = [TrialResult(0.05, 3, matches=200, inliers=150), TrialResult(0.3, None, 100, 40)]
    v = summarise_trials(
        vision, world="room", dim=2, features=1000, features_counted="max_keypoints_per_image",
        iterations=60, success_radius=0.1, seed=0,
    )  # fmt: skip
    assert v["matches"] == {"median": 150.0} and v["inliers"] == {"median": 95.0}
    table = format_table(v)
    assert "inliers median" in table and "50.0%" in table
    assert "max keypoints per image       1000" in table.splitlines()
    assert "landmarks per cycle           3" in format_table(s).splitlines()
    with pytest.raises(ValueError, match=r"features_counted must be one of .* got 'per_image'"):
        summarise_trials(
            vision, world="room", dim=2, features=1000, features_counted="per_image",
            iterations=60, success_radius=0.1, seed=0,
        )  # fmt: skip


@pytest.mark.parametrize(("name", "features"), [("paper2d", 3), ("paper3d", 4)])
def test_seeded_convergence_and_records(name, features):
    w = make_world(name, np.random.default_rng(4), scale=100.0)
    ctl = HomingController(HomingConfig(max_step=5.0))
    cfg = LandmarkTrialConfig(features=features, iterations=50, success_radius=1.0)
    seen = []
    results = run_landmark_trials(w, ctl, cfg, trials=12, seed=4, observer=seen.append)
    errors = np.array([r.final_error for r in results])
    assert np.mean(errors < 1.0) >= 11 / 12 and np.median(errors) < 0.2
    assert isinstance(seen[0], WorldRecord) and seen[0].landmarks.shape == (800, w.dim)
    cycles = [r for r in seen if isinstance(r, CycleRecord)]
    events = [r.kind for r in seen if isinstance(r, EventRecord)]
    assert len(cycles) == 12 * 50 and events.count("trial_start") == events.count("trial_end") == 12
    assert cycles[-1].stamp == 12 * 50 - 1 and cycles[0].landmark_ids.shape == (features,)
    assert cycles[0].bearings.shape == (features, w.dim)


@pytest.mark.parametrize("make", [HomingController, ALVController])
def test_default_controllers_are_scale_free(make):
    """The default config sets no length: in a world of side 1, 20, 100 or 10,000 the
    same seeded run converges alike, errors in proportion to the side."""
    relative, iterations = [], []
    for scale in (1.0, 20.0, 100.0, 10000.0):
        w = make_world("paper2d", np.random.default_rng(5), scale=scale)
        results = run_landmark_trials(w, make(), LandmarkTrialConfig(features=3), 6, 5)
        relative.append([r.final_error / scale for r in results])
        iterations.append([r.iterations_to_success for r in results])
    for rel, its in zip(relative[1:], iterations[1:], strict=True):
        np.testing.assert_allclose(rel, relative[0], rtol=1e-6, atol=1e-12)
        assert its == iterations[0]
    if make is HomingController:  # every run ends within a hundredth of the side
        assert max(relative[0]) < 0.01 and None not in iterations[0]


def test_records_show_wrong_correspondences():
    w = make_world("paper2d", np.random.default_rng(6), scale=100.0)
    ctl = HomingController(HomingConfig(max_step=5.0))
    cfg = LandmarkTrialConfig(features=10, iterations=20, outliers=0.3)
    seen = []
    run_landmark_trials(w, ctl, cfg, trials=2, seed=6, observer=seen.append)
    cycles = [r for r in seen if isinstance(r, CycleRecord)]
    right = np.array([r.inliers for r in cycles]) / 10
    assert all(r.matches == 10 for r in cycles)
    assert right.mean() == pytest.approx(0.7, abs=0.07)
