"""The ray-cast renderer: shapes, geometry, occlusion by walls, doors, noise and exposure."""

import warnings

import numpy as np
import pytest

from topo_nav.sim.floorplan import make_world
from topo_nav.sim.render import render, texture_key
from topo_nav.vision.camera import Equirectangular, fisheye150

EQ = Equirectangular(128, 64)


@pytest.fixture(scope="module")
def apartment():
    return make_world("apartment")


def test_shapes_and_dtype(apartment):
    img = render(apartment, (2.5, 6.25, 1.0, 0.0), EQ)
    assert img.shape == (64, 128, 3) and img.dtype == np.uint8
    fe = render(apartment, (2.5, 6.25, 1.0, 0.0), fisheye150(96, 64))
    assert fe.shape == (64, 96, 3)
    assert img.std() > 10 and fe.std() > 10  # textured, not flat


def test_yaw_rolls_the_panorama_by_whole_columns(apartment):
    k = 16
    a = render(apartment, (2.5, 6.25, 1.0, 0.0), EQ)
    b = render(apartment, (2.5, 6.25, 1.0, 2 * np.pi * k / EQ.width), EQ)
    same = np.all(np.roll(a, k, axis=1) == b, axis=2).mean()
    assert same > 0.99


def test_general_path_agrees_with_the_level_fast_path(apartment):
    pose = (6.0, 3.75, 1.2, 0.7)
    fast = render(apartment, pose, EQ)
    general = render(apartment, (*pose, 1e-12, 0.0), EQ)  # non-zero pitch: per-pixel rays
    assert np.all(fast == general, axis=2).mean() > 0.97


def test_wall_hides_the_room_behind_it():
    """Repaint every kitchen wall red: from the living room only the pixels that look
    through the open door change; those facing the living room's east wall do not."""
    plain = make_world("apartment")
    red = make_world("apartment")
    for seg in red.segments:
        if seg.owner == "kitchen":
            h, w = round(2.5 * 100), max(2, round(seg.length * 100))
            red.cache[texture_key(seg)] = np.full((h, w, 3), (255, 0, 0), np.uint8)
    cam = Equirectangular(256, 128)
    pose = (2.5, 7.2, 1.0, 0.0)  # living room, facing east (+x) toward the kitchen
    a, b = render(plain, pose, cam), render(red, pose, cam)
    changed = np.any(a != b, axis=2)
    # The door (y 5.8..6.7 at x = 5) is seen at azimuths below -0.2 rad; the wall straight
    # ahead (azimuth 0, the centre column) hides the kitchen.
    centre = cam.width // 2
    assert not changed[:, centre - 4 : centre + 4].any()
    az_door = np.arctan2(6.25 - 7.2, 5.0 - 2.5)
    u_door = int(cam.width * (1 - az_door / np.pi) / 2)
    assert changed[cam.height // 2, u_door]
    assert np.all(b[cam.height // 2, u_door] == (0, 0, 255))  # BGR red: the kitchen seen


def test_closing_a_door_changes_only_the_view_through_it(apartment):
    cam = Equirectangular(256, 128)
    pose = (6.75, 6.25, 1.0, np.pi)  # kitchen, facing west at the living_kitchen door
    open_img = render(apartment, pose, cam)
    shut = render(apartment.close_doors("living_kitchen"), pose, cam)
    changed = np.any(open_img != shut, axis=2)
    cols = np.flatnonzero(changed.any(axis=0))
    assert 0.01 < changed.mean() < 0.3
    # The 0.9 m door 1.75 m away spans about +-14 degrees around the centre column.
    assert abs(cols.mean() - cam.width / 2) < 8 and np.ptp(cols) < cam.width * 0.2


def test_fisheye_looks_forward_and_its_corners_are_black(apartment):
    cam = fisheye150(64, 64)
    img = render(apartment, (2.5, 6.25, 1.0, 0.0), cam)
    assert np.all(img[0, 0] == 0) and np.all(img[-1, -1] == 0)
    eq = render(apartment, (2.5, 6.25, 1.0, 0.0), Equirectangular(512, 256))
    # The optical axis is the panorama's centre pixel.
    assert (
        np.abs(img[31:33, 31:33].astype(int).mean((0, 1)) - eq[127:129, 255:257].mean((0, 1))).max()
        < 40
    )


def test_noise_and_exposure(apartment):
    pose = (2.5, 6.25, 1.0, 0.0)
    base = render(apartment, pose, EQ).astype(float)
    dark = render(apartment, pose, EQ, exposure=0.5).astype(float)
    assert dark.mean() == pytest.approx(base.mean() / 2, rel=0.02)
    rng = np.random.default_rng(0)
    n1 = render(apartment, pose, EQ, noise_std=5.0, rng=rng).astype(float)
    n2 = render(apartment, pose, EQ, noise_std=5.0, rng=rng).astype(float)
    assert np.any(n1 != n2)
    assert np.std(n1 - base) == pytest.approx(5.0, rel=0.15)
    with pytest.raises(ValueError, match="needs an rng"):
        render(apartment, pose, EQ, noise_std=1.0)
    with pytest.raises(ValueError, match="exposure must be a positive"):
        render(apartment, pose, EQ, exposure=0.0)
    with pytest.raises(ValueError, match="pose must be finite"):
        render(apartment, (1.0, 2.0), EQ)


def test_pitch_tilts_the_horizon(apartment):
    """Pitching the nose down (positive pitch, REP 103) moves the floor up the image."""
    cam = Equirectangular(128, 64)
    pose = (6.0, 1.5, 1.25, 0.0)
    level = render(apartment, pose, cam)
    down = render(apartment, (*pose, 0.3, 0.0), cam)
    up = render(apartment, (*pose, -0.3, 0.0), cam)
    centre = level[:, 60:68].astype(float)
    err_down = np.abs(down[:, 60:68] - centre).mean()
    assert err_down > 10 and np.abs(up[:, 60:68] - centre).mean() > 10
    # Shifting the level image's centre columns up by 0.3 rad matches the pitched one better.
    shift = round(0.3 / np.pi * cam.height)
    assert np.abs(down[:-shift, 60:68] - centre[shift:]).mean() < err_down


def test_a_view_from_outside_the_walls_renders_without_warnings(apartment):
    """Columns whose rays meet no wall (the robot has left the building) see only floor
    and ceiling, and give no invalid casts."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        img = render(apartment, (-5.0, -5.0, 1.0, 0.3), EQ)
    assert img.shape == (64, 128, 3) and img.std() > 0


def test_the_house_is_plain_where_the_apartment_is_textured():
    """The stand-in for a real home: far less image structure than the textured world on
    its walls, ceilings and floors, and a teach route through every room (test_floorplan)."""
    import cv2

    cam = Equirectangular(256, 128)

    def structure(name: str, pose) -> float:
        grey = cv2.cvtColor(render(make_world(name), pose, cam), cv2.COLOR_BGR2GRAY)
        g = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
        return float(np.mean(g > 60))

    house = structure("house", (2.5, 6.25, 1.2, 0.3))
    assert house < 0.3 * structure("apartment", (2.5, 6.25, 1.2, 0.3))  # measured 0.23
    assert house < 0.1
