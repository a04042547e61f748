"""Argument helpers shared by the commands: poses, image sizes, images, and choices.

Choices that the library defines (world names, direction estimators) are read from it
only when argparse first needs them (a membership test, or a help or error message),
so building the parser imports neither ``topo_nav.sim`` nor OpenCV.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..records import PoseXYZYaw
from ..vision.methods import METHODS

#: Camera names that ``--camera`` takes in the simulations (:func:`load_camera` reads them).
CAMERA_NAMES = ("equirect", "fisheye150")


class LibraryChoices:
    """The names in ``module:attribute`` (a dict's keys or a sequence).

    Read on first use, so a parser can be built without importing the module; argparse
    reads them when it checks a value and whenever it formats the option's help (``--help``,
    a usage error), and that imports it.
    """

    def __init__(self, *sources: str, sort: bool = True) -> None:
        self._sources = sources
        self._sort = sort
        self._names: tuple[str, ...] | None = None

    def names(self) -> tuple[str, ...]:
        """The choices, importing their modules the first time."""
        if self._names is None:
            found: list[str] = []
            for source in self._sources:
                module, attribute = source.split(":")
                found += list(getattr(importlib.import_module(module), attribute))
            self._names = tuple(sorted(found) if self._sort else found)
        return self._names

    def __contains__(self, value: object) -> bool:
        return value in self.names()

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())


#: The floor-plan worlds (``topo_nav.sim.floorplan.PRESETS``).
WORLDS = LibraryChoices("topo_nav.sim.floorplan:PRESETS")
#: The paper's landmark worlds (``topo_nav.sim.landmarks.LANDMARK_WORLDS``).
LANDMARK_WORLDS = LibraryChoices("topo_nav.sim.landmarks:LANDMARK_WORLDS", sort=False)
#: ``sim homing --world``: the landmark worlds, then the floor-plan worlds.
HOMING_WORLDS = LibraryChoices(
    "topo_nav.sim.landmarks:LANDMARK_WORLDS", "topo_nav.sim.floorplan:PRESETS", sort=False
)
#: ``--direction`` and ``--method``: ``auto`` (the camera's measured estimator) and every
#: estimator's name (``topo_nav.vision.methods``, which loads no OpenCV).
DIRECTIONS = ("auto", *METHODS)


class OldName(argparse.Action):
    """An option's old spelling (``new``: its name now): it stores into the new option's
    ``dest`` and leaves the spelling typed in ``<dest>_flag``, which the parser's
    defaults set to the new name, so that an error names the flag that was typed."""

    def __init__(self, option_strings: list[str], dest: str, new: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, **kwargs)
        self.new = new

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_flag", f"{option_string} (now {self.new})")


def feature_count(text: str) -> int:
    """``--features N``: a whole number of keypoints, at most ``MAX_FEATURES`` (each
    command checks its own least)."""
    from ..vision.features import MAX_FEATURES

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value > MAX_FEATURES:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_FEATURES}, got {value}")
    return value


def tile_scale(text: str) -> float:
    """``--tile-scale S``: a finite scale of the feature tiles' resolution, within
    :class:`~topo_nav.vision.tiles.TileConfig`'s bounds."""
    from ..vision.tiles import MAX_TILE_SCALE, MIN_TILE_SCALE

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not MIN_TILE_SCALE <= value <= MAX_TILE_SCALE:  # also refuses nan
        raise argparse.ArgumentTypeError(
            f"must lie in [{MIN_TILE_SCALE:g}, {MAX_TILE_SCALE:g}], got {text}"
        )
    return value


def mask_rectangle(text: str) -> tuple[float, float, float, float]:
    """``--mask L,T,R,B``: one rectangle of :mod:`topo_nav.vision.mask`, fractions of the
    image from 0 to 1."""
    from ..vision.mask import check_rectangles

    try:
        values = [float(v) for v in text.split(",")]
        if len(values) != 4:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected LEFT,TOP,RIGHT,BOTTOM (four fractions of the image), got {text!r}"
        ) from None
    try:
        return check_rectangles([values])[0]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_mask_argument(p: argparse.ArgumentParser) -> None:
    """``--mask L,T,R,B``, repeatable (:func:`mask_rectangle`, applied by :func:`with_mask`)."""
    p.add_argument(
        "--mask",
        type=mask_rectangle,
        action="append",
        metavar="L,T,R,B",
        help="a rectangle of the image that shows the robot itself (its chassis, a "
        "tripod), as fractions of the width and height from the top left: no keypoint is "
        "detected there; repeat for more (a map keeps its mask for following). Example: "
        "--mask 0,0.69,1,1 for a panorama's bottom 31%%",
    )


def with_mask(vision: Any, rectangles: list[Any] | None) -> Any:
    """``vision`` with ``--mask``'s rectangles (None: as it is)."""
    if not rectangles:
        return vision
    return replace(vision, mask_rectangles=tuple(rectangles))


def add_tile_scale_argument(p: argparse.ArgumentParser) -> None:
    """``--tile-scale S`` (:func:`tile_scale`, applied by :func:`with_tile_scale`)."""
    p.add_argument(
        "--tile-scale",
        type=tile_scale,
        default=None,
        metavar="S",
        help="detect on tiles at S times the image's resolution (panoramas, fisheyes; "
        "default 1): an XFeat panorama's view takes about a third of the time at 0.5, "
        "and answers wrong more often (BENCHMARKS.md, section tilt-fast)",
    )


def with_tile_scale(vision: Any, scale: float | None, camera: Any) -> Any:
    """``vision`` with its feature tiles at ``scale`` of the image's resolution (None:
    as it is); ``InputError`` where ``camera``'s features do not come from tiles."""
    if scale is None:
        return vision
    if vision.tiles is None:
        raise InputError(
            "--tile-scale needs features detected on tiles (a panorama's or a fisheye's "
            f"defaults); these of the {type(camera).__name__.lower()} camera come from the "
            "image itself"
        )
    vision = replace(vision, tiles=replace(vision.tiles, scale=scale))
    if vision.features.detector == "xfeat":
        from ..vision.matching import XFEAT_MIN_TILE_PX
        from ..vision.tiles import tile_size

        size = tile_size(camera, vision.tiles)
        if size < XFEAT_MIN_TILE_PX:
            print(
                f"topo-nav: warning: --tile-scale {scale:g} makes {size}-px tiles, under the "
                f"{XFEAT_MIN_TILE_PX} px below which XFeat is not the default; expect confident "
                "wrong directions (BENCHMARKS.md, section tilt-fast)",
                file=sys.stderr,
            )
    return vision


def parse_pose(text: str, flag: str = "--at", z: float = 1.0) -> PoseXYZYaw:
    """``"x,y,yaw"`` or ``"x,y,z,yaw"`` (metres, radians) -> ``(x, y, z, yaw)``; a
    missing ``z`` is ``z``. ``InputError`` naming ``flag`` otherwise."""
    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in (3, 4) or not all(math.isfinite(x) for x in v):
        raise InputError(f"{flag} must be x,y,yaw or x,y,z,yaw (metres, radians), got {text!r}")
    if len(v) == 3:
        return (v[0], v[1], float(z), v[2])
    return (v[0], v[1], v[2], v[3])


def seed_arg(text: str) -> int:
    """``--seed``'s argparse type: a whole number >= 0 (what ``numpy.random`` takes)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed is a whole number >= 0, got {text!r}")
    return value


def parse_size(text: str, flag: str = "--image-size", minimum: int = 8) -> tuple[int, int]:
    """``"512x256"`` -> ``(512, 256)``; ``InputError`` naming ``flag`` otherwise."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"{flag} must look like WIDTHxHEIGHT, got {text!r}") from None
    if w < minimum or h < minimum:
        raise InputError(f"{flag} must be at least {minimum}x{minimum}, got {text!r}")
    return w, h


def read_image(path: str | Path) -> Any:
    """A colour image (BGR uint8 array) from a file, size-checked from its header before
    decoding (:func:`topo_nav.files.images.read_image`); ``InputError`` naming the file
    when it is missing, unreadable, not an image, damaged or too small or large."""
    from ..files.images import read_image as read_checked

    return read_checked(path)


def follow_config(
    direction: str,
    camera: Any,
    planar: bool,
    on_no_direction: str = "law",
    threads: int | None = None,
) -> Any:
    """The :class:`~topo_nav.navigation.follow.FollowConfig` of ``--direction``,
    ``--on-no-direction`` and ``--threads``: ``auto`` takes the camera's default
    (:func:`topo_nav.vision.direction.best_method_for`)."""
    from ..navigation.follow import FollowConfig
    from ..vision.direction import best_method_for

    if direction == "auto":
        direction = best_method_for(camera, planar=planar)
    return FollowConfig(direction=direction, on_no_direction=on_no_direction, threads=threads)


def thread_count(text: str) -> int:
    """``--threads`` as argparse's ``type``: an integer in [1, ``MAX_THREADS``]."""
    from ..vision.features import MAX_THREADS

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 1 <= n <= MAX_THREADS:
        raise argparse.ArgumentTypeError(f"must be 1 to {MAX_THREADS}, got {n}")
    return n


def with_threads(vision: Any, threads: int | None) -> Any:
    """:func:`topo_nav.vision.matching.with_threads`, imported when a command runs."""
    from ..vision.matching import with_threads as on_threads

    return on_threads(vision, threads)


def add_threads_argument(p: argparse.ArgumentParser) -> None:
    """``--threads N``: the cores a view and its match may use (``FeatureConfig.threads``)."""
    p.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        metavar="N",
        help="cores a view and its match may use (default 1): a panorama's tiles are "
        "detected, and the match made, side by side; the answer is the same on any number "
        "(BENCHMARKS.md, section features)",
    )


def taught_worlds(meta: object, depth: int = 0) -> set[str]:
    """The rendered worlds a map's teach runs went through (its ``meta["source"]``, and
    each merged map's, down through merges of merges:
    :func:`~topo_nav.mapping.merge.source_world`); empty for a map of images or bags.
    ``meta`` is free metadata: whatever is not a teach run's record counts for none."""
    from ..mapping.merge import source_world

    if not isinstance(meta, dict) or depth > 32:
        return set()
    world = source_world(meta.get("source"))
    parts = meta.get("merged")
    found = set() if world is None else {world}
    for part in parts if isinstance(parts, list) else ():
        found |= taught_worlds(part, depth + 1)
    return found


def check_taught_world(m: Any, world: str, path: str | Path) -> None:
    """``InputError`` where the map ``m`` at ``path`` was taught in other rendered worlds
    than ``world``: its nodes' views are of another place, and every leg would fail."""
    worlds = taught_worlds(m.meta)
    if worlds and world not in worlds:
        raise InputError(
            f"{path}: the map was taught in the world {', '.join(sorted(worlds))}, not {world}"
        )
