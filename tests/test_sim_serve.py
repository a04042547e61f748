"""sim serve: the simulated robot on the Zenoh transport, and a whole route followed
across two processes on loopback."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from shared import APARTMENT_MAP, free_port, stop_server

from topo_nav.sim.serve import ServeConfig, step_for_twist

ROOT = Path(__file__).resolve().parents[1]
MAP = APARTMENT_MAP


def twist(vx=0.0, vy=0.0, wz=0.0):
    return {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": wz}}


def test_twist_to_step():
    s = step_for_twist(twist(0.5, 0.0, 1.0), 0.1, "unicycle")
    assert math.atan2(s[1], s[0]) == pytest.approx(0.1)  # turn wz dt
    assert np.hypot(*s) == pytest.approx(0.05)  # drive vx dt
    spin = step_for_twist(twist(0.0, 0.0, -2.0), 0.1, "unicycle")
    assert math.atan2(spin[1], spin[0]) == pytest.approx(-0.2) and np.hypot(*spin) < 1e-8
    back = step_for_twist(twist(-0.5, 0.0, 1.0), 0.1, "unicycle")  # backing up, turning
    assert back == pytest.approx(-0.05 * np.array([math.cos(0.1), math.sin(0.1)]))
    assert step_for_twist(twist(0.2, -0.1, 3.0), 0.5, "holonomic") == pytest.approx([0.1, -0.05])


def test_serve_config_validates():
    with pytest.raises(ValueError, match="rate"):
        ServeConfig(rate_hz=0.0)
    with pytest.raises(ValueError, match="JPEG"):
        ServeConfig(jpeg_quality=0)


def test_server_in_a_thread_moves_the_robot_it_is_told_to():
    pytest.importorskip("zenoh")
    from topo_nav.io.zenoh_messages import ZenohRobotConfig
    from topo_nav.io.zenoh_robot import ZenohRobot
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.robot import SimRobot, SimRobotConfig
    from topo_nav.sim.serve import SimServer
    from topo_nav.vision.camera import Equirectangular

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim = SimRobot(
        make_world("room"),
        Equirectangular(64, 32),
        (0.0, 0.0, 1.0, 0.0),
        SimRobotConfig(dt=0.05),
        np.random.default_rng(0),
    )
    server = SimServer(sim, ServeConfig(listen=endpoint, rate_hz=20.0, duration=20.0))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    cfg = ZenohRobotConfig(connect=(endpoint,), ground_truth_topic="/ground_truth/pose")
    try:
        with ZenohRobot(cfg, expect_size=(64, 32)) as robot:
            first = robot.observe()
            assert first.image.shape == (32, 64, 3)
            for _ in range(15):
                robot.observe()
                robot.command(np.array([0.05, 0.0]))
            robot.stop()
            time.sleep(0.3)
            x, y, _, yaw = robot.ground_truth()
            assert robot.observe().stamp > first.stamp
            stats = robot.stats()
        assert 0.15 < x < 1.0 and abs(y) < 0.05 and abs(yaw) < 0.05  # straight ahead
        assert stats["frames"] >= 15 and stats["latency_ms"]["median"] < 100
        moved = sim.truth()
        time.sleep(0.3)
        assert sim.truth() == moved  # stopped, stays stopped
    finally:
        server.stop()
        thread.join(timeout=5)
        server.close()
    assert server.twists > 10 and server.frames > 15


#: ``topo-nav ARGS`` that says at exit which of zenoh, the follower and rerun it imported.
WATCHED = """
import atexit, sys
def said():
    have = [m for m in ("zenoh", "topo_nav.navigation.follow") if m in sys.modules]
    rr = sorted(m for m in sys.modules if m.split(".")[0] == "rerun")
    print(f"modules at exit: {', '.join(have)}; rerun: {', '.join(rr) or 'none'}", file=sys.stderr)
atexit.register(said)
from topo_nav.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _serve_and_run(
    serve: list[str], client_args: list[str], timeout: float
) -> tuple[subprocess.CompletedProcess, subprocess.Popen, str]:
    """``topo-nav SERVE...`` in one process and ``python CLIENT_ARGS...`` in another;
    the client's result, the server (terminated once the client is done, never left
    behind) and the server's stderr."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = dict(cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    server = subprocess.Popen([sys.executable, "-m", "topo_nav", *serve], **run)
    try:
        client = subprocess.run([sys.executable, *client_args], timeout=timeout, **run)
    finally:
        _, err = stop_server(server)
    return client, server, err


def test_follow_a_route_across_two_processes_on_loopback(tmp_path):
    """``topo-nav sim serve`` in one process, ``topo-nav follow --robot zenoh`` in another;
    the follow (run log included) never imports rerun."""
    pytest.importorskip("zenoh")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    serve = [
        *("sim", "serve", "--world", "apartment", "--map", str(MAP), "--start", "40"),
        *("--listen", endpoint, "--duration", "50", "--json"),
    ]
    follow = [
        *("follow", "--map", str(MAP), "--goal", "42"),  # it localises first
        *("--robot", f"zenoh:{endpoint}", "--ground-truth-topic", "/ground_truth/pose"),
        *("--json", "--log", str(tmp_path / "follow.mcap")),
    ]
    t0 = time.monotonic()
    client, server, err = _serve_and_run(serve, ["-c", WATCHED, *follow], timeout=55)
    seconds = time.monotonic() - t0
    assert client.returncode == 0, client.stderr[-3000:]
    assert "modules at exit: zenoh, topo_nav.navigation.follow; rerun: none" in client.stderr
    assert (tmp_path / "follow.mcap").stat().st_size > 0
    out = json.loads(client.stdout)
    assert out["success"], out["reason"]
    assert out["route"] == ["40", "41", "42"] and out["relocalisations"] == 1
    assert [leg["from"] for leg in out["legs"]] == [None, "40", "41"]  # localised first
    assert out["goal_error_m"] < 0.15
    # From the ground truth: the path is at least the straight line less the goal error.
    assert out["straight_line_m"] > 1.0
    assert out["path_length_m"] >= out["straight_line_m"] - out["goal_error_m"]
    assert out["collisions"] is None  # the simulator counts its own; the robot says none
    assert {"cycles", "legs", "lateral_error_m", "edge_stats", "replans"} <= set(out)
    assert out["robot"]["endpoint"] == endpoint
    assert out["robot"]["cycle_hz"] > 1.0 and out["robot"]["latency_ms"]["median"] < 200
    assert seconds < 45
    assert "sim serve: world apartment" in err
    assert server.returncode is not None


def test_a_robot_that_stops_mid_route_ends_follow_as_a_run_that_did_not_arrive(tmp_path):
    """``sim serve`` stops publishing (its ``--duration`` ends) while ``follow --robot``
    is on its route: the follow gives its JSON with the legs it drove and exits 3, as a
    run that did not arrive, not 2 as bad input."""
    pytest.importorskip("zenoh")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    serve = [
        *("sim", "serve", "--world", "apartment", "--map", str(MAP), "--start", "40"),
        *("--listen", endpoint, "--duration", "5"),
    ]
    follow = [
        *("follow", "--map", str(MAP), "--goal", "30", "--start", "40"),  # 9 legs away
        *("--robot", f"zenoh:{endpoint}", "--json", "--no-log"),
    ]
    client, _, _ = _serve_and_run(serve, ["-m", "topo_nav", *follow], timeout=60)
    assert client.returncode == 3, client.stderr[-3000:]
    out = json.loads(client.stdout)
    assert out["success"] is False
    assert out["reason"].endswith("frames: the robot stopped publishing"), out["reason"]
    assert out["legs"] and out["legs"][-1]["reason"] == "the robot went silent"
    assert out["cycles"] > 5 and out["robot"]["frames"] > 5
