"""What the commands print: the text says what the JSON holds, and why there is no answer."""

from __future__ import annotations

import io
import json

import cv2
import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.commands._args import taught_worlds
from topo_nav.commands.follow import summary_text
from topo_nav.mapping.merge import _merged_meta
from topo_nav.mapping.store import load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.progress import StatusLine
from topo_nav.sim.floorplan import make_world
from topo_nav.sim.teach_repeat import route_map
from topo_nav.vision.camera import Equirectangular


@pytest.fixture(scope="module")
def room_map(tmp_path_factory):
    """A map taught in ``room``, which says so (``meta["source"]``)."""
    m = route_map(make_world("room"), Equirectangular(256, 128), spacing=0.8)
    assert m.meta["source"]["world"] == "room"
    path = tmp_path_factory.mktemp("maps") / "room"
    save_map(m, path)
    return path


def _json(capsys, argv: list[str]) -> dict:
    main(argv)
    return json.loads(capsys.readouterr().out)


def test_follow_refuses_a_map_taught_in_another_world(room_map, capsys):
    argv = ["follow", "--map", str(room_map), "--start", "0", "--goal", "2", "--no-log"]
    assert main([*argv, "--world", "apartment"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"topo-nav: error: {room_map}: the map was taught in the world room, not apartment"
    ]


def test_the_worlds_a_map_was_taught_in():
    world = {"kind": "world", "world": "office", "step": 0.1}
    assert taught_worlds({"source": world}) == {"office"}
    assert taught_worlds({"source": {"kind": "route", "world": "room"}}) == {"room"}
    merged = {"source": {"kind": "merge"}, "merged": [{"source": world}, {"source": None}]}
    assert taught_worlds(merged) == {"office"}
    assert taught_worlds({"source": {"kind": "images", "images": "x"}}) == set()
    assert taught_worlds({}) == set()
    # A merge of merges keeps every part's parts, and the check finds their worlds.
    room = TopoMap(meta={"source": {"kind": "route", "world": "room"}})
    inner = TopoMap(meta=_merged_meta([TopoMap(meta={"source": world}), room], ["a", "b"], None))
    outer = _merged_meta([inner, TopoMap(meta={"source": None})], ["ab", "c"], None)
    assert outer["merged"][0]["merged"] == inner.meta["merged"]
    assert taught_worlds(outer) == {"office", "room"}
    # ``meta`` is free metadata: parts that are no teach run's record count for none.
    assert taught_worlds({"merged": [5, "x", None, {"merged": "y"}]}) == set()
    assert taught_worlds({"merged": {"source": world}}) == set()


def test_follow_text_names_collisions_and_a_leg_from_a_relocalisation():
    out = {
        "success": False,
        "reason": "lost",
        "route": ["0", "1"],
        "cycles": 40,
        "replans": 1,
        "relocalisations": 1,
        "goal_error_m": 1.5,
        "collisions": 7,
        "legs": [
            {"from": "0", "to": "1", "success": False, "cycles": 30},
            {"from": None, "to": "1", "success": False, "cycles": 4},
        ],
    }
    text = summary_text(out).splitlines()
    assert "collisions (ground truth): 7 steps stopped short by a wall" in text
    assert "failed leg 0 -> 1 after 30 cycles" in text
    assert "failed where it relocalised -> 1 after 4 cycles" in text
    assert not any("None" in line for line in text)
    assert not any(
        "collisions" in line for line in summary_text({**out, "collisions": 0}).split("\n")
    )


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_status_line_draws_on_a_terminal_only():
    tty = _Terminal()
    line = StatusLine("follow", stream=tty)
    line._last = -1.0  # the first call draws at once
    line.show("cycle 1, homing to node 3")
    line.close()
    assert tty.getvalue().startswith(
        "\rfollow cycle 1, homing to node 3  ("
    ) and tty.getvalue().endswith("\n")
    quiet, piped = _Terminal(), io.StringIO()
    for stream, enabled in ((quiet, False), (piped, True)):
        off = StatusLine("follow", enabled, stream)
        off.show("cycle 1")
        off.close()
        assert stream.getvalue() == ""


def test_map_info_text_names_what_the_json_holds(room_map, capsys):
    info = _json(capsys, ["map", "info", str(room_map), "--json"])
    assert info["holistic"] == "plain" and info["camera"]["model"] == "equirectangular"
    assert main(["map", "info", str(room_map)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert "holistic     plain (the descriptor of localise --sequence)" in text
    sources = [line for line in text if line.startswith("sources")]
    (a, x), *_, (b, y) = info["node_sources"].items()
    assert sources == [f"sources      node {a} {x} ... node {b} {y} (--json: every node's)"]


def test_world_info_json_holds_the_text_s_figures(capsys):
    info = _json(capsys, ["world", "info", "apartment", "--json"])
    assert main(["world", "info", "apartment"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].endswith(f", {info['wall_faces']} wall faces")
    assert f"teach route: {len(info['teach_route'])} waypoints" in text
    assert info["wall_faces"] == len(make_world("apartment").segments) > 0


def test_localise_says_why_and_shows_each_candidate_s_rms(room_map, tmp_path, capsys):
    m = load_map(room_map)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((128, 256, 3), 127, np.uint8))
    assert main(["localise", "--map", str(room_map), str(blank)]) == 3
    assert capsys.readouterr().out.splitlines() == [
        f"{blank}: not in the map (no features found in the image)"
    ]
    view = tmp_path / "view.png"
    cv2.imwrite(str(view), _render(m))
    got = _json(capsys, ["localise", "--map", str(room_map), str(view), "--json"])
    assert got["images"][0]["features"] > 0 and got["in_map"]
    top = got["candidates"][0]
    assert top["verified"] and top["rms_deg"] is not None and top["rms_deg"] >= 0.0
    assert main(["localise", "--map", str(room_map), str(view)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.endswith(f"{top['inliers']} inliers, rms {top['rms_deg']:.2f} deg)")


def _render(m) -> np.ndarray:
    """The view from node 1's pose in ``room``."""
    from topo_nav.sim.source import render_view

    return render_view(make_world("room"), m.camera, m.node_poses()["1"], seed=0)


def test_not_in_the_map_says_which_check_refused_the_candidates() -> None:
    """Candidates refused by the map's spread or direction check, which each candidate
    names (``refused``), are not reported as short of inliers."""
    from topo_nav.commands.localise import _short_of
    from topo_nav.mapping.place_index import LocaliserConfig

    def seen(*refused):
        return {"features": 900, "candidates": [{"inliers": 30, "refused": r} for r in refused]}

    plain = LocaliserConfig()
    short = f" (no candidate has the {plain.min_inliers} verified inliers the map needs)"
    assert _short_of(seen("inliers", "inliers"), plain) == short
    assert _short_of(seen("inliers", "spread"), plain) == (
        " (candidates with enough inliers were refused for inliers spread round the view)"
    )
    assert _short_of(seen("direction", "spread"), plain) == (
        " (candidates with enough inliers were refused for inliers spread round the view "
        "or a direction to home on)"
    )


def test_localise_checks_every_image_size_before_the_first_is_localised(
    tmp_path, monkeypatch, capsys
) -> None:
    """Images are read one at a time, but their sizes are read from their headers
    first: a wrong one last costs no work on the others."""
    from shared import APARTMENT_MAP

    from topo_nav.mapping.localise import Localiser

    calls: list[int] = []
    monkeypatch.setattr(Localiser, "localise", lambda self, q, exclude=(): calls.append(1))
    rng = np.random.default_rng(0)
    paths = []
    for name, (w, h) in (("a", (512, 256)), ("b", (512, 256)), ("c", (200, 100))):
        path = tmp_path / f"{name}.png"
        cv2.imwrite(str(path), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
        paths.append(str(path))
    assert main(["localise", "--map", str(APARTMENT_MAP), *paths]) == 2
    err = capsys.readouterr().err
    assert "c.png: a 200 x 100 image does not fit the camera's 512 x 256 pixels" in err
    assert calls == []
