"""Occluders drawn per pixel: boxes and people ray-cast against the world point each
pixel shows, textured from a mip pyramid (``OCC_PPM`` texels per metre)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

OCC_PPM = 100
LEVELS = 5


@dataclass(frozen=True, eq=False)
class Box:
    """A box standing on the floor: centre ``(x, y)``, half sizes, yaw, height (metres).

    ``levels`` is the mip pyramid of its side texture (BGR, ``OCC_PPM`` texels per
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


def pyramid(img: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], ...]:
    """The mip pyramid of an occluder texture, ``LEVELS`` levels."""
    out = [img]
    for _ in range(LEVELS - 1):
        prev = out[-1]
        out.append(cv2.pyrDown(prev) if min(prev.shape[:2]) >= 4 else prev)
    return tuple(out)


def _sample(levels, u_m, v_m, footprint_m) -> NDArray[np.uint8]:
    """Texels at ``(u, v)`` metres of a pyramid, the level chosen from the footprint."""
    lvl = np.clip(np.log2(np.maximum(footprint_m * OCC_PPM, 1e-6)) + 0.5, 0, LEVELS - 1)
    lvl = lvl.astype(np.int64)
    out = np.zeros((*u_m.shape, 3), np.uint8)
    for k in np.unique(lvl):
        sel = lvl == k
        tex = levels[k]
        h, w = tex.shape[:2]
        scale = w / levels[0].shape[1]
        c = np.mod((u_m[sel] * OCC_PPM * scale).astype(np.int64), w)
        r = np.clip((v_m[sel] * OCC_PPM * scale).astype(np.int64), 0, h - 1)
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
