"""Ray-cast rendering of floor-plan worlds for any camera pose.

The scene is vertical wall faces (:mod:`topo_nav.sim.floorplan`) between a floor
plane (z = 0) and a ceiling plane (z = wall height), textured by
:mod:`topo_nav.sim.textures`. Every wall spans floor to ceiling, so the first wall a
ray meets in the plan view hides everything behind it: a pixel shows that wall if the
ray reaches it before the floor or the ceiling, and the floor or ceiling otherwise.

Two paths, both vectorised numpy:

- a level equirectangular camera (pitch = roll = 0): each image column is one
  horizontal direction, so one ray per column is cast against the walls and each
  pixel is an outer product of column and row terms;
- anything else (fisheye, pitch or roll): per-pixel rays from the camera's cached
  bearing table; the wall each ray meets first is looked up in a table of horizontal
  rays cast a quarter of a pixel apart in azimuth, then intersected exactly.

Textures are sampled nearest-texel from a mip pyramid, the level chosen from the
pixel's footprint on the surface, so distant textures do not alias into flickering
features.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.rotations import rotation_from_rpy
from ..vision.camera import Camera, Equirectangular, bearing_grid, field_mask
from . import textures
from .floorplan import World
from .plan import Segment

_LEVELS = 7  # mip levels 0..6: up to 64 texels per pixel
_BINS_PER_PIXEL = 4  # horizontal ray table of the general path: azimuth steps per pixel
_PAD = 64  # atlas column alignment, so mip levels do not mix neighbouring walls

#: ``shader(image, points, normals) -> image``: a per-render hook that sees each pixel's
#: colour (H, W, 3) uint8 BGR, the world point it shows (H, W, 3) float32 metres (NaN
#: outside the field of view) and that surface's unit normal (H, W, 3), and returns the
#: image to use (lighting, added occluders).
Shader = Callable[[NDArray[np.uint8], NDArray[np.float32], NDArray[np.float32]], NDArray[np.uint8]]


@dataclass(frozen=True, eq=False)
class Scene:
    """Render data of a world: wall geometry and one flat table of mip-mapped texels."""

    a: NDArray[np.float64]  # (S, 2) segment start
    e: NDArray[np.float64]  # (S, 2) segment direction b - a
    length: NDArray[np.float64]  # (S,) metres
    col0: NDArray[np.int64]  # (S,) first atlas column of each segment
    texels: NDArray[np.uint8]  # (T, 3) every mip level of walls, floor, ceiling
    base: NDArray[np.int64]  # (3 * L,) start of (surface, level) in texels
    width: NDArray[np.int64]  # (3 * L,) row length of (surface, level)
    wall_rows: int
    plane_rows: int
    plane_cols: int
    extent: tuple[float, float, float, float]
    height: float
    ppm: int


def _pyramid(img: NDArray[np.uint8]) -> list[NDArray[np.uint8]]:
    out = [img]
    for _ in range(_LEVELS - 1):
        prev = out[-1]
        if min(prev.shape[:2]) < 2:
            out.append(prev)
        else:
            out.append(cv2.pyrDown(prev))
    return out


def texture_key(seg: Segment, ppm: int = textures.PPM) -> str:
    """The key of a wall face's texture in ``World.cache`` (a texture placed there before
    the first render is used instead of the generated one)."""
    return f"wall_tex:{ppm}:{seg.kind}:{seg.owner}:{seg.a}:{seg.b}"


def scene(world: World, ppm: int = textures.PPM) -> Scene:
    """The render data of ``world``, built once and cached on it."""
    key = f"scene:{ppm}"
    if key in world.cache:
        return world.cache[key]
    plan = world.plan
    hgt = plan.wall_height
    mats = textures.room_materials([r.name for r in plan.rooms], world.seed)
    rows = round(hgt * ppm)
    tiles, col0, col = [], [], 0
    for seg in world.segments:
        tkey = texture_key(seg, ppm)
        if tkey not in world.cache:
            seed = textures.stable_seed(world.seed, seg.kind, seg.owner, seg.a, seg.b)
            if seg.kind == "wall" and plan.wall_texture is not None:
                tex = plan.wall_texture(seg, world.seed, ppm)
            elif seg.kind == "wall":
                tex = textures.wall_texture(seg.length, hgt, mats[seg.owner], seed, ppm)
            elif seg.kind == "door":
                tex = textures.door_texture(seg.length, hgt, seed, ppm)
            else:
                tex = textures.jamb_texture(seg.length, hgt, ppm)
            world.cache[tkey] = tex
        tex = world.cache[tkey]
        tiles.append((col, tex))
        col0.append(col)
        col += -(-tex.shape[1] // _PAD) * _PAD
    atlas = np.zeros((rows, max(col, _PAD), 3), np.uint8)
    for c, tex in tiles:
        atlas[:, c : c + tex.shape[1]] = tex[:rows]
    x0, y0, x1, y1 = plan.bounds
    extent = (x0 - 0.5, y0 - 0.5, x1 + 0.5, y1 + 0.5)
    rooms = [(r.name, r.bounds) for r in plan.rooms]
    pkey = f"planes:{ppm}"
    if pkey not in world.cache:
        draw = plan.plane_texture or textures.plane_texture
        world.cache[pkey] = (
            draw(rooms, extent, world.seed, False, ppm),
            draw(rooms, extent, world.seed, True, ppm),
        )
    floor, ceiling = world.cache[pkey]
    chunks, base, width, n = [], [], [], 0
    for img in (atlas, floor, ceiling):
        for level in _pyramid(img):
            chunks.append(level.reshape(-1, 3)[:, ::-1])  # textures are RGB; images BGR
            base.append(n)
            width.append(level.shape[1])
            n += level.shape[0] * level.shape[1]
    xy = world.walls_xy
    out = Scene(
        a=xy[:, 0].copy(),
        e=xy[:, 1] - xy[:, 0],
        length=np.hypot(*(xy[:, 1] - xy[:, 0]).T),
        col0=np.array(col0, np.int64),
        texels=np.concatenate(chunks),
        base=np.array(base, np.int64),
        width=np.array(width, np.int64),
        wall_rows=rows,
        plane_rows=floor.shape[0],
        plane_cols=floor.shape[1],
        extent=extent,
        height=hgt,
        ppm=ppm,
    )
    world.cache[key] = out
    return out


def cast_horizontal(
    sc: Scene, origin_xy: NDArray[np.float64], dirs_xy: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """First wall hit by each horizontal ray from ``origin_xy`` along unit ``dirs_xy`` (M, 2).

    Returns the segment index, the distance (inf where nothing is hit) and the position
    along the segment in [0, 1].
    """
    w = sc.a - origin_xy  # (S, 2)
    dx, dy = dirs_xy[:, :1], dirs_xy[:, 1:]
    den = dx * sc.e[:, 1] - dy * sc.e[:, 0]  # (M, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / den
        t = (w[:, 0] * sc.e[:, 1] - w[:, 1] * sc.e[:, 0]) * inv
        s = (w[:, 0] * dy - w[:, 1] * dx) * inv
    t = np.where((s >= 0.0) & (s <= 1.0) & (t > 1e-9), t, np.inf)
    seg = np.argmin(t, axis=1)
    rows = np.arange(len(seg))
    return seg, t[rows, seg], np.clip(s[rows, seg], 0.0, 1.0)


def _level(log2_footprint: NDArray) -> NDArray[np.int64]:
    return np.clip(log2_footprint + 0.5, 0, _LEVELS - 1).astype(np.int64)


def _gather(sc: Scene, surf, lvl, row, col) -> NDArray[np.uint8]:
    k = surf * _LEVELS + lvl
    return sc.texels[sc.base[k] + (row >> lvl) * sc.width[k] + (col >> lvl)]


def _wall_texel(sc: Scene, seg, s, z):
    """Level-0 atlas row and column of wall points (``s`` along, ``z`` height)."""
    n = (sc.length * sc.ppm).astype(np.int64)
    c = np.minimum(((1.0 - s) * sc.length[seg] * sc.ppm).astype(np.int64), n[seg] - 1)
    r = np.clip(((sc.height - z) * sc.ppm).astype(np.int64), 0, sc.wall_rows - 1)
    return r, sc.col0[seg] + np.maximum(c, 0)


def _plane_texel(sc: Scene, x, y):
    x0, _, _, y1 = sc.extent
    c = np.clip(((x - x0) * sc.ppm).astype(np.int64), 0, sc.plane_cols - 1)
    r = np.clip(((y1 - y) * sc.ppm).astype(np.int64), 0, sc.plane_rows - 1)
    return r, c


def _wall_normals(sc: Scene, seg: NDArray[np.int64]) -> NDArray[np.float64]:
    """Unit normals ``(..., 3)`` of the wall faces ``seg`` (left of a to b: into the room)."""
    n = np.stack([-sc.e[seg, 1], sc.e[seg, 0], np.zeros(seg.shape)], axis=-1)
    return n / np.maximum(sc.length[seg], 1e-12)[..., None]


def _shade(
    shader: Shader, img: NDArray[np.uint8], is_wall, wall_n, dz_up, points
) -> NDArray[np.uint8]:
    """Call ``shader`` with float32 points and the normals of walls, floor and ceiling."""
    plane_n = np.zeros(points.shape, np.float32)
    plane_n[..., 2] = np.where(dz_up, -1.0, 1.0)
    normals = np.where(is_wall[..., None], wall_n, plane_n).astype(np.float32)
    out = shader(img, points.astype(np.float32), normals)
    if out.shape != img.shape or out.dtype != np.uint8:
        raise ValueError(
            f"shader must return a uint8 image {img.shape}, got {out.dtype} {out.shape}"
        )
    return out


def _render_level_equirect(
    sc: Scene, pose: NDArray, cam: Equirectangular, shader: Shader | None = None
) -> NDArray[np.uint8]:
    x, y, z, yaw = pose[:4]
    w, h = cam.width, cam.height
    az = np.pi * (1.0 - 2.0 * (np.arange(w) + 0.5) / w) + yaw
    dirs = np.stack([np.cos(az), np.sin(az)], axis=1)
    seg, t, s = cast_horizontal(sc, np.array([x, y]), dirs)
    el = np.pi * (0.5 - (np.arange(h) + 0.5) / h)
    tan_el, cos_el = np.tan(el), np.cos(el)
    with np.errstate(divide="ignore"):
        dp = np.where(tan_el < 0, -z / tan_el, (sc.height - z) / tan_el)  # (H,) to floor/ceiling
    pix = 2.0 * np.pi / w * sc.ppm
    is_wall = t[None, :] <= dp[:, None]
    # Wall pixels (a column whose ray meets no wall has none: give it a finite distance).
    tw = np.where(np.isfinite(t), t, 0.0)[None, :]
    zz = z + tw * tan_el[:, None]
    wr, wc = _wall_texel(sc, np.broadcast_to(seg, (h, w)), np.broadcast_to(s, (h, w)), zz)
    wl = _level(np.log2(np.maximum(t, 1e-6))[None, :] + np.log2(pix / cos_el)[:, None])
    # Floor and ceiling pixels: horizontal distance depends on the row only.
    dpf = np.where(np.isfinite(dp), dp, 0.0)
    px_, py_ = x + dpf[:, None] * dirs[None, :, 0], y + dpf[:, None] * dirs[None, :, 1]
    pr, pc = _plane_texel(sc, px_, py_)
    obl = np.log2(
        pix * np.maximum(dpf, 1e-6) / cos_el / np.sqrt(np.maximum(np.abs(np.sin(el)), 0.05))
    )
    pl = np.broadcast_to(_level(obl)[:, None], (h, w))
    psurf = np.broadcast_to(np.where(tan_el < 0, 1, 2)[:, None], (h, w))
    surf = np.where(is_wall, 0, psurf)
    lvl = np.where(is_wall, wl, pl)
    row = np.where(is_wall, wr, pr)
    col = np.where(is_wall, wc, pc)
    img = _gather(sc, surf, lvl, row, col)
    if shader is None:
        return img
    pts = np.stack(
        [
            np.where(is_wall, x + tw * dirs[None, :, 0], px_),
            np.where(is_wall, y + tw * dirs[None, :, 1], py_),
            np.where(is_wall, zz, np.where(tan_el < 0, 0.0, sc.height)[:, None]),
        ],
        axis=-1,
    )
    up = np.broadcast_to((tan_el >= 0)[:, None], (h, w))
    return _shade(shader, img, is_wall, _wall_normals(sc, seg)[None], up, pts)


@functools.lru_cache(maxsize=8)
def _body_rays(camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.intp], float]:
    """Body-frame unit rays ``(3, M)`` of the M pixels in the field of view, their flat
    pixel indices, and the median angle between vertically adjacent pixels (rad)."""
    grid = bearing_grid(camera)
    keep = np.flatnonzero(field_mask(camera).reshape(-1))
    g = grid.reshape(-1, 3)[keep]
    m = np.asarray(camera.body_from_camera, dtype=np.float64)
    rays = np.stack([g[:, 0] * m[i, 0] + g[:, 1] * m[i, 1] + g[:, 2] * m[i, 2] for i in range(3)])
    step = np.arccos(np.clip((grid[1:] * grid[:-1]).sum(-1), -1.0, 1.0))  # between rows
    return np.ascontiguousarray(rays), keep, float(np.median(step))


def _render_general(
    sc: Scene, pose: NDArray, camera: Camera, shader: Shader | None = None
) -> NDArray[np.uint8]:
    x, y, z, yaw, pitch, roll = pose
    rays, keep, pix_angle = _body_rays(camera)
    r = rotation_from_rpy(roll, pitch, yaw)
    # World ray components, without BLAS (a (3, 3) product over many rows is slow there).
    dx, dy, dz = (r[i, 0] * rays[0] + r[i, 1] * rays[1] + r[i, 2] * rays[2] for i in range(3))
    hxy = np.sqrt(dx * dx + dy * dy)
    nb = int(np.clip(2 * np.pi / pix_angle * _BINS_PER_PIXEL, 360, 16384))
    b = ((np.arctan2(dy, dx) + np.pi) * (nb / (2 * np.pi))).astype(np.int64) % nb
    used = np.flatnonzero(np.bincount(b, minlength=nb))
    centre = (used + 0.5) * (2 * np.pi / nb) - np.pi
    table = np.zeros(nb, np.int64)
    table[used] = cast_horizontal(
        sc, np.array([x, y]), np.stack([np.cos(centre), np.sin(centre)], 1)
    )[0]
    seg = table[b]
    # Exact intersection of each ray with its segment.
    ax, ay = sc.a[seg, 0] - x, sc.a[seg, 1] - y
    ex, ey = sc.e[seg, 0], sc.e[seg, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / (dx * ey - dy * ex)
        lam = (ax * ey - ay * ex) * inv  # distance along the 3D unit ray
        s = (ax * dy - ay * dx) * inv
        lam = np.where((lam > 0) & (hxy > 1e-9), lam, np.inf)
        lp = np.where(dz < 0, -z / dz, (sc.height - z) / dz)
    lp = np.where(np.isfinite(lp) & (lp >= 0), lp, np.inf)
    is_wall = lam <= lp
    ppix = pix_angle * sc.ppm
    lw = np.where(np.isfinite(lam), lam, 1.0)
    wr, wc = _wall_texel(sc, seg, np.clip(np.nan_to_num(s), 0.0, 1.0), z + lw * dz)
    wl = _level(np.log2(ppix * np.maximum(lw, 1e-6)))
    lpf = np.where(np.isfinite(lp), lp, 0.0)
    pr, pc = _plane_texel(sc, x + lpf * dx, y + lpf * dy)
    pl = _level(np.log2(ppix * np.maximum(lpf, 1e-6) / np.sqrt(np.maximum(np.abs(dz), 0.05))))
    surf = np.where(is_wall, 0, np.where(dz < 0, 1, 2))
    img = np.zeros((camera.height * camera.width, 3), np.uint8)
    img[keep] = _gather(
        sc, surf, np.where(is_wall, wl, pl), np.where(is_wall, wr, pr), np.where(is_wall, wc, pc)
    )
    img = img.reshape(camera.height, camera.width, 3)
    if shader is None:
        return img
    n = camera.height * camera.width
    dist = np.where(is_wall, lam, lpf)
    pts = np.full((n, 3), np.nan)
    pts[keep] = np.stack([x + dist * dx, y + dist * dy, z + dist * dz], axis=-1)
    wall = np.zeros(n, bool)
    wall[keep] = is_wall
    wall_n = np.zeros((n, 3))
    wall_n[keep] = _wall_normals(sc, seg)
    up = np.zeros(n, bool)
    up[keep] = dz >= 0
    shape = (camera.height, camera.width)
    return _shade(
        shader,
        img,
        wall.reshape(shape),
        wall_n.reshape(*shape, 3),
        up.reshape(shape),
        pts.reshape(*shape, 3),
    )


def check_pose(pose: ArrayLike) -> NDArray[np.float64]:
    """A pose (x, y, z, yaw[, pitch[, roll]]) as a float array of 6; ValueError otherwise."""
    p = np.asarray(pose, dtype=np.float64).ravel()
    if p.size not in (4, 5, 6) or not np.all(np.isfinite(p)):
        raise ValueError(f"pose must be finite (x, y, z, yaw[, pitch, roll]), got {pose!r}")
    return np.concatenate([p, np.zeros(6 - p.size)])


def render(
    world: World,
    pose: ArrayLike,
    camera: Camera,
    *,
    noise_std: float = 0.0,
    exposure: float = 1.0,
    rng: np.random.Generator | None = None,
    shader: Shader | None = None,
) -> NDArray[np.uint8]:
    """The image ``(H, W, 3)`` uint8 that ``camera`` sees from ``pose`` in ``world``.

    Channels are in OpenCV's BGR order, like ``cv2.imread``: ``cv2.imwrite`` and
    :func:`topo_nav.vision.features.extract_features` take the image as it is.

    Parameters
    ----------
    pose : (x, y, z, yaw[, pitch, roll])
        world_from_body, metres and radians (REP 103, Z-Y-X Euler angles).
    camera : Equirectangular or Fisheye (or Pinhole)
        Its body mount is ``camera.body_from_camera``.
    noise_std : float
        Standard deviation of additive Gaussian pixel noise, in grey levels (needs ``rng``).
    exposure : float
        Brightness gain applied before the noise (1 = as textured).
    shader : :data:`Shader`, optional
        Called on the textured image with each pixel's world point and surface normal,
        before the exposure and the noise (:mod:`topo_nav.sim.conditions` lights the
        scene and adds people with it).
    """
    p = check_pose(pose)
    if not (np.isfinite(exposure) and exposure > 0):
        raise ValueError(f"exposure must be a positive number, got {exposure!r}")
    if noise_std < 0:
        raise ValueError(f"noise_std must be >= 0, got {noise_std!r}")
    sc = scene(world)
    if isinstance(camera, Equirectangular) and p[4] == 0.0 and p[5] == 0.0:
        img = _render_level_equirect(sc, p, camera, shader)
    else:
        img = _render_general(sc, p, camera, shader)
    if exposure != 1.0:
        img = cv2.convertScaleAbs(img, alpha=float(exposure))
    if noise_std > 0:
        if rng is None:
            raise ValueError("noise_std > 0 needs an rng (numpy.random.Generator)")
        noise = rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise_std)
        img = np.clip(img + noise, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)
