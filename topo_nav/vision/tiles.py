"""Perspective tiles of panoramas and fisheyes: detect features where the image is not bent.

An equirectangular panorama stretches the scene near the poles and a fisheye squeezes
it near its rim, so corner detectors and descriptors, made for perspective images,
find fewer repeatable features there. :func:`tiled_features` resamples the image with
``cv2.remap`` into a ring of pinhole tiles looking out horizontally (cube-map style
faces, each wider than its share of the ring so that neighbours overlap by more than
the detector's border), detects on
each tile, maps every keypoint back through the tile's pinhole model and the source
camera (:mod:`topo_nav.vision.camera`) to a body-frame bearing and a source pixel, and
keeps a keypoint only when its bearing lies in its own tile's azimuth sector: the
overlap gives features near a sector border their full neighbourhood, the sector rule
keeps each one once, and no seam is left in the detection. Tiles are independent, so
with ``FeatureConfig.threads`` above 1 they are resampled and detected side by side
(:mod:`topo_nav.vision.parallel`): the same features as on one thread.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from .camera import BODY_FROM_OPTICAL, PIXEL_CENTRE, Camera, Equirectangular, check_image
from .features import DESCRIPTOR_DTYPE, DESCRIPTOR_SIZE, FeatureConfig, Features, extract_features
from .mask import Rectangle, keep_pixels
from .parallel import split_map

MIN_TILE_SCALE, MAX_TILE_SCALE = 0.1, 4.0  # bounds of TileConfig.scale
RIM_MARGIN_PX = 8
"""Tile pixels within this many of where the source's field ends keep no keypoint: there
the field's own edge (a fisheye's image circle) makes corners that stay put in the image
as the camera moves. On rendered fisheye views of the plain-walled ``house`` they were
52-68% of the inliers at 1280 x 960 and 2560 x 1920, and called views 0.6 m apart "at
home". One XFeat cell: on a plain disk in black (``tests/test_tiles.py``) RootSIFT's and
ORB's rim corners lie within 4 pixels of the edge, XFeat's within 6."""


@dataclass(frozen=True)
class TileConfig:
    """A ring of pinhole tiles around the body's vertical axis.

    Attributes
    ----------
    count : int
        Tiles; tile k looks along azimuth ``first_azimuth_deg + k spacing_deg``.
    fov_deg : float
        Horizontal (and vertical) field of view of a tile, degrees; more than
        ``spacing_deg`` makes neighbours overlap. The overlap must be wider than the
        detector's border (ORB skips 31 pixels at each pyramid level's edge), or the
        sector borders go without features: 120 degrees for four tiles leaves 15
        degrees, about 120 pixels of a 1024-pixel-wide panorama.
    first_azimuth_deg : float
        Azimuth of the first tile (0 = straight ahead, positive to the left).
    spacing_deg : float or None
        Azimuth step between tiles; None spreads them around the full circle
        (``360 / count``), as a panorama needs. A fisheye uses a partial fan.
    scale : float
        Tile focal length relative to the source's central resolution (pixels per
        radian on the horizon): 1 keeps the panorama's detail, less is faster.
    """

    count: int = 4
    fov_deg: float = 120.0
    first_azimuth_deg: float = 0.0
    scale: float = 1.0
    spacing_deg: float | None = None

    def __post_init__(self) -> None:
        if int(self.count) != self.count or not 1 <= self.count <= 32:
            raise ValueError(f"tile count must be an integer in [1, 32], got {self.count!r}")
        if not 10.0 <= self.fov_deg <= 150.0:
            raise ValueError(f"tile fov_deg must lie in [10, 150], got {self.fov_deg!r}")
        if self.spacing_deg is not None and not 0.0 < self.spacing_deg <= 180.0:
            raise ValueError(f"spacing_deg must lie in (0, 180], got {self.spacing_deg!r}")
        if self.count > 1 and self.fov_deg < self.step_deg:
            raise ValueError(
                f"tiles {self.step_deg:g} deg apart with a {self.fov_deg:g} deg field "
                "leave gaps between them: raise fov_deg or the count"
            )
        if not np.isfinite(self.first_azimuth_deg):
            raise ValueError(f"first_azimuth_deg must be finite, got {self.first_azimuth_deg!r}")
        if not MIN_TILE_SCALE <= self.scale <= MAX_TILE_SCALE:
            raise ValueError(
                f"tile scale must lie in [{MIN_TILE_SCALE:g}, {MAX_TILE_SCALE:g}], "
                f"got {self.scale!r}"
            )

    @property
    def step_deg(self) -> float:
        """Azimuth between neighbouring tiles, degrees."""
        return 360.0 / self.count if self.spacing_deg is None else float(self.spacing_deg)


def pixels_per_radian(camera: Camera) -> float:
    """The source camera's resolution at its image centre, pixels per radian."""
    if isinstance(camera, Equirectangular):
        return camera.width / (2.0 * math.pi)
    return float(camera.K[0, 0])  # pinhole and equidistant fisheye: f px per radian on axis


def central_pixel_rad(camera: Camera, tiles: TileConfig | None = None) -> float:
    """The angle, radians, one pixel spans at the centre of the views features are
    found in: the tiles of ``tiles``, or ``camera``'s image untiled."""
    if tiles is not None:
        return 1.0 / _size_and_focal(camera, tiles)[1]
    cx, cy = camera.width / 2.0, camera.height / 2.0
    b = camera.bearings_from_pixels(np.array([[cx, cy], [cx + 1.0, cy]]))
    return math.acos(min(1.0, float(b[0] @ b[1])))


FISHEYE_FAN = TileConfig(count=3, fov_deg=80.0, first_azimuth_deg=-50.0, spacing_deg=50.0)
"""Three tiles across a forward fisheye (azimuths -50, 0, 50 degrees)."""


@dataclass(frozen=True, eq=False)
class Tile:
    """One tile: its size, intrinsics, rotation and remap tables.

    ``body_from_tile`` turns the tile's optical-frame rays (x right, y down, z forward)
    into body bearings; ``map_x``, ``map_y`` ``(size, size)`` float32 are the source
    pixel (OpenCV convention) of each tile pixel, for ``cv2.remap``; ``valid`` marks tile
    pixels that see into the source image :data:`RIM_MARGIN_PX` or more from where its
    field ends: where a keypoint is kept.
    """

    size: int
    focal: float
    azimuth: float
    body_from_tile: NDArray[np.float64]
    map_x: NDArray[np.float32]
    map_y: NDArray[np.float32]
    valid: NDArray[np.bool_]

    def bearings(self, px: NDArray[np.float64]) -> NDArray[np.float64]:
        """Body-frame unit bearings ``(N, 3)`` of tile pixels ``(N, 2)`` (centres at i + 0.5)."""
        c = self.size / 2.0
        rays = np.stack(
            [(px[:, 0] - c) / self.focal, (px[:, 1] - c) / self.focal, np.ones(len(px))], axis=1
        )
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return rays @ self.body_from_tile.T


def _yaw(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=8)
def make_tiles(camera: Camera, config: TileConfig = TileConfig()) -> tuple[Tile, ...]:
    """The tiles of ``config`` for ``camera`` with their remap tables (cached per camera)."""
    size, focal = _size_and_focal(camera, config)
    u = np.arange(size) + PIXEL_CENTRE
    uu, vv = np.meshgrid(u, u)
    rays = np.stack(
        [(uu - size / 2.0) / focal, (vv - size / 2.0) / focal, np.ones_like(uu)], axis=-1
    ).reshape(-1, 3)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    tiles = []
    for k in range(config.count):
        az = math.radians(config.first_azimuth_deg + k * config.step_deg)
        body_from_tile = _yaw(az) @ BODY_FROM_OPTICAL
        body = rays @ body_from_tile.T
        src, ok = camera.pixels_from_bearings(body @ camera.body_from_camera)
        mx = (src[:, 0] - PIXEL_CENTRE).reshape(size, size).astype(np.float32)
        my = (src[:, 1] - PIXEL_CENTRE).reshape(size, size).astype(np.float32)
        seen = ok.reshape(size, size)
        mx[~seen], my[~seen] = -1.0, -1.0
        valid = _away_from_rim(seen)
        for a in (mx, my, valid):
            a.setflags(write=False)
        tiles.append(Tile(size, focal, az, body_from_tile, mx, my, valid))
    return tuple(tiles)


def tile_size(camera: Camera, config: TileConfig = TileConfig()) -> int:
    """The side in pixels of every tile of ``config`` for ``camera``, as :func:`make_tiles`
    makes them, without their remap tables (the six full-size tiles of a 5760 x 2880
    panorama take about 4 s to map)."""
    return _size_and_focal(camera, config)[0]


def _size_and_focal(camera: Camera, config: TileConfig) -> tuple[int, float]:
    """Every tile's side in pixels and focal length in pixels per radian: ``config.scale``
    times ``camera``'s resolution, rounded to whole pixels across the tile's field."""
    focal = config.scale * pixels_per_radian(camera)
    half = math.radians(config.fov_deg) / 2.0
    size = max(16, round(2.0 * focal * math.tan(half)))
    return size, size / (2.0 * math.tan(half))


def _away_from_rim(seen: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The pixels of ``seen`` at least :data:`RIM_MARGIN_PX` from any that are not (a
    tile's own border does not count: the detectors keep off it themselves)."""
    if seen.all():
        return seen
    k = 2 * RIM_MARGIN_PX + 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    inner = cv2.erode(seen.astype(np.uint8), disk, borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return inner.astype(bool)


def resample_tile(image: NDArray[np.uint8], tile: Tile) -> NDArray[np.uint8]:
    """The tile's view of ``image`` (bilinear; a panorama wraps around its seam)."""
    return cv2.remap(image, tile.map_x, tile.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def resample_tiles(image: NDArray[np.uint8], tiles: tuple[Tile, ...]) -> list[NDArray[np.uint8]]:
    """Each tile's view of ``image`` (:func:`resample_tile`)."""
    return [resample_tile(image, t) for t in tiles]


def _detect_tiles(
    image: NDArray[np.uint8],
    ring: tuple[Tile, ...],
    config: FeatureConfig,
    threads: int,
    keep: tuple[NDArray[np.bool_] | None, ...],
) -> list[Features]:
    """Each tile's features (``config`` a tile's; ``keep`` each tile's pixels that may hold
    one), on up to ``threads`` threads (:func:`~topo_nav.vision.parallel.split_map`); a
    tile gets ``threads // workers`` of them (XFeat's intra-op threads)."""
    if image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3:
        # cv2.remap's 4-channel path takes 0.4 of the time of its 3-channel one, with the
        # same values in the first three; the grey ignores the fourth
        image = cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)
    workers = max(1, min(int(threads), len(ring)))
    per_tile = replace(config, threads=max(1, int(threads) // workers))

    def detect(run: Sequence[tuple[Tile, NDArray[np.bool_] | None]]) -> list[Features]:
        return [extract_features(resample_tile(image, t), per_tile, keep=k) for t, k in run]

    return split_map(detect, list(zip(ring, keep, strict=True)), workers)


@functools.lru_cache(maxsize=8)
def _tile_keep(
    camera: Camera, config: TileConfig, rectangles: tuple[Rectangle, ...]
) -> tuple[NDArray[np.bool_] | None, ...]:
    """Each tile's pixels that see the source outside the mask ``rectangles`` (cached)."""
    out = []
    for t in make_tiles(camera, config):
        src = np.stack([t.map_x, t.map_y], axis=-1).astype(np.float64) + PIXEL_CENTRE
        k = keep_pixels(src, camera.width, camera.height, rectangles)
        if k is not None:
            k.setflags(write=False)
        out.append(k)
    return tuple(out)


def tiled_features(
    image: NDArray[np.uint8],
    camera: Camera,
    features: FeatureConfig | None = None,
    tiles: TileConfig | None = None,
    mask_rectangles: tuple[Rectangle, ...] = (),
) -> tuple[Features, NDArray[np.float64]]:
    """Features detected on perspective tiles of ``image``, and their body bearings ``(N, 3)``.

    ``features`` defaults to ``FeatureConfig()``, ``tiles`` to ``TileConfig()`` (the
    panorama ring). ``features.max_features`` is the budget of the whole image, shared
    equally among the tiles, and ``features.threads`` detect tiles side by side
    (:func:`_detect_tiles`). Keypoints are in source-image pixels (centres at
    i + 0.5), strongest (per tile) first; each appears once (the sector rule of this
    module's docstring); a tile's keypoints outside the source's field are dropped, and
    none is detected where a tile sees the source in ``mask_rectangles``
    (:mod:`~topo_nav.vision.mask`, the robot itself).
    """
    check_image(camera, image)
    features = FeatureConfig() if features is None else features
    tiles = TileConfig() if tiles is None else tiles
    ring = make_tiles(camera, tiles)
    per_tile = replace(features, max_features=max(1, math.ceil(features.max_features / len(ring))))
    px_out, desc_out, bear_out = [], [], []
    keep = _tile_keep(camera, tiles, mask_rectangles)
    found = _detect_tiles(image, ring, per_tile, features.threads, keep)
    for k, (tile, f) in enumerate(zip(ring, found, strict=True)):
        if len(f) == 0:
            continue
        ij = np.clip(f.keypoints_px.astype(int), 0, tile.size - 1)
        b = tile.bearings(f.keypoints_px)
        own = (tile_of_bearings(b, tiles) == k) & tile.valid[ij[:, 1], ij[:, 0]]
        if not own.any():
            continue
        b = b[own]
        src, ok = camera.pixels_from_bearings(b @ camera.body_from_camera)
        px_out.append(src[ok])
        desc_out.append(f.descriptors[own][ok])
        bear_out.append(b[ok])
    if not px_out:
        d = DESCRIPTOR_SIZE[features.detector]
        empty = np.zeros((0, d), dtype=DESCRIPTOR_DTYPE[features.detector])
        return Features(np.zeros((0, 2)), empty, features.detector), np.zeros((0, 3))
    feats = Features(
        np.concatenate(px_out), np.ascontiguousarray(np.concatenate(desc_out)), features.detector
    )
    return feats, np.concatenate(bear_out)


def tile_of_bearings(bearings: NDArray[np.float64], config: TileConfig) -> NDArray[np.intp]:
    """The tile ``(N,)`` of ``config`` whose azimuth sector holds each body bearing ``(N, 3)``.

    The sector rule of :func:`tiled_features`: a bearing belongs to the tile whose axis is
    nearest in azimuth, so a tiled view's features fall back into the tiles they were
    detected on (its features are stored tile by tile, strongest first in each).
    """
    b = np.asarray(bearings, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 3:
        raise ValueError(f"bearings must have shape (N, 3), got {b.shape}")
    az = np.radians(config.first_azimuth_deg + np.arange(config.count) * config.step_deg)
    return np.argmax(b[:, :2] @ np.stack([np.cos(az), np.sin(az)]), axis=1).astype(np.intp)
