"""ALIKED beside XFeat on real TUM pairs, and what each costs a panorama (a measurement).

ALIKED (Zhao, Wu, Chen, Zhang, Li and Wang, "ALIKED: A Lighter Keypoint and Descriptor
Extraction Network via Deformable Transformation", IEEE TIM 2023; BSD-3-Clause) is the
other light learned detector the issue names. Its code and weights are not on PyPI and
it needs torch and torchvision (its deformable convolutions), which topo_nav does not
depend on, so this runs in a venv of its own against a checkout of the authors'
repository (github.com/Shiaoming/ALIKED, which holds ``models/aliked-n16.pth``)::

    python -m venv /tmp/aliked && /tmp/aliked/bin/pip install torch==2.14.1 torchvision==0.29.1
    /tmp/aliked/bin/pip install -e .
    /tmp/aliked/bin/python tools/bench_aliked.py --aliked PATH/TO/ALIKED

Both kinds take the same frames, the same number of keypoints (6500 per megapixel
detected, as the pinhole comparison in ``bench_real_pairs``), mutual nearest neighbours
without a ratio test, the library's ``five-point`` solver and the pinhole gate; only the
network differs. XFeat is the library's (onnxruntime); ALIKED runs in torch, one thread,
its pure-torch patch sampler (the repository's compiled one is CUDA only). Rows at full
size and at half size (320 x 240, about the 320 px a 1024 x 512 panorama's tile gives the
network). The time table is one thread's CPU time of the detector on a square tile of a
TUM frame at the sizes a panorama's six tiles have (320 px at 1024 x 512, 640 at
2048 x 1024), so six times it is the view's share of a follow cycle.
"""

from __future__ import annotations

import hashlib
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from bench_real_pairs import DEFAULT_DATA, near_pairs, run_pairs, table  # noqa: E402

from tools.kit import Benchmark  # noqa: E402
from topo_nav.io.tum import load_tum, true_direction  # noqa: E402
from topo_nav.vision.features import FeatureConfig, Features  # noqa: E402
from topo_nav.vision.xfeat import detect_xfeat  # noqa: E402

PER_MP = 6500
TILE_SIDES = (320, 640)  # a panorama tile's network input at 1024 x 512 and 2048 x 1024
REPEAT = 5


class Aliked:
    """ALIKED from the authors' checkout: ``(keypoints_px, descriptors)`` of a BGR image."""

    def __init__(self, checkout: Path, model: str, top_k: int) -> None:
        import torch

        sys.path.insert(0, str(checkout))
        from nets.aliked import ALIKED, ALIKED_CFGS  # the authors' code, from their checkout

        torch.set_num_threads(1)
        self.torch = torch
        self.net = ALIKED(model_name=model, device="cpu", top_k=top_k, n_limit=top_k)
        self.dim = int(ALIKED_CFGS[model]["dim"])

    def __call__(self, bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        torch, net = self.torch, self.net
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0
        x = torch.from_numpy(rgb).permute(2, 0, 1)[None]
        with torch.no_grad():  # the model's forward without its CUDA synchronisation
            fmap, smap = net.extract_dense_map(x)
            kpts, _, _ = net.dkd(smap)
            desc, _ = net.desc_head(fmap, kpts)
        h, w = bgr.shape[:2]
        px = (kpts[0].numpy().astype(np.float64) + 1.0) / 2.0 * np.array([w - 1, h - 1]) + 0.5
        return px, np.ascontiguousarray(desc[0].numpy(), dtype=np.float32)


def xfeat(top_k: int):
    def run(bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        px, _, desc = detect_xfeat(bgr, top_k)
        return px, desc

    return run


def cpu_ms(fn, image: np.ndarray) -> float:
    """Median CPU time of ``fn(image)`` over :data:`REPEAT` runs after one warm-up, ms."""
    fn(image)
    spent = []
    for _ in range(REPEAT):
        s = time.process_time()
        fn(image)
        spent.append(time.process_time() - s)
    return 1000.0 * float(np.median(spent))


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--aliked", type=Path, required=True, help="checkout of Shiaoming/ALIKED")
    ap.add_argument(
        "--models", default="aliked-n16,aliked-t16", help="ALIKED models (its models/ folder)"
    )
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--max-distance", type=float, default=1.0, help="pair distance limit, m")
    args = bench.parse(argv)
    models = args.models.split(",")
    for model in models:
        if not (args.aliked / "models" / f"{model}.pth").is_file():
            ap.error(f"no {model}.pth in {args.aliked / 'models'}: is it an ALIKED checkout?")
    try:
        import torch  # noqa: F401
        import torchvision  # noqa: F401
    except ImportError as exc:
        ap.error(f"ALIKED needs torch and torchvision ({exc}): run it in the venv of its docstring")
    cv2.setNumThreads(1)
    seq = load_tum(args.data)
    cam = seq.camera
    images = [cv2.imread(str(f.image_path), cv2.IMREAD_COLOR) for f in seq.frames]
    pairs, _ = near_pairs(seq.frames, args.max_distance)
    views_of, configs, extract = {}, {}, {}
    for scale in (1.0, 0.5):
        w, h = round(cam.width * scale), round(cam.height * scale)
        top_k = round(PER_MP * w * h / 1e6)
        kinds = {"xfeat (onnxruntime)": (xfeat(top_k), "xfeat")}  # unit rows, 64-d
        for model in models:  # unit rows, 128-d (n16) or 64-d (t16): a float kind that fits
            net = Aliked(args.aliked, model, top_k)
            kinds[f"{model} (torch)"] = (net, "rootsift" if net.dim == 128 else "xfeat")
        for name, (detect, kind) in kinds.items():
            views, spent = [], 0.0
            for img in images:
                small = img if scale == 1.0 else cv2.resize(img, (w, h), cv2.INTER_AREA)
                s = time.process_time()
                px, desc = detect(small)
                spent += time.process_time() - s
                px = px / scale  # back to the frame's pixels (centres at i + 0.5)
                bearings = cam.bearings_from_pixels(px) @ cam.body_from_camera.T
                views.append((Features(px, desc, kind), bearings))
            label = f"{name} {top_k}" + ("" if scale == 1.0 else f" @{scale:g}")
            extract[label] = 1000.0 * spent / len(images)
            views_of[label] = views
            configs[label] = FeatureConfig(detector=kind, ratio=1.0, max_features=top_k)
    combos = [(label, "five-point") for label in views_of]

    def truth(i: int, j: int) -> np.ndarray:
        return true_direction(seq.frames[i], seq.frames[j])

    rows = run_pairs(views_of, combos, pairs, truth, cam.body_from_camera, 0, cam, configs)
    tile = cv2.resize(images[0][:, 80:560], (640, 640), interpolation=cv2.INTER_AREA)
    timing = ["| detector | " + " | ".join(f"{s} px tile (ms)" for s in TILE_SIDES)]
    timing[0] += " | six 320-px tiles (ms) | x XFeat |"
    timing.append("|---" * (len(TILE_SIDES) + 3) + "|")
    base = None
    detectors = [("xfeat (onnxruntime), 2048", xfeat(2048))]
    detectors += [(f"{m} (torch), 2048", Aliked(args.aliked, m, 2048)) for m in models]
    for name, detect in detectors:
        ms = [cpu_ms(detect, cv2.resize(tile, (s, s), cv2.INTER_AREA)) for s in TILE_SIDES]
        base = ms[0] if base is None else base
        cells = " | ".join(f"{v:.0f}" for v in ms)
        timing.append(f"| {name} | {cells} | {6 * ms[0]:.0f} | {ms[0] / base:.1f} |")
    extraction = ", ".join(f"`{k}` {v:.0f} ms" for k, v in extract.items())
    digests = {
        m: hashlib.sha256((args.aliked / "models" / f"{m}.pth").read_bytes()) for m in models
    }
    weights = ", ".join(f"`{m}.pth` {d.hexdigest()[:12]}" for m, d in digests.items())
    body = "\n".join(
        [
            "## ALIKED beside XFeat (TUM, one core; issue 19 item 1)",
            "",
            f"The real-pairs set of `bench_real_pairs` ({len(pairs)} ordered pairs of "
            f"`{seq.root.name}` under {args.max_distance:g} m), {PER_MP} keypoints per "
            "megapixel detected, mutual nearest neighbours without a ratio test, the "
            "library's `five-point` and the pinhole gate; only the detector differs. "
            f"{', '.join(f'`{m}`' for m in models)}: the authors' networks and weights "
            "(torch, one thread); "
            "XFeat is the library's. `@0.5`: detected on the frame at half size "
            f"(320 x 240). Weights (sha256, first 12 digits): {weights}. "
            "Extraction per frame (CPU time, one thread): "
            f"{extraction}. Columns as in the real-pairs table.",
            "",
            *table(rows),
            "",
            "The detector's CPU time on one square tile (a TUM frame's middle, resized), "
            f"median of {REPEAT}, one thread, at most 2048 keypoints; a panorama's view is "
            "six such tiles (320 px at 1024 x 512, 640 at 2048 x 1024):",
            "",
            *timing,
        ]
    )
    bench.publish(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
