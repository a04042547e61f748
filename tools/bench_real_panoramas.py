"""The panorama and fisheye path on real pixels: TUM photographs set into level views.

No real 360-degree set with poses can be shared; the held-back one is measured
elsewhere. Here the 17 real TUM frames are resampled into level equirectangular
panoramas (and 150-degree fisheye images) at a real camera's resolution, black where the
photograph saw nothing (``tools/_tum_panoramas.py``), and every level pair under 1 m
apart goes through the shipped path of ``topo-nav homing-vector CUR HOME --camera
equirect`` (or ``fisheye``): the camera's features (``vision_config_for``), the match
verified under the general model, the camera's estimator (``best_method_for``), gate
(``gate_for``) and flags (``flags_for``). Error = the angle between the answer and the
true direction (motion capture); a refusal counts 90 degrees, as the held-back
panoramas count it. Other feature rows are the held-back table's (issue 19).

What this is not: the photograph covers 62 x 48 degrees of the sphere, so each view is
a panorama with one textured stretch, as a room whose walls are bare but for one desk.
It is real pixels, real noise and real look-alikes through the panorama code, on a
narrow field; never a full real panorama.

With ``--large`` it measures what a panorama's resolution buys and costs instead
(section ``real_panoramas-large``): 4096 x 2048 views at their own resolution (the
default) and with the tiles of a 2048 x 1024 view (``--tile-scale 0.5``), beside 2048 x
1024, each with the CPU time of a view on one core. With ``--light`` it relights each
view on its own draw (exposure, white balance, a dim room's noise, a soft lens) and
measures the default under it (section ``real_panoramas-light``).

    .venv/bin/python tools/bench_real_panoramas.py          # writes BENCHMARKS.md
    .venv/bin/python tools/bench_real_panoramas.py --large  # the section real_panoramas-large
    .venv/bin/python tools/bench_real_panoramas.py --light  # the section real_panoramas-light
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from _tum_panoramas import BORDER_PX, LIGHTS, TumPanoramas, load  # noqa: E402
from bench_real_pairs import DEFAULT_DATA, angle_deg  # noqa: E402

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.progress import progress  # noqa: E402
from topo_nav.vision.camera import Camera, Equirectangular, fisheye150  # noqa: E402
from topo_nav.vision.camera_direction import CameraDirection  # noqa: E402
from topo_nav.vision.confidence import WRONG_ANSWER_CHECKS, ConfidenceGate  # noqa: E402
from topo_nav.vision.direction import (  # noqa: E402
    NoDirection,
    gate_for,
)
from topo_nav.vision.features import FeatureConfig  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)
from topo_nav.vision.tiles import TileConfig, tile_size  # noqa: E402

cv2.setNumThreads(1)
NO_ANSWER = 90.0
WRONG = 45.0

#: The gate before 2026-12-23 for every camera: a second solver (the linear eight-point
#: fit on the same inliers) further than 60 deg away refused the answer.
GATE_BEFORE = ConfidenceGate(min_inliers=15, max_spread_deg=5.0, **WRONG_ANSWER_CHECKS)


#: The held-back panoramas' feature rows (issue 19), by name: the vision settings of a camera.
PANORAMA_ROWS = {
    "**default**": vision_config_for,
    "old default (RootSIFT 2000, 4 x 100 deg, tile scale 0.5)": lambda cam: VisionConfig(
        FeatureConfig(detector="rootsift", max_features=2000), tiles=TileConfig(4, 100.0, scale=0.5)
    ),
    "RootSIFT 8000, 4 x 100 deg, full size, ratio 0.9": lambda cam: VisionConfig(
        FeatureConfig(detector="rootsift", max_features=8000, ratio=0.9),
        tiles=TileConfig(4, 100.0),
    ),
    "ORB 16000, FAST threshold 10, 4 x 120 deg, full size": lambda cam: VisionConfig(
        FeatureConfig(detector="orb", max_features=16000, fast_threshold=10),
        tiles=TileConfig(4, 120.0),
    ),
    "XFeat 6144, 6 x 90 deg at half size (`--tile-scale 0.5 --features 6144`)": lambda cam: (
        VisionConfig(
            FeatureConfig(detector="xfeat", max_features=6144), tiles=TileConfig(6, 90.0, scale=0.5)
        )
    ),
}


@dataclass(frozen=True)
class Answer:
    """One pair's answer: its error (None: refused), the refusal's reason, the error of the
    same estimate ungated, whether it was flagged, and the match's size."""

    err: float | None
    reason: str
    ungated: float | None
    flagged: bool
    matches: int


def views_of(pano: TumPanoramas, vision: VisionConfig) -> list[Snapshot]:
    """Each view of ``pano`` described with ``vision``, its features inside the photograph."""
    cam = pano.camera
    return [
        pano.inside(k, snapshot_from_image(im, cam, vision, thumbnail_width=None))
        for k, im in enumerate(progress(pano.images, label="views"))
    ]


def answers(
    pano: TumPanoramas, views: list[Snapshot], vision: VisionConfig, gate: ConfidenceGate
) -> list[Answer]:
    """Every pair of ``pano`` (``views``: :func:`views_of`) through the shipped path with
    ``vision`` and ``gate``; a refused pair is estimated again ungated, for its error."""
    cam = pano.camera
    vision = dataclasses.replace(vision, planar=False)  # as homing-vector verifies
    policy = dataclasses.replace(
        CameraDirection.for_camera(cam, vision), gate=gate
    )  # homing-vector's
    free = dataclasses.replace(policy, gate=None)
    out = []
    for i, j in pano.pairs:
        match = match_snapshots(views[i], views[j], np.random.default_rng([i, j]), vision)
        seed = [i, j, 1]
        try:
            est = policy.estimate(match, np.random.default_rng(seed))
        except NoDirection as exc:
            try:
                ungated = angle_deg(
                    free.estimate(match, np.random.default_rng(seed)).vector, pano.truth(i, j)
                )
            except NoDirection:
                ungated = None
            reason = str(exc).partition(": ")[2]
            out.append(Answer(None, reason, ungated, False, match.matches))
            continue
        if est.at_home:  # views apart called one place: no direction
            out.append(Answer(None, "at home", None, False, match.matches))
            continue
        err = angle_deg(est.vector, pano.truth(i, j))  # the gate does not change the answer
        out.append(Answer(err, "", err, bool(est.confidence.flags), match.matches))
    return out


def measured(
    name: str, pano: TumPanoramas, vision: VisionConfig, gate
) -> tuple[list[str], list[Snapshot], list[Answer], int]:
    """The summary row of ``pano``'s views under ``vision`` and ``gate``; the views, their
    answers and the median features a view."""
    views = views_of(pano, vision)
    outs = answers(pano, views, vision, gate)
    feats = int(np.median([len(v) for v in views]))
    return summary(name, outs, feats), views, outs, feats


def summary(name: str, outs: list[Answer], features: int) -> list[str]:
    errs = np.array([NO_ANSWER if a.err is None else a.err for a in outs])
    got = np.array([a.err for a in outs if a.err is not None])
    wrong = [a for a in outs if a.err is not None and a.err > WRONG]
    return [
        name,
        str(len(outs)),
        f"{100 * len(got) / len(outs):.0f}%",
        f"{errs.mean():.1f}",
        f"{np.median(got):.2f}" if len(got) else "-",
        f"{100 * np.mean(errs < 10):.0f}%",
        f"{len(wrong)} ({sum(not a.flagged for a in wrong)})",
        str(sum(a.flagged for a in outs)),
        f"{np.median([a.matches for a in outs]):.0f}",
        str(features),
    ]


def refusals(outs: list[Answer]) -> list[list[str]]:
    """Per reason a gate gave: how many pairs it refused, and how far off their answers
    were ungated (> 45 deg: a wrong answer caught)."""
    why = Counter(_kind(a.reason) for a in outs if a.err is None)
    rows = []
    for kind, n in why.most_common():
        ung = [a.ungated for a in outs if a.err is None and _kind(a.reason) == kind]
        caught = sum(u is not None and u > WRONG for u in ung)
        known = sorted(u for u in ung if u is not None)
        spread = f"{known[0]:.1f}-{known[-1]:.1f}" if known else "-"
        rows.append([kind, str(n), str(caught), spread])
    return rows


def _kind(reason: str) -> str:
    for key, name in (
        ("second solver", "a second solver's disagreement"),
        ("swapped", "forward-backward"),
        ("inliers, fewer", "too few inliers"),
        ("standard deviation", "direction spread"),
        ("in front", "front share"),
    ):
        if key in reason:
            return name
    return reason or "no answer"


HEADER = [
    "features",
    "pairs",
    "answered",
    "AAE (no answer = 90)",
    "median answered",
    "under 10 deg",
    "> 45 deg (unflagged)",
    "flagged",
    "matches",
    "features a view",
]


def camera_rows(
    data: Path, seed: int, camera: Camera, rows: dict, label: str
) -> tuple[list[list[str]], list[list[str]], int]:
    """The table rows of ``camera``: each feature row under the shipped gate, the default
    also under :data:`GATE_BEFORE`; the default's refusals by reason under both."""
    turn = 180.0 if isinstance(camera, Equirectangular) else 30.0
    pano = load(data, camera, seed, turn_deg=turn)
    size = f"{camera.width} x {camera.height}"
    table_rows, why = [], []
    for k, (name, vision_of) in enumerate(rows.items()):
        vision = vision_of(camera)
        row, views, outs, feats = measured(
            f"{label} {size}: {name}", pano, vision, gate_for(camera)
        )
        table_rows.append(row)
        if k == 0:
            why += [[f"{size}, shipped gate", *r] for r in refusals(outs)]
            before = answers(pano, views, vision, GATE_BEFORE)
            gated = "the gate before (a second solver within 60 deg)"
            table_rows.append(summary(f"{label} {size}: {name}, {gated}", before, feats))
            why += [[f"{size}, the gate before", *r] for r in refusals(before)]
            saved = pano.as_jpeg()  # as a folder of the camera's files holds them
            jpeg = f"{label} {size}: {name}, from JPEG files"
            table_rows.append(measured(jpeg, saved, vision, gate_for(camera))[0])
    return table_rows, why, len(pano.pairs)


def section(args) -> str:
    rows, why = [], []
    pairs = 0
    for cam in (Equirectangular(2048, 1024), Equirectangular(1024, 512)):
        r, w, pairs = camera_rows(args.data, args.seed, cam, PANORAMA_ROWS, "equirect")
        rows += r
        why += [["equirect " + x[0], *x[1:]] for x in w]
    if not args.no_fisheye:
        for cam in (fisheye150(640, 480), fisheye150(1280, 960)):
            r, w, _ = camera_rows(
                args.data, args.seed, cam, dict(list(PANORAMA_ROWS.items())[:1]), "fisheye150"
            )
            rows += r
            why += [["fisheye150 " + x[0], *x[1:]] for x in w]
    return "\n".join(
        [
            "## The panorama path on real pixels: TUM photographs set into level views (issue 19)",
            "",
            f"The real TUM frames (`{args.data.name}`) resampled into level panoramas and "
            "fisheye images, each turned by a seeded random heading (a fisheye within 30 deg, "
            f"seed {args.seed}), black where the photograph saw nothing; keypoints within "
            f"{BORDER_PX} px of the photograph's border dropped. {pairs} ordered pairs under 1 m "
            "apart whose move is within 5 deg of the horizontal. The shipped path of "
            "`homing-vector --camera equirect` (`fisheye`): features, the match verified under "
            "the general model, `best_method_for`, `gate_for`, `flags_for`. A refusal counts "
            "90 deg. The photograph fills 62 x 48 deg of the sphere: a narrow field of real "
            "pixels, not a full real panorama. The default is the camera's "
            "`vision_config_for`: XFeat on six 90-deg tiles at full size for a panorama of "
            "1024 px or more, RootSIFT on three tiles across a fisheye's field. *From JPEG "
            "files*: each view written as a JPEG (OpenCV's default quality, 95) and read "
            "back, as a camera's files hold them.",
            "",
            table(HEADER, rows),
            "",
            "Why the default's refusals were refused, and how far off the same estimate was "
            "ungated (a refusal of an answer > 45 deg off catches a wrong answer):",
            "",
            table(
                [
                    "camera, gate",
                    "refused by",
                    "pairs",
                    "of them > 45 deg off ungated",
                    "ungated error (deg)",
                ],
                why,
            ),
        ]
    )


#: The rows of :func:`large_section`: (camera, label, tile scale).
LARGE_ROWS = (
    (Equirectangular(2048, 1024), "default", 1.0),
    (Equirectangular(4096, 2048), "default, the image's own resolution", 1.0),
    (Equirectangular(4096, 2048), "`--tile-scale 0.5`, as at 2048 x 1024", 0.5),
)


def large_section(args) -> str:
    """What a panorama's resolution buys and costs: :data:`LARGE_ROWS` on the level pairs
    under 1 m, each view's CPU time on one core beside its accuracy."""
    rows, pairs, n = [], 0, 0
    for cam, label, scale in LARGE_ROWS:
        pano = load(args.data, cam, args.seed)
        pairs = len(pano.pairs)
        vision = vision_config_for(cam)
        if scale != 1.0:
            vision = dataclasses.replace(
                vision, tiles=dataclasses.replace(vision.tiles, scale=scale)
            )
        t = time.process_time()
        views = views_of(pano, vision)
        n = len(views)
        ms = 1e3 * (time.process_time() - t) / n
        outs = answers(pano, views, vision, gate_for(cam))
        feats = int(np.median([len(v) for v in views]))
        tile = tile_size(cam, vision.tiles)
        name = f"{cam.width} x {cam.height}: {label} (tiles of {tile} px)"
        rows.append([*summary(name, outs, feats), f"{ms:.0f}"])
    return "\n".join(
        [
            "## What a panorama's resolution buys: 4096 x 2048 against 2048 x 1024 (real pixels)",
            "",
            f"The real TUM frames (`{args.data.name}`) set into level panoramas as in the "
            f"section `real_panoramas` (seed {args.seed}), {pairs} ordered level pairs under "
            "1 m, the shipped path of `homing-vector --camera equirect`. At 4096 x 2048 the "
            "panorama holds 652 px a radian, more than the photograph's own 535: the larger "
            "views are the same real pixels resampled finer, so what the larger tiles buy "
            "here is the keypoints' precision, not more scene. The last column is the CPU "
            f"time of one view (its features from the image, one core), averaged over the {n} "
            "views.",
            "",
            table([*HEADER, "ms a view"], rows),
        ]
    )


def light_section(args) -> str:
    """The default under other light: each view relit on its own (``_tum_panoramas.relight``),
    so that a pair's two shots differ as two shots of a real camera do."""
    rows, pairs, dims = [], 0, [0, 0, 0]
    for cam in (Equirectangular(2048, 1024), Equirectangular(1024, 512)):
        pano = load(args.data, cam, args.seed)
        pairs = len(pano.pairs)
        dims = [sum(i % 2 + j % 2 == n for i, j in pano.pairs) for n in range(3)]
        vision = vision_config_for(cam)
        for kind in ("as photographed", *LIGHTS):
            shots = (
                pano
                if kind == "as photographed"
                else pano.relit(kind, np.random.default_rng([args.seed, 1]))
            )
            rows.append(
                measured(f"{cam.width} x {cam.height}: {kind}", shots, vision, gate_for(cam))[0]
            )
    return "\n".join(
        [
            "## The panorama path on real pixels under other light (issue 19)",
            "",
            f"The views of the section `real_panoramas` (the real TUM frames in level "
            f"panoramas, seed {args.seed}, {pairs} ordered level pairs under 1 m), each relit "
            "on its own draw, so that a pair's two shots differ as a real camera's do from "
            "shot to shot and room to room; the default through the shipped path of "
            "`homing-vector --camera equirect`. *Exposure*: a gain of 0.5-1.5 and a gamma of "
            "0.7-1.4; *white-balance*: each colour's gain 0.8-1.2; *dim*: the odd views at "
            "half the light and gamma 1.5, with sensor noise of 6 grey levels (of the pairs, "
            f"{dims[0]} / {dims[1]} / {dims[2]} hold none, one or two dim shots); *soft*: a "
            "Gaussian blur of 1.2 px. A check of what the held-back shots may hold, never "
            "used to choose a default.",
            "",
            table(HEADER, rows),
        ]
    )


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--seed", type=int, default=0, help="the views' random headings")
    ap.add_argument("--no-fisheye", action="store_true", help="panoramas only")
    own = ap.add_mutually_exclusive_group()
    own.add_argument("--large", action="store_true", help="resolution against cost (own section)")
    own.add_argument("--light", action="store_true", help="each view relit (own section)")
    args = bench.parse(argv)
    if args.light:
        bench.publish(light_section(args), part="light")
        return 0
    if args.large:
        bench.publish(large_section(args), part="large")
        return 0
    bench.publish(section(args), part="" if args.seed == 0 else f"seed{args.seed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
