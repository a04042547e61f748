"""Camera models: round trips, agreement with OpenCV, known values, wide fisheyes."""

from __future__ import annotations

import math
import warnings

import cv2
import numpy as np
import pytest

from topo_nav.vision.camera import (
    BODY_FROM_OPTICAL,
    PIXEL_CENTRE,
    Equirectangular,
    Fisheye,
    Pinhole,
    bearing_grid,
    camera_from_dict,
    camera_to_dict,
    field_mask,
    fisheye150,
    pixels_from_opencv,
)

K = np.array([[310.0, 0.0, 322.0], [0.0, 305.0, 241.0], [0.0, 0.0, 1.0]])
D_FISHEYE = np.array([0.04, -0.012, 0.004, -0.0007])
D_PINHOLE = np.array([0.12, -0.21, 0.0012, -0.0009, 0.08])


def rays_within(rng: np.random.Generator, max_deg: float, n: int = 2000) -> np.ndarray:
    """Unit rays around +z no more than ``max_deg`` off axis (uniform in angle)."""
    theta = rng.uniform(0.0, math.radians(max_deg), n)
    phi = rng.uniform(-math.pi, math.pi, n)
    return np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1
    )


def unit_sphere(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# --- equirectangular -----------------------------------------------------------------


def test_equirect_known_values() -> None:
    cam = Equirectangular(512, 256)
    px = np.array([[256, 128], [0, 128], [128, 128], [384, 128], [256, 0], [256, 256]])
    expected = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    np.testing.assert_allclose(cam.bearings_from_pixels(px), expected, atol=1e-12)
    np.testing.assert_array_equal(cam.body_from_camera, np.eye(3))


def test_equirect_pixel_centres_follow_the_formula() -> None:
    cam = Equirectangular(8, 4)
    b = bearing_grid(cam)
    az = np.arctan2(b[..., 1], b[..., 0])
    el = np.arcsin(b[..., 2])
    u = np.arange(8) + 0.5
    v = np.arange(4) + 0.5
    np.testing.assert_allclose(az[0], np.pi * (1 - 2 * u / 8), atol=1e-12)
    np.testing.assert_allclose(el[:, 0], np.pi * (0.5 - v / 4), atol=1e-12)


def test_equirect_round_trip_and_seam() -> None:
    rng = np.random.default_rng(1)
    cam = Equirectangular(640, 320)
    b = unit_sphere(rng, 5000)
    px, vis = cam.pixels_from_bearings(b)
    assert vis.all()
    assert np.all((px[:, 0] >= 0) & (px[:, 0] < 640) & (px[:, 1] >= 0) & (px[:, 1] <= 320))
    np.testing.assert_allclose(cam.bearings_from_pixels(px), b, atol=1e-12)
    # straight behind maps to the left/right edge, both sides of it to both edges
    px, _ = cam.pixels_from_bearings([[-1, 1e-9, 0], [-1, -1e-9, 0]])
    assert px[0, 0] < 1e-6 and px[1, 0] > 640 - 1e-6


def test_equirect_grid_in_image_round_trip() -> None:
    cam = Equirectangular(64, 32)
    g = bearing_grid(cam).reshape(-1, 3)
    px, _ = cam.pixels_from_bearings(g)
    uu, vv = np.meshgrid(np.arange(64) + 0.5, np.arange(32) + 0.5)
    np.testing.assert_allclose(px, np.stack([uu.ravel(), vv.ravel()], axis=1), atol=1e-9)


# --- fisheye ---------------------------------------------------------------------------


def test_fisheye_agrees_with_opencv_below_85_degrees() -> None:
    rng = np.random.default_rng(2)
    cam = Fisheye(640, 480, K, D_FISHEYE)
    b = rays_within(rng, 85.0)
    px, _ = cam.pixels_from_bearings(b)
    ref, _ = cv2.fisheye.projectPoints(b.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D_FISHEYE)
    np.testing.assert_allclose(px, pixels_from_opencv(ref), atol=1e-8)
    # and the inverse agrees with OpenCV's undistortion below 85 degrees
    und = cv2.fisheye.undistortPoints(ref.astype(np.float64), K, D_FISHEYE).reshape(-1, 2)
    rays = np.concatenate([und, np.ones((len(und), 1))], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    np.testing.assert_allclose(cam.bearings_from_pixels(px), rays, atol=1e-6)


def test_fisheye_round_trip() -> None:
    rng = np.random.default_rng(3)
    cam = Fisheye(640, 480, K, D_FISHEYE)
    b = rays_within(rng, 89.0)
    px, _ = cam.pixels_from_bearings(b)
    np.testing.assert_allclose(cam.bearings_from_pixels(px), b, atol=1e-10)
    np.testing.assert_array_equal(cam.body_from_camera, BODY_FROM_OPTICAL)


def test_fisheye_a_ray_of_subnormal_length_projects_as_its_direction_does() -> None:
    """Bearings need not be unit (Hypothesis found a tiny one): the pixel depends on the
    direction alone, without an overflow on the way."""
    cam = Fisheye(640, 480, K, D_FISHEYE)
    unit = np.array([[math.sqrt(0.5), 0.0, math.sqrt(0.5)], [0.0, 0.0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        px, ok = cam.pixels_from_bearings(1e-310 * unit)
    want, want_ok = cam.pixels_from_bearings(unit)
    np.testing.assert_array_equal(ok, want_ok)
    np.testing.assert_allclose(px, want, atol=1e-9)


def test_fisheye_inverse_beyond_90_degrees_with_a_200_degree_lens() -> None:
    rng = np.random.default_rng(4)
    half = math.radians(100.0)
    f = 400 / 2 / half
    k = np.array([[f, 0, 199.5], [0, f, 199.5], [0, 0, 1]])
    cam = Fisheye(400, 400, k, [0.01, -0.002, 0.0, 0.0], max_angle=half)
    b = rays_within(rng, 100.0, 4000)
    px, vis = cam.pixels_from_bearings(b)
    off = np.degrees(np.arccos(b[:, 2]))
    assert np.sum(off > 90) > 200
    np.testing.assert_allclose(cam.bearings_from_pixels(px[vis]), b[vis], atol=1e-9)
    assert np.all(vis[off < 95])
    # a ray 95 degrees off axis comes back 95 degrees off axis (OpenCV stops at 90)
    ray = np.array([[math.sin(math.radians(95)), 0.0, math.cos(math.radians(95))]])
    back = cam.bearings_from_pixels(cam.pixels_from_bearings(ray)[0])
    assert math.degrees(math.acos(back[0, 2])) == pytest.approx(95.0, abs=1e-9)
    # beyond the field: not visible
    _, vis = cam.pixels_from_bearings(
        [[math.sin(math.radians(110)), 0, math.cos(math.radians(110))]]
    )
    assert not vis[0]


def test_fisheye150_known_values() -> None:
    cam = fisheye150(640, 480)
    assert cam.max_angle == pytest.approx(math.radians(75))
    np.testing.assert_allclose(cam.bearings_from_pixels([[320, 240]]), [[0, 0, 1]], atol=1e-12)
    # the 150-degree circle spans the longer side: the left/right edges are 75 degrees off axis
    edges = cam.bearings_from_pixels([[0.0, 240.0], [640.0, 240.0]])
    np.testing.assert_allclose(np.degrees(np.arccos(edges[:, 2])), [75, 75], atol=1e-9)
    assert edges[0, 0] < 0 < edges[1, 0]  # left edge looks left (optical -x)
    # body frame: the centre looks forward, the left edge to the robot's left
    body = cam.bearings_from_pixels([[320, 240], [0, 240], [320, 0]]) @ cam.body_from_camera.T
    np.testing.assert_allclose(body[0], [1, 0, 0], atol=1e-12)
    assert body[1, 1] > 0.9 and body[2, 2] > 0.5
    mask = field_mask(cam)
    assert mask[240, 320] and mask[240, 1] and not mask[0, 0]


def test_fisheye_validation_messages() -> None:
    with pytest.raises(ValueError, match="camera_matrix must be 3x3"):
        Fisheye(640, 480, np.eye(2), np.zeros(4))
    with pytest.raises(ValueError, match="distortion_coefficients of a fisheye camera must hold 4"):
        Fisheye(640, 480, K, np.zeros(5))
    with pytest.raises(ValueError, match="width must be a positive integer"):
        Fisheye(0, 480, K, np.zeros(4))
    with pytest.raises(ValueError, match="max_angle must be in"):
        Fisheye(640, 480, K, np.zeros(4), max_angle=4.0)


# --- pinhole ---------------------------------------------------------------------------


def test_pinhole_agrees_with_opencv_and_round_trips() -> None:
    rng = np.random.default_rng(5)
    cam = Pinhole(640, 480, K, D_PINHOLE)
    b = rays_within(rng, 45.0)
    px, _ = cam.pixels_from_bearings(b)
    ref, _ = cv2.projectPoints(b.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D_PINHOLE)
    np.testing.assert_allclose(px, pixels_from_opencv(ref), atol=1e-8)
    np.testing.assert_allclose(cam.bearings_from_pixels(px), b, atol=1e-10)
    # tight stopping criteria: undistortPoints takes them on OpenCV 5, undistortPointsIter on 4
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    if hasattr(cv2, "undistortPointsIter"):
        und = cv2.undistortPointsIter(ref, K, D_PINHOLE, None, None, criteria)
    else:
        und = cv2.undistortPoints(ref, K, D_PINHOLE, criteria=criteria)
    und = und.reshape(-1, 2)
    mine = cam.bearings_from_pixels(px)
    np.testing.assert_allclose(mine[:, :2] / mine[:, 2:], und, atol=1e-7)


def test_pinhole_no_distortion_wide_angles_agree_with_opencv() -> None:
    rng = np.random.default_rng(6)
    cam = Pinhole(640, 480, K, [])
    b = rays_within(rng, 84.0)
    px, _ = cam.pixels_from_bearings(b)
    ref, _ = cv2.projectPoints(b.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.zeros(5))
    np.testing.assert_allclose(px, pixels_from_opencv(ref), rtol=1e-10)
    np.testing.assert_allclose(cam.bearings_from_pixels(px), b, atol=1e-10)


def test_pinhole_known_values_and_visibility() -> None:
    cam = Pinhole(640, 480, [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]], np.zeros(5))
    np.testing.assert_allclose(cam.bearings_from_pixels([[320, 240]]), [[0, 0, 1]], atol=1e-12)
    right = cam.bearings_from_pixels([[640, 240]])[0]
    assert math.degrees(math.atan2(right[0], right[2])) == pytest.approx(
        math.degrees(math.atan(320 / 500))
    )
    _, vis = cam.pixels_from_bearings([[0, 0, 1], [0, 0, -1], [1, 0, 0.1], [0.1, 0.1, 1]])
    np.testing.assert_array_equal(vis, [True, False, False, True])
    with pytest.raises(ValueError, match="distortion_coefficients of a pinhole camera"):
        Pinhole(640, 480, K, [0.1, 0.2])


D_RATIONAL = np.array([0.616, -2.86, 0.00053, -0.000189, 1.64, 0.495, -2.69, 1.57])
D_PRISM = np.r_[0.1, -0.05, 0.001, -0.002, 0.01, 0.02, -0.01, 0.003, 0.001, -5e-4, 0.002, 3e-4]
D_TILTED = np.r_[D_PRISM, 0.01, -0.02]


@pytest.mark.parametrize("d", [D_RATIONAL, D_PRISM, D_TILTED], ids=["8", "12", "14"])
def test_pinhole_rational_prism_and_tilted_models_agree_with_opencv(d: np.ndarray) -> None:
    rng = np.random.default_rng(8)
    cam = Pinhole(640, 480, K, d)
    np.testing.assert_array_equal(cam.D, d)  # all coefficients carried
    b = rays_within(rng, 50.0)
    px, _ = cam.pixels_from_bearings(b)
    ref, _ = cv2.projectPoints(b.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, d)
    np.testing.assert_allclose(px, pixels_from_opencv(ref), atol=1e-8)
    back = cam.bearings_from_pixels(pixels_from_opencv(ref))
    angle = 2 * np.arcsin(np.linalg.norm(back - b, axis=1) / 2)
    assert angle.max() < 1e-9
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    if hasattr(cv2, "undistortPointsIter"):
        und = cv2.undistortPointsIter(ref, K, d, None, None, criteria)
    else:
        und = cv2.undistortPoints(ref, K, d, criteria=criteria)
    np.testing.assert_allclose(back[:, :2] / back[:, 2:], und.reshape(-1, 2), atol=1e-7)


def test_pinhole_keeps_the_fewest_coefficients_that_hold_the_model() -> None:
    assert Pinhole(640, 480, K, D_PINHOLE[:4]).D.size == 5
    assert Pinhole(640, 480, K, np.r_[D_PINHOLE, 0, 0, 0]) == Pinhole(640, 480, K, D_PINHOLE)
    assert Pinhole(640, 480, K, np.r_[D_RATIONAL, np.zeros(6)]).D.size == 8
    assert Pinhole(640, 480, K, np.r_[D_PINHOLE, np.zeros(7), 0.01, 0]).D.size == 14
    again = camera_from_dict(camera_to_dict(Pinhole(640, 480, K, D_TILTED)))
    np.testing.assert_array_equal(again.D, D_TILTED)
    with pytest.raises(ValueError, match=r"must hold 0, 4, 5, 8, 12 or 14 values, got 7$"):
        Pinhole(640, 480, K, np.zeros(7))


def test_pinhole_rational_rays_past_the_fold_are_not_visible() -> None:
    # c = 1 / (1 + r^2): r c(r) = r / (1 + r^2) stops growing at r = 1 (45 degrees)
    cam = Pinhole(640, 480, [[200, 0, 319.5], [0, 200, 239.5], [0, 0, 1]], [0, 0, 0, 0, 0, 1, 0, 0])
    px, vis = cam.pixels_from_bearings([[0.9, 0, 1], [1.2, 0, 1], [3.0, 0, 1]])
    assert vis[0] and not vis[1] and not vis[2]
    assert 0 <= px[2, 0] < 640  # it would land inside the image, folded back
    # a denominator that reaches zero (1 - r^2 at r = 1): past it the model breaks down
    cam = Pinhole(
        640, 480, [[200, 0, 319.5], [0, 200, 239.5], [0, 0, 1]], [0, 0, 0, 0, 0, -1, 0, 0]
    )
    assert cam._max_radius < 1.0  # type: ignore[attr-defined]


# --- shared ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cam",
    [Equirectangular(64, 32), Fisheye(64, 48, K / 10 + np.diag([0, 0, 0.9]), D_FISHEYE)],
    ids=["equirect", "fisheye"],
)
def test_bearing_grid_is_cached_unit_and_matches_per_pixel(cam) -> None:
    g = bearing_grid(cam)
    assert g.shape == (cam.height, cam.width, 3)
    assert bearing_grid(cam) is g
    np.testing.assert_allclose(np.linalg.norm(g, axis=2), 1.0, atol=1e-12)
    px = np.array([[3, 5], [10, 20]]) + PIXEL_CENTRE
    np.testing.assert_allclose(g[[5, 20], [3, 10]], cam.bearings_from_pixels(px))
    assert not g.flags.writeable


@pytest.mark.parametrize(
    "cam",
    [Equirectangular(512, 256), Fisheye(640, 480, K, D_FISHEYE), Pinhole(640, 480, K, D_PINHOLE)],
    ids=["equirect", "fisheye", "pinhole"],
)
def test_dict_round_trip_and_value_equality(cam) -> None:
    again = camera_from_dict(camera_to_dict(cam))
    assert again == cam and hash(again) == hash(cam)
    assert again != Equirectangular(2, 1)


def test_camera_from_dict_names_the_field() -> None:
    with pytest.raises(ValueError, match="unknown camera model 'omni'"):
        camera_from_dict({"model": "omni", "width": 1, "height": 1})
    with pytest.raises(ValueError, match="'camera_matrix' is missing"):
        camera_from_dict({"model": "pinhole", "width": 10, "height": 10})
    with pytest.raises(ValueError, match="'height' is missing"):
        camera_from_dict({"model": "equirectangular", "width": 10})


def test_pinhole_rays_past_the_distortion_fold_are_not_visible() -> None:
    # k1 = -0.5, k2 = 0.1: r (1 + k1 r^2 + k2 r^4) stops growing at r = 1 (45 degrees)
    cam = Pinhole(640, 480, [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]], [-0.5, 0.1, 0, 0, 0])
    px, vis = cam.pixels_from_bearings([[0.5, 0, 1], [1.2, 0, 1], [3.0, 0, 1]])
    assert vis[0] and not vis[1] and not vis[2]
    assert 0 <= px[1, 0] < 640  # it would land inside the image, folded back
    np.testing.assert_allclose(cam.bearings_from_pixels(px[:1]), [[0.5, 0, 1] / np.hypot(0.5, 1)])


def test_equirect_zero_rows_are_not_visible() -> None:
    _, vis = Equirectangular(64, 32).pixels_from_bearings([[0, 0, 0], [0, 0, 2]])
    np.testing.assert_array_equal(vis, [False, True])
