"""map export --format nav2 against the Nav2 Route Server's GeoJSON loader.

``nav2_loader`` re-implements the rules of ``nav2_route``'s
``geojson_graph_file_loader.cpp`` (ros-navigation/navigation2) and its README's "File
Formats" conventions, rule by rule: 1-12 are the loader's (a breach makes it refuse the
file, throw, or silently attach edges to the wrong node), 13 the README's ("unique"
ids across nodes and edges, "strictly required for the Route Server to operate properly
in all of its features"; Nav2's own turtlebot4_graph.geojson repeats 6 edge ids and
still loads). Nav2's own ``sample_graph.geojson`` is the control that must pass them
all, and a broken copy of it must fail the rule it breaks."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from types import SimpleNamespace

import networkx as nx
import pytest
from shared import APARTMENT_MAP

from tests.test_export import square
from topo_nav.cli import main
from topo_nav.errors import InputError
from topo_nav.mapping.export import nav2_document, nav2_node_ids, to_nav2
from topo_nav.mapping.store import load_map

ROOT = Path(__file__).resolve().parents[1]
MAP = APARTMENT_MAP
SAMPLE = Path(__file__).parent / "fixtures" / "nav2" / "sample_graph.geojson"
MAX_UINT = 2**32 - 1
TRIGGERS = ("NODE", "ON_ENTER", "ON_EXIT")  # NLOHMANN_JSON_SERIALIZE_ENUM(OperationTrigger)


def _uint(v) -> bool:
    """nlohmann's is_number_unsigned: a JSON integer >= 0 (a bool is not a number)."""
    return type(v) is int and 0 <= v <= MAX_UINT


def _metadata_errors(value, where: str) -> list[str]:
    """convertMetaDataFromJson: objects recurse; arrays hold primitives; null fails."""
    if isinstance(value, dict):
        return [e for k, v in value.items() for e in _metadata_errors(v, f"{where}.{k}")]
    if isinstance(value, list):
        bad = [v for v in value if v is None or isinstance(v, dict | list)]
        return [f"{where}: an array of non-primitives"] if bad else []
    return [f"{where}: null"] if value is None else []


def _operation_errors(props: dict, where: str) -> list[str]:
    """convertOperationsFromJson: each operation has a type and a known trigger."""
    ops = props.get("operations", {})
    items = ops.values() if isinstance(ops, dict) else ops
    out = []
    for op in items:
        if not isinstance(op.get("type"), str) or op.get("trigger") not in TRIGGERS:
            out.append(f"{where}: operation without a type or a trigger of {TRIGGERS}")
        out += _metadata_errors(op.get("metadata", {}), f"{where}.operation.metadata")
    return out


def nav2_loader(doc: dict) -> tuple[list[str], nx.DiGraph]:
    """The loader's verdict on ``doc``: the rules it breaks (empty: it loads) and the
    directed graph the route server would hold (node id -> coordinates, edge costs)."""
    errors: list[str] = []
    features = doc.get("features")
    if doc.get("type") != "FeatureCollection" or not isinstance(features, list):
        return ["1 not a FeatureCollection with a features array"], nx.DiGraph()
    if any(not isinstance(f.get("geometry"), dict) for f in features):
        errors.append("2 a feature without a geometry object (the loader reads its type)")
    kinds = [(f.get("geometry") or {}).get("type") for f in features]
    nodes = [f for f, k in zip(features, kinds, strict=True) if k == "Point"]
    edges = [
        f for f, k in zip(features, kinds, strict=True) if k in ("LineString", "MultiLineString")
    ]
    if not nodes or not edges:
        errors.append("3 no nodes or no edges")
    g = nx.DiGraph()
    ids: list[int] = []
    for f in nodes:
        p = f.get("properties", {})
        if not _uint(p.get("id")):
            errors.append(f"4 node id {p.get('id')!r} is not an unsigned integer")
        c = f["geometry"].get("coordinates")
        if not (
            isinstance(c, list) and len(c) >= 2 and all(isinstance(v, int | float) for v in c[:2])
        ):
            errors.append(f"5 node {p.get('id')} has no [x, y] coordinates")
        if "frame" in p and not isinstance(p["frame"], str):
            errors.append(f"6 node {p.get('id')} frame is not a string")
        errors += [f"7 {e}" for e in _metadata_errors(p.get("metadata", {}), f"node {p.get('id')}")]
        errors += [f"8 {e}" for e in _operation_errors(p, f"node {p.get('id')}")]
        ids.append(p.get("id"))
        g.add_node(p.get("id"), xy=tuple(c[:2]) if isinstance(c, list) else None, props=p)
    if len(set(ids)) != len(ids):
        errors.append("9 node ids repeat")
    edge_ids = []
    for f in edges:
        p = f.get("properties", {})
        if not all(_uint(p.get(k)) for k in ("id", "startid", "endid")):
            errors.append(f"10 edge {p.get('id')!r}: id, startid, endid not all unsigned integers")
            continue
        if p["startid"] not in g or p["endid"] not in g:
            errors.append(f"11 edge {p['id']}: start or end id is not a node")
        if "cost" in p and not isinstance(p["cost"], int | float):
            errors.append(f"12 edge {p['id']}: cost is not a number")
        if "overridable" in p and not isinstance(p["overridable"], bool):
            errors.append(f"12 edge {p['id']}: overridable is not a bool")
        errors += [f"7 {e}" for e in _metadata_errors(p.get("metadata", {}), f"edge {p['id']}")]
        errors += [f"8 {e}" for e in _operation_errors(p, f"edge {p['id']}")]
        edge_ids.append(p["id"])
        g.add_edge(p["startid"], p["endid"], id=p["id"], cost=p.get("cost"), props=p)
    if len(set(edge_ids)) != len(edge_ids) or set(edge_ids) & set(ids):
        errors.append("13 ids are not unique across nodes and edges (the README's rule)")
    return errors, g


def test_the_loader_rules_accept_nav2s_own_sample_and_catch_what_breaks_them():
    sample = json.loads(SAMPLE.read_text())
    errors, g = nav2_loader(sample)
    assert errors == []
    assert g.number_of_nodes() == 9 and g.number_of_edges() == 24  # its 3x3 grid, both ways
    broken = {
        "4": lambda d: d["features"][0]["properties"].update(id="zero"),
        "9": lambda d: d["features"][1]["properties"].update(id=0),
        "11": lambda d: d["features"][9]["properties"].update(endid=99),
        "13": lambda d: d["features"][9]["properties"].update(id=3),
        "7": lambda d: d["features"][0]["properties"]["metadata"].update(gone=None),
        "2": lambda d: d["features"].append(
            {"type": "Feature", "properties": {}, "geometry": None}
        ),
    }
    for rule, breaks in broken.items():
        doc = copy.deepcopy(sample)
        breaks(doc)
        found, _ = nav2_loader(doc)
        assert any(e.split()[0] == rule for e in found), (rule, found)


def test_export_loads_with_every_rule_and_both_directions():
    m = square()
    m.graph.nodes["2"]["name"] = "kitchen"  # a place name (map label)
    m.graph.edges["1", "2"]["blocked"] = True
    doc = json.loads(to_nav2(m, frame="map"))
    errors, g = nav2_loader(doc)
    assert errors == []
    assert g.number_of_nodes() == 4 and g.number_of_edges() == 2 * m.graph.number_of_edges()
    ids = nav2_node_ids(m)
    assert ids == {"0": 0, "1": 1, "2": 2, "3": 3}  # integer node ids are kept
    for a, b, d in m.graph.edges(data=True):
        there, back = g.edges[ids[a], ids[b]], g.edges[ids[b], ids[a]]
        want = d["length"] if d["length"] is not None else math.dist(m.pose(a)[:2], m.pose(b)[:2])
        assert there["cost"] == back["cost"] == pytest.approx(want)
        assert there["props"]["metadata"]["kind"] == d["kind"]
    assert g.edges[1, 2]["props"]["metadata"]["blocked"] is True
    assert g.edges[3, 0]["cost"] == pytest.approx(2.0)  # the loop closure: the straight line
    for n in m.nodes:
        props = g.nodes[ids[n]]["props"]
        assert props["frame"] == "map" and props["metadata"]["keyframe"] == n
        assert g.nodes[ids[n]]["xy"] == pytest.approx(m.pose(n)[:2])
    assert g.nodes[2]["props"]["metadata"]["name"] == "kitchen"
    assert g.nodes[1]["props"]["metadata"]["name"] == "1"
    assert nx.shortest_path(g, 0, 2, weight="cost") in ([0, 1, 2], [0, 3, 2])


def test_node_ids_that_are_not_all_integers_are_numbered():
    assert nav2_node_ids(SimpleNamespace(nodes=["7", "40"])) == {"7": 7, "40": 40}
    assert nav2_node_ids(SimpleNamespace(nodes=["7", "040", "a"])) == {"7": 0, "040": 1, "a": 2}
    assert nav2_node_ids(SimpleNamespace(nodes=["1", str(2**32)])) == {"1": 0, str(2**32): 1}


def test_nav2_refuses_maps_it_cannot_write():
    with pytest.raises(InputError, match="--format nav2 needs a pose on every node; 1 of 4"):
        nav2_document(square(True))
    lonely = square()
    lonely.graph.remove_edges_from(list(lonely.graph.edges))
    with pytest.raises(InputError, match="at least one edge"):
        nav2_document(lonely)


def test_map_export_nav2_and_geojson_write_the_route_graph(tmp_path, capsys):
    m = load_map(MAP)
    for fmt in ("nav2", "geojson"):
        out = tmp_path / f"a.{fmt}"
        argv = ["map", "export", str(MAP), "--format", fmt, "--out", str(out), "--json"]
        assert main(argv) == 0
        assert json.loads(capsys.readouterr().out)["bytes"] == out.stat().st_size
    assert (tmp_path / "a.nav2").read_bytes() == (tmp_path / "a.geojson").read_bytes()
    errors, g = nav2_loader(json.loads((tmp_path / "a.nav2").read_text()))
    assert errors == []
    assert g.number_of_nodes() == len(m) and g.number_of_edges() == 2 * m.graph.number_of_edges()
    assert nx.is_strongly_connected(g) == nx.is_connected(m.graph)
    argv = ["map", "export", str(MAP), "--format", "nav2", "--frame", "no frame"]
    assert main([*argv, "--out", str(tmp_path / "b.nav2")]) == 2
    assert "--frame must be a TF frame name" in capsys.readouterr().err
    assert not (tmp_path / "b.nav2").exists()


def test_map_export_names_its_file_for_what_opens_it_and_refuses_flags_it_ignores(tmp_path, capsys):
    import shutil

    shutil.copytree(MAP, tmp_path / "m")
    assert main(["map", "export", str(tmp_path / "m"), "--format", "nav2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["out"] == str((tmp_path / "m.geojson").resolve())
    for fmt, flag, value, formats in (
        ("graphml", "--ros-distro", "noetic", "tmap2"),
        ("nav2", "--ros-distro", "jazzy", "tmap2"),
        ("graphml", "--frame", "odom", "tmap2 or nav2 or geojson"),
        ("rrd", "--frame", "odom", "tmap2 or nav2 or geojson"),
        ("graphml", "--name", "lab", "tmap2 or nav2 or geojson or rrd"),
    ):
        out = tmp_path / f"x.{fmt}"
        argv = ["map", "export", str(MAP), "--format", fmt, flag, value, "--out", str(out)]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"topo-nav: error: {flag} goes with --format {formats}, not {fmt}"]
        assert not out.exists()
