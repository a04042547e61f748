"""The upright pose of :mod:`topo_nav.core.planar` freed of the level assumption.

Pure numpy. The upright model assumes two level cameras; a real one is never quite
level, and a tilt of a degree or two already pulls the upright direction off by
degrees (``tools/bench_tilt.py``). :func:`unlevel_refinement` refines the upright pose
with all five degrees of freedom where that earns its extra parameters, then levels
the pair by the refined pose and runs the upright LO-MSAC again: with the relative tilt
taken out, the true matches fit the upright model once more, including those the first
consensus lost to the tilt.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epipolar import angular_residuals, check_bearing_pair, essential_from_pose
from .planar import PlanarEstimate, estimate_planar
from .refinement import MIN_REFINED, front_pose, refine_pose, refine_pose_gain, rotation_from_vector
from .rotations import rotation_from_rpy

Array = NDArray[np.float64]
Pose = tuple[Array, Array, NDArray[np.bool_]]  # R, t, inliers

#: Residual (degrees) under the upright pose within which a match joins a refinement:
#: the misfit a camera tilted by a few degrees gives a true match (rendered
#: ``apartment`` at up to 4 degrees: ``tools/bench_tilt.py``).
UNLEVEL_GATHER_DEG = 5.0
#: Rounds of levelling and upright LO-MSAC after the refinement, each kept only where
#: it lowers the MSAC cost of all the matches (by more than :data:`_MIN_GAIN`). Chosen
#: on one draw of tilts of the real TUM pairs and the rendered panoramas of
#: ``tools/bench_tilt.py``: one round left rendered pairs tilted by up to 2 degrees 3.6
#: degrees off on average, two 0.7, and a third changed nothing; reported on another.
RELEVEL_ROUNDS = 2
_STEPS = 15  # Levenberg-Marquardt iterations of each refinement: it starts close
#: A refinement stops at a step shorter than this (radians, 0.006 deg): on the rendered
#: tilted pairs of ``tools/bench_tilt.py`` it leaves every error as at 1e-10, in 38% fewer
#: steps.
_STEP_TOL = 1e-4
#: Parameters the full pose adds to the upright one: two of tilt, one of the translation's
#: elevation.
_FREED = 3
#: Share of the MSAC cost a levelling round must take off to be kept. A fresh upright
#: search that finds the consensus it started from again takes off a fraction of a
#: percent (real TUM pairs tilted by up to 1 degree: 27 of 30 such rounds under 0.1%);
#: one that finds the matches the tilt hid, 2% to 86%. Chosen on one draw of tilts of
#: ``tools/bench_tilt.py`` as the largest share that cost no pair there more than 0.1
#: degree of AAE (2% cost rendered pairs tilted by 2 degrees 2.9), reported on another.
_MIN_GAIN = 0.01
_MIN_LEVEL_MOVE = 0.1  # sine of the least elevation off the vertical a pair is levelled at


def unlevel_refinement(
    estimate: PlanarEstimate,
    current: ArrayLike,
    home: ArrayLike,
    rng: np.random.Generator,
    *,
    threshold_deg: float = 1.0,
    rounds: int = RELEVEL_ROUNDS,
) -> Pose | None:
    """The upright pose ``estimate`` of ``current``, ``home`` ``(N, 3)`` refined as a full
    relative pose, for cameras that are not quite level; None where the upright pose
    stands.

    The ``n`` matches within :data:`UNLEVEL_GATHER_DEG` of the upright pose are refined
    with all five degrees of freedom
    (:func:`topo_nav.core.refinement.refine_pose`, robust Levenberg-Marquardt on the
    epipolar residuals). The refined pose is kept only if it earns its three extra
    parameters by the Bayesian information criterion (Schwarz, *Ann. Statist.* 1978),
    the Cauchy loss being the residuals' negative log-likelihood: its loss must fall
    below the upright pose's by more than ``3/2 ln n``. Level cameras then keep the
    upright answer, whose two parameters fit their noise less. A kept pose is refined
    once more on the matches within ``threshold_deg`` of it, and cheirality picks the
    sign of ``t`` (:func:`~topo_nav.core.refinement.front_pose`); then up to
    ``rounds`` rounds of :func:`_relevelled` (0: none). Returns ``(R, t, inliers)``, or
    None where fewer than :data:`~topo_nav.core.refinement.MIN_REFINED` matches fit
    or the criterion keeps the upright pose. ``rng`` draws the samples of the levelled
    LO-MSAC.
    """
    c, h = check_bearing_pair(current, home)
    near = _near(estimate.R, estimate.t, c, h)
    if near is None:
        return None
    n = int(near.sum())
    R, t, gain = refine_pose_gain(
        estimate.R, estimate.t, c[near], h[near], iterations=_STEPS, step_tol=_STEP_TOL
    )
    if gain <= 0.5 * _FREED * np.log(n):
        return None
    pose = _on_inliers(R, t, c, h, threshold_deg)
    if pose is None:
        return None
    return _relevelled(pose, c, h, rng, threshold_deg, rounds)


def _relevelled(
    pose: Pose,
    c: Array,
    h: Array,
    rng: np.random.Generator,
    threshold_deg: float,
    rounds: int,
) -> Pose:
    """``pose`` improved by levelling: each round finds the upright pose of the matches
    levelled by it afresh (:func:`levelled_upright`) and refines it as
    :func:`unlevel_refinement` does.
    A round is kept only where it lowers the MSAC cost of all the matches by more than
    :data:`_MIN_GAIN` (a smaller gain is the same consensus found again), and the
    first that does not ends them."""
    cost = _msac(pose, c, h, threshold_deg)
    for _ in range(rounds):
        upright = _levelled_upright(pose[0], pose[1], c, h, rng, threshold_deg)
        if upright is None:
            break
        R, t = upright
        near = _near(R, t, c, h)
        if near is None:
            break
        R, t, _ = refine_pose(R, t, c[near], h[near], iterations=_STEPS, step_tol=_STEP_TOL)
        got = _on_inliers(R, t, c, h, threshold_deg)
        if got is None or (new := _msac(got, c, h, threshold_deg)) >= cost * (1.0 - _MIN_GAIN):
            break
        pose, cost = got, new
    return pose


def levelled_upright(
    R: ArrayLike,
    t: ArrayLike,
    current: ArrayLike,
    home: ArrayLike,
    rng: np.random.Generator,
    *,
    threshold_deg: float = 1.0,
) -> tuple[Array, Array] | None:
    """The upright pose of ``current``, ``home`` ``(N, 3)`` found afresh in the frames that
    make the pose ``(R, t)`` upright, turned back: ``(R, t)`` in the views' own frames.

    Both views are turned by :func:`levelling`, the upright LO-MSAC
    (:func:`~topo_nav.core.planar.estimate_planar`, its consensus at ``threshold_deg``
    over all the matches) runs on the levelled bearings, and its pose is turned back.
    Where ``(R, t)`` is right the true matches fit the upright model in those frames,
    including those its tilt hid from an upright search in the views' own. None where
    the pose cannot be levelled (a move near the vertical) or no upright pose is found.
    """
    c, h = check_bearing_pair(current, home)
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    return _levelled_upright(R, t, c, h, rng, threshold_deg)


def _levelled_upright(
    R: Array, t: Array, c: Array, h: Array, rng: np.random.Generator, threshold_deg: float
) -> tuple[Array, Array] | None:
    """:func:`levelled_upright` on unit bearings."""
    frames = levelling(R, t)
    if frames is None:
        return None
    A, B = frames
    e = estimate_planar(c @ A.T, h @ B.T, rng, threshold_deg=threshold_deg)
    if e is None:
        return None
    return A.T @ e.R @ B, A.T @ e.t


def levelling(R: Array, t: Array) -> tuple[Array, Array] | None:
    """Rotations ``(A, B)`` of the current and the home view that make the pose ``(R, t)``
    upright: ``A R B^T`` a turn about the vertical and ``A t`` horizontal, so that the
    bearings ``A c``, ``B h`` fit the upright model. ``B`` is the least tilt that lays the
    move (``R^T t``, home frame) in the horizontal plane, ``A`` the least that then
    makes the rotation a yaw; None for a move within about 6 degrees of the vertical,
    which no upright pose describes."""
    move = R.T @ t
    flat = np.array([move[0], move[1], 0.0])
    if np.linalg.norm(flat) < _MIN_LEVEL_MOVE:
        return None
    axis = np.cross(move, flat / np.linalg.norm(flat))
    s = float(np.linalg.norm(axis))  # sine of the move's elevation
    B = np.eye(3) if s < 1e-12 else rotation_from_vector(axis * (np.arcsin(min(s, 1.0)) / s))
    M = R @ B.T
    yaw = float(np.arctan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1]))
    return rotation_from_rpy(0.0, 0.0, yaw) @ M.T, B


def _near(R: Array, t: Array, c: Array, h: Array) -> NDArray[np.bool_] | None:
    """The matches within :data:`UNLEVEL_GATHER_DEG` of ``(R, t)``, which a refinement
    starts from; None where fewer than ``MIN_REFINED`` are."""
    near = _residuals(R, t, c, h) < np.deg2rad(UNLEVEL_GATHER_DEG)
    return near if near.sum() >= MIN_REFINED else None


def _on_inliers(
    R: Array,
    t: Array,
    c: Array,
    h: Array,
    threshold_deg: float,
) -> Pose | None:
    """``(R, t)`` refined on its matches within ``threshold_deg``, with cheirality's sign
    and those inliers; None where fewer than ``MIN_REFINED`` fit."""
    fit = _residuals(R, t, c, h) < np.deg2rad(threshold_deg)
    if fit.sum() >= MIN_REFINED:
        R, t, _ = refine_pose(R, t, c[fit], h[fit], iterations=_STEPS, step_tol=_STEP_TOL)
        fit = _residuals(R, t, c, h) < np.deg2rad(threshold_deg)
    if fit.sum() < MIN_REFINED:
        return None
    R, t = front_pose(R, t, c[fit], h[fit])
    return R, t, fit


def _residuals(R: Array, t: Array, c: Array, h: Array) -> Array:
    """Angular epipolar residuals (radians) of every match under ``(R, t)``."""
    return angular_residuals(essential_from_pose(R, t), c, h)


def _msac(pose: Pose, c: Array, h: Array, threshold_deg: float) -> float:
    """MSAC cost of ``pose`` over all the matches: squared residuals truncated at
    ``threshold_deg`` (radians squared)."""
    cap = np.deg2rad(threshold_deg) ** 2
    return float(np.minimum(_residuals(pose[0], pose[1], c, h) ** 2, cap).sum())
