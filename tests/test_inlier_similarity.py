"""The inlier-similarity flag (``FlagChecks.min_inlier_similarity``, the panoramas' and
fisheyes' ``flags_for``): an answer fitted to matches whose XFeat descriptors are weak."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from topo_nav.core.planar import planar_pose
from topo_nav.core.snapshot import Snapshot
from topo_nav.vision.camera import Equirectangular, Pinhole, fisheye150
from topo_nav.vision.confidence import Confidence, FlagChecks, flags_for
from topo_nav.vision.direction import estimate_home_direction
from topo_nav.vision.matching import ViewMatch
from topo_nav.vision.similarity import UPRIGHT_MIN_INLIER_SIMILARITY, inlier_similarity


def _scene(rng: np.random.Generator, n: int = 200, strays: int = 60):
    """Bearings (current, home) of ``n`` points 2-6 m around the robot seen from two
    upright poses 1 m apart, the pose ``(R, t)``, and ``strays`` matches of nothing."""
    direction = rng.normal(size=(n, 3)) * np.array([1.0, 1.0, 0.3])
    P_h = direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(2, 6, (n, 1))
    R, t = planar_pose(0.3, 0.5)
    P_c = P_h @ R.T + t
    c, h = (P / np.linalg.norm(P, axis=1, keepdims=True) for P in (P_c, P_h))
    noise = rng.normal(size=(2, strays, 3))
    c = np.concatenate([c, noise[0] / np.linalg.norm(noise[0], axis=1, keepdims=True)])
    h = np.concatenate([h, noise[1] / np.linalg.norm(noise[1], axis=1, keepdims=True)])
    return c, h, R, t


def _descriptors(rng: np.random.Generator, m: int, cosine: float):
    """``m`` pairs of unit 64-float rows (XFeat's) whose cosine similarity is about
    ``cosine``."""
    home = rng.normal(size=(m, 64))
    home /= np.linalg.norm(home, axis=1, keepdims=True)
    sigma = math.sqrt((1 / cosine**2 - 1) / 64)
    cur = home + sigma * rng.normal(size=(m, 64))
    cur /= np.linalg.norm(cur, axis=1, keepdims=True)
    return cur.astype(np.float32), home.astype(np.float32)


def _match(c, h, dc, dh) -> ViewMatch:
    n = len(c)
    ids = np.arange(n)
    snaps = [Snapshot(np.zeros((n, 2)), b, d) for b, d in ((c, dc), (h, dh))]
    return ViewMatch(*snaps, np.stack([ids, ids], axis=1), np.ones(n, bool), planar=True)


def test_the_median_similarity_is_the_inliers_only() -> None:
    rng = np.random.default_rng(0)
    c, h, R, t = _scene(rng, strays=300)
    dc, dh = _descriptors(rng, len(c), 0.95)
    dc[200:] = _descriptors(rng, 300, 0.95)[0]  # the strays' rows, of other pairs: cosine ~0
    cosine = np.einsum("ij,ij->i", dc.astype(float), dh.astype(float))
    assert np.median(cosine) < 0.3  # over every match the strays, most of them, decide
    sim = inlier_similarity(_match(c, h, dc, dh), R, t)
    assert abs(sim - np.median(cosine[:200])) < 0.01 and 0.93 < sim < 0.97
    assert math.isnan(inlier_similarity(_match(c[:0], h[:0], dc[:0], dh[:0]), R, t))
    orb = np.zeros((len(c), 32), np.uint8)
    assert math.isnan(inlier_similarity(_match(c, h, orb, orb), R, t))  # not XFeat's


def test_the_panorama_flags_an_answer_fitted_to_weak_matches() -> None:
    """Through ``estimate_home_direction`` with the panorama's flags: the same right pose
    is clean where its inliers' descriptors are alike (0.9) and flagged where they are
    weak (0.7); descriptors that are not XFeat's have no figure."""
    flags = flags_for(Equirectangular(2048, 1024))
    rng = np.random.default_rng(1)
    c, h, _, t = _scene(rng)
    for cosine, flagged in ((0.9, False), (0.7, True)):
        dc, dh = _descriptors(np.random.default_rng(2), len(c), cosine)
        d = estimate_home_direction(
            _match(c, h, dc, dh), "planar-2pt", np.random.default_rng(3), gate=None, flag=flags
        )
        assert d.vector @ t > 0.999
        assert abs(d.confidence.inlier_similarity - cosine) < 0.02
        lines = [f for f in d.confidence.flags if "may fit chance matches" in f]
        assert bool(lines) == flagged, cosine
    orb = np.zeros((len(c), 32), np.uint8)
    d = estimate_home_direction(
        _match(c, h, orb, orb), "planar-2pt", np.random.default_rng(3), gate=None, flag=flags
    )
    assert math.isnan(d.confidence.inlier_similarity) and not d.confidence.flags


def test_the_inlier_similarity_flags_settings() -> None:
    assert UPRIGHT_MIN_INLIER_SIMILARITY == 0.80
    for camera in (Equirectangular(1024, 512), fisheye150(640, 480)):
        assert flags_for(camera).min_inlier_similarity == UPRIGHT_MIN_INLIER_SIMILARITY
    K = np.array([[525.0, 0, 320], [0, 525.0, 240], [0, 0, 1]])
    assert flags_for(Pinhole(640, 480, K)).min_inlier_similarity == 0.0
    weak = Confidence(50, 0.3, 0.5, front_share=1.0, sign_votes=50, inlier_similarity=0.79)
    assert FlagChecks(min_inlier_similarity=0.8).flags(weak) == (
        "the pose may fit chance matches: its inliers' descriptors have a median "
        "similarity of 0.790, below 0.8",
    )
    assert FlagChecks(min_inlier_similarity=0.8).flags(replace(weak, inlier_similarity=0.8)) == ()
    assert (
        FlagChecks(min_inlier_similarity=0.8).flags(replace(weak, inlier_similarity=math.nan)) == ()
    )
    assert FlagChecks().flags(weak) == ()  # off by default
    with pytest.raises(ValueError, match=r"min_inlier_similarity must lie in \[0, 1\]"):
        FlagChecks(min_inlier_similarity=1.5)
