"""The views of ``tools/bench_place_house.py``: poses drawn in the ``house`` world's rooms,
their panoramas rendered once into a cache, the true epipolar geometry of two of them, the
crowding of inliers in azimuth, and the holistic comparisons of whole panoramas."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from topo_nav.core.epipolar import essential_from_pose
from topo_nav.mapping.builder import MapBuilderConfig
from topo_nav.mapping.holistic import (
    HolisticConfig,
    panorama_signature,
    thumbnail_descriptor,
    yaw_invariant_difference,
)
from topo_nav.progress import progress
from topo_nav.sim.floorplan import World
from topo_nav.sim.source import CAMERA_HEIGHT_M
from topo_nav.vision.matching import thumbnail

MARGIN_M = 0.45  # poses keep this far from a room's walls


@dataclass(frozen=True)
class View:
    """A rendered panorama: its room and pose ``(x, y, z, yaw)``."""

    room: str
    pose: tuple[float, float, float, float]


def draw_views(
    world: World, rooms: list[str], count: int, rng: np.random.Generator, apart: float = 0.0
) -> list[View]:
    """``count`` views in each of ``rooms`` at random poses and headings (at least
    ``apart`` metres from the others in the room)."""
    out = []
    for name in rooms:
        x0, y0, x1, y1 = next(r for r in world.plan.rooms if r.name == name).bounds
        got: list[np.ndarray] = []
        for _ in range(200 * count):
            if len(got) == count:
                break
            xy = rng.uniform([x0 + MARGIN_M, y0 + MARGIN_M], [x1 - MARGIN_M, y1 - MARGIN_M])
            if all(np.hypot(*(xy - g)) >= apart for g in got):
                got.append(xy)
        for xy in got:
            yaw = float(rng.uniform(-np.pi, np.pi))
            out.append(View(name, (float(xy[0]), float(xy[1]), CAMERA_HEIGHT_M, yaw)))
    return out


def render_cached(world: World, views: list[View], cam, cache: Path, seed: int) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """The views' images (2 grey levels of noise), rendered once into ``cache``."""
    from topo_nav.sim.render import render

    cache.mkdir(parents=True, exist_ok=True)
    images = []
    for k, v in enumerate(progress(views, label="render")):
        key = "_".join(f"{p:.4f}" for p in v.pose)
        path = cache / f"{v.room}_{key}_{seed}.png"
        img = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.exists() else None
        if img is None:
            img = render(world, v.pose, cam, noise_std=2.0, rng=np.random.default_rng([seed, k]))
            tmp = path.with_suffix(".tmp.png")
            cv2.imwrite(str(tmp), img)
            tmp.replace(path)
        images.append(img)
    return images


def true_essential(current: tuple[float, ...], home: tuple[float, ...]) -> np.ndarray:
    """The essential matrix of two level views' true poses ``(x, y, z, yaw)``
    (``core.epipolar``'s convention: ``P_c = R P_h + t``)."""
    R = yaw_matrix(home[3] - current[3])
    t = yaw_matrix(-current[3]) @ (np.asarray(home[:3]) - np.asarray(current[:3]))
    return essential_from_pose(R, t / np.linalg.norm(t))


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def densest_share(bearings: np.ndarray, width_deg: float) -> float:
    """The share of ``bearings`` ``(N, 3)`` within the densest ``width_deg`` of azimuth."""
    if len(bearings) == 0:
        return float("nan")
    az = np.sort(np.degrees(np.arctan2(bearings[:, 1], bearings[:, 0])))
    wrapped = np.concatenate([az, az + 360.0])
    ends = np.searchsorted(wrapped, az + width_deg, side="left")
    return float((ends - np.arange(az.size)).max() / az.size)


#: Holistic comparisons of whole panoramas (``mapping.holistic``) of the thumbnails a map
#: stores (``MapBuilderConfig.thumbnail_width`` wide): ``(name, descriptor, signature?)``.
HOLISTIC = (
    ("yaw-invariant difference, 64 x 32", HolisticConfig(width=64, height=32, patch=0), False),
    ("yaw-invariant difference, 64 x 16, patches of 8", HolisticConfig(width=64, height=16), False),
    ("yaw-invariant difference, 32 x 16, patches of 8", HolisticConfig(), False),
    ("`panorama_signature` (cosine), 32 x 16, patches of 8", HolisticConfig(), True),
)


def holistic_rows(images: list[np.ndarray], rooms: list[str], n_map: int, n_q: int) -> list[list]:  # type: ignore[type-arg]
    """Per holistic ranking: the best node of the right room, the right room among the
    first five, and whether the best difference tells the negatives apart (the largest
    best difference of a query against the smallest of a negative)."""
    out = []
    for name, cfg, signature in HOLISTIC:
        d = descriptors(images, cfg)
        sig = np.stack([panorama_signature(x) for x in d])
        best, top5 = [], 0
        for q in range(n_map, len(images)):
            if signature:
                diff = 1.0 - sig[:n_map] @ sig[q]
            else:
                diff = yaw_invariant_difference(d[q], d[:n_map])[0]
            order = np.argsort(diff, kind="stable")
            best.append((rooms[int(order[0])] == rooms[q], float(diff[order[0]])))
            top5 += q < n_map + n_q and rooms[q] in [rooms[int(j)] for j in order[:5]]
        pos, neg = best[:n_q], best[n_q:]
        apart = f"{max(v for _, v in pos):.3f} / {min((v for _, v in neg), default=np.nan):.3f}"
        out.append([name, f"{sum(r for r, _ in pos)} of {n_q}", f"{top5} of {n_q}", apart])
    return out


def descriptors(images: list[np.ndarray], cfg: HolisticConfig) -> np.ndarray:
    """The holistic descriptors ``(n, cfg.size)`` of the thumbnails a map stores of
    ``images`` (``MapBuilderConfig.thumbnail_width`` wide)."""
    width = MapBuilderConfig().thumbnail_width
    return np.stack([thumbnail_descriptor(thumbnail(im, width), cfg) for im in images])


def signatures(images: list[np.ndarray]) -> np.ndarray:
    """The unit `panorama_signature` rows of ``images`` (32 x 16, patches of 8; cosine)."""
    return np.stack([panorama_signature(x) for x in descriptors(images, HolisticConfig())])
