"""Teach and repeat in simulation: the route map (the builder's distance policy), the
follow result's JSON, and the demo's helpers (stale-map check, node by position, text)."""

from __future__ import annotations

import json
import math

import pytest

from topo_nav.commands.demo import demo_text
from topo_nav.errors import InputError
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.teach_repeat import follow_in_sim, route_map
from topo_nav.sim.world_maps import map_fits_world, nearest_node
from topo_nav.vision.camera import Equirectangular


@pytest.fixture(scope="module")
def room_map():
    return route_map(make_world("room"), Equirectangular(256, 128), spacing=0.8)


def test_route_map_keeps_its_spacing_and_closes_the_loop(room_map):
    m = room_map
    assert 14 <= len(m) <= 20
    assert m.meta["source"] == {"kind": "route", "world": "room", "spacing": 0.8}
    assert m.vision.planar and m.index is not None and m.index.node_ids == tuple(m.nodes)
    seq = [d for _, _, d in m.graph.edges(data=True) if d["kind"] == "sequential"]
    assert len(seq) == len(m) - 1  # an unbroken chain
    assert all(0.8 <= d["length"] < 0.8 + 0.11 for d in seq[:-1])  # 0.1 m frames
    assert 0 < seq[-1]["length"] < 0.8 + 0.11  # the end of the path is a node too
    assert all(d["inliers"] >= m.vision.min_inliers for d in seq)
    # The route ends where it began: the last node is verified against the first.
    last = str(len(m) - 1)
    assert {"0", last} in [set(e) for e in m.loop_closures()]
    frames = [int(m.origin(n).image.removeprefix("room#")) for n in m.nodes]
    assert frames[0] == 0 and frames == sorted(frames) and frames[-1] < m.meta["frames"]
    assert m.origin(last).stamp == pytest.approx(frames[-1] / 10.0)  # 10 frames per second


def test_follow_run_json_is_the_follower_result_plus_ground_truth(room_map):
    m = room_map
    run = follow_in_sim(m, "room", "3", start="0", seed=1)
    out = run.to_json()
    assert {k: out[k] for k in run.result.as_dict()} == run.result.as_dict()
    assert out["success"] is True and out["route"] == ["0", "1", "2", "3"]
    assert out["goal_error_m"] < 0.15 and out["collisions"] == 0
    assert out["straight_line_m"] == pytest.approx(math.dist(m.pose("0"), m.pose("3")))
    assert out["path_length_m"] >= out["straight_line_m"] * 0.9
    assert json.loads(json.dumps(out)) == out
    with pytest.raises(InputError, match="goal node 'x' is not in the map"):
        follow_in_sim(room_map, "room", "x")


def test_a_map_goes_stale_when_the_world_looks_different(room_map):
    assert map_fits_world(room_map, make_world("room"))
    assert not map_fits_world(room_map, make_world("room", seed=7))


def test_nearest_node_and_demo_text(room_map):
    m = room_map
    x, y = m.pose("5")[:2]
    assert nearest_node(m, (x + 0.1, y - 0.1)) == "5"
    summary = {
        "map": "maps/room",
        "map_built": True,
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "start": "0",
        "goal": "5",
        "success": True,
        "reason": "arrived",
        "route": ["0", "5"],
        "cycles": 40,
        "replans": 0,
        "relocalisations": 0,
        "goal_error_m": 0.05,
        "lateral_error_m": {"median": 0.02, "max": 0.1},
        "log": "runs/x.mcap",
    }
    text = demo_text(summary).splitlines()
    assert text[0].endswith("(built now)") and "route 0 -> 5: arrived" in text[1]
    assert "goal error (ground truth): 0.050 m" in text[4]
    assert text[-1] == "open it in rerun:  topo-nav replay runs/x.mcap"


def test_a_run_without_ground_truth_reports_none_of_its_figures():
    """A robot that reports no true pose (no ``--ground-truth-topic``) and no collisions
    gives null figures, not zeros that read as measured."""
    from shared import APARTMENT_MAP

    from topo_nav.mapping.store import load_map
    from topo_nav.navigation._run_state import FollowResult
    from topo_nav.navigation.scoring import measured_run

    m = load_map(APARTMENT_MAP)
    result = FollowResult(True, "arrived", "3", ["0", "3"], ["0", "3"], [], 0, 0, 12, {})
    run = measured_run(m, result, [], (math.nan,) * 4).to_json()
    assert run["goal_error_m"] is None and run["lateral_error_m"] == {}
    assert run["path_length_m"] is None and run["straight_line_m"] is None
    assert run["collisions"] is None


class _FallsSilent:
    """A simulated robot whose camera stops after ``frames`` frames, as a link does."""

    def __init__(self, robot, frames: int) -> None:
        self.robot, self.left = robot, frames

    def __getattr__(self, name):
        return getattr(self.robot, name)

    def observe(self):
        from topo_nav.navigation.robot import RobotSilent

        self.left -= 1
        if self.left < 0:
            raise RobotSilent("no image on /camera for 10.0 s: the robot stopped publishing")
        return self.robot.observe()


def test_a_robot_that_goes_silent_mid_route_ends_a_run_that_did_not_arrive(room_map):
    """Mid-route, a robot that stops sending images ends the run as not arrived, with
    the legs it drove (the last one cut short) and the edges' statistics untouched; with
    no first frame there is no run, and the error is the robot's."""
    from topo_nav.navigation.robot import RobotSilent

    whole = follow_in_sim(room_map, "room", "3", start="0", seed=1)
    assert whole.result.success and whole.result.cycles > 12
    run = follow_in_sim(
        room_map, "room", "3", start="0", seed=1, wrap_robot=lambda r: _FallsSilent(r, 12)
    )
    out = run.to_json()
    assert out["success"] is False and out["reason"].endswith("the robot stopped publishing")
    assert out["cycles"] == 11  # the first frame starts the run
    assert out["legs"][:-1] == whole.to_json()["legs"][: len(out["legs"]) - 1]
    assert out["legs"][-1]["success"] is False
    assert out["legs"][-1]["reason"] == "the robot went silent"
    assert all(s["failures"] == 0 for s in out["edge_stats"].values())
    assert out["goal_error_m"] > 0.1 and out["path_length_m"] > 0  # measured where it stopped
    with pytest.raises(RobotSilent):
        follow_in_sim(room_map, "room", "3", start="0", wrap_robot=lambda r: _FallsSilent(r, 0))


def test_a_start_pose_in_no_room_is_refused(room_map):
    with pytest.raises(InputError, match=r"start pose \(1e\+09, 0\) is in no room of world 'room'"):
        follow_in_sim(room_map, "room", "3", start_pose=(1e9, 0.0, 0.0))


def test_the_run_log_names_the_estimator_that_ran(room_map):
    """``run_start`` carries the home-direction estimator the follower used, the
    camera's default resolved, not the flag's ``auto``."""
    from topo_nav.records import EventRecord
    from topo_nav.vision.direction import best_method_for

    seen: list = []
    follow_in_sim(room_map, "room", "1", start="0", seed=1, observer=seen.append)
    (start,) = [r for r in seen if isinstance(r, EventRecord) and r.kind == "run_start"]
    assert start.data["direction"] == best_method_for(room_map.camera, planar=True)
