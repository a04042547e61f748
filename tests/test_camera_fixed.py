"""Matches of things fixed to the camera (topo_nav.core.camera_fixed) and their place in
``match_snapshots``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from topo_nav.core.camera_fixed import MIN_STILL, fixed_to_camera, still_matches
from topo_nav.core.epipolar import reject_outliers
from topo_nav.core.planar import planar_pose
from topo_nav.core.snapshot import Snapshot
from topo_nav.vision.features import FeatureConfig
from topo_nav.vision.matching import VisionConfig, match_snapshots

SETTINGS = dict(threshold_deg=1.0, planar=True, max_iterations=2000)


def _unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _scene(rng, n, theta, phi, baseline=1.0):
    """Bearings (current, home) of ``n`` points around a robot that turned by ``theta``
    and moved along ``phi``."""
    P_h = rng.normal(size=(n, 3)) * np.array([4.0, 4.0, 1.0])
    R, t = planar_pose(theta, phi)
    return _unit(P_h @ R.T + baseline * t), _unit(P_h)


def _body(rng, n, jitter_deg=0.1):
    """Bearings of ``n`` points fixed to the camera, below the horizon, found again a
    little off (a keypoint a pixel away)."""
    b = _unit(rng.normal(size=(n, 3)) * np.array([1.0, 1.0, 0.3]) - np.array([0, 0, 0.8]))
    return _unit(b + rng.normal(size=b.shape) * np.radians(jitter_deg)), b


def _check(c, h, seed=0):
    rng = np.random.default_rng(seed)
    return fixed_to_camera(c, h, reject_outliers(c, h, rng, **SETTINGS), rng, **SETTINGS)


@pytest.mark.parametrize("seed", range(5))
def test_a_body_that_outvotes_the_scene_is_found_and_its_matches_dropped(seed):
    rng = np.random.default_rng(seed)
    cs, hs = _scene(rng, 60, theta=np.radians(40.0), phi=np.radians(70.0))
    cb, hb = _body(rng, 90)
    c, h = np.vstack([cs, cb]), np.vstack([hs, hb])
    before = reject_outliers(c, h, np.random.default_rng(seed), **SETTINGS)
    assert before[60:].sum() >= 80  # the body outvotes the turned scene: "no turn" wins
    fixed, inliers = _check(c, h, seed)
    assert fixed[60:].all() and not fixed[:60].any()
    assert inliers[:60].sum() >= 57 and not inliers[60:].any()


def test_two_views_from_one_place_keep_their_still_matches():
    rng = np.random.default_rng(3)
    h = _unit(rng.normal(size=(300, 3)))
    c = _unit(h + rng.normal(size=h.shape) * np.radians(0.2))  # found again a pixel off
    junk = rng.permutation(300)[:60]
    c[junk] = _unit(rng.normal(size=(60, 3)))  # and false matches
    fixed, inliers = _check(c, h)
    assert not fixed.any()
    assert np.array_equal(inliers, reject_outliers(c, h, np.random.default_rng(0), **SETTINGS))


def test_far_points_of_views_that_did_not_turn_fit_the_move_and_stay():
    rng = np.random.default_rng(4)
    cs, hs = _scene(rng, 80, theta=0.0, phi=np.radians(30.0), baseline=0.3)
    far = _unit(rng.normal(size=(40, 3)))  # at infinity: the same bearing from both poses
    c, h = np.vstack([cs, far]), np.vstack([hs, far])
    assert still_matches(c, h)[80:].all()
    fixed, _ = _check(c, h)
    assert not fixed.any()


def test_fewer_still_matches_than_the_minimum_leave_the_mask_and_the_generator_alone():
    rng = np.random.default_rng(5)
    cs, hs = _scene(rng, 60, theta=np.radians(40.0), phi=0.3)
    cb, hb = _body(rng, MIN_STILL - 1)
    c, h = np.vstack([cs, cb]), np.vstack([hs, hb])
    mask = reject_outliers(c, h, np.random.default_rng(0), **SETTINGS)
    gen = np.random.default_rng(9)
    state = gen.bit_generator.state
    fixed, inliers = fixed_to_camera(c, h, mask, gen, **SETTINGS)
    assert not fixed.any() and inliers is mask
    assert gen.bit_generator.state == state


def _views(seed):
    """Two snapshots whose features match one to one: a turned scene and a body."""
    rng = np.random.default_rng(seed)
    cs, hs = _scene(rng, 60, theta=np.radians(-50.0), phi=np.radians(20.0))
    cb, hb = _body(rng, 90)
    c, h = np.vstack([cs, cb]), np.vstack([hs, hb])
    desc = rng.integers(0, 256, size=(len(c), 32), dtype=np.uint8)  # ORB-like, distinct
    px = np.zeros((len(c), 2))
    return Snapshot(px, c, desc), Snapshot(px, h, desc)


def test_match_snapshots_drops_a_bodys_matches_unless_told_not_to():
    current, home = _views(1)
    vision = VisionConfig(FeatureConfig(detector="orb"), planar=True)
    m = match_snapshots(current, home, np.random.default_rng(0), vision)
    assert m.matches == 60 and m.inliers >= 57
    assert (m.pairs[:, 0] < 60).all()
    kept = dataclasses.replace(vision, drop_camera_fixed=False)
    m = match_snapshots(current, home, np.random.default_rng(0), kept)
    assert m.matches == 150 and m.inlier_mask[m.pairs[:, 0] >= 60].sum() >= 80


def test_the_check_leaves_the_callers_random_stream_as_it_was():
    current, home = _views(2)
    vision = VisionConfig(FeatureConfig(detector="orb"), planar=True)
    streams = []
    for drop in (True, False):
        rng = np.random.default_rng(0)
        match_snapshots(current, home, rng, dataclasses.replace(vision, drop_camera_fixed=drop))
        streams.append(rng.random())
    assert streams[0] == streams[1]
