"""The ROS 2 wing against rosbags' Jazzy typestore: every standard definition's RIHS01
hash, and CDR bytes both ways (our encoder's bytes equal rosbags' serializer's, our
decoder reads rosbags' bytes back)."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.ros2 import cdr, topics
from topo_nav.ros2 import messages as msgs

typesys = pytest.importorskip("rosbags.typesys")
STORE = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)


def _in_store() -> list[str]:
    return [s for s in msgs.STANDARD if msgs.full_name(s) in STORE.fielddefs]


def test_every_standard_definition_hashes_as_rosbags_does():
    names = _in_store()
    assert len(names) >= 30  # all but the foxglove ones, which rosbags does not carry
    for short in names:
        assert msgs.type_hash(short) == STORE.hash_rihs01(msgs.full_name(short)), short


def _odometry():
    t = STORE.types
    stamp = t["builtin_interfaces/msg/Time"](sec=17, nanosec=250_000_000)
    header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="odom")
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=1.5, y=-2.0, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8),
    )
    cov = np.arange(36, dtype=np.float64)
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](x=0.3, y=0.0, z=0.0),
        angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=-0.5),
    )
    return t["nav_msgs/msg/Odometry"](
        header=header,
        child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov[::-1].copy()),
    )


def _camera_info():
    t = STORE.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=5), frame_id="camera_optical"
    )
    roi = t["sensor_msgs/msg/RegionOfInterest"](
        x_offset=1, y_offset=2, height=3, width=4, do_rectify=True
    )
    return t["sensor_msgs/msg/CameraInfo"](
        header=header,
        height=480,
        width=640,
        distortion_model="plumb_bob",
        d=np.array([0.1, -0.2, 0.0, 0.0, 0.01]),
        k=np.arange(9, dtype=np.float64),
        r=np.eye(3).ravel(),
        p=np.arange(12, dtype=np.float64),
        binning_x=1,
        binning_y=2,
        roi=roi,
    )


def _as_dict(msg):
    if hasattr(msg, "__dataclass_fields__"):
        return {k: _as_dict(getattr(msg, k)) for k in msg.__dataclass_fields__}
    return msg


@pytest.mark.parametrize("make", [_odometry, _camera_info])
def test_cdr_bytes_equal_rosbags_both_ways(make):
    msg = make()
    raw = bytes(STORE.serialize_cdr(msg, msg.__msgtype__))
    ours = cdr.decode(msg.__msgtype__, raw)
    assert cdr.encode(msg.__msgtype__, ours) == raw
    assert cdr.encode(msg.__msgtype__, _as_dict(msg)) == raw
    back = STORE.deserialize_cdr(cdr.encode(msg.__msgtype__, ours), msg.__msgtype__)
    assert back.header.frame_id == msg.header.frame_id
    assert back.header.stamp.nanosec == msg.header.stamp.nanosec


def test_decoded_values_and_errors():
    msg = _odometry()
    got = cdr.decode("nav_msgs/Odometry", bytes(STORE.serialize_cdr(msg, msg.__msgtype__)))
    assert got["child_frame_id"] == "base_link"
    assert got["pose"]["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8}
    assert np.array_equal(got["twist"]["covariance"], np.arange(36.0)[::-1])
    assert msgs.stamp_seconds(got["header"]) == pytest.approx(17.25)
    with pytest.raises(ValueError, match="not a little-endian CDR payload"):
        cdr.decode("geometry_msgs/Twist", b"\x00\x00\x00\x00" + bytes(48))
    with pytest.raises(ValueError, match="ends early"):
        cdr.decode("geometry_msgs/Twist", b"\x00\x01\x00\x00" + bytes(40))
    with pytest.raises(ValueError, match="not a message type name"):
        msgs.short_name("Twist")


def test_bounded_sequences_and_strings_parse():
    msgs.STANDARD["test_msgs/Bounded"] = "int32[<=3] a\nstring<=5 s\nuint8 K=1\nfloat32 f 2.5\n"
    try:
        fs = msgs.fields("test_msgs/Bounded")
        assert [(f.name, f.base, f.array, f.default, f.string_bound) for f in fs] == [
            ("a", "int32", -5, None, 0),
            ("s", "string", None, None, 5),
            ("f", "float32", None, 2.5, 0),
        ]
        data = cdr.encode("test_msgs/Bounded", {"a": [1, 2], "s": "ab"})
        back = cdr.decode("test_msgs/Bounded", data)
        assert list(back["a"]) == [1, 2] and back["s"] == "ab" and back["f"] == 2.5
        with pytest.raises(ValueError, match="at most 3 values, got 4"):
            cdr.encode("test_msgs/Bounded", {"a": [1, 2, 3, 4]})
    finally:
        del msgs.STANDARD["test_msgs/Bounded"]
        msgs.fields.cache_clear()
        msgs.definition.cache_clear()
        cdr._writer.cache_clear()


def test_topics_are_fully_qualified_and_distinct():
    names = [v for k, v in vars(topics).items() if k.startswith("TOPIC_")]
    assert len(names) == len(set(names)) >= 24
    assert all(n.startswith("/") and not n.endswith("/") for n in names)
    assert topics.TF_TOPICS == ("/tf", "/tf_static")
