"""Conditions between teach and repeat: each changes what it should and nothing else,
deterministically for a seed, and frames stay BGR uint8."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.sim.conditioned_robot import ConditionedRobot
from topo_nav.sim.conditions import (
    NAMES,
    Box,
    ConditionedView,
    Conditions,
    exposure_lag,
    motion_blur,
    project,
)
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.render import render
from topo_nav.sim.robot import SimRobot
from topo_nav.vision.camera import Equirectangular

CAM = Equirectangular(128, 64)
POSE = (2.5, 6.0, 1.0, 0.3)


@pytest.fixture(scope="module")
def world():
    return make_world("apartment")


def _frame(world, names, seed=0, t=1.0, previous=None, pose=POSE):
    view = ConditionedView(world, CAM, Conditions(names, seed=seed))
    return view, view.frame(pose, t, np.random.default_rng(5), 0.0, (1.0, 1.0), previous)


def test_names_are_checked_and_seeded():
    with pytest.raises(ValueError, match="unknown condition 'nigth'"):
        Conditions(("nigth",))
    with pytest.raises(ValueError, match="named twice"):
        Conditions(("dim", "dim"))
    assert "dim" in Conditions("dim") and not Conditions()
    a, b = Conditions(("people",), 1).rng("people"), Conditions(("people",), 2).rng("people")
    assert a.random() != b.random()


def test_no_condition_is_the_sim_robot_frame(world):
    robot = SimRobot(world, CAM, POSE, rng=np.random.default_rng(3))
    plain = robot.observe().image
    wrapped = ConditionedRobot(
        SimRobot(world, CAM, POSE, rng=np.random.default_rng(3)), Conditions()
    )
    np.testing.assert_array_equal(wrapped.observe().image, plain)


def test_shader_sees_the_points_each_pixel_shows(world):
    seen = {}

    def keep(img, points, normals):
        seen.update(points=points, normals=normals)
        return img

    img = render(world, (*POSE, 0.0, 0.0), CAM, shader=keep)
    np.testing.assert_array_equal(img, render(world, (*POSE, 0.0, 0.0), CAM))
    px, ok = project(CAM, seen["points"], (*POSE, 0.0, 0.0))
    grid = np.stack(np.meshgrid(np.arange(128) + 0.5, np.arange(64) + 0.5), -1)
    err = np.abs(px - grid)
    err[..., 0] = np.minimum(err[..., 0], 128 - err[..., 0])
    assert ok.all() and err.max() < 0.05  # each point projects back onto its pixel
    assert np.allclose(np.linalg.norm(seen["normals"], axis=-1), 1.0, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_each_condition_is_deterministic_and_bgr_uint8(world, name):
    _, a = _frame(world, (name,), seed=4, previous=(2.4, 6.0, 1.0, 0.0))
    _, b = _frame(world, (name,), seed=4, previous=(2.4, 6.0, 1.0, 0.0))
    assert a.dtype == np.uint8 and a.shape == (64, 128, 3)
    np.testing.assert_array_equal(a, b)


def test_dim_scales_brightness_only(world):
    _, plain = _frame(world, ())
    _, dim = _frame(world, ("dim",))
    ratio = dim.astype(float).sum() / plain.astype(float).sum()
    assert ratio == pytest.approx(0.4, abs=0.01)
    assert np.corrcoef(plain.ravel(), dim.ravel())[0, 1] > 0.999  # same picture


def test_warm_light_shifts_colour_and_keeps_luminance(world):
    _, plain = _frame(world, ())
    _, warm = _frame(world, ("warm-light",))
    p, w = plain.reshape(-1, 3).mean(0), warm.reshape(-1, 3).mean(0)
    assert w[0] < 0.7 * p[0] and w[2] > 1.05 * p[2]  # blue down, red up (BGR)
    lum = np.array([0.114, 0.587, 0.299])
    assert w @ lum == pytest.approx(p @ lum, rel=0.08)


def test_night_is_darker_before_auto_exposure_and_the_gain_lags(world):
    view, first = _frame(world, ("night",))
    assert view.gain is not None and view.gain > 2.0  # it had to brighten the scene
    # Moving into a brighter scene: the gain only moves part of the way in one frame.
    assert exposure_lag(4.0, 1.0, 0.1) == pytest.approx(4.0 - 3.0 * 0.1 / 0.6)
    _, plain = _frame(world, ())
    assert abs(first.mean() - plain.mean()) < 0.25 * plain.mean()  # auto-exposure restored it


def test_moving_light_moves(world):
    _, a = _frame(world, ("moving-light",), t=0.0)
    _, b = _frame(world, ("moving-light",), t=8.0)
    _, plain = _frame(world, ())
    diff = np.abs(a.astype(int) - b.astype(int)).mean()
    assert diff > 3.0
    # Shading, not a new picture: each frame still tracks the textured one.
    assert np.corrcoef(plain.ravel(), a.ravel())[0, 1] > 0.6


def test_furniture_keeps_clear_of_the_path_and_blocks_motion(world):
    view, img = _frame(world, ("moved-furniture",))
    from topo_nav.sim.floorplan import densify_route

    path = densify_route(world.teach_route, 0.1)[:, :2]
    assert len(view.boxes) >= 6
    assert min(b.distance(path).min() for b in view.boxes) >= 0.5
    box: Box = view.boxes[0]
    x0, y0, x1, y1 = world.plan.room(world.room_at(*box.centre)).bounds
    start = np.array([(x0 + x1) / 2, (y0 + y1) / 2])  # rooms are convex: no wall between
    assert box.distance(start[None])[0] > 0.1
    stop = view.world.clip_step(start, np.array(box.centre), margin=0.0)
    assert box.distance(stop[None])[0] < 0.01  # stopped at the box, not inside
    np.testing.assert_allclose(world.clip_step(start, np.array(box.centre)), box.centre)
    assert len(view.world.segments) == len(world.segments) + 4 * len(view.boxes)
    _, plain = _frame(world, ())
    changed = np.any(img != plain, axis=-1).mean()
    assert 0.005 < changed < 0.6


def test_people_move_and_occlude_part_of_the_view(world):
    view, _ = _frame(world, ("people",))
    walker = view.people[0]
    (p0, h0), (p1, _) = walker.at(2.0), walker.at(2.01)
    assert np.linalg.norm(p1 - p0) == pytest.approx(0.01 * walker.speed, rel=1e-6)
    assert np.arctan2(*(p1 - p0)[::-1]) == pytest.approx(h0)  # it faces where it walks
    # A person standing 1.5 m ahead of the camera covers the middle columns.
    pos = np.array([POSE[0] + 1.5 * np.cos(POSE[3]), POSE[1] + 1.5 * np.sin(POSE[3])])
    from topo_nav.sim.conditions import Walker

    still = Walker(tuple(pos), tuple(pos + 1e-3), 0.0, 0.0, 0.25, 1.8, walker.levels)
    view.people = [still]
    img = view.frame(POSE, 0.0, np.random.default_rng(5))
    _, plain = _frame(world, ())
    changed = np.any(img != plain, axis=-1)
    cols = changed.mean(0)
    assert cols[60:68].mean() > 0.25 and cols[:20].mean() == 0.0
    # Its top is 0.8 m above the camera at 1.5 m: elevation 28 deg, row about 22 of 64.
    rows = np.flatnonzero(changed[:, 64])
    assert 19 <= rows.min() <= 25


def test_blur_only_with_motion_and_along_it(world):
    _, still = _frame(world, ("blur",))
    _, plain = _frame(world, ())
    np.testing.assert_array_equal(still, plain)  # no move, no blur
    _, turned = _frame(world, ("blur",), previous=(2.5, 6.0, 1.0, 0.0))
    gx = lambda im: np.abs(np.diff(im.astype(float).mean(-1), axis=1)).mean()  # noqa: E731
    gy = lambda im: np.abs(np.diff(im.astype(float).mean(-1), axis=0)).mean()  # noqa: E731
    assert gx(turned) < 0.8 * gx(plain)  # a turn smears along the rows
    assert gy(turned) > 0.8 * gy(plain)


def test_motion_blur_of_a_pure_turn_is_a_horizontal_box_filter():
    img = np.zeros((8, 64, 1), np.float32)
    img[:, 32] = 80.0
    az = np.pi * (1 - 2 * (np.arange(64) + 0.5) / 64)
    pts = np.zeros((8, 64, 3), np.float32)
    pts[..., 0], pts[..., 1] = np.cos(az) * 3, np.sin(az) * 3
    turn = 2 * np.pi * 4 / 64  # four pixels
    out = motion_blur(
        img[..., 0], pts, Equirectangular(64, 8), (0, 0, 0, 0, 0, 0), (0, 0, 0, turn, 0, 0)
    )
    row = out[4]
    assert row.sum() == pytest.approx(80.0, rel=1e-4)  # energy kept
    assert 4 <= np.count_nonzero(row > 1) <= 5  # spread over the turn (end points in)


def test_camera_height_moves_the_view_not_the_robot(world):
    view, img = _frame(world, ("camera-height",))
    dz, pitch = view.offset
    assert 0.08 <= abs(dz) <= 0.15 and np.radians(1.5) <= abs(pitch) <= np.radians(3.0)
    robot = ConditionedRobot(SimRobot(world, CAM, POSE), Conditions(("camera-height",)))
    robot.command(np.array([0.1, 0.0]))
    assert robot.truth()[2] == POSE[2]  # ground truth stays at the taught height
    _, plain = _frame(world, ())
    assert np.abs(img.astype(int) - plain.astype(int)).mean() > 5


@pytest.fixture(scope="module")
def room_map_path(tmp_path_factory):
    from topo_nav.mapping.store import save_map
    from topo_nav.sim.teach_repeat import route_map

    room = make_world("room")
    m = route_map(room, Equirectangular(256, 128), spacing=0.8)
    path = tmp_path_factory.mktemp("maps") / "room"
    save_map(m, path)
    return path


def test_cli_follow_and_localise_take_conditions(room_map_path, capsys):
    import json

    from topo_nav.cli import main

    argv = ["follow", "--map", str(room_map_path), "--world", "room", "--start", "0"]
    code = main([*argv, "--goal", "1", "--condition", "people", "--json", "--no-log"])
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert code == 0 and out["success"] and out["goal_error_m"] < 0.15
    loc = ["localise", "--map", str(room_map_path), "--world", "room", "--at", "1,1,0", "--json"]
    assert main([*loc, "--condition", "warm-light"]) == 0
    from topo_nav.mapping.store import load_map

    node = json.loads(capsys.readouterr().out)["node"]
    x, y = load_map(room_map_path).pose(node)[:2]
    assert np.hypot(x - 1.0, y - 1.0) < 0.5  # a node next to the view
    assert main([*loc[:3], "--condition", "dim", "x.png"]) == 2
    assert "--condition needs --world" in capsys.readouterr().err


def test_a_camera_raised_and_pitched_against_the_map_verifies_unlevel(world) -> None:
    """The planar model fits few of a camera-height repeat's matches; the general model
    keeps them, the match says it is unlevel, and planar-2pt then answers as epipolar."""
    from dataclasses import replace
    from pathlib import Path

    from topo_nav.mapping.store import load_map
    from topo_nav.vision.direction import estimate_home_direction
    from topo_nav.vision.matching import match_snapshots, snapshot_from_image

    m = load_map(Path(__file__).resolve().parent.parent / "maps" / "apartment")
    vision = replace(m.vision, planar=True)
    node = m.snapshot("36")

    def match(names, **change):
        view = ConditionedView(world, m.camera, Conditions(names, seed=16))
        image = view.frame(m.pose("36"), 0.0, np.random.default_rng(0))
        snap = snapshot_from_image(image, m.camera, vision, thumbnail_width=None)
        return match_snapshots(snap, node, np.random.default_rng(1), replace(vision, **change))

    level = match(())
    assert level.planar and not level.unlevel and level.inliers >= 0.9 * level.matches
    assert match((), level_check=False).inliers == level.inliers
    tilted, planar_only = match(("camera-height",)), match(("camera-height",), level_check=False)
    assert tilted.unlevel and not tilted.planar and not planar_only.unlevel
    assert tilted.inliers >= 0.8 * tilted.matches and tilted.inliers >= 3 * planar_only.inliers
    upright = estimate_home_direction(tilted, "planar-2pt", np.random.default_rng(2))
    general = estimate_home_direction(tilted, "epipolar", np.random.default_rng(2))
    assert upright.vector == pytest.approx(general.vector)


def test_the_level_check_draws_at_most_its_own_budget_of_samples(world, monkeypatch) -> None:
    """The check's general model draws at most UNLEVEL_MAX_ITERATIONS samples, the planar
    model the config's whole budget; a camera-height repeat is still found unlevel."""
    from dataclasses import replace
    from pathlib import Path

    from topo_nav.mapping.store import load_map
    from topo_nav.vision import matching

    m = load_map(Path(__file__).resolve().parent.parent / "maps" / "apartment")
    vision = replace(m.vision, planar=True)
    view = ConditionedView(world, m.camera, Conditions(("camera-height",), seed=16))
    image = view.frame(m.pose("36"), 0.0, np.random.default_rng(0))
    snap = matching.snapshot_from_image(image, m.camera, vision, thumbnail_width=None)
    asked = []

    def recorded(*args, **kwargs):
        asked.append((kwargs["planar"], kwargs["max_iterations"]))
        return reject(*args, **kwargs)

    reject = matching.reject_outliers
    monkeypatch.setattr(matching, "reject_outliers", recorded)
    got = matching.match_snapshots(snap, m.snapshot("36"), np.random.default_rng(1), vision)
    assert got.unlevel
    assert vision.max_iterations > matching.UNLEVEL_MAX_ITERATIONS
    assert asked == [(True, vision.max_iterations), (False, matching.UNLEVEL_MAX_ITERATIONS)]


def test_the_level_check_leaves_a_level_run_as_it_was() -> None:
    """A route whose matches all stay planar (the check fires and declines) is the same
    run, cycle for cycle, with the check and without it: the caller's stream is kept."""
    from dataclasses import replace
    from pathlib import Path

    from topo_nav.mapping.store import load_map
    from topo_nav.navigation.follow import FollowConfig
    from topo_nav.sim.conditioned_robot import follow_under
    from topo_nav.vision.direction import best_method_for

    m = load_map(Path(__file__).resolve().parent.parent / "maps" / "apartment")
    config = FollowConfig(direction=best_method_for(m.camera, planar=True), max_cycles=30)
    runs = []
    for check in (True, False):
        m.vision = replace(m.vision, level_check=check)
        run, robot = follow_under(m, "apartment", "4", Conditions(("night",), seed=3),
                                  start="0", seed=3, config=config)  # fmt: skip
        runs.append((run.result.cycles, run.result.success, robot.path))
        assert run.result.unlevel_cycles == 0
    assert runs[0][0] > 5 and runs[0] == runs[1]


def test_a_follower_whose_camera_is_not_level_with_the_map_says_so_once() -> None:
    from pathlib import Path

    from topo_nav.mapping.store import load_map
    from topo_nav.navigation.follow import FollowConfig
    from topo_nav.records import EventRecord
    from topo_nav.sim.conditioned_robot import follow_under
    from topo_nav.vision.direction import best_method_for

    m = load_map(Path(__file__).resolve().parent.parent / "maps" / "apartment")
    config = FollowConfig(direction=best_method_for(m.camera, planar=True))
    records: list = []
    run, _ = follow_under(m, "apartment", "36", Conditions(("camera-height",), seed=16),
                          start="15", seed=16, config=config, observer=records.append)  # fmt: skip
    r = run.result
    assert r.success and run.goal_error_m < 0.05
    assert r.cycles // 2 <= r.unlevel_cycles <= r.cycles and r.as_dict()["unlevel_cycles"]
    (event,) = [e for e in records if isinstance(e, EventRecord) and e.kind == "unlevel"]
    assert event.level == "warn" and event.data["inliers"] >= 2 * 12
