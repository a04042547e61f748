"""``topo-nav homing-vector`` on real TUM photographs, rendered panoramas and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from shared import TUM

from topo_nav.cli import main
from topo_nav.core.rotations import rotation_from_rpy

needs_tum = pytest.mark.skipif(not TUM.exists(), reason="shared TUM data not present")


def run_json(capsys, *argv: str) -> tuple[int, dict]:
    code = main(["homing-vector", *argv, "--json"])
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON object on stdout
    return code, json.loads(out)


def angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


@pytest.fixture(scope="module")
def tum_pair():
    from topo_nav.io.tum import load_tum, true_direction

    seq = load_tum(TUM)
    a, b = seq.frames[9], seq.frames[11]  # 0.55 m apart, mostly sideways
    return str(a.image_path), str(b.image_path), true_direction(a, b)


@needs_tum
def test_real_pair_default_method_points_home(capsys, tum_pair) -> None:
    cur, home, truth = tum_pair
    code, out = run_json(capsys, cur, home, "--camera", str(TUM / "camera.yaml"))
    assert code == 0
    assert set(out) == {
        "vector", "at_home", "matches", "inliers", "method", "flags", "confidence"
    }  # fmt: skip
    assert out["flags"] == [] and out["confidence"]["flags"] == []
    assert out["confidence"]["inliers"] == out["inliers"] and out["confidence"]["spread_deg"] < 5
    assert out["at_home"] is False
    assert out["method"] == "five-point"  # auto: the best measured for a pinhole camera
    assert np.linalg.norm(out["vector"]) == pytest.approx(1.0)
    assert 0 < out["inliers"] <= out["matches"]
    assert angle_deg(out["vector"], truth) < 10.0  # in the current camera's optical frame


@needs_tum
def test_real_pair_with_xfeat_points_home(capsys, tum_pair) -> None:
    cur, home, truth = tum_pair
    code, out = run_json(
        capsys, cur, home, "--camera", str(TUM / "camera.yaml"), "--detector", "xfeat"
    )
    assert code == 0 and out["method"] == "five-point" and out["matches"] > 300
    assert angle_deg(out["vector"], truth) < 10.0


@needs_tum
@pytest.mark.parametrize("method", ["bisector", "epipolar-refined"])
def test_real_pair_every_method_answers(capsys, tum_pair, method: str) -> None:
    cur, home, truth = tum_pair
    code, out = run_json(
        capsys, cur, home, "--camera", str(TUM / "camera.yaml"), "--method", method
    )
    assert code == 0 and out["method"] == method
    assert np.linalg.norm(out["vector"]) == pytest.approx(1.0)
    if method == "epipolar-refined":
        assert angle_deg(out["vector"], truth) < 15.0


@needs_tum
def test_real_pair_linear_epipolar_is_gated_where_it_is_wrong(capsys, tum_pair) -> None:
    """On frames 9 and 11 the linear epipolar fit (no refinement) points 20 deg from the
    truth with a first-order spread of 9.7 deg (the same with OpenCV 4.10, 4.14 and 5.1:
    the 111 matches and 84 inliers do not change), so the gate of 5 deg rightly says no
    direction (exit 3); on frames 10 and 12 it is well conditioned and answers."""
    from topo_nav.io.tum import load_tum, true_direction

    cur, home, _ = tum_pair
    code, out = run_json(
        capsys, cur, home, "--camera", str(TUM / "camera.yaml"), "--method", "epipolar"
    )
    assert code == 3 and out["vector"] is None and out["confidence"]["spread_deg"] > 5
    assert out["inliers"] >= 15  # not too few matches: too uncertain
    seq = load_tum(TUM)
    a, b = seq.frames[10], seq.frames[12]
    code, out = run_json(
        capsys,
        str(a.image_path),
        str(b.image_path),
        "--camera",
        str(TUM / "camera.yaml"),
        "--method",
        "epipolar",
    )
    assert code == 0 and out["confidence"]["spread_deg"] < 5
    assert angle_deg(out["vector"], true_direction(a, b)) < 5.0


@pytest.fixture(scope="module")
def panoramas(tmp_path_factory):
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.vision.camera import Equirectangular

    world = make_world("room")
    cam = Equirectangular(512, 256)
    d = tmp_path_factory.mktemp("pano")
    cur, home = (1.0, 1.5, 1.0, 0.3), (2.5, 2.5, 1.0, -1.0)
    cv2.imwrite(str(d / "cur.png"), render(world, cur, cam))
    cv2.imwrite(str(d / "home.png"), render(world, home, cam))
    truth = rotation_from_rpy(0, 0, cur[3]).T @ np.subtract(home[:3], cur[:3])
    return str(d / "cur.png"), str(d / "home.png"), truth


def test_rendered_panoramas_body_frame(capsys, panoramas) -> None:
    cur, home, truth = panoramas
    code, out = run_json(capsys, cur, home, "--camera", "equirect", "--method", "epipolar")
    assert code == 0 and angle_deg(out["vector"], truth) < 10.0
    code, out = run_json(capsys, cur, home, "--camera", "equirect")
    assert code == 0 and out["method"] == "planar-2pt-refined"  # measured best for panoramas
    assert angle_deg(out["vector"], truth) < 5.0
    code, out = run_json(capsys, cur, home, "--camera", "equirect", "--free-motion")
    assert code == 0 and out["method"] == "epipolar"  # off the ground plane
    code, out = run_json(capsys, cur, home, "--camera", "equirect", "--method", "bisector")
    assert code == 0 and out["method"] == "bisector"
    assert angle_deg(out["vector"], truth) < 60.0  # the law's vector, not a direction fit


def test_tile_scale_detects_on_other_tiles(capsys, panoramas, tmp_path: Path) -> None:
    cur, home, truth = panoramas
    code, default = run_json(capsys, cur, home, "--camera", "equirect")  # tiles at scale 1
    code, half = run_json(capsys, cur, home, "--camera", "equirect", "--tile-scale", "0.7")
    assert code == 0 and angle_deg(half["vector"], truth) < 5.0
    assert half["matches"] != default["matches"]
    pinhole = tmp_path / "pinhole.json"
    K = [[300.0, 0.0, 256.0], [0.0, 300.0, 128.0], [0.0, 0.0, 1.0]]
    pinhole.write_text(json.dumps({"model": "pinhole", "width": 512, "height": 256,
                                   "camera_matrix": K}))  # fmt: skip
    argv = [cur, home, "--camera", str(pinhole), "--tile-scale", "0.5"]
    assert main(["homing-vector", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--tile-scale needs features detected on tiles" in err


def test_threads_change_the_time_not_the_answer(capsys, panoramas) -> None:
    """``--threads`` detects the panorama's tiles side by side: the same JSON answer."""
    cur, home, _ = panoramas
    code, one = run_json(capsys, cur, home, "--camera", "equirect")
    assert code == 0 and one["inliers"] > 20
    code, two = run_json(capsys, cur, home, "--camera", "equirect", "--threads", "2")
    assert code == 0 and two == one
    for bad, why in (("0", "must be 1 to 64, got 0"), ("two", "must be an integer, got 'two'")):
        with pytest.raises(SystemExit) as exit_:
            main(["homing-vector", cur, home, "--camera", "equirect", "--threads", bad])
        err = capsys.readouterr().err
        assert exit_.value.code == 2  # argparse's usage, then its one line of error
        assert err.splitlines()[-1].endswith(f"error: argument --threads: {why}")


def test_text_output(capsys, panoramas) -> None:
    cur, home, _ = panoramas
    assert main(["homing-vector", cur, home, "--camera", "equirect"]) == 0
    out = capsys.readouterr().out
    assert "home direction" in out and "body (x forward" in out and "method planar-2pt" in out
    assert "direction std" in out
    assert "flagged" not in out


def test_a_flagged_direction_is_given_with_its_reasons(capsys, panoramas, monkeypatch) -> None:
    """Flags (here the sign test at a level no answer meets) keep the answer, exit 0,
    and print one line per reason; JSON lists them in ``flags``."""
    from topo_nav.vision import camera_direction
    from topo_nav.vision.confidence import FlagChecks

    monkeypatch.setattr(camera_direction, "flags_for", lambda camera: FlagChecks(max_sign_p=0.0))
    cur, home, truth = panoramas
    code, out = run_json(capsys, cur, home, "--camera", "equirect")
    assert code == 0 and angle_deg(out["vector"], truth) < 5.0
    assert len(out["flags"]) == 1 and out["flags"] == out["confidence"]["flags"]
    assert out["flags"][0].startswith("the way home may be reversed: ")
    assert main(["homing-vector", cur, home, "--camera", "equirect"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("home direction") and lines[-1] == f"flagged: {out['flags'][0]}"


@needs_tum
def test_a_real_pinhole_pair_that_shares_little_is_flagged(capsys) -> None:
    """Two real TUM frames 11 s apart (13 and 2) matched by XFeat: the gate passes a
    direction over 45 deg off, and the pinhole's flags mark it (5% of the matches fit)."""
    from topo_nav.io.tum import load_tum, true_direction

    seq = load_tum(TUM)
    a, b = seq.frames[13], seq.frames[2]
    argv = (str(a.image_path), str(b.image_path), "--camera", str(TUM / "camera.yaml"))
    code, out = run_json(capsys, *argv, "--detector", "xfeat", "--features", "1997")
    assert code == 0 and angle_deg(out["vector"], true_direction(a, b)) > 45.0
    assert out["confidence"]["inlier_ratio"] < 0.12 and out["inliers"] >= 15
    assert out["flags"] == [
        "the views may share nothing: only 5% of the matches fit the pose, below 12%"
    ]


@needs_tum
def test_same_and_noisy_photograph_are_at_home(capsys, tum_pair, tmp_path: Path) -> None:
    cur, _, _ = tum_pair
    image = cv2.imread(cur, cv2.IMREAD_COLOR)
    noisy = np.clip(image + np.random.default_rng(0).normal(0, 5, image.shape), 0, 255)
    cv2.imwrite(str(tmp_path / "noisy.png"), noisy.astype(np.uint8))
    for other in (cur, str(tmp_path / "noisy.png")):
        for method in ("auto", "bisector", "epipolar", "epipolar-refined", "five-point"):
            argv = (other, cur, "--camera", str(TUM / "camera.yaml"), "--method", method)
            code, out = run_json(capsys, *argv)
            assert code == 0 and out["at_home"] is True, (other, method)
            assert out["vector"] == [0.0, 0.0, 0.0] and out["inliers"] > 100


def test_same_panorama_is_at_home_in_text_too(capsys, panoramas) -> None:
    _, home, _ = panoramas
    code, out = run_json(capsys, home, home, "--camera", "equirect")
    assert code == 0 and out["at_home"] is True and out["vector"] == [0.0, 0.0, 0.0]
    assert main(["homing-vector", home, home, "--camera", "equirect"]) == 0
    assert capsys.readouterr().out.startswith("at home: ")


#: Formats the ``--help`` of every parser in the tree; for each, the heavy modules loaded
#: by then (the first one listing a module is the one that imported it).
HELP_PROBE = """
import argparse, contextlib, io, json, sys
from topo_nav.cli import build_parser
HEAVY = ("cv2", "topo_nav.vision.direction", "topo_nav.sim.conditions", "topo_nav.mapping.holistic",
         "importlib.metadata")

def paths(parser, path):
    yield path
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from paths(child, [*path, name])

parser = build_parser()
helps = {}
for path in paths(parser, []):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        parser.parse_args([*path, "--help"])
    helps[" ".join(path)] = [out.getvalue(), [m for m in HEAVY if m in sys.modules]]
print(json.dumps(helps))
"""


def test_no_help_imports_opencv() -> None:
    """argparse reads an option's choices whenever it formats that option's help: the
    names come from modules that import nothing (``topo_nav.vision.methods``,
    ``topo_nav.sim.condition_names``, ``topo_nav.mapping.holistic_names``), not from the
    estimators, the conditions or the presets, which would import OpenCV on ``--help``;
    and the version is looked up only for ``--version`` (``importlib.metadata`` alone
    takes about 50 ms to import)."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    out = subprocess.run(
        [sys.executable, "-c", HELP_PROBE], capture_output=True, text=True, check=True, cwd=root
    ).stdout
    helps = {
        path: (" ".join(text.split()), loaded) for path, (text, loaded) in json.loads(out).items()
    }
    assert {"", "follow", "localise", "homing-vector", "map build", "sim homing"} <= set(helps)
    assert all(text.startswith("usage: topo-nav") for text, _ in helps.values())
    assert {path: loaded for path, (_, loaded) in helps.items() if loaded} == {}
    methods = "{auto,bisector,bisector-all,epipolar,epipolar-refined,five-point,planar-2pt,"
    assert f"--method {methods}planar-2pt-refined}}" in helps["homing-vector"][0]
    conditions = (
        "night, dim, warm-light, moving-light, moved-furniture, people, blur, camera-height"
    )
    for command in ("follow", "localise"):
        assert f"(repeatable): {conditions}" in helps[command][0], command


def test_no_answer_prints_null_and_exits_3(capsys, tmp_path: Path) -> None:
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((128, 256, 3), 90, np.uint8))
    code, out = run_json(capsys, str(flat), str(flat), "--camera", "equirect")
    assert code == 3 and out["vector"] is None and out["matches"] == 0 and out["flags"] == []


def test_bad_input_one_line_errors(capsys, tmp_path: Path, panoramas) -> None:
    cur, home, _ = panoramas
    cases = [
        ([str(tmp_path / "missing.png"), home, "--camera", "equirect"], "missing.png not found"),
        ([cur, home, "--camera", str(tmp_path / "none.yaml")], "none.yaml not found"),
        (
            [cur, home, "--camera", "equirect:640x320"],
            "is for 640x320 images, the images are 512x256",
        ),
    ]
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 512\nimage_height: 256\nmodel: pinhole\n")
    cases.append(([cur, home, "--camera", str(bad)], "camera_matrix is missing"))
    text = tmp_path / "text.png"
    text.write_text("not an image")
    cases.append(([str(text), home, "--camera", "equirect"], "text.png is not an image"))
    for argv, message in cases:
        assert main(["homing-vector", *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("topo-nav: error: ") and message in err and err.count("\n") == 1


def test_xfeat_panoramas_from_one_place_are_at_home_and_5_cm_apart_are_not(capsys, tmp_path):
    """XFeat's keypoints lie on whole pixels: views from one place differ by about one, so
    its at-home parallax is its own (``direction_config_for``)."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.vision.camera import Equirectangular

    world, cam = make_world("house"), Equirectangular(1024, 512)
    pose = (2.0, 2.0, 0.3, 0.4)
    rng = np.random.default_rng(0)
    for name, at, exposure in (("home", pose, 1.0), ("same", pose, 0.9),
                               ("near", (2.05, 2.0, 0.3, 0.4), 0.9)):  # fmt: skip
        image = render(world, at, cam, noise_std=2.0, exposure=exposure, rng=rng)
        cv2.imwrite(str(tmp_path / f"{name}.png"), image)
    home = str(tmp_path / "home.png")
    code, out = run_json(capsys, str(tmp_path / "same.png"), home, "--camera", "equirect")
    assert code == 0 and out["at_home"] is True and out["inliers"] > 100
    code, out = run_json(capsys, str(tmp_path / "near.png"), home, "--camera", "equirect")
    assert code == 0 and out["at_home"] is False
    assert angle_deg(out["vector"], (np.cos(-0.4) * -1, np.sin(-0.4) * -1, 0.0)) < 20.0


def test_the_at_home_parallax_follows_the_features_pixels() -> None:
    from topo_nav.vision.camera import Equirectangular, Pinhole
    from topo_nav.vision.direction import AT_HOME_MAX_DEG, DirectionConfig, direction_config_for
    from topo_nav.vision.features import FeatureConfig
    from topo_nav.vision.matching import VisionConfig, vision_config_for

    def at_home(width):
        cam = Equirectangular(width, width // 2)
        return direction_config_for(cam, vision_config_for(cam)).at_home_deg

    assert at_home(2048) == pytest.approx(2 * at_home(4096), rel=1e-3)
    assert 0.2 < at_home(2048) < 0.22
    assert at_home(1024) == AT_HOME_MAX_DEG  # 1.2 of its pixels would be 0.42
    assert at_home(512) == DirectionConfig().at_home_deg  # RootSIFT: sub-pixel keypoints
    # XFeat on a pinhole image, untiled: the image's own central pixel (1/500 rad)
    pinhole = Pinhole(640, 480, np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]))
    xfeat = VisionConfig(FeatureConfig(detector="xfeat"))
    got = direction_config_for(pinhole, xfeat).at_home_deg
    assert got == pytest.approx(1.2 * np.degrees(1.0 / 500.0), rel=1e-3)
