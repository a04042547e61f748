"""Large pinhole images: what the default's bound on features and size buys and costs.

The pinhole default was chosen on 640 x 480 TUM frames: RootSIFT, 6500 features a
megapixel, detected at 3/4 size. Carried to a phone's or a DSLR's photograph that grows
without end (up to 128,000 features a 20 MP view), so the default keeps at most
``MAX_VIEW_FEATURES`` and describes an image over ``MAX_DESCRIBED_SIDE_PX`` as one of
that size (``vision.matching``). Two measurements, each against the unbounded
carrying-over (*unbounded*: the same density and detection scale at any size):

- **Cost on real texture**: mosaics of the real TUM frames (k x k of them, real pixels
  everywhere at every size) through the shipped path of ``topo-nav homing-vector`` (the
  view's features, the match, the direction), each run in its own process, its wall
  and CPU time and peak memory. Two mosaics are no pair of views of one scene, so the
  direction is not scored here and the solver runs to its sample limit.
- **Accuracy**: the real TUM pairs under 1 m, both photographs upscaled k times (the
  camera matrix scaled alike), through the same path; upscaling adds no detail, so this
  checks that the bound costs no accuracy where the pixels are the same, not what
  finer real pixels would give.

    .venv/bin/python tools/bench_large_pinhole.py            # writes BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from _tum_panoramas import scaled_camera  # noqa: E402
from bench_real_pairs import DEFAULT_DATA, NO_ANSWER_DEG, angle_deg, near_pairs  # noqa: E402

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.io.tum import load_tum, true_direction  # noqa: E402
from topo_nav.vision.camera import Pinhole  # noqa: E402
from topo_nav.vision.camera_direction import camera_answer  # noqa: E402
from topo_nav.vision.direction import NoDirection  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    DETECT_SCALE,
    FEATURES_PER_MEGAPIXEL,
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)

COST_TILES = (2, 4, 8)  # mosaics of k x k frames: 1280 x 960, 2560 x 1920, 5120 x 3840
ACCURACY_FACTORS = (4, 8)  # the TUM pairs upscaled to 2560 x 1920 and 5120 x 3840
PAIR_STEP = 4  # every fourth pair under 1 m: a pair at 5120 x 3840 unbounded takes seconds


def unbounded(camera: Pinhole) -> VisionConfig:
    """The pinhole default carried to ``camera``'s size without its bound."""
    v = vision_config_for(camera, planar=False)
    count = max(100, round(FEATURES_PER_MEGAPIXEL * camera.width * camera.height / 1e6))
    f = dataclasses.replace(v.features, max_features=count, detect_scale=DETECT_SCALE)
    return dataclasses.replace(v, features=f)


def settings(camera: Pinhole, name: str) -> VisionConfig:
    """The row's vision settings: ``default`` (bounded) or ``unbounded``."""
    if name == "unbounded":
        return unbounded(camera)
    return vision_config_for(camera, planar=False)  # homing-vector verifies generally


def home(cur, ref, camera: Pinhole, vision: VisionConfig, seed: list[int]):  # type: ignore[no-untyped-def]
    """``homing-vector``'s answer for two images (None: refused), and the features a view."""
    a, b = (snapshot_from_image(im, camera, vision, None) for im in (cur, ref))
    rng = np.random.default_rng(seed)
    match = match_snapshots(a, b, rng, vision)
    try:
        got = camera_answer(match, camera, vision, rng)
    except NoDirection:
        return None, (len(a) + len(b)) / 2
    return (None if got.at_home else got.vector), (len(a) + len(b)) / 2


def one(args) -> int:  # type: ignore[no-untyped-def]
    """A cost run in its own process (``--one``): the mosaics' path, printed as JSON."""
    cur, ref = (cv2.imread(str(p), cv2.IMREAD_COLOR) for p in args.one[:2])
    camera = _camera_of(cur.shape[1], cur.shape[0], args.data)
    vision = settings(camera, args.one[2])
    t = time.perf_counter()
    _, feats = home(cur, ref, camera, vision, [0])
    print(json.dumps({"wall": time.perf_counter() - t, "features": feats}))
    return 0


def _camera_of(width: int, height: int, data: Path) -> Pinhole:
    base = load_tum(data).camera
    return scaled_camera(base, width / base.width)


def mosaics(frames: list[np.ndarray], k: int, folder: Path) -> tuple[Path, Path]:
    """Two mosaics of ``k`` x ``k`` real frames (seeded orders), written as JPEG files."""
    rng = np.random.default_rng(k)
    out = []
    for n in range(2):
        order = rng.permutation(len(frames))
        rows = [
            np.hstack([frames[order[(r * k + c) % len(frames)]] for c in range(k)])
            for r in range(k)
        ]
        path = folder / f"mosaic{k}_{n}.jpg"
        cv2.imwrite(str(path), np.vstack(rows))
        out.append(path)
    return out[0], out[1]


def cost_rows(data: Path, frames: list[np.ndarray]) -> list[list[str]]:
    """Per mosaic size and setting: wall, CPU and peak memory of one process."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in COST_TILES:
            a, b = mosaics(frames, k, Path(tmp))
            h, w = frames[0].shape[:2]
            for name in ("default", "unbounded"):
                cmd = [sys.executable, __file__, "--data", str(data), "--one", str(a), str(b), name]
                proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
                out = proc.stdout.read()  # type: ignore[union-attr]
                _, status, use = os.wait4(proc.pid, 0)
                if status != 0:
                    raise RuntimeError(f"{' '.join(cmd)} failed")
                got = json.loads(out)
                rows.append(
                    [
                        f"{w * k} x {h * k}",
                        name,
                        f"{got['features']:.0f}",
                        f"{got['wall']:.1f}",
                        f"{use.ru_utime + use.ru_stime:.1f}",
                        f"{use.ru_maxrss / 1024:.0f}",
                    ]
                )
    return rows


def accuracy_rows(data: Path) -> list[list[str]]:
    """Per upscaling and setting: AAE (refusals 90 deg), median, answered, features a
    view and seconds a pair, over every :data:`PAIR_STEP`-th TUM pair under 1 m."""
    seq = load_tum(data)
    pairs = near_pairs(seq.frames)[0][::PAIR_STEP]
    photos = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames]
    rows = []
    for k in ACCURACY_FACTORS:
        camera = scaled_camera(seq.camera, k)
        size = (camera.width, camera.height)
        big = {
            i: cv2.resize(photos[i], size, interpolation=cv2.INTER_CUBIC)
            for i in set(sum(pairs, ()))
        }
        for name in ("default", "unbounded"):
            vision = settings(camera, name)
            errs, feats, secs = [], [], []
            for i, j in pairs:
                t = time.process_time()
                v, n = home(big[i], big[j], camera, vision, [i, j])
                secs.append(time.process_time() - t)
                feats.append(n)
                truth = camera.body_from_camera @ true_direction(seq.frames[i], seq.frames[j])
                errs.append(NO_ANSWER_DEG if v is None else angle_deg(v, truth))
            e = np.array(errs)
            answered = e[e < NO_ANSWER_DEG] if (e < NO_ANSWER_DEG).any() else e
            rows.append(
                [
                    f"{camera.width} x {camera.height}",
                    name,
                    f"{len(pairs)}",
                    f"{e.mean():.2f}",
                    f"{np.median(answered):.2f}",
                    f"{100 * np.mean(e < NO_ANSWER_DEG):.0f}%",
                    f"{np.median(feats):.0f}",
                    f"{np.median(secs):.1f}",
                ]
            )
    return rows


def section(data: Path) -> str:
    seq = load_tum(data)
    frames = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames]
    base = vision_config_for(seq.camera)
    return "\n".join(
        [
            "## Large pinhole images: the default's bound (`tools/bench_large_pinhole.py`)",
            "",
            f"The pinhole default on `{data.name}`'s 640 x 480 frames: RootSIFT "
            f"{base.features.max_features} features at {base.features.detect_scale:g} size. "
            "A larger image keeps that density up to 8192 features a view, and one over 3200 "
            "px on its long side is described as one of 3200 px (`MAX_VIEW_FEATURES`, "
            "`MAX_DESCRIBED_SIDE_PX`: COLMAP's SIFT defaults). *Unbounded*: the density and "
            "scale carried to any size, as before 2026-12-25.",
            "",
            "Cost on real texture: two mosaics of k x k real TUM frames (JPEG files) through "
            "`homing-vector`'s path, one process each, one core. Two mosaics are no pair of "
            "one scene: the solver runs to its sample limit, so the direction's time is its "
            "worst.",
            "",
            table(
                ["image", "settings", "features a view", "wall (s)", "CPU (s)", "peak MB"],
                cost_rows(data, frames),
            ),
            "",
            f"Accuracy: every {PAIR_STEP}th real TUM pair under 1 m, both photographs "
            "upscaled (bicubic) with the camera matrix; a refusal counts 90 deg. Upscaling "
            "adds no detail: a check that the bound costs no accuracy where the pixels are "
            "the same, not of what finer real pixels would give.",
            "",
            table(
                [
                    "image",
                    "settings",
                    "pairs",
                    "AAE (deg)",
                    "median answered",
                    "answered",
                    "features a view",
                    "CPU s a pair",
                ],
                accuracy_rows(data),
            ),
            "",
            "Source: Sturm et al., IROS 2012 (CC BY 4.0).",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence")
    bench.parser.add_argument(
        "--one", nargs=3, metavar=("CUR", "HOME", "SETTINGS"), help=argparse.SUPPRESS
    )
    args = bench.parse(argv)
    cv2.setNumThreads(1)
    if args.one:
        return one(args)
    bench.publish(section(args.data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
