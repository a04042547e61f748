"""The cases of the second review's table (``reviews/bad-input-2.md``), built on the
fixtures and runners of :mod:`_audit_round2`."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from _audit_round2 import EQ, free_port, kept, make_fixtures, run_two_serves, run_zenoh_record
from audit_bad_input import AM, Case, topo_nav


def cases_round2(work: Path) -> list[Case]:
    """The review's cases not clean (and the raw frames it could not judge)."""
    make_fixtures(work)
    W = work
    cs: list[Case] = []

    def add(id_: str, what: str, argv: list[Any], **kw: Any) -> None:
        cs.append(Case(id_, what, [str(x) for x in argv], cwd=W, **kw))

    hv = ["homing-vector", W / "img/a.png", W / "img/b.png", "--camera"]
    for cal in (
        "ftiny_ours.json",
        "ftiny_opencv.yaml",
        "type_kskew_huge.json",
        "type_maxang_bigint.json",
        "a_fifo.yaml",
    ):
        add(
            f"cal-hv-{cal}",
            f"homing-vector --camera {cal}",
            [*hv, W / "cal" / cal, "--json"],
            names=cal,
            timeout=30,
        )
    for cal in (
        "ftiny_opencv.yaml",
        "size_wbig400_opencv.yaml",
        "type_maxang_bigint.json",
        "a_fifo.yaml",
    ):
        add(
            f"cal-mb-{cal}",
            f"map build --images --camera {cal}",
            [
                "map",
                "build",
                "--images",
                W / "dirs/six",
                "--camera",
                W / "cal" / cal,
                "--out",
                W / f"out/mb-{cal}",
                "--no-log",
                "--json",
            ],
            names=cal,
            timeout=60,
        )
    add(
        "cal-mbw-ftiny_opencv.yaml",
        "map build --world room --camera ftiny_opencv.yaml",
        [
            "map",
            "build",
            "--world",
            "room",
            "--camera",
            W / "cal/ftiny_opencv.yaml",
            "--out",
            W / "out/mbw",
            "--no-log",
            "--json",
        ],
        names="ftiny_opencv.yaml",
        timeout=60,
    )
    add(
        "cal-rec-special_fifo.yaml",
        "map record --camera a FIFO",
        [
            "map",
            "record",
            "--robot",
            "zenoh:tcp/127.0.0.1:1",
            "--camera",
            W / "cal/a_fifo.yaml",
            "--out",
            W / "out/recx",
            "--no-log",
            "--duration",
            "2",
        ],
        names="a_fifo.yaml",
        timeout=30,
    )
    add(
        "cal-hv-dev-zero",
        "homing-vector --camera /dev/zero",
        [*hv, "/dev/zero"],
        names="/dev/zero",
        timeout=30,
    )
    for img in ("bitrot.png", "fifo.png", "/dev/zero"):
        p = W / "img" / img if not img.startswith("/") else img
        add(
            f"img-hv-{Path(img).name}",
            f"homing-vector CURRENT={img}",
            ["homing-vector", p, W / "img/b.png", "--camera", EQ, "--json"],
            names=str(Path(img).name),
            timeout=40,
        )
        add(
            f"img-loc-{Path(img).name}",
            f"localise --map apartment {img}",
            ["localise", "--map", W / "maps/apartment", p, "--json"],
            names=str(Path(img).name),
            timeout=40,
        )
    add(
        "bag-fifo-mcap",
        "--bag is a FIFO named .mcap",
        [
            "map",
            "build",
            "--bag",
            W / "dirs/fifo.mcap",
            "--out",
            W / "out/bag-fifo",
            "--no-log",
            "--json",
            "--topic",
            "/cam/compressed",
            "--pose-topic",
            "/pose",
            "--camera",
            EQ,
        ],
        names="fifo.mcap",
        timeout=30,
    )
    cs.extend(_map_and_log_cases(W))
    cs.extend(_export_cases(W))
    cs.extend(_demo_cases(W))
    add(
        "hv-features-huge",
        "--features 10**12",
        [*hv, EQ, "--features", "1000000000000"],
        names="--features",
    )
    add(
        "serve-rate-0",
        "sim serve --rate 0",
        [
            "sim",
            "serve",
            "--world",
            "apartment",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--duration",
            "3",
            "--rate",
            "0",
        ],
        names="--rate",
    )
    cs.append(
        Case(
            "serve-port-in-use",
            "two sim serve on one port",
            cwd=W,
            names="in use",
            run=run_two_serves,
            timeout=40,
        )
    )
    for kind in (
        "bad_jpeg",
        "empty_payload",
        "garbage_cdr",
        "not_cdr",
        "other_size",
        "png16",
        "png_1x1",
        "png_8k",
        "png_bomb",
        "raw_short",
        "raw_other_size",
        "raw_encoding",
        "raw_huge",
    ):
        cs.append(
            Case(
                f"zen-rec-{kind}",
                f"map record fed {kind} frames among good ones",
                cwd=W,
                run=run_zenoh_record(kind),
                timeout=90,
            )
        )
    return cs


def _user_map(w: Path, name: str, six: Path) -> Path:
    m = w / "maps" / name
    r = topo_nav(
        ["map", "build", "--images", str(six), "--camera", EQ, "--out", str(m), "--no-log"], w, 120
    )
    assert r.code == 0, r.err
    return m


def _map_and_log_cases(W: Path) -> list[Case]:
    cs: list[Case] = []
    build = ["map", "build", "--images", str(W / "dirs/six4"), "--camera", EQ, "--no-log"]
    build += ["--json", "--out"]
    dated = W / "dated"
    (dated / "data-2024-05").mkdir(parents=True)
    (dated / "data-2024-05/survey.csv").write_text("x\n")
    cs.append(
        Case(
            "out-dated-folder",
            "--out onto a folder holding only a user dir data-2024-05/",
            [*build, str(dated)],
            cwd=W,
            names=str(dated),
            check=kept(dated / "data-2024-05"),
        )
    )
    um = _user_map(W, "usermap", W / "dirs/six4")
    (um / "keyframes").mkdir()
    (um / "keyframes/best.jpg").write_bytes(b"mine")
    (um / "index.npz").write_bytes(b"mine")
    (um / "notes.txt").write_text("mine\n")
    (um / "data-2023-11").mkdir()
    (um / "data-2023-11/x.csv").write_text("mine\n")
    cs.append(
        Case(
            "out-map-userfiles-force",
            "map build --force over a map holding user files",
            [*build, str(um), "--force"],
            cwd=W,
            expect="ok",
            check=kept(um / "keyframes", um / "index.npz", um / "notes.txt", um / "data-2023-11"),
        )
    )
    lm = W / "maps/usermap_learn"
    shutil.copytree(AM, lm)
    (lm / "keyframes").mkdir(exist_ok=True)
    (lm / "keyframes/best.jpg").write_bytes(b"mine")
    (lm / "data-2022-01").mkdir()
    (lm / "data-2022-01/x.csv").write_text("mine\n")
    cs.append(
        Case(
            "learn-map-userfiles",
            "follow --learn on a map holding the user's files",
            [
                "follow",
                "--map",
                str(lm),
                "--world",
                "apartment",
                "--start",
                "0",
                "--goal",
                "2",
                "--learn",
                "--no-log",
                "--json",
            ],
            cwd=W,
            expect="ok",
            codes=(0, 3),
            timeout=300,
            check=kept(lm / "keyframes/best.jpg", lm / "data-2022-01"),
        )
    )
    logmap = W / "maps/logmap"
    shutil.copytree(AM, logmap)
    follow = ["follow", "--world", "apartment", "--start", "0", "--goal", "1", "--log"]
    cs.append(
        Case(
            "log-onto-map-json",
            "follow --log MAP/map.json of the map it follows",
            [*follow, str(logmap / "map.json"), "--map", str(logmap)],
            cwd=W,
            names="map.json",
            check=kept(logmap),
        )
    )
    (W / "logs/notes.txt").write_text("my notes\n")
    cs.append(
        Case(
            "log-onto-textfile",
            "follow --log onto an existing non-MCAP file",
            [*follow, str(W / "logs/notes.txt"), "--map", str(W / "maps/apartment")],
            cwd=W,
            names="notes.txt",
            check=kept(W / "logs/notes.txt"),
        )
    )
    prev = W / "logs/previous_run.mcap"
    r = topo_nav(["sim", "homing", "--trials", "1", "--iterations", "3", "--log", str(prev)], W, 60)
    assert r.code == 0, r.err
    cs.append(
        Case(
            "log-onto-previous",
            "follow --log onto an earlier run's log",
            [*follow, str(prev), "--map", str(W / "maps/apartment")],
            cwd=W,
            names="previous_run.mcap",
            check=kept(prev),
        )
    )
    cs.append(
        Case(
            "rp-fifo",
            "replay a FIFO",
            ["replay", str(W / "logs/fifo.mcap"), "--save", str(W / "logs/ff.rrd")],
            cwd=W,
            names="fifo.mcap",
            timeout=30,
        )
    )
    own = W / "logs/own.rrd"
    shutil.copy(prev, own)
    cs.append(
        Case(
            "rp-save-onto-input",
            "--save onto the input log itself (named .rrd)",
            ["replay", str(own), "--save", str(own)],
            cwd=W,
            names="own.rrd",
            check=kept(own),
        )
    )
    return cs


def _export_cases(W: Path) -> list[Case]:
    cs: list[Case] = []
    e = W / "export2"
    (e / "precious.txt").write_text("important\n")
    exp = W / "maps/expmap"
    shutil.copytree(AM, exp)
    cs.append(
        Case(
            "exp-graphml-mapjson",
            "export graphml --out MAP/map.json (its own map)",
            ["map", "export", str(exp), "--format", "graphml", "--out", str(exp / "map.json")],
            cwd=W,
            names="map.json",
            check=kept(exp),
        )
    )
    for fmt, suffix in (
        ("geojson", "geojson"),
        ("graphml", "graphml"),
        ("rrd", "rrd"),
        ("tmap2", "yaml"),
    ):
        m = e / f"m-{fmt}"
        shutil.copytree(AM, m)
        self_map = e / f"m-{fmt}-self"
        shutil.copytree(AM, self_map)
        dev = e / f"fakedev-{fmt}.{suffix}"
        if os.geteuid() == 0:
            os.mknod(dev, 0o600 | 0o020000, os.makedev(1, 3))
        skip = "" if dev.exists() else "mknod of a character device needs root"
        base = ["map", "export", str(m), "--format", fmt, "--out"]
        cs.append(
            Case(
                f"exp2-{fmt}-chardev",
                f"export {fmt} --out a character device node",
                [*base, str(dev)],
                cwd=W,
                names=dev.name,
                skip=skip,
                check=kept(dev),
            )
        )
        cs.append(
            Case(
                f"exp2-{fmt}-mapjson",
                f"export {fmt} --out MAP/map.json (its own map)",
                [
                    "map",
                    "export",
                    str(self_map),
                    "--format",
                    fmt,
                    "--out",
                    str(self_map / "map.json"),
                ],
                cwd=W,
                names="map.json",
                check=kept(self_map),
            )
        )
        cs.append(
            Case(
                f"exp2-{fmt}-precious",
                f"export {fmt} --out an existing unrelated file",
                [*base, str(e / "precious.txt")],
                cwd=W,
                names="precious.txt",
                check=kept(e / "precious.txt"),
            )
        )
    return cs


def _demo_cases(W: Path) -> list[Case]:
    """``demo``'s replay file (the third review): a user's file beside the log, the map."""
    cs: list[Case] = []
    d = W / "demo"
    d.mkdir(exist_ok=True)
    (d / "foo.rrd").write_text("precious\n")
    m = d / "map"
    if not m.exists():
        shutil.copytree(AM, m)
    base = ["demo", "--map", str(m), "--json"]
    for id_, what, argv, name, keep in (
        ("demo-rrd-beside-log", "demo --log foo.mcap beside a user's foo.rrd",
         ["--log", str(d / "foo.mcap")], "foo.rrd", d / "foo.rrd"),
        ("demo-rrd-is-log", "demo --rrd the log's own path",
         ["--log", str(d / "d1.mcap"), "--rrd", str(d / "d1.mcap")], ".rrd", m),
        ("demo-rrd-in-map", "demo --rrd inside the map directory",
         ["--log", str(d / "d2.mcap"), "--rrd", str(m / "x.rrd")], "own input", m),
    ):  # fmt: skip
        cs.append(Case(id_, what, [*base, *argv], cwd=W, names=name, check=kept(keep)))
    return cs
