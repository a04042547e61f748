"""Camera models: pixels to unit bearings and back.

Pixel coordinates everywhere in topo_nav put pixel centres at ``i + 0.5`` (pixel
``i`` spans ``[i, i + 1)``; x right, y down). OpenCV puts pixel centres at integers,
so a calibration matrix ``K`` from OpenCV is used with that half-pixel shift inside
this module, and OpenCV keypoints become topo_nav pixels by adding
:data:`PIXEL_CENTRE` (see :func:`pixels_from_opencv`).

- :class:`Equirectangular` returns bearings in the body frame (REP 103: x forward,
  y left, z up): column u, row v map to azimuth ``pi (1 - 2 u / width)`` and
  elevation ``pi (1/2 - v / height)``.
- :class:`Fisheye` (OpenCV's fisheye model, Kannala-Brandt equidistant) and
  :class:`Pinhole` (OpenCV's pinhole distortion model) return bearings in OpenCV's
  optical frame (x right, y down, z forward); their ``body_from_camera`` is the
  forward-looking mount, so body bearings are ``b @ cam.body_from_camera.T``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _distortion
from ._camera_checks import (
    check_distortion,
    check_matrix,
    check_pixels,
    check_rays,
    check_size,
    short,
)

PIXEL_CENTRE = 0.5
"""Coordinate of pixel 0's centre in topo_nav pixels (OpenCV's is 0)."""

BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Forward-looking mount: optical z -> body x, optical x -> body -y, optical y -> body -z."""
BODY_FROM_OPTICAL.setflags(write=False)
_IDENTITY = np.eye(3)
_IDENTITY.setflags(write=False)

MODELS = ("equirectangular", "fisheye", "pinhole")


def pixels_from_opencv(points: ArrayLike) -> NDArray[np.float64]:
    """Shift OpenCV pixel coordinates (centres at integers) to topo_nav's (centres at i + 0.5)."""
    return np.asarray(points, dtype=np.float64).reshape(-1, 2) + PIXEL_CENTRE


class _Camera:
    """Shared value semantics (equality, hashing) for the frozen camera dataclasses."""

    width: int
    height: int

    def _key(self) -> tuple[Any, ...]:
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and self._key() == other._key()  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self).__name__, *self._key()))

    def in_image(self, px: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether pixel coordinates ``(N, 2)`` lie inside the image."""
        return (
            (px[:, 0] >= 0) & (px[:, 0] < self.width) & (px[:, 1] >= 0) & (px[:, 1] < self.height)
        )


@dataclass(frozen=True, eq=False)
class Equirectangular(_Camera):
    """A full 360 x 180 degree panorama; bearings in the body frame (REP 103).

    Column ``u`` maps to azimuth ``pi (1 - 2 u / width)`` (the centre column looks
    along +x, the left edge straight behind, the left half is the robot's left) and
    row ``v`` to elevation ``pi (1/2 - v / height)``.
    """

    width: int
    height: int

    def __post_init__(self) -> None:
        check_size(self.width, self.height)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    def _key(self) -> tuple[Any, ...]:
        return (int(self.width), int(self.height))

    @property
    def body_from_camera(self) -> NDArray[np.float64]:
        """Identity: the bearings are already in the body frame."""
        return _IDENTITY

    def bearings_from_pixels(self, px: ArrayLike) -> NDArray[np.float64]:
        """Unit bearings ``(N, 3)`` (body frame) of pixel coordinates ``(N, 2)``."""
        p = check_pixels(px)
        az = np.pi * (1.0 - 2.0 * p[:, 0] / self.width)
        el = np.pi * (0.5 - p[:, 1] / self.height)
        ce = np.cos(el)
        return np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], axis=1)

    def pixels_from_bearings(self, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Pixels ``(N, 2)`` of bearings ``(N, 3)`` and a visibility mask (all but zero rows)."""
        r = check_rays(b)
        n = np.linalg.norm(r, axis=1)
        ok = np.isfinite(n) & (n > 0)
        az = np.arctan2(r[:, 1], r[:, 0])
        el = np.arcsin(np.clip(r[:, 2] / np.where(ok, n, 1.0), -1.0, 1.0))
        u = np.mod(self.width * (1.0 - az / np.pi) / 2.0, self.width)
        v = np.clip(self.height * (0.5 - el / np.pi), 0.0, np.nextafter(self.height, 0))
        return np.stack([u, v], axis=1), ok


def _fisheye_poly(theta: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    t2 = theta * theta
    return theta * (1.0 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))


def _fisheye_slope(theta: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    t2 = theta * theta
    return 1.0 + t2 * (3 * d[0] + t2 * (5 * d[1] + t2 * (7 * d[2] + t2 * 9 * d[3])))


def _monotonic_limit(slope: Any, upper: float) -> float:
    """Largest angle in ``(0, upper]`` up to which ``slope`` stays positive."""
    t = np.linspace(0.0, upper, 20001)
    bad = np.nonzero(slope(t) <= 0)[0]
    return float(upper if bad.size == 0 else t[max(bad[0] - 1, 1)])


@dataclass(frozen=True, eq=False)
class Fisheye(_Camera):
    """OpenCV's fisheye model (Kannala-Brandt equidistant); bearings in the optical frame.

    A ray at angle theta off the optical axis lands at distorted radius
    ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``
    (normalised units), then ``K`` maps it to pixels. Unlike OpenCV's
    ``fisheye.undistortPoints``, the inverse holds beyond 90 degrees off axis.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    K : array (3, 3)
        OpenCV camera matrix (pixel centres at integers, as OpenCV calibrates).
    D : array (4,)
        ``k1, k2, k3, k4``.
    max_angle : float or None
        Half field of view in radians: rays further off axis are not visible. By
        default the angle up to which the distortion polynomial keeps increasing
        (at most pi).
    """

    width: int
    height: int
    K: NDArray[np.float64]
    D: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))
    max_angle: float | None = None

    def __post_init__(self) -> None:
        check_size(self.width, self.height)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "K", check_matrix(self.K))
        d = check_distortion(self.D, (4,), "fisheye")
        object.__setattr__(self, "D", d)
        limit = _monotonic_limit(lambda t: _fisheye_slope(t, d), math.pi)
        if self.max_angle is None:
            object.__setattr__(self, "max_angle", limit)
        else:
            a = float(self.max_angle)
            if not (0.0 < a <= limit + 1e-12):
                raise ValueError(
                    f"max_angle must be in (0, {limit:.4f}] rad for these distortion "
                    f"coefficients, got {self.max_angle!r}"
                )
            object.__setattr__(self, "max_angle", a)

    def _key(self) -> tuple[Any, ...]:
        return (
            int(self.width),
            int(self.height),
            self.K.tobytes(),
            self.D.tobytes(),
            self.max_angle,
        )

    @property
    def body_from_camera(self) -> NDArray[np.float64]:
        """The forward-looking mount (optical z -> body x)."""
        return BODY_FROM_OPTICAL

    @property
    def max_distorted_radius(self) -> float:
        """``theta_d`` at ``max_angle``: the edge of the image circle in normalised units."""
        return float(_fisheye_poly(np.array(self.max_angle), self.D))

    def _normalised(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        k = self.K
        y = (p[:, 1] - PIXEL_CENTRE - k[1, 2]) / k[1, 1]
        x = (p[:, 0] - PIXEL_CENTRE - k[0, 2] - k[0, 1] * y) / k[0, 0]
        return np.stack([x, y], axis=1)

    def _pixels(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        k = self.K
        u = k[0, 0] * xy[:, 0] + k[0, 1] * xy[:, 1] + k[0, 2] + PIXEL_CENTRE
        v = k[1, 1] * xy[:, 1] + k[1, 2] + PIXEL_CENTRE
        return np.stack([u, v], axis=1)

    def angles_from_distorted(self, theta_d: ArrayLike) -> NDArray[np.float64]:
        """Solve ``theta_d = theta (1 + k1 theta^2 + ...)`` for theta (vectorised Newton).

        Radii beyond the image circle give ``max_angle``.
        """
        td = np.minimum(np.asarray(theta_d, dtype=np.float64), self.max_distorted_radius)
        theta = np.clip(td, 0.0, self.max_angle)
        for _ in range(30):
            f = _fisheye_poly(theta, self.D) - td
            step = f / np.maximum(_fisheye_slope(theta, self.D), 1e-12)
            theta = np.clip(theta - step, 0.0, self.max_angle)
            if np.all(np.abs(step) < 1e-13):
                break
        return theta

    def in_field(self, px: ArrayLike) -> NDArray[np.bool_]:
        """Whether pixels ``(N, 2)`` lie inside the lens's image circle (and the image)."""
        p = check_pixels(px)
        r = np.linalg.norm(self._normalised(p), axis=1)
        return (r <= self.max_distorted_radius) & self.in_image(p)

    def bearings_from_pixels(self, px: ArrayLike) -> NDArray[np.float64]:
        """Unit bearings ``(N, 3)`` (optical frame) of pixels ``(N, 2)``.

        Pixels outside the image circle get the bearing at its edge (see :meth:`in_field`).
        """
        xy = self._normalised(check_pixels(px))
        td = np.linalg.norm(xy, axis=1)
        theta = self.angles_from_distorted(td)
        s = np.sin(theta) / np.where(td > 0, td, 1.0)
        return np.stack([xy[:, 0] * s, xy[:, 1] * s, np.cos(theta)], axis=1)

    def pixels_from_bearings(self, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Pixels ``(N, 2)`` of bearings ``(N, 3)``; visible: within the field and the image."""
        r = check_rays(b)
        rho = np.hypot(r[:, 0], r[:, 1])
        theta = np.arctan2(rho, r[:, 2])
        td = _fisheye_poly(theta, self.D)
        # The ray's direction round the axis times td: (x / rho) td, never x (td / rho),
        # which overflows for a tiny rho.
        c = np.where(rho > 0, rho, 1.0)
        px = self._pixels(np.stack([r[:, 0] / c * td, r[:, 1] / c * td], axis=1))
        ok = np.isfinite(theta) & ((rho > 0) | (r[:, 2] > 0)) & (theta <= self.max_angle)
        return px, ok & self.in_image(px)


def fisheye150(width: int, height: int) -> Fisheye:
    """The paper's lens: a 150-degree equidistant fisheye centred on the image.

    The 150-degree image circle spans the image's longer side, so the image is
    filled except near its corners (which lie outside the field of view).
    """
    check_size(width, height)
    half = math.radians(75.0)
    f = max(width, height) / 2.0 / half
    K = np.array(
        [[f, 0.0, width / 2.0 - PIXEL_CENTRE], [0.0, f, height / 2.0 - PIXEL_CENTRE], [0, 0, 1]]
    )
    return Fisheye(width, height, K, np.zeros(4), max_angle=half)


@dataclass(frozen=True, eq=False)
class Pinhole(_Camera):
    """OpenCV's pinhole camera and lens distortion model; optical-frame bearings.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    K : array (3, 3)
        OpenCV camera matrix (pixel centres at integers, as OpenCV calibrates).
    D : array of 0, 4, 5, 8, 12 or 14 values
        As ``cv2.projectPoints`` takes them: ``k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2,
        s3, s4[, tau_x, tau_y]]]]`` (radial-tangential, rational, thin prism, tilted
        sensor; see :mod:`topo_nav.vision._distortion`). Missing values are zero; the
        camera keeps the fewest of 5, 8, 12 or 14 that hold every non-zero one.
    """

    width: int
    height: int
    K: NDArray[np.float64]
    D: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        check_size(self.width, self.height)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "K", check_matrix(self.K))
        d14 = _distortion.full(check_distortion(self.D, _distortion.SIZES, "pinhole"))
        d14.setflags(write=False)
        object.__setattr__(self, "_d14", d14)
        d = _distortion.shortest(d14)
        d.setflags(write=False)
        object.__setattr__(self, "D", d)
        # radial distortion folds back beyond some radius: rays past it are not imaged
        r_max = _monotonic_limit(_distortion.radial_slope(d14), 20.0)
        object.__setattr__(self, "_max_radius", r_max)

    def _key(self) -> tuple[Any, ...]:
        return (int(self.width), int(self.height), self.K.tobytes(), self.D.tobytes())

    @property
    def body_from_camera(self) -> NDArray[np.float64]:
        """The forward-looking mount (optical z -> body x)."""
        return BODY_FROM_OPTICAL

    def bearings_from_pixels(self, px: ArrayLike) -> NDArray[np.float64]:
        """Unit bearings ``(N, 3)`` (optical frame) of pixels ``(N, 2)``.

        The distortion is inverted by vectorised Newton iterations on the 2x2 system.
        """
        p = check_pixels(px)
        k = self.K
        yd = (p[:, 1] - PIXEL_CENTRE - k[1, 2]) / k[1, 1]
        xd = (p[:, 0] - PIXEL_CENTRE - k[0, 2] - k[0, 1] * yd) / k[0, 0]
        xy = _distortion.undistort(np.stack([xd, yd], axis=1), self._d14)  # type: ignore[attr-defined]
        rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def pixels_from_bearings(self, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Pixels ``(N, 2)`` of bearings ``(N, 3)``; visible: in front and in the image."""
        r = check_rays(b)
        front = r[:, 2] > 1e-12
        z = np.where(front, r[:, 2], 1.0)
        xy = _distortion.distort(np.stack([r[:, 0] / z, r[:, 1] / z], axis=1), self._d14)  # type: ignore[attr-defined]
        k = self.K
        u = k[0, 0] * xy[:, 0] + k[0, 1] * xy[:, 1] + k[0, 2] + PIXEL_CENTRE
        v = k[1, 1] * xy[:, 1] + k[1, 2] + PIXEL_CENTRE
        px = np.stack([u, v], axis=1)
        inside = np.hypot(r[:, 0], r[:, 1]) <= self._max_radius * z  # type: ignore[attr-defined]
        return px, front & inside & np.all(np.isfinite(px), axis=1) & self.in_image(px)


Camera = Equirectangular | Fisheye | Pinhole


@functools.lru_cache(maxsize=16)
def _grid(camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    u = np.arange(camera.width) + PIXEL_CENTRE
    v = np.arange(camera.height) + PIXEL_CENTRE
    uu, vv = np.meshgrid(u, v)
    px = np.stack([uu.ravel(), vv.ravel()], axis=1)
    b = camera.bearings_from_pixels(px).reshape(camera.height, camera.width, 3)
    if isinstance(camera, Fisheye):
        mask = camera.in_field(px).reshape(camera.height, camera.width)
    else:
        mask = np.ones((camera.height, camera.width), dtype=bool)
    b.setflags(write=False)
    mask.setflags(write=False)
    return b, mask


def bearing_grid(camera: Camera) -> NDArray[np.float64]:
    """Bearings ``(H, W, 3)`` of every pixel centre, in the camera's frame (read-only, cached)."""
    return _grid(camera)[0]


def field_mask(camera: Camera) -> NDArray[np.bool_]:
    """``(H, W)`` bool: pixels that see the world (a fisheye's corners may not; read-only)."""
    return _grid(camera)[1]


class ImageSizeError(ValueError):
    """An image whose size is not its camera's (:func:`check_image`): a caller that knows
    where the camera came from can say so."""


def check_image(camera: Camera, image: ArrayLike) -> None:
    """Refuse (:class:`ImageSizeError`, one line) an image whose size is not the camera's;
    ``TypeError`` for a camera that is no camera model or an image that is no array."""
    if not isinstance(camera, _Camera):
        raise TypeError(
            "camera must be a camera model (Equirectangular, Fisheye, Pinhole; "
            f"topo_nav.io.read_calibration reads one), got {type(camera).__name__}"
        )
    if not isinstance(image, np.ndarray):
        none = " (cv2.imread gives None for a file it cannot read)" if image is None else ""
        raise TypeError(f"an image must be a numpy array, got {type(image).__name__}{none}")
    shape = np.shape(image)
    if len(shape) < 2 or shape[:2] != (camera.height, camera.width):
        got = f"a {shape[1]} x {shape[0]} image" if len(shape) >= 2 else f"an array {shape}"
        raise ImageSizeError(
            f"{got} does not fit the camera's {camera.width} x {camera.height} pixels"
        )


def camera_to_dict(camera: Camera) -> dict[str, Any]:
    """A JSON-ready description of a camera (the map format and our calibration JSON)."""
    if isinstance(camera, Equirectangular):
        return {"model": "equirectangular", "width": camera.width, "height": camera.height}
    out: dict[str, Any] = {
        "model": "fisheye" if isinstance(camera, Fisheye) else "pinhole",
        "width": int(camera.width),
        "height": int(camera.height),
        "camera_matrix": camera.K.tolist(),
        "distortion_coefficients": camera.D.tolist(),
    }
    if isinstance(camera, Fisheye):
        out["max_angle_deg"] = math.degrees(float(camera.max_angle))  # type: ignore[arg-type]
    return out


def camera_from_dict(data: Any) -> Camera:
    """Rebuild a camera from :func:`camera_to_dict` output.

    Raises ``ValueError`` naming the missing or wrong field.
    """
    if not isinstance(data, dict):
        raise ValueError(f"camera must be a JSON object, got {type(data).__name__}")
    model = data.get("model")
    if model not in MODELS:
        raise ValueError(f"unknown camera model {model!r}; expected one of {', '.join(MODELS)}")
    for key in ("width", "height"):
        if key not in data:
            raise ValueError(f"camera field {key!r} is missing")
    if model == "equirectangular":
        return Equirectangular(data["width"], data["height"])
    if "camera_matrix" not in data:
        raise ValueError("camera field 'camera_matrix' is missing")
    dist = data.get("distortion_coefficients", [0.0] * (4 if model == "fisheye" else 5))
    if model == "fisheye":
        max_deg = data.get("max_angle_deg")
        if max_deg is not None and (
            isinstance(max_deg, bool)
            or not isinstance(max_deg, int | float)
            or not 0 < max_deg <= 360  # compares a 400-digit int without converting it
        ):
            raise ValueError(f"max_angle_deg must be a number in (0, 360], got {short(max_deg)}")
        max_angle = None if max_deg is None else math.radians(max_deg)
        return Fisheye(data["width"], data["height"], data["camera_matrix"], dist, max_angle)
    return Pinhole(data["width"], data["height"], data["camera_matrix"], dist)


def body_bearings(camera: Camera, bearings: ArrayLike) -> NDArray[np.float64]:
    """Camera-frame bearings ``(N, 3)`` rotated into the body frame (REP 103)."""
    return check_rays(bearings) @ camera.body_from_camera.T
