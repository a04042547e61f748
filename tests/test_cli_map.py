"""``topo-nav map build``, ``map info`` and ``localise`` end to end, and their bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from shared import APARTMENT_MAP

from topo_nav.cli import main
from topo_nav.mapping.store import data_dir

ROOT = Path(__file__).resolve().parent.parent
DATASET = ROOT / "datasets" / "apartment_seq"
COMMITTED = APARTMENT_MAP


def _json(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    return json.loads(lines[0])


def _images_build(out: Path, *flags: str) -> list[str]:
    """``map build`` of the committed image sequence into ``out``, without a run log."""
    return [
        *f"map build --images {DATASET / 'images'} --poses {DATASET / 'poses.csv'}".split(),
        *f"--camera {DATASET / 'camera.json'} --out {out} --no-log".split(),
        *flags,
    ]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("maps") / "seq"
    code = main(_images_build(out, *"--motion planar --features 400 --json".split()))
    assert code == 0
    return out


def test_build_from_images_then_info(built, capsys):
    info = _json(capsys, ["map", "info", str(built), "--json"])
    assert set(info) >= {
        "map",
        "nodes",
        "edges",
        "loop_closures",
        "camera",
        "bytes",
        "edge_list",
        "node_poses",
    }
    assert info["camera"]["model"] == "equirectangular"
    assert info["nodes"] >= 3 and info["edges"] == len(info["edge_list"])
    assert set(info["node_poses"]) == {str(i) for i in range(info["nodes"])}
    assert all(len(p) == 4 for p in info["node_poses"].values())
    assert info["bytes"] > 0


def test_a_camera_named_without_a_size_takes_the_first_images(tmp_path, capsys):
    """``--camera equirect`` on a folder of 256 x 128 panoramas: the map's camera is theirs
    (the name alone is 512 x 256, which the first image did not fit)."""
    import cv2

    folder = tmp_path / "small"
    folder.mkdir()
    for f in sorted((DATASET / "images").iterdir())[:4]:
        image = cv2.resize(cv2.imread(str(f)), (256, 128), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(folder / f.name), image)
    out = tmp_path / "m"
    argv = ["map", "build", "--images", str(folder), "--camera", "equirect", "--out", str(out)]
    built = _json(capsys, [*argv, "--features", "200", "--no-log", "--json"])
    assert built["frames"] == 4
    info = _json(capsys, ["map", "info", str(out), "--json"])
    assert (info["camera"]["width"], info["camera"]["height"]) == (256, 128)
    # a size given is kept: the images then do not fit it, in one line
    code = main([*argv[:-1], str(tmp_path / "m2"), "--camera", "equirect:512x256", "--no-log"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    first = sorted(folder.glob("*.jpg"))[0].name  # the file, the sizes, the camera's origin
    want = f": {first}: a 256 x 128 image does not fit the camera's 512 x 256 pixels"
    want += " (--camera equirect:512x256)"
    assert len(err) == 1 and err[0].endswith(want), err


def test_build_json_fields_and_world_source(tmp_path, capsys):
    argv = "map build --world room --step 0.5 --features 300 --no-log --json".split()
    res = _json(capsys, [*argv, "--out", str(tmp_path / "r")])
    assert set(res) == {"map", "nodes", "edges", "loop_closures", "frames", "skipped_without_pose"}
    assert res["frames"] > 20 and 1 <= res["nodes"] <= res["frames"]
    assert (tmp_path / "r" / "map.json").is_file()
    assert (data_dir(tmp_path / "r") / "index.npz").is_file()


def test_build_on_two_threads_writes_the_same_map_and_no_thread_count(tmp_path, capsys):
    """``--threads 2`` builds the room's tiled views on two cores: the same nodes, edges and
    features; the map keeps no thread count (``FeatureConfig.threads`` 1)."""
    from topo_nav.mapping.store import load_map

    argv = "map build --world room --step 0.5 --features 300 --no-log --json".split()
    one = _json(capsys, [*argv, "--out", str(tmp_path / "one")])
    two = _json(capsys, [*argv, "--out", str(tmp_path / "two"), "--threads", "2"])
    assert {k: v for k, v in two.items() if k != "map"} == {
        k: v for k, v in one.items() if k != "map"
    }
    a, b = load_map(tmp_path / "one"), load_map(tmp_path / "two")
    assert b.vision == a.vision and b.vision.features.threads == 1 and b.vision.tiles is not None
    assert sorted(b.graph.edges) == sorted(a.graph.edges)
    for node in a.nodes:
        np.testing.assert_array_equal(b.snapshot(node).descriptors, a.snapshot(node).descriptors)
    again = "map build --world room --step 0.5 --seed 1 --no-log --json --threads 2".split()
    extended = _json(capsys, [*again, "--extend", str(tmp_path / "two")])
    assert extended["nodes"] >= two["nodes"]
    assert load_map(tmp_path / "two").vision.features.threads == 1


def test_localise_images(built, capsys):
    img = DATASET / "images" / "000017.jpg"
    res = _json(capsys, ["localise", "--map", str(built), str(img), "--json"])
    assert set(res) >= {"node", "score", "candidates", "in_map"}
    assert res["in_map"] and res["node"] == res["candidates"][0]["node"]
    fields = {"node", "name", "score", "inliers", "verified", "log10_nfa", "rms_deg", "refused"}
    assert all(set(c) == fields for c in res["candidates"])
    assert res["candidates"][0]["verified"] is True
    info = _json(capsys, ["map", "info", str(built), "--json"])
    # The image was taken 17 frames x 0.15 m along; the node found is within a metre.
    x, y = 2.5 + 17 * 0.15, 6.25
    px, py = info["node_poses"][res["node"]][:2]
    assert math.hypot(px - x, py - y) < 1.0


def test_localise_shows_the_place_name_of_a_labelled_node(built, capsys, tmp_path):
    path = tmp_path / "seq"
    shutil.copytree(built, path)
    argv = ["localise", "--map", str(path), str(DATASET / "images" / "000017.jpg")]
    before = _json(capsys, [*argv, "--json"])
    assert before["name"] is None and all(c["name"] is None for c in before["candidates"])
    node = before["node"]
    assert main(["map", "label", str(path), node, "desk", "--no-log"]) == 0
    capsys.readouterr()
    after = _json(capsys, [*argv, "--json"])
    assert after["node"] == node and after["name"] == "desk"
    assert after["images"][0]["name"] == "desk"
    assert [c["name"] for c in after["candidates"]] == ["desk"] + [None] * (
        len(after["candidates"]) - 1
    )
    assert main(argv) == 0
    assert f": node {node} 'desk' (score " in capsys.readouterr().out


def test_localise_in_the_committed_map(capsys):
    res = _json(
        capsys,
        [
            "localise",
            "--map",
            str(COMMITTED),
            "--world",
            "apartment",
            "--at",
            "6.75,5.5,1.0",
            "--json",
        ],
    )
    assert res["in_map"]
    info = _json(capsys, ["map", "info", str(COMMITTED), "--json"])
    assert info["loop_closures"] >= 1
    px, py = info["node_poses"][res["node"]][:2]
    assert math.hypot(px - 6.75, py - 5.5) < 1.0
    argv = ["localise", "--map", str(COMMITTED), "--world", "apartment", "--at", "6.75,5.5,1.0"]
    assert _json(capsys, [*argv, "--threads", "2", "--json"]) == res  # the same, sooner


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["map", "info", "/nonexistent/map"], "no such map directory"),
        (["localise", "--map", "/nonexistent/map", "x.jpg"], "no such map directory"),
        (
            [
                "map",
                "build",
                "--mcap",
                str(DATASET / "apartment_seq.mcap"),
                "--topic",
                "/nope",
                "--camera",
                "equirect",
                "--out",
                "OUT",
            ],
            "no topic '/nope'",
        ),
        (
            ["map", "build", "--images", str(DATASET / "images"), "--out", "OUT"],
            "--camera CALIB is required",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path):
    argv = [str(tmp_path / "m") if a == "OUT" else a for a in argv]  # a fresh --out
    assert main([*argv, "--no-log"] if argv[:2] == ["map", "build"] else argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("topo-nav: error:") and message in err[0]


def test_broken_calibration_and_unreadable_image(built, tmp_path, capsys):
    calib = tmp_path / "cam.json"
    calib.write_text('{"model": "fisheye", "width": 640}')
    argv = ["map", "build", "--images", str(DATASET / "images"), "--camera", str(calib)]
    argv += ["--out", str(tmp_path / "m"), "--no-log"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cam.json" in err[0]
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8 broken")
    assert main(["localise", "--map", str(built), str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.jpg: its JPEG header is damaged" in err[0]


def test_localise_reads_images_size_checked_and_without_decoder_noise(built, tmp_path, capfd):
    import time

    import cv2
    import numpy as np

    bomb = tmp_path / "bomb.png"
    cv2.imwrite(str(bomb), np.zeros((20000, 20000), np.uint8))  # 400 Mpx in ~400 KB
    png = cv2.imencode(".png", np.full((256, 512, 3), 90, np.uint8))[1].tobytes()
    cut = tmp_path / "cut.png"
    cut.write_bytes(png[: len(png) // 2])
    for image, message in ((bomb, "bomb.png is 20000x20000"), (cut, "cut.png is cut off")):
        started = time.perf_counter()
        assert main(["localise", "--map", str(built), str(image)]) == 2
        assert time.perf_counter() - started < 5.0
        err = capfd.readouterr().err.strip().splitlines()  # fd 2: libpng writes there
        assert len(err) == 1 and err[0].startswith("topo-nav: error: image ") and message in err[0]


def test_localise_names_the_image_that_does_not_fit_the_map(built, tmp_path, capsys):
    import cv2
    import numpy as np

    good = DATASET / "images" / "000017.jpg"
    other = tmp_path / "other.png"
    cv2.imwrite(str(other), np.full((480, 640, 3), 90, np.uint8))
    assert main(["localise", "--map", str(built), str(good), str(other), "--json"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == ""  # no answer for the first image either: every image is read first
    assert len(err) == 1 and err[0].startswith(f"topo-nav: error: {other}: a 640 x 480 image")
    assert err[0].endswith("a 640 x 480 image does not fit the camera's 512 x 256 pixels")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--at", "1000,1000,0"], "--at: (1000, 1000) is not inside any room of apartment"),
        (["--at", "2.5,6.25,-100,0"], "--at: camera height -100 m is not between the floor"),
        (["--at", "2.5,6.25,nan"], "--at must be x,y,yaw"),
    ],
)
def test_localise_refuses_a_pose_outside_the_world(argv, message, capfd):
    assert main(["localise", "--map", str(COMMITTED), "--world", "apartment", *argv]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


@pytest.mark.parametrize(
    ("step", "message"),
    [
        ("inf", "--step must be a finite positive length in metres, got inf"),
        ("0", "--step must be a finite positive length"),
        ("1e-9", "--step 1e-09 makes 1.4e+10 frames along the teach route, more than 100,000"),
    ],
)
def test_map_build_step_is_checked_before_any_frame(step, message, tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["map", "build", "--world", "room", "--step", step, "--out", str(out), "--no-log"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()


def test_map_build_tile_scale_sets_the_maps_tiles(tmp_path, capsys):
    from topo_nav.mapping.store import load_map

    out = tmp_path / "half"
    frames = tmp_path / "frames"
    frames.mkdir()
    for name in sorted(p.name for p in (DATASET / "images").iterdir())[:6]:
        shutil.copy(DATASET / "images" / name, frames / name)
    argv = _images_build(out, "--tile-scale", "0.8", "--motion", "planar", "--json")
    argv[3] = str(frames)
    res = _json(capsys, argv)
    assert res["nodes"] >= 1
    vision = load_map(out).vision
    assert vision.tiles is not None and vision.tiles.scale == 0.8


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--tile-scale", "0"], "--tile-scale: must lie in [0.1, 4], got 0"),
        (["--tile-scale", "nan"], "--tile-scale: must lie in [0.1, 4], got nan"),
        (["--tile-scale", "half"], "--tile-scale: expected a number, got 'half'"),
    ],
)
def test_map_build_refuses_a_bad_tile_scale(flags, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(_images_build(tmp_path / "m", *flags))
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(message)
    assert not (tmp_path / "m").exists()


def test_tile_scale_needs_tiles_and_goes_without_extend(built, tmp_path, capsys):
    pinhole = tmp_path / "pinhole.json"
    K = [[300.0, 0.0, 256.0], [0.0, 300.0, 128.0], [0.0, 0.0, 1.0]]
    pinhole.write_text(json.dumps({"model": "pinhole", "width": 512, "height": 256,
                                   "camera_matrix": K}))  # fmt: skip
    cases = [
        (
            _images_build(tmp_path / "a", "--tile-scale", "0.5"),
            "--tile-scale needs features detected on tiles",
            str(pinhole),
        ),
        (
            _images_build(tmp_path / "b", "--tile-scale", "0.5"),
            "--tile-scale needs a camera; --camera none makes no features",
            "none",
        ),
        (
            [*_images_build(tmp_path / "c", "--tile-scale", "0.5"), "--extend", str(built)],
            "--tile-scale goes without --extend",
            None,
        ),
    ]
    for argv, message, camera in cases:
        if camera is not None:
            argv[argv.index("--camera") + 1] = camera
        assert main(argv) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith("topo-nav: error:") and message in line, line
    assert not any((tmp_path / name).exists() for name in "abc")
