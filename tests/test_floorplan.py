"""Floor plans: presets, doors, wall segments, teach routes, motion clipping, world info."""

import itertools
import json

import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.sim.floorplan import PRESETS, densify_route, make_world


def test_apartment_has_rooms_corridor_and_named_doors():
    w = make_world("apartment")
    names = [r.name for r in w.plan.rooms]
    assert "corridor" in names and len(names) - 1 >= 4
    x0, y0, x1, y1 = w.plan.bounds
    assert (x1 - x0, y1 - y0) == (12.0, 8.0)
    assert {d.name for d in w.plan.doors} >= {
        "living_kitchen",
        "living_corridor",
        "kitchen_corridor",
    }


def test_room_preset_size():
    info = make_world("room").info()
    assert info["size_m"] == [6.0, 5.0, 2.5]
    assert info["doors"] == []


def test_unknown_world_and_door_are_named():
    with pytest.raises(ValueError, match="unknown world 'castle'"):
        make_world("castle")
    with pytest.raises(ValueError, match="no door 'hatch'"):
        make_world("apartment", closed_doors=("hatch",))


def test_closed_door_is_a_wall_segment_that_blocks_motion():
    w = make_world("apartment")
    a, b = (4.6, 6.25), (5.4, 6.25)  # straight through living_kitchen
    assert w.first_hit(a, b) == 1.0
    closed = w.close_doors("living_kitchen")
    assert len(closed.segments) == len(w.segments) + 1
    leaves = [s for s in closed.segments if s.kind == "door"]
    assert [s.owner for s in leaves] == ["living_kitchen"]
    t = closed.first_hit(a, b)
    assert t == pytest.approx(0.5, abs=1e-9)
    stop = closed.clip_step(a, b, margin=0.1)
    assert stop[0] == pytest.approx(4.9, abs=1e-9)
    assert closed.open_doors("living_kitchen").first_hit(a, b) == 1.0


def test_clip_step_keeps_z_and_stops_at_walls():
    w = make_world("room")
    end = w.clip_step([5.0, 2.5, 1.0], [7.0, 2.5, 2.0], margin=0.2)
    # The inner wall face is at x = 5.95; stopping 0.2 short is x = 5.75, a quarter of the way.
    assert end[0] == pytest.approx(5.75) and end[2] == pytest.approx(1.375)
    assert np.allclose(w.clip_step([1, 1], [2, 2]), [2, 2])


def test_walls_enclose_every_room():
    """Rays from each room's centre hit a wall within the plan's bounds in every direction."""
    from types import SimpleNamespace

    from topo_nav.sim.render import cast_horizontal

    for name in PRESETS:
        w = make_world(name)
        # The renderer's ray cast on the world's wall segments (no textures needed).
        sc = SimpleNamespace(a=w.walls_xy[:, 0], e=w.walls_xy[:, 1] - w.walls_xy[:, 0])
        bx0, by0, bx1, by1 = w.plan.bounds
        a = np.linspace(-np.pi, np.pi, 720, endpoint=False)
        dirs = np.stack([np.cos(a), np.sin(a)], 1)
        for r in w.plan.rooms:
            x0, y0, x1, y1 = r.bounds
            _, t, _ = cast_horizontal(sc, np.array([(x0 + x1) / 2, (y0 + y1) / 2]), dirs)
            assert np.isfinite(t).all() and t.max() < np.hypot(bx1 - bx0, by1 - by0)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_teach_route_visits_every_room_through_open_doors_and_closes(name):
    w = make_world(name)
    route = np.array(w.teach_route)
    assert np.allclose(route[0, :2], route[-1, :2])
    for p, q in itertools.pairwise(route):
        assert w.first_hit(p[:2], q[:2]) == 1.0, f"leg {p[:2]} -> {q[:2]} crosses a wall"
    dense = densify_route(route, 0.1)
    assert all(w.clearance(x, y) > 0.25 for x, y, _ in dense)
    visited = {w.room_at(x, y) for x, y, _ in dense}
    assert visited == {r.name for r in w.plan.rooms}


def test_closing_a_loop_door_cuts_the_teach_route_but_leaves_a_detour():
    w = make_world("apartment").close_doors("living_kitchen")
    route = np.array(w.teach_route)
    blocked = [w.first_hit(p[:2], q[:2]) < 1.0 for p, q in itertools.pairwise(route)]
    assert any(blocked)
    # Detour living -> corridor -> kitchen through the two corridor doors.
    detour = [(2.5, 6.25), (2.5, 3.75), (6.75, 3.75), (6.75, 6.25)]
    assert all(w.first_hit(p, q) == 1.0 for p, q in itertools.pairwise(detour))


def test_world_info_json(capsys):
    assert main(["world", "info", "apartment", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert set(info) >= {"name", "size_m", "rooms", "doors"}
    assert info["name"] == "apartment" and info["size_m"] == [12.0, 8.0, 2.5]
    kitchen = next(r for r in info["rooms"] if r["name"] == "kitchen")
    assert kitchen["bounds"] == [5.0, 4.5, 8.5, 8.0]
    door = next(d for d in info["doors"] if d["name"] == "living_kitchen")
    assert door["rooms"] == ["living", "kitchen"] and door["position"] == [5.0, 6.25]


def test_world_info_readable_and_errors(capsys, tmp_path):
    assert main(["world", "info", "room"]) == 0
    assert "6 x 5 m" in capsys.readouterr().out
    out = tmp_path / "view.png"
    code = main(
        ["world", "render", "room", "--at", "3,2.5,0", "--image-size", "64x32", "--out", str(out)]
    )
    assert code == 0 and out.stat().st_size > 0
    assert main(["world", "render", "room", "--at", "9,9,0", "--out", str(out)]) == 2
    assert "not inside any room" in capsys.readouterr().err
