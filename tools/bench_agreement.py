"""Does agreement between two solvers make a better "no direction" gate? (issue 11 item 3)

On the TUM pairs under 1 m (the set of ``tools/bench_real_pairs.py``), each pair's
direction comes from the default five-point solver; a second solver then runs on the
same inliers (the eight-point fit, the refined pose, the paper's bisector law with all
pairs), and the answer is kept only when the two agree within a threshold. The table
gives coverage and accuracy of each gate, a refused answer counting as 90 degrees, for
the defaults and for ORB 1000 (the old defaults, which fail on some pairs).

    python tools/bench_agreement.py            # writes the ``agreement`` section
    python tools/bench_agreement.py --no-write
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import bench_real_pairs as pairs_bench  # noqa: E402
import cv2  # noqa: E402

from tools.kit import Benchmark  # noqa: E402
from topo_nav.core.epipolar import direction_std_deg, relative_pose  # noqa: E402
from topo_nav.core.homing import homing_vector  # noqa: E402
from topo_nav.core.refinement import refined_pose  # noqa: E402
from topo_nav.io.tum import DEFAULT_MAX_GAP_S, load_tum, true_direction  # noqa: E402
from topo_nav.vision.direction import (  # noqa: E402
    Confidence,
    DirectionConfig,
    gate_for,
)
from topo_nav.vision.five_point import five_point_pose  # noqa: E402

SECOND_OPINIONS = ("eight-point", "refined", "bisector")
THRESHOLDS_DEG = (2.0, 5.0, 10.0, 20.0)


def measure(data: Path, features: str) -> dict[str, np.ndarray]:
    """Per pair: error of the default answer, its gate, and each second opinion's angle."""
    seq = load_tum(data, max_gap=DEFAULT_MAX_GAP_S)
    frames, cam = seq.frames, seq.camera
    todo, _ = pairs_bench.near_pairs(frames, 1.0)
    spec = pairs_bench.FeatureSpec(features)
    views = [spec.extract(cv2.imread(str(f.image_path), cv2.IMREAD_COLOR), cam) for f in frames]
    match_cfg = spec.vision(cam).features
    threshold = DirectionConfig().five_point_threshold_deg
    gate = gate_for(cam)
    out: dict[str, list[float]] = {k: [] for k in ("error", "answered", *SECOND_OPINIONS)}
    for i, j in todo:
        (fi, bi), (fj, bj) = views[i], views[j]
        m = pairs_bench.match_features(fi, fj, match_cfg)
        c, h = bi[m[:, 0]], bj[m[:, 1]]
        R, t, mask = five_point_pose(c, h, np.random.default_rng([0, i, j]), threshold)
        spread = direction_std_deg(R, t, c[mask], h[mask])
        confidence = Confidence(int(mask.sum()), float(mask.mean()), spread)
        out["error"].append(
            pairs_bench.angle_deg(t @ cam.body_from_camera, true_direction(frames[i], frames[j]))
        )
        out["answered"].append(gate.refusal(confidence) is None)
        ci, hi = c[mask], h[mask]
        out["eight-point"].append(pairs_bench.angle_deg(t, relative_pose(ci, hi)[1]))
        out["refined"].append(pairs_bench.angle_deg(t, refined_pose(ci, hi)[1]))
        law = homing_vector(ci, hi, "all")
        out["bisector"].append(pairs_bench.angle_deg(t, law / np.linalg.norm(law)))
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}


def rows(features: str, a: dict[str, np.ndarray]) -> list[str]:
    """Table rows: the default gate, then each second opinion at each threshold."""

    def row(name: str, keep: np.ndarray) -> str:
        err = a["error"]
        answered = err[keep]
        aae = np.where(keep, err, 90.0).mean()
        shown = f"{answered.mean():.2f} / {answered.max():.1f}" if keep.any() else "-"
        return f"| `{features}` | {name} | {keep.mean():.0%} | {aae:.2f} | {shown} |"

    base = a["answered"] > 0
    out = [row("default gate", base)]
    for k in SECOND_OPINIONS:
        out.append(
            f"| `{features}` | {k}: median disagreement {np.median(a[k][base]):.2f} deg | | | |"
        )
        out += [row(f"+ {k} within {t:g} deg", base & (a[k] <= t)) for t in THRESHOLDS_DEG]
    return out


def main() -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=pairs_bench.DEFAULT_DATA)
    ap.add_argument("--features", nargs="+", default=["default", "orb:1000"])
    args = bench.parse()
    cv2.setNumThreads(1)
    table = []
    n = 0
    for f in args.features:
        a = measure(args.data, f)
        n = len(a["error"])
        table += rows(f, a)
    bench.publish(
        [
            "## Agreement between solvers as a confidence (issue 11 item 3, TUM)",
            "",
            f"{n} TUM fr3 pairs under 1 m. The direction is the default five-point answer; a second"
            " solver on the same inliers must agree within the threshold, or the answer is refused."
            " AAE counts a refused answer as 90 deg."
            " *answered AAE / worst*: over the answered pairs.",
            "",
            "| features | gate | coverage | AAE (deg) | answered AAE / worst (deg) |",
            "|---|---|---|---|---|",
            *table,
        ]
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
