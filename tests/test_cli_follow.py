"""End to end: ``topo-nav follow`` on a small map taught in the rendered ``room`` world."""

from __future__ import annotations

import json

import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.mapping.store import save_map
from topo_nav.navigation.scoring import lateral_errors
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.teach_repeat import follow_in_sim, route_map
from topo_nav.vision.camera import Equirectangular


@pytest.fixture(scope="module")
def room_map(tmp_path_factory):
    world = make_world("room")
    m = route_map(world, Equirectangular(256, 128), spacing=0.8)
    path = tmp_path_factory.mktemp("maps") / "room"
    save_map(m, path)
    return m, path


def follow(capsys, *argv: str) -> tuple[int, dict]:
    code = main(["follow", *argv, "--json", "--no-log"])
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_follow_from_a_node_reaches_the_goal(room_map, capsys):
    _, path = room_map
    code, out = follow(capsys, "--map", str(path), "--world", "room", "--start", "0", "--goal", "4")
    assert code == 0
    assert set(out) >= {"success", "goal_error_m", "route", "replans", "relocalisations"}
    assert set(out) >= {"legs", "cycles"}
    assert out["success"] is True
    assert out["route"] == ["0", "1", "2", "3", "4"]
    assert out["goal_error_m"] < 0.15
    assert out["replans"] == 0 and out["relocalisations"] == 0
    assert [leg["to"] for leg in out["legs"]] == ["1", "2", "3", "4"]
    assert sum(leg["cycles"] for leg in out["legs"]) == out["cycles"]
    assert set(out["legs"][0]) >= {"from", "to", "success", "cycles"}


def test_threads_detect_the_tiles_side_by_side_and_the_run_is_the_same(room_map, capsys):
    """``--threads 2``: the map's tiled RootSIFT views on two cores, the same route."""
    _, path = room_map
    argv = ("--map", str(path), "--world", "room", "--start", "0", "--goal", "2")
    code, one = follow(capsys, *argv)
    assert code == 0 and one["success"] is True
    code, two = follow(capsys, *argv, "--threads", "2")
    assert code == 0
    assert two == one  # every leg, cycle and error


def test_follow_from_a_pose_off_the_map_localises_first(room_map, capsys):
    m, path = room_map
    x, y, _, _ = m.pose("2")
    code, out = follow(
        capsys,
        *("--map", str(path), "--world", "room", "--goal", "4"),
        f"--at={x + 0.25},{y + 0.2},2.0",
    )
    assert code == 0, out
    assert out["relocalisations"] >= 1
    assert out["legs"][0]["from"] is None
    assert out["goal_error_m"] < 0.15


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--goal", "999"], "goal node '999' is not in the map"),
        (["--goal", "1", "--start", "nope"], "start node 'nope' is not in the map"),
        (["--goal", "1", "--at", "1,2"], "--at must be x,y,yaw or x,y,z,yaw"),
        (["--goal", "1", "--start-pose", "1,2"], "--start-pose (now --at) must be x,y,yaw"),
        (["--goal", "1", "--close-door", "front"], "unknown door 'front'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(room_map, capsys, argv, message):
    _, path = room_map
    code = main(["follow", "--map", str(path), "--world", "room", *argv, "--no-log"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("topo-nav: error: ") and message in err
    assert err.count("\n") == 1


def test_missing_map_is_one_line(tmp_path, capsys):
    code = main(["follow", "--map", str(tmp_path / "none"), "--world", "room", "--goal", "0"])
    assert code == 2
    assert capsys.readouterr().err.startswith("topo-nav: error: ")


def test_flying_robot_follows_a_route_with_a_height_change():
    world = make_world("room")
    n = 40
    poses = np.column_stack(
        [np.linspace(1.0, 5.0, n), np.full(n, 2.5), np.linspace(0.8, 1.6, n), np.zeros(n)]
    )
    m = route_map(world, Equirectangular(256, 128), poses, spacing=1.0)
    assert m.vision.planar is False
    run = follow_in_sim(m, world, str(len(m) - 1), start="0", dim=3, seed=3)
    assert run.result.success, run.result.reason
    assert run.goal_error_m < 0.15
    assert run.path[-1][2] > 1.4
    assert run.lateral_error_m["max"] < 0.5


def test_lateral_errors_measure_distance_to_the_polyline():
    taught = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 2.0, 1.0]])
    path = np.array([[1.0, 0.3, 1.0], [2.5, 1.0, 1.0], [-1.0, 0.0, 1.0]])
    np.testing.assert_allclose(lateral_errors(path, taught), [0.3, 0.5, 1.0])


def test_lateral_errors_against_segments():
    segs = np.array([[[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]], [[5.0, 5.0, 1.0], [5.0, 6.0, 1.0]]])
    path = np.array([[1.0, -0.2, 1.0], [5.5, 5.5, 1.0], [3.0, 0.0, 1.0]])
    np.testing.assert_allclose(lateral_errors(path, segs), [0.2, 0.5, 1.0])


@pytest.mark.parametrize(
    "extra, named",
    [
        (("--world", "room"), "--world"),
        (("--close-door", "d0"), "--close-door"),
        (("--at", "0,0,0"), "--at"),
        (("--start-pose", "0,0,0"), "cannot take --start-pose (now --at)"),
        (("--dim", "3"), "--dim 3"),
    ],
)
def test_follow_on_a_robot_refuses_the_simulation_flags(room_map, capsys, extra, named):
    _, path = room_map
    argv = ["follow", "--map", str(path), "--goal", "4", "--robot", "zenoh", *extra, "--no-log"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err and "--robot" in err


def test_follow_needs_a_world_or_a_robot(room_map, capsys):
    _, path = room_map
    assert main(["follow", "--map", str(path), "--goal", "4", "--no-log"]) == 2
    err = capsys.readouterr().err
    assert "follow needs --world NAME or --robot zenoh[:ENDPOINT]" in err
    assert main(["follow", "--map", str(path), "--goal", "4", "--robot", "ros", "--no-log"]) == 2
    assert "--robot must be zenoh or zenoh:ENDPOINT" in capsys.readouterr().err
