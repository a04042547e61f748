"""Rerun the bad-input audit: build fixtures, run each case as a subprocess, classify.

Usage (from the repository root)::

    python tools/audit_bad_input.py            # table + totals (a few minutes)
    python tools/audit_bad_input.py --json     # one JSON object: cases and totals
    python tools/audit_bad_input.py --only hv- --only rp-   # a subset, by id prefix
    python tools/audit_bad_input.py --round 2  # the second review's cases, written to BENCHMARKS.md

Every fixture is made in a temporary directory (images, calibrations, poses, bags,
corrupt copies of ``maps/apartment``, run logs); nothing in the repository is written
but, with ``--round 2`` and without ``--no-write``, BENCHMARKS.md's section
``audit_bad_input-round2``.
Each case runs ``python -m topo_nav ...`` with a timeout, at most two at a time, and
gets a verdict like the audit's:

- ``ok``: exit 2 with one ``topo-nav: error:`` line (or argparse's usage and one error
  line) that names the file or flag, or a sensible result for odd but valid input;
- ``ok (poor msg)``: exit 2 and one line, but it does not name the file or flag;
- ``defect``: a traceback, an internal error, a timeout or a kill, a corrupt or lost
  file, or valid input refused;
- ``defect (minor)``: bad input accepted silently, exit 1 instead of 2, extra noise.

A case whose prerequisite is missing (the rerun binary, the shared data) is listed as
``skipped`` with the reason, never dropped.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402

AM = ROOT / "maps" / "apartment"
DS = ROOT / "datasets" / "apartment_seq"
TUM = Path("/work/shared/data/tum-fr3-long-office")
OK, POOR, DEFECT, MINOR, SKIPPED = "ok", "ok (poor msg)", "defect", "defect (minor)", "skipped"
#: Address-space limit of every run (like the audit's ``ulimit -v``): a run that would
#: allocate tens of GB fails fast with MemoryError instead of swapping or being killed.
MEMORY_LIMIT = 4 << 30


@dataclass
class Case:
    """One audit case: ``argv`` after ``topo-nav``; what a good outcome looks like.

    ``expect`` is ``"error"`` (bad input: exit 2 and one line naming ``names``) or
    ``"ok"`` (valid input: an exit code in ``codes``). ``check`` runs after the command
    and may return ``(verdict, note)`` to override; ``run`` replaces the plain run.
    """

    id: str
    what: str
    argv: list[str] = field(default_factory=list)
    expect: str = "error"
    names: str | None = None
    codes: tuple[int, ...] = (0,)
    timeout: float = 120.0
    env: dict[str, str] = field(default_factory=dict)
    cwd: Path | None = None
    check: Callable[[Case, Result], tuple[str, str] | None] | None = None
    run: Callable[[Case], Result] | None = None
    skip: str = ""


@dataclass
class Result:
    code: int | None
    out: str
    err: str
    seconds: float
    verdict: str = ""
    note: str = ""


# -- running --------------------------------------------------------------------------


def _limit_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def topo_nav(
    argv: list[str], cwd: Path, timeout: float, env: dict[str, str] | None = None
) -> Result:
    """Run ``python -m topo_nav ARGV``; ``code`` is None on a timeout."""
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    started = time.monotonic()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "topo_nav", *argv],
            cwd=cwd,
            env=full_env,
            capture_output=True,
            text=True,
            timeout=timeout,
            preexec_fn=_limit_memory,
        )
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout or ""
        err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else exc.stderr or ""
        return Result(None, out, err, time.monotonic() - started)
    return Result(proc.returncode, proc.stdout, proc.stderr, time.monotonic() - started)


def error_lines(err: str) -> list[str]:
    """stderr without argparse's usage block and progress noise."""
    lines = [line for line in err.strip().splitlines() if line.strip()]
    if lines and lines[0].startswith("usage:"):
        lines = [line for line in lines if not line.startswith((" ", "usage:"))]
    return lines


def first_line(r: Result) -> str:
    text = r.err.strip() or r.out.strip()
    if "Traceback (most recent call last)" in r.err:
        return "TRACEBACK: " + r.err.strip().splitlines()[-1][:160]
    return " | ".join(text.splitlines()[:2])[:200]


def classify(case: Case, r: Result) -> tuple[str, str]:
    """The audit's verdict for one run."""
    if r.code is None:
        return DEFECT, f"timed out after {case.timeout:.0f} s"
    if "Traceback (most recent call last)" in r.err:
        return DEFECT, "traceback"
    if "internal error" in r.err:
        return DEFECT, "internal error (a bug, reported in one line)"
    if r.code < 0 or r.code in (137, 139):
        return DEFECT, f"killed (exit {r.code})"
    lines = error_lines(r.err)
    if case.expect == "ok":
        if r.code in case.codes:
            return OK, ""
        return DEFECT, f"valid input refused (exit {r.code})"
    if r.code == 0:
        return MINOR, "bad input accepted (exit 0)"
    if "too large for this machine's memory" in r.err:
        return MINOR, "refused only when memory ran out: no bound checked before allocating"
    if r.code != 2:
        return MINOR, f"exit {r.code}, not 2"
    errors = [line for line in lines if "topo-nav: error:" in line or ": error:" in line]
    if len(errors) != 1 or len(lines) > 1:
        return MINOR, f"exit 2 but {len(lines)} stderr lines"
    if case.names and case.names.lower() not in errors[0].lower():
        return POOR, f"does not name {case.names!r}"
    return OK, ""


def run_case(case: Case, work: Path) -> Result:
    if case.skip:
        return Result(None, "", "", 0.0, SKIPPED, case.skip)
    if case.run is not None:
        r = case.run(case)
    else:
        r = topo_nav(case.argv, case.cwd or work, case.timeout, case.env)
    if not r.verdict:
        r.verdict, r.note = classify(case, r)
        if case.check is not None and r.verdict not in (DEFECT,):
            override = case.check(case, r)
            if override is not None:
                r.verdict, r.note = override
    return r


# -- fixtures --------------------------------------------------------------------------


def make_images(fx: Path) -> dict[str, Path]:
    """Images: good pairs and every kind of broken one."""
    from topo_nav.sim.floorplan import PRESETS  # noqa: F401 (world exists)

    imgs = sorted((DS / "images").iterdir())
    a = cv2.imread(str(imgs[0]), cv2.IMREAD_COLOR)
    a2 = cv2.imread(str(imgs[1]), cv2.IMREAD_COLOR)
    paths = {}

    def put(name: str, img: np.ndarray) -> None:
        paths[name] = fx / name
        cv2.imwrite(str(fx / name), img)

    put("a.png", a)
    put("a2.png", a2)
    put("other.png", cv2.resize(a, (640, 480)))
    put("cropped.png", a[: a.shape[0] * 3 // 4])  # no longer 360 x 180 degrees
    put("one.png", np.zeros((1, 1, 3), np.uint8))
    put("row.png", np.zeros((1, 512, 3), np.uint8))
    put("grey.png", cv2.cvtColor(a, cv2.COLOR_BGR2GRAY))
    put("img16.png", a.astype(np.uint16) * 257)
    put("flat.png", np.full_like(a, 90))
    put("huge.jpg", cv2.resize(a, (8000, 4000)))
    put("bomb.png", np.zeros((20000, 20000), np.uint8))
    png = (fx / "a.png").read_bytes()
    for name, data in {
        "empty.png": b"",
        "garbage.png": np.random.default_rng(0).bytes(5000),
        "text.png": b"this is not an image\n",
        "trunc.png": png[: len(png) // 2],
        "header.png": png[:20],
    }.items():
        (fx / name).write_bytes(data)
        paths[name] = fx / name
    (fx / "adir.png").mkdir()
    paths["adir.png"] = fx / "adir.png"
    if TUM.exists():
        rgb = sorted((TUM / "rgb").iterdir())
        paths["tum0.png"], paths["tum1.png"] = rgb[0], rgb[1]
    return paths


GOOD_YAML = """%YAML:1.0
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


def make_calibrations(fx: Path) -> dict[str, Path]:
    """Calibration files: the good TUM one and the audit's broken variants."""
    g = GOOD_YAML
    variants = {
        "cam_good.yaml": g,
        "cam_badmodel.yaml": g.replace("pinhole", "kaleidoscope"),
        "cam_dist7.yaml": g.replace("cols: 5", "cols: 7").replace("0., 0. ]", "0., 0., 0., 0. ]"),
        "cam_garbage.yaml": "this is not yaml at all\n",
        "cam_indent.yaml": g.replace("image_width", "  image_width"),
        "cam_k22.yaml": g.replace("rows: 3\n   cols: 3", "rows: 2\n   cols: 2", 1).replace(
            "535.4, 0., 320.1, 0., 539.2, 247.6, 0., 0., 1.", "535.4, 0., 0., 539.2"
        ),
        "cam_nanf.yaml": g.replace("535.4", ".nan"),
        "cam_negf.yaml": g.replace("535.4", "-535.4"),
        "cam_negw.yaml": g.replace("640", "-640"),
        "cam_nokmatrix.yaml": g.split("camera_matrix")[0],
        "cam_nowidth.yaml": g.replace("image_width: 640\n", ""),
        "cam_short.yaml": g.replace("0., 0., 1. ]", "]"),
        "cam_strf.yaml": g.replace("535.4", "abc"),
        "cam_unterminated.yaml": g.replace("0., 0., 0., 0., 0. ]", "0., 0., 0., 0., 0."),
        "cam_hugew.yaml": g.replace("640", "99999999999"),
        "empty.yaml": "",
        "empty.json": "",
        "cam_bad.json": '{"model": "pinhole", "width": 640}',
    }
    paths = {}
    for name, text in variants.items():
        (fx / name).write_text(text)
        paths[name] = fx / name
    (fx / "cam_binary.yaml").write_bytes(b"\xff\xfe\x00binary")
    paths["cam_binary.yaml"] = fx / "cam_binary.yaml"
    return paths


def make_poses(pdir: Path) -> dict[str, Path]:
    good = (DS / "poses.csv").read_text().splitlines()
    head, rows = good[0], good[1:]
    variants = {
        "empty.csv": "",
        "header.csv": head + "\n",
        "nocol.csv": "\n".join(",".join(r.split(",")[:-1]) for r in good) + "\n",
        "inf.csv": "\n".join([head, rows[0].rsplit(",", 1)[0] + ",inf", *rows[1:]]) + "\n",
        "text.csv": "\n".join([head, rows[0].rsplit(",", 1)[0] + ",abc", *rows[1:]]) + "\n",
        "nan.csv": "\n".join([head, rows[0].rsplit(",", 1)[0] + ",nan", *rows[1:]]) + "\n",
        "missingrow.csv": "\n".join([head, *rows[1:]]) + "\n",
        "binary.csv": "\xff\xfe\x00",
    }
    paths = {}
    for name, text in variants.items():
        (pdir / name).write_bytes(text.encode("latin-1"))
        paths[name] = pdir / name
    return paths


def make_image_dirs(d: Path, img: dict[str, Path]) -> dict[str, Path]:
    dirs = {}
    src = sorted((DS / "images").iterdir())[:6]
    for name, extra in {
        "empty": [],
        "nonimg": ["text.png", "garbage.png"],
        "withgarbage": ["garbage.png"],
        "withtext": ["text.png"],
        "withempty": ["empty.png"],
        "mixedsizes": ["other.png"],
        "tiny": ["one.png"],
        "bomb": ["bomb.png"],
        "six": [],
    }.items():
        p = d / name
        p.mkdir()
        if name not in ("empty", "nonimg", "tiny", "bomb"):
            for s in src:
                shutil.copy(s, p / s.name)
        for k, e in enumerate(extra):
            shutil.copy(img[e], p / f"zz{k}{Path(e).suffix}")
        dirs[name] = p
    return dirs


def make_logs(s: Path) -> dict[str, Path]:
    """A short run log, cut and mutated copies, junk."""
    from topo_nav.runlog import RunLog
    from topo_nav.runlog._synthetic import synthetic_records

    log = s / "f1.mcap"
    with RunLog(log, command="follow", argv=["topo-nav", "follow"], config={}, seed=0) as run:
        for rec in synthetic_records(30, np.random.default_rng(0), trials=2):
            run(rec)
            run.flush()
    data = log.read_bytes()
    paths = {"f1.mcap": log}
    for name, blob in {
        "cut5.mcap": data[:5],
        "cut50.mcap": data[: len(data) // 2],
        "cut90.mcap": data[: int(len(data) * 0.9)],
        "nofooter.mcap": data[:-20],
        "magic_garbage.mcap": data[:8] + np.random.default_rng(1).bytes(100_000),
        "text.mcap": b"hello, world\n",
        "empty.mcap": b"",
    }.items():
        (s / name).write_bytes(blob)
        paths[name] = s / name
    (s / "adir.mcap").mkdir()
    paths["adir.mcap"] = s / "adir.mcap"
    return paths


def _deep(depth: int) -> str:
    return "[" * depth + "]" * depth


def data_dir(root: Path) -> Path:
    """Where map ``root`` keeps its arrays: the generation map.json names (format 3), or
    ``root`` itself (formats 1 and 2); like ``topo_nav.mapping.store.data_dir``."""
    name = json.loads((root / "map.json").read_text()).get("data")
    return root / name if isinstance(name, str) and name else root


#: Named edits of map.json (format 2 or 3: the vision settings are under "vision").
MAP_EDITS: dict[str, Callable[[dict[str, Any]], Any]] = {
    "index_str": lambda d: d.__setitem__("index", "yes"),
    "graph_str": lambda d: d.__setitem__("graph", "abc"),
    "pose_int": lambda d: d["graph"]["nodes"][0].__setitem__("pose", 5),
    "pose_str": lambda d: d["graph"]["nodes"][0].__setitem__("pose", "abc"),
    "edge_len_str": lambda d: d["graph"]["edges"][0].__setitem__("length", "abc"),
    "edge_matches_null": lambda d: d["graph"]["edges"][0].__setitem__("matches", None),
    "camera_empty": lambda d: d.__setitem__("camera", {}),
    "ver_true": lambda d: d.__setitem__("version", True),
    "ver_future": lambda d: d.__setitem__("version", 99),
    "format_wrong": lambda d: d.__setitem__("format", "other"),
    "vision_str": lambda d: d.__setitem__("vision", "abc"),
    "features_str": lambda d: d["vision"].__setitem__("features", "abc"),
    "features_bad": lambda d: d["vision"]["features"].__setitem__("detector", "zzz"),
    "max_features_bool": lambda d: d["vision"]["features"].__setitem__("max_features", True),
    "localiser_str": lambda d: d.__setitem__("localiser", "abc"),
    "meta_list": lambda d: d.__setitem__("meta", [1, 2]),
    "camera_list": lambda d: d.__setitem__("camera", [1, 2]),
    "camera_negw": lambda d: d["camera"].__setitem__("width", -1),
    "pose_nan": lambda d: d["graph"]["nodes"][0].__setitem__("pose", [float("nan"), 0, 0, 0]),
    "edge_len_list": lambda d: d["graph"]["edges"][0].__setitem__("length", [1, 2]),
    "edge_kind": lambda d: d["graph"]["edges"][0].__setitem__("kind", "teleport"),
    "graph_directed": lambda d: d["graph"].__setitem__("directed", True),
    "graph_emptynodes": lambda d: d["graph"].__setitem__("nodes", []),
    "nodes_missing_one": lambda d: d["graph"]["nodes"].pop(),
    "index_traversal": lambda d: d["index"].__setitem__("file", "../../../etc/evil.npz"),
    "data_traversal": lambda d: d.update(version=3, data="../elsewhere"),  # format 3 pointer
    "self_loop": lambda d: d["graph"]["edges"][0].__setitem__(
        "target", d["graph"]["edges"][0]["source"]
    ),
}


def _set_array(file: str, key: str, f: Callable[[np.ndarray], np.ndarray]):
    return file, lambda a: a.__setitem__(key, f(a[key]))


def _zero_row(x: np.ndarray) -> np.ndarray:
    y = x.copy()
    y[0] = 0
    return y


def _other_kind(x: np.ndarray) -> np.ndarray:
    """Descriptors of the other kind than the map's detector makes: binary (ORB) codes
    as floats, float (SIFT) vectors as bytes."""
    if x.dtype == np.uint8:
        return x.astype(np.float32)
    return np.clip(x * 255.0, 0, 255).astype(np.uint8)


def _nan_first(x: np.ndarray) -> np.ndarray:
    y = x.astype(np.float64 if x.dtype == np.float64 else np.float32).copy()
    y.reshape(-1)[0] = np.nan
    return y


#: Named edits of the arrays of snapshots.npz and index.npz.
NPZ_EDITS: dict[str, tuple[str, Callable[[dict[str, np.ndarray]], Any] | None]] = {
    "npz_bearings_nan": _set_array("snapshots.npz", "bearings", _nan_first),
    "npz_bearings_zero": _set_array("snapshots.npz", "bearings", _zero_row),
    "npz_desc_dtype": _set_array("snapshots.npz", "descriptors", _other_kind),
    "npz_offsets_str": _set_array("snapshots.npz", "offsets", lambda x: x.astype(str)),
    "npz_thumb_neg": _set_array("snapshots.npz", "thumbnail_shapes", lambda x: -x),
    "npz_ids_dup": _set_array("snapshots.npz", "node_ids", lambda x: np.full_like(x, x[0])),
    "idx_place_oob": _set_array("index.npz", "inv_place", lambda x: x + 1000),
    "idx_places_empty": _set_array("index.npz", "inv_places", lambda x: x[:0]),
    "idx_idf_nan": _set_array("index.npz", "inv_idf", _nan_first),
    "idx_ptr_bad": _set_array("index.npz", "inv_word_ptr", lambda x: x[::-1].copy()),
    "idx_kind_bad": _set_array("index.npz", "index_kind", lambda x: np.array("other")),
    "idx_missing": ("index.npz", None),  # map.json names an index that is not there
}


def make_maps(m: Path, seed: int = 0, random_mutants: int = 8) -> dict[str, Path]:
    """Corrupt copies of maps/apartment: named edits and seeded byte mutations."""
    maps = {}
    original = json.loads((AM / "map.json").read_text())
    for name, edit in MAP_EDITS.items():
        d = m / name
        shutil.copytree(AM, d)
        data = json.loads(json.dumps(original))
        edit(data)
        (d / "map.json").write_text(json.dumps(data))
        maps[name] = d
    for name, text in {
        "json_deep": _deep(200_000),
        "json_trunc": (AM / "map.json").read_text()[:200],
        "json_empty": "",
    }.items():
        d = m / name
        shutil.copytree(AM, d)
        (d / "map.json").write_text(text)
        maps[name] = d
    for name, blob in {"npz_garbage": b"PK\x03\x04garbage", "npz_empty": b""}.items():
        d = m / name
        shutil.copytree(AM, d)
        (data_dir(d) / "snapshots.npz").write_bytes(blob)
        maps[name] = d
    for name, (file, edit) in NPZ_EDITS.items():
        d = m / name
        shutil.copytree(AM, d)
        path = data_dir(d) / file
        if edit is None:
            path.unlink()
        else:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            edit(arrays)
            np.savez(path, **arrays)
        maps[name] = d
    rng = np.random.default_rng(seed)
    raw = (AM / "map.json").read_bytes()
    for k in range(random_mutants):
        b = bytearray(raw)
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(32, 127))
        d = m / f"mut{k}"
        shutil.copytree(AM, d)
        (d / "map.json").write_bytes(bytes(b))
        maps[f"mut{k}"] = d
    return maps


# -- checks ----------------------------------------------------------------------------


def digest(path: Path) -> str:
    """sha256 of a file, or of every file under a directory (names and contents)."""
    if path.is_dir():
        h = hashlib.sha256()
        for f in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(str(f.relative_to(path)).encode() + b"\0" + f.read_bytes())
        return h.hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else ""


def readable_log(path: Path) -> str:
    """ "" if the official mcap reader reads every message of ``path``, else why not."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            n = sum(1 for _ in reader.iter_messages())
    except Exception as exc:
        return f"{path.name}: {type(exc).__name__}"
    if summary is None or summary.statistics is None:
        return f"{path.name}: no summary"
    if n != summary.statistics.message_count:
        return f"{path.name}: {n} messages, summary says {summary.statistics.message_count}"
    return ""


def no_runs_dir(case: Case, r: Result) -> tuple[str, str] | None:
    assert case.cwd is not None
    if (case.cwd / "runs").exists():
        return MINOR, "a run rejected for its flags still wrote runs/"
    return None


def strict_json(case: Case, r: Result) -> tuple[str, str] | None:
    def refuse(name: str) -> None:
        raise ValueError(name)

    try:
        json.loads(r.out, parse_constant=refuse)
    except ValueError as exc:
        return DEFECT, f"--json output is not JSON ({exc})"
    return None


def run_sigterm(case: Case) -> Result:
    work = Path(tempfile.mkdtemp(prefix="sig-", dir=case.cwd))
    log = work / "run.mcap"
    argv = ["sim", "homing", "--trials", "100000", "--iterations", "5", "--log", str(log)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "topo_nav", *argv],
        cwd=work,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    started = time.monotonic()
    partials = lambda: list(work.glob("run.partial*.mcap"))  # noqa: E731
    while not partials() and time.monotonic() - started < 60 and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT if case.env.get("SIG") == "INT" else signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    r = Result(proc.returncode, "", err, time.monotonic() - started)
    want = 130 if case.env.get("SIG") == "INT" else 143
    if partials() or not log.exists():
        r.verdict, r.note = DEFECT, "the log was left as a .partial.mcap"
    elif why := readable_log(log):
        r.verdict, r.note = DEFECT, f"log unreadable: {why}"
    elif proc.returncode != want:
        r.verdict, r.note = MINOR, f"exit {proc.returncode}, not {want}"
    elif "Traceback" in err:
        r.verdict, r.note = DEFECT, "traceback"
    else:
        r.verdict, r.note = OK, f"exit {want}, complete log"
    return r


def run_race(case: Case) -> Result:
    """4 runs started together in one directory with default log names, 2 rounds."""
    lost, bad, files = 0, [], 0
    started = time.monotonic()
    for round_ in range(2):
        work = Path(tempfile.mkdtemp(prefix=f"race{round_}-", dir=case.cwd))
        procs = [
            subprocess.Popen(
                [sys.executable, "-m", "topo_nav", "sim", "homing", "--trials", "30", "--json"],
                cwd=work,
                env={**os.environ, "PYTHONPATH": str(ROOT)},
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for _ in range(4)
        ]
        for p in procs:
            out, _ = p.communicate(timeout=120)
            lost += p.returncode != 0 or not out.strip()
        logs = sorted((work / "runs").glob("*.mcap"))
        files += len(logs)
        bad += [why for lg in logs if (why := readable_log(lg))]
        if any("partial" in lg.name for lg in logs):
            bad.append("partial file left")
    r = Result(0, "", "", time.monotonic() - started)
    if lost or bad or files != 8:
        r.verdict = DEFECT
        r.note = f"{lost} of 8 results lost, {files} logs, unreadable: {bad}"
    else:
        r.verdict, r.note = OK, "8 of 8 results, 8 distinct readable logs"
    return r


def run_serve_kill(case: Case) -> Result:
    """``replay --serve`` then SIGTERM: the viewer and the temporary dir must go."""
    tmp = Path(tempfile.mkdtemp(prefix="serve-", dir=case.cwd))
    proc = subprocess.Popen(
        [sys.executable, "-m", "topo_nav", "replay", case.argv[0], "--serve"],
        cwd=tmp,
        env={**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp)},
        stderr=subprocess.PIPE,
        text=True,
    )
    started = time.monotonic()
    assert proc.stderr is not None
    proc.stderr.readline()
    children: list[int] = []
    while not children and time.monotonic() - started < 30 and proc.poll() is None:
        path = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
        children = [int(p) for p in path.read_text().split()] if path.exists() else []
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    time.sleep(1.0)
    r = Result(proc.returncode, "", "", time.monotonic() - started)
    alive = [c for c in children if Path(f"/proc/{c}").exists()]
    left = list(tmp.glob("topo-nav-replay-*"))
    if alive or left:
        r.verdict, r.note = MINOR, f"viewer alive: {bool(alive)}, temp dir left: {bool(left)}"
    else:
        r.verdict, r.note = OK, f"exit {proc.returncode}; viewer stopped, temp dir removed"
    return r


def unchanged(path: Path) -> Callable[[Case, Result], tuple[str, str] | None]:
    """A check that the file, or every file under the directory, ``path`` is as it was."""
    before = digest(path)

    def check(case: Case, r: Result) -> tuple[str, str] | None:
        if digest(path) != before:
            return DEFECT, f"{path.name} was changed"
        return None

    return check


def run_demo_other_world(case: Case) -> Result:
    """demo --map on a user's map of another world (room): refused, the map untouched."""
    assert case.cwd is not None
    roommap = case.cwd / "roommap"
    build = ["map", "build", "--world", "room", "--step", "0.5", "--features", "300"]
    made = topo_nav([*build, "--out", str(roommap), "--no-log"], case.cwd, 120)
    if made.code != 0:
        return Result(made.code, made.out, made.err, made.seconds, DEFECT, "room map not built")
    before = digest(roommap)
    r = topo_nav(["demo", "--map", str(roommap), "--json", *case.argv], case.cwd, case.timeout)
    if digest(roommap) != before:
        r.verdict, r.note = DEFECT, "the user's map was replaced"
    return r


# -- the cases -------------------------------------------------------------------------


def cases(work: Path) -> list[Case]:
    fx, d, p, s, m = (work / n for n in ("fx", "dirs", "poses", "s", "maps"))
    for x in (fx, d, p, s, m):
        x.mkdir()
    img = make_images(fx)
    cam = make_calibrations(fx)
    poses = make_poses(p)
    dirs = make_image_dirs(d, img)
    logs = make_logs(s)
    maps = make_maps(m)
    out = work / "out"
    eq = "equirect"
    no_tum = "" if TUM.exists() else f"no {TUM}"
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    no_rerun = "" if Path(rerun).exists() else "no rerun binary"
    tum = [str(img.get("tum0.png", "")), str(img.get("tum1.png", ""))]
    a, a2 = str(img["a.png"]), str(img["a2.png"])
    cs: list[Case] = []

    def add(id_: str, what: str, argv: list[str], **kw: Any) -> None:
        cs.append(Case(id_, what, [str(x) for x in argv], **kw))

    # homing-vector: images
    hv = ["homing-vector"]
    add("hv-ok", "baseline pair", [*hv, a, a2, "--camera", eq, "--json"], expect="ok",
        check=strict_json)  # fmt: skip
    add("hv-ok-tum", "TUM pair", [*hv, *tum, "--camera", cam["cam_good.yaml"], "--json"],
        expect="ok", skip=no_tum)  # fmt: skip
    for name in ("nope.png", "adir.png", "empty.png", "garbage.png", "text.png", "trunc.png",
                 "header.png", "one.png", "row.png", "bomb.png"):  # fmt: skip
        add(f"hv-{name.split('.')[0]}", f"image {name}", [*hv, fx / name, a, "--camera", eq],
            names=name, timeout=60)  # fmt: skip
    add("hv-sizes", "images of different sizes", [*hv, a, img["other.png"], "--camera", eq],
        names="other.png")  # fmt: skip
    add("hv-grey", "grey image pair", [*hv, img["grey.png"], img["grey.png"], "--camera", eq,
        "--json"], expect="ok", codes=(0, 3))  # fmt: skip
    add("hv-16bit", "16-bit png", [*hv, img["img16.png"], a, "--camera", eq, "--json"],
        expect="ok", codes=(0, 3))  # fmt: skip
    add("hv-huge", "8000x4000 pair", [*hv, img["huge.jpg"], img["huge.jpg"], "--camera", eq,
        "--json"], expect="ok", codes=(0, 3), timeout=180)  # fmt: skip
    add("hv-flat", "featureless pair", [*hv, img["flat.png"], img["flat.png"], "--camera", eq],
        expect="ok", codes=(3,))  # fmt: skip
    add("hv-identical-pinhole", "same TUM photo twice (five-point)",
        [*hv, tum[0], tum[0], "--camera", cam["cam_good.yaml"], "--json"], expect="ok",
        codes=(0, 3), skip=no_tum)  # fmt: skip
    add("hv-identical-5pt-eq", "same panorama, --method five-point",
        [*hv, a, a, "--camera", eq, "--method", "five-point", "--json"], expect="ok",
        codes=(0, 3))  # fmt: skip
    add(
        "hv-one-cam",
        "1x1 images, camera equirect:1x1",
        [*hv, img["one.png"], img["one.png"], "--camera", "equirect:1x1"],
        names="1x1",
    )
    for flag, value in (("--features", "0"), ("--features", "nan"), ("--seed", "-1")):
        add(f"hv-{flag[2:]}{value}", f"{flag} {value}", [*hv, a, a2, "--camera", eq, flag, value],
            names=flag.lstrip("-") if value != "-1" else None)  # fmt: skip
    for value in ("0", "-2", "65", "two", "1e9"):
        add(f"hv-threads{value}", f"--threads {value}",
            [*hv, a, a2, "--camera", eq, "--threads", value], names="threads")  # fmt: skip
    add("hv-threads-ok", "--threads 2", [*hv, a, a2, "--camera", eq, "--threads", "2", "--json"],
        expect="ok", check=strict_json)  # fmt: skip
    for value in ("0,0.5,1", "0,0.5,1.5,1", "nan,0,1,1", "0.5,0,0.5,1", "a,b,c,d", ""):
        add(f"hv-mask{value or 'empty'}", f"--mask {value!r}",
            [*hv, a, a2, "--camera", eq, "--mask", value], names="--mask")  # fmt: skip
    add("hv-mask-all", "--mask over the whole image", [*hv, a, a2, "--camera", eq, "--mask",
        "0,0,1,1", "--json"], expect="ok", codes=(3,), check=strict_json)  # fmt: skip
    add("hv-mask-ok", "--mask of the bottom third, twice",
        [*hv, a, a2, "--camera", eq, "--mask", "0,0.67,1,1", "--mask", "0,0.6,0.1,0.7",
         "--json"], expect="ok", check=strict_json)  # fmt: skip
    add("hv-unkcam", "unknown camera name", [*hv, a, a2, "--camera", "kaleidoscope"],
        names="kaleidoscope")  # fmt: skip
    add("hv-camsize", "equirect:0x0", [*hv, a, a2, "--camera", "equirect:0x0"], names="0x0")
    crop = img["cropped.png"]
    add("hv-cropped", "a panorama cropped to three quarters of its height, --camera equirect",
        [*hv, crop, crop, "--camera", eq], names="twice as wide")  # fmt: skip
    add("hv-camwrong", "calibration for another size",
        [*hv, a, a2, "--camera", cam["cam_good.yaml"]], names="cam_good.yaml")  # fmt: skip
    for name, path in cam.items():
        if name == "cam_good.yaml":
            continue
        add(f"hv-{name}", f"bad calibration {name}",
            [*hv, *tum, "--camera", path, "--json"], names=name, skip=no_tum,
            check=unchanged(path))  # fmt: skip

    # localise
    lo = ["localise", "--map", AM]
    add("loc-ok", "baseline image", [*lo, a, "--json"], expect="ok", check=strict_json)
    add(
        "loc-ok-world",
        "baseline --world --at",
        [*lo, "--world", "apartment", "--at", "2.5,6.25,0", "--json"],
        expect="ok",
    )
    add("loc-none", "neither images nor --world", lo, names="--world")
    for name in ("nope.png", "adir.png", "empty.png", "garbage.png", "trunc.png", "one.png",
                 "row.png", "bomb.png"):  # fmt: skip
        add(f"loc-{name.split('.')[0]}", f"image {name}", [*lo, fx / name, "--json"], names=name,
            timeout=30)  # fmt: skip
    add("loc-other", "640x480 image vs 512x256 map", [*lo, img["other.png"]], names="other.png")
    for at in ("a,b,c", "nan,0,0", "inf,0,0", "1,2", ""):
        add(f"loc-at-{at or 'empty'}", f"--at {at!r}",
            [*lo, "--world", "apartment", "--at", at], names="--at")  # fmt: skip
    add(
        "loc-at-outside",
        "--at outside the world",
        [*lo, "--world", "apartment", "--at", "1000,1000,0", "--json"],
        names="1000",
    )
    add("loc-unkworld", "unknown world", [*lo, "--world", "mars", "--at", "1,1,0"], names="mars")
    add("loc-mapmissing", "missing map dir", ["localise", "--map", fx / "nomap", a],
        names="nomap")  # fmt: skip
    add("loc-mapfile", "map is a file", ["localise", "--map", a, a], names="a.png")

    # world
    wr = ["world", "render", "apartment", "--at", "2.5,6.25,0"]
    add("world-ok", "world info --json", ["world", "info", "apartment", "--json"], expect="ok",
        check=strict_json)  # fmt: skip
    add("world-unk", "unknown world", ["world", "info", "mars"], names="mars")
    add("wr-ok", "render baseline", [*wr, "--out", work / "wr.png"], expect="ok")
    add("wr-abc", "--at a,b,c", ["world", "render", "apartment", "--at", "a,b,c", "--out",
        work / "wr.png"], names="--at")  # fmt: skip
    add("wr-outside", "render outside rooms", ["world", "render", "apartment", "--at",
        "100,100,0", "--out", work / "wr.png"], names="100")  # fmt: skip
    add("wr-znan", "--z nan", [*wr, "--z", "nan", "--out", work / "wr.png"], names="--z")
    add("wr-zneg", "--z -5", [*wr, "--z", "-5", "--out", work / "wr.png"], names="--z")
    add("wr-size0", "--image-size 0x0", [*wr, "--image-size", "0x0", "--out", work / "wr.png"],
        names="0x0")  # fmt: skip
    add("wr-sizehuge", "--image-size 200000x100000",
        [*wr, "--image-size", "200000x100000", "--out", work / "wr.png"], names="image-size",
        timeout=60)  # fmt: skip
    add("wr-outext", "--out x.xyz", [*wr, "--out", work / "wr.xyz"], names="wr.xyz")
    add("wr-outisdir", "--out is a directory", [*wr, "--out", fx / "adir.png"], names="adir.png")

    # sim homing
    sim = ["sim", "homing", "--no-log"]
    add("sim-ok", "paper2d 20 trials", [*sim, "--trials", "20", "--json"], expect="ok",
        check=strict_json)  # fmt: skip
    for flag, value in [("--trials", "-1"), ("--trials", "0"), ("--trials", "nan"),
                        ("--scale", "nan"), ("--scale", "inf"), ("--scale", "0"),
                        ("--scale", "1e-300"), ("--scale", "1e300"), ("--features", "0"),
                        ("--landmarks", "0"), ("--noise-deg", "inf"), ("--noise-deg", "-1"),
                        ("--outliers", "1"), ("--outliers", "nan"), ("--iterations", "0"),
                        ("--max-step", "inf"), ("--success-radius", "nan"),
                        ("--tilt-deg", "10"), ("--robust", "0"), ("--seed", "-1")]:  # fmt: skip
        add(f"sim{flag[1:]}-{value}", f"{flag} {value}", [*sim, "--trials", "2", flag, value]
            if flag != "--trials" else [*sim, flag, value],
            names=flag.lstrip("-") if flag != "--seed" else None)  # fmt: skip
    add(
        "sim-trials-huge",
        "--trials 1e9 (must be refused up front, not allocated)",
        [*sim, "--trials", "1000000000", "--json"],
        names="trials",
        timeout=40,
    )
    add("sim-unkworld", "unknown world", [*sim, "--world", "mars"], names="mars")
    add("sim-vision-paper", "--vision with paper2d", [*sim, "--vision"], names="--vision")
    for flag, value in [("--features", "-5"), ("--scale", "nan"), ("--landmarks", "-5"),
                        ("--image-size", "10x10"),
                        ("--image-size", "abc")]:  # fmt: skip
        add(f"sim-v{flag[1:]}-{value}", f"vision {flag} {value}",
            [*sim, "--world", "room", "--trials", "1", "--iterations", "1", "--json", flag,
             value], names=flag.lstrip("-"), timeout=90)  # fmt: skip
    add("sim-v-robust-2", "vision --robust 2 (valid: Huber weights past 2 x the median)",
        [*sim, "--world", "room", "--trials", "1", "--iterations", "1", "--json", "--robust",
         "2"], expect="ok", check=strict_json, timeout=90)  # fmt: skip
    add("sim-v-size-huge", "vision --image-size 100000x50000",
        [*sim, "--world", "room", "--image-size", "100000x50000", "--trials", "1",
         "--iterations", "1"], names="image-size", timeout=60)  # fmt: skip
    empty = work / "emptycwd"
    empty.mkdir()
    add(
        "runs-on-bad-input",
        "a run rejected for its flags writes no log",
        ["sim", "homing", "--trials", "-1"],
        cwd=empty,
        names="trials",
        check=no_runs_dir,
    )

    # map build (short ones)
    mb = ["map", "build"]
    dsimg = ["--images", DS / "images"]
    dscam = ["--camera", DS / "camera.json"]
    add("mb-img-ok", "images + poses baseline",
        [*mb, *dsimg, "--poses", DS / "poses.csv", *dscam, "--out", out / "ok", "--json",
         "--no-log"], expect="ok", check=strict_json)  # fmt: skip
    add("mb-nosrc", "no source", [*mb, "--out", out / "x"], names="--images")
    add("mb-nocam", "--images without --camera", [*mb, *dsimg, "--out", out / "x", "--no-log"],
        names="--camera")  # fmt: skip
    for name, path in dirs.items():
        if name == "six":  # the good folder the --out cases build from
            continue
        add(f"mb-img-{name}", f"--images dir: {name}",
            [*mb, "--images", path, "--camera", "equirect", "--out", out / f"x{name}",
             "--no-log"], names=name if name in ("empty",) else None,
            timeout=30 if name == "bomb" else 90)  # fmt: skip
    add("mb-threads0", "--threads 0", [*mb, *dsimg, *dscam, "--threads", "0", "--out",
        out / "x", "--no-log"], names="threads")  # fmt: skip
    add("mb-img-tiny11", "1x1 images, camera equirect:1x1",
        [*mb, "--images", dirs["tiny"], "--camera", "equirect:1x1", "--out", out / "x",
         "--no-log"], names="1x1")  # fmt: skip
    for name, path in poses.items():
        add(f"mb-poses-{name.split('.')[0]}", f"--poses {name}",
            [*mb, *dsimg, "--poses", path, *dscam, "--out", out / f"p{name}", "--no-log"],
            names=name, check=unchanged(path))  # fmt: skip
    add("mb-mask-bad", "--mask 0,1,1,0.5", [*mb, *dsimg, *dscam, "--mask", "0,1,1,0.5",
        "--out", out / "x", "--no-log"], names="--mask")  # fmt: skip
    good = m / "good"
    shutil.copytree(AM, good)
    add("mb-mask-extend", "--mask with --extend", [*mb, *dsimg, *dscam, "--mask", "0,0.5,1,1",
        "--extend", good, "--no-log"], names="--mask", check=unchanged(good))  # fmt: skip
    add("mb-feat-0", "--features 0", [*mb, *dsimg, *dscam, "--features", "0", "--out",
        out / "x", "--no-log"], names="--features")  # fmt: skip
    for step in ("0", "-1", "nan", "inf", "1e-9"):
        add(f"mb-step-{step}", f"--world --step {step}",
            [*mb, "--world", "room", "--step", step, "--out", out / "x", "--no-log"],
            names="--step", timeout=60)  # fmt: skip
    add("mb-world-tinycam", "--world room --camera equirect:1x1",
        [*mb, "--world", "room", "--camera", "equirect:1x1", "--out", out / "x", "--no-log"],
        names="1x1")  # fmt: skip
    (work / "afile").write_text("x")
    six = ["--images", dirs["six"], *dscam]
    add("mb-out-underfile", "--out under a regular file",
        [*mb, *six, "--out", work / "afile" / "map", "--no-log"], names="afile")  # fmt: skip
    precious = work / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("important\n")
    add("mb-out-nonmap", "--out onto a directory holding user files",
        [*mb, *six, "--out", precious, "--no-log", "--json"], names="precious",
        check=lambda c, r: None if (precious / "notes.txt").exists()
        else (DEFECT, "user file deleted"))  # fmt: skip
    existing = work / "existing"
    shutil.copytree(AM, existing)
    add("mb-out-map", "--out onto an existing map without --force",
        [*mb, *six, "--out", existing, "--no-log"], names="--force",
        check=unchanged(existing))  # fmt: skip
    add("mb-out-map-late", "--out onto a map, --world apartment: refused before the build",
        [*mb, "--world", "apartment", "--out", existing, "--no-log"], names="--force",
        timeout=15, check=unchanged(existing))  # fmt: skip
    add("mb-out-late", "--out under a regular file, --world apartment: refused before the build",
        [*mb, "--world", "apartment", "--out", work / "afile" / "map", "--no-log"],
        names="afile", timeout=15)  # fmt: skip
    add(
        "mb-log-dir",
        "--log is an existing directory",
        [*mb, *six, "--out", out / "ld", "--log", fx / "adir.png"],
        names="adir.png",
    )

    # map build --mcap
    bag = DS / "apartment_seq.mcap"
    mm = [*mb, "--camera", "equirect", "--out", out / "x", "--no-log"]
    add("bag-missing", "--mcap missing", [*mm, "--mcap", s / "nope.mcap", "--topic", "/c"],
        names="nope.mcap")  # fmt: skip
    add("bag-png", "--mcap a PNG file", [*mm, "--mcap", a, "--topic", "/c"], names="a.png")
    add("bag-empty", "--mcap empty", [*mm, "--mcap", logs["empty.mcap"], "--topic", "/c"],
        names="empty.mcap")  # fmt: skip
    add(
        "bag-garbage",
        "--mcap magic + garbage",
        [*mm, "--mcap", logs["magic_garbage.mcap"], "--topic", "/c"],
        names="magic_garbage",
    )
    add("bag-notopic", "--mcap without --topic", [*mm, "--mcap", bag], names="--topic")
    add("bag-wrongtopic", "--topic that does not exist", [*mm, "--mcap", bag, "--topic",
        "/nope"], names="/nope")  # fmt: skip
    add("bag-nofooter", "--mcap missing its footer",
        [*mb, "--mcap", logs["nofooter.mcap"], "--topic", "/camera/image/compressed",
         "--camera", "equirect", "--out", out / "nf", "--no-log", "--json"], expect="ok",
        codes=(0, 2))  # fmt: skip

    # follow (quick rejections only: full runs take tens of seconds)
    fo = ["follow", "--map", AM, "--world", "apartment", "--no-log"]
    for flag, value in [("--goal", "99999"), ("--goal", "")]:
        add(f"fo-goal-{value or 'empty'}", f"{flag} {value!r}", [*fo, flag, value],
            names=value or "goal")  # fmt: skip
    add("fo-start-unk", "--start 99999", [*fo, "--start", "99999", "--goal", "5"], names="99999")
    add("fo-threads0", "--threads 0", [*fo, "--goal", "5", "--threads", "0"], names="threads")
    for sp in ("a,b,c", "nan,0,0", "1,2"):
        add(f"fo-sp-{sp}", f"--start-pose {sp}", [*fo, "--start-pose", sp, "--goal", "5"],
            names="--start-pose")  # fmt: skip
    add("fo-door-unk", "--close-door nosuch", [*fo, "--goal", "5", "--close-door", "nosuch"],
        names="nosuch")  # fmt: skip
    add("fo-map-missing", "--map missing", ["follow", "--map", fx / "nomap", "--world",
        "apartment", "--goal", "5", "--no-log"], names="nomap")  # fmt: skip
    add("fo-map-camera_empty", "map with camera {}",
        ["follow", "--map", maps["camera_empty"], "--world", "apartment", "--start", "0",
         "--goal", "1", "--no-log"], names="camera_empty")  # fmt: skip
    add("fo-log-dir", "--log is an existing directory",
        ["follow", "--map", AM, "--world", "apartment", "--start", "0", "--goal", "1", "--log",
         fx / "adir.png"], names="adir.png", timeout=60)  # fmt: skip

    # map merge: its own inputs are never written over, and one map given twice is refused
    mine = work / "mine"
    if not mine.exists():
        shutil.copytree(AM, mine)
    add("mm-out-input", "map merge --out one of the maps merged, --force",
        ["map", "merge", mine, AM, "--out", mine, "--force", "--no-log"],
        names="own input", check=unchanged(mine))  # fmt: skip
    add("mm-twice", "map merge with one map given twice (another spelling of its path)",
        ["map", "merge", mine, f"{mine}/", "--out", work / "twice", "--no-log"],
        names="given twice", check=unchanged(mine))  # fmt: skip

    # corrupt maps
    for name, path in maps.items():
        random = name.startswith("mut")  # a random byte edit may leave a valid map
        add(f"mi-{name}", f"map info on corrupt map {name}", ["map", "info", path, "--json"],
            names=name, check=unchanged(path), expect="ok" if random else "error",
            codes=(0, 2))  # fmt: skip
    for name, path in maps.items():
        if name.startswith("mut"):
            continue
        add(f"ml-{name}", f"localise --world on corrupt map {name}",
            ["localise", "--map", path, "--world", "apartment", "--at", "2.5,6.25,0"],
            names=name, check=unchanged(path))  # fmt: skip

    # demo: the paths it is given are checked first and never clobbered
    precious2 = work / "precious2"
    precious2.mkdir()
    (precious2 / "notes.txt").write_text("notes\n")
    dlog = ["--log", str(work / "demo.mcap"), "--json"]
    add("demo-nonmapdir", "demo --map onto a directory holding user files",
        ["demo", "--map", precious2, "--force", *dlog], names="precious2", timeout=30,
        check=unchanged(precious2))  # fmt: skip
    add("demo-mapfile", "demo --map is a regular file: refused before the teach run",
        ["demo", "--map", a, *dlog], names="a.png", timeout=30)  # fmt: skip
    add("demo-logdir", "demo --log is a directory: refused before the run",
        ["demo", "--map", AM, "--log", fx / "adir.png", "--json"], names="adir.png",
        timeout=30)  # fmt: skip
    cs.append(Case("demo-roommap", "demo --map on a user's map of another world (room)",
                   ["--log", str(work / "demo2.mcap")], names="--force", cwd=work,
                   run=run_demo_other_world, timeout=90))  # fmt: skip

    # replay
    rp = ["replay"]
    add("rp-ok", "baseline --save", [*rp, logs["f1.mcap"], "--save", s / "ok.rrd"], expect="ok")
    for name in ("cut50.mcap", "cut90.mcap", "nofooter.mcap"):
        add(f"rp-{name.split('.')[0]}", f"truncated log {name} (recovered with a warning)",
            [*rp, logs[name], "--save", s / f"{name}.rrd"], expect="ok",
            check=unchanged(logs[name]))  # fmt: skip
    for name in ("cut5.mcap", "magic_garbage.mcap", "text.mcap", "empty.mcap", "adir.mcap"):
        add(f"rp-{name.split('.')[0]}", f"replay {name}", [*rp, logs[name], "--save",
            s / "x.rrd"], names=name)  # fmt: skip
    add("rp-missing", "replay a missing file", [*rp, s / "nope.mcap", "--save", s / "x.rrd"],
        names="nope.mcap")  # fmt: skip
    add("rp-save-ext", "--save x.png", [*rp, logs["f1.mcap"], "--save", s / "x.png"],
        names="x.png")  # fmt: skip
    add(
        "rp-save-underfile",
        "--save under a regular file",
        [*rp, logs["f1.mcap"], "--save", work / "afile" / "x.rrd"],
        names="x.rrd",
    )
    add("rp-seek-huge", "--seek 999999", [*rp, logs["f1.mcap"], "--save", s / "x.rrd",
        "--seek", "999999"], names="999999")  # fmt: skip
    add("rp-seek-nan", "--seek nans", [*rp, logs["f1.mcap"], "--save", s / "x.rrd", "--seek",
        "nans"], names="seek")  # fmt: skip
    add("rp-seek-unk", "--seek unknown event", [*rp, logs["f1.mcap"], "--save", s / "x.rrd",
        "--seek", "nosuch"], names="nosuch")  # fmt: skip
    for port in ("-1", "70000"):
        add(
            f"rp-port-{port}",
            f"--serve --port {port}",
            [*rp, logs["f1.mcap"], "--serve", "--port", port],
            names="--port",
            timeout=30,
        )
    cs.append(Case("rp-serve-sigterm", "replay --serve stopped by SIGTERM",
                   [str(logs["f1.mcap"])], cwd=work, run=run_serve_kill,
                   skip=no_rerun))  # fmt: skip

    # signals and concurrency
    cs.append(Case("sig-term", "SIGTERM a sim homing run", cwd=work, run=run_sigterm))
    cs.append(Case("sig-int", "SIGINT a sim homing run", cwd=work, run=run_sigterm,
                   env={"SIG": "INT"}))  # fmt: skip
    cs.append(Case("conc-logname-race", "4 runs started together, default log names, 2 rounds",
                   cwd=work, run=run_race))  # fmt: skip
    return cs


# -- main ------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    parser = bench.parser
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--jobs", type=int, default=2, choices=(1, 2), help="parallel runs")
    parser.add_argument("--only", action="append", default=[], metavar="PREFIX",
                        help="run only the cases whose id starts with PREFIX")  # fmt: skip
    parser.add_argument("--round", type=int, default=1, choices=(1, 2),
                        help="1: the first audit's table; 2: the second review's "
                        "(reviews/bad-input-2.md), tallied as it counted")  # fmt: skip
    args = bench.parse(argv)
    # A shell starts a background job with SIGINT ignored, and a child keeps that across
    # exec (as Python does, by convention): the SIGINT case would then time out. A handler
    # of our own is reset to the default in every child.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    with tempfile.TemporaryDirectory(prefix="topo-nav-audit-") as tmp:
        work = Path(tmp)
        if args.round == 2:
            from _audit_round2_cases import cases_round2

            all_cases = cases_round2(work)
        else:
            all_cases = cases(work)
        chosen = [c for c in all_cases if not args.only or c.id.startswith(tuple(args.only))]
        started = time.monotonic()
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(lambda c: run_case(c, work), chosen))
        wall = time.monotonic() - started
    totals = Counter(r.verdict for r in results)
    rows = [
        {
            "id": c.id,
            "case": c.what,
            "command": " ".join(["topo-nav", *c.argv]).replace(str(work), "$W"),
            "exit": r.code,
            "outcome": (r.note or first_line(r)).replace(str(work), "$W"),
            "first_line": first_line(r).replace(str(work), "$W"),
            "verdict": r.verdict,
            "seconds": round(r.seconds, 2),
        }
        for c, r in zip(chosen, results, strict=True)
    ]
    summary = {"cases": len(rows), "totals": dict(totals), "wall_seconds": round(wall, 1)}
    if args.round == 2:
        from _audit_round2 import tally, write_round2

        summary["tally"] = tally(rows)
        write_round2(bench, rows, summary, args.json)
    if args.json:
        print(json.dumps({"summary": summary, "rows": rows}, indent=1))
        return 0
    print("| case | exit | outcome | verdict |")
    print("|---|---|---|---|")
    for row in rows:
        outcome = (
            row["outcome"] if row["verdict"] == OK else f"{row['outcome']} · {row['first_line']}"
        )
        verdict = (
            row["verdict"] if row["verdict"] in (OK, POOR, SKIPPED) else f"**{row['verdict']}**"
        )
        print(f"| {row['id']}: {row['case']} | {row['exit']} | {outcome[:220]} | {verdict} |")
    print()
    print(
        f"{len(rows)} cases in {wall:.0f} s: "
        + ", ".join(f"{k} {v}" for k, v in totals.most_common())
    )
    if "tally" in summary:
        print(", ".join(f"{k} {v}" for k, v in summary["tally"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
