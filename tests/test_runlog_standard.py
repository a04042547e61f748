"""The run log's standard messages: decoded by mcap_ros2, read by rerun's own loader.

Numbers checked: the first Twist is the step over the cycle time; a unicycle Twist is
``linear.x`` and ``angular.z`` only; ``/clock`` is monotone and equals the header
stamps and log times; one CameraInfo per image; the driven Path has one pose per
cycle; the map MarkerArray has one point per node and two per edge.
"""

from __future__ import annotations

import itertools
import math
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rrd_read import rrd_rows

from topo_nav.records import CycleRecord, EventRecord, MapRecord
from topo_nav.runlog import LogSetup, RunLog
from topo_nav.runlog._synthetic import synthetic_records

RERUN = Path(sys.executable).parent / "rerun"


def _read(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message by topic as ``(log_time_ns, decoded)``, with mcap_ros2's decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out[channel.topic].append((message.log_time, decoded))
    return out


def _ns(stamp: object) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec  # type: ignore[attr-defined]


def _cycle(k: int, stamp: float, step: tuple[float, ...], pose=(0.0, 0.0, 0.0, 0.0)):
    return CycleRecord(
        cycle=k,
        stamp=stamp,
        pose=pose,
        home_pose=None,
        target_node=None,
        matches=10,
        inliers=8,
        errors_rad=np.zeros(2),
        rms_error_rad=0.0,
        homing_vector=np.array(step[:2]),
        step=np.array(step),
    )


def _log(tmp_path: Path, records, setup: LogSetup | None = None) -> dict:
    path = tmp_path / "run.mcap"
    with RunLog(path, command="t", argv=[], config={}, seed=0, setup=setup) as log:
        for r in records:
            log(r)
    return _read(path)


def test_every_message_of_a_synthetic_run_decodes(tmp_path: Path) -> None:
    topics = _log(tmp_path, synthetic_records(12, np.random.default_rng(0)))
    # the standard types the log adds, each decoded by mcap_ros2
    markers = topics["/map/markers"][0][1].markers
    assert {m.ns for m in markers} == {"nodes", "edges", "loop_closures", "labels"}
    nodes = next(m for m in markers if m.ns == "nodes")
    edges = next(m for m in markers if m.ns == "edges")
    # the synthetic map: nodes 0 and 2 have poses, edges 0-1 and 1-2 touch the unposed 1
    assert len(nodes.points) == 2 and len(edges.points) == 0
    assert len(markers) == 3 + 2  # three lists, one label per posed node
    assert [round(p.x, 6) for p in nodes.points] == [1.0, 3.0]
    loops = next(m for m in markers if m.ns == "loop_closures")
    assert len(loops.points) == 2  # one closure 2-0, two end points
    world = topics["/world/markers"][0][1].markers
    walls = next(m for m in world if m.ns == "walls")
    assert len(walls.points) == 4 * 6  # four walls, two triangles each
    assert max(p.z for p in walls.points) == pytest.approx(2.5)
    assert len(next(m for m in world if m.ns == "landmarks").points) == 40
    route = topics["/route/markers"][0][1].markers
    assert {m.ns for m in route} == {"route", "start", "start/label"}  # no goal given
    assert len(topics["/plan"][0][1].poses) == 2  # the route's posed nodes: 0 and 2
    odom = topics["/odom"]
    assert len(odom) == 12 and odom[0][1].header.frame_id == "odom"
    assert odom[3][1].pose.pose.position.x == pytest.approx(1.0 + 3 * (2 / 11) + 0.03)
    notes = topics["/camera/annotations"][0][1]
    assert [len(p.points) for p in notes.points] == [50, 20]  # keypoints, matched
    assert notes.points[0].type == 1  # POINTS
    cloud = topics["/map/graph/points"][0][1]
    assert cloud.width == len(cloud.data) // 12 and cloud.fields[0].name == "x"
    (static,) = topics["/tf_static"]
    tf = static[1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("base_link", "camera")


def test_the_first_twist_is_the_step_over_the_cycle_time(tmp_path: Path) -> None:
    step = (0.05, 0.0)
    records = [_cycle(k, 0.1 * k, step) for k in range(5)]
    topics = _log(tmp_path, records, LogSetup("holonomic", cycle_time=0.1))
    twists = [m for _, m in topics["/cmd_vel"]]
    assert len(twists) == 5
    assert [t.linear.x for t in twists] == pytest.approx([0.5] * 5)  # 0.05 m / 0.1 s


def test_without_a_cycle_time_the_first_twist_waits_for_the_second_stamp(
    tmp_path: Path,
) -> None:
    records = [_cycle(k, 0.2 * k, (0.04, 0.02)) for k in range(4)]
    topics = _log(tmp_path, records)
    twists = topics["/cmd_vel"]
    states = topics["/homing/state"]
    assert len(twists) == 4
    assert [t for t, _ in twists] == [t for t, _ in states]  # each at its cycle's time
    assert [m.linear.x for _, m in twists] == pytest.approx([0.2] * 4)  # 0.04 m / 0.2 s
    assert [m.linear.y for _, m in twists] == pytest.approx([0.1] * 4)


def test_a_unicycle_twist_is_forward_speed_and_turn_rate(tmp_path: Path) -> None:
    dt, turn_max = 0.1, math.pi / 4
    steps = [(0.1, 0.0), (0.1, 0.1), (0.0, 0.1), (0.1, -0.02)]
    records = [_cycle(k, dt * k, s) for k, s in enumerate(steps)]
    topics = _log(tmp_path, records, LogSetup("unicycle", turn_max, dt))
    twists = [m for _, m in topics["/cmd_vel"]]
    for s, tw in zip(steps, twists, strict=True):
        error = math.atan2(s[1], s[0])
        turn = max(-turn_max, min(turn_max, error))
        forward = math.hypot(*s) * max(0.0, math.cos(error - turn))
        assert tw.linear.y == 0.0 and tw.linear.z == 0.0
        assert tw.angular.z == pytest.approx(turn / dt)
        assert tw.linear.x == pytest.approx(forward / dt)
    assert twists[2].angular.z == pytest.approx(turn_max / dt)  # 90 deg off: the most it turns
    assert twists[2].linear.x == pytest.approx(math.cos(turn_max))  # 0.1 m cos 45 deg / 0.1 s


def test_a_published_twist_is_logged_as_sent_not_derived_from_the_step(tmp_path: Path) -> None:
    """``CycleRecord.cmd_vel`` (what a velocity robot sent) wins over the log's own law,
    on ``/cmd_vel`` and in ``/odom``'s twist; a cycle without it falls back to the law."""
    from dataclasses import replace

    sent = (0.0, 0.0, 0.0, 0.0, 0.0, 0.35)  # turning in place: the drive gate held it
    records = [
        replace(_cycle(k, 0.1 * k, (0.0, 0.1)), cmd_vel=sent, odometry=(0.0, 0.0, 0.0, 0.1))
        for k in range(3)
    ]
    records.append(_cycle(3, 0.3, (0.0, 0.1)))
    topics = _log(tmp_path, records, LogSetup("unicycle", math.pi / 4, 0.1))
    twists = [m for _, m in topics["/cmd_vel"]]
    assert len(twists) == 4
    for tw in twists[:3]:
        assert (tw.linear.x, tw.linear.y, tw.linear.z) == (0.0, 0.0, 0.0)
        assert (tw.angular.x, tw.angular.y, tw.angular.z) == (0.0, 0.0, 0.35)
    odom = [m for _, m in topics["/odom"]]
    assert len(odom) == 3 and all(o.twist.twist.angular.z == 0.35 for o in odom)
    law = twists[3]  # the log's unicycle law: 0.1 m at 90 deg -> cos 45 deg forward
    assert law.linear.x == pytest.approx(0.1 * math.cos(math.pi / 4) / 0.1)
    assert law.angular.z == pytest.approx((math.pi / 4) / 0.1)


def test_a_zenoh_robot_logs_the_twist_it_published(tmp_path: Path) -> None:
    """A differential drive asked to step sideways turns in place (its drive gate):
    ``published_twist()`` is the Twist the Zenoh peer received, and that is what the
    log writes, not the log's law (which would drive forward at cos 45 deg)."""
    pytest.importorskip("zenoh")
    import time
    from dataclasses import replace

    from tests.test_zenoh_robot import FakeCamera, robot_for
    from topo_nav.io.zenoh_messages import DriveLimits

    cam = FakeCamera()
    try:
        cam.thread.start()
        limits = DriveLimits(max_linear_accel=100.0, max_angular_accel=100.0)
        with robot_for(cam, holonomic=False, limits=limits) as robot:
            robot.observe()
            deadline = time.monotonic() + 30
            while True:
                robot.command(np.array([0.0, 0.1]))
                time.sleep(0.1)
                published = robot.published_twist()
                got = [tw for tw in cam.twists if tw[0] > time.monotonic() - 0.05]
                if published[5] > 0 and got and got[-1][3] == published[5]:
                    break
                assert time.monotonic() < deadline, "no turning Twist reached the peer"
            received = got[-1]
    finally:
        cam.close()
    assert published[0] == 0.0 and received[1:3] == (0.0, 0.0)  # no forward: the gate
    record = replace(_cycle(0, 0.1, (0.0, 0.1)), cmd_vel=published)
    (tw,) = [m for _, m in _log(tmp_path, [record], LogSetup("unicycle"))["/cmd_vel"]]
    assert (tw.linear.x, tw.angular.z) == (0.0, received[3])


def test_a_flyer_twist_adds_linear_z() -> None:
    from topo_nav.runlog._standard import twist

    tw = twist(np.array([0.1, 0.1, 0.05]), 0.5, "flyer", math.pi)
    assert tw["linear"] == pytest.approx({"x": 0.2, "y": 0.2, "z": 0.1})
    assert tw["angular"]["z"] == pytest.approx(math.pi / 4 / 0.5)


def test_clock_stamps_and_log_times_are_one_clock(tmp_path: Path) -> None:
    topics = _log(tmp_path, synthetic_records(10, np.random.default_rng(1), trials=2))
    clock = topics["/clock"]
    ticks = [_ns(m.clock) for _, m in clock]
    assert ticks == [t for t, _ in clock]  # /clock == its log time
    assert all(b >= a for a, b in itertools.pairwise(ticks))
    # trial 1 runs from 10 s to its arrival at 11 s; the keyframe's 2.1 s continues after it
    assert ticks[-1] - ticks[0] == 11_000_000_000
    stamped = 0
    for topic in ("/homing/state", "/ground_truth/pose", "/camera/camera_info", "/nav/events"):
        for log_time, msg in topics[topic]:
            assert _ns(msg.header.stamp) == log_time, topic
            stamped += 1
    assert stamped > 60
    # simulated time starts at the wall clock of the log's start, not in 1970
    assert ticks[0] > 1.5e18
    states = [_ns(m.header.stamp) for _, m in topics["/homing/state"]]
    assert set(states) <= set(ticks)  # every cycle's stamp is a /clock tick


def test_a_robot_clock_keeps_its_stamps_and_writes_no_clock(tmp_path: Path) -> None:
    t0 = 1_797_000_000.25
    records = [_cycle(k, t0 + 0.1 * k, (0.05, 0.0)) for k in range(3)]
    topics = _log(tmp_path, records, LogSetup("unicycle"))
    assert "/clock" not in topics
    stamps = [_ns(m.header.stamp) for _, m in topics["/homing/state"]]
    assert stamps == [round((t0 + 0.1 * k) * 1e9) for k in range(3)]
    assert [t for t, _ in topics["/homing/state"]] == stamps


def test_one_camera_info_beside_every_image(tmp_path: Path) -> None:
    from topo_nav.vision.camera import fisheye150

    cam = fisheye150(64, 32)
    topics = _log(tmp_path, synthetic_records(7, np.random.default_rng(3)), LogSetup(camera=cam))
    images, infos = topics["/camera/image/compressed"], topics["/camera/camera_info"]
    assert len(images) == len(infos) == 7 + 1  # every cycle and the keyframe
    for (ti, im), (tc, info) in zip(images, infos, strict=True):
        assert ti == tc and _ns(im.header.stamp) == _ns(info.header.stamp)
        assert im.header.frame_id == info.header.frame_id == "camera"
    info = infos[0][1]
    assert (info.width, info.height, info.distortion_model) == (64, 32, "equidistant")
    assert list(info.k) == pytest.approx(list(np.asarray(cam.K).ravel()))
    assert list(info.d) == pytest.approx(list(cam.D)) and len(info.p) == 12


def test_without_a_camera_model_the_camera_info_says_uncalibrated(tmp_path: Path) -> None:
    topics = _log(tmp_path, synthetic_records(2, np.random.default_rng(3)))
    info = topics["/camera/camera_info"][0][1]
    assert (info.width, info.height) == (64, 32)
    assert info.k[0] == 0.0 and info.distortion_model == ""  # the message's "uncalibrated"


def test_the_driven_path_has_one_pose_per_cycle(tmp_path: Path) -> None:
    n = 35  # 3.5 s: published every second and once more at the end
    records = [_cycle(k, 0.1 * k, (0.05, 0.0), pose=(0.05 * k, 0.0, 0.0, 0.0)) for k in range(n)]
    topics = _log(tmp_path, records, LogSetup(cycle_time=0.1))
    paths = topics["/ground_truth/path"]
    assert len(paths[-1][1].poses) == n
    assert [p.pose.position.x for p in paths[-1][1].poses] == pytest.approx(
        [0.05 * k for k in range(n)]
    )
    assert len(paths) == 5  # at 0, 1, 2, 3 s and at the end
    cloud = topics["/ground_truth/path/points"][-1][1]
    assert cloud.width == n


def test_route_markers_come_again_on_a_replan(tmp_path: Path) -> None:
    poses = {str(i): (float(i), 0.0, 0.0, 0.0) for i in range(4)}
    records = [
        MapRecord(tuple(poses), poses, (("0", "1"), ("1", "2"), ("2", "3"), ("0", "3"))),
        EventRecord(0.0, "run_start", "goal 3", data={"goal": "3", "start": "0"}),
        EventRecord(
            0.0, "leg_start", "0 -> 1", data={"from": "0", "to": "1", "route": ["0", "1", "2", "3"]}
        ),
        EventRecord(
            0.5, "leg_start", "1 -> 2", data={"from": "1", "to": "2", "route": ["0", "1", "2", "3"]}
        ),
        EventRecord(0.9, "replanned", "1 -> 0 -> 3", data={"route": ["1", "0", "3"], "start": "1"}),
    ]
    topics = _log(tmp_path, records)
    assert len(topics["/route/markers"]) == 2  # the first plan and the replan, not every leg
    assert [len(m.poses) for _, m in topics["/plan"]] == [4, 3]
    markers = {m.ns: m for m in topics["/route/markers"][1][1].markers}
    assert markers["start"].pose.position.x == 0.0 and markers["goal"].pose.position.x == 3.0
    assert [p.x for p in markers["route"].points] == [1.0, 0.0, 3.0]
    graph = topics["/map/markers"][0][1].markers
    assert len(graph) == 3 + 4  # three lists and four labels
    assert len(next(m for m in graph if m.ns == "edges").points) == 2 * 4


def rerun_binary() -> str | None:
    found = shutil.which("rerun")
    return str(RERUN) if RERUN.exists() else found


def test_rerun_s_own_mcap_loader_shows_map_path_and_robot_in_3d(tmp_path: Path) -> None:
    """``rerun RUN.mcap --save x.rrd`` (no topo-nav code), then the .rrd read back."""
    exe = rerun_binary()
    if exe is None:
        pytest.skip("no rerun binary")
    path = tmp_path / "run.mcap"
    with RunLog(
        path, command="t", argv=[], config={}, seed=0, setup=LogSetup(cycle_time=0.1)
    ) as log:
        for r in synthetic_records(30, np.random.default_rng(4)):
            log(r)
    rrd = tmp_path / "x.rrd"
    done = subprocess.run([exe, str(path), "--save", str(rrd)], capture_output=True, timeout=120)
    if done.returncode != 0 or not rrd.exists():
        pytest.skip(f"this rerun cannot convert MCAP: {done.stderr.decode()[-200:]}")
    cols = rrd_rows(rrd)
    nodes = cols["/map/graph/points"]["Points3D:positions"]
    assert len(nodes) == 1 and len(nodes[0]) > 2  # two posed nodes and the closure between
    walls = cols["/world/points"]["Points3D:positions"][0]
    assert len(walls) > 40 and max(p[2] for p in walls) == pytest.approx(2.5)
    path_rows = cols["/ground_truth/path/points"]["Points3D:positions"]
    assert len(path_rows[-1]) == 30  # the whole driven path, one point per cycle
    assert path_rows[-1][-1][:2] == pytest.approx([3.0, 2.0], abs=1e-5)
    robot = cols["/tf"]
    assert len(robot["Transform3D:translation"]) == 30 + 1  # the cycles and the keyframe
    assert set(np.ravel(robot["Transform3D:child_frame"])) == {"base_link"}
    assert len(cols["/ground_truth/pose"]["InstancePoses3D:translations"]) == 31
    assert len(cols["/camera/camera_info"]["Pinhole:image_from_camera"]) == 31


def test_camera_info_names_the_pinhole_distortion_model() -> None:
    from topo_nav.runlog._standard import camera_info
    from topo_nav.vision.camera import Equirectangular, Pinhole

    K = np.array([[200.0, 0, 32], [0, 200.0, 16], [0, 0, 1]])
    head = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "camera"}
    five = camera_info(head, 64, 32, Pinhole(64, 32, K, np.array([0.1, -0.05, 0, 0, 0.01])))
    assert five["distortion_model"] == "plumb_bob" and five["d"] == pytest.approx(
        [0.1, -0.05, 0, 0, 0.01]
    )
    assert list(five["p"]) == [200.0, 0, 32, 0, 0, 200.0, 16, 0, 0, 0, 1, 0]
    eight = camera_info(head, 64, 32, Pinhole(64, 32, K, np.arange(1, 9) * 0.01))
    assert eight["distortion_model"] == "rational_polynomial" and len(eight["d"]) == 8
    pano = camera_info(head, 512, 256, Equirectangular(512, 256))
    assert pano["distortion_model"] == "equirectangular"
    assert pano["k"][0] == pytest.approx(512 / (2 * math.pi))  # pixels per radian
    assert pano["k"][4] == pytest.approx(256 / math.pi)


def test_a_packed_path_encodes_as_the_pose_by_pose_one() -> None:
    from topo_nav.ros2.cdr import element, encode, packed

    def stamped(k: int) -> dict:
        head = {"stamp": {"sec": 1_797_000_000 + k, "nanosec": 7 * k}, "frame_id": "world"}
        pose = {"position": {"x": 0.1 * k, "y": -0.2 * k, "z": 1.0}, "orientation": {"w": 1.0}}
        return {"header": head, "pose": pose}

    poses = [stamped(k) for k in range(25)]
    arr = packed([(element("geometry_msgs/PoseStamped", p), p) for p in poses])
    assert arr.data is not None and len(arr.data) == 25 * 80  # 80 bytes a pose, joined
    for frame in ("world", "map", "a_long_frame_name"):  # any offset: joined or one by one
        head = {"stamp": {"sec": 3, "nanosec": 4}, "frame_id": frame}
        one_by_one = encode("nav_msgs/msg/Path", {"header": head, "poses": poses})
        assert encode("nav_msgs/msg/Path", {"header": head, "poses": arr}) == one_by_one


def test_the_logs_quaternion_is_core_rotations() -> None:
    from topo_nav.core.rotations import quaternion_xyzw_from_rpy
    from topo_nav.runlog._geometry import quaternion_from_pose

    rng = np.random.default_rng(3)
    for roll, pitch, yaw in rng.uniform(-math.pi, math.pi, (20, 3)):
        q = quaternion_from_pose((0.0, 0.0, 0.0, yaw, pitch, roll))
        ref = quaternion_xyzw_from_rpy(roll, pitch, yaw)
        assert [q[c] for c in "xyzw"] == pytest.approx(ref.tolist(), abs=1e-15)
