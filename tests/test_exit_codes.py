"""Exit code 3, "no answer", told apart from 1 (a bug) and 2 (bad input), for every
command that can find no answer; and every ``--help`` says what the codes mean."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from topo_nav.cli import EXIT_CODES, _subparsers, build_parser, main
from topo_nav.errors import EXIT_NO_ANSWER


def test_no_answer_is_3_and_distinct():
    from topo_nav import cli

    assert EXIT_NO_ANSWER == 3
    assert len({EXIT_NO_ANSWER, cli.EXIT_INTERNAL, cli.EXIT_INPUT}) == 3
    assert {cli.EXIT_SIGINT, cli.EXIT_SIGTERM} == {130, 143}


def test_every_help_names_the_exit_codes():
    parser = build_parser()
    children = list(_subparsers(parser))
    assert len(children) > 10
    for p in [parser, *children]:
        assert EXIT_CODES in p.format_help().replace("\n", " ").replace("  ", " ") or (
            "3 no answer" in " ".join(p.format_help().split())
        ), p.prog


@pytest.fixture
def flat(tmp_path):
    path = tmp_path / "flat.png"
    cv2.imwrite(str(path), np.full((128, 256, 3), 90, np.uint8))
    return path


def test_homing_vector_without_a_direction_exits_3(flat, capsys):
    assert main(["homing-vector", str(flat), str(flat), "--camera", "equirect", "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["vector"] is None


def test_localise_that_places_no_image_exits_3(tmp_path, capsys):
    flat = tmp_path / "flat512.png"
    cv2.imwrite(str(flat), np.full((256, 512, 3), 90, np.uint8))  # the map camera's size
    assert main(["localise", "--map", "maps/apartment", str(flat), "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["in_map"] is False


def test_follow_that_does_not_arrive_exits_3(monkeypatch, capsys):
    from topo_nav.commands import follow as command

    real = command.follow_config

    def tiny_budget(*args, **kwargs):
        return dataclasses.replace(real(*args, **kwargs), max_cycles=2)

    monkeypatch.setattr(command, "follow_config", tiny_budget)
    argv = ["follow", "--map", "maps/apartment", "--world", "apartment", "--start", "0"]
    assert main([*argv, "--goal", "3", "--no-log", "--json"]) == 3
    out = json.loads(capsys.readouterr().out)
    assert out["success"] is False and out["reason"] != "arrived"


def test_demo_that_does_not_arrive_exits_3(monkeypatch, tmp_path, capsys):
    from topo_nav.sim import demo

    monkeypatch.setattr(demo, "teach_and_repeat", lambda *a, **k: {"success": False})
    assert main(["demo", "--map", str(tmp_path / "m"), "--json"]) == 3
