"""The ``office`` world: a seeded office floor with corridors, offices, meeting rooms,
an open-plan area, fire doors, and a teach route of several hundred metres.

Layout (metres; x east, y north; every coordinate a multiple of 5 cm)::

    +--------------------------------------------------------------+
    | north offices (one door each onto the north corridor)        |
    |==== corridor_n1 ====|fire|==== corridor_n2 ====|fire|=== n3 ==|
    |L| meeting rooms (north half / south half) | open  | meeting  |L|
    |W|                                          | space | rooms    |E|
    |==== corridor_s1 ====|fire|==== corridor_s2 ====|fire|=== s3 ==|
    | south offices (one door each onto the south corridor)        |
    +--------------------------------------------------------------+

The two corridors are joined at both ends by the links ``link_w`` and ``link_e`` and
across the middle by the open-plan area (two wide doors on each side), so the floor
has loops: closing a fire door or one of the open area's doors leaves a way round.
Some neighbouring offices share a connecting door.

Textures are deliberately repetitive: each kind of room (office, meeting room,
corridor, open area) has one wall colour and a small pool of fixture panels (posters,
shelves, whiteboards, cabinets... drawn by :func:`topo_nav.sim.textures.wall_texture`
from the building's seed), and every wall face lays panels from its kind's pool side
by side in its own random order, with its own shading and small colour cast. The same
fixtures recur in many rooms, arranged differently on every wall: rooms look alike
without being identical, which is what makes place recognition in a real office hard.
The one unique cue is a number plate beside each office or meeting-room door on the
corridor side.

The teach route starts at the south-west end of the south corridor, runs east along
it, steps into every room on either side (in to the room's middle and back out),
loops once round the open area and crosses it to the north corridor and back, goes
up the east link, west along the north corridor visiting its rooms, and down the
west link to the start.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from . import textures
from .plan import Door, FloorPlan, Room, Segment

#: Wall material of each kind of room.
MATERIALS = {"office": "paint", "meeting": "wallpaper", "corridor": "paint", "open": "wood"}
DOOR_W = 0.9  # office and meeting-room doors, metres
WIDE_DOOR_W = 1.6  # the open area's doors


def _q(v: float) -> float:
    """Round to 5 cm, so that walls meet exactly."""
    return round(v * 20.0) / 20.0


@dataclass(frozen=True)
class OfficeConfig:
    """Size ranges of an office floor (metres); each is drawn from the seed.

    Attributes
    ----------
    seed : int
        Seeds the layout and the choice of wall designs.
    width_m : (lo, hi)
        Length of the building, east to west.
    office_width_m, office_depth_m : (lo, hi)
        Width of each office along its corridor, and depth of each office row.
    corridor_m : (lo, hi)
        Corridor width.
    band_m : (lo, hi)
        Depth of the middle band between the corridors.
    open_m : (lo, hi)
        Width of the open-plan area.
    meeting_width_m : (lo, hi)
        Width of a column of meeting rooms in the middle band.
    fire_doors : int
        Fire doors per corridor (each splits it into one more section).
    suite_p : float
        Probability that two neighbouring offices share a connecting door.
    designs : int
        Sets the pool of wall panels per kind of room: four per design.
    """

    seed: int = 0
    width_m: tuple[float, float] = (100.0, 108.0)
    office_width_m: tuple[float, float] = (4.5, 6.5)
    office_depth_m: tuple[float, float] = (4.4, 5.4)
    corridor_m: tuple[float, float] = (1.9, 2.3)
    band_m: tuple[float, float] = (10.0, 12.0)
    open_m: tuple[float, float] = (16.0, 20.0)
    meeting_width_m: tuple[float, float] = (7.0, 10.0)
    fire_doors: int = 2
    suite_p: float = 0.25
    designs: int = 4

    def __post_init__(self) -> None:
        ranges = {
            "width_m": (self.width_m, 20.0),
            "office_width_m": (self.office_width_m, 2.6),
            "office_depth_m": (self.office_depth_m, 3.0),
            "corridor_m": (self.corridor_m, 1.6),
            "band_m": (self.band_m, 6.0),
            "open_m": (self.open_m, 6.0),
            "meeting_width_m": (self.meeting_width_m, 2.6),
        }
        for name, ((lo, hi), least) in ranges.items():
            if not (least <= lo <= hi):
                raise ValueError(
                    f"{name} must be a range lo <= hi with lo >= {least}, got {(lo, hi)}"
                )
        if self.open_m[1] + 2 * self.meeting_width_m[1] + 2 * self.corridor_m[1] > self.width_m[0]:
            raise ValueError(
                f"width_m {self.width_m} leaves no room for the open area {self.open_m} and a "
                f"column of meeting rooms {self.meeting_width_m} on each side"
            )
        if self.fire_doors < 0 or self.designs < 1:
            raise ValueError(
                f"need fire_doors >= 0 and designs >= 1, got {self.fire_doors}, {self.designs}"
            )
        if not 0.0 <= self.suite_p <= 1.0:
            raise ValueError(f"suite_p must be in [0, 1], got {self.suite_p}")


def _partition(x0: float, x1: float, widths: tuple[float, float], rng) -> list[float]:
    """Edges ``x0 = e0 < e1 < ... = x1`` of pieces about ``widths`` wide (5 cm grid)."""
    lo, hi = widths
    n = max(1, round((x1 - x0) / ((lo + hi) / 2)))
    w = rng.uniform(lo, hi, n)
    edges = x0 + np.concatenate([[0.0], np.cumsum(w)]) * (x1 - x0) / w.sum()
    out = [_q(v) for v in edges]
    out[0], out[-1] = x0, x1
    return out


def _door_x(x0: float, x1: float, avoid: list[float], rng, margin: float = 0.9) -> float:
    """A door position in ``[x0 + margin, x1 - margin]`` at least 1.2 m from ``avoid``."""
    lo, hi = x0 + margin, x1 - margin
    for _ in range(200):
        x = _q(rng.uniform(lo, hi))
        if all(abs(x - a) >= 1.2 for a in avoid):
            return x
    raise ValueError(f"no door position in [{lo}, {hi}] clear of {avoid}")


def room_kind(name: str) -> str:
    """``office``, ``meeting``, ``corridor`` (corridors and links) or ``open``."""
    head = name.split("_")[0]
    return {"link": "corridor"}.get(head, head)


@dataclass
class _Floor:
    """An office floor being drawn: the y levels of its bands (south to north: offices,
    corridor, middle band, corridor, offices), and the rooms and doors so far."""

    c: float  # corridor width
    ds: float  # depth of the south offices: the south corridor starts here
    hm: float  # depth of the middle band
    width: float
    dn: float  # depth of the north offices
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    fire: dict[str, list[float]] = field(default_factory=dict)  # fire-door x per corridor
    visits: list[tuple[str, float, float]] = field(default_factory=list)  # side, door x, room y

    @property
    def ys1(self) -> float:  # top of the south corridor
        return self.ds + self.c

    @property
    def yn0(self) -> float:  # bottom of the north corridor
        return self.ys1 + self.hm

    @property
    def yn1(self) -> float:  # top of the north corridor
        return self.yn0 + self.c

    def corridor_at(self, side: str, x: float) -> str:
        """The corridor section of ``side`` ("s" or "n") at ``x``."""
        return f"corridor_{side}{sum(x > f for f in self.fire[side]) + 1}"

    def room_off_corridor(self, name, side, bounds, wall_y, x, visit=True, width=DOOR_W):
        """A room with its door at ``x`` on the corridor wall ``wall_y`` of ``side``."""
        self.rooms.append(Room(name, bounds))
        self.doors.append(
            Door(f"{name}_door", (name, self.corridor_at(side, x)), (x, wall_y), "x", width)
        )
        if visit:
            self.visits.append((side, x, (bounds[1] + bounds[3]) / 2))


def _corridors(f: _Floor, config: OfficeConfig, edges: dict[str, list[float]]) -> None:
    """Both corridors, split by fire doors at office edges near equal spacing."""
    for side, (y0, y1) in (("s", (f.ds, f.ys1)), ("n", (f.yn0, f.yn1))):
        inner = edges[side][1:-1]
        wanted = (f.width * (k + 1) / (config.fire_doors + 1) for k in range(config.fire_doors))
        cuts = sorted({min(inner, key=lambda e: abs(e - w)) for w in wanted} if inner else set())
        f.fire[side] = cuts
        for k, (a, b) in enumerate(itertools.pairwise([0.0, *cuts, f.width])):
            f.rooms.append(Room(f"corridor_{side}{k + 1}", (a, y0, b, y1)))
        for k, x in enumerate(cuts):
            pair = (f"corridor_{side}{k + 1}", f"corridor_{side}{k + 2}")
            f.doors.append(Door(f"fire_{side}{k + 1}", pair, (x, (y0 + y1) / 2), "y", f.c - 0.3))


def _links(f: _Floor) -> None:
    """The links joining the corridors at both ends of the building."""
    for tag, (x0, x1) in (("w", (0.0, f.c)), ("e", (_q(f.width - f.c), f.width))):
        name, xm = f"link_{tag}", (x0 + x1) / 2
        f.rooms.append(Room(name, (x0, f.ys1, x1, f.yn0)))
        for side, y in (("s", f.ys1), ("n", f.yn0)):
            door = (name, f.corridor_at(side, xm))
            f.doors.append(Door(f"{name}_{side}", door, (xm, y), "x", f.c - 0.3))


def _office_rows(f: _Floor, config: OfficeConfig, edges: dict[str, list[float]], rng) -> None:
    """The office rows, with an occasional connecting door between neighbours."""
    top = _q(f.yn1 + f.dn)
    for side, (y0, y1), wall_y in (("s", (0.0, f.ds), f.ds), ("n", (f.yn1, top), f.yn1)):
        names = []
        for k, (a, b) in enumerate(itertools.pairwise(edges[side])):
            names.append(f"office_{side}{k + 1:02d}")
            f.room_off_corridor(names[-1], side, (a, y0, b, y1), wall_y, _door_x(a, b, [], rng))
        for k in range(len(names) - 1):
            if rng.random() < config.suite_p:
                y = _q((y0 + y1) / 2 + rng.uniform(-0.8, 0.8))
                pair = (names[k], names[k + 1])
                f.doors.append(Door("_".join(pair), pair, (edges[side][k + 1], y), "y"))


def _middle_band(f: _Floor, config: OfficeConfig, rng) -> tuple[float, float, dict]:
    """Meeting-room columns either side of the open area; ``(xo0, xo1, open doors' x)``."""
    span0, span1 = f.c, _q(f.width - f.c)
    wo = _q(rng.uniform(*config.open_m))
    slack = span1 - span0 - wo - 2 * config.meeting_width_m[0]
    xo0 = _q(span0 + config.meeting_width_m[0] + rng.uniform(0.3, 0.7) * slack)
    xo1 = _q(xo0 + wo)
    columns = [
        *_partition(span0, xo0, config.meeting_width_m, rng),
        *_partition(xo1, span1, config.meeting_width_m, rng),
    ]
    k = 0
    for a, b in itertools.pairwise(columns):
        if a == xo0:
            continue  # the open area
        k += 1
        split = _q(f.ys1 + f.hm * rng.uniform(0.42, 0.58))
        for side, (y0, y1), wall_y in (("s", (f.ys1, split), f.ys1), ("n", (split, f.yn0), f.yn0)):
            x = _door_x(a, b, f.fire[side], rng)
            f.room_off_corridor(f"meeting_{side}{k:02d}", side, (a, y0, b, y1), wall_y, x)
    f.rooms.append(Room("open", (xo0, f.ys1, xo1, f.yn0)))
    open_doors: dict[str, list[float]] = {}
    for side, wall_y in (("s", f.ys1), ("n", f.yn0)):
        xs = []
        for j, frac in enumerate((0.25, 0.75)):
            mid = xo0 + frac * wo
            xs.append(_door_x(mid - 1.5, mid + 1.5, f.fire[side], rng, margin=0.0))
            pair = ("open", f.corridor_at(side, xs[-1]))
            f.doors.append(Door(f"open_{side}{j + 1}", pair, (xs[-1], wall_y), "x", WIDE_DOOR_W))
        open_doors[side] = xs
    return xo0, xo1, open_doors


def office_plan(config: OfficeConfig = OfficeConfig()) -> FloorPlan:
    """The office floor drawn from ``config.seed`` (see the module docstring): its bands'
    sizes, then corridors, links, office rows and the middle band, in that order."""
    rng = np.random.default_rng(config.seed)
    c = _q(rng.uniform(*config.corridor_m))
    ds, dn = (_q(rng.uniform(*config.office_depth_m)) for _ in range(2))
    hm = _q(rng.uniform(*config.band_m))
    f = _Floor(c=c, ds=ds, hm=hm, width=_q(rng.uniform(*config.width_m)), dn=dn)
    edges = {side: _partition(0.0, f.width, config.office_width_m, rng) for side in ("s", "n")}
    _corridors(f, config, edges)
    _links(f)
    _office_rows(f, config, edges, rng)
    xo0, xo1, open_doors = _middle_band(f, config, rng)
    geometry = {
        "c": c, "ds": ds, "ys1": f.ys1, "yn0": f.yn0, "yn1": f.yn1, "width": f.width,
        "xo0": xo0, "xo1": xo1,
    }  # fmt: skip
    route = _teach_route(geometry, f.visits, open_doors)
    plan = FloorPlan(name="office", rooms=tuple(f.rooms), doors=tuple(f.doors), teach_route=route)
    return replace(plan, wall_texture=OfficeWalls(plan, config.seed, config.designs))


def _teach_route(g: dict[str, float], visits, open_doors) -> tuple[tuple[float, float, float], ...]:
    """Waypoints ``(x, y, yaw)`` of the teach route (see the module docstring)."""
    ysc, ync = (g["ds"] + g["ys1"]) / 2, (g["yn0"] + g["yn1"]) / 2
    xw, xe = g["c"] / 2, g["width"] - g["c"] / 2
    m = 1.5  # the open-area loop's distance from its walls
    pts: list[tuple[float, float]] = [(xw, ysc)]
    xa, xb = open_doors["s"][0], open_doors["n"][0]
    south = sorted([(x, y) for s, x, y in visits if s == "s"] + [(xa, math.nan)])
    for x, y in south:
        pts.append((x, ysc))
        if math.isnan(y):  # the open area: a loop inside, across to the north corridor
            lo, hi = g["ys1"] + m, g["yn0"] - m
            pts += [(xa, lo), (g["xo0"] + m, lo), (g["xo0"] + m, hi), (xb, hi), (xb, ync),
                    (xb, hi), (g["xo1"] - m, hi), (g["xo1"] - m, lo), (xa, lo)]  # fmt: skip
        else:
            pts.append((x, y))
        pts.append((x, ysc))
    pts += [(xe, ysc), (xe, ync)]
    north = sorted(((x, y) for s, x, y in visits if s == "n"), reverse=True)
    for x, y in north:
        pts += [(x, ync), (x, y), (x, ync)]
    pts += [(xw, ync), (xw, ysc)]
    dedup = [p for i, p in enumerate(pts) if i == 0 or p != pts[i - 1]]
    out = []
    for i, (x, y) in enumerate(dedup):
        nx, ny = dedup[i + 1] if i + 1 < len(dedup) else dedup[1]
        out.append((float(x), float(y), float(math.atan2(ny - y, nx - x))))
    return tuple(out)


class OfficeWalls:
    """Wall textures of an office plan: a shared pool of fixture panels per room kind,
    laid out afresh on every wall.

    Called as ``walls(segment, world_seed, ppm)`` by the renderer for every wall face
    (:attr:`topo_nav.sim.floorplan.FloorPlan.wall_texture`); returns an RGB image of
    ``wall_height * ppm`` rows and ``segment.length * ppm`` columns. Every wall of a
    kind has the kind's material and colour (its own shading); on it sit panels drawn
    at random from the kind's pool of ``4 * designs`` panels (:meth:`panel`: the fixtures of a
    short wall by :func:`topo_nav.sim.textures.wall_texture`), side by side in a random
    order (:meth:`layout`); then the whole wall gets a small colour cast. The same
    posters, shelves and whiteboards thus recur across rooms, never in the same order.
    """

    def __init__(self, plan: FloorPlan, seed: int, designs: int) -> None:
        self.height = plan.wall_height
        self.seed = seed
        self.panels = designs * 4
        self.plates = _door_plates(plan)

    def panel(self, kind: str, k: int, world_seed: int, ppm: int):
        """Panel ``k`` of room kind ``kind``: RGB image and the mask of its fixtures."""
        return _panel(kind, k, self.seed, world_seed, self.height, ppm)

    def layout(self, seg: Segment, world_seed: int, ppm: int) -> list[tuple[int, int]]:
        """``(panel, first column)`` of each panel on the wall face ``seg``."""
        rng = self._rng(seg, world_seed)
        kind, cols = room_kind(seg.owner), max(2, round(seg.length * ppm))
        out, x = [], 0
        while x < cols:
            k = int(rng.integers(self.panels))
            out.append((k, x))
            x += self.panel(kind, k, world_seed, ppm)[0].shape[1]
        return out

    def _rng(self, seg: Segment, world_seed: int) -> np.random.Generator:
        key = textures.stable_seed(world_seed, self.seed, "office-wall", seg.owner, seg.a, seg.b)
        return np.random.default_rng(key)

    def __call__(self, seg: Segment, world_seed: int, ppm: int) -> NDArray[np.uint8]:
        kind = room_kind(seg.owner)
        rows, cols = round(self.height * ppm), max(2, round(seg.length * ppm))
        paint = np.random.default_rng(textures.stable_seed(world_seed, self.seed, kind, "paint"))
        # The kind's colour (drawn first, the same for every wall), then this wall's shading.
        colour = textures.material(MATERIALS[kind], (2, 2), paint)[0, 0].astype(np.float32)
        img = textures.material(MATERIALS[kind], (rows, cols), self._rng(seg, world_seed))
        img = img.astype(np.float32) * (colour / np.maximum(img.mean(axis=(0, 1)), 1.0))
        for k, x in self.layout(seg, world_seed, ppm):
            tex, mask = self.panel(kind, k, world_seed, ppm)
            w = min(tex.shape[1], cols - x)
            view = img[:, x : x + w]
            view[mask[:, :w]] = tex[:, :w][mask[:, :w]]
        img *= (1.0 + self._rng(seg, world_seed).uniform(-0.08, 0.08, 3)).astype(np.float32)
        skirting = int(0.08 * ppm)
        img[rows - skirting :] *= 0.4
        img = np.clip(img, 0, 255).astype(np.uint8)
        for end, label in self.plates.get((seg.a, seg.b), ()):
            _draw_plate(img, end, label, ppm)
        return img


PANEL_M = (0.8, 2.0)  # panel widths, metres


@functools.lru_cache(maxsize=256)
def _panel(kind: str, k: int, seed: int, world_seed: int, height: float, ppm: int):
    """A short wall's fixtures: ``wall_texture`` draws the material and then the
    fixtures from one generator, so the material alone from the same seed tells them
    apart. The skirting is left to the wall."""
    key = textures.stable_seed(world_seed, seed, kind, "panel", k)
    width = float(np.random.default_rng(key).uniform(*PANEL_M))
    tex = textures.wall_texture(width, height, MATERIALS[kind], key, ppm)
    bare = textures.material(MATERIALS[kind], tex.shape[:2], np.random.default_rng(key), ppm)
    mask = np.any(tex != bare, axis=2)
    mask[tex.shape[0] - int(0.08 * ppm) :] = False
    tex.setflags(write=False)
    mask.setflags(write=False)
    return tex, mask


def _door_plates(plan: FloorPlan) -> dict[tuple, list[tuple[str, str]]]:
    """Corridor wall faces that end at an office or meeting-room door: for each, which
    end (``"a"`` or ``"b"``) and the room's number."""
    from .plan import wall_segments

    out: dict[tuple, list[tuple[str, str]]] = {}
    h = plan.wall_thickness / 2
    for seg in wall_segments(plan):
        if room_kind(seg.owner) != "corridor":
            continue
        for d in plan.doors:
            if seg.owner not in d.rooms:
                continue
            other = d.rooms[1] if d.rooms[0] == seg.owner else d.rooms[0]
            if room_kind(other) not in ("office", "meeting"):
                continue
            reach = math.hypot(d.width / 2, h) + 1e-6
            for end, p in (("a", seg.a), ("b", seg.b)):
                if math.dist(p, d.position) <= reach:
                    label = other.split("_")[1].upper()
                    out.setdefault((seg.a, seg.b), []).append((end, label))
    return out


def _draw_plate(img: NDArray[np.uint8], end: str, label: str, ppm: int) -> None:
    """A room number plate 0.1 m from the wall's ``end``, 1.5 m above the floor."""
    import cv2

    h, w = img.shape[:2]
    pw, ph = int(0.26 * ppm), int(0.12 * ppm)
    gap = int(0.1 * ppm)
    if w < pw + 2 * gap:
        return
    x0 = gap if end == "b" else w - gap - pw  # column 0 is the segment's end b
    y0 = h - int(1.5 * ppm) - ph
    cv2.rectangle(img, (x0, y0), (x0 + pw, y0 + ph), (245, 245, 240), -1)
    cv2.rectangle(img, (x0, y0), (x0 + pw, y0 + ph), (40, 40, 40), max(1, ppm // 100))
    org = (x0 + int(0.02 * ppm), y0 + int(0.09 * ppm))
    font, thick = cv2.FONT_HERSHEY_SIMPLEX, max(1, ppm // 50)
    cv2.putText(img, label, org, font, ph / 34.0, (20, 20, 20), thick, cv2.LINE_AA)


def route_length(plan: FloorPlan) -> float:
    """Length of the plan's teach route in metres."""
    r = np.asarray(plan.teach_route)[:, :2]
    return float(np.hypot(*np.diff(r, axis=0).T).sum())
