"""``topo-nav map label|edit|merge`` and ``map build --extend`` end to end: names that
``follow`` takes, edits that keep the place index whole, and bad input that leaves
the map as it was."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from test_merge import _poses

from topo_nav.cli import main
from topo_nav.mapping import _mapdir
from topo_nav.mapping.localise import Localiser
from topo_nav.mapping.store import load_map, save_map
from topo_nav.navigation.planner import plan_route
from topo_nav.runlog import read_run_log
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.teach_repeat import route_map
from topo_nav.vision.camera import Equirectangular


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The ``room`` loop taught with a keyframe every 0.8 m (saved once, copied per test)."""
    m = route_map(make_world("room"), Equirectangular(256, 128), spacing=0.8)
    path = tmp_path_factory.mktemp("maps") / "room"
    save_map(m, path)
    return path


@pytest.fixture
def map_dir(room, tmp_path):
    path = tmp_path / "room"
    shutil.copytree(room, path)
    return path


def run(capsys, *argv: str) -> tuple[int, dict | None, str]:
    """Exit code, the JSON object printed (if any) and stderr of one command."""
    code = main([*argv])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip().startswith("{") else None), err


def _unchanged(path):
    return (path / "map.json").read_bytes()


def test_a_named_place_is_shown_exported_and_followed_to(map_dir, capsys, tmp_path):
    code, out, _ = run(capsys, "map", "label", str(map_dir), "4", "window", "--json", "--no-log")
    assert code == 0 and out == {
        "map": str(map_dir),
        "node": "4",
        "name": "window",
        "previous": None,
    }
    code, info, _ = run(capsys, "map", "info", str(map_dir), "--json")
    assert info["place_names"] == {"4": "window"}
    assert main(["map", "info", str(map_dir)]) == 0
    assert "places       1 named: 4 window" in capsys.readouterr().out
    assert (
        main(["map", "export", str(map_dir), "--format", "graphml", "--out", str(tmp_path / "g")])
        == 0
    )
    capsys.readouterr()
    assert ">window</data>" in (tmp_path / "g").read_text()
    code, out, _ = run(
        capsys, "follow", "--map", str(map_dir), "--world", "room", "--start", "0",
        "--goal", "window", "--json", "--no-log",
    )  # fmt: skip
    assert code == 0 and out["success"] and out["route"][-1] == "4"
    code, out, _ = run(
        capsys, "follow", "--map", str(map_dir), "--world", "room", "--start", "window",
        "--goal", "5", "--json", "--no-log",
    )  # fmt: skip
    assert code == 0 and out["route"] == ["4", "5"]


def test_an_unknown_name_is_one_line_listing_the_close_ones(map_dir, capsys):
    for node, name in (("4", "window"), ("7", "door")):
        assert main(["map", "label", str(map_dir), node, name, "--no-log"]) == 0
    capsys.readouterr()
    code, _, err = run(
        capsys, "follow", "--map", str(map_dir), "--world", "room", "--goal", "windw", "--no-log"
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "goal node 'windw' is not in the map" in err and "close names: window" in err
    code, _, err = run(
        capsys, "follow", "--map", str(map_dir), "--world", "room", "--start", "dor",
        "--goal", "window", "--no-log",
    )  # fmt: skip
    assert code == 2 and "start node 'dor'" in err and "close names: door" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["4", " padded"], "may not have blanks round it"),
        (["4", "3"], "place name '3' is the id of another node"),
        (["99", "x"], "node '99' is not in the map"),
        (["4", "--remove"], "node '4' has no place name to remove"),
        (["4", "x", "--remove"], "NODE NAME, or NODE --remove"),
        (["5", "taken"], "place name 'taken' already names node '4'"),
    ],
)
def test_label_refuses_bad_input_and_leaves_the_map(map_dir, capsys, argv, message):
    assert main(["map", "label", str(map_dir), "4", "taken", "--no-log"]) == 0
    if argv[:2] == ["4", "--remove"]:
        assert main(["map", "label", str(map_dir), "taken", "--remove", "--no-log"]) == 0
    before = _unchanged(map_dir)
    capsys.readouterr()
    code, _, err = run(capsys, "map", "label", str(map_dir), *argv, "--no-log")
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert _unchanged(map_dir) == before


def _index_whole(path):
    """The saved index covers exactly the nodes, and localises a node's view to it."""
    m = load_map(path)
    assert m.index is not None and m.index.node_ids == tuple(m.nodes)
    loc = Localiser(m)
    for n in m.nodes[::3]:
        assert loc.localise(m.snapshot(n)).node == n
    return m


def test_each_edit_keeps_the_graph_and_the_index_whole(map_dir, capsys, tmp_path):
    log = tmp_path / "edit.mcap"
    m = _index_whole(map_dir)
    assert plan_route(m.graph, "2", "5").nodes == ("2", "3", "4", "5")
    code, out, _ = run(
        capsys, "map", "edit", str(map_dir), "--block-edge", "3,4", "--json", "--log", str(log)
    )
    assert code == 0 and out["blocked_edges"] == [["3", "4"]] and out["edges"] == len(m.graph.edges)
    m = _index_whole(map_dir)
    assert m.graph.edges["3", "4"]["blocked"] is True  # kept, never planned over
    route = plan_route(m.graph, "2", "5")
    assert route and ("3", "4") not in route.legs and ("4", "3") not in route.legs
    events = [msg.msg for t, _, msg in read_run_log(log) if t == "/rosout"]
    assert any("map edit" in e and "3" in e for e in events)
    code, out, _ = run(
        capsys, "map", "edit", str(map_dir), "--unblock-edge", "3,4", "--json", "--no-log"
    )
    assert out["blocked_edges"] == []
    assert plan_route(_index_whole(map_dir).graph, "2", "5").nodes == ("2", "3", "4", "5")
    code, out, _ = run(
        capsys, "map", "edit", str(map_dir), "--remove-edge", "4,5", "--json", "--no-log"
    )
    m = _index_whole(map_dir)
    assert code == 0 and not m.graph.has_edge("4", "5") and len(m) == out["nodes"]
    code, out, _ = run(
        capsys, "map", "edit", str(map_dir), "--remove-node", "4", "--json", "--no-log"
    )
    m = _index_whole(map_dir)
    assert code == 0 and "4" not in m and out["removed_nodes"] == ["4"]
    loc = Localiser(m)
    assert all(c.node != "4" for c in loc.localise(m.snapshot("3")).candidates)


def test_label_and_edit_write_a_log_only_when_asked(map_dir, capsys, tmp_path, monkeypatch):
    """An edit of a map is not a run: no ``runs/`` log unless ``--log PATH`` (which keeps
    its checks and ``--force``); ``--no-log``, the default, is still taken."""
    monkeypatch.chdir(tmp_path)
    assert run(capsys, "map", "label", str(map_dir), "4", "door")[:2] == (0, None)
    assert run(capsys, "map", "edit", str(map_dir), "--block-edge", "3,4")[0] == 0
    assert run(capsys, "map", "edit", str(map_dir), "--unblock-edge", "3,4", "--no-log")[0] == 0
    assert not (tmp_path / "runs").exists()
    log = tmp_path / "label.mcap"
    assert run(capsys, "map", "label", str(map_dir), "door", "--remove", "--log", str(log))[0] == 0
    events = [msg.msg for t, _, msg in read_run_log(log) if t == "/rosout"]
    assert events == ["[info] node 4: removed name 'door'"]
    argv = ["map", "edit", str(map_dir), "--block-edge", "3,4", "--log", str(log)]
    code, _, err = run(capsys, *argv)
    assert code == 2 and err == (
        f"topo-nav: error: --log {log}: exists (a topo-nav run log); give --force to replace it\n"
    )
    assert run(capsys, *argv, "--force")[0] == 0
    events = [msg.msg for t, _, msg in read_run_log(log) if t == "/rosout"]
    assert len(events) == 1 and events[0].startswith("[info] map edit: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["label.mcap", "room"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "map edit needs --remove-node"),
        (["--block-edge", "3"], "--block-edge takes A,B"),
        (["--block-edge", "0,5"], "the map has no edge 0-5"),
        (["--remove-edge", "3,nowhere"], "--remove-edge node 'nowhere' is not in the map"),
        (["--remove-node", "0", "--remove-node", "nope"], "--remove-node node 'nope'"),
        (["--min-inliers", "0"], "--min-inliers: min_inliers must be at least 1, got 0"),
    ],
)
def test_edit_refuses_bad_input_and_leaves_the_map(map_dir, capsys, argv, message):
    before = _unchanged(map_dir)
    code, _, err = run(capsys, "map", "edit", str(map_dir), *argv, "--no-log")
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert _unchanged(map_dir) == before


def test_min_inliers_is_the_maps_own_and_localise_answers_by_it(map_dir, capsys):
    m = load_map(map_dir)
    own = Localiser(m).localise(m.snapshot("3"))
    assert own.node == "3" and own.candidates[0].inliers < 10_000
    code, info, _ = run(capsys, "map", "info", str(map_dir), "--json")
    assert info["localiser"]["min_inliers"] == m.localiser.min_inliers == 20
    assert info["localiser"]["verify_rule"] == "min-inliers"
    code, out, _ = run(
        capsys, "map", "edit", str(map_dir), "--min-inliers", "10000", "--json", "--no-log"
    )
    assert code == 0 and out["min_inliers"] == 10_000 and out["nodes"] == len(m)
    edited = load_map(map_dir)
    assert edited.localiser.min_inliers == 10_000 and edited.nodes == m.nodes
    assert Localiser(edited).localise(m.snapshot("3")).node is None  # not in the map now
    main(["map", "info", str(map_dir)])
    assert "in the map with 10000 inliers or more" in capsys.readouterr().out
    x, y, _, yaw = m.node_poses()["3"]
    view = ["localise", "--map", str(map_dir), "--world", "room", "--at", f"{x},{y},{yaw}"]
    code, out, _ = run(capsys, *view, "--json")
    assert code == 3 and out["node"] is None and not out["in_map"]
    assert main(view) == 3
    text = capsys.readouterr().out.splitlines()
    assert text[0].endswith(
        ": not in the map (no candidate has the 10000 verified inliers the map needs)"
    )
    rms = {
        c["node"]: "" if c["rms_deg"] is None else f", rms {c['rms_deg']:.2f} deg"
        for c in out["candidates"]
    }
    assert text[1:] == [
        f"    candidate node {c['node']} (score {c['score']:.3f}, {c['inliers']} inliers"
        f"{rms[c['node']]})"
        for c in out["candidates"]
    ]
    assert run(capsys, "map", "edit", str(map_dir), "--min-inliers", "20", "--no-log")[0] == 0
    assert Localiser(load_map(map_dir)).localise(m.snapshot("3")).node == "3"


def test_min_inliers_is_refused_where_the_map_does_not_count_inliers(map_dir, capsys):
    m = load_map(map_dir)
    m.localiser = dataclasses.replace(m.localiser, verify_rule="a-contrario")
    save_map(m, map_dir, overwrite=True)
    before = _unchanged(map_dir)
    code, _, err = run(capsys, "map", "edit", str(map_dir), "--min-inliers", "30", "--no-log")
    assert code == 2 and "verifies by 'a-contrario', not by a count" in err
    assert _unchanged(map_dir) == before


def test_merge_writes_a_joined_map_and_refuses_what_it_cannot_join(capsys, tmp_path):
    world, cam = make_world("room"), Equirectangular(256, 128)
    a = route_map(world, cam, _poses([(1, 1), (5, 1), (5, 4)]), spacing=0.8)
    b = route_map(world, cam, _poses([(5, 2), (5, 4), (1, 4)]), spacing=0.8, seed=1)
    save_map(a, tmp_path / "a")
    save_map(b, tmp_path / "b")
    out_dir = tmp_path / "m"
    args = ["map", "merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out_dir)]
    code, out, _ = run(capsys, *args, "--json", "--log", str(tmp_path / "merge.mcap"))
    assert code == 0 and out["joined"] and out["nodes"] == len(a) + len(b)
    assert out["merge_closures"][0]["closures"] >= 1
    assert (tmp_path / "merge.mcap").stat().st_size > 0
    info = run(capsys, "map", "info", str(out_dir), "--json")[1]
    assert sorted(set(info["node_maps"].values())) == [str(tmp_path / "a"), str(tmp_path / "b")]
    assert _index_whole(out_dir)
    before = _unchanged(out_dir)
    code, _, err = run(capsys, *args, "--no-log")
    assert code == 2 and "holds a map already" in err and _unchanged(out_dir) == before
    # One of its own maps as --out, even with --force, and one map given twice: refused.
    own = _unchanged(tmp_path / "a")
    for again in (str(tmp_path / "a"), f"{tmp_path}/./a/"):
        code, _, err = run(capsys, *args[:4], "--out", again, "--force", "--no-log")
        assert code == 2 and "is the command's own input" in err, err
        assert _unchanged(tmp_path / "a") == own
        code, _, err = run(capsys, "map", "merge", str(tmp_path / "a"), again, "--out",
                           str(tmp_path / "aa"), "--no-log")  # fmt: skip
        assert (
            code == 2 and err.endswith("; give each map once\n") and not (tmp_path / "aa").exists()
        )
    far = route_map(make_world("apartment"), cam, _poses([(3.0, 1.5), (5.2, 1.5)]), spacing=0.8)
    save_map(far, tmp_path / "far")
    apart = tmp_path / "apart"
    code, _, err = run(
        capsys,
        "map",
        "merge",
        str(tmp_path / "a"),
        str(tmp_path / "far"),
        "--out",
        str(apart),
        "--no-log",
    )
    assert code == 2 and "no overlap" in err and not apart.exists()
    code, _, err = run(capsys, "map", "merge", str(tmp_path / "a"), "--out", str(apart), "--no-log")
    assert code == 2 and "two maps or more" in err and not apart.exists()


def test_extend_adds_a_teach_run_in_place_and_a_crash_leaves_the_old_map(
    capsys, tmp_path, monkeypatch
):
    base = tmp_path / "base"
    build = ["map", "build", "--world", "room", "--step", "0.5", "--camera", "equirect:256x128"]
    code, first, _ = run(capsys, *build, "--out", str(base), "--json", "--no-log")
    assert code == 0
    before = _unchanged(base)

    def crash(step: str) -> None:
        if step == "index-written":
            raise OSError("disk gone")

    monkeypatch.setattr(_mapdir, "reached", crash)
    code, _, _ = run(capsys, *build, "--seed", "1", "--extend", str(base), "--no-log")
    assert code != 0 and _unchanged(base) == before and len(load_map(base)) == first["nodes"]
    monkeypatch.undo()
    code, out, _ = run(capsys, *build, "--seed", "1", "--extend", str(base), "--json", "--no-log")
    assert code == 0 and out["map"] == str(base)
    ext = out["extended"]
    assert ext["new_nodes"] >= 3 and ext["closures_to_map"] >= 1 and ext["run"] == "world:room"
    m = _index_whole(base)
    assert len(m) == first["nodes"] + ext["new_nodes"] == out["nodes"]
    origins = {d.get("source_map") for _, d in m.graph.nodes(data=True)}
    assert origins == {str(base), "world:room"}
    code, _, err = run(capsys, *build, "--extend", str(base), "--features", "200", "--no-log")
    assert code == 2 and "--features goes without --extend" in err
    code, _, err = run(capsys, *build[:-1], "equirect:128x64", "--extend", str(base), "--no-log")
    assert code == 2 and "is not the map's" in err and "do not merge" in err
    code, _, err = run(capsys, *build, "--extend", str(tmp_path / "none"), "--no-log")
    assert code == 2 and "no such map directory" in err
    assert np.isfinite(out["frames"])


def test_extend_with_images_takes_the_map_camera_and_needs_no_pose(capsys, tmp_path):
    from pathlib import Path

    images = Path(__file__).resolve().parent.parent / "datasets" / "apartment_seq" / "images"
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    names = sorted(p.name for p in images.iterdir())[:14]
    for name in names[:9]:
        shutil.copy(images / name, first / name)
    for name in names[6:]:  # overlaps the first run by three frames
        shutil.copy(images / name, second / name)
    base = tmp_path / "base"
    cam = str(images.parent / "camera.json")
    code, built, _ = run(
        capsys, "map", "build", "--images", str(first), "--camera", cam, "--out", str(base),
        "--json", "--no-log",
    )  # fmt: skip
    assert code == 0 and not load_map(base).node_poses()  # no poses: appearance joins them
    code, out, _ = run(
        capsys, "map", "build", "--images", str(second), "--extend", str(base), "--json",
        "--no-log",
    )  # fmt: skip
    assert code == 0, out
    assert out["extended"]["closures_to_map"] >= 1 and out["extended"]["run"] == f"images:{second}"
    assert out["nodes"] == built["nodes"] + out["extended"]["new_nodes"]
    assert _index_whole(base).camera == load_map(base).camera


def test_tmap2_names_named_nodes_and_closes_blocked_edges(map_dir, capsys, tmp_path):
    import yaml

    assert main(["map", "label", str(map_dir), "4", "window", "--no-log"]) == 0
    assert main(["map", "edit", str(map_dir), "--block-edge", "3,4", "--no-log"]) == 0
    out = tmp_path / "room.tmap2"
    assert main(["map", "export", str(map_dir), "--format", "tmap2", "--out", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    nodes = {n["node"]["name"]: n["node"] for n in doc["nodes"]}
    assert "window" in nodes and "4" not in nodes and "3" in nodes
    to_window = next(e for e in nodes["3"]["edges"] if e["node"] == "window")
    assert to_window["edge_id"] == "3_window" and to_window["restrictions_planning"] == "False"
    open_edge = next(e for e in nodes["window"]["edges"] if e["node"] == "5")
    assert open_edge["restrictions_planning"] == "True"
