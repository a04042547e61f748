"""ROS 2 over Zenoh as it is run: ``sim serve`` and ``follow --robot`` meeting through a
Zenoh router (as ROS 2 nodes meet through ``rmw_zenohd``), with Humble's keys; and
SIGTERM (143) and SIGINT (130) in every command that runs a robot or a server, with
their output and run log complete. Loopback only, on ports the system picks."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from shared import APARTMENT_MAP, free_port

ROOT = Path(__file__).resolve().parents[1]
MAP = APARTMENT_MAP
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}

# A Zenoh router, as rmw_zenohd runs one (session_config's "router" mode, loopback
# only); it stops when its stdin closes or after 120 s, whichever comes first.
ROUTER = """
import select, sys
from topo_nav.io.rmw_zenoh import open_session, session_config
session = open_session(session_config("router", listen=(sys.argv[1],)))
print("router up", flush=True)
select.select([sys.stdin], [], [], 120)
session.close()
"""


def _default_signals() -> None:
    """In the child: SIGINT and SIGTERM as a shell gives them."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


def _start(argv: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "topo_nav", *argv],
        cwd=ROOT,
        env=ENV,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_signals,
        **kw,
    )


def _twice(proc: subprocess.Popen, sig: int) -> None:
    """``sig`` twice 10 ms apart, as a user pressing Ctrl-C twice sends it."""
    proc.send_signal(sig)
    time.sleep(0.01)
    proc.send_signal(sig)


def _finish(proc: subprocess.Popen, timeout: float = 30) -> tuple[str, str]:
    """Its output once it ends; killed if it does not within ``timeout``."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def _wait_for(proc: subprocess.Popen, ready, what: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not ready():
        assert proc.poll() is None, f"{what}: the process ended early"
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.1)


def _serve(endpoint: str, *extra: str) -> list[str]:
    return [
        *("sim", "serve", "--world", "apartment", "--map", str(MAP), "--start", "40"),
        *("--duration", "90", "--json", *extra),
    ]


def _follow(endpoint: str, log: Path, *extra: str, goal: str = "42") -> list[str]:
    return [
        *("follow", "--map", str(MAP), "--goal", goal, "--start", "40"),
        *("--robot", f"zenoh:{endpoint}", "--ground-truth-topic", "/ground_truth/pose"),
        *("--json", "--log", str(log), *extra),
    ]


def _complete_log(path: Path) -> dict:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count
        (end,) = [m for m in reader.iter_metadata() if m.name == "topo_nav.end"]
    return dict(end.metadata)


def test_serve_and_follow_meet_through_a_router_with_humble_keys(tmp_path):
    """Neither end listens where the other connects: both connect to the router and
    listen on ports of their own, as rmw_zenoh's default session does."""
    pytest.importorskip("zenoh")
    pytest.importorskip("xxhash")
    router_at = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen(
        [sys.executable, "-c", ROUTER, router_at],
        env=ENV,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    server = follow = None
    try:
        assert router.stdout.readline().strip() == "router up"
        server = _start(_serve(router_at, "--connect", router_at, "--ros-distro", "humble"))
        log = tmp_path / "follow.mcap"
        follow = _start(_follow(router_at, log, "--ros-distro", "humble"))
        out, err = _finish(follow, timeout=80)
    finally:  # nothing outlives the test
        for proc in (follow, server):
            if proc is not None and proc.poll() is None:
                proc.terminate()
        serve_out, serve_err = _finish(server) if server is not None else ("", "")
        try:
            router.communicate(input="", timeout=30)  # its stdin closes: it stops
        except subprocess.TimeoutExpired:
            router.kill()
            router.communicate()
    assert follow.returncode == 0, err[-3000:]
    result = json.loads(out)
    assert result["success"], result["reason"]
    assert result["route"] == ["40", "41", "42"] and result["goal_error_m"] < 0.15
    assert f"via {router_at}" in serve_err
    assert server.returncode == 143  # the test's terminate()
    served = json.loads(serve_out)  # its summary is out before it exits
    assert served["frames"] > 10 and served["twists"] > 10
    assert _complete_log(log)["status"] == "ok"


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_follow_robot_and_sim_serve_exit_143_or_130(sig, code, tmp_path):
    """The signal mid-route: follow --robot stops the robot and closes its log complete;
    then the same signal twice to sim serve, which prints its summary first."""
    pytest.importorskip("zenoh")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    server = _start(_serve(endpoint, "--listen", endpoint))
    log = tmp_path / "follow.mcap"
    partial = tmp_path / "follow.partial.mcap"
    follow = None
    try:
        follow = _start(_follow(endpoint, log, goal="0"))  # 20 nodes away: still under way
        _wait_for(follow, lambda: partial.exists() and partial.stat().st_size > 20_000, "log")
        follow.send_signal(sig)
        _, err = _finish(follow, timeout=60)
        _twice(server, sig)  # a user pressing Ctrl-C twice: the summary still comes
        serve_out, serve_err = _finish(server)
    finally:
        for proc in (follow, server):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert follow.returncode == code, err[-3000:]
    assert "Traceback" not in err
    said = "topo-nav: terminated" if code == 143 else "topo-nav: interrupted"
    assert err.strip().splitlines()[-1] == said
    assert log.exists() and not partial.exists()
    assert _complete_log(log)["status"] == "interrupted"
    assert server.returncode == code, serve_err[-3000:]
    assert serve_err.strip().splitlines()[-1] == said and "Traceback" not in serve_err
    served = json.loads(serve_out)
    assert served["frames"] > 0 and served["twists"] > 0


def test_map_record_saves_then_exits_130_on_sigint(tmp_path):
    """Ctrl-C ends a recording as SIGTERM does (tests/test_map_record.py, 143): the map
    is saved and said and the run log closed, then the exit code tells how it ended;
    a second Ctrl-C meanwhile waits for the save."""
    pytest.importorskip("zenoh")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    server = _start(_serve(endpoint, "--listen", endpoint))
    out_dir = tmp_path / "recorded"
    record = [
        *("map", "record", "--robot", f"zenoh:{endpoint}", "--camera", "equirect:512x256"),
        *("--out", str(out_dir), "--duration", "60", "--json"),
        *("--log", str(tmp_path / "record.mcap")),
    ]
    recorder = None
    try:
        recorder = _start(record)
        time.sleep(6.0)  # both up, frames flowing
        _twice(recorder, signal.SIGINT)  # the second waits for the save
        out, err = _finish(recorder, timeout=60)
    finally:
        for proc in (recorder, server):
            if proc is not None and proc.poll() is None:
                proc.terminate()
        _finish(server)
    assert recorder.returncode == 130, err[-3000:]
    assert err.strip().splitlines()[-1] == "topo-nav: interrupted"
    result = json.loads(out)
    assert result["nodes"] >= 1 and result["received"] >= result["frames"] > 0
    from topo_nav.mapping.store import load_map

    assert len(load_map(out_dir)) == result["nodes"]
    assert _complete_log(tmp_path / "record.mcap")["status"] == "ok"  # the recording ended well
