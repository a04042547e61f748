"""Homing from rendered images: sampling, projection, the closed loop end to end, flags."""

import argparse
import math

import numpy as np
import pytest

from topo_nav.core.bearings import planar_pair
from topo_nav.core.homing import HomingConfig, HomingController
from topo_nav.records import CycleRecord, EventRecord, WorldRecord
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.vision_homing import (
    FULL_STEP_ERROR_RAD,
    VisionTrialConfig,
    default_vision_config,
    make_camera,
    run_from_args,
    run_vision_trial,
    sample_start_home,
)


def test_start_and_home_share_a_room_1_to_3_m_apart():
    world = make_world("apartment")
    rng = np.random.default_rng(0)
    for dim in (2, 3):
        config = VisionTrialConfig(dim=dim)
        for _ in range(200):
            start, home = sample_start_home(world, config, rng)
            d = np.linalg.norm(start.position[:2] - home.position[:2])
            assert 1.0 <= d <= 3.0
            room = world.room_at(*home.position[:2])
            assert room == world.room_at(*start.position[:2]) and room != "corridor"
            turn = abs(math.remainder(start.yaw - home.yaw, 2 * math.pi))
            assert turn >= math.pi / 6 - 1e-9
            if dim == 3:
                assert 0.6 <= start.position[2] <= 1.9 and 0.6 <= home.position[2] <= 1.9
            assert world.clearance(*start.position[:2]) >= 0.5


def test_planar_pair_projects_onto_the_floor_plane():
    b = np.array([[1.0, 0.0, 0.0], [0.6, 0.0, 0.8], [0.0, 0.1, 0.995]])
    c, h = planar_pair(b, b)  # the row near straight up is dropped from both
    assert c.shape == h.shape == (2, 2)
    assert np.allclose(c, [[1.0, 0.0], [1.0, 0.0]]) and np.array_equal(c, h)


@pytest.mark.parametrize(("dim", "radius"), [(2, 0.1), (3, 0.15)])
def test_homes_from_rendered_images(dim, radius):
    """A short closed loop on 256 x 128 panoramas reaches home and reports every cycle."""
    world = make_world("room")
    camera = make_camera("equirect", 256, 128)
    config = VisionTrialConfig(dim=dim, iterations=25, success_radius=radius, max_distance=1.5)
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


def _args(**kw):
    base = dict(
        world="room", dim=2, camera="equirect", image_size="192x96", features=None,
        pairs="ring", weighting="linear", policy="adaptive", gain=None, max_step=None,
        kinematics="holonomic", iterations=3, trials=2, seed=5, noise_deg=0.0,
        outliers=0.0, success_radius=None, json=True, vision=True,
    )  # fmt: skip
    base.update(kw)
    return argparse.Namespace(**base)


def test_run_from_args_summary_and_world_record():
    seen = []
    summary = run_from_args(_args(), seen.append)
    assert summary["world"] == "room" and summary["trials"] == 2
    assert summary["success_radius"] == 0.1 and summary["features"] == 1000
    assert set(summary["matches"]) == {"median"} and set(summary["inliers"]) == {"median"}
    assert summary["matches"]["median"] >= summary["inliers"]["median"] > 0
    world = [r for r in seen if isinstance(r, WorldRecord)]
    assert len(world) == 1 and world[0].walls_xy.shape[1:] == (2, 2)
    assert world[0].wall_height == 2.5


def test_run_from_args_fisheye_3d_runs():
    summary = run_from_args(
        _args(camera="fisheye150", dim=3, image_size="128x96", trials=1, iterations=2)
    )
    assert summary["dim"] == 3 and summary["camera"] == "fisheye150"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"world": "paper2d"}, "--vision needs --world room or apartment"),
        ({"noise_deg": 1.0}, "--noise-deg applies to landmark worlds only"),
        ({"image_size": "big"}, "--image-size must look like WIDTHxHEIGHT"),
        ({"camera": "pinhole"}, "camera must be 'equirect' or 'fisheye150'"),
        ({"dim": 4}, "dim must be 2 or 3"),
        ({"dim": 2, "kinematics": "flyer"}, "flyer kinematics work in 3D only"),
    ],
)
def test_bad_flags_are_named(change, message):
    with pytest.raises(ValueError, match=message):
        run_from_args(_args(**change))
