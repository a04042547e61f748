"""What a robot gives navigation through the ``Robot`` protocol, and what it keeps back."""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import pytest

from topo_nav.navigation.robot import Observation, Robot
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.robot import SimRobot, default_config
from topo_nav.vision.camera import Equirectangular

CAM = Equirectangular(64, 32)
START = (2.5, 6.25, 1.0, 0.0)  # the apartment's living room, facing +x
STEP = {2: np.array([0.1, 0.03]), 3: np.array([0.1, 0.03, 0.05])}  # forward, left (and up)


def protocol_members() -> list[str]:
    """The names ``Robot`` declares (methods and properties), read from the class."""
    return sorted(n for n, _ in inspect.getmembers(Robot) if n in vars(Robot) and n[0] != "_")


def what_the_protocol_returns(robot: SimRobot, dim: int) -> dict[str, object]:
    """Call every protocol member once, as navigation would."""
    out: dict[str, object] = {}
    for name in protocol_members():
        member = getattr(robot, name)
        if name == "command":
            out[name] = member(np.zeros(dim))
        else:
            out[name] = member() if callable(member) else member
    return out


def floats_in(value: object) -> list[float]:
    """Every number a returned value holds (images aside: pixels are not poses)."""
    if isinstance(value, Observation):
        return [value.stamp]
    if isinstance(value, tuple | list):
        return [f for v in value for f in floats_in(v)]
    if isinstance(value, int | float) and not isinstance(value, bool):
        return [float(value)]
    return []


@pytest.mark.parametrize("dim", [2, 3])
def test_a_command_moves_the_ground_truth_which_no_protocol_method_returns(dim: int) -> None:
    robot = SimRobot(
        make_world("apartment"), CAM, START, default_config(dim), np.random.default_rng(3)
    )
    assert isinstance(robot, Robot)
    assert set(protocol_members()) == {"dim", "observe", "command", "odometry", "stop"}
    for _ in range(8):
        robot.command(STEP[dim])
    truth = robot.truth()
    # the commands moved and turned the robot (and lifted it, when flying)
    assert math.dist(truth[:2], START[:2]) > 0.3 and truth[1] > START[1]
    assert truth[3] > 0.5  # each step lies to the left of the heading
    assert truth[2] == (pytest.approx(START[2] + 0.4) if dim == 3 else START[2])

    returned = what_the_protocol_returns(robot, dim)
    assert returned["dim"] == dim
    assert returned["command"] is None and returned["stop"] is None
    obs = returned["observe"]
    assert isinstance(obs, Observation)
    assert set(vars(obs)) == {f.name for f in dataclasses.fields(Observation)} == {"image", "stamp"}
    assert obs.image.shape == (32, 64, 3)
    assert obs.stamp == pytest.approx(0.9)  # nine cycles: the zero command above counts
    odom = np.array(returned["odometry"])
    # the robot's own estimate follows the motion but drifts off the truth
    assert 0.0 < math.dist(odom[:3], truth[:3]) < 0.1
    # no number the protocol hands out is a coordinate of the true pose
    leaked = [f for f in floats_in(list(returned.values())) if f in (truth[0], truth[1], truth[3])]
    assert not leaked, f"the protocol returned ground truth {leaked}"
