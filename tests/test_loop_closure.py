"""Loop-closure verification: a place seen again is joined, a look-alike is not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from topo_nav.core.snapshot import Snapshot
from topo_nav.mapping.builder import MapBuilder, MapBuilderConfig
from topo_nav.mapping.closure_checks import cannot_home, column_spread
from topo_nav.mapping.localise import LocaliserConfig
from topo_nav.mapping.merge import close_loops
from topo_nav.navigation.planner import Planner
from topo_nav.records import Frame
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.matching import VisionConfig, match_snapshots

CAMERA = Equirectangular(512, 256)
CONFIG = MapBuilderConfig(
    vision=VisionConfig(planar=True),
    localiser=LocaliserConfig(branching=10, depth=3, train_descriptors=8000),
)


def _landmarks(rng, centre, n, radius=(2.0, 4.0)):
    """``n`` points all round ``centre`` (x, y), 2-4 m away, at heights -1..1 m."""
    a = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(*radius, n)
    return np.stack(
        [centre[0] + r * np.cos(a), centre[1] + r * np.sin(a), rng.uniform(-1, 1, n)], axis=1
    )


def _panel(rng, n=90):
    """A 0.8 x 1 m fixture on a wall 2 m in front (+x) of the origin."""
    return np.stack([np.full(n, 2.0), rng.uniform(-0.4, 0.4, n), rng.uniform(-0.5, 0.5, n)], axis=1)


def _view(points, descriptors, position):
    """The snapshot of ``points`` from ``position`` (x, y, heading 0)."""
    b = points - np.array([position[0], position[1], 0.0])
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    px, _ = CAMERA.pixels_from_bearings(b)
    return Snapshot(px, b, descriptors)


def make_sequence() -> list[Snapshot]:
    """20 keyframes: 0 and 19 in place A, 10 in place B, which has A's fixture in the
    same spot but is otherwise different; the rest elsewhere."""
    rng = np.random.default_rng(3)

    def desc(n):
        return rng.integers(0, 256, (n, 32), dtype=np.uint8)

    panel, panel_desc = _panel(rng), desc(90)
    a_pts = np.vstack([panel, _landmarks(rng, (0, 0), 300)])
    a_desc = np.vstack([panel_desc, desc(300)])
    b_pts = np.vstack([panel + np.array([40.0, 0.0, 0.0]), _landmarks(rng, (40, 0), 300)])
    b_desc = np.vstack([panel_desc, desc(300)])
    views = []
    for k in range(20):
        if k in (0, 19):
            views.append(_view(a_pts, a_desc, (0.3 * (k == 19), 0.1 * (k == 19))))
        elif k == 10:
            views.append(_view(b_pts, b_desc, (40.2, -0.1)))
        else:
            c = (4.0 * k, 10.0)
            views.append(_view(_landmarks(rng, c, 390), desc(390), c))
    return views


@pytest.fixture(scope="module")
def sequence():
    return make_sequence()


def _closures(views, config):
    m = MapBuilder(CAMERA, config).map
    for k, snap in enumerate(views):
        m.add_node(str(k), snap, f"frame{k}", float(k))
    return {frozenset(e) for e in close_loops(m, config).loop_closures()}


def test_column_spread_counts_bands_with_enough_points():
    x = np.array([1.0, 2.0, 50.0, 300.0, 301.0, 511.9])
    assert column_spread(x, 512, 4, 1) == 3  # bands 0, 2 and 3
    assert column_spread(x, 512, 4, 2) == 2  # bands 0 and 2 hold two
    assert column_spread(np.zeros(0), 512, 12) == 0
    with pytest.raises(ValueError, match="bands"):
        column_spread(x, 512, 0)


def test_a_place_seen_again_is_joined_and_a_look_alike_is_not(sequence):
    closures = _closures(sequence, CONFIG)
    assert frozenset({"0", "19"}) in closures
    assert frozenset({"0", "10"}) not in closures
    assert frozenset({"10", "19"}) not in closures


def test_without_the_spread_check_the_look_alike_passes(sequence):
    # The fixture alone verifies: 90 matches in one band, one epipolar geometry.
    closures = _closures(sequence, replace(CONFIG, loop_min_spread=0))
    assert frozenset({"0", "10"}) in closures and frozenset({"0", "19"}) in closures


def test_spread_settings_are_validated():
    with pytest.raises(ValueError, match="loop_min_spread"):
        MapBuilderConfig(loop_min_spread=13)
    with pytest.raises(ValueError, match="loop_spread_bands"):
        MapBuilderConfig(loop_spread_bands=0)


def test_close_loops_replaces_the_closures_of_a_map(sequence):
    m = MapBuilder(CAMERA, CONFIG).map
    for k, snap in enumerate(sequence):
        m.add_node(str(k), snap, f"frame{k}", float(k))
    m.add_edge("3", "15", "loop_closure", None, 10, 10)
    close_loops(m, CONFIG)
    assert {frozenset(e) for e in m.loop_closures()} == {frozenset({"0", "19"})}


def _odometry_pair(odometry, at=(1.5, 0.0), first=(0.0, 0.0, 0.0, 0.0), mirrored=False):
    """A builder holding keyframe 0 (place A from the origin, heading 0; its odometry
    ``first``) and keyframe 1 (A from ``at``, heading 0; its odometry ``odometry``).
    ``mirrored``: keyframe 1 sees half of A's landmarks from ``at`` and the other half
    from the other side of the origin, as look-alikes along a symmetric hall match."""
    rng = np.random.default_rng(5)
    pts = _landmarks(rng, (0, 0), 300, radius=(3.0, 5.0))
    desc = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    builder = MapBuilder(CAMERA, CONFIG)
    for k, (view_at, odo) in enumerate((((0.0, 0.0), first), (at, odometry))):
        frame = Frame(k, float(k), np.zeros((1, 1, 3), np.uint8), odometry=odo)
        view = _view(pts, desc, view_at)
        if k == 1 and mirrored:
            far = _view(pts, desc, (-view_at[0], -view_at[1]))
            half = np.arange(300) % 2 == 1
            view = Snapshot(
                np.where(half[:, None], far.keypoints_px, view.keypoints_px),
                np.where(half[:, None], far.bearings, view.bearings),
                desc,
            )
        builder._new_node(view, frame)
    return builder


@pytest.mark.parametrize(
    ("odometry", "joined"),
    [
        ((1.5, 0.0, 0.0, 0.0), True),  # the odometry agrees: 0 lies behind keyframe 1
        ((0.0, 1.5, 0.0, 0.0), False),  # 0 would lie to the right: 90 deg from the views
        ((1.5, 0.0, 0.0, np.pi / 2), False),  # turned a quarter: the way is off by as much
        ((0.3, 0.6, 0.0, 0.0), True),  # under loop_check_min_m apart: not checked
        ((0.0, 0.0, 0.0, 0.0), True),  # one place by both
        (None, True),  # no odometry, nothing to check against
    ],
)
def test_a_closure_must_point_where_the_odometry_says(odometry, joined):
    builder = _odometry_pair(odometry)
    assert builder.try_loop_closure("1", "0", 0.0) is joined
    assert builder.map.graph.has_edge("0", "1") is joined


@pytest.mark.parametrize(
    ("odometry", "length"),
    [((1.5, 0.0, 0.0, 0.0), 1.5), ((0.3, 0.6, 0.2, 0.0), 0.7), (None, None)],
)
def test_a_closure_is_as_long_as_the_odometry_between_its_keyframes(odometry, length):
    builder = _odometry_pair(odometry)
    assert builder.try_loop_closure("1", "0", 0.0)
    got = builder.map.graph.edges["0", "1"]["length"]
    assert got == (None if length is None else pytest.approx(length))
    if length is not None:  # the planner costs it so, and the follower budgets by it
        assert Planner(builder.map.graph).cost("0", "1") == pytest.approx(length)


def test_a_closure_is_checked_from_both_ends():
    # Keyframe 1's odometry agrees with the views; keyframe 0's heading is a quarter
    # turn off, so the way to 1 seen from 0 is wrong: only the second end's check sees it
    builder = _odometry_pair((1.5, 0.0, 0.0, 0.0), first=(0.0, 0.0, 0.0, np.pi / 2))
    assert not builder.try_loop_closure("1", "0", 0.0)
    assert _odometry_pair((1.5, 0.0, 0.0, 0.0)).try_loop_closure("1", "0", 0.0)


def test_one_place_where_the_odometry_says_two_is_no_closure():
    builder = _odometry_pair((1.5, 0.0, 0.0, 0.0), at=(0.0, 0.0))  # the same view twice
    assert not builder.try_loop_closure("1", "0", 0.0)
    builder.config = replace(builder.config, loop_turn_deg=180.0)
    assert builder.try_loop_closure("1", "0", 0.0)


def test_a_closure_whose_way_home_may_be_reversed_is_no_closure():
    # Half the matches fit the way the odometry says and half the opposite way, on the
    # same epipolar geometry: the direction passes the gate but its sign is a coin flip
    # (the flags of ``flags_for``), so a robot could home along the edge the wrong way
    builder = _odometry_pair((1.5, 0.0, 0.0, 0.0), mirrored=True)
    assert not builder.try_loop_closure("1", "0", 0.0)
    builder.config = replace(builder.config, loop_turn_deg=180.0)
    assert builder.try_loop_closure("1", "0", 0.0)


@pytest.mark.parametrize("first", [(0.0, 0.0, 0.0, 0.0), None])
def test_without_odometry_a_closure_whose_way_home_may_be_reversed_is_no_closure(first):
    # A merge, --extend or close_loops knows no odometry for one end or both: the way
    # home must still be one a robot could follow, whatever way it points
    builder = _odometry_pair(None, first=first, mirrored=True)
    assert not builder.try_loop_closure("1", "0", 0.0)
    assert _odometry_pair(None, first=first).try_loop_closure("1", "0", 0.0)
    builder.config = replace(builder.config, loop_turn_deg=180.0)
    assert builder.try_loop_closure("1", "0", 0.0)


def _match(builder, a, b):
    m = builder.map
    return match_snapshots(m.snapshot(a), m.snapshot(b), np.random.default_rng(0), CONFIG.vision)


def test_without_odometry_views_of_one_place_need_no_way_home():
    # One end sees one place (at home): nothing to home along, so the other end is not
    # asked; an end that cannot home is forgiven when the other end sees one place
    one_place = _match(_odometry_pair(None, at=(0.0, 0.0)), "1", "0")
    reversed_ = _match(_odometry_pair(None, mirrored=True), "1", "0")

    def never():
        raise AssertionError("the other end was matched")

    assert not cannot_home(one_place, never, CAMERA, CONFIG)
    assert not cannot_home(reversed_, lambda: one_place, CAMERA, CONFIG)
    assert cannot_home(reversed_, lambda: reversed_, CAMERA, CONFIG)
    off = replace(CONFIG, loop_turn_deg=180.0)
    assert not cannot_home(reversed_, never, CAMERA, off)
    builder = _odometry_pair(None, at=(0.0, 0.0))  # the same view twice: joined
    assert builder.try_loop_closure("1", "0", 0.0)


def test_the_odometry_check_can_be_turned_off():
    builder = _odometry_pair((0.0, 1.5, 0.0, 0.0))
    builder.config = replace(builder.config, loop_turn_deg=180.0)
    assert builder.try_loop_closure("1", "0", 0.0)


def test_odometry_check_settings_are_validated():
    with pytest.raises(ValueError, match="loop_turn_deg"):
        MapBuilderConfig(loop_turn_deg=-1.0)
    with pytest.raises(ValueError, match="loop_check_min_m"):
        MapBuilderConfig(loop_check_min_m=float("nan"))
