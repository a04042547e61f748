"""``people``: textured cylinders walking to and fro across every room."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .. import textures
from ..floorplan import World
from .occluders import OCC_PPM, Walker, pyramid


def _person_texture(rng: np.random.Generator, radius: float, height: float) -> NDArray[np.uint8]:
    w, h = max(8, round(2 * np.pi * radius * OCC_PPM)), round(height * OCC_PPM)
    img = np.zeros((h, w, 3), np.uint8)
    waist, neck = int(h * 0.53), int(h * 0.14)
    img[:] = rng.integers(40, 220, 3)  # trousers
    shirt = rng.integers(0, 256, 3)
    img[neck:waist] = shirt
    if rng.random() < 0.6:  # stripes or checks
        other = rng.integers(0, 256, 3)
        step = int(rng.integers(6, 14))
        for y in range(neck, waist, 2 * step):
            img[y : y + step, :] = other
        if rng.random() < 0.5:
            for x in range(0, w, 2 * step):
                img[neck:waist, x : x + step] = (img[neck:waist, x : x + step] * 0.6).astype(
                    np.uint8
                )
    skin = rng.integers(90, 230) * np.array([0.75, 0.85, 1.0])
    img[:neck] = skin.astype(np.uint8)
    img[: neck // 3] = rng.integers(10, 120, 3)  # hair
    img[neck // 2 : neck * 2 // 3, w // 8 : w // 8 + 4] = 30  # eyes at the front (u = 0)
    img[neck // 2 : neck * 2 // 3, w - w // 8 - 4 : w - w // 8] = 30
    img[h - 6 :] = rng.integers(0, 80)  # shoes
    shade = 1.0 + 0.1 * textures.fbm((h, w), 12.0, rng, 3)
    return np.clip(img * shade[..., None], 0, 255).astype(np.uint8)


def crowd(world: World, rng: np.random.Generator, per_room: float = 1.2) -> list[Walker]:
    """People walking across the rooms of ``world``: about ``per_room`` per room (at least
    one each), on straight lines through the room, at 0.6-1.3 m/s."""
    people = []
    for room in world.plan.rooms:
        x0, y0, x1, y1 = room.bounds
        m = 0.45
        if x1 - x0 < 2 * m + 0.2 or y1 - y0 < 2 * m + 0.2:
            continue
        for _ in range(max(1, int(rng.poisson(per_room)))):
            for _ in range(50):
                a = (rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m))
                b = (rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m))
                if math.dist(a, b) > 0.5 * max(x1 - x0, y1 - y0):
                    break
            radius, height = float(rng.uniform(0.18, 0.25)), float(rng.uniform(1.55, 1.9))
            people.append(
                Walker(
                    (float(a[0]), float(a[1])),
                    (float(b[0]), float(b[1])),
                    float(rng.uniform(0.6, 1.3)),
                    float(rng.uniform(0.0, 2.0 * math.dist(a, b))),
                    radius,
                    height,
                    pyramid(_person_texture(rng, radius, height)),
                )
            )
    return people
