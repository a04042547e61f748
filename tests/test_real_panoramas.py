"""Real TUM photographs set into level panoramas (tools/_tum_panoramas.py) and the
panorama's gate on them (tools/bench_real_panoramas.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from shared import TUM, needs

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import _tum_panoramas  # noqa: E402
from bench_follow_gate import steps, tilted_steps  # noqa: E402
from bench_real_panoramas import GATE_BEFORE, answers, views_of  # noqa: E402

from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402
from topo_nav.vision.direction import gate_for  # noqa: E402
from topo_nav.vision.matching import vision_config_for  # noqa: E402


@needs(TUM)
def test_a_photograph_set_into_a_level_panorama_keeps_its_geometry() -> None:
    """The photograph's centre lands where its optical axis points in the level frame,
    in colour; a ray near its border or behind it is not the photograph's."""
    cam = Equirectangular(1024, 512)
    pano = _tum_panoramas.load(TUM, cam, seed=3, only=(5,))
    frame, world_from_view = pano.frames[0], pano.world_from_view[0]
    axis = world_from_view.T @ frame.world_from_camera @ np.array([0.0, 0.0, 1.0])
    assert abs(np.degrees(np.arcsin(axis[2])) + 27.0) < 4.0  # the Kinect looks down at the desk
    px, _ = cam.pixels_from_bearings(axis[None])
    u, v = np.floor(px[0]).astype(int)
    assert pano.images[0][v - 2 : v + 3, u - 2 : u + 3].min() > 0  # photograph, not black
    assert pano.images[0][:, (u + cam.width // 2) % cam.width].max() == 0  # behind: black
    # Rays: the optical axis, one a degree inside the left border, one behind.
    edge = np.radians(30.0)  # the photograph spans +-30.9 deg across
    optical = np.array([[0.0, 0.0, 1.0], [-np.sin(edge), 0.0, np.cos(edge)], [0.0, 0.0, -1.0]])
    body = optical @ (world_from_view.T @ frame.world_from_camera).T
    rays = Snapshot(np.zeros((3, 2)), body, np.zeros((3, 64), np.float32))
    kept = pano.inside(0, rays)
    assert len(kept) == 1 and np.allclose(kept.bearings[0], body[0])


@needs(TUM)
def test_pairs_far_apart_and_their_true_epipolar_geometry() -> None:
    """``min_distance_m`` keeps the pairs from that distance on; the true essential matrix
    of a pair fits points seen from both views' true poses exactly."""
    from topo_nav.core.epipolar import angular_residuals

    cam = Equirectangular(256, 128)
    pano = _tum_panoramas.load(TUM, cam, seed=0, min_distance_m=1.0, max_distance_m=3.0)
    near = _tum_panoramas.load(TUM, cam, seed=0)
    assert pano.pairs and not set(pano.pairs) & set(near.pairs)
    for i, j in pano.pairs[:5]:
        gap = np.linalg.norm(pano.frames[j].position - pano.frames[i].position)
        assert 1.0 <= gap < 3.0
        points = np.random.default_rng([i, j]).normal(0.0, 3.0, (20, 3))
        seen = []
        for k in (i, j):
            rel = (points - pano.frames[k].position) @ pano.world_from_view[k]  # body frame
            seen.append(rel / np.linalg.norm(rel, axis=1, keepdims=True))
        assert np.degrees(angular_residuals(pano.essential(i, j), *seen)).max() < 1e-9


@needs(TUM)
def test_the_panorama_gate_answers_a_real_pair_whose_second_solver_is_ill_posed() -> None:
    """Two real photographs 14 cm apart set into level 1024 x 512 panoramas: the panorama
    default answers within 3 deg of the motion capture both ways; the gate before, with a
    second solver (the eight-point fit on the same inliers) within 60 deg, refused both,
    the eight-point fit on one desk's inliers pointing far off."""
    cam = Equirectangular(1024, 512)
    pano = _tum_panoramas.load(TUM, cam, seed=0, only=(1, 2))
    assert pano.pairs == ((0, 1), (1, 0))
    vision = vision_config_for(cam)
    views = views_of(pano, vision)
    shipped = answers(pano, views, vision, gate_for(cam))
    before = answers(pano, views, vision, GATE_BEFORE)
    for now, then in zip(shipped, before, strict=True):
        assert now.err is not None and now.err < 3.0 and not now.flagged
        assert then.err is None and "a second solver points" in then.reason
        assert then.ungated is not None and abs(then.ungated - now.err) < 1e-9  # the same answer


@needs(TUM)
def test_the_follower_steps_on_a_real_panorama_pair_by_its_cameras_gate() -> None:
    """The follower gates its direction by the camera's gate, as ``homing-vector`` does:
    on the real pair above each step is within 3 deg of the motion capture's way home.
    With the pinhole's gate (a second solver within 60 deg) it refused the answer and
    stepped by the homing law, which one desk's bearings point far off
    (tools/bench_follow_gate.py)."""
    cam = Equirectangular(1024, 512)
    got = steps(_tum_panoramas.load(TUM, cam, seed=0, only=(1, 2)))
    assert [e < 3.0 and not law for e, law in got["camera"]] == [True, True]
    assert [e > 30.0 and law for e, law in got["pinhole"]] == [True, True]
    assert [e > 30.0 for e, _ in got["law"]] == [True, True]


@needs(TUM)
def test_a_tilted_real_pair_verified_unlevel_keeps_the_refined_direction() -> None:
    """Two real panoramas tilted by up to 4 deg, whose match the level check calls
    unlevel: the follower's ``planar-2pt-refined`` step is within 5 deg of the way home,
    where the linear eight-point fit it took before was more than 45 deg off
    (tools/bench_follow_gate.py --tilt; measured 2.7 against 87.4)."""
    from topo_nav.vision.direction import best_method_for

    cam = Equirectangular(1024, 512)
    assert best_method_for(cam, planar=True) == "planar-2pt-refined"
    got = tilted_steps(_tum_panoramas.load(TUM, cam, seed=0, only=(1, 2)), 4.0)
    both = zip(got["shipped"], got["before"], strict=True)
    unlevel = [(now, then) for (now, was_unlevel), (then, _) in both if was_unlevel]
    assert len(unlevel) == 1 and all(now < 5.0 and then > 45.0 for now, then in unlevel)


def test_a_shot_relit_changes_as_each_kind_says_and_only_from_its_seed() -> None:
    """Exposure moves the grey levels, white balance each colour on its own, dim darkens
    and adds noise, soft keeps the mean; the same seed gives the same shot; relit views
    are dimmed at the odd ones alone; an unknown kind is named."""
    rng0 = np.random.default_rng(0)
    image = rng0.integers(40, 220, (32, 64, 3)).astype(np.uint8)
    shots = {
        kind: [_tum_panoramas.relight(image, kind, np.random.default_rng(s)) for s in range(8)]
        for kind in _tum_panoramas.LIGHTS
    }
    for kind, outs in shots.items():
        again = _tum_panoramas.relight(image, kind, np.random.default_rng(0))
        assert np.array_equal(outs[0], again) and outs[0].dtype == np.uint8, kind
    means = [float(s.mean()) for s in shots["exposure"]]
    assert max(means) - min(means) > 20.0  # gain and gamma differ from shot to shot
    ratios = [
        s.reshape(-1, 3).mean(0) / image.reshape(-1, 3).mean(0) for s in shots["white-balance"]
    ]
    assert all(np.all((r > 0.78) & (r < 1.22)) for r in ratios)
    assert np.ptp([r[0] - r[2] for r in ratios]) > 0.05  # the colours move apart
    assert all(s.mean() < 0.6 * image.mean() for s in shots["dim"])
    noise = [s.astype(float) - np.rint(255 * (0.5 * image / 255.0) ** 1.5) for s in shots["dim"]]
    assert all(3.0 < float(np.std(n)) < 9.0 for n in noise)
    assert not np.array_equal(shots["dim"][0], shots["dim"][1])  # noise of its own a seed
    cam = Equirectangular(64, 32)
    views = _tum_panoramas.TumPanoramas(cam, (), cam, (), (image,) * 4, ())
    dimmed = views.relit("dim", np.random.default_rng(0)).images
    assert [np.array_equal(s, image) for s in dimmed] == [True, False, True, False]
    soft = shots["soft"][0].astype(float)
    assert abs(soft.mean() - image.mean()) < 1.0 and soft.std() < 0.5 * image.std()
    with pytest.raises(ValueError, match="light must be one of"):
        _tum_panoramas.relight(image, "fog", rng0)
