"""topo_nav: vision-only topological navigation built on bearing-only visual homing.

The homing law is Liu, Pradalier, Chen and Siegwart, "A bearing-only 2D/3D-homing
method under a visual servoing framework" (the paper's equations are cited in the
docstrings as Eq. N).

The package is built in wings, each importing only those below it:
:mod:`topo_nav.core` (numpy only) < :mod:`topo_nav.vision` < :mod:`topo_nav.mapping` <
:mod:`topo_nav.navigation`, with :mod:`topo_nav.io` (files, bags, robots),
:mod:`topo_nav.sim` (worlds, renderer), :mod:`topo_nav.runlog` (MCAP, rerun) and
:mod:`topo_nav.commands` (the ``topo-nav`` CLI) at the edges. The main API is re-exported
here and resolves lazily, so ``import topo_nav`` stays cheap.
"""

import logging as _logging
from typing import Any as _Any

from ._exports import lazy_exports as _lazy_exports
from .version import package_version as _package_version

_logging.getLogger(__name__).addHandler(_logging.NullHandler())

_api, _exported, _dir = _lazy_exports(
    __name__,
    {
        ".core.homing": ("HomingConfig", "HomingController", "homing_vector"),
        ".core.bearings": ("check_bearings", "separation_angles"),
        ".core.snapshot": ("Snapshot",),
        ".vision.camera": ("Equirectangular", "Fisheye", "Pinhole"),
        ".vision.matching": ("VisionConfig", "match_snapshots", "snapshot_from_image"),
        ".vision.direction": ("estimate_home_direction",),
        ".io.calibration": ("load_camera",),
        ".mapping.topomap": ("TopoMap",),
        ".mapping.store": ("load_map", "save_map"),
        ".mapping.builder": ("MapBuilder", "MapBuilderConfig", "build_map"),
        ".mapping.localise": ("Localiser", "LocaliserConfig"),
        ".navigation.robot": ("Observation", "Robot", "RobotSilent"),
        ".navigation.planner": ("plan_route",),
        ".navigation.follow": ("FollowConfig", "RouteFollower"),
        ".errors": ("InputError", "TopoNavError"),
    },
)
__all__ = ["__version__", *_api]


def __getattr__(name: str) -> _Any:
    """The lazy API, and ``__version__`` (looked up on first use: :mod:`.version`)."""
    if name == "__version__":
        return _package_version()
    return _exported(name)


_WINGS = (
    "commands", "core", "files", "io", "mapping", "navigation", "ros2", "runlog", "sim", "vision",
)  # fmt: skip


def __dir__() -> list[str]:
    """The public API and the wings; nothing this file needed to build them."""
    return sorted({"__version__", *_dir(), *_WINGS})
