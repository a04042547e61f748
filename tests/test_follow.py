"""RouteFollower: arrival and switching, every failure path, edge counts, records.

These tests run the follower's logic in a fast landmark world: a fake robot in the
plane and a fake perception that sees landmark points (true bearings plus noise), so
each failure can be staged exactly. The end-to-end route on rendered images is in
``tests/test_cli_follow.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest

from topo_nav.core.bearings import planar_pair
from topo_nav.core.snapshot import Snapshot
from topo_nav.navigation._run_state import RunState
from topo_nav.navigation.follow import FollowConfig, RouteFollower
from topo_nav.navigation.robot import Observation
from topo_nav.records import CycleRecord, EventRecord, MapRecord
from topo_nav.vision import camera_direction as camera_direction_module
from topo_nav.vision.camera_direction import CameraDirection
from topo_nav.vision.direction import NoDirection
from topo_nav.vision.matching import ViewMatch


class FakeRobot:
    """Holonomic robot in the plane; a wall segment (if any) stops it."""

    dim = 2

    def __init__(self, x: float, y: float, yaw: float, wall=None) -> None:
        self.pose = np.array([x, y, 1.0, yaw])
        self.wall = wall
        self.t = 0.0
        self.stops = 0
        self.steps: list[np.ndarray] = []

    def observe(self) -> Observation:
        self.t += 0.1
        return Observation(np.zeros((2, 2), np.uint8), self.t)

    def command(self, step_body) -> None:
        s = np.asarray(step_body, dtype=float)
        self.steps.append(s)
        c, si = math.cos(self.pose[3]), math.sin(self.pose[3])
        new = self.pose[:2] + np.array([c * s[0] - si * s[1], si * s[0] + c * s[1]])
        if self.wall is not None and crosses(self.pose[:2], new, *self.wall):
            return
        self.pose[:2] = new

    def odometry(self):
        return tuple(float(v) for v in self.pose)

    def stop(self) -> None:
        self.stops += 1

    def truth(self):
        return tuple(float(v) for v in self.pose)


def crosses(p, q, a, b) -> bool:
    def orient(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    a, b = np.asarray(a), np.asarray(b)
    return orient(p, q, a) != orient(p, q, b) and orient(a, b, p) != orient(a, b, q)


LANDMARKS = np.random.default_rng(0).uniform([-1, -1, 0], [11, 11, 2.5], size=(300, 3))


def bearings_at(pose) -> np.ndarray:
    x, y, z, yaw = pose
    d = LANDMARKS - [x, y, z]
    c, s = math.cos(yaw), math.sin(yaw)
    body = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    return body / np.linalg.norm(body, axis=1, keepdims=True)


def node_snapshot(x, y, yaw=0.0) -> Snapshot:
    pose = (x, y, 1.0, yaw)
    b = bearings_at(pose)
    ids = np.arange(len(b), dtype=np.int32)[:, None]
    return Snapshot(np.zeros((len(b), 2)), b, ids, pose=pose)


class FakePerception:
    """Sees every landmark within ``reach`` metres; ``blind`` cycles see nothing.

    A view is a real :class:`Snapshot` whose descriptors are landmark ids; matching
    pairs equal ids and adds bearing noise, and every match is an inlier.
    """

    def __init__(self, robot: FakeRobot, noise_deg: float = 0.1, reach: float = 6.0):
        self.robot = robot
        self.noise = np.deg2rad(noise_deg)
        self.reach = reach
        self.blind_from = -1
        self.blind_until = -1
        self.calls = 0

    def features(self, image) -> Snapshot:
        self.calls += 1
        if self.blind_from <= self.calls < self.blind_until:
            return Snapshot(np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 1), np.int64))
        seen = np.flatnonzero(np.linalg.norm(LANDMARKS - self.robot.pose[:3], axis=1) < self.reach)
        b = bearings_at(self.robot.pose)[seen]
        return Snapshot(np.zeros((len(seen), 2)), b, seen[:, None])

    def match(self, view: Snapshot, node: Snapshot, rng) -> ViewMatch:
        _, vi, ni = np.intersect1d(
            view.descriptors[:, 0], node.descriptors[:, 0], return_indices=True
        )
        cur = view.bearings + rng.normal(0, self.noise, view.bearings.shape)
        cur /= np.maximum(np.linalg.norm(cur, axis=1, keepdims=True), 1e-12)
        noisy = Snapshot(view.keypoints_px, cur, view.descriptors)
        pairs = np.stack([vi, ni], axis=1).astype(np.intp)
        return ViewMatch(noisy, node, pairs, np.ones(len(pairs), bool), planar=True)


class FakeMap:
    def __init__(self, nodes: dict[str, tuple[float, float]], edges) -> None:
        self.graph = nx.Graph()
        for n, (x, y) in nodes.items():
            self.graph.add_node(n, snapshot=node_snapshot(x, y))
        for a, b in edges:
            pa, pb = nodes[a], nodes[b]
            self.graph.add_edge(a, b, length=math.dist(pa, pb), kind="sequential")

    def snapshot(self, n):
        return self.graph.nodes[n]["snapshot"]


# A square loop of nodes 1.5 m apart: 0-1-2-3 along the bottom, back over 4-5-6-7.
NODES = {
    "0": (2.0, 2.0),
    "1": (3.5, 2.0),
    "2": (5.0, 2.0),
    "3": (6.5, 2.0),
    "4": (6.5, 3.5),
    "5": (5.0, 3.5),
    "6": (3.5, 3.5),
    "7": (2.0, 3.5),
}
EDGES = [("0", "1"), ("1", "2"), ("2", "3"), ("3", "4"), ("4", "5"), ("5", "6"), ("6", "7")]
EDGES += [("7", "0")]


def nearest_node(robot: FakeRobot):
    def relocalise(image):
        d = {n: math.dist(robot.pose[:2], p) for n, p in NODES.items()}
        return min(d, key=d.get)

    return relocalise


def make(robot, config=None, nodes=NODES, edges=EDGES, relocaliser=None, **kw):
    records = []
    perception = FakePerception(robot)
    fake_map = FakeMap(nodes, edges)
    kw.setdefault("node_poses", lambda n: fake_map.snapshot(n).pose)
    follower = RouteFollower(
        fake_map,
        robot,
        perception,
        relocaliser or nearest_node(robot),
        config or FollowConfig(),
        observer=records.append,
        ground_truth=robot.truth,
        **kw,
    )
    return follower, perception, records


def goal_error(robot, node) -> float:
    return math.dist(robot.pose[:2], NODES[node])


def events(records, kind):
    return [r for r in records if isinstance(r, EventRecord) and r.kind == kind]


def test_route_along_nodes_reaches_the_goal_without_stopping():
    robot = FakeRobot(*NODES["0"], yaw=1.0)
    follower, _, records = make(robot)
    result = follower.run("3", np.random.default_rng(1), start="0")
    assert result.success, result.reason
    assert result.route == ["0", "1", "2", "3"]
    assert [(leg.from_node, leg.to_node) for leg in result.legs] == [
        ("0", "1"),
        ("1", "2"),
        ("2", "3"),
    ]
    assert all(leg.success for leg in result.legs)
    assert goal_error(robot, "3") < 0.05
    assert result.replans == 0 and result.relocalisations == 0
    assert result.edge_stats["0-1"].attempts == 1 and result.edge_stats["0-1"].successes == 1
    # Moving on without stopping: no zero step before the goal, and one stop (at the end).
    n_before_goal = sum(leg.cycles for leg in result.legs[:-1])
    assert min(np.linalg.norm(s) for s in robot.steps[:n_before_goal]) > 0.02
    assert robot.stops == 1
    assert isinstance(records[0], MapRecord) and len(records[0].node_ids) == 8
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    assert len(cycles) == result.cycles
    assert cycles[-1].distance_to_goal == pytest.approx(goal_error(robot, "3"), abs=1e-9)
    assert [e.data["node"] for e in events(records, "arrival")] == ["1", "2", "3"]


def test_switching_by_the_next_node_matching_better():
    # The robot stands past node 1, nearer node 2, and node 1's pass threshold cannot be
    # met: it moves on because node 2 now matches better, without going back to 1.
    robot = FakeRobot(4.6, 2.1, yaw=0.0)
    cfg = FollowConfig(pass_error_rad=1e-9)
    follower, _, _ = make(robot, cfg)
    xs = []
    command = robot.command
    robot.command = lambda s: (command(s), xs.append(robot.pose[0]))
    result = follower.run("2", np.random.default_rng(2), start="0")
    assert result.success, result.reason
    assert result.route == ["0", "1", "2"]
    assert result.legs[0].cycles == 1 and result.legs[0].reason == "reached"
    assert min(xs) > 4.5
    assert goal_error(robot, "2") < 0.05


def test_start_away_from_any_node_first_localises():
    robot = FakeRobot(4.1, 2.6, yaw=2.0)
    follower, _, records = make(robot)
    result = follower.run("7", np.random.default_rng(3))
    assert result.success, result.reason
    assert result.relocalisations == 1
    assert result.legs[0].from_node is None and result.legs[0].to_node == "1"
    assert result.route[0] == "1" and result.route[-1] == "7"
    assert goal_error(robot, "7") < 0.05
    assert events(records, "relocalised")[0].data["node"] == "1"


def test_start_view_not_in_the_map_is_a_clear_failure():
    robot = FakeRobot(4.0, 2.5, yaw=0.0)
    follower, _, _ = make(robot, relocaliser=lambda image: None)
    result = follower.run("3", np.random.default_rng(4))
    assert not result.success
    assert result.reason == "the start view is not in the map"
    assert result.cycles == 0


def test_no_route_and_unknown_goal_are_results():
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    nodes = {**NODES, "far": (9.0, 9.0)}
    follower, _, _ = make(robot, nodes=nodes)
    result = follower.run("far", np.random.default_rng(5), start="0")
    assert not result.success and result.reason == "no path from '0' to 'far'"
    result = follower.run("nowhere", np.random.default_rng(5), start="0")
    assert not result.success and result.reason == "goal node 'nowhere' is not in the map"


def test_lost_stops_relocalises_and_replans():
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    follower, perception, records = make(robot, FollowConfig(retreat=False))
    perception.blind_from, perception.blind_until = 3, 8  # 5 blind cycles on leg 0-1
    result = follower.run("3", np.random.default_rng(6), start="0")
    assert result.success, result.reason
    assert len(events(records, "lost")) == 1
    assert result.relocalisations == 1 and result.replans == 1
    lost_leg = next(leg for leg in result.legs if not leg.success)
    assert lost_leg.reason == "lost" and (lost_leg.from_node, lost_leg.to_node) == ("0", "1")
    assert result.edge_stats["0-1"].failures == 1
    assert goal_error(robot, "3") < 0.05
    assert robot.stops >= 2


class KickedRobot(FakeRobot):
    """A robot whose ``kick_at``-th command is replaced by ``kick`` (body frame): the
    step a wrong match set asks for. Its odometry knows the step, as a robot's does."""

    def __init__(self, *args, kick_at: int, kick, **kw) -> None:
        super().__init__(*args, **kw)
        self.kick_at, self.kick = kick_at, np.asarray(kick, dtype=float)

    def command(self, step_body) -> None:
        super().command(self.kick if len(self.steps) + 1 == self.kick_at else step_body)


class DarkPerception(FakePerception):
    """Sees nothing where ``y`` is above ``dark_y`` (the far side of a dark room)."""

    dark_y = 2.3

    def features(self, image) -> Snapshot:
        if self.robot.pose[1] > self.dark_y:
            self.calls += 1
            return Snapshot(np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 1), np.int64))
        return super().features(image)


def kicked_run(config: FollowConfig):
    # On leg 0-1 the third command throws the robot 0.5 m to the side into the dark,
    # where nothing matches and the relocaliser finds nothing.
    robot = KickedRobot(*NODES["0"], yaw=0.0, kick_at=3, kick=(0.0, 0.5))
    follower, _, records = make(robot, config, relocaliser=lambda image: None)
    follower.perception = DarkPerception(robot)
    path: list[np.ndarray] = []
    follower.observer = lambda r: (records.append(r), path.append(robot.pose[:2].copy()))
    return follower.run("2", np.random.default_rng(21), start="0"), robot, records, path


def test_lost_after_a_step_drives_back_to_where_the_target_last_matched():
    result, robot, records, path = kicked_run(FollowConfig())
    assert result.success, result.reason
    assert result.relocalisations == 0 and result.replans == 0
    (lost,) = events(records, "lost")
    assert lost.data == {"reason": "retreat", "node": "1"}
    assert "back by odometry to where it last matched" in lost.text
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    seen = next(c.pose for c in reversed(cycles) if c.inliers and c.cycle <= 3)
    assert max(p[1] for p in path) > DarkPerception.dark_y  # it was in the dark
    # it came back out of the dark (to within 0.25 max_step of the last view) and on
    back = min(math.dist(p, seen[:2]) for p in path[8:])
    assert back < 0.25 * FollowConfig().homing.max_step
    assert goal_error(robot, "2") < 0.05
    # Without the retreat it stands in the dark and asks the relocaliser again and again.
    result, robot, records, _ = kicked_run(FollowConfig(retreat=False, max_relocalisations=3))
    assert not result.success and result.reason == "lost, and too many relocalisations"
    assert result.relocalisations == 3 and robot.pose[1] > DarkPerception.dark_y


def test_a_retreat_is_made_once_then_the_robot_relocalises():
    # Blind everywhere for a long spell: one retreat to the last view, still nothing
    # there, so it relocalises (the nearest node) as before, from where it last saw.
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    follower, perception, records = make(robot)
    n = FollowConfig().lost_cycles
    perception.blind_from, perception.blind_until = 3, 3 + 3 * n  # retreat, then 2 tries
    result = follower.run("3", np.random.default_rng(6), start="0")
    assert result.success, result.reason
    lost = events(records, "lost")
    assert [e.data["reason"] for e in lost] == ["retreat", "lost", "lost"]
    assert result.relocalisations == 2
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    last_view = cycles[1].pose  # cycle 2 homed on node 1, then the robot stepped on
    at_first_relocalisation = cycles[1 + 2 * n].pose  # cycle 2 + 2n
    assert math.dist(last_view[:2], at_first_relocalisation[:2]) < 0.04
    assert goal_error(robot, "3") < 0.05


def test_blocked_leg_fails_its_edge_and_replans_through_the_loop():
    # A wall across the bottom between nodes 1 and 2: the robot cannot pass.
    wall = ((4.25, 1.0), (4.25, 2.8))
    robot = FakeRobot(*NODES["0"], yaw=0.0, wall=wall)
    follower, _, records = make(robot, FollowConfig(stall_cycles=15))
    result = follower.run("3", np.random.default_rng(7), start="0")
    assert result.success, result.reason
    assert result.replans >= 1
    assert result.edge_stats["1-2"].failures >= 1
    assert result.edge_stats["1-2"].successes == 0
    assert events(records, "edge_failed")[0].data["edge"] == ["1", "2"]
    # Back to 1 and round the loop: 1-0-7-6-5-4-3.
    assert result.route[-4:] == ["6", "5", "4", "3"]
    assert goal_error(robot, "3") < 0.05


def test_leg_budget_marks_the_edge_failed():
    wall = ((4.25, 1.0), (4.25, 2.8))
    robot = FakeRobot(*NODES["1"], yaw=0.0, wall=wall)
    cfg = FollowConfig(leg_budget_min_cycles=5, leg_budget_factor=1.0, stall_cycles=500)
    follower, _, _ = make(robot, cfg, edges=[("1", "2")])
    result = follower.run("2", np.random.default_rng(8), start="1")
    assert not result.success
    failed = [leg for leg in result.legs if not leg.success]
    assert failed[0].reason.startswith("no arrival within 15 cycles")
    # Failed twice (once, then as a last resort), then blocked: no route is left.
    assert result.edge_stats["1-2"].failures == 2
    assert result.reason == "no path from '1' to '2' with 1 edge(s) blocked or failed"


def test_epipolar_direction_is_chosen_by_configuration(monkeypatch):
    calls = []

    def counting(self, match, rng):
        calls.append(self.method)
        return estimate(self, match, rng)

    estimate = CameraDirection.estimate
    monkeypatch.setattr(CameraDirection, "estimate", counting)
    robot = FakeRobot(*NODES["0"], yaw=0.5)
    follower, _, _ = make(robot, FollowConfig(direction="epipolar"))
    result = follower.run("2", np.random.default_rng(9), start="0")
    assert result.success, result.reason
    # Every cycle but the goal's last (the controller said arrived) asks the estimator.
    assert len(calls) >= result.cycles - 1 and set(calls) == {"epipolar"}
    assert goal_error(robot, "2") < 0.05
    calls.clear()
    robot2 = FakeRobot(*NODES["0"], yaw=0.5)
    follower2, _, _ = make(robot2)
    assert follower2.run("2", np.random.default_rng(9), start="0").success
    assert calls == []  # the paper's law needs no estimator


def test_records_carry_no_ground_truth_without_the_hooks():
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    records = []
    fake_map = FakeMap(NODES, EDGES)  # its snapshots do carry poses
    follower = RouteFollower(
        fake_map, robot, FakePerception(robot), nearest_node(robot), observer=records.append
    )
    assert follower.run("1", np.random.default_rng(11), start="0").success
    assert records[0].node_poses == {}
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    assert cycles and all(c.pose is None and c.home_pose is None for c in cycles)
    assert all(c.distance_to_goal is None for c in cycles)


def test_start_at_goal_converges_on_it():
    robot = FakeRobot(NODES["2"][0] + 0.2, NODES["2"][1] - 0.1, yaw=0.0)
    follower, _, _ = make(robot)
    result = follower.run("2", np.random.default_rng(10), start="2")
    assert result.success
    assert result.route == ["2"]
    assert goal_error(robot, "2") < 0.05


class OneWrongMatch(FakePerception):
    """Every match pairs two of its landmarks (the first and the middle one) the wrong way round."""

    def match(self, view: Snapshot, node: Snapshot, rng) -> ViewMatch:
        m = super().match(view, node, rng)
        pairs = m.pairs.copy()
        k = len(pairs) // 2
        pairs[[0, k], 1] = pairs[[k, 0], 1]
        return ViewMatch(m.current, m.home, pairs, m.inlier_mask, planar=True)


@pytest.mark.parametrize("near_home_rad", [None, 0.03])
def test_near_home_a_wrong_match_is_left_out_of_the_step(near_home_rad):
    """One wrong match keeps the law's RMS error above arrival, so the robot arrives only
    once its error has settled (``settle_cycles``); leaving the match out arrives at once."""
    robot = FakeRobot(NODES["2"][0] + 0.05, NODES["2"][1] - 0.03, yaw=0.0)
    config = FollowConfig(near_home_rad=near_home_rad, max_cycles=60)
    follower = RouteFollower(
        FakeMap(NODES, EDGES), robot, OneWrongMatch(robot), nearest_node(robot), config
    )
    result = follower.run("2", np.random.default_rng(10), start="2")
    assert result.success and goal_error(robot, "2") < 0.05
    if near_home_rad is None:
        assert result.cycles > config.settle_cycles
    else:
        assert result.cycles <= 3


def test_planar_pair_drops_rows_near_vertical_in_either_view():
    c = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 0.5], [0.0, -2.0, 0.0], [1.0, 0.0, 0.0]])
    h = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.1, 0.0, 1.0]])
    pc, ph = planar_pair(c, h)
    np.testing.assert_allclose(pc, [[2**-0.5, 2**-0.5], [0.0, -1.0]])
    np.testing.assert_allclose(ph, [[1.0, 0.0], [0.0, 1.0]])  # rows stay paired
    with pytest.raises(ValueError, match="planar_pair needs two"):
        planar_pair(c, h[:2])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"direction": "compass"}, "direction must be one of"),
        ({"pass_error_rad": 0.0}, "pass_error_rad must be a positive number"),
        ({"planner": None}, "planner must be a PlannerConfig"),
        ({"lost_cycles": 0}, "lost_cycles must be at least 1"),
        ({"max_replans": -1}, "max_replans must be >= 0"),
        ({"near_min_inliers": -1}, "near_min_inliers must be >= 0"),
        ({"near_home_rad": 0.0}, "near_home_rad must be None or a positive number"),
    ],
)
def test_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        replace(FollowConfig(), **kwargs)


@pytest.mark.parametrize("method", ["bisector", "epipolar", "epipolar-refined"])
def test_vision_perception_points_home_on_rendered_views(method):
    from topo_nav.navigation.follow import VisionPerception
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render
    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.direction import estimate_home_direction
    from topo_nav.vision.matching import VisionConfig, snapshot_from_image

    world, cam = make_world("room"), Equirectangular(256, 128)
    home = snapshot_from_image(render(world, (3.0, 2.5, 1.0, 0.0), cam), cam)
    here = render(world, (2.0, 3.0, 1.0, 0.7), cam)
    perception = VisionPerception(cam, VisionConfig(planar=True))
    rng = np.random.default_rng(0)
    view = perception.features(here)
    assert view.thumbnail is None  # a frame's view needs none
    match = perception.match(view, home, rng)
    assert match.inliers >= 30 and match.planar
    d = estimate_home_direction(match, method, rng).vector
    # Home is at (+1, -0.5) in the world; in the body frame (yaw 0.7) that is:
    c, s = math.cos(0.7), math.sin(0.7)
    truth = np.array([c * 1.0 + s * -0.5, -s * 1.0 + c * -0.5])
    cos = float(d[:2] @ truth / np.linalg.norm(d[:2]) / np.linalg.norm(truth))
    assert cos > math.cos(math.radians(20))


def _no_direction(match, method, rng, *args, **kwargs):
    raise NoDirection("no direction (staged)")


def test_no_direction_ends_in_recovery_not_motion(monkeypatch):
    # Every estimate answers "no direction": the robot never moves; after
    # no_direction_cycles blind cycles it stops, relocalises and replans, and the run
    # ends when the relocalisations run out.
    monkeypatch.setattr(camera_direction_module, "estimate_home_direction", _no_direction)
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    start = robot.pose.copy()
    cfg = FollowConfig(
        direction="epipolar",
        on_no_direction="recover",
        no_direction_cycles=3,
        max_relocalisations=2,
    )
    follower, _, records = make(robot, cfg)
    result = follower.run("3", np.random.default_rng(11), start="0")
    assert not result.success
    assert result.reason == "no direction, and too many relocalisations"
    assert result.relocalisations == 2
    assert np.array_equal(robot.pose, start)
    assert max(np.linalg.norm(s) for s in robot.steps) == 0.0
    lost = events(records, "lost")
    assert len(lost) == 3 and {e.data["reason"] for e in lost} == {"no direction"}
    failed = [leg for leg in result.legs if not leg.success]
    assert [leg.reason for leg in failed] == ["no direction"] * 3
    assert all(leg.cycles == 3 for leg in failed)
    assert robot.stops >= 3


@pytest.mark.parametrize("staged", ["no direction", "flagged"])
def test_a_short_spell_without_direction_waits_then_goes_on(monkeypatch, staged):
    # Two blind cycles (fewer than no_direction_cycles): two zero steps, no recovery.
    # A direction given with flags counts as no direction (the follower has a next cycle).
    from dataclasses import replace

    calls = []
    estimate = camera_direction_module.estimate_home_direction

    def flaky(match, method, rng, *args, **kwargs):
        calls.append(1)
        if len(calls) > 3:  # cycle 1 asks for the target and the next node, cycle 2 the target
            return estimate(match, method, rng, *args, **kwargs)
        if staged == "no direction":
            raise NoDirection("no direction (staged)")
        d = estimate(match, method, rng, *args, **kwargs)
        return replace(d, confidence=replace(d.confidence, flags=("reversed (staged)",)))

    monkeypatch.setattr(camera_direction_module, "estimate_home_direction", flaky)
    robot = FakeRobot(*NODES["0"], yaw=0.5)
    cfg = FollowConfig(direction="epipolar", on_no_direction="recover", on_flagged="no-direction")
    follower, _, records = make(robot, cfg)
    result = follower.run("2", np.random.default_rng(12), start="0")
    assert result.success, result.reason
    assert result.relocalisations == 0 and not events(records, "lost")
    assert [float(np.linalg.norm(s)) for s in robot.steps[:2]] == [0.0, 0.0]
    assert np.linalg.norm(robot.steps[2]) > 0.02
    assert goal_error(robot, "2") < 0.05


def test_the_follower_asks_its_cameras_gate_and_flags(monkeypatch):
    """As ``homing-vector`` does: a pinhole's follower flags a direction whose matches
    share too little (``flags_for``); a follower without a camera takes the defaults. A
    follower that steps on a flagged answer (``on_flagged="step"``, the default) does not
    search for a reversed rival nor weigh its inliers' similarity; one that takes flags as
    no direction does both."""
    from topo_nav.navigation.perception import VisionPerception
    from topo_nav.vision.camera import Equirectangular, Pinhole
    from topo_nav.vision.confidence import (
        DEFAULT_FLAGS,
        DEFAULT_GATE,
        Confidence,
        flags_for,
        gate_for,
    )

    seen = []
    estimate = CameraDirection.estimate

    def spy(self, match, rng):
        seen.append((self.gate, self.flags))
        return estimate(self, match, rng)

    monkeypatch.setattr(CameraDirection, "estimate", spy)
    robot = FakeRobot(*NODES["0"], yaw=0.5)
    follower, _, _ = make(robot, FollowConfig(direction="epipolar", max_cycles=3))
    follower.run("2", np.random.default_rng(12), start="0")
    assert seen and all(g is DEFAULT_GATE and f is DEFAULT_FLAGS for g, f in seen)
    pinhole = Pinhole(64, 48, [[50, 0, 32], [0, 50, 24], [0, 0, 1]])
    few = Confidence(40, 0.08, 1.0, front_share=1.0, sign_votes=30)  # 8% of matches fit
    for camera, flagged in ((pinhole, True), (Equirectangular(64, 32), False)):
        robot = FakeRobot(*NODES["0"], yaw=0.5)
        follower = RouteFollower(FakeMap(NODES, EDGES), robot, VisionPerception(camera),
                                 nearest_node(robot))  # fmt: skip
        assert follower.direction.gate is gate_for(camera)
        stepping = replace(flags_for(camera), max_rival_share=math.inf, min_inlier_similarity=0.0)
        assert follower.direction.flags == stepping
        assert bool(follower.direction.flags.flags(few)) is flagged, camera
        wary = FollowConfig(on_flagged="no-direction")
        careful = RouteFollower(FakeMap(NODES, EDGES), robot, VisionPerception(camera),
                                nearest_node(robot), wary)  # fmt: skip
        assert careful.direction.flags is flags_for(camera)
    assert math.isfinite(flags_for(Equirectangular(64, 32)).max_rival_share)


def test_by_default_no_direction_falls_back_to_the_law(monkeypatch):
    # The default (on_no_direction="law"): every estimate answers "no direction", and
    # the robot homes on the paper's bisector law over the same verified matches.
    monkeypatch.setattr(camera_direction_module, "estimate_home_direction", _no_direction)
    robot = FakeRobot(*NODES["0"], yaw=0.5)
    follower, _, records = make(robot, FollowConfig(direction="epipolar"))
    result = follower.run("2", np.random.default_rng(12), start="0")
    assert result.success, result.reason
    assert result.relocalisations == 0 and not events(records, "lost")
    assert np.linalg.norm(robot.steps[0]) > 0.02
    assert goal_error(robot, "2") < 0.05


def test_a_flagged_direction_is_stepped_on_by_default(monkeypatch):
    # on_flagged="step" (the default, measured at night): the flags do not stop a step.
    from dataclasses import replace

    estimate = camera_direction_module.estimate_home_direction

    def flagged(match, method, rng, *args, **kwargs):
        d = estimate(match, method, rng, *args, **kwargs)
        return replace(d, confidence=replace(d.confidence, flags=("reversed (staged)",)))

    monkeypatch.setattr(camera_direction_module, "estimate_home_direction", flagged)
    robot = FakeRobot(*NODES["0"], yaw=0.5)
    follower, _, _ = make(robot, FollowConfig(direction="epipolar", on_no_direction="recover"))
    result = follower.run("2", np.random.default_rng(12), start="0")
    assert result.success, result.reason
    assert np.linalg.norm(robot.steps[0]) > 0.02
    with pytest.raises(ValueError, match="on_flagged must be 'step' or 'no-direction'"):
        FollowConfig(on_flagged="refuse")


def test_on_no_direction_is_checked():
    with pytest.raises(ValueError, match="on_no_direction must be 'law' or 'recover'"):
        FollowConfig(on_no_direction="wait")


class ExperienceMap(FakeMap):
    """A FakeMap whose node snapshots see other landmark ids (another appearance) and
    whose learned experiences see the true ones."""

    def __init__(self, nodes, edges, changed=()):
        super().__init__(nodes, edges)
        self.learned = {n: [] for n in nodes}
        for n in changed:
            s = self.snapshot(n)
            self.learned[n].append(s)
            other = Snapshot(s.keypoints_px, s.bearings, s.descriptors + 10_000, pose=s.pose)
            self.graph.nodes[n]["snapshot"] = other

    def experiences(self, n):
        return [self.snapshot(n), *self.learned[n]]


def test_legs_home_on_the_closest_experience():
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    records = []
    m = ExperienceMap(NODES, EDGES, changed=("1", "2"))
    follower = RouteFollower(
        m, robot, FakePerception(robot), nearest_node(robot), observer=records.append
    )
    result = follower.run("3", np.random.default_rng(13), start="0")
    assert result.success, result.reason
    assert result.route == ["0", "1", "2", "3"] and result.relocalisations == 0
    assert goal_error(robot, "3") < 0.05
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    assert min(r.inliers for r in cycles) >= 50  # every cycle matched a seen experience
    # Without the experiences (taught snapshots only) the changed nodes match nothing:
    # lost on the way to 1, the robot goes round the loop the other way.
    robot2 = FakeRobot(*NODES["0"], yaw=0.0)
    plain = FakeMap(NODES, EDGES)
    plain.graph = m.graph
    follower2 = RouteFollower(
        plain, robot2, FakePerception(robot2), nearest_node(robot2), FollowConfig()
    )
    other = follower2.run("3", np.random.default_rng(13), start="0")
    assert "1" not in other.route and "2" not in other.route
    assert other.legs[0].reason == "lost" and other.relocalisations >= 1


def test_learn_keeps_the_view_at_each_node_reached():
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    follower, _, _ = make(robot, FollowConfig(learn=True))
    result = follower.run("3", np.random.default_rng(14), start="0")
    assert result.success, result.reason
    assert sorted(result.learned) == ["1", "2", "3"]  # the start was not reached by a leg
    for n, snap in result.learned.items():
        taught = follower.map.snapshot(n)
        assert snap.pose == taught.pose and len(snap) > 50
        # The view was taken close to the node: its bearings nearly the taught ones.
        _, vi, ni = np.intersect1d(
            snap.descriptors[:, 0], taught.descriptors[:, 0], return_indices=True
        )
        cos = np.sum(snap.bearings[vi] * taught.bearings[ni], axis=1)
        assert np.degrees(np.median(np.arccos(np.clip(cos, -1, 1)))) < 3.0
    robot2 = FakeRobot(*NODES["0"], yaw=0.0)
    follower2, _, _ = make(robot2)
    assert follower2.run("3", np.random.default_rng(14), start="0").learned == {}


def _match_all(current: Snapshot, home: Snapshot) -> ViewMatch:
    """Every landmark both views hold, as verified matches."""
    _, ci, hi = np.intersect1d(
        current.descriptors[:, 0], home.descriptors[:, 0], return_indices=True
    )
    pairs = np.stack([ci, hi], axis=1).astype(np.intp)
    return ViewMatch(current, home, pairs, np.ones(len(pairs), bool), planar=True)


def angle_diff(a: float, b: float) -> float:
    return math.remainder(a - b, math.tau)


@pytest.mark.parametrize("yaw", [0.0, 0.9, -2.5])
def test_bridge_direction_is_the_map_pair_rotated_into_the_view(yaw):
    from topo_nav.navigation._bridge import bridge_goal, bridge_step, target_direction

    a, b = node_snapshot(3.5, 2.0), node_snapshot(4.7, 2.9, yaw=0.4)
    here = node_snapshot(3.5, 2.0, yaw=yaw)  # standing at a, turned by yaw
    d = target_direction(_match_all(here, a), _match_all(a, b), np.random.default_rng(0))
    assert d is not None
    true = math.atan2(0.9, 1.2) - yaw  # b seen from a, in the turned body frame
    assert abs(angle_diff(math.atan2(d[1], d[0]), true)) < math.radians(0.5)
    # In the odometry frame: 1.5 m along d from (1, 1) facing 0.3 ...
    goal = bridge_goal((1.0, 1.0, 1.0, 0.3), d, 1.5)
    assert math.dist(goal, (1.0, 1.0)) == pytest.approx(1.5)
    heading = math.atan2(goal[1] - 1.0, goal[0] - 1.0)
    assert abs(angle_diff(heading, math.atan2(d[1], d[0]) + 0.3)) < 1e-9
    # ... and the steps toward it: at most max_step long, None once within tolerance.
    step = bridge_step((1.0, 1.0, 1.0, 0.3), goal, 0.15, 0.04)
    assert np.linalg.norm(step) == pytest.approx(0.15)
    assert abs(angle_diff(math.atan2(step[1], step[0]), math.atan2(d[1], d[0]))) < 1e-9
    assert bridge_step((*goal, 1.0, 2.0), goal, 0.15, 0.04) is None


class GapPerception(FakePerception):
    """Node ``gap``'s snapshot does not match a view taken farther than ``within`` metres
    from it (say its room is dark at night); the taught snapshots still match it."""

    def __init__(self, robot: FakeRobot, gap: str, within: float) -> None:
        super().__init__(robot)
        self.gap, self.within = gap, within

    def match(self, view: Snapshot, node: Snapshot, rng) -> ViewMatch:
        m = super().match(view, node, rng)
        far = math.dist(self.robot.pose[:2], NODES[self.gap]) > self.within
        if view.pose is None and node.pose == (*NODES[self.gap], 1.0, 0.0) and far:
            return ViewMatch(m.current, node, m.pairs[:3], np.ones(3, bool), planar=True)
        return m


@pytest.mark.parametrize("bridge", [True, False])
def test_a_target_that_does_not_match_from_the_node_before_it_is_bridged(bridge):
    robot = FakeRobot(*NODES["1"], yaw=0.7)
    records: list = []
    follower = RouteFollower(
        FakeMap(NODES, EDGES),
        robot,
        GapPerception(robot, "2", within=0.7),
        nearest_node(robot),
        FollowConfig(bridge=bridge, max_relocalisations=3),
        observer=records.append,
    )
    result = follower.run("3", np.random.default_rng(9), start="1")
    if not bridge:  # standing at 1 it never sees 2: lost, and the long way round the loop
        assert result.success, result.reason
        assert events(records, "lost") and not events(records, "bridge")
        assert result.route == ["1", "1", "0", "7", "6", "5", "4", "3"]
        return
    assert result.success, result.reason
    assert result.route == ["1", "2", "3"] and result.relocalisations == 0
    assert not events(records, "lost")
    (bridged,) = events(records, "bridge")
    assert bridged.data["from"] == "1" and bridged.data["to"] == "2"
    assert bridged.data["length"] == pytest.approx(1.5) and bridged.data["inliers"] == 3
    assert goal_error(robot, "3") < 0.05


@pytest.mark.parametrize("near_min_inliers", [12, 0])
def test_not_in_the_map_falls_back_on_the_nodes_around_the_leg(near_min_inliers):
    # Node 1 does not match from 0 (no bridging here) and the relocaliser finds nothing:
    # the view of the lost cycle still matches node 0, where the robot stands.
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    records: list = []
    follower = RouteFollower(
        FakeMap(NODES, EDGES),
        robot,
        GapPerception(robot, "1", within=0.7),
        lambda image: None,
        FollowConfig(near_min_inliers=near_min_inliers, bridge=False, max_relocalisations=3),
        observer=records.append,
    )
    result = follower.run("3", np.random.default_rng(6), start="0")
    found = events(records, "relocalised")
    if near_min_inliers == 0:  # "not in the map" each time: the same target until no budget
        assert not result.success and result.reason == "lost, and too many relocalisations"
        assert [e.data["node"] for e in found] == [None] * 3 and result.replans == 0
        return
    assert result.success, result.reason
    assert found[0].data["near_route"] and found[0].data["node"] == "0"
    assert found[0].data["inliers"] >= near_min_inliers and result.replans >= 1
    # From 0 the planner goes round the loop, away from the edge that failed.
    assert result.route[-4:] == ["6", "5", "4", "3"]
    assert goal_error(robot, "3") < 0.05


def test_a_bug_in_the_estimator_stops_the_run_instead_of_being_recovered(monkeypatch):
    # Only NoDirection means "no direction": any other error inside the estimator is a
    # bug, and the follower lets it through rather than recovering from it.
    def broken(match, method, rng, *args, **kwargs):
        raise ValueError("index 7 is out of bounds (staged bug)")

    monkeypatch.setattr(camera_direction_module, "estimate_home_direction", broken)
    robot = FakeRobot(*NODES["0"], yaw=0.0)
    cfg = FollowConfig(direction="epipolar", on_no_direction="recover")
    follower, _, _ = make(robot, cfg)
    with pytest.raises(ValueError, match="staged bug"):
        follower.run("3", np.random.default_rng(11), start="0")


@pytest.mark.parametrize("moved", [0.0, 0.5])
def test_lost_where_it_arrived_the_leg_starts_again_from_that_node(moved):
    # Lost on leg 1 -> 2 and "not in the map": a robot that odometry says still stands
    # where it reached node 1 takes the leg again from node 1, so that it can bridge the
    # gap; one that has moved since starts it from nowhere, as before.
    robot = FakeRobot(*NODES["1"], yaw=0.0)
    follower, perception, records = make(
        robot, FollowConfig(near_min_inliers=0), relocaliser=lambda image: None
    )
    run = RunState("3", arrived=("1", np.array(NODES["1"])))
    follower._start_leg(run, "1", "2")
    robot.pose[0] += moved
    view = perception.features(None)
    assert (
        follower._recover(run, robot.observe(), view, "lost", "lost", np.random.default_rng(0))
        is None
    )
    assert run.relocalisations == 1 and events(records, "relocalised")[-1].data["node"] is None
    assert run.current.to_node == "2"
    assert run.current.from_node == (None if moved else "1")
    assert run.bridge is None and not run.bridge_tried  # a fresh leg: free to bridge


@pytest.mark.parametrize("way_round", [True, False])
def test_lost_where_it_arrived_on_a_blocked_edge_the_route_goes_round(way_round):
    # Lost twice on leg 1 -> 2, "not in the map" both times, the robot still where it
    # reached node 1: the first time it takes the leg again from node 1; the second
    # failure blocks the edge (max_edge_failures 2), and the planner's way round the
    # loop, from node 1, is taken instead of the blocked leg. With the loop closed too
    # (edge 7-0 blocked) there is no way round, and the leg starts again from node 1.
    robot = FakeRobot(*NODES["1"], yaw=0.0)
    follower, perception, records = make(
        robot, FollowConfig(near_min_inliers=0), relocaliser=lambda image: None,
        blocked=() if way_round else [("7", "0")],
    )  # fmt: skip
    run = RunState("3", arrived=("1", np.array(NODES["1"])))
    follower._start_leg(run, "1", "2")
    view = perception.features(None)
    rng = np.random.default_rng(0)
    for _ in range(2):
        assert follower._recover(run, robot.observe(), view, "lost", "lost", rng) is None
    assert ("1", "2") in follower.planner.blocked
    if not way_round:
        assert run.replans == 0 and not events(records, "replanned")
        assert (run.current.from_node, run.current.to_node) == ("1", "2")
        return
    assert run.replans == 1
    assert run.planned == ["1", "0", "7", "6", "5", "4", "3"]
    assert run.current.to_node == "1" and run.current.from_node is None
    assert events(records, "replanned")[-1].data["start"] == "1"
