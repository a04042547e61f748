"""Procedural textures for the rendered worlds, generated here from a seed.

Every texture is drawn by this module with numpy and OpenCV's drawing functions:
nothing is downloaded and no image file is shipped, so there is no third-party
content and no licence to track (the output is part of topo_nav, MIT).

The aim is what a feature detector finds in a real room: high-contrast corners at
several scales, different on every wall so that places can be told apart. Walls get a
room-wide material (paint, brick, tiles, wood panelling, wallpaper) and a random set of
fixtures (posters, framed pictures, shelves with books, windows, cabinets, whiteboards,
clocks, radiators); floors get planks, tiles, carpet or concrete, with rugs; ceilings
get panel grids and lamps. All sizes are in metres and drawn at ``ppm`` texels per metre.
Images are RGB uint8; a wall image's row 0 is the top (the ceiling) and column 0 the
wall's left end as seen from the room.
"""

from __future__ import annotations

import zlib

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]

#: Texels per metre of every surface texture.
PPM = 100

WALL_MATERIALS = ("paint", "brick", "tiles", "wood", "wallpaper")
FLOOR_MATERIALS = ("planks", "tiles", "concrete", "checker")


def stable_seed(*parts: object) -> int:
    """A seed that depends only on ``parts`` (not on Python's hash randomisation)."""
    return zlib.crc32(repr(parts).encode())


def fbm(shape: tuple[int, int], scale_px: float, rng: np.random.Generator, octaves: int = 4):
    """Fractal value noise in [0, 1], float32, of ``shape``; features about ``scale_px``."""
    h, w = shape
    out = np.zeros(shape, np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        gh, gw = max(2, int(h / scale_px) + 2), max(2, int(w / scale_px) + 2)
        grid = rng.random((gh, gw), dtype=np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.5
        scale_px = max(1.0, scale_px / 2)
    return np.clip(out / total, 0.0, 1.0)


def _colour(rng: np.random.Generator, lo: int = 30, hi: int = 230) -> tuple[int, int, int]:
    return tuple(int(c) for c in rng.integers(lo, hi, 3))


def _pastel(rng: np.random.Generator) -> tuple[int, int, int]:
    c = 0.55 * np.array(_colour(rng)) + 0.45 * 235
    return tuple(int(v) for v in c)


def _shade(img: Image, rng: np.random.Generator, amount: float, scale_px: float) -> Image:
    n = fbm(img.shape[:2], scale_px, rng, 3)
    f = 1.0 + amount * (n - 0.5) * 2.0
    return np.clip(img * f[..., None], 0, 255).astype(np.uint8)


def _grid(img: Image, cell_w: int, cell_h: int, line: int, colour, rng, jitter: int, stagger: bool):
    """Fill cells (bricks, tiles, planks) with varied colours and draw the joints."""
    h, w = img.shape[:2]
    base = np.array(colour, np.int32)
    joint = (base * 0.7).astype(int).tolist()
    for r, y in enumerate(range(0, h, cell_h)):
        off = (cell_w // 2) * (r % 2) if stagger else 0
        for x in range(-off, w, cell_w):
            shade = 1.0 + rng.uniform(-jitter, jitter) / 100.0
            c = np.clip(base * shade + rng.integers(-jitter // 4, jitter // 4 + 1, 3), 0, 255)
            cv2.rectangle(img, (x, y), (x + cell_w - 1, y + cell_h - 1), c.tolist(), -1)
            cv2.rectangle(img, (x, y), (x + cell_w - 1, y + cell_h - 1), joint, line)
    return img


def material(name: str, shape: tuple[int, int], rng: np.random.Generator, ppm: int = PPM) -> Image:
    """A surface of material ``name`` (a wall or floor material), ``shape`` texels."""
    h, w = shape
    img = np.zeros((h, w, 3), np.uint8)
    m = ppm / 100.0
    if name == "paint":
        img[:] = _pastel(rng)
        return _shade(img, rng, 0.08, 40 * m)
    if name == "brick":
        img = _grid(
            img, int(25 * m), int(7 * m), max(1, int(m)), _colour(rng, 90, 170), rng, 12, True
        )
        return _shade(img, rng, 0.15, 5 * m)
    if name in ("tiles", "checker"):
        size = int(rng.integers(12, 30) * m)
        jitter = 35 if name == "checker" else 10
        img = _grid(
            img, size, size, max(1, int(0.6 * m)), _colour(rng, 60, 220), rng, jitter, False
        )
        if name == "checker":
            yy, xx = np.mgrid[0:h, 0:w]
            dark = ((yy // size + xx // size) % 2).astype(bool)
            img[dark] = (img[dark] * 0.35).astype(np.uint8)
        return img
    if name in ("wood", "planks"):
        plank = int(rng.integers(12, 22) * m)
        length = int(rng.integers(80, 160) * m)
        base = np.array(_colour(rng, 90, 200)) * np.array([1.0, 0.75, 0.5])
        img = _grid(img, length, plank, max(1, int(0.5 * m)), base.astype(int), rng, 12, True)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        warp = fbm((h, w), 30 * m, rng, 3) * 25
        grain = 0.85 + 0.15 * np.sin((yy + warp) * (1.3 / m)) ** 2
        return (img * grain[..., None]).astype(np.uint8)
    if name == "wallpaper":
        # Motifs scattered at random (not on a grid), so no two patches look alike.
        img[:] = _pastel(rng)
        inks = [_colour(rng, 20, 160) for _ in range(3)]
        for _ in range(int(h * w / (900 * m * m))):
            c = (int(rng.integers(w)), int(rng.integers(h)))
            r = int(rng.uniform(2, 7) * m)
            ink = inks[int(rng.integers(3))]
            kind = int(rng.integers(3))
            if kind == 0:
                cv2.circle(img, c, r, ink, -1)
            elif kind == 1:
                cv2.rectangle(img, (c[0] - r, c[1] - r // 2), (c[0] + r, c[1] + r // 2), ink, -1)
            else:
                tri = np.array([[c[0], c[1] - r], [c[0] + r, c[1] + r], [c[0] - r, c[1] + r]])
                cv2.fillPoly(img, [tri.astype(np.int32)], ink)
        return _shade(img, rng, 0.06, 40 * m)
    if name == "carpet":
        n = fbm((h, w), 4 * m, rng, 3)
        c1, c2 = np.array(_colour(rng)), np.array(_colour(rng))
        img = (c1 * n[..., None] + c2 * (1 - n[..., None])).astype(np.uint8)
        return img
    if name == "concrete":
        img[:] = _colour(rng, 110, 170)
        img = _shade(img, rng, 0.25, 20 * m)
        for _ in range(int(h * w / (400 * m * m))):
            c = (int(rng.integers(w)), int(rng.integers(h)))
            cv2.circle(img, c, int(rng.integers(1, 3) * m), _colour(rng, 0, 255), -1)
        return img
    raise ValueError(f"unknown material {name!r}")


def _text(img: Image, org, height_px: int, colour, rng: np.random.Generator, chars: int = 6):
    letters = "ABCDEFGHJKLMNPRSTUVWXYZ0123456789"
    s = "".join(rng.choice(list(letters), chars))
    scale = max(0.3, height_px / 22.0)
    cv2.putText(
        img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, max(1, int(scale * 2)), cv2.LINE_AA
    )


def _poster(img, x, y, w, h, rng, m):
    cv2.rectangle(img, (x, y), (x + w, y + h), _colour(rng, 150, 255), -1)
    for _ in range(int(rng.integers(3, 8))):
        kind = int(rng.integers(3))
        px, py = int(x + rng.integers(w)), int(y + rng.integers(h))
        r = int(rng.integers(5, max(6, min(w, h) // 3)))
        if kind == 0:
            cv2.circle(img, (px, py), r, _colour(rng), -1)
        elif kind == 1:
            cv2.rectangle(img, (px - r, py - r), (px + r, py + r // 2), _colour(rng), -1)
        else:
            tri = np.array([[px, py - r], [px + r, py + r], [px - r, py + r]], np.int32)
            cv2.fillPoly(img, [tri], _colour(rng))
    _text(img, (x + int(3 * m), y + h - int(4 * m)), int(8 * m), _colour(rng, 0, 80), rng)
    cv2.rectangle(img, (x, y), (x + w, y + h), (20, 20, 20), max(1, int(m)))


def _picture(img, x, y, w, h, rng, m):
    frame = int(4 * m)
    cv2.rectangle(img, (x, y), (x + w, y + h), _colour(rng, 20, 120), -1)
    iw, ih = w - 2 * frame, h - 2 * frame
    if iw > 4 and ih > 4:
        n = fbm((ih, iw), max(3.0, iw / 4), rng, 3)
        sky, land = np.array(_colour(rng, 100, 255)), np.array(_colour(rng, 20, 160))
        horizon = (np.arange(ih)[:, None] > ih * (0.4 + 0.3 * n)).astype(np.float32)
        pic = sky * (1 - horizon[..., None]) + land * horizon[..., None]
        img[y + frame : y + frame + ih, x + frame : x + frame + iw] = (
            pic * (0.7 + 0.3 * n[..., None])
        ).astype(np.uint8)


def _shelf(img, x, y, w, h, rng, m):
    board = int(2 * m)
    levels = max(1, h // int(35 * m))
    wood = _colour(rng, 60, 140)
    cv2.rectangle(
        img,
        (x, y),
        (x + w, y + h),
        (int(wood[0] * 0.5), int(wood[1] * 0.5), int(wood[2] * 0.5)),
        -1,
    )
    for k in range(levels):
        base = y + (k + 1) * h // levels
        bx = x + board
        while bx < x + w - board:
            bw = int(rng.integers(2, 7) * m)
            bh = int(rng.integers(15, 30) * m)
            top = max(base - bh, base - h // levels + board)
            cv2.rectangle(img, (bx, top), (min(bx + bw, x + w - board), base), _colour(rng), -1)
            if rng.random() < 0.4:
                cv2.line(
                    img,
                    (bx, top + (base - top) // 3),
                    (bx + bw, top + (base - top) // 3),
                    _colour(rng),
                    1,
                )
            bx += bw + int(rng.integers(0, 3) * m)
        cv2.rectangle(img, (x, base - board), (x + w, base), wood, -1)


def _window(img, x, y, w, h, rng, m):
    cv2.rectangle(img, (x, y), (x + w, y + h), (235, 235, 230), -1)
    glass = fbm((h, w), max(4.0, w / 3), rng, 2)
    sky = np.array([150, 190, 235]) * (0.8 + 0.2 * glass[..., None])
    img[y : y + h, x : x + w] = sky.astype(np.uint8)
    bar = int(4 * m)
    cv2.rectangle(img, (x, y), (x + w, y + h), (240, 240, 240), bar)
    cv2.line(img, (x + w // 2, y), (x + w // 2, y + h), (240, 240, 240), bar)
    cv2.line(img, (x, y + h // 2), (x + w, y + h // 2), (240, 240, 240), bar)


def _cabinet(img, x, y, w, h, rng, m):
    c = _colour(rng, 60, 220)
    cv2.rectangle(img, (x, y), (x + w, y + h), c, -1)
    doors = max(1, w // int(45 * m))
    for k in range(doors):
        dx0 = x + k * w // doors
        cv2.rectangle(img, (dx0, y), (dx0 + w // doors, y + h), (30, 30, 30), max(1, int(m)))
        hx = dx0 + w // doors - int(6 * m)
        cv2.rectangle(
            img, (hx, y + h // 3), (hx + int(2 * m), y + h // 3 + int(12 * m)), (200, 200, 200), -1
        )


def _whiteboard(img, x, y, w, h, rng, m):
    cv2.rectangle(img, (x, y), (x + w, y + h), (245, 245, 245), -1)
    cv2.rectangle(img, (x, y), (x + w, y + h), (120, 120, 120), int(2 * m))
    for _ in range(int(rng.integers(3, 7))):
        org = (int(x + rng.integers(w // 2)), int(y + rng.integers(int(10 * m), h)))
        _text(img, org, int(7 * m), _colour(rng, 0, 120), rng, int(rng.integers(3, 9)))
    pts = np.column_stack([x + rng.integers(w, size=5), y + rng.integers(h, size=5)]).astype(
        np.int32
    )
    cv2.polylines(img, [pts], False, (200, 30, 30), max(1, int(m)))


def _clock(img, x, y, w, h, rng, m):
    r = min(w, h) // 2
    c = (x + w // 2, y + h // 2)
    cv2.circle(img, c, r, (250, 250, 250), -1)
    cv2.circle(img, c, r, (20, 20, 20), int(2 * m))
    for k in range(12):
        a = k * np.pi / 6
        p0 = (int(c[0] + 0.8 * r * np.cos(a)), int(c[1] + 0.8 * r * np.sin(a)))
        p1 = (int(c[0] + 0.95 * r * np.cos(a)), int(c[1] + 0.95 * r * np.sin(a)))
        cv2.line(img, p0, p1, (20, 20, 20), max(1, int(m)))
    for length, a in ((0.5, rng.random() * 6.3), (0.75, rng.random() * 6.3)):
        cv2.line(
            img,
            c,
            (int(c[0] + length * r * np.cos(a)), int(c[1] + length * r * np.sin(a))),
            (20, 20, 20),
            int(m),
        )


def _radiator(img, x, y, w, h, rng, m):
    cv2.rectangle(img, (x, y), (x + w, y + h), (225, 225, 225), -1)
    for fx in range(x, x + w, int(6 * m)):
        cv2.line(img, (fx, y), (fx, y + h), (150, 150, 150), max(1, int(m)))


def _note(img, x, y, w, h, rng, m):
    """A sticky note, a socket or a label: small, high-contrast, unique."""
    kind = int(rng.integers(3))
    if kind == 0:
        c = [(250, 240, 120), (250, 170, 200), (150, 220, 250), (170, 250, 170)][
            int(rng.integers(4))
        ]
        cv2.rectangle(img, (x, y), (x + w, y + w), c, -1)
        pts = np.column_stack([x + rng.integers(w, size=4), y + rng.integers(w, size=4)])
        cv2.polylines(img, [pts.astype(np.int32)], False, _colour(rng, 0, 90), max(1, int(m)))
    elif kind == 1:
        cv2.rectangle(img, (x, y), (x + w, y + w), (240, 240, 235), -1)
        cv2.rectangle(img, (x, y), (x + w, y + w), (120, 120, 120), max(1, int(m)))
        for dx in (w // 3, 2 * w // 3):
            cv2.circle(img, (x + dx, y + w // 2), max(1, w // 10), (30, 30, 30), -1)
    else:
        cv2.rectangle(img, (x, y), (x + 2 * w, y + w // 2), _colour(rng, 150, 255), -1)
        _text(img, (x + int(m), y + w // 2 - int(m)), max(3, w // 3), (10, 10, 10), rng, 4)


# (draw, width range m, height range m, bottom height range m)
_LOW = (
    (_shelf, (0.6, 1.4), (0.6, 1.0), (0.1, 0.2)),
    (_cabinet, (0.6, 1.8), (0.5, 0.8), (0.1, 0.1)),
    (_radiator, (0.6, 1.2), (0.4, 0.6), (0.15, 0.25)),
)
_HIGH = (
    (_poster, (0.4, 0.9), (0.5, 0.9), (1.2, 1.4)),
    (_picture, (0.4, 1.2), (0.3, 0.7), (1.3, 1.5)),
    (_window, (0.8, 1.6), (0.8, 1.0), (1.1, 1.2)),
    (_whiteboard, (0.8, 1.6), (0.5, 0.8), (1.2, 1.3)),
    (_clock, (0.3, 0.4), (0.3, 0.4), (1.7, 1.9)),
)


def _place_row(img, fixtures, height_m, rng, ppm, gap):
    h, w = img.shape[:2]
    m = ppm / 100.0
    x = int(rng.uniform(0.05, 0.5) * ppm)
    while x < w - int(0.3 * ppm):
        draw, wr, hr, br = fixtures[int(rng.integers(len(fixtures)))]
        fw = min(int(rng.uniform(*wr) * ppm), w - x - int(0.05 * ppm))
        fh = int(rng.uniform(*hr) * ppm)
        y = max(0, int((height_m - rng.uniform(*br)) * ppm) - fh)
        if fw > int(0.2 * ppm) and y + fh < h:
            draw(img, x, y, fw, fh, rng, m)
        x += fw + int(rng.uniform(*gap) * ppm)


def wall_texture(
    length_m: float, height_m: float, material_name: str, seed: int, ppm: int = PPM
) -> Image:
    """One wall face: ``material_name``, a row of furniture at the bottom, a row of
    pictures, posters and windows at eye height, and small notes scattered over it."""
    rng = np.random.default_rng(seed)
    w, h = max(2, round(length_m * ppm)), max(2, round(height_m * ppm))
    img = material(material_name, (h, w), rng, ppm)
    m = ppm / 100.0
    _place_row(img, _LOW, height_m, rng, ppm, (0.2, 1.2))
    _place_row(img, _HIGH, height_m, rng, ppm, (0.1, 0.6))
    for _ in range(int(rng.poisson(2.0 * length_m * height_m))):
        size = int(rng.uniform(0.06, 0.12) * ppm)
        x, y = int(rng.integers(0, max(1, w - 2 * size))), int(rng.integers(0, max(1, h - size)))
        _note(img, x, y, size, size, rng, m)
    skirting = int(0.08 * ppm)
    img[h - skirting :] = (img[h - skirting :] * 0.4).astype(np.uint8)
    return img


def door_texture(width_m: float, height_m: float, seed: int, ppm: int = PPM) -> Image:
    """A closed door leaf: panels, a handle and a name plate."""
    rng = np.random.default_rng(seed)
    w, h = max(2, round(width_m * ppm)), max(2, round(height_m * ppm))
    m = ppm / 100.0
    img = material("wood", (h, w), rng, ppm)
    top = int((height_m - 2.05) * ppm)
    img[: max(0, top)] = 200
    for k in range(2):
        y0 = max(0, top) + int((0.15 + k * 0.95) * ppm)
        cv2.rectangle(
            img,
            (int(0.12 * ppm), y0),
            (w - int(0.12 * ppm), y0 + int(0.8 * ppm)),
            (40, 30, 20),
            int(2 * m),
        )
    hy = int((height_m - 1.0) * ppm)
    cv2.rectangle(
        img,
        (w - int(0.15 * ppm), hy),
        (w - int(0.05 * ppm), hy + int(0.04 * ppm)),
        (210, 210, 200),
        -1,
    )
    plate = int(0.12 * ppm)
    cv2.rectangle(
        img, (w // 2 - plate, top + plate // 2), (w // 2 + plate, top + plate), (230, 220, 120), -1
    )
    return img


def jamb_texture(width_m: float, height_m: float, ppm: int = PPM) -> Image:
    """The frame across a wall's thickness at an opening: plain painted wood."""
    w, h = max(2, round(width_m * ppm)), max(2, round(height_m * ppm))
    img = np.full((h, w, 3), (235, 230, 215), np.uint8)
    img[-int(0.08 * ppm) :] = 90
    return img


def plane_texture(
    rooms: list[tuple[str, tuple[float, float, float, float]]],
    extent: tuple[float, float, float, float],
    seed: int,
    ceiling: bool,
    ppm: int = PPM,
) -> Image:
    """The floor (or ceiling) of every room drawn into one image over ``extent``.

    Row 0 is ``ymax``, column 0 is ``xmin``: texel (r, c) is at
    ``(xmin + (c + 0.5) / ppm, ymax - (r + 0.5) / ppm)``.
    """
    x0, y0, x1, y1 = extent
    h, w = int(np.ceil((y1 - y0) * ppm)), int(np.ceil((x1 - x0) * ppm))
    img = np.full((h, w, 3), 128, np.uint8)
    m = ppm / 100.0
    for name, (rx0, ry0, rx1, ry1) in rooms:
        rng = np.random.default_rng(stable_seed(seed, name, "ceiling" if ceiling else "floor"))
        c0, c1 = int((rx0 - x0) * ppm), int(np.ceil((rx1 - x0) * ppm))
        r0, r1 = int((y1 - ry1) * ppm), int(np.ceil((y1 - ry0) * ppm))
        rh, rw = r1 - r0, c1 - c0
        if ceiling:
            tile = np.full((rh, rw, 3), _colour(rng, 215, 250), np.uint8)
            tile = _shade(tile, rng, 0.05, 40 * m)
            panel = int(rng.choice([60, 120]) * m)
            tile = _grid(tile, panel, panel, max(1, int(m)), tile[0, 0].tolist(), rng, 8, False)
            for _ in range(int(rng.integers(2, 6))):
                cx, cy = int(rng.integers(rw)), int(rng.integers(rh))
                if rng.random() < 0.5:
                    cv2.circle(tile, (cx, cy), int(rng.integers(12, 25) * m), (255, 250, 230), -1)
                    cv2.circle(
                        tile, (cx, cy), int(rng.integers(12, 25) * m), (90, 90, 90), max(1, int(m))
                    )
                else:
                    cv2.rectangle(
                        tile, (cx, cy), (cx + int(120 * m), cy + int(30 * m)), (255, 255, 240), -1
                    )
                    cv2.rectangle(
                        tile,
                        (cx, cy),
                        (cx + int(120 * m), cy + int(30 * m)),
                        (60, 60, 60),
                        max(1, int(m)),
                    )
        else:
            tile = material(str(rng.choice(FLOOR_MATERIALS)), (rh, rw), rng, ppm)
            if rw > 150 * m and rh > 150 * m and rng.random() < 0.8:
                rug = material(
                    str(rng.choice(["carpet", "wallpaper"])),
                    (rh // 2, rw // 2),
                    rng,
                    ppm,
                )
                oy, ox = int(rng.integers(rh - rh // 2)), int(rng.integers(rw - rw // 2))
                tile[oy : oy + rh // 2, ox : ox + rw // 2] = rug
                cv2.rectangle(
                    tile, (ox, oy), (ox + rw // 2, oy + rh // 2), _colour(rng, 0, 90), int(3 * m)
                )
        img[r0:r1, c0:c1] = tile
    return img


def room_materials(room_names: list[str], seed: int) -> dict[str, str]:
    """A wall material per room, drawn so that neighbouring rooms tend to differ."""
    rng = np.random.default_rng(stable_seed(seed, "materials"))
    order = list(rng.permutation(WALL_MATERIALS))
    return {name: str(order[i % len(order)]) for i, name in enumerate(room_names)}
