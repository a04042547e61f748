"""Calibration files: OpenCV YAML/JSON, ROS camera_info, our JSON, named cameras, errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.errors import InputError
from topo_nav.io.calibration import (
    load_camera,
    read_calibration,
    write_calibration_json,
    write_opencv_yaml,
)
from topo_nav.vision.camera import Equirectangular, Fisheye, Pinhole, fisheye150

REPO = Path(__file__).resolve().parent.parent
TUM_YAML = REPO.parent / "shared" / "data" / "tum-fr3-long-office" / "camera.yaml"
K = np.array([[310.0, 0.0, 322.0], [0.0, 305.0, 241.0], [0.0, 0.0, 1.0]])


def write_with_opencv(path: Path, model: str | None, d: np.ndarray) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if model:
        fs.write("model", model)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", d.reshape(1, -1))
    fs.release()


@pytest.mark.skipif(not TUM_YAML.exists(), reason="shared TUM data not present")
def test_reads_the_tum_camera_yaml() -> None:
    cam = read_calibration(TUM_YAML)
    assert isinstance(cam, Pinhole) and (cam.width, cam.height) == (640, 480)
    np.testing.assert_allclose(cam.K[[0, 1, 0, 1], [0, 1, 2, 2]], [535.4, 539.2, 320.1, 247.6])


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_reads_files_written_by_cv2_filestorage(tmp_path: Path, suffix: str) -> None:
    d = np.array([0.04, -0.012, 0.004, -0.0007])
    path = tmp_path / f"fe{suffix}"
    write_with_opencv(path, "fisheye", d)
    cam = read_calibration(path)
    assert cam == Fisheye(640, 480, K, d)
    path = tmp_path / f"ph{suffix}"
    write_with_opencv(path, None, np.array([0.1, -0.2, 0.001, 0.002, 0.03]))
    assert isinstance(read_calibration(path), Pinhole)  # no model field: pinhole


@pytest.mark.parametrize(
    "cam",
    [Pinhole(640, 480, K, [0.1, -0.2, 0.001, 0.002, 0.03]), fisheye150(320, 240)],
    ids=["pinhole", "fisheye150"],
)
def test_write_read_round_trips(tmp_path: Path, cam) -> None:
    assert read_calibration(write_calibration_json(cam, tmp_path / "c.json")) == cam
    yaml_path = write_opencv_yaml(cam, tmp_path / "c.yaml")
    assert read_calibration(yaml_path) == cam
    fs = cv2.FileStorage(str(yaml_path), cv2.FILE_STORAGE_READ)  # and OpenCV reads ours
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), cam.K)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left


def test_reads_ros_camera_info_yaml(tmp_path: Path) -> None:
    path = tmp_path / "ros.yaml"
    path.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: front\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [310.0, 0.0, 322.0,\n"
        "         0.0, 305.0, 241.0, 0.0, 0.0, 1.0]\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, 0, 0, 0, 0]\n"
    )
    cam = read_calibration(path)
    assert cam == Pinhole(640, 480, K, [0.1, 0, 0, 0, 0])


def test_named_cameras() -> None:
    assert load_camera("equirect") == Equirectangular(512, 256)
    assert load_camera("equirect:1024x512") == Equirectangular(1024, 512)
    assert load_camera("equirect", image_size=(640, 320)) == Equirectangular(640, 320)
    assert load_camera("fisheye150:320x240") == fisheye150(320, 240)
    assert load_camera("equirect:16x16") == Equirectangular(16, 16)
    for spec in ("equirect:8x8", "fisheye150:1x1", "equirect:512x1"):
        w, h = spec.split(":")[1].split("x")
        with pytest.raises(
            InputError, match=rf"camera {spec}: images must be at least 16x16 pixels, got {w}x{h}$"
        ):
            load_camera(spec)


def yaml_with(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text("%YAML:1.0\n---\n" + body)
    return path


MATRIX = "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {} ]\n"
SIZE = "image_width: 640\nimage_height: 480\n"
NINE = "310., 0., 322., 0., 305., 241., 0., 0., 1."


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (SIZE + "model: pinhole\n", "camera_matrix is missing"),
        (SIZE + MATRIX.replace("rows: 3", "rows: 2").format("1, 2, 3, 4, 5, 6"), "3x3, got shape"),
        (SIZE + MATRIX.format("1, 2, 3"), "camera_matrix says 3x3 but holds 3 values"),
        (SIZE + "model: omni\n" + MATRIX.format(NINE), "unknown camera model 'omni'"),
        ("image_width: 640\n" + MATRIX.format(NINE), "image_height is missing"),
        ("image_width: -4\nimage_height: 480\n" + MATRIX.format(NINE), "image_width must be a"),
        (SIZE + MATRIX.format(NINE) + "distortion_coefficients: [1, 2]\n", "distortion_coeff"),
        (SIZE + MATRIX.format("1, 2, x, 4, 5, 6, 7, 8, 9"), "camera_matrix must hold numbers"),
        (SIZE + "camera_matrix: [1, 2\n", "unterminated list"),
        ("just some words\n", "line 3: expected 'key: value'"),
    ],
)
def test_broken_files_get_one_line_errors_naming_the_field(
    tmp_path: Path, body: str, message: str
) -> None:
    path = yaml_with(tmp_path, body)
    with pytest.raises(InputError, match=message) as info:
        read_calibration(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_bad_json_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "c.json"
    path.write_text('{"model": "pinhole", "width": 640,')
    with pytest.raises(InputError, match="not valid JSON"):
        read_calibration(path)
    path.write_text(json.dumps({"model": "fisheye", "width": 640, "height": 480}))
    with pytest.raises(InputError, match="camera_matrix is missing"):
        read_calibration(path)
    path.write_text(json.dumps({"model": "fisheye", "width": 640, "height": 480,
                                "camera_matrix": [[1, 0], [0, 1]]}))  # fmt: skip
    with pytest.raises(InputError, match=r"camera_matrix must be 3x3, got shape \(2, 2\)"):
        read_calibration(path)
    with pytest.raises(InputError, match="not found"):
        load_camera(tmp_path / "nope.yaml")
