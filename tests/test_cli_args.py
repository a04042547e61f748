"""Shared command-line helpers: poses, sizes, images, and choices read from the library."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.commands._args import (
    DIRECTIONS,
    HOMING_WORLDS,
    LANDMARK_WORLDS,
    WORLDS,
    parse_pose,
    parse_size,
    read_image,
    tile_scale,
    with_tile_scale,
)
from topo_nav.errors import InputError

ROOT = Path(__file__).resolve().parent.parent
#: Builds the parsers of the commands that own no heavy imports, then lists what loaded.
PROBE = """
import argparse, importlib, sys
sub = argparse.ArgumentParser().add_subparsers()
for name in ("sim", "world", "follow"):
    importlib.import_module("topo_nav.commands." + name).register(sub)
print(" ".join(m for m in sys.modules if m == "cv2" or m.startswith("topo_nav.sim")))
"""


def test_building_the_parsers_imports_neither_sim_nor_cv2():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.split() == []


def test_choices_are_the_librarys():
    from topo_nav.commands._map_build import HOLISTIC
    from topo_nav.mapping.holistic import PRESETS as HOLISTIC_PRESETS
    from topo_nav.sim.floorplan import PRESETS
    from topo_nav.sim.landmarks import LANDMARK_WORLDS as DIMS
    from topo_nav.vision.direction import ESTIMATORS

    assert list(WORLDS) == sorted(PRESETS) and "room" in WORLDS and "paper2d" not in WORLDS
    assert list(LANDMARK_WORLDS) == list(DIMS)
    assert list(HOMING_WORLDS) == [*DIMS, *PRESETS] and len(HOMING_WORLDS) == len(DIMS) + len(
        PRESETS
    )
    assert list(DIRECTIONS) == ["auto", *ESTIMATORS]  # every name runs an estimator
    assert list(HOLISTIC) == list(HOLISTIC_PRESETS)  # every name has its preset, in order


def test_condition_names_are_the_simulators():
    """``--condition`` offers ``topo_nav.sim.condition_names.NAMES``, a list apart from the
    conditions (which load OpenCV): the conditions' documented table names exactly
    those, in order, ``Conditions`` takes each, and the names the conditions' code looks
    for (``"name" in conditions``, ``conditions.rng("name")``) are exactly them: none
    offered that does nothing."""
    import ast
    import re

    from topo_nav.sim import conditions
    from topo_nav.sim.condition_names import NAMES

    documented = re.findall(r"^- ``([a-z-]+)``:", conditions.__doc__ or "", re.MULTILINE)
    assert documented == list(NAMES)
    for name in NAMES:
        assert conditions.Conditions((name,)).names == (name,)
    with pytest.raises(ValueError, match="unknown condition 'fog'"):
        conditions.Conditions(("fog",))
    looked_for: set[str] = set()
    for path in (ROOT / "topo_nav" / "sim" / "conditions").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare) and isinstance(node.ops[0], (ast.In, ast.NotIn)):
                words = [node.left]
            elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "rng":
                words = node.args[:1]
            elif isinstance(node, ast.IfExp) and isinstance(node.test, ast.Compare):
                # "night" if "night" in conditions else "moving-light": the name it asks
                words = [node.body, node.orelse] if isinstance(node.test.ops[0], ast.In) else []
            else:
                continue
            looked_for |= {w.value for w in words if isinstance(w, ast.Constant)}
    looked_for = {w for w in looked_for if isinstance(w, str)}
    assert looked_for == set(NAMES)  # every name does something, and nothing else is asked


def test_parse_pose_fills_z_and_names_the_flag():
    assert parse_pose("1,2,0.5") == (1.0, 2.0, 1.0, 0.5)
    assert parse_pose("1,2,0.5", z=0.8) == (1.0, 2.0, 0.8, 0.5)
    assert parse_pose("1,2,3,-1") == (1.0, 2.0, 3.0, -1.0)
    for bad in ("1,2", "1,2,3,4,5", "a,b,c", "1,nan,0"):
        with pytest.raises(InputError, match=r"--start must be x,y,yaw or x,y,z,yaw"):
            parse_pose(bad, "--start")


def test_parse_size():
    assert parse_size("512x256") == (512, 256) and parse_size("64X32") == (64, 32)
    with pytest.raises(InputError, match="--image-size must look like WIDTHxHEIGHT"):
        parse_size("big")
    with pytest.raises(InputError, match="--size must be at least 16x16"):
        parse_size("8x64", "--size", minimum=16)


def test_read_image(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, (18, 27, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    assert np.array_equal(read_image(tmp_path / "a.png"), img)
    with pytest.raises(InputError, match=r"missing\.png not found"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "t.png").write_text("not an image")
    with pytest.raises(InputError, match=r"t\.png is not an image this reads"):
        read_image(str(tmp_path / "t.png"))
    cv2.imwrite(str(tmp_path / "small.png"), img[:6, :9])  # checked before decoding
    with pytest.raises(InputError, match=r"small\.png is 9x6: images must be at least 16x16"):
        read_image(tmp_path / "small.png")
    head = (tmp_path / "a.png").read_bytes()[:16]  # signature, IHDR length and type
    (tmp_path / "big.png").write_bytes(head + (20000).to_bytes(4, "big") * 2 + bytes(40))
    with pytest.raises(InputError, match=r"big\.png is 20000x20000 = 400000000 pixels"):
        read_image(tmp_path / "big.png")


def test_tile_scale_is_checked_and_warns_under_xfeats_least_tile(capsys):
    import argparse

    from topo_nav.vision.camera import Equirectangular
    from topo_nav.vision.matching import XFEAT_MIN_TILE_PX, vision_config_for

    assert tile_scale("0.75") == 0.75
    for bad in ("0.05", "5", "nan", "inf", "half"):
        with pytest.raises(argparse.ArgumentTypeError):
            tile_scale(bad)
    cam = Equirectangular(1024, 512)  # XFeat on six 326-px tiles
    vision = vision_config_for(cam)
    assert with_tile_scale(vision, None, cam) is vision
    assert with_tile_scale(vision, 0.9, cam).tiles.scale == 0.9
    assert capsys.readouterr().err == ""  # 293-px tiles: as XFeat's default allows
    half = with_tile_scale(vision, 0.5, cam)
    assert half.tiles.scale == 0.5 and half.features == vision.features
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("topo-nav: warning: --tile-scale 0.5 makes 163-px tiles")
    assert f"under the {XFEAT_MIN_TILE_PX} px" in line
