"""The level check of verification: when is a camera not level with the map's, and what
does asking cost?

A ground robot's matches are verified under the planar-motion model (yaw about the
vertical, a horizontal move). Where that model keeps under half the matches,
:func:`topo_nav.vision.matching.match_snapshots` also tries the general model and
calls the match ``unlevel`` when that keeps at least twice as many
(``VisionConfig.level_check``). Two questions, on real photographs first:

- TUM fr3/long_office_household (17 frames, a hand-held pinhole, motion-capture poses):
  every pair that verifies, matched as a ground robot would match it. The tilt between
  the two cameras (the angle between their up axes) and the height between them are
  known, so the table says which pairs the check flags against how far from level
  they are.
- The rendered ``apartment`` (``maps/apartment``): a view near a node, level with the
  map's camera and under the ``camera-height`` condition (the camera 8-15 cm higher or
  lower and pitched 1.5-3 degrees): inliers with and without the check, and the time
  of a match with and without it, paired in the same run.

Usage: ``python tools/bench_level_check.py [--views 30] [--no-write]``.
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import SHARED_DATA, Benchmark  # noqa: E402
from topo_nav.files.images import read_image  # noqa: E402
from topo_nav.io.tum import load_tum  # noqa: E402
from topo_nav.mapping.store import load_map  # noqa: E402
from topo_nav.sim.conditions import ConditionedView, Conditions  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    UNLEVEL_GAIN,
    UNLEVEL_MAX_ITERATIONS,
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
)

DATA = SHARED_DATA / "tum-fr3-long-office"
TILT_BANDS_DEG = (0.0, 2.0, 5.0, 10.0, 180.0)


def _pair(a, b, vision: VisionConfig, seed: int = 0) -> tuple[int, int, int, bool, float, float]:
    """``(matches, planar inliers, inliers kept, unlevel, ms without, ms with the check)``;
    each time the mean of two matches in the order without, with, with, without."""
    plain_vision = replace(vision, level_check=False)
    ms = {True: 0.0, False: 0.0}
    out = {}
    for check in (False, True, True, False):
        t0 = time.perf_counter()
        out[check] = match_snapshots(
            a, b, np.random.default_rng(seed), vision if check else plain_vision
        )
        ms[check] += 1e3 * (time.perf_counter() - t0) / 2
    plain, checked = out[False], out[True]
    return plain.matches, plain.inliers, checked.inliers, checked.unlevel, ms[False], ms[True]


def tum_rows(data: Path) -> list[tuple[float, float, int, int, int, bool]]:
    """``(tilt deg, height m, matches, planar inliers, inliers kept, unlevel)`` of every
    TUM frame pair whose general-model verification keeps ``min_inliers``."""
    seq = load_tum(data)
    cam = seq.camera
    vision = vision_config_for(cam, planar=True)
    general = replace(vision, planar=False)
    snaps = [snapshot_from_image(read_image(f.image_path), cam, vision, None) for f in seq.frames]
    rows = []
    for i, j in itertools.combinations(range(len(snaps)), 2):
        if match_snapshots(snaps[i], snaps[j], np.random.default_rng(0), general).inliers < (
            vision.min_inliers
        ):
            continue
        a, b = seq.frames[i], seq.frames[j]
        up_a, up_b = -a.world_from_camera[:, 1], -b.world_from_camera[:, 1]  # optical y is down
        tilt = float(np.degrees(np.arccos(np.clip(up_a @ up_b, -1.0, 1.0))))
        height = abs(float((b.position - a.position) @ up_a))
        matches, planar, kept, unlevel, _, _ = _pair(snaps[i], snaps[j], vision)
        rows.append((tilt, height, matches, planar, kept, unlevel))
    return rows


def rendered_rows(views: int, seed: int) -> list[tuple[str, int, int, int, bool, float, float]]:
    """``(condition, matches, planar inliers, kept, unlevel, ms without, ms with)`` of
    ``views`` views near random nodes of ``maps/apartment``, level and camera-height."""
    m = load_map(ROOT / "maps" / "apartment")
    world = make_world("apartment")
    vision = replace(m.vision, planar=True)
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(views):
        node = m.nodes[int(rng.integers(len(m)))]
        pose = np.asarray(m.pose(node), dtype=np.float64)
        r, a = rng.uniform(0.0, 0.3), rng.uniform(-np.pi, np.pi)
        pose += [r * np.cos(a), r * np.sin(a), 0.0, rng.uniform(-np.pi, np.pi)]
        for name in ("none", "camera-height"):
            names = () if name == "none" else (name,)
            view = ConditionedView(world, m.camera, Conditions(names, seed=k))
            image = view.frame(pose, 0.0, np.random.default_rng([seed, k]))
            snap = snapshot_from_image(image, m.camera, vision, thumbnail_width=None)
            rows.append((name, *_pair(snap, m.snapshot(node), vision, k)))
    return rows


def section(tum: list, rendered: list, views: int) -> str:
    """The ``level_check`` section of BENCHMARKS.md."""
    t = np.array(tum, dtype=float)
    out = [
        "## The level check of verification (`tools/bench_level_check.py`)",
        "",
        "A ground robot's matches are verified under the planar-motion model; where it "
        "keeps under half of the matches, the general model is tried too (at most "
        f"{UNLEVEL_MAX_ITERATIONS} samples), and a match it "
        f"keeps at least {UNLEVEL_GAIN:g} times as many of is `unlevel` "
        "(`VisionConfig.level_check`): verified under the general model, with "
        "`planar-2pt` answering as `epipolar`. A teach run's own matches (keyframes, loop "
        "closures) keep the planar model.",
        "",
        f"**Real photographs**: the {len(t)} pairs of the 17 TUM fr3/long_office_household "
        "frames (640 x 480 pinhole, hand-held) that verify under the general model, "
        "matched with a ground robot's settings (`vision_config_for(camera, planar=True)`). "
        "Tilt is the angle between the two cameras' up axes, height the offset along the "
        "first camera's up axis (motion capture).",
        "",
        "| tilt between the cameras | pairs | flagged unlevel | median height (m) "
        "| median inliers, planar model | median inliers kept |",
        "|---|---|---|---|---|---|",
    ]
    for lo, hi in itertools.pairwise(TILT_BANDS_DEG):
        sel = t[(t[:, 0] >= lo) & (t[:, 0] < hi)] if len(t) else t
        band = f"{lo:g}-{hi:g} deg" if hi < 180 else f"over {lo:g} deg"
        if not len(sel):
            out.append(f"| {band} | 0 | | | | |")
            continue
        out.append(
            f"| {band} | {len(sel)} | {int(sel[:, 5].sum())} | {np.median(sel[:, 1]):.2f} "
            f"| {np.median(sel[:, 3]):.0f} | {np.median(sel[:, 4]):.0f} |"
        )
    r = np.array([row[1:] for row in rendered], dtype=float)
    names = [row[0] for row in rendered]
    out += [
        "",
        f"**Rendered**: {views} views within 0.3 m of a random node of `maps/apartment` "
        "(any heading), each level with the map's camera (`none`) and under "
        "`camera-height` (its own condition seed), matched with the node's snapshot as the "
        "follower matches. Times are medians over the views of the match with and "
        "without the check, each the mean of two in the order without, with, with, without "
        "(one core); where the general model is not tried the two do the same work, and "
        "their ratio shows the timing noise.",
        "",
        "| view | general model tried | flagged unlevel | median matches "
        "| median inliers, planar model | median inliers kept "
        "| match without the check (ms) | with it (ms) | ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("none", "camera-height"):
        sel = r[[n == name for n in names]]
        without, with_ = np.median(sel[:, 4]), np.median(sel[:, 5])
        tried = int((2 * sel[:, 1] < sel[:, 0]).sum())
        out.append(
            f"| {name} | {tried} of {len(sel)} | {int(sel[:, 3].sum())} of {len(sel)} "
            f"| {np.median(sel[:, 0]):.0f} "
            f"| {np.median(sel[:, 1]):.0f} | {np.median(sel[:, 2]):.0f} | {without:.1f} "
            f"| {with_:.1f} | {with_ / without:.2f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DATA, help="TUM sequence directory")
    ap.add_argument("--views", type=int, default=30, help="rendered views near nodes")
    ap.add_argument("--seed", type=int, default=0)
    args = bench.parse(argv)
    body = section(tum_rows(args.data), rendered_rows(args.views, args.seed), args.views)
    bench.publish(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
