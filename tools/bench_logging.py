"""Cost of logging a run: a control cycle with the MCAP run log against one without.

Two cycles, each timed with and without logging, interleaved in the same run (one
cycle without, one with, and so on) so that machine load hits both alike:

- ``vision``: one cycle of ``topo-nav sim homing --vision`` (``room``, 512 x 256
  equirectangular render, ORB with 1000 features, matching, outlier rejection, the
  homing controller, the robot's move). With logging the cycle also JPEG-encodes its
  frame (quality 80, as the loop does) and writes the CycleRecord (image, keypoints,
  matches, homing state, pose) to a RunLog.
- ``orb``: a cheaper synthetic cycle without rendering: ORB (1000 features) on a
  512 x 256 frame, a ratio-test match against a home snapshot and the CycleRecord
  built from them; with logging, the RunLog call on that record (the JPEG encode and
  the messages).

Writes the ``logging`` section of BENCHMARKS.md.

    .venv/bin/python tools/bench_logging.py [--cycles 120] [--no-write]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.records import CycleRecord  # noqa: E402
from topo_nav.runlog import RunLog  # noqa: E402
from topo_nav.runlog.jpeg import encode_jpeg  # noqa: E402


def record(k: int, image: np.ndarray, kps: np.ndarray, matched: np.ndarray) -> CycleRecord:
    errors = np.full(len(matched), 0.01)
    return CycleRecord(
        cycle=k,
        stamp=0.1 * k,
        pose=(1.0, 2.0, 0.0, 0.3),
        home_pose=(2.0, 2.0, 0.0, 0.0),
        target_node="3",
        matches=len(kps),
        inliers=len(matched),
        errors_rad=errors,
        rms_error_rad=0.01,
        homing_vector=np.array([0.3, 0.1]),
        step=np.array([0.05, 0.01]),
        image_bgr=image,
        keypoints_px=kps,
        matched_px=matched,
        bearings=np.tile([1.0, 0.0], (len(matched), 1)),
        distance_to_goal=1.0,
    )


class OrbCycle:
    """ORB + matching on a rendered 512 x 256 view against the home view."""

    def __init__(self) -> None:
        from topo_nav.sim.floorplan import make_world
        from topo_nav.sim.render import render
        from topo_nav.vision.camera import Equirectangular

        world = make_world("room", seed=0)
        cam = Equirectangular(512, 256)
        self.home = render(world, (2.0, 2.0, 1.0, 0.0), cam)
        self.view = render(world, (2.6, 2.3, 1.0, 0.4), cam)
        self.orb = cv2.ORB_create(nfeatures=1000)
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        _, self.home_desc = self.orb.detectAndCompute(self.home, None)

    def __call__(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        kps, desc = self.orb.detectAndCompute(self.view, None)
        pairs = self.matcher.knnMatch(desc, self.home_desc, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
        px = np.array([k.pt for k in kps], dtype=float)
        return self.view, px, px[[g.queryIdx for g in good]]


def bench_orb(cycles: int, log: RunLog) -> dict[str, list[float]]:
    cycle = OrbCycle()
    base = cycle.view.astype(np.int16)
    rng = np.random.default_rng(0)
    out: dict[str, list[float]] = {"off": [], "on": [], "jpeg": [], "write": []}
    for k in range(cycles):
        # Pixel noise (sigma 3 grey levels) so that no two frames are the same.
        noise = rng.normal(0.0, 3.0, size=base.shape).astype(np.int16)
        cycle.view = np.clip(base + noise, 0, 255).astype(np.uint8)
        # Both cycles build their CycleRecord, as the loops do whether or not they log.
        t0 = time.process_time()
        record(k, *cycle())
        t1 = time.process_time()
        rec = record(k, *cycle())
        img = rec.image_bgr
        t2 = time.process_time()
        log(rec)  # the log encodes the frame (JPEG) and writes it
        t3 = time.process_time()
        encode_jpeg(img)  # the encoding alone, timed apart to split the write
        t4 = time.process_time()
        out["off"].append(t1 - t0)
        out["on"].append(t3 - t1)
        out["jpeg"].append(t4 - t3)
        out["write"].append(t3 - t2 - (t4 - t3))
    return out


def bench_vision(cycles: int, log: RunLog) -> dict[str, list[float]]:
    """Whole vision-homing cycles: the loop's own code, observer off and on."""
    from topo_nav.core.homing import HomingConfig, HomingController
    from topo_nav.io.calibration import load_camera
    from topo_nav.records import ignore
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.vision_homing import (
        VisionTrialConfig,
        default_vision_config,
        run_vision_trial,
    )

    world = make_world("room", seed=0)
    camera = load_camera("equirect:512x256")
    controller = HomingController(HomingConfig(max_step=0.25))
    vision = default_vision_config(camera, 2, 1000)
    per_trial = 10
    config = VisionTrialConfig(iterations=per_trial)
    out: dict[str, list[float]] = {"off": [], "on": []}
    for trial in range(max(cycles // per_trial, 2)):
        for key, observer in (("off", ignore), ("on", log)):
            rng = np.random.default_rng(trial)
            t0 = time.process_time()
            run_vision_trial(world, camera, controller, vision, config, rng, observer, trial)
            out[key].append((time.process_time() - t0) / per_trial)
    out["cycles"] = [per_trial * len(out["on"])]
    return out


def ms(values: list[float]) -> float:
    return 1e3 * statistics.median(values)


def main() -> int:
    bench = Benchmark(__doc__, __file__)
    parser = bench.parser
    parser.add_argument("--cycles", type=int, default=120)
    args = bench.parse()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, bench in (("orb", bench_orb), ("vision", bench_vision)):
            path = Path(tmp) / f"{name}.mcap"
            with RunLog(path, command="bench", argv=sys.argv, config={}, seed=0) as log:
                res = bench(args.cycles, log)
                n = log.messages
            size = path.stat().st_size
            count = int(res.pop("cycles", [len(res["on"])])[0])
            rows.append((name, res, size, count))
            print(name, f"off {ms(res['off']):.2f} ms  on {ms(res['on']):.2f} ms", n, size)
    lines = [
        "## Cost of logging (`tools/bench_logging.py`)",
        "",
        "A control cycle with the MCAP run log against the same cycle without, interleaved "
        "in one run; per-cycle medians of the process's CPU time (`time.process_time`, "
        "all threads; less disturbed than wall time by other jobs on the machine). "
        "`vision` is the real `sim homing --vision` loop "
        "(`room`, 512 x 256 equirectangular render, ORB 1000, matching, RANSAC, controller); "
        "`orb` is ORB (1000 features) on a rendered 512 x 256 frame plus a ratio-test match "
        "and the CycleRecord built from them, without rendering. Logging adds the JPEG "
        "encode of the frame (quality 80) and the "
        "RunLog write of the whole CycleRecord (image, keypoints, matched pixels, homing "
        "state, pose, command; zstd chunks, flushed every 0.5 s). The `orb` frames get "
        "fresh pixel noise (sigma 3) each cycle so that no two JPEGs are alike; the "
        "`vision` loop renders with its own view noise. "
        "`vision` times whole 10-cycle trials, alternating with and without the log.",
        "",
        "| cycle | cycles | without log (ms) | with log (ms) | ratio | log size per cycle |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, res, size, count in rows:
        ratio = ms(res["on"]) / ms(res["off"])
        lines.append(
            f"| {name} | {count} | {ms(res['off']):.2f} | {ms(res['on']):.2f} | "
            f"{ratio:.3f}x | {size / max(count, 1) / 1024:.0f} KiB |"
        )
    orb = rows[0][1]
    lines += [
        "",
        f"In the `orb` cycle the logging itself is {ms(orb['jpeg']):.2f} ms of JPEG encoding "
        f"and {ms(orb['write']):.2f} ms of RunLog call (medians; the call encodes the "
        "messages, chunk compression runs at each flush): "
        f"(cycle + encode + call) / cycle = "
        f"{(ms(orb['off']) + ms(orb['jpeg']) + ms(orb['write'])) / ms(orb['off']):.3f}x. "
        "The with/without ratios move by several percent between runs (other jobs share "
        "the machine's 2 cores), most for the short `orb` cycle.",
    ]
    body = "\n".join(lines)
    print(body)
    bench.publish(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
