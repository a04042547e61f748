"""A mask of the robot itself (``vision.mask``, ``--mask``): no keypoint under it, the
view's budget spent on the scene, kept by a map, and one-line errors for bad ones."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.errors import InputError
from topo_nav.mapping.store import load_map
from topo_nav.vision.camera import Equirectangular, Pinhole
from topo_nav.vision.features import FeatureConfig, extract_features
from topo_nav.vision.mask import check_rectangles, image_keep, outside_mask
from topo_nav.vision.matching import VisionConfig, snapshot_from_image, vision_config_for

BODY = (0.0, 0.68, 1.0, 1.0)  # the bottom 32% of a panorama: a chassis up to 32 deg down


def body(width: int, rows: int) -> np.ndarray:
    """A textured plate (bolts and stripes), the same in every view: a robot's chassis."""
    rng = np.random.default_rng(7)
    plate = np.full((rows, width, 3), 90, np.uint8)
    for _ in range(80):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, rows)))
        colour = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.circle(plate, centre, int(rng.integers(2, 6)), colour, -1)
    for x in range(0, width, 37):
        cv2.rectangle(plate, (x, rows // 3), (x + 9, rows // 2), (240, 240, 240), -1)
    return plate


def house_views(tmp_path: Path, chassis: bool) -> dict[str, Path]:
    """``house`` panoramas 1024 x 512 at a home, 5 cm from it and at it again."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render

    world, cam = make_world("house"), Equirectangular(1024, 512)
    home = (3.0, 1.5, 0.3, -1.0)
    rng = np.random.default_rng(0)
    rows = 512 - round(0.69 * 512)
    plate = body(1024, rows)
    tmp_path.mkdir(exist_ok=True)
    out = {}
    for name, at, exposure in (("home", home, 1.0), ("near", (3.05, *home[1:]), 0.9),
                               ("same", home, 0.9)):  # fmt: skip
        image = render(world, at, cam, noise_std=2.0, exposure=exposure, rng=rng)
        if chassis:
            image[512 - rows :] = np.clip(plate * exposure, 0, 255).astype(np.uint8)
        out[name] = tmp_path / f"{name}.png"
        cv2.imwrite(str(out[name]), image)
    return out


def test_rectangles_are_checked_and_kept_as_tuples() -> None:
    assert check_rectangles([[0, 0.5, 1, 1]]) == ((0.0, 0.5, 1.0, 1.0),)
    v = VisionConfig(mask_rectangles=[[0, 0.5, 1, 1], (0.2, 0, 0.3, 0.1)])
    assert v.mask_rectangles == ((0.0, 0.5, 1.0, 1.0), (0.2, 0.0, 0.3, 0.1))
    hash(v.mask_rectangles)
    assert VisionConfig().mask_rectangles == ()
    for bad, message in (
        ([[0, 0.5, 1]], "must be 4 numbers"),
        ([["0", 0.5, 1, 1]], "must be 4 numbers"),
        ([[0, 0.5, 1.2, 1]], "fractions of the image from 0 to 1"),
        ([[0, float("nan"), 1, 1]], "fractions of the image from 0 to 1"),
        ([[0.5, 0, 0.4, 1]], "left < right and top < bottom"),
        ("0,0,1,1", "must be a list of rectangles"),
        (5, "must be a list of rectangles"),
        (None, "must be a list of rectangles"),
    ):
        with pytest.raises(ValueError, match=message):
            VisionConfig(mask_rectangles=bad)


def test_outside_mask_and_the_image_grid() -> None:
    px = np.array([[5.0, 5.0], [50.0, 80.0], [99.5, 99.5], [10.0, 49.9]])
    keep = outside_mask(px, 100, 100, ((0.0, 0.5, 1.0, 1.0),))
    assert keep.tolist() == [True, False, False, True]
    grid = image_keep(100, 40, ((0.0, 0.5, 1.0, 1.0), (0.9, 0.0, 1.0, 0.1)))
    assert grid.shape == (40, 100) and not grid.flags.writeable
    assert grid[:20, :90].all() and not grid[20:].any() and not grid[:4, 90:].any()


def test_sift_spends_its_whole_budget_outside_the_mask() -> None:
    """SIFT keeps its best ``nfeatures`` before its own mask: asked for all, then cut."""
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((240, 320)) * 255).astype(np.uint8), (5, 5), 1.5)
    keep = np.ones(image.shape, bool)
    keep[120:] = False
    for detector in ("rootsift", "orb", "xfeat"):
        config = FeatureConfig(detector=detector, max_features=300)
        f = extract_features(image, config, keep=keep)
        assert len(f) >= 290 and f.keypoints_px[:, 1].max() < 120.0, detector
    with pytest.raises(ValueError, match="keep must have the image's shape"):
        extract_features(image, FeatureConfig(), keep=keep[:10])


def test_a_pinhole_view_has_no_keypoint_under_its_mask() -> None:
    rng = np.random.default_rng(1)
    image = cv2.GaussianBlur((rng.random((240, 320, 3)) * 255).astype(np.uint8), (5, 5), 1.5)
    cam = Pinhole(320, 240, np.array([[250.0, 0, 160], [0, 250.0, 120], [0, 0, 1]]))
    vision = vision_config_for(cam)
    masked = VisionConfig(vision.features, mask_rectangles=((0.0, 0.0, 0.25, 1.0),))
    plain, view = snapshot_from_image(image, cam, vision), snapshot_from_image(image, cam, masked)
    assert (plain.keypoints_px[:, 0] < 80).sum() > 50
    assert view.keypoints_px[:, 0].min() >= 80 and len(view) == len(view.bearings)


def test_a_masked_chassis_leaves_the_panorama_as_without_it(tmp_path: Path) -> None:
    """XFeat normalises its whole tile: the masked chassis is filled, so the scene's
    keypoints are about those of the same view without it."""
    cam = Equirectangular(1024, 512)
    masked = VisionConfig(**{**vision_config_for(cam).__dict__, "mask_rectangles": (BODY,)})
    with_body = cv2.imread(str(house_views(tmp_path / "a", chassis=True)["home"]))
    without = cv2.imread(str(house_views(tmp_path / "b", chassis=False)["home"]))
    a, b = (snapshot_from_image(im, cam, masked, None) for im in (with_body, without))
    assert a.keypoints_px[:, 1].max() < 0.68 * 512 and b.keypoints_px[:, 1].max() < 0.68 * 512
    assert abs(len(a) - len(b)) < 0.05 * len(b)
    near = np.linalg.norm(a.keypoints_px[:, None] - b.keypoints_px[None], axis=2).min(axis=1)
    assert np.mean(near < 1.0) > 0.9  # the same keypoints, chassis or none


def run_json(capsys, *argv: str) -> tuple[int, dict]:
    code = main(["homing-vector", *argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_homing_vector_with_the_chassis_masked_finds_the_way_5_cm_home(capsys, tmp_path):
    """The chassis' still matches halve the parallax 5 cm from home: "at home" without
    the mask; with it, the direction (the home lies along -x of the world, yaw -1)."""
    v = house_views(tmp_path, chassis=True)
    near, home, same = str(v["near"]), str(v["home"]), str(v["same"])
    code, out = run_json(capsys, near, home, "--camera", "equirect")
    assert code == 0 and out["at_home"] is True
    code, out = run_json(capsys, near, home, "--camera", "equirect", "--mask", "0,0.68,1,1")
    assert code == 0 and out["at_home"] is False
    truth = np.array([-np.cos(1.0), -np.sin(1.0)])
    got = np.array(out["vector"][:2]) / np.linalg.norm(out["vector"][:2])
    assert np.degrees(np.arccos(np.clip(got @ truth, -1, 1))) < 10.0
    code, out = run_json(capsys, same, home, "--camera", "equirect", "--mask", "0,0.68,1,1")
    assert code == 0 and out["at_home"] is True


@pytest.mark.parametrize(
    ("mask", "message"),
    [
        ("0,0.5,1", "expected LEFT,TOP,RIGHT,BOTTOM"),
        ("0,0.5,1,x", "expected LEFT,TOP,RIGHT,BOTTOM"),
        ("0,0.5,1.5,1", "fractions of the image from 0 to 1"),
        ("0.5,0,0.5,1", "left < right and top < bottom"),
    ],
)
def test_a_bad_mask_is_a_one_line_error(capsys, tmp_path, mask, message) -> None:
    image = tmp_path / "a.png"
    cv2.imwrite(str(image), np.full((128, 256, 3), 90, np.uint8))
    for argv in (
        ["homing-vector", str(image), str(image), "--camera", "equirect"],
        ["map", "build", "--world", "room", "--out", str(tmp_path / "m"), "--no-log"],
    ):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--mask", mask])
        last = capsys.readouterr().err.strip().splitlines()[-1]  # argparse's usage, then it
        assert exc.value.code == 2 and last.startswith("topo-nav") and message in last
    assert not (tmp_path / "m").exists()


def test_a_map_keeps_its_mask_and_refuses_one_with_extend_or_no_camera(capsys, tmp_path):
    out = tmp_path / "m"
    build = ["map", "build", "--world", "room", "--step", "0.5", "--camera", "equirect:256x128"]
    code = main([*build, "--out", str(out), "--no-log", "--json", "--mask", "0,0.7,1,1",
                 "--mask", "0.9,0,1,0.2"])  # fmt: skip
    capsys.readouterr()
    assert code == 0
    m = load_map(out)
    assert m.vision.mask_rectangles == ((0.0, 0.7, 1.0, 1.0), (0.9, 0.0, 1.0, 0.2))
    saved = json.loads((out / "map.json").read_text())["vision"]["mask_rectangles"]
    assert saved == [[0.0, 0.7, 1.0, 1.0], [0.9, 0.0, 1.0, 0.2]]
    for node in m:
        px = m.snapshot(node).keypoints_px
        top_right = (px[:, 0] >= 0.9 * 256) & (px[:, 1] <= 0.2 * 128)
        assert not ((px[:, 1] >= 0.7 * 128) | top_right).any()
    code = main(["map", "info", str(out), "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["mask_rectangles"] == saved
    assert main(["map", "info", str(out)]) == 0
    assert "mask         0,0.7,1,1; 0.9,0,1,0.2 (left,top" in capsys.readouterr().out
    before = (out / "map.json").read_bytes()
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    doc = json.loads((bad / "map.json").read_text())
    for value, message in (([[0, 0.7, 1.5, 1]], "from 0 to 1"), (7, "a list of rectangles")):
        doc["vision"]["mask_rectangles"] = value
        (bad / "map.json").write_text(json.dumps(doc))
        with pytest.raises(InputError, match=f"map.json: vision: .*{message}") as exc:
            load_map(bad)
        assert "\n" not in str(exc.value)
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(2):
        cv2.imwrite(str(frames / f"{k:03d}.png"), np.full((64, 128, 3), 40 * k, np.uint8))
    for argv, message in (
        ([*build, "--extend", str(out)], "--mask goes without --extend"),
        (["map", "build", "--images", str(frames), "--camera", "none", "--out",
          str(tmp_path / "n")], "--mask needs a camera"),
    ):  # fmt: skip
        code = main([*argv, "--no-log", "--mask", "0,0.5,1,1"])
        err = capsys.readouterr().err
        assert code == 2 and message in err and err.count("\n") == 1, err
    assert (out / "map.json").read_bytes() == before and not (tmp_path / "n").exists()
