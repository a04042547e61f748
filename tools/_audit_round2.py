"""The second hostile-input review's table (``reviews/bad-input-2.md``), as audit cases.

Every case the review found not clean is here with its command, built the way the
review reproduced it, plus the raw ``sensor_msgs/Image`` frames it could not judge.
``tools/audit_bad_input.py --round 2`` runs them with the first round's machinery
(:class:`Case`, :func:`run_case`, the verdicts) and tallies what the review counted:
cases, clean, data lost, hangs, internal errors.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from audit_bad_input import AM, DEFECT, DS, MINOR, OK, ROOT, Case, Result, digest, topo_nav

from tools.kit import Benchmark, table

EQ = "equirect"
LOST = "data lost"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def kept(*paths: Path) -> Callable[[Case, Result], tuple[str, str] | None]:
    """A check that each of ``paths`` (file, tree or device node) is as it was."""

    def state(p: Path) -> str:
        if p.is_symlink() or p.is_char_device() or p.is_fifo():
            return f"{os.lstat(p).st_mode}:{os.path.realpath(p)}"
        return digest(p) if p.exists() else "absent"

    before = {p: state(p) for p in paths}

    def check(case: Case, r: Result) -> tuple[str, str] | None:
        lost = [p.name for p in paths if state(p) != before[p]]
        return (DEFECT, f"{LOST}: {', '.join(lost)} changed or lost") if lost else None

    return check


def _png(img: np.ndarray) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


def _jpeg(img: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", img)[1].tobytes()


def _bomb_header(w: int, h: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    end = struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    return b"\x89PNG\r\n\x1a\n" + chunk + end


def bad_frames(kind: str) -> tuple[str, list[bytes]]:
    """``(message type, payloads)`` of the review's bad frames of ``kind``."""
    from topo_nav.ros2 import cdr as msgs

    def comp(fmt: str, data: bytes) -> bytes:
        head = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "camera"}
        return msgs.encode(
            "sensor_msgs/CompressedImage", {"header": head, "format": fmt, "data": data}
        )

    def raw(w: int, h: int, enc: str, data: bytes, step: int | None = None) -> bytes:
        """CDR of a ``sensor_msgs/Image`` (little-endian, by hand: as a robot sends it)."""
        buf = bytearray()

        def u32(v: int) -> None:
            buf.extend(b"\0" * (-len(buf) % 4) + struct.pack("<I", v))

        def text(t: str) -> None:
            u32(len(t) + 1)
            buf.extend(t.encode() + b"\0")

        u32(0), u32(0), text("camera"), u32(h), u32(w), text(enc)
        buf.append(0)  # is_bigendian
        u32(w * 3 if step is None else step), u32(len(data))
        buf.extend(data)
        return b"\x00\x01\x00\x00" + bytes(buf)

    rng = np.random.default_rng(0)
    compressed = {
        "bad_jpeg": lambda: comp("jpeg", b"\xff\xd8\xff\xe0 not really a jpeg" * 8),
        "empty_payload": lambda: b"",
        "garbage_cdr": lambda: b"\x00\x01\x00\x00" + rng.integers(0, 256, 768, np.uint8).tobytes(),
        "not_cdr": lambda: b"this is not a CDR payload at all",
        "other_size": lambda: comp("jpeg", _jpeg(np.zeros((480, 640, 3), np.uint8))),
        "png16": lambda: comp("png", _png(np.full((256, 512, 3), 30000, np.uint16))),
        "png_1x1": lambda: comp("png", _png(np.zeros((1, 1, 3), np.uint8))),
        "png_8k": lambda: comp("png", _png(np.zeros((8000, 8000), np.uint8))),
        "png_bomb": lambda: comp("png", _bomb_header(20000, 20000)),
    }
    raws = {
        "raw_short": lambda: raw(512, 256, "bgr8", b"\0" * 100),
        "raw_other_size": lambda: raw(640, 480, "bgr8", bytes(640 * 480 * 3)),
        "raw_encoding": lambda: raw(512, 256, "32FC3", bytes(512 * 256 * 12), 512 * 12),
        "raw_huge": lambda: raw(20000, 20000, "bgr8", b"\0" * 64),
    }
    if kind in compressed:
        return "sensor_msgs/msg/CompressedImage", [compressed[kind]()]
    return "sensor_msgs/msg/Image", [raws[kind]()]


def run_zenoh_record(kind: str) -> Callable[[Case], Result]:
    """map record against ``sim serve`` while a second peer (listening, as the review's
    publisher did) sends ``kind`` frames on the camera topic among the sim's good ones;
    clean when the recording ends on --duration with a saved map and the frames skipped."""

    def run(case: Case) -> Result:
        from topo_nav.io.rmw_zenoh import Node, open_session, session_config

        assert case.cwd is not None
        port, mine = free_port(), free_port()
        serve = [
            sys.executable,
            "-m",
            "topo_nav",
            "sim",
            "serve",
            "--world",
            "apartment",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--duration",
            "40",
        ]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        server = subprocess.Popen(
            serve, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        stop = threading.Event()
        msg_type, payloads = bad_frames(kind)

        def vandal() -> None:
            cfg = session_config(
                "peer", connect=(f"tcp/127.0.0.1:{port}",), listen=(f"tcp/127.0.0.1:{mine}",)
            )
            session = open_session(cfg)
            node = Node(session, "vandal", 0)
            pub = node.publisher("/camera/image/compressed", msg_type)
            try:
                while not stop.is_set():
                    pub.put(payloads[0], time.time_ns())
                    time.sleep(0.1)
            finally:
                node.close()
                session.close()

        thread = threading.Thread(target=vandal, daemon=True)
        out = case.cwd / f"rec-{kind}"
        try:
            time.sleep(3.0)
            thread.start()
            r = topo_nav(
                [
                    "map",
                    "record",
                    "--robot",
                    f"zenoh:tcp/127.0.0.1:{port}",
                    "--camera",
                    EQ,
                    "--out",
                    str(out),
                    "--duration",
                    "8",
                    "--no-log",
                    "--json",
                ],
                case.cwd,
                case.timeout,
            )
        finally:
            stop.set()
            thread.join(timeout=10)
            server.send_signal(signal.SIGINT)
            try:
                server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                server.kill()
        if r.code is None:
            return r
        saved = (out / "map.json").is_file()
        try:
            skipped = json.loads(r.out)["skipped"] if r.code == 0 else None
        except (ValueError, KeyError):
            skipped = None
        if r.code == 0 and saved:
            r.verdict, r.note = OK, f"map saved; {skipped} bad frames skipped"
        else:
            r.verdict, r.note = DEFECT, f"recording ended without a map (exit {r.code})"
        return r

    return run


def run_two_serves(case: Case) -> Result:
    """Two ``sim serve`` on one port: the second is refused as bad input (exit 2)."""
    assert case.cwd is not None
    port = free_port()
    argv = ["sim", "serve", "--world", "apartment", "--listen", f"tcp/127.0.0.1:{port}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    first = subprocess.Popen(
        [sys.executable, "-m", "topo_nav", *argv, "--duration", "20"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(4.0)
        return topo_nav([*argv, "--duration", "3"], case.cwd, case.timeout)
    finally:
        first.send_signal(signal.SIGINT)
        try:
            first.wait(timeout=20)
        except subprocess.TimeoutExpired:
            first.kill()


def make_fixtures(w: Path) -> dict[str, Path]:
    """The review's scratch folder: cal/, img/, dirs/, maps/, logs/, export2/, out/."""
    for sub in ("cal", "img", "dirs", "maps", "logs", "export2", "out"):
        (w / sub).mkdir()
    f: dict[str, Path] = {}
    base = {
        "width": 640,
        "height": 480,
        "distortion_coefficients": [0, 0, 0, 0, 0],
        "camera_matrix": [[1e-300, 0, 320], [0, 535.4, 240], [0, 0, 1]],
    }
    (w / "cal/ftiny_ours.json").write_text(json.dumps({"model": "pinhole", **base}))
    (w / "cal/ftiny_opencv.yaml").write_text(
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
        "   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 1e-300, 0., 320., 0., 535.4, 240., 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        "   data: [ 0., 0., 0., 0., 0. ]\n"
    )
    skew = dict(base, camera_matrix=[[535.4, 1e300, 320], [0, 535.4, 240], [0, 0, 1]])
    (w / "cal/type_kskew_huge.json").write_text(json.dumps({"model": "pinhole", **skew}))
    fish = dict(base, camera_matrix=[[300, 0, 320], [0, 300, 240], [0, 0, 1]])
    fish["distortion_coefficients"] = [0, 0, 0, 0]
    (w / "cal/type_maxang_bigint.json").write_text(
        json.dumps({"model": "fisheye", **fish}).replace("}", f', "max_angle_deg": {"9" * 400}}}')
    )
    (w / "cal/size_wbig400_opencv.yaml").write_text(
        (w / "cal/ftiny_opencv.yaml")
        .read_text()
        .replace("1e-300", "535.4")
        .replace("image_width: 640", f"image_width: {'9' * 400}")
    )
    for name in ("cal/a_fifo.yaml", "img/fifo.png", "logs/fifo.mcap", "dirs/fifo.mcap"):
        os.mkfifo(w / name)
    src = sorted((DS / "images").iterdir())
    shutil.copy(src[0], w / "img/a.png")
    shutil.copy(src[1], w / "img/b.png")
    _, buf = cv2.imencode(".png", cv2.imread(str(src[0])))
    rot = bytearray(buf.tobytes())
    rot[rot.index(b"IDAT") + 40] ^= 0xFF
    (w / "img/bitrot.png").write_bytes(bytes(rot))
    for name, n in (("six", 6), ("six4", 4)):
        (w / "dirs" / name).mkdir()
        for p in src[:n]:
            shutil.copy(p, w / "dirs" / name / p.name)
    shutil.copytree(AM, w / "maps/apartment")
    return f


def tally(rows: list[dict[str, Any]]) -> dict[str, int]:
    """The review's counts: cases, clean, data lost, hangs, internal errors, other."""
    judged = [r for r in rows if r["verdict"] != "skipped"]
    lost = [r for r in judged if LOST in r["outcome"]]
    hangs = [r for r in judged if r["outcome"].startswith("timed out")]
    internal = [r for r in judged if "internal error" in r["outcome"] + r["first_line"]]
    named = {id(r) for r in lost + hangs + internal}
    return {
        "cases": len(rows),
        "skipped": len(rows) - len(judged),
        "clean": sum(r["verdict"] in (OK, "ok (poor msg)") for r in judged),
        "data lost": len(lost),
        "hangs": len(hangs),
        "internal errors": len(internal),
        "other defects": sum(
            r["verdict"] in (DEFECT, MINOR) and id(r) not in named for r in judged
        ),
    }


def _outcome(r: dict[str, Any]) -> str:
    return (r["outcome"] or r["first_line"]).replace("|", "/")[:160]


#: The tally's columns, in the table's order.
TALLY = ("cases", "clean", "data lost", "hangs", "internal errors", "other defects", "skipped")


def write_round2(
    bench: Benchmark, rows: list[dict[str, Any]], summary: dict[str, Any], quiet: bool = False
) -> None:
    """The section ``audit_bad_input-round2`` of BENCHMARKS.md (the second round): the
    tally and each case; printed to stderr when ``quiet`` (``--json`` owns stdout)."""
    t = summary["tally"]
    lines = [
        "## Bad input, second round (`tools/audit_bad_input.py --round 2`)",
        "",
        "The cases `reviews/bad-input-2.md` found not clean, each with its command, built as",
        "the review reproduced it: 49 of its 53 (the 1e-300 focal length in 2 of its 5",
        "calibration formats; SIGTERM during `follow --robot`, a signal-handling case, not",
        "rerun here), with `/dev/zero` as a calibration and an image (3 cases) and the raw",
        "`sensor_msgs/Image` frames the review could not judge (4), run again as subprocesses",
        "with a timeout. The review's 622 clean cases are not listed there by command, so they",
        "are not in this table. png16 counts 0 skipped: a 16-bit PNG of the camera's size",
        "decodes to 8 bits and is taught from, as from a file.",
        "",
        table(TALLY, [[t[k] for k in TALLY]]),
        "",
        table(
            ("case", "exit", "outcome", "verdict"),
            [(r["id"], r["exit"], _outcome(r), r["verdict"]) for r in rows],
        ),
        "",
        f"Wall time {summary['wall_seconds']:.0f} s, two cases at a time.",
    ]
    with contextlib.redirect_stdout(sys.stderr if quiet else sys.stdout):
        bench.publish(lines, part="round2")
