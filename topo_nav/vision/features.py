"""Keypoints and descriptors (OpenCV ORB or SIFT, or XFeat), matching, and outlier rejection.

``extract_features`` wraps an equirectangular image around its left and right
edges, so a feature on the seam is detected once and matches from either side.
``match_features`` keeps a match only when it passes Lowe's ratio test (Lowe, "Distinctive
image features from scale-invariant keypoints", IJCV 2004) and is the best match in
both directions. ``Features`` is what a detector found in an image; the view the rest
of the package passes around adds the camera's bearings
(:class:`~topo_nav.core.snapshot.Snapshot`, made by
:func:`topo_nav.vision.matching.snapshot_from_image`). The outlier rejection on
bearings lives in the pure :mod:`topo_nav.core.epipolar` and is re-exported here.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.epipolar import reject_outliers, relative_pose
from ._kinds import (
    DESCRIPTOR_DTYPE,
    DESCRIPTOR_SIZE,
    DETECTORS,
    Described,
    check_map_kind,
    check_same_kind,
    descriptor_kind,
    kind_of_descriptors,
    same_family,
)
from .mask import fill_masked
from .parallel import blas_threads, split_map

__all__ = [
    "Described",
    "FeatureConfig",
    "Features",
    "check_map_kind",
    "check_same_kind",
    "descriptor_kind",
    "extract_features",
    "kind_of_descriptors",
    "match_features",
    "reject_outliers",
    "relative_pose",
    "root_sift",
    "same_family",
]

Detector = Literal["orb", "sift", "rootsift", "xfeat"]
RATIO = 0.8  # Lowe's ratio of the hand-made descriptors


#: Most keypoints an image may ask for (OpenCV counts them in a C int).
MAX_FEATURES = 1_000_000
MAX_THREADS = 64  # most cores FeatureConfig.threads may ask for
MIN_DETECT_SCALE = 0.1  # the smallest FeatureConfig.detect_scale


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of detection, description and matching.

    Attributes
    ----------
    detector : {"orb", "sift", "rootsift", "xfeat"}
        ORB (binary, Hamming distance), SIFT (float, L2 distance), RootSIFT: SIFT
        keypoints with L1-normalised, square-rooted descriptors, so that L2 matching
        compares them by the Hellinger kernel (Arandjelovic & Zisserman, "Three things
        everyone should know to improve object retrieval", CVPR 2012), or XFeat, a
        learned detector and 64-d unit descriptor run by onnxruntime
        (:mod:`topo_nav.vision.xfeat`; L2 on unit rows is cosine similarity).
    max_features : int
        Strongest keypoints kept per image.
    ratio : float or None
        Lowe's ratio test: keep a match whose best distance is below ``ratio`` times
        the second best; 1 turns it off. None takes the detector's own: 0.8 for the
        hand-made ones, 1 (mutual nearest neighbours only) for XFeat.
    mutual : bool
        Keep only matches that are each other's best match in both directions.
    fast_threshold : int
        ORB's FAST corner threshold (lower finds more corners on weak texture).
    n_levels, scale_factor : int, float
        ORB's image pyramid.
    detect_scale : float
        Detect on the image resized by this factor (keypoints are mapped back to the
        full image): below 1 is faster, SIFT most of all (it doubles its input first).
    threads : int
        Cores the features and matches may use: a tiled view's tiles detected side by
        side (:mod:`topo_nav.vision.tiles`), else XFeat's onnxruntime intra-op threads;
        XFeat's match has its blocks of rows shared out (BLAS stays on one thread). The
        features and matches do not depend on it. One is right where other work shares
        the cores (more oversubscribes them).
    match_precision : {"float32", "int8"}
        XFeat's mutual nearest neighbours by float32 dot products, or by the integer
        products of the descriptors rounded to 8 bits
        (:func:`topo_nav.vision.xfeat.int8_products`): faster, and a few matches differ
        where two candidates are closer than the rounding (``BENCHMARKS.md``, features).
    """

    detector: Detector = "orb"
    max_features: int = 1000
    ratio: float | None = None
    mutual: bool = True
    fast_threshold: int = 20
    n_levels: int = 8
    scale_factor: float = 1.2
    detect_scale: float = 1.0
    threads: int = 1
    match_precision: Literal["float32", "int8"] = "float32"

    def __post_init__(self) -> None:
        if self.detector not in DESCRIPTOR_SIZE:
            raise ValueError(f"detector must be {DETECTORS}, got {self.detector!r}")
        if self.ratio is None:
            object.__setattr__(self, "ratio", 1.0 if self.detector == "xfeat" else RATIO)
        n = self.max_features
        if int(n) != n or not 1 <= n <= MAX_FEATURES:
            raise ValueError(f"max_features must be 1 to {MAX_FEATURES}, got {self.max_features!r}")
        if not 0.0 < self.ratio <= 1.0:
            raise ValueError(f"ratio must lie in (0, 1], got {self.ratio!r}")
        if not 1 <= self.fast_threshold <= 255:
            raise ValueError(f"fast_threshold must lie in [1, 255], got {self.fast_threshold!r}")
        if not 1 <= self.n_levels <= 16:
            raise ValueError(f"n_levels must lie in [1, 16], got {self.n_levels!r}")
        if not 1.0 < self.scale_factor <= 2.0:
            raise ValueError(f"scale_factor must lie in (1, 2], got {self.scale_factor!r}")
        if not MIN_DETECT_SCALE <= self.detect_scale <= 1.0:
            raise ValueError(
                f"detect_scale must lie in [{MIN_DETECT_SCALE:g}, 1], got {self.detect_scale!r}"
            )
        if int(self.threads) != self.threads or not 1 <= self.threads <= MAX_THREADS:
            raise ValueError(
                f"threads must be an integer in [1, {MAX_THREADS}], got {self.threads!r}"
            )
        if self.match_precision not in ("float32", "int8"):
            raise ValueError(
                f"match_precision must be 'float32' or 'int8', got {self.match_precision!r}"
            )
        if self.match_precision == "int8" and (self.detector != "xfeat" or self.ratio < 1.0):
            raise ValueError("match_precision 'int8' needs detector 'xfeat' without a ratio test")

    @property
    def wrap_margin_px(self) -> int:
        """Columns added on each side of a wrapped image: ORB's border at its coarsest level."""
        if self.detector == "orb":
            return int(np.ceil(_ORB_EDGE * self.scale_factor ** (self.n_levels - 1))) + 8
        return 64 if self.detector == "xfeat" else 48


_ORB_EDGE = 31  # ORB's edgeThreshold and patchSize


@dataclass(frozen=True, eq=False)
class Features:
    """Keypoints of one image and their descriptors.

    Attributes
    ----------
    keypoints_px : ndarray, shape (N, 2), float64
        Pixel coordinates, x right and y down, pixel centres at i + 0.5.
    descriptors : ndarray, shape (N, D)
        uint8 (D = 32) for ORB, float32 (D = 128) for SIFT and RootSIFT, float32 unit
        rows (D = 64) for XFeat.
    detector : str
        The detector that made them.
    """

    keypoints_px: NDArray[np.float64]
    descriptors: NDArray[np.generic]
    detector: str

    def __post_init__(self) -> None:
        if self.detector not in DESCRIPTOR_SIZE:
            raise ValueError(f"detector must be {DETECTORS}, got {self.detector!r}")
        n = self.keypoints_px.shape[0]
        if self.keypoints_px.shape != (n, 2):
            raise ValueError(f"keypoints_px must have shape (N, 2), got {self.keypoints_px.shape}")
        d = DESCRIPTOR_SIZE[self.detector]
        if self.descriptors.shape != (n, d):
            raise ValueError(
                f"{self.detector} descriptors must have shape ({n}, {d}), "
                f"got {self.descriptors.shape}"
            )

    def __len__(self) -> int:
        return int(self.keypoints_px.shape[0])


def _gray(image: NDArray[np.uint8], channel_mean: bool = False) -> NDArray[np.uint8]:
    """Grey of a grey, BGR or BGRA image: luminance, or the plain channel mean (XFeat's)."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got dtype {img.dtype}")
    if img.ndim == 3 and img.shape[2] in (3, 4):
        if channel_mean:  # (b + g + r + 1) // 3 in place: a third of the time of a table's
            total = np.add(img[..., 0], img[..., 1], dtype=np.uint16)
            total += img[..., 2]
            total += 1
            total //= 3
            return total.astype(np.uint8)
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    raise ValueError(f"image must have shape (H, W), (H, W, 3) or (H, W, 4), got {img.shape}")


def _detector(config: FeatureConfig, n_features: int) -> cv2.Feature2D:
    if config.detector == "orb":
        return cv2.ORB_create(
            nfeatures=n_features,
            scaleFactor=config.scale_factor,
            nlevels=config.n_levels,
            edgeThreshold=_ORB_EDGE,
            patchSize=_ORB_EDGE,
            fastThreshold=config.fast_threshold,
        )
    return cv2.SIFT_create(nfeatures=n_features)


def extract_features(
    image: NDArray[np.uint8],
    config: FeatureConfig = FeatureConfig(),
    wrap: bool = False,
    keep: NDArray[np.bool_] | None = None,
) -> Features:
    """Detect and describe keypoints of one image.

    Parameters
    ----------
    image : ndarray, uint8, shape (H, W), (H, W, 3) or (H, W, 4)
        Grey, BGR or BGRA image (the fourth channel is not looked at).
    config : FeatureConfig
        Detector and limits.
    wrap : bool
        The image is an equirectangular panorama whose left and right edges meet:
        it is padded with wrapped columns before detection, keypoints are mapped back
        modulo the width and only those from the original span are kept, so a corner
        on the seam is found once and described with its true neighbourhood.
    keep : ndarray, bool, shape (H, W), optional
        Pixels that may hold a keypoint (:mod:`topo_nav.vision.mask`: not the robot
        itself); the budget goes to them, the strongest there first. None: anywhere.

    Returns
    -------
    Features
        At most ``config.max_features`` keypoints, strongest first.
    """
    gray = _gray(image, channel_mean=config.detector == "xfeat")
    w = gray.shape[1]
    margin = min(config.wrap_margin_px, w) if wrap else 0
    if keep is not None and np.shape(keep) != gray.shape:
        raise ValueError(f"keep must have the image's shape {gray.shape}, got {np.shape(keep)}")
    allowed = None if keep is None else np.asarray(keep, dtype=np.uint8)
    if allowed is not None and config.detector == "xfeat" and allowed.any():
        gray, allowed = fill_masked(gray, allowed)
    if wrap:
        gray = np.concatenate([gray[:, w - margin :], gray, gray[:, :margin]], axis=1)
        if allowed is not None:
            allowed = np.concatenate([allowed[:, w - margin :], allowed, allowed[:, :margin]], 1)
    # Ask for more when padded so the crop still leaves ``max_features``.
    asked = int(np.ceil(config.max_features * gray.shape[1] / w))
    shrink = None
    if config.detect_scale < 1.0:
        size = tuple(max(16, round(n * config.detect_scale)) for n in gray.shape[::-1])
        shrink = np.divide(size, gray.shape[::-1])  # (x, y) resized over full pixels
        gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
        if allowed is not None:
            allowed = cv2.resize(allowed, size, interpolation=cv2.INTER_NEAREST)
    d = DESCRIPTOR_SIZE[config.detector]
    dtype = DESCRIPTOR_DTYPE[config.detector]
    if config.detector == "xfeat":
        from .xfeat import detect_xfeat

        px, response, desc = detect_xfeat(gray, asked, config.threads, allowed)
    else:
        n = asked
        if allowed is not None:  # SIFT keeps its best before its mask: ask it for all;
            # ORB shares its budget among its levels' masked areas: ask for it there
            share = max(float(np.count_nonzero(allowed)) / allowed.size, 1e-3)
            n = min(int(np.ceil(asked / share)), MAX_FEATURES) if config.detector == "orb" else 0
        kps, desc = _detector(config, n).detectAndCompute(gray, allowed)
        if not kps or desc is None:
            return Features(np.zeros((0, 2)), np.zeros((0, d), dtype=dtype), config.detector)
        if config.detector == "rootsift":
            desc = root_sift(desc)
        # OpenCV puts keypoint centres at integer + 0 for pixel centres; ours are at i + 0.5.
        px = np.array([kp.pt for kp in kps], dtype=np.float64) + 0.5
        response = np.array([kp.response for kp in kps])
    if len(px) == 0:
        return Features(np.zeros((0, 2)), np.zeros((0, d), dtype=dtype), config.detector)
    if shrink is not None:
        px /= shrink
    if wrap:
        px[:, 0] -= margin
        keep = (px[:, 0] >= 0.0) & (px[:, 0] < w)
        px, desc, response = px[keep], desc[keep], response[keep]
        px[:, 0] = np.mod(px[:, 0], w)
    order = np.argsort(-response, kind="stable")[: config.max_features]
    return Features(px[order], np.ascontiguousarray(desc[order], dtype=dtype), config.detector)


def root_sift(descriptors: NDArray[np.generic]) -> NDArray[np.float32]:
    """RootSIFT ``(N, 128)`` float32 of SIFT descriptors: each row L1-normalised, then
    square-rooted (unit L2 rows)."""
    d = np.abs(np.asarray(descriptors, dtype=np.float32))
    d /= np.maximum(d.sum(axis=1, keepdims=True), 1e-12)
    return np.sqrt(d)


def descriptor_distances(a: NDArray[np.generic], b: NDArray[np.generic]) -> NDArray[np.generic]:
    """All distances ``(N, M)`` between descriptor rows.

    Hamming distances as uint16 for uint8 (binary) descriptors, L2 distances as
    float32 for float descriptors.
    """
    if a.shape[0] == 0 or b.shape[0] == 0:
        kind = np.uint16 if a.dtype == np.uint8 else np.float32
        return np.zeros((a.shape[0], b.shape[0]), dtype=kind)
    return np.concatenate([d for _, d in _distance_blocks(a, b)], axis=0)


_BLOCK_CELLS = 1 << 18  # distances per block of rows: a block stays in the L2 cache


def _distance_blocks(
    a: NDArray[np.generic], b: NDArray[np.generic]
) -> Iterator[tuple[int, NDArray[np.generic]]]:
    """``(first row, distances (R, M))`` for consecutive blocks of rows of ``a``.

    Working through blocks that fit in the cache is what makes the brute-force matcher
    fast: a whole 4000 x 4000 matrix is walked three times in memory that is slow to
    reach (:func:`match_features`).
    """
    n, m = a.shape[0], b.shape[0]
    rows = max(1, _BLOCK_CELLS // m)
    if a.dtype == np.uint8:
        if a.shape[1] % 8 == 0:  # 64 bits at a time
            a, b = np.ascontiguousarray(a).view(np.uint64), np.ascontiguousarray(b).view(np.uint64)
        tmp = np.empty((min(rows, n), m), dtype=a.dtype)
        for s in range(0, n, rows):
            e = min(n, s + rows)
            t = tmp[: e - s]
            d = np.zeros((e - s, m), dtype=np.uint16)
            for k in range(a.shape[1]):  # one column at a time keeps memory at R x M
                np.bitwise_xor(a[s:e, None, k], b[None, :, k], out=t)
                d += np.bitwise_count(t)
            yield s, d
        return
    a32, b32 = a.astype(np.float32, copy=False), b.astype(np.float32, copy=False)
    na, nb = (a32 * a32).sum(axis=1), (b32 * b32).sum(axis=1)
    for s in range(0, n, rows):
        e = min(n, s + rows)
        sq = na[s:e, None] + nb[None, :] - 2.0 * (a32[s:e] @ b32.T)
        yield s, np.sqrt(np.maximum(sq, 0.0, out=sq), out=sq)


def _nearest_by_dot(
    a: NDArray[np.float32],
    b: NDArray[np.float32],
    mutual: bool,
    product: Callable[[int, int], NDArray[np.generic]] | None = None,
    threads: int = 1,
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Nearest rows of ``b`` for unit rows of ``a`` by the largest dot product, and which
    pairs are mutual (``b``'s nearest row of ``a`` is the same; ties: the lowest index).

    Dot products order like the L2 distances (``|a - b|^2 = 2 - 2 a.b``). One float32
    product per block of rows, ``argmax`` along its rows; of the columns only each
    block's maxima and how many rows reach them (a column ``argmax`` is the slow pass):
    a row is mutual where it alone reaches its column's maximum in the first block that
    does. A tie there (equal descriptors) has that block made again to find its first row.
    ``product(s, e)`` gives rows ``s:e`` of another product that orders alike (the int8
    one of :func:`topo_nav.vision.xfeat.int8_products`). The blocks are independent:
    ``threads`` share them out (:func:`~topo_nav.vision.parallel.split_map`).
    """
    n, m = a.shape[0], b.shape[0]
    rows = max(1, _BLOCK_CELLS // m)  # BLAS rounds by the block: keep the partition
    floats = product is None  # then each thread makes its products in a buffer of its own
    if product is None:
        product = lambda s, e: np.matmul(a[s:e], b.T)  # noqa: E731
    best, value = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.float64)  # exact either way

    def blocks(starts: Sequence[int]) -> list[tuple[NDArray[np.float32], NDArray[np.intp]]]:
        out = []
        buf = np.empty((min(rows, n), m), dtype=np.float32) if floats else None
        for s in starts:
            e = min(n, s + rows)
            d = product(s, e) if buf is None else np.matmul(a[s:e], b.T, out=buf[: e - s])
            j = np.argmax(d, axis=1)
            best[s:e], value[s:e] = j, d[np.arange(e - s), j]
            if mutual:
                top = d.max(axis=0)
                # rows reaching a column's maximum, counted only where one of the block's
                # rows does with its best match: the only columns a mutual row can have
                # (ties are rare in float32 but common among int8 products, and a count
                # of every column was then the slow pass)
                count = np.ones(m, np.intp)
                cols = np.unique(j[value[s:e] == top[j]])
                count[cols] = np.count_nonzero(d[:, cols] == top[cols], axis=0)
                out.append((top, count))
        return out

    found = split_map(blocks, range(0, n, rows), threads)
    if not mutual:
        return best, np.ones(n, dtype=bool)
    block_max = np.array([top for top, _ in found])  # (blocks, m)
    col_max = block_max.max(axis=0)
    first = np.argmax(block_max == col_max, axis=0)  # first block reaching each maximum
    tied = np.array([count for _, count in found])[first, np.arange(m)] > 1
    own = np.arange(n) // rows == first[best]
    keep = (value == col_max[best]) & own
    cols = np.unique(best[keep & tied[best]])  # rare: find each tie's first row exactly
    for blk in np.unique(first[cols]):
        s, js = int(blk) * rows, cols[first[cols] == blk]
        e = min(n, s + rows)
        winner = s + np.argmax(product(s, e)[:, js], axis=0)
        keep[np.isin(best, js) & keep] = False
        keep[winner[best[winner] == js]] = True  # else the first row matches better elsewhere
    return best, keep


def match_features(
    a: Described, b: Described, config: FeatureConfig = FeatureConfig()
) -> NDArray[np.intp]:
    """Index pairs ``(M, 2)``: row ``(i, j)`` matches ``a`` keypoint i to ``b`` keypoint j.

    ``a`` and ``b`` are :class:`Features` or snapshots. Brute force over all pairs
    (Hamming for ORB, L2 for SIFT, RootSIFT and XFeat), Lowe's ratio test with ``config.ratio``
    (skipped when ``b`` holds a single keypoint, which leaves nothing to compare with,
    and when ``ratio`` is 1), and, when ``config.mutual``, only pairs that are each
    other's best match (ties go to the lowest index). Empty inputs give an empty
    ``(0, 2)`` array. Rows are in increasing order of ``i``.

    Exact, in blocks of rows that stay in the cache (``tools/bench_real_pairs.py``,
    section ``matchers``): it measured faster than OpenCV's brute-force matcher and, for
    SIFT, than FLANN's approximate KD-trees, which also lose matches.
    """
    check_same_kind(a, b)
    na, nb = a.descriptors.shape[0], b.descriptors.shape[0]
    if na == 0 or nb == 0:
        return np.zeros((0, 2), dtype=np.intp)
    with blas_threads(1):  # ``config.threads`` share the blocks of rows out instead
        return _match(a, b, config)


def _match(a: Described, b: Described, config: FeatureConfig) -> NDArray[np.intp]:
    """:func:`match_features` of two non-empty views of one family."""
    na, nb = a.descriptors.shape[0], b.descriptors.shape[0]
    ratio = nb >= 2 and config.ratio < 1.0  # no second best is needed without the test
    if not ratio and descriptor_kind(a) == "xfeat":  # unit rows: order, not distance
        a32, b32 = (np.asarray(v.descriptors, dtype=np.float32) for v in (a, b))
        if config.match_precision == "int8":
            from .xfeat import int8_products

            product = int8_products(a32, b32)
            best, keep = _nearest_by_dot(a32, b32, config.mutual, product, config.threads)
        else:
            best, keep = _nearest_by_dot(a32, b32, config.mutual, threads=config.threads)
        i = np.flatnonzero(keep)
        return np.stack([i, best[i]], axis=1).astype(np.intp)
    best = np.empty(na, dtype=np.intp)
    d1, d2 = np.empty(na), np.full(na, np.inf)
    col_min: NDArray[np.generic] | None = None
    col_arg = np.zeros(nb, dtype=np.intp)
    for s, d in _distance_blocks(a.descriptors, b.descriptors):
        r = np.arange(d.shape[0])
        j = np.argmin(d, axis=1)
        v = d[r, j]
        best[s : s + len(r)], d1[s : s + len(r)] = j, v
        if ratio:
            d[r, j] = np.inf if d.dtype.kind == "f" else np.iinfo(d.dtype).max
            d2[s : s + len(r)] = d.min(axis=1)
            d[r, j] = v
        if config.mutual:  # the best row of every column so far; earlier rows win ties
            bm, ba = d.min(axis=0), np.argmin(d, axis=0) + s
            if col_min is None:
                col_min, col_arg = bm, ba
            else:
                better = bm < col_min
                col_min, col_arg = np.where(better, bm, col_min), np.where(better, ba, col_arg)
    keep = np.ones(na, dtype=bool)
    if ratio:
        keep = d1 < config.ratio * d2
    if config.mutual:
        keep &= col_arg[best] == np.arange(na)
    i = np.flatnonzero(keep)
    return np.stack([i, best[i]], axis=1).astype(np.intp)
