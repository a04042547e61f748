"""A top view of what rerun's own MCAP loader makes of a run log (no topo-nav code).

``rerun RUN.mcap --save X.rrd`` converts the log with rerun's importer; this script
reads ``X.rrd`` back with rerun's own reader (``rerun.chunk.RrdReader``) and draws,
with numpy and OpenCV only, exactly the 3-D entities found there: the walls and the
map (``Points3D`` from ``sensor_msgs/PointCloud2``), the driven path (the last
``Points3D`` of ``/ground_truth/path/points``) and the robot (``Transform3D`` from
``/tf``, the last one with its heading). rerun has no headless screenshot here, so this
picture stands in for its 3-D view, and says so in its title.

    .venv/bin/python tools/rerun_native_view.py RUN.mcap OUT.png [--rrd X.rrd]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

BG = (30, 26, 24)
WALL = (120, 120, 120)
MAP = (235, 150, 190)
PATH = (255, 160, 60)
ROBOT = (240, 240, 240)
TEXT = (230, 230, 230)


def convert(mcap: Path, rrd: Path) -> None:
    """``rerun MCAP --save RRD``: rerun's own importer."""
    rerun = Path(sys.executable).parent / "rerun"
    subprocess.run([str(rerun), str(mcap), "--save", str(rrd)], check=True, capture_output=True)


def read_rrd(rrd: Path) -> dict[str, dict[str, list]]:
    """Entity -> component -> rows, from rerun's .rrd reader."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                out[chunk.entity_path][name] += batch.column(name).to_pylist()
    return out


def yaw_of(q: list[float]) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def draw(cols: dict[str, dict[str, list]], size: tuple[int, int] = (1400, 900)) -> np.ndarray:
    walls = np.asarray(cols["/world/points"]["Points3D:positions"][-1], dtype=float)
    graph = np.asarray(cols["/map/graph/points"]["Points3D:positions"][-1], dtype=float)
    path = np.asarray(cols["/ground_truth/path/points"]["Points3D:positions"][-1], dtype=float)
    tf = cols["/tf"]
    robot = np.asarray(tf["Transform3D:translation"], dtype=float).reshape(-1, 3)
    quats = np.asarray(tf["Transform3D:quaternion"], dtype=float).reshape(-1, 4)
    w, h = size
    top, side, legend_h = 70, 40, 165
    pts = np.concatenate([walls[:, :2], graph[:, :2], path[:, :2]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    scale = min((w - 2 * side) / (hi[0] - lo[0]), (h - top - legend_h) / (hi[1] - lo[1]))
    w = max(int(2 * side + (hi[0] - lo[0]) * scale), 900)

    def px(p: np.ndarray) -> np.ndarray:
        q = np.asarray(p, dtype=float)[..., :2]
        u = side + (q[..., 0] - lo[0]) * scale
        v = top + (hi[1] - q[..., 1]) * scale
        return np.stack([u, v], axis=-1).round().astype(np.int32)

    img = np.full((h, w, 3), BG, np.uint8)
    for u, v in px(walls):
        cv2.circle(img, (int(u), int(v)), 1, WALL, -1, cv2.LINE_AA)
    for u, v in px(graph):
        cv2.circle(img, (int(u), int(v)), 1, MAP, -1, cv2.LINE_AA)
    cv2.polylines(img, [px(path).reshape(-1, 1, 2)], False, PATH, 4, cv2.LINE_AA)
    p, yaw = robot[-1], yaw_of(list(quats[-1]))
    tip = p[:2] + 0.35 * np.array([math.cos(yaw), math.sin(yaw)])
    cv2.circle(img, tuple(int(c) for c in px(p)), 9, ROBOT, 2, cv2.LINE_AA)
    cv2.arrowedLine(img, tuple(px(p)), tuple(px(tip)), ROBOT, 2, cv2.LINE_AA, tipLength=0.3)
    # a 1 m scale bar
    x0, y0 = side, h - legend_h + 12
    cv2.line(img, (x0, y0), (x0 + int(scale), y0), TEXT, 2)
    cv2.putText(img, "1 m", (x0 + int(scale) + 8, y0 + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1)
    view = f"robot at the end of the log ({len(robot)} /tf poses): circle and heading"
    cv2.putText(img, view, (x0 + int(scale) + 60, y0 + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1)
    title = "rerun's own MCAP loader (`rerun run.mcap --save x.rrd`): 3-D entities read back"
    cv2.putText(img, title, (side, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.75, TEXT, 2, cv2.LINE_AA)
    sub = "from x.rrd with rerun.chunk.RrdReader, drawn from above (no topo-nav code in between)"
    cv2.putText(img, sub, (side, 55), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1, cv2.LINE_AA)
    n_cam = len(cols["/camera/camera_info"].get("Pinhole:image_from_camera", []))
    lines = [
        (WALL, f"/world/points  Points3D, {len(walls)} points (walls, from PointCloud2)"),
        (MAP, f"/map/graph/points  Points3D, {len(graph)} points (map nodes and edges)"),
        (PATH, f"/ground_truth/path/points  Points3D, {len(path)} points (driven path)"),
        (ROBOT, f"/tf  Transform3D world -> base_link, {len(robot)} poses (robot, last shown)"),
        (TEXT, f"/camera/camera_info  Pinhole, {n_cam} rows; /camera/image/compressed images"),
    ]
    for i, (colour, text) in enumerate(lines):
        y = h - legend_h + 40 + 22 * i
        cv2.rectangle(img, (side, y - 10), (side + 18, y + 4), colour, -1)
        cv2.putText(img, text, (side + 28, y + 3), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1)
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mcap", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--rrd", type=Path, default=None, help="keep rerun's .rrd here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rrd = args.rrd or Path(tmp) / "x.rrd"
        convert(args.mcap, rrd)
        img = draw(read_rrd(rrd))
    if not cv2.imwrite(str(args.out), img):
        raise SystemExit(f"cannot write {args.out}")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
