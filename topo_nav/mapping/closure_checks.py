"""What a verified match must also show to become a loop closure: inliers all round the
view (:func:`column_spread`) and, on a ground robot's map, a way home a robot can follow.

A closure is an edge a robot homes along. Where the teach run's odometry knows both
keyframes (:func:`odometry_applies`), the closure's home direction must point the way the
odometry says (:func:`against_odometry`). Where it does not, a merge of maps taught apart,
a closure made by ``map build --extend`` or a map's closures searched again
(``close_loops``), the direction must still be one a robot could home on from both ends
(:func:`cannot_home`), unless they are views of one place: look-alike places that verify
with hundreds of inliers fit a pose the camera's gate refuses, or whose sign its flags
doubt.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..records import PoseXYZYaw
from ..vision.camera import Camera
from ..vision.camera_direction import home_along
from ..vision.matching import ViewMatch
from .builder_config import MapBuilderConfig


def column_spread(x_px: np.ndarray, width: int, bands: int, min_count: int = 2) -> int:
    """How many of ``bands`` equal column bands of an image ``width`` pixels wide hold
    at least ``min_count`` of the points at columns ``x_px`` ``(N,)`` (pixels).

    On an equirectangular panorama a band is an arc of azimuth (360 / ``bands``
    degrees), so the count says how far round the view a set of matches reaches.
    """
    x = np.asarray(x_px, dtype=float).reshape(-1)
    if width < 1 or bands < 1:
        raise ValueError(f"width and bands must be at least 1, got {width} and {bands}")
    band = np.clip((x * bands / width).astype(int), 0, bands - 1)
    return int(np.count_nonzero(np.bincount(band, minlength=bands) >= min_count))


def checks_on(vm: ViewMatch, config: MapBuilderConfig) -> bool:
    """Whether a closure's direction is checked at all: a level match (a ground robot's
    map) with ``loop_turn_deg`` under 180."""
    return vm.planar and config.loop_turn_deg < 180


def odometry_applies(
    vm: ViewMatch, a: PoseXYZYaw | None, b: PoseXYZYaw | None, config: MapBuilderConfig
) -> bool:
    """Whether :func:`against_odometry` can judge: both poses, ``loop_check_min_m`` or
    more apart, and the check on (:func:`checks_on`)."""
    if a is None or b is None or not checks_on(vm, config):
        return False
    return math.hypot(b[0] - a[0], b[1] - a[1]) >= config.loop_check_min_m


def against_odometry(
    vm: ViewMatch,
    a: PoseXYZYaw | None,
    b: PoseXYZYaw | None,
    camera: Camera,
    config: MapBuilderConfig,
) -> bool:
    """Whether a loop closure's match ``vm`` (``a``'s view against ``b``'s) contradicts the
    teach run's odometry poses ``a`` and ``b``: where they lie ``loop_check_min_m`` or more
    apart on a ground robot's map, the closure needs a direction a robot could home on
    (:func:`~topo_nav.vision.camera_direction.home_along`: the gate passes it, no flag doubts it)
    within ``loop_turn_deg`` of the odometry's way (``MapBuilderConfig``). False where the
    odometry cannot say: a pose missing, closer than ``loop_check_min_m``, or a match off
    the plane (:func:`odometry_applies`)."""
    if not odometry_applies(vm, a, b, config):
        return False
    assert a is not None and b is not None  # odometry_applies says so
    home = home_along(vm, camera, config.seed)
    if home is None or home.at_home:  # no way home, or one place where the odometry says two
        return True
    got = math.atan2(home.vector[1], home.vector[0])
    turn = math.remainder(got - odometry_way(a, b), math.tau)
    return abs(turn) > math.radians(config.loop_turn_deg)


def cannot_home(
    vm: ViewMatch, back: Callable[[], ViewMatch], camera: Camera, config: MapBuilderConfig
) -> bool:
    """Whether a robot could not home along a loop closure where no odometry knows its
    keyframes: on a ground robot's map (:func:`checks_on`) the gate refuses the direction
    of its match ``vm`` or of the other end's (``back()``, matched only when needed), or a
    flag doubts it (:func:`~topo_nav.vision.camera_direction.home_along`). Where either end sees
    two views of one place (``at_home``) there is no leg to home along: the other end's
    direction then rests on the few inliers that show parallax, whose sign a flag rightly
    doubts."""
    if not checks_on(vm, config):
        return False
    there = home_along(vm, camera, config.seed)
    if there is not None and there.at_home:
        return False
    here = home_along(back(), camera, config.seed)
    if here is not None and here.at_home:
        return False
    return there is None or here is None


def odometry_way(a: PoseXYZYaw, b: PoseXYZYaw) -> float:
    """The azimuth (radians, 0 straight ahead, positive to the left) of pose ``b`` seen
    from pose ``a`` in ``a``'s body frame, on the ground plane."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    c, s = math.cos(a[3]), math.sin(a[3])
    return math.atan2(-s * dx + c * dy, c * dx + s * dy)
