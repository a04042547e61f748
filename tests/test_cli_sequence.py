"""Appearance-only maps (``map build --camera none``) and ``localise --sequence``, end to
end on the synthetic apartment run and on real Nordland frames across a season."""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from shared import NORDLAND, TUM, needs

from topo_nav.cli import main
from topo_nav.errors import InputError
from topo_nav.io.sources import read_poses_csv
from topo_nav.mapping.appearance import build_appearance_map
from topo_nav.mapping.holistic import PRESETS
from topo_nav.mapping.localise import Localiser, LocaliserConfig, ensure_index
from topo_nav.mapping.sequence import SequenceConfig
from topo_nav.mapping.store import load_map, save_map

ROOT = Path(__file__).resolve().parent.parent
DATASET = ROOT / "datasets" / "apartment_seq"


def _json(capsys, argv):
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    lines = captured.out.strip().splitlines()
    assert len(lines) == 1, captured.out
    return json.loads(lines[0])


def _error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("topo-nav: error: "), err
    return err[0]


@pytest.fixture(scope="module")
def appearance_map(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("appearance") / "map"
    argv = ["map", "build", "--images", str(DATASET / "images"), "--camera", "none"]
    argv += ["--poses", str(DATASET / "poses.csv"), "--out", str(out), "--no-log", "--json"]
    assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def other_light(tmp_path_factory) -> list[Path]:
    """The run again, darker and noisier (another time of day), as PNG files."""
    folder = tmp_path_factory.mktemp("queries")
    rng = np.random.default_rng(3)
    paths = []
    for f in sorted((DATASET / "images").glob("*.jpg")):
        img = cv2.imread(str(f)).astype(np.float64) * 0.55 + 15
        img += rng.normal(0.0, 6.0, img.shape)
        p = folder / f"{f.stem}.png"
        cv2.imwrite(str(p), np.clip(img, 0, 255).astype(np.uint8))
        paths.append(p)
    return paths


@pytest.mark.parametrize("source", [5, "bag", [1, 2], None])
def test_map_info_reads_any_meta_source(appearance_map, tmp_path, capsys, source) -> None:
    """``meta`` is free metadata: a ``source`` that is not an object is no map's kind."""
    import shutil

    m = tmp_path / "m"
    shutil.copytree(appearance_map, m)
    doc = json.loads((m / "map.json").read_text())
    doc["meta"]["source"] = source
    (m / "map.json").write_text(json.dumps(doc))
    names = sorted(p.name for p in (DATASET / "images").glob("*.jpg"))
    info = _json(capsys, ["map", "info", str(m), "--json"])
    assert info["node_sources"] == {str(i): n for i, n in enumerate(names)}


def test_an_appearance_map_has_a_node_per_image_and_no_camera_or_index(appearance_map, capsys):
    names = sorted(p.name for p in (DATASET / "images").glob("*.jpg"))
    info = _json(capsys, ["map", "info", str(appearance_map), "--json"])
    assert info["nodes"] == len(names) == 40 and info["edges"] == 39
    assert info["camera"] is None and info["features_per_node"]["max"] == 0
    assert info["node_sources"] == {str(i): n for i, n in enumerate(names)}
    doc = json.loads((appearance_map / "map.json").read_text())
    assert doc["camera"] is None and doc["index"] is None
    assert not (appearance_map / "index.npz").exists()
    m = load_map(appearance_map)
    assert m.camera is None and m.index is None and ensure_index(m) is None
    assert m.localiser.holistic == PRESETS["plain"]
    assert m.localiser.sequence == SequenceConfig()
    # The poses file gives every edge its taught length (about 0.14 m between frames).
    poses = read_poses_csv(DATASET / "poses.csv")
    xyz = [poses[n][1][:3] for n in names]
    want = [math.dist(a, b) for a, b in itertools.pairwise(xyz)]
    assert [m.graph.edges[str(i), str(i + 1)]["length"] for i in range(39)] == pytest.approx(want)
    assert 0.1 < min(want) and max(want) < 0.2
    assert all(m.snapshot(n).thumbnail.shape == (48, 96, 3) for n in m.nodes)
    loc = Localiser(m)
    assert loc.localise(m.snapshot("3")).in_map is False  # no features: no index answer


def test_localise_sequence_json_and_accuracy(appearance_map, other_light, capsys):
    argv = ["localise", "--map", str(appearance_map), "--sequence", *map(str, other_light)]
    out = _json(capsys, [*argv, "--json"])
    assert list(out) == ["images"] and len(out["images"]) == len(other_light)
    for r, p in zip(out["images"], other_light, strict=True):
        keys = ["image", "node", "name", "score", "in_map", "verified", "inliers"]
        assert list(r) == keys and r["image"] == str(p)
        assert (r["node"] is None) == (not r["in_map"]) and r["name"] is None  # none labelled
        assert r["verified"] is None and r["inliers"] is None  # no features to verify with
    placed = [(i, int(r["node"])) for i, r in enumerate(out["images"]) if r["in_map"]]
    assert len(placed) >= 30  # the first few views have little evidence yet
    assert all(abs(node - i) <= 1 for i, node in placed)
    assert main(argv) == 0
    text = capsys.readouterr().out.strip().splitlines()
    assert len(text) == len(other_light) and text[-1].endswith(")")


def test_the_api_takes_images_or_thumbnails_and_any_route(appearance_map, other_light):
    m = load_map(appearance_map)
    loc = Localiser(m)
    images = [cv2.imread(str(p)) for p in other_light]
    full = loc.localise_sequence(images)
    small = loc.localise_sequence(
        cv2.resize(i, (96, 48), interpolation=cv2.INTER_AREA) for i in images
    )
    assert [p.node for p in full] == [p.node for p in small]
    right = np.mean([abs(int(p.node) - i) <= 1 for i, p in enumerate(full)])
    assert right >= 0.9
    # Driven backwards: the route is the nodes in reverse, the views in reverse.
    back = loc.localise_sequence(images[::-1], route=m.nodes[::-1])
    assert np.mean([abs(int(p.node) - (39 - i)) <= 1 for i, p in enumerate(back)]) >= 0.9
    one = loc.localise_sequence(images[:25], config=replace(m.localiser.sequence, length=1))
    assert len(one) == 25
    with pytest.raises(ValueError, match="route node 'x' is not in the map"):
        loc.localise_sequence(images[:2], route=["0", "x"])
    with pytest.raises(ValueError, match="need at least one image"):
        loc.localise_sequence([])


def test_holistic_settings_are_stored_typed_and_round_trip(tmp_path):
    from topo_nav.io.sources import ImageFolderSource

    sequence = SequenceConfig(length=5, emission="own-line", query_window=20)
    cfg = LocaliserConfig(holistic=PRESETS["nordland"], sequence=sequence)
    m = build_appearance_map(ImageFolderSource(DATASET / "images"), 40, cfg)
    assert {m.snapshot(n).thumbnail.shape for n in m.nodes} == {(20, 40, 3)}
    back = load_map(save_map(m, tmp_path / "m"))
    assert back.localiser == cfg and isinstance(back.localiser.holistic.mask, tuple)
    assert back.localiser.holistic.mask == PRESETS["nordland"].mask
    doc = json.loads((tmp_path / "m" / "map.json").read_text())
    assert doc["localiser"]["holistic"]["mask"][0] == [0.0, 0.5, 1.0, 1.0]
    del doc["localiser"]["sequence"]["emission"]  # a map written before the fields
    del doc["localiser"]["sequence"]["query_window"]
    del doc["localiser"]["sequence"]["same_place"]
    del doc["localiser"]["sequence"]["route_end"]
    assert doc["localiser"]["sequence"]["hold_standout"] == 1.0  # a new map stores the hold
    del doc["localiser"]["sequence"]["hold_standout"]
    del doc["localiser"]["sequence"]["hold_near"]
    (tmp_path / "m" / "map.json").write_text(json.dumps(doc))
    old = load_map(tmp_path / "m").localiser.sequence
    assert (old.emission, old.query_window) == ("best-line", 0)
    assert (old.same_place, old.route_end) == (0.0, "stay")
    assert (old.hold_standout, old.hold_near) == (None, 1.0)  # the hold off
    assert SequenceConfig().query_window == 30  # today's default, which a new map stores
    sequence_object = doc["localiser"].pop("sequence")  # before sequence settings at all
    (tmp_path / "m" / "map.json").write_text(json.dumps(doc))
    before = SequenceConfig(
        query_window=0, same_place=0.0, route_end="stay", hold_standout=None, hold_near=1.0
    )
    assert load_map(tmp_path / "m").localiser.sequence == before
    doc["localiser"]["sequence"] = sequence_object
    doc["localiser"]["holistic"]["patch"] = 1
    (tmp_path / "m" / "map.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"map\.json: localiser\.holistic: patch must be"):
        load_map(tmp_path / "m")
    with pytest.raises(ValueError, match="holistic must be a HolisticConfig"):
        LocaliserConfig(holistic={"width": 8})  # type: ignore[arg-type]


def test_map_build_holistic_preset_and_camera_none_bad_input(tmp_path, capsys):
    out = tmp_path / "sky"
    argv = ["map", "build", "--images", str(DATASET / "images"), "--camera", "none"]
    assert main([*argv, "--holistic", "skyline", "--out", str(out), "--no-log", "--json"]) == 0
    capsys.readouterr()
    assert load_map(out).localiser.holistic == PRESETS["skyline"]
    err = _error(capsys, [*argv, "--features", "100", "--out", str(tmp_path / "x"), "--no-log"])
    assert "--features needs a camera" in err
    world = ["map", "build", "--world", "room", "--camera", "none", "--out", str(tmp_path / "x")]
    assert "--camera none goes with --images or --bag" in _error(capsys, [*world, "--no-log"])
    one = DATASET / "images" / "000003.jpg"
    err = _error(capsys, ["localise", "--map", str(out), str(one)])
    assert "no camera model" in err and "--sequence" in err
    err = _error(capsys, ["localise", "--map", str(out), str(one), "--sequence", str(one)])
    assert "give one of IMAGE..., --sequence IMAGE..." in err


def test_sequence_images_are_size_checked_before_decoding(appearance_map, tmp_path, capsys):
    bomb = tmp_path / "bomb.png"
    cv2.imwrite(str(bomb), np.zeros((20000, 20000), np.uint8))
    ok = DATASET / "images" / "000000.jpg"
    t = time.perf_counter()
    err = _error(
        capsys, ["localise", "--map", str(appearance_map), "--sequence", str(ok), str(bomb)]
    )
    assert time.perf_counter() - t < 5.0
    assert "bomb.png is 20000x20000" in err


def _nordland_map(tmp_path: Path, names: list[str], preset: str) -> Path:
    """``map build --camera none --holistic PRESET`` of these summer frames (linked into
    a folder of their own); returns the map's path."""
    summer = tmp_path / "summer"
    summer.mkdir()
    for n in names:
        (summer / n).symlink_to(NORDLAND / "summer" / n)
    out = tmp_path / "map"
    argv = ["map", "build", "--images", str(summer), "--camera", "none", "--holistic"]
    assert main([*argv, preset, "--out", str(out), "--no-log", "--json"]) == 0
    return out


@needs(NORDLAND)
def test_nordland_winter_run_on_a_summer_map(tmp_path, capsys):
    """60 frames from the first frame of bench_place.py's test part (frame 1073 of 1788)."""
    names = sorted(p.name for p in (NORDLAND / "summer").glob("images-*.png"))
    start = round(0.6 * len(names))
    window = names[start : start + 60]
    out = _nordland_map(tmp_path, window, "nordland")
    capsys.readouterr()
    winter = [str(NORDLAND / "winter" / n) for n in window]
    res = _json(capsys, ["localise", "--map", str(out), "--sequence", *winter, "--json"])["images"]
    sources = _json(capsys, ["map", "info", str(out), "--json"])["node_sources"]
    truth = {n: i for i, n in enumerate(window)}
    placed = [(truth[Path(r["image"]).name], truth[sources[r["node"]]]) for r in res if r["in_map"]]
    top1 = np.mean([abs(a - b) <= 1 for a, b in placed])
    assert len(placed) >= 45 and top1 == 1.0  # 53 of 60 in the map, all within one frame
    guesses = Localiser(load_map(out)).localise_sequence(cv2.imread(w) for w in winter)
    assert np.mean([abs(int(g.node) - i) <= 1 for i, g in enumerate(guesses)]) >= 0.95


@needs(NORDLAND)
def test_nordland_xfeat_preset_end_to_end_and_a_map_from_before_kinds(tmp_path, capsys):
    """``--holistic nordland-xfeat`` (the name of ``nordland``'s learned cells before they
    became it) builds and localises through the CLI; a map written before descriptor kinds
    existed (no ``kind`` in map.json) loads as the thumbnail."""
    names = sorted(p.name for p in (NORDLAND / "summer").glob("images-*.png"))[1073:1113]
    out = _nordland_map(tmp_path, names, "nordland-xfeat")
    capsys.readouterr()
    m = load_map(out)
    assert m.localiser.holistic == PRESETS["nordland-xfeat"] == PRESETS["nordland"]
    winter = [cv2.imread(str(NORDLAND / "winter" / n)) for n in names]
    guesses = Localiser(m).localise_sequence(winter)
    assert np.mean([abs(int(g.node) - i) <= 1 for i, g in enumerate(guesses)]) >= 0.9
    doc = json.loads((out / "map.json").read_text())
    assert doc["localiser"]["holistic"]["kind"] == "xfeat"
    doc["localiser"]["holistic"] = {
        k: v for k, v in doc["localiser"]["holistic"].items() if k != "kind"
    }
    doc["localiser"]["holistic"]["metric"] = "sad"
    (out / "map.json").write_text(json.dumps(doc))
    assert load_map(out).localiser.holistic == PRESETS["nordland-thumbnail"]
    doc["localiser"]["holistic"]["kind"] = "vlad"
    (out / "map.json").write_text(json.dumps(doc))
    err = _error(
        capsys, ["localise", "--map", str(out), "--sequence", str(NORDLAND / "summer" / names[0])]
    )
    assert "localiser.holistic: kind must be one of" in err


@needs(NORDLAND)
def test_nordland_station_held_in_the_map_and_a_map_from_before_the_hold(tmp_path, capsys):
    """Frames 101-260, a station both trains stood at, through ``localise --sequence
    --json``: the in-map hold puts 108 of 160 right answers in the map, the same map with
    its settings written before the hold (no ``hold_standout``) 82, none wrong either (on
    the thumbnail, ``nordland`` until 2026-12-22, with the hold of then, 0.5 / 1: 122 and
    76)."""
    names = sorted(p.name for p in (NORDLAND / "summer").glob("images-*.png"))[100:260]
    out = _nordland_map(tmp_path, names, "nordland")
    capsys.readouterr()
    argv = ["localise", "--map", str(out), "--sequence"]
    argv += [str(NORDLAND / "winter" / n) for n in names] + ["--json"]
    sources = _json(capsys, ["map", "info", str(out), "--json"])["node_sources"]
    truth = {n: i for i, n in enumerate(names)}

    def counts() -> tuple[int, int]:
        res = _json(capsys, argv)["images"]
        near = [abs(truth[Path(r["image"]).name] - truth[sources[r["node"]]]) <= 1
                for r in res if r["in_map"]]  # fmt: skip
        return sum(near), len(near) - sum(near)

    assert counts() == (108, 0)
    doc = json.loads((out / "map.json").read_text())
    del doc["localiser"]["sequence"]["hold_standout"], doc["localiser"]["sequence"]["hold_near"]
    (out / "map.json").write_text(json.dumps(doc))
    assert counts() == (82, 0)


def test_a_run_through_a_map_of_keyframes_moves_at_the_teach_pace(tmp_path, capsys):
    """A map of keyframes holds one frame in several: ``--sequence`` counts the route's
    speeds in teach frames (``SequenceConfig.in_nodes``), so the teach run itself is
    placed at its own keyframes, never ahead of them, and every score is finite."""
    out = tmp_path / "map"
    argv = ["map", "build", "--images", str(DATASET / "images"), "--camera", "equirect"]
    assert main([*argv, "--out", str(out), "--no-log", "--json"]) == 0
    capsys.readouterr()
    m = load_map(out)
    names = sorted(p.name for p in (DATASET / "images").glob("*.jpg"))
    kept = [names.index(m.origin(n).image) for n in m.nodes]
    assert 4 <= len(kept) < len(names) // 2  # keyframes, not every frame
    images = [str(DATASET / "images" / n) for n in names]
    argv = ["localise", "--map", str(out), "--sequence", *images]
    by_sequence = Localiser(m).localise_sequence(map(cv2.imread, images), verify=False)
    for verified in (False, True):
        got = by_sequence if not verified else _json(capsys, [*argv, "--json"])["images"]
        placed = 0
        for frame, r in enumerate(got):
            r = r._asdict() if not verified else r
            assert r["score"] < 1e300
            assert r["verified"] is (True if verified else None)
            if r["in_map"]:
                placed += 1
                at = m.nodes.index(r["node"])  # the last keyframe at or before it, or the next
                last = max(i for i, k in enumerate(kept) if k <= frame)
                assert at in (last, last + 1), (frame, r["node"], kept)
        # By the sequence alone few views reach the score chosen on Nordland's long
        # routes; every one of the teach run's own views verifies where it was taught.
        assert placed == len(names) if verified else 10 <= placed < len(names) // 2
    text = (main(argv), capsys.readouterr().out.splitlines())
    assert text[0] == 0 and all(", verified: " in line and " inliers)" in line for line in text[1])
    # Its speeds, and the nodes the score leaves out, in the map's nodes.
    seq = m.localiser.sequence
    cfg = seq.in_nodes(len(m) / len(names), len(m))
    assert cfg.v_min == pytest.approx(seq.v_min * len(m) / len(names))
    assert 1 <= cfg.exclude <= (len(m) - 3) // 2
    assert seq.in_nodes(1.0, 500) is seq  # a map of every frame (Nordland's) as before


@needs(TUM)
def test_a_real_run_past_the_end_of_its_map_verifies_until_it_leaves(tmp_path, capsys):
    """Real photographs (TUM fr3 long office): a map taught on the first 9 frames, the
    whole run of 17 localised with ``--sequence``. The sequence alone reaches its score
    for none of them; verified, each frame within 0.8 m of a keyframe is placed at its
    keyframe, and the frames 1-2.3 m past the map's end verify nowhere."""
    import shutil

    from topo_nav.io.tum import load_tum

    photos = sorted((TUM / "rgb").glob("*.png"))
    taught = tmp_path / "taught"
    taught.mkdir()
    for p in photos[:9]:
        shutil.copy(p, taught / p.name)
    out = tmp_path / "map"
    argv = ["map", "build", "--images", str(taught), "--poses", str(TUM / "groundtruth.txt")]
    argv += ["--camera", str(TUM / "camera.yaml"), "--out", str(out), "--no-log", "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    m = load_map(out)
    kept = [[p.name for p in photos].index(m.origin(n).image) for n in m.nodes]
    xyz = np.array([f.position for f in load_tum(TUM).frames])
    got = _json(capsys, ["localise", "--map", str(out), "--json", "--sequence", *map(str, photos)])
    for frame, r in enumerate(got["images"]):
        away = float(np.min(np.linalg.norm(xyz[kept] - xyz[frame], axis=1)))
        assert r["verified"] is (away < 0.9), (frame, away, r)  # 0.8 m and 1.04 m measured
        assert r["in_map"] is r["verified"]  # the sequence alone places none of them
        if r["verified"]:
            last = max(i for i, k in enumerate(kept) if k <= frame)
            assert m.nodes.index(r["node"]) in (last, last + 1), (frame, r["node"], kept)
