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

Usage: ``python tools/bench_loop_closures.py [--no-write]``.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.files.images import read_image  # noqa: E402
from topo_nav.io.tum import load_tum  # noqa: E402
from topo_nav.mapping.builder import MapBuilderConfig, column_spread  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)

DATA = ROOT.parent / "shared" / "data" / "tum-fr3-long-office"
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


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DATA, help="TUM sequence directory")
    args = bench.parse(argv)
    config = MapBuilderConfig()
    body = section(pair_rows(args.data, config), config)
    bench.publish(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
