"""The conditioned view: the world rendered frame by frame under :class:`Conditions`."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..floorplan import World
from ..render import render
from .camera import AE_MAX_GAIN, BLUR_EXPOSURE_S, camera_offset, exposure_lag, motion_blur
from .furniture import furnish, rearrange_walls, with_obstacles
from .lighting import light_factor, lighting_for
from .occluders import Box, Walker, draw_occluders
from .people import crowd
from .spec import Conditions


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
                from ..floorplan import densify_route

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
