"""TopoMap: graph building, the map format's round trip, and its one-line errors."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.errors import InputError
from topo_nav.mapping.localise import LocaliserConfig, PlaceIndex
from topo_nav.mapping.store import (
    FORMAT_VERSION,
    bytes_on_disk,
    data_dir,
    load_map,
    save_map,
)
from topo_nav.mapping.topomap import Origin, TopoMap, map_record
from topo_nav.vision.camera import Equirectangular, fisheye150
from topo_nav.vision.features import FeatureConfig
from topo_nav.vision.matching import VisionConfig

VISION = VisionConfig(planar=True, features=FeatureConfig(max_features=50), threshold_deg=0.7)
LOCALISER = LocaliserConfig(branching=4, depth=2, train_descriptors=50, candidates=3)


def _snapshot(rng: np.random.Generator, n: int, pose: bool = True, thumb: bool = True) -> Snapshot:
    b = rng.normal(size=(n, 3))
    return Snapshot(
        keypoints_px=rng.uniform(0, 512, (n, 2)),
        bearings=b / np.linalg.norm(b, axis=1, keepdims=True),
        descriptors=rng.integers(0, 256, (n, 32), dtype=np.uint8),
        thumbnail=rng.integers(0, 256, (8, 16, 3), dtype=np.uint8) if thumb else None,
        pose=tuple(float(v) for v in rng.normal(size=4)) if pose else None,
    )


def _map(rng: np.random.Generator, nodes: int = 6, camera=None) -> TopoMap:
    m = TopoMap(camera=camera or Equirectangular(512, 256), vision=VISION, localiser=LOCALISER)
    for i in range(nodes):
        snap = _snapshot(rng, int(rng.integers(0, 40)), pose=i % 2 == 0, thumb=i != 3)
        m.add_node(str(i), snap, f"{i:06d}.jpg", 0.5 * i if i != 1 else None)
    for i in range(nodes - 1):
        m.add_edge(str(i), str(i + 1), "sequential", 0.5 + i, 30 + i, 20 + i)
    m.add_edge("0", str(nodes - 1), "loop_closure", None, 44, 33)
    return m


def _same_snapshot(a: Snapshot, b: Snapshot) -> bool:
    same_thumb = (a.thumbnail is None and b.thumbnail is None) or (
        a.thumbnail is not None
        and b.thumbnail is not None
        and np.array_equal(a.thumbnail, b.thumbnail)
    )
    return (
        np.array_equal(a.keypoints_px, b.keypoints_px)
        and np.array_equal(a.bearings, b.bearings)
        and np.array_equal(a.descriptors, b.descriptors)
        and a.descriptors.dtype == b.descriptors.dtype
        and same_thumb
        and a.pose == b.pose
    )


@pytest.mark.parametrize("camera", [Equirectangular(512, 256), fisheye150(640, 480)])
def test_round_trip_keeps_everything(tmp_path, camera):
    m = _map(np.random.default_rng(1), camera=camera)
    m.index = PlaceIndex.build({n: m.snapshot(n).descriptors for n in m.nodes}, LOCALISER)
    save_map(m, tmp_path / "m", keyframes=True)
    back = load_map(tmp_path / "m")
    assert back.nodes == m.nodes
    assert back.camera == camera
    assert back.vision == VISION and back.localiser == LOCALISER
    assert back.origin("2") == Origin("000002.jpg", 1.0)
    assert back.origin("1") == Origin("000001.jpg", None)
    for n in m.nodes:
        assert _same_snapshot(m.snapshot(n), back.snapshot(n))
    assert sorted(back.graph.edges(data=True)) == sorted(m.graph.edges(data=True))
    assert back.loop_closures() == [("0", "5")]
    assert back.graph.edges["0", "1"]["length"] == 0.5
    assert back.graph.edges["0", "5"]["length"] is None
    assert set(back.node_poses()) == {"0", "2", "4"}
    assert back.index.node_ids == m.index.node_ids
    query = m.snapshot("4").descriptors
    assert np.array_equal(back.index.scores(query), m.index.scores(query))
    assert len(list((data_dir(tmp_path / "m") / "keyframes").glob("*.jpg"))) == 5  # node 3 has none


def test_map_json_is_plain_node_link_data(tmp_path):
    m = _map(np.random.default_rng(2))
    save_map(m, tmp_path / "m")
    doc = json.loads((tmp_path / "m" / "map.json").read_text())
    assert doc["format"] == "topo_nav.map" and doc["version"] == FORMAT_VERSION == 3
    keys = {"format", "version", "camera", "vision", "localiser", "meta", "data", "index", "graph"}
    assert set(doc) == keys
    assert doc["camera"] == {"model": "equirectangular", "width": 512, "height": 256}
    assert doc["vision"]["features"]["max_features"] == 50 and doc["vision"]["planar"] is True
    assert doc["localiser"]["branching"] == 4 and doc["index"] is None
    assert {"nodes", "edges"} <= set(doc["graph"])
    assert all(isinstance(n["id"], str) for n in doc["graph"]["nodes"])
    node = doc["graph"]["nodes"][4]
    assert node["image"] == "000004.jpg" and node["stamp"] == 2.0 and len(node["pose"]) == 4
    assert data_dir(tmp_path / "m") == tmp_path / "m" / doc["data"]
    with np.load(data_dir(tmp_path / "m") / "snapshots.npz", allow_pickle=False) as z:
        assert z["offsets"].shape == (7,)
    files = [tmp_path / "m" / "map.json", *data_dir(tmp_path / "m").iterdir()]
    assert bytes_on_disk(tmp_path / "m") == sum(f.stat().st_size for f in files)


def _flat_layout(root):
    """Turn a saved map into the layout of versions 1 and 2: the files in the directory."""
    gen = data_dir(root)
    for f in gen.iterdir():
        f.rename(root / f.name)
    gen.rmdir()
    doc = json.loads((root / "map.json").read_text())
    del doc["data"]
    doc["version"] = 2
    (root / "map.json").write_text(json.dumps(doc))
    return doc


def test_a_version_1_map_still_loads(tmp_path):
    """Version 1 kept the vision settings under "features" and the localiser's in meta."""
    save_map(_map(np.random.default_rng(10)), tmp_path / "m")
    js = tmp_path / "m" / "map.json"
    doc = _flat_layout(tmp_path / "m")
    doc["version"] = 1
    doc["features"] = {**doc.pop("vision"), "direction": "bisector", "weighting": "linear"}
    doc["meta"] = {"frames": 6, "localiser": doc.pop("localiser")}
    for node in doc["graph"]["nodes"]:
        del node["image"], node["stamp"]
    js.write_text(json.dumps(doc))
    back = load_map(tmp_path / "m")
    assert back.vision == VISION and back.localiser == LOCALISER
    assert back.meta == {"frames": 6}
    assert back.origin("0") == Origin("", None)


def test_map_record_lists_the_graph():
    m = _map(np.random.default_rng(11))
    r = map_record(m)
    assert r.node_ids == tuple(str(i) for i in range(6))
    assert set(r.node_poses) == {"0", "2", "4"} and r.node_poses["2"] == m.pose("2")
    assert len(r.edges) == 6 and r.loop_closures == (("0", "5"),)


def test_adding_a_node_drops_the_stale_index():
    m = _map(np.random.default_rng(12))
    m.index = PlaceIndex.build({n: m.snapshot(n).descriptors for n in m.nodes}, LOCALISER)
    m.add_node("6", m.snapshot("0"))
    assert m.index is None


def test_float32_storage_is_exact_after_add_node(tmp_path):
    m = _map(np.random.default_rng(3))
    before = {n: m.snapshot(n).bearings.copy() for n in m.nodes}
    save_map(m, tmp_path / "m")
    back = load_map(tmp_path / "m")
    assert all(np.array_equal(before[n], back.snapshot(n).bearings) for n in m.nodes)
    assert all(
        np.max(np.abs(np.linalg.norm(before[n], axis=1) - 1), initial=0) < 1e-6 for n in m.nodes
    )


def test_save_replaces_an_existing_map_only_when_asked(tmp_path):
    rng = np.random.default_rng(4)
    save_map(_map(rng, nodes=4), tmp_path / "m")
    with pytest.raises(InputError, match="holds a map already"):
        save_map(_map(rng, nodes=7), tmp_path / "m")
    assert len(load_map(tmp_path / "m")) == 4
    save_map(_map(rng, nodes=7), tmp_path / "m", overwrite=True)
    assert len(load_map(tmp_path / "m")) == 7
    assert sorted(os.listdir(tmp_path)) == ["m"]  # nothing written beside it
    live = data_dir(tmp_path / "m").name
    assert sorted(os.listdir(tmp_path / "m")) == sorted(["map.json", live])  # no old data


def test_add_edge_and_node_check_their_input():
    m = _map(np.random.default_rng(5))
    with pytest.raises(ValueError, match="already in the map"):
        m.add_node("0", m.snapshot("0"))
    with pytest.raises(ValueError, match="not a node"):
        m.add_edge("0", "99")
    with pytest.raises(ValueError, match="edge kind"):
        m.add_edge("0", "2", kind="teleport")
    with pytest.raises(ValueError, match="length"):
        m.add_edge("0", "2", length=-1.0)
    with pytest.raises(ValueError, match=r"edge length must be .* got 'abc'"):
        m.add_edge("0", "2", length="abc")
    with pytest.raises(ValueError, match="edge matches must be a count >= 0, got None"):
        m.add_edge("0", "2", matches=None)
    with pytest.raises(ValueError, match="node stamp must be a finite number or None, got 'x'"):
        m.add_node("7", m.snapshot("0"), stamp="x")
    assert m.next_node_id() == "6"
    with pytest.raises(ValueError, match="edge kind must be one of sequential, loop_closure"):
        m.edges("bogus")


def test_missing_map_and_missing_files(tmp_path):
    with pytest.raises(InputError, match="no such map directory"):
        load_map(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"map\.json: missing"):
        load_map(tmp_path / "empty")
    save_map(_map(np.random.default_rng(6)), tmp_path / "m")
    (data_dir(tmp_path / "m") / "snapshots.npz").unlink()
    with pytest.raises(InputError, match=r"snapshots\.npz: missing"):
        load_map(tmp_path / "m")


def test_truncated_and_foreign_files(tmp_path):
    save_map(_map(np.random.default_rng(7)), tmp_path / "m")
    npz = data_dir(tmp_path / "m") / "snapshots.npz"
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    with pytest.raises(InputError, match=r"snapshots\.npz: unreadable or truncated"):
        load_map(tmp_path / "m")
    js = tmp_path / "m" / "map.json"
    js.write_text(js.read_text()[:100])
    with pytest.raises(InputError, match=r"map\.json: not valid JSON"):
        load_map(tmp_path / "m")
    js.write_text(json.dumps({"format": "something.else", "version": 1}))
    with pytest.raises(InputError, match="not a topo_nav map"):
        load_map(tmp_path / "m")


def test_wrong_version_and_wrong_shapes(tmp_path):
    save_map(_map(np.random.default_rng(8)), tmp_path / "m")
    js = tmp_path / "m" / "map.json"
    doc = json.loads(js.read_text())
    js.write_text(json.dumps({**doc, "version": 99}))
    with pytest.raises(
        InputError, match=r"unsupported map version 99 \(expected one of \(1, 2, 3\)"
    ):
        load_map(tmp_path / "m")
    js.write_text(json.dumps({**doc, "version": True}))
    with pytest.raises(InputError, match="unsupported map version true"):
        load_map(tmp_path / "m")
    js.write_text(json.dumps(doc))
    npz = data_dir(tmp_path / "m") / "snapshots.npz"
    with np.load(npz, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["bearings"] = arrays["bearings"][:, :2]
    np.savez(npz, **arrays)
    with pytest.raises(
        InputError, match=r"snapshots\.npz: bearings: expected shape \(\d+, 3\), got \(\d+, 2\)"
    ):
        load_map(tmp_path / "m")


def test_foreign_node_set_is_refused(tmp_path):
    save_map(_map(np.random.default_rng(9)), tmp_path / "m")
    js = tmp_path / "m" / "map.json"
    doc = json.loads(js.read_text())
    doc["graph"]["nodes"].append({"id": "zz", "features": 0, "pose": None})
    js.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"differ from map\.json"):
        load_map(tmp_path / "m")


def _edit_json(root, edit):
    js = root / "map.json"
    doc = json.loads(js.read_text())
    edit(doc)
    js.write_text(json.dumps(doc))


def _edit_npz(path, edit):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    np.savez(path, **arrays)


def _set(d, key, value):
    d[key] = value


JSON_CASES = {
    "index_str": (lambda d: _set(d, "index", "yes"), r"index: expected an object, got \"yes\""),
    "graph_str": (lambda d: _set(d, "graph", "abc"), r"graph: expected an object, got \"abc\""),
    "pose_int": (
        lambda d: _set(d["graph"]["nodes"][3], "pose", 5),
        r"graph\.nodes\[3\]\.pose: expected null or 4 finite numbers \[x, y, z, yaw\], got 5",
    ),
    "pose_str": (
        lambda d: _set(d["graph"]["nodes"][3], "pose", ["x", 0, 0, 0]),
        r"graph\.nodes\[3\]\.pose: expected .*got \[\"x\", 0, 0, 0\]",
    ),
    "pose_nan": (
        lambda d: _set(d["graph"]["nodes"][0], "pose", [float("nan"), 0, 0, 0]),
        r"graph\.nodes\[0\]\.pose: expected null or 4 finite numbers",
    ),
    "length_str": (
        lambda d: _set(d["graph"]["edges"][0], "length", "abc"),
        r"graph\.edges\[0\]\.length: expected a finite number >= 0, got \"abc\"",
    ),
    "matches_null": (
        lambda d: _set(d["graph"]["edges"][0], "matches", None),
        r"graph\.edges\[0\]\.matches: expected an integer >= 0, got null",
    ),
    "camera_empty": (lambda d: _set(d, "camera", {}), r"camera: expected null or a camera object"),
    "features_str": (
        lambda d: _set(d["vision"], "features", "abc"),
        r"vision\.features: expected an object, got \"abc\"",
    ),
    "max_features_bool": (
        lambda d: _set(d["vision"]["features"], "max_features", True),
        r"vision\.features\.max_features: expected an integer, got true",
    ),
    "meta_list": (lambda d: _set(d, "meta", [1]), r"meta: expected an object, got \[1\]"),
    "tiles_str": (
        lambda d: _set(d["vision"], "tiles", "abc"),
        r"vision\.tiles: expected an object or null, got \"abc\"",
    ),
    "tiles_count_str": (
        lambda d: _set(d["vision"], "tiles", {"count": "x"}),
        r"vision\.tiles\.count: expected an integer, got \"x\"",
    ),
    "edge_to_nowhere": (
        lambda d: d["graph"]["nodes"].pop(),
        r"graph\.edges\[\d+\]\.(source|target): expected the id of a node in graph\.nodes",
    ),
    "directed": (
        lambda d: _set(d["graph"], "directed", True),
        r"graph\.directed: expected false, got true",
    ),
    "index_outside": (
        lambda d: _set(d["index"], "file", "../../../etc/evil.npz"),
        r"index\.file: expected a file name inside the map directory",
    ),
    "data_outside": (
        lambda d: _set(d, "data", "../elsewhere"),
        r"data: expected the name of a generation",
    ),
}


@pytest.mark.parametrize("case", sorted(JSON_CASES))
def test_type_confusion_in_map_json_is_one_error_naming_the_field(tmp_path, case):
    m = _map(np.random.default_rng(20))
    m.index = PlaceIndex.build({n: m.snapshot(n).descriptors for n in m.nodes}, LOCALISER)
    save_map(m, tmp_path / "m")
    edit, message = JSON_CASES[case]
    _edit_json(tmp_path / "m", edit)
    with pytest.raises(InputError, match=r"map\.json: " + message) as info:
        load_map(tmp_path / "m")
    assert "\n" not in str(info.value)


def test_deep_or_huge_json_is_refused_before_parsing(tmp_path, monkeypatch):
    from topo_nav.mapping import _mapcheck

    save_map(_map(np.random.default_rng(21)), tmp_path / "m")
    js = tmp_path / "m" / "map.json"
    doc = js.read_text()
    js.write_text(
        doc.replace('"meta": {', '"deep": ' + "[" * 200_000 + "]" * 200_000 + ', "meta": {')
    )
    with pytest.raises(InputError, match=r"map\.json: nested 200001 deep, more than the 64"):
        load_map(tmp_path / "m")
    js.write_text(doc)
    monkeypatch.setattr(_mapcheck, "MAX_JSON_BYTES", 100)
    with pytest.raises(InputError, match=r"map\.json: \d+ bytes, more than the 100"):
        load_map(tmp_path / "m")


def _zero_bearing(a):
    a["bearings"][2] = 0.0


def _nan_bearing(a):
    a["bearings"][1, 0] = np.nan


NPZ_CASES = {
    "snapshots.npz": {
        "bearings_nan": (_nan_bearing, r"bearings: holds non-finite values"),
        "bearings_zero": (_zero_bearing, r"bearings: row 2 has length 0, expected 1"),
        "desc_float": (
            lambda a: _set(a, "descriptors", a["descriptors"].astype(np.float32)),
            r"descriptors: expected uint8 values, got dtype float32",
        ),
        "offsets_str": (
            lambda a: _set(a, "offsets", a["offsets"].astype(str)),
            r"offsets: expected integer values, got dtype <U21",
        ),
        "thumb_neg": (
            lambda a: _set(a, "thumbnail_shapes", -a["thumbnail_shapes"]),
            r"thumbnail_shapes: row 0: expected \(0, 0, 0\) or \(h, w, 3\)",
        ),
    },
    "index.npz": {
        "place_oob": (
            lambda a: _set(a, "inv_place", a["inv_place"] + 100),
            r"inv_place: expected places in \[0, 6\)",
        ),
        "places_empty": (
            lambda a: _set(a, "inv_places", np.zeros(0, np.int64)),
            r"inv_places: expected shape \(1\), got \(0,\)",
        ),
        "idf_nan": (
            lambda a: _set(a, "inv_idf", np.full_like(a["inv_idf"], np.nan)),
            r"inv_idf: holds non-finite values",
        ),
        "ptr_falls": (
            lambda a: _set(a, "inv_word_ptr", a["inv_word_ptr"][::-1].copy()),
            r"inv_word_ptr: expected offsets rising from 0",
        ),
    },
}


@pytest.mark.parametrize(
    ("file", "case"), [(f, c) for f, cases in sorted(NPZ_CASES.items()) for c in sorted(cases)]
)
def test_bad_arrays_are_one_error_naming_the_file_and_array(tmp_path, file, case):
    m = _map(np.random.default_rng(22))
    m.index = PlaceIndex.build({n: m.snapshot(n).descriptors for n in m.nodes}, LOCALISER)
    save_map(m, tmp_path / "m")
    edit, message = NPZ_CASES[file][case]
    _edit_npz(data_dir(tmp_path / "m") / file, edit)
    with pytest.raises(InputError, match=file.replace(".", r"\.") + ": " + message):
        load_map(tmp_path / "m")
