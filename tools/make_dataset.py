"""Regenerate ``datasets/apartment_seq``: a short teach sequence rendered from ``apartment``.

The same frames in two forms, so that both map-building loaders are tested on real
files:

- ``images/NNNNNN.jpg`` with ``poses.csv`` (``filename,stamp,x,y,z,yaw``, ground truth);
- ``apartment_seq.mcap``: a ROS 2 bag with the very same JPEG bytes as
  ``sensor_msgs/msg/CompressedImage`` on ``/camera/image/compressed`` and the poses as
  ``geometry_msgs/msg/PoseStamped`` on ``/ground_truth/pose``;
- ``camera.json``: the equirectangular camera, in the project's calibration JSON.

Usage: ``python tools/make_dataset.py [--out datasets/apartment_seq] [--frames 40]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from topo_nav.io.calibration import write_calibration_json  # noqa: E402
from topo_nav.io.sources import read_poses_csv, write_image_bag, write_poses_csv  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.sim.source import SimSource  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402

TOPIC = "/camera/image/compressed"
POSE_TOPIC = "/ground_truth/pose"


def make_dataset(out: Path, frames: int = 40, step: float = 0.15, quality: int = 75) -> Path:
    """Render ``frames`` frames every ``step`` metres along the teach route into ``out``."""
    camera = Equirectangular(512, 256)
    source = SimSource(make_world("apartment"), camera, step=step, seed=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    tmp.chmod(0o755)
    (tmp / "images").mkdir()
    rows, jpegs = [], []
    for frame in source:
        if frame.index >= frames:
            break
        ok, buf = cv2.imencode(".jpg", frame.image_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise RuntimeError(f"could not encode frame {frame.index}")
        name = f"{frame.index:06d}.jpg"
        (tmp / "images" / name).write_bytes(buf.tobytes())
        rows.append((name, frame.stamp, frame.pose))
        jpegs.append(buf.tobytes())
    write_poses_csv(tmp / "poses.csv", rows)
    # The bag gets the poses as the CSV holds them (rounded), so both forms agree.
    poses = read_poses_csv(tmp / "poses.csv")
    bag = [(poses[n][0], data, poses[n][1]) for (n, _, _), data in zip(rows, jpegs, strict=True)]
    write_image_bag(tmp / "apartment_seq.mcap", bag, topic=TOPIC, pose_topic=POSE_TOPIC)
    write_calibration_json(camera, tmp / "camera.json")
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    return out


def main() -> int:
    """Command-line entry."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "datasets" / "apartment_seq")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--step", type=float, default=0.15, help="metres between frames")
    p.add_argument("--quality", type=int, default=75, help="JPEG quality")
    args = p.parse_args()
    out = make_dataset(args.out, args.frames, args.step, args.quality)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(f"wrote {out} ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
