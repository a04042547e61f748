"""A camera's direction policy (``vision.camera_direction.CameraDirection``): one place
that puts together the estimator, its "at home" test, the gate and the flags, which
``homing-vector``, the follower and the map's checks all ask."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.vision.camera import Equirectangular, Pinhole, fisheye150
from topo_nav.vision.camera_direction import CameraDirection, camera_answer
from topo_nav.vision.confidence import NoDirection, flags_for, gate_for
from topo_nav.vision.direction import DirectionConfig, best_method_for, estimate_home_direction
from topo_nav.vision.matching import ViewMatch, vision_config_for

PANORAMA = Equirectangular(1024, 512)
PINHOLE = Pinhole(640, 480, [[525, 0, 320], [0, 525, 240], [0, 0, 1]])


@pytest.mark.parametrize("camera", [PANORAMA, PINHOLE, fisheye150(640, 480)])
@pytest.mark.parametrize("planar", [True, False])
def test_a_cameras_policy_is_its_measured_estimator_gate_and_flags(camera, planar):
    policy = CameraDirection.for_camera(camera, planar=planar)
    assert policy.method == best_method_for(camera, planar)
    assert policy.gate is gate_for(camera) and policy.flags is flags_for(camera)
    assert policy.config == DirectionConfig()  # no features named: the 0.1 deg at home
    assert CameraDirection.for_camera(camera, method="epipolar").method == "epipolar"


def test_xfeats_at_home_test_sits_at_the_tiles_pixel():
    # 1.2 central pixels of the 1024 x 512 panorama's tiles, capped at 0.4 deg; RootSIFT's
    # sub-pixel keypoints keep the default
    xfeat = CameraDirection.for_camera(PANORAMA, vision_config_for(PANORAMA))
    assert xfeat.config.at_home_deg == pytest.approx(0.4)
    small = Equirectangular(512, 256)  # rendered worlds of this size keep RootSIFT
    assert vision_config_for(small).features.detector != "xfeat"
    assert CameraDirection.for_camera(small, vision_config_for(small)).config.at_home_deg == 0.1


def _match(rng: np.random.Generator, n: int = 120) -> ViewMatch:
    """Two panoramas 0.6 m apart seeing points 2-4 m away all round; every pair an inlier."""
    a = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(2.0, 4.0, n)
    points = np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(-1.0, 1.5, n)]
    views = []
    for position in (np.array([0.6, 0.0, 0.0]), np.zeros(3)):
        d = points - position
        unit = d / np.linalg.norm(d, axis=1, keepdims=True)
        views.append(Snapshot(np.zeros((n, 2)), unit, np.zeros((n, 32), np.uint8)))
    pairs = np.c_[np.arange(n), np.arange(n)]
    return ViewMatch(views[0], views[1], pairs, np.ones(n, bool), planar=True)


def test_the_policy_estimates_as_the_estimator_it_names():
    match = _match(np.random.default_rng(3))
    vision = vision_config_for(PANORAMA)
    policy = CameraDirection.for_camera(PANORAMA, vision)
    got = policy.estimate(match, np.random.default_rng(5))
    want = estimate_home_direction(
        match, policy.method, np.random.default_rng(5), policy.config,
        gate_for(PANORAMA), flags_for(PANORAMA),
    )  # fmt: skip
    assert np.array_equal(got.vector, want.vector)
    assert got.vector[0] < -0.99  # home lies 0.6 m behind along -x
    same = camera_answer(match, PANORAMA, vision, np.random.default_rng(5))
    assert np.array_equal(same.vector, got.vector)


def test_a_policy_refuses_what_its_gate_refuses():
    match = _match(np.random.default_rng(3))
    policy = CameraDirection.for_camera(PANORAMA)
    strict = dataclasses.replace(policy.gate, min_inliers=1000)
    with pytest.raises(NoDirection, match="not confident enough"):
        dataclasses.replace(policy, gate=strict).estimate(match, np.random.default_rng(0))
    free = dataclasses.replace(policy, gate=None, flags=None)
    assert free.estimate(match, np.random.default_rng(0)).confidence.flags == ()


@pytest.mark.parametrize("method", ["planar-2pt", "planar-2pt-refined"])
def test_the_upright_solvers_count_inliers_within_the_configured_threshold(method):
    # bearings off by up to 0.5 deg: a 0.2 deg threshold keeps fewer of them than 1 deg
    match = _match(np.random.default_rng(3))
    rng = np.random.default_rng(8)
    noisy = match.current.bearings + rng.uniform(-1, 1, match.current.bearings.shape) * 0.006
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    match = dataclasses.replace(match, current=dataclasses.replace(match.current, bearings=noisy))
    counts = [
        estimate_home_direction(
            match, method, np.random.default_rng(0), DirectionConfig(threshold_deg=deg), gate=None
        ).inliers
        for deg in (0.2, 1.0)
    ]
    assert counts[0] < 0.8 * counts[1] and counts[1] >= 110
    with pytest.raises(ValueError, match="threshold_deg must be a positive number"):
        DirectionConfig(threshold_deg=0.0)
