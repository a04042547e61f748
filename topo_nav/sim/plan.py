"""Floor plans as data: rectangular rooms, doors between them, the plan with its teach
route, and the wall segments a plan makes (:func:`wall_segments`: each room's inner
faces, the jambs at every opening, a leaf in every closed door). Pure geometry in metres
(REP 103); :mod:`.floorplan` builds rendered worlds from plans, :mod:`.office` generates
one."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

SegmentKind = Literal["wall", "jamb", "door"]


@dataclass(frozen=True)
class Room:
    """A rectangular room; ``bounds`` = (xmin, ymin, xmax, ymax) on wall centre lines."""

    name: str
    bounds: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        x0, y0, x1, y1 = self.bounds
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"room {self.name!r} has empty bounds {self.bounds}")

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) lies inside the room, at least ``margin`` from its bounds."""
        x0, y0, x1, y1 = self.bounds
        return x0 + margin <= x <= x1 - margin and y0 + margin <= y <= y1 - margin


@dataclass(frozen=True)
class Door:
    """An opening of ``width`` metres centred at ``position`` in the wall between two rooms.

    ``axis`` is the direction the wall runs in: ``"x"`` for a wall of constant y.
    """

    name: str
    rooms: tuple[str, str]
    position: tuple[float, float]
    axis: Literal["x", "y"]
    width: float = 0.9


@dataclass(frozen=True)
class FloorPlan:
    """Rooms, doors, wall height and thickness, and the teach route of a world.

    ``wall_texture``, when given, draws the texture of every wall face instead of
    :func:`topo_nav.sim.textures.wall_texture`: called as ``wall_texture(segment,
    world_seed, ppm)``, it returns an RGB uint8 image of ``round(wall_height * ppm)``
    rows and ``round(segment.length * ppm)`` columns (column 0 at ``segment.b``).
    ``plane_texture``, when given, draws the floor and the ceiling instead of
    :func:`topo_nav.sim.textures.plane_texture`, with the same arguments and layout.
    """

    name: str
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    wall_height: float = 2.5
    wall_thickness: float = 0.1
    teach_route: tuple[tuple[float, float, float], ...] = ()
    wall_texture: Callable[[Segment, int, int], NDArray[np.uint8]] | None = field(
        default=None, compare=False, repr=False
    )
    plane_texture: Callable[..., NDArray[np.uint8]] | None = field(
        default=None, compare=False, repr=False
    )

    def __post_init__(self) -> None:
        names = [r.name for r in self.rooms]
        if len(set(names)) != len(names):
            raise ValueError(f"room names must be unique, got {names}")
        for d in self.doors:
            for r in d.rooms:
                if r not in names:
                    raise ValueError(f"door {d.name!r} names unknown room {r!r}")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all rooms."""
        b = np.array([r.bounds for r in self.rooms])
        return (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max())

    def room(self, name: str) -> Room:
        """The room called ``name``; ``ValueError`` naming the known rooms otherwise."""
        for r in self.rooms:
            if r.name == name:
                return r
        raise ValueError(f"no room {name!r}; rooms are {[r.name for r in self.rooms]}")

    def door(self, name: str) -> Door:
        """The door called ``name``; ``ValueError`` naming the known doors otherwise."""
        for d in self.doors:
            if d.name == name:
                return d
        raise ValueError(f"no door {name!r}; doors are {[d.name for d in self.doors]}")


@dataclass(frozen=True, eq=False)
class Segment:
    """A vertical wall face from ``a`` to ``b`` (metres), floor to ceiling."""

    a: tuple[float, float]
    b: tuple[float, float]
    kind: SegmentKind
    owner: str  # room name for walls, door name for jambs and leaves

    @property
    def length(self) -> float:
        """Length in metres."""
        return float(np.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1]))


def wall_segments(plan: FloorPlan, closed: frozenset[str] = frozenset()) -> list[Segment]:
    """Every vertical face of ``plan`` with the doors named in ``closed`` shut.

    Rooms are shrunk by half the wall thickness; each side is cut at its door openings;
    jambs close the wall thickness at each opening; a closed door adds a leaf on the
    wall's centre line.
    """
    h = plan.wall_thickness / 2.0
    segs: list[Segment] = []
    for room in plan.rooms:
        x0, y0, x1, y1 = room.bounds
        ix0, iy0, ix1, iy1 = x0 + h, y0 + h, x1 - h, y1 - h
        # Sides in counter-clockwise order: (fixed coordinate, axis, start, end).
        sides = [(y0, "x", ix0, ix1), (x1, "y", iy0, iy1), (y1, "x", ix1, ix0), (x0, "y", iy1, iy0)]
        inner = {0: iy0, 1: ix1, 2: iy1, 3: ix0}
        for k, (line, axis, s0, s1) in enumerate(sides):
            lo, hi = min(s0, s1), max(s0, s1)
            cuts = []
            for d in plan.doors:
                c_along, c_line = (
                    (d.position[0], d.position[1]) if axis == "x" else d.position[::-1]
                )
                if d.axis == axis and abs(c_line - line) < 1e-6 and lo < c_along < hi:
                    cuts.append((c_along - d.width / 2, c_along + d.width / 2))
            pieces, start = [], lo
            for c0, c1 in sorted(cuts):
                pieces.append((start, c0))
                start = c1
            pieces.append((start, hi))
            if s1 < s0:
                pieces = [(p1, p0) for p0, p1 in reversed(pieces)]
            for p0, p1 in pieces:
                if abs(p1 - p0) < 1e-6:
                    continue
                fixed = inner[k]
                a, b = ((p0, fixed), (p1, fixed)) if axis == "x" else ((fixed, p0), (fixed, p1))
                segs.append(Segment(a, b, "wall", room.name))
    for d in plan.doors:
        cx, cy = d.position
        w = d.width / 2
        if d.axis == "x":
            ends = [((cx - w, cy - h), (cx - w, cy + h)), ((cx + w, cy + h), (cx + w, cy - h))]
            leaf = ((cx - w, cy), (cx + w, cy))
        else:
            ends = [((cx + h, cy - w), (cx - h, cy - w)), ((cx - h, cy + w), (cx + h, cy + w))]
            leaf = ((cx, cy - w), (cx, cy + w))
        segs.extend(Segment(a, b, "jamb", d.name) for a, b in ends)
        if d.name in closed:
            segs.append(Segment(leaf[0], leaf[1], "door", d.name))
    return segs


def route_waypoints(points: list[tuple[float, float]]) -> tuple[tuple[float, float, float], ...]:
    """Waypoints with yaw along the direction of travel (the last one keeps its heading)."""
    out = []
    for i, (x, y) in enumerate(points):
        nx, ny = points[i + 1] if i + 1 < len(points) else points[1]
        if (nx, ny) == (x, y):
            nx, ny = points[(i + 2) % len(points)]
        out.append((float(x), float(y), float(np.arctan2(ny - y, nx - x))))
    return tuple(out)
