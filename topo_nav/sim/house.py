"""The ``house`` world: a furnished home's plain painted walls and ceilings, a stand-in
for real panoramas of a house.

The other rendered worlds are textured everywhere (brick, tiles, wallpaper, shelves of
books), which suits a feature detector at any image size; real homes are not. Here a
wall is one flat coat of paint with shading so soft that a detector finds nothing in it,
broken only where a home has something on it: now and then a framed picture, a low
piece of furniture, a window, and the small, faint things (sockets, light switches, a
white skirting board). Ceilings are plain white with one lamp a room; floors are pale
boards or large tiles with thin joints. Use it to check that a change still works where
features are scarce (the equirectangular defaults refuse most pairs here at
2048 x 1024), never to choose a default: it is drawn, not photographed.

Layout (metres; x east, y north)::

    +-----------------+----------------+
    | living          = kitchen        |   = door living_kitchen
    +---||------------+------||--------+
    | hall                             |
    +---||------------+------||--------+
    | bedroom         | study          |
    +-----------------+----------------+

Living room and kitchen open onto each other and both onto the hall: one loop. The
teach route runs from the living room through the kitchen, the hall, the study and the
bedroom, and back.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from . import textures
from .plan import Door, FloorPlan, Room, Segment, route_waypoints

Image = NDArray[np.uint8]
#: Chance per metre of wall of each kind of thing on it.
PICTURE_PER_M = 0.06
FURNITURE_PER_M = 0.05
WINDOW_PER_M = 0.03
SOCKET_PER_M = 0.15


def _paint(
    shape: tuple[int, int], rng: np.random.Generator, ppm: int, colour: np.random.Generator
) -> Image:
    """A flat coat of pale paint (its colour drawn from ``colour``: one a room) with
    shading too soft for a detector."""
    base = 0.25 * colour.integers(150, 230, 3) + 0.75 * 232
    n = textures.fbm(shape, 80 * ppm / 100.0, rng, 2)
    f = 1.0 + 0.03 * (n - 0.5) * 2.0
    return np.clip(base[None, None] * f[..., None], 0, 255).astype(np.uint8)


def _frame(img: Image, x: int, y: int, w: int, h: int, rng: np.random.Generator, m: float):
    """A framed picture: a thin dark frame, a pale mount and a soft two-tone print."""
    cv2.rectangle(img, (x, y), (x + w, y + h), tuple(int(v) for v in rng.integers(30, 90, 3)), -1)
    b = max(2, int(3 * m))
    mount = int(rng.integers(8, 14) * m)
    cv2.rectangle(img, (x + b, y + b), (x + w - b, y + h - b), (236, 234, 228), -1)
    x0, y0, x1, y1 = x + mount, y + mount, x + w - mount, y + h - mount
    if x1 - x0 > 4 and y1 - y0 > 4:
        n = textures.fbm((y1 - y0, x1 - x0), max(4.0, (x1 - x0) / 3), rng, 3)
        a, c = rng.integers(60, 220, 3), rng.integers(30, 180, 3)
        img[y0:y1, x0:x1] = (a * n[..., None] + c * (1 - n[..., None])).astype(np.uint8)


def _furniture(img: Image, x: int, w: int, rng: np.random.Generator, m: float) -> None:
    """A low sideboard or chest of drawers against the wall: a body, doors and knobs."""
    h_img = img.shape[0]
    h = int(rng.uniform(0.5, 0.9) * 100 * m)
    top = h_img - h
    body = tuple(int(v) for v in (rng.integers(90, 200) * np.array([1.0, 0.8, 0.6])))
    cv2.rectangle(img, (x, top), (x + w, h_img - 1), body, -1)
    doors = max(1, int(w / (45 * m)))
    for k in range(doors):
        dx0 = x + int(k * w / doors) + int(3 * m)
        dx1 = x + int((k + 1) * w / doors) - int(3 * m)
        shade = tuple(int(0.85 * v) for v in body)
        cv2.rectangle(img, (dx0, top + int(6 * m)), (dx1, h_img - int(8 * m)), shade, 1)
        cv2.circle(img, ((dx0 + dx1) // 2, top + int(20 * m)), max(1, int(2 * m)), (60, 60, 60), -1)


def _window(img: Image, x: int, w: int, rng: np.random.Generator, m: float) -> None:
    """A window at sill height: a white frame, bright sky and a soft far view."""
    h_img = img.shape[0]
    y0, y1 = h_img - int(2.1 * 100 * m), h_img - int(0.9 * 100 * m)
    cv2.rectangle(img, (x, y0), (x + w, y1), (245, 245, 245), -1)
    f = max(2, int(5 * m))
    ih, iw = y1 - y0 - 2 * f, w - 2 * f
    if ih > 4 and iw > 4:
        n = textures.fbm((ih, iw), max(6.0, iw / 5), rng, 3)
        horizon = (np.arange(ih)[:, None] > ih * (0.55 + 0.2 * n)).astype(np.float32)
        sky, land = np.array([250, 240, 215]), rng.integers(70, 150, 3) * np.array([0.7, 1.0, 0.7])
        img[y0 + f : y1 - f, x + f : x + w - f] = (
            sky * (1 - horizon[..., None]) + land * horizon[..., None]
        ).astype(np.uint8)
    cv2.line(img, (x + w // 2, y0), (x + w // 2, y1), (245, 245, 245), f)


def house_wall(seg: Segment, world_seed: int, ppm: int) -> Image:
    """One wall face of the house: paint, a white skirting board, and now and then a
    picture, a piece of furniture, a window, a socket or a light switch."""
    rng = np.random.default_rng(textures.stable_seed(world_seed, "house", seg.owner, seg.a, seg.b))
    cols, rows = max(2, round(seg.length * ppm)), round(HOUSE_HEIGHT * ppm)
    m = ppm / 100.0
    colour = np.random.default_rng(textures.stable_seed(world_seed, "house-paint", seg.owner))
    img = _paint((rows, cols), rng, ppm, colour)
    metres = seg.length
    placed: list[tuple[int, int]] = []

    def free_span(width: int) -> int | None:
        for _ in range(8):
            x = int(rng.integers(0, max(1, cols - width)))
            if all(x + width < a or x > b for a, b in placed):
                placed.append((x, x + width))
                return x
        return None

    for _ in range(int(rng.poisson(WINDOW_PER_M * metres))):
        w = int(rng.uniform(0.8, 1.4) * ppm)
        x = free_span(w) if w < cols else None
        if x is not None:
            _window(img, x, w, rng, m)
    for _ in range(int(rng.poisson(FURNITURE_PER_M * metres))):
        w = int(rng.uniform(0.8, 1.6) * ppm)
        x = free_span(w) if w < cols else None
        if x is not None:
            _furniture(img, x, w, rng, m)
    for _ in range(int(rng.poisson(PICTURE_PER_M * metres))):
        w, h = int(rng.uniform(0.3, 0.8) * ppm), int(rng.uniform(0.3, 0.6) * ppm)
        if w < cols:
            x = int(rng.integers(0, cols - w))
            y = rows - int(rng.uniform(1.4, 1.7) * ppm) - h
            _frame(img, x, max(0, y), w, h, rng, m)
    for _ in range(int(rng.poisson(SOCKET_PER_M * metres))):
        s = int(8 * m)
        x = int(rng.integers(0, max(1, cols - s)))
        y = rows - int((0.3 if rng.random() < 0.7 else 1.1) * ppm)
        cv2.rectangle(img, (x, y), (x + s, y + s), (246, 246, 244), -1)
        cv2.rectangle(img, (x, y), (x + s, y + s), (205, 205, 200), 1)
    skirting = int(0.08 * ppm)
    img[rows - skirting :] = np.maximum(img[rows - skirting :], 236)
    return img


def house_plane(
    rooms: list[tuple[str, tuple[float, float, float, float]]],
    extent: tuple[float, float, float, float],
    seed: int,
    ceiling: bool,
    ppm: int,
) -> Image:
    """The house's floor (pale boards or large tiles) or ceiling (white, one lamp a room);
    the layout of :func:`topo_nav.sim.textures.plane_texture`."""
    x0, y0, x1, y1 = extent
    h, w = int(np.ceil((y1 - y0) * ppm)), int(np.ceil((x1 - x0) * ppm))
    img = np.full((h, w, 3), 235, np.uint8)
    m = ppm / 100.0
    for name, (rx0, ry0, rx1, ry1) in rooms:
        rng = np.random.default_rng(textures.stable_seed(seed, "house", name, ceiling))
        c0, c1 = int((rx0 - x0) * ppm), int(np.ceil((rx1 - x0) * ppm))
        r0, r1 = int((y1 - ry1) * ppm), int(np.ceil((y1 - ry0) * ppm))
        rh, rw = r1 - r0, c1 - c0
        if ceiling:
            tile = _paint((rh, rw), rng, ppm, rng)
            tile[:] = np.maximum(tile, 238)
            centre = (rw // 2, rh // 2)
            cv2.circle(tile, centre, int(18 * m), (252, 250, 240), -1)
            cv2.circle(tile, centre, int(18 * m), (200, 198, 190), max(1, int(m)))
        else:
            tile = _floor((rh, rw), name, rng, m)
        img[r0:r1, c0:c1] = tile
    return img


def _floor(shape: tuple[int, int], name: str, rng: np.random.Generator, m: float) -> Image:
    """Large pale tiles in the kitchen, pale boards with faint joints elsewhere."""
    rh, rw = shape
    if name == "kitchen":
        tile = np.full((rh, rw, 3), rng.integers(200, 225), np.uint8)
        size = int(60 * m)
        tile[::size] = tile[::size] * 0.9
        tile[:, ::size] = tile[:, ::size] * 0.9
        return tile
    base = rng.integers(170, 200) * np.array([1.0, 0.88, 0.72])
    tile = np.empty((rh, rw, 3), np.uint8)
    tile[:] = base.astype(np.uint8)
    n = textures.fbm((rh, rw), 60 * m, rng, 2)
    tile = np.clip(tile * (0.96 + 0.08 * n[..., None]), 0, 255).astype(np.uint8)
    plank = int(18 * m)
    tile[::plank] = (tile[::plank] * 0.97).astype(np.uint8)
    return tile


HOUSE_HEIGHT = 2.5


def house_plan() -> FloorPlan:
    """10 x 8 m: living room and kitchen (north), a hall, bedroom and study (south)."""
    rooms = (
        Room("living", (0.0, 4.5, 5.5, 8.0)),
        Room("kitchen", (5.5, 4.5, 10.0, 8.0)),
        Room("hall", (0.0, 3.2, 10.0, 4.5)),
        Room("bedroom", (0.0, 0.0, 5.5, 3.2)),
        Room("study", (5.5, 0.0, 10.0, 3.2)),
    )
    doors = (
        Door("living_kitchen", ("living", "kitchen"), (5.5, 6.25), "y", 1.2),
        Door("living_hall", ("living", "hall"), (2.5, 4.5), "x"),
        Door("kitchen_hall", ("kitchen", "hall"), (7.5, 4.5), "x"),
        Door("bedroom_hall", ("bedroom", "hall"), (2.5, 3.2), "x"),
        Door("study_hall", ("study", "hall"), (7.5, 3.2), "x"),
    )
    route = [
        (2.5, 6.25), (4.5, 6.25), (6.5, 6.25), (7.5, 6.25), (7.5, 5.3), (7.5, 3.85),
        (7.5, 2.2), (7.5, 1.4), (7.5, 2.2), (7.5, 3.85), (2.5, 3.85), (2.5, 2.2),
        (2.5, 1.4), (2.5, 2.2), (2.5, 3.85), (2.5, 5.3), (2.5, 6.25),
    ]  # fmt: skip
    return FloorPlan(
        name="house",
        rooms=rooms,
        doors=doors,
        wall_height=HOUSE_HEIGHT,
        teach_route=route_waypoints(route),
        wall_texture=house_wall,
        plane_texture=house_plane,
    )
