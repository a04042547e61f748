"""Place recognition on real photographs per feature kind: index, verification, not in the map.

TUM fr3/long_office_household (17 hand-held frames with motion capture, 640 x 480),
split by position along the path into two parts. In each part a map holds every
second frame of that part's stretch; the part's other frames are its positives (right
= the map frame nearest by motion capture, or either of the two nearest), and the far
other end of the path, at least 1.5 m from every map frame, gives its negatives: places the
map does not hold. Each feature kind builds the index (``Localiser``: vocabulary, then
RANSAC verification of the candidates) from its own descriptors. The "in the map"
threshold (the top candidate's inliers) is chosen on the tuning part, the smallest
that accepts none of its negatives, and reported on the test part, which no choice
looked at; beside it, the default ``LocaliserConfig.min_inliers``. Beside the
photographs, the same frames set into level panoramas (``tools/_tum_panoramas.py``), with
the panorama's own defaults, and into 150-degree fisheye images: real pixels through
the panorama and fisheye localisers.

    .venv/bin/python tools/bench_place_features.py            # writes BENCHMARKS.md
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

import _tum_panoramas  # noqa: E402

from tools.kit import SHARED_DATA, Benchmark  # noqa: E402
from topo_nav.io.tum import load_tum  # noqa: E402
from topo_nav.mapping.localise import Localiser, LocaliserConfig  # noqa: E402
from topo_nav.mapping.topomap import TopoMap  # noqa: E402
from topo_nav.mapping.verify import verify_budget, verify_threshold  # noqa: E402
from topo_nav.vision.camera import Equirectangular, Fisheye, fisheye150  # noqa: E402
from topo_nav.vision.features import FeatureConfig  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    VisionConfig,
    snapshot_from_image,
    vision_config_for,
    xfeat_per_tile,
)

DATA = SHARED_DATA
NEGATIVE_M = 1.5  # a negative lies at least this far from every map frame


def kinds(camera) -> dict[str, tuple[VisionConfig, LocaliserConfig]]:  # type: ignore[no-untyped-def]
    """Each row's vision and localiser settings."""
    default = vision_config_for(camera)
    count = default.features.max_features
    xfeat = VisionConfig(FeatureConfig(detector="xfeat", max_features=count), planar=False)
    config = LocaliserConfig()
    acontrario = LocaliserConfig(verify_rule="a-contrario")
    return {
        "ORB 1000": (VisionConfig(planar=False), config),
        f"RootSIFT {count} @0.75 (pinhole default)": (default, config),
        f"XFeat {count} (mutual NN; verified at ratio {config.verify_ratio:g})": (xfeat, config),
        f"XFeat {count}, verified without a ratio": (
            xfeat,
            LocaliserConfig(verify_ratio=1.0),
        ),
        f"RootSIFT {count} @0.75, a direction to home on": (
            default,
            LocaliserConfig(verify_direction=True),
        ),
        f"XFeat {count}, a direction to home on": (xfeat, LocaliserConfig(verify_direction=True)),
        f"RootSIFT {count} @0.75, inliers in >= 12 of 12 sectors": (
            default,
            LocaliserConfig(min_inlier_sectors=12),
        ),
        f"RootSIFT {count} @0.75, a-contrario (NFA < 1)": (default, acontrario),
        f"XFeat {count}, a-contrario (NFA < 1)": (xfeat, acontrario),
        f"XFeat {count}, a-contrario, all features verified": (
            xfeat,
            LocaliserConfig(verify_rule="a-contrario", verify_features=0),
        ),
        f"XFeat {count}, verified by LighterGlue": (
            xfeat,
            LocaliserConfig(verify_matcher="lighterglue"),
        ),
        f"XFeat {count}, verified by LighterGlue, 600 features": (
            xfeat,
            LocaliserConfig(verify_matcher="lighterglue", verify_features=600),
        ),
    }


#: The panoramas and fisheyes the photographs are set into (``tools/_tum_panoramas.py``).
VIEWS = (
    Equirectangular(2048, 1024),
    Equirectangular(1024, 512),
    fisheye150(640, 480),
    fisheye150(1280, 960),
)
FISHEYE_TURN_DEG = 30.0  # a fisheye's random turn: its field must still hold the photograph


def checks(prefix: str, vision: VisionConfig) -> dict[str, tuple[VisionConfig, LocaliserConfig]]:
    """The rows beside a tiled XFeat view's defaults (``prefix`` names them): verification
    as it was before (300 features within the vision's threshold) and the matches without
    a ratio test within 2 px and within that threshold (where false matches of places
    the map does not hold verify)."""
    n = verify_budget(LocaliserConfig(), vision)
    deg = vision.threshold_deg
    return {
        f"{prefix}, before: 300 within the vision's {deg:g} deg": (
            vision,
            LocaliserConfig(verify_features=300, verify_threshold_deg="vision"),
        ),
        f"{prefix}, without a ratio, {n} within 2 px": (vision, LocaliserConfig(verify_ratio=1.0)),
        f"{prefix}, without a ratio, {n} within {deg:g} deg": (
            vision,
            LocaliserConfig(verify_ratio=1.0, verify_threshold_deg="vision"),
        ),
    }


def panorama_kinds(camera) -> dict[str, tuple[VisionConfig, LocaliserConfig]]:  # type: ignore[no-untyped-def]
    """The panorama rows: the photographs set into level panoramas, the panorama's own
    defaults (XFeat on six tiles, verified 200 features a tile within 2 of their
    pixels), the same under the general motion model (a map built from a folder of
    images verifies with it unless told ``--motion planar``), :func:`checks` and every
    feature verified."""
    default = vision_config_for(camera)
    size = f"{camera.width} x {camera.height}"
    tight = verify_threshold(LocaliserConfig(), default, camera)
    return {
        f"panorama {size}, **defaults** (XFeat, 6 tiles; 200 a tile within 2 px, "
        f"{tight:.2f} deg)": (default, LocaliserConfig()),
        f"panorama {size}, defaults, general motion (`map build --images`'s default)": (
            dataclasses.replace(default, planar=False),
            LocaliserConfig(),
        ),
        **checks(f"panorama {size}", default),
        f"panorama {size}, all features verified within 2 px": (
            default,
            LocaliserConfig(verify_features=0),
        ),
    }


def fisheye_kinds(camera) -> dict[str, tuple[VisionConfig, LocaliserConfig]]:  # type: ignore[no-untyped-def]
    """The fisheye rows: the photographs set into 150-degree fisheye images, the
    fisheye's own defaults (RootSIFT on three tiles, verified as a pinhole is), and XFeat
    on the same tiles (a ``VisionConfig`` of the user's, not a default), verified as a
    panorama's tiles are (200 a tile within 2 of their pixels), and :func:`checks`."""
    default = vision_config_for(camera)
    tiles = default.tiles
    assert tiles is not None  # a fisheye's default is tiled
    count = xfeat_per_tile(camera) * tiles.count
    xfeat = dataclasses.replace(
        default, features=FeatureConfig(detector="xfeat", max_features=count)
    )
    size = f"{camera.width} x {camera.height}"
    tight = verify_threshold(LocaliserConfig(), xfeat, camera)
    n = verify_budget(LocaliserConfig(), xfeat)
    deg = default.threshold_deg
    return {
        f"fisheye150 {size}, **defaults** (RootSIFT {default.features.max_features}, "
        f"{tiles.count} tiles; {verify_budget(LocaliserConfig(), default)} within {deg:g} deg)": (
            default,
            LocaliserConfig(),
        ),
        f"fisheye150 {size}, XFeat {count} on {tiles.count} tiles ({n} within 2 px, "
        f"{tight:.2f} deg)": (xfeat, LocaliserConfig()),
        **checks(f"fisheye150 {size}, XFeat", xfeat),
    }


def parts(positions: np.ndarray) -> dict[str, tuple[list[int], list[int], list[int]]]:
    """``(map frames, positive queries, negative queries)`` of the tuning and test parts."""
    n = len(positions)
    half = n // 2
    out = {}
    for name, stretch in (("tuning", range(half)), ("test", range(n - half, n))):
        frames = list(stretch)
        mapped, positives = frames[1::2], frames[::2]
        dist = np.linalg.norm(positions[:, None] - positions[None, mapped], axis=2).min(axis=1)
        negatives = [i for i in range(n) if i not in frames and dist[i] >= NEGATIVE_M]
        out[name] = (mapped, positives, negatives)
    return out


def run_part(snaps, positions, mapped, queries, camera, vision, config):  # type: ignore[no-untyped-def]
    """Per query: (answered node or None, the top candidate's inliers, right, near, ms)."""
    m = TopoMap(camera=camera, vision=vision, localiser=config)
    for i in mapped:
        m.add_node(str(i), snaps[i])
    loc = Localiser(m)
    rows = []
    for q in queries:
        order = np.argsort(np.linalg.norm(positions[mapped] - positions[q], axis=1))
        truth = (mapped[int(order[0])], mapped[int(order[1])])
        t = time.perf_counter()
        ans = loc.localise(snaps[q])
        ms = 1e3 * (time.perf_counter() - t)
        top = ans.candidates[0] if ans.candidates else None
        node = int(top.node) if top is not None else None
        inliers = top.inliers if top is not None else 0
        rows.append((node, inliers, node == truth[0], node in truth, ms, ans.in_map))
    return rows


def summary(pos, neg, threshold: int | None) -> str:  # type: ignore[no-untyped-def]
    """The accepted counts: top inliers at least ``threshold``, or (None) the
    localiser's own "in the map" (its ``verify_rule``)."""
    if threshold is None:
        acc, fp = [r for r in pos if r[5]], sum(r[5] for r in neg)
        return f"{sum(r[2] for r in acc)} / {sum(r[3] for r in acc)} of {len(pos)} | " + (
            f"{sum(not r[3] for r in acc)} | {fp} of {len(neg)}"
        )
    acc = [r for r in pos if r[1] >= threshold]
    right = sum(r[2] for r in acc)
    near = sum(r[3] for r in acc)
    wrong = sum(not r[3] for r in acc)
    fp = sum(r[1] >= threshold for r in neg)
    return f"{right} / {near} of {len(pos)} | {wrong} | {fp} of {len(neg)}"


def section(data: Path) -> str:
    seq = load_tum(data / "tum-fr3-long-office")
    cam = seq.camera
    images = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames]
    positions = np.array([f.position for f in seq.frames])
    split = parts(positions)
    config = LocaliserConfig()  # the defaults the text quotes
    lines = [
        "## Place recognition on real photographs per feature kind (TUM, issue 19 item 4)",
        "",
        f"`{seq.root.name}`, {len(images)} frames of {cam.width} x {cam.height}. Parts by "
        "position along the path: "
        + "; ".join(
            f"{k}: map frames {v[0]}, positives {v[1]}, negatives {v[2]}" for k, v in split.items()
        )
        + f" (negatives at least {NEGATIVE_M:g} m from every map frame). Each kind's own index "
        "(`Localiser`, `LocaliserConfig()`: vocabulary, 5 candidates verified on their "
        f"{verify_budget(config, vision_config_for(cam))} strongest features). *Threshold* = "
        'the top candidate\'s inliers needed to say "in the map": chosen on the tuning part '
        "as the smallest that "
        "accepts none of its negatives, reported on the test part; "
        f"beside it the default `min_inliers` {config.min_inliers}. Right = the nearest map "
        "frame / either of the two nearest, among the accepted.",
        "",
        "| features | part | threshold | accepted right: nearest / two nearest | accepted "
        "wrong | negatives accepted | top inliers: positives (median) / negatives (max) "
        "| ms per query |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = [(name, cam, vision, config, None) for name, (vision, config) in kinds(cam).items()]
    for view in VIEWS:
        fisheye = isinstance(view, Fisheye)
        turn = FISHEYE_TURN_DEG if fisheye else 180.0
        pano = _tum_panoramas.load(data / "tum-fr3-long-office", view, seed=0, turn_deg=turn)
        rows += [(name, view, vision, config, pano) for name, (vision, config) in
                 (fisheye_kinds if fisheye else panorama_kinds)(view).items()]  # fmt: skip
        if not fisheye:  # as `map build --images` reads a folder of a camera's files
            general = dataclasses.replace(vision_config_for(view), planar=False)
            name = (
                f"panorama {view.width} x {view.height}, defaults, general motion, from JPEG files"
            )
            rows.append((name, view, general, LocaliserConfig(), pano.as_jpeg()))
    for name, cam, vision, config, pano in rows:
        if pano is None:
            snaps = [snapshot_from_image(im, cam, vision, None) for im in images]
        else:
            snaps = [pano.inside(k, snapshot_from_image(im, cam, vision, None))
                     for k, im in enumerate(pano.images)]  # fmt: skip
        got = {
            k: (
                run_part(snaps, positions, mp, ps, cam, vision, config),
                run_part(snaps, positions, mp, ns, cam, vision, config),
            )
            for k, (mp, ps, ns) in split.items()
        }
        chosen = max([r[1] for r in got["tuning"][1]], default=0) + 1
        parts_shown: tuple[tuple[str, int | None], ...] = (
            ("tuning", chosen),
            ("**test**", chosen),
            ("test", LocaliserConfig().min_inliers),
        )
        own = "NFA < 1" if config.verify_rule == "a-contrario" else ""
        if config.min_inlier_sectors:
            own = f"{config.min_inliers} inliers in {config.min_inlier_sectors} sectors"
        if own:  # its own rule decides: nothing chosen
            parts_shown = (("tuning", None), ("**test**", None))
        for part, threshold in parts_shown:
            pos, neg = got[part.strip("*")]
            pos_in = np.median([r[1] for r in pos])
            neg_in = max([r[1] for r in neg], default=0)
            ms = np.median([r[4] for r in pos + neg])
            shown = own if threshold is None else threshold
            lines.append(
                f"| {name} | {part} | {shown} | {summary(pos, neg, threshold)} | "
                f"{pos_in:.0f} / {neg_in} | {ms:.0f} |"
            )
    lines += [
        "",
        '*a-contrario* rows: `LocaliserConfig(verify_rule="a-contrario")`, a candidate '
        "verified when its inliers are more than chance among the matches tried "
        "(`core.acontrario.log10_nfa` < 0: 8-point samples here, p0 = sin 1 deg); no "
        "threshold is chosen, the localiser's own answer is counted on both parts; so in "
        "the *inliers in >= 12 of 12 sectors* rows, `LocaliserConfig.min_inlier_sectors` "
        "at its strictest beside `min_inliers` 20: it judges only a view whose features "
        "reach every 30-degree sector of azimuth (a panorama), so on these 62-degree "
        "frames it must change nothing. *A direction to home on* rows: "
        "`LocaliserConfig(verify_direction=True)`, a candidate verified only when the "
        "camera's direction estimator (five-point here) also gives a direction its gate "
        "(`gate_for`) passes. *Verified by LighterGlue* rows: "
        '`LocaliserConfig(verify_matcher="lighterglue")`, the candidates matched by XFeat\'s '
        "learned matcher (`vision.lighterglue`) instead of mutual nearest neighbours and "
        "the ratio test, on the same strongest features (300, or 600 where the row says).",
        "",
        "*Panorama* rows: the same frames set into level 2048 x 1024 and 1024 x 512 "
        "panoramas (`tools/_tum_panoramas.py`: each photograph at its own heading plus a "
        "seeded random turn, black elsewhere, keypoints near its border dropped), the "
        "panorama's `vision_config_for` and `LocaliserConfig()`: since 2026-12-24 XFeat's "
        "tiles verify 200 features a tile (`verify.VERIFY_PER_TILE`), shared among six "
        "tiles of which one or two see the photograph, and count an inlier within 2 pixels "
        "at the tiles' centre (`verify.VERIFY_PIXELS`, never above the vision's 1 deg); "
        "*before*: 300 features within 1 deg, as maps written before verify; *general "
        "motion*: verification's RANSAC fits the general relative pose instead of the upright "
        "one, as a map built from a folder of images or a bag does unless told "
        "`--motion planar`; *from JPEG files*: each panorama written as a JPEG (OpenCV's "
        "default quality, 95) and read back, as a folder of a camera's files holds them. "
        "The rows "
        "*without a ratio* match every mutual nearest neighbour, as the features' own "
        "matching does: there the places the map does not hold keep false matches that "
        "verify, and the two thresholds show how many of them, and of the true ones, each "
        "keeps.",
        "",
        "*Fisheye150* rows: the same frames set into 150-degree fisheye images "
        f"(`fisheye150`, each turned by a seeded random heading within {FISHEYE_TURN_DEG:g} deg "
        "so that its field holds the photograph). The fisheye's default features are "
        "RootSIFT on three tiles, verified as a pinhole's are (300 within the vision's "
        "threshold); the *XFeat* rows put XFeat on the same three tiles (a `VisionConfig` of "
        "the user's, not a default: there is no real fisheye set to choose one by), verified "
        "as a panorama's tiles are, 200 features a tile within 2 of their central pixels, "
        "and as before.",
        "",
        "The set is small (17 real frames are all the shared data holds for local "
        "features; Nordland's 64 x 32 frames are too small for them), so one query moves "
        "a row by a whole count. Source: Sturm et al., IROS 2012 (CC BY 4.0).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data directory")
    args = bench.parse(argv)
    if not (args.data / "tum-fr3-long-office").is_dir():
        ap.error(f"no tum-fr3-long-office under {args.data}")
    cv2.setNumThreads(1)
    bench.publish(section(args.data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
