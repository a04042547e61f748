"""Bad input at the edges: images checked from their header, and seeded fuzzing of run
logs and calibration files through the CLI (one line, exit 2, never a traceback)."""

from __future__ import annotations

import hashlib
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.errors import InputError
from topo_nav.files.images import MAX_PIXELS_ENV, decode_image, image_size, read_image
from topo_nav.runlog import RunLog, read_run_log
from topo_nav.runlog._synthetic import synthetic_records

TUM_CAMERA = """%YAML:1.0
---
model: pinhole
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 535.4, 0., 320.1, 0., 539.2, 247.6, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
"""


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("ext", ["png", "jpg", "bmp", "ppm", "tiff", "webp"])
def test_the_size_is_read_from_the_header_of_every_format(ext: str, tmp_path: Path) -> None:
    img = np.random.default_rng(0).integers(0, 255, (37, 53, 3), dtype=np.uint8)
    path = tmp_path / f"a.{ext}"
    cv2.imwrite(str(path), img)
    assert image_size(path.read_bytes(), str(path)) == (53, 37)
    out = read_image(path)
    assert out.shape == (37, 53, 3) and out.dtype == np.uint8
    assert read_image(path, grey=True).shape == (37, 53)


def test_a_decompression_bomb_is_refused_before_decoding(tmp_path: Path, monkeypatch) -> None:
    bomb = tmp_path / "bomb.png"
    cv2.imwrite(str(bomb), np.zeros((20000, 20000), np.uint8))  # 400 Mpx in ~400 KB
    assert bomb.stat().st_size < 1_000_000
    tracemalloc.start()
    started = time.perf_counter()
    with pytest.raises(InputError, match=r"bomb\.png is 20000x20000 .* TOPO_NAV_MAX_PIXELS"):
        read_image(bomb)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 5_000_000 and time.perf_counter() - started < 1.0
    jpeg = cv2.imencode(".jpg", np.zeros((3000, 2000, 3), np.uint8))[1].tobytes()
    monkeypatch.setenv(MAX_PIXELS_ENV, "5e6")
    with pytest.raises(InputError, match="more than the limit of 5000000"):
        decode_image(jpeg, "topic /camera #3")
    monkeypatch.setenv(MAX_PIXELS_ENV, "1e7")  # the user raises the limit
    assert decode_image(jpeg, "topic /camera #3").shape == (3000, 2000, 3)
    monkeypatch.setenv(MAX_PIXELS_ENV, "lots")
    with pytest.raises(InputError, match="TOPO_NAV_MAX_PIXELS must be a number"):
        decode_image(jpeg, "x")


def test_tiny_missing_damaged_and_non_images_get_one_line_errors(tmp_path: Path) -> None:
    row = tmp_path / "row.png"
    cv2.imwrite(str(row), np.zeros((1, 512, 3), np.uint8))
    png = cv2.imencode(".png", np.full((64, 64, 3), 7, np.uint8))[1].tobytes()
    (tmp_path / "cut.png").write_bytes(png[:20])
    (tmp_path / "trunc.png").write_bytes(png[: len(png) // 2])
    (tmp_path / "text.png").write_text("not an image\n")
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "adir.png").mkdir()
    cases = {
        "row.png": "is 512x1: images must be at least 16x16",
        "cut.png": "PNG header is damaged or cut off",
        "trunc.png": "is cut off",
        "text.png": "is not an image this reads",
        "empty.png": "is empty",
        "adir.png": "is a directory",
        "missing.png": "not found",
    }
    for name, message in cases.items():
        with pytest.raises(InputError, match=message) as err:
            read_image(tmp_path / name)
        assert name in str(err.value) and "\n" not in str(err.value)


def mutations(data: bytes, rng: np.random.Generator, n: int) -> list[bytes]:
    """``n`` seeded corruptions of ``data``: flips, cuts, splices, inserted junk."""
    out = []
    for k in range(n):
        b = bytearray(data)
        kind = k % 5
        at = int(rng.integers(0, len(b)))
        if kind == 0:  # flip a few bytes, often near the start (headers)
            for _ in range(int(rng.integers(1, 6))):
                i = int(rng.integers(0, min(len(b), 256))) if rng.random() < 0.5 else at
                b[i] = int(rng.integers(0, 256))
        elif kind == 1:  # cut
            del b[at:]
        elif kind == 2:  # delete a span
            del b[at : at + int(rng.integers(1, 64))]
        elif kind == 3:  # insert junk
            b[at:at] = rng.bytes(int(rng.integers(1, 64)))
        else:  # repeat a span
            span = b[at : at + int(rng.integers(1, 128))]
            b[at:at] = span
        out.append(bytes(b))
    return out


def assert_one_line_or_ok(code: int, err: str, name: str) -> None:
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("topo-nav: error: ") and name in lines[0]
    else:
        assert code == 0 and len(lines) <= 1, err
        assert not lines or lines[0].startswith("topo-nav: warning: ")


def test_fuzzed_run_logs_replay_or_fail_in_one_line(tmp_path: Path, capsys) -> None:
    pytest.importorskip("rerun")
    log = tmp_path / "run.mcap"
    with RunLog(log, command="follow", argv=["topo-nav"], config={}, seed=0) as run:
        for r in synthetic_records(4, np.random.default_rng(0), trials=1, image=False):
            run(r)
    rng = np.random.default_rng(10)
    codes = []
    for k, data in enumerate(mutations(log.read_bytes(), rng, 40)):
        bad = tmp_path / f"m{k}.mcap"
        bad.write_bytes(data)
        before = digest(bad)
        code = main(["replay", str(bad), "--save", str(tmp_path / f"m{k}.rrd")])
        assert_one_line_or_ok(code, capsys.readouterr().err, bad.name)
        assert digest(bad) == before
        codes.append(code)
    assert codes.count(2) >= 2 and codes.count(0) >= 5  # both outcomes were exercised
    head = bytearray(log.read_bytes())
    head[8] = 0x7F  # the record after the magic is no header
    (tmp_path / "h.mcap").write_bytes(bytes(head))
    assert main(["replay", str(tmp_path / "h.mcap"), "--save", str(tmp_path / "h.rrd")]) == 2
    with pytest.raises(InputError):
        list(read_run_log(tmp_path / "h.mcap"))


def test_fuzzed_calibration_files_fail_in_one_line(tmp_path: Path, capsys) -> None:
    from topo_nav.io.calibration import read_calibration

    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((480, 640, 3), 90, np.uint8))
    rng = np.random.default_rng(20)
    texts = mutations(TUM_CAMERA.encode(), rng, 60)
    texts += [TUM_CAMERA.replace("535.4", v).encode() for v in ("nan", "-1", "1e999", "[", "")]
    refused = 0
    for k, data in enumerate(texts):
        cam = tmp_path / f"c{k}.yaml"
        cam.write_bytes(data)
        before = digest(cam)
        try:
            read_calibration(cam)
            loads = True
        except InputError:
            loads = False
        code = main(["homing-vector", str(flat), str(flat), "--camera", str(cam), "--json"])
        err = capsys.readouterr().err
        assert "Traceback" not in err and "internal error" not in err, err
        if not loads:
            refused += 1
            assert code == 2 and len(err.strip().splitlines()) == 1
            assert err.startswith(f"topo-nav: error: calibration file {cam}")
        assert digest(cam) == before
    assert refused >= 20
