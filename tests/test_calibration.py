"""Calibration files: OpenCV YAML/JSON (FileStorage, the calibration tutorial), ROS
camera_info and CameraInfo YAML, Kalibr camchain, our JSON, named cameras, errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from shared import TUM

from topo_nav.errors import InputError
from topo_nav.io.calibration import (
    camera_from_fields,
    load_camera,
    read_calibration,
    write_calibration_json,
    write_opencv_yaml,
)
from topo_nav.vision.camera import (
    Equirectangular,
    Fisheye,
    Pinhole,
    fisheye150,
    pixels_from_opencv,
)

TUM_YAML = TUM / "camera.yaml"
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


def test_bare_camera_names(tmp_path, monkeypatch) -> None:
    from topo_nav.io.calibration import bare_camera_name

    for spec in ("equirect", "Equirectangular", " fisheye150 "):
        assert bare_camera_name(spec), spec
    for spec in ("equirect:1024x512", "fisheye150@320x240", "camera.yaml", "pinhole"):
        assert not bare_camera_name(spec), spec
    monkeypatch.chdir(tmp_path)
    (tmp_path / "equirect").write_text("{}")  # a file of that name is a calibration file
    assert not bare_camera_name("equirect")


def test_named_cameras() -> None:
    assert load_camera("equirect") == Equirectangular(512, 256)
    assert load_camera("equirect:1024x512") == Equirectangular(1024, 512)
    assert load_camera("equirect", image_size=(640, 320)) == Equirectangular(640, 320)
    assert load_camera("fisheye150:320x240") == fisheye150(320, 240)
    assert load_camera("equirect:32x16") == Equirectangular(32, 16)
    assert load_camera("equirect", image_size=(801, 400)) == Equirectangular(801, 400)
    for size in ((2048, 1000), (1024, 1024)):
        with pytest.raises(
            InputError,
            match=rf"camera equirect: an equirectangular panorama spans 360 x 180 degrees, so it "
            rf"is twice as wide as it is high; got {size[0]}x{size[1]}$",
        ):
            load_camera("equirect", image_size=size)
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


# --- the files people have: each read right, bearings checked against cv2's projection ----

K_WIDE = np.array([[612.5, 0.0, 638.2], [0.0, 611.9, 365.4], [0.0, 0.0, 1.0]])
D_FISHEYE = np.array([0.052, -0.011, 0.0021, -0.0005])
# Azure Kinect-like rational model: large terms that nearly cancel
D_RATIONAL = np.array([0.616, -2.86, 0.00053, -0.000189, 1.64, 0.495, -2.69, 1.57])
D_PLUMB_BOB = np.array([0.11, -0.23, 0.0012, -0.0008, 0.07])


def points_3d(rng: np.random.Generator, max_deg: float, n: int = 500) -> np.ndarray:
    """3-D points 0.5 to 5 m away, at most ``max_deg`` off the optical axis."""
    theta = rng.uniform(0.0, np.radians(max_deg), n)
    phi = rng.uniform(-np.pi, np.pi, n)
    rays = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    return rays * rng.uniform(0.5, 5.0, (n, 1))


def assert_bearings_match_cv2(cam, k: np.ndarray, d: np.ndarray, fisheye: bool) -> None:
    """Project known points with cv2 (``k``, ``d``); the camera's bearings of those
    pixels are the points' directions to 1e-6 rad."""
    pts = points_3d(np.random.default_rng(11), 80.0 if fisheye else 50.0)
    if fisheye:
        px, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, d)
    else:
        px, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, d)
    b = cam.bearings_from_pixels(pixels_from_opencv(px))
    truth = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    angle = 2 * np.arcsin(np.linalg.norm(b - truth, axis=1) / 2)
    assert angle.max() < 1e-6, angle.max()


def write_tutorial_output(path: Path, fisheye: bool, k: np.ndarray, d: np.ndarray) -> None:
    """What OpenCV's calibration tutorial (camera_calibration.cpp) writes, by cv2.FileStorage."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "Tue 15 Dec 2026 02:40:00 UTC")
    fs.write("nr_of_frames", 2)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("board_width", 9)
    fs.write("board_height", 6)
    fs.write("square_size", 25.0)
    fs.writeComment("flags: +fix_skew +recompute_extrinsic" if fisheye else "flags: +fix_k4")
    fs.write("flags", 10 if fisheye else 2048)
    fs.write("fisheye_model", int(fisheye))
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", d.reshape(-1, 1))
    fs.write("avg_reprojection_error", 0.21)
    fs.write("per_view_reprojection_errors", np.array([[0.2], [0.22]], np.float32))
    fs.write("extrinsic_parameters", np.arange(12.0).reshape(2, 6) * 1e-5)
    fs.write("image_points", np.zeros((2, 54, 2), np.float32))
    fs.write("grid_points", np.zeros((1, 162), np.float32))
    fs.release()


def test_opencv_tutorial_output_with_fisheye_model_1_is_a_fisheye(tmp_path: Path) -> None:
    path = tmp_path / "out_camera_data.yml"
    write_tutorial_output(path, True, K_WIDE, D_FISHEYE)
    assert "fisheye_model: 1" in path.read_text()
    cam = read_calibration(path)
    assert cam == Fisheye(1280, 720, K_WIDE, D_FISHEYE)
    assert_bearings_match_cv2(cam, K_WIDE, D_FISHEYE, fisheye=True)


def test_opencv_tutorial_pinhole_output_keeps_its_8_coefficients(tmp_path: Path) -> None:
    path = tmp_path / "out_camera_data.yml"
    write_tutorial_output(path, False, K_WIDE, D_RATIONAL)  # the tutorial writes 8 x 1
    cam = read_calibration(path)
    assert isinstance(cam, Pinhole)
    np.testing.assert_array_equal(cam.D, D_RATIONAL)
    assert_bearings_match_cv2(cam, K_WIDE, D_RATIONAL, fisheye=False)
    write_tutorial_output(path, False, K_WIDE, np.r_[D_PLUMB_BOB, 0, 0, 0])  # k4..k6 fixed
    assert read_calibration(path) == Pinhole(1280, 720, K_WIDE, D_PLUMB_BOB)


def test_opencv_tutorial_fisheye_model_errors(tmp_path: Path) -> None:
    path = tmp_path / "c.yml"
    write_tutorial_output(path, True, K_WIDE, np.r_[D_FISHEYE, 0.0])
    with pytest.raises(InputError, match=r"fisheye camera must hold 4 values, got 5$"):
        read_calibration(path)
    text = path.read_text().replace("fisheye_model: 1", "fisheye_model: 3")
    path.write_text(text)
    with pytest.raises(InputError, match=r"fisheye_model must be 0 or 1, got 3$"):
        read_calibration(path)
    path.write_text(text.replace("fisheye_model: 3", "fisheye_model: 1\nmodel: pinhole"))
    with pytest.raises(InputError, match="fisheye_model 1 contradicts the camera model 'pinhole'"):
        read_calibration(path)


def camera_info(model: str, d: np.ndarray, k: np.ndarray = K_WIDE) -> dict:
    """A sensor_msgs/CameraInfo (ROS 2 field names) as a dict of plain Python values."""
    return {
        "header": {"stamp": {"sec": 1765766400, "nanosec": 5000}, "frame_id": "cam_optical"},
        "height": 720,
        "width": 1280,
        "distortion_model": model,
        "d": [float(x) for x in d],
        "k": [float(x) for x in k.ravel()],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [float(x) for x in np.c_[k, np.zeros(3)].ravel()],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def test_pyyaml_dump_of_a_camera_info_with_8_rational_coefficients(tmp_path: Path) -> None:
    path = tmp_path / "info.yaml"
    path.write_text(yaml.safe_dump(camera_info("rational_polynomial", D_RATIONAL)))
    assert "k:\n- 612.5\n" in path.read_text()  # block lists
    cam = read_calibration(path)
    assert isinstance(cam, Pinhole) and (cam.width, cam.height) == (1280, 720)
    np.testing.assert_array_equal(cam.K, K_WIDE)
    np.testing.assert_array_equal(cam.D, D_RATIONAL)
    assert_bearings_match_cv2(cam, K_WIDE, D_RATIONAL, fisheye=False)


ROS2_ECHO = """header:
  stamp:
    sec: 1765766400
    nanosec: 5000
  frame_id: camera_color_optical_frame
height: 720
width: 1280
distortion_model: plumb_bob
d:
- 0.11
- -0.23
- 0.0012
- -0.0008
- 0.07
k:
- 612.5
- 0.0
- 638.2
- 0.0
- 611.9
- 365.4
- 0.0
- 0.0
- 1.0
r:
- 1.0
- 0.0
- 0.0
- 0.0
- 1.0
- 0.0
- 0.0
- 0.0
- 1.0
p:
- 612.5
- 0.0
- 638.2
- 0.0
- 0.0
- 611.9
- 365.4
- 0.0
- 0.0
- 0.0
- 1.0
- 0.0
binning_x: 0
binning_y: 0
roi:
  x_offset: 0
  y_offset: 0
  height: 0
  width: 0
  do_rectify: false
---
"""


def test_ros2_topic_echo_of_a_camera_info(tmp_path: Path) -> None:
    path = tmp_path / "echo.yaml"
    path.write_text(ROS2_ECHO + ROS2_ECHO[:99])  # no --once: messages until Ctrl-C
    cam = read_calibration(path)
    assert cam == Pinhole(1280, 720, K_WIDE, D_PLUMB_BOB)
    assert_bearings_match_cv2(cam, K_WIDE, D_PLUMB_BOB, fisheye=False)
    path.write_text(ROS2_ECHO.replace("plumb_bob", "equidistant").replace("- 0.07\n", ""))
    assert isinstance(read_calibration(path), Fisheye)


def test_ros_camera_info_yaml_in_block_style_and_rational(tmp_path: Path) -> None:
    info = {
        "image_width": 1280,
        "image_height": 720,
        "camera_name": "front",
        "camera_matrix": {"rows": 3, "cols": 3, "data": K_WIDE.ravel().tolist()},
        "distortion_model": "rational_polynomial",
        "distortion_coefficients": {"rows": 1, "cols": 8, "data": D_RATIONAL.tolist()},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
    }
    path = tmp_path / "front.yaml"
    path.write_text(yaml.safe_dump(info))
    cam = read_calibration(path)
    np.testing.assert_array_equal(cam.D, D_RATIONAL)
    assert_bearings_match_cv2(cam, K_WIDE, D_RATIONAL, fisheye=False)


def test_camera_from_fields_takes_camera_info_names_and_numpy_arrays() -> None:
    msg = camera_info("rational_polynomial", D_RATIONAL)
    msg["k"], msg["d"] = np.array(msg["k"]), np.array(msg["d"])  # as bag readers decode them
    msg["width"], msg["height"] = np.uint32(1280), np.uint32(720)
    cam = camera_from_fields(msg)
    assert cam == Pinhole(1280, 720, K_WIDE, D_RATIONAL)
    ros1 = {"D": list(D_PLUMB_BOB), "K": list(K_WIDE.ravel()), "distortion_model": "plumb_bob",
            "width": 1280, "height": 720}  # fmt: skip
    assert camera_from_fields(ros1) == Pinhole(1280, 720, K_WIDE, D_PLUMB_BOB)
    ours = {"camera_matrix": msg["k"], "distortion_coefficients": msg["d"],
            "distortion_model": "rational_polynomial", "width": 1280, "height": 720}  # fmt: skip
    assert camera_from_fields(ours) == cam
    k1 = [[284.41, 0, 424.48], [0, 284.53, 396.10], [0, 0, 1]]  # one Kalibr camera's fields
    d1 = [-0.0158, 0.0012, -0.00061, 0.00011]
    assert camera_from_fields(yaml.safe_load(CAMCHAIN)["cam1"]) == Fisheye(848, 800, k1, d1)
    ours["distortion_model"] = "equidistant"
    ours["distortion_coefficients"] = D_FISHEYE
    assert camera_from_fields(ours) == Fisheye(1280, 720, K_WIDE, D_FISHEYE)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"distortion_model": "rational_polynomial", "d": list(D_PLUMB_BOB)},
         r"distortion model rational_polynomial takes 8 coefficients, got 5$"),
        ({"d": list(D_RATIONAL)}, r"model plumb_bob takes 0, 4 or 5 coefficients, got 8$"),
        ({"distortion_model": "equidistant"}, r"fisheye camera must hold 4 values, got 5$"),
        ({"distortion_model": "mei"}, "unknown camera model 'mei'; expected pinhole"),
        ({"k": [0.0] * 9}, r"k is all zeros: the camera is not calibrated$"),
        ({"k": [1.0] * 6}, r"k must be 3x3, got shape \(6,\)$"),
        ({"binning_x": 2}, "binning_x is 2: binned images are not supported"),
        ({"roi": {"x_offset": 8, "y_offset": 0, "width": 640, "height": 480}}, "roi crops"),
        ({"d": [0.1, "x", 0, 0, 0]}, r"d must hold numbers only$"),
    ],
)  # fmt: skip
def test_camera_info_errors_name_the_field(change: dict, message: str) -> None:
    msg = camera_info("plumb_bob", D_PLUMB_BOB) | change
    with pytest.raises(ValueError, match=message):
        camera_from_fields(msg)


CAMCHAIN = """cam0:
  T_cam_imu:
  - [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975]
  - [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768]
  - [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  distortion_model: radtan
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
cam1:
  T_cn_cnm1:
  - [0.999997256477881, 0.002312067192424, 0.000376008102415, -0.110073808127187]
  - [-0.002317135723281, 0.999898048506644, 0.014089835846648, 0.000399121547014]
  - [-0.000343393120525, -0.014090668452683, 0.999900662637729, -0.000853702503357]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.0158, 0.0012, -0.00061, 0.00011]
  distortion_model: equidistant
  intrinsics: [284.41, 284.53, 424.48, 396.10]
  resolution: [848, 800]
  rostopic: /cam1/image_raw
"""


def test_kalibr_camchain_pinhole_radtan_and_equidistant(tmp_path: Path) -> None:
    path = tmp_path / "camchain.yaml"
    path.write_text(CAMCHAIN)
    k0 = np.array([[458.654, 0, 367.215], [0, 457.296, 248.375], [0, 0, 1]])
    d0 = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
    cam0 = load_camera(path)
    assert cam0 == Pinhole(752, 480, k0, d0) and load_camera(f"{path}#cam0") == cam0
    assert_bearings_match_cv2(cam0, k0, d0, fisheye=False)
    k1 = np.array([[284.41, 0, 424.48], [0, 284.53, 396.10], [0, 0, 1]])
    d1 = np.array([-0.0158, 0.0012, -0.00061, 0.00011])
    cam1 = load_camera(f"{path}#cam1")
    assert cam1 == Fisheye(848, 800, k1, d1)
    assert_bearings_match_cv2(cam1, k1, d1, fisheye=True)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("camera_model: pinhole", "camera_model: omni",
         r"cam0: Kalibr camera_model 'omni' is not supported \(supported: camera_model pinhole"),
        ("camera_model: pinhole", "camera_model: ds", "Kalibr camera_model 'ds' is not supported"),
        ("camera_model: pinhole", "camera_model: eucm", "camera_model 'eucm' is not supported"),
        ("distortion_model: radtan", "distortion_model: fov", "'fov' is not supported"),
        ("  intrinsics: [458.654, 457.296, 367.215, 248.375]\n", "", "cam0: intrinsics is missing"),
        ("[458.654, 457.296, 367.215, 248.375]", "[0.9, 458.654, 457.296, 367.215, 248.375]",
         r"cam0: intrinsics of a pinhole camera must be \[fu, fv, pu, pv\], got 5 values$"),
        ("1.76187114e-05]", "1.76187114e-05, 0.1]", "cam0: distortion_model radtan takes 4 "),
        ("resolution: [752, 480]", "resolution: [752]", r"resolution must be \[width, height\]"),
    ],
)  # fmt: skip
def test_kalibr_errors_are_one_line_naming_the_model(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    path = tmp_path / "camchain.yaml"
    assert old in CAMCHAIN
    path.write_text(CAMCHAIN.replace(old, new, 1))
    with pytest.raises(InputError, match=message) as info:
        load_camera(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_a_camera_the_file_does_not_hold(tmp_path: Path) -> None:
    path = tmp_path / "camchain.yaml"
    path.write_text(CAMCHAIN)
    with pytest.raises(InputError, match=r"has no camera 'cam2'; its cameras: cam0, cam1$"):
        load_camera(f"{path}#cam2")
    other = write_opencv_yaml(Pinhole(640, 480, K), tmp_path / "c.yaml")
    with pytest.raises(InputError, match="has no camera 'cam1'; its cameras: none"):
        load_camera(f"{other}#cam1")


def test_old_tutorial_capitalised_keys_and_yaml_errors(tmp_path: Path) -> None:
    path = tmp_path / "old.yml"
    path.write_text(
        "%YAML:1.0\nimage_Width: 640\nimage_Height: 480\nflagValue: 0\n"
        "Camera_Matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        f"   data: [ {', '.join(map(repr, K.ravel().tolist()))} ]\n"
        "Distortion_Coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
        "   data: [ 1e-01, -2.0000000000000001e-01, 0., 0., 0. ]\n"  # 1e-01: YAML 1.2 float
    )
    assert read_calibration(path) == Pinhole(640, 480, K, [0.1, -0.2, 0, 0, 0])
    for text, message in [
        ("a: &x [1]\nb: *x\n", "line 2: not valid YAML .*aliases are not allowed"),
        ("image_width: 640\n  image_height: 480\n", "line 2: not valid YAML"),
        ("a: !!python/object:os.system x\n", "line 1: not valid YAML"),
        ("a: !!opencv-matrix [1, 2]\nb: !!opencv-x {c: 1}\n", "image_width is missing"),
        ("[" * 5000, "not valid YAML|unterminated list"),
    ]:
        path.write_text(text)
        with pytest.raises(InputError, match=message) as info:
            read_calibration(path)
        assert "\n" not in str(info.value)


def write_camodocal(path: Path, kind: str, groups: dict[str, dict[str, float]]) -> None:
    """What camodocal (VINS-Mono, VINS-Fusion) writes, by cv2.FileStorage."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("model_type", kind)
    fs.write("camera_name", "camera")
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    for group, values in groups.items():
        fs.startWriteStruct(group, cv2.FileNode_MAP)
        for name, v in values.items():
            fs.write(name, v)
        fs.endWriteStruct()
    fs.release()


def test_camodocal_pinhole_and_kannala_brandt(tmp_path: Path) -> None:
    path = tmp_path / "cam0_pinhole.yaml"
    fx, fy, cx, cy = K_WIDE[0, 0], K_WIDE[1, 1], K_WIDE[0, 2], K_WIDE[1, 2]
    d = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])  # EuRoC cam0
    write_camodocal(path, "PINHOLE", {
        "distortion_parameters": dict(zip(("k1", "k2", "p1", "p2"), d, strict=True)),
        "projection_parameters": {"fx": fx, "fy": fy, "cx": cx, "cy": cy},
    })  # fmt: skip
    cam = read_calibration(path)
    assert cam == Pinhole(1280, 720, K_WIDE, d)
    assert_bearings_match_cv2(cam, K_WIDE, d, fisheye=False)
    kb = dict(zip(("k2", "k3", "k4", "k5"), D_FISHEYE, strict=True))
    write_camodocal(path, "KANNALA_BRANDT", {
        "projection_parameters": kb | {"mu": fx, "mv": fy, "u0": cx, "v0": cy},
    })  # fmt: skip
    cam = read_calibration(path)
    assert cam == Fisheye(1280, 720, K_WIDE, D_FISHEYE)
    assert_bearings_match_cv2(cam, K_WIDE, D_FISHEYE, fisheye=True)
    write_camodocal(path, "MEI", {"mirror_parameters": {"xi": 1.2}})
    with pytest.raises(InputError, match=r"camodocal model_type 'MEI' is not supported \(supp"):
        read_calibration(path)
    write_camodocal(path, "KANNALA_BRANDT", {"projection_parameters": kb})
    with pytest.raises(InputError, match=r"projection_parameters has no mu$"):
        read_calibration(path)
