"""Route following over Zenoh on loopback: transport latency, cycle rate, outcome.

Starts ``topo-nav sim serve`` in a second process, follows ``--start`` -> ``--goal``
over ``maps/apartment`` with a ZenohRobot ``--runs`` times, and prints one JSON line
per run, then the same route in direct simulation for comparison::

    .venv/bin/python tools/bench_zenoh_follow.py --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--start", default="40")
    p.add_argument("--goal", default="42")
    p.add_argument("--runs", type=int, default=3)
    a = p.parse_args()
    sys.path.insert(0, str(ROOT))
    from topo_nav.commands._robot_follow import follow_on_robot
    from topo_nav.io.zenoh_robot import ZenohRobot, ZenohRobotConfig
    from topo_nav.mapping._format import load_map
    from topo_nav.sim.teach_repeat import follow_in_sim

    m = load_map(ROOT / "maps" / "apartment")
    for i in range(a.runs):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        cmd = [
            sys.executable,
            "-m",
            "topo_nav",
            "sim",
            "serve",
            "--world",
            "apartment",
            "--map",
            str(ROOT / "maps" / "apartment"),
            "--start",
            a.start,
            "--listen",
            endpoint,
            "--duration",
            "120",
            "--json",
            "--seed",
            str(i),
        ]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        server = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        try:
            cfg = ZenohRobotConfig(
                connect=(endpoint,), ground_truth_topic="/ground_truth/pose", wait_timeout=20.0
            )
            t0 = time.monotonic()
            with ZenohRobot(cfg, expect_size=(512, 256)) as robot:
                run = follow_on_robot(m, robot, a.goal, start=a.start, seed=i)
                stats = robot.stats()
            seconds = time.monotonic() - t0
        finally:
            server.terminate()
            out, _ = server.communicate(timeout=10)
        r = run.to_json()
        print(
            json.dumps(
                {
                    "transport": "zenoh",
                    "success": r["success"],
                    "goal_error_m": r["goal_error_m"],
                    "cycles": r["cycles"],
                    "seconds": round(seconds, 2),
                    **stats,
                    "server": json.loads(out) if out.strip() else None,
                }
            )
        )
    t0 = time.monotonic()
    direct = follow_in_sim(m, "apartment", a.goal, start=a.start).to_json()
    print(
        json.dumps(
            {
                "transport": "direct",
                "success": direct["success"],
                "goal_error_m": direct["goal_error_m"],
                "cycles": direct["cycles"],
                "seconds": round(time.monotonic() - t0, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
