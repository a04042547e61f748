"""Kinematics of the simulated robots: the unicycle's turn limit and drive, the ground
robot's default, and seeded wheel slip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topo_nav.sim.floorplan import make_world
from topo_nav.sim.kinematics import (
    BodyPose,
    KinematicsConfig,
    apply_step,
    slipped,
    unicycle_step,
)
from topo_nav.sim.robot import SimRobot, default_config
from topo_nav.vision.camera import Equirectangular


def test_unicycle_turns_at_most_its_limit_then_drives_what_is_left_ahead():
    pose = BodyPose(np.array([1.0, 2.0]), yaw=0.0)
    # Straight ahead: no turn, the full length.
    moved = unicycle_step(pose, [0.1, 0.0], 0.2)
    assert moved.yaw == 0.0 and np.allclose(moved.position, [1.1, 2.0])
    # 0.5 rad to the left with a 0.2 rad limit: turns 0.2, drives 0.1 cos(0.3).
    s = 0.1 * np.array([math.cos(0.5), math.sin(0.5)])
    moved = unicycle_step(pose, s, 0.2)
    assert moved.yaw == pytest.approx(0.2)
    d = 0.1 * math.cos(0.3)
    assert np.allclose(moved.position, [1.0 + d * math.cos(0.2), 2.0 + d * math.sin(0.2)])
    # Behind it: turns in place.
    moved = unicycle_step(pose, [-0.1, 0.0], 0.2)
    assert abs(moved.yaw) == pytest.approx(0.2) and np.allclose(moved.position, [1.0, 2.0])
    # ... unless it may reverse that far: straight back, or turning its back toward it.
    moved = unicycle_step(pose, [-0.1, 0.0], 0.2, reverse_within_m=0.25)
    assert moved.yaw == 0.0 and np.allclose(moved.position, [0.9, 2.0])
    s = 0.1 * np.array([-math.cos(0.5), -math.sin(0.5)])  # its opposite: 0.5 rad left
    moved = unicycle_step(pose, s, 0.2, reverse_within_m=0.25)
    assert moved.yaw == pytest.approx(0.2)
    back = -0.1 * math.cos(0.3)
    assert np.allclose(moved.position, [1.0 + back * math.cos(0.2), 2.0 + back * math.sin(0.2)])
    assert unicycle_step(pose, [-0.3, 0.0], 0.2, reverse_within_m=0.25).position[0] == 1.0
    # sim serve's base executes twists: it backs up however far it is told to.
    serve = KinematicsConfig("unicycle", reverse_within_m=math.inf)
    assert apply_step(pose, [-2.0, 0.0], serve).position == pytest.approx([-1.0, 2.0])
    with pytest.raises(ValueError, match="reverse_within_m"):
        KinematicsConfig("unicycle", reverse_within_m=math.nan)


def test_ground_robots_default_to_a_unicycle():
    cfg = default_config(2)
    assert cfg.kinematics.kind == "unicycle" and cfg.kinematics.wheel_slip == 0.0
    assert default_config(2, wheel_slip=0.1).kinematics.wheel_slip == 0.1
    assert default_config(3).kinematics.kind == "flyer"
    world = make_world("apartment")
    robot = SimRobot(world, Equirectangular(64, 32), (1.5, 1.5, 1.0, 0.0), cfg)
    robot.command(np.array([0.0, 0.1]))  # 90 degrees left: turns by the limit first
    assert robot.truth()[3] == pytest.approx(cfg.kinematics.max_turn_rad, abs=1e-9)


def _drive(seed: int | None, slip: float, n: int = 60) -> np.ndarray:
    cfg = KinematicsConfig("unicycle", 0.2, wheel_slip=slip)
    rng = None if seed is None else np.random.default_rng(seed)
    pose = BodyPose(np.zeros(2))
    out = []
    for k in range(n):
        pose = apply_step(pose, [0.1, 0.02 * math.sin(k)], cfg, rng)
        out.append([*pose.position, pose.yaw])
    return np.array(out)


def test_wheel_slip_is_seeded_and_reproducible():
    a, b, c = _drive(3, 0.2), _drive(3, 0.2), _drive(4, 0.2)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    exact = _drive(None, 0.0)
    assert np.abs(a - exact).max() > 1e-3
    # Slip 0 draws nothing: no generator needed, and one passed is left untouched.
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    assert np.array_equal(_drive(None, 0.0), exact)
    apply_step(BodyPose(np.zeros(2)), [0.1, 0.0], KinematicsConfig("unicycle", 0.2), rng)
    assert rng.bit_generator.state == state
    with pytest.raises(ValueError, match="needs a random generator"):
        _drive(None, 0.2)


def test_wheel_slip_shortens_the_distance_by_the_expected_fraction():
    rng = np.random.default_rng(6)
    pose = BodyPose(np.zeros(2), yaw=0.3)
    moved = unicycle_step(pose, [0.1, 0.0], 0.2)
    f = 0.1
    lengths, turns = [], []
    for _ in range(4000):
        s = slipped(pose, moved, f, rng)
        lengths.append(float(np.linalg.norm(s.position)))
        turns.append(s.yaw - pose.yaw)
    # E[1 - f |n|] = 1 - f sqrt(2 / pi); the slip never lengthens a step.
    assert np.mean(lengths) / 0.1 == pytest.approx(1 - f * math.sqrt(2 / math.pi), abs=0.003)
    assert max(lengths) <= 0.1 + 1e-12
    assert np.allclose(turns, 0.0)  # a straight step has no turn to scale
    turning = unicycle_step(pose, [0.0, 0.1], 0.2)
    t = [slipped(pose, turning, f, rng).yaw - pose.yaw for _ in range(4000)]
    assert np.mean(t) == pytest.approx(0.2, abs=0.002)
    assert np.std(t) == pytest.approx(0.2 * f, rel=0.05)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "unicycle", "wheel_slip": -0.1}, "wheel_slip must be a fraction"),
        ({"kind": "unicycle", "wheel_slip": 1.5}, "wheel_slip must be a fraction"),
        ({"kind": "flyer", "wheel_slip": 0.1}, "a flyer has no wheels"),
    ],
)
def test_wheel_slip_is_validated(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KinematicsConfig(**kwargs)
