"""Properties that hold for every input, checked by hypothesis (shrinking finds the
degenerate inputs that seeded loops miss).

Derandomised with a modest number of examples, so a CI run is reproducible and fast.
"""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace
from typing import Any

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from topo_nav.core.bearings import MIN_LANDMARKS, check_bearings
from topo_nav.core.epipolar import relative_pose
from topo_nav.core.homing import homing_vector
from topo_nav.core.rotations import rotation_2d, rotation_from_rpy
from topo_nav.navigation.planner import NoRoute, PlannerConfig, Route, plan_route
from topo_nav.ros2.cdr import fields
from topo_nav.vision.camera import Equirectangular, Fisheye, Pinhole

PROPERTY = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
FEW = settings(PROPERTY, max_examples=25)

ANGLE = st.floats(-math.pi, math.pi)
COORD = st.floats(-1.0, 1.0)


def rows(d: int) -> st.SearchStrategy[tuple[float, ...]]:
    """One bearing row of dimension ``d``, not too short to have a direction."""
    return st.tuples(*[COORD] * d).filter(lambda r: math.hypot(*r) > 0.05)


@st.composite
def matched(draw: st.DrawFn, d: int, max_n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Current and home bearings of the same landmarks, ``(N, d)`` each."""
    n = draw(st.integers(MIN_LANDMARKS[d], max_n))
    same = st.lists(rows(d), min_size=n, max_size=n)
    return np.array(draw(same)), np.array(draw(same))


@st.composite
def rotations(draw: st.DrawFn, d: int) -> np.ndarray:
    if d == 2:
        return rotation_2d(draw(ANGLE))
    return rotation_from_rpy(draw(ANGLE), draw(st.floats(-1.5, 1.5)), draw(ANGLE))


DIMS = pytest.mark.parametrize("d", [2, 3])
# Separation angles come from arccos, whose slope is unbounded at 0 and pi: a rounding
# error of 1e-16 in a dot product of nearly (anti)parallel bearings moves an angle by
# up to ~1e-8 rad. So the equalities below hold to 1e-6, not to the last bit.
ATOL = 1e-6


# --- homing_vector (Eq. 16-19) -------------------------------------------------------


@DIMS
@PROPERTY
@given(data=st.data())
def test_rotating_the_current_view_rotates_the_homing_vector(d: int, data: st.DataObject) -> None:
    """Separation angles are rotation-invariant and the bisectors turn with the view:
    ``V(c R^T, h) = R V(c, h)``."""
    (c, h), R = data.draw(matched(d)), data.draw(rotations(d))
    for pairs, weighting in (("ring", "linear"), ("all", "cosine")):
        v = homing_vector(c, h, pairs, weighting)
        np.testing.assert_allclose(homing_vector(c @ R.T, h, pairs, weighting), R @ v, atol=ATOL)


@DIMS
@PROPERTY
@given(data=st.data())
def test_rotating_the_home_view_changes_nothing(d: int, data: st.DataObject) -> None:
    """Home enters only through its separation angles: ``V(c, h R^T) = V(c, h)``."""
    (c, h), R = data.draw(matched(d)), data.draw(rotations(d))
    for pairs, weighting in (("ring", "linear"), ("all", "cosine")):
        v = homing_vector(c, h, pairs, weighting)
        np.testing.assert_allclose(homing_vector(c, h @ R.T, pairs, weighting), v, atol=ATOL)


@DIMS
@PROPERTY
@given(data=st.data())
def test_row_lengths_do_not_matter(d: int, data: st.DataObject) -> None:
    c, h = data.draw(matched(d))
    scale = st.lists(st.floats(1e-3, 1e3), min_size=len(c), max_size=len(c)).map(np.array)
    sc, sh = data.draw(scale), data.draw(scale)
    v = homing_vector(c, h, "all")
    np.testing.assert_allclose(homing_vector(c * sc[:, None], h * sh[:, None], "all"), v, atol=ATOL)


@DIMS
@PROPERTY
@given(data=st.data())
def test_at_home_the_homing_vector_is_exactly_zero(d: int, data: st.DataObject) -> None:
    c, _ = data.draw(matched(d))
    for pairs, weighting in itertools.product(("ring", "all"), ("linear", "cosine")):
        assert not np.any(homing_vector(c, c, pairs, weighting))


@DIMS
@PROPERTY
@given(data=st.data())
def test_the_landmark_order_does_not_matter(d: int, data: st.DataObject) -> None:
    """Any permutation with every pair; a rotation or reversal of the ring's order."""
    c, h = data.draw(matched(d))
    perm = np.array(data.draw(st.permutations(range(len(c)))))
    v = homing_vector(c, h, "all", "cosine")
    np.testing.assert_allclose(homing_vector(c[perm], h[perm], "all", "cosine"), v, atol=ATOL)
    shift = data.draw(st.integers(0, len(c) - 1))
    ring = homing_vector(c, h, "ring")
    np.testing.assert_allclose(
        homing_vector(np.roll(c, shift, 0), np.roll(h, shift, 0)), ring, atol=ATOL
    )
    np.testing.assert_allclose(homing_vector(c[::-1], h[::-1]), ring, atol=ATOL)


# --- check_bearings ------------------------------------------------------------------


@DIMS
@PROPERTY
@given(data=st.data())
def test_check_bearings_gives_unit_rows_and_is_idempotent(d: int, data: st.DataObject) -> None:
    # every normal float: rows whose squares overflow or underflow included
    magnitude = st.floats(2.3e-308, 1.7e308) | st.floats(-1.7e308, -2.3e-308) | st.just(0.0)
    row = st.tuples(*[magnitude] * d).filter(lambda r: any(r))
    b = np.array(data.draw(st.lists(row, min_size=1, max_size=6)))
    u = check_bearings(b)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=0, atol=4e-16)
    np.testing.assert_allclose(check_bearings(u), u, rtol=0, atol=4e-16)
    # the direction of every row is kept: u is a positive multiple of b
    big = np.abs(b).max(axis=1, keepdims=True)
    np.testing.assert_allclose(u * np.linalg.norm(b / big, axis=1, keepdims=True), b / big)


@pytest.mark.parametrize("row", [(0.0, 1.3407807929942597e154), (1e-200, 0.0)])
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_check_bearings_at_the_ends_of_the_float_range(row: tuple[float, float]) -> None:
    """The two inputs hypothesis shrank to when the property above ran over every float."""
    np.testing.assert_allclose(
        check_bearings(np.array([row])), [[0.0, 1.0]] if row[0] == 0 else [[1.0, 0.0]]
    )


# --- cameras: pixels -> bearings -> pixels ------------------------------------------


SIZE = st.integers(64, 1280)


@PROPERTY
@given(w=SIZE, h=SIZE, data=st.data())
def test_equirectangular_round_trip(w: int, h: int, data: st.DataObject) -> None:
    # the poles (v = 0, v = h) have no azimuth; keep a hundredth of a pixel off them
    u = data.draw(st.lists(st.floats(0.0, w, exclude_max=True), min_size=1, max_size=8))
    v = data.draw(st.lists(st.floats(0.01, h - 0.01), min_size=len(u), max_size=len(u)))
    px = np.stack([u, v], axis=1)
    cam = Equirectangular(w, h)
    back, ok = cam.pixels_from_bearings(cam.bearings_from_pixels(px))
    assert ok.all()
    du = (back[:, 0] - px[:, 0] + w / 2) % w - w / 2  # u wraps around
    np.testing.assert_allclose(du, 0.0, atol=1e-7 * w)
    np.testing.assert_allclose(back[:, 1], px[:, 1], atol=1e-6 * h)


@st.composite
def matrices(draw: st.DrawFn, w: int, h: int, focal: tuple[float, float]) -> np.ndarray:
    f = draw(st.floats(*focal)) * max(w, h)
    aspect = draw(st.floats(0.8, 1.25))
    cx = w / 2 + draw(st.floats(-0.1, 0.1)) * w
    cy = h / 2 + draw(st.floats(-0.1, 0.1)) * h
    return np.array([[f, 0.0, cx], [0.0, f * aspect, cy], [0.0, 0.0, 1.0]])


def assert_round_trip(cam: Fisheye | Pinhole, rays: np.ndarray) -> None:
    """Visible pixels of ``rays``: pixels -> bearings -> pixels is the identity, and the
    bearings are the rays'."""
    px, ok = cam.pixels_from_bearings(rays)
    assume(ok.any())
    px = px[ok]
    b = cam.bearings_from_pixels(px)
    back, ok_back = cam.pixels_from_bearings(b)
    assert ok_back.all()
    np.testing.assert_allclose(back, px, atol=1e-6)
    unit = rays[ok] / np.linalg.norm(rays[ok], axis=1, keepdims=True)
    np.testing.assert_allclose(b, unit, atol=1e-8)


OPTICAL_RAYS = st.lists(
    st.tuples(COORD, COORD, st.floats(-0.3, 1.0)).filter(lambda r: math.hypot(*r) > 0.05),
    min_size=1,
    max_size=8,
)


@PROPERTY
@given(w=SIZE, h=SIZE, data=st.data())
def test_pinhole_round_trip(w: int, h: int, data: st.DataObject) -> None:
    k1, k2 = data.draw(st.floats(-0.3, 0.3)), data.draw(st.floats(-0.1, 0.1))
    p1, p2 = data.draw(st.floats(-0.01, 0.01)), data.draw(st.floats(-0.01, 0.01))
    cam = Pinhole(w, h, data.draw(matrices(w, h, (0.3, 2.0))), np.array([k1, k2, p1, p2, 0.0]))
    assert_round_trip(cam, np.array(data.draw(OPTICAL_RAYS)))


@PROPERTY
@given(w=SIZE, h=SIZE, data=st.data())
def test_fisheye_round_trip(w: int, h: int, data: st.DataObject) -> None:
    d = [data.draw(st.floats(-0.05, 0.05)) for _ in range(4)]
    cam = Fisheye(w, h, data.draw(matrices(w, h, (0.15, 0.6))), np.array(d))
    rays = data.draw(st.lists(rows(3), min_size=1, max_size=8))
    assert_round_trip(cam, np.array(rays))


# --- relative_pose -------------------------------------------------------------------


@st.composite
def scenes(draw: st.DrawFn, planar: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact bearings of random points seen from two poses: ``(R, t, points_home)``."""
    yaw = draw(ANGLE)
    roll, pitch = (0.0, 0.0) if planar else (draw(ANGLE), draw(st.floats(-1.5, 1.5)))
    R = rotation_from_rpy(roll, pitch, yaw)
    t = np.array(draw(rows(3)))
    if planar:
        t[2] = 0.0
        if np.hypot(t[0], t[1]) < 0.05:
            t[0] = 0.5
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(8, 30))
    points = rng.normal(size=(n, 3)) * draw(st.floats(1.0, 20.0))
    return R, t / np.linalg.norm(t), points


@pytest.mark.parametrize("planar", [False, True])
@PROPERTY
@given(data=st.data())
def test_relative_pose_recovers_the_motion_from_exact_bearings(
    planar: bool, data: st.DataObject
) -> None:
    R, t, points = data.draw(scenes(planar))
    current = points @ R.T + t
    # keep points off both camera centres and off the baseline (no direction, no parallax)
    far = np.linalg.norm(points, axis=1) > 0.2
    far &= np.linalg.norm(current, axis=1) > 0.2
    far &= np.linalg.norm(np.cross(points, current @ R), axis=1) > 0.05
    if planar:
        far &= np.abs(points[:, 2]) > 0.1  # the planar solver needs elevation
    points, current = points[far], current[far]
    assume(len(points) >= 8)
    R_est, t_est = relative_pose(current, points, planar=planar)
    np.testing.assert_allclose(R_est, R, atol=1e-6)
    np.testing.assert_allclose(t_est, t, atol=1e-6)


# --- plan_route against brute force --------------------------------------------------


@st.composite
def graphs(draw: st.DrawFn) -> tuple[nx.Graph, list[tuple[str, str]], str, str]:
    n = draw(st.integers(2, 6))
    nodes = [f"n{i}" for i in range(n)]
    possible = list(itertools.combinations(nodes, 2))
    edges = draw(st.lists(st.sampled_from(possible), unique=True, max_size=len(possible)))
    g = nx.Graph()
    g.add_nodes_from(nodes)
    for a, b in edges:
        g.add_edge(a, b, length_m=draw(st.floats(0.0, 3.0)))
    blocked = draw(st.lists(st.sampled_from(edges), unique=True)) if edges else []
    s, goal = draw(st.sampled_from(nodes)), draw(st.sampled_from(nodes))
    return g, blocked, s, goal


@PROPERTY
@given(case=graphs())
def test_plan_route_is_optimal_against_brute_force(case: Any) -> None:
    g, blocked, s, goal = case
    cut = {frozenset(e) for e in blocked}
    cost = {
        frozenset(e): max(d["length_m"], PlannerConfig().min_cost) for *e, d in g.edges(data=True)
    }
    best = 0.0 if s == goal else math.inf
    middle = [n for n in g.nodes if n not in (s, goal)]
    for r in range(len(middle) + 1):
        for mid in itertools.permutations(middle, r):
            legs = [frozenset(p) for p in itertools.pairwise((s, *mid, goal))]
            if s != goal and all(leg in cost and leg not in cut for leg in legs):
                best = min(best, sum(cost[leg] for leg in legs))
    route = plan_route(g, s, goal, blocked=blocked)
    if math.isinf(best):
        assert isinstance(route, NoRoute)
        return
    assert isinstance(route, Route)
    assert (route.start, route.goal) == (s, goal)
    legs = [frozenset(leg) for leg in route.legs]
    assert all(leg in cost and leg not in cut for leg in legs)
    assert route.cost == pytest.approx(sum(cost[leg] for leg in legs))
    assert route.cost == pytest.approx(best)


# --- CDR: encode, then decode with mcap_ros2 ----------------------------------------

_INTS = {
    "uint8": (0, 2**8 - 1),
    "byte": (0, 2**8 - 1),
    "int8": (-(2**7), 2**7 - 1),
    "uint16": (0, 2**16 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}
_TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"), max_size=6)


def _scalar(base: str) -> st.SearchStrategy[Any]:
    if base == "bool":
        return st.booleans()
    if base in _INTS:
        return st.integers(*_INTS[base])
    if base == "float32":
        return st.floats(width=32, allow_nan=False)
    if base == "float64":
        return st.floats(allow_nan=False)
    if base == "string":
        return _TEXT
    return message(base)


def message(name: str) -> st.SearchStrategy[dict[str, Any]]:
    """A random message of type ``name``: every field, nested messages included."""
    out = {}
    for f in fields(name):
        value = _scalar(f.base)
        if f.array == -1:
            value = st.lists(value, max_size=4)
        elif f.array is not None:
            value = st.lists(value, min_size=f.array, max_size=f.array)
        out[f.name] = value
    return st.fixed_dictionaries(out)


def plain(value: Any) -> Any:
    """A decoded message as dicts, lists and Python scalars."""
    if isinstance(value, SimpleNamespace) or hasattr(value, "__slots__"):
        names = getattr(value, "__slots__", None) or vars(value)
        return {k: plain(getattr(value, k)) for k in names if not k.startswith("_")}
    if isinstance(value, bytes | bytearray | memoryview):
        return list(bytes(value))
    if isinstance(value, list | tuple | np.ndarray):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _datatypes() -> list[str]:
    from topo_nav.ros2.messages import CUSTOM, CUSTOM_PACKAGE, STANDARD

    return [
        *(n.replace("/", "/msg/") for n in STANDARD),
        *(f"{CUSTOM_PACKAGE}/msg/{c}" for c in CUSTOM),
    ]


@pytest.mark.parametrize("datatype", _datatypes())
@FEW
@given(data=st.data())
def test_cdr_round_trip_through_mcap_ros2s_decoder(datatype: str, data: st.DataObject) -> None:
    from mcap_ros2._dynamic import generate_dynamic

    from topo_nav.ros2.cdr import encode
    from topo_nav.ros2.messages import schema_text

    msg = data.draw(message(datatype))
    decode = generate_dynamic(datatype, schema_text(datatype))[datatype]
    assert plain(decode(encode(datatype, msg))) == msg
