"""map record: a map taught live over Zenoh while the test drives ``topo-nav sim serve``."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shared import free_port, stop_server

from topo_nav.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


def room_server(
    endpoint: str, size: tuple[int, int], dt: float, rate_hz: float, duration: float
) -> Any:
    """An in-process sim server of the robot in ``room`` at (2, 1.5), yaw 0.3."""
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.robot import SimRobot, SimRobotConfig
    from topo_nav.sim.serve import ServeConfig, SimServer
    from topo_nav.vision.camera import Equirectangular

    sim = SimRobot(
        make_world("room"),
        Equirectangular(*size),
        (2.0, 1.5, 1.0, 0.3),
        SimRobotConfig(dt=dt),
        np.random.default_rng(0),
    )
    return SimServer(sim, ServeConfig(listen=endpoint, rate_hz=rate_hz, duration=duration))


def drive(endpoint: str, to_x: float, speed: float, timeout: float) -> tuple[int, float]:
    """Publish ``geometry_msgs/Twist`` (``linear.x = speed``) at 20 Hz until the robot's
    ground truth reaches ``x >= to_x`` (or ``timeout`` s pass), then zero; returns the
    Twists sent and the last x."""
    from topo_nav.io.rmw_zenoh import Node, open_session, session_config
    from topo_nav.io.zenoh_messages import pose_of
    from topo_nav.ros2 import cdr as msgs

    session = open_session(session_config("peer", connect=(endpoint,)))
    node = Node(session, "teleop", 0)
    pub = node.publisher("/cmd_vel", "geometry_msgs/msg/Twist")
    x = [-math.inf]

    def on_truth(payload: bytes, attachment: bytes | None) -> None:
        x[0] = pose_of(msgs.decode("geometry_msgs/PoseStamped", payload)["pose"])[0]

    node.subscribe("/ground_truth/pose", "geometry_msgs/msg/PoseStamped", on_truth)
    sent = 0
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end and x[0] < to_x:
            twist = {"linear": {"x": speed}, "angular": {"z": 0.0}}
            pub.put(msgs.encode("geometry_msgs/Twist", twist), time.time_ns())
            sent += 1
            time.sleep(0.05)
        for _ in range(3):
            pub.put(msgs.encode("geometry_msgs/Twist", {}), time.time_ns())
            time.sleep(0.05)
    finally:
        node.close()
        session.close()
    return sent, x[0]


def test_record_a_map_while_the_test_drives_the_sim_robot(tmp_path):
    """sim serve (one process) shows the camera; map record (another) teaches the map;
    the test drives the robot from x = 1 m to 3.5 m along y = 1 by publishing Twist,
    then stops the recording with SIGTERM."""
    pytest.importorskip("zenoh")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = dict(cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    serve = [*("sim", "serve", "--world", "room", "--listen", endpoint, "--duration", "60")]
    server = subprocess.Popen([sys.executable, "-m", "topo_nav", *serve, "--json"], **run)
    out = tmp_path / "recorded"
    record = [
        *("map", "record", "--robot", f"zenoh:{endpoint}", "--camera", "equirect:512x256"),
        *("--pose-topic", "/ground_truth/pose", "--out", str(out), "--duration", "60"),
        *("--json", "--no-log"),
    ]
    recorder = subprocess.Popen([sys.executable, "-m", "topo_nav", *record], **run)
    try:
        time.sleep(4.0)  # both processes up, frames flowing
        sent, reached = drive(endpoint, 3.5, 0.4, timeout=40.0)
        time.sleep(1.0)
        recorder.send_signal(signal.SIGTERM)  # ends the recording; the map is saved
        rec_out, rec_err = recorder.communicate(timeout=60)
    finally:  # neither process outlives the test
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
        serve_out, _ = stop_server(server)
    assert recorder.returncode == 143, rec_err  # saved, then terminated as asked
    result = json.loads(rec_out)
    served = json.loads(serve_out)
    assert reached >= 3.5 and sent > 50 and served["twists"] > 50, (reached, sent, served)
    assert result["nodes"] > 1 and result["edges"] >= 1
    assert result["frames"] > 10 and result["received"] >= result["frames"]
    poses = np.array([result["node_poses"][n] for n in sorted(result["node_poses"], key=int)])
    assert len(poses) == result["nodes"], result  # each node has the pose of its frame
    # the nodes follow the driven path: y = 1, yaw 0, x from 1 m to 3.5 m, in order
    assert np.all(np.abs(poses[:, 1] - 1.0) < 0.02), poses
    assert np.all(np.abs(poses[:, 3]) < 0.02), poses
    assert np.all(np.diff(poses[:, 0]) > 0), poses
    end_x = served["pose"][0]
    assert 3.5 <= end_x < 3.8
    # the first node is where recording began (x = 1 m, or a little on under load)
    assert poses[0, 0] < 1.6 and end_x - 0.8 < poses[-1, 0] <= end_x + 0.01, (poses, end_x)
    from topo_nav.mapping.store import load_map

    m = load_map(out)
    assert len(m) == result["nodes"] and m.meta["source"]["kind"] == "zenoh"
    assert math.isclose(m.pose(m.nodes[-1])[0], poses[-1, 0])


def test_camera_frames_carry_their_poses_and_end_on_duration_or_stop():
    pytest.importorskip("zenoh")
    from topo_nav.io.zenoh_camera import ZenohCamera

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    server = room_server(endpoint, (64, 32), dt=0.05, rate_hz=20.0, duration=20.0)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        with ZenohCamera((endpoint,), "/camera/image/compressed", "/ground_truth/pose") as cam:
            t0 = time.monotonic()
            frames = list(cam.frames(threading.Event(), duration=1.5))
            took = time.monotonic() - t0
            assert cam.ended == "duration" and cam.poses_received > 0
            stop = threading.Event()
            stop.set()
            assert list(cam.frames(stop)) == [] and cam.ended == "stop"  # ends at once
        with ZenohCamera((endpoint,), "/no/such/topic") as silent:
            t0 = time.monotonic()
            assert list(silent.frames(threading.Event(), stall=0.5)) == []
            assert time.monotonic() - t0 < 2.0 and silent.ended == "stall"  # none for 0.5 s
        # A pose topic nobody publishes: frames wait for a pose only at the start.
        with ZenohCamera((endpoint,), "/camera/image/compressed", "/no/pose") as unposed:
            late = list(unposed.frames(threading.Event(), duration=4.0))[-10:]
            assert unposed.poses_received == 0 and all(f.pose is None for f in late)
            spacing = float(np.median(np.diff([f.stamp for f in late])))
            assert spacing < 0.2, spacing  # the camera's rate (20 Hz), not one a 0.5 s wait
    finally:
        server.stop()
        thread.join(timeout=5)
        server.close()
    assert 1.4 < took < 3.0 and len(frames) >= 10
    assert [f.index for f in frames] == list(range(len(frames)))
    assert all(f.image_bgr.shape == (32, 64, 3) for f in frames)
    stamps = [f.stamp for f in frames]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    posed = [f for f in frames if f.pose is not None]
    assert len(posed) >= len(frames) - 1
    for f in posed:
        assert f.pose == pytest.approx((2.0, 1.5, 1.0, 0.3), abs=1e-6) and f.odometry == f.pose


def test_record_flags_are_checked_before_listening(tmp_path):
    from topo_nav.cli import build_parser, main
    from topo_nav.commands._map_record import run_record

    base = ["map", "record", "--camera", "equirect:64x32", "--out", str(tmp_path / "m")]
    for extra, message in (
        (["--robot", "ros:1"], "--robot must be zenoh"),
        (["--robot", "zenoh", "--duration", "-1"], "--duration must be"),
        (["--robot", "zenoh", "--image-topic", "bad topic"], "not a valid ROS 2 topic"),
    ):
        with pytest.raises(InputError, match=message):
            run_record(build_parser().parse_args([*base, *extra]))
    assert main([*base, "--robot", "zenoh", "--stall", "nan"]) != 0


def test_record_with_no_images_says_so_and_writes_nothing(tmp_path, capsys):
    pytest.importorskip("zenoh")
    from topo_nav.cli import main

    out = tmp_path / "m"
    argv = ["map", "record", "--robot", f"zenoh:tcp/127.0.0.1:{free_port()}"]
    argv += ["--camera", "equirect:64x32", "--out", str(out), "--stall", "0.5", "--no-log"]
    assert main(argv) == 2
    assert "no image came on /camera/image/compressed" in capsys.readouterr().err
    assert not out.exists()


def vandal(endpoint: str, stop: threading.Event) -> int:
    """Publish bad frames on the camera topic beside the sim's good ones until ``stop``:
    garbage CDR, an empty payload, an undecodable JPEG, a PNG bomb's header (20000 x
    20000) and a frame of the wrong size; returns how many."""
    import cv2

    from topo_nav.io.rmw_zenoh import Node, open_session, session_config
    from topo_nav.ros2 import cdr as msgs

    def compressed(fmt: str, data: bytes) -> bytes:
        header = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "camera"}
        msg = {"header": header, "format": fmt, "data": data}
        return msgs.encode("sensor_msgs/CompressedImage", msg)

    ihdr = b"\x00\x00N \x00\x00N \x08\x02\x00\x00\x00"  # 20000 x 20000 RGB
    bomb = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + ihdr + b"\x00\x00\x00\x00"
    wrong = cv2.imencode(".jpg", np.zeros((480, 640, 3), np.uint8))[1].tobytes()
    bad = [
        b"\x00\x01\x00\x00" + os.urandom(64),
        b"",
        compressed("jpeg", b"\xff\xd8 not a jpeg"),
        compressed("png", bomb),
        compressed("jpeg", wrong),
    ]
    # a peer that only connects is not heard by the other peers of sim serve (Zenoh peers
    # do not route for each other); one that listens too is found by gossip and heard
    listen = (f"tcp/127.0.0.1:{free_port()}",)
    session = open_session(session_config("peer", connect=(endpoint,), listen=listen))
    node = Node(session, "vandal", 0)
    pub = node.publisher("/camera/image/compressed", "sensor_msgs/msg/CompressedImage")
    sent = 0
    try:
        while not stop.is_set():
            pub.put(bad[sent % len(bad)], time.time_ns())
            sent += 1
            time.sleep(0.03)
    finally:
        node.close()
        session.close()
    return sent


def test_bad_frames_among_good_ones_are_skipped_and_the_map_is_saved(tmp_path, capsys, caplog):
    """The review's zen-rec cases: one bad frame ended map record with nothing saved."""
    pytest.importorskip("zenoh")
    from topo_nav.cli import main
    from topo_nav.mapping.store import load_map

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    server = room_server(endpoint, (256, 128), dt=0.1, rate_hz=10.0, duration=30.0)
    threading.Thread(target=server.run, daemon=True).start()
    stop = threading.Event()
    sent: list[int] = []
    bad = threading.Thread(target=lambda: sent.append(vandal(endpoint, stop)), daemon=True)
    out = tmp_path / "m"
    argv = ["map", "record", "--robot", f"zenoh:{endpoint}", "--camera", "equirect:256x128"]
    argv += ["--out", str(out), "--duration", "4", "--no-log", "--json"]
    try:
        time.sleep(0.5)
        bad.start()
        code = main(argv)
    finally:
        stop.set()
        bad.join(timeout=5)
        server.stop()
        server.close()
    captured = capsys.readouterr()
    assert code == 0, captured.err
    result = json.loads(captured.out)
    assert sent and sent[0] > 20 and result["skipped"] >= 5 and result["frames"] >= 5
    assert len(load_map(out)) >= 1
    warned = [r for r in caplog.records if "skipping a frame that cannot be used" in r.message]
    assert len(warned) == 1 and warned[0].levelname == "WARNING"  # once, not per frame


@pytest.mark.parametrize("camera", ["equirect:512x256", "equirect"])
def test_frames_that_all_miss_the_cameras_size_are_named_in_the_error(camera, tmp_path, capsys):
    """Frames came, but none of the camera's size: the error says so, not 'no image came'.
    A live stream does not size a camera named without one (its first frame may be the
    odd one out): ``equirect`` is 512 x 256 here."""
    pytest.importorskip("zenoh")

    out = tmp_path / "m"
    argv = ["--camera", camera, "--out", str(out), "--duration", "2", "--no-log"]
    code = _record_from_the_room(argv, seconds=30.0, settle=0.5)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "could be used (a 256x128 image does not fit the camera's 512x256)" in err, err
    assert "no image came" not in err and not out.exists()


def test_record_warns_when_its_pose_topic_gives_nothing_or_the_images_stop(tmp_path, capsys):
    pytest.importorskip("zenoh")

    argv = ["--camera", "equirect:256x128", "--pose-topic", "/no/pose", "--stall", "1"]
    argv += ["--out", str(tmp_path / "m"), "--no-log", "--json"]
    code = _record_from_the_room(argv, seconds=3.0, settle=0.3)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    result = json.loads(captured.out)
    assert result["poses_received"] == 0 and result["ended"] == "stall"
    warnings = [line for line in captured.err.splitlines() if "warning" in line]
    assert warnings == [
        "topo-nav: warning: no image came on /camera/image/compressed for 1 s (--stall): "
        "the recording stopped there",
        "topo-nav: warning: no pose came on /no/pose: the map's nodes have none",
    ]


def _record_from_the_room(argv: list[str], seconds: float, settle: float) -> int:
    """``map record --robot`` with ``argv`` against the room's robot served for
    ``seconds`` (256 x 128 panoramas at 10 Hz), begun ``settle`` s after it; the exit code."""
    from topo_nav.cli import main

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    server = room_server(endpoint, (256, 128), dt=0.1, rate_hz=10.0, duration=seconds)
    threading.Thread(target=server.run, daemon=True).start()
    try:
        time.sleep(settle)
        return main(["map", "record", "--robot", f"zenoh:{endpoint}", *argv])
    finally:
        server.stop()
        server.close()
