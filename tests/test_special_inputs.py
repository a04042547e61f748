"""Special files as inputs (FIFOs, device nodes) and bad values in a calibration or a
flag: one line and exit 2, in bounded time, and no numpy or libpng line on stderr."""

from __future__ import annotations

import json
import os
import signal
import socket
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.errors import InputError
from topo_nav.files.inputs import read_input

ROOT = Path(__file__).resolve().parent.parent
A, B = (ROOT / "datasets" / "apartment_seq" / "images" / f"00000{i}.jpg" for i in (0, 1))


@pytest.fixture(autouse=True)
def bounded():
    """A regression that blocks on a FIFO fails here instead of hanging the suite."""

    def expired(signum, frame):
        raise TimeoutError("the command blocked")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def one_error(capfd) -> str:
    err = capfd.readouterr().err
    (line,) = err.strip().splitlines()
    assert line.startswith("topo-nav: error: ") and "Warning" not in err
    return line


@pytest.fixture
def fifo(tmp_path) -> Path:
    p = tmp_path / "fifo"
    os.mkfifo(p)
    return p


def named_fifo(fifo: Path, suffix: str) -> Path:
    p = fifo.with_name(f"a_fifo{suffix}")
    fifo.rename(p)
    return p


@pytest.mark.parametrize(
    "argv, suffix, message",
    [
        (["homing-vector", "{f}", str(B), "--camera", "equirect"], ".png", "image {f} is a FIFO"),
        (["localise", "--map", "maps/apartment", "{f}"], ".png", "image {f} is a FIFO"),
        (["homing-vector", str(A), str(B), "--camera", "{f}"], ".yaml", "calibration file {f}"),
        (
            ["map", "build", "--bag", "{f}", "--topic", "/cam", "--out", "OUT", "--no-log"],
            ".mcap",
            "bag {f} is a FIFO",
        ),
        (["replay", "{f}", "--save", "OUT.rrd"], ".mcap", "run log {f} is a FIFO"),
    ],
)
def test_a_fifo_input_is_refused_at_once(argv, suffix, message, fifo, tmp_path, capfd):
    f = named_fifo(fifo, suffix)
    argv = [a.replace("{f}", str(f)).replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(argv) == 2
    assert message.replace("{f}", str(f)) in one_error(capfd)


@pytest.mark.parametrize("flag", ["image", "camera"])
def test_dev_zero_is_refused_without_reading(flag, capfd):
    argv = ["homing-vector", str(A), str(B), "--camera", "equirect"]
    argv[1 if flag == "image" else 4] = "/dev/zero"
    assert main(argv) == 2
    assert "/dev/zero is a character device, not a regular file" in one_error(capfd)


def test_read_input_is_bounded(tmp_path):
    p = tmp_path / "big.yaml"
    p.write_bytes(b"x" * 1000)
    assert read_input(p, "calibration file", 1000) == b"x" * 1000
    with pytest.raises(InputError, match="is 1000 bytes, more than the 999 this reads"):
        read_input(p, "calibration file", 999)


def calibration(tmp_path: Path, **fields) -> Path:
    doc = {"model": "fisheye", "width": 640, "height": 480, "distortion_coefficients": [0] * 4}
    doc["camera_matrix"] = [[300, 0, 320], [0, 300, 240], [0, 0, 1]]
    doc.update(fields)
    p = tmp_path / "cal.json"
    p.write_text(json.dumps(doc))
    return p


HUGE = int("9" * 400)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"max_angle_deg": HUGE}, "max_angle_deg is a 400-digit integer"),
        ({"max_angle_deg": 1e6}, "max_angle_deg must be a number in (0, 360]"),
        ({"width": HUGE}, "width is a 400-digit integer"),
        ({"width": 10**9}, "camera width must be at most 100000"),
        ({"camera_matrix": [[1e-300, 0, 320], [0, 300, 240], [0, 0, 1]]}, "focal lengths must"),
        ({"camera_matrix": [[300, 1e300, 320], [0, 300, 240], [0, 0, 1]]}, "[0][1] is 1e+300"),
        ({"camera_matrix": [[300, 1e9, 320], [0, 300, 240], [0, 0, 1]]}, "skew and principal"),
        ({"camera_matrix": [[HUGE, 0, 320], [0, 300, 240], [0, 0, 1]]}, "a 400-digit integer"),
    ],
)
def test_absurd_calibration_values_are_one_line(fields, message, tmp_path, capfd):
    cal = calibration(tmp_path, **fields)
    assert main(["homing-vector", str(A), str(B), "--camera", str(cal)]) == 2
    line = one_error(capfd)
    assert message in line and len(line) < 300


def test_features_and_rate_out_of_range(capfd):
    with pytest.raises(SystemExit) as e:
        main(["homing-vector", str(A), str(B), "--camera", "equirect", "--features", "10" * 6])
    assert e.value.code == 2
    assert "argument --features: must be at most 1000000" in capfd.readouterr().err
    argv = ["sim", "serve", "--world", "apartment", "--listen", "tcp/127.0.0.1:1", "--rate"]
    assert main([*argv, "0", "--duration", "1"]) == 2
    assert "--rate must be above 0" in one_error(capfd)


def test_a_port_in_use_is_bad_input():
    pytest.importorskip("zenoh")
    from topo_nav.io.rmw_zenoh import open_session, session_config

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(InputError, match=r"^cannot open a Zenoh session: .*in use"):
            open_session(session_config(listen=(f"tcp/127.0.0.1:{port}",)))


def test_a_png_with_a_bad_crc_is_one_line_without_libpng(tmp_path, capfd):
    _, buf = cv2.imencode(".png", np.random.default_rng(0).integers(0, 255, (64, 128, 3), np.uint8))
    data = bytearray(buf.tobytes())
    i = data.index(b"IDAT")
    data[i + 10] ^= 0xFF  # a flipped byte in the pixels: the chunk's CRC no longer matches
    assert zlib.crc32(bytes(data[i : i + 4])) is not None
    bad = tmp_path / "bitrot.png"
    bad.write_bytes(bytes(data))
    assert main(["homing-vector", str(bad), str(bad), "--camera", "equirect"]) == 2
    assert "PNG IDAT chunk fails its CRC check" in one_error(capfd)


def test_numpy_warnings_never_reach_the_terminal(monkeypatch, capfd):
    import warnings

    from topo_nav.commands import world

    def overflowing(args):
        return int(np.isinf(np.float64(1e308) * np.float64(10.0)))  # a RuntimeWarning

    monkeypatch.setattr(world, "run", overflowing)
    with warnings.catch_warnings(record=True) as seen:
        assert main(["world", "info", "room"]) == 1
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)]
    assert capfd.readouterr().err == ""
