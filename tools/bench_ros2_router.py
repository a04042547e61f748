"""Route following over Zenoh through a router, as ROS 2 nodes on ``rmw_zenoh`` meet
(issue 21): the follower and ``sim serve`` each connect to a Zenoh router (the
``eclipse-zenoh`` package in router mode, standing in for ``rmw_zenohd``) and listen on
ports of their own, against the two connected directly, the server listening. With
Jazzy's keys and with Humble's (``TypeHashNotSupported``). Writes the ``ros2_router``
section of ``BENCHMARKS.md`` (``--no-write``: print only)::

    nice -n 5 .venv/bin/python tools/bench_ros2_router.py

Each route runs once per transport (``tools/bench_zenoh_follow.py``'s ``over_zenoh``);
figures are medians over every cycle of every route of a transport, and the ratios are
against the direct transport measured in the same run.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_zenoh_follow import MAP, free_endpoint, over_zenoh, route_arguments  # noqa: E402

from tools.kit import Benchmark  # noqa: E402

#: A Zenoh router on ``argv[1]`` until its stdin closes.
ROUTER = (
    "import sys\n"
    "from topo_nav.io.rmw_zenoh import open_session, session_config\n"
    "s = open_session(session_config('router', listen=(sys.argv[1],)))\n"
    "print('router up', flush=True)\n"
    "sys.stdin.read()\n"
    "s.close()\n"
)


def start_router() -> tuple[subprocess.Popen, str]:
    """A router process on a free loopback port, and its endpoint."""
    endpoint = free_endpoint()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", ROUTER, endpoint],
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    if proc.stdout.readline().strip() != "router up":
        proc.kill()
        raise RuntimeError("the Zenoh router did not start")
    return proc, endpoint


def _median(runs: list[dict[str, Any]], key: str) -> float:
    return 1e3 * statistics.median([v for r in runs for v in r[key]])


def section(by: dict[str, list[dict[str, Any]]], rate: float, load: float) -> str:
    """The Markdown of the ``ros2_router`` section."""
    lines = [
        "## Route following through a Zenoh router (issue 21)",
        "",
        f"`topo-nav sim serve --world apartment --rate {rate:g}` and a ZenohRobot follower "
        "(`follow_on_robot`, as `topo-nav follow --robot zenoh`) in two processes: connected "
        "directly (the server listens), or both connected to a Zenoh router (eclipse-zenoh in "
        "router mode, as `rmw_zenohd`) with `--ros-distro jazzy` or `humble` keys. Medians "
        "over every cycle of every route of a transport; ratios against the direct one in "
        f"this run. Load average when it started: {load:.1f} on {os.cpu_count()} cores "
        "(shared).",
        "",
        "| transport | reached | goal error (m, median) | cycle (ms) | ratio | image to command "
        "(ms) | ratio | transport latency (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    base = by["direct"]
    bc, bl = _median(base, "_intervals"), _median(base, "_latency")
    for name, runs in by.items():
        c, lat = _median(runs, "_intervals"), _median(runs, "_latency")
        tl = [r["latency_ms"]["median"] for r in runs if "latency_ms" in r]
        reached = sum(r["success"] for r in runs)
        err = statistics.median(r["goal_error_m"] for r in runs)
        lines.append(
            f"| {name} | {reached} of {len(runs)} | {err:.3f} | {c:.1f} | {c / bc:.2f} | "
            f"{lat:.1f} | {lat / bl:.2f} | {statistics.median(tl) if tl else float('nan'):.2f} |"
        )
    lines += ["", "Routes: " + ", ".join(r["route"] for r in base) + "."]
    return "\n".join(lines)


def main() -> None:
    bench = Benchmark(__doc__, __file__)
    route_arguments(bench.parser)
    a = bench.parse()
    from topo_nav.mapping.store import load_map

    m = load_map(MAP)
    load = os.getloadavg()[0]
    routes = [tuple(r.split(":")) for r in a.routes.split(",")]
    by: dict[str, list[dict[str, Any]]] = {
        "direct": [],
        "via router, jazzy": [],
        "via router, humble": [],
    }
    router, endpoint = start_router()
    try:
        for start, goal in routes:
            args = (m, start, goal, a.rate, a.seed, a.max_cycles)
            for name, kw in (
                ("direct", {}),
                ("via router, jazzy", {"router": endpoint}),
                ("via router, humble", {"router": endpoint, "distro": "humble"}),
            ):
                by[name].append(over_zenoh(*args, **kw))
                shown = {k: v for k, v in by[name][-1].items() if k[0] != "_"}
                print(json.dumps(shown), flush=True)
    finally:
        router.communicate(input="", timeout=30)
    bench.publish(section(by, a.rate, load))


if __name__ == "__main__":
    main()
