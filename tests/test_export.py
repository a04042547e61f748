"""map export: GraphML, tmap2 and .rrd, each read back by a real parser (the Nav2
route graph, --format nav2 / geojson, in tests/test_export_nav2.py)."""

from __future__ import annotations

import io
import json
import math
import re
from datetime import UTC, datetime
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from shared import APARTMENT_MAP

from topo_nav.cli import main
from topo_nav.core.snapshot import Snapshot
from topo_nav.errors import InputError
from topo_nav.mapping.export import (
    tmap2_document,
    to_graphml,
    to_tmap2,
    zone_radius,
)
from topo_nav.mapping.store import load_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.vision.camera import Equirectangular

yaml = pytest.importorskip("yaml")
ROOT = Path(__file__).resolve().parents[1]
MAP = APARTMENT_MAP


def _snapshot(rng: np.random.Generator, n: int, pose) -> Snapshot:
    b = rng.normal(size=(n, 3))
    return Snapshot(
        keypoints_px=rng.uniform(0, 512, (n, 2)),
        bearings=b / np.linalg.norm(b, axis=1, keepdims=True),
        descriptors=rng.integers(0, 256, (n, 32), dtype=np.uint8),
        thumbnail=rng.integers(0, 256, (8, 16, 3), dtype=np.uint8),
        pose=pose,
    )


def square(with_unposed: bool = False) -> TopoMap:
    """Four nodes on a 2 m square (yaw 0, pi/2, pi, -pi/2), a loop closure 3 - 0."""
    rng = np.random.default_rng(0)
    m = TopoMap(camera=Equirectangular(64, 32))
    corners = [(0.0, 0.0, 1.0, 0.0), (2.0, 0.0, 1.0, math.pi / 2)]
    corners += [(2.0, 2.0, 1.0, math.pi), (0.0, 2.0, 1.2, -math.pi / 2)]
    for i, p in enumerate(corners):
        pose = None if with_unposed and i == 2 else p
        m.add_node(str(i), _snapshot(rng, 10 + i, pose), f"{i:03d}.jpg", 0.5 * i)
    for i in range(3):
        m.add_edge(str(i), str(i + 1), "sequential", 2.0 + 0.1 * i, 40 + i, 30 + i)
    m.add_edge("3", "0", "loop_closure", None, 50, 35)
    return m


def test_graphml_round_trip_through_networkx():
    m = square()
    g = nx.read_graphml(io.BytesIO(to_graphml(m).encode()))
    assert sorted(g.nodes) == ["0", "1", "2", "3"] and g.number_of_edges() == 4
    for n in m.nodes:
        d = g.nodes[n]
        assert [d["x"], d["y"], d["z"], d["yaw"]] == pytest.approx(m.pose(n))
        assert d["features"] == len(m.snapshot(n)) and d["source"] == f"{int(n):03d}.jpg"
        assert d["stamp"] == pytest.approx(0.5 * int(n))
    assert g.edges["0", "1"]["length"] == pytest.approx(2.0)
    assert g.edges["2", "3"]["kind"] == "sequential" and g.edges["2", "3"]["inliers"] == 32
    assert g.edges["3", "0"]["kind"] == "loop_closure" and "length" not in g.edges["3", "0"]
    unposed = nx.read_graphml(io.BytesIO(to_graphml(square(True)).encode()))
    assert "x" not in unposed.nodes["2"] and unposed.nodes["1"]["x"] == 2.0


def test_tmap2_has_the_schema_keys_and_the_poses():
    m = square()
    when = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    doc = yaml.safe_load(to_tmap2(m, "lab", updated=when))
    assert doc == tmap2_document(m, "lab", updated=when)  # the YAML holds the document
    # the top-level keys of LCAS topological_navigation's (humble-dev) network_autogen.tmap2
    assert {"meta", "metric_map", "name", "nodes", "pointset", "transformation"} <= set(doc)
    assert doc["meta"]["last_updated"] == "2026-01-02_03-04-05"
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}_\d{2}-\d{2}-\d{2}", doc["meta"]["last_updated"])
    assert doc["name"] == doc["pointset"] == doc["metric_map"] == "lab"
    assert doc["transformation"]["parent"] == "map"
    assert len(doc["nodes"]) == 4
    edges = 0
    for entry in doc["nodes"]:
        assert {"map", "node", "pointset"} <= set(entry["meta"])
        node = entry["node"]
        assert {"edges", "name", "parent_frame"} <= set(node)
        assert entry["meta"]["node"] == node["name"] and node["parent_frame"] == "map"
        x, y, z, yaw = m.pose(node["name"])
        pos, q = node["pose"]["position"], node["pose"]["orientation"]
        assert [pos["x"], pos["y"], pos["z"]] == pytest.approx([x, y, z])
        assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(yaw)
        assert math.hypot(q["z"], q["w"]) == pytest.approx(1.0) and q["x"] == q["y"] == 0
        assert len(node["verts"]) == 8
        for e in node["edges"]:
            assert {"edge_id", "node", "action"} <= set(e)
            # ROS 2: config/navigation_goal.yaml's action, type and goal template
            assert (e["action"], e["action_type"]) == (
                "NavigateToPose",
                "geometry_msgs/PoseStamped",
            )
            assert e["goal"] == {
                "target_pose": {"header": {"frame_id": "$node.parent_frame"}, "pose": "$node.pose"}
            }
            assert e["edge_id"] == f"{node['name']}_{e['node']}"
            assert m.graph.has_edge(node["name"], e["node"])
        edges += len(node["edges"])
    assert edges == 2 * m.graph.number_of_edges()  # directed, both ways
    first = doc["nodes"][0]["node"]["edges"]
    assert {e["node"]: e["properties"]["kind"] for e in first} == {
        "1": "sequential",
        "3": "loop_closure",
    }


def test_tmap2_tags_a_named_place():
    m = square()
    m.graph.nodes["2"]["name"] = "kitchen"
    metas = {e["meta"]["node"]: e["meta"] for e in tmap2_document(m)["nodes"]}
    assert metas["kitchen"]["tag"] == ["kitchen"] and "tag" not in metas["1"]  # named by it


def test_tmap2_for_ros_1_has_move_base_edges(tmp_path, capsys):
    doc = tmap2_document(square(), ros=1)
    edges = [e for entry in doc["nodes"] for e in entry["node"]["edges"]]
    assert {(e["action"], e["action_type"]) for e in edges} == {
        ("move_base", "move_base_msgs/MoveBaseGoal")
    }
    with pytest.raises(InputError, match="ROS 1 or 2"):
        tmap2_document(square(), ros=3)
    for distro, action in (("noetic", "move_base"), ("humble", "NavigateToPose")):
        out = tmp_path / f"{distro}.tmap2"
        argv = ["map", "export", str(MAP), "--format", "tmap2", "--ros-distro", distro]
        assert main([*argv, "--out", str(out), "--frame", "odom"]) == 0
        written = yaml.safe_load(out.read_text())["nodes"][0]["node"]
        assert written["edges"][0]["action"] == action and written["parent_frame"] == "odom"
    capsys.readouterr()


def test_tmap2_zone_and_errors():
    poses = {"a": (0.0, 0.0, 0.0, 0.0), "b": (0.8, 0.0, 0.0, 0.0), "c": (9.0, 0.0, 0.0, 0.0)}
    assert zone_radius(poses) == pytest.approx(0.4)  # half the closest gap
    assert zone_radius({"a": (0.0, 0.0, 0.0, 0.0)}) == pytest.approx(0.75)
    verts = tmap2_document(square())["nodes"][0]["node"]["verts"]
    assert max(math.hypot(v["x"], v["y"]) for v in verts) == pytest.approx(0.75, abs=1e-5)
    with pytest.raises(InputError, match="1 of 4 have none"):
        to_tmap2(square(True))
    with pytest.raises(InputError, match="one word"):
        to_tmap2(square(), "two words")


def test_map_export_command_every_format(tmp_path, capsys):
    m = load_map(MAP)
    for fmt in ("graphml", "tmap2"):
        out = tmp_path / f"a.{fmt}"
        assert main(["map", "export", str(MAP), "--format", fmt, "--out", str(out), "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["nodes"] == len(m) == 60 and out.stat().st_size == result["bytes"]
        assert not list(tmp_path.glob(".*.tmp"))  # written through a renamed temporary
    g = nx.read_graphml(tmp_path / "a.graphml")
    assert g.number_of_nodes() == len(m) and g.number_of_edges() == m.graph.number_of_edges()
    doc = yaml.safe_load((tmp_path / "a.tmap2").read_text())
    assert doc["name"] == "apartment" and len(doc["nodes"]) == len(m)
    by_name = {e["node"]["name"]: e["node"] for e in doc["nodes"]}
    for n in m.nodes:
        pos = by_name[n]["pose"]["position"]
        assert [pos["x"], pos["y"], pos["z"]] == pytest.approx(m.pose(n)[:3])


def test_map_export_errors(tmp_path, capsys):
    assert main(["map", "export", str(MAP), "--format", "tmap2", "--out", str(tmp_path)]) != 0
    assert "is a directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["map", "export", str(MAP), "--format", "dot"])


def test_map_export_rrd_read_back_with_rerun(tmp_path, capsys):
    chunks = pytest.importorskip("rerun.chunk", reason="rerun.chunk needs a newer rerun-sdk")
    m = load_map(MAP)
    out = tmp_path / "map.rrd"
    assert main(["map", "export", str(MAP), "--format", "rrd", "--out", str(out)]) == 0
    assert "60 nodes" in capsys.readouterr().out
    rows: dict[str, list] = {}
    for chunk in chunks.RrdReader(out).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name and not name.startswith("rerun."):
                rows.setdefault(f"{chunk.entity_path}|{name}", []).extend(
                    batch.column(name).to_pylist()
                )
    (nodes,) = rows["/map_graph|GraphNodes:node_ids"]
    assert sorted(nodes) == sorted(m.nodes)
    (points,) = rows["/world/map/nodes|Points3D:positions"]
    want = np.array([m.pose(n)[:3] for n in m.nodes])
    assert np.allclose(np.array(points), want, atol=1e-5)
    thumbs = rows["/keyframe/thumbnail|Image:buffer"]
    assert len(thumbs) == len(m)
    (first,) = thumbs[0]  # the BGR pixels of node 0's thumbnail, as they are
    assert bytes(first) == m.snapshot(m.nodes[0]).thumbnail.tobytes()
    assert len(rows["/world/map/keyframe|Points3D:positions"]) == len(m)
    (strips,) = rows["/world/map/edges|LineStrips3D:strips"]
    (loops,) = rows["/world/map/loop_closures|LineStrips3D:strips"]
    assert len(strips) == len(m.edges("sequential")) and len(loops) == len(m.loop_closures())
    (pairs,) = rows["/map_graph|GraphEdges:edges"]
    assert len(pairs) == m.graph.number_of_edges()
