"""``topo-nav world render`` refuses bad flags in one line before it renders."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import pytest

from topo_nav.cli import main


@pytest.mark.parametrize(
    ("flags", "name", "message"),
    [
        (["--z", "-1"], "v.png", "--z: camera height -1 m is not between the floor (0) and the"),
        (["--z", "nan"], "v.png", "--z: camera height nan m is not between"),
        (["--at", "2.5,6.25,3,0"], "v.png", "--at: camera height 3 m is not between"),
        (["--at", "100,100,0"], "v.png", "--at: (100, 100) is not inside any room of apartment"),
        (["--image-size", "200000x100000"], "v.png", "image --image-size is 200000x100000"),
        ([], "v.xyz", "--out {out}: OpenCV cannot write images of that type"),
    ],
)
def test_bad_render_flags_are_one_line_and_exit_2(flags, name, message, tmp_path: Path, capsys):
    out = tmp_path / name
    message = message.format(out=out)
    argv = ["world", "render", "apartment", "--at", "2.5,6.25,0", "--out", str(out), *flags]
    started = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - started < 5.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("topo-nav: error: ") and message in err[0], err
    assert not out.exists()


def test_a_good_render_is_written(tmp_path: Path, capsys):
    out = tmp_path / "view.png"
    argv = ["world", "render", "room", "--at", "2,2,1.2,0.5", "--image-size", "64x32"]
    assert main([*argv, "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert cv2.imread(str(out)).shape == (32, 64, 3)
