"""Bags through rosbags: every container, pose message, encoding and error, on bags the
test writes with rosbags' own writers, and one ``map build --bag`` end to end."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from topo_nav.cli import main
from topo_nav.core.rotations import quaternion_xyzw_from_rpy
from topo_nav.errors import InputError
from topo_nav.io.bags import (
    BagSource,
    bag_camera,
    camera_info_fields,
    pick_camera_info_topic,
)
from topo_nav.io.sources import ImageFolderSource
from topo_nav.ros2.images import image_from_ros
from topo_nav.vision.camera import Fisheye, Pinhole

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
if "tf2_msgs/msg/TFMessage" not in ROS1.types:  # Noetic's store has no tf2_msgs
    ROS1.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
IMG = "/cam/image_raw"
T0 = 1000.0  # stamps of the bags here, seconds


def _header(ts, t: float, frame: str = "camera"):
    types = ts.types
    sec, ns = divmod(round(t * 1e9), 10**9)
    stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns)
    extra = {"seq": 0} if ts is ROS1 else {}
    return types["std_msgs/msg/Header"](**extra, stamp=stamp, frame_id=frame)


def raw_image(ts, t: float, data: np.ndarray, encoding: str, big_endian: bool = False):
    h, w = data.shape[:2]
    flat = np.ascontiguousarray(data).view(np.uint8).reshape(h, -1)
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, t),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=int(big_endian),
        step=flat.shape[1],
        data=flat.reshape(-1),
    )


def compressed(ts, t: float, bgr: np.ndarray, fmt: str = "png"):
    data = cv2.imencode(f".{fmt}", bgr)[1].reshape(-1)
    return ts.types["sensor_msgs/msg/CompressedImage"](header=_header(ts, t), format=fmt, data=data)


def _pose(ts, xyz, q):
    types = ts.types
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
        orientation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def pose_message(ts, kind: str, t: float, xyz, yaw: float):
    types = ts.types
    pose = _pose(ts, xyz, quaternion_xyzw_from_rpy(0.0, 0.0, yaw))
    cov = np.zeros(36)
    if kind == "PoseStamped":
        return types["geometry_msgs/msg/PoseStamped"](header=_header(ts, t, "map"), pose=pose)
    with_cov = types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov)
    if kind == "PoseWithCovarianceStamped":
        return types["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=_header(ts, t, "map"), pose=with_cov
        )
    vec = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = types["geometry_msgs/msg/TwistWithCovariance"](
        twist=types["geometry_msgs/msg/Twist"](linear=vec, angular=vec), covariance=cov
    )
    return types["nav_msgs/msg/Odometry"](
        header=_header(ts, t, "odom"), child_frame_id="base_link", pose=with_cov, twist=twist
    )


def tf_message(ts, t: float, transforms):
    """``transforms``: ``(parent, child, xyz, yaw)`` rows."""
    types = ts.types
    out = []
    for parent, child, xyz, yaw in transforms:
        q = quaternion_xyzw_from_rpy(0.0, 0.0, yaw)
        out.append(
            types["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, t, parent),
                child_frame_id=child,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
                    rotation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
        )
    return types["tf2_msgs/msg/TFMessage"](transforms=out)


def camera_info(ts, w=64, h=32, model="plumb_bob", d=(0.1, -0.05, 0.001, 0.002, 0.0), binning=0):
    k = np.array([50.0, 0, 31.5, 0, 51.0, 15.5, 0, 0, 1])
    ros1 = ts is ROS1
    arrays = {
        ("D" if ros1 else "d"): np.array(d, dtype=np.float64),
        ("K" if ros1 else "k"): k,
        ("R" if ros1 else "r"): np.eye(3).reshape(-1),
        ("P" if ros1 else "p"): np.zeros(12),
    }
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return ts.types["sensor_msgs/msg/CameraInfo"](
        header=_header(ts, T0),
        height=h,
        width=w,
        distortion_model=model,
        binning_x=binning,
        binning_y=binning,
        roi=roi,
        **arrays,
    )


def _stamp_ns(msg) -> int:
    header = getattr(msg, "header", None)
    if header is None:  # a TFMessage
        header = msg.transforms[0].header
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def write_bag(path: Path, kind: str, messages) -> Path:
    """Write ``(topic, message)`` pairs (``message`` built on :data:`ROS1` for ``ros1``,
    else :data:`ROS2`) as ``kind``: ``mcap``/``sqlite3`` (rosbag2 directories), ``ros1``
    (a .bag), ``split`` (a rosbag2 directory of two sqlite3 files), ``file`` (a single
    .mcap without metadata.yaml) or ``db3`` (a single sqlite3 file). Log times are the
    header stamps."""
    if kind == "split":
        half = len(messages) // 2
        a = write_bag(path, "sqlite3", messages[:half])
        b = write_bag(path.with_name(path.name + "_b"), "sqlite3", messages[half:])
        return _join_split(a, b)
    if kind in ("file", "db3"):
        storage = "mcap" if kind == "file" else "sqlite3"
        d = write_bag(path.with_name(path.name + "_dir"), storage, messages)
        suffix = ".mcap" if kind == "file" else ".db3"
        (only,) = d.glob("*" + suffix)
        out = path.with_suffix(suffix)
        shutil.move(only, out)
        shutil.rmtree(d)
        return out
    if kind == "ros1":
        path = path.with_suffix(".bag")
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    ts = ROS1 if kind == "ros1" else ROS2
    conns = {}
    with writer:
        for topic, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=ts)
            data = (ts.serialize_ros1 if kind == "ros1" else ts.serialize_cdr)(msg, msg.__msgtype__)
            writer.write(conns[topic], _stamp_ns(msg), data)
    return path


def _join_split(a: Path, b: Path) -> Path:
    """Move the storage file of bag ``b`` into bag ``a`` as its second split file."""
    from ruamel.yaml import YAML  # rosbags' own YAML library

    yaml = YAML(typ="safe")
    meta_a = yaml.load((a / "metadata.yaml").read_text())
    meta_b = yaml.load((b / "metadata.yaml").read_text())
    info_a, info_b = meta_a["rosbag2_bagfile_information"], meta_b["rosbag2_bagfile_information"]
    (file_b,) = b.glob("*.db3")
    second = a / f"{a.name}_1.db3"
    shutil.move(file_b, second)
    info_a["relative_file_paths"].append(second.name)
    info_a["files"].append({**info_b["files"][0], "path": second.name})
    info_a["message_count"] += info_b["message_count"]
    end = info_b["starting_time"]["nanoseconds_since_epoch"] + info_b["duration"]["nanoseconds"]
    start = info_a["starting_time"]["nanoseconds_since_epoch"]
    info_a["duration"]["nanoseconds"] = end - start
    counts = {t["topic_metadata"]["name"]: t for t in info_a["topics_with_message_count"]}
    for t in info_b["topics_with_message_count"]:
        name = t["topic_metadata"]["name"]
        if name in counts:
            counts[name]["message_count"] += t["message_count"]
        else:
            info_a["topics_with_message_count"].append(t)
    with open(a / "metadata.yaml", "w") as f:
        yaml.dump(meta_a, f)
    shutil.rmtree(b)
    return a


def _frame_image(i: int) -> np.ndarray:
    """A 16x24 BGR image whose pixels encode ``i`` (lossless formats give it back)."""
    img = np.zeros((16, 24, 3), np.uint8)
    img[..., 0] = 10 * i
    img[..., 1] = np.arange(24, dtype=np.uint8)[None, :] * 5
    img[..., 2] = np.arange(16, dtype=np.uint8)[:, None] * 7
    return img


def _sequence(ts, n: int = 6, pose_kind: str | None = "PoseStamped"):
    """``n`` images at ``T0 + 0.1 i`` (bgr8) with poses at ``T0 + 0.2 j`` along x."""
    msgs = []
    for i in range(n):
        msgs.append((IMG, raw_image(ts, T0 + 0.1 * i, _frame_image(i), "bgr8")))
        if pose_kind and i % 2 == 0:
            t = T0 + 0.1 * i
            msgs.append(("/pose", pose_message(ts, pose_kind, t, (t - T0, 0.0, 0.5), 0.2 * i)))
    return msgs


# -- containers ------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "split", "ros1", "file", "db3"])
def test_every_container_gives_the_same_frames_and_poses(tmp_path, kind):
    ts = ROS1 if kind == "ros1" else ROS2
    bag = write_bag(tmp_path / "bag", kind, _sequence(ts))
    if kind == "split":
        assert len(list(bag.glob("*.db3"))) == 2
    src = BagSource(bag, IMG, pose_topic="/pose")
    frames = list(src)
    # The last image (T0 + 0.5) lies 0.1 s after the last pose (T0 + 0.4): still kept.
    assert len(src) == len(frames) == 6 and src.skipped == 0
    assert [f.index for f in frames] == list(range(6))
    assert [f.stamp for f in frames] == pytest.approx([T0 + 0.1 * i for i in range(6)])
    for i, f in enumerate(frames):
        assert np.array_equal(f.image_bgr, _frame_image(i))
        assert f.name == f"{IMG}#{i}" and f.odometry == f.pose
    # Poses every 0.2 s along x with yaw 0.2 i; odd images lie half way between two.
    xs = [f.pose[0] for f in frames]
    assert xs == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.4], abs=1e-9)
    assert [f.pose[3] for f in frames] == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8, 0.8], abs=1e-9)
    assert all(f.pose[2] == pytest.approx(0.5) for f in frames)


def test_no_pose_topic_gives_frames_without_poses(tmp_path):
    bag = write_bag(tmp_path / "bag", "mcap", _sequence(ROS2, 3, pose_kind=None))
    frames = list(BagSource(bag, IMG))
    assert len(frames) == 3 and all(f.pose is None for f in frames)


# -- poses -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["PoseStamped", "PoseWithCovarianceStamped", "Odometry"])
def test_each_pose_message_kind_is_interpolated(tmp_path, kind):
    msgs = [(IMG, raw_image(ROS2, T0 + 0.25, _frame_image(0), "bgr8"))]
    msgs.append(("/p", pose_message(ROS2, kind, T0, (0.0, 0.0, 0.0), 0.0)))
    msgs.append(("/p", pose_message(ROS2, kind, T0 + 1.0, (4.0, -2.0, 1.0), 1.0)))
    (frame,) = list(BagSource(write_bag(tmp_path / "b", "mcap", msgs), IMG, pose_topic="/p"))
    # A quarter of the way: linear in position, slerp in yaw.
    assert frame.pose == pytest.approx((1.0, -0.5, 0.25, 0.25), abs=1e-9)


def test_slerp_takes_the_short_way_across_pi(tmp_path):
    msgs = [(IMG, raw_image(ROS2, T0 + 0.5, _frame_image(0), "bgr8"))]
    msgs.append(("/p", pose_message(ROS2, "PoseStamped", T0, (0, 0, 0), math.pi - 0.1)))
    msgs.append(("/p", pose_message(ROS2, "PoseStamped", T0 + 1, (0, 0, 0), -math.pi + 0.1)))
    (frame,) = list(BagSource(write_bag(tmp_path / "b", "mcap", msgs), IMG, pose_topic="/p"))
    assert abs(abs(frame.pose[3]) - math.pi) < 1e-9  # not 0, which lerping the angle gives


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
def test_tf_chain_through_static_and_moving_frames(tmp_path, kind):
    """map -> odom (moving), odom -> base_link (moving), base_link -> camera (static)."""
    ts = ROS1 if kind == "ros1" else ROS2
    msgs = [
        ("/tf_static", tf_message(ts, T0, [("base_link", "/camera", (0.2, 0.0, 0.3), 0.0)])),
    ]
    for j in range(3):
        t = T0 + j
        rows = [("map", "odom", (1.0, 0.0, 0.0), math.pi / 2), ("odom", "base_link", (j, 0, 0), 0)]
        msgs.append(("/tf", tf_message(ts, t, rows)))
    for t in (T0 + 0.5, T0 + 1.5, T0 + 9.0):  # the last lies outside the transforms
        msgs.append((IMG, raw_image(ts, t, _frame_image(1), "bgr8")))
    bag = write_bag(tmp_path / "b", kind, msgs)
    src = BagSource(bag, IMG, tf_frames=("map", "camera"))
    frames = list(src)
    assert len(src) == len(frames) == 2 and src.skipped == 1
    # base_link at x = 0.5 in odom, camera 0.2 ahead: x = 0.7 in odom, rotated 90 deg.
    assert frames[0].pose == pytest.approx((1.0, 0.7, 0.3, math.pi / 2), abs=1e-9)
    assert frames[1].pose == pytest.approx((1.0, 1.7, 0.3, math.pi / 2), abs=1e-9)
    assert [f.index for f in frames] == [0, 1] and frames[1].name == f"{IMG}#1"
    # The inverse chain: odom in camera.
    (back, _) = list(BagSource(bag, IMG, tf_frames=("camera", "odom")))
    assert back.pose == pytest.approx((-0.7, 0.0, -0.3, 0.0), abs=1e-9)
    with pytest.raises(InputError, match=r"no frame 'world' in /tf \(frames: base_link, camera"):
        BagSource(bag, IMG, tf_frames=("world", "camera"))


def test_no_poses_overlapping_is_one_line_error(tmp_path):
    msgs = [(IMG, raw_image(ROS2, T0 + 50 + i, _frame_image(i), "bgr8")) for i in range(3)]
    msgs += [("/p", pose_message(ROS2, "Odometry", T0 + j, (j, 0, 0), 0)) for j in range(3)]
    bag = write_bag(tmp_path / "b", "mcap", msgs)
    with pytest.raises(InputError, match=r"no image of /cam/image_raw lies within the poses") as e:
        BagSource(bag, IMG, pose_topic="/p")
    assert "images 1050.000..1052.000 s, poses 1000.000..1002.000 s" in str(e.value)
    assert "\n" not in str(e.value)


def test_tum_groundtruth_for_an_image_folder(tmp_path):
    folder = tmp_path / "rgb"
    folder.mkdir()
    for i, t in enumerate((1305031102.175304, 1305031102.211214, 1305031109.0)):
        cv2.imwrite(str(folder / f"{t:.6f}.png"), _frame_image(i))
    gt = tmp_path / "groundtruth.txt"
    q0, q1 = quaternion_xyzw_from_rpy(0, 0, 0.0), quaternion_xyzw_from_rpy(0, 0, 0.5)
    gt.write_text(
        "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n"
        f"1305031102.1500 1.0 2.0 1.5 {' '.join(map(str, q0))}\n"
        f"1305031102.2500 2.0 2.0 1.5 {' '.join(map(str, q1))}\n"
    )
    src = ImageFolderSource(folder, gt)
    frames = list(src)
    assert len(src) == 2 and src.skipped == 1  # the third lies 6.7 s after the last pose
    assert frames[0].stamp == pytest.approx(1305031102.175304)
    f = (1305031102.175304 - 1305031102.15) / 0.1
    assert frames[0].pose == pytest.approx((1.0 + f, 2.0, 1.5, 0.5 * f), abs=1e-6)
    assert np.array_equal(frames[1].image_bgr, _frame_image(1))
    cv2.imwrite(str(folder / "not-a-stamp.png"), _frame_image(0))
    with pytest.raises(InputError, match=r"not-a-stamp\.png is not named by its stamp"):
        ImageFolderSource(folder, gt)


# -- calibration -----------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
def test_camera_info_from_the_bag(tmp_path, kind):
    ts = ROS1 if kind == "ros1" else ROS2
    msgs = [("/cam/camera_info", camera_info(ts)), *_sequence(ts, 2, None)]
    bag = write_bag(tmp_path / "b", kind, msgs)
    assert pick_camera_info_topic(bag, IMG) == "/cam/camera_info"
    cam = bag_camera(bag, "/cam/camera_info")
    assert isinstance(cam, Pinhole) and (cam.width, cam.height) == (64, 32)
    assert np.allclose(cam.K, [[50, 0, 31.5], [0, 51, 15.5], [0, 0, 1]])
    assert np.allclose(cam.D, [0.1, -0.05, 0.001, 0.002, 0.0])
    fields = camera_info_fields(camera_info(ts, model="plumb_bob"))
    assert fields["distortion_model"] == "plumb_bob" and fields["width"] == 64


def test_camera_info_models_beyond_plumb_bob(tmp_path):
    rational = (0.1, -0.05, 0.001, 0.002, 0.01, 0.02, -0.01, 0.003)
    msgs = [
        ("/rp/camera_info", camera_info(ROS2, model="rational_polynomial", d=rational)),
        ("/eq/camera_info", camera_info(ROS2, model="equidistant", d=(0.01, -0.02, 0.003, 0.0))),
        ("/bin/camera_info", camera_info(ROS2, binning=2)),
    ]
    bag = write_bag(tmp_path / "b", "mcap", msgs)
    rp = bag_camera(bag, "/rp/camera_info")
    assert isinstance(rp, Pinhole) and np.allclose(rp.D, rational)
    eq = bag_camera(bag, "/eq/camera_info")
    assert isinstance(eq, Fisheye) and np.allclose(eq.D, [0.01, -0.02, 0.003, 0.0])
    with pytest.raises(InputError, match=r"/bin/camera_info: binning_x is 2"):
        bag_camera(bag, "/bin/camera_info")


def test_camera_info_errors(tmp_path):
    msgs = [("/a/camera_info", camera_info(ROS2, w=0, h=0)), ("/b/camera_info", camera_info(ROS2))]
    bag = write_bag(tmp_path / "b", "mcap", [*msgs, *_sequence(ROS2, 1, None)])
    with pytest.raises(InputError, match="uncalibrated CameraInfo"):
        bag_camera(bag, "/a/camera_info")
    with pytest.raises(InputError, match=r"2 CameraInfo topics .*--camera-info-topic"):
        pick_camera_info_topic(bag, IMG)
    assert pick_camera_info_topic(bag, "/b/image") == "/b/camera_info"
    with pytest.raises(InputError, match=r"topic '/cam/image_raw' is sensor_msgs/msg/Image, not "):
        bag_camera(bag, IMG)


# -- encodings -------------------------------------------------------------------------


def _decode(msg, where="t#0"):
    return image_from_ros(msg, msg.__msgtype__, where)


@pytest.mark.parametrize("fmt", ["png", "jpg"])
def test_compressed_png_and_jpeg(fmt):
    img = _frame_image(3)
    out = _decode(compressed(ROS2, T0, img, fmt))
    if fmt == "png":
        assert np.array_equal(out, img)
    else:
        assert np.abs(out.astype(int) - img).mean() < 3


def test_raw_8bit_encodings_round_trip():
    img = _frame_image(5)
    rgb = img[..., ::-1]
    assert np.array_equal(_decode(raw_image(ROS2, T0, img, "bgr8")), img)
    assert np.array_equal(_decode(raw_image(ROS2, T0, rgb, "rgb8")), img)
    rgba = np.dstack([rgb, np.full(img.shape[:2], 7, np.uint8)])
    assert np.array_equal(_decode(raw_image(ROS2, T0, rgba, "rgba8")), img)
    grey = img[..., 1]
    assert np.array_equal(_decode(raw_image(ROS2, T0, grey, "mono8")), np.dstack([grey] * 3))


@pytest.mark.parametrize("big_endian", [False, True])
def test_mono16_scales_to_8_bit(big_endian):
    values = np.tile(np.array([[0, 257, 4660, 65535]], dtype=np.uint16), (16, 4))  # 16x16
    data = values.astype(">u2" if big_endian else "<u2")
    out = _decode(raw_image(ROS2, T0, data, "mono16", big_endian=big_endian))
    assert out.shape == (16, 16, 3)
    assert out[0, :4, 0].tolist() == [0, 1, 18, 255]  # v * 255 / 65535, rounded
    assert np.array_equal(out[..., 0], out[..., 2])


BAYER = {  # the colour at (row, col) of each 2x2 cell, as BGR channel indices
    "bayer_rggb8": ((2, 1), (1, 0)),
    "bayer_bggr8": ((0, 1), (1, 2)),
    "bayer_gbrg8": ((1, 0), (2, 1)),
    "bayer_grbg8": ((1, 2), (0, 1)),
}


@pytest.mark.parametrize("encoding", sorted(BAYER))
def test_bayer_demosaics_to_the_right_colour(encoding):
    bgr = np.array([30, 120, 220], np.uint8)
    mosaic = np.zeros((16, 16), np.uint8)
    for r in range(2):
        for c in range(2):
            mosaic[r::2, c::2] = bgr[BAYER[encoding][r][c]]
    out = _decode(raw_image(ROS2, T0, mosaic, encoding))
    inner = out[2:-2, 2:-2].reshape(-1, 3).astype(int)
    assert np.abs(inner - bgr.astype(int)).max() <= 2  # a wrong pattern swaps red and blue


def _yuv_to_bgr(y: float, u: float, v: float) -> np.ndarray:
    """BT.601 limited range, as OpenCV's YUV 4:2:2 conversions use."""
    c, d, e = 1.164 * (y - 16), u - 128, v - 128
    return np.clip([c + 2.018 * d, c - 0.391 * d - 0.813 * e, c + 1.596 * e], 0, 255)


@pytest.mark.parametrize("encoding", ["yuv422", "uyvy", "yuv422_yuy2"])
def test_yuv422_byte_orders(encoding):
    y0, y1, u, v = 60, 200, 100, 170
    pair = [u, y0, v, y1] if encoding in ("yuv422", "uyvy") else [y0, u, y1, v]
    data = np.tile(np.array(pair, np.uint8), (16, 8)).reshape(16, 16, 2)
    out = _decode(raw_image(ROS2, T0, data, encoding)).astype(float)
    assert out.shape == (16, 16, 3)
    assert np.abs(out[:, 0::2] - _yuv_to_bgr(y0, u, v)).max() <= 3
    assert np.abs(out[:, 1::2] - _yuv_to_bgr(y1, u, v)).max() <= 3


def test_unknown_encoding_and_short_data_are_one_line_errors():
    msg = raw_image(ROS2, T0, np.zeros((2, 2, 3), np.float32).view(np.uint8), "32FC3")
    with pytest.raises(InputError, match=r"t#0: image encoding '32FC3' is not supported \(mono8"):
        _decode(msg)
    short = raw_image(ROS2, T0, np.zeros((16, 16), np.uint8), "bgr8")
    with pytest.raises(InputError, match=r"16x16 bgr8 image data holds 256 bytes, expected"):
        _decode(short)


# -- errors ----------------------------------------------------------------------------


def test_topic_errors_name_what_is_there(tmp_path):
    bag = write_bag(tmp_path / "b", "sqlite3", _sequence(ROS2, 2))
    with pytest.raises(InputError, match=r"no topic '/nope' \(topics: /cam/image_raw, /pose\)"):
        BagSource(bag, "/nope")
    with pytest.raises(InputError, match=r"topic '/pose' is geometry_msgs/msg/PoseStamped, not an"):
        BagSource(bag, "/pose")
    with pytest.raises(InputError, match=r"topic '/cam/image_raw' is sensor_msgs/msg/Image, not a"):
        BagSource(bag, IMG, pose_topic=IMG)
    with pytest.raises(InputError, match=r"missing: no such bag"):
        BagSource(tmp_path / "missing", IMG)
    (tmp_path / "plain").mkdir()
    with pytest.raises(InputError, match=r"without metadata\.yaml is not a rosbag2 bag"):
        BagSource(tmp_path / "plain", IMG)
    with pytest.raises(InputError, match="no such ROS 1 bag"):
        BagSource(tmp_path / "x.bag", IMG)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    with pytest.raises(InputError, match=r"junk\.bag: not a readable ROS 1 bag"):
        BagSource(junk, IMG)
    (db3,) = bag.glob("*.db3")
    db3.write_bytes(db3.read_bytes()[:3000])
    with pytest.raises(InputError, match=r"b: not a readable rosbag2 directory \(.*malformed"):
        BagSource(bag, IMG)
    cut = write_bag(tmp_path / "c", "file", _sequence(ROS2))
    data = cut.read_bytes()
    cut.write_bytes(data[:1000] + bytes(2000) + data[3000:])  # the reader stops, silently
    with pytest.raises(InputError, match=r"c\.mcap: truncated or corrupt bag \(read 1 of the 6"):
        list(BagSource(cut, IMG))
    with pytest.raises(InputError, match=r"c\.mcap: truncated or corrupt bag \(read 1 of the 6"):
        BagSource(cut, IMG, pose_topic="/pose")
    # A recording stopped before it closed its file: no closing index; the error says so.
    short = write_bag(tmp_path / "s", "file", _sequence(ROS2))
    short.write_bytes(short.read_bytes()[: len(data) // 2])
    with pytest.raises(InputError, match=r"s\.mcap: not a readable MCAP file .*ends early.*"
                       r"`mcap recover IN\.mcap -o OUT\.mcap`"):  # fmt: skip
        BagSource(short, IMG)


# -- end to end ------------------------------------------------------------------------


def test_map_build_from_a_bag_of_rendered_images(tmp_path, capsys):
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.source import SimSource
    from topo_nav.vision.camera import Equirectangular

    sim = list(SimSource(make_world("room"), Equirectangular(64, 32), step=0.5, seed=1))[:8]
    msgs = []
    for f in sim:
        t = T0 + f.stamp
        msgs.append(("/camera/image/compressed", compressed(ROS2, t, f.image_bgr, "png")))
        msgs.append(("/odom", pose_message(ROS2, "Odometry", t, f.pose[:3], f.pose[3])))
    msgs.append(("/camera/camera_info", camera_info(ROS2)))
    bag = write_bag(tmp_path / "teach", "mcap", msgs)
    out = tmp_path / "map"
    argv = ["map", "build", "--bag", str(bag), "--topic", "/camera/image/compressed"]
    argv += ["--pose-topic", "/odom", "--camera", "none", "--out", str(out), "--no-log", "--json"]
    assert main(argv) == 0
    built = json.loads(capsys.readouterr().out)
    assert built["frames"] == 8 and built["skipped_without_pose"] == 0
    assert main(["map", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["nodes"] == built["nodes"] >= 2
    stamps = sorted(info["node_sources"].values())
    assert all(any(abs(s - (T0 + f.stamp)) < 1e-6 for f in sim) for s in stamps)
    for n, (x, y, *_) in info["node_poses"].items():
        t = info["node_sources"][n] - T0
        frame = min(sim, key=lambda f: abs(f.stamp - t))
        assert (x, y) == pytest.approx(frame.pose[:2], abs=1e-6)
    # --mcap is the same flag.
    assert main([*argv[:2], "--mcap", *argv[3:], "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["nodes"] == built["nodes"]


def test_map_build_bare_camera_name_takes_the_bags_image_size(tmp_path, capsys):
    """``--camera equirect`` without a size: the bag's first image's (here 256 x 128, where
    the name alone means 512 x 256, whose camera every frame would miss)."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.source import SimSource
    from topo_nav.vision.camera import Equirectangular

    sim = list(SimSource(make_world("room"), Equirectangular(256, 128), step=0.5, seed=1))[:4]
    msgs = [("/camera/image", compressed(ROS2, T0 + f.stamp, f.image_bgr)) for f in sim]
    bag = write_bag(tmp_path / "teach", "mcap", msgs)
    out = tmp_path / "map"
    argv = ["map", "build", "--bag", str(bag), "--topic", "/camera/image", "--out", str(out)]
    assert main([*argv, "--camera", "equirect", "--features", "200", "--no-log", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 4
    assert main(["map", "info", str(out), "--json"]) == 0
    camera = json.loads(capsys.readouterr().out)["camera"]
    assert (camera["model"], camera["width"], camera["height"]) == ("equirectangular", 256, 128)


def test_map_build_takes_the_camera_from_the_bags_camera_info(tmp_path, capsys):
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.source import SimSource

    info = camera_info(ROS2, 160, 120, d=())
    info.k[:] = [80.0, 0, 79.5, 0, 80.0, 59.5, 0, 0, 1]
    cam = Pinhole(160, 120, info.k.reshape(3, 3), [])
    sim = list(SimSource(make_world("room"), cam, step=0.5, seed=1))[:6]
    msgs = [("/camera/camera_info", info)]
    msgs += [("/camera/image", compressed(ROS2, T0 + f.stamp, f.image_bgr)) for f in sim]
    bag = write_bag(tmp_path / "teach", "sqlite3", msgs)
    out = tmp_path / "map"
    argv = ["map", "build", "--bag", str(bag), "--topic", "/camera/image", "--out", str(out)]
    assert main([*argv, "--features", "200", "--no-log", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["nodes"] >= 1
    assert main(["map", "info", str(out), "--json"]) == 0
    camera = json.loads(capsys.readouterr().out)["camera"]
    assert camera["model"] == "pinhole" and camera["width"] == 160
    assert np.allclose(camera["camera_matrix"], cam.K)


def test_map_build_bag_flag_errors(tmp_path, capsys):
    bag = write_bag(tmp_path / "b", "mcap", _sequence(ROS2, 2))
    base = ["map", "build", "--bag", str(bag), "--out", str(tmp_path / "m"), "--no-log"]
    cases = [
        ([*base, "--topic", "/nope"], "no topic '/nope' (topics: /cam/image_raw, /pose)"),
        ([*base, "--topic", "/pose", "--camera", "none"], "not an image topic"),
        ([*base, "--topic", IMG], "has no sensor_msgs/CameraInfo topic"),
        ([*base, "--topic", IMG, "--tf-frames", "map"], "--tf-frames must be PARENT,CHILD"),
        ([*base, "--topic", IMG, "--tf-frames", "map,cam", "--camera", "none"], "no /tf or"),
        ([*base, "--topic", IMG, "--pose-topic", "/pose", "--tf-frames", "a,b"], "give one"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
