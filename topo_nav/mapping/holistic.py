"""Holistic place descriptors: small, normalised thumbnails of the whole view.

Keypoints are useless on tiny or blurred images and across seasons; the whole image,
shrunk to a few hundred pixels and normalised patch by patch, is not. This is the
image comparison of SeqSLAM (Milford & Wyeth, "SeqSLAM: Visual route-based navigation
for sunny summer days and stormy winter nights", ICRA 2012, §III-A): greyscale, area
down-sampling, then each patch brought to zero mean and unit contrast, and images
compared by the mean absolute difference of their pixels (SAD).

For panoramas the heading of the robot is a circular shift of the image columns, so
:func:`yaw_invariant_difference` compares two descriptors at every column shift at
once (a circular cross-correlation by FFT) and returns the best shift too: the
relative yaw, as BearNav aligns panoramas by their columns (Krajník et al., "Navigation
without localisation", J. Intell. Robot. Syst. 2017). :func:`panorama_signature` is a
shift-invariant summary (magnitudes of each row's Fourier series) for a quick first pass.

A learned alternative (``kind="xfeat"``): XFeat's dense 64-d descriptor map (a network
trained on real photographs, :func:`topo_nav.vision.xfeat.dense_xfeat`) of the view
resized to eight times the descriptor grid, each cell's unit vector kept outside the
masks, compared by cosine.

Everything here is pure numpy on arrays (the ``xfeat`` kind runs the shipped ONNX model);
images are BGR ``uint8`` ``(h, w, 3)`` or grey ``(h, w)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..vision.xfeat import XFEAT_DIM, dense_xfeat

METRICS = ("sad", "cosine")
KINDS = ("thumbnail", "xfeat")
XFEAT_CELL = 8  # pixels of the network's input a cell of XFeat's descriptor map covers
NORMALISATIONS = ("zscore", "rank")
EPS = 1e-6
Rect = tuple[float, float, float, float]

#: The lower half of a forward view: the ground, whose look changes most with the season.
LOWER_HALF: Rect = (0.0, 0.5, 1.0, 1.0)
#: The Nordland broadcaster's logo, top right, as a fraction of the image (x0, y0, x1, y1).
NORDLAND_LOGO: Rect = (0.86, 0.03, 0.97, 0.16)


@dataclass(frozen=True)
class HolisticConfig:
    """How a view becomes a holistic descriptor.

    Attributes
    ----------
    width, height : int
        Size of the normalised thumbnail, pixels; the descriptor has ``width * height``
        values.
    patch : int
        Side of the square patches normalised to zero mean and unit contrast,
        thumbnail pixels (SeqSLAM's patch normalisation); 0 normalises the whole
        thumbnail at once. It need not divide the sizes: edge patches are smaller.
    mask : tuple of (x0, y0, x1, y1)
        Rectangles to ignore (a logo, the robot's own body), as fractions of the image
        width and height; their pixels are set to 0 in every descriptor.
    metric : {"sad", "cosine"}
        Difference of two descriptors: mean absolute difference of the unmasked
        pixels, or one minus their cosine similarity.
    normalise : {"zscore", "rank"}
        How a patch is normalised: to zero mean and unit standard deviation
        (SeqSLAM's), or each pixel replaced by its rank within the patch and then so
        normalised, which any monotone change of brightness (light, snow's glare,
        a camera's exposure curve) leaves unchanged.
    kind : {"thumbnail", "xfeat"}
        The normalised thumbnail above, or XFeat's dense descriptor map on a
        ``(8 width, 8 height)`` copy of the view: ``width x height`` cells of 64 values
        (masked cells left out; ``patch`` and ``normalise`` unused); needs ``metric``
        ``"cosine"`` and sides that are multiples of 4. It costs one network pass a
        view (about 6 ms at 256 x 128 on one core; the localiser caches the nodes').
    """

    width: int = 32
    height: int = 16
    patch: int = 8
    mask: tuple[Rect, ...] = ()
    metric: str = "sad"
    normalise: str = "zscore"
    kind: str = "thumbnail"

    def __post_init__(self) -> None:
        if self.width < 2 or self.height < 2:
            raise ValueError(f"width and height must be at least 2, got {self.width}x{self.height}")
        if self.patch < 0 or self.patch == 1:
            raise ValueError(f"patch must be 0 or at least 2, got {self.patch}")
        if self.metric not in METRICS:
            raise ValueError(f"metric must be one of {METRICS}, got {self.metric!r}")
        if self.normalise not in NORMALISATIONS:
            raise ValueError(f"normalise must be one of {NORMALISATIONS}, got {self.normalise!r}")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "xfeat" and (self.metric != "cosine" or self.width % 4 or self.height % 4):
            raise ValueError(
                "kind 'xfeat' needs metric 'cosine' and width and height multiples of 4, got "
                f"{self.metric!r}, {self.width}x{self.height}"
            )
        try:  # any sequence of 4-sequences (JSON gives lists) is held as tuples
            mask = tuple(tuple(float(v) for v in r) for r in self.mask)
        except (TypeError, ValueError):
            msg = f"mask must be rectangles (x0, y0, x1, y1), got {self.mask!r}"
            raise ValueError(msg) from None
        object.__setattr__(self, "mask", mask)
        for r in self.mask:
            if len(r) != 4 or not (0 <= r[0] < r[2] <= 1 and 0 <= r[1] < r[3] <= 1):
                raise ValueError(f"mask rectangles must be (x0, y0, x1, y1) in [0, 1], got {r!r}")

    @property
    def size(self) -> int:
        """Length of a descriptor."""
        if self.kind == "xfeat":
            return XFEAT_DIM * int(np.count_nonzero(mask_of(self)))
        return self.width * self.height


def grey_from_bgr(image: NDArray[np.uint8]) -> NDArray[np.float64]:
    """Luma ``(h, w)`` in [0, 255] of a BGR ``(h, w, 3)`` or grey ``(h, w)`` image."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        return img
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must be (h, w), (h, w, 3) or (h, w, 4), got {img.shape}")
    return img[..., 0] * 0.114 + img[..., 1] * 0.587 + img[..., 2] * 0.299


def _area_weights(n_in: int, n_out: int) -> NDArray[np.float64]:
    """``(n_out, n_in)`` matrix averaging the input cells each output cell covers."""
    edges = np.linspace(0.0, n_in, n_out + 1)
    lo, hi = edges[:-1, None], edges[1:, None]
    cells = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, cells + 1) - np.maximum(lo, cells), 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def resize_area(grey: NDArray[np.float64], height: int, width: int) -> NDArray[np.float64]:
    """Area-averaged resampling of ``(h, w)`` to ``(height, width)`` (shrinks or grows)."""
    h, w = grey.shape
    return _area_weights(h, height) @ grey @ _area_weights(w, width).T


def mask_of(config: HolisticConfig) -> NDArray[np.bool_]:
    """``(height, width)`` True where a thumbnail pixel is used (outside every mask)."""
    keep = np.ones((config.height, config.width), dtype=bool)
    for x0, y0, x1, y1 in config.mask:
        c0, c1 = int(np.floor(x0 * config.width)), int(np.ceil(x1 * config.width))
        r0, r1 = int(np.floor(y0 * config.height)), int(np.ceil(y1 * config.height))
        keep[r0:r1, c0:c1] = False
    return keep


def patch_normalise(
    thumb: NDArray[np.float64], patch: int, keep: NDArray[np.bool_], rank: bool = False
) -> NDArray[np.float64]:
    """Each ``patch`` x ``patch`` block of ``thumb`` to zero mean, unit standard deviation.

    Pixels outside ``keep`` take no part and come out 0; a flat patch (a black tunnel
    frame) comes out 0 as well. ``patch=0`` normalises the whole image as one patch.
    With ``rank`` each pixel is first replaced by its rank in the block (ties share
    their mean rank).
    """
    h, w = thumb.shape
    p_r, p_c = (h, w) if patch == 0 else (patch, patch)
    out = np.zeros_like(thumb)
    for r in range(0, h, p_r):
        for c in range(0, w, p_c):
            block, k = thumb[r : r + p_r, c : c + p_c], keep[r : r + p_r, c : c + p_c]
            if k.sum() < 2:
                continue
            v = block[k]
            if rank and v.std() > EPS * 255:
                v = _ranks(v)
            sd = v.std()
            if sd > EPS * 255:
                out[r : r + p_r, c : c + p_c][k] = (v - v.mean()) / sd
    return out


def _ranks(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ranks ``0 .. n-1`` of ``v`` ``(n,)``, ties given their mean rank."""
    ordered = np.sort(v)
    lo = np.searchsorted(ordered, v, side="left")
    hi = np.searchsorted(ordered, v, side="right")
    return 0.5 * (lo + hi - 1).astype(np.float64)


def thumbnail_descriptor(
    image: NDArray[np.uint8], config: HolisticConfig = HolisticConfig()
) -> NDArray[np.float32]:
    """The normalised thumbnail ``(height, width)`` float32 of one image (see the module)."""
    thumb = resize_area(grey_from_bgr(image), config.height, config.width)
    keep = mask_of(config)
    return patch_normalise(thumb, config.patch, keep, config.normalise == "rank").astype(np.float32)


def xfeat_descriptor(
    image: NDArray[np.uint8], config: HolisticConfig, threads: int = 1
) -> NDArray[np.float32]:
    """The ``kind="xfeat"`` descriptor ``(config.size,)`` of one image: XFeat's unit
    64-d cells on a ``(8 width, 8 height)`` copy, masked cells left out, cell by cell."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got dtype {img.dtype}")
    size = (XFEAT_CELL * config.width, XFEAT_CELL * config.height)
    cells = dense_xfeat(cv2.resize(img, size, interpolation=cv2.INTER_LINEAR), threads)
    return np.ascontiguousarray(cells[:, mask_of(config)].T).ravel()


def describe(
    image: NDArray[np.uint8], config: HolisticConfig = HolisticConfig()
) -> NDArray[np.float32]:
    """The holistic descriptor ``(config.size,)`` of one image, of ``config.kind``."""
    if config.kind == "xfeat":
        return xfeat_descriptor(image, config)
    return thumbnail_descriptor(image, config).ravel()


def holistic_descriptors(
    images: list[NDArray[np.uint8]] | NDArray[np.uint8],
    config: HolisticConfig = HolisticConfig(),
) -> NDArray[np.float32]:
    """Descriptors ``(N, config.size)`` float32 of ``N`` images (any sizes)."""
    out = np.zeros((len(images), config.size), dtype=np.float32)
    for i, img in enumerate(images):
        out[i] = describe(img, config)
    return out


def textureless(descriptors: NDArray[np.floating]) -> NDArray[np.bool_]:
    """``(N,)`` True for a descriptor ``(N, D)`` that is all zero: a view without texture
    (a black tunnel frame, every patch flat), which says nothing about where it is."""
    return ~np.any(np.atleast_2d(descriptors) != 0, axis=1)


def difference_matrix(
    queries: NDArray[np.floating],
    references: NDArray[np.floating],
    metric: str = "sad",
    keep: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """Differences ``(Q, N)`` between descriptors ``(Q, D)`` and ``(N, D)``; 0 is identical.

    ``"sad"`` is the mean absolute difference over the ``keep`` pixels (all when None);
    ``"cosine"`` is one minus the cosine similarity (1 against an all-zero descriptor).
    """
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    q = np.atleast_2d(np.asarray(queries, dtype=np.float32))
    r = np.atleast_2d(np.asarray(references, dtype=np.float32))
    if q.shape[1] != r.shape[1]:
        raise ValueError(f"descriptor lengths differ: queries {q.shape}, references {r.shape}")
    if metric == "cosine":
        qn = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), EPS)
        rn = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), EPS)
        return (1.0 - qn @ rn.T).astype(np.float64)
    used = q.shape[1] if keep is None else max(int(np.count_nonzero(keep)), 1)
    out = np.empty((q.shape[0], r.shape[0]), dtype=np.float64)
    block = max(1, 4_000_000 // max(r.size, 1))
    for s in range(0, q.shape[0], block):
        out[s : s + block] = np.abs(q[s : s + block, None, :] - r[None]).sum(axis=2)
    return out / used


def yaw_invariant_difference(
    query: NDArray[np.floating], references: NDArray[np.floating]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Cosine difference at the best circular column shift, for panoramas.

    Parameters
    ----------
    query : ndarray, shape (h, w)
        A normalised thumbnail of a 360-degree panorama (columns = azimuth).
    references : ndarray, shape (N, h, w)
        Thumbnails of the map's panoramas, same size.

    Returns
    -------
    difference : ndarray, shape (N,)
        ``1 - max_s cos(query, roll(reference, s))`` over all ``w`` column shifts.
    shift : ndarray, shape (N,), int
        The best ``s``: ``np.roll(reference, s, axis=1)`` lines up with the query, so
        the query's heading is the reference's turned by ``-2 pi s / w`` (columns
        counted in the image's azimuth direction).
    """
    q = np.asarray(query, dtype=np.float64)
    r = np.asarray(references, dtype=np.float64)
    if r.ndim != 3 or r.shape[1:] != q.shape:
        raise ValueError(f"references must be (N, {q.shape[0]}, {q.shape[1]}), got {r.shape}")
    w = q.shape[1]
    # corr[n, s] = sum_{y, x} q[y, x] * r[n, y, x - s]: one FFT per row, summed over rows.
    spec = np.fft.rfft(q, axis=1)[None] * np.conj(np.fft.rfft(r, axis=2))
    corr = np.fft.irfft(spec.sum(axis=1), n=w, axis=1)
    norm = np.maximum(np.linalg.norm(q) * np.linalg.norm(r.reshape(len(r), -1), axis=1), EPS)
    best = np.argmax(corr, axis=1)
    return 1.0 - corr[np.arange(len(r)), best] / norm, best.astype(np.int64)


def panorama_signature(thumb: NDArray[np.floating], harmonics: int = 8) -> NDArray[np.float64]:
    """A heading-invariant unit vector of a panorama thumbnail ``(h, w)``.

    The magnitudes of the first ``harmonics`` Fourier coefficients of each row (a
    circular column shift changes only their phases), ``(h * harmonics,)``; compare
    signatures by cosine. Coarser than :func:`yaw_invariant_difference`, which
    should re-rank its best candidates.
    """
    t = np.asarray(thumb, dtype=np.float64)
    if t.ndim != 2 or not 1 <= harmonics <= t.shape[1] // 2 + 1:
        raise ValueError(f"need a (h, w) thumbnail and 1 <= harmonics <= w/2 + 1, got {t.shape}")
    mag = np.abs(np.fft.rfft(t, axis=1))[:, :harmonics].ravel()
    return mag / max(float(np.linalg.norm(mag)), EPS)


#: Named settings: ``"plain"`` uses the whole view; ``"skyline"`` ignores the ground
#: (a forward camera across seasons); ``"nordland"`` also the logo of those frames, on
#: XFeat's learned cells (32 x 16, from 256 x 128), a network trained on real
#: photographs: alone, a winter frame finds its summer frame 47.1% / 55.9% of the time
#: on our two parts of Nordland against the thumbnail's 37.4% / 42.8%
#: (``tools/bench_place.py``), and given the same filters the fold-wise choice of
#: ``tools/bench_place_folds.py`` picks them (worst choosing fold 89.6% against 89.9%, a
#: tie within its 0.5%, won on right answers in the map at its own threshold, 97.1%
#: against 93.7%); ``"nordland-xfeat"`` is the same (its name before 2026-12-22);
#: ``"nordland-thumbnail"`` the same masks on the SeqSLAM thumbnail (``"nordland"``
#: until 2026-12-22), which needs no network. One for each of
#: :data:`~topo_nav.mapping.holistic_names.PRESET_NAMES`, in its order.
_NORDLAND_CELLS = HolisticConfig(mask=(LOWER_HALF, NORDLAND_LOGO), metric="cosine", kind="xfeat")
PRESETS: dict[str, HolisticConfig] = {
    "plain": HolisticConfig(),
    "skyline": HolisticConfig(mask=(LOWER_HALF,)),
    "nordland": _NORDLAND_CELLS,
    "nordland-xfeat": _NORDLAND_CELLS,
    "nordland-thumbnail": HolisticConfig(mask=(LOWER_HALF, NORDLAND_LOGO)),
}
