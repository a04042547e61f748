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

from .camera import (
    AE_MAX_GAIN,
    AE_TAU_S,
    BLUR_EXPOSURE_S,
    camera_offset,
    exposure_lag,
    motion_blur,
    project,
)
from .furniture import CLEARANCE_M, furnish, rearrange_walls, with_obstacles
from .lighting import D0_M, DIM_GAIN, WARM_BGR, Lighting, light_factor, lighting_for, room_index
from .occluders import Box, Walker, draw_occluders
from .people import crowd
from .spec import NAMES, Conditions
from .view import ConditionedView

__all__ = [
    "AE_MAX_GAIN",
    "AE_TAU_S",
    "BLUR_EXPOSURE_S",
    "CLEARANCE_M",
    "D0_M",
    "DIM_GAIN",
    "NAMES",
    "WARM_BGR",
    "Box",
    "ConditionedView",
    "Conditions",
    "Lighting",
    "Walker",
    "camera_offset",
    "crowd",
    "draw_occluders",
    "exposure_lag",
    "furnish",
    "light_factor",
    "lighting_for",
    "motion_blur",
    "project",
    "rearrange_walls",
    "room_index",
    "with_obstacles",
]
