"""Route following over Zenoh on loopback against the in-process follower (issue 13).

For each route ``START:GOAL`` of ``--routes`` over ``maps/apartment`` it starts
``topo-nav sim serve`` in a second process, follows the route with a
:class:`~topo_nav.io.zenoh_robot.ZenohRobot` (the same ``follow_on_robot`` as
``topo-nav follow --robot zenoh``), then follows the same route in process
(``follow_in_sim``), timing every cycle of both. It prints one JSON line per run and
writes the ``zenoh_follow`` section of ``BENCHMARKS.md`` (``--no-write``: print only)::

    nice -n 5 .venv/bin/python tools/bench_zenoh_follow.py

A cycle's time is the interval between two consecutive commands; its latency the time
from the image to the command made of it, plus, over Zenoh, the frame's age since it
was published (the ``rmw_zenoh`` attachment's stamp) when the follower took it. Medians
over all cycles of all routes; "extra" is the Zenoh median minus the in-process median
of the same run, and the ratio is theirs. Transport latency is a frame's publication
to its arrival.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "maps" / "apartment"


class Timed:
    """A robot that times its cycles: when each command is given, and how long each
    ``observe`` took (the render in process; waiting for and decoding a frame over Zenoh)."""

    def __init__(self, robot: Any) -> None:
        self.robot = robot
        self.dim = robot.dim
        self.times: list[float] = []
        self.observe_s: list[float] = []
        self.latency_s: list[float] = []
        self._seen: tuple[float, float] | None = None  # when observed, the frame's age

    def observe(self) -> Any:
        t0 = time.perf_counter()
        obs = self.robot.observe()
        now = time.perf_counter()
        self.observe_s.append(now - t0)
        age = getattr(self.robot, "frame_age_ms", None)
        self._seen = (now, 0.0 if age is None else age / 1e3)
        return obs

    def command(self, step: Any, *rest: Any) -> None:
        now = time.perf_counter()
        self.times.append(now)
        if self._seen is not None:  # image to command: the frame's age plus the decision
            self.latency_s.append(now - self._seen[0] + self._seen[1])
        self.robot.command(step, *rest)

    def figures(self) -> dict[str, Any]:
        """Cycle intervals (s), and the medians of cycle and observe time (ms)."""
        intervals = [b - a for a, b in itertools.pairwise(self.times)]
        return {
            "cycle_ms": round(1e3 * statistics.median(intervals), 1) if intervals else None,
            "observe_ms": round(1e3 * statistics.median(self.observe_s), 1),
            "image_to_command_ms": round(1e3 * statistics.median(self.latency_s), 1),
            "_intervals": intervals,
            "_latency": self.latency_s,
            "_observe": self.observe_s,
        }

    def odometry(self) -> Any:
        return self.robot.odometry()

    def stop(self) -> None:
        self.robot.stop()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.robot, name)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def config(m: Any, max_cycles: int) -> Any:
    """The follower's settings for both transports: the defaults, at most ``max_cycles``."""
    from topo_nav.navigation.follow import FollowConfig
    from topo_nav.vision.direction import best_method_for

    return FollowConfig(direction=best_method_for(m.camera, planar=True), max_cycles=max_cycles)


def over_zenoh(
    m: Any,
    start: str,
    goal: str,
    rate: float,
    seed: int,
    max_cycles: int,
    router: str | None = None,
    distro: str = "jazzy",
) -> dict[str, Any]:
    """One route over Zenoh against ``sim serve`` in another process: the follower
    connects to the server, or both to ``router`` (a Zenoh router's endpoint), with
    ``distro``'s rmw_zenoh keys."""
    from topo_nav.io.zenoh_messages import ZenohRobotConfig
    from topo_nav.io.zenoh_robot import ZenohRobot
    from topo_nav.navigation.scoring import follow_on_robot

    endpoint = router or free_endpoint()
    meet = ("--connect", router) if router else ("--listen", endpoint)
    cmd = [
        *(sys.executable, "-m", "topo_nav", "sim", "serve", "--world", "apartment"),
        *("--map", str(MAP), "--start", start, *meet, "--duration", "900"),
        *("--rate", str(rate), "--json", "--seed", str(seed), "--ros-distro", distro),
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    server = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        cfg = ZenohRobotConfig(
            connect=(endpoint,),
            ground_truth_topic="/ground_truth/pose",
            wait_timeout=20.0,
            ros_distro=distro,
        )
        t0 = time.monotonic()
        with ZenohRobot(cfg, expect_size=(512, 256)) as robot:
            timed = Timed(robot)
            run = follow_on_robot(
                m, timed, goal, start=start, seed=seed, config=config(m, max_cycles)
            )
            stats = robot.stats()
        seconds = time.monotonic() - t0
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=10)
    r = run.to_json()
    return {
        "transport": "zenoh" + (f" via router ({distro})" if router else ""),
        "route": f"{start}:{goal}",
        "success": r["success"],
        "reason": r["reason"],
        "goal_error_m": r["goal_error_m"],
        "cycles": r["cycles"],
        "seconds": round(seconds, 2),
        **timed.figures(),
        **stats,
        "server": json.loads(out) if out.strip() else None,
    }


def in_process(m: Any, start: str, goal: str, seed: int, max_cycles: int) -> dict[str, Any]:
    """The same route with the follower and the simulator in this process."""
    from topo_nav.sim.teach_repeat import follow_in_sim

    timed: list[Timed] = []

    def wrap(robot: Any) -> Timed:
        timed.append(Timed(robot))
        return timed[-1]

    t0 = time.monotonic()
    cfg = config(m, max_cycles)
    r = follow_in_sim(
        m, "apartment", goal, start=start, seed=seed, config=cfg, wrap_robot=wrap
    ).to_json()
    return {
        "transport": "direct",
        "route": f"{start}:{goal}",
        "success": r["success"],
        "reason": r["reason"],
        "goal_error_m": r["goal_error_m"],
        "cycles": r["cycles"],
        "seconds": round(time.monotonic() - t0, 2),
        **timed[0].figures(),
    }


def section(
    zenoh: list[dict[str, Any]],
    direct: list[dict[str, Any]],
    rate: float,
    load: float,
    max_cycles: int,
) -> str:
    """The Markdown of the ``zenoh_follow`` section."""
    z = [v for r in zenoh for v in r["_intervals"]]
    d = [v for r in direct for v in r["_intervals"]]
    zm, dm = 1e3 * statistics.median(z), 1e3 * statistics.median(d)
    zo = 1e3 * statistics.median([v for r in zenoh for v in r["_observe"]])
    do = 1e3 * statistics.median([v for r in direct for v in r["_observe"]])
    lat = [r["latency_ms"]["median"] for r in zenoh if "latency_ms" in r]
    zl = 1e3 * statistics.median([v for r in zenoh for v in r["_latency"]])
    dl = 1e3 * statistics.median([v for r in direct for v in r["_latency"]])
    lines = [
        "## Route following over Zenoh on loopback (issue 13)",
        "",
        f"`topo-nav sim serve --world apartment --rate {rate:g}` in a second process, "
        "followed with a ZenohRobot (`follow_on_robot`, as `topo-nav follow --robot zenoh`); "
        "then the same routes with the follower and the simulator in one process "
        "(`follow_in_sim`). Cycle = interval between two commands, medians over every "
        f"cycle of every route; a route may take at most {max_cycles} cycles. Load average when "
        "it started: "
        f"{load:.1f} on {os.cpu_count()} cores (shared).",
        "",
        "| route | transport | reached | goal error (m) | cycles | cycle (ms) | observe (ms) "
        "| image to command (ms) | s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in [*zenoh, *direct]:
        lines.append(
            f"| {r['route']} | {r['transport']} | "
            f"{'yes' if r['success'] else 'no: ' + r['reason']} | "
            f"{r['goal_error_m']:.3f} | {r['cycles']} | {r['cycle_ms']} | {r['observe_ms']} | "
            f"{r['image_to_command_ms']} | {r['seconds']} |"
        )
    reached = sum(r["success"] for r in zenoh)
    lines += [
        "",
        f"- routes reached over Zenoh: {reached} of {len(zenoh)} "
        f"(in process: {sum(r['success'] for r in direct)} of {len(direct)})",
        f"- cycle rate over Zenoh: {1e3 / zm:.2f} Hz (camera at {rate:g} Hz); in process: "
        f"{1e3 / dm:.2f} Hz",
        f"- latency per cycle, from the image to the command made of it (over Zenoh the "
        f"frame's age since it was published counts too): {zl:.1f} ms over Zenoh, {dl:.1f} ms "
        f"in process: {zl - dl:+.1f} ms extra, ratio {zl / dl:.2f}x",
        f"- cycle time: {zm:.1f} ms over Zenoh, {dm:.1f} ms in process "
        f"({zm - dm:+.1f} ms, ratio {zm / dm:.2f}x; in process the render is part of the cycle, "
        "over Zenoh it runs in the other process)",
        f"- observe (median): {zo:.1f} ms over Zenoh (waiting for the next frame and "
        f"decoding its JPEG), {do:.1f} ms in process (rendering the view); the rest of a "
        f"cycle (perception, homing, command): {zm - zo:.1f} ms and {dm - do:.1f} ms",
        f"- transport latency (publish to arrival of a frame), median of the routes' "
        f"medians: {statistics.median(lat):.2f} ms"
        if lat
        else "- transport latency: none",
    ]
    return "\n".join(lines)


def route_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the flags of the route-following benchmarks (this one, ``bench_ros2_router``)
    to ``p``, a :class:`tools.kit.Benchmark`'s parser, and return it."""
    p.add_argument("--routes", default="40:42,10:13,22:25", help="START:GOAL,...")
    p.add_argument("--rate", type=float, default=10.0, help="sim serve's camera rate (Hz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-cycles", type=int, default=400, help="a route's cycle budget")
    return p


def main() -> None:
    sys.path.insert(0, str(ROOT))
    from tools.kit import Benchmark

    bench = Benchmark(__doc__, __file__)
    route_arguments(bench.parser)
    a = bench.parse()
    from topo_nav.mapping.store import load_map

    m = load_map(MAP)
    load = os.getloadavg()[0]
    routes = [tuple(r.split(":")) for r in a.routes.split(",")]
    zenoh, direct = [], []
    for start, goal in routes:
        zenoh.append(over_zenoh(m, start, goal, a.rate, a.seed, a.max_cycles))
        print(json.dumps({k: v for k, v in zenoh[-1].items() if k[0] != "_"}), flush=True)
        direct.append(in_process(m, start, goal, a.seed, a.max_cycles))
        print(json.dumps({k: v for k, v in direct[-1].items() if k[0] != "_"}), flush=True)
    bench.publish(section(zenoh, direct, a.rate, load, a.max_cycles))


if __name__ == "__main__":
    main()
