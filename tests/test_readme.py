"""The README's "Python API" examples run, in order, in one namespace, and do what
their comments say."""

from __future__ import annotations

import csv
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HEADING = "## Python API"


def python_blocks(text: str, heading: str = HEADING) -> list[str]:
    """The fenced ``python`` blocks between ``heading`` and the next level-2 heading."""
    start = text.index(heading + "\n") + len(heading)
    end = text.find("\n## ", start)
    section = text[start : None if end < 0 else end]
    return re.findall(r"^```python\n(.*?)^```$", section, flags=re.S | re.M)


BLOCKS = python_blocks((ROOT / "README.md").read_text())


class Session:
    """Runs the blocks one after another in one namespace, in a scratch directory that
    holds a link to the repository's ``datasets``."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        (workdir / "datasets").symlink_to(ROOT / "datasets")
        self.namespace: dict[str, Any] = {"__name__": "readme"}
        self.done = 0

    def run_through(self, index: int) -> dict[str, Any]:
        here = os.getcwd()
        os.chdir(self.workdir)
        try:
            while self.done <= index:
                code = compile(BLOCKS[self.done], f"README.md python block {self.done + 1}", "exec")
                exec(code, self.namespace)
                self.done += 1
        finally:
            os.chdir(here)
        return self.namespace


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Session:
    return Session(tmp_path_factory.mktemp("readme"))


def test_the_section_has_the_four_examples() -> None:
    assert len(BLOCKS) == 4
    text = "```python\na = 1\n```\n## Python API\n\n```python\nb = 2\n```\n## Next\n```python\n```"
    assert python_blocks(text) == ["b = 2\n"]


def test_homing_from_bearings(session: Session) -> None:
    ns = session.run_through(0)
    v = ns["homing_vector"](ns["current"], ns["home"])
    assert v[0] < 0 and abs(v[1]) < 1e-12  # home lies along -x
    np.testing.assert_allclose(ns["step"].step, [-0.1, 0.0], atol=1e-12)


def locked_opencv() -> bool:
    """Whether this OpenCV is the one ``requirements.lock`` pins, with which the comments'
    figures were printed (SIFT's keypoints differ between OpenCV releases)."""
    import cv2

    lock = (ROOT / "requirements.lock").read_text()
    pinned = re.search(r"^opencv-python-headless==(\S+)", lock, flags=re.M)
    return pinned is not None and pinned.group(1).startswith(cv2.__version__)


def test_a_map_from_an_image_folder(session: Session) -> None:
    ns = session.run_through(1)
    m = ns["topomap"]
    assert len(m) >= 5 and m.graph.number_of_edges() >= len(m) - 1
    assert (session.workdir / "apartment_seq.map" / "map.json").is_file()
    said = re.search(r"# (\d+) nodes, (\d+) edges$", BLOCKS[1], flags=re.M)
    assert said is not None
    if locked_opencv():  # what the comment says is what the locked set prints
        assert (len(m), m.graph.number_of_edges()) == tuple(map(int, said.groups()))


def test_localise_an_image_against_the_map(session: Session) -> None:
    ns = session.run_through(2)
    m, where = ns["topomap"], ns["where"]
    with open(ROOT / "datasets/apartment_seq/poses.csv") as f:
        row = next(r for r in csv.DictReader(f) if r["filename"] == "000024.jpg")
    taken = (float(row["x"]), float(row["y"]))
    # one of the two nodes nearest to where it was taken (SIFT differs between OpenCV
    # 4 and 5, and the frame lies between two nodes)
    ranked = sorted(m.graph.nodes, key=lambda n: math.dist(m.snapshot(n).pose[:2], taken))
    assert where.in_map and where.node in ranked[:2]
    said = re.search(r"# (\S+) True: the nearest node, ([\d.]+) m from", BLOCKS[2])
    assert said is not None
    if locked_opencv():
        assert where.node == said.group(1) == ranked[0]
        assert math.dist(m.snapshot(where.node).pose[:2], taken) == pytest.approx(
            float(said.group(2)), abs=0.005
        )


def test_follow_with_your_own_robot(session: Session) -> None:
    ns = session.run_through(3)
    result, robot, goal = ns["result"], ns["robot"], ns["topomap"].snapshot("3").pose
    assert result.success, result.reason
    assert result.route[0] == "0" and result.route[-1] == "3"
    assert np.hypot(robot.pose[0] - goal[0], robot.pose[1] - goal[1]) < 0.1
