"""The bearing-only homing law (paper Sec. V), the gradient law on bearings (Tron &
Daniilidis), step policies, arrival, and the ALV baseline (:func:`alv_vector`,
:class:`ALVController`).

Pure numpy: bearings in, vectors out. Nothing here moves a robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .bearings import (
    PairSpec,
    check_bearings,
    check_pair_bearings,
    pair_indices,
    row_dots,
    separation_angles,
)

Weighting = Literal["linear", "cosine"]
Policy = Literal["adaptive", "fixed"]
StepRule = Literal["auto", "bisector", "gradient"]
#: ``full_step_error_rad`` of each step rule when it is left unset (chosen on seeds 0-4 of
#: the landmark simulation, see BENCHMARKS.md "3-D step rule").
FULL_STEP_ERROR_RAD: dict[str, float] = {"bisector": 0.15, "gradient": 0.10}
#: The robot's reach per cycle as a fraction of the world's size, for a ``max_step`` left
#: unset (:meth:`HomingConfig.for_world`): the paper's 5 units in its 100-unit room.
REACH_PER_WORLD_SIZE = 1 / 20
GROSS_PAIR_ERROR_RAD = 0.1  # a landmark this far from the others near home is a wrong match


def angle_errors(
    current: ArrayLike, home: ArrayLike, pairs: PairSpec = "ring"
) -> NDArray[np.float64]:
    """Separation-angle errors ``beta_k - beta*_k`` in radians, one per pair (Eq. 1, 2)."""
    c, h = check_pair_bearings(current, home)
    p = pair_indices(c.shape[0], pairs)
    return separation_angles(c, p) - separation_angles(h, p)


def rms_angle_error(current: ArrayLike, home: ArrayLike, pairs: PairSpec = "ring") -> float:
    """Root-mean-square separation-angle error in radians: the image-only distance to home."""
    e = angle_errors(current, home, pairs)
    return float(np.sqrt(np.mean(e * e)))


def homing_vector(
    current: ArrayLike,
    home: ArrayLike,
    pairs: PairSpec = "ring",
    weighting: Weighting = "linear",
) -> NDArray[np.float64]:
    """The homing vector ``V`` of shape ``(d,)`` in the frame of ``current``.

    ``V = -sum_k w_k (beta_k - beta*_k) (u_a + u_b)`` over pairs ``k = (a, b)``,
    with ``w_k = 1`` for ``"linear"`` (Eq. 9, 16, 17) and ``w_k = 2 cos(beta_k / 2)``
    for ``"cosine"`` (Eq. 8, 18, 19). Moving along ``u_a + u_b`` (the bisector of the
    pair) widens ``beta_k``, so the minus sign steers every pair toward its home angle.

    Parameters
    ----------
    current, home : array_like, shape (N, d)
        Bearings of the same N landmarks seen now and at home; d in {2, 3}; rows need
        not be unit length. At least 3 landmarks in 2D, 4 in 3D.
    pairs : {"ring", "all"} or array_like of int, shape (K, 2)
        Which landmark pairs to compare.
    weighting : {"linear", "cosine"}
        Per-pair weight.
    """
    c, h = check_pair_bearings(current, home)
    if weighting not in ("linear", "cosine"):
        raise ValueError(f"weighting must be 'linear' or 'cosine', got {weighting!r}")
    ring = isinstance(pairs, str) and pairs == "ring"
    p = None if ring else pair_indices(c.shape[0], pairs)
    beta, err = _pair_errors(c, h, p)
    w = err if weighting == "linear" else 2.0 * np.cos(0.5 * beta) * err
    return _bisector_sum(c, p, w)


def _pair_errors(
    c: NDArray[np.float64], h: NDArray[np.float64], p: NDArray[np.intp] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(beta_k, beta_k - beta*_k)`` on unit rows; ``p=None`` is the ring (the hot
    path: slices instead of fancy indexing, no copies)."""
    if p is None:
        dc, dh = _ring_dots(c), _ring_dots(h)
    else:
        dc = row_dots(c[p[:, 0]], c[p[:, 1]])
        dh = row_dots(h[p[:, 0]], h[p[:, 1]])
    beta = np.arccos(dc.clip(-1.0, 1.0))
    return beta, beta - np.arccos(dh.clip(-1.0, 1.0))


def _ring_dots(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """``u[i] . u[(i + 1) % n]`` for every row i."""
    out = np.empty(u.shape[0])
    row_dots(u[:-1], u[1:], out=out[:-1])
    out[-1] = u[-1] @ u[0]
    return out


def _bisector_sum(
    c: NDArray[np.float64], p: NDArray[np.intp] | None, w: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``-sum_k w_k (u_a + u_b)`` without forming the (K, d) bisectors: accumulate a
    coefficient per landmark, then one matrix-vector product. ``p=None``: the ring."""
    if p is None:
        coeff = w.copy()
        coeff[1:] += w[:-1]
        coeff[0] += w[-1]
    else:
        n = c.shape[0]
        coeff = np.bincount(p[:, 0], w, n) + np.bincount(p[:, 1], w, n)
    return -(coeff @ c)


def rotation_from_bearings(
    current: ArrayLike, home: ArrayLike, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """The rotation ``R`` ``(d, d)`` minimising ``sum_i w_i |c_i - R h_i|^2``: the
    current-from-home rotation that best explains the bearings (orthogonal Procrustes,
    Kabsch: SVD of ``sum w_i c_i h_i^T`` with the sign fix that keeps ``det R = +1``).

    Exact at home (``c_i = R h_i``); away from home part of the translation's parallax
    is taken for rotation. The d-dimensional, weighted form of
    :func:`topo_nav.core.refinement.rotation_between`.
    """
    c, h = check_pair_bearings(current, home)
    return _rotation(c, h, _row_weights(weights, c.shape[0]))


def _row_weights(weights: ArrayLike | None, n: int) -> NDArray[np.float64]:
    if weights is None:
        return np.ones(n)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n,) or not np.all(np.isfinite(w) & (w >= 0)):
        raise ValueError(f"weights must be {n} finite numbers >= 0, got shape {w.shape}")
    return w


def _rotation(
    c: NDArray[np.float64], h: NDArray[np.float64], w: NDArray[np.float64]
) -> NDArray[np.float64]:
    u, _, vt = np.linalg.svd((c * w[:, None]).T @ h)
    fix = np.ones(c.shape[1])
    fix[-1] = np.sign(np.linalg.det(u @ vt)) or 1.0
    return (u * fix) @ vt


def gradient_vector(
    current: ArrayLike, home: ArrayLike, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """The gradient homing vector ``sum_i w_i (c_i - R h_i)`` of shape ``(d,)``, current frame.

    Tron & Daniilidis' law: for the cost ``phi(x) = sum_i |l_i - x| (1 - c_i . h_i)``
    (bearings in one frame, ``l_i`` the landmarks) the negative gradient in ``x`` is
    ``sum_i (c_i - h_i)``: the distances cancel, so the descent direction needs
    bearings only, and ``phi`` has home as its only minimum. Their frame alignment
    (a compass) is replaced by ``R`` from :func:`rotation_from_bearings` on the same
    bearings. With a true ``R`` this is ``N`` times the ALV difference (:func:`alv_vector`).

    Parameters
    ----------
    current, home : array_like, shape (N, d)
        Matched bearings as in :func:`homing_vector`.
    weights : array_like, shape (N,), optional
        Per-landmark weights (default 1), in the rotation fit and the sum.
    """
    c, h = check_pair_bearings(current, home)
    return _gradient(c, h, _row_weights(weights, c.shape[0]))


def _gradient(
    c: NDArray[np.float64], h: NDArray[np.float64], w: NDArray[np.float64]
) -> NDArray[np.float64]:
    return w @ (c - h @ _rotation(c, h, w).T)


def _robust_gradient(
    c: NDArray[np.float64], h: NDArray[np.float64], scale: float | None
) -> NDArray[np.float64]:
    """:func:`gradient_vector`; with a Huber ``scale``, rows whose residual
    ``|c_i - R h_i|`` is above ``scale`` times the median are down-weighted and the
    rotation is refitted with those weights."""
    w = np.ones(c.shape[0])
    if scale is None:
        return _gradient(c, h, w)
    residual = np.linalg.norm(c - h @ _rotation(c, h, w).T, axis=1)
    return _gradient(c, h, huber_weights(residual, scale))


def agreeing_landmarks(current: ArrayLike, home: ArrayLike, near_rad: float) -> NDArray[np.bool_]:
    """The landmarks ``(N,)`` to home on: near home, those whose separation angles agree.

    Where the median separation-angle error of all pairs (Eq. 1, 2) is below
    ``near_rad`` the robot is near home, and true correspondences agree closely there;
    a landmark whose median error against the others exceeds
    ``max(GROSS_PAIR_ERROR_RAD, 4 x that median)`` is a wrong correspondence (near home
    the views differ by little but a turn, so the epipolar check that verified the
    matches hardly constrains them) and is left out. Elsewhere, under 6 landmarks, or
    where fewer than ``max(4, N // 2)`` would stay, every landmark is kept.
    """
    c, h = check_pair_bearings(current, home)
    n = c.shape[0]
    keep = np.ones(n, dtype=bool)
    if n < 6:
        return keep
    p = pair_indices(n, "all")
    e = np.abs(angle_errors(c, h, p))
    median = float(np.median(e))
    if median >= near_rad:
        return keep
    err = np.full((n, n), np.nan)  # each landmark's errors against the others, by row
    err[p[:, 0], p[:, 1]] = err[p[:, 1], p[:, 0]] = e
    agree = np.nanmedian(err, axis=1) <= max(GROSS_PAIR_ERROR_RAD, 4.0 * median)
    return agree if agree.sum() >= max(4, n // 2) else keep


def huber_weights(errors_rad: NDArray[np.float64], scale: float) -> NDArray[np.float64]:
    """Per-pair Huber weights: 1 where ``|e_k| <= scale * median |e|``, else
    ``scale * median |e| / |e_k|`` (a wrong correspondence gives its pairs errors far
    above the others'; this caps their pull on ``V``)."""
    a = np.abs(errors_rad)
    limit = scale * float(np.median(a))
    if limit <= 0.0:
        return np.ones_like(a)
    return np.minimum(1.0, limit / np.maximum(a, 1e-300))


def alv_vector(
    current: ArrayLike, home: ArrayLike, current_from_home: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Average-landmark-vector homing direction (Lambrinos et al., the paper's ref. [16]).

    ``ALV(x) = mean of the unit bearings``; the homing vector is
    ``ALV(current) - ALV(home)`` once both are in one orientation, which ALV needs a
    compass for: ``current_from_home`` (d x d) rotates home-frame vectors into the
    current frame. ALV does not need matched rows, only the same landmark set.
    """
    c = check_bearings(current, "current")
    h = check_bearings(home, "home")
    if c.shape[1] != h.shape[1]:
        raise ValueError(f"current is {c.shape[1]}-D but home is {h.shape[1]}-D")
    alv_home = h.mean(axis=0)
    if current_from_home is not None:
        alv_home = np.asarray(current_from_home, dtype=np.float64) @ alv_home
    return c.mean(axis=0) - alv_home


def _is_number(value: object) -> bool:
    """A real number (not a bool, a string or an array), as a setting must be."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


@dataclass(frozen=True)
class HomingConfig:
    """Settings of :class:`HomingController`.

    Attributes
    ----------
    pairs, weighting
        As in :func:`homing_vector`.
    step_rule
        The step's direction. ``"bisector"``: the paper's homing vector ``V``
        (:func:`homing_vector`). ``"gradient"``: Tron & Daniilidis' gradient law with the
        rotation estimated from the same bearings (:func:`gradient_vector`); the step's
        length still comes from ``V`` and the policy. ``"auto"`` (default):
        ``"gradient"`` for 3D bearings, ``"bisector"`` for 2D. In the paper's 3D
        simulation (4 of 800 features, 50 iterations) the gradient rule lifts success
        on unseen seeds from 96.7% to 99.8%; in 2D it is level with the paper's law on a
        holonomic robot and 1-2 points below it on a unicycle (BENCHMARKS.md).
    policy
        ``"fixed"``: step = ``gain * V`` (the paper's loop, Eq. 17), clipped to
        ``max_step``; its gain must suit the world's size. ``"adaptive"`` (default):
        step length = ``max_step * min(1, |V| / K / full_step_error_rad)`` along ``V``,
        K the number of pairs. ``|V| / K`` is a mean angle error, dimensionless, so the
        law scales with ``max_step`` alone and needs no tuning to the world's size.
    gain
        Distance per radian of homing vector, for the ``"fixed"`` policy.
    max_step
        Longest step in world units (the robot's reach in one cycle). ``None``
        (default): not set, because bearings carry no scale (a world ten times larger
        gives the same bearings and asks for ten times the steps); the caller that
        knows the world's size sets it with :meth:`for_world` (the simulations do), a
        robot sets its own reach. :meth:`HomingController.step` refuses an unset one.
    full_step_error_rad
        Mean per-pair angle error at and above which the adaptive policy takes a
        full step. ``None`` (default): the step rule's own (:data:`FULL_STEP_ERROR_RAD`:
        0.15 rad for ``"bisector"``, 0.10 for ``"gradient"``).
    arrival_error_rad
        RMS angle error below which the robot counts as home.
    robust_scale
        ``None`` (default): the paper's law. A number c: pairs whose angle error is
        above c times the median pair error get Huber weights (:func:`huber_weights`),
        against wrong correspondences; worth it with many features (c = 2 measured
        best, see BENCHMARKS.md), useless with the paper's 3-4. With the gradient rule
        the landmarks get Huber weights too, on their residuals ``|c_i - R h_i|``.
    """

    pairs: str = "ring"
    weighting: Weighting = "linear"
    step_rule: StepRule = "auto"
    policy: Policy = "adaptive"
    gain: float = 10.0
    max_step: float | None = None
    full_step_error_rad: float | None = None
    arrival_error_rad: float = 1e-3
    robust_scale: float | None = None

    def __post_init__(self) -> None:
        if self.pairs not in ("ring", "all"):
            raise ValueError(f"pairs must be 'ring' or 'all', got {self.pairs!r}")
        if self.weighting not in ("linear", "cosine"):
            raise ValueError(f"weighting must be 'linear' or 'cosine', got {self.weighting!r}")
        if self.step_rule not in ("auto", "bisector", "gradient"):
            raise ValueError(
                f"step_rule must be 'auto', 'bisector' or 'gradient', got {self.step_rule!r}"
            )
        if self.policy not in ("adaptive", "fixed"):
            raise ValueError(f"policy must be 'adaptive' or 'fixed', got {self.policy!r}")
        for name in ("gain", "max_step", "full_step_error_rad", "arrival_error_rad"):
            value = getattr(self, name)
            if name in ("max_step", "full_step_error_rad") and value is None:
                continue
            if not (_is_number(value) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        r = self.robust_scale
        if r is not None and not (_is_number(r) and np.isfinite(r) and r > 0):
            raise ValueError(f"robust_scale must be None or a positive number, got {r!r}")

    def rule_for(self, dim: int) -> str:
        """The step rule used on ``dim``-dimensional bearings (``"auto"`` resolved)."""
        if self.step_rule != "auto":
            return self.step_rule
        return "gradient" if dim == 3 else "bisector"

    def full_step_for(self, rule: str) -> float:
        """``full_step_error_rad``, or the rule's default if it is unset."""
        f = self.full_step_error_rad
        return FULL_STEP_ERROR_RAD[rule] if f is None else f

    def for_world(self, size: float) -> HomingConfig:
        """This config with ``max_step = size * REACH_PER_WORLD_SIZE`` if it is unset
        (``size``: the side of the world, world units); unchanged otherwise."""
        return self if self.max_step is not None else replace(self, max_step=_reach(size))


def _reach(size: float) -> float:
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"world size must be a positive number, got {size!r}")
    return float(size) * REACH_PER_WORLD_SIZE


@dataclass(frozen=True)
class HomingStep:
    """One control cycle: what the controller saw and what it commands.

    Attributes
    ----------
    vector : ndarray, shape (d,)
        The raw direction vector of the step rule, robot frame: ``V``
        (:func:`homing_vector`) for ``"bisector"``, :func:`gradient_vector` for
        ``"gradient"``.
    step : ndarray, shape (d,)
        Displacement to make this cycle, robot frame, world units.
    errors_rad : ndarray, shape (K,)
        Separation-angle errors ``beta_k - beta*_k``.
    rms_error_rad : float
        RMS of ``errors_rad``: the image-only distance to home.
    arrived : bool
        ``rms_error_rad`` below the arrival threshold (then ``step`` is zero).
    """

    vector: NDArray[np.float64]
    step: NDArray[np.float64]
    errors_rad: NDArray[np.float64]
    rms_error_rad: float
    arrived: bool


@dataclass(frozen=True)
class HomingController:
    """Turns matched bearings into a step toward home; stateless, one cycle per call.

    Stateless on purpose: in the landmark simulation (3-4 random features per cycle,
    300 trials per variant) none of the small states we tried measured better than
    this law: momentum on the step direction (EMA of unit steps, 0.3-0.8), a geometric
    mean of the error proxy over 3 cycles, a cap on step growth (x1.5-2 per cycle), an
    Rprop-like gain cut on direction reversals, and full-step thresholds of 0.05-0.3
    rad all gave equal or lower success. Momentum also assumes the robot's frame does
    not turn between cycles, which a unicycle breaks. With the gradient rule, growing
    the step while successive directions agree (compared in the home frame through the
    estimated rotation) reached 100% in 3D but cost the 2D unicycle 5-50 points: a
    robot that turns before it drives keeps commanding the same direction.
    """

    config: HomingConfig = field(default_factory=HomingConfig)

    def for_world(self, size: float) -> HomingController:
        """This controller with its reach set from the world's size if unset
        (:meth:`HomingConfig.for_world`)."""
        return HomingController(self.config.for_world(size))

    def step(self, current: ArrayLike, home: ArrayLike) -> HomingStep:
        """One control cycle on matched bearings (row i of both is the same landmark).

        Raises
        ------
        ValueError
            If the bearings are bad (:func:`check_pair_bearings`), or ``max_step`` is
            unset.
        """
        cfg = self.config
        max_step = _require_reach(cfg.max_step)
        c, h = check_pair_bearings(current, home)
        p = None if cfg.pairs == "ring" else pair_indices(c.shape[0], cfg.pairs)
        beta, err = _pair_errors(c, h, p)
        rms = float(np.sqrt(np.mean(err * err)))
        w = err if cfg.weighting == "linear" else 2.0 * np.cos(0.5 * beta) * err
        pairs_used = float(err.shape[0])
        if cfg.robust_scale is not None:
            hw = huber_weights(err, cfg.robust_scale)
            w = w * hw
            pairs_used = float(hw.sum())
        v = _bisector_sum(c, p, w)
        norm = float(np.linalg.norm(v))
        arrived = rms < cfg.arrival_error_rad
        rule = cfg.rule_for(c.shape[1])
        direction = v if rule == "bisector" else _robust_gradient(c, h, cfg.robust_scale)
        d_norm = float(np.linalg.norm(direction))
        if arrived or norm == 0.0 or d_norm == 0.0:
            return HomingStep(direction, np.zeros_like(v), err, rms, arrived)
        if cfg.policy == "fixed":
            length = min(cfg.gain * norm, max_step)
        else:
            full = cfg.full_step_for(rule)
            length = max_step * min(1.0, norm / pairs_used / full)
        return HomingStep(direction, direction * (length / d_norm), err, rms, arrived)


def _require_reach(max_step: float | None) -> float:
    if max_step is None:
        raise ValueError(
            "max_step is not set: give the robot's reach per cycle in world units, "
            "or use for_world(size) with the world's size"
        )
    return max_step


@dataclass(frozen=True)
class ALVController:
    """The average-landmark-vector baseline (:func:`alv_vector`) as a controller.

    It needs a compass: :meth:`step` takes ``current_from_home``. Steps follow the
    adaptive policy of :class:`HomingController`, on ``|ALV(current) - ALV(home)|``
    (also dimensionless: about distance over landmark range).

    Attributes
    ----------
    max_step : float or None
        Longest step in world units; ``None`` as in :class:`HomingConfig`.
    full_step : float
        ALV difference at and above which the step is a full ``max_step``.
    """

    max_step: float | None = None
    full_step: float = 0.15

    def __post_init__(self) -> None:
        m = self.max_step
        if m is not None and not (np.isfinite(m) and m > 0):
            raise ValueError(f"max_step must be None or a positive number, got {m!r}")
        if not (np.isfinite(self.full_step) and self.full_step > 0):
            raise ValueError(f"full_step must be a positive number, got {self.full_step!r}")

    def for_world(self, size: float) -> ALVController:
        """This controller with ``max_step`` set from the world's size if unset."""
        return self if self.max_step is not None else replace(self, max_step=_reach(size))

    def step(
        self, current: ArrayLike, home: ArrayLike, current_from_home: ArrayLike | None = None
    ) -> HomingStep:
        """One cycle; ``errors_rad`` is empty and ``rms_error_rad`` 0 (ALV has no pairs),
        so the step never reports arrival."""
        max_step = _require_reach(self.max_step)
        v = alv_vector(current, home, current_from_home)
        n = float(np.linalg.norm(v))
        s = v * (max_step * min(1.0, n / self.full_step) / n) if n > 0 else np.zeros_like(v)
        return HomingStep(v, s, np.zeros(0), 0.0, False)
