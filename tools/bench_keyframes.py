"""Keyframe selection on real pixels: the legs the map builder makes, and whether a robot
could home along them.

The builder makes a node when a frame's verified matches with the last keyframe fall
under ``MapBuilderConfig.keyframe_min_inliers`` (120) or their RMS separation-angle error
exceeds ``keyframe_max_rms_deg`` (10 deg). Both were set on rendered teach runs
(RootSIFT on 512 x 256 panoramas, a frame every 10 cm). Here the shipped builder
(``build_map``, as ``map build --images`` runs it) takes the 17 real TUM fr3
long-office frames in order (about 0.3 m apart, motion-capture poses):
- as the pinhole photographs they are;
- set into level 2048 x 1024 and 1024 x 512 panoramas (``tools/_tum_panoramas.py``),
  under the upright model (``--motion planar``) and the general one (``map build
  --images``' default), and as JPEG files of them.

Each leg (consecutive keyframes) is then asked for its direction as ``homing-vector``
asks it: the camera's features, matcher, estimator, gate and flags, from the leg's start
towards its end. Error = angle to the motion capture's direction; a refusal counts
90 deg. A leg a robot could not home along is one refused or more than 45 deg off.
Every frame of the run is also localised in the map built from it, as ``localise`` does,
with the builder's rule that a frame its map would not place is a keyframe
(``MapBuilderConfig.keyframe_localisable``) and without it.
Nothing here is chosen: it checks that the rendered settings carry over.

    .venv/bin/python tools/bench_keyframes.py            # writes BENCHMARKS.md
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import itertools
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

import _tum_panoramas  # noqa: E402
from bench_real_pairs import angle_deg  # noqa: E402

from tools.kit import SHARED_DATA, Benchmark  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.io.sources import Frame  # noqa: E402
from topo_nav.io.tum import load_tum, true_direction  # noqa: E402
from topo_nav.mapping.builder import build_map  # noqa: E402
from topo_nav.mapping.builder_config import MapBuilderConfig  # noqa: E402
from topo_nav.mapping.localise import Localiser  # noqa: E402
from topo_nav.records import KeyframeRecord  # noqa: E402
from topo_nav.vision.camera import Camera, Equirectangular  # noqa: E402
from topo_nav.vision.camera_direction import camera_answer  # noqa: E402
from topo_nav.vision.direction import NoDirection  # noqa: E402
from topo_nav.vision.matching import match_snapshots, snapshot_from_image  # noqa: E402

DATA = SHARED_DATA
WRONG_DEG = 45.0  # a leg answered further off than this could not be homed along
NO_ANSWER_DEG = 90.0  # a refusal's error
HALF = 9  # frames of the run a half map is taught on
BEFORE = "the keyframe rule before (`keyframe_localisable=False`)"


def legs(  # type: ignore[no-untyped-def]
    images: list[np.ndarray], camera: Camera, planar: bool, truth, localisable: bool = True
) -> dict:
    """Build the map of ``images`` (in order) and ask each leg for its direction, from its
    start and from every frame between its ends (a place on the way the follower passes,
    its view described as the follower describes its camera's); then localise every frame
    in the map as ``localise`` does (:func:`placed`).

    ``truth(i, j)``: the true unit direction from frame ``i`` to frame ``j`` in the
    body frame of ``i``. ``localisable``: ``MapBuilderConfig.keyframe_localisable``.
    """
    config = MapBuilderConfig(seed=0, planar=planar, keyframe_localisable=localisable)
    m, kept = built(images, camera, config)
    vision = dataclasses.replace(m.vision, planar=False)  # as homing-vector matches

    def error(a: int, current: Snapshot, b: int, home: Snapshot) -> float | None:
        rng = np.random.default_rng([a, b])
        match = match_snapshots(current, home, rng, vision)
        try:
            got = camera_answer(match, camera, vision, rng)
        except NoDirection:
            return None
        return NO_ANSWER_DEG if got.at_home else angle_deg(got.vector, truth(a, b))

    errors, along = [], []
    for (a, na), (b, nb) in itertools.pairwise(kept):
        home = m.snapshot(nb)
        errors.append(error(a, m.snapshot(na), b, home))
        for k in range(a + 1, b):
            along.append(error(k, snapshot_from_image(images[k], camera, m.vision, None), b, home))
    return {
        "frames": [f for f, _ in kept],
        "errors": errors,
        "along": along,
        "placed": placed(m, images, kept),
        "sequence": {k: tally(v, kept) for k, v in sequenced(m, images).items()},
    }


def built(images: list[np.ndarray], camera: Camera, config: MapBuilderConfig):  # type: ignore[no-untyped-def]
    """The map the builder makes of ``images`` in order, and its keyframes ``(frame, node)``."""
    frames = [Frame(i, float(i), im, None, None, f"{i:02d}") for i, im in enumerate(images)]
    records: list[KeyframeRecord] = []

    def observe(record: object) -> None:
        if isinstance(record, KeyframeRecord):
            records.append(record)

    m = build_map(frames, camera, config, observe)
    return m, [(r.frame, r.node) for r in records if r.is_keyframe]


def placed(m, images: list[np.ndarray], kept: list[tuple[int, str]]) -> tuple[int, int, int]:  # type: ignore[no-untyped-def]
    """Every frame of the teach run localised in its map (``Localiser``, as ``localise``
    asks): ``(at its keyframe, elsewhere, not in the map)`` (:func:`tally`)."""
    loc = Localiser(m)
    return tally([loc.localise(loc.snapshot(image)).node for image in images], kept)


def tally(answers: list[str | None], kept: list[tuple[int, str]]) -> tuple[int, int, int]:
    """``(at its keyframe, elsewhere, not in the map)`` of the nodes ``answers`` gives frame
    ``0, 1, ...`` (None: not in the map), where *its keyframe* is the last one at or before
    the frame or the next one (a frame between two keyframes lies between their places)."""
    at = elsewhere = refused = 0
    for k, node in enumerate(answers):
        if node is None:
            refused += 1
            continue
        i = max(j for j, (f, _) in enumerate(kept) if f <= k)
        near = {kept[i][1]} | ({kept[i + 1][1]} if i + 1 < len(kept) and kept[i][0] != k else set())
        at, elsewhere = (at + 1, elsewhere) if node in near else (at, elsewhere + 1)
    return at, elsewhere, refused


def sequenced(m, images: list[np.ndarray]) -> dict[bool, list[str | None]]:  # type: ignore[no-untyped-def]
    """The run ``images`` localised in order in ``m`` as ``localise --sequence`` does, by
    the sequence alone and verified (``Localiser.localise_sequence(verify=...)``): the
    node each frame is placed at, None where it is not in the map."""
    loc = Localiser(m)
    return {
        verify: [p.node if p.in_map else None for p in loc.localise_sequence(images, verify=verify)]
        for verify in (False, True)
    }


def taught_half(images: list[np.ndarray], camera: Camera, positions: np.ndarray) -> dict:
    """A map of the run's first :data:`HALF` frames (general motion, as ``map build
    --images``), the whole run localised with ``--sequence``: the taught frames tallied
    (:func:`tally`), and the frames past the map's end placed or not, each with its
    distance to the nearest keyframe."""
    m, kept = built(images[:HALF], camera, MapBuilderConfig(seed=0, planar=False))
    away = [float(np.min(np.linalg.norm(positions[[f for f, _ in kept]] - p, axis=1)))
            for p in positions]  # fmt: skip
    out = {"kept": [f for f, _ in kept]}
    for verify, answers in sequenced(m, images).items():
        past = [(away[k], node) for k, node in enumerate(answers) if k >= HALF]
        out[verify] = (tally(answers[:HALF], kept), past)
    return out


def _counts(errors: list[float | None]) -> str:
    """``AAE | refused | > 45 deg`` of ``errors`` (None: refused, counted 90 deg)."""
    counted = np.array([NO_ANSWER_DEG if e is None else e for e in errors])
    refused = sum(e is None for e in errors)
    wrong = sum(e is not None and e > WRONG_DEG for e in errors)
    return f"{counted.mean():.1f} | {refused} | {wrong}"


def row(name: str, got: dict, positions: np.ndarray) -> str:
    kept, errors, along = got["frames"], got["errors"], got["along"]
    lengths = [float(np.linalg.norm(positions[b] - positions[a]))
               for a, b in itertools.pairwise(kept)]  # fmt: skip
    shown = ", ".join("refused" if e is None else f"{e:.1f}" for e in errors)
    worst = max((NO_ANSWER_DEG if e is None else e for e in along), default=float("nan"))
    at, elsewhere, refused = got["placed"]
    return (
        f"| {name} | {len(kept)} ({', '.join(map(str, kept))}) | "
        f"{min(lengths):.2f}-{max(lengths):.2f} | {_counts(errors)} | {shown} | "
        f"{len(along)} | {_counts(along)} | {worst:.1f} | {at} / {elsewhere} / {refused} |"
    )


def section(data: Path) -> str:
    seq = load_tum(data / "tum-fr3-long-office")
    positions = np.array([f.position for f in seq.frames])
    photos = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames]
    cam = seq.camera

    def photo_truth(i: int, j: int) -> np.ndarray:
        return cam.body_from_camera @ true_direction(seq.frames[i], seq.frames[j])

    rows, seq_rows = [], []

    def add(name: str, got: dict, localisable: bool) -> None:
        rule = "" if localisable else f", {BEFORE}"
        rows.append(row(f"{name}{rule}", got, positions))
        if localisable:
            seq_rows.append(sequence_row(name, got))

    for localisable in (True, False):
        add(f"pinhole {cam.width} x {cam.height}, general motion",
            legs(photos, cam, False, photo_truth, localisable), localisable)  # fmt: skip
    half_rows = [half_row(f"pinhole {cam.width} x {cam.height}",
                          taught_half(photos, cam, positions))]  # fmt: skip
    for pano_cam in (Equirectangular(2048, 1024), Equirectangular(1024, 512)):
        pano = _tum_panoramas.load(data / "tum-fr3-long-office", pano_cam, seed=0,
                                   max_distance_m=10.0, max_elevation_deg=90.0)  # fmt: skip
        size = f"{pano_cam.width} x {pano_cam.height}"
        for localisable in (True, False):
            for planar in (True, False):
                motion = "upright (`--motion planar`)" if planar else "general motion"
                got = legs(list(pano.images), pano_cam, planar, pano.truth, localisable)
                add(f"panorama {size}, {motion}", got, localisable)
            got = legs(list(pano.as_jpeg().images), pano_cam, False, pano.truth, localisable)
            add(f"panorama {size}, general motion, from JPEG files", got, localisable)
        half_rows.append(half_row(f"panorama {size}",
                                  taught_half(list(pano.images), pano_cam, positions)))  # fmt: skip
    cfg = MapBuilderConfig()
    spacing = float(np.median(np.linalg.norm(np.diff(positions, axis=0), axis=1)))
    return "\n".join(
        [
            "## Keyframes on real pixels: the legs the map builder makes "
            "(`tools/bench_keyframes.py`)",
            "",
            f"The 17 real TUM fr3 long-office frames in order ({spacing:.2f} m apart, the "
            "median), built into a map by the shipped builder (`build_map`, as "
            "`map build --images` does; keyframe when fewer than "
            f"{cfg.keyframe_min_inliers} matches verify with the last keyframe or their RMS "
            f"separation-angle error exceeds {cfg.keyframe_max_rms_deg:g} deg, both set on "
            "rendered teach runs). Each leg asked for its direction as `homing-vector` asks it "
            "(the camera's features, estimator, gate and flags), from its start towards its "
            f"end; a refusal counts {NO_ANSWER_DEG:g} deg. The panoramas hold the photograph's "
            "62 x 48 deg of real pixels and black elsewhere, and the builder sees the whole "
            "image, the photograph's border included (no keypoint is dropped, unlike the "
            "benchmarks that set the frames in panoramas to measure directions). *From JPEG "
            "files*: each panorama written as a JPEG (OpenCV's default quality, 95) and read "
            "back, as `map build --images` reads a folder of them. *On the way*: every frame "
            "between a leg's two keyframes asked for the way to the leg's end, from its own "
            "image described as the follower describes its camera's: places a robot homing "
            "along the leg passes. *Frames placed*: every frame of the run localised in the map "
            "as `localise` does it (index, then verification by the map's own rule): at its "
            "keyframe (the last one at or before it, or the next) / at another node / not in "
            "the map. Since 2026-12-25 a frame the map's own localiser would not place at the "
            "last keyframe is a keyframe too (`MapBuilderConfig.keyframe_localisable`); the "
            f"rows *{BEFORE}* build without that rule.",
            "",
            "| frames as | keyframes (frames) | leg length (m) | legs' AAE (deg) | legs refused "
            f"| legs > {WRONG_DEG:g} deg off | each leg's error (deg) | frames on the way | "
            f"their AAE (deg) | refused | > {WRONG_DEG:g} deg off | worst (deg) | "
            "frames placed: at its keyframe / elsewhere / not in the map |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
            "A check of settings chosen on renders, not a choice: one sequence, 17 frames. "
            "Source: Sturm et al., IROS 2012 (CC BY 4.0).",
            "",
            "### The run localised in order (`localise --sequence`)",
            "",
            "The same 17 frames, in order, localised in each map built above with the rule "
            "as `localise --sequence` does: by the route HMM of holistic descriptors alone "
            "(`Localiser.localise_sequence(verify=False)`, the command before 2026-12-25), and "
            "with each view also localised as a single image is, a view that verifies placed "
            "where it verifies (the default since). Frames placed as in the table above.",
            "",
            "| frames as | by the sequence alone: at its keyframe / elsewhere / not in the map "
            "| verified too |",
            "|---|---|---|",
            *seq_rows,
            "",
            f"A map taught on the first {HALF} frames only (general motion, as `map build "
            f"--images`), the whole run of 17 localised with `--sequence`: the {HALF} taught "
            f"frames placed as above, and the {17 - HALF} past the map's end, each with its "
            "distance to the nearest keyframe (no threshold here was chosen on these frames).",
            "",
            "| frames as | keyframes | taught frames, by the sequence alone | verified too | "
            "frames past the end placed (m from a keyframe), by the sequence alone | verified "
            "too | not in the map, verified too (m) |",
            "|---|---|---|---|---|---|---|",
            *half_rows,
        ]
    )


def sequence_row(name: str, got: dict) -> str:
    """A row of the ``--sequence`` table: the tallies by the sequence alone and verified."""
    cells = [" / ".join(map(str, got["sequence"][v])) for v in (False, True)]
    return f"| {name} | {cells[0]} | {cells[1]} |"


def half_row(name: str, got: dict) -> str:
    """A row of the half map's table (:func:`taught_half`)."""

    def counted(distances: list[float]) -> str:
        span = list(dict.fromkeys(f"{f(distances):.2f}" for f in (min, max))) if distances else []
        return f"{len(distances)}" + (f" ({'-'.join(span)})" if span else "")

    def placed_past(verify: bool) -> str:
        return counted([d for d, node in got[verify][1] if node is not None])

    left = counted([d for d, node in got[True][1] if node is None])
    cells = [" / ".join(map(str, got[v][0])) for v in (False, True)]
    kept = ", ".join(map(str, got["kept"]))
    return (
        f"| {name} | {len(got['kept'])} ({kept}) | {cells[0]} | {cells[1]} | "
        f"{placed_past(False)} | {placed_past(True)} | {left} |"
    )


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--data", type=Path, default=DATA, help="the shared data directory")
    args = bench.parse(argv)
    if not (args.data / "tum-fr3-long-office").is_dir():
        bench.parser.error(f"no tum-fr3-long-office under {args.data}")
    cv2.setNumThreads(1)
    bench.publish(section(args.data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
