"""The generated ``office`` floor: a valid plan, a long teach route, repetitive textures."""

import itertools

import networkx as nx
import numpy as np
import pytest

from topo_nav.sim.floorplan import densify_route, make_world, world_from_plan
from topo_nav.sim.office import OfficeConfig, office_plan, room_kind, route_length
from topo_nav.sim.render import render
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.features import extract_features

SMALL = OfficeConfig(  # a small floor, so that its textures are quick to draw
    seed=3,
    width_m=(24.0, 24.0),
    office_depth_m=(3.4, 3.4),
    band_m=(6.0, 6.0),
    open_m=(6.0, 6.0),
    meeting_width_m=(4.0, 4.0),
    fire_doors=1,
)


@pytest.fixture(scope="module")
def office():
    return make_world("office")


def test_a_building_of_rooms_corridors_and_a_long_route(office):
    kinds = [room_kind(r.name) for r in office.plan.rooms]
    assert kinds.count("office") + kinds.count("meeting") + kinds.count("open") >= 20
    assert kinds.count("open") == 1 and kinds.count("corridor") >= 4
    assert sum(d.name.startswith("fire_") for d in office.plan.doors) == 4
    assert route_length(office.plan) >= 300.0


def test_rooms_do_not_overlap_and_doors_connect_them_all(office):
    rooms = office.plan.rooms
    for a, b in itertools.combinations(rooms, 2):
        ax0, ay0, ax1, ay1 = a.bounds
        bx0, by0, bx1, by1 = b.bounds
        overlap = max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))
        assert overlap < 1e-9, (a.name, b.name)
    g = nx.Graph([d.rooms for d in office.plan.doors])
    assert set(g) == {r.name for r in rooms} and nx.is_connected(g)
    # Loops: the corridors form a ring, and the open area joins the two corridors again.
    assert len(nx.cycle_basis(g)) >= 2


def test_every_door_is_an_opening_in_the_wall_its_two_rooms_share(office):
    plan = office.plan
    for d in plan.doors:
        a, b = (plan.room(n).bounds for n in d.rooms)
        along, line = (0, 1) if d.axis == "x" else (1, 0)  # x-axis door: a wall of constant y
        cx, cy = d.position
        c_along, c_line = (cx, cy) if d.axis == "x" else (cy, cx)
        # One room ends on the door's line where the other begins.
        assert {a[line], a[line + 2]} & {c_line} and {b[line], b[line + 2]} & {c_line}, d.name
        assert (a[line + 2] == c_line) != (b[line + 2] == c_line), d.name
        # The opening, with its jambs, lies inside both rooms' extent along the wall.
        for r in (a, b):
            lo, hi = r[along] + plan.wall_thickness / 2, r[along + 2] - plan.wall_thickness / 2
            assert lo <= c_along - d.width / 2 and c_along + d.width / 2 <= hi, d.name
    # Each opening is a gap in the wall faces: the straight line through it is free.
    for d in plan.doors:
        cx, cy = d.position
        step = (0.0, 0.3) if d.axis == "x" else (0.3, 0.0)
        p, q = (cx - step[0], cy - step[1]), (cx + step[0], cy + step[1])
        assert office.first_hit(p, q) == 1.0, d.name
        assert office.close_doors(d.name).first_hit(p, q) < 1.0, d.name


def test_teach_route_stays_in_free_space_visits_every_room_and_closes(office):
    route = np.array(office.teach_route)
    assert np.allclose(route[0, :2], route[-1, :2])
    for p, q in itertools.pairwise(route):
        assert office.first_hit(p[:2], q[:2]) == 1.0, f"leg {p[:2]} -> {q[:2]} crosses a wall"
    dense = densify_route(route, 0.1)
    assert min(office.clearance(x, y) for x, y, _ in dense[::3]) > 0.25
    where = {office.room_at(x, y) for x, y, _ in dense}
    assert None not in where and where == {r.name for r in office.plan.rooms}


def test_closing_a_fire_door_cuts_the_route_but_leaves_a_way_round(office):
    shut = office.close_doors("fire_s1")
    route = np.array(shut.teach_route)
    assert any(shut.first_hit(p[:2], q[:2]) < 1.0 for p, q in itertools.pairwise(route))
    g = nx.Graph([d.rooms for d in office.plan.doors if d.name != "fire_s1"])
    assert nx.is_connected(g)


def test_the_generator_is_deterministic_for_a_seed_and_varies_with_it():
    a, b = office_plan(OfficeConfig(seed=5)), office_plan(OfficeConfig(seed=5))
    assert a == b and a.teach_route == b.teach_route
    c = office_plan(OfficeConfig(seed=6))
    assert [r.bounds for r in c.rooms] != [r.bounds for r in a.rooms]
    assert c.teach_route != a.teach_route


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="corridor_m"):
        OfficeConfig(corridor_m=(2.5, 2.0))
    with pytest.raises(ValueError, match="leaves no room"):
        OfficeConfig(width_m=(30.0, 30.0))


def test_walls_rearrange_a_shared_pool_of_fixture_panels():
    """Office walls repeat: the same panels recur in many rooms, laid out in a different
    order on every wall, and the wall shows each panel's fixtures (under its cast)."""
    plan = office_plan(SMALL)
    world = world_from_plan(plan)
    walls = plan.wall_texture
    faces = [s for s in world.segments if s.kind == "wall" and room_kind(s.owner) == "office"]
    layouts = {s: walls.layout(s, world.seed, 100) for s in faces}
    rooms_of_panel: dict[int, set[str]] = {}
    for s, lay in layouts.items():
        for k, _ in lay:
            rooms_of_panel.setdefault(k, set()).add(s.owner)
    assert max(len(r) for r in rooms_of_panel.values()) >= 3
    long = [tuple(k for k, _ in lay) for lay in layouts.values() if len(lay) >= 3]
    assert len(long) >= 5 and len(set(long)) == len(long)
    seg = max(faces, key=lambda s: s.length)
    img = walls(seg, world.seed, 100).astype(float)
    k, x = layouts[seg][1]
    tex, mask = walls.panel("office", k, world.seed, 100)
    w = min(tex.shape[1], img.shape[1] - x)
    got, want = img[:, x : x + w][mask[:, :w]], tex[:, :w][mask[:, :w]].astype(float)
    cast = got.sum(axis=0) / np.maximum(want.sum(axis=0), 1.0)
    assert np.all(np.abs(cast - 1.0) < 0.1)
    assert np.abs(got - want * cast).mean() < 3.0
    images = [walls(s, world.seed, 100) for s in faces[:10]]
    for a, b in itertools.combinations(images, 2):
        assert a.shape != b.shape or np.abs(a.astype(int) - b).mean() > 2.0


def test_renders_an_office_view_with_features():
    world = world_from_plan(office_plan(SMALL))
    room = next(r for r in world.plan.rooms if room_kind(r.name) == "office")
    x0, y0, x1, y1 = room.bounds
    cam = Equirectangular(256, 128)
    img = render(world, ((x0 + x1) / 2, (y0 + y1) / 2, 1.0, 0.0), cam)
    assert img.shape == (128, 256, 3) and img.dtype == np.uint8 and img.std() > 10
    corridor = next(r for r in world.plan.rooms if r.name == "corridor_s1").bounds
    other = render(
        world, ((corridor[0] + corridor[2]) / 2, (corridor[1] + corridor[3]) / 2, 1.0, 0.0), cam
    )
    assert np.abs(img.astype(int) - other).mean() > 10
    assert len(extract_features(img).keypoints_px) >= 50
