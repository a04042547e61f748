"""The localiser's verification rules: the fixed inlier count and the a-contrario test
(``LocaliserConfig.verify_rule``), the number of false alarms each candidate carries, and
maps saved before the rule existed."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from seq_map import indexed_sequence_map

from topo_nav.core.acontrario import min_meaningful_inliers
from topo_nav.mapping.localise import Localiser, LocaliserConfig
from topo_nav.mapping.store import load_map, save_map
from topo_nav.mapping.verify import verdict
from topo_nav.sim.source import render_view
from topo_nav.vision.matching import VisionConfig


@pytest.fixture(scope="module")
def small_map():
    """Every fourth frame of the shipped sequence as a node (10 nodes)."""
    return indexed_sequence_map(4)


def test_verdict_follows_the_rule_and_scales_with_matches_tried():
    planar, general = VisionConfig(planar=True), VisionConfig(planar=False)
    ac = LocaliserConfig(verify_rule="a-contrario")
    # 3-point planar samples at 1 degree: 9 of 30 matches are meaningful, 27 of 300 not.
    assert min_meaningful_inliers(30, 3, 1.0) == 9 and min_meaningful_inliers(300, 3, 1.0) == 28
    assert verdict(30, 9, planar, ac)[0] and not verdict(30, 8, planar, ac)[0]
    assert not verdict(300, 27, planar, ac)[0] and verdict(300, 28, planar, ac)[0]
    # General motion draws 8-point samples: more models tried, a higher bar.
    assert not verdict(300, 42, general, ac)[0] and verdict(300, 43, general, ac)[0]
    # The fixed count ignores the matches tried, but reports the same NFA.
    fixed = LocaliserConfig()
    assert verdict(300, 20, planar, fixed)[0] and not verdict(30, 19, planar, fixed)[0]
    assert verdict(300, 20, planar, fixed)[1] == verdict(300, 20, planar, ac)[1] > 0
    assert verdict(3, 3, planar, ac) == (False, math.inf)


def test_a_contrario_rule_finds_the_nodes_and_refuses_an_unmapped_room(small_map):
    from topo_nav.sim.floorplan import make_world

    m, frames, config = small_map
    loc = Localiser(m, dataclasses.replace(config, verify_rule="a-contrario"))
    for i in (0, 7, 14, 21, 30, 39):
        answer = loc.localise_image(frames[i].image_bgr)
        assert answer.in_map
        assert i // 4 - 1 <= int(answer.node) <= min(i // 4 + 1, 9) + 1, i
        flags = [c.verified for c in answer.candidates]
        assert flags == sorted(flags, reverse=True)  # verified ones first
        assert all(c.verified == (c.log10_nfa < 0.0) for c in answer.candidates)
        top = answer.to_json()["candidates"][0]
        assert top["verified"] is True and top["log10_nfa"] < 0.0
    world = make_world("apartment")
    for pose in ((9.0, 1.5, 1.0, 0.3), (10.5, 6.8, 1.0, 2.0)):  # guest room, bedroom
        answer = loc.localise_image(render_view(world, m.camera, pose, seed=3))
        assert not answer.in_map and not any(c.verified for c in answer.candidates)


def test_fixed_count_rule_verifies_by_inliers_and_reports_nfa(small_map):
    m, frames, config = small_map
    answer = Localiser(m, config).localise_image(frames[10].image_bgr)
    assert answer.in_map
    assert all(c.verified == (c.inliers >= config.min_inliers) for c in answer.candidates)
    assert math.isfinite(answer.candidates[0].log10_nfa)
    # A candidate with no RANSAC run (too few matches) has no NFA: null in JSON.
    none = [c for c in answer.to_json()["candidates"] if c["inliers"] == 0]
    assert all(c["log10_nfa"] is None for c in none)


def test_the_rule_is_saved_and_a_map_without_it_loads_with_the_fixed_count(small_map, tmp_path):
    m, _, config = small_map
    ac = dataclasses.replace(config, verify_rule="a-contrario", max_log10_nfa=-1.0)
    before, m.localiser = m.localiser, ac
    try:
        save_map(m, tmp_path / "ac")
    finally:
        m.localiser = before
    assert load_map(tmp_path / "ac").localiser == ac
    doc_path = tmp_path / "ac" / "map.json"
    doc = json.loads(doc_path.read_text())
    for key in ("verify_rule", "max_log10_nfa", "verify_cheirality"):  # as maps once were
        del doc["localiser"][key]
    doc_path.write_text(json.dumps(doc))
    back = load_map(tmp_path / "ac").localiser
    assert back.verify_rule == "min-inliers" and back.min_inliers == config.min_inliers
    doc["localiser"]["verify_rule"] = "nfa"
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="localiser: verify_rule must be one of"):
        load_map(tmp_path / "ac")


def test_bad_rule_settings_name_the_value():
    with pytest.raises(ValueError, match="verify_rule must be one of 'min-inliers'"):
        LocaliserConfig(verify_rule="nfa")
    with pytest.raises(ValueError, match="max_log10_nfa must be a finite number"):
        LocaliserConfig(max_log10_nfa=math.nan)
