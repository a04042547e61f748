"""The Robot protocol and SimRobot: rendering, kinematics, walls and doors, odometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topo_nav.navigation.robot import Observation, check_step
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.kinematics import KinematicsConfig
from topo_nav.sim.robot import SimRobot, SimRobotConfig, default_config
from topo_nav.vision.camera import Equirectangular

CAM = Equirectangular(64, 32)


def robot(pose=(2.5, 6.25, 1.0, 0.0), dim=2, world=None, **kw) -> SimRobot:
    cfg = default_config(dim) if not kw else SimRobotConfig(dim=dim, **kw)
    return SimRobot(world or make_world("apartment"), CAM, pose, cfg, np.random.default_rng(0))


def test_observe_renders_the_camera_view_and_time_advances_per_command():
    r = robot()
    obs = r.observe()
    assert obs.image.shape == (32, 64, 3) and obs.image.dtype == np.uint8
    assert obs.stamp == 0.0
    r.command(np.array([0.1, 0.0]))
    r.command(np.array([0.1, 0.0]))
    second = r.observe()
    assert second.stamp == pytest.approx(0.2)
    # Noise and exposure jitter: two views from one place are never pixel-identical.
    again = r.observe()
    assert np.any(again.image != second.image)


def test_unicycle_turns_toward_the_step_then_drives():
    r = robot()
    r.command(np.array([0.2, 0.0]))
    x, y, z, yaw = r.truth()
    assert (x, y, z, yaw) == pytest.approx((2.7, 6.25, 1.0, 0.0))
    r.command(np.array([0.0, 0.2]))  # 90 degrees left: turns 45 degrees, drives cos(45)
    x2, y2, _, yaw2 = r.truth()
    assert yaw2 == pytest.approx(math.pi / 4)
    assert math.hypot(x2 - x, y2 - y) == pytest.approx(0.2 * math.cos(math.pi / 4))


def test_walls_stop_motion_short_of_them():
    # Living room spans y in [4.5, 8]: drive north into its wall at y = 8.
    r = robot(pose=(1.0, 7.5, 1.0, math.pi / 2))
    for _ in range(10):
        r.command(np.array([0.3, 0.0]))
    x, y, _, _ = r.truth()
    assert y < 8.0 - 0.1 + 1e-9
    assert y > 7.5
    assert r.collisions >= 1
    assert r.world.room_at(x, y) == "living"


def test_a_closed_door_blocks_and_an_open_one_lets_through():
    start = (4.5, 6.25, 1.0, 0.0)  # just west of the living_kitchen door at x = 5
    closed = robot(pose=start, world=make_world("apartment", closed_doors=("living_kitchen",)))
    opened = robot(pose=start)
    for _ in range(6):
        closed.command(np.array([0.2, 0.0]))
        opened.command(np.array([0.2, 0.0]))
    assert closed.truth()[0] < 5.0
    assert opened.truth()[0] > 5.5
    assert opened.world.room_at(*opened.truth()[:2]) == "kitchen"


def test_flying_robot_climbs_and_stays_below_the_ceiling():
    r = robot(pose=(2.5, 6.25, 1.0, 0.0), dim=3)
    assert r.dim == 3
    r.command(np.array([0.0, 0.0, 0.5]))
    assert r.truth()[2] == pytest.approx(1.5)
    for _ in range(10):
        r.command(np.array([0.0, 0.0, 0.5]))
    assert r.truth()[2] == pytest.approx(r.world.wall_height - r.config.height_margin)
    with pytest.raises(ValueError, match=r"step must have shape \(3,\)"):
        r.command(np.array([0.1, 0.0]))


def test_odometry_drifts_but_follows_the_motion():
    r = robot(pose=(1.0, 6.0, 1.0, 0.0))
    for i in range(20):
        r.command(np.array([0.1, 0.05 * math.sin(i)]))
    truth = np.array(r.truth())
    odom = np.array(r.odometry())
    travelled = sum(math.dist(a[:2], b[:2]) for a, b in zip(r.path[:-1], r.path[1:], strict=True))
    assert len(r.path) == 21
    assert 0 < np.linalg.norm(odom[:2] - truth[:2]) < 0.1 * travelled


def test_a_turn_on_the_spot_is_capped_and_wrapped_and_odometry_can_be_exact():
    r = robot(
        pose=(2.5, 6.25, 1.0, 3.0), kinematics=KinematicsConfig("holonomic"), odometry_noise=0.0
    )
    r.command(np.array([0.1, 0.0]), turn_rad=0.2)
    x, y, z, yaw = r.truth()
    assert (x, y, z) == pytest.approx((2.5 + 0.1 * math.cos(3.0), 6.25 + 0.1 * math.sin(3.0), 1.0))
    assert yaw == pytest.approx(3.2 - 2 * math.pi)  # wrapped into [-pi, pi]
    r.command(np.zeros(2), turn_rad=-2.0)  # capped at max_turn_rad = pi / 4
    assert r.truth()[3] == pytest.approx(3.2 - math.pi / 4)  # back across the seam
    assert r.odometry() == r.truth()
    with pytest.raises(ValueError, match="turn_rad must be a finite number"):
        r.command(np.zeros(2), turn_rad=math.nan)


def test_holonomic_ground_robot_keeps_its_heading():
    r = robot(kinematics=KinematicsConfig("holonomic"))
    r.command(np.array([0.0, 0.2]))
    assert r.truth() == pytest.approx((2.5, 6.45, 1.0, 0.0))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dim": 4}, "dim must be 2 or 3"),
        ({"dim": 3, "kinematics": KinematicsConfig("unicycle")}, "unicycle kinematics work in"),
        ({"dt": 0.0}, "dt must be a positive number"),
        ({"exposure_range": (1.2, 1.0)}, "exposure_range must be 0 < lo <= hi"),
        ({"exposure_range": (0.0, 1.0)}, "exposure_range must be 0 < lo <= hi"),
    ],
)
def test_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SimRobotConfig(**kwargs)


def test_bad_start_pose_and_step_and_image():
    with pytest.raises(ValueError, match=r"pose must be finite \(x, y, z, yaw\)"):
        robot(pose=(1.0, 2.0, 0.0))
    with pytest.raises(ValueError, match="step holds non-finite values"):
        check_step([np.nan, 0.0], 2)
    with pytest.raises(ValueError, match="image must be a uint8 array"):
        Observation(np.zeros((4, 4, 3)), 0.0)
