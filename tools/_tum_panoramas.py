"""Real photographs set into panoramas: the TUM frames as a level 360-degree camera, or a
fisheye, would have seen them (``tools/bench_real_panoramas.py``, ``tools/bench_gate.py``).

Each of the 17 TUM fr3 long-office frames (real pixels, motion-capture poses) is
resampled into a view of the other camera in a *level* body frame: the photograph's own
heading plus a seeded random turn, the world's vertical as its z axis (the motion
capture's z is up; the Kinect looks about 27 deg down at the desk). Every pixel of the new
view whose ray the photograph saw takes its colour; the rest is black. Resampling is done
at twice the view's size and then averaged down (``cv2.INTER_AREA``), as a camera's optics
would blur. A 2048 x 1024 panorama keeps 0.6 of the photograph's 535 pixels a radian.

The photograph's border is no scene: corners detected on it move with the camera. So
:meth:`TumPanoramas.inside` keeps only the keypoints whose rays land
:data:`BORDER_PX` or more inside the photograph.

Two views of these are a level pair whose true direction home is known: the camera
centres' offset in the current view's frame. The pairs kept are those at least
``min_distance_m`` and under ``max_distance_m`` apart whose move is within
``max_elevation_deg`` of the horizontal (a tripod's panoramas keep one height; an upright
solver's answer is horizontal).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal, get_args

import cv2
import numpy as np
from numpy.typing import NDArray

from topo_nav.core.epipolar import essential_from_pose
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.core.snapshot import Snapshot
from topo_nav.io.tum import TumFrame, load_tum
from topo_nav.vision.camera import (
    PIXEL_CENTRE,
    Camera,
    Equirectangular,
    Fisheye,
    Pinhole,
    bearing_grid,
)

BORDER_PX = 24  # keypoints this close to the photograph's border (its own pixels) are dropped
SUPERSAMPLE = 2  # the view is resampled at this many times its size, then averaged down


@dataclass(frozen=True)
class TumPanoramas:
    """The TUM frames as views of ``camera``: images, level frames and the pairs."""

    camera: Camera
    frames: tuple[TumFrame, ...]
    photo: Camera  # the TUM pinhole
    world_from_view: tuple[NDArray[np.float64], ...]  # each view's level body frame
    images: tuple[NDArray[np.uint8], ...]
    pairs: tuple[tuple[int, int], ...]

    def truth(self, i: int, j: int) -> NDArray[np.float64]:
        """Unit direction from view ``i``'s centre to view ``j``'s, in view ``i``'s frame."""
        d = self.world_from_view[i].T @ (self.frames[j].position - self.frames[i].position)
        return d / np.linalg.norm(d)

    def essential(self, i: int, j: int) -> NDArray[np.float64]:
        """The true essential matrix of view ``i`` (current) and view ``j`` (home), in
        ``core.epipolar``'s convention ``P_c = R P_h + t``."""
        R = self.world_from_view[i].T @ self.world_from_view[j]
        return essential_from_pose(R, self.truth(i, j))

    def as_jpeg(self) -> TumPanoramas:
        """These views as a folder of JPEG files holds them: each image written as a JPEG
        (OpenCV's default quality, 95) and read back."""
        return replace(self, images=tuple(_jpeg(im) for im in self.images))

    def relit(self, kind: Light, rng: np.random.Generator) -> TumPanoramas:
        """These views as shots taken under their own light, each drawn on its own (seeded):
        :data:`LIGHTS` names the kinds (:func:`relight`). ``dim`` darkens the odd views
        alone, so that a pair holds none, one or two dim shots by the views it joins, the
        same views at every size."""
        return replace(
            self,
            images=tuple(
                im if kind == "dim" and k % 2 == 0 else relight(im, kind, rng)
                for k, im in enumerate(self.images)
            ),
        )

    def inside(self, k: int, view: Snapshot) -> Snapshot:
        """View ``k``'s features whose rays land :data:`BORDER_PX` inside the photograph."""
        px, seen = _photo_pixels(self.photo, self.frames[k], self.world_from_view[k], view.bearings)
        w, h = self.photo.width, self.photo.height
        keep = seen & np.all((px > BORDER_PX) & (px < np.array([w, h]) - BORDER_PX), axis=1)
        return Snapshot(view.keypoints_px[keep], view.bearings[keep], view.descriptors[keep])


#: The changes of light :func:`relight` makes, one draw a shot.
Light = Literal["exposure", "white-balance", "dim", "soft"]
LIGHTS: tuple[Light, ...] = get_args(Light)


def relight(image: NDArray[np.uint8], kind: Light, rng: np.random.Generator) -> NDArray[np.uint8]:
    """``image`` as another shot of a camera would have taken it.

    Parameters
    ----------
    image
        (H, W, 3) uint8, BGR.
    kind
        ``exposure``: a gain of 0.5-1.5 and a gamma of 0.7-1.4 (auto-exposure from shot
        to shot); ``white-balance``: each channel's gain 0.8-1.2; ``dim``: half the light
        and gamma 1.5 with sensor noise of 6 grey levels (a dim room's high gain);
        ``soft``: a Gaussian blur of 1.2 px (a stitched 360 camera's soft lens).
    rng
        Where the gains and the noise are drawn, in that order.

    Returns
    -------
    The shot: (H, W, 3) uint8, BGR.
    """
    if kind not in LIGHTS:
        raise ValueError(f"light must be one of {LIGHTS}, got {kind!r}")
    x = image.astype(np.float64) / 255.0
    if kind == "exposure":
        gain, gamma = rng.uniform(0.5, 1.5), rng.uniform(0.7, 1.4)
        x = np.clip(x * gain, 0.0, 1.0) ** gamma
    elif kind == "white-balance":
        x = x * rng.uniform(0.8, 1.2, 3)
    elif kind == "dim":
        x = (0.5 * x) ** 1.5 + rng.normal(0.0, 6.0 / 255.0, x.shape)
    else:
        x = cv2.GaussianBlur(x, (0, 0), 1.2)
    return np.clip(np.rint(255.0 * x), 0, 255).astype(np.uint8)


def _jpeg(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    ok, data = cv2.imencode(".jpg", image)
    if not ok:
        raise ValueError(f"OpenCV cannot write a {image.shape} image as a JPEG")
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


def _photo_pixels(
    photo: Camera, frame: TumFrame, world_from_view: NDArray[np.float64], body: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The photograph's pixels of body-frame rays of its view, and which of them it saw."""
    return photo.pixels_from_bearings(body @ (frame.world_from_camera.T @ world_from_view).T)


def scaled_camera(camera: Fisheye | Pinhole, factor: float) -> Fisheye | Pinhole:
    """``camera`` for images ``factor`` times the size (the same field, the focal length
    scaled, OpenCV's pixel centres kept at integers)."""
    K = camera.K.copy()
    K[:2] *= factor
    K[:2, 2] = (camera.K[:2, 2] + PIXEL_CENTRE) * factor - PIXEL_CENTRE
    size = {"width": round(camera.width * factor), "height": round(camera.height * factor)}
    return replace(camera, K=K, **size)


def _larger(camera: Camera, factor: int) -> Camera:
    if isinstance(camera, Equirectangular):
        return Equirectangular(camera.width * factor, camera.height * factor)
    if isinstance(camera, Fisheye):
        return scaled_camera(camera, factor)
    raise ValueError(f"a panorama or a fisheye, got {type(camera).__name__}")


def load(
    data: Path,
    camera: Camera,
    seed: int = 0,
    max_distance_m: float = 1.0,
    min_distance_m: float = 0.0,
    max_elevation_deg: float = 5.0,
    turn_deg: float = 180.0,
    only: tuple[int, ...] | None = None,
) -> TumPanoramas:
    """The TUM sequence at ``data`` as views of ``camera``, each turned by a heading drawn
    uniformly within ``turn_deg`` of the photograph's (seeded; a fisheye's field must
    still hold the photograph), and its level pairs (module docstring). ``only``: these
    frames alone (numbered in the whole sequence), turned as in the whole."""
    seq = load_tum(data)
    turn = np.radians(np.random.default_rng(seed).uniform(-turn_deg, turn_deg, len(seq.frames)))
    keep = range(len(seq.frames)) if only is None else only
    frames = tuple(seq.frames[k] for k in keep)
    turn = turn[list(keep)]
    world_from_view = []
    for f, a in zip(frames, turn, strict=True):
        axis = f.world_from_camera @ np.array([0.0, 0.0, 1.0])  # the optical axis, in the world
        world_from_view.append(rotation_from_rpy(0.0, 0.0, np.arctan2(axis[1], axis[0]) + a))
    pairs = []
    for i, fi in enumerate(frames):
        for j, fj in enumerate(frames):
            d = fj.position - fi.position
            dist = float(np.linalg.norm(d))
            if i != j and min_distance_m <= dist < max_distance_m:
                if abs(d[2]) < dist * np.sin(np.radians(max_elevation_deg)):
                    pairs.append((i, j))
    big = _larger(camera, SUPERSAMPLE)
    rays = bearing_grid(big).reshape(-1, 3) @ big.body_from_camera.T
    images = []
    for f, w in zip(frames, world_from_view, strict=True):
        px, seen = _photo_pixels(seq.camera, f, w, rays)
        xy = np.where(seen[:, None], px - PIXEL_CENTRE, -1.0e4).astype(np.float32)
        maps = xy.reshape(big.height, big.width, 2)
        photo = cv2.imread(str(f.image_path), cv2.IMREAD_COLOR)
        view = cv2.remap(
            photo,
            maps[..., 0],
            maps[..., 1],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
        size = (camera.width, camera.height)
        images.append(cv2.resize(view, size, interpolation=cv2.INTER_AREA))
    return TumPanoramas(
        camera, frames, seq.camera, tuple(world_from_view), tuple(images), tuple(pairs)
    )
