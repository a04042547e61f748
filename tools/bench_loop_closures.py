"""The loop-closure check on real photographs: what the spread test keeps of true pairs.

A loop closure must verify with ``loop_min_inliers`` RANSAC inliers whose columns
cover ``loop_min_spread`` of ``loop_spread_bands`` column bands in both views
(:meth:`topo_nav.mapping.builder.MapBuilder.try_loop_closure`). The office floor
(``tools/bench_building.py``) chose 8 of 12 bands on rendered panoramas, where
look-alike corridors closed at 6. This tool asks the other half of the question on
real images: every pair of the 17 TUM fr3/long_office_household frames (a handheld
pinhole camera round one desk, motion-capture poses) is matched as the builder
matches a loop-closure candidate, and each pair that reaches the inlier count is a
true one (the frames see the same desk, 0.1-1.4 m apart). The table says how many
of them each spread threshold keeps. The builder's sequence rule (pairs fewer than
``loop_min_separation`` keyframes apart must also beat their sequential edges) is
left out: here every pair is one of places seen again.

A second section (``loop_closures-odometry``) measures the odometry check
(``MapBuilderConfig.loop_turn_deg``) on real pixels: the frames set into level 2048 x
1024 panoramas (``tools/_tum_panoramas.py``), every level pair 1-3 m apart matched as
the builder matches a ground robot's candidate, the motion capture as the odometry.
Every pair that reaches the inlier count is a true one, so what the check refuses is
its cost.

Usage: ``python tools/bench_loop_closures.py [--no-write]``.
"""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from _tum_panoramas import load as load_panoramas  # noqa: E402

from tools.kit import SHARED_DATA, Benchmark  # noqa: E402
from topo_nav.files.images import read_image  # noqa: E402
from topo_nav.io.tum import load_tum  # noqa: E402
from topo_nav.mapping.builder import MapBuilder, MapBuilderConfig  # noqa: E402
from topo_nav.mapping.closure_checks import (  # noqa: E402
    against_odometry,
    cannot_home,
    column_spread,
    odometry_way,
)
from topo_nav.vision.camera import Equirectangular  # noqa: E402
from topo_nav.vision.camera_direction import CameraDirection  # noqa: E402
from topo_nav.vision.direction import NoDirection  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    ViewMatch,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)

DATA = SHARED_DATA / "tum-fr3-long-office"
THRESHOLDS = (0, 4, 6, 8, 10)
Row = tuple[int, int, int, int, float, float]


def pair_rows(data: Path, config: MapBuilderConfig) -> list[Row]:
    """``(i, j, inliers, spread, metres apart, degrees between optical axes)`` of every
    frame pair, matched with the builder's loop-closure matching (general motion)."""
    seq = load_tum(data)
    cam = seq.camera
    vision = vision_config_for(cam, planar=False)
    snaps = [snapshot_from_image(read_image(f.image_path), cam, vision, None) for f in seq.frames]
    rows = []
    for i, j in itertools.combinations(range(len(snaps)), 2):
        vm = match_snapshots(snaps[i], snaps[j], np.random.default_rng(config.seed), vision)
        spread = min(
            column_spread(px[:, 0], cam.width, config.loop_spread_bands, config.loop_band_inliers)
            for px in (vm.current_px, vm.home_px)
        )
        a, b = seq.frames[i], seq.frames[j]
        axes = np.clip(a.world_from_camera[:, 2] @ b.world_from_camera[:, 2], -1.0, 1.0)
        metres = float(np.linalg.norm(a.position - b.position))
        rows.append((i, j, vm.inliers, spread, metres, float(np.degrees(np.arccos(axes)))))
    return rows


def section(rows: list[Row], config: MapBuilderConfig) -> str:
    """The ``loop_closures`` section of BENCHMARKS.md."""
    r = np.array(rows, dtype=float)
    verified = r[r[:, 2] >= config.loop_min_inliers]
    n = len(verified)
    out = [
        "## The loop-closure check on real photographs (`tools/bench_loop_closures.py`)",
        "",
        f"All {len(r)} pairs of the 17 TUM fr3/long_office_household frames (640 x 480 "
        "pinhole, handheld round one desk), matched as the map builder matches a "
        f"loop-closure candidate (general motion, the camera's default features). {n} pairs "
        f"reach {config.loop_min_inliers} inliers; all of them are true (the same desk, "
        f"{verified[:, 4].min():.2f}-{verified[:, 4].max():.2f} m apart). The spread test "
        f"counts the {config.loop_spread_bands} column bands holding at least "
        f"{config.loop_band_inliers} inliers in both views; on a 640-pixel pinhole image a "
        "band is 53 pixels (about 5 degrees). The sequence rule of the builder is left out.",
        "",
        "| spread test (bands of 12) | true pairs kept | kept of those over 0.6 m apart "
        "| farthest kept (m) | widest view change kept (deg) |",
        "|---|---|---|---|---|",
    ]
    far = verified[:, 4] > 0.6
    for k in THRESHOLDS:
        kept = verified[verified[:, 3] >= k]
        mark = " (default)" if k == config.loop_min_spread else ""
        out.append(
            f"| {k}{mark} | {len(kept)} of {n} ({100 * len(kept) / n:.0f}%) "
            f"| {int((kept[:, 4] > 0.6).sum())} of {int(far.sum())} "
            f"| {kept[:, 4].max():.2f} | {kept[:, 5].max():.0f} |"
        )
    out += [
        "",
        "What the spread test drops on real images are the wider baselines: true pairs "
        "whose overlap covers part of the image. A dropped true closure costs a shortcut "
        "and some redundancy in the graph; a false one, which the office floor showed at 6 "
        "bands, sends the planner through a wall.",
    ]
    return "\n".join(out)


def odometry_rows(data: Path, config: MapBuilderConfig, size: int = 2048) -> list[tuple]:
    """``(metres apart, inliers, refused by the check, the worse of the two directions'
    errors in degrees (nan where the gate refuses one), flagged at an end (``flags_for``:
    the sign or the pose in doubt), refused by the check without odometry
    (``cannot_home``, as a merge checks))`` of every level pair 1-3 m apart
    of the TUM frames set into ``size`` x ``size / 2`` panoramas, each end matched as the
    builder matches a candidate (the builder checks a closure from both ends)."""
    cam = Equirectangular(size, size // 2)
    views = load_panoramas(data, cam, max_distance_m=3.0)
    teach = MapBuilder(cam, config)._teach_vision
    snaps = [
        views.inside(k, snapshot_from_image(im, cam, teach, None))
        for k, im in enumerate(views.images)
    ]
    odometry = []
    for f, w in zip(views.frames, views.world_from_view, strict=True):
        x, y, z = (float(v) for v in f.position)
        odometry.append((x, y, z, float(np.arctan2(w[1, 0], w[0, 0]))))

    def end(i: int, j: int) -> tuple[ViewMatch, bool, float, bool]:
        a, b = odometry[i], odometry[j]
        vm = match_snapshots(snaps[i], snaps[j], np.random.default_rng(config.seed), teach)
        flagged = False
        try:
            home = CameraDirection.for_camera(cam).estimate(vm, np.random.default_rng(config.seed))
            got = math.atan2(home.vector[1], home.vector[0])
            error = abs(math.degrees(math.remainder(got - odometry_way(a, b), math.tau)))
            flagged = bool(home.confidence.flags)
        except NoDirection:
            error = float("nan")
        return vm, against_odometry(vm, a, b, cam, config), error, flagged

    rows = []
    for i, j in views.pairs:
        a, b = odometry[i], odometry[j]
        metres = float(np.hypot(b[0] - a[0], b[1] - a[1]))
        if i > j or metres < 1.0:
            continue
        (vm, refused, e1, f1), (back, refused_back, e2, f2) = end(i, j), end(j, i)
        worse = float("nan") if np.isnan(e1) or np.isnan(e2) else max(e1, e2)
        blind = cannot_home(vm, lambda back=back: back, cam, config)
        rows.append((metres, vm.inliers, refused or refused_back, worse, f1 or f2, blind))
    return rows


def odometry_section(rows: list[tuple], config: MapBuilderConfig) -> str:
    """The ``loop_closures-odometry`` section."""
    true = [r for r in rows if r[1] >= config.loop_min_inliers]
    out = [
        "## The loop closures' odometry check on real pixels (`tools/bench_loop_closures.py`)",
        "",
        f"The 17 TUM frames set into level 2048 x 1024 panoramas (`tools/_tum_panoramas.py`; "
        f"62 x 48 deg of real pixels in each), every level pair 1-3 m apart ({len(rows)}), "
        "each end matched as the map builder matches a ground robot's loop-closure "
        "candidate, the motion capture as the odometry. "
        f"{len(true)} reach {config.loop_min_inliers} "
        "inliers, all true; the spread test, which no 62-degree field passes, is left out. "
        f"The check (`MapBuilderConfig.loop_turn_deg` {config.loop_turn_deg:g}) refuses a "
        "closure whose home direction, from either end, the camera's gate refuses, its "
        "flags doubt (`flags_for`: the way home may be reversed, the pose may be wrong) or "
        "points more than that from the odometry's way. The errors are the worse end's. "
        "*Without odometry*: the check a merge, `--extend` or `close_loops` makes, which "
        "knows no odometry (`closure_checks.cannot_home`): the gate refuses the direction "
        "from an end, or a flag doubts it, and neither end sees two views of one place.",
        "",
        "| metres apart | true pairs | refused by the check | of those, flagged at an end "
        "| of those, the direction's error (deg, median) "
        "| kept: the direction's error (deg, median) "
        "| refused without odometry | of those, the direction's error (deg, median) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for lo, hi in ((1.0, 2.0), (2.0, 3.0), (1.0, 3.0)):
        band = [r for r in true if lo <= r[0] < hi]
        gone = [r for r in band if r[2]]
        kept = [r for r in band if not r[2]]
        blind = [r for r in band if r[5]]
        share = 100 * len(gone) / max(len(band), 1)
        out.append(
            f"| {lo:g}-{hi:g} | {len(band)} | {len(gone)} ({share:.0f}%) "
            f"| {sum(r[4] for r in gone)} | {_median_error(gone)} | {_median_error(kept)} "
            f"| {len(blind)} | {_median_error(blind)} |"
        )
    alone = [r for r in true if r[2] and r[4] and r[3] <= config.loop_turn_deg]
    out += [
        "",
        "What the check refuses on real pixels are closures a robot could not home along "
        "with the camera's estimator: its direction there is wrong by more than the bound. "
        f"Refused for a flag alone (both ends' directions within the bound): {len(alone)}.",
    ]
    return "\n".join(out)


def _median_error(rows: list[tuple]) -> str:
    """The median direction error of ``rows``, refusals left out ("-" for none)."""
    errors = [r[3] for r in rows if np.isfinite(r[3])]
    return f"{np.median(errors):.1f}" if errors else "-"


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DATA, help="TUM sequence directory")
    args = bench.parse(argv)
    config = MapBuilderConfig()
    bench.publish(section(pair_rows(args.data, config), config))
    bench.publish(odometry_section(odometry_rows(args.data, config), config), part="odometry")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
