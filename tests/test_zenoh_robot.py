"""ZenohRobot: step -> Twist law, limits, image decoding, and (with zenoh) the
watchdog, stops and size checks against a fake camera on loopback."""

from __future__ import annotations

import dataclasses
import math
import struct
import threading
import time
import zlib

import cv2
import numpy as np
import pytest
from shared import free_port

from topo_nav.errors import InputError
from topo_nav.io.zenoh_messages import (
    COMPRESSED,
    RAW,
    DriveLimits,
    ZenohRobotConfig,
    clip_twist,
    ramp,
    stoppable,
    twist_for_step,
    yaw_of,
)
from topo_nav.navigation.robot import RobotSilent
from topo_nav.ros2.images import image_from_ros
from topo_nav.ros2.messages import stamp_of

LIM = DriveLimits(max_linear=0.5, max_angular=1.0, max_linear_accel=1.0, max_angular_accel=2.0)


def test_unicycle_turns_then_drives_and_never_sideways():
    vx, vy, wz = twist_for_step(np.array([0.1, 0.1]), 0.1, False, math.pi / 4)
    assert vy == 0.0
    assert wz == pytest.approx((math.pi / 4) / 0.1)
    assert vx == pytest.approx(math.hypot(0.1, 0.1) / 0.1)
    # behind the robot: turn in place (the remaining error exceeds the drive gate)
    vx, vy, wz = twist_for_step(np.array([-0.1, 0.01]), 0.1, False, 0.2)
    assert (vx, vy) == (0.0, 0.0) and wz == pytest.approx(2.0)
    vx, _, wz = twist_for_step(np.array([-0.1, -0.01]), 0.1, False, 0.2)
    assert vx == 0.0 and wz == pytest.approx(-2.0)
    assert twist_for_step(np.zeros(2), 0.1, False, 0.5) == (0.0, 0.0, 0.0)


def test_a_short_step_behind_is_driven_backward():
    """Within ``reverse_within_m`` the base backs up, turning its back toward the step
    (0.1 rad to the right of straight behind: the back turns 0.1 rad right toward it,
    so the nose turns 0.1 rad left)."""
    behind = 0.08 * np.array([-math.cos(0.1), -math.sin(0.1)])
    vx, vy, wz = twist_for_step(behind, 0.1, False, 0.2, reverse_within_m=0.25)
    assert vy == 0.0 and vx == pytest.approx(-0.8) and wz == pytest.approx(1.0)
    # Longer than the limit, or the limit 0: turn in place as before.
    vx, _, wz = twist_for_step(4 * behind, 0.1, False, 0.2, reverse_within_m=0.25)
    assert vx == 0.0 and wz == pytest.approx(-2.0)
    vx, _, _ = twist_for_step(behind, 0.1, False, 0.2)
    assert vx == 0.0
    # Ahead: unchanged by the limit.
    ahead = np.array([0.1, 0.0])
    assert twist_for_step(ahead, 0.1, False, 0.2, reverse_within_m=0.25) == pytest.approx(
        twist_for_step(ahead, 0.1, False, 0.2)
    )
    with pytest.raises(InputError, match="reverse_within_m"):
        ZenohRobotConfig(reverse_within_m=-0.1)


def test_holonomic_translates_without_turning():
    assert twist_for_step(np.array([0.05, -0.02]), 0.1, True, 0.5) == pytest.approx(
        (0.5, -0.2, 0.0)
    )


def test_limits_clip_ramp_and_stopping_distance():
    assert clip_twist((3.0, 4.0, -5.0), LIM) == pytest.approx((0.3, 0.4, -1.0))
    # 0.2 m/s can brake to rest within 0.02 m at 1 m/s^2 (needs 0.02 m): kept
    assert stoppable((0.2, 0.0, 0.0), 0.02, 0.0, LIM)[0] == pytest.approx(0.2)
    # 0.5 m/s over a 0.02 m step is capped to sqrt(2 a d) = 0.2 m/s
    assert stoppable((0.5, 0.0, 1.0), 0.02, 0.01, LIM) == pytest.approx((0.2, 0.0, 0.2))
    v = (0.0, 0.0, 0.0)
    for _ in range(5):
        v = ramp(v, (0.5, 0.0, 1.0), 0.05, LIM)
    assert v == pytest.approx((0.25, 0.0, 0.5))  # 1 m/s^2 and 2 rad/s^2 for 0.25 s
    assert ramp(v, (0.0, 0.0, 0.0), 1.0, LIM) == (0.0, 0.0, 0.0)


def test_config_and_limits_validate():
    with pytest.raises(InputError, match="max-linear"):
        DriveLimits(max_linear=0.0)
    with pytest.raises(InputError, match="image_timeout"):
        ZenohRobotConfig(image_timeout=-1.0)
    with pytest.raises(InputError, match="endpoint"):
        ZenohRobotConfig(connect=())


def test_images_decode_to_bgr():
    bgr = np.zeros((16, 24, 3), np.uint8)
    bgr[..., 0] = 200  # blue
    rgb_rows = np.ascontiguousarray(bgr[..., ::-1]).reshape(16, 72)
    padded = np.hstack([rgb_rows, np.zeros((16, 2), np.uint8)])  # step 74 > 72
    msg = {"encoding": "rgb8", "height": 16, "width": 24, "step": 74, "data": padded.tobytes()}
    assert np.array_equal(image_from_ros(msg, RAW, "f"), bgr)
    mono = {"encoding": "mono8", "height": 16, "width": 20, "step": 20, "data": bytes(320)}
    assert image_from_ros(mono, RAW, "f").shape == (16, 20, 3)  # every path gives BGR
    with pytest.raises(InputError, match="not supported"):
        image_from_ros({**mono, "encoding": "yuv999"}, RAW, "f")
    with pytest.raises(InputError, match="holds 1 bytes, expected 320"):
        image_from_ros({**mono, "data": b"\0"}, RAW, "f")
    _, png = cv2.imencode(".png", bgr)
    got = image_from_ros({"format": "png", "data": png.tobytes()}, COMPRESSED, "f")
    assert np.array_equal(got, bgr)
    with pytest.raises(InputError, match="not an image this reads"):
        image_from_ros({"format": "jpeg", "data": b"nope"}, COMPRESSED, "f")


def test_live_frames_are_size_checked_before_decoding(monkeypatch):
    """The pixel limit applies to live frames as to files: from the PNG header, or the
    raw message's width and height, before a byte is decoded."""
    monkeypatch.setenv("TOPO_NAV_MAX_PIXELS", "100000")
    ihdr = struct.pack(">IIBBBBB", 20000, 20000, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    bomb = b"\x89PNG\r\n\x1a\n" + chunk
    with pytest.raises(InputError, match="20000x20000 = 400000000 pixels, more than the limit"):
        image_from_ros({"format": "png", "data": bomb}, COMPRESSED, "f")
    raw = {"encoding": "bgr8", "height": 20000, "width": 20000, "step": 60000, "data": b""}
    with pytest.raises(InputError, match="more than the limit of 100000"):
        image_from_ros(raw, RAW, "f")


def test_yaw_of_quaternion():
    assert yaw_of({"x": 0, "y": 0, "z": math.sin(0.3), "w": math.cos(0.3)}) == pytest.approx(0.6)
    # an optical frame (z forward, x right, y down) facing the body's x axis at yaw 0
    assert yaw_of({"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5}) == pytest.approx(0.0, abs=1e-12)


# -- on loopback, with zenoh -----------------------------------------------------------


class FakeCamera:
    """A camera and a Twist recorder on a Zenoh peer listening on loopback."""

    def __init__(self, size=(32, 16)):
        from topo_nav.io.rmw_zenoh import Node, open_session, session_config
        from topo_nav.ros2 import cdr as msgs

        self.msgs = msgs
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.session = open_session(session_config("peer", listen=(self.endpoint,)))
        self.node = Node(self.session, "fake_camera")
        self.pub = self.node.publisher("/camera/image/compressed", COMPRESSED)
        self.twists: list[tuple[float, float, float, float]] = []
        self.node.subscribe("/cmd_vel", "geometry_msgs/msg/Twist", self._on_twist)
        self.size = size
        self.t = 0.0
        self.running = True
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _on_twist(self, payload, attachment):
        m = self.msgs.decode("geometry_msgs/Twist", payload)
        self.twists.append(
            (time.monotonic(), m["linear"]["x"], m["linear"]["y"], m["angular"]["z"])
        )

    def send(self):
        w, h = self.size
        img = np.full((h, w, 3), 90, np.uint8)
        _, jpg = cv2.imencode(".jpg", img)
        self.t += 0.05
        header = {"stamp": stamp_of(self.t), "frame_id": "camera"}
        msg = {"header": header, "format": "jpeg", "data": jpg.tobytes()}
        self.pub.put(self.msgs.encode("sensor_msgs/CompressedImage", msg), time.time_ns())

    def _loop(self):
        while self.running:
            self.send()
            time.sleep(0.05)

    def close(self):
        self.running = False
        if self.thread.is_alive():
            self.thread.join()
        self.node.close()
        self.session.close()


@pytest.fixture
def camera():
    pytest.importorskip("zenoh")
    cam = FakeCamera()
    yield cam
    cam.close()


def robot_for(cam, **kw):
    from topo_nav.io.zenoh_robot import ZenohRobot

    size = kw.pop("expect_size", cam.size)
    wait = kw.pop("wait_timeout", 5.0)
    return ZenohRobot(ZenohRobotConfig(connect=(cam.endpoint,), wait_timeout=wait, **kw), size)


def last_twist_after(cam, t):
    later = [tw for tw in cam.twists if tw[0] > t]
    return later[-1] if later else None


def test_watchdog_zeroes_the_twist_when_images_stop(camera):
    camera.thread.start()
    with robot_for(camera, limits=DriveLimits(max_linear_accel=100.0)) as robot:
        obs = robot.observe()
        assert obs.image.shape == (16, 32, 3) and obs.stamp > 0
        for _ in range(4):
            robot.observe()
            robot.command(np.array([0.05, 0.0]))
        time.sleep(0.15)
        moving = last_twist_after(camera, time.monotonic() - 0.1)
        assert moving is not None and moving[1] > 0.05 and moving[2] == 0.0
        camera.running = False  # the camera goes quiet; keep commanding
        camera.thread.join()
        quiet = time.monotonic()
        while time.monotonic() - quiet < 0.9:
            robot.command(np.array([0.05, 0.0]))
            time.sleep(0.05)
        last = last_twist_after(camera, quiet + 0.7)
        assert last is not None and last[1:] == (0.0, 0.0, 0.0)
        assert robot.stats()["watchdog_stops"] >= 1


def test_watchdog_zeroes_a_late_cycle_and_stop_is_immediate(camera):
    camera.thread.start()
    with robot_for(camera, cycle_budget=0.3) as robot:
        robot.observe()
        robot.command(np.array([0.1, 0.02]))
        time.sleep(0.15)
        assert last_twist_after(camera, time.monotonic() - 0.1)[3] != 0.0
        time.sleep(0.45)  # no command for longer than the cycle budget
        assert last_twist_after(camera, time.monotonic() - 0.1)[1:] == (0.0, 0.0, 0.0)
        robot.command(np.array([0.1, 0.0]))
        time.sleep(0.15)
        assert last_twist_after(camera, time.monotonic() - 0.1)[1] > 0.0
        robot.stop()
        t = time.monotonic() + 0.02  # a sample already in flight may still land
        time.sleep(0.1)
        assert all(tw[1:] == (0.0, 0.0, 0.0) for tw in camera.twists if tw[0] > t)
    closed = time.monotonic()
    time.sleep(0.1)
    assert camera.twists[-1][1:] == (0.0, 0.0, 0.0)
    assert not [tw for tw in camera.twists if tw[0] > closed + 0.05]  # nothing after close


def test_an_exception_in_the_with_block_leaves_the_robot_still(camera):
    camera.thread.start()
    with pytest.raises(RuntimeError, match="boom"):
        with robot_for(camera) as robot:
            robot.observe()
            robot.command(np.array([0.1, 0.0]))
            time.sleep(0.1)
            raise RuntimeError("boom")
    time.sleep(0.1)
    assert camera.twists[-1][1:] == (0.0, 0.0, 0.0)


def test_image_size_must_match_the_map_camera(camera):
    """Frames of another size are skipped (the robot held still) and counted; five in a
    row are a camera set up otherwise than the map's, said at once (not after the wait,
    as if the robot published nothing)."""
    camera.thread.start()
    with robot_for(camera, expect_size=(64, 32), wait_timeout=30.0) as robot:
        t0 = time.monotonic()
        with pytest.raises(
            InputError,
            match=r"^the robot's images are 32x16, the map's camera is 64x32 "
            r"\(5 frames in a row\)$",
        ):
            robot.observe()
        assert time.monotonic() - t0 < 10.0
        assert robot.stats()["skipped_frames"] == 5


def test_a_bad_frame_stops_the_robot_and_the_next_good_one_is_used(camera):
    """follow --robot's source: garbage between good frames is skipped and counted, the
    robot is told to stop at once, and observe() returns the next good frame."""
    # Frames until the first is taken: a frame sent once can be lost while the robot is
    # still subscribing (it was, on a loaded machine). A good frame sent after the first
    # is taken is replaced by the garbage below, the newest frame being the one kept.
    camera.thread.start()
    with robot_for(camera, limits=DriveLimits(max_linear_accel=100.0)) as robot:
        assert robot.observe().image.shape == (16, 32, 3)
        camera.running = False
        camera.thread.join()
        robot.command(np.array([0.5, 0.0]))
        time.sleep(0.2)
        assert camera.twists and camera.twists[-1][1] > 0  # driving
        bad_at = time.monotonic()
        camera.pub.put(b"\x00\x01\x00\x00garbage", time.time_ns())
        threading.Timer(0.3, camera.send).start()
        obs = robot.observe()
        assert obs.image.shape == (16, 32, 3)
        assert robot.skipped.count == 1 and robot.stats()["skipped_frames"] == 1
        # Silent after it: a robot that stopped, not one that sends bad frames (the skip
        # was an earlier wait's)
        robot.config = dataclasses.replace(robot.config, wait_timeout=0.3)
        with pytest.raises(RobotSilent, match="the robot stopped publishing"):
            robot.observe()
        # A drive twist already on its way when the bad frame came may still arrive;
        # then the robot stops, and stays stopped (no command since).
        after = [tw[1:] for tw in camera.twists if tw[0] > bad_at]
        stop = (0.0, 0.0, 0.0)
        assert stop in after, after
        assert all(tw == stop for tw in after[after.index(stop) :]), after


def test_no_images_times_out_with_a_clear_message(camera):
    from topo_nav.io.zenoh_messages import RobotTimeout

    with robot_for(camera, wait_timeout=0.3) as robot:
        with pytest.raises(RobotTimeout, match="no image on /camera/image/compressed") as e:
            robot.observe()
        assert "publishing it?" in str(e.value)  # never a frame: which robot, which topic
        camera.thread.start()
        robot.observe()
        camera.running = False  # it published, then stopped
        camera.thread.join()
        with pytest.raises(RobotSilent, match=r"after \d+ frames: the robot stopped publishing"):
            robot.observe()


def test_a_second_interrupt_while_closing_still_closes_the_session(camera, monkeypatch):
    """A Ctrl-C that comes while the robot stops (a user pressing it twice) acts once the
    session is closed: a session left open keeps Zenoh's threads, and the process never
    exits. Sent to this process from inside the stop, it is raised after close."""
    import os
    import signal

    camera.thread.start()
    robot = robot_for(camera)
    robot.observe()
    zero = robot._zero_now
    monkeypatch.setattr(robot, "_zero_now", lambda: (os.kill(os.getpid(), signal.SIGINT), zero()))
    with pytest.raises(KeyboardInterrupt):
        robot.close()
    assert robot.session.is_closed()
    time.sleep(0.1)
    assert camera.twists[-1][1:] == (0.0, 0.0, 0.0)  # and the base was told to stop


def test_signals_deferred_runs_a_signal_after_the_block():
    import os
    import signal

    from topo_nav.signals import signals_deferred

    done = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            done.append("the block ran to its end")
    assert done == ["the block ran to its end"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


def test_a_second_driver_of_the_command_topic_is_named(camera, caplog):
    """Two followers on one robot (or a teleop beside one) mix their commands on the
    base: each robot names the other's node, the one there first as the other comes,
    once per node, and forgets it when it goes."""
    import logging

    camera.thread.start()
    with caplog.at_level(logging.WARNING, logger="topo_nav"):
        with robot_for(camera) as first:
            assert first.other_drivers == {}
            with robot_for(camera, node_name="second_follower") as second:
                deadline = time.monotonic() + 5
                while not (first.other_drivers and second.other_drivers):
                    assert time.monotonic() < deadline, "no driver seen within 5 s"
                    time.sleep(0.02)
                assert list(first.other_drivers.values()) == ["/second_follower"]
                assert list(second.other_drivers.values()) == ["/topo_nav"]
                assert second.stats()["other_drivers"] == ["/topo_nav"]
            deadline = time.monotonic() + 5
            while first.other_drivers and time.monotonic() < deadline:
                time.sleep(0.02)
            assert first.other_drivers == {}
            assert first.stats()["other_drivers"] == ["/second_follower"]  # seen in the run
    said = [r.getMessage() for r in caplog.records if "also publishes" in r.getMessage()]
    assert sorted(said) == [
        "/second_follower also publishes /cmd_vel: its commands and ours both drive the robot",
        "/topo_nav also publishes /cmd_vel: its commands and ours both drive the robot",
    ]


def test_stop_on_signals_notes_the_signals_and_raise_caught_exits_after() -> None:
    """In the block a signal calls ``stop`` and is noted, a second too; nothing raises
    until :func:`raise_caught`, which raises what the first one means; the handlers are
    the caller's again after the block."""
    import os
    import signal

    from topo_nav.errors import Terminated
    from topo_nav.signals import raise_caught, stop_on_signals

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    stops: list[int] = []
    with stop_on_signals(lambda: stops.append(1)) as caught:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # the handlers run in this thread at its next instruction
    assert caught == [signal.SIGTERM, signal.SIGINT] and stops == [1, 1]
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    with pytest.raises(Terminated):
        raise_caught(caught)
    with pytest.raises(KeyboardInterrupt):
        raise_caught([signal.SIGINT])
    raise_caught([])  # none came: nothing
