"""Upright planar relative pose from bearings: a 2-point minimal solver inside LO-MSAC.

Pure numpy. A ground robot's level camera turns about the vertical (body z) and moves
in the horizontal plane, so the relative pose has two degrees of freedom: the yaw
``theta`` of ``R = Rz(theta)`` and the heading ``phi`` of the unit translation
``t = (cos phi, sin phi, 0)``. Conventions are those of :mod:`topo_nav.core.epipolar`
(``P_c = R P_h + t``; ``t`` is the home direction in the current body frame), and
bearings may point anywhere on the sphere (panoramas), as nothing assumes ``z > 0``.

With ``E = [t]_x R`` the epipolar constraint ``c^T E h = 0`` is linear in the four
entries ``(E02, E12, E20, E21) = (ty, -tx, tx sin - ty cos, tx cos + ty sin)``, which
obey ``E02^2 + E12^2 = E20^2 + E21^2``. Two correspondences leave a 2-D null space;
that quadratic picks at most two lines in it, so a sample of two gives up to two
hypotheses, scored by MSAC with the inliers that cheirality rules out (behind a camera)
counted as outliers. The best hypothesis of each batch that beats the best so far is polished
by Gauss-Newton on ``(theta, phi)`` over its inliers (local optimisation), and the
final pose by a robust refit whose Gauss-Newton normal matrix also gives the
standard deviation of the direction, one of the confidence figures returned.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epipolar import (
    check_bearing_pair,
    check_ransac_settings,
    cheirality_votes,
    planar_rows,
    ransac_iterations,
    sample_indices,
    triangulated_depths,
)
from .seeding import check_generator

MIN_SAMPLE = 2
SAMPLE_BATCH = 64  # samples drawn per batch (up to two hypotheses each)
#: Gauss-Newton steps: half of it at each of a local optimisation's three thresholds (9 in
#: all), three times it in the final polish.
_LO_STEPS = 6
_EPS = 1e-6  # finite-difference step of the Jacobian, radians
_CHEIRAL_TOP = 8  # distinct hypotheses of a batch, cheapest first, scored with cheirality
_SAME_POSE_RAD = np.deg2rad(2.0)  # hypotheses closer in yaw and heading are one pose
_POSES = 16  # poses whose residuals are made at a time (:func:`signed_residuals`)


def planar_essential(theta: ArrayLike, phi: ArrayLike) -> NDArray[np.float64]:
    """Essential matrices ``(K, 3, 3)`` of yaw ``theta`` and heading ``phi`` arrays ``(K,)``."""
    th = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    ph = np.atleast_1d(np.asarray(phi, dtype=np.float64))
    tx, ty = np.cos(ph), np.sin(ph)
    cs, sn = np.cos(th), np.sin(th)
    E = np.zeros((th.shape[0], 3, 3))
    E[:, 0, 2] = ty
    E[:, 1, 2] = -tx
    E[:, 2, 0] = tx * sn - ty * cs
    E[:, 2, 1] = tx * cs + ty * sn
    return E


def planar_pose(theta: float, phi: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(R, t)``: ``R = Rz(theta)`` ``(3, 3)`` and the unit ``t = (cos phi, sin phi, 0)``."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R, np.array([np.cos(phi), np.sin(phi), 0.0])


def solve_two_point(
    current: NDArray[np.float64], home: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Minimal solutions of batches of two correspondences ``(K, 2, 3)`` each.

    Returns ``theta``, ``phi`` ``(2K,)`` (radians): two candidate poses per sample, NaN
    where a sample has no real solution (noise can make the quadratic's roots
    complex) or is degenerate. ``phi`` is defined up to ``pi`` (the sign of ``t``).
    """
    c, h = current, home
    A = planar_rows(c, h)  # (K, 2, 4): rows times (E02, E12, E20, E21)
    n = np.linalg.svd(A, full_matrices=True)[2][:, 2:]  # (K, 2, 4) null-space basis
    q = n * np.array([1.0, 1.0, -1.0, -1.0])
    q00 = np.sum(q[:, 0] * n[:, 0], axis=1)
    q01 = np.sum(q[:, 0] * n[:, 1], axis=1)
    q11 = np.sum(q[:, 1] * n[:, 1], axis=1)
    # v = x n0 + y n1 with q00 x^2 + 2 q01 x y + q11 y^2 = 0: solve for the line (x, y)
    disc = q01 * q01 - q00 * q11
    root = np.sqrt(np.where(disc >= 0, disc, np.nan))
    big = np.abs(q00) >= np.abs(q11)
    with np.errstate(divide="ignore", invalid="ignore"):
        # x/y when |q00| is the larger coefficient, else y/x: both stay well scaled
        r1 = np.where(big, (-q01 + root) / q00, (-q01 + root) / q11)
        r2 = np.where(big, (-q01 - root) / q00, (-q01 - root) / q11)
        # a degenerate sample's infinite root makes inf - inf below: ``ok`` drops it
        out = []
        for r in (r1, r2):
            x = np.where(big, r, 1.0)
            y = np.where(big, 1.0, r)
            out.append(x[:, None] * n[:, 0] + y[:, None] * n[:, 1])
        v = np.concatenate(out)  # (2K, 4) = scaled (E02, E12, E20, E21)
        a, b, e20, e21 = v.T
        phi = np.arctan2(a, -b)  # t ~ (-E12, E02)
        tx, ty = np.cos(phi), np.sin(phi)
        theta = np.arctan2(e20 * tx + e21 * ty, e21 * tx - e20 * ty)  # (sin, cos) up to scale
    ok = np.isfinite(theta) & np.isfinite(phi) & (np.hypot(a, b) > 1e-12)
    return np.where(ok, theta, np.nan), np.where(ok, phi, np.nan)


def signed_residuals(
    theta: NDArray[np.float64],
    phi: NDArray[np.float64],
    current: NDArray[np.float64],
    home: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Signed sines of the angular epipolar residuals ``(K, N)`` of poses ``(K,)``.

    ``c^T E h`` over the mean of ``|E h|`` and ``|E^T c|``: for small residuals the mean
    of the angles between each bearing and the other's epipolar plane (the measure of
    :func:`topo_nav.core.epipolar.angular_residuals`), with a sign, so that it is smooth.
    ``E`` has four non-zero entries (:func:`planar_essential`), so ``E h`` and ``E^T c``
    are formed from them; the two sums of two products are matrix products, rounded
    as the full ``(N, 3) x (3, 3)`` ones are. The work is done in place, in blocks
    of at most ``_POSES`` poses, which bounds the temporaries: 128 hypotheses take
    0.72x the time of one block of them.
    """
    th = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    ph = np.atleast_1d(np.asarray(phi, dtype=np.float64))
    tx, ty = np.cos(ph), np.sin(ph)
    cs, sn = np.cos(th), np.sin(th)
    k = th.shape[0]
    # (E20, E21), which make E h's last entry, and (E02, E12), E^T c's, a column a pose,
    # padded to two columns: one would make BLAS round as a gemv
    entries = np.zeros((4, max(k, 2)))
    e20, e21, e02, e12 = entries[:, :k]
    np.multiply(tx, sn, out=e20)
    e20 -= ty * cs
    np.multiply(tx, cs, out=e21)
    e21 += ty * sn
    e02[:] = ty
    np.negative(tx, out=e12)
    if k <= _POSES:
        return _residuals(entries, k, current, home)
    out = np.empty((k, current.shape[0]))
    cuts = np.linspace(0, k, -(-k // _POSES) + 1).astype(int)  # blocks of two poses or more
    for s, e in itertools.pairwise(cuts):
        _residuals(entries[:, s:e], e - s, current, home, out[s:e])
    return out


def _residuals(
    entries: NDArray[np.float64],
    k: int,
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    out: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """:func:`signed_residuals` of the ``k`` poses whose entries are the first columns of
    ``entries`` ``(4, max(k, 2))``, made in ``out`` ``(k, N)`` when given."""
    e20, e21, e02, e12 = entries[:, :k]
    h2, c2 = home[:, 2], current[:, 2]
    eh0, eh1 = np.multiply.outer(e02, h2), np.multiply.outer(e12, h2)
    eh2 = np.ascontiguousarray((home[:, :2] @ entries[:2]).T[:k])
    s = np.multiply(eh0, current[:, 0], out=out)
    s += eh1 * current[:, 1]
    s += eh2 * c2
    inv = _inverse_norm(eh0, eh1, eh2)
    etc2 = np.ascontiguousarray((current[:, :2] @ entries[2:]).T[:k])
    inv += _inverse_norm(np.multiply.outer(e20, c2), np.multiply.outer(e21, c2), etc2)
    s *= 0.5
    s *= inv
    return s


def _inverse_norm(
    x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``1 / max(sqrt((x^2 + y^2) + z^2), 1e-12)``, made in ``x``; all three are spent."""
    x *= x
    y *= y
    x += y
    z *= z
    x += z
    np.sqrt(x, out=x)
    np.maximum(x, 1e-12, out=x)
    return np.divide(1.0, x, out=x)


def _gauss_newton(
    theta: float,
    phi: float,
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    thr: float,
    steps: int,
    r: NDArray[np.float64] | None = None,
) -> tuple[float, float, NDArray[np.float64], NDArray[np.float64]]:
    """Truncated least squares on ``(theta, phi)``: both, the 2x2 normal matrix and the
    signed residuals ``(N,)`` there (``r``: those at the start, when known).

    Each step keeps the rows whose residual is below ``thr`` and takes a Gauss-Newton
    step on their squared residuals; a step that does not lower the truncated cost
    ``sum min(r, thr)^2`` over all rows is halved, and given up after four halvings.
    """
    if r is None:
        r = signed_residuals(np.array([theta]), np.array([phi]), c, h)[0]
    size = np.abs(r)
    f = _truncated_cost(size, thr)
    JtJ = np.zeros((2, 2))
    for _ in range(steps):
        keep = size < thr
        if np.count_nonzero(keep) < MIN_SAMPLE + 1:
            break
        ck, hk, rk = c[keep], h[keep], r[keep]
        moved = signed_residuals(
            np.array([theta + _EPS, theta]), np.array([phi, phi + _EPS]), ck, hk
        )
        J = ((moved - rk[None]) / _EPS).T  # (n, 2)
        JtJ = J.T @ J
        dp = -np.linalg.solve(JtJ + 1e-12 * np.trace(JtJ) * np.eye(2) + 1e-30, J.T @ rk)
        for _ in range(4):
            r2 = signed_residuals(np.array([theta + dp[0]]), np.array([phi + dp[1]]), c, h)[0]
            size2 = np.abs(r2)
            f2 = _truncated_cost(size2, thr)
            if f2 < f:
                theta, phi, f, r, size = theta + dp[0], phi + dp[1], f2, r2, size2
                break
            dp = dp / 2.0
        else:
            break
        if np.max(np.abs(dp)) < 1e-10:
            break
    return theta, phi, JtJ, r


def _truncated_cost(size: NDArray[np.float64], thr: float) -> float:
    """``sum min(|r|, thr)^2`` of the residuals' sizes ``|r|`` ``(N,)``."""
    return float(np.add.reduce(np.minimum(size, thr) ** 2))


def local_optimisation(
    theta: float, phi: float, c: NDArray[np.float64], h: NDArray[np.float64], thr: float
) -> tuple[float, float, NDArray[np.float64]]:
    """Gauss-Newton with a threshold shrinking from three times ``thr`` to ``thr``.

    The wider first pass pulls in inliers the minimal sample's pose missed, so the
    polish does not settle on the sample's own inlier set. Returns the pose and its
    signed residuals ``(N,)``, which each pass hands to the next.
    """
    r = None
    for scale in (3.0, 1.5, 1.0):
        theta, phi, _, r = _gauss_newton(theta, phi, c, h, scale * thr, _LO_STEPS // 2, r)
    return theta, phi, r


def _cost(theta: NDArray[np.float64], phi: NDArray[np.float64], c, h, thr: float):
    r = np.abs(signed_residuals(theta, phi, c, h))
    return np.minimum(r, thr).sum(axis=1), r


def _distinct(
    theta: NDArray[np.float64], phi: NDArray[np.float64], order: NDArray[np.intp]
) -> NDArray[np.intp]:
    """Up to ``_CHEIRAL_TOP`` of the hypotheses ``order`` (cheapest first), each more than
    ``_SAME_POSE_RAD`` in yaw or heading (up to its sign) from those kept before it: many
    samples of one large inlier set give near copies of one pose. Each one kept rules out
    its near copies among the rest at once."""
    kept: list[int] = []
    left = np.asarray(order, dtype=np.intp)
    while len(left) and len(kept) < _CHEIRAL_TOP:
        i, left = int(left[0]), left[1:]
        kept.append(i)
        d_theta = np.abs(np.angle(np.exp(1j * (theta[i] - theta[left]))))
        d_phi = np.abs(np.angle(np.exp(2j * (phi[i] - phi[left])))) / 2.0  # phi up to pi
        left = left[~((d_theta < _SAME_POSE_RAD) & (d_phi < _SAME_POSE_RAD))]
    return np.asarray(kept, dtype=np.intp)


def sign_flips(
    theta: NDArray[np.float64],
    phi: NDArray[np.float64],
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    r: NDArray[np.float64],
    thr: float,
    min_cos: float,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which poses ``(K,)`` take ``-t``, and their rows ``(K, N)`` within ``thr`` that
    cheirality rules out.

    Each pose takes the sign of ``t`` that most of its inliers with parallax (rays
    further apart than ``arccos(min_cos)``) triangulate in front of both views for
    (:func:`topo_nav.core.epipolar.cheirality_votes`); its inliers with parallax that
    are then not in front of both views fit the epipolar plane but not the pose.
    """
    cs, sn = np.cos(theta)[:, None], np.sin(theta)[:, None]
    tx, ty = np.cos(phi)[:, None], np.sin(phi)[:, None]
    bx = cs * h[:, 0] - sn * h[:, 1]  # rotated home rays R h, (K, N) per axis
    by = sn * h[:, 0] + cs * h[:, 1]
    ab = c[:, 0] * bx + c[:, 1] * by + c[:, 2] * h[:, 2]
    at, bt = tx * c[:, 0] + ty * c[:, 1], tx * bx + ty * by
    det = np.maximum(1.0 - ab * ab, 1e-12)
    dc, dh = (at - ab * bt) / det, (ab * at - bt) / det
    voting = (ab < min_cos) & (r < thr)
    ahead, behind = voting & (dc > 0) & (dh > 0), voting & (dc < 0) & (dh < 0)
    flip = behind.sum(axis=1) > ahead.sum(axis=1)
    return flip, voting & ~np.where(flip[:, None], behind, ahead)


def _cheiral_cost(
    theta: NDArray[np.float64],
    phi: NDArray[np.float64],
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    thr: float,
    min_cos: float,
    r: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """MSAC cost ``(K,)`` and residuals ``(K, N)`` (``r``: the plain ones, when known)
    with the rows cheirality rules out as outliers (:func:`sign_flips`): never
    below the plain cost."""
    if r is None:
        r = np.abs(signed_residuals(theta, phi, c, h))
    r = np.where(sign_flips(theta, phi, c, h, r, thr, min_cos)[1], thr, r)
    return np.minimum(r, thr).sum(axis=1), r


@dataclass(frozen=True, eq=False)
class PlanarEstimate:
    """An upright planar relative pose and the figures that say how far to trust it.

    Attributes
    ----------
    R, t : ndarray (3, 3), (3,)
        ``P_c = R P_h + t``; ``t`` is the unit home direction in the current body frame.
    theta, phi : float
        Yaw of ``R`` and heading of ``t``, radians.
    inliers : ndarray (N,) bool
        Rows within the threshold (and in front of both views, where the parallax
        decides it).
    inlier_ratio : float
        Inliers over rows.
    direction_std_deg : float
        Standard deviation of ``phi`` from the Gauss-Newton normal matrix scaled by
        the inliers' residual variance: large when the inliers leave the direction
        poorly conditioned (few, clustered or far features, a short baseline).
    front_share : float
        Share of the inliers with enough parallax that triangulate in front of both
        views for the chosen sign of ``t`` (near 0.5 means the sign is a guess).
    sign_votes : int
        Inliers with enough parallax to vote on the sign (``front_share``'s count).
    """

    R: NDArray[np.float64]
    t: NDArray[np.float64]
    theta: float
    phi: float
    inliers: NDArray[np.bool_]
    inlier_ratio: float
    direction_std_deg: float
    front_share: float
    sign_votes: int = 0

    @property
    def inlier_count(self) -> int:
        """Number of inlier rows."""
        return int(self.inliers.sum())


def estimate_planar(
    current: ArrayLike,
    home: ArrayLike,
    rng: np.random.Generator,
    *,
    threshold_deg: float = 1.0,
    max_iterations: int = 1000,
    confidence: float = 0.999,
) -> PlanarEstimate | None:
    """Upright planar pose of matched bearings ``(N, 3)`` by LO-MSAC with the 2-point solver.

    Samples of two rows give up to two hypotheses each (:func:`solve_two_point`);
    hypotheses are scored by MSAC on the sine of the angular epipolar residual
    (truncated at ``threshold_deg``), and the cheapest few of a batch that could beat
    the best again with cheirality: an inlier with more parallax than ``threshold_deg``
    that is not in front of both views for the hypothesis's better sign of ``t`` counts
    as an outlier (:func:`sign_flips`; a wrong model can gather more epipolar
    inliers than the true one, many of them behind a camera). Every new best is locally
    optimised by Gauss-Newton on its inliers, which also updates the adaptive iteration
    count for ``confidence``. The sign of ``t`` is chosen by cheirality. Returns None
    with fewer than three rows or no valid hypothesis.
    """
    check_ransac_settings(threshold_deg, confidence, max_iterations)
    check_generator(rng)
    c, h = check_bearing_pair(current, home)
    n = c.shape[0]
    if n < MIN_SAMPLE + 1:
        return None
    thr = float(np.sin(np.deg2rad(threshold_deg)))
    min_cos = float(np.cos(np.deg2rad(threshold_deg)))  # parallax that votes on the sign
    best_cost, best, best_signed = np.inf, None, None
    needed, done = int(max_iterations), 0
    while done < needed:
        k = min(SAMPLE_BATCH, needed - done)
        idx = sample_indices(rng, n, k, MIN_SAMPLE)
        th, ph = solve_two_point(c[idx], h[idx])
        ok = np.isfinite(th)
        done += k
        if not ok.any():
            continue
        th, ph = th[ok], ph[ok]
        cost, res = _cost(th, ph, c, h, thr)
        # cheirality only raises a cost: of the hypotheses that beat the best, the few
        # cheapest distinct ones take it into account
        order = np.argsort(cost)
        live = _distinct(th, ph, order[cost[order] < best_cost])
        if len(live) == 0:
            continue
        th, ph = th[live], ph[live]
        cost, res = _cheiral_cost(th, ph, c, h, thr, min_cos, res[live])
        j = int(np.argmin(cost))
        if cost[j] >= best_cost:
            continue
        t_lo, p_lo, signed = local_optimisation(float(th[j]), float(ph[j]), c, h, thr)
        c_lo, r_lo = _cheiral_cost(
            np.array([t_lo]), np.array([p_lo]), c, h, thr, min_cos, np.abs(signed)[None]
        )
        if c_lo[0] < cost[j]:
            best_cost, best, r, best_signed = float(c_lo[0]), (t_lo, p_lo), r_lo[0], signed
        else:
            best_cost, best, r = float(cost[j]), (float(th[j]), float(ph[j])), res[j]
            best_signed = None  # ``res`` holds sizes, some of them raised by cheirality
        w = float(np.mean(r < thr))
        needed = min(int(max_iterations), ransac_iterations(w, MIN_SAMPLE, confidence))
    if best is None:
        return None
    theta, phi, JtJ, signed = _gauss_newton(*best, c, h, thr, 3 * _LO_STEPS, best_signed)
    r = np.abs(signed)
    mask = r < thr
    return _finish(theta, phi, c, h, mask, r, JtJ, threshold_deg)


def _finish(
    theta: float,
    phi: float,
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    mask: NDArray[np.bool_],
    r: NDArray[np.float64],
    JtJ: NDArray[np.float64],
    threshold_deg: float,
) -> PlanarEstimate:
    """Pick the sign of ``t`` by cheirality, drop inliers behind a camera, add confidence."""
    R, t = planar_pose(theta, phi)
    wide, ahead, behind = cheirality_votes(R, t, c[mask], h[mask], threshold_deg)
    if behind > ahead:
        phi, t = phi + np.pi, -t
        ahead, behind = behind, ahead
    dc, dh = triangulated_depths(R, t, c[mask], h[mask])
    keep = ~(wide & ~((dc > 0) & (dh > 0)))
    mask = mask.copy()
    mask[np.flatnonzero(mask)[~keep]] = False
    m = int(mask.sum())
    var = float(np.sum(r[mask] ** 2) / max(m - 2, 1))
    try:
        cov = np.linalg.inv(JtJ) * var
        std = float(np.degrees(np.sqrt(max(cov[1, 1], 0.0))))
    except np.linalg.LinAlgError:
        std = float("inf")
    if not np.isfinite(std) or m < MIN_SAMPLE + 1:
        std = float("inf")
    phi = float(np.mod(phi + np.pi, 2 * np.pi) - np.pi)
    return PlanarEstimate(
        R=R,
        t=t,
        theta=float(np.mod(theta + np.pi, 2 * np.pi) - np.pi),
        phi=phi,
        inliers=mask,
        inlier_ratio=m / len(c),
        direction_std_deg=std,
        front_share=ahead / max(ahead + behind, 1),
        sign_votes=ahead + behind,
    )
