"""rerun is for replay only: a robot follow's command path never imports it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import sys
from topo_nav.cli import build_parser
args = build_parser().parse_args(
    ["follow", "--map", "maps/apartment", "--goal", "42", "--robot", "zenoh:127.0.0.1:9"]
)
import topo_nav.commands.follow, topo_nav.commands._robot_follow, topo_nav.io.zenoh_robot
import topo_nav.navigation.follow, topo_nav.sim.teach_repeat, topo_nav.runlog._writer
from topo_nav.mapping.store import load_map
m = load_map(args.map)
from topo_nav.commands._args import follow_config
follow_config(args.direction, m.camera, planar=True)
print(",".join(sorted(n for n in sys.modules if n.split(".")[0] == "rerun")) or "none")
print("cv2" in sys.modules)
"""


def test_the_robot_follow_path_never_imports_rerun():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, cwd=ROOT
    )
    lines = out.stdout.split()
    assert lines == ["none", "True"], out.stdout  # the vision stack loaded, rerun not


HELP = """
import runpy, sys
sys.argv = ["topo-nav", "follow", "--help"]
try:
    runpy.run_module("topo_nav", run_name="__main__")
except SystemExit:
    pass
print("rerun:", ",".join(sorted(n for n in sys.modules if n.split(".")[0] == "rerun")) or "none")
print("robot flags:", "topo_nav.commands._robot_follow" in sys.modules)
"""


def test_follow_help_never_imports_rerun():
    out = subprocess.run(
        [sys.executable, "-c", HELP], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert "--robot zenoh[:ENDPOINT]" in out.stdout
    assert out.stdout.splitlines()[-2:] == ["rerun: none", "robot flags: True"], out.stdout
