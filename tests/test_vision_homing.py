"""Homing from rendered images: sampling, projection, the closed loop end to end, flags."""

import json
import math

import numpy as np
import pytest

from topo_nav.cli import build_parser
from topo_nav.commands.sim import run_vision_homing, vision_plan
from topo_nav.core.bearings import planar_pair
from topo_nav.core.homing import HomingConfig, HomingController
from topo_nav.io.calibration import load_camera
from topo_nav.records import CycleRecord, EventRecord, WorldRecord
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.vision_homing import (
    FULL_STEP_ERROR_RAD,
    VisionTrialConfig,
    default_vision_config,
    homing_robot,
    run_vision_trial,
    sample_start_home,
)


def test_start_and_home_share_a_room_1_to_3_m_apart():
    world = make_world("apartment")
    rng = np.random.default_rng(0)
    for dim in (2, 3):
        config = VisionTrialConfig(robot=homing_robot(dim))
        for _ in range(200):
            start, home = sample_start_home(world, config, rng)
            assert 1.0 <= math.dist(start[:2], home[:2]) <= 3.0
            room = world.room_at(*home[:2])
            assert room == world.room_at(*start[:2]) and room != "corridor"
            turn = abs(math.remainder(start[3] - home[3], 2 * math.pi))
            assert turn >= math.pi / 6 - 1e-9
            if dim == 3:
                assert 0.6 <= start[2] <= 1.9 and 0.6 <= home[2] <= 1.9
            else:
                assert start[2] == home[2] == config.camera_height
            assert world.clearance(*start[:2]) >= 0.5


def test_planar_pair_projects_onto_the_floor_plane():
    b = np.array([[1.0, 0.0, 0.0], [0.6, 0.0, 0.8], [0.0, 0.1, 0.995]])
    c, h = planar_pair(b, b)  # the row near straight up is dropped from both
    assert c.shape == h.shape == (2, 2)
    assert np.allclose(c, [[1.0, 0.0], [1.0, 0.0]]) and np.array_equal(c, h)


@pytest.mark.parametrize(("dim", "radius"), [(2, 0.1), (3, 0.15)])
def test_homes_from_rendered_images(dim, radius):
    """A short closed loop on 256 x 128 panoramas reaches home and reports every cycle."""
    world = make_world("room")
    camera = load_camera("equirect:256x128")
    config = VisionTrialConfig(
        robot=homing_robot(dim), iterations=25, success_radius=radius, max_distance=1.5
    )
    controller = HomingController(
        HomingConfig(max_step=0.25, full_step_error_rad=FULL_STEP_ERROR_RAD)
    )
    records = []
    result = run_vision_trial(
        world, camera, controller, default_vision_config(camera, dim), config,
        np.random.default_rng(3), records.append,
    )  # fmt: skip
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    assert len(cycles) == 25
    assert cycles[0].distance_to_goal >= 1.0
    assert result.final_error < radius and result.iterations_to_success is not None
    assert result.inliers >= 20
    first = cycles[0]
    assert first.image_bgr.dtype == np.uint8 and first.image_bgr.shape[2] == 3  # BGR frame
    assert first.keypoints_px.shape[1] == 2 and len(first.matched_px) == first.inliers
    assert first.homing_vector.shape == (dim,) and first.step.shape == (dim,)
    kinds = [r.kind for r in records if isinstance(r, EventRecord)]
    assert kinds == ["trial_start", "trial_end"]


def _plan(*flags: str) -> dict:
    base = "sim homing --world room --image-size 192x96 --iterations 3 --trials 2 --seed 5"
    return vision_plan(build_parser().parse_args([*base.split(), "--json", *flags]))


def test_vision_summary_and_world_record():
    seen = []
    summary = run_vision_homing(_plan(), seen.append)
    assert summary["world"] == "room" and summary["trials"] == 2
    assert summary["success_radius"] == 0.1 and summary["features"] == 1000
    assert summary["features_counted"] == "max_keypoints_per_image"
    assert set(summary["matches"]) == {"median"} and set(summary["inliers"]) == {"median"}
    assert summary["matches"]["median"] >= summary["inliers"]["median"] > 0
    world = [r for r in seen if isinstance(r, WorldRecord)]
    assert len(world) == 1 and world[0].walls_xy.shape[1:] == (2, 2)
    assert world[0].wall_height == 2.5
    json.dumps(summary)


def test_vision_fisheye_3d_runs_and_defaults_follow_the_camera():
    plan = _plan("--camera", "fisheye150", "--dim", "3", "--trials", "1", "--iterations", "2")
    summary = run_vision_homing(plan)
    assert summary["dim"] == 3 and summary["camera"] == "fisheye150"
    assert summary["image_size"] == [192, 96]
    default = vision_plan(
        build_parser().parse_args("sim homing --world room --camera fisheye150".split())
    )
    assert default["size"] == [512, 384]  # a fisheye sensor is 4:3
    assert default["config"].robot.kinematics.kind == "holonomic"
    assert default["homing"].max_step == 0.25 and default["trials"] == 50


def test_a_sim_robot_moves_the_trial():
    """The trial drives SimRobot: its wall margin stops the steps, its noise is the views'."""
    world = make_world("room")
    camera = load_camera("equirect:128x64")
    records = []
    config = VisionTrialConfig(robot=homing_robot(2, noise_std=0.0), iterations=2)
    controller = HomingController(HomingConfig(max_step=0.25))
    run_vision_trial(
        world, camera, controller, default_vision_config(camera, 2), config,
        np.random.default_rng(1), records.append,
    )  # fmt: skip
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    assert cycles[0].pose[2] == config.camera_height  # the robot's truth, camera height
    step = cycles[0].step
    moved = math.dist(cycles[0].pose[:2], cycles[1].pose[:2])
    assert moved == pytest.approx(float(np.linalg.norm(step)))
