"""What changes between teach and repeat: light, furniture, people and the camera.

A map is taught in the rendered world as it is textured (flat, even light; no people);
a repeat under :class:`Conditions` sees the same walls changed in one or more of these
ways (:data:`NAMES`), each drawn from the conditions' seed:

- ``night``: a faint ambient light and one ceiling lamp per room (intensities differ);
  the camera's auto-exposure raises the gain (and with it the sensor noise) toward the
  daylight brightness, following the scene as a first-order lag (time constant
  ``AE_TAU_S``, gain at most ``AE_MAX_GAIN``);
- ``dim``: all light at ``DIM_GAIN`` of the teach run, fixed exposure;
- ``warm-light``: tungsten light (about 2700 K) on a camera white-balanced for daylight,
  scaled to the same luminance: red up, blue down;
- ``moving-light``: softer ambient light and one lamp per room that circles the room's
  centre during the run, so shading gradients move over the walls;
- ``moved-furniture``: boxes, chairs and cabinets (:class:`Box`) standing in the rooms,
  away from the taught paths (they occlude and block, but leave the routes open), and
  one wall per room whose fixtures (shelves, pictures, posters) were rearranged;
- ``people``: people (:class:`Walker`, textured cylinders) walking to and fro across
  every room during the repeat; the robot does not collide with them;
- ``blur``: motion blur over an exposure of ``BLUR_EXPOSURE_S`` along the robot's
  motion of the last cycle;
- ``camera-height``: a different robot on the same map: the camera 8-15 cm higher or
  lower and pitched by 1.5-3 degrees.

Lamps light only the points of their own room (walls stop light; no other shadows):
``radiance = texel * gain * colour * (ambient + sum_k I_k max(0, n . l_k) / (1 + d_k^2
/ D0^2))``. Occluders (boxes, people) are drawn per pixel by ray casting against the
world point each pixel shows (:data:`topo_nav.sim.render.Shader`), so they hide what is
behind them, are lit like the walls and move consistently in 3-D. Every function is
deterministic for a seed and keeps frames BGR uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.rotations import rotation_from_rpy
from . import textures
from .floorplan import Segment, World
from .render import render, texture_key

NAMES = (
    "night",
    "dim",
    "warm-light",
    "moving-light",
    "moved-furniture",
    "people",
    "blur",
    "camera-height",
)
DIM_GAIN = 0.4
WARM_BGR = (0.55, 0.94, 1.30)  # 2700 K on a 6500 K white balance, luminance kept
D0_M = 2.0  # lamp falloff distance
AE_TAU_S = 0.5
AE_MAX_GAIN = 8.0
BLUR_EXPOSURE_S = 0.04
CLEARANCE_M = 0.5  # furniture keeps this far from the taught paths
_OCC_PPM = 100
_LEVELS = 5


@dataclass(frozen=True)
class Conditions:
    """Which changes a repeat sees (any of :data:`NAMES`), and the seed they are drawn from."""

    names: tuple[str, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        names = (self.names,) if isinstance(self.names, str) else tuple(self.names)
        for n in names:
            if n not in NAMES:
                raise ValueError(f"unknown condition {n!r}; conditions are {', '.join(NAMES)}")
        if len(set(names)) != len(names):
            raise ValueError(f"condition named twice in {list(names)}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool):
            raise ValueError(f"condition seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "names", names)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __bool__(self) -> bool:
        return bool(self.names)

    def rng(self, name: str) -> np.random.Generator:
        """The generator of condition ``name`` (independent of the others present)."""
        return np.random.default_rng(textures.stable_seed(self.seed, "condition", name))


# -- lighting ------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Lighting:
    """Light on the scene: a global gain and colour, an ambient term, and lamps.

    Lamp ``k`` hangs at ``centre[k]`` (metres) in room ``room[k]`` (an index into
    ``rooms``, ``(R, 4)`` bounds) and circles it with ``radius[k]`` and ``period[k]``
    seconds (radius 0: fixed).
    """

    gain: float = 1.0
    colour_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 1.0
    rooms: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    centre: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    radius: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    period: NDArray[np.float64] = field(default_factory=lambda: np.ones(0))
    phase: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    intensity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    room: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def flat(self) -> bool:
        """True when the light is the teach run's (no change at all)."""
        return (
            self.gain == 1.0 and self.colour_bgr == (1.0, 1.0, 1.0) and self.ambient == 1.0
        ) and not len(self.intensity)

    def lamp_positions(self, t: float) -> NDArray[np.float64]:
        """Lamp positions ``(L, 3)`` at time ``t`` seconds."""
        a = 2.0 * np.pi * t / self.period + self.phase
        return self.centre + self.radius[:, None] * np.stack(
            [np.cos(a), np.sin(a), np.zeros_like(a)], axis=1
        )


def lighting_for(conditions: Conditions, world: World) -> Lighting:
    """The :class:`Lighting` of ``conditions`` in ``world`` (flat without a light condition)."""
    gain, colour, ambient = 1.0, (1.0, 1.0, 1.0), 1.0
    if "dim" in conditions:
        gain *= DIM_GAIN
    if "warm-light" in conditions:
        colour = WARM_BGR
    lamp_kind = "night" if "night" in conditions else "moving-light"
    if lamp_kind not in conditions:
        return Lighting(gain, colour, ambient)
    rng = conditions.rng(lamp_kind)
    rooms = np.array([r.bounds for r in world.plan.rooms], dtype=np.float64)
    x0, y0, x1, y1 = rooms.T
    c = np.stack([(x0 + x1) / 2, (y0 + y1) / 2], axis=1)
    size = np.stack([x1 - x0, y1 - y0], axis=1)
    n = len(rooms)
    if lamp_kind == "night":
        xy = c + rng.uniform(-0.3, 0.3, (n, 2)) * size
        radius, period = np.zeros(n), np.ones(n)
        intensity, ambient = rng.uniform(0.6, 1.4, n), 0.04
    else:
        xy = c
        radius = 0.35 * size.min(axis=1)
        period = rng.uniform(20.0, 40.0, n)
        intensity, ambient = np.full(n, 1.3), 0.35
    height = world.wall_height - (0.2 if lamp_kind == "night" else 0.5)
    return Lighting(
        gain,
        colour,
        ambient,
        rooms,
        np.column_stack([xy, np.full(n, height)]),
        radius,
        period,
        rng.uniform(0.0, 2.0 * np.pi, n),
        intensity,
        np.arange(n),
    )


def room_index(rooms: NDArray[np.float64], points: NDArray) -> NDArray[np.int64]:
    """Index of the room ``(R, 4)`` holding each point ``(..., >=2)``; -1 outside all."""
    out = np.full(points.shape[:-1], -1, np.int64)
    x, y = points[..., 0], points[..., 1]
    for k, (x0, y0, x1, y1) in enumerate(rooms):
        inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (out < 0)
        out[inside] = k
    return out


def light_factor(
    lighting: Lighting, points: NDArray, normals: NDArray, origin: ArrayLike, t: float
) -> NDArray[np.float32]:
    """Per-pixel light ``(H, W)`` relative to the teach run, before gain and colour.

    A point is lit by the ambient term and by the lamp of its room (at most one a room).
    """
    if not len(lighting.intensity):
        return np.full(points.shape[:-1], lighting.ambient, np.float32)
    o = np.asarray(origin, dtype=np.float32)
    facing = ((o - points) * normals).sum(-1) >= 0
    # Per room (and one "no room" row): its lamp's position and intensity.
    lamp = np.zeros((len(lighting.rooms) + 1, 3), np.float32)
    power = np.zeros(len(lighting.rooms) + 1, np.float32)
    lamp[lighting.room] = lighting.lamp_positions(t)
    power[lighting.room] = lighting.intensity
    r = room_index(lighting.rooms, points)
    v = lamp[r] - points
    d2 = (v * v).sum(-1)
    cos = (normals * v).sum(-1) * np.where(facing, 1.0, -1.0).astype(np.float32)
    cos = np.maximum(cos, 0.0) / np.sqrt(np.maximum(d2, 1e-6))
    return np.float32(lighting.ambient) + power[r] * cos / (1.0 + d2 / np.float32(D0_M**2))


# -- furniture -----------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Box:
    """A box standing on the floor: centre ``(x, y)``, half sizes, yaw, height (metres).

    ``levels`` is the mip pyramid of its side texture (BGR, ``_OCC_PPM`` texels per
    metre; columns run along the perimeter, row 0 at the top).
    """

    centre: tuple[float, float]
    half: tuple[float, float]
    yaw: float
    height: float
    levels: tuple[NDArray[np.uint8], ...]

    def footprint(self) -> NDArray[np.float64]:
        """The four floor corners ``(4, 2)``, counter-clockwise."""
        hx, hy = self.half
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return self.centre + local @ np.array([[c, s], [-s, c]])

    def distance(self, xy: NDArray) -> NDArray[np.float64]:
        """Distance from points ``(N, 2)`` to the footprint (0 inside)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xy, dtype=np.float64) - self.centre
        lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        ex = np.maximum(np.abs(lx) - self.half[0], 0.0)
        ey = np.maximum(np.abs(ly) - self.half[1], 0.0)
        return np.hypot(ex, ey)


_FURNITURE = (  # kind, half x range, half y range, height range, materials
    ("box", (0.15, 0.3), (0.15, 0.3), (0.3, 0.6), ("planks", "concrete")),
    ("chair", (0.22, 0.25), (0.22, 0.25), (0.8, 1.0), ("wood", "carpet")),
    ("cabinet", (0.35, 0.6), (0.2, 0.3), (1.2, 2.0), ("wood", "paint", "wallpaper")),
)


def _pyramid(img: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], ...]:
    out = [img]
    for _ in range(_LEVELS - 1):
        prev = out[-1]
        out.append(cv2.pyrDown(prev) if min(prev.shape[:2]) >= 4 else prev)
    return tuple(out)


def _box_texture(rng: np.random.Generator, kind: str, mats, width_m: float, height_m: float):
    w, h = max(4, round(width_m * _OCC_PPM)), max(4, round(height_m * _OCC_PPM))
    img = textures.material(str(rng.choice(mats)), (h, w), rng, _OCC_PPM)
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
            kind, hx_r, hy_r, z_r, mats = _FURNITURE[int(rng.integers(len(_FURNITURE)))]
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
            tex = _box_texture(rng, kind, mats, 4 * (half[0] + half[1]), height)
            boxes.append(Box(centre, half, yaw, height, _pyramid(tex)))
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


# -- people --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Walker:
    """A person walking to and fro between ``a`` and ``b`` (metres) at ``speed`` m/s.

    Drawn as a vertical cylinder of ``radius`` and ``height``; ``levels`` is the
    texture pyramid (columns around the body starting at its front, row 0 at the top).
    """

    a: tuple[float, float]
    b: tuple[float, float]
    speed: float
    phase: float
    radius: float
    height: float
    levels: tuple[NDArray[np.uint8], ...]

    def at(self, t: float) -> tuple[NDArray[np.float64], float]:
        """Position ``(2,)`` and heading (rad) at time ``t`` seconds."""
        a, b = np.asarray(self.a), np.asarray(self.b)
        length = float(np.linalg.norm(b - a))
        s = (self.speed * t + self.phase) % (2.0 * length)
        forward = s < length
        f = s / length if forward else 2.0 - s / length
        d = (b - a) if forward else (a - b)
        return a + f * (b - a), math.atan2(d[1], d[0])


def _person_texture(rng: np.random.Generator, radius: float, height: float) -> NDArray[np.uint8]:
    w, h = max(8, round(2 * np.pi * radius * _OCC_PPM)), round(height * _OCC_PPM)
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
                    _pyramid(_person_texture(rng, radius, height)),
                )
            )
    return people


# -- per-pixel occluders -------------------------------------------------------------


def _sample(levels, u_m, v_m, footprint_m) -> NDArray[np.uint8]:
    """Texels at ``(u, v)`` metres of a pyramid, the level chosen from the footprint."""
    lvl = np.clip(np.log2(np.maximum(footprint_m * _OCC_PPM, 1e-6)) + 0.5, 0, _LEVELS - 1)
    lvl = lvl.astype(np.int64)
    out = np.zeros((*u_m.shape, 3), np.uint8)
    for k in np.unique(lvl):
        sel = lvl == k
        tex = levels[k]
        h, w = tex.shape[:2]
        scale = w / levels[0].shape[1]
        c = np.mod((u_m[sel] * _OCC_PPM * scale).astype(np.int64), w)
        r = np.clip((v_m[sel] * _OCC_PPM * scale).astype(np.int64), 0, h - 1)
        out[sel] = tex[r, c]
    return out


def _cylinder_hits(o, d, centre, radius, height, t_best):
    """Ray parameters of the first hit of rays ``o + t d`` with a vertical cylinder."""
    px, py = o[0] - centre[0], o[1] - centre[1]
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2.0 * (px * d[..., 0] + py * d[..., 1])
    c = px * px + py * py - radius * radius
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    z = o[2] + t * d[..., 2]
    ok = (disc >= 0) & (a > 1e-12) & (t > 0) & (t < t_best) & (z >= 0) & (z <= height)
    return np.where(ok, t, np.inf)


def _box_hits(o, d, box: Box, t_best):
    """First hit parameter, and which face (0-3 sides from -y counter-clockwise, 4 top)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    ox, oy = o[0] - box.centre[0], o[1] - box.centre[1]
    lo = np.array([c * ox + s * oy, -s * ox + c * oy, o[2]])
    ld = np.stack(
        [c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], axis=-1
    )
    lo_b = np.array([-box.half[0], -box.half[1], 0.0])
    hi_b = np.array([box.half[0], box.half[1], box.height])
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo_b - lo) / ld
        t1 = (hi_b - lo) / ld
    near = np.where(np.isnan(t0), -np.inf, np.minimum(t0, t1))
    far = np.where(np.isnan(t0), np.inf, np.maximum(t0, t1))
    enter, axis = near.max(-1), near.argmax(-1)
    ok = (enter <= far.min(-1)) & (enter > 0) & (enter < t_best)
    # Which side: the axis of entry and the sign of the direction along it.
    sign = np.take_along_axis(ld, axis[..., None], -1)[..., 0] > 0
    face = np.select(
        [axis == 2, (axis == 1) & sign, (axis == 0) & ~sign, (axis == 1) & ~sign],
        [4, 0, 1, 2],
        3,
    )
    return np.where(ok, enter, np.inf), face, lo, ld


def _candidates(o, d, centre, radius, best) -> NDArray[np.intp]:
    """Flat indices of the rays ``d`` ``(N, 3)`` whose plan view passes within ``radius``
    of ``centre`` before their surface (a cheap bound before the exact test)."""
    px, py = np.float32(o[0] - centre[0]), np.float32(o[1] - centre[1])
    dx, dy = d[:, 0], d[:, 1]
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c = px * px + py * py - np.float32(radius * radius)
    near = (b * b - a * c >= 0) & (b < 0)  # the closest approach lies ahead
    if c > 0:
        near &= (-b - np.sqrt(np.maximum(b * b - a * c, 0))) < a * best  # before the surface
    return np.flatnonzero(near)


def draw_occluders(
    image: NDArray[np.uint8],
    points: NDArray[np.float32],
    normals: NDArray[np.float32],
    origin: ArrayLike,
    boxes: list[Box],
    people: list[tuple[Walker, NDArray[np.float64], float]],
    pixel_rad: float,
) -> None:
    """Draw ``boxes`` and ``people`` (walker, position, heading) into ``image`` in place,
    where they are nearer than what each pixel shows; update ``points`` and ``normals``."""
    o = np.asarray(origin, dtype=np.float64)
    img, pts, nrm = image.reshape(-1, 3), points.reshape(-1, 3), normals.reshape(-1, 3)
    d = pts - o.astype(np.float32)  # the surface each pixel shows is at t = 1
    best = np.ones(len(d), np.float32)
    with np.errstate(invalid="ignore"):
        for box in boxes:
            idx = _candidates(o, d, box.centre, float(np.hypot(*box.half)), best)
            if not len(idx):
                continue
            dd = d[idx].astype(np.float64)
            t, face, lo, ld = _box_hits(o, dd, box, best[idx])
            hit = np.isfinite(t)
            idx, th, fh = idx[hit], t[hit], face[hit]
            q = lo + th[:, None] * ld[hit]
            hx, hy = box.half
            u = np.select(
                [fh == 0, fh == 1, fh == 2],
                [q[:, 0] + hx, 2 * hx + q[:, 1] + hy, 2 * hx + 2 * hy + hx - q[:, 0]],
                4 * hx + 2 * hy + hy - q[:, 1],
            )
            u = np.where(fh == 4, q[:, 0] + hx, u)
            v = np.where(fh == 4, q[:, 1] + hy, box.height - q[:, 2])
            dist = th * np.linalg.norm(dd[hit], axis=-1)
            img[idx] = _sample(box.levels, u, v, dist * pixel_rad)
            local_n = np.array([[0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, 0, 1]])[fh]
            c, s = math.cos(box.yaw), math.sin(box.yaw)
            n = np.stack([c * local_n[:, 0] - s * local_n[:, 1],
                          s * local_n[:, 0] + c * local_n[:, 1], local_n[:, 2]], -1)  # fmt: skip
            pts[idx] = o + th[:, None] * dd[hit]
            nrm[idx] = n
            best[idx] = th
        for walker, pos, heading in people:
            if math.dist(o[:2], pos) <= walker.radius:
                continue  # the camera is inside: the person steps aside
            idx = _candidates(o, d, pos, walker.radius, best)
            if not len(idx):
                continue
            dd = d[idx].astype(np.float64)
            t = _cylinder_hits(o, dd, pos, walker.radius, walker.height, best[idx])
            hit = np.isfinite(t)
            idx, th = idx[hit], t[hit]
            q = o + th[:, None] * dd[hit]
            n = np.column_stack([(q[:, :2] - pos) / walker.radius, np.zeros(len(q))])
            angle = np.mod(np.arctan2(n[:, 1], n[:, 0]) - heading, 2 * np.pi)
            dist = th * np.linalg.norm(dd[hit], axis=-1)
            img[idx] = _sample(
                walker.levels, angle * walker.radius, walker.height - q[:, 2], dist * pixel_rad
            )
            pts[idx] = q
            nrm[idx] = n
            best[idx] = th


# -- the camera ----------------------------------------------------------------------


def camera_offset(conditions: Conditions) -> tuple[float, float]:
    """``(dz metres, pitch rad)`` of the camera against the teach run's."""
    if "camera-height" not in conditions:
        return 0.0, 0.0
    rng = conditions.rng("camera-height")
    dz = float(rng.uniform(0.08, 0.15) * rng.choice([-1.0, 1.0]))
    pitch = float(np.radians(rng.uniform(1.5, 3.0)) * rng.choice([-1.0, 1.0]))
    return dz, pitch


def project(camera: Any, points: NDArray, pose6: ArrayLike) -> tuple[NDArray, NDArray]:
    """Pixels ``(..., 2)`` of world points ``(..., 3)`` seen from ``pose6``, and a mask."""
    p = np.asarray(pose6, dtype=np.float64)
    # camera_from_world = body_from_camera^T world_from_body^T, applied per component
    # (a (3, 3) product over many rows is slow through BLAS).
    m = (
        np.asarray(camera.body_from_camera, dtype=np.float64).T
        @ rotation_from_rpy(p[5], p[4], p[3]).T
    )
    q = [points[..., i].reshape(-1) - np.float32(p[i]) for i in range(3)]
    cam = np.stack([m[i, 0] * q[0] + m[i, 1] * q[1] + m[i, 2] * q[2] for i in range(3)], axis=1)
    ok = np.all(np.isfinite(cam), axis=1)
    px, vis = camera.pixels_from_bearings(np.where(ok[:, None], cam, 1.0))
    return px.reshape(*points.shape[:-1], 2), (vis & ok).reshape(points.shape[:-1])


def motion_blur(
    image: NDArray[np.float32],
    points: NDArray[np.float32],
    camera: Any,
    pose_end: ArrayLike,
    pose_start: ArrayLike,
    max_samples: int = 16,
) -> NDArray[np.float32]:
    """``image`` integrated over the camera's motion from ``pose_start`` to ``pose_end``.

    Each pixel averages the frame along the image motion of the point it shows
    (computed from ``points``, so near walls streak more than far ones under
    translation), sampled about a pixel apart.
    """
    end, ok_e = project(camera, points, pose_end)
    start, ok_s = project(camera, points, pose_start)
    flow = np.where((ok_e & ok_s)[..., None], start - end, 0.0)
    wrap = type(camera).__name__ == "Equirectangular"
    if wrap:
        w = camera.width
        flow[..., 0] = np.mod(flow[..., 0] + w / 2, w) - w / 2
    n = int(min(max_samples, math.ceil(float(np.abs(flow).max(initial=0.0))) + 1))
    if n < 2:
        return image
    h, w = image.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    acc = np.zeros_like(image)
    for k in range(n):
        f = np.float32(k / (n - 1))
        mx = gx + f * flow[..., 0].astype(np.float32)
        my = gy + f * flow[..., 1].astype(np.float32)
        acc += cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=border)
    return acc / np.float32(n)


def exposure_lag(level: float, wanted: float, dt: float, tau: float = AE_TAU_S) -> float:
    """One step of a first-order auto-exposure: the gain moves toward ``wanted``."""
    return level + (dt / (tau + dt)) * (wanted - level)


# -- the conditioned view ------------------------------------------------------------


class ConditionedView:
    """Renders ``world`` under ``conditions`` frame by frame (state: auto-exposure gain).

    ``keep_clear`` ``(N, 2)`` are the points furniture keeps away from (default: the
    world's teach route every 0.1 m). ``world`` is the world to move in (furniture
    footprints added); ``render_world`` the one drawn (rearranged fixtures).
    """

    def __init__(
        self, world: World, camera: Any, conditions: Conditions, keep_clear: ArrayLike | None = None
    ) -> None:
        self.camera = camera
        self.conditions = conditions
        self.lighting = lighting_for(conditions, world)
        self.boxes: list[Box] = []
        self.people: list[Walker] = []
        self.render_world = world
        if "moved-furniture" in conditions:
            if keep_clear is None:
                from .floorplan import densify_route

                keep_clear = densify_route(world.teach_route, 0.1)[:, :2]
            rng = conditions.rng("moved-furniture")
            self.boxes = furnish(world, rng, keep_clear)
            self.render_world = rearrange_walls(world, rng)
        self.world = with_obstacles(self.render_world, self.boxes) if self.boxes else world
        if "people" in conditions:
            self.people = crowd(world, conditions.rng("people"))
        self.offset = camera_offset(conditions)
        self.blur = "blur" in conditions
        self.auto_exposure = "night" in conditions
        self.gain: float | None = None  # auto-exposure gain, set by the first frame
        self._frame_gain = 1.0
        cx, cy = camera.width / 2.0, camera.height / 2.0
        b = camera.bearings_from_pixels(np.array([[cx, cy], [cx + 1.0, cy]]))
        self.pixel_rad = float(np.arccos(np.clip(b[0] @ b[1], -1.0, 1.0)))

    def camera_pose(self, pose: ArrayLike) -> NDArray[np.float64]:
        """The camera's ``(x, y, z, yaw, pitch, roll)`` for a robot pose ``(x, y, z, yaw)``."""
        x, y, z, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64)[:4])
        return np.array([x, y, z + self.offset[0], yaw, self.offset[1], 0.0])

    def _visible(self, origin, targets: NDArray) -> bool:
        return any(self.render_world.first_hit(origin[:2], p) >= 1.0 for p in targets)

    def frame(
        self,
        pose: ArrayLike,
        t: float,
        rng: np.random.Generator,
        noise_std: float = 0.0,
        exposure_range: tuple[float, float] = (1.0, 1.0),
        previous_pose: ArrayLike | None = None,
        dt: float = 0.1,
    ) -> NDArray[np.uint8]:
        """The BGR frame at robot pose ``(x, y, z, yaw)`` and time ``t`` seconds.

        ``rng`` draws the exposure gain (in ``exposure_range``) and the pixel noise as
        :meth:`topo_nav.sim.robot.SimRobot.observe` does (the same frame without
        conditions); ``previous_pose`` is the pose one cycle (``dt`` s) before, for the
        motion blur.
        """
        exposure = float(rng.uniform(*exposure_range))
        cam_pose = self.camera_pose(pose)
        start = None
        if self.blur and previous_pose is not None:
            prev = self.camera_pose(previous_pose)
            frac = min(1.0, BLUR_EXPOSURE_S / dt)
            start = cam_pose + frac * (prev - cam_pose)
            start[3] = cam_pose[3] + frac * math.remainder(prev[3] - cam_pose[3], 2 * math.pi)
        plain = self.lighting.flat and not (self.boxes or self.people or start is not None)
        self._frame_gain = 1.0
        shader = None if plain else self._shader(cam_pose, t, start, dt)
        img = render(self.render_world, cam_pose, self.camera, shader=shader)
        # Exposure and noise as render applies them; the noise grows with the camera gain.
        if exposure != 1.0:
            img = cv2.convertScaleAbs(img, alpha=exposure)
        std = noise_std * max(1.0, self._frame_gain)
        if std > 0:
            noise = rng.standard_normal(img.shape, dtype=np.float32) * np.float32(std)
            img = np.clip(img + noise, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(img)

    def _shader(self, cam_pose: NDArray, t: float, blur_start: NDArray | None, dt: float):
        origin = cam_pose[:3]

        def shade(img: NDArray[np.uint8], points, normals) -> NDArray[np.uint8]:
            points, normals = points.copy(), normals.copy()
            img = img.copy()
            if self.boxes or self.people:
                boxes = [b for b in self.boxes if self._visible(origin, [*b.footprint(), b.centre])]
                people = []
                for w in self.people:
                    pos, heading = w.at(t)
                    side = np.array([-math.sin(heading), math.cos(heading)]) * w.radius
                    if self._visible(origin, [pos, pos + side, pos - side]):
                        people.append((w, pos, heading))
                draw_occluders(img, points, normals, origin, boxes, people, self.pixel_rad)
            light = self.lighting
            out = img.astype(np.float32)
            if not light.flat:
                f = light_factor(light, points, normals, origin, t) * np.float32(light.gain)
                out *= f[..., None] * np.asarray(light.colour_bgr, np.float32)
            if blur_start is not None:
                out = motion_blur(out, points, self.camera, cam_pose, blur_start)
            if self.auto_exposure:
                lit = float(out.mean())
                wanted = min(AE_MAX_GAIN, float(img.mean()) / max(lit, 1e-3))
                g = wanted if self.gain is None else self.gain
                out *= np.float32(g)
                self._frame_gain = g
                self.gain = exposure_lag(g, wanted, dt)
            return np.clip(out + 0.5, 0, 255).astype(np.uint8)

        return shade
