"""The rmw_zenoh mapping against the examples of rmw_zenoh's docs/design.md and known
type hashes (REP 2016) of the standard messages."""

from __future__ import annotations

import struct

import pytest

from topo_nav.errors import InputError
from topo_nav.io.rmw_zenoh import parse_endpoint, session_config
from topo_nav.ros2 import cdr
from topo_nav.ros2 import messages as msgs
from topo_nav.ros2.zenoh_keys import (
    Attachment,
    QoS,
    dds_type_name,
    entity_token,
    make_gid,
    node_token,
    parse_topic_keyexpr,
    publisher_tokens,
    token_owner,
    topic_keyexpr,
)

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"

# Published hashes of the Jazzy message definitions (the String one is the design
# document's; the others appear verbatim in several independent rmw_zenoh clients).
KNOWN = {
    "std_msgs/msg/String": STRING_HASH,
    "geometry_msgs/msg/Twist": "9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "sensor_msgs/msg/Image": "d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "sensor_msgs/msg/CompressedImage": (
        "15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"
    ),
    "nav_msgs/msg/Odometry": "3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}


@pytest.mark.parametrize("name", sorted(KNOWN))
def test_type_hash_matches_the_published_value(name):
    want = KNOWN[name]
    assert msgs.type_hash(name) == (want if want.startswith("RIHS01_") else "RIHS01_" + want)


def test_camera_info_hash_has_fixed_arrays_and_a_nested_type():
    desc = msgs.type_description("sensor_msgs/CameraInfo")
    types = {f["name"]: f["type"] for f in desc["type_description"]["fields"]}
    assert types["k"] == {
        "type_id": 11 + 48,
        "capacity": 9,
        "string_capacity": 0,
        "nested_type_name": "",
    }
    assert types["d"]["type_id"] == 11 + 144 and types["d"]["capacity"] == 0
    assert types["roi"]["nested_type_name"] == "sensor_msgs/msg/RegionOfInterest"
    refs = [r["type_name"] for r in desc["referenced_type_descriptions"]]
    assert (
        refs
        == sorted(refs)
        == [
            "builtin_interfaces/msg/Time",
            "sensor_msgs/msg/RegionOfInterest",
            "std_msgs/msg/Header",
        ]
    )
    assert msgs.type_hash("sensor_msgs/CameraInfo").startswith("RIHS01_b3dfd68ff46c9d56")


def test_topic_key_expressions_of_the_design_document():
    assert topic_keyexpr("chatter", "std_msgs/msg/String") == (
        f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    assert topic_keyexpr("/robot1/chatter", "std_msgs/String") == (
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    key = topic_keyexpr("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", 2, "*")
    assert key == "2/camera/image/compressed/sensor_msgs::msg::dds_::CompressedImage_/*"
    assert parse_topic_keyexpr(topic_keyexpr("/a/b", "geometry_msgs/msg/Twist", 7)) == (
        7,
        "/a/b",
        "geometry_msgs/msg/Twist",
        "RIHS01_" + KNOWN["geometry_msgs/msg/Twist"],
    )
    assert dds_type_name("sensor_msgs/Image") == "sensor_msgs::msg::dds_::Image_"


@pytest.mark.parametrize("topic", ["", "/", "a//b", "/a/", "1abc", "/a b"])
def test_bad_topic_names_are_refused(topic):
    with pytest.raises(InputError, match="topic"):
        topic_keyexpr(topic, "std_msgs/String")


def test_bad_domain_is_refused():
    with pytest.raises(InputError, match="domain"):
        topic_keyexpr("/x", "std_msgs/String", 300)


def test_liveliness_tokens_of_the_design_document():
    zid = "aac3178e146ba6f1fc6e6a4085e77f21"
    assert node_token(2, zid, 0, "listener") == f"@ros2_lv/2/{zid}/0/0/NN/%/%/listener"
    sub = entity_token("MS", 2, zid, 0, 10, "listener", "/chatter", "std_msgs/msg/String")
    assert sub == (
        f"@ros2_lv/2/{zid}/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
        f"{STRING_HASH}/::,10:,:,:,,"
    )
    zid2 = "8b20917502ee955ac4476e0266340d5c"
    pub = entity_token("MP", 2, zid2, 0, 10, "talker", "chatter", "std_msgs/String", QoS(depth=7))
    assert pub.endswith(
        f"/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
    )
    assert QoS(depth=5, reliability=2, durability=2, history=1).keyexpr() == "2:2:1,5:,:,:,,"
    with pytest.raises(ValueError, match="reliability"):
        QoS(reliability=3)


def test_a_publishers_token_names_its_session_and_node_and_the_watch_matches_it():
    zid = "8b20917502ee955ac4476e0266340d5c"
    twist = "geometry_msgs/msg/Twist"
    pub = entity_token("MP", 0, zid, 0, 3, "teleop", "/cmd_vel", twist, namespace="/r1")
    assert token_owner(pub) == (zid, "/r1/teleop")
    assert token_owner(node_token(0, zid, 0, "talker")) == (zid, "/talker")
    with pytest.raises(ValueError, match="not an rmw_zenoh liveliness token"):
        token_owner("0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_x")
    zenoh = pytest.importorskip("zenoh")
    watch = zenoh.KeyExpr(publisher_tokens(0, "cmd_vel", twist))
    humble = entity_token("MP", 0, zid, 0, 3, "teleop", "/cmd_vel", twist, distro="humble")
    assert watch.intersects(zenoh.KeyExpr(pub)) and watch.intersects(zenoh.KeyExpr(humble))
    sub = entity_token("MS", 0, zid, 0, 4, "base", "/cmd_vel", twist)
    other = entity_token("MP", 0, zid, 0, 5, "teleop", "/cmd_vel_nav", twist)
    elsewhere = entity_token("MP", 1, zid, 0, 3, "teleop", "/cmd_vel", twist)
    assert not any(watch.intersects(zenoh.KeyExpr(k)) for k in (sub, other, elsewhere))


def test_gid_is_xxh3_128_of_the_liveliness_key_low_half_first():
    # XXH3-128 (seed 0) of the empty input is 99aa06d3014798d8 6001c324468d497f
    # (xxHash's published test vector); rmw_zenoh copies the low 64 bits, then the
    # high 64, each in the host's (little-endian) order.
    assert make_gid("") == bytes.fromhex("7f498d4624c30160d8984701d306aa99")
    key = entity_token("MP", 0, "abc", 0, 3, "talker", "/chatter", "std_msgs/String")
    xxhash = pytest.importorskip("xxhash")
    digest = xxhash.xxh3_128_digest(key.encode())  # canonical: high half first, big-endian
    assert make_gid(key) == digest[8:][::-1] + digest[:8][::-1]
    assert make_gid(key) != make_gid(key.replace("/3/", "/4/"))


def test_humble_keys_carry_no_type_hash():
    key = topic_keyexpr("/cmd_vel", "geometry_msgs/Twist", distro="humble")
    assert key == "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    assert topic_keyexpr("/cmd_vel", "geometry_msgs/Twist", distro="rolling") == topic_keyexpr(
        "/cmd_vel", "geometry_msgs/Twist"
    )
    token = entity_token(
        "MP", 0, "z", 0, 1, "n", "/cmd_vel", "geometry_msgs/Twist", distro="humble"
    )
    assert token.endswith("/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported/::,10:,:,:,,")
    with pytest.raises(InputError, match="ros-distro must be one of jazzy, rolling, humble"):
        topic_keyexpr("/cmd_vel", "geometry_msgs/Twist", distro="iron")


def test_attachment_layout_is_sequence_stamp_gid_length_gid():
    gid = make_gid("abc/3")
    att = Attachment(7, 1_700_000_000_123_456_789, gid)
    raw = att.encode()
    assert len(raw) == 33
    assert struct.unpack_from("<qqB", raw) == (7, 1_700_000_000_123_456_789, 16)
    assert raw[17:] == gid
    assert Attachment.decode(raw) == att
    assert make_gid("abc/3") == gid != make_gid("abc/4")
    with pytest.raises(ValueError, match="33"):
        Attachment.decode(raw[:10])
    with pytest.raises(ValueError, match="GID length"):
        Attachment.decode(raw[:16] + b"\x08" + raw[17:25])


def _raw_image_cdr(w, h, enc, step, data, sec=4, nanosec=500_000_000):
    def string(buf, s):
        buf += b"\0" * (-(len(buf) - 4) % 4)
        b = s.encode() + b"\0"
        buf += struct.pack("<I", len(b)) + b

    buf = bytearray(b"\x00\x01\x00\x00")
    buf += struct.pack("<iI", sec, nanosec)
    string(buf, "camera")
    buf += b"\0" * (-(len(buf) - 4) % 4)
    buf += struct.pack("<II", h, w)
    string(buf, enc)
    buf += b"\x00"
    buf += b"\0" * (-(len(buf) - 4) % 4)
    buf += struct.pack("<II", step, len(data)) + data
    return bytes(buf)


def test_decode_raw_image_laid_out_by_hand():
    data = bytes(range(2 * 8))
    m = cdr.decode("sensor_msgs/msg/Image", _raw_image_cdr(2, 2, "rgb8", 8, data))
    assert (m["width"], m["height"], m["encoding"], m["step"]) == (2, 2, "rgb8", 8)
    assert m["data"] == data and m["header"]["frame_id"] == "camera"
    assert msgs.stamp_seconds(m["header"]) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="ends early"):
        cdr.decode("sensor_msgs/msg/Image", _raw_image_cdr(2, 2, "rgb8", 8, data)[:-3])


def test_decode_reads_what_the_run_log_encoder_writes():
    pose = {
        "header": {"stamp": msgs.stamp_of(12.25), "frame_id": "map"},
        "pose": {"position": {"x": 1.5, "y": -2.0, "z": 0.25}, "orientation": {"z": 0.6, "w": 0.8}},
    }
    back = cdr.decode("geometry_msgs/PoseStamped", cdr.encode("geometry_msgs/PoseStamped", pose))
    assert back["pose"]["position"] == {"x": 1.5, "y": -2.0, "z": 0.25}
    assert back["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8}
    assert msgs.stamp_seconds(back["header"]) == 12.25
    assert msgs.fields("nav_msgs/Odometry")[2].base == "geometry_msgs/PoseWithCovariance"
    assert msgs.fields("geometry_msgs/PoseWithCovariance")[1].array == 36
    image = cdr.decode("sensor_msgs/Image", _raw_image_cdr(2, 2, "rgb8", 8, bytes(range(16))))
    assert cdr.encode("sensor_msgs/Image", image) == _raw_image_cdr(
        2, 2, "rgb8", 8, bytes(range(16))
    )
    with pytest.raises(KeyError, match="no message definition for 'sensor_msgs/Imu'"):
        cdr.encode("sensor_msgs/Imu", {})


def test_endpoints_and_session_config():
    assert parse_endpoint("127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    assert parse_endpoint("tcp/[::1]:7447") == "tcp/[::1]:7447"
    for bad in ("tcp/127.0.0.1", "ftp/x:1", "127.0.0.1:port"):
        with pytest.raises(InputError, match="endpoint"):
            parse_endpoint(bad)
    cfg = session_config("peer", connect=("127.0.0.1:7000",))
    assert cfg == {
        "mode": "peer",
        "connect/endpoints": ["tcp/127.0.0.1:7000"],
        "listen/endpoints": ["tcp/127.0.0.1:0"],  # as rmw_zenoh's default session
        "scouting/multicast/enabled": False,
    }
    assert session_config("client", connect=("127.0.0.1:7000",))["listen/endpoints"] == []
    assert session_config("router", listen=("127.0.0.1:9",))["listen/endpoints"] == [
        "tcp/127.0.0.1:9"
    ]
    with pytest.raises(InputError, match="mode"):
        session_config("broker")


def test_a_publishers_attachment_carries_the_gid_of_its_own_liveliness_token():
    """On a real Zenoh session: the token a publisher declares is found by a liveliness
    query, and the samples it puts carry XXH3-128 of exactly that key."""
    pytest.importorskip("zenoh")
    xxhash = pytest.importorskip("xxhash")
    import threading

    from topo_nav.io.rmw_zenoh import Node, open_session

    session = open_session(session_config("peer"))  # listens on a loopback port of its own
    got: list[bytes] = []
    seen = threading.Event()
    try:
        node = Node(session, "talker", distro="humble")
        pub = node.publisher("/chatter", "std_msgs/msg/String")
        key = topic_keyexpr("/chatter", "std_msgs/String", distro="humble")

        def on_sample(sample) -> None:
            got.append(sample.attachment.to_bytes())
            seen.set()

        sub = session.declare_subscriber(key, on_sample)
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/**") if r.ok]
        (mp,) = [t for t in tokens if "/MP/" in t]
        assert mp.endswith(
            "/%chatter/std_msgs::msg::dds_::String_/TypeHashNotSupported/::,10:,:,:,,"
        )
        assert any(t.endswith("/NN/%/%/talker") for t in tokens)
        pub.put(cdr.encode("std_msgs/String", {"data": "hi"}), 123)
        assert seen.wait(5.0)
        want = xxhash.xxh3_128_intdigest(mp.encode()).to_bytes(16, "little")
        assert Attachment.decode(got[0]) == Attachment(1, 123, want) and pub.gid == want
        sub.undeclare()
        node.close()
    finally:
        session.close()
