"""Light: ``night`` (ambient and one lamp per room under auto-exposure), ``dim``,
``warm-light`` and ``moving-light`` (lamps circling each room's centre)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..floorplan import World
from .spec import Conditions

DIM_GAIN = 0.4
WARM_BGR = (0.55, 0.94, 1.30)  # 2700 K on a 6500 K white balance, luminance kept
D0_M = 2.0  # lamp falloff distance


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
