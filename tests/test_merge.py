"""``merge_maps``: maps taught apart joined by the builder's verified loop closures."""

from __future__ import annotations

import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest

from topo_nav.errors import InputError
from topo_nav.mapping.merge import MergeConfig, merge_maps, pose_frame
from topo_nav.navigation.planner import plan_route
from topo_nav.sim.floorplan import densify_route, make_world
from topo_nav.sim.source import CAMERA_HEIGHT_M
from topo_nav.sim.teach_repeat import follow_in_sim, route_map
from topo_nav.vision.camera import Equirectangular

CAMERA = Equirectangular(256, 128)


def _poses(waypoints):
    xy_yaw = densify_route([(x, y, 0.0) for x, y in waypoints], 0.1)
    z = np.full((len(xy_yaw), 1), CAMERA_HEIGHT_M)
    return np.column_stack([xy_yaw[:, :2], z, xy_yaw[:, 2:]])


@pytest.fixture(scope="module")
def halves():
    """Two teach runs of the ``room`` loop that overlap along its east side."""
    world = make_world("room")
    a = route_map(world, CAMERA, _poses([(1, 1), (5, 1), (5, 4)]), spacing=0.8)
    b = route_map(world, CAMERA, _poses([(5, 2), (5, 4), (1, 4), (1, 1.5)]), spacing=0.8, seed=1)
    return a, b


def test_two_halves_join_where_they_overlap_and_nodes_keep_their_origin(halves):
    a, b = halves
    res = merge_maps([a, b], ["maps/a", "maps/b"])
    m = res.map
    assert len(m) == len(a) + len(b)
    assert res.parts == [[0, 1]] and res.to_json()["joined"] is True
    assert res.closures[(0, 1)] >= 1
    assert set(a.nodes) <= set(m.nodes)  # the first map's ids are kept
    origin = nx.get_node_attributes(m.graph, "source_map")
    assert sum(v == "maps/a" for v in origin.values()) == len(a)
    assert sum(v == "maps/b" for v in origin.values()) == len(b)
    for n, d in m.graph.nodes(data=True):
        if d["source_map"] == "maps/b":  # renumbered, the old id kept beside
            assert d["source_node"] in b and m.pose(n) == b.pose(d["source_node"])
    cross = [(u, v) for u, v in m.loop_closures() if origin[u] != origin[v]]
    assert len(cross) == res.closures[(0, 1)]
    for u, v in cross:  # every closure between the runs is a real return (ground truth)
        assert np.hypot(*np.subtract(m.pose(u)[:2], m.pose(v)[:2])) < 1.0
    assert m.index is not None and m.index.node_ids == tuple(m.nodes)
    assert m.meta["source"] == {"kind": "merge", "maps": ["maps/a", "maps/b"]}
    assert m.meta["frames"] == a.meta["frames"] + b.meta["frames"]


def test_a_route_across_the_two_runs_is_followed_in_the_world(halves):
    a, b = halves
    m = merge_maps([a, b], ["a", "b"]).map
    start = a.nodes[0]  # (1, 1), taught only in a
    goal = [n for n, d in m.graph.nodes(data=True) if d["source_map"] == "b"][-2]  # west side
    route = plan_route(m.graph, start, goal)
    assert route, route
    run = follow_in_sim(m, "room", goal, start=start, seed=3)
    assert run.result.success, run.result.reason
    assert run.goal_error_m < 0.25


def test_poses_in_one_frame_propose_partners_and_only_then(halves):
    a, b = halves
    assert pose_frame(a) == pose_frame(b) == "world:room"
    with_poses = merge_maps([a, b], ["a", "b"], MergeConfig(pose_radius_m=1.5))
    without = merge_maps([a, b], ["a", "b"], MergeConfig(pose_radius_m=0.0))
    assert without.from_poses == 0
    assert sum(with_poses.closures.values()) >= sum(without.closures.values())
    b_other = replace(b, meta={**b.meta, "pose_frame": "odom"})  # another frame: no poses
    assert merge_maps([a, b_other], ["a", "b"], MergeConfig(pose_radius_m=1.5)).from_poses == 0


def test_maps_that_do_not_overlap_are_refused_unless_allowed():
    world = make_world("apartment")
    a = route_map(world, CAMERA, _poses([(3.0, 1.5), (5.2, 1.5)]), spacing=0.8)  # study
    b = route_map(world, CAMERA, _poses([(10.25, 6.5), (10.25, 5.3)]), spacing=0.8)  # bedroom
    with pytest.raises(InputError, match=r"no overlap: no verified loop closure joins b to a"):
        merge_maps([a, b], ["a", "b"])
    res = merge_maps([a, b], ["a", "b"], MergeConfig(allow_disjoint=True))
    assert res.parts == [[0], [1]] and res.closures == {}
    assert nx.number_connected_components(res.map.graph) == 2


def test_other_cameras_feature_kinds_and_appearance_maps_are_refused(halves):
    a, b = halves
    other_cam = replace(b, camera=Equirectangular(512, 256))
    with pytest.raises(InputError, match=r"b was taken with another camera .* do not merge"):
        merge_maps([a, other_cam], ["a", "b"])
    kind = a.vision.features.detector
    other = "orb" if kind != "orb" else "sift"
    vision = replace(b.vision, features=replace(b.vision.features, detector=other))
    with pytest.raises(InputError, match=f"b has {other} features and a {kind}: maps of"):
        merge_maps([a, replace(b, vision=vision)], ["a", "b"])
    assert a.vision.tiles is not None  # a panorama's features come from tiles
    half = replace(b.vision, tiles=replace(b.vision.tiles, scale=a.vision.tiles.scale / 2))
    scale = f"{a.vision.tiles.scale / 2:g}"
    with pytest.raises(InputError, match=f"b detects its features on .* at scale {scale} and a"):
        merge_maps([a, replace(b, vision=half)], ["a", "b"])
    with pytest.raises(InputError, match="b is an appearance-only map"):
        merge_maps([a, replace(b, camera=None)], ["a", "b"])
    with pytest.raises(InputError, match="two maps or more"):
        merge_maps([a], ["a"])


def test_a_place_named_in_both_maps_must_be_one_place(halves):
    a, b = halves
    a2, b2 = replace(a, graph=a.graph.copy()), replace(b, graph=b.graph.copy())
    a2.set_name(a2.nodes[-1], "corner")  # (5, 4): b starts there too
    near = min(b2.nodes, key=lambda n: np.hypot(*np.subtract(b2.pose(n)[:2], (5, 4))))
    b2.set_name(near, "corner")
    m = merge_maps([a2, b2], ["a", "b"]).map
    assert m.named_nodes() == {"corner": a2.nodes[-1]}  # joined by a closure: one place
    b2.set_name(near, None)
    b2.set_name(b2.nodes[-1], "corner")  # (1, 1.5): a place a never reached
    with pytest.raises(InputError, match=r"place name 'corner' is on node .* no loop closure"):
        merge_maps([a2, b2], ["a", "b"])


def test_the_merged_map_is_followed_over_zenoh_to_a_named_place(halves, tmp_path, capsys):
    """``topo-nav sim serve`` in another process, ``follow --robot zenoh --goal NAME``
    here: a route across the two teach runs to a place given by its name."""
    pytest.importorskip("zenoh")
    import json
    import os
    import subprocess
    import sys

    from shared import free_port, stop_server
    from test_sim_serve import ROOT

    from topo_nav.cli import main
    from topo_nav.mapping.store import save_map

    a, b = halves
    m = merge_maps([a, b], ["a", "b"]).map
    start = a.nodes[-2]  # on the east side, taught in a
    taught_in_b = [n for n, d in m.graph.nodes(data=True) if d["source_map"] == "b"]
    goal = min(taught_in_b, key=lambda n: math.dist(m.pose(n)[:2], (3.0, 4.0)))  # north side
    m.set_name(goal, "bookshelf")
    save_map(m, tmp_path / "merged")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    serve = [
        *("sim", "serve", "--world", "room", "--map", str(tmp_path / "merged")),
        *("--start", start, "--listen", endpoint, "--duration", "90"),
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    server = subprocess.Popen(
        [sys.executable, "-m", "topo_nav", *serve], cwd=tmp_path, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        code = main(
            [
                *("follow", "--map", str(tmp_path / "merged"), "--goal", "bookshelf"),
                *("--start", start, "--robot", f"zenoh:{endpoint}"),
                *("--ground-truth-topic", "/ground_truth/pose", "--json", "--no-log"),
            ]
        )
    finally:
        stop_server(server)
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["success"], out["reason"]
    assert out["goal"] == goal and out["goal_error_m"] < 0.25
    origins = {m.graph.nodes[n]["source_map"] for n in out["route"]}
    assert origins == {"a", "b"}  # the route crossed from one teach run to the other
