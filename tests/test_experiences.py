"""Multi-experience maps: a node's learned snapshots, bounded, saved and loaded; the
localiser answering with a node's closest experience; ``follow --learn`` growing the
map on disk and ``map info`` counting experiences."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from seq_map import sequence_map

from topo_nav.cli import main
from topo_nav.core.snapshot import Snapshot
from topo_nav.errors import InputError
from topo_nav.mapping.localise import Localiser, LocaliserConfig, ensure_index
from topo_nav.mapping.store import data_dir, load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.mapping.verify import verify
from topo_nav.sim.conditions import ConditionedView, Conditions
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.teach_repeat import route_map
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import snapshot_from_image


def _snap(rng: np.random.Generator, n: int, pose=None) -> Snapshot:
    b = rng.normal(size=(n, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return Snapshot(
        rng.uniform(0, 100, (n, 2)),
        b,
        rng.integers(0, 256, (n, 32), dtype=np.uint8),
        rng.integers(0, 256, (8, 16, 3), dtype=np.uint8),
        pose,
    )


def _tiny_map(rng) -> TopoMap:
    m = TopoMap(camera=Equirectangular(64, 32))
    for i in range(3):
        m.add_node(str(i), _snap(rng, 30 + i, (float(i), 0.0, 1.0, 0.0)), f"f{i}.png", float(i))
    m.add_edge("0", "1", length=1.0)
    m.add_edge("1", "2", length=1.0)
    return m


def test_experiences_are_bounded_saved_and_loaded(tmp_path):
    rng = np.random.default_rng(0)
    m = _tiny_map(rng)
    taught = m.snapshot("1")
    learned = [_snap(rng, 20 + k) for k in range(4)]
    counts = [m.add_experience("1", s, max_experiences=3) for s in learned]
    assert counts == [2, 3, 3, 3]  # the taught one and the two newest
    exps = m.experiences("1")
    assert exps[0] is taught
    assert [len(s) for s in exps] == [31, 22, 23]
    assert m.experience_counts() == {"0": 1, "1": 3, "2": 1}
    assert m.add_experience("2", learned[0], max_experiences=1) == 1  # taught only
    save_map(m, tmp_path / "m", keyframes=True)
    doc = json.loads((tmp_path / "m" / "map.json").read_text())
    assert doc["experiences"] == {"file": "experiences.npz", "count": 2}
    assert (data_dir(tmp_path / "m") / "experiences.npz").is_file()
    back = load_map(tmp_path / "m")
    assert back.experience_counts() == {"0": 1, "1": 3, "2": 1}
    for a, b in zip(m.experiences("1"), back.experiences("1"), strict=True):
        assert np.array_equal(a.descriptors, b.descriptors)
        assert np.array_equal(a.bearings, b.bearings)
        assert np.array_equal(a.keypoints_px, b.keypoints_px)
        assert np.array_equal(a.thumbnail, b.thumbnail)
    assert back.experiences("1")[1].pose == m.pose("1")  # a learned view is of the node
    # Growing again and saving over the map keeps it loadable (the crash-safe save).
    back.add_experience("0", learned[3])
    save_map(back, tmp_path / "m", overwrite=True)
    assert load_map(tmp_path / "m").experience_counts() == {"0": 2, "1": 3, "2": 1}


def test_a_map_without_experiences_has_no_experience_file(tmp_path):
    m = _tiny_map(np.random.default_rng(1))
    save_map(m, tmp_path / "m")
    assert "experiences" not in json.loads((tmp_path / "m" / "map.json").read_text())
    assert not (data_dir(tmp_path / "m") / "experiences.npz").exists()
    assert load_map(tmp_path / "m").experience_counts() == {"0": 1, "1": 1, "2": 1}


def test_experience_counts_that_disagree_are_refused(tmp_path):
    rng = np.random.default_rng(2)
    m = _tiny_map(rng)
    m.add_experience("1", _snap(rng, 12))
    save_map(m, tmp_path / "m")
    path = tmp_path / "m" / "map.json"
    doc = json.loads(path.read_text())
    doc["graph"]["nodes"][1]["experiences"] = 2
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="node '1' has 1 learned experiences on disk"):
        load_map(tmp_path / "m")


def test_bad_experiences_are_refused():
    rng = np.random.default_rng(3)
    m = _tiny_map(rng)
    with pytest.raises(InputError, match="node 'x' is not in the map"):
        m.add_experience("x", _snap(rng, 5))
    with pytest.raises(ValueError, match="max_experiences must be an integer >= 1"):
        m.add_experience("0", _snap(rng, 5), max_experiences=0)
    s = _snap(rng, 5)
    floats = Snapshot(s.keypoints_px, s.bearings, np.zeros((5, 128), np.float32))
    with pytest.raises(ValueError, match="differ from node '0'"):
        m.add_experience("0", floats)


@pytest.fixture(scope="module")
def night_case():
    """Every eighth frame of the shipped sequence as a node (5 nodes), and two night
    views of the world at node 2."""
    # 512 words: with 64, a 5-node map can put every query word in words that all five
    # nodes hold (tf-idf weight 0), as ORB on the oldest supported OpenCV does.
    m, _ = sequence_map(8, LocaliserConfig(branching=8, depth=3))
    view = ConditionedView(make_world("apartment"), m.camera, Conditions(("night",), seed=1))
    rng = np.random.default_rng(4)
    pose = np.array(m.pose("2"), float)
    return m, [view.frame(pose, 0.1 * k, rng, 2.0, (0.9, 1.1)) for k in range(2)]


def test_the_localiser_answers_with_the_closest_experience(night_case):
    m, night = night_case
    query = snapshot_from_image(night[1], m.camera, m.vision, None)
    taught = verify(query, m.snapshot("2"), m.vision, m.localiser)[1]
    learned = snapshot_from_image(night[0], m.camera, m.vision, 64, m.pose("2"))
    with_night = verify(query, learned, m.vision, m.localiser)[1]
    assert with_night > 2 * max(taught, 10)  # the night view is much closer
    m.add_experience("2", learned)
    assert m.index is None  # the index went stale
    m.index = ensure_index(m)
    after = Localiser(m).localise(query)
    assert after.node == "2"
    top = {c.node: c.inliers for c in after.candidates}
    assert top["2"] == with_night  # the node answers with its closest experience


@pytest.fixture(scope="module")
def room_map(tmp_path_factory):
    m = route_map(make_world("room"), Equirectangular(256, 128), spacing=0.8)
    path = tmp_path_factory.mktemp("maps") / "room"
    save_map(m, path)
    return path


def test_follow_learn_grows_the_map_on_disk_and_map_info_counts(room_map, tmp_path, capsys):
    path = tmp_path / "room"
    shutil.copytree(room_map, path)
    argv = ["follow", "--map", str(path), "--world", "room", "--start", "0", "--goal", "3"]
    for _k in range(2):
        assert main([*argv, "--learn", "--max-experiences", "2", "--json", "--no-log"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["success"] and out["learned"]["nodes"] == ["1", "2", "3"]
        assert out["learned"]["experiences"] == len(load_map(path)) + 3
    grown = load_map(path)
    assert grown.experience_counts() == {
        n: 2 if n in ("1", "2", "3") else 1 for n in grown.nodes
    }  # bounded: the second run replaced the first run's views
    assert grown.index is not None and grown.index.node_ids == tuple(grown.nodes)
    assert main(["map", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["experiences"] == grown.experience_counts()
    assert main(["map", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert f"{len(grown) + 3} snapshots: {len(grown) - 3} node(s) with 1, 3 node(s) with 2" in text
    # Without --learn the map is left as it was.
    before = (path / "map.json").read_bytes()
    assert main([*argv, "--json", "--no-log"]) == 0
    assert "learned" not in json.loads(capsys.readouterr().out)  # nothing learned, nothing said
    assert (path / "map.json").read_bytes() == before


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--max-experiences", "2"], "--max-experiences needs --learn"),
        (["--learn", "--max-experiences", "0"], "--max-experiences must be at least 1"),
        (["--wheel-slip", "1.5"], "--wheel-slip must be a fraction in [0, 1]"),
        (["--wheel-slip", "0.1", "--dim", "3"], "wheel slip is for a ground robot"),
    ],
)
def test_bad_learn_and_slip_flags_are_one_line(room_map, capsys, extra, message):
    argv = ["follow", "--map", str(room_map), "--world", "room", "--goal", "1", *extra]
    assert main([*argv, "--no-log"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_wheel_slip_runs_are_reproducible(room_map, capsys):
    argv = ["follow", "--map", str(room_map), "--world", "room", "--start", "0", "--goal", "2"]
    outs = []
    for seed in ("1", "1", "2"):
        main([*argv, "--wheel-slip", "0.2", "--seed", seed, "--json", "--no-log"])
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0]["success"] and outs[0]["goal_error_m"] < 0.15
    assert outs[0]["goal_error_m"] == outs[1]["goal_error_m"]
    assert outs[0]["cycles"] == outs[1]["cycles"]
    assert outs[0]["goal_error_m"] != outs[2]["goal_error_m"]
