"""The homing law (issue 2 §2), its descent property, the controller and ALV."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.core.homing import (
    ALVController,
    HomingConfig,
    HomingController,
    agreeing_landmarks,
    alv_vector,
    angle_errors,
    gradient_vector,
    homing_vector,
    rms_angle_error,
    rotation_from_bearings,
)
from topo_nav.core.rotations import rotation_2d, rotation_from_rpy


def reference_vector(current, home, pairs, weighting):
    """The issue's formula, written as a plain loop over pairs."""
    c = current / np.linalg.norm(current, axis=1, keepdims=True)
    h = home / np.linalg.norm(home, axis=1, keepdims=True)
    v = np.zeros(c.shape[1])
    for a, b in pairs:
        beta = np.arccos(np.clip(c[a] @ c[b], -1, 1))
        beta_star = np.arccos(np.clip(h[a] @ h[b], -1, 1))
        w = 1.0 if weighting == "linear" else 2 * np.cos(beta / 2)
        v -= w * (beta - beta_star) * (c[a] + c[b])
    return v


def ring(n):
    return [(i, (i + 1) % n) for i in range(n)]


def all_pairs(n):
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("weighting", ["linear", "cosine"])
def test_homing_vector_matches_the_formula_on_random_inputs(dim, weighting):
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = int(rng.integers(dim + 1, 12))
        current = rng.normal(size=(n, dim)) * rng.uniform(0.1, 10, size=(n, 1))
        home = rng.normal(size=(n, dim))
        explicit = rng.integers(0, n, size=(7, 2))
        explicit = explicit[explicit[:, 0] != explicit[:, 1]]  # a == b: arccos(1) is ill-posed
        for spec, pairs in (("ring", ring(n)), ("all", all_pairs(n)), (explicit, explicit)):
            got = homing_vector(current, home, spec, weighting)
            np.testing.assert_allclose(
                got, reference_vector(current, home, pairs, weighting), atol=1e-12
            )


def test_homing_vector_is_zero_at_home_and_ignores_row_length():
    rng = np.random.default_rng(2)
    home = rng.normal(size=(6, 3))
    np.testing.assert_allclose(homing_vector(home, home), 0.0, atol=1e-15)
    current = rng.normal(size=(6, 3))
    scaled = current * rng.uniform(0.01, 100, size=(6, 1))
    np.testing.assert_allclose(homing_vector(scaled, home), homing_vector(current, home))


def test_equivariance_in_2d():
    rng = np.random.default_rng(3)
    for _ in range(30):
        current, home = rng.normal(size=(2, 5, 2))
        r = rotation_2d(rng.uniform(-np.pi, np.pi))
        v = homing_vector(current, home, "all")
        np.testing.assert_allclose(homing_vector(current @ r.T, home, "all"), r @ v, atol=1e-12)
        # Rotating the home view changes nothing: only separation angles are compared.
        np.testing.assert_allclose(homing_vector(current, home @ r.T, "all"), v, atol=1e-12)


def test_equivariance_in_3d():
    rng = np.random.default_rng(4)
    for _ in range(30):
        current, home = rng.normal(size=(2, 6, 3))
        r = rotation_from_rpy(*rng.uniform(-np.pi, np.pi, size=3))
        v = homing_vector(current, home, "ring", "cosine")
        got = homing_vector(current @ r.T, home, "ring", "cosine")
        np.testing.assert_allclose(got, r @ v, atol=1e-12)


def descent_fraction(dim, n, near, weighting="linear", trials=1500, seed=0):
    """Fraction of random configurations where a small step along V lowers
    ``sum_k (beta_k - beta*_k)^2`` (landmarks uniform in [-1, 1]^d)."""
    rng = np.random.default_rng(seed)
    lowered = 0
    for _ in range(trials):
        landmarks = rng.uniform(-1, 1, size=(n, dim))
        home = rng.uniform(-0.5, 0.5, size=dim)
        direction = rng.normal(size=dim)
        direction /= np.linalg.norm(direction)
        x = home + direction * (0.02 if near else rng.uniform(0.1, 1.0))

        def cost(p, home=home, landmarks=landmarks):
            e = angle_errors(landmarks - p, landmarks - home)
            return float(e @ e)

        v = homing_vector(landmarks - x, landmarks - home, "ring", weighting)
        lowered += cost(x + 1e-4 * v / np.linalg.norm(v)) < cost(x)
    return lowered / trials


@pytest.mark.parametrize(
    ("dim", "n", "near", "low"),
    [
        (2, 3, True, 0.97),  # measured 0.991
        (2, 3, False, 0.93),  # measured 0.960
        (3, 4, True, 0.98),  # measured 0.995
        (3, 4, False, 0.96),  # measured 0.983
    ],
)
def test_descent_property_holds_in_most_but_not_all_configurations(dim, n, near, low):
    frac = descent_fraction(dim, n, near)
    assert low <= frac
    if dim == 2:
        assert frac < 1.0  # the paper's "always" does not quite hold


def test_rms_angle_error_and_angle_errors():
    home = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    current = np.array([[1.0, 0.0], [1.0, 1.0], [-1.0, 0.0]])
    e = angle_errors(current, home)
    np.testing.assert_allclose(e, [-np.pi / 4, np.pi / 4, 0.0], atol=1e-12)
    assert rms_angle_error(current, home) == pytest.approx(np.sqrt(np.pi**2 / 24))


GOOD = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.2]])


@pytest.mark.parametrize(
    ("current", "home", "pairs", "match"),
    [
        (GOOD, GOOD[:, ::-1][:, :1], "ring", r"must have shape \(N, 2\) or \(N, 3\)"),
        (GOOD, np.vstack([GOOD, GOOD[:1]]), "ring", r"current has shape \(3, 2\) but home"),
        (np.ones((4, 4)), np.ones((4, 4)), "ring", r"got \(4, 4\)"),
        (np.ones((5,)), np.ones((5,)), "ring", r"got \(5,\)"),
        (GOOD[:2], GOOD[:2], "ring", "2D homing needs at least 3 landmarks, got 2"),
        (np.eye(3), np.eye(3), "ring", "3D homing needs at least 4 landmarks, got 3"),
        (np.where(GOOD == 0, np.nan, GOOD), GOOD, "ring", "current holds non-finite"),
        (GOOD, np.where(GOOD == 0, np.inf, GOOD), "ring", "home holds non-finite"),
        (GOOD * [[1], [0], [1]], GOOD, "ring", "current row 1 has zero length"),
        (GOOD, GOOD, np.array([[0, 3]]), r"pair indices must lie in \[0, 2\]"),
        (GOOD, GOOD, np.array([[-1, 2]]), r"pair indices must lie in \[0, 2\]"),
        (GOOD, GOOD, np.array([0, 1]), r"must have shape \(K, 2\)"),
        (GOOD, GOOD, np.array([[0.5, 1.0]]), "must be integers"),
        (GOOD, GOOD, "star", "pairs must be 'ring', 'all' or an index array"),
    ],
)
def test_homing_vector_value_errors(current, home, pairs, match):
    with pytest.raises(ValueError, match=match):
        homing_vector(current, home, pairs)


def test_bad_weighting_is_a_value_error():
    with pytest.raises(ValueError, match="weighting must be 'linear' or 'cosine'"):
        homing_vector(GOOD, GOOD, weighting="quadratic")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"pairs": "star"}, "pairs must be"),
        ({"weighting": "x"}, "weighting must be"),
        ({"policy": "greedy"}, "policy must be"),
        ({"max_step": 0.0}, "max_step must be a positive number"),
        ({"gain": float("nan")}, "gain must be a positive number"),
    ],
)
def test_homing_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HomingConfig(**kwargs)


def test_adaptive_step_scales_with_max_step_only():
    rng = np.random.default_rng(5)
    landmarks = rng.uniform(-1, 1, size=(5, 2))
    home, x = np.array([0.1, 0.0]), np.array([-0.2, 0.3])
    steps = []
    for scale in (1.0, 1e4):
        ctl = HomingController(HomingConfig(max_step=scale / 20))
        out = ctl.step(scale * (landmarks - x), scale * (landmarks - home))
        steps.append(out.step / scale)
        assert 0 < np.linalg.norm(out.step) <= scale / 20 * (1 + 1e-12)
        assert out.vector @ out.step > 0 and not out.arrived
    np.testing.assert_allclose(steps[0], steps[1], rtol=1e-12)


def test_controller_arrives_when_the_images_agree():
    rng = np.random.default_rng(6)
    view = rng.normal(size=(8, 3))
    out = HomingController(HomingConfig(max_step=1.0)).step(view, view)
    assert out.arrived and out.rms_error_rad == 0.0
    np.testing.assert_array_equal(out.step, 0.0)


def test_an_unset_reach_is_refused_and_set_from_the_world():
    view = np.random.default_rng(6).normal(size=(8, 3))
    for ctl in (HomingController(), ALVController()):
        with pytest.raises(ValueError, match="max_step is not set: give the robot's reach"):
            ctl.step(view, view)
    assert HomingController().for_world(20.0).config.max_step == pytest.approx(1.0)
    assert ALVController().for_world(100.0).max_step == pytest.approx(5.0)
    kept = HomingController(HomingConfig(max_step=0.3)).for_world(100.0)
    assert kept.config.max_step == 0.3
    with pytest.raises(ValueError, match="world size must be a positive number"):
        HomingConfig().for_world(0.0)
    with pytest.raises(ValueError, match="full_step must be a positive number"):
        ALVController(full_step=-1.0)


def test_alv_controller_steps_along_alv_up_to_its_reach():
    rng = np.random.default_rng(10)
    landmarks = rng.uniform(-1, 1, size=(30, 2))
    home, x = np.array([0.3, 0.1]), np.array([-0.4, 0.2])
    ctl = ALVController(max_step=0.05)
    out = ctl.step(landmarks - x, landmarks - home, current_from_home=np.eye(2))
    v = alv_vector(landmarks - x, landmarks - home, np.eye(2))
    np.testing.assert_allclose(out.vector, v)
    assert np.linalg.norm(out.step) == pytest.approx(0.05)  # far: a full step
    assert out.step @ (home - x) > 0 and not out.arrived


def test_fixed_policy_is_gain_times_v_clipped():
    rng = np.random.default_rng(7)
    current, home = rng.normal(size=(2, 6, 2))
    v = homing_vector(current, home)
    small = HomingController(HomingConfig(policy="fixed", gain=1e-3, max_step=100.0))
    np.testing.assert_allclose(small.step(current, home).step, 1e-3 * v)
    clipped = HomingController(HomingConfig(policy="fixed", gain=1e3, max_step=0.5))
    assert np.linalg.norm(clipped.step(current, home).step) == pytest.approx(0.5)


def test_alv_with_compass_points_home():
    rng = np.random.default_rng(8)
    good = 0
    for _ in range(200):
        landmarks = rng.uniform(-1, 1, size=(30, 2))
        home, x = rng.uniform(-0.5, 0.5, size=(2, 2))
        yaw = rng.uniform(-np.pi, np.pi)
        r = rotation_2d(yaw)  # world_from_body of the current robot
        current = (landmarks - x) @ r  # body frame
        v = alv_vector(current, landmarks - home, current_from_home=r.T)
        good += (r @ v) @ (home - x) > 0
    assert good / 200 > 0.95


def test_huber_weights():
    from topo_nav.core.homing import huber_weights

    w = huber_weights(np.array([0.1, -0.1, 0.2, -1.0]), 2.0)  # median |e| = 0.15
    np.testing.assert_allclose(w, [1.0, 1.0, 1.0, 0.3])
    np.testing.assert_array_equal(huber_weights(np.zeros(4), 2.0), 1.0)
    with pytest.raises(ValueError, match="robust_scale must be None or a positive number"):
        HomingConfig(robust_scale=0.0)


def test_robust_weights_resist_wrong_correspondences():
    """Near home (0.05 away, landmarks in [-1, 1]^2), 20 landmarks of which 2 rows of the
    current view are wrong matches: the fraction of steps that point home."""
    rng = np.random.default_rng(9)
    plain = HomingController(HomingConfig(max_step=1.0))
    robust = HomingController(HomingConfig(max_step=1.0, robust_scale=2.0))
    good = {"plain": 0, "robust": 0}
    for _ in range(300):
        landmarks = rng.uniform(-1, 1, size=(20, 2))
        home = rng.uniform(-0.5, 0.5, size=2)
        x = home + 0.05 * rotation_2d(rng.uniform(-np.pi, np.pi)) @ [1.0, 0.0]
        current = landmarks - x
        current[:2] = rng.uniform(-1, 1, size=(2, 2)) - x  # wrong matches
        for name, ctl in (("plain", plain), ("robust", robust)):
            good[name] += ctl.step(current, landmarks - home).step @ (home - x) > 0
    assert good["robust"] / 300 > 0.93  # measured 0.983
    assert good["plain"] / 300 < 0.75  # measured 0.657


def random_rotation(rng, dim):
    if dim == 2:
        return rotation_2d(rng.uniform(-np.pi, np.pi))
    return rotation_from_rpy(*rng.uniform(-np.pi, np.pi, size=3))


@pytest.mark.parametrize("dim", [2, 3])
def test_rotation_from_bearings_recovers_a_pure_rotation(dim):
    rng = np.random.default_rng(11)
    for _ in range(20):
        home = rng.normal(size=(dim + 2, dim))
        r = random_rotation(rng, dim)
        current = 3.0 * home @ r.T  # same place, turned: c_i = R h_i (row length ignored)
        np.testing.assert_allclose(rotation_from_bearings(current, home), r, atol=1e-12)
        np.testing.assert_allclose(gradient_vector(current, home), 0.0, atol=1e-12)
        # The rotation is proper even where the best orthogonal fit is a reflection.
        flipped = home * np.r_[np.ones(dim - 1), -1.0]
        assert np.linalg.det(rotation_from_bearings(flipped, home)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="weights must be 5 finite numbers >= 0"):
        gradient_vector(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), [1.0, -1, 1, 1, 1])


@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_vector_is_the_negative_gradient_of_the_bearing_cost(dim):
    """Tron & Daniilidis: ``-grad_x sum_i |l_i - x| (1 - b_i(x) . h_i) = sum_i (b_i - h_i)``
    with no distances, checked by central differences; with a turned current frame the
    law uses the Procrustes rotation in place of the frame alignment."""
    rng = np.random.default_rng(12)
    for _ in range(10):
        landmarks = rng.uniform(-1, 1, size=(8, dim))
        home, x = rng.uniform(-0.5, 0.5, size=(2, dim))
        h = landmarks - home
        h /= np.linalg.norm(h, axis=1, keepdims=True)

        def cost(p, h=h, landmarks=landmarks):
            rel = landmarks - p
            d = np.linalg.norm(rel, axis=1)
            return float(np.sum(d - np.sum(rel * h, axis=1)))

        eps = 1e-6
        grad = np.array([(cost(x + eps * e) - cost(x - eps * e)) / (2 * eps) for e in np.eye(dim)])
        b = (landmarks - x) / np.linalg.norm(landmarks - x, axis=1, keepdims=True)
        np.testing.assert_allclose(-grad, np.sum(b - h, axis=0), atol=1e-6)
        # In the robot's own (turned) frame, with the estimated rotation:
        r = random_rotation(rng, dim)  # world_from_body of the current robot
        current = b @ r
        got = gradient_vector(current, h)
        est = rotation_from_bearings(current, h)
        np.testing.assert_allclose(got, np.sum(current - h @ est.T, axis=0), atol=1e-12)
        assert (r @ got) @ (home - x) > 0  # points home in these draws


def test_step_rule_config():
    assert HomingConfig().rule_for(3) == "gradient" and HomingConfig().rule_for(2) == "bisector"
    assert HomingConfig(step_rule="bisector").rule_for(3) == "bisector"
    assert HomingConfig(step_rule="gradient").rule_for(2) == "gradient"
    assert HomingConfig().full_step_for("bisector") == 0.15
    assert HomingConfig().full_step_for("gradient") == 0.10
    assert HomingConfig(full_step_error_rad=0.2).full_step_for("gradient") == 0.2
    with pytest.raises(ValueError, match="step_rule must be 'auto', 'bisector' or 'gradient'"):
        HomingConfig(step_rule="newton")
    with pytest.raises(ValueError, match="full_step_error_rad must be a positive number"):
        HomingConfig(full_step_error_rad=0.0)


def test_gradient_rule_steps_along_the_gradient_with_the_bisector_length():
    rng = np.random.default_rng(13)
    current, home = rng.normal(size=(2, 6, 3))
    out = HomingController(HomingConfig(max_step=100.0)).step(current, home)  # auto: 3D
    g, v = gradient_vector(current, home), homing_vector(current, home)
    np.testing.assert_allclose(out.vector, g)
    length = 100.0 * min(1.0, np.linalg.norm(v) / 6 / 0.10)
    np.testing.assert_allclose(out.step, g / np.linalg.norm(g) * length)
    paper = HomingController(HomingConfig(step_rule="bisector", max_step=100.0))
    np.testing.assert_allclose(paper.step(current, home).vector, v)


def test_3d_homing_with_4_of_800_features_converges_with_the_gradient_rule():
    """The paper's 3-D claim on 30 seeded trials (seed 2: the bisector rule fails one)."""
    from topo_nav.sim.landmarks import make_world
    from topo_nav.sim.trials import LandmarkTrialConfig, run_landmark_trials

    world = make_world("paper3d", np.random.default_rng(2))
    config = LandmarkTrialConfig(features=4, iterations=50)
    ok = {}
    for rule in ("gradient", "bisector"):
        ctl = HomingController(HomingConfig(step_rule=rule))
        results = run_landmark_trials(world, ctl, config, 30, seed=2)
        ok[rule] = sum(r.final_error < 1.0 for r in results)
    assert ok["gradient"] == 30  # measured 30
    assert ok["bisector"] < 30  # measured 29


def _landmark_views(rng, n, offset):
    """Bearings of ``n`` landmarks 1-4 m away from the origin and from ``offset``."""
    r, a = rng.uniform(1.0, 4.0, n), rng.uniform(-np.pi, np.pi, n)
    points = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    d = points - offset
    unit = np.linalg.norm
    return d / unit(d, axis=1, keepdims=True), points / unit(points, axis=1, keepdims=True)


def test_near_home_a_wrong_correspondence_is_left_out_and_the_law_arrives():
    """2 cm from home, two of 12 landmarks matched the wrong way round make the RMS error
    large; left out, it is small."""
    rng = np.random.default_rng(5)
    current, home = _landmark_views(rng, 12, np.array([0.02, 0.0]))
    current[[3, 9]] = current[[9, 3]]  # two landmarks matched the wrong way round
    keep = agreeing_landmarks(current, home, near_rad=0.03)
    assert keep.sum() == 10 and not keep[3] and not keep[9]
    assert rms_angle_error(current, home, "all") > 0.3
    assert rms_angle_error(current[keep], home[keep], "all") < 0.012


def test_far_from_home_and_with_few_landmarks_every_landmark_is_kept():
    rng = np.random.default_rng(6)
    current, home = _landmark_views(rng, 12, np.array([1.5, 0.5]))
    current[[3, 9]] = current[[9, 3]]
    assert agreeing_landmarks(current, home, near_rad=0.03).all()  # far: errors are the signal
    near, home5 = _landmark_views(rng, 5, np.array([0.02, 0.0]))
    near[[0, 1]] = near[[1, 0]]
    assert agreeing_landmarks(near, home5, near_rad=0.03).all()  # under 6: nothing to judge by
