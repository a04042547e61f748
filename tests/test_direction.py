"""Home-direction estimators: accuracy of every method, the pose refinement, and "at home"."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest
from shared import TUM

from topo_nav.core.refinement import (
    derotated_parallax_rad,
    refine_pose,
    refine_pose_gain,
    refined_pose,
    rotation_between,
)
from topo_nav.core.rotations import rotation_from_rpy
from topo_nav.core.snapshot import Snapshot
from topo_nav.sim.synthetic import two_view_bearings
from topo_nav.vision.camera import Equirectangular, Pinhole, fisheye150
from topo_nav.vision.direction import (
    ESTIMATORS,
    METHODS,
    DirectionConfig,
    NoDirection,
    best_method_for,
    estimate_home_direction,
)
from topo_nav.vision.five_point import five_point_pose
from topo_nav.vision.matching import ViewMatch, VisionConfig, match_snapshots, snapshot_from_image

needs_tum = pytest.mark.skipif(not TUM.exists(), reason="shared TUM data not present")


def scene(rng: np.random.Generator, n: int = 150, noise_deg: float = 0.05, sideways: bool = True):
    """Body-frame bearings of points ahead (a 60-degree cone), current and home views.

    Returns current, home, the true unit direction to home (current body frame), R.
    """
    pts = np.c_[rng.uniform(3, 6, n), rng.uniform(-1.7, 1.7, n), rng.uniform(-1.2, 1.2, n)]
    R = rotation_from_rpy(*rng.normal(0, 0.08, 3))  # current_from_home
    t = np.array([0.1, 0.5, 0.05]) if sideways else np.array([0.5, 0.1, 0.0])
    cur = pts @ R.T + t
    home = pts

    def unit(v):
        v = v + rng.normal(0, np.deg2rad(noise_deg), v.shape) * np.linalg.norm(
            v, axis=1, keepdims=True
        )
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    return unit(cur), unit(home), t / np.linalg.norm(t), R


def angle_deg(a, b) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def rotation_deg(a, b) -> float:
    """The angle of ``a.T @ b``, by atan2 of its sine (the skew part) and its cosine.

    ``arccos((trace - 1) / 2)`` cannot resolve small angles: a few ulps of rounding in
    the trace (2.2e-16 each) already read as sqrt(2 * 3 * 2.2e-16) = 3.6e-8 rad =
    2.1e-6 deg for two identical rotations. The sine from the skew part keeps full
    relative precision near 0, so the check measures the estimator, not ``arccos``.
    """
    m = a.T @ b
    sin = 0.5 * np.linalg.norm([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return float(np.degrees(np.arctan2(sin, (np.trace(m) - 1) / 2)))


def view_match(c, h, planar: bool = False) -> ViewMatch:
    """Every row of ``c``, ``h`` a verified match."""
    n = len(c)
    ids = np.arange(n)

    def snap(b):
        return Snapshot(np.zeros((n, 2)), b, np.zeros((n, 32), np.uint8))

    return ViewMatch(snap(c), snap(h), np.stack([ids, ids], axis=1), np.ones(n, bool), planar)


def test_refined_pose_recovers_a_sideways_motion() -> None:
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(5):
        c, h, truth, _ = scene(rng)
        _, t = refined_pose(c, h)
        errors.append(angle_deg(t, truth))
    assert np.median(errors) < 3.0


def test_refined_pose_resolves_the_twisted_pair_all_around_the_sphere() -> None:
    # Large rotations, bearings everywhere: the pose half a turn about t fits equally.
    for seed in range(10):
        c, h, _, R, t = two_view_bearings(np.random.default_rng(seed), 200, noise_deg=0.1)
        R_est, t_est = refined_pose(c, h)
        assert angle_deg(t_est, t) < 1.0 and rotation_deg(R_est, R) < 1.0


def test_refine_pose_lowers_the_cost_and_keeps_a_good_pose() -> None:
    rng = np.random.default_rng(1)
    c, h, truth, R = scene(rng)
    start = (R @ rotation_from_rpy(0.02, -0.02, 0.03), truth + np.array([0.1, -0.1, 0.1]))
    *_, f0 = refine_pose(*start, c, h, iterations=0)
    R1, t1, f1 = refine_pose(*start, c, h)
    assert f1 < f0
    R2, t2, gain = refine_pose_gain(*start, c, h)
    assert np.array_equal(R2, R1) and np.array_equal(t2, t1) and gain == f0 - f1
    assert min(angle_deg(t1, truth), angle_deg(-t1, truth)) < 2.0
    assert rotation_deg(R1, R) < 0.5


def test_five_point_with_outliers() -> None:
    rng = np.random.default_rng(2)
    c, h, truth, _ = scene(rng, n=200)
    bad = rng.random(len(c)) < 0.3
    h = h.copy()
    h[bad] = h[rng.permutation(np.flatnonzero(bad))]  # 30% wrong correspondences
    _, t, mask = five_point_pose(c, h, np.random.default_rng(0))
    assert angle_deg(t, truth) < 3.0
    assert np.mean(mask[~bad]) > 0.8 and np.mean(mask[bad]) < 0.1
    with pytest.raises(NoDirection, match="at least 6 matches ahead"):
        five_point_pose(-c[:10], -h[:10], rng)  # everything behind the camera


# Worst error over 5 scenes, a little above what each method measured (degrees).
FORWARD_BOUND = {"epipolar": 5.0, "epipolar-refined": 1.5, "five-point": 4.0}
SPHERE_BOUND = {
    "bisector": 25.0,
    "bisector-all": 15.0,
    "epipolar": 0.5,
    "epipolar-refined": 0.5,
}


@pytest.mark.parametrize("method", METHODS)
def test_every_method_points_home(method: str) -> None:
    """Narrow forward views for the epipolar methods; bearings all around for all but
    five-point (the paper's law needs a wide field of view: in a 60-degree cone its
    vector is a descent direction, not the direction home)."""
    if method in FORWARD_BOUND:
        errors = []
        for seed in range(5):
            c, h, truth, _ = scene(np.random.default_rng(seed), sideways=seed % 2 == 0)
            d = estimate_home_direction(view_match(c, h), method, np.random.default_rng(0))
            assert not d.at_home and d.method == method
            assert np.linalg.norm(d.vector) == pytest.approx(1.0)
            errors.append(angle_deg(d.vector, truth))
        assert max(errors) < FORWARD_BOUND[method]
    if method in SPHERE_BOUND:
        errors = []
        for seed in range(5):
            c, h, _, _, t = two_view_bearings(np.random.default_rng(seed), 200, noise_deg=0.1)
            d = estimate_home_direction(view_match(c, h), method, np.random.default_rng(0))
            errors.append(angle_deg(d.vector, t))
        assert max(errors) < SPHERE_BOUND[method]


def test_planar_two_point_points_home_on_planar_motion_and_declines_few_inliers() -> None:
    errors = []
    for seed in range(5):
        c, h, _, _, t = two_view_bearings(np.random.default_rng(seed), 200, planar=True)
        d = estimate_home_direction(view_match(c, h), "planar-2pt", np.random.default_rng(0))
        errors.append(angle_deg(d.vector, t))
    assert max(errors) < 0.5
    few = view_match(c[:10], h[:10])
    with pytest.raises(NoDirection, match="not confident enough: 10 inliers, fewer than 15") as e:
        estimate_home_direction(few, "planar-2pt", np.random.default_rng(0))
    assert e.value.confidence is not None and e.value.confidence.inliers == 10
    # Without a gate the ten exact correspondences answer.
    d = estimate_home_direction(few, "planar-2pt", np.random.default_rng(0), gate=None)
    assert angle_deg(d.vector, t) < 0.5 and d.confidence.inliers == 10


def test_planar_matches_use_the_planar_model() -> None:
    c, h, _, _, t = two_view_bearings(np.random.default_rng(4), 3, planar=True)
    vm = view_match(c, h, planar=True)
    d = estimate_home_direction(vm, "epipolar", np.random.default_rng(0), gate=None)
    assert angle_deg(d.vector, t) < 1e-6
    with pytest.raises(NoDirection, match="epipolar homing needs at least 8 inliers, got 3"):
        estimate_home_direction(view_match(c, h), "epipolar", np.random.default_rng(0))


def test_registry_and_errors() -> None:
    assert METHODS == tuple(ESTIMATORS)
    assert METHODS == (
        "bisector", "bisector-all", "epipolar", "epipolar-refined", "five-point", "planar-2pt",
        "planar-2pt-refined",
    )  # fmt: skip
    c, h, _, _ = scene(np.random.default_rng(3))
    with pytest.raises(ValueError, match="method must be one of"):
        estimate_home_direction(view_match(c, h), "compass", np.random.default_rng(0))
    with pytest.raises(NoDirection, match="at least 8 inliers, got 5"):
        estimate_home_direction(view_match(c[:5], h[:5]), "epipolar-refined", None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at_home_deg must be a positive number"):
        DirectionConfig(at_home_deg=0.0)
    for rounds in (-1, 1.5, True):
        with pytest.raises(ValueError, match="relevel_rounds must be an integer >= 0"):
            DirectionConfig(relevel_rounds=rounds)  # type: ignore[arg-type]


def test_a_bug_inside_an_estimator_is_not_read_as_no_direction(monkeypatch) -> None:
    """``NoDirection`` is an answer (a ``TopoNavError``), not a ``ValueError``: an
    estimator that fails for another reason reaches the caller as it is."""
    from topo_nav.errors import TopoNavError
    from topo_nav.vision import direction

    assert issubclass(NoDirection, TopoNavError) and not issubclass(NoDirection, ValueError)

    def broken(match, rng, config):
        raise ValueError("operands could not be broadcast together")  # a bug, say

    monkeypatch.setitem(direction.ESTIMATORS, "epipolar", broken)
    c, h, _, _ = scene(np.random.default_rng(3))
    with pytest.raises(ValueError, match="could not be broadcast") as e:
        estimate_home_direction(view_match(c, h), "epipolar", np.random.default_rng(0))
    assert not isinstance(e.value, NoDirection)


def test_best_method_for_each_camera() -> None:
    pinhole = Pinhole(64, 48, [[50, 0, 32], [0, 50, 24], [0, 0, 1]])
    assert best_method_for(Equirectangular(64, 32)) == "planar-2pt-refined"  # a ground robot
    assert best_method_for(fisheye150(64, 48)) == "planar-2pt-refined"
    assert best_method_for(pinhole) == "five-point"
    assert best_method_for(Equirectangular(64, 32), planar=False) == "epipolar"  # flying
    assert best_method_for(fisheye150(64, 48), planar=False) == "five-point"
    assert best_method_for(pinhole, planar=False) == "five-point"


def test_derotated_parallax_is_zero_for_a_pure_rotation() -> None:
    rng = np.random.default_rng(5)
    h = rng.normal(size=(100, 3))
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    R = rotation_from_rpy(0.4, -0.3, 2.0)
    c = h @ R.T
    assert rotation_deg(rotation_between(c, h), R) < 1e-6
    assert np.max(derotated_parallax_rad(c, h)) < 1e-9
    # A translation leaves parallax: 0.1 m among points 2-8 m away.
    c2, h2, *_ = two_view_bearings(rng, 100)
    assert np.median(np.degrees(derotated_parallax_rad(c2, h2))) > 1.0


@pytest.mark.parametrize("method", METHODS)
def test_same_place_is_at_home_for_every_method(method: str) -> None:
    rng = np.random.default_rng(6)
    c, h, _, _ = scene(rng, n=150, noise_deg=0.0)
    turned = h @ rotation_from_rpy(0.0, 0.0, 0.3).T  # one place, another heading
    noisy = turned + rng.normal(0, np.deg2rad(0.01), h.shape)
    for cur in (h, turned, noisy / np.linalg.norm(noisy, axis=1, keepdims=True)):
        d = estimate_home_direction(view_match(cur, h), method, np.random.default_rng(0))
        assert d.at_home and np.array_equal(d.vector, np.zeros(3))
        assert d.parallax_deg < 0.05
    if method == "planar-2pt":  # it declines motion out of the plane: give it a planar one
        c, h, *_ = two_view_bearings(rng, 150, planar=True)
    assert not estimate_home_direction(view_match(c, h), method, np.random.default_rng(0)).at_home


def image_pair(image: np.ndarray, camera, noise: float):
    """Views of an image and of a copy with Gaussian pixel noise (grey levels)."""
    rng = np.random.default_rng(7)
    copy = np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.uint8)
    cfg = VisionConfig(planar=isinstance(camera, Equirectangular))
    a = snapshot_from_image(image, camera, cfg, None)
    b = snapshot_from_image(copy, camera, cfg, None)
    return a, b, cfg


def assert_at_home_for_every_method(a, b, cfg) -> None:
    for cur in (a, b):
        vm = match_snapshots(cur, a, np.random.default_rng(0), cfg)
        assert vm.inliers > 100
        for method in METHODS:  # five-point's solver must not crash on them either
            d = estimate_home_direction(vm, method, np.random.default_rng(0))
            assert d.at_home, (method, d.parallax_deg)
            assert np.array_equal(d.vector, np.zeros(3))


@needs_tum
def test_same_and_noisy_photograph_are_at_home() -> None:
    from topo_nav.io.calibration import load_camera

    path = sorted((TUM / "rgb").glob("*.png"))[9]
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    camera = load_camera(str(TUM / "camera.yaml"), image_size=(640, 480))
    assert_at_home_for_every_method(*image_pair(image, camera, 5.0))
    # The next photograph, some 20 cm away, is not.
    nxt = cv2.imread(str(sorted((TUM / "rgb").glob("*.png"))[10]), cv2.IMREAD_COLOR)
    cfg = VisionConfig()
    vm = match_snapshots(
        snapshot_from_image(nxt, camera, cfg, None),
        snapshot_from_image(image, camera, cfg, None),
        np.random.default_rng(0),
        cfg,
    )
    assert not estimate_home_direction(vm, "five-point", np.random.default_rng(0)).at_home


def test_same_and_noisy_panorama_are_at_home() -> None:
    from topo_nav.sim.floorplan import make_world
    from topo_nav.sim.render import render

    world, camera = make_world("room"), Equirectangular(256, 128)
    image = render(world, (2.5, 2.5, 1.0, -1.0), camera)
    a, b, cfg = image_pair(image, camera, 10.0)
    assert_at_home_for_every_method(a, b, cfg)
    # Five centimetres away is not home.
    step = snapshot_from_image(render(world, (2.55, 2.5, 1.0, -1.0), camera), camera, cfg, None)
    vm = match_snapshots(step, a, np.random.default_rng(0), cfg)
    d = estimate_home_direction(vm, "epipolar", np.random.default_rng(0))
    assert not d.at_home and d.parallax_deg > 0.2


def test_confidence_and_gates() -> None:
    """Every answer carries its confidence; a gate refuses on each of its three figures."""
    from topo_nav.vision.direction import GATES, Confidence, ConfidenceGate, gate_for

    rng = np.random.default_rng(8)
    c, h, truth, _ = scene(rng, n=150)
    for method in ("epipolar", "epipolar-refined", "five-point"):
        d = estimate_home_direction(view_match(c, h), method, np.random.default_rng(0))
        k = d.confidence
        assert k.inliers == d.inliers > 100 and 0.7 < k.inlier_ratio <= 1.0
        assert 0.0 < k.spread_deg < 2.0  # 0.05 degrees of noise on 150 features
        assert angle_deg(d.vector, truth) < 4.0
    d = estimate_home_direction(view_match(c, h), "bisector-all", np.random.default_rng(0))
    assert np.isnan(d.confidence.spread_deg)  # the law has no such figure: the gate lets it by
    gate = ConfidenceGate(min_inliers=15, min_inlier_ratio=0.5, max_spread_deg=2.0)
    assert gate.refusal(Confidence(100, 0.9, 1.0)) is None
    assert gate.refusal(Confidence(100, 0.9, float("nan"))) is None
    assert "fewer than 15" in gate.refusal(Confidence(14, 0.9, 1.0))
    assert "inlier ratio 0.40 below 0.5" in gate.refusal(Confidence(100, 0.4, 1.0))
    assert "standard deviation 2.5 deg above 2" in gate.refusal(Confidence(100, 0.9, 2.5))
    assert gate.refusal(Confidence(100, 0.9, float("inf"))) is not None
    # A strict gate turns the same answer into no direction, with its confidence.
    strict = ConfidenceGate(max_spread_deg=1e-4)
    with pytest.raises(NoDirection, match="not confident enough: direction standard") as e:
        estimate_home_direction(
            view_match(c, h), "five-point", np.random.default_rng(0), gate=strict
        )
    assert e.value.confidence is not None and e.value.confidence.inliers > 100
    pinhole = Pinhole(64, 48, [[50, 0, 32], [0, 50, 24], [0, 0, 1]])
    assert gate_for(pinhole) is GATES["pinhole"]
    assert gate_for(Equirectangular(64, 32)) is GATES["equirectangular"]
    assert gate_for(fisheye150(64, 48)) is GATES["fisheye"]
    # A second solver far off refuses a pinhole's answer, not an upright camera's: its
    # eight-point fit on a narrow field is ill-posed (tools/bench_real_panoramas.py).
    off = Confidence(100, 0.9, 1.0, front_share=1.0, sign_votes=80, agreement_deg=120.0)
    assert "a second solver points 120 deg away" in gate_for(pinhole).refusal(off)
    assert gate_for(Equirectangular(64, 32)).refusal(off) is None
    assert gate_for(fisheye150(64, 48)).refusal(off) is None
    with pytest.raises(ValueError, match=r"min_inlier_ratio must lie in \[0, 1\]"):
        ConfidenceGate(min_inlier_ratio=2.0)


def test_figures_of_a_right_answer_and_the_checks_that_refuse_a_wrong_one() -> None:
    """A right planar answer passes every check (sign votes all ahead, a second solver and
    the views swapped agree); a reversed or lonely answer is refused with a reason."""
    from topo_nav.vision.direction import Confidence, ConfidenceGate, backward_deg

    c, h, _, _, t = two_view_bearings(np.random.default_rng(3), 200, planar=True, noise_deg=0.05)
    vm = view_match(c, h)
    full = ConfidenceGate(
        min_front_share=0.8, max_disagreement_deg=45.0, min_sphere_spread=0.05,
        max_backward_deg=45.0,
    )  # fmt: skip
    d = estimate_home_direction(vm, "planar-2pt", np.random.default_rng(0), gate=full)
    k = d.confidence
    assert angle_deg(d.vector, t) < 1.0
    assert k.front_share == 1.0 and k.sign_votes > 150
    assert k.agreement_deg < 3.0 and k.backward_deg < 1.0 and 0.5 < k.sphere_spread < 1.2
    # The way home reversed: the swapped views say so, at 180 degrees.
    flipped = backward_deg(vm, "planar-2pt", np.random.default_rng(1), DirectionConfig(), -d.vector)
    assert flipped > 178.0
    base = Confidence(100, 0.9, 0.5, front_share=1.0, sign_votes=80, agreement_deg=1.0,
                      sphere_spread=0.6, backward_deg=1.0)  # fmt: skip
    assert full.refusal(base) is None
    cases = {
        "front_share": (0.55, "only 55% of 80 inliers with parallax in front"),
        "agreement_deg": (120.0, "a second solver points 120 deg away"),
        "sphere_spread": (0.01, r"inliers cover one patch \(spread 0.01\)"),
        "backward_deg": (170.0, "the views swapped point 170 deg off"),
    }
    from dataclasses import replace

    for name, (value, message) in cases.items():
        assert re.search(message, full.refusal(replace(base, **{name: value})))
    # Figures a method has none of (nan) pass, as the spread does.
    assert full.refusal(Confidence(100, 0.9, 0.5)) is None  # a method without the figures
    assert "only 0% of 0 inliers" in full.refusal(replace(base, front_share=0.0, sign_votes=0))
    nan = replace(base, agreement_deg=float("nan"), sphere_spread=float("nan"))
    assert full.refusal(nan) is None
    with pytest.raises(ValueError, match=r"min_front_share must lie in \[0, 1\]"):
        ConfidenceGate(min_front_share=1.5)
    with pytest.raises(ValueError, match="max_backward_deg must be positive"):
        ConfidenceGate(max_backward_deg=0.0)


def test_sign_votes_of_a_general_and_a_five_point_answer() -> None:
    rng = np.random.default_rng(4)
    c, h, truth, _ = scene(rng, n=150)
    for method in ("epipolar", "five-point"):
        d = estimate_home_direction(view_match(c, h), method, np.random.default_rng(0))
        k = d.confidence
        assert angle_deg(d.vector, truth) < 4.0
        assert k.front_share > 0.95 and k.sign_votes > 50, (method, k)
        assert k.sphere_spread < 0.3  # a 60-degree cone
        # The eight-point answer has no second solver; five-point has it.
        assert np.isnan(k.agreement_deg) if method == "epipolar" else k.agreement_deg < 5.0


def test_sign_test_p_values() -> None:
    import math

    from topo_nav.vision.confidence import sign_p_value

    def exact(a: int, b: int) -> float:
        n = a + b
        return sum(math.comb(n, k) for k in range(a, n + 1)) / 2**n

    votes = ((0, 0), (1, 0), (1, 1), (5, 0), (0, 5), (2, 3), (67, 40), (600, 700), (2000, 1000))
    for a, b in votes:
        assert sign_p_value(a, b) == pytest.approx(exact(a, b), rel=1e-11, abs=1e-300)
    assert sign_p_value(5, 0) == 1 / 32 and sign_p_value(0, 0) == 1.0
    with pytest.raises(ValueError, match="votes must be non-negative, got ahead=-1"):
        sign_p_value(-1, 3)


def mirrored(c, h, share: float, rng: np.random.Generator):
    """``c``, ``h`` with a random ``share`` of the rows seen through the centre (both
    bearings negated): they still fit the epipolar geometry, but vote the other sign."""
    flip = rng.permutation(len(c)) < round(share * len(c))
    s = np.where(flip, -1.0, 1.0)[:, None]
    return c * s, h * s


def test_a_reversed_sign_is_flagged_and_clean_pairs_are_not() -> None:
    """Clean planar pairs (20 seeded trials): no flags. With 52% of the points seen
    through the centre the votes choose the reversed way home (180 deg off), and a
    sign test that they do not support flags it; the answer is still given."""
    from dataclasses import replace

    from topo_nav.vision.direction import Confidence, FlagChecks

    for seed in range(20):
        c, h, _, _, t = two_view_bearings(np.random.default_rng(seed), 120, planar=True,
                                          noise_deg=0.05)  # fmt: skip
        d = estimate_home_direction(view_match(c, h), "planar-2pt", np.random.default_rng(seed))
        assert angle_deg(d.vector, t) < 2.0 and d.confidence.flags == (), seed
    rng = np.random.default_rng(7)
    c, h, _, _, t = two_view_bearings(rng, 300, planar=True, noise_deg=0.05)
    cm, hm = mirrored(c, h, 0.52, rng)
    d = estimate_home_direction(view_match(cm, hm), "planar-2pt", np.random.default_rng(0),
                                gate=None)  # fmt: skip
    k = d.confidence
    assert angle_deg(d.vector, t) > 170.0  # the way away from home
    assert 0.5 < k.front_share < 0.56 and k.sign_votes > 250
    assert len(k.flags) == 2
    assert k.flags[0].startswith("the way home may be reversed: ")
    assert k.flags[1].startswith("the pose may be wrong: ")
    assert re.search(r"156 of 300 inliers .*, sign test p = 0\.26 above 0.01", k.flags[0])
    assert k.flags[1].endswith("only 52% of 300 inliers with parallax in front of both views, "
                               "below 80%")  # fmt: skip
    unchecked = estimate_home_direction(view_match(cm, hm), "planar-2pt",
                                        np.random.default_rng(0), gate=None, flag=None)  # fmt: skip
    assert unchecked.confidence.flags == () and np.allclose(unchecked.vector, d.vector)
    # The checks on figures: the sign test, the share, and methods without votes.
    base = Confidence(100, 0.9, 0.5, front_share=0.7, sign_votes=100)
    assert FlagChecks().flags(base) == ()  # 70 of 100: p = 4e-5
    assert len(FlagChecks().flags(replace(base, front_share=0.58))) == 1  # p = 0.067
    share = FlagChecks(max_sign_p=1.0, min_front_share=0.8).flags(base)
    assert share == ("the pose may be wrong: only 70% of 100 inliers with parallax "
                     "in front of both views, below 80%",)  # fmt: skip
    assert FlagChecks().flags(Confidence(100, 0.9, float("nan"))) == ()  # the bisector law
    # The shipped flags: both; 72% of 120 votes (the house stand-in's 86.7 deg answer)
    from topo_nav.vision.confidence import DEFAULT_FLAGS

    assert len(DEFAULT_FLAGS.flags(replace(base, front_share=0.72, sign_votes=120))) == 1
    assert DEFAULT_FLAGS.flags(replace(base, front_share=0.95, sign_votes=120)) == ()
    assert len(FlagChecks().flags(replace(base, front_share=0.0, sign_votes=0))) == 1
    # No inlier with parallax votes: the sign is unsupported (flagged), but there is no
    # share of votes to call low
    (why,) = DEFAULT_FLAGS.flags(replace(base, front_share=0.0, sign_votes=0))
    assert why.startswith("the way home may be reversed: 0 of 0 inliers")
    with pytest.raises(ValueError, match=r"max_sign_p must lie in \[0, 1\], got 2"):
        FlagChecks(max_sign_p=2)


def test_a_pinhole_answer_from_few_of_its_matches_is_flagged() -> None:
    """The inlier share flags a pinhole's answer (the bisector law's too), not a
    panorama's or a fisheye's; a share out of [0, 1] is refused."""
    from dataclasses import replace

    from topo_nav.vision.camera import Equirectangular, Pinhole
    from topo_nav.vision.confidence import DEFAULT_FLAGS, PINHOLE_MIN_INLIER_RATIO
    from topo_nav.vision.direction import Confidence, FlagChecks, flags_for

    few = Confidence(40, 0.08, 0.2, front_share=1.0, sign_votes=60)
    pinhole = flags_for(Pinhole(640, 480, np.array([[525.0, 0, 320], [0, 525.0, 240], [0, 0, 1]])))
    assert pinhole.min_inlier_ratio == PINHOLE_MIN_INLIER_RATIO == 0.12
    assert pinhole.flags(few) == (
        "the views may share nothing: only 8% of the matches fit the pose, below 12%",
    )
    assert pinhole.flags(replace(few, inlier_ratio=0.12)) == ()
    assert len(pinhole.flags(Confidence(40, 0.08, float("nan")))) == 1  # no votes
    pano = flags_for(Equirectangular(512, 256))
    assert (pano.min_inlier_ratio, pano.max_sign_p) == (0.0, DEFAULT_FLAGS.max_sign_p)
    assert pano.flags(few) == () and DEFAULT_FLAGS.flags(few) == ()
    with pytest.raises(ValueError, match=r"min_inlier_ratio must lie in \[0, 1\], got 1.5"):
        FlagChecks(min_inlier_ratio=1.5)


def test_the_refined_upright_pose_bears_a_tilt_the_upright_one_does_not() -> None:
    """Both cameras of an all-round pair pitched and rolled by 2 degrees: through the one
    entry point, ``planar-2pt`` is off by degrees and ``planar-2pt-refined`` by a fraction
    of one, with the refined pose's own inliers and spread as its confidence, and the
    same answer where the match was verified unlevel."""
    from dataclasses import replace

    from tests.test_planar import _tilted

    off = {"planar-2pt": [], "planar-2pt-refined": []}
    for seed in range(3):
        c, h, truth, inlier = _tilted(np.random.default_rng(seed), 300, 2.0)
        for method, errors in off.items():
            d = estimate_home_direction(view_match(c, h), method, np.random.default_rng(seed))
            errors.append(angle_deg(d.vector, truth))
            if method == "planar-2pt-refined":
                assert d.confidence.inliers >= 0.95 * inlier.sum() and d.confidence.spread_deg < 1
                # Verified unlevel, the match takes the same path (not the eight-point fit).
                unlevel = replace(view_match(c, h), unlevel=True)
                again = estimate_home_direction(unlevel, method, np.random.default_rng(seed))
                assert np.array_equal(again.vector, d.vector)
    # measured: the upright pose 4.6-8.6 deg off on 51-66 inliers, the refined 0.03-0.14
    assert np.median(off["planar-2pt"]) > 4.0 and max(off["planar-2pt-refined"]) < 0.3


def test_the_refined_pose_checks_the_views_swapped_in_the_frames_that_level_it() -> None:
    """``planar-2pt-refined``'s forward-backward check searches the swapped views afresh
    in the frames that level the forward pose (the rotation the answer carries): on a
    pair tilted by 2 degrees a right answer agrees within a degree, the same answer
    reversed is 180 degrees off."""
    from tests.test_planar import _tilted
    from topo_nav.vision.direction import GATES, backward_deg

    for seed in range(3):
        c, h, truth, _ = _tilted(np.random.default_rng(seed), 300, 2.0)
        vm = view_match(c, h)
        d = estimate_home_direction(
            vm, "planar-2pt-refined", np.random.default_rng(seed), gate=GATES["equirectangular"]
        )
        assert angle_deg(d.vector, truth) < 0.3 and d.confidence.backward_deg < 1.0
        R = d.rotation
        assert R is not None and np.linalg.det(R) == pytest.approx(1.0)
        assert R @ R.T == pytest.approx(np.eye(3), abs=1e-9)
        reversed_ = backward_deg(
            vm, "planar-2pt-refined", None, DirectionConfig(), -d.vector, rotation=R
        )
        assert reversed_ > 178.0


def test_the_refined_upright_pose_answers_as_the_upright_one_on_level_views() -> None:
    """Level cameras: the full pose does not earn its three extra parameters, so
    ``planar-2pt-refined`` gives ``planar-2pt``'s answer, confidence and all."""
    from tests.test_planar import _tilted

    for seed in range(3):
        c, h, _, _ = _tilted(np.random.default_rng(seed), 300, 0.0)
        upright, refined = (
            estimate_home_direction(view_match(c, h), method, np.random.default_rng(seed))
            for method in ("planar-2pt", "planar-2pt-refined")
        )
        assert np.array_equal(refined.vector, upright.vector)
        assert refined.confidence == upright.confidence


def test_a_camera_model_with_no_measured_gate_is_refused_not_taken_for_a_fisheye() -> None:
    from topo_nav.vision.camera import Equirectangular, Pinhole, fisheye150
    from topo_nav.vision.confidence import camera_kind, gate_for

    assert camera_kind(Equirectangular(64, 32)) == "equirectangular"
    assert camera_kind(Pinhole(64, 48, [[50, 0, 32], [0, 50, 24], [0, 0, 1]])) == "pinhole"
    assert camera_kind(fisheye150(64, 48)) == "fisheye"

    class Orthographic:
        pass

    with pytest.raises(TypeError, match="no gate is measured for a Orthographic camera"):
        gate_for(Orthographic())  # type: ignore[arg-type]
