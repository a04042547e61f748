"""The reversed rival of an upright answer (topo_nav.core.rival) and its flag
(``FlagChecks.max_rival_share``, the panoramas' and fisheyes' ``flags_for``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topo_nav.core.planar import estimate_planar, planar_pose
from topo_nav.core.rival import inlier_parallax_deg, reversed_rival_share
from topo_nav.core.snapshot import Snapshot
from topo_nav.vision.camera import Equirectangular
from topo_nav.vision.confidence import Confidence, FlagChecks, flags_for
from topo_nav.vision.direction import estimate_home_direction
from topo_nav.vision.matching import ViewMatch


def _points(rng: np.random.Generator, n: int, theta: float, phi: float, baseline: float):
    """Bearings (current, home) of ``n`` points 2-6 m around the robot, seen from two
    upright poses ``baseline`` apart, and the pose's ``t``."""
    direction = rng.normal(size=(n, 3)) * np.array([1.0, 1.0, 0.3])
    P_h = direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(2, 6, (n, 1))
    R, t = planar_pose(theta, phi)
    P_c = P_h @ R.T + baseline * t
    unit = [P / np.linalg.norm(P, axis=1, keepdims=True) for P in (P_c, P_h)]
    return unit[0], unit[1], t


def _two_ways(rng: np.random.Generator, n: int = 150):
    """Matches half of which fit one upright pose and half another whose way home points
    the opposite way: two structures the views cannot tell apart."""
    c1, h1, t1 = _points(rng, n, 0.3, 0.5, 1.0)
    c2, h2, _ = _points(rng, n, -0.4, 0.5 + math.pi, 1.0)
    return np.concatenate([c1, c2]), np.concatenate([h1, h2]), t1


def _match(c: np.ndarray, h: np.ndarray) -> ViewMatch:
    n = len(c)
    snaps = [Snapshot(np.zeros((n, 2)), b, np.zeros((n, 32), np.uint8)) for b in (c, h)]
    ids = np.arange(n)
    return ViewMatch(*snaps, np.stack([ids, ids], axis=1), np.ones(n, bool), planar=True)


def test_a_clear_answer_has_no_strong_reversed_rival() -> None:
    rng = np.random.default_rng(0)
    c, h, t = _points(rng, 300, 0.3, 0.5, 1.0)
    e = estimate_planar(c, h, rng)
    assert e is not None and e.t @ t > 0.999
    share = reversed_rival_share(c, h, e.phi, e.inlier_count, rng, at_least=0.5)
    assert share < 0.2


def test_two_structures_with_opposite_ways_home_make_each_the_others_rival() -> None:
    rng = np.random.default_rng(1)
    c, h, _ = _two_ways(rng)
    for phi in (0.5, 0.5 + math.pi):  # the first structure's answer, then the second's
        share = reversed_rival_share(c, h, phi, 150, rng, at_least=0.7)
        assert 0.95 <= share <= 1.1, phi
    assert reversed_rival_share(c[:2], h[:2], 0.5, 10, rng, at_least=0.7) == 0.0  # too few


def test_the_parallax_no_turn_explains() -> None:
    rng = np.random.default_rng(2)
    c, h, t = _points(rng, 200, 0.3, 0.5, 1.0)
    R, _ = planar_pose(0.3, 0.5)
    assert 5.0 < inlier_parallax_deg(R, t, c, h) < 40.0
    still_c, still_h, _ = _points(rng, 200, 0.3, 0.5, 0.01)  # a centimetre at 2-6 m
    assert inlier_parallax_deg(R, t, still_c, still_h) < 0.5
    assert math.isnan(inlier_parallax_deg(R, t, c[:2], h[:2]))


def test_the_panorama_flags_an_answer_whose_way_home_the_matches_cannot_tell() -> None:
    """Through ``estimate_home_direction`` with the panorama's flags: the two-way scene
    is flagged as possibly reversed, a clear one is not, and the search draws from a
    generator of its own (the caller's stream goes on as without it)."""
    flags = flags_for(Equirectangular(1024, 512))
    assert 0.5 < flags.max_rival_share < 1.0 and flags.rival_min_parallax_deg > 0.0
    without = FlagChecks(flags.max_sign_p, flags.min_front_share, flags.min_inlier_ratio)
    c, h, _ = _two_ways(np.random.default_rng(3))
    rngs = [np.random.default_rng(4), np.random.default_rng(4)]
    doubted = estimate_home_direction(_match(c, h), "planar-2pt", rngs[0], gate=None, flag=flags)
    plain = estimate_home_direction(_match(c, h), "planar-2pt", rngs[1], gate=None, flag=without)
    assert rngs[0].random() == rngs[1].random()
    assert doubted.confidence.rival_share > flags.max_rival_share
    assert math.isnan(plain.confidence.rival_share) and not plain.confidence.flags
    assert any("a pose pointing the other way fits" in f for f in doubted.confidence.flags)
    c, h, _ = _points(np.random.default_rng(5), 300, 0.3, 0.5, 1.0)
    clear = estimate_home_direction(_match(c, h), "planar-2pt", rngs[0], gate=None, flag=flags)
    assert clear.confidence.rival_share < flags.max_rival_share and not clear.confidence.flags


def test_no_rival_is_searched_where_a_turn_explains_the_parallax() -> None:
    c, h, _ = _points(np.random.default_rng(6), 300, 0.3, 0.5, 0.05)  # 5 cm at 2-6 m
    flags = flags_for(Equirectangular(1024, 512))
    rng = np.random.default_rng(7)
    d = estimate_home_direction(_match(c, h), "planar-2pt", rng, gate=None, flag=flags)
    assert not d.at_home and math.isnan(d.confidence.rival_share)


def test_the_rival_flags_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="max_rival_share must be positive, got 0"):
        FlagChecks(max_rival_share=0.0)
    with pytest.raises(ValueError, match="rival_min_parallax_deg must be finite"):
        FlagChecks(rival_min_parallax_deg=-1.0)
    with pytest.raises(ValueError, match="rival_min_parallax_deg must be finite"):
        FlagChecks(rival_min_parallax_deg=math.inf)
    share = Confidence(50, 0.5, 0.2, front_share=1.0, sign_votes=40, rival_share=0.9)
    line = FlagChecks(max_rival_share=0.8).flags(share)
    assert line == (
        "the way home may be reversed: a pose pointing the other way fits 90% as many "
        "matches, above 80%",
    )
    assert FlagChecks().flags(share) == ()  # off by default
