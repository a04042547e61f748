"""REP-103/105 frames in bags: a camera's optical frame (z forward, x right, y down)
gives the body's heading, found from its rotation whatever its name; odom,base_link
with the camera's static transform gives the same headings. Bags built here."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.test_bags import IMG, ROS2, T0, _header, compressed, raw_image, write_bag
from topo_nav.cli import main
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.io._tf_chain import heading, is_optical
from topo_nav.io.bags import BagSource

#: REP-103: the optical frame's axes in the body frame (columns x right, y down, z forward).
OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
MOUNT = (0.1, 0.0, 0.3)  # the camera 10 cm ahead of base_link, 30 cm up


def _quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """xyzw of a rotation matrix (Shepperd's method, w >= 0 branch is enough here)."""
    w = math.sqrt(max(0.0, 1.0 + np.trace(r))) / 2
    if w > 1e-6:
        x, y, z = (
            (r[2, 1] - r[1, 2]) / (4 * w),
            (r[0, 2] - r[2, 0]) / (4 * w),
            (r[1, 0] - r[0, 1]) / (4 * w),
        )
        return x, y, z, w
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = math.sqrt(max(0.0, 1.0 + r[i, i] - r[j, j] - r[k, k])) / 2
    q[j] = (r[j, i] + r[i, j]) / (4 * q[i])
    q[k] = (r[k, i] + r[i, k]) / (4 * q[i])
    q[3] = (r[k, j] - r[j, k]) / (4 * q[i])
    return tuple(q)


def _tf(t: float, parent: str, child: str, xyz, r: np.ndarray):
    types = ROS2.types
    x, y, z, w = _quaternion(r)
    return types["geometry_msgs/msg/TransformStamped"](
        header=_header(ROS2, t, parent),
        child_frame_id=child,
        transform=types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        ),
    )


def _drive(t: float) -> tuple[float, float, float]:
    """The base's true pose at ``t`` s: an arc, heading from 0.3 rad on."""
    yaw = 0.3 + 0.4 * t
    return math.cos(yaw) + 0.2 * t, math.sin(yaw), yaw


def _bag(tmp_path, camera: str = "camera_optical", pitch: float = 0.0, images=None):
    """odom -> base_link moving, base_link -> ``camera`` static (optical, pitched down by
    ``pitch`` rad); images stamped between the transforms."""
    tfm = ROS2.types["tf2_msgs/msg/TFMessage"]
    mount = rotation_from_rpy(0.0, pitch, 0.0) @ OPTICAL
    msgs = [("/tf_static", tfm(transforms=[_tf(T0, "base_link", camera, MOUNT, mount)]))]
    for j in range(41):
        t = 0.1 * j
        x, y, yaw = _drive(t)
        body = rotation_from_rpy(0.0, 0.0, yaw)
        msgs.append(("/tf", tfm(transforms=[_tf(T0 + t, "odom", "base_link", (x, y, 0.0), body)])))
    stamps = [0.25 + 0.5 * i for i in range(7)]
    for i, t in enumerate(stamps):
        img = np.full((32, 64, 3), 40 * i % 256, np.uint8) if images is None else images[i]
        msgs.append((IMG, raw_image(ROS2, T0 + t, img, "bgr8")))
    return write_bag(tmp_path / "b", "mcap", sorted(msgs, key=lambda m: _stamp(m[1]))), stamps


def _stamp(msg) -> float:
    h = msg.header if hasattr(msg, "header") else msg.transforms[0].header
    return h.stamp.sec + 1e-9 * h.stamp.nanosec


def test_the_optical_frame_is_found_from_its_rotation():
    body = np.stack([rotation_from_rpy(0.0, 0.0, a) for a in (0.0, 1.0, -2.5)])
    optical = body @ OPTICAL
    assert not is_optical(body) and is_optical(optical)
    assert heading(optical) == pytest.approx([0.0, 1.0, -2.5])
    assert heading(body) == pytest.approx([0.0, 1.0, -2.5])
    pitched = body @ rotation_from_rpy(0.0, 0.5, 0.0) @ OPTICAL  # looking 29 deg down
    assert is_optical(pitched) and heading(pitched) == pytest.approx([0.0, 1.0, -2.5])
    rolled = body @ rotation_from_rpy(0.2, 0.0, 0.0)  # a body frame on a slope
    assert not is_optical(rolled) and heading(rolled) == pytest.approx([0.0, 1.0, -2.5], abs=0.05)


@pytest.mark.parametrize(("camera", "pitch"), [("camera_optical", 0.0), ("cam", 0.35)])
def test_optical_child_and_base_link_give_the_true_heading(tmp_path, camera, pitch):
    """Whatever the camera frame is called and however it is pitched, its heading is the
    body's; odom,base_link gives the same headings, 10 cm behind the camera."""
    bag, stamps = _bag(tmp_path, camera, pitch)
    cam = [f.pose for f in BagSource(bag, IMG, tf_frames=("odom", camera))]
    base = [f.pose for f in BagSource(bag, IMG, tf_frames=("odom", "base_link"))]
    assert len(cam) == len(base) == len(stamps)
    for t, c, b in zip(stamps, cam, base, strict=True):
        yaw = _drive(t)[2]  # the images lie between transforms 0.1 s apart: slerp is exact
        assert math.remainder(c[3] - yaw, math.tau) == pytest.approx(0.0, abs=1e-3)
        assert math.remainder(b[3] - yaw, math.tau) == pytest.approx(0.0, abs=1e-3)
        ahead = np.array([math.cos(b[3]), math.sin(b[3])]) * MOUNT[0]
        assert np.array(c[:2]) == pytest.approx(np.array(b[:2]) + ahead, abs=1e-6)
        assert (c[2], b[2]) == pytest.approx((MOUNT[2], 0.0))


def test_map_build_from_an_optical_frame_bag_has_true_headings(tmp_path, capsys):
    """The issue's case: map build --bag --tf-frames odom,camera_optical; node yaw minus
    true heading was -90 deg at every node."""
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 256, (32, 64, 3), dtype=np.uint8) for _ in range(7)]
    bag, stamps = _bag(tmp_path, images=images)
    out = tmp_path / "map"
    argv = ["map", "build", "--bag", str(bag), "--topic", IMG, "--tf-frames", "odom,camera_optical"]
    assert main([*argv, "--camera", "none", "--out", str(out), "--no-log", "--json"]) == 0
    capsys.readouterr()
    assert main(["map", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["nodes"] >= 2
    for n, pose in info["node_poses"].items():
        t = info["node_sources"][n] - T0
        assert min(abs(t - s) for s in stamps) < 1e-6
        err = math.remainder(pose[3] - _drive(t)[2], math.tau)
        assert abs(err) < 1e-3, (n, math.degrees(err))


def test_compressed_frames_work_the_same(tmp_path):
    tfm = ROS2.types["tf2_msgs/msg/TFMessage"]
    msgs = [("/tf_static", tfm(transforms=[_tf(T0, "base_link", "c", MOUNT, OPTICAL)]))]
    for j in range(3):
        body = rotation_from_rpy(0.0, 0.0, 1.2)
        msgs.append(("/tf", tfm(transforms=[_tf(T0 + j, "odom", "base_link", (j, 0, 0), body)])))
    msgs.append(("/cam/c", compressed(ROS2, T0 + 1.0, np.zeros((16, 16, 3), np.uint8))))
    bag = write_bag(tmp_path / "c", "mcap", sorted(msgs, key=lambda m: _stamp(m[1])))
    (frame,) = list(BagSource(bag, "/cam/c", tf_frames=("odom", "c")))
    assert frame.pose[3] == pytest.approx(1.2)
