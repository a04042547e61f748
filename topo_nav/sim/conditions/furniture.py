"""``moved-furniture``: boxes, chairs and cabinets away from the taught paths, and one
wall per room whose fixtures were rearranged."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike

from .. import textures
from ..floorplan import World
from ..plan import Segment
from ..render import texture_key
from .occluders import OCC_PPM, Box, pyramid

CLEARANCE_M = 0.5  # furniture keeps this far from the taught paths


_FURNITURE = (  # kind, half x range, half y range, height range, materials
    ("box", (0.15, 0.3), (0.15, 0.3), (0.3, 0.6), ("planks", "concrete")),
    ("chair", (0.22, 0.25), (0.22, 0.25), (0.8, 1.0), ("wood", "carpet")),
    ("cabinet", (0.35, 0.6), (0.2, 0.3), (1.2, 2.0), ("wood", "paint", "wallpaper")),
)


def _box_texture(rng: np.random.Generator, mats, width_m: float, height_m: float):
    w, h = max(4, round(width_m * OCC_PPM)), max(4, round(height_m * OCC_PPM))
    img = textures.material(str(rng.choice(mats)), (h, w), rng, OCC_PPM)
    for _ in range(int(rng.integers(2, 6))):  # labels, handles, panels: corners to match
        x, y = int(rng.integers(0, w - 3)), int(rng.integers(0, h - 3))
        bw, bh = int(rng.integers(6, 30)), int(rng.integers(4, 20))
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        cv2.rectangle(img, (x, y), (x + bw, y + bh), colour, -1 if rng.random() < 0.6 else 2)
    for edge in (np.s_[:3], np.s_[-3:], np.s_[:, :3]):  # dark edges
        img[edge] = img[edge] // 2
    return np.ascontiguousarray(img[:, :, ::-1])  # materials are RGB


def furnish(
    world: World, rng: np.random.Generator, keep_clear: ArrayLike, per_room: int = 3
) -> list[Box]:
    """Up to ``per_room`` boxes, chairs and cabinets in each room of ``world``.

    Each stands inside its room, at least :data:`CLEARANCE_M` from every point of
    ``keep_clear`` ``(N, 2)`` (the taught paths, densely sampled) and clear of the other
    furniture; a room with no such place gets fewer.
    """
    clear = np.asarray(keep_clear, dtype=np.float64).reshape(-1, 2)
    h = world.plan.wall_thickness / 2.0 + 0.02
    boxes: list[Box] = []
    for room in world.plan.rooms:
        x0, y0, x1, y1 = room.bounds
        placed = 0
        for _ in range(200):
            if placed >= per_room:
                break
            _, hx_r, hy_r, z_r, mats = _FURNITURE[int(rng.integers(len(_FURNITURE)))]
            half = (float(rng.uniform(*hx_r)), float(rng.uniform(*hy_r)))
            yaw = float(rng.choice([0.0, np.pi / 2])) + float(rng.normal(0.0, 0.15))
            r = float(np.hypot(*half))
            if x1 - x0 <= 2 * (r + h) or y1 - y0 <= 2 * (r + h):
                continue
            centre = (float(rng.uniform(x0 + h + r, x1 - h - r)),
                      float(rng.uniform(y0 + h + r, y1 - h - r)))  # fmt: skip
            height = float(rng.uniform(*z_r))
            box = Box(centre, half, yaw, height, ())
            if len(clear) and box.distance(clear).min() < CLEARANCE_M:
                continue
            if any(b.distance(box.footprint()).min() < 0.1 for b in boxes):
                continue
            if any(box.distance(b.footprint()).min() < 0.1 for b in boxes):
                continue
            tex = _box_texture(rng, mats, 4 * (half[0] + half[1]), height)
            boxes.append(Box(centre, half, yaw, height, pyramid(tex)))
            placed += 1
    return boxes


def rearrange_walls(world: World, rng: np.random.Generator) -> World:
    """``world`` with one wall face per room drawn with its fixtures rearranged."""
    mats = textures.room_materials([r.name for r in world.plan.rooms], world.seed)
    cache = {k: v for k, v in world.cache.items() if k.startswith(("wall_tex:", "planes:"))}
    for room in world.plan.rooms:
        faces = [s for s in world.segments if s.kind == "wall" and s.owner == room.name]
        faces = [s for s in faces if s.length > 1.0] or faces
        if not faces:
            continue
        seg = faces[int(rng.integers(len(faces)))]
        seed = int(rng.integers(2**31))
        cache[texture_key(seg)] = textures.wall_texture(
            seg.length, world.wall_height, mats[room.name], seed
        )
    return World(
        plan=world.plan,
        closed_doors=world.closed_doors,
        seed=world.seed,
        segments=world.segments,
        walls_xy=world.walls_xy,
        cache=cache,
    )


def with_obstacles(world: World, boxes: list[Box]) -> World:
    """``world`` with the boxes' footprints as wall segments (for motion, not rendering)."""
    extra = []
    for b in boxes:
        c = b.footprint()
        extra += [
            Segment(tuple(c[i]), tuple(c[(i + 1) % 4]), "wall", "furniture") for i in range(4)
        ]
    segs = tuple(world.segments) + tuple(extra)
    xy = np.array([[s.a, s.b] for s in segs], dtype=np.float64).reshape(-1, 2, 2)
    return World(world.plan, world.closed_doors, world.seed, segs, xy, world.cache)
